"""Episode metrics: small functions of an :class:`~benchmarks.engine.rollout.EpisodeLog`, one row's fields each.

Every function in :data:`METRICS` takes the log and returns a dict of ``episodes.jsonl``
fields; :func:`episode_metrics` merges them in order. Non-finite values become None (JSON).
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.engine.rollout import EpisodeLog
from benchmarks.study.stats import percentile
from common.timegrid import SIM_DT

NEAR_MISS_TTC = 1.5  # s: a step with TTC below this is a near miss


def finite(x: float | None) -> float | None:
    """JSON-safe number: None for inf / NaN."""
    return float(x) if x is not None and math.isfinite(x) else None


def outcome(log: EpisodeLog) -> dict:
    """How the episode ended: length, collision (time, partner and its style), off-road, progress."""
    last, steps = log.last, log.steps
    partner = last.get("collision_with")
    collided = bool(last.get("collision", False))
    hit = collided and partner is not None
    return {
        "steps": steps, "sim_time_s": round(steps * SIM_DT, 3), "terminated": log.terminated,
        "collision": collided,
        "collision_time_s": round(float(last.get("time", steps * SIM_DT)), 3) if collided else None,
        "collision_with": int(partner) if hit else None,
        "collision_with_style": log.labels.get(int(partner), "unknown") if hit else None,
        "collision_kind": last.get("collision_kind") if collided else None,
        "at_fault": bool(last.get("at_fault", False)) if collided else False,
        "offroad": bool(last.get("offroad", False)),
        "progress_m": float(last.get("progress", 0.0)),
        # the simulator's own collision claims that the box-overlap test did not confirm (not collisions)
        "unconfirmed_collision_reports": log.unconfirmed_reports,
    }


def mean_speed(log: EpisodeLog) -> dict:
    return {"mean_speed": float(np.mean(log.speeds)) if log.speeds else 0.0}


def safety(log: EpisodeLog) -> dict:
    """Closest approach: minimum TTC and distance, and near misses (TTC below NEAR_MISS_TTC)."""
    below = np.asarray(log.ttc) < NEAR_MISS_TTC
    events = int(below[0]) + int(np.sum(below[1:] & ~below[:-1])) if below.size else 0
    return {
        "min_ttc_s": finite(min(log.ttc, default=math.inf)),
        "min_distance_m": finite(min(log.dist, default=math.inf)),
        "near_miss": bool(np.any(below)),
        "near_miss_events": events,
        "near_miss_steps": int(np.sum(below)),
    }


def jerk_rms(log: EpisodeLog) -> dict:
    """RMS longitudinal jerk (m/s^3) from the ego speed at 10 Hz (None below 3 steps)."""
    v = np.asarray(log.speeds)
    if v.size < 3:
        return {"jerk_rms": None}
    jerk = np.diff(v, n=2) / SIM_DT**2
    return {"jerk_rms": finite(float(np.sqrt(np.mean(jerk**2))))}


def planning(log: EpisodeLog) -> dict:
    """The agent's own figures (``episode_stats``): solve and predict times, fallbacks."""
    st = log.agent_stats
    solve, predict = list(st.get("solve_ms", [])), list(st.get("predict_ms", []))
    return {
        "plans": len(solve),
        "solve_ms_median": finite(percentile(solve, 50)),
        "solve_ms_p95": finite(percentile(solve, 95)),
        "fallbacks": int(st.get("fallbacks", 0)),
        "plan_statuses": {str(k): int(v) for k, v in (st.get("plan_statuses") or {}).items()},
        "predictions": len(predict),
        "predict_ms_median": finite(percentile(predict, 50)),
        "predict_non_finite": int(st.get("predict_non_finite", 0)),
        "solve_ms": [round(x, 2) for x in solve],
        "predict_ms": [round(x, 2) for x in predict],
    }


def styles_met(log: EpisodeLog) -> dict:
    """Vehicles met per style label, the mean aggressiveness met, and the dominant style."""
    counts: dict[str, int] = {}
    steps: dict[str, int] = {}
    for vid, n in log.exposure.items():
        lab = log.labels.get(vid, "unknown")
        counts[lab] = counts.get(lab, 0) + 1
        steps[lab] = steps.get(lab, 0) + n
    aggr = [log.styles[v] for v in log.exposure if v in log.styles]
    return {
        "styles_met": counts,
        "style_exposure_steps": steps,
        "aggressiveness_met": finite(float(np.mean(aggr))) if aggr else None,
        # the style the ego spent most vehicle-steps near; the grouping for "by driver style met"
        "dominant_style": max(steps, key=lambda s: (steps[s], s)) if steps else "none",
    }


METRICS = (outcome, mean_speed, safety, jerk_rms, planning, styles_met)


def episode_metrics(log: EpisodeLog) -> dict:
    """Every metric's fields for one episode."""
    row: dict = {}
    for metric in METRICS:
        row.update(metric(log))
    return row
