"""``rear_comfort`` (planner revision 6): a follower's samples that would run into the ego braking gently are
held back to where that braking clears them, for the MPC's solves."""

from __future__ import annotations

import numpy as np
import pytest

from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig
from planner.fallback import brake_plan
from planner.obstacles import ellipse_measure, heading_trig, held_back
from planner.testing import reference, straight_road
from sim.collisions import COMFORT_DECEL

T = 0.5 * np.arange(1, 13)


def cars(*specs: tuple[float, float, float]) -> Obstacles:
    """Obstacles at (x, y, speed along +x), one sample each, from now."""
    c = np.stack([np.stack([np.column_stack([x + v * T, np.full(12, y)])]) for x, y, v in specs])
    return Obstacles(c, np.tile([5.0, 2.0], (len(specs), 1)), None, 0.5)


def one_lane(**options) -> MPCPlanner:
    """One lane, and the rule at any speed (by default only while the ego creeps, <= 3 m/s)."""
    return MPCPlanner(PlannerConfig(samples=1, max_obstacles=2, lane_change=False,
                                    **{"rear_comfort_speed": 40.0, **options}))


def test_the_comfort_deceleration_is_the_at_fault_rules():
    assert PlannerConfig().comfort_decel == COMFORT_DECEL


def test_held_back_samples_just_clear_the_pose_and_everything_ahead_of_it():
    """Samples overlapping a pose from behind (at several headings and offsets) are moved back along the pose's
    heading until their measure there is the floor; a pose further ahead clears them, one further back does not;
    unmasked samples stay where they are."""
    rng = np.random.default_rng(0)
    offsets, axes = np.array([-1.6, 0.0, 1.6]), np.array([[4.5, 2.2]])
    poses = np.column_stack([rng.uniform(-5, 5, 6), rng.uniform(-2, 2, 6), rng.uniform(-0.5, 0.5, 6), np.ones(6)])
    centers = np.empty((1, 2, 6, 2))
    centers[0, :] = poses[:, :2] + rng.uniform(-2.5, 0.5, (2, 6, 2))  # near the poses, mostly behind
    heads = rng.uniform(-0.6, 0.6, (1, 2, 6))
    trig = heading_trig(heads)
    mask = np.zeros((1, 2, 6), bool)
    mask[0, 0] = True
    before = ellipse_measure(poses, centers, trig, axes, offsets)
    assert (before[0, 0] < 0).any()  # some really overlap
    out = held_back(poses, centers, trig, axes, offsets, mask, floor=0.1)
    np.testing.assert_array_equal(out[0, 1], centers[0, 1])
    for n in range(6):
        pose, one = poses[n:n + 1], (trig[0][:, :1, n:n + 1], trig[1][:, :1, n:n + 1])
        at = ellipse_measure(pose, out[:, :1, n:n + 1], one, axes, offsets)
        assert at.item() >= 0.1 - 1e-6
        if before[0, 0, n] < 0.1:
            assert at.item() == pytest.approx(0.1, abs=1e-4)  # just far enough
            ahead = pose + [[0.3 * np.cos(pose[0, 2]), 0.3 * np.sin(pose[0, 2]), 0, 0]]
            back = pose - [[0.3 * np.cos(pose[0, 2]), 0.3 * np.sin(pose[0, 2]), 0, 0]]
            assert ellipse_measure(ahead, out[:, :1, n:n + 1], one, axes, offsets).item() > 0.1
            assert ellipse_measure(back, out[:, :1, n:n + 1], one, axes, offsets).item() < 0.1
        else:
            np.testing.assert_allclose(out[0, 0, n], centers[0, 0, n], atol=1e-5)  # already clear: not moved


@pytest.mark.parametrize("rear_comfort", [False, True])
def test_stopping_for_a_car_ahead_with_a_fast_follower_behind(rear_comfort):
    """The ego at 6 m/s, a car standing 22 m ahead, a follower 14 m behind predicted on at 8 m/s: stopping
    for the car puts the ego in the follower's path, going on puts it into the car, so no plan clears every
    sample. The follower's samples that reach the ego braking at 3 m/s^2 are the follower's to avoid: with
    ``rear_comfort`` (the default) the ego stops behind the car in an ordinary plan, at every step where the
    follower reaches that braking no further back than it; without it no plan is clear."""
    p = one_lane(rear_comfort=rear_comfort)
    obstacles = cars((22.0, 0.0, 0.0), (-14.0, 0.0, 8.0))
    state = np.array([0.0, 0.0, 0.0, 6.0])
    plan = p.plan(EgoState(*state), reference(straight_road(1), 0, 6.0, 30.0), obstacles)
    if not rear_comfort:
        assert plan.fallback or plan.status == "soft", plan.status
        return
    assert plan.status == "ok" and not plan.fallback
    assert plan.states[-1, 0] < 22.0 - 5.0 and plan.states[:, 3].min() < 0.5  # it stops behind the car
    scene = p.prepare_obstacles(obstacles, state, p._lines, plan.states[1:, :2])
    assert p._harm(plan.states, scene) != (-p.cfg.horizon, 0.0)  # the follower's own samples do reach it
    held = p._rear_held_back(state, scene, p._lines[0])
    steps = np.flatnonzero((held.centers != scene.centers).any(axis=(0, 1, 3)))
    assert steps.size >= 5
    _, comfort = brake_plan(state, p._lines[0], 20, 0.2, p.cfg.wheelbase, COMFORT_DECEL, p.cfg.steer_bound)
    assert (plan.states[steps + 1, 0] >= comfort[steps + 1, 0] - 0.05).all()


def test_the_mpc_does_not_stop_shorter_than_comfort_braking_in_front_of_a_follower():
    """The reference asks for a stop (desired speed 0) from 10 m/s with a follower 12 m behind at the same speed,
    predicted on at it: its samples reach the ego braking at comfort_decel (and are held back there), so at
    those steps the ego is no further back than that braking would take it, while without the follower the
    same planner stops shorter (harder)."""
    state = np.array([0.0, 0.0, 0.0, 10.0])
    ego, ref = EgoState(*state), reference(straight_road(1), 0, 0.0, 30.0)
    alone, followed = one_lane(), one_lane()
    free = alone.plan(ego, ref, cars((300.0, 0.0, 10.0)))
    plan = followed.plan(ego, ref, cars((300.0, 0.0, 10.0), (-12.0, 0.0, 10.0)))
    assert plan.status == "ok" and free.status == "ok"
    _, comfort = brake_plan(state, followed._lines[0], 20, 0.2, followed.cfg.wheelbase, COMFORT_DECEL, 0.4)
    assert free.states[-1, 0] < comfort[-1, 0] - 1.0  # alone it stops shorter than comfort braking
    assert plan.states[-1, 0] >= comfort[-1, 0] - 0.05


def test_the_fallbacks_still_weigh_the_follower_where_it_is():
    """The MPC's scene holds the follower's samples back; the scene the fallbacks and the harm see does not."""
    p = one_lane()
    state = np.array([0.0, 0.0, 0.0, 6.0])
    obstacles = cars((-14.0, 0.0, 8.0))
    lines = p._lane_lines(reference(straight_road(1), 0, 6.0, 30.0))
    scene = p.prepare_obstacles(obstacles, state, lines, np.zeros((20, 2)))
    held = p._rear_held_back(state, scene, lines[0])
    moved = np.abs(held.centers - scene.centers).max(axis=-1) > 0  # [m, K, N]
    assert moved.any() and not moved[..., :2].any()  # the late steps, where it catches up
    assert (held.centers[moved][:, 0] < scene.centers[moved][:, 0]).all()  # moved back, never forward
    _, comfort = brake_plan(state, lines[0], 20, 0.2, p.cfg.wheelbase, COMFORT_DECEL, p.cfg.steer_bound)
    assert ellipse_measure(comfort[1:], held.centers, held.trig, held.axes, p.disc_offsets).min() >= 0.0
    assert ellipse_measure(comfort[1:], scene.centers, scene.trig, scene.axes, p.disc_offsets).min() < 0.0
    off = one_lane(rear_comfort=False)
    assert off._rear_held_back(state, scene, lines[0]) is scene


def test_by_default_only_a_creeping_ego_holds_followers_back():
    """At the default rear_comfort_speed (3 m/s) a follower predicted into an ego at 6 m/s stays where it is (at
    speed a braking leader may need more than comfortable braking); at 2 m/s it is held back."""
    p = MPCPlanner(PlannerConfig(samples=1, max_obstacles=2, lane_change=False))
    assert p.cfg.rear_comfort_speed == 3.0
    lines = p._lane_lines(reference(straight_road(1), 0, 6.0, 30.0))
    for speed, gap, held in ((6.0, 14.0, False), (2.0, 9.0, True)):
        state = np.array([0.0, 0.0, 0.0, speed])
        scene = p.prepare_obstacles(cars((-gap, 0.0, speed + 3.0)), state, lines, np.zeros((20, 2)))
        out = p._rear_held_back(state, scene, lines[0])
        assert (out is not scene) is held
