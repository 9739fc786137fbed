"""`prefcvae data stats` through the CLI dispatcher, on the real data and on bad folders."""

from __future__ import annotations

import numpy as np
from PIL import Image

from benchmarks.cli import main

ROW = "{f}.0 {a}.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 {x} 0.5 {y} 0.0 0.0\n"


def test_stats_on_tiny_data_counts_and_speeds(tmp_path, capsys):
    label = tmp_path / "label" / "val"
    label.mkdir(parents=True)
    # agent 0 at 2 m/s for 16 frames; agent 1 at 4 m/s for frames 3..6 -> windows t = 3 only
    rows = [ROW.format(f=t, a=0, x=1.0 * t, y=0.0) for t in range(16)]
    rows += [ROW.format(f=t, a=1, x=0.0, y=2.0 * t) for t in range(3, 7)]
    (label / "scene-0001.txt").write_text("".join(rows))
    plot = tmp_path / "out" / "speeds.png"
    assert main(["data", "stats", "--data", str(tmp_path), "--plot", str(plot)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:5] == ["split", "scenes", "windows", "agent-windows", "agents"]
    cells = out[2].split()
    assert cells[:5] == ["val", "1", "1", "2", "2"]
    p10, p50, p90, p99 = map(float, cells[5:9])
    expected = np.percentile([2.0] * 15 + [4.0] * 3, [10, 50, 90, 99])
    np.testing.assert_allclose([p10, p50, p90, p99], expected, atol=0.005)
    assert Image.open(plot).format == "PNG"


def test_stats_on_real_data(shared_data, capsys):
    assert main(["data", "stats", "--data", str(shared_data)]) == 0
    lines = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[2:]}
    assert lines["val"][1] == "185" and lines["train"][1] == "475"
    assert int(lines["val"][2]) > 3449  # more than the shared data's challenge-only windows
    p10, p50, p90, p99 = map(float, lines["val"][5:9])
    assert 0 <= p10 < p50 < p90 < p99 < 30  # plausible vehicle speeds, m/s


def test_stats_bad_folders_exit_2(tmp_path, capsys):
    assert main(["data", "stats", "--data", str(tmp_path / "missing")]) == 2
    assert "data folder not found" in capsys.readouterr().err
    (tmp_path / "label" / "val").mkdir(parents=True)
    assert main(["data", "stats", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no split folder with scene files" in err and len(err.strip().splitlines()) == 1
