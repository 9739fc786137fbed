"""PlannerConfig and Reference are checked before any solver is built: one line naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.errors import InputError
from planner import PlannerConfig, check_config, make_config
from planner.reference import check_reference
from planner.testing import reference, straight_road


def test_the_default_config_is_valid():
    check_config(PlannerConfig())
    assert make_config(horizon=10, accel_bounds=[-5, 2]).accel_bounds == (-5, 2)


@pytest.mark.parametrize("fields, message", [
    ({"bogus": 1}, "unknown field(s) bogus"),
    ({"horizon": 0}, "PlannerConfig.horizon: must be an integer >= 1"),
    ({"horizon": 2.5}, "PlannerConfig.horizon: must be an integer"),
    ({"margin": math.nan}, "PlannerConfig.margin: must be finite"),
    ({"margin": -0.1}, "PlannerConfig.margin: must be >= 0"),
    ({"dt": math.inf}, "PlannerConfig.dt: must be finite"),
    ({"dt": 0.0}, "PlannerConfig.dt: must be > 0"),
    ({"w_slack": "big"}, "PlannerConfig.w_slack: expected a number"),
    ({"accel_bounds": (1.0, 3.0)}, "PlannerConfig.accel_bounds"),
    ({"time_budget_ms": -5}, "PlannerConfig.time_budget_ms"),
    ({"solver": "magic"}, "PlannerConfig.solver"),
    ({"sqp_rescue_iter": 0}, "PlannerConfig.sqp_rescue_iter: must be an integer >= 1"),
])
def test_bad_fields_are_refused(fields, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_config(**fields)


def test_nan_lane_widths_are_refused():
    ref = reference(straight_road(3), ego_lane=1)
    check_reference(ref)
    ref.widths = np.array([3.5, np.nan, 3.5])
    with pytest.raises(InputError, match="Reference.widths"):
        check_reference(ref)
    ref.widths = np.array([3.5, 0.0, 3.5])  # the ego lane needs a width; padded lanes may have 0
    with pytest.raises(InputError, match=r"Reference.widths\[1\]"):
        check_reference(ref)


def test_options_from_the_command_line_are_parsed_once_and_checked_against_the_fields():
    from planner import parse_planner_options

    items = ["solver=ipopt", "w_road_slack_sq=null", "accel_bounds=[-5, 2]", "lane_change=false", "horizon=12",
             "margin=1", "margin=0.75"]
    options = parse_planner_options(items)
    assert options == {"solver": "ipopt", "w_road_slack_sq": None, "accel_bounds": [-5, 2], "lane_change": False,
                       "horizon": 12, "margin": 0.75}  # JSON values (a bare word is text), the last one kept
    cfg = make_config(**options)
    assert (cfg.solver, cfg.w_road_slack_sq, cfg.accel_bounds, cfg.lane_change, cfg.horizon, cfg.margin) == (
        "ipopt", None, (-5, 2), False, 12, 0.75)
    assert parse_planner_options([]) == {}


@pytest.mark.parametrize("items, message", [
    (["bogus=1"], "unknown field(s) bogus"),
    (["margin=-1"], "PlannerConfig.margin: must be >= 0, got -1"),
    (["horizon=0"], "PlannerConfig.horizon: must be an integer >= 1, got 0"),
    (["lane_change=1"], "PlannerConfig.lane_change: expected true or false, got 1"),
    (["solver=magic"], "PlannerConfig.solver: expected one of"),
    (["qpsol=riccati", "hessian=exact"], "PlannerConfig.hessian: qpsol 'riccati' takes the Gauss-Newton"),
    (["margin"], "planner option 'margin': expected NAME=VALUE"),
    (["=1"], "planner option '=1': expected NAME=VALUE"),
])
def test_a_bad_option_is_one_line_naming_it(items, message):
    from planner import parse_planner_options

    with pytest.raises(InputError) as err:
        parse_planner_options(items)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_every_field_is_checked_by_its_declaration():
    """A value of the wrong kind is refused for every field, by name: the checks cover the whole config."""
    from planner import config_reference

    for row in config_reference():
        bad = 5 if row["type"] == "str" else "x"
        with pytest.raises(InputError, match=rf"PlannerConfig\.{row['name']}:"):
            make_config(**{row["name"]: bad})


def test_the_reference_table_lists_every_field_with_its_default_unit_and_meaning():
    from dataclasses import fields

    from planner import config_reference
    from planner.config import GROUPS

    rows = config_reference()
    defaults = PlannerConfig()
    assert [r["name"] for r in rows] == [f.name for f in fields(PlannerConfig)]  # each once, grouped in order
    assert [r["group"] for r in rows] == sorted((r["group"] for r in rows), key=GROUPS.index)
    assert {r["group"] for r in rows} == set(GROUPS)
    for r in rows:
        assert set(r) == {"group", "name", "type", "default", "unit", "meaning", "allowed"}
        assert r["default"] == getattr(defaults, r["name"]), r["name"]
        assert len(r["meaning"]) > 15 and isinstance(r["unit"], str) and r["allowed"], r["name"]
        assert "revision" not in r["meaning"].lower() and "since" not in r["meaning"].lower(), r["name"]
    by_name = {r["name"]: r for r in rows}
    assert (by_name["dt"]["unit"], by_name["dt"]["type"], by_name["dt"]["allowed"]) == ("s", "float", "> 0")
    assert by_name["time_budget_ms"]["allowed"] == "> 0 or None"
