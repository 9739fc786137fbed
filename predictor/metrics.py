"""Semantic metrics (what a latent dimension is taught to mean) and evaluation metrics.

Semantic metrics take the observed past [..., 4, 2], the current heading [...] and a
(predicted) future [..., 12, 2], all in world frame, and return one number per
trajectory [...]. They are differentiable, so the PrefCVAE term can use them;
``along_levels`` applies one to every level of a latent traversal.

Evaluation metrics (numpy, used by ``predictor.evaluate``) follow the paper's section on
metrics: ``min_ade_fde`` (best of K), ``violation_rates`` (agent / window / scene),
``traversal_velocity_stats`` (vel_min, vel_max, monotonic), ``fit_beta`` (maximum
likelihood on [0, 1]), ``js_divergence_beta`` and ``encoder_metrics`` (jsd, loglik_mode,
mode_dev over the 9 traversal levels).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import integrate, special, stats

from common.timegrid import FRAME_DT


def average_velocity(past: torch.Tensor, fut: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
    """Mean speed (m/s) along the future, starting from the last observed position."""
    path = torch.cat([past[..., -1:, :], fut], dim=-2)  # [..., 13, 2]
    step = path[..., 1:, :] - path[..., :-1, :]
    dist = torch.sqrt((step * step).sum(-1) + 1e-12).sum(-1)  # smooth at zero-length steps
    return dist / (fut.shape[-2] * FRAME_DT)


def lateral_displacement(past: torch.Tensor, fut: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """Signed lateral offset (m, left positive) of the final position in the agent's current frame."""
    d = fut[..., -1, :] - past[..., -1, :]
    return -torch.sin(heading) * d[..., 0] + torch.cos(heading) * d[..., 1]


SEMANTIC_METRICS = {
    "average_velocity": average_velocity,
    "lateral_displacement": lateral_displacement,
}


def along_levels(metric, past: torch.Tensor, trav: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """A semantic ``metric`` of every level of a traversal -> [..., L].

    past [..., 4, 2] and heading [...] are the agents', trav [..., L, 12, 2] the decoded levels.
    """
    lead, n_lv = trav.shape[:-3], trav.shape[-3]
    return metric(past.unsqueeze(-3).expand(*lead, n_lv, *past.shape[-2:]), trav,
                  heading.unsqueeze(-1).expand(*lead, n_lv))


# ---------------------------------------------------------------------------------------------
# Evaluation metrics (numpy; computed once over a split, after the model has run).
#
# Shapes: A evaluated agents, K samples, L traversal levels, T = 12 future frames.
# ---------------------------------------------------------------------------------------------

TRAVERSAL_LEVELS = np.round(np.linspace(0.1, 0.9, 9), 10)  # the paper's z = 0.1, 0.2, ..., 0.9
BETA_CLIP = 1e-6  # values at exactly 0 or 1 have log-likelihood -inf under any Beta


def displacement_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ADE and FDE (m) of predictions [..., T, 2] against ground truth broadcastable to them: [...] each."""
    dist = np.linalg.norm(pred - gt, axis=-1)  # [..., T]
    return dist.mean(-1), dist[..., -1]


def min_ade_fde(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best-of-K ADE and FDE per agent (each minimised over K on its own): pred [A, K, T, 2], gt [A, T, 2] -> [A]."""
    ade, fde = displacement_errors(pred, gt[:, None])  # [A, K]
    return ade.min(1), fde.min(1)


def violating_pairs(metric: np.ndarray) -> np.ndarray:
    """Number of level pairs z_a > z_b with metric(z_a) < metric(z_b), per agent: [A, L] -> [A] int."""
    diff = metric[:, None, :] - metric[:, :, None]  # [A, b, a] = m(z_a) - m(z_b)
    later = np.triu(np.ones((metric.shape[1],) * 2, dtype=bool), k=1)  # a > b
    return ((diff < 0) & later).sum((1, 2))


VIOLATION_THRESHOLDS = (0.1, 0.5)  # falls (metric units) counted by violation_profile's vr_agent_over


def violation_profile(metric: np.ndarray) -> dict:
    """Where and how large the violations are, metric [A, L] (levels ascending).

    ``step_share`` [L-1]: the share of agents whose metric falls from level l to l+1;
    ``drop_p50`` / ``drop_p90``: over the violating agents, the largest fall below the running
    maximum (the metric's own unit); ``vr_agent_over`` {threshold: share of agents with a fall
    larger than it}. A knob whose violations are centimetre wiggles where its response is flat
    reads differently from one that reverses.
    """
    drop = (np.maximum.accumulate(metric, axis=1) - metric).max(1)  # [A]
    bad = drop > 0  # a fall below the running maximum is a violating pair (violating_pairs > 0)
    steps = (np.diff(metric, axis=1) < 0).mean(0) if len(metric) else np.zeros(max(metric.shape[1] - 1, 0))
    return {"step_share": [round(float(v), 5) for v in steps],
            "drop_p50": float(np.median(drop[bad])) if bad.any() else 0.0,
            "drop_p90": float(np.percentile(drop[bad], 90)) if bad.any() else 0.0,
            "vr_agent_over": {str(t): float((drop > t).mean()) if len(drop) else 0.0 for t in VIOLATION_THRESHOLDS}}


def violation_rates(metric: np.ndarray, window: np.ndarray, scene: np.ndarray) -> dict:
    """The paper's agent-, minibatch- (window-) and scene-wise violation rates, as fractions.

    ``metric`` [A, L] is the semantic metric along the traversal (levels ascending), ``window``
    and ``scene`` [A] label each agent's window and scene. Denominators count the windows and
    scenes that hold at least one evaluated agent.
    """
    bad = violating_pairs(metric) > 0  # [A]
    win_ids, win_inv = np.unique(window, return_inverse=True)
    scene_ids, scene_inv = np.unique(scene, return_inverse=True)
    bad_win = np.zeros(len(win_ids), dtype=bool)
    np.logical_or.at(bad_win, win_inv, bad)
    bad_scene = np.zeros(len(scene_ids), dtype=bool)
    np.logical_or.at(bad_scene, scene_inv, bad)
    return {
        "vr_agent": float(bad.mean()) if len(bad) else 0.0,
        "vr_minibatch": float(bad_win.mean()) if len(bad_win) else 0.0,
        "vr_scene": float(bad_scene.mean()) if len(bad_scene) else 0.0,
        "violating_agents": int(bad.sum()),
        "violating_windows": int(bad_win.sum()),
        "violating_scenes": int(bad_scene.sum()),
    }


def traversal_velocity_stats(vel: np.ndarray) -> dict:
    """Diversity of a traversal, vel [A, L] (m/s): mean per-agent lowest/highest and per-level means.

    ``monotonic``: the split-mean velocity rises strictly from each level to the next.
    """
    level_mean = vel.mean(0)  # [L]
    return {
        "vel_min": float(vel.min(1).mean()),
        "vel_max": float(vel.max(1).mean()),
        "level_mean_velocity": level_mean.tolist(),
        "monotonic": bool(np.all(np.diff(level_mean) > 0)),
    }


def fit_beta(x: np.ndarray, iters: int = 100, tol: float = 1e-10) -> tuple[float, float]:
    """Maximum-likelihood Beta(alpha, beta) on [0, 1] for samples ``x`` (clipped off 0 and 1).

    Newton's method on the score equations psi(a) - psi(a + b) = mean log x and
    psi(b) - psi(a + b) = mean log(1 - x), in log-parameters (which keeps a, b > 0),
    started from the method of moments. Written here rather than ``scipy.stats.beta.fit(x,
    floc=0, fscale=1)``: scipy solves the same equations (agreeing to ~1e-9) but fails to
    converge on near-Dirac samples, which an ideal encoder produces.
    """
    x = np.clip(np.asarray(x, dtype=np.float64).ravel(), BETA_CLIP, 1.0 - BETA_CLIP)
    if x.size < 2 or np.ptp(x) < 1e-12:
        raise ValueError("fit_beta needs at least two distinct values")
    s1, s2 = np.log(x).mean(), np.log1p(-x).mean()
    m, v = x.mean(), x.var()
    common = max(m * (1 - m) / v - 1.0, 1e-3)
    theta = np.log([m * common, (1 - m) * common])  # log (a, b)
    for _ in range(iters):
        a, b = np.exp(theta)
        grad = np.array([special.digamma(a) - special.digamma(a + b) - s1,
                         special.digamma(b) - special.digamma(a + b) - s2])  # d(-loglik/n)/d(a, b)
        tab = special.polygamma(1, a + b)
        hess = np.array([[special.polygamma(1, a) - tab, -tab], [-tab, special.polygamma(1, b) - tab]])
        # chain rule to log-parameters: g' = g * p, H' = p H p + diag(g * p)
        p = np.array([a, b])
        g_log = grad * p
        h_log = hess * np.outer(p, p) + np.diag(g_log)
        try:
            step = np.linalg.solve(h_log, g_log)
        except np.linalg.LinAlgError:
            step = g_log
        if not np.all(np.isfinite(step)):
            break
        step = np.clip(step, -2.0, 2.0)  # a factor e^2 per iteration at most: no overshoot to inf
        nll0 = _beta_nll(theta, s1, s2)
        for _ in range(30):  # backtracking: the log-parameterised NLL is not convex everywhere
            if _beta_nll(theta - step, s1, s2) <= nll0 + 1e-12:
                break
            step = step / 2
        theta = theta - step
        if np.max(np.abs(step)) < tol:
            break
    a, b = np.exp(theta)
    return float(a), float(b)


def _beta_nll(theta: np.ndarray, s1: float, s2: float) -> float:
    """Mean negative log-likelihood of Beta(exp theta) given the sufficient statistics."""
    a, b = np.exp(theta)
    return float(special.betaln(a, b) - (a - 1) * s1 - (b - 1) * s2)


def beta_mode(a: float, b: float) -> float:
    """Location of the Beta density's maximum; at a boundary when a or b <= 1 (0.5 for the uniform)."""
    if a > 1 and b > 1:
        return (a - 1) / (a + b - 2)
    if a == b:
        return 0.5
    return 0.0 if a < b else 1.0


def js_divergence_beta(p: tuple[float, float], q: tuple[float, float], n_grid: int = 20001) -> float:
    """Jensen-Shannon divergence (nats, in [0, ln 2]) between Beta(*p) and Beta(*q) by quadrature.

    The grid joins a uniform grid with both distributions' quantiles, so that sharply
    peaked fits (the ideal case: near-Dirac posteriors) are still resolved.
    """
    levels = np.linspace(0.0, 1.0, 4001)[1:-1]
    grid = np.concatenate([np.linspace(0.0, 1.0, n_grid)[1:-1],
                           stats.beta.ppf(levels, *p), stats.beta.ppf(levels, *q)])
    grid = np.unique(np.clip(grid, 1e-12, 1 - 1e-12))
    lp, lq = stats.beta.logpdf(grid, *p), stats.beta.logpdf(grid, *q)
    lm = np.logaddexp(lp, lq) - np.log(2.0)
    f = 0.5 * (_xlogratio(lp, lm) + _xlogratio(lq, lm))
    return float(np.clip(integrate.trapezoid(f, grid), 0.0, np.log(2.0)))


def _xlogratio(la: np.ndarray, lb: np.ndarray) -> np.ndarray:
    """exp(la) * (la - lb), with 0 where the density is 0."""
    out = np.exp(la) * (la - lb)
    return np.where(np.isfinite(out), out, 0.0)


def encoder_metrics(z_hat: np.ndarray, levels: np.ndarray = TRAVERSAL_LEVELS) -> dict:
    """The paper's encoder-quality measures from encoded latents z_hat [A, L] (column i encodes level i).

    One Beta is fitted per level; ``jsd`` is the mean pairwise JS divergence of the fits,
    ``loglik_mode`` = sum_i log q_i(z_i), ``mode_dev`` = mean_i |mode(q_i) - z_i|.
    """
    fits = [fit_beta(z_hat[:, i]) for i in range(len(levels))]
    pairs = [(i, j) for i in range(len(fits)) for j in range(i + 1, len(fits))]
    jsd = float(np.mean([js_divergence_beta(fits[i], fits[j]) for i, j in pairs]))
    loglik = float(sum(stats.beta.logpdf(z, a, b) for z, (a, b) in zip(levels, fits)))
    modes = [beta_mode(a, b) for a, b in fits]
    return {
        "jsd": jsd,
        "loglik_mode": loglik,
        "mode_dev": float(np.mean(np.abs(np.array(modes) - levels))),
        "beta_fits": [{"z": float(z), "alpha": a, "beta": b, "mode": m}
                      for z, (a, b), m in zip(levels, fits, modes)],
    }
