"""`prefcvae bench` / `prefcvae demo`: bad input is one line and exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from benchmarks.cli import main


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--scenarios", "highway,autobahn"], "unknown scenario 'autobahn'"),
    (["bench", "--modes", "controlled,psychic"], "unknown mode 'psychic'"),
    (["bench", "--k", "0"], "--k"),
    (["bench", "--k", "five"], "--k"),
    (["bench", "--episodes", "0"], "--episodes"),
    (["bench", "--sim-option", "density"], "KEY=VALUE"),
    (["bench", "--checkpoint", "/nonexistent/model.pt"], "file not found"),
    (["demo", "--scenario", "autobahn", "--mode", "cv", "--out", "x.gif"], "unknown scenario"),
    (["demo", "--scenario", "highway", "--mode", "psychic", "--out", "x.gif"], "unknown mode"),
])
def test_bad_input_exits_2(argv, needle, tmp_path, capsys):
    if argv[0] == "bench":
        argv = argv + ["--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out" / "episodes.jsonl").exists()


def test_console_exit_code_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "bench", "--scenarios", "nope",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown scenario 'nope'" in proc.stderr


def test_the_map_flag_is_in_the_fingerprint_of_learned_modes_only():
    from benchmarks.engine.episode import EpisodeSpec
    from benchmarks.engine.runs import spec_hash
    from common.modes import Mode

    def spec(mode, use_map):
        return EpisodeSpec(scenario="highway", mode=mode.value, k=5, episode=0, seed=1, use_map=use_map)

    assert spec_hash(spec(Mode.CONTROLLED, True)) != spec_hash(spec(Mode.CONTROLLED, False))
    assert spec_hash(spec(Mode.CV, True)) == spec_hash(spec(Mode.CV, False))  # nothing reads it


@pytest.mark.parametrize("scenario, owner, attr", [("highway", "planner", "PLANNER_REVISION"),
                                                   ("sumo-cut-in", "scenario", "revision")])
def test_episode_fingerprints_name_the_revisions(monkeypatch, scenario, owner, attr):
    """A resumed run never mixes two planners' episodes, or two versions of a scenario's: the fingerprint
    changes with planner.types.REVISION and with the scenario class's revision (revision 1 leaves it out,
    so runs from before revisions were counted keep their hashes)."""
    import sim
    from benchmarks.engine import runs as closed_loop
    from benchmarks.engine.episode import EpisodeSpec
    from common.modes import Mode

    target = closed_loop if owner == "planner" else sim.env_class(scenario)
    spec = EpisodeSpec(scenario=scenario, mode=Mode.CV.value, k=1, episode=0, seed=7)
    now = closed_loop.spec_hash(spec)
    monkeypatch.setattr(target, attr, 1)
    legacy = closed_loop.spec_hash(spec)
    assert legacy != now
    monkeypatch.setattr(target, attr, 99)
    assert closed_loop.spec_hash(spec) not in (now, legacy)


def test_only_the_retuned_scenarios_are_revised():
    import sim

    assert sim.env_class("sumo-cut-in").revision >= 2 and sim.env_class("cut-in").revision == 1


@pytest.mark.parametrize("argv, needle", [
    (["mpc", "--tables", "recorded", "--variants", "planner,nope"], "unknown variant 'nope'"),
    (["mpc", "--tables", "recorded,bogus"], "unknown table 'bogus'"),
])
def test_speed_benchmark_bad_input_exits_2(argv, needle, tmp_path, capsys):
    from benchmarks.speed import __main__ as speed

    out = tmp_path / "rows.json"
    assert speed.main([*argv, "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and err.startswith("python -m benchmarks.speed mpc: error:")
    assert not out.exists()


def test_speed_benchmark_variants_pick_the_named_rows_in_order():
    from benchmarks.speed.mpc import RECORDED_VARIANTS, recorded_variants

    assert recorded_variants("hpipm, planner") == ["hpipm", "planner"]
    assert recorded_variants("all") == list(RECORDED_VARIANTS)
    assert RECORDED_VARIANTS["planner"] == ("planner", {})
