"""The hard scenarios: registered like the others, their events drawn from the seed and carried out
by the simulators' own drivers."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.events import EventPlan, pick_target, schedule, survivable_gap
from sim.lane_follower import lane_follow_action
from sim.scenarios import hard


@pytest.mark.parametrize("name", sim.HARD_SCENARIOS)
def test_registered_and_check_env_clean(name):
    env = gym.make(sim.GYM_IDS[name], seed=0)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_event_times_come_from_the_seed():
    plan = EventPlan("brake")
    a, b, c = schedule(plan, 7, 20.0), schedule(plan, 7, 20.0), schedule(plan, 8, 20.0)
    assert [e.time for e in a] == [e.time for e in b] != [e.time for e in c]
    assert all(2.0 <= a[0].time <= 4.0 for _ in [0]) and all(4.0 <= y.time - x.time <= 7.0 for x, y in zip(a, a[1:]))


def test_targets_are_picked_from_the_geometry():
    ego = np.array([0.0, 0.0, 0.0, 25.0, 5.0, 2.0])
    states = np.array([[30.0, 0.3, 0.0, 20.0, 5.0, 2.0],  # leader 25 m ahead
                       [8.0, 3.6, 0.0, 25.0, 5.0, 2.0],  # beside, 3 m ahead of the ego's front
                       [-30.0, 0.0, 0.0, 25.0, 5.0, 2.0]])  # follower
    ids = np.array([4, 5, 6])
    assert pick_target("brake", ego, ids, states, set()) == 4
    assert pick_target("cut-in", ego, ids, states, set()) == 5
    assert pick_target("brake", ego, ids, states, {4}) is None


def test_a_cut_in_is_staged_only_where_braking_can_avoid_it():
    ego = np.array([0.0, 0.0, 0.0, 25.0, 5.0, 2.0])
    plan = EventPlan("cut-in", survivable_decel=5.0)
    assert survivable_gap(25.0, 15.0, 5.0) == pytest.approx(10.0) and survivable_gap(25.0, 30.0, 5.0) == 1.0

    def pick(gap, speed):  # one driver in the lane to the left, its rear `gap` m ahead of the ego's front
        states = np.array([[5.0 + gap, 3.6, 0.0, speed, 5.0, 2.0]])
        return pick_target("cut-in", ego, np.array([7]), states, set(), plan)

    assert pick(12.0, 15.0) == 7 and pick(8.0, 15.0) is None  # closing at 10 m/s needs 10 m at 5 m/s^2
    assert pick(3.0, 25.0) == 7 and pick(-0.5, 25.0) is None  # never alongside
    assert pick(21.0, 25.0) is None and pick(19.0, 25.0) == 7  # at most 20 m ahead by default


def test_a_braking_cut_in_needs_a_wider_gap():
    assert survivable_gap(25.0, 15.0, 5.0, lead_decel=3.0) == pytest.approx(25.0)  # 10^2 / (2 * 2)
    assert survivable_gap(25.0, 30.0, 5.0, lead_decel=3.0) == 1.0  # not closing in: never alongside, nothing more
    ego = np.array([0.0, 0.0, 0.0, 25.0, 5.0, 2.0])
    states = np.array([[5.0 + 15.0, 3.6, 0.0, 15.0, 5.0, 2.0]])  # 15 m ahead, 10 m/s slower
    assert pick_target("cut-in", ego, np.array([7]), states, set(), EventPlan("cut-in", survivable_decel=5.0)) == 7
    assert pick_target("cut-in", ego, np.array([7]), states, set(),
                       EventPlan("cut-in", survivable_decel=5.0, cut_in_decel=3.0, max_gap=30.0)) is None


@pytest.mark.parametrize("bad", [dict(kind="swerve"), dict(kind="cut-in", cut_in_decel=5.0), dict(kind="cut-in", cut_in_decel=-1.0)])
def test_event_plans_are_checked(bad):
    with pytest.raises(ValueError, match="EventPlan"):
        EventPlan(**bad)


def _drive(name, seed, steps=200, plan=None):
    """Follow the lane for ``steps``; (last info, [(time, {vehicle: state}, ego)] per step). ``plan``: other events."""
    env = sim.make(name, seed=0)
    if plan is not None:
        env.unwrapped.event_plan = plan
    obs, info = env.reset(seed=seed)
    trace = []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(lane_follow_action(obs))
        ids, states = env.unwrapped._traffic()
        trace.append((info["time"], dict(zip(ids.tolist(), states.tolist())), env.unwrapped._ego().copy()))
        if term or trunc:
            break
    env.close()
    return info, trace


def _speeds_after(trace, ev, span):
    """The event vehicle's speeds from the event's start to ``span`` s after it."""
    return [st[ev["vehicle"]][3] for t, st, _ in trace if ev["time"] <= t <= ev["time"] + span and ev["vehicle"] in st]


@pytest.mark.parametrize("name, seed", [("braking", 1), ("sumo-braking", 2)])
def test_a_braking_leader_really_brakes(name, seed):
    info, trace = _drive(name, seed)
    assert info["events"], "a leader was in place for at least one event"
    speeds = _speeds_after(trace, info["events"][0], 2.5)
    assert min(speeds) < speeds[0] - 5.0, speeds


@pytest.mark.parametrize("name, seed", [("cut-in", 1), ("sumo-cut-in", 3)])
def test_a_cut_in_driver_really_changes_into_the_ego_lane(name, seed):
    info, trace = _drive(name, seed)
    assert info["events"]
    ev = info["events"][0]

    def lateral(t_min, t_max):
        out = []
        for t, st, ego in trace:
            if t_min <= t <= t_max and ev["vehicle"] in st:
                c, s = np.cos(ego[2]), np.sin(ego[2])
                d = np.array(st[ev["vehicle"]][:2]) - ego[:2]
                out.append(abs(-d[0] * s + d[1] * c))
        return out

    assert lateral(ev["time"], ev["time"] + 0.15)[0] > 2.2 and min(lateral(ev["time"], ev["time"] + 3.0)) < 1.0
    plan = {"cut-in": hard.CUT_IN, "sumo-cut-in": hard.SUMO_CUT_IN}[name]
    if plan.cut_in_decel > 0:  # and it brakes as it moves in
        speeds = _speeds_after(trace, ev, plan.duration)
        assert speeds[0] - min(speeds) > 0.6 * plan.cut_in_decel * plan.duration, speeds


def test_a_braking_cut_in_on_highway_env_slows_down():
    """highway-env carries ``cut_in_decel`` out through the driver's IDM target speed."""
    info, trace = _drive("cut-in", 1, plan=dataclasses.replace(hard.CUT_IN, cut_in_decel=3.0))
    assert info["events"], "a cut-in fired"
    speeds = _speeds_after(trace, info["events"][0], 2.5)
    assert speeds[0] - min(speeds) > 3.0, speeds


def test_same_seed_same_events():
    a, _ = _drive("sumo-braking", 2, steps=80)
    b, _ = _drive("sumo-braking", 2, steps=80)
    assert a["events"] == b["events"] and a["events"]
