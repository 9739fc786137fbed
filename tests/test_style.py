"""Each driver's style inferred online (predictor.style), the inferred mode, and the road map in the loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr

import sim
from common.errors import InputError
from common.modes import Mode
from common.raster import lane_map
from predictor.api import Predictor
from predictor.style import WINDOW, StyleEstimator

CKPT = Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / "sim-prefcvae.pt"


@pytest.fixture(scope="module")
def predictor():
    return Predictor.from_checkpoint(CKPT)


def _straight_pasts(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n vehicles 60 m apart (each its own window), driving +x at 15-30 m/s: pasts [n, 4, 2] and speeds."""
    speed = rng.uniform(15.0, 30.0, n)
    t = np.arange(-3, 1) * 0.5
    past = np.zeros((n, 4, 2))
    past[:, :, 0] = 60.0 * np.arange(n)[:, None] + speed[:, None] * t
    past[:, :, 1] = 4.0 * (np.arange(n) % 3)[:, None]
    return past, speed


def test_the_estimator_recovers_the_level_tracks_were_decoded_at(predictor):
    rng = np.random.default_rng(0)
    past, _ = _straight_pasts(14, rng)
    truth = rng.uniform(0.1, 0.9, len(past))
    fut = predictor.predict(past, Mode.CONTROLLED, 1, levels=truth[:, None])[:, 0]  # [A, 12, 2]
    track = np.concatenate([past, fut], 1)  # [A, 16, 2]
    step = np.diff(track, axis=1)
    yaw = np.arctan2(step[..., 1], step[..., 0])
    yaw = np.concatenate([yaw[:, :1], yaw], 1)
    est = StyleEstimator(predictor)
    ids = np.arange(100, 100 + len(past))
    for f in range(WINDOW):
        assert np.isnan(est.levels(ids)).all() or f == WINDOW - 1  # no belief before a whole window
        est.observe(0.5 * f, ids, track[:, f], yaw[:, f])
    level = est.levels(ids)
    assert np.isfinite(level).all()
    assert spearmanr(truth, level).statistic >= 0.9
    b = est.beliefs(ids)
    assert (b > 0).all() and np.allclose(b[:, 0] / b.sum(1), level, atol=1e-6)


def _cruise(speeds: np.ndarray) -> np.ndarray:
    """Tracks [A, 16, 2] of vehicles 60 m apart holding the given speeds along +x for a whole window."""
    t = 0.5 * np.arange(WINDOW)
    track = np.zeros((len(speeds), WINDOW, 2))
    track[:, :, 0] = 60.0 * np.arange(len(speeds))[:, None] + speeds[:, None] * t
    track[:, :, 1] = 4.0 * (np.arange(len(speeds)) % 3)[:, None]
    return track


@pytest.mark.parametrize("reference_speed", [None, 20.0])
def test_the_reference_reading_ranks_cruising_drivers_by_speed(predictor, reference_speed):
    """Drivers holding their speeds do about what their own pasts predict, so the default (own-past) levels
    barely separate them; read against one common past (the traffic's median speed, or a given road speed)
    they are ranked by how fast they go, over the whole latent."""
    speeds = np.linspace(10.0, 18.0, 9)  # within the latent's reach of the reference (it saturates ~3 m/s above)
    track = _cruise(speeds)
    ids = np.arange(len(speeds))
    own = StyleEstimator(predictor)
    ref = StyleEstimator(predictor, reading="reference", reference_speed=reference_speed)
    for f in range(WINDOW):
        for est in (own, ref):
            est.observe(0.5 * f, ids, track[:, f], np.zeros(len(ids)))
    assert reference_speed is not None or ref.traffic_speed() == pytest.approx(np.median(speeds))
    assert spearmanr(speeds, ref.levels(ids)).statistic >= 0.9
    assert np.ptp(ref.levels(ids)) > 0.6 and np.ptp(ref.levels(ids)) > 2 * np.ptp(own.levels(ids))
    with pytest.raises(ValueError, match="reading must be one of own, reference"):
        StyleEstimator(predictor, reading="absolute")
    with pytest.raises(ValueError, match="reference_speed must be a speed > 0"):
        StyleEstimator(predictor, reading="reference", reference_speed=0.0)


def test_posterior_checks_its_inputs(predictor):
    past, _ = _straight_pasts(2, np.random.default_rng(3))
    with pytest.raises(InputError, match=r"future must be \[2, 12, 2\]"):
        predictor.posterior(past, np.zeros((2, 11, 2)))
    with pytest.raises(InputError, match="needs a checkpoint"):
        Predictor.baseline().posterior(past, np.zeros((2, 12, 2)))
    fut = predictor.predict(past, Mode.MODE, 1)[:, 0]
    past[1, -1] = np.nan  # not seen now: no posterior
    a, b = predictor.posterior(past, fut)
    assert a.shape == (2, predictor.nz) and np.isfinite(a[0]).all() and np.isnan(a[1]).all()


def test_the_clock_takes_frames_at_2_hz_and_a_gap_restarts_a_track(predictor):
    est = StyleEstimator(predictor)
    for i in range(10):  # 10 Hz calls for 0.9 s: frames at 0.0 and 0.5 only
        est.observe(0.1 * i, [7], [[float(i), 0.0]], [0.0])
    assert est.frame == 1 and len(est.tracks[7].xy) == 2
    est.observe(1.5, [7], [[20.0, 0.0]], [0.0])  # 1.0 s later: one frame missed
    assert est.frame == 3 and len(est.tracks[7].xy) == 1
    with pytest.raises(ValueError, match="smoothing"):
        StyleEstimator(predictor, smoothing=1.0)
    with pytest.raises(ValueError, match="model"):
        StyleEstimator(Predictor.baseline())


def test_inferred_mode_places_samples_at_the_beliefs_quantiles(predictor):
    rng = np.random.default_rng(1)
    past, _ = _straight_pasts(3, rng)
    # a belief concentrated at 0.3 gives the controlled future at 0.3
    sharp = np.array([[3e4, 7e4]] * 3)
    np.testing.assert_allclose(predictor.predict(past, Mode.INFERRED, 1, beliefs=sharp),
                               predictor.predict(past, Mode.CONTROLLED, 1, levels=[0.3]), atol=2e-3)
    # no belief (NaN rows, or none at all): the prior's quantiles
    none = predictor.predict(past, Mode.INFERRED, 5)
    np.testing.assert_array_equal(none, predictor.predict(past, Mode.INFERRED, 5, beliefs=np.full((3, 2), np.nan)))
    # a wider belief fans the futures wider
    wide = predictor.predict(past, Mode.INFERRED, 5, beliefs=np.array([[2.0, 2.0]] * 3))
    narrow = predictor.predict(past, Mode.INFERRED, 5, beliefs=np.array([[40.0, 40.0]] * 3))

    def fan(f):
        return np.linalg.norm(f[:, -1, -1] - f[:, 0, -1], axis=-1)

    assert (fan(wide) > fan(narrow) + 1.0).all()
    for beliefs, message in ((np.ones((2, 2)), r"\[3, 2\]"), (-np.ones((3, 2)), "> 0"),
                             (np.array([[1.0, np.nan]] * 3), "> 0")):
        with pytest.raises(InputError, match=message):
            predictor.predict(past, Mode.INFERRED, 1, beliefs=beliefs)
    with pytest.raises(InputError, match="only used by mode 'inferred'"):
        predictor.predict(past, Mode.CONTROLLED, 1, beliefs=sharp)


def test_the_map_reaches_the_model(predictor):
    x = np.arange(-50.0, 250.0, 5.0)
    lanes = [np.stack([x, np.full_like(x, y)], 1) for y in (0.0, 4.0, 8.0)]
    raster = lane_map(lanes, [4.0] * 3, (-80.0, -30.0), (280.0, 40.0))
    lay = raster.layers
    row, col = int(round((100.0 + 80.0) * 3)), int(round((4.0 + 30.0) * 3))
    assert lay[0, row, col] == 255 and lay[0, row, int(round((30.0 + 30.0) * 3))] == 0  # on the road / off it
    past, _ = _straight_pasts(3, np.random.default_rng(2))
    with_map = predictor.predict(past, Mode.CONTROLLED, 3, map=raster)
    assert np.abs(with_map - predictor.predict(past, Mode.CONTROLLED, 3)).max() > 0.05
    np.testing.assert_array_equal(with_map, predictor.predict(past, Mode.CONTROLLED, 3, map=raster))
    with pytest.raises(InputError, match="MapRaster"):
        predictor.predict(past, Mode.CONTROLLED, 3, map=lay)


def test_the_observation_map_is_drawn_like_the_recorder_draws_a_scene():
    from sim.observation import observation_map
    from sim.record import rasterise

    env = sim.make("highway", seed=0)
    obs, _ = env.reset()
    base = env.unwrapped
    raster = observation_map(obs)
    lo = np.array([raster.x_min, raster.y_min])
    hi = lo + (np.array(raster.layers.shape[1:]) - 1) / raster.ppm
    full = np.asarray(rasterise(base.lanes, lo, hi))  # RGB-read: lane divider, road divider, drivable
    lanes = obs["lanes"][obs["lane_mask"] > 0]
    env.close()
    assert full.shape[:2] == raster.layers.shape[1:]
    # inside the observed stretch (away from its sampled ends) the two drivable areas agree pixel for pixel
    rows = slice(int((lanes[..., 0].min() + 10 - lo[0]) * raster.ppm), int((lanes[..., 0].max() - 10 - lo[0]) * raster.ppm))
    mine, theirs = raster.layers[0, rows] > 0, full[rows, :, 2] > 0
    assert (mine == theirs).mean() > 0.99 and mine.mean() > 0.1


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["highway", "sumo-highway"])
def test_inferred_mode_end_to_end(scenario):
    from benchmarks.engine.episode import EpisodeSpec, run_episode
    from benchmarks.engine.mpc_agent import AgentCaches

    spec = EpisodeSpec(scenario=scenario, mode=Mode.INFERRED.value, k=3, episode=0, seed=4, checkpoint=str(CKPT),
                       max_steps=95, sim_options={"duration": 10.0})
    caches = AgentCaches()
    seen = {}

    def observer(step, obs, info, action, agent):
        seen["beliefs"] = len(agent.style.belief)

    row = run_episode(spec.to_dict(), caches, observers=[observer])
    assert row["status"] == "ok" and row["steps"] == 95 and row["mode"] == Mode.INFERRED.value
    assert seen["beliefs"] >= 1  # vehicles seen for a whole window got a belief, and the predictions used it


def test_evaluate_on_recorded_traffic_reports_the_style_spearman(tmp_path, capsys):
    import json

    from benchmarks.cli import main as cli

    data = tmp_path / "sim"
    for backend, scenario, seed in (("highway", "highway", 10), ("sumo", "sumo-highway", 20)):
        assert cli(["data", backend, "--episodes", "1", "--scenarios", scenario,
                    "--out", str(data), "--duration", "14", "--seed", str(seed), "--split", "0", "1", "0"]) == 0
    out = tmp_path / "r.json"
    ckpt = CKPT.with_name("sim-mlp.pt")
    assert cli(["evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--split", "val", "--out", str(out),
                "--quiet", "--plots", str(tmp_path / "plots")]) == 0
    style = json.loads(out.read_text())["style"]
    assert style["n_scenes"] == 2 and style["n_vehicles"] >= 5 and style["n_windows"] > 0
    assert {p[2] for p in style["points"]} == {"highway", "sumo"}
    assert all(0.0 <= p[0] <= 1.0 and 0.0 <= p[1] <= 1.0 for p in style["points"])
    assert -1.0 <= style["style_spearman"] <= 1.0
    for mode in (Mode.INFERRED.value, Mode.MODE.value):
        assert 0.0 < style["accuracy"][mode]["minADE_1"] <= style["accuracy"][mode]["minFDE_1"]
    assert (tmp_path / "plots" / "style_calibration.png").stat().st_size > 10_000
    # the sidecars carry the road's speed, which the reference reading is read against
    sides = {p: json.loads(p.read_text()) for p in (data / "styles").glob("*.json")}
    assert {s["scenario"]: s["road_speed"] for s in sides.values()} == {"highway": 25.0, "sumo-highway": 33.33}
    assert -1.0 <= style["reference_spearman"]["all"] <= 1.0 and all(0.0 <= p[4] <= 1.0 for p in style["points"])
    side = next(p for p, s in sides.items() if s["scenario"] == "sumo-highway")
    side.write_text(json.dumps({**sides[side], "road_speed": -3.0}))
    assert cli(["evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--split", "val", "--out", str(out),
                "--quiet"]) == 2
    assert f"{side}: road_speed must be a speed > 0 (m/s), got -3.0" in capsys.readouterr().err


def test_the_traffic_benchmark_checks_its_input_and_bootstraps_its_intervals(capsys):
    from benchmarks.research.style_traffic import bootstrap_rho, main

    x = np.arange(20.0)
    assert bootstrap_rho(x, 2 * x + 1) == pytest.approx((1.0, 1.0, 1.0))
    rho, lo, hi = bootstrap_rho(x, np.random.default_rng(0).permutation(x))
    assert lo < rho < hi and hi - lo > 0.3
    assert all(np.isnan(bootstrap_rho([1.0, 2.0], [1.0, np.nan])))
    assert main(["--densities", "1,0"]) == 2
    assert main(["--backends", "carla"]) == 2
    assert main(["--densities", "dense"]) == 2
    err = capsys.readouterr().err
    assert "--densities: every density must be > 0, got 1,0" in err and "--backends: unknown carla" in err
