"""The controllability study: its grids, aggregation, tables, and a real 2-cell micro grid."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from benchmarks.study import hyperparameters as ctl
from common.errors import InputError


def test_paper_grids():
    assert len(ctl.grid(["use_rate"])) == 8 * 3
    assert len(ctl.grid(["weight"])) == 5 * 2 * 3
    assert len(ctl.grid(["nz"])) == 3 * 2 * 3
    assert len(ctl.grid(list(ctl.STUDIES))) == 24 + 30 + 18  # the three grids share no cell
    # a replaced axis applies to every picked grid, and shared cells run once
    cells = ctl.grid(["use_rate", "weight"], use_rates=[0.1], weights=[16], seeds=[0])
    assert [c.name for c in cells] == ["nu0.1-lam16-nz2-seed0"]


def _report(**kw) -> dict:
    base = {m: 0.0 for m in ctl.SCALARS}
    base.update(monotonic=True, n_scenes=1, n_windows=1, n_agents=1)
    base.update(kw)
    return base


def test_aggregate_best_mean_std():
    cells = [ctl.Cell(0.25, 16.0, 2, s) for s in range(3)]
    reports = {
        cells[0].name: _report(minADE_5=2.0, vr_agent=0.1, jsd=0.2, vel_min=2.0, vel_max=4.0, monotonic=True),
        cells[1].name: _report(minADE_5=3.0, vr_agent=0.0, jsd=0.4, vel_min=1.0, vel_max=5.0, monotonic=False),
        cells[2].name: _report(minADE_5=4.0, vr_agent=0.2, jsd=0.3, vel_min=2.5, vel_max=3.0, monotonic=True),
    }
    row = ctl.aggregate(cells, reports)[(0.25, 16.0, 2)]
    assert row["n_seeds"] == 3
    assert row["minADE_5"] == {"best": 2.0, "mean": 3.0, "std": pytest.approx(np.std([2, 3, 4]))}
    assert row["vr_agent"]["best"] == 0.0 and row["jsd"]["best"] == 0.4
    # diversity: the seed with the widest range gives both ends
    assert (row["vel_min"]["best"], row["vel_max"]["best"]) == (1.0, 5.0)
    assert row["monotonic"]["best"] == 1.0 and row["monotonic"]["mean"] == pytest.approx(2 / 3)
    assert ctl._fmt("vr_agent", row["vr_agent"], 3) == "0.00 (10.00 ± 8.16)"
    assert ctl._fmt("monotonic", row["monotonic"], 3) == "Yes (2/3)"


def test_table3_layout():
    cells = [ctl.Cell(nu, lam, 2, 0) for nu in (0.05, 0.1) for lam in (8.0, 32.0)]
    reports = {c.name: _report(vr_scene=c.use_rate, vr_minibatch=0.5, vr_agent=c.weight / 100) for c in cells}
    agg = ctl.aggregate(cells, reports)
    md = ctl.markdown_tables(agg, {"use_rate": set(), "weight": set(agg), "nz": set()}, "header")
    rows = [line for line in md.splitlines() if line.startswith("| 0.")]
    assert rows[0] == "| 0.05 | 5.00 | 5.00 | 50.00 | 50.00 | 8.00 | 32.00 |"
    assert len(rows) == 2 and "no finished cells" in md


def test_reused_folder_with_other_settings_is_refused(tmp_path):
    spec = ctl._spec(ctl.Cell(0.25, 16.0, 2, 0, epochs=1), "/data", "val")
    ctl._check_spec(tmp_path, spec)
    ctl._check_spec(tmp_path, spec)  # same settings: fine
    with pytest.raises(InputError, match="epochs"):
        ctl._check_spec(tmp_path, {**spec, "epochs": 2})


def test_missing_data_exit_2(tmp_path, capsys):
    assert ctl.main(["--data", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no label/val folder" in capsys.readouterr().err


@pytest.mark.slow
def test_micro_grid_writes_tables_and_skips_finished_cells(shared_data, tmp_path, capsys):
    argv = ["--study", "use_rate", "--use-rates", "0", "1", "--seeds", "0", "--preset", "mlp", "--epochs", "1",
            "--max-windows", "48", "--eval-windows", "24", "--data", str(shared_data), "--out", str(tmp_path),
            "--workers", "2"]
    assert ctl.main(argv) == 0
    for name in ("results.csv", "tables.csv", "tables.md", "vr_vs_use_rate.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    md = (tmp_path / "tables.md").read_text()
    assert "| | ν=0 (base) | ν=1 |" in md and "minADE_5 (m)" in md and "avg. JSD" in md
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert sorted(float(r["use_rate"]) for r in rows) == [0.0, 1.0]
    cells = sorted((tmp_path / "cells").iterdir())
    assert [c.name for c in cells] == ["nu0-lam16-nz2-seed0", "nu1-lam16-nz2-seed0"]
    for c in cells:
        rep = json.loads((c / "report.json").read_text())
        assert rep["n_windows"] > 0 and 0 <= rep["vr_agent"] <= 1
        assert json.loads((c / "cell.json").read_text())["use_rate"] in (0.0, 1.0)
    stamps = {c.name: (c / "report.json").stat().st_mtime_ns for c in cells}
    ckpts = {c.name: sorted(p.name for p in (c / "run" / "ckpt").iterdir()) for c in cells}
    capsys.readouterr()
    # rerun: nothing is trained or evaluated again, the tables are rewritten from the kept reports
    assert ctl.main(argv) == 0
    assert "2/2 cells finished" in capsys.readouterr().out
    assert stamps == {c.name: (c / "report.json").stat().st_mtime_ns for c in cells}
    assert ckpts == {c.name: sorted(p.name for p in (c / "run" / "ckpt").iterdir()) for c in cells}
    assert (tmp_path / "tables.md").read_text() == md
