"""The README's result tables are what the committed results files say (regenerated, never typed)."""

from __future__ import annotations

from benchmarks.readme_tables import BLOCK, REPO, matrix, render


def test_every_generated_block_matches_its_results_file():
    text = (REPO / "README.md").read_text()
    blocks = BLOCK.findall(text)
    assert len(blocks) >= 5
    assert render(text) == text, "README tables are stale: run python -m benchmarks.readme_tables"


def test_a_stale_table_is_detected_and_rebuilt():
    text = (REPO / "README.md").read_text()
    m = next(BLOCK.finditer(text))
    stale = text[: m.start("body")] + "| made up | 0.00 |\n" + text[m.end("body"):]
    assert render(stale) == text


def test_matrix_layout():
    row = {"scenario": "s", "k": 5, "episodes": 10, "collisions": 3, "at_fault_collisions": 1,
           "at_fault_rate": 0.1, "at_fault_ci_low": 0.018, "at_fault_ci_high": 0.404}
    results = {"config": {"primary_k": 5}, "rows": [dict(row, mode="controlled"), dict(row, mode="cv", k=5),
                                                    dict(row, mode="random", k=9)]}
    assert matrix(results).splitlines() == ["| scenario | controlled | cv |", "|---|---|---|",
                                            "| s | 1/10, 0.10 [0.02, 0.40] (3) | 1/10, 0.10 [0.02, 0.40] (3) |"]
