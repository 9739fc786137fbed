"""Study protocols and the study's flags: the committed primary protocol loads; bad input is one line naming the
file (or flag) and field, exit 2, before anything runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks import cli
from benchmarks.study import protocol
from benchmarks.study_cli import PRIMARY
from common.errors import InputError

VALID = """\
[study]
name = "check"
[design]
lead_s = 1.5
horizon_s = 2.0
prefix_s = 6.0
reference = { mode = "cv", k = 1 }
checkpoint = "sim-prefcvae.pt"
seed = 0
pilot_seed = 1
[[arms]]
name = "controlled-k3"
mode = "controlled"
k = 3
[[arms]]
name = "random-k3"
mode = "random"
k = 3
[[arms]]
name = "cv"
mode = "cv"
k = 1
[[hypotheses]]
name = "controlled-vs-random-k3"
k = 3
a = "controlled-k3"
b = "random-k3"
[endpoints]
primary = "at_fault"
key_secondary = "tit_s2"
cost = ["mean_speed"]
[[speed_matched]]
k = 3
controlled = "controlled-k3"
random = ["random-k3"]
[scenarios]
candidates = ["braking"]
random_arm = "random-k3"
oracle_arm = "cv"
random_min_rate = 0.0
oracle_max_rate = 1.0
pilot_episodes = 1
[stopping]
ci_half_width = 0.05
looks = 2
alpha = 0.05
max_error_share = 0.05
chunk_episodes = 1
"""


def _write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _broken(old: str, new: str) -> str:
    assert VALID.count(old) == 1, old
    return VALID.replace(old, new)


def test_the_committed_primary_protocol_loads():
    proto = protocol.load(PRIMARY)  # its checkpoints asked too: every learned arm's K is served
    assert proto.name == "primary" and len(proto.sha256) == 64
    assert [(h.k, proto.arm(h.a)["mode"], proto.arm(h.b)["mode"]) for h in proto.hypotheses] == [
        (3, "controlled", "random"), (5, "controlled", "random")]
    assert all(proto.arm(h.a)["k"] == proto.arm(h.b)["k"] == h.k for h in proto.hypotheses)
    assert proto.endpoints["primary"] == "at_fault" and proto.endpoints["key_secondary"] == "tit_s2"
    assert {"cut-in", "braking", "sumo-braking"} <= set(proto.scenarios["candidates"])
    assert [m.k for m in proto.speed_matched] == [3, 5]


def test_a_valid_protocol_loads_and_its_hash_is_the_files(tmp_path):
    import hashlib

    path = _write(tmp_path, VALID)
    proto = protocol.load(path)
    assert proto.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert proto.arm_names == ["controlled-k3", "random-k3", "cv"]
    assert protocol.load(_write(tmp_path, VALID + "# a comment\n", "q.toml")).sha256 != proto.sha256
    # a hypothesis without its K is at its arms' K (the primary results have a row per K)
    (h,) = protocol.load(_write(tmp_path, _broken("k = 3\na = ", "a = "), "r.toml"), check_model=False).hypotheses
    assert h.k == 3
    two_k = _broken("k = 3\na = ", "a = ").replace('k = 3\n[[arms]]\nname = "cv"', 'k = 2\n[[arms]]\nname = "cv"')
    with pytest.raises(InputError, match=r"hypotheses\[0\]: its arms run different K"):
        protocol.load(_write(tmp_path, two_k, "s.toml"), check_model=False)


BAD = {
    "unknown scenario": (('candidates = ["braking"]', 'candidates = ["braking", "moon-base"]'),
                         "scenarios.candidates[1]", "moon-base"),
    "a scenario without events": (('candidates = ["braking"]', 'candidates = ["highway"]'),
                                  "scenarios.candidates[0]", "highway"),
    "unknown mode": (('mode = "random"', 'mode = "telepathy"'), "arms[1].mode", "telepathy"),
    "unknown primary endpoint": (('primary = "at_fault"', 'primary = "tit_s2"'), "endpoints.primary", "tit_s2"),
    "unknown secondary endpoint": (('key_secondary = "tit_s2"', 'key_secondary = "happiness"'),
                                   "endpoints.key_secondary", "happiness"),
    "unknown cost endpoint": (('cost = ["mean_speed"]', 'cost = ["mean_speed", "fuel"]'), "endpoints.cost", "fuel"),
    "unknown arm in a hypothesis": (('b = "random-k3"', 'b = "random-k9"'), "hypotheses[0].b", "random-k9"),
    "unknown arm in speed_matched": (('random = ["random-k3"]', 'random = ["random-k4"]'), "speed_matched[0]",
                                     "random-k4"),
    "unknown oracle arm": (('oracle_arm = "cv"', 'oracle_arm = "oracle"'), "scenarios.oracle_arm", "oracle"),
    "K below 1": (("k = 3\n[[arms]]\nname = \"random-k3\"", "k = 0\n[[arms]]\nname = \"random-k3\""),
                  "arms[0].k", "0"),
    "a missing field": (('checkpoint = "sim-prefcvae.pt"\n', ""), "design", "checkpoint"),
    "a field of the wrong type": (("looks = 2", 'looks = "two"'), "stopping.looks: expected int or float", "two"),
    "a missing checkpoint": (('checkpoint = "sim-prefcvae.pt"', 'checkpoint = "no-such-model.pt"'),
                             "arms[0].checkpoint", "no-such-model.pt"),
    "unknown mode of the reference": (('reference = { mode = "cv", k = 1 }', 'reference = { mode = "cvv", k = 1 }'),
                                      "design.reference.mode", "cvv"),
    "a hypothesis at a K its arms do not run": (("k = 3\na = ", "k = 5\na = "), "hypotheses[0].k", "5"),
    "a hypothesis between arms at two K": (("k = 3\n[[arms]]\nname = \"cv\"", "k = 2\n[[arms]]\nname = \"cv\""),
                                           "hypotheses[0].k", "random-k3 K = 2"),
    "a speed match at a K its arms do not run": (("k = 3\ncontrolled = ", "k = 2\ncontrolled = "),
                                                 "speed_matched[0].k", "2"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_protocol_is_one_line_naming_file_and_field(tmp_path, capsys, case):
    (old, new), field, value = BAD[case]
    path = _write(tmp_path, _broken(old, new))
    assert cli.main(["study", "--protocol", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and field in err and value in err, err
    assert not (tmp_path / "out").exists()  # refused before anything ran


@pytest.mark.parametrize("checkpoint", ["sim-prefcvae.pt", "sim-prefcvae-2d.pt"])
def test_a_k_the_checkpoint_cannot_serve(tmp_path, capsys, checkpoint):
    # the predictor refuses this many samples per vehicle: the study is refused before anything runs
    text = VALID.replace("k = 3\n", "k = 5000\n").replace('checkpoint = "sim-prefcvae.pt"', f'checkpoint = "{checkpoint}"')
    path = _write(tmp_path, text)
    assert protocol.load(path, check_model=False).arm("controlled-k3")["k"] == 5000  # well-formed otherwise
    assert cli.main(["study", "--protocol", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and "arms[0]" in err and "K = 5000" in err and checkpoint in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_protocol_file(tmp_path, capsys):
    path = tmp_path / "absent.toml"
    assert cli.main(["study", "--protocol", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and "cannot read" in err, err


@pytest.mark.parametrize("text,what", [("[study\nname = 1\n", "not a TOML file"),
                                       ("[study]\nname = \n", "not a TOML file"),
                                       (b"\xff\xfe[study]".decode("latin-1"), "not a TOML file"),
                                       ("[design]\nlead_s = 1.5\n", "missing field 'study'")])
def test_a_protocol_that_is_not_toml(tmp_path, capsys, text, what):
    path = tmp_path / "bad.toml"
    path.write_bytes(text.encode("latin-1"))
    assert cli.main(["study", "--protocol", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and what in err, err


@pytest.mark.parametrize("flag,value", [("--max-branches", "0"), ("--budget-min", "0"), ("--workers", "-1")])
def test_bad_study_arguments_are_one_line_errors(tmp_path, capsys, flag, value):
    assert cli.main(["study", "--out", str(tmp_path / "out"), flag, value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err, err
    assert not (tmp_path / "out").exists()
