"""Each fallback cause from a constructed case, the braking fallback that looks behind, and the blameless stop
(``blameless_stop``) where the samples reach the ego only once it stands."""

from __future__ import annotations

import numpy as np
import pytest

from common.kinematics import simulate
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig
from planner.fallback import brake_levels, brake_plan, fallback_plan, harm
from planner.nlp import NZ
from planner.policy import blameless_stop, hits_while_standing
from planner.problem import without_standing_hits
from planner.solve import Candidate
from planner.testing import closed_loop, reference, straight_road

SIZE = np.array([5.0, 2.0])
T = 0.5 * np.arange(1, 13)


def cars(*specs: tuple[float, float, float], k: int = 1) -> Obstacles:
    """Obstacles at (x, y, speed along +x), K identical samples each, from now."""
    c = np.stack([np.stack([np.column_stack([x + v * T, np.full(12, y)])] * k) for x, y, v in specs])
    return Obstacles(c, np.tile(SIZE, (len(specs), 1)), None, 0.5)


def one_lane_planner(**options) -> MPCPlanner:
    return MPCPlanner(PlannerConfig(samples=1, max_obstacles=2, lane_change=False, **options))


def test_time_budget_brakes_no_harder_than_needed_with_a_follower_close_behind():
    """Nothing ahead, a follower 9 m behind at the same speed: holding the speed is clear, so the
    fallback does not brake at all (braking at 6 m/s^2 would put the follower into the ego)."""
    planner = one_lane_planner(time_budget_ms=1e-3)
    lanes = straight_road(1)
    ego = np.array([0.0, 0.0, 0.0, 20.0])
    follower = cars((-9.0, 0.0, 20.0))
    plan = planner.plan(EgoState(*ego), reference(lanes, 0, 20.0, 30.0), follower)
    assert plan.fallback and plan.status == "time_budget" and plan.fallback_mode == "brake"
    assert plan.controls[0, 0] == pytest.approx(0.0)
    # the hard stop of the old fallback is what the follower's prediction runs into
    _, hard = brake_plan(ego, planner._lines[0], 20, 0.2, planner.cfg.wheelbase, planner.cfg.brake_decel, 0.4)
    scene = planner.prepare_obstacles(follower, ego, planner._lines, hard[1:, :2])
    assert harm(hard, scene, planner.disc_offsets) != (-planner.cfg.horizon, 0.0)  # not clear


def test_braking_fallback_picks_the_gentlest_level_that_stops_clear_of_a_car_ahead():
    """A car standing 50 m ahead of an ego at 15 m/s: within the 4 s horizon 1.5 m/s^2 runs into it and
    3 m/s^2 stops clear, so the fallback takes 3 (of 0, 1.5, 3, 4.5, 6), not the hardest."""
    planner = one_lane_planner(time_budget_ms=1e-3)
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), reference(straight_road(1), 0, 15.0, 30.0),
                        cars((50.0, 0.0, 0.0)))
    assert plan.fallback and plan.fallback_mode == "brake"
    levels = brake_levels(planner.cfg.brake_decel)
    assert -plan.controls[0, 0] == pytest.approx(levels[2])
    assert plan.states[-1, 0] + 2.5 < 50.0 - 2.5  # stopped behind the car


def test_an_unsolved_problem_is_a_solver_failure():
    """One SQP iteration from scratch cannot clear a car standing 30 m ahead of an ego at 20 m/s."""
    planner = one_lane_planner(sqp_max_iter=1, cold_rescue=False)
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 20.0), reference(straight_road(1), 0, 20.0, 30.0),
                        cars((30.0, 0.0, 0.0)))
    assert plan.status == "solver_failed" and plan.fallback


@pytest.mark.parametrize("rescue", [False, True])
def test_the_cold_rescue_solves_what_the_warm_start_could_not(rescue):
    """A car appears standing 60 m ahead: the warm start (free road at 20 m/s) is too far from a plan
    that stops behind it for the real-time iterations; solved again from scratch, it is planned."""
    planner = one_lane_planner(cold_rescue=rescue, blameless_stop=False)  # the stop would be a rescue too
    ref = reference(straight_road(1), 0, 20.0, 30.0)
    assert planner.plan(EgoState(0.0, 0.0, 0.0, 20.0), ref, Obstacles.empty(k=1)).status == "ok"
    plan = planner.plan(EgoState(4.0, 0.0, 0.0, 20.0), ref, cars((64.0, 0.0, 0.0)))
    assert (plan.status == "ok", plan.fallback) == ((True, False) if rescue else (False, True))


def test_an_mpc_plan_that_meets_the_samples_later_than_every_brake_is_kept_as_a_soft_plan():
    """A car closing from 25 m behind at 12 m/s faster (K = 1, constant speed): holding the speed meets it
    after about 1.5 s, every harder braking level sooner; an exact MPC plan that accelerates at 3 m/s^2
    meets it only after 2 s, so the selection keeps that plan ('soft', not a fallback)."""
    planner = one_lane_planner()
    cfg = planner.cfg
    ego = np.array([0.0, 0.0, 0.0, 20.0])
    ref, rear = reference(straight_road(1), 0, 20.0, 30.0), cars((-25.0, 0.0, 32.0))
    planner.plan(EgoState(*ego), ref, rear)  # builds the lane polylines
    scene = planner.prepare_obstacles(rear, ego, planner._lines, ego[:2] + np.outer(np.arange(1, 21), [4.0, 0.0]))
    controls = np.tile([3.0, 0.0], (cfg.horizon, 1))
    z = np.zeros((cfg.horizon + 1, NZ))
    z[:, :4] = simulate(ego, controls, cfg.dt, cfg.wheelbase, substeps=1)
    z[1:, 4:6] = controls
    away = Candidate(lane=0, z=z, x=np.zeros(1), lam_g=np.zeros(1), cost=1.0, slack=1.0, status="slack_violation",
                     usable=True)
    brakes = [brake_plan(ego, planner._lines[0], cfg.horizon, cfg.dt, cfg.wheelbase, d, cfg.steer_bound)[1]
              for d in brake_levels(cfg.brake_decel)]
    offsets = planner.disc_offsets
    assert all(harm(z[:, :4], scene, offsets) < harm(b, scene, offsets) for b in brakes)
    lines = planner._lines
    # no previous plan to reuse
    plan = fallback_plan(cfg, "slack_violation", ego, scene, offsets, None, 0, 1.0, [away],
                         planner._brake_plans(ego, lines, 0))
    assert plan.status == "soft" and not plan.fallback
    np.testing.assert_array_equal(plan.controls, controls)
    # without that plan, the least harmful brake is the one that meets the car latest: holding the speed
    plan = fallback_plan(cfg, "slack_violation", ego, scene, offsets, None, 0, 1.0, [], planner._brake_plans(ego, lines, 0))
    assert plan.fallback and plan.fallback_mode == "brake" and plan.controls[0, 0] == 0.0


@pytest.mark.parametrize("ignore", [False, True])
def test_a_car_queued_right_behind_does_not_freeze_the_ego(ignore):
    """Standing, a car standing 6.5 m behind (1.5 m bumper gap): its conservative ellipse already covers the
    ego's rear, so no plan clears it. Kept (``ignore_standing_hits`` off), driving off is no deeper in it
    than braking in place, and the MPC's plan wins a tie: the
    ego drives off (a 'soft' plan) instead of being held there for good. Ignored (the default), the steps
    at which it covers the standing ego are dropped and driving off is an ordinary plan."""
    planner = one_lane_planner(ignore_standing_hits=ignore, blameless_stop=ignore)
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 0.0), reference(straight_road(1), 0, 15.0, 30.0),
                        cars((-6.5, 0.0, 0.0)))
    assert not plan.fallback and plan.status == ("ok" if ignore else "soft")
    assert plan.states[-1, 3] > 3.0  # under way


@pytest.mark.parametrize("headway", [0.0, 1.0])
def test_the_desired_speed_keeps_a_time_gap_behind_a_leader(headway):
    """A leader 12 m ahead at 20 m/s, the ego at 20 m/s wanting 25: with the headway (1 s + 2 m) the
    ego drops back to open the gap; without it the cost pulls the ego right up to the leader's samples."""
    planner = one_lane_planner(headway_s=headway)
    ref = reference(straight_road(1), 0, 25.0, 30.0)
    states, _ = closed_loop(planner, np.array([0.0, 0.0, 0.0, 20.0]), lambda s: ref,
                            lambda t0: cars((12.0 + 20.0 * t0, 0.0, 20.0)), steps=15)
    gap = 12.0 + 20.0 * 0.2 * 15 - states[-1, 0] - 5.0
    if headway:
        assert gap > 12.0 and states[-1, 3] < 20.0
    else:
        assert gap < 9.0 and states[-1, 3] >= 20.0
    assert planner.cfg.headway_s == headway


@pytest.mark.parametrize("ignore", [False, True])
def test_a_car_predicted_into_a_standing_ego_is_not_the_ego_to_avoid(ignore):
    """The ego stands; a car behind it is predicted to drive on into it (a rear-ending sample). No plan can
    clear that sample: with ``ignore_standing_hits`` off the planner returns its least harmful plan (soft)
    or falls back; with it (the default) the steps at which the sample covers the standing ego are dropped and the
    plan is an ordinary one, standing (a moving ego keeps every constraint)."""
    p = one_lane_planner(ignore_standing_hits=ignore)
    ref = reference(straight_road(1), 0, desired=0.0)
    ego, rear_ender = EgoState(0.0, 0.0, 0.0, 0.0), cars((-9.0, 0.0, 8.0))  # at its rear in 0.5 s
    plan = p.plan(ego, ref, rear_ender)
    assert (plan.status == "ok") is ignore, plan.status
    if ignore:
        assert not plan.fallback and abs(plan.states[-1, 0]) < 1.0  # it stays (desired speed 0)
    moving = without_standing_hits(p.cfg, np.array([0.0, 0.0, 0.0, 3.0]), p.prepare_obstacles(
        rear_ender, np.array([0.0, 0.0, 0.0, 3.0]), p._lane_lines(ref), np.zeros((20, 2))), p.disc_offsets)
    assert (moving.centers < 100).all()  # a moving ego keeps every sample


def scene_of(planner: MPCPlanner, ego: np.ndarray, obstacles: Obstacles):
    path = ego[:2] + np.outer(np.arange(1, planner.cfg.horizon + 1) * planner.cfg.dt * ego[3], [1.0, 0.0])
    scene = planner.prepare_obstacles(obstacles, ego, planner._lines, path)
    return without_standing_hits(planner.cfg, ego, scene, planner.disc_offsets)


@pytest.mark.parametrize("on", [False, True])
def test_a_car_coming_head_on_in_the_only_lane_is_met_standing(on):
    """At 5 m/s in a one-lane road, a car 35 m ahead comes head on at 8 m/s: every plan that keeps going meets it
    while moving, a firm stop is met only once the ego stands. Without the option nothing is clear and the
    planner falls back or takes the least harmful plan; with it the MPC plans the stop (status "stop", not a
    fallback), which the car's sample reaches only while the ego stands."""
    planner = one_lane_planner(blameless_stop=on)
    ego = np.array([0.0, 0.0, 0.0, 5.0])
    oncoming = cars((35.0, 0.0, -8.0))
    ref = reference(straight_road(1), 0, 15.0, 30.0)
    plan = planner.plan(EgoState(*ego), ref, oncoming)
    scene = scene_of(planner, ego, oncoming)
    if not on:
        assert plan.status != "stop" and (plan.fallback or plan.status == "soft")
        return
    assert plan.status == "stop" and not plan.fallback and plan.target_lane == 0
    assert plan.states[-1, 3] < 0.5 and np.all(np.diff(plan.states[:, 0]) >= -1e-6)  # stopped, never backing up
    touched = hits_while_standing(plan.states, scene, planner.disc_offsets)
    assert touched is not None and touched.any()  # reached, but only while it stands
    assert np.all(plan.controls[:, 0] >= planner.cfg.accel_bounds[0] - 1e-6)
    # the next plan goes on from it (its warm start), still stopping
    nxt = planner.plan(EgoState(*plan.states[1]), ref, cars((35.0 - 8.0 * 0.2, 0.0, -8.0)))
    assert nxt.status == "stop" and nxt.states[-1, 3] < 0.5


def test_no_stop_where_a_sample_reaches_the_ego_while_it_still_moves():
    """At 5 m/s, a car 9 m behind closes at 25 m/s: it reaches the ego before any braking has stopped it, so
    there is no blameless stop and the planner falls back as without the option."""
    planner = one_lane_planner(blameless_stop=True)
    ego = np.array([0.0, 0.0, 0.0, 5.0])
    rear = cars((-9.0, 0.0, 25.0), (40.0, 0.0, -8.0))
    plan = planner.plan(EgoState(*ego), reference(straight_road(1), 0, 15.0, 30.0), rear)
    assert plan.status != "stop"
    assert blameless_stop(planner.lanes, planner._initial_state(ego), ego, reference(straight_road(1), 0, 15.0, 30.0),
                          planner._lines, np.ones(1, bool), scene_of(planner, ego, rear),
                          planner._brake_plans(ego, planner._lines, 0)) is None
