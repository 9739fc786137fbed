"""Backend-neutral pieces: geometry, styles, history buffer, PredictionWrapper, registration."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sim
from common.geometry import rect_overlap
from common.kinematics import euler_step
from sim.geometry import Lane, time_to_collision, to_ego_frame
from sim.observation import History, others_observation
from sim.styles import StylePopulation, driver_params, parse_style, style_label


def test_rectangle_overlap_catches_side_by_side_and_rotation():
    ego = np.array([0.0, 0.0, 0.0, 5.0, 2.0])
    others = np.array([
        [0.0, 1.9, 0.0, 5.0, 2.0],  # side by side, 0.1 m overlap
        [0.0, 2.1, 0.0, 5.0, 2.0],  # side by side, 0.1 m apart
        [4.9, 0.0, 0.0, 5.0, 2.0],  # nose to tail, touching
        [3.8, 3.8, np.pi / 4, 5.0, 2.0],  # rotated, clear: only the other's axis separates them
    ])
    np.testing.assert_array_equal(rect_overlap(ego, others), [True, False, True, False])


def test_ttc_follows_closing_speed_in_the_corridor_only():
    ego = np.array([0.0, 0.0, 0.0, 20.0, 5.0, 2.0])
    ahead = np.array([[25.0, 0.0, 0.0, 10.0, 5.0, 2.0]])  # gap 20 m, closing 10 m/s
    beside = np.array([[25.0, 3.6, 0.0, 0.0, 5.0, 2.0]])
    assert time_to_collision(ego, ahead) == pytest.approx(2.0)
    assert time_to_collision(ego, beside) == np.inf


def test_lane_projection_sampling_and_ego_step():
    lane = Lane(np.array([[0.0, 0.0], [100.0, 0.0]]), 3.5, 30.0)
    s, lat, heading = lane.project(np.array([40.0, 1.0]))
    assert (s, lat, heading) == pytest.approx((40.0, 1.0, 0.0))
    np.testing.assert_allclose(lane.sample(np.array([-10.0, 50.0, 110.0])), [[-10, 0], [50, 0], [110, 0]])
    state = np.array([0.0, 0.0, 0.0, 10.0])
    for _ in range(10):
        state = euler_step(state, 1.0, 0.1, 5.0, 0.1)  # the SUMO ego's step
    assert state[3] == pytest.approx(11.0) and state[2] > 0 and state[1] > 0  # positive steer turns left
    assert euler_step(np.array([0, 0, 0, 0.1]), -6.0, 0.0, 5.0, 0.1)[3] == 0.0  # no reversing
    ego = np.array([10.0, 5.0, np.pi / 2])  # facing +y: a point 3 m up is 3 m ahead, one at -x is to the left
    np.testing.assert_allclose(to_ego_frame(ego, np.array([[10.0, 8.0], [7.0, 5.0]])), [[3, 0], [0, 3]], atol=1e-12)


def test_styles_are_monotone_and_labelled():
    cons, aggr = driver_params(0.0), driver_params(1.0)
    assert aggr.time_headway < cons.time_headway and aggr.min_gap < cons.min_gap
    assert aggr.speed_factor > cons.speed_factor and aggr.max_accel > cons.max_accel
    assert aggr.politeness < cons.politeness and aggr.assertiveness > cons.assertiveness
    assert [style_label(parse_style(x)) for x in ("conservative", "normal", "aggressive")] == [
        "conservative", "normal", "aggressive"]
    draws = [StylePopulation({"aggressive": 1.0}, 0).draw() for _ in range(5)]
    assert all(2 / 3 <= a <= 1 for a in draws)
    a, b = StylePopulation(None, 3), StylePopulation(None, 3)
    assert [a.draw() for _ in range(10)] == [b.draw() for _ in range(10)]
    with pytest.raises(sim.InputError):
        parse_style(1.5)


def test_history_reads_frames_half_a_second_apart():
    h = History()
    for t in range(20):  # 10 Hz, one vehicle moving 1 m per step
        h.push(np.array([7]), np.array([[float(t), 0.0, 0.0, 10.0, 4.0, 2.0]]))
    obs = others_observation(np.zeros(6), h, 4)
    assert obs["others_id"].tolist() == [7, -1, -1, -1]
    np.testing.assert_allclose(obs["others_hist"][0, :, 0], [4.0, 9.0, 14.0, 19.0])
    assert obs["others_mask"][0].tolist() == [1, 1, 1, 1] and obs["others_mask"][1:].sum() == 0


def test_all_scenarios_registered():
    assert set(sim.DEFAULT_SCENARIOS) == {"highway", "merge", "intersection", "sumo-highway", "sumo-merge",
                                          "sumo-intersection"}
    assert set(sim.SCENARIOS) == set(sim.DEFAULT_SCENARIOS) | set(sim.HARD_SCENARIOS) and len(sim.HARD_SCENARIOS) == 5
    for gym_id in sim.GYM_IDS.values():
        assert gym_id in gym.registry


def test_prediction_wrapper_adds_futures():
    api = pytest.importorskip("predictor.api")
    env = sim.PredictionWrapper(sim.make("highway", seed=0), api.Predictor.baseline(), mode="cv", k=1)
    obs, info = env.reset()
    n = int((obs["others_id"] >= 0).sum())
    assert info["futures"].shape == (n, 1, 12, 2)
    np.testing.assert_array_equal(info["futures_ids"], obs["others_id"][:n])
    obs, _, _, _, info = env.step(np.zeros(2, np.float32))
    row = 0  # constant velocity: the first future point is ~0.5 s * speed ahead of the last position
    moved = np.linalg.norm(info["futures"][row, 0, 0] - obs["others_hist"][row, -1])
    assert moved == pytest.approx(0.5 * obs["others_speed"][row, -1], rel=0.2, abs=0.5)
    env.close()


class _Recorder:
    """A duck-typed predictor that remembers what it was asked."""

    def __init__(self):
        self.calls = []

    def predict(self, history, mode, k, headings=None, sizes=None, **kwargs):
        self.calls.append({"mode": mode, "k": k, **kwargs})
        return np.zeros((len(history), k, 12, 2), np.float32)


@pytest.mark.parametrize("k, levels", [(1, [0.5]), (3, [0.1, 0.5, 0.9])])
def test_prediction_wrapper_reports_the_levels_it_passes(k, levels):
    rec = _Recorder()
    env = sim.PredictionWrapper(sim.make("highway", seed=0), rec, mode="controlled", k=k)
    _, info = env.reset()
    np.testing.assert_allclose(info["latent_levels"], levels)
    np.testing.assert_allclose(rec.calls[-1]["levels"], levels)  # the predictor gets the same levels
    assert info["prediction_mode"] == "controlled" and info["futures"].shape[1:] == (k, 12, 2)
    env.close()
    rec = _Recorder()
    env = sim.PredictionWrapper(sim.make("highway", seed=0), rec, mode="random", k=k)
    _, info = env.reset()
    assert "latent_levels" not in info and "levels" not in rec.calls[-1]
    env.close()


def test_prediction_wrapper_rejects_an_unknown_mode():
    with pytest.raises(sim.InputError, match="unknown mode 'sharp'"):
        sim.PredictionWrapper(sim.make("highway", seed=0), _Recorder(), mode="sharp")


def test_wrapper_and_predictor_agree_on_the_levels_for_every_k():
    from pathlib import Path

    from predictor.api import Predictor

    p = Predictor.from_checkpoint(Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / "sim-mlp.pt")
    t = np.arange(-3, 1)[:, None] * [10.0, 0.0]
    hist = np.stack([t, t + [30.0, 4.0]])
    for k in range(1, 10):
        env = sim.PredictionWrapper(sim.make("highway", seed=0), p, mode="controlled", k=k)
        _, info = env.reset()
        env.close()
        levels = info["latent_levels"]
        assert levels.shape == (k,)
        # the predictor's own default (levels=None) is the same set of levels
        np.testing.assert_array_equal(p.predict(hist, "controlled", k), p.predict(hist, "controlled", k, levels=levels))
