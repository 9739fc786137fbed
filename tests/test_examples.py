"""Every script in examples/ runs as a user would run it (a subprocess, at a small size) and makes what it says."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def _run(cmd: list[str], tmp_path: Path, timeout: float = 600, **env: str) -> subprocess.CompletedProcess:
    """``cmd`` in a fresh process from ``tmp_path``, the virtual environment's commands first on PATH."""
    full = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing but the install finds the code
    full.update(env, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    proc = subprocess.run(cmd, cwd=tmp_path, env=full, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_every_example_is_run_here():
    scripts = {p.name for p in EXAMPLES.iterdir() if p.suffix in (".py", ".sh")} - {"my_agent.py"}
    tested = {"drive_env.py", "predict_futures.py", "bench_my_agent.sh", "tiny_study.sh", "train_smoke.sh",
              "rl_ppo.py"}
    assert scripts == tested


def test_drive_env_saves_a_frame_and_the_env_checker_finds_nothing(tmp_path):
    proc = _run([sys.executable, str(EXAMPLES / "drive_env.py"), "--steps", "20", "--out", "frame.png"], tmp_path)
    with Image.open(tmp_path / "frame.png") as im:
        assert im.size == (600, 300)
    assert "prefcvae/CutIn-v0: 2.0 s" in proc.stdout
    assert "WARN" not in proc.stderr  # gymnasium's passive checker wraps the env: no complaint


def test_predict_futures_plots_k_futures_per_vehicle(tmp_path):
    proc = _run([sys.executable, str(EXAMPLES / "predict_futures.py"), "--steps", "16", "--k", "3",
                 "--vehicles", "3", "--out", "futures.png"], tmp_path)
    assert "controlled futures (3, 3, 12, 2)" in proc.stdout
    assert (tmp_path / "futures.png").stat().st_size > 10_000


def test_my_agent_is_benchmarked_from_its_own_folder(tmp_path):
    out = tmp_path / "bench"
    proc = _run(["bash", str(EXAMPLES / "bench_my_agent.sh")], tmp_path, EPISODES="1", DURATION="2", OUT=str(out))
    rows = {r["mode"]: r for r in json.loads((out / "results.json").read_text())["rows"]}
    assert set(rows) == {"my_agent:make", "controlled", "cv"}
    assert rows["my_agent:make"]["episodes"] == 1 and rows["my_agent:make"]["errors"] == 0
    assert proc.stderr.strip().splitlines()[-1].startswith("conclusion: ")


def test_tiny_study_runs_its_protocol(tmp_path):
    out = tmp_path / "study"
    _run(["bash", str(EXAMPLES / "tiny_study.sh")], tmp_path, BRANCHES="1", WORKERS="1", OUT=str(out))
    results = json.loads((out / "results.json").read_text())
    assert results["protocol_sha256"] and "Study `tiny`" in (out / "results.md").read_text()


def test_train_smoke_trains_and_evaluates(tmp_path, shared_data):
    out = tmp_path / "train"
    proc = _run(["bash", str(EXAMPLES / "train_smoke.sh")], tmp_path, PREFCVAE_DATA=str(shared_data), OUT=str(out),
                WINDOWS="32")
    report = json.loads((out / "report.json").read_text())
    assert report["minADE_5"] > 0 and report["n_windows"] > 0 and "minADE_5" in proc.stdout


def test_rl_ppo_trains_with_no_warning(tmp_path):
    pytest.importorskip("stable_baselines3")
    proc = _run([sys.executable, "-W", "error::UserWarning", str(EXAMPLES / "rl_ppo.py"), "--steps", "64",
                 "--duration", "2"], tmp_path)
    assert "PPO after 64 steps" in proc.stdout
