"""The prediction modes: one name each, defined here and nowhere else.

=============  ===========  ==========  =====================================================
mode           needs model  K samples   what the planner is given
=============  ===========  ==========  =====================================================
controlled     yes          K distinct  semantic latent on :meth:`Mode.default_levels` (other
                                        dims at the prior mode)
random         yes          K distinct  K draws from the prior (``stochastic``: seeded)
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
        return self in (Mode.CONTROLLED, Mode.RANDOM, Mode.MODE)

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
        """True for the modes whose K futures differ: the two the benchmark compares at equal K."""
        return self in (Mode.CONTROLLED, Mode.RANDOM)

    @property
    def uses_levels(self) -> bool:
        """True when the mode places the semantic latent on given levels."""
        return self is Mode.CONTROLLED

    def planner_k(self, k: int) -> int:
        """Samples the planner receives at budget ``k``: k for the sampled modes, else 1."""
        return int(k) if self.sampled else 1

    def default_levels(self, k: int) -> np.ndarray | None:
        """The semantic latent of each of the k samples (controlled), else None.

        linspace(0.1, 0.9, k) for k > 1 and [0.5] for k = 1.
        """
        if not self.uses_levels:
            return None
        return np.array([LEVEL_SINGLE]) if int(k) == 1 else np.linspace(*LEVEL_RANGE, int(k))


NAMES = tuple(m.value for m in Mode)
MODEL_MODES = tuple(m for m in Mode if m.needs_model)
SAMPLED_MODES = tuple(m for m in Mode if m.sampled)
