"""Prediction modes and scenario backends, each declared once: the mode registry, its errors, a toy
mode added through it and served by the real Predictor, and the scenario classes' backends."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

import sim
from common import modes
from common.errors import InputError
from common.modes import MODEL_MODES, NAMES, SAMPLED_MODES, Mode, ModeSpec
from predictor import sampling
from predictor.api import MODES, Predictor, baseline_futures

REPO = Path(__file__).resolve().parents[1]
MLP_CKPT = REPO / "predictor" / "checkpoints" / "nuscenes-mlp.pt"
FAST = 0.9  # the toy mode's semantic level: the fast end of the controlled range


def history(speeds=(6.0, 11.0, 0.0), origin=(120.0, -40.0)) -> np.ndarray:
    """[A, 4, 2] agents driving along +x at ``speeds`` (2 Hz, oldest first)."""
    t = np.arange(-3, 1) * 0.5
    xy = np.zeros((len(speeds), 4, 2))
    xy[..., 0] = np.asarray(speeds)[:, None] * t
    return xy + np.asarray(origin)


@pytest.fixture(scope="module")
def mlp() -> Predictor:
    return Predictor.from_checkpoint(MLP_CKPT)


@pytest.fixture
def toy_modes():
    """Three modes added through the registry: a new latent draw, a reused draw, a new model-free draw."""

    def fast_levels(req: sampling.LatentRequest):
        z = req.prior_mode(1)  # [B, N, 1, nz]: one latent, the planner's single sample
        z[..., req.semantic_dims] = FAST
        return z

    def half_speed(filled, mask, k):
        cv = baseline_futures(filled, mask, Mode.CV, k)
        return filled[:, None, None, -1] + 0.5 * (cv - filled[:, None, None, -1])

    sampling.register_latent_draw("toy_fast_levels", fast_levels)
    sampling.register_futures("toy_half_speed", half_speed)
    added = [modes.register(ModeSpec("toy-fast", "toy_fast_levels", needs_model=True, sampled=False)),
             modes.register(ModeSpec("toy-mode", "prior_mode", needs_model=True, sampled=False)),
             modes.register(ModeSpec("toy-half", "toy_half_speed", needs_model=False, sampled=False))]
    yield added
    for m in added:
        modes.unregister(m.value)
    for d in ("toy_fast_levels", "toy_half_speed"):
        sampling.unregister_draw(d)


# ------------------------------------------------------------------------------ the registry

def test_the_built_in_modes_are_the_documented_table():
    table = {m.value: (m.needs_model, m.sampled, m.stochastic, m.needs_simulator, m.uses_levels, m.uses_beliefs)
             for m in Mode}
    assert table == {
        "controlled": (True, True, False, False, True, False),
        "random": (True, True, True, False, False, False),
        "inferred": (True, True, False, False, False, True),
        "mode": (True, False, False, False, False, False),
        "cv": (False, False, False, False, False, False),
        "static": (False, False, False, False, False, False),
        "oracle": (False, False, False, True, False, False),
    }
    assert [Mode.CONTROLLED, Mode.RANDOM, Mode.INFERRED, Mode.MODE, Mode.CV, Mode.STATIC, Mode.ORACLE] == list(Mode)
    assert tuple(NAMES) == tuple(m.value for m in Mode) and tuple(SAMPLED_MODES) == ("controlled", "random", "inferred")
    assert tuple(MODEL_MODES) == ("controlled", "random", "inferred", "mode")
    assert Mode.RANDOM.planner_k(7) == 7 and Mode.MODE.planner_k(7) == 1
    np.testing.assert_allclose(Mode.CONTROLLED.default_levels(5), np.linspace(0.1, 0.9, 5))
    np.testing.assert_allclose(Mode.INFERRED.belief_quantiles(1), [0.5])
    assert Mode.RANDOM.default_levels(3) is None and Mode.CONTROLLED.belief_quantiles(3) is None


def test_a_mode_is_its_name():
    m = Mode("cv")
    assert m is Mode.CV is modes.get("cv") is Mode.parse(Mode.CV) and m == "cv" and isinstance(m, str)
    assert m.value == "cv" and type(m.value) is str and f"{m}" == str(m) == "cv"
    assert json.dumps({m: Mode.RANDOM}) == '{"cv": "random"}'
    assert pickle.loads(pickle.dumps(Mode.INFERRED)) is Mode.INFERRED
    assert {"random": 1}[Mode.RANDOM] == 1 and "inferred" in SAMPLED_MODES and "cv" not in SAMPLED_MODES


@pytest.mark.parametrize("call", [
    lambda: Mode("nope"),
    lambda: Mode.parse("nope", "--modes"),
    lambda: modes.get("nope"),
    lambda: Mode(None),
    lambda: modes.unregister("nope"),
])
def test_an_unknown_mode_is_an_input_error(call):
    with pytest.raises(InputError, match="unknown mode .*nope|unknown mode None"):
        call()


def test_parse_names_where_the_mode_came_from():
    with pytest.raises(InputError, match=r"^--modes: unknown mode 'fast' \(choose from controlled, random, "):
        Mode.parse("fast", "--modes")


def test_unknown_modes_raise_at_the_predictor_and_the_wrapper(mlp):
    hist = history()
    for p in (mlp, Predictor.baseline()):
        with pytest.raises(InputError, match="^predict: unknown mode 'nope'"):
            p.predict(hist, "nope", 3)
    with pytest.raises(InputError, match="^baseline_futures: unknown mode 'nope'"):
        baseline_futures(hist, np.ones(hist.shape[:2], bool), "nope", 1)
    env = sim.make("highway", seed=0)
    try:
        with pytest.raises(InputError, match="^PredictionWrapper: unknown mode 'nope'"):
            sim.PredictionWrapper(env, mlp, mode="nope", k=1)
    finally:
        env.close()


def test_a_mode_whose_draw_the_predictor_lacks_is_refused_not_replaced(mlp):
    added = [modes.register(ModeSpec("toy-nodraw", "no_such_draw", needs_model=True, sampled=True)),
             modes.register(ModeSpec("toy-nofutures", "no_such_futures", needs_model=False, sampled=False))]
    try:
        with pytest.raises(InputError, match="mode 'toy-nodraw' draws 'no_such_draw', which is no latent draw"):
            mlp.predict(history(), "toy-nodraw", 3)
        with pytest.raises(InputError, match="mode 'toy-nofutures' draws 'no_such_futures', which is no model-free"):
            Predictor.baseline().predict(history(), "toy-nofutures", 1)
        # a model mode's draw is not a model-free one, nor the other way round
        assert sampling.latent_draw(Mode.RANDOM) and sampling.futures_draw(Mode.STATIC)
        with pytest.raises(InputError, match="no model-free draw"):
            sampling.futures_draw(Mode.RANDOM)
        with pytest.raises(InputError, match="no latent draw"):
            sampling.latent_draw(Mode.STATIC)
    finally:
        for m in added:
            modes.unregister(m.value)


@pytest.mark.parametrize("spec, error", [
    (dict(name="Fast", draw="levels", needs_model=True, sampled=True), "mode name: lower-case"),
    (dict(name="", draw="levels", needs_model=True, sampled=True), "mode name"),
    (dict(name="x", draw="", needs_model=True, sampled=True), "draw must name"),
    (dict(name="x", draw="levels", needs_model=False, sampled=True, levels=modes.grid_levels), "set needs_model"),
    (dict(name="x", draw="prior_draws", needs_model=True, sampled=False, stochastic=True), "set sampled"),
    (dict(name="x", draw="simulator", needs_model=False, sampled=False), "set needs_simulator"),
    (dict(name="x", draw="frozen", needs_model=False, sampled=False, needs_simulator=True), "a simulator mode"),
])
def test_a_bad_spec_is_refused(spec, error):
    with pytest.raises(InputError, match=error):
        ModeSpec(**spec)


def test_names_are_registered_once_and_built_ins_stay():
    with pytest.raises(InputError, match="'random' is already registered"):
        modes.register(ModeSpec("random", "prior_draws", needs_model=True, sampled=True, stochastic=True))
    with pytest.raises(InputError, match="'cv' is a built-in mode"):
        modes.unregister("cv")
    with pytest.raises(InputError, match="expected a ModeSpec"):
        modes.register("toy")
    with pytest.raises(InputError, match="'levels' is already defined"):
        sampling.register_latent_draw("levels", lambda req: None)
    with pytest.raises(InputError, match="'frozen' is built in"):
        sampling.unregister_draw("frozen")


# ------------------------------------------------------------------------------ a toy mode, end to end

def test_registered_modes_join_every_view_and_leave_it(toy_modes):
    fast, reused, half = toy_modes
    assert Mode("toy-fast") is fast and list(Mode)[-3:] == toy_modes and len(Mode) == 10
    assert "toy-fast" in NAMES and fast in MODEL_MODES and half not in MODEL_MODES and fast not in SAMPLED_MODES
    assert fast in MODES and half in MODES and Mode.ORACLE not in MODES  # what a predictor serves
    assert pickle.loads(pickle.dumps(fast)) is fast


def test_registered_modes_leave_no_trace():
    assert len(Mode) == 7 and "toy-fast" not in NAMES
    with pytest.raises(InputError, match="unknown mode 'toy-fast'"):
        Mode("toy-fast")


def test_a_toy_mode_is_served_by_the_predictor(mlp, toy_modes):
    hist = history()
    fast = mlp.predict(hist, "toy-fast", 3)
    assert fast.shape == (3, 3, 12, 2) and np.isfinite(fast).all()
    # one latent at the fast level, decoded once and repeated: the controlled prediction at that level
    np.testing.assert_allclose(fast, np.repeat(mlp.predict(hist, Mode.CONTROLLED, 1, levels=[FAST]), 3, axis=1),
                               atol=1e-6)
    slow = mlp.predict(hist, Mode.CONTROLLED, 1, levels=[0.1])[:, 0]
    assert (np.abs(fast[:, 0, -1, 0] - hist[:, -1, 0]) > np.abs(slow[:, -1, 0] - hist[:, -1, 0])).all()
    np.testing.assert_array_equal(mlp.predict(hist, "toy-mode", 2), mlp.predict(hist, Mode.MODE, 2))
    with pytest.raises(InputError, match="levels are only used by mode 'controlled', not 'toy-fast'"):
        mlp.predict(hist, "toy-fast", 1, levels=[0.5])


def test_a_toy_model_free_mode_is_served_without_a_checkpoint(toy_modes):
    hist = history()
    p = Predictor.baseline()
    half, cv = p.predict(hist, "toy-half", 2), p.predict(hist, Mode.CV, 2)
    np.testing.assert_allclose(half - hist[:, None, None, -1], 0.5 * (cv - hist[:, None, None, -1]))
    with pytest.raises(InputError, match="mode 'toy-fast' needs a checkpoint .*toy-half"):
        p.predict(hist, "toy-fast", 1)


# ------------------------------------------------------------------------------ backends

def test_every_scenario_class_declares_its_backend():
    from sim.highway_backend import HighwayEnvScenario
    from sim.sumo_backend import SumoScenario

    base = {"highway": HighwayEnvScenario, "sumo": SumoScenario}
    for name in sim.SCENARIOS:
        backend = sim.backend_of(name)
        assert backend in base and issubclass(sim.env_class(name), base[backend]), name
    assert sim.backend_of("merge-dense") == "highway" and sim.backend_of("sumo-braking") == "sumo"
    with pytest.raises(InputError, match="unknown scenario 'carla'"):
        sim.backend_of("carla")


@pytest.mark.parametrize("package", ["benchmarks", "common", "predictor", "planner", "sim"])
def test_no_backend_is_guessed_from_a_scenario_name(package):
    found = [f"{p.relative_to(REPO)}:{i}" for p in (REPO / package).rglob("*.py")
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if 'startswith("sumo' in line or "startswith('sumo" in line]
    assert not found
