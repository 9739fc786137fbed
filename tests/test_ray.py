"""Ray, for real: a local Ray cluster runs a small bench and its episodes are those of local workers."""

from __future__ import annotations

import json

import pytest

from benchmarks import cli
from benchmarks.engine.store import read_jsonl
from benchmarks.study.compare import differences

ray = pytest.importorskip("ray", reason="Ray is part of the dev install (pip install -e '.[dev]')")

BENCH = ["bench", "--scenarios", "highway,sumo-highway", "--modes", "controlled,cv", "--k", "3", "--episodes", "1",
         "--duration", "2", "--no-k-sweep", "--no-progress"]


@pytest.mark.slow
def test_local_ray_cluster_gives_the_episodes_of_local_workers(tmp_path):
    assert not ray.is_initialized()
    assert cli.main(BENCH + ["--workers", "2", "--out", str(tmp_path / "local")]) == 0
    # "local" starts a throw-away cluster on the local host (every CPU: ray.init(num_cpus=2) here) and shuts it down after
    assert cli.main(BENCH + ["--ray-address", "local", "--out", str(tmp_path / "ray")]) == 0
    assert not ray.is_initialized()
    local, on_ray = (read_jsonl(tmp_path / x / "episodes.jsonl") for x in ("local", "ray"))
    assert len(local) == len(on_ray) == 4 and all(r["status"] == "ok" for r in local + on_ray)
    assert differences(local, on_ray) == []
    cfg = json.loads((tmp_path / "ray" / "results.json").read_text())["config"]
    assert cfg["ray_address"] == "local"


@pytest.mark.slow
def test_a_study_joins_a_running_cluster(tmp_path):
    from test_study import TINY

    proto = tmp_path / "tiny.toml"
    proto.write_text(TINY)
    # a cluster the caller started (what `ray start --head` + `--ray-address auto` does on a real cluster)
    ray.init(num_cpus=2, runtime_env={"env_vars": {"PYTHONHASHSEED": "0"}}, log_to_driver=False)
    try:
        assert cli.main(["study", "--protocol", str(proto), "--max-branches", "1", "--ray-address", "auto",
                         "--no-progress", "--out", str(tmp_path / "out")]) == 0
        assert ray.is_initialized()  # not shut down: it is the caller's
    finally:
        ray.shutdown()
    rows = read_jsonl(tmp_path / "out" / "branches.jsonl")
    tasks = [r for r in rows if r["kind"] == "prefix"]
    assert tasks and all(r["status"] == "ok" for r in tasks)
    assert {r["phase"] for r in tasks} == {"pilot", "main"}
    assert json.loads((tmp_path / "out" / "results.json").read_text())["primary"][0]["k"] == 2


def test_a_node_finds_the_checkpoint_in_its_own_install(tmp_path):
    from benchmarks.engine.workers import node_checkpoint

    shipped = node_checkpoint("/elsewhere/on/the/driver/predictor/checkpoints/sim-prefcvae.pt")
    assert shipped.endswith("predictor/checkpoints/sim-prefcvae.pt") and shipped.startswith(str(tmp_path.anchor))
    mine = tmp_path / "mine.pt"
    mine.write_bytes(b"x")
    assert node_checkpoint(str(mine)) == str(mine)  # a path that exists here is used as it is
    assert node_checkpoint("/nowhere/unknown.pt") == "/nowhere/unknown.pt"  # the episode then fails, naming it
    assert node_checkpoint(None) is None
