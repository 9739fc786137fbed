"""The study's stopping rule: group-sequential boundaries and the pairs an interval width needs.

* :func:`obf_spending` -- Lan-DeMets O'Brien-Fleming-type alpha spending, two-sided.
* :func:`crossing_probabilities` -- the chance of first crossing each look's boundary |Z| >= b_k.
* :func:`spending_boundaries`, :func:`boundary_at_look` -- the z boundaries that spend
  :func:`obf_spending` over the information fractions of the looks (any fractions, any count).
* :func:`mcnemar_z` -- the paired binary comparison's z statistic at a look.
* :func:`constant_boundaries` -- the classical designs with planned, equally spaced looks:
  O'Brien-Fleming (b_k = C sqrt(K / k)) and Pocock (b_k = C).
* :func:`pairs_for_half_width` -- the pairs whose Newcombe interval of a paired difference is at
  most +-h, given a pilot's discordance rates.

The looks' z statistics follow the canonical joint distribution (Jennison & Turnbull 2000, ch. 3):
Z_k = S_k / sqrt(t_k) with S a Brownian motion observed at information fractions t_k, so
corr(Z_i, Z_j) = sqrt(t_i / t_j). The probabilities come from the recursive numerical integration
of Armitage, McPherson & Rowe (1969) on a Simpson grid, written here by hand: scipy's
multivariate normal integration is Monte-Carlo (too noisy to solve for a boundary), and neither
scipy nor statsmodels has group-sequential designs. The boundaries are checked against the
published tables in the tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import optimize
from scipy import stats as sps

from benchmarks.study.stats import paired_difference_interval

GRID = 201  # Simpson nodes per look at least (odd); the published boundaries agree to ~1e-8 at this size


def obf_spending(t: float, alpha: float = 0.05) -> float:
    """Two-sided alpha spent by information fraction ``t`` (Lan & DeMets 1983, O'Brien-Fleming type).

    Each side spends 2 - 2 Phi(z_{1 - alpha/4} / sqrt(t)) (the one-sided form at alpha / 2), so the
    two-sided total is 4 - 4 Phi(z_{1 - alpha/4} / sqrt(t)): 0 at t = 0, ``alpha`` at t >= 1.
    This is the form of the published two-sided tables (4 looks at 0.05: 4.33, 2.96, 2.36, 2.01).
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha={alpha} outside (0, 1)")
    if t <= 0:
        return 0.0
    return float(4.0 * sps.norm.sf(sps.norm.isf(alpha / 4) / math.sqrt(min(t, 1.0))))


def _fractions(fractions: Sequence[float]) -> np.ndarray:
    t = np.asarray(fractions, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"information fractions must be a non-empty list of numbers, got {fractions!r}")
    if t[0] <= 0 or t[-1] > 1 or np.any(np.diff(t) <= 0):
        raise ValueError(f"information fractions must increase within (0, 1], got {list(t)}")
    return t


def _simpson(c: float, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Simpson's nodes and weights on [-c, c]."""
    x = np.linspace(-c, c, points)
    w = np.ones(points)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return x, w * (x[1] - x[0]) / 3.0


class _Recursion:
    """The sub-density of S_k on the continuation region, look by look (S_k ~ N(drift t_k, t_k))."""

    def __init__(self, drift: float = 0.0, points: int = GRID):
        self.drift, self.points = drift, points
        self.t = 0.0
        self.x: np.ndarray | None = None  # nodes, and the sub-density times the Simpson weights
        self.fw: np.ndarray | None = None

    def _transition(self, t: float) -> tuple[np.ndarray, float, float]:
        """(start points, mean shift, sd) of the increment from the last look to fraction ``t``."""
        start = np.zeros(1) if self.x is None else self.x
        return start, self.drift * (t - self.t), math.sqrt(t - self.t)

    def crossing(self, t: float, b: float) -> float:
        """P(no crossing before, |Z| >= b at fraction t)."""
        start, shift, sd = self._transition(t)
        weight = np.ones(1) if self.fw is None else self.fw
        c = b * math.sqrt(t)
        tail = sps.norm.sf((c - start - shift) / sd) + sps.norm.cdf((-c - start - shift) / sd)
        return float(weight @ tail)

    def advance(self, t: float, b: float) -> None:
        """Move on to fraction ``t`` with boundary ``b``: keep the sub-density inside it."""
        start, shift, sd = self._transition(t)
        weight = np.ones(1) if self.fw is None else self.fw
        c = b * math.sqrt(t)
        # nodes at most sd / 8 apart, so a short step between close looks is still resolved
        y, w = _simpson(c, max(self.points, 2 * math.ceil(8 * c / sd) + 1))
        density = sps.norm.pdf((y[:, None] - start[None, :] - shift) / sd) / sd @ weight
        self.x, self.fw, self.t = y, density * w, t


def crossing_probabilities(boundaries: Sequence[float], fractions: Sequence[float],
                           drift: float = 0.0) -> list[float]:
    """P(the test first stops at look k) for two-sided boundaries |Z_k| >= b_k at the fractions.

    ``drift`` theta is the mean of Z at full information (E Z_k = theta sqrt(t_k)); 0 gives the
    type I error spent at each look, another value the power spent.
    """
    t = _fractions(fractions)
    if len(boundaries) != t.size or any(not b > 0 for b in boundaries):
        raise ValueError(f"need one positive boundary per look, got {list(boundaries)} for {t.size} looks")
    rec, out = _Recursion(drift), []
    for tk, bk in zip(t, boundaries):
        out.append(rec.crossing(float(tk), float(bk)))
        rec.advance(float(tk), float(bk))
    return out


def spending_boundaries(fractions: Sequence[float], alpha: float = 0.05) -> dict:
    """Two-sided z boundaries that spend :func:`obf_spending` at the given information fractions.

    The fractions are the looks' information so far over the planned maximum (pairs analysed /
    planned pairs), increasing in (0, 1]; they need not be equally spaced nor planned ahead (Lan &
    DeMets' point). Returns ``fractions``, ``spent`` (cumulative alpha at each look), ``z`` (the
    boundaries: stop at look k when |Z_k| >= z[k]; None where the look has nothing left to spend,
    i.e. no stopping there) and ``nominal_p`` (two-sided p of each boundary).
    """
    t = _fractions(fractions)
    rec, z, spent = _Recursion(), [], []
    for tk in t:
        target = obf_spending(float(tk), alpha) - (spent[-1] if spent else 0.0)
        if target <= 1e-15:  # nothing left to spend at this look
            b = math.inf
        else:
            b = optimize.brentq(lambda v, at, goal: rec.crossing(at, v) - goal, 0.1, 40.0,
                                args=(float(tk), target), xtol=1e-10)
        rec.advance(float(tk), min(b, 40.0))
        z.append(float(b))
        spent.append(obf_spending(float(tk), alpha))
    return {"fractions": [float(v) for v in t], "spent": spent, "z": [b if math.isfinite(b) else None for b in z],
            "nominal_p": [float(2 * sps.norm.sf(b)) for b in z]}


def boundary_at_look(j: int, fractions: Sequence[float], alpha: float = 0.05) -> float:
    """The two-sided z boundary at look ``j`` (1-based) of the looks at ``fractions``.

    It depends only on looks 1..j, so later fractions may still be unknown. ``inf`` where the look
    has nothing left to spend.
    """
    if not 1 <= j <= len(fractions):
        raise ValueError(f"look {j} outside 1..{len(fractions)}")
    b = spending_boundaries(list(fractions)[:j], alpha)["z"][-1]
    return math.inf if b is None else b


def mcnemar_z(only_a: int, only_b: int) -> float:
    """The paired binary comparison's z at a look: (only_a - only_b) / sqrt(only_a + only_b).

    McNemar's score statistic, N(0, 1) under H0 given the discordant pairs; compare |z| with the
    look's boundary. 0 without a discordant pair.
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_a}, {only_b}")
    n = only_a + only_b
    return 0.0 if n == 0 else float((only_a - only_b) / math.sqrt(n))


def constant_boundaries(n_looks: int, alpha: float = 0.05, kind: str = "obrien-fleming") -> list[float]:
    """The classical two-sided boundaries at ``n_looks`` equally spaced looks.

    ``kind``: "obrien-fleming" (O'Brien & Fleming 1979, b_k = C sqrt(K / k)) or "pocock"
    (Pocock 1977, b_k = C), C solved so that the total type I error is ``alpha``.
    """
    if n_looks < 1:
        raise ValueError(f"n_looks={n_looks} must be >= 1")
    shapes = {"obrien-fleming": lambda k: math.sqrt(n_looks / k), "pocock": lambda k: 1.0}
    if kind not in shapes:
        raise ValueError(f"kind={kind!r}: one of {sorted(shapes)}")
    t = [k / n_looks for k in range(1, n_looks + 1)]
    shape = [shapes[kind](k) for k in range(1, n_looks + 1)]

    def excess(c: float) -> float:
        return sum(crossing_probabilities([c * s for s in shape], t)) - alpha

    c = optimize.brentq(excess, 1.0, 10.0, xtol=1e-10)
    return [float(c * s) for s in shape]


def pairs_for_half_width(p10: float, p01: float, half_width: float, both: float = 0.0,
                         level: float = 0.95) -> dict:
    """Pairs whose interval of a paired rate difference is at most +-``half_width`` (e.g. 0.01).

    ``p10`` / ``p01``: the pilot's shares of pairs with the event under A only / B only, ``both``:
    under both. ``wald_pairs`` is the normal approximation n = z^2 (psi - delta^2) / h^2
    (psi = p10 + p01, delta = p10 - p01). ``pairs`` is the smallest n whose Newcombe interval
    (:func:`benchmarks.study.stats.paired_difference_interval`, the one the study reports) at the
    expected counts n * p has both arms within ``half_width`` of the difference;
    ``half_width_at_pairs`` is that interval's larger arm.
    """
    if not (min(p10, p01, both) >= 0 and p10 + p01 + both <= 1):
        raise ValueError(f"rates must be >= 0 and sum to <= 1, got p10={p10} p01={p01} both={both}")
    if not 0 < half_width < 1:
        raise ValueError(f"half_width={half_width} outside (0, 1)")
    z = float(sps.norm.isf((1 - level) / 2))
    psi, delta = p10 + p01, p10 - p01

    def arm(n: int) -> float:
        lo, hi = paired_difference_interval(n * p10, n * p01, n, n * both, z)
        return max(delta - lo, hi - delta)

    hi_n = max(2, math.ceil(z * z * max(psi - delta * delta, 1e-12) / half_width ** 2))
    while arm(hi_n) > half_width:
        hi_n *= 2
    lo_n = 1
    while hi_n - lo_n > 1:  # the arm shrinks as n grows: bisect
        mid = (lo_n + hi_n) // 2
        lo_n, hi_n = (mid, hi_n) if arm(mid) > half_width else (lo_n, mid)
    return {"pairs": hi_n, "wald_pairs": math.ceil(z * z * (psi - delta * delta) / half_width ** 2),
            "half_width_at_pairs": arm(hi_n), "discordance": psi, "difference": delta}
