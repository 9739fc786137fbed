"""Evaluation metrics against hand-built cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from predictor import metrics


def test_min_ade_fde_picks_best_sample_per_agent():
    gt = np.zeros((2, 12, 2))
    pred = np.zeros((2, 3, 12, 2))
    pred[0, 0, :, 0] = 3.0  # agent 0: samples off by 3, 1, 2 m
    pred[0, 1, :, 0] = 1.0
    pred[0, 2, :, 0] = 2.0
    pred[1, :, -1, 1] = [4.0, 5.0, 6.0]  # agent 1: only the last frame is off
    ade, fde = metrics.min_ade_fde(pred, gt)
    np.testing.assert_allclose(ade, [1.0, 4.0 / 12])
    np.testing.assert_allclose(fde, [1.0, 4.0])


def test_monotonic_traversal_has_no_violation():
    vel = np.tile(np.linspace(1.0, 9.0, 9), (6, 1)) + np.arange(6)[:, None]
    vr = metrics.violation_rates(vel, window=np.array([0, 0, 1, 1, 2, 2]), scene=np.array(list("aabbcc")))
    assert vr["vr_agent"] == vr["vr_minibatch"] == vr["vr_scene"] == 0.0


def test_equal_levels_are_no_violation():
    assert metrics.violating_pairs(np.ones((1, 9)))[0] == 0


def test_one_swapped_pair_gives_exact_fractions():
    # 8 agents in 4 windows in 2 scenes; agent 5 (window 2, scene "b") has levels 3 and 4 swapped
    vel = np.tile(np.arange(9.0), (8, 1))
    vel[5, [3, 4]] = vel[5, [4, 3]]
    window = np.array([0, 0, 1, 1, 2, 2, 3, 3])
    scene = np.array(["a", "a", "a", "a", "b", "b", "b", "b"])
    assert metrics.violating_pairs(vel).tolist() == [0, 0, 0, 0, 0, 1, 0, 0]
    vr = metrics.violation_rates(vel, window, scene)
    assert vr["vr_agent"] == pytest.approx(1 / 8)
    assert vr["vr_minibatch"] == pytest.approx(1 / 4)
    assert vr["vr_scene"] == pytest.approx(1 / 2)
    assert (vr["violating_agents"], vr["violating_windows"], vr["violating_scenes"]) == (1, 1, 1)


def test_non_adjacent_violation_counts_every_pair():
    # a drop at the top level below all others: 8 violating pairs (with each lower level)
    vel = np.arange(9.0)[None].copy()
    vel[0, 8] = -1.0
    assert metrics.violating_pairs(vel)[0] == 8


def test_traversal_velocity_stats():
    vel = np.array([[1.0, 2.0, 3.0], [2.0, 2.5, 5.0]])
    s = metrics.traversal_velocity_stats(vel)
    assert s["vel_min"] == pytest.approx(1.5)
    assert s["vel_max"] == pytest.approx(4.0)
    assert s["monotonic"] is True
    # the split mean must rise strictly: a flat step is not monotonic
    assert metrics.traversal_velocity_stats(np.array([[1.0, 1.0, 2.0]]))["monotonic"] is False
    # one agent going down is fine while the mean still rises
    assert metrics.traversal_velocity_stats(np.array([[1.0, 0.5, 2.0], [1.0, 3.0, 4.0]]))["monotonic"] is True


@pytest.mark.parametrize("a,b", [(2.0, 5.0), (30.0, 3.0), (0.7, 0.9), (400.0, 600.0)])
def test_beta_fit_recovers_parameters(a, b):
    x = np.random.default_rng(0).beta(a, b, size=20000)
    fa, fb = metrics.fit_beta(x)
    assert fa == pytest.approx(a, rel=0.05) and fb == pytest.approx(b, rel=0.05)


def test_beta_fit_survives_values_at_the_boundary():
    x = np.random.default_rng(1).beta(2.0, 2.0, size=2000)
    x[:5] = 0.0
    x[5:10] = 1.0
    fa, fb = metrics.fit_beta(x)
    assert np.isfinite(fa) and np.isfinite(fb) and 0 < fa < 3 and 0 < fb < 3


def test_beta_mode():
    assert metrics.beta_mode(3.0, 3.0) == pytest.approx(0.5)
    assert metrics.beta_mode(2.0, 5.0) == pytest.approx(0.2)
    assert metrics.beta_mode(0.5, 2.0) == 0.0 and metrics.beta_mode(2.0, 0.5) == 1.0


def test_jsd_identical_symmetric_bounded():
    p, q = (2.0, 5.0), (6.0, 2.0)
    assert metrics.js_divergence_beta(p, p) == pytest.approx(0.0, abs=1e-6)
    assert metrics.js_divergence_beta(p, q) == pytest.approx(metrics.js_divergence_beta(q, p), rel=1e-6)
    assert 0.0 < metrics.js_divergence_beta(p, q) < np.log(2)
    # disjoint, sharply peaked Betas reach the bound ln 2
    far = metrics.js_divergence_beta((1000.0, 9000.0), (9000.0, 1000.0))
    assert far == pytest.approx(np.log(2), abs=1e-3)


def test_jsd_matches_monte_carlo():
    p, q = (2.0, 5.0), (5.0, 3.0)
    rng = np.random.default_rng(2)
    from scipy import stats

    def kl_to_mix(s, d):  # KL(d || m) estimated from samples s of d
        lm = np.logaddexp(stats.beta.logpdf(s, *p), stats.beta.logpdf(s, *q)) - np.log(2)
        return np.mean(stats.beta.logpdf(s, *d) - lm)

    mc = 0.5 * kl_to_mix(rng.beta(*p, 400000), p) + 0.5 * kl_to_mix(rng.beta(*q, 400000), q)
    assert metrics.js_divergence_beta(p, q) == pytest.approx(mc, abs=3e-3)


def test_encoder_metrics_perfect_and_uninformative_encoders():
    rng = np.random.default_rng(3)
    levels = metrics.TRAVERSAL_LEVELS
    # a near-perfect encoder: each level's latents concentrate at that level
    sharp = np.stack([rng.beta(z * 400, (1 - z) * 400, 3000) for z in levels], 1)  # [A, 9]
    good = metrics.encoder_metrics(sharp)
    assert good["mode_dev"] < 0.01
    assert good["jsd"] > 0.5
    assert good["loglik_mode"] > 9 * 2.0
    assert len(good["beta_fits"]) == 9
    # an encoder that ignores the level: same distribution everywhere
    flat = rng.beta(2.0, 2.0, (3000, 9))
    bad = metrics.encoder_metrics(flat)
    assert bad["jsd"] < 0.01
    assert bad["mode_dev"] > 0.15
    assert bad["loglik_mode"] < good["loglik_mode"]


def test_semantic_metrics_still_there():
    past = torch.zeros(1, 4, 2)
    fut = torch.stack([torch.arange(1, 13) * 1.0, torch.zeros(12)], -1)[None]  # 1 m per 0.5 s step
    assert metrics.SEMANTIC_METRICS["average_velocity"](past, fut).item() == pytest.approx(2.0)


def test_violation_profile_says_where_and_how_large_the_falls_are():
    metric = np.array([[0.0, 1.0, 2.0, 3.0],  # monotonic
                       [0.0, 1.0, 0.95, 3.0],  # a 5 cm wiggle from level 1 to 2
                       [0.0, 2.0, 1.0, 0.4]])  # falls 1.0 then 0.6 more: 1.6 below its running maximum
    prof = metrics.violation_profile(metric)
    np.testing.assert_allclose(prof["step_share"], [0.0, 2 / 3, 1 / 3], atol=1e-5)
    assert prof["drop_p50"] == pytest.approx(np.median([0.05, 1.6]))
    assert prof["drop_p90"] == pytest.approx(np.percentile([0.05, 1.6], 90))
    assert prof["vr_agent_over"] == {"0.1": pytest.approx(1 / 3), "0.5": pytest.approx(1 / 3)}
    clean = metrics.violation_profile(metric[:1])
    assert clean["drop_p50"] == 0.0 and clean["vr_agent_over"]["0.1"] == 0.0
