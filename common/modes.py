"""The prediction modes: one name each, defined here and nowhere else.

=============  ===========  ==========  =====================================================
mode           needs model  K samples   what the planner is given
=============  ===========  ==========  =====================================================
controlled     yes          K distinct  semantic latent on :meth:`Mode.default_levels` (other
                                        dims at the prior mode)
random         yes          K distinct  K draws from the prior (``stochastic``: seeded)
inferred       yes          K distinct  each vehicle's semantic level inferred online from its
                                        observed motion (a Beta belief, ``predictor.style``): the
                                        belief's quantiles at :meth:`Mode.belief_quantiles` (other
                                        dims at the prior mode); no belief yet: the prior's
mode           yes          1           the prior mode
cv             no           1           constant velocity from the last two observed frames
static         no           1           frozen where they are
oracle         no           1           the simulator's own future (``DrivingEnv.foresee``: a
                                        copy of the world run 6 s on, the ego on its plan); the
                                        bound a perfect predictor could reach, closed loop only
=============  ===========  ==========  =====================================================

A deterministic mode gives the planner one sample: K identical samples would only cost
solve time (:meth:`Mode.planner_k`). ``Mode`` is a ``str`` enum, so a mode compares equal to
its name, prints as its name and serialises to JSON as its name.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from common.errors import InputError

LEVEL_RANGE = (0.1, 0.9)  # the semantic latent's sweep for controlled sampling
LEVEL_SINGLE = 0.5  # controlled with K = 1: the middle of the range


class Mode(str, Enum):
    """A prediction mode (see the module table)."""

    CONTROLLED = "controlled"
    RANDOM = "random"
    INFERRED = "inferred"
    MODE = "mode"
    CV = "cv"
    STATIC = "static"
    ORACLE = "oracle"

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def parse(cls, name, what: str = "mode") -> Mode:
        """The mode called ``name``; InputError naming ``what`` and the choices otherwise."""
        try:
            return cls(name)
        except ValueError:
            raise InputError(f"{what}: unknown mode {name!r} (choose from {', '.join(NAMES)})") from None

    @property
    def needs_model(self) -> bool:
        """True for the modes that decode a trained model (the rest need no checkpoint)."""
        return self in (Mode.CONTROLLED, Mode.RANDOM, Mode.INFERRED, Mode.MODE)

    @property
    def needs_simulator(self) -> bool:
        """True for the mode that reads the simulator's future (no predictor can serve it)."""
        return self is Mode.ORACLE

    @property
    def stochastic(self) -> bool:
        """True when the futures are random draws (reproducible only through a seed)."""
        return self is Mode.RANDOM

    @property
    def sampled(self) -> bool:
        """True for the modes whose K futures differ: the ones the benchmark compares at equal K."""
        return self in (Mode.CONTROLLED, Mode.RANDOM, Mode.INFERRED)

    @property
    def uses_levels(self) -> bool:
        """True when the mode places the semantic latent on given levels."""
        return self is Mode.CONTROLLED

    def planner_k(self, k: int) -> int:
        """Samples the planner receives at budget ``k``: k for the sampled modes, else 1."""
        return int(k) if self.sampled else 1

    def default_levels(self, k: int, dims: int = 1) -> np.ndarray | None:
        """The semantic latent of each of the k samples (controlled), else None.

        One semantic dim: [k], linspace(0.1, 0.9, k) for k > 1 and [0.5] for k = 1. Two: [k, 2]
        (:func:`plane_levels`: a grid when k is a square, else a plus around the centre).
        """
        if not self.uses_levels:
            return None
        if int(dims) == 1:
            return _grid(k)
        if int(dims) == 2:
            return plane_levels(k)
        raise InputError(f"controlled levels: 1 or 2 semantic dims, got {dims}")

    @property
    def uses_beliefs(self) -> bool:
        """True when the mode places the semantic latent by each vehicle's belief (inferred)."""
        return self is Mode.INFERRED

    def belief_quantiles(self, k: int) -> np.ndarray | None:
        """The quantile of the belief each of the k samples sits at (inferred), else None.

        The same grid as the controlled levels: the median for k = 1, linspace(0.1, 0.9, k)
        otherwise, so an uncertain driver gets a wider fan.
        """
        return _grid(k) if self.uses_beliefs else None


def plane_levels(k: int) -> np.ndarray:
    """k points [k, 2] on two semantic dims (dim 0 first), all inside LEVEL_RANGE.

    * k = n * n: the n x n grid of linspace(0.1, 0.9, n) on both dims (dim 0 slowest; 9 = 3 x 3);
    * any other k: a plus around the centre (0.5, 0.5). The centre comes first when k is odd; the
      k // 2 pairs of opposite points alternate between dim 0 and dim 1 (dim 0 first), a dim with p
      pairs putting them at 0.5 +- 0.4 * (p - i) / p, i = 0 .. p - 1, the other dim at 0.5.
      k = 5: the centre, (0.1, 0.5), (0.9, 0.5), (0.5, 0.1), (0.5, 0.9); k = 3: the centre and the
      dim-0 pair; k = 2: the dim-0 pair only.
    """
    k = int(k)
    n = int(round(np.sqrt(k)))
    if n * n == k and k > 1:
        g = np.linspace(*LEVEL_RANGE, n)
        return np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    half = (LEVEL_RANGE[1] - LEVEL_RANGE[0]) / 2
    pts = [[LEVEL_SINGLE, LEVEL_SINGLE]] if k % 2 else []
    pairs = k // 2
    per_dim = ((pairs + 1) // 2, pairs // 2)
    used = [0, 0]
    for j in range(pairs):
        d = j % 2
        p, i = per_dim[d], used[d]
        used[d] += 1
        off = half * (p - i) / p
        for sign in (-1.0, 1.0):
            pt = [LEVEL_SINGLE, LEVEL_SINGLE]
            pt[d] = LEVEL_SINGLE + sign * off
            pts.append(pt)
    return np.array(pts, np.float64)


def _grid(k: int) -> np.ndarray:
    return np.array([LEVEL_SINGLE]) if int(k) == 1 else np.linspace(*LEVEL_RANGE, int(k))


NAMES = tuple(m.value for m in Mode)
MODEL_MODES = tuple(m for m in Mode if m.needs_model)
SAMPLED_MODES = tuple(m for m in Mode if m.sampled)
