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
