"""Generated bad inputs for every entry point: each ends in the documented error or handling.

``Predictor.predict``, ``MPCPlanner.plan``, ``sim.make`` / ``env.step`` and the CLI get NaN,
inf, huge, empty, wrong-type, wrong-shape and out-of-range values, field by field. A case
passes when it raises ``InputError`` (one line), or — where the documentation says so —
returns with the documented handling. Anything else (another exception, a hang past the
timeout, a non-finite result presented as valid) fails. ``CASES`` counts them all.
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import sim
from common.errors import InputError
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig
from planner.testing import reference, straight_road

BAD_NUMBERS = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf, "huge": 1e300, "str": "3", "none": None,
               "list": [1.0, 2.0]}


def _bad_arrays(shape: tuple[int, ...]) -> dict[str, object]:
    good = np.ones(shape)
    out = {"empty": np.zeros((0,) + shape[1:]) if shape else np.zeros(0), "scalar": 1.0,
           "wrong-rank": np.ones(shape + (1,)), "strings": np.full(shape, "a"), "none": None}
    for name, v in (("nan", math.nan), ("inf", math.inf), ("huge", 1e300)):
        a = good.copy()
        a.flat[0] = v
        out[name] = a
    if len(shape):
        out["short"] = np.ones((max(shape[0] - 1, 0),) + shape[1:]) if shape[0] > 1 else np.ones((2,) + shape[1:])
    return out


# ------------------------------------------------------------------------------------------ predictor

def _predictor_cases():
    cases = []
    for field, shape in (("history", (3, 4, 2)), ("headings", (3, 4)), ("sizes", (3, 2)), ("levels", (3,))):
        for name, v in _bad_arrays(shape).items():
            cases.append((f"{field}={name}", field, v))
    for name, v in {**BAD_NUMBERS, "zero": 0, "neg": -2, "float": 2.5, "bool": True}.items():
        cases.append((f"k={name}", "k", v))
    for name, v in {"unknown": "psychic", "none": None, "number": 3}.items():
        cases.append((f"mode={name}", "mode", v))
    return cases


PREDICTOR_CASES = _predictor_cases()


@pytest.fixture(scope="module")
def predictor():
    from predictor.api import Predictor

    return Predictor.from_checkpoint(Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / "sim-mlp.pt")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", PREDICTOR_CASES, ids=[c[0] for c in PREDICTOR_CASES])
def test_predictor_predict(predictor, case):
    _, field, value = case
    t = np.arange(-3, 1)[None, :, None] * [10.0, 0.0]
    args = {"history": np.array([[0.0, 0.0], [20.0, 4.0], [40.0, 0.0]])[:, None] + t, "mode": "controlled", "k": 3,
            "headings": np.zeros((3, 4)), "sizes": np.tile([4.5, 1.9], (3, 1)), "levels": [0.1, 0.5, 0.9]}
    args[field] = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the documented per-agent warning
        try:
            out = predictor.predict(**args)
        except InputError as exc:
            assert "\n" not in str(exc)
            return
    # documented handling: a per-agent bad value (NaN, inf, huge) gives that agent NaN, the others finite
    assert out.shape[0] == 3 and out.shape[2:] == (12, 2), case[0]
    finite = np.isfinite(out).all(axis=(1, 2, 3))
    assert finite.sum() >= 2 or field == "history", case[0]
    assert (np.isnan(out[~finite])).all()


# ------------------------------------------------------------------------------------------ planner

def _planner_inputs():
    lanes = straight_road(3)
    ego = EgoState(0.0, 4.0, 0.0, 20.0)
    ref = reference(lanes, ego_lane=1)
    obs = Obstacles(np.tile(np.array([30.0, 4.0]), (2, 1, 12, 1)) + np.arange(12)[None, None, :, None] * [5.0, 0.0],
                    np.array([[4.5, 1.9], [4.5, 1.9]]))
    return ego, ref, obs


def _planner_cases():
    cases = []
    for field in ("x", "y", "yaw", "speed"):
        for name, v in BAD_NUMBERS.items():
            cases.append((f"ego.{field}={name}", "ego", field, v))
    for field, shape in (("lanes", (3, 130, 2)), ("widths", (3,)), ("lane_mask", (3,))):
        for name, v in _bad_arrays(shape).items():
            cases.append((f"ref.{field}={name}", "ref", field, v))
    for field in ("ego_lane", "desired_speed", "speed_limit"):
        for name, v in {**BAD_NUMBERS, "neg": -1, "out": 7}.items():
            cases.append((f"ref.{field}={name}", "ref", field, v))
    for field, shape in (("centers", (2, 1, 12, 2)), ("sizes", (2, 2)), ("headings", (2, 1, 12))):
        for name, v in _bad_arrays(shape).items():
            cases.append((f"obs.{field}={name}", "obs", field, v))
    for name, v in {**BAD_NUMBERS, "zero": 0.0, "neg": -0.5}.items():
        cases.append((f"obs.dt={name}", "obs", "dt", v))
    return cases


PLANNER_CASES = _planner_cases()


@pytest.fixture(scope="module")
def planner():
    return MPCPlanner(PlannerConfig(samples=1, max_obstacles=2))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", PLANNER_CASES, ids=[c[0] for c in PLANNER_CASES])
def test_planner_plan(planner, case):
    _, target, field, value = case
    ego, ref, obs = _planner_inputs()
    setattr({"ego": ego, "ref": ref, "obs": obs}[target], field, value)
    planner.reset()
    try:
        plan = planner.plan(ego, ref, obs)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    # documented handling: a valid input (e.g. headings=None means "from the motion") gives a finite plan
    assert np.isfinite(plan.controls).all() and np.isfinite(plan.states).all(), case[0]


# ------------------------------------------------------------------------------------------ sim

SIM_OPTION_CASES = [(f"{opt}={name}", opt, v) for opt in ("density", "duration", "ego_speed", "n_lanes",
                                                         "max_vehicles", "warmup", "mix")
                    for name, v in {**BAD_NUMBERS, "neg": -1.0, "zero": 0}.items()]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", SIM_OPTION_CASES, ids=[c[0] for c in SIM_OPTION_CASES])
def test_sim_make_options(case):
    _, opt, value = case
    for name in ("highway", "sumo-highway"):
        try:
            env = sim.make(name, seed=0, **{opt: value})
        except InputError as exc:
            assert "\n" not in str(exc)
            continue
        # documented: a valid value (warmup=0, ego_speed=0, mix=None) builds the env
        assert (opt, value) in {("warmup", 0), ("ego_speed", 0), ("ego_speed", None), ("mix", None), ("mix", 0)}, case[0]
        env.close()


ACTION_CASES = [("nan", [math.nan, 0.0]), ("inf", [0.0, math.inf]), ("short", [1.0]), ("long", [1.0, 2.0, 3.0]),
                ("str", "go"), ("none", None), ("empty", []), ("nested", [[1.0, 2.0]]), ("huge", [1e300, -1e300])]


@pytest.fixture(scope="module", params=["highway", "sumo-highway"])
def env(request):
    e = sim.make(request.param, seed=0, duration=5.0)
    e.reset()
    yield e
    e.close()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", ACTION_CASES, ids=[c[0] for c in ACTION_CASES])
def test_env_step_actions(env, case):
    name, action = case
    try:
        obs, *_ = env.step(action)
    except InputError:
        return
    assert name in ("huge", "nested") and np.isfinite(obs["ego"]).all()  # finite: clipped to the action space


# ------------------------------------------------------------------------------------------ CLI

CLI_CASES = [
    ["bench", "--episodes", "0"], ["bench", "--episodes", "x"], ["bench", "--k", "0"], ["bench", "--k", "2.7"],
    ["bench", "--k", ""], ["bench", "--modes", ""], ["bench", "--modes", "psychic"], ["bench", "--scenarios", "mars"],
    ["bench", "--duration", "nan"], ["bench", "--duration", "-1"], ["bench", "--duration", "inf"],
    ["bench", "--sim-option", "density=nan"], ["bench", "--sim-option", "density=0"],
    ["bench", "--sim-option", "foo=1"], ["bench", "--sim-option", "novalue"],
    ["bench", "--planner-option", "horizon=0"], ["bench", "--planner-option", "margin=NaN"],
    ["bench", "--planner-option", "bogus=1"], ["bench", "--predict-agents", "0"], ["bench", "--max-steps", "-3"],
    ["bench", "--checkpoint", "/nonexistent.pt"], ["bench", "--agent", "nomodule"], ["bench", "--workers", "-1"],
    ["demo", "--scenario", "mars", "--mode", "cv", "--out", "x.gif"],
    ["demo", "--scenario", "highway", "--mode", "psychic", "--out", "x.gif"],
    ["evaluate", "--checkpoint", "/nonexistent.pt", "--data", "/nonexistent", "--out", "r.json"],
    ["train", "--data", "/nonexistent", "--out", "runs/x", "--epochs", "-1"],
    ["data", "stats", "--data", "/nonexistent"], ["nosuchcommand"],
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("argv", CLI_CASES, ids=[" ".join(a) for a in CLI_CASES])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, argv):
    argv = [a if a != "x.gif" else str(tmp_path / "x.gif") for a in argv]
    if argv[0] == "bench":
        argv += ["--out", str(tmp_path / "out"), "--no-progress"]
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", *argv], capture_output=True, text=True,
                          timeout=110, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-800:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and "Warning" not in ln and "warn" not in ln]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-800:]
    assert not (tmp_path / "out" / "episodes.jsonl").exists()  # nothing started


CASES = len(PREDICTOR_CASES) + len(PLANNER_CASES) + 2 * len(SIM_OPTION_CASES) + 2 * len(ACTION_CASES) + len(CLI_CASES)
