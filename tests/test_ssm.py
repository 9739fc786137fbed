"""Surrogate safety measures (benchmarks.metrics.ssm) against hand-computed cases and independent checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.metrics.ssm import (
    box_gap,
    impact_speed,
    pair_drac,
    pair_ttc,
    ssm_metrics,
    time_exposed,
    time_integrated,
)
from common.errors import InputError
from common.geometry import box_distance, rect_overlap

DT = 0.1
EGO = (5.0, 2.0)  # length, width
CAR = (4.5, 1.8)


def track(x, y, yaw, speed, size=CAR, steps=10, dt=DT) -> np.ndarray:
    """[steps, 6] constant-velocity rows from (x, y) at t = 0."""
    t = np.arange(steps) * dt
    return np.stack([x + speed * math.cos(yaw) * t, y + speed * math.sin(yaw) * t, np.full(steps, yaw),
                     np.full(steps, speed), np.full(steps, size[0]), np.full(steps, size[1])], 1)


def others(*tracks) -> np.ndarray:
    return np.stack(tracks, 1)


def test_follower_closing_on_its_leader():
    ego = track(0.0, 0.0, 0.0, 20.0, EGO)
    lead = track(20.0, 0.0, 0.0, 15.0)
    gap = 20.0 - 2.5 - 2.25 - 0.5 * np.arange(10)  # bumper to bumper, closing 5 m/s x 0.1 s per step
    ttc = pair_ttc(ego, others(lead))[:, 0]
    np.testing.assert_allclose(ttc, gap / 5.0, rtol=1e-12)  # 3.05 .. 2.15 s
    np.testing.assert_allclose(pair_drac(ego, others(lead))[:, 0], 5.0**2 / (2 * gap), rtol=1e-12)
    np.testing.assert_allclose(box_gap(ego[:, None], others(lead))[:, 0], gap, rtol=1e-12)
    m = ssm_metrics(ego, others(lead), dt=DT)
    assert m["min_ttc_s"] == pytest.approx(10.75 / 5.0)  # the last step; centre distance would give 3.1
    assert m["max_drac_mps2"] == pytest.approx(25.0 / (2 * 10.75))
    assert m["min_gap_m"] == pytest.approx(10.75)
    assert m["tet_s"] == 0.0 and m["tit_s2"] == 0.0 and m["impact_speed_mps"] is None
    # at a 2.5 s threshold steps 6..9 are exposed (TTC 2.45 .. 2.15 s)
    m25 = ssm_metrics(ego, others(lead), dt=DT, ttc_threshold=2.5)
    assert m25["tet_s"] == pytest.approx(0.4)
    assert m25["tit_s2"] == pytest.approx(DT * sum(2.5 - g / 5.0 for g in gap[6:]))


def test_max_drac_is_taken_over_conflicts_only():
    # a fast car 120 m behind in the next lane drifting toward the ego's lane at 0.45 m/s: extrapolated, a
    # collision course 4 s out with a high DRAC (30 m/s closing); the real conflict is the leader's
    ego = track(0.0, 0.0, 0.0, 5.0, EGO, steps=1)
    drift = math.asin(0.45 / 35.0)
    far = track(-120.0, 3.7, -drift, 35.0, steps=1)
    lead = track(12.0, 0.0, 0.0, 2.0, steps=1)  # gap 7.25 m, closing 3 m/s: TTC 2.42 s
    traffic = others(far, lead)
    ttc, drac = pair_ttc(ego, traffic)[0], pair_drac(ego, traffic)[0]
    corner_y = 3.7 - 2.25 * math.sin(drift) - 0.9 * math.cos(drift)  # its front-right corner meets y = 1
    assert ttc[0] == pytest.approx((corner_y - 1.0) / 0.45, rel=1e-9) and drac[0] > drac[1]
    m = ssm_metrics(ego, traffic)
    assert m["min_ttc_s"] == pytest.approx(7.25 / 3.0)
    assert m["max_drac_mps2"] == pytest.approx(9.0 / (2 * 7.25))
    assert ssm_metrics(ego, others(far))["max_drac_mps2"] is None


def test_diverging_parallel_and_passing_vehicles_have_no_ttc():
    ego = track(0.0, 0.0, 0.0, 20.0, EGO)
    pulling_away = track(30.0, 0.0, 0.0, 25.0)
    falling_behind = track(-20.0, 0.0, 0.0, 15.0)
    beside_same_speed = track(0.0, 3.5, 0.0, 20.0)
    overtaking_in_next_lane = track(-15.0, -3.5, 0.0, 30.0)  # closes in x, but never in y: no course
    traffic = others(pulling_away, falling_behind, beside_same_speed, overtaking_in_next_lane)
    assert np.isinf(pair_ttc(ego, traffic)).all()
    assert np.isnan(pair_drac(ego, traffic)).all()
    m = ssm_metrics(ego, traffic)
    assert m["min_ttc_s"] is None and m["max_drac_mps2"] is None
    assert m["tet_s"] == 0.0 and m["tit_s2"] == 0.0
    assert m["min_gap_m"] == pytest.approx(3.5 - 1.0 - 0.9)  # the car beside, box to box


def test_lane_change_at_an_angle():
    # a car beside the ego, centres level, drifts into the ego's lane at 0.3 rad: its front-right
    # corner, the lowest point of its box, meets the ego's left side (y = 1) first
    yaw, v = -0.3, 20.0
    ego = track(0.0, 0.0, 0.0, v, EGO, steps=1)
    cutter = track(0.0, 4.0, yaw, v, steps=1)
    corner_y = 4.0 + 2.25 * math.sin(yaw) - 0.9 * math.cos(yaw)
    expected = (corner_y - 1.0) / (v * math.sin(-yaw))
    corner_x_at_contact = 2.25 * math.cos(yaw) + 0.9 * math.sin(-yaw) + v * (math.cos(yaw) - 1.0) * expected
    assert abs(corner_x_at_contact) < 2.5  # (so the contact is on the ego's side, as assumed)
    ttc = pair_ttc(ego, cutter[:, None])[0, 0]
    assert ttc == pytest.approx(expected, rel=1e-9)
    closing = v * math.hypot(math.cos(yaw) - 1.0, math.sin(yaw))
    assert pair_drac(ego, cutter[:, None])[0, 0] == pytest.approx(closing / (2 * expected), rel=1e-9)
    # a constant-velocity check on boxes: overlapping just after, not just before
    for t, overlaps in ((expected - 1e-6, False), (expected + 1e-6, True)):
        a, b = track(0.0, 0.0, 0.0, v, EGO, steps=1), track(0.0, 4.0, yaw, v, steps=1)
        a[0, 0] += v * t
        b[0, :2] += v * t * np.array([math.cos(yaw), math.sin(yaw)])
        assert bool(box_gap(a, b)[0] == 0.0) is overlaps


def test_crossing_conflict_by_hand():
    # the other crosses the ego's path heading -y at 3 m/s: in y its box (4 m long) reaches the ego's side
    # at t = (6 - 2 - 1) / 3 = 1 s; in x the boxes overlap for t in [0.65, 1.35]: TTC = 1 s
    ego = track(0.0, 0.0, 0.0, 10.0, EGO, steps=1)
    crossing = track(10.0, 6.0, -math.pi / 2, 3.0, size=(4.0, 2.0), steps=1)
    assert pair_ttc(ego, crossing[:, None])[0, 0] == pytest.approx(1.0, rel=1e-9)
    # 4 m further along x it reaches the ego's path later: x overlaps for t in [1.05, 1.75], so TTC = 1.05 s
    late = track(14.0, 6.0, -math.pi / 2, 3.0, size=(4.0, 2.0), steps=1)
    assert pair_ttc(ego, late[:, None])[0, 0] == pytest.approx(1.05, rel=1e-9)
    missed = track(0.0, 6.0, -math.pi / 2, 3.0, size=(4.0, 2.0), steps=1)  # the ego is past before it arrives
    assert np.isinf(pair_ttc(ego, missed[:, None])[0, 0])


def test_overlapping_boxes_gap_zero_and_impact_speed():
    ego = track(0.0, 0.0, 0.0, 10.0, EGO, steps=1)
    side = track(3.0, 0.5, math.pi / 2, 5.0, steps=1)  # across the ego's front corner
    assert box_gap(ego, side)[0] == 0.0
    assert pair_ttc(ego, side[:, None])[0, 0] == 0.0
    assert np.isnan(pair_drac(ego, side[:, None])[0, 0])  # undefined once they touch
    assert impact_speed(ego, side[:, None]) == pytest.approx(math.hypot(10.0, 5.0))
    m = ssm_metrics(ego, side[:, None], collided=True)
    assert m["min_gap_m"] == 0.0 and m["min_ttc_s"] == 0.0
    assert m["impact_speed_mps"] == pytest.approx(math.hypot(10.0, 5.0))
    assert m["tet_s"] == pytest.approx(DT) and m["tit_s2"] == pytest.approx(1.5 * DT)
    assert ssm_metrics(ego, side[:, None], collided=False)["impact_speed_mps"] is None


def test_impact_speed_is_taken_at_the_first_overlap():
    # the ego brakes into a stopped car whose rear is at x = 7.5: its front (x + 2.5) reaches it at step 3
    x, v = [0.0, 2.0, 4.0, 5.5, 6.5], [20.0, 20.0, 15.0, 10.0, 8.0]
    ego = np.array([[xi, 0.0, 0.0, vi, *EGO] for xi, vi in zip(x, v)])
    stopped = track(10.0, 0.0, 0.0, 0.0, size=(5.0, 2.0), steps=5)
    m = ssm_metrics(ego, stopped[:, None], collided=True)
    assert m["impact_speed_mps"] == pytest.approx(10.0)
    assert m["min_ttc_s"] == 0.0 and m["min_gap_m"] == 0.0
    # a collision the boxes do not show (a road object): the ego's own speed at the end
    far = track(100.0, 0.0, 0.0, 0.0, steps=5)
    assert ssm_metrics(ego, far[:, None], collided=True)["impact_speed_mps"] == pytest.approx(8.0)
    assert ssm_metrics(ego, np.zeros((5, 0, 6)), collided=True)["impact_speed_mps"] == pytest.approx(8.0)


def test_tet_and_tit_on_a_constructed_series():
    ttc = np.array([np.inf, 2.0, 1.4, 1.0, 0.5, 1.6, np.inf])
    assert time_exposed(ttc, 0.1, 1.5) == pytest.approx(0.3)
    assert time_integrated(ttc, 0.1, 1.5) == pytest.approx((0.1 + 0.5 + 1.0) * 0.1)
    assert time_exposed(ttc, 0.2, 2.5) == pytest.approx(5 * 0.2)
    assert time_integrated(np.array([0.0]), 0.1, 1.5) == pytest.approx(0.15)  # an overlap counts in full


def test_absent_vehicles_are_ignored():
    ego = track(0.0, 0.0, 0.0, 20.0, EGO)
    lead = track(30.0, 0.0, 0.0, 15.0)
    ghost = np.full_like(lead, np.nan)  # never present
    base = ssm_metrics(ego, others(lead))
    assert ssm_metrics(ego, others(lead, ghost)) == base
    # a car on the ego's spot, present only at steps 0-4 and NaN after: those steps are gone from the run
    crash = track(0.0, 0.0, 0.0, 20.0)
    crash[5:] = np.nan
    ttc = pair_ttc(ego, others(lead, crash))
    assert (ttc[:5, 1] == 0.0).all() and np.isinf(ttc[5:, 1]).all()
    lead_gone = lead.copy()
    lead_gone[5:, 3] = np.nan  # one NaN field is enough to be absent
    m = ssm_metrics(ego, others(lead_gone))
    assert m["min_ttc_s"] == pytest.approx((25.25 - 0.5 * 4) / 5.0)  # the last step it is present
    assert m["min_gap_m"] == pytest.approx(25.25 - 0.5 * 4)
    ego_gone = ego.copy()
    ego_gone[5:] = np.nan
    assert ssm_metrics(ego_gone, others(lead))["min_ttc_s"] == pytest.approx(m["min_ttc_s"])
    empty = ssm_metrics(ego, others(ghost))
    assert empty["min_gap_m"] is None and empty["min_ttc_s"] is None and empty["max_drac_mps2"] is None


def test_box_gap_is_between_boxes_not_centres():
    ego = track(0.0, 0.0, 0.0, 0.0, (4.0, 2.0), steps=1)
    beside = track(0.0, 3.0, 0.0, 0.0, steps=1)
    assert box_gap(ego, beside)[0] == pytest.approx(3.0 - 1.0 - 0.9)  # centres are 3 m apart
    diamond = track(5.0, 0.0, math.pi / 4, 0.0, (2.0, 2.0), steps=1)  # a corner points at the ego's front
    assert box_gap(ego, diamond)[0] == pytest.approx(3.0 - math.sqrt(2.0))  # not 2 (unrotated), not 5


def test_box_gap_matches_the_scalar_geometry_on_random_boxes():
    rng = np.random.default_rng(7)
    a = np.column_stack([rng.uniform(-2, 2, (300, 2)), rng.uniform(-3, 3, 300), np.zeros(300),
                         rng.uniform(2, 6, 300), rng.uniform(1, 3, 300)])
    b = np.column_stack([rng.uniform(-8, 8, (300, 2)), rng.uniform(-3, 3, 300), np.zeros(300),
                         rng.uniform(2, 6, 300), rng.uniform(1, 3, 300)])
    got = box_gap(a, b)
    want = [box_distance(p[[0, 1, 2, 4, 5]], q[[0, 1, 2, 4, 5]]) for p, q in zip(a, b)]
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert (got == 0).sum() > 10 and (got > 0).sum() > 100  # both kinds of pair were drawn


def test_ttc_matches_a_fine_time_scan_on_random_pairs():
    """The first overlap under constant velocities, found by scanning t in 1 ms steps with the
    collision test of common.geometry: the analytic TTC lies within one scan step of it."""
    rng = np.random.default_rng(3)
    scan = np.arange(0.0, 10.0, 1e-3)
    hits = 0
    for _ in range(120):
        ego = np.array([0.0, 0.0, rng.uniform(-0.4, 0.4), rng.uniform(0, 25), *EGO])
        other = np.array([*rng.uniform(-25, 25, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 25), *CAR])
        ttc = pair_ttc(ego[None], other[None, None])[0, 0]
        rel_v = other[3] * np.array([np.cos(other[2]), np.sin(other[2])]) - ego[3] * np.array(
            [np.cos(ego[2]), np.sin(ego[2])])
        boxes = np.column_stack([other[:2] + scan[:, None] * rel_v, np.tile(other[[2, 4, 5]], (len(scan), 1))])
        overlap = rect_overlap(ego[[0, 1, 2, 4, 5]], boxes)
        if overlap.any():
            hits += 1
            assert scan[np.argmax(overlap)] - 1e-3 - 1e-9 <= ttc <= scan[np.argmax(overlap)] + 1e-9
        else:
            assert ttc > scan[-1]
    assert hits >= 10


@pytest.mark.parametrize("ego_shape, others_shape", [((10, 5), (10, 2, 6)), ((10, 6), (9, 2, 6)),
                                                      ((10, 6), (10, 6))])
def test_bad_shapes_are_input_errors(ego_shape, others_shape):
    with pytest.raises(InputError, match="ssm_metrics: (ego|others)"):
        ssm_metrics(np.zeros(ego_shape), np.zeros(others_shape))
