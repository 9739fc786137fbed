"""Generators of the documentation's reference pages, run by ``docs/hooks.py`` at build time.

A page asks for generated content with a marker on a line of its own, ``<!-- gen: NAME -->``;
the hook replaces it with ``GENERATORS[NAME]()`` (Markdown). An unknown name fails the build.
Everything here reads the code (argparse parsers, dataclasses, scenario classes, gymnasium
spaces), so the references cannot drift from it. ``tests/test_docs.py`` imports the same
functions and checks their coverage.
"""

from __future__ import annotations

from collections.abc import Callable


def _generators() -> dict[str, Callable[[], str]]:
    from . import cli, envs, metrics, modes, planner_config, results_fields, scenario_options, study

    return {
        "cli": cli.markdown,
        "cli-summary": cli.summary,
        "make-targets": cli.make_targets,
        "metrics": metrics.markdown,
        "modes": modes.markdown,
        "planner-config": planner_config.markdown,
        "episode-fields": results_fields.episode_markdown,
        "results-fields": results_fields.results_markdown,
        "comparison-fields": results_fields.comparison_markdown,
        "paired-fields": results_fields.paired_markdown,
        "scenario-options": scenario_options.markdown,
        "scenario-events": scenario_options.events_markdown,
        "driver-styles": scenario_options.styles_markdown,
        "scenarios": scenario_options.scenarios_markdown,
        "collision-constants": scenario_options.collision_constants_markdown,
        "gym-ids": envs.ids_markdown,
        "gym-observation": envs.observation_markdown,
        "gym-action": envs.action_markdown,
        "gym-info": envs.info_markdown,
        "study-primary": study.study_markdown,
        "discordance": study.discordance_markdown,
    }


def generate(name: str) -> str:
    """The Markdown for marker ``name``; KeyError naming the known ones otherwise."""
    table = _generators()
    if name not in table:
        raise KeyError(f"unknown generated section {name!r} (known: {', '.join(sorted(table))})")
    return table[name]()
