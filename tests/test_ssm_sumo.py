"""The project's surrogate safety measures against SUMO's own SSM device on the same SUMO run.

``sumo-braking`` (seed 2: its leader brakes hard four times) is driven by the scripted lane follower
with the backend option ``ssm_output``, which rides SUMO's ``device.ssm`` (TTC, DRAC, every step) on
the ego. The recorded boxes go through :mod:`benchmarks.metrics.ssm`; SUMO's XML is read back and
each of its rows is matched to the recorded step and vehicle.

Tolerance, where both define the measure: TTC within 10 % or 0.2 s, DRAC within 10 % or 0.05 m/s^2
(SUMO writes two decimals). The definitions differ where the vehicles are not lined up in a lane:
SUMO measures gaps along its lanes by encounter type, the project measures boxes moving with their
2-D velocity vectors. So a leader that swerves out of the ego's lane while braking keeps a SUMO TTC
(it is still the leader on SUMO's lane), but is no collision course on boxes once its velocity takes
it clear; and once SUMO counts it in the next lane (an adjacent-lane encounter, no TTC) it can still
overlap the ego's corridor, which the boxes see. The test states how often each happens.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import sim
from benchmarks.metrics.ssm import pair_drac, pair_ttc, ssm_metrics
from common.errors import InputError
from common.timegrid import SIM_DT
from sim.lane_follower import lane_follow_action

FOLLOWING_FOLLOWER, FOLLOWING_LEADER = 2, 3  # SUMO's encounter types: the ego follows / the foe follows


def ttc_close(ours: float, sumo: float) -> bool:
    return abs(ours - sumo) <= max(0.1 * sumo, 0.2)


def drac_close(ours: float, sumo: float) -> bool:
    return abs(ours - sumo) <= max(0.1 * sumo, 0.05)


def _floats(conflict, tag: str) -> list[float]:
    return [math.nan if v == "NA" else float(v.split(",")[0]) for v in conflict.find(tag).get("values").split()]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The recorded run (ego [T, 6], others [T, N, 6], the SUMO id of each column) and SUMO's SSM rows:
    (foe column, step, SUMO's encounter type, SUMO's TTC (inf: none), SUMO's DRAC (NaN: none))."""
    out = tmp_path_factory.mktemp("ssm") / "ssm.xml"
    env = sim.make("sumo-braking", seed=2, ssm_output=str(out))
    obs, info = env.reset(seed=2)
    u = env.unwrapped
    start = u.prerun + u.config["warmup"]  # SUMO's clock at the env's t = 0 (it stamps a step with its start)
    egos, tracks = [], {}
    while True:
        obs, _, terminated, truncated, info = env.step(lane_follow_action(obs))
        ids, states = u._traffic()
        for vid, row in zip(ids.tolist(), states):
            tracks.setdefault(u._sumo_id(vid), {})[len(egos)] = row.copy()
        egos.append(u._ego().copy())
        if terminated or truncated:
            break
    env.close()  # SUMO writes the device's file as it closes
    ego, names = np.array(egos), sorted(tracks)
    others = np.full((len(ego), len(names), 6), np.nan)
    for j, name in enumerate(names):
        for k, row in tracks[name].items():
            others[k, j] = row
    assert len([e for e in info["events"] if e["kind"] == "brake"]) >= 3 and not info["collision"]

    front = ego[:, 0] + ego[:, 4] / 2 * np.cos(ego[:, 2])  # SUMO places vehicles by their front bumper
    rows = []
    for conflict in ET.parse(out).getroot().iter("conflict"):
        assert conflict.get("ego") == "ego"
        times, ego_x = _floats(conflict, "timeSpan"), _floats(conflict, "egoPosition")
        types, ttc, drac = _floats(conflict, "typeSpan"), _floats(conflict, "TTCSpan"), _floats(conflict, "DRACSpan")
        for tau, x, kind, t, d in zip(times, ego_x, types, ttc, drac):
            k = int(round((tau - start) / SIM_DT)) - 1  # row k is the state after step k + 1
            if not 0 <= k < len(ego):
                continue  # the warm-up before t = 0
            assert abs(front[k] - x) < 0.02, (tau, front[k], x)  # the same moment, the same ego
            rows.append((names.index(conflict.get("foe")), k, int(kind), math.inf if math.isnan(t) else t, d))
    return ego, others, names, rows


def test_ttc_and_drac_agree_with_sumos_device_where_both_define_them(run):
    ego, others, _, rows = run
    ttc = pair_ttc(ego, others)
    drac = pair_drac(ego, others, ttc)
    both = [(ttc[k, j], t, drac[k, j], d, kind) for j, k, kind, t, d in rows if math.isfinite(t) and np.isfinite(ttc[k, j])]
    assert len(both) >= 300
    assert {kind for *_, kind in both} >= {FOLLOWING_FOLLOWER, FOLLOWING_LEADER}  # ahead of and behind the ego
    assert sum(t < 3.0 for _, t, *_ in both) >= 10  # the braking leaders: real conflicts, not only far ones
    bad_ttc = [(o, t) for o, t, *_ in both if not ttc_close(o, t)]
    assert not bad_ttc
    with_drac = [(o, d) for _, _, o, d, _ in both if np.isfinite(o) and math.isfinite(d)]
    assert len(with_drac) >= 300
    assert not [(o, d) for o, d in with_drac if not drac_close(o, d)]


def test_min_ttc_and_max_drac_per_pair_agree(run):
    ego, others, names, rows = run
    ttc = pair_ttc(ego, others)
    drac = pair_drac(ego, others, ttc)
    pairs = {j for j, k, _, t, _ in rows if math.isfinite(t) and np.isfinite(ttc[k, j])}
    assert len(pairs) >= 5
    for j in pairs:
        mine = [(ttc[k, j], t, drac[k, j], d) for jj, k, _, t, d in rows
                if jj == j and math.isfinite(t) and np.isfinite(ttc[k, j])]
        assert ttc_close(min(m[0] for m in mine), min(m[1] for m in mine)), names[j]
        assert drac_close(np.nanmax([m[2] for m in mine]), np.nanmax([m[3] for m in mine])), names[j]
    # the run's most critical moment is the same for both: its closest conflict, and ssm_metrics finds it too
    sumo_min = min(t for *_, t, _ in rows)
    sumo_drac = max(d for *_, d in rows if math.isfinite(d))
    m = ssm_metrics(ego, others)
    assert sumo_min < 2.0 and ttc_close(m["min_ttc_s"], sumo_min)
    assert drac_close(m["max_drac_mps2"], sumo_drac)


def test_where_the_definitions_differ_is_rare_and_away_from_conflicts(run):
    """SUMO's conflicts below 3 s are collision courses of the boxes too. The rows only SUMO defines are far
    from a conflict (its lane-based TTC there is 3 s or more: a foe drifting sideways, whose velocity takes
    its box clear); the rows only the boxes define are never SUMO's car-following encounters."""
    ego, others, _, rows = run
    ttc = pair_ttc(ego, others)
    critical = [(j, k) for j, k, _, t, _ in rows if t < 3.0]
    assert critical and all(np.isfinite(ttc[k, j]) for j, k in critical)
    sumo_only = [t for j, k, _, t, _ in rows if math.isfinite(t) and not np.isfinite(ttc[k, j])]
    ours_only = [kind for j, k, kind, t, _ in rows if not math.isfinite(t) and np.isfinite(ttc[k, j])]
    assert len(sumo_only) <= 0.3 * sum(math.isfinite(t) for *_, t, _ in rows)
    assert not ({FOLLOWING_FOLLOWER, FOLLOWING_LEADER} & set(ours_only))


@pytest.mark.parametrize("value, message", [
    (3, "option ssm_output: expected a file path or None, got 3"),
    ("", "option ssm_output: expected a file path or None"),
    (".", "option ssm_output: . is a folder"),
    ("no/such/folder/ssm.xml", "option ssm_output: folder .* does not exist"),
])
def test_a_bad_ssm_output_is_refused_at_make(value, message):
    with pytest.raises(InputError, match=message):
        sim.check_options("sumo-highway", ssm_output=value)
    with pytest.raises(InputError, match=message):
        sim.make("sumo-highway", seed=0, ssm_output=value)
