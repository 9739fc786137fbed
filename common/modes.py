"""The prediction modes: each one a registered :class:`ModeSpec`, declared here and nowhere else.

=============  ===========  ==========  =====================================================
mode           needs model  K samples   what the planner is given (``draw``)
=============  ===========  ==========  =====================================================
controlled     yes          K distinct  semantic latent on :meth:`Mode.default_levels` (other
                                        dims at the prior mode) (``levels``)
random         yes          K distinct  K draws from the prior (``stochastic``: seeded)
                                        (``prior_draws``)
inferred       yes          K distinct  each vehicle's semantic level inferred online from its
                                        observed motion (a Beta belief, ``predictor.style``): the
                                        belief's quantiles at :meth:`Mode.belief_quantiles` (other
                                        dims at the prior mode); no belief yet: the prior's
                                        (``belief_quantiles``)
mode           yes          1           the prior mode (``prior_mode``)
cv             no           1           constant velocity from the last two observed frames
                                        (``constant_velocity``)
static         no           1           frozen where they are (``frozen``)
oracle         no           1           the simulator's own future (``DrivingEnv.foresee``: a
                                        copy of the world run 6 s on, the ego on its plan); the
                                        bound a perfect predictor could reach, closed loop only
                                        (``simulator``)
=============  ===========  ==========  =====================================================

A mode is one :class:`ModeSpec` passed to :func:`register`, which returns its :class:`Mode`:
a ``str`` subclass, so a mode compares equal to its name, prints as its name and serialises to
JSON as its name. ``Mode(name)``, :meth:`Mode.parse` and :func:`get` give the registered mode
of a name and raise :class:`InputError` for any other name. The built-in modes are also class
attributes (``Mode.CONTROLLED`` ...); ``for m in Mode`` goes through every registered mode in
the order of registration. :data:`NAMES`, :data:`MODEL_MODES` and :data:`SAMPLED_MODES` are
live views of the registry: a mode registered later is in them too.

A spec's ``draw`` names how its K futures are made. The predictor looks the name up among its
draws (``predictor.sampling``: the latent draws of the model modes, the model-free futures of
the others) and raises ``InputError`` when it has none of that name; ``simulator`` is served by
the closed loop alone. A deterministic mode gives the planner one sample: K identical samples
would only cost solve time (:meth:`Mode.planner_k`).

To add a mode: one ``register(ModeSpec(...))`` (and, if no existing draw fits, one function
registered with ``predictor.sampling.register_latent_draw`` or ``register_futures``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from common.errors import InputError

LEVEL_RANGE = (0.1, 0.9)  # the semantic latent's sweep for controlled sampling
LEVEL_SINGLE = 0.5  # controlled with K = 1: the middle of the range
SIMULATOR_DRAW = "simulator"  # the draw only the closed loop serves (the simulator's own future)
_NAME = re.compile(r"[a-z][a-z0-9_-]*\Z")


@dataclass(frozen=True)
class ModeSpec:
    """What one prediction mode is.

    * ``name``: how the CLI, results and plots spell it (lower case, ``[a-z][a-z0-9_-]*``);
    * ``draw``: how its K futures are made, the name of a draw the predictor defines
      (``predictor.sampling``), or :data:`SIMULATOR_DRAW`;
    * ``needs_model``: it decodes a trained model (the others need no checkpoint);
    * ``needs_simulator``: it reads the simulator's future (no predictor can serve it);
    * ``sampled``: its K futures differ, so the planner gets all K (else one: ``planner_k``);
    * ``stochastic``: its futures are random draws, reproducible only through a seed;
    * ``levels``: ``(k, dims) -> [k] | [k, dims]``, the default semantic level of each sample
      for a mode that places the semantic latent on given levels (None: it takes no levels);
    * ``quantiles``: ``k -> [k]``, the quantile of each vehicle's style belief that each sample
      sits at, for a mode that reads beliefs (None: it reads none).
    """

    name: str
    draw: str
    needs_model: bool
    sampled: bool
    needs_simulator: bool = False
    stochastic: bool = False
    levels: Callable[[int, int], np.ndarray] | None = None
    quantiles: Callable[[int], np.ndarray] | None = None

    def __post_init__(self):
        where = f"mode {self.name!r}"
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise InputError(f"mode name: lower-case letters, digits, '-' or '_', got {self.name!r}")
        if not isinstance(self.draw, str) or not self.draw:
            raise InputError(f"{where}: draw must name how its futures are made, got {self.draw!r}")
        if self.needs_simulator and (self.needs_model or self.draw != SIMULATOR_DRAW):
            raise InputError(f"{where}: a simulator mode needs no model and draws {SIMULATOR_DRAW!r}")
        if self.draw == SIMULATOR_DRAW and not self.needs_simulator:
            raise InputError(f"{where}: draw {SIMULATOR_DRAW!r} is the simulator's: set needs_simulator")
        if (self.levels is not None or self.quantiles is not None) and not self.needs_model:
            raise InputError(f"{where}: levels and belief quantiles place a model's latent: set needs_model")
        if self.stochastic and not self.sampled:
            raise InputError(f"{where}: a stochastic mode gives K distinct futures: set sampled")


_SPECS: dict[str, ModeSpec] = {}
_MODES: dict[str, Mode] = {}


class _Registry(type):
    """``Mode``'s metaclass: iterating the class goes through the registered modes."""

    def __iter__(cls) -> Iterator[Mode]:
        return iter(tuple(_MODES.values()))

    def __len__(cls) -> int:
        return len(_MODES)


class Mode(str, metaclass=_Registry):
    """A registered prediction mode: its name (as a ``str``) with its spec's properties.

    ``Mode(name)`` is the registered mode of that name (the same object each time, so ``is``
    compares modes); any other name is an ``InputError``.
    """

    __slots__ = ()
    CONTROLLED: ClassVar[Mode]
    RANDOM: ClassVar[Mode]
    INFERRED: ClassVar[Mode]
    MODE: ClassVar[Mode]
    CV: ClassVar[Mode]
    STATIC: ClassVar[Mode]
    ORACLE: ClassVar[Mode]

    def __new__(cls, name) -> Mode:
        return get(name)

    def __reduce__(self):
        return get, (str(self),)

    def __repr__(self) -> str:
        return f"Mode({str(self)!r})"

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def parse(cls, name, what: str = "mode") -> Mode:
        """The mode called ``name``; InputError naming ``what`` and the choices otherwise."""
        return get(name, what)

    @property
    def spec(self) -> ModeSpec:
        return _SPECS[str(self)]

    @property
    def value(self) -> str:
        """The mode's name as a plain ``str``."""
        return str(self)

    @property
    def draw(self) -> str:
        return self.spec.draw

    @property
    def needs_model(self) -> bool:
        """True for the modes that decode a trained model (the rest need no checkpoint)."""
        return self.spec.needs_model

    @property
    def needs_simulator(self) -> bool:
        """True for the modes that read the simulator's future (no predictor can serve them)."""
        return self.spec.needs_simulator

    @property
    def stochastic(self) -> bool:
        """True when the futures are random draws (reproducible only through a seed)."""
        return self.spec.stochastic

    @property
    def sampled(self) -> bool:
        """True for the modes whose K futures differ: the ones the benchmark compares at equal K."""
        return self.spec.sampled

    @property
    def uses_levels(self) -> bool:
        """True when the mode places the semantic latent on given levels."""
        return self.spec.levels is not None

    @property
    def uses_beliefs(self) -> bool:
        """True when the mode places the semantic latent by each vehicle's belief."""
        return self.spec.quantiles is not None

    def planner_k(self, k: int) -> int:
        """Samples the planner receives at budget ``k``: k for the sampled modes, else 1."""
        return int(k) if self.sampled else 1

    def default_levels(self, k: int, dims: int = 1) -> np.ndarray | None:
        """The semantic latent of each of the k samples (a mode with levels), else None."""
        return None if self.spec.levels is None else self.spec.levels(k, dims)

    def belief_quantiles(self, k: int) -> np.ndarray | None:
        """The quantile of the belief each of the k samples sits at (a mode with beliefs), else None."""
        return None if self.spec.quantiles is None else self.spec.quantiles(k)


def register(spec: ModeSpec) -> Mode:
    """Adds ``spec`` to the registry and returns its mode; InputError if the name is taken."""
    if not isinstance(spec, ModeSpec):
        raise InputError(f"register: expected a ModeSpec, got {type(spec).__name__}")
    if spec.name in _SPECS:
        raise InputError(f"register: mode {spec.name!r} is already registered")
    mode = str.__new__(Mode, spec.name)
    _SPECS[spec.name], _MODES[spec.name] = spec, mode
    return mode


def unregister(name: str) -> None:
    """Removes a mode registered after the built-ins (a plug-in or a test's); the built-ins stay."""
    mode = get(name, "unregister")
    if mode in BUILTIN:
        raise InputError(f"unregister: {name!r} is a built-in mode")
    del _SPECS[name], _MODES[name]


def get(name, what: str = "mode") -> Mode:
    """The registered mode called ``name``; InputError naming ``what`` and the choices otherwise."""
    mode = _MODES.get(name) if isinstance(name, str) else None
    if mode is None:
        raise InputError(f"{what}: unknown mode {name!r} (choose from {', '.join(_MODES)})")
    return mode


class ModeView(Sequence):
    """A live, read-only sequence of the registered modes that pass ``keep`` (their names if ``names``)."""

    def __init__(self, keep: Callable[[Mode], bool] = lambda m: True, names: bool = False):
        self._keep, self._names = keep, names

    def _items(self) -> tuple:
        return tuple(m.value if self._names else m for m in _MODES.values() if self._keep(m))

    def __getitem__(self, i):
        return self._items()[i]

    def __len__(self) -> int:
        return len(self._items())

    def __iter__(self):
        return iter(self._items())

    def __contains__(self, x) -> bool:
        return x in self._items()

    def __eq__(self, other) -> bool:
        return tuple(self) == tuple(other) if isinstance(other, Sequence) else NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return repr(self._items())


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


def level_grid(k: int) -> np.ndarray:
    """[k] levels over LEVEL_RANGE: linspace(0.1, 0.9, k), the middle (0.5) for k = 1."""
    return np.array([LEVEL_SINGLE]) if int(k) == 1 else np.linspace(*LEVEL_RANGE, int(k))


def grid_levels(k: int, dims: int = 1) -> np.ndarray:
    """Controlled sampling's levels: one semantic dim [k] (:func:`level_grid`), two [k, 2] (:func:`plane_levels`)."""
    if int(dims) == 1:
        return level_grid(k)
    if int(dims) == 2:
        return plane_levels(k)
    raise InputError(f"controlled levels: 1 or 2 semantic dims, got {dims}")


Mode.CONTROLLED = register(ModeSpec("controlled", "levels", needs_model=True, sampled=True, levels=grid_levels))
Mode.RANDOM = register(ModeSpec("random", "prior_draws", needs_model=True, sampled=True, stochastic=True))
# the same grid as the controlled levels, as quantiles of the belief: an uncertain driver gets a wider fan
Mode.INFERRED = register(ModeSpec("inferred", "belief_quantiles", needs_model=True, sampled=True,
                                  quantiles=level_grid))
Mode.MODE = register(ModeSpec("mode", "prior_mode", needs_model=True, sampled=False))
Mode.CV = register(ModeSpec("cv", "constant_velocity", needs_model=False, sampled=False))
Mode.STATIC = register(ModeSpec("static", "frozen", needs_model=False, sampled=False))
Mode.ORACLE = register(ModeSpec("oracle", SIMULATOR_DRAW, needs_model=False, sampled=False, needs_simulator=True))
BUILTIN: tuple[Mode, ...] = tuple(Mode)

NAMES = ModeView(names=True)
MODEL_MODES = ModeView(lambda m: m.needs_model)
SAMPLED_MODES = ModeView(lambda m: m.sampled)
