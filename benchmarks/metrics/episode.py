"""Metric functions of one recorded trajectory (:class:`~benchmarks.engine.rollout.EpisodeLog`).

Each function takes the log (the ego's and every other vehicle's boxes at every 0.1 s step, the
events, the collision facts of the last info, the agent's stats) and returns a dict of row
fields; :data:`REGISTRY` declares each one's fields and their aggregation into the results row
(:mod:`benchmarks.metrics.registry`), and :data:`METRICS` lists the functions in row order.
Non-finite values become None (JSON).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from benchmarks.metrics import ssm
from benchmarks.metrics.registry import Mean, Metric, Percentiles, Rate, Ratio, Shares, Tally
from common.timegrid import FRAME_DT, FUTURE_FRAMES, SIM_DT
from planner.types import PLAN_STATUSES

if TYPE_CHECKING:
    from benchmarks.engine.rollout import EpisodeLog

MET_RADIUS = 30.0  # m: a vehicle closer than this (centre to centre) at some step counts as "met"
NEAR_MISS_TTC = ssm.TTC_THRESHOLD  # s: a step with a box TTC below this is a near miss
SLOW_FRACTION = 0.5  # the cost side counts the time below this fraction of the speed limit
EVENT_LEAD_S = 1.5  # s before an event's start from which the in-loop coverage counts its vehicle's futures


def finite(x: float | None) -> float | None:
    """JSON-safe number: None for inf / NaN."""
    return float(x) if x is not None and math.isfinite(x) else None


def percentile(values, q: float) -> float:
    """The q-th percentile of ``values`` (NaN when empty)."""
    return float(np.percentile(values, q)) if len(values) else math.nan


def outcome(log: EpisodeLog) -> dict:
    """How the run ended: length, collision (time, partner and its style, kind, fault), off-road, progress."""
    last, steps = log.last, log.steps
    partner = last.get("collision_with")
    collided = bool(last.get("collision", False))
    hit = collided and partner is not None
    progress = float(last.get("progress", 0.0)) - float(log.first_info.get("progress", 0.0))
    return {
        "steps": steps, "sim_time_s": round(steps * SIM_DT, 3), "terminated": log.terminated,
        "collision": collided,
        "collision_time_s": round(float(last.get("time", steps * SIM_DT)), 3) if collided else None,
        "collision_with": int(partner) if hit else None,
        "collision_with_style": log.labels.get(int(partner), "unknown") if hit else None,
        "collision_kind": last.get("collision_kind") if collided else None,
        "at_fault": bool(last.get("at_fault", False)) if collided else False,
        "offroad": bool(last.get("offroad", False)),
        "progress_m": progress,
        # the simulator's own collision claims that the box-overlap test did not confirm (not collisions)
        "unconfirmed_collision_reports": log.unconfirmed_reports,
    }


def speed(log: EpisodeLog) -> dict:
    """Mean ego speed (m/s) over the steps, and the time spent below half the speed limit (s)."""
    v, limit = log.ego[1:, 3], log.speed_limits[1:]
    return {"mean_speed": float(np.mean(v)) if v.size else 0.0,
            "slow_time_s": round(float(SIM_DT * np.count_nonzero(v < SLOW_FRACTION * limit)), 3)}


def surrogate_safety(log: EpisodeLog) -> dict:
    """min TTC, TET, TIT, max DRAC, min gap and impact speed from the boxes (:mod:`benchmarks.metrics.ssm`),
    the minimum centre distance, and near misses (steps with a box TTC below NEAR_MISS_TTC)."""
    ego = log.ego
    _, others = log.others()
    out = ssm.ssm_metrics(ego, others, dt=SIM_DT, collided=bool(log.last.get("collision", False)))
    ttc = ssm.pair_ttc(ego, others).min(axis=1, initial=np.inf) if others.shape[1] else np.full(len(ego), np.inf)
    below = ttc[1:] < NEAR_MISS_TTC
    events = int(below[0]) + int(np.sum(below[1:] & ~below[:-1])) if below.size else 0
    dist = np.linalg.norm(others[..., :2] - ego[:, None, :2], axis=-1) if others.shape[1] else np.full((len(ego), 1), np.nan)
    return {**out,
            "min_distance_m": finite(float(np.nanmin(dist))) if np.isfinite(dist).any() else None,
            "near_miss": bool(np.any(below)), "near_miss_events": events, "near_miss_steps": int(np.sum(below))}


def comfort(log: EpisodeLog) -> dict:
    """RMS and maximum |longitudinal jerk| (m/s^3) from the ego speed at 10 Hz (None below 3 steps)."""
    v = log.ego[:, 3]
    if v.size < 4:
        return {"jerk_rms": None, "max_abs_jerk_mps3": None}
    jerk = np.diff(v[1:], n=2) / SIM_DT**2
    return {"jerk_rms": finite(float(np.sqrt(np.mean(jerk**2)))), "max_abs_jerk_mps3": finite(float(np.max(np.abs(jerk))))}


def planning(log: EpisodeLog) -> dict:
    """The agent's own figures (``episode_stats``): solve and predict times, fallbacks, plan statuses."""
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
        "agent_errors": dict(st.get("agent_errors") or {}),
        "solve_ms": [round(x, 2) for x in solve],
        "predict_ms": [round(x, 2) for x in predict],
    }


def styles_met(log: EpisodeLog) -> dict:
    """Vehicles met (within MET_RADIUS) per style label, the mean aggressiveness met, the dominant style."""
    ids, others = log.others()
    ego = log.ego
    near = np.linalg.norm(others[..., :2] - ego[:, None, :2], axis=-1) < MET_RADIUS if len(ids) else np.zeros((0, 0))
    exposure = {int(v): int(n) for v, n in zip(ids.tolist(), near[1:].sum(axis=0).tolist()) if n} if len(ids) else {}
    counts: dict[str, int] = {}
    steps: dict[str, int] = {}
    for vid, n in exposure.items():
        lab = log.labels.get(vid, "unknown")
        counts[lab] = counts.get(lab, 0) + 1
        steps[lab] = steps.get(lab, 0) + n
    aggr = [log.styles[v] for v in exposure if v in log.styles]
    return {
        "styles_met": counts,
        "style_exposure_steps": steps,
        "aggressiveness_met": finite(float(np.mean(aggr))) if aggr else None,
        # the style the ego spent most vehicle-steps near; the grouping for "by driver style met"
        "dominant_style": max(steps, key=lambda s: (steps[s], s)) if steps else "none",
    }


def in_loop_coverage(log: EpisodeLog) -> dict:
    """minADE (m) of the K futures the planner used for each event's vehicle against its realised path.

    For every prediction the agent made (``agent.prediction_log``: step, ids, futures [A, K, 12, 2])
    from EVENT_LEAD_S before an event's start to its end, the realised positions at the same 0.5 s
    frames (those inside the recorded run) are compared with each of the K futures; the row holds the
    mean over those predictions of the smallest of the K average displacements. None for agents that
    record no predictions, and without a fired event.
    """
    record = getattr(log.agent, "prediction_log", None)
    events = log.last.get("events") or []
    if not record or not events:
        return {"in_loop_min_ade_m": None, "in_loop_predictions": 0}
    duration = log.event_duration or 0.0
    per_frame = int(round(FRAME_DT / SIM_DT))
    ades = []
    for ev in events:
        vid = ev["vehicle"]
        real = log.track(vid)[:, :2]
        for step, ids, futures in record:
            t = log.start_time + step * SIM_DT
            hit = np.flatnonzero(ids == vid)
            if not len(hit) or not ev["time"] - EVENT_LEAD_S - 1e-6 <= t <= ev["time"] + duration + 1e-6:
                continue
            rows = step + per_frame * np.arange(1, FUTURE_FRAMES + 1)
            keep = rows < len(real)
            if not keep.any():
                continue
            truth = real[rows[keep]]
            ok = np.isfinite(truth).all(-1)
            if not ok.any():
                continue
            err = np.linalg.norm(futures[hit[0]][:, keep][:, ok] - truth[ok], axis=-1).mean(-1)  # [K]
            ades.append(float(err.min()))
    return {"in_loop_min_ade_m": finite(float(np.mean(ades))) if ades else None, "in_loop_predictions": len(ades)}


def collision_kind_label(row: dict) -> str | None:
    """A collided episode's kind, ``" (not at fault)"`` appended when the ego was not at fault."""
    if not row.get("collision"):
        return None
    return f"{row.get('collision_kind') or 'unknown'}{'' if row.get('at_fault') else ' (not at fault)'}"


def partner_style_label(row: dict) -> str | None:
    """A collided episode's partner's style label (``unknown`` without one)."""
    return (row.get("collision_with_style") or "unknown") if row.get("collision") else None


_QUANTILES = (("median", 50.0), ("p95", 95.0))

# each metric, the episode-row fields it returns and how they aggregate into a results row
REGISTRY = (
    Metric(outcome, ("steps", "sim_time_s", "terminated", "collision", "collision_time_s", "collision_with",
                     "collision_with_style", "collision_kind", "at_fault", "offroad", "progress_m",
                     "unconfirmed_collision_reports"),
           (Rate("collision", rate="collision_rate", count="collisions", interval="collision"),
            Rate("at_fault", rate="at_fault_rate", count="at_fault_collisions", interval="at_fault"),
            Tally("collision_kinds", collision_kind_label, ("collision", "collision_kind", "at_fault")),
            Tally("collision_partner_styles", partner_style_label, ("collision", "collision_with_style")),
            Rate("offroad", rate="offroad_rate"),
            Mean("progress_m"),
            # episodes in which the simulator claimed a collision that no box overlap confirmed
            Rate("unconfirmed_collision_reports", count="unconfirmed_collision_claims"))),
    Metric(speed, ("mean_speed", "slow_time_s"), (Mean("mean_speed"), Mean("slow_time_s"))),
    Metric(surrogate_safety, ("min_ttc_s", "tet_s", "tit_s2", "max_drac_mps2", "min_gap_m", "impact_speed_mps",
                              "min_distance_m", "near_miss", "near_miss_events", "near_miss_steps"),
           (Percentiles("min_ttc_s", (("p5", 5.0), ("median", 50.0)), missing=math.inf),  # None: never on course
            Mean("tet_s"), Mean("tit_s2"), Mean("max_drac_mps2"), Mean("min_gap_m"),
            Mean("impact_speed_mps"),  # over the collided episodes (None without a collision)
            Mean("min_distance_m"),
            Rate("near_miss", rate="near_miss_rate"),
            Mean("near_miss_events", column="near_miss_events_mean", interval=False))),
    Metric(comfort, ("jerk_rms", "max_abs_jerk_mps3"), (Mean("jerk_rms"), Mean("max_abs_jerk_mps3"))),
    Metric(planning, ("plans", "solve_ms_median", "solve_ms_p95", "fallbacks", "plan_statuses", "predictions",
                      "predict_ms_median", "predict_non_finite", "agent_errors", "solve_ms", "predict_ms"),
           # solve and predict times pooled over every plan / prediction of the cell
           (Percentiles("solve_ms", _QUANTILES, pooled=True, digits=2),
            Ratio("fallbacks", per="plans", column="fallback_rate"),
            # per cause (a status that is not the planner's own plan), the share of all plans
            Shares("plan_statuses", per="plans", column="fallback_causes", exclude=PLAN_STATUSES),
            Shares("plan_statuses", per="plans", column="soft_rate", key="soft"),
            Shares("plan_statuses", per="plans", column="stop_rate", key="stop"),
            Percentiles("predict_ms", _QUANTILES, pooled=True, digits=2))),
    Metric(styles_met, ("styles_met", "style_exposure_steps", "aggressiveness_met", "dominant_style"),
           (Mean("aggressiveness_met", interval=False),)),
    Metric(in_loop_coverage, ("in_loop_min_ade_m", "in_loop_predictions"), (Mean("in_loop_min_ade_m"),)),
)
METRICS = tuple(m.fn for m in REGISTRY)  # the metric functions, in row order


def episode_metrics(log: EpisodeLog) -> dict:
    """Every metric's fields for one episode or branch."""
    row: dict = {}
    for metric in METRICS:
        row.update(metric(log))
    return row
