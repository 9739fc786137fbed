"""The documentation site's generated references cover the code: every ``prefcvae`` subcommand and its
options, every ``PlannerConfig`` field, every scenario option, every gym id, every metric and results
column; every page marker names a generator and every page of the nav exists. (CI also builds the
site itself with ``mkdocs build --strict``: ``make docs``.)"""

from __future__ import annotations

import argparse
import dataclasses
import re
from pathlib import Path

import pytest
import yaml

from docs.gen import cli, envs, metrics, planner_config, results_fields, scenario_options
from docs.gen import generate as generate_section

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


@pytest.fixture(scope="module")
def cli_page() -> str:
    return cli.markdown()


def test_cli_reference_lists_every_subcommand_the_dispatcher_has(cli_page):
    top = _subcommands(cli.parser_for(()))
    runnable = {(name,) for name, p in top.items() if not _subcommands(p)}
    runnable |= {("data", name) for name in _subcommands(top["data"])}
    assert runnable == {words for words, _ in cli.commands()}
    for words in runnable:
        assert f"`prefcvae {' '.join(words)}` {{#{cli.anchor(words)}}}" in cli_page, words
        assert f"usage: prefcvae {' '.join(words)} " in cli_page, words


def test_cli_reference_holds_every_option_of_every_subcommand(cli_page):
    for words, _ in cli.commands():
        parser = cli.parser_for(words)
        options = [s for action in parser._actions for s in action.option_strings]
        assert len(options) > 1, words  # the subcommand's own options were added, not only --help
        missing = [s for s in options if s not in cli_page]
        assert not missing, f"prefcvae {' '.join(words)}: {missing} not in the CLI reference"


def test_cli_help_is_formatted_at_the_site_width(cli_page):
    blocks = re.findall(r"```text\n(.*?)```", cli_page, re.S)
    assert blocks
    assert max(len(line) for block in blocks for line in block.splitlines()) <= int(cli.WIDTH)


def _fields(cls, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            out += _fields(type(default), f"{prefix}{f.name}.")
        else:
            out.append(prefix + f.name)
    return out


def test_planner_reference_covers_every_planner_config_field():
    from planner import PlannerConfig

    fields = _fields(PlannerConfig)
    names = [str(r["name"]) for r in planner_config.rows()]
    leaf = {n.rsplit(".", 1)[-1] for n in names}
    missing = [f for f in fields if f not in names and f.rsplit(".", 1)[-1] not in leaf]
    assert not missing, f"PlannerConfig fields not in the reference: {missing}"
    page = planner_config.markdown()
    assert all(f"`{n}`" in page for n in names)
    import planner

    if hasattr(planner, "config_reference"):  # the planner's own table: every field says what it means
        assert all(str(r["meaning"]).strip() for r in planner_config.rows())


def test_scenario_options_reference_covers_every_option_of_every_scenario():
    page = scenario_options.markdown()
    for option in scenario_options.all_options():
        assert f"`{option}`" in page, option
    import sim

    for name in sim.SCENARIOS:
        assert f"`{name}`" in page and sim.GYM_IDS[name] in page


def test_an_undocumented_scenario_option_fails_the_build(monkeypatch):
    monkeypatch.delitem(scenario_options.OPTIONS, "density")
    with pytest.raises(ValueError, match="density"):
        scenario_options.markdown()


def test_gym_reference_lists_every_registered_id():
    import gymnasium as gym

    import sim

    page = envs.ids_markdown()
    ours = {i for i in gym.registry if i.startswith("prefcvae/")}
    assert ours == set(sim.GYM_IDS.values())
    assert all(f"`{i}`" in page for i in ours)


def test_gym_reference_describes_exactly_the_keys_the_code_writes():
    envs.observation_markdown(), envs.info_markdown()  # raise on a key missing either way
    assert {"collision", "at_fault", "events"} <= set(envs.env_info_keys())
    assert {"futures", "futures_ids"} <= set(envs.wrapper_info_keys())


def test_metrics_and_results_references_cover_the_registry_and_the_columns():
    from benchmarks.metrics import METRICS
    from benchmarks.study import report

    page = metrics.markdown()
    entries = metrics.entries()
    assert len(entries) == len(METRICS)
    assert all(f"`{name}`" in page for name, _, _ in entries)
    assert all(fields for _, _, fields in entries), "a metric whose fields cannot be read"
    assert all(f"`{f}`" in page for _, _, fields in entries for f in fields)
    columns = results_fields.results_markdown()
    assert all(f"`{name}`" in columns for name in report.ROW_FIELDS)
    results_fields.comparison_markdown(), results_fields.paired_markdown(), results_fields.episode_markdown()


def _nav_pages(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [p for v in node.values() for p in _nav_pages(v)]
    return [p for item in node for p in _nav_pages(item)]


def test_every_marker_names_a_generator_and_every_nav_page_exists():
    config = yaml.safe_load((REPO / "mkdocs.yml").read_text())
    pages = _nav_pages(config["nav"])
    assert pages and all((DOCS / p).is_file() for p in pages), [p for p in pages if not (DOCS / p).is_file()]
    markers = {m for page in DOCS.rglob("*.md") for m in re.findall(r"^<!-- gen: ([\w-]+) -->$",
                                                                      page.read_text(), re.M)}
    assert markers
    for name in sorted(markers):
        assert generate_section(name).strip(), name
    with pytest.raises(KeyError, match="unknown generated section"):
        generate_section("no-such-section")
