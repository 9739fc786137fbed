"""A collision is a real overlap of the boxes, on both backends; the simulators' own claims are only reported.
Bad options and actions are refused before they can do harm."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim
from benchmarks.engine.episode import EpisodeSpec, episode_seed, run_episode
from common.errors import InputError
from common.geometry import rect_overlap


def test_sumo_phantom_partner_far_behind_is_not_a_collision():
    # SUMO's collision list paired the ego of this episode with a vehicle >= 13 m away from 1.1 s on
    # (it counted as a collision in every mode, whatever the ego did). The cause: SUMO's copy
    # of the ego waited for its own insertion checks and entered at its nominal start, tens of metres
    # from ours; now it enters where ours is, and only box overlaps count anyway
    spec = EpisodeSpec(scenario="sumo-merge", mode="cv", k=1, episode=3, seed=episode_seed(0, "sumo-merge", 3),
                       sim_options={"duration": 5.0})
    row = run_episode(spec.to_dict())
    assert row["collision"] is False and row["min_distance_m"] > 5.0


def _ego_box(env):
    e = env.unwrapped._ego()
    return e, e[[0, 1, 2, 4, 5]]


@pytest.mark.parametrize("name", ["highway", "sumo-highway"])
def test_claims_without_overlap_are_ignored_and_overlaps_count(name):
    env = sim.make(name, seed=2, duration=5.0)
    env.reset()
    base = env.unwrapped
    ego, box = _ego_box(env)
    ids, states = base._traffic()
    far = np.linalg.norm(states[:, :2] - ego[:2], axis=1) > 20.0
    assert base._collision(ego, ids[far], states[far]) is None
    # the simulator's word alone: highway-env's crashed flag, SUMO's collision list
    if name == "highway":
        base.ego_vehicle.hit = True
    else:
        base._ego_colliders = [int(ids[far][0])]
    assert base.reported_collision() is not None
    assert base._collision(ego, ids[far], states[far]) is None
    # a constructed true overlap: another car half a length ahead, half a width to the side
    other = np.array([[ego[0] + 2.0 * math.cos(ego[2]) - 0.8 * math.sin(ego[2]),
                       ego[1] + 2.0 * math.sin(ego[2]) + 0.8 * math.cos(ego[2]), ego[2] + 0.2, 20.0, 4.5, 1.9]])
    assert rect_overlap(box, other[:, [0, 1, 2, 4, 5]])[0]
    assert base._collision(ego, np.array([99]), other) == 99
    env.close()


def test_highway_road_object_is_hit_by_geometry():
    env = sim.make("merge", seed=0)
    env.reset()
    base = env.unwrapped
    obstacle = base.road.objects[0]
    base.ego_vehicle.position = np.array(obstacle.position, float) - [1.0, 0.0]
    base.ego_vehicle.heading = 0.0
    ego = base._ego()
    assert base._collision(ego, np.zeros(0, np.int64), np.zeros((0, 6))) == -1
    env.close()


@pytest.mark.parametrize("options, message", [
    ({"density": 0}, "option density: must be > 0"),
    ({"density": math.nan}, "option density: must be finite"),
    ({"density": "abc"}, "option density: expected a number"),
    ({"foo": 1}, "unknown option"),
    ({"mix": "bogus"}, "option mix"),
    ({"mix": {"aggressive": math.nan}}, "option mix"),
    ({"n_lanes": 0}, "option n_lanes: must be an integer in \\[1, 16\\]"),
    ({"ego_speed": -1.0}, "option ego_speed: must be >= 0"),
    ({"duration": -1.0}, "option duration: must be > 0"),
    ({"duration": math.nan}, "option duration: must be finite"),
    ({"accel_range": (3.0, -6.0)}, "accel_range"),
])
@pytest.mark.parametrize("name", ["highway", "sumo-merge"])
def test_bad_options_are_refused_before_anything_is_built(name, options, message):
    with pytest.raises(InputError, match=message):
        sim.check_options(name, **options)
    with pytest.raises(InputError, match=message):
        sim.make(name, **options)


@pytest.mark.parametrize("action", [[math.nan, 0.0], [0.0, math.inf], [1.0], "fast"])
def test_a_non_finite_or_malformed_action_is_refused(action):
    env = sim.make("highway", seed=0, duration=2.0)
    env.reset()
    before = env.unwrapped._ego().copy()
    with pytest.raises(InputError, match="action"):
        env.step(action)
    assert np.array_equal(env.unwrapped._ego(), before)  # nothing moved
    obs, *_ = env.step([100.0, -5.0])  # finite: clipped to the action space
    assert np.isfinite(obs["ego"]).all()
    env.close()
