"""The benchmark's plots name every mode in text, set coinciding points side by side, give a user's agent no K
and write no empty figure."""

from __future__ import annotations

import pytest
from example_agents import LaneKeeper
from matplotlib.text import Text

from benchmarks.engine.episode import run_agent
from benchmarks.study import plots
from benchmarks.study.report import build_results

AGENT = "my_agent:make"


@pytest.fixture(scope="module")
def episode_row() -> dict:
    """One real episode's row (a short highway run), the template of the cells below."""
    return run_agent("highway", LaneKeeper(), seed=1, max_steps=5, duration=5.0)


def _results(template: dict, cells: dict[tuple[str, str, int], tuple[int, float]], n: int = 4) -> dict:
    """A results object from episode rows: (scenario, mode, K) -> (at-fault episodes, progress m)."""
    rows = []
    for (scenario, mode, k), (at_fault, progress) in cells.items():
        for e in range(n):
            rows.append({**template, "key": f"{scenario}|{mode}|k{k}|e{e}", "scenario": scenario, "mode": mode,
                         "k": k, "episode": e, "status": "ok", "collision": e < at_fault, "at_fault": e < at_fault,
                         "progress_m": progress, "agent": AGENT if mode == AGENT else None})
    config = {"primary_k": 5, "scenarios": list(dict.fromkeys(s for s, _, _ in cells))}
    return build_results(config, rows, config["scenarios"])


@pytest.fixture
def figures(monkeypatch) -> dict:
    """name -> every text drawn in that figure (captured as it is saved), those in its panels, its label boxes."""
    seen: dict = {}
    save = plots._save

    def capture(fig, path):
        renderer = fig.canvas.get_renderer()
        texts = [t for t in fig.findobj(Text) if t.get_text() and t.get_visible()]
        seen[path.name] = {"texts": [t.get_text() for t in texts],
                           "in_axes": [t.get_text() for t in texts if t.axes is not None]  # not the legend
                           + [t.get_text() for ax in fig.axes for t in ax.get_xticklabels()],
                           "labels": [(t.get_text(), Text.get_window_extent(t, renderer)) for t in texts
                                      if t.axes is not None and type(t).__name__ == "Annotation"]}
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", capture)
    return seen


def test_modes_are_named_and_an_agent_has_no_k(tmp_path, episode_row, figures):
    results = _results(episode_row, {("cut-in", "controlled", 5): (1, 300.0), ("cut-in", "cv", 5): (2, 300.0),
                                     ("cut-in", "oracle", 5): (0, 300.0), ("cut-in", AGENT, 5): (0, 250.0)})
    written = plots.plot_all(tmp_path, results)
    assert [p.name for p in written] == ["collision_rate.png", "safety_vs_progress.png"]
    assert not (tmp_path / "collision_vs_k.png").exists()  # no K sweep: no figure, not an empty one
    for name in ("collision_rate.png", "safety_vs_progress.png"):
        texts = figures[name]["texts"]
        for mode in ("controlled", "cv", "oracle", AGENT):
            assert mode in figures[name]["in_axes"], (name, mode)  # on the axis or by the point, not a colour
        assert not any("k5" in t or "K=5" in t for t in texts)
        assert any("sampled modes at K = 5" in t for t in texts)  # the K belongs to the sampled modes only
    assert "1/4" in figures["collision_rate.png"]["texts"] and "2/4" in figures["collision_rate.png"]["texts"]
    only_agent = _results(episode_row, {("cut-in", AGENT, 5): (1, 250.0), ("cut-in", "cv", 5): (0, 260.0)})
    plots.plot_all(tmp_path, only_agent)
    for name in ("collision_rate.png", "safety_vs_progress.png"):
        assert not any("K =" in t or "K=" in t or "k5" in t for t in figures[name]["texts"]), name


def test_coinciding_points_are_set_apart_and_their_labels_do_not_overlap(tmp_path, episode_row, figures):
    cells = {("sumo-intersection", m, 5): (0, 133.3) for m in ("cv", "oracle", "static")}
    cells[("sumo-intersection", "controlled", 5)] = (1, 60.0)
    plots.plot_safety_vs_progress(_results(episode_row, cells), tmp_path / "safety_vs_progress.png")
    xs = plots._dodge([133.3, 133.3, 133.3, 60.0], [0.0, 0.0, 0.0, 0.25], span=73.3)
    assert len({round(x, 6) for x in xs[:3]}) == 3 and xs[3] == 60.0
    assert max(xs[:3]) - min(xs[:3]) < 0.1 * 73.3  # side by side, still at their progress
    labels = figures["safety_vs_progress.png"]["labels"]
    assert sorted(t for t, _ in labels) == ["controlled", "cv", "oracle", "static"]
    boxes = [b for _, b in labels]
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def test_a_k_sweep_is_one_figure_with_every_swept_scenario(tmp_path, episode_row, figures):
    cells = {(s, m, k): (k % 2, 300.0) for s in ("cut-in", "braking") for m in ("controlled", "random")
             for k in (1, 5)}
    cells[("cut-in", "oracle", 5)] = (0, 300.0)
    written = plots.plot_all(tmp_path, _results(episode_row, cells))
    assert [p.name for p in written][-1] == "collision_vs_k.png" and len(written) == 3
    assert not list(tmp_path.glob("collision_vs_k_*.png"))  # one figure, not one more per scenario
    texts = figures["collision_vs_k.png"]["texts"]
    assert {"cut-in", "braking", "controlled", "random", "oracle 0/4"} <= set(texts)
