"""How each prediction mode makes its K futures: the draws that :class:`common.modes.ModeSpec.draw` names.

A model mode's draw is a *latent draw*: ``fn(req: LatentRequest) -> z`` [B, N, k | 1, nz], the
latents the decoder turns into futures (one latent is decoded once and repeated k times). A
model-free mode's draw is a *futures draw*: ``fn(filled [A, 4, 2], mask [A, 4], k) -> [A, k, 12, 2]``
from gap-filled histories. The built-in draws:

====================  =======  ===================================================================
draw                  kind     what it gives
====================  =======  ===================================================================
levels                latent   the prior mode with the semantic dims on ``req.levels`` [A, k, D]
prior_draws           latent   k reparameterised draws from the prior (``req.generator``)
prior_mode            latent   the prior mode, once
belief_quantiles      latent   the prior mode with the first semantic dim at each agent's belief's
                               quantiles ``req.mode.belief_quantiles(k)`` (the prior where no belief)
constant_velocity     futures  on at the velocity of the last two observed frames
frozen                futures  where they are now
====================  =======  ===================================================================

:func:`latent_draw` and :func:`futures_draw` look a mode's draw up; a draw of no known name is an
``InputError`` (never a fallback to another mode). New draws are added with
:func:`register_latent_draw` / :func:`register_futures`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from common.errors import InputError
from common.modes import Mode
from common.timegrid import FRAME_DT, FUTURE_FRAMES
from predictor.model import beta as beta_latent


@dataclass(frozen=True)
class LatentRequest:
    """What a latent draw may read: the prior of B windows x N agents and the caller's inputs.

    ``groups[w]`` are the rows (of the A usable agents) in window w; ``levels`` [A, k, D] (modes
    with levels) and ``beliefs`` [A, 2] Beta (alpha, beta), a NaN row = no belief (modes with
    beliefs) are per agent, else None.
    """

    mode: Mode
    k: int
    prior_a: torch.Tensor  # [B, N, nz]
    prior_b: torch.Tensor  # [B, N, nz]
    groups: list[np.ndarray]
    semantic_dims: list[int]
    levels: np.ndarray | None
    beliefs: np.ndarray | None
    generator: torch.Generator

    def prior_mode(self, k: int = 1) -> torch.Tensor:
        """The prior mode repeated k times: [B, N, k, nz]."""
        return beta_latent.mode(self.prior_a, self.prior_b).unsqueeze(2).repeat(1, 1, k, 1)


LatentDraw = Callable[[LatentRequest], torch.Tensor]
FuturesDraw = Callable[[np.ndarray, np.ndarray, int], np.ndarray]
_LATENT: dict[str, LatentDraw] = {}
_FUTURES: dict[str, FuturesDraw] = {}


def register_latent_draw(name: str, fn: LatentDraw) -> LatentDraw:
    """Makes ``fn`` the latent draw called ``name``; InputError if the name is taken."""
    if name in _LATENT or name in _FUTURES:
        raise InputError(f"register_latent_draw: draw {name!r} is already defined")
    _LATENT[name] = fn
    return fn


def register_futures(name: str, fn: FuturesDraw) -> FuturesDraw:
    """Makes ``fn`` the model-free futures draw called ``name``; InputError if the name is taken."""
    if name in _LATENT or name in _FUTURES:
        raise InputError(f"register_futures: draw {name!r} is already defined")
    _FUTURES[name] = fn
    return fn


def unregister_draw(name: str) -> None:
    """Removes a draw added after the built-ins (a plug-in's or a test's)."""
    if name in BUILTIN_DRAWS or (name not in _LATENT and name not in _FUTURES):
        raise InputError(f"unregister_draw: {name!r} is {'built in' if name in BUILTIN_DRAWS else 'not defined'}")
    _LATENT.pop(name, None)
    _FUTURES.pop(name, None)


def _lookup(mode: Mode, table: dict, kind: str, what: str):
    fn = table.get(mode.draw)
    if fn is None:
        raise InputError(f"{what}: mode {mode.value!r} draws {mode.draw!r}, which is no {kind} draw "
                         f"of predictor.sampling (defined: {', '.join(table)})")
    return fn


def latent_draw(mode: Mode, what: str = "predict") -> LatentDraw:
    """The latent draw of a model mode; InputError when its spec names none defined here."""
    return _lookup(mode, _LATENT, "latent", what)


def futures_draw(mode: Mode, what: str = "predict") -> FuturesDraw:
    """The futures draw of a model-free mode; InputError when its spec names none defined here."""
    return _lookup(mode, _FUTURES, "model-free", what)


def draw_latents(req: LatentRequest) -> torch.Tensor:
    """``req.mode``'s latents [B, N, k | 1, nz], checked for shape."""
    z = latent_draw(req.mode)(req)
    b, n, nz = req.prior_a.shape
    if z.ndim != 4 or tuple(z.shape[:2]) != (b, n) or z.shape[2] not in (1, req.k) or z.shape[3] != nz:
        raise ValueError(f"draw {req.mode.draw!r} gave latents {list(z.shape)}, expected [{b}, {n}, {req.k} or 1, {nz}]")
    return z


# ------------------------------------------------------------------------------ the built-in draws

def _place(z: torch.Tensor, groups: list[np.ndarray], dims: list[int], levels: np.ndarray) -> torch.Tensor:
    """z with the semantic ``dims`` of each window's agents set to their ``levels`` [A, k, len(dims)]."""
    for w, g in enumerate(groups):
        z[w, : len(g), :, dims] = torch.as_tensor(levels[g], dtype=z.dtype, device=z.device)
    return z


def _levels(req: LatentRequest) -> torch.Tensor:
    return _place(req.prior_mode(req.k), req.groups, req.semantic_dims, req.levels)


def _prior_draws(req: LatentRequest) -> torch.Tensor:
    return beta_latent.rsample(req.prior_a, req.prior_b, n=req.k, generator=req.generator)


def _prior_mode(req: LatentRequest) -> torch.Tensor:
    return req.prior_mode(1)


def inferred_levels(beliefs: np.ndarray, groups: list[np.ndarray], prior_a: torch.Tensor, prior_b: torch.Tensor,
                    quantiles: np.ndarray) -> np.ndarray:
    """Semantic levels [A, k]: each agent's belief Beta (its prior's where the row is NaN) at ``quantiles``."""
    conc = np.array(beliefs, np.float64)
    for w, g in enumerate(groups):
        none = np.isnan(conc[g, 0])
        conc[g[none], 0] = prior_a[w, : len(g)][torch.as_tensor(none)].double().cpu().numpy()
        conc[g[none], 1] = prior_b[w, : len(g)][torch.as_tensor(none)].double().cpu().numpy()
    return beta_latent.quantiles(conc[:, :1], conc[:, 1:], np.asarray(quantiles, np.float64)[None])


def _belief_quantiles(req: LatentRequest) -> torch.Tensor:
    d = req.semantic_dims[0]  # the first semantic dim (velocity) only
    levels = inferred_levels(req.beliefs, req.groups, req.prior_a[..., d], req.prior_b[..., d],
                             req.mode.belief_quantiles(req.k))[..., None]
    return _place(req.prior_mode(req.k), req.groups, [d], levels)


def _constant_velocity(filled: np.ndarray, mask: np.ndarray, k: int) -> np.ndarray:
    vel = np.zeros_like(filled[:, -1])
    for a in range(len(filled)):
        obs = np.flatnonzero(mask[a])
        if len(obs) >= 2:
            vel[a] = (filled[a, obs[-1]] - filled[a, obs[-2]]) / ((obs[-1] - obs[-2]) * FRAME_DT)
    return _moving(filled[:, -1], vel, k)


def _frozen(filled: np.ndarray, mask: np.ndarray, k: int) -> np.ndarray:
    return _moving(filled[:, -1], np.zeros_like(filled[:, -1]), k)


def _moving(now: np.ndarray, vel: np.ndarray, k: int) -> np.ndarray:
    steps = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT  # [12]
    fut = now[:, None] + vel[:, None] * steps[:, None]  # [A, 12, 2]
    return np.repeat(fut[:, None], k, axis=1)


register_latent_draw("levels", _levels)
register_latent_draw("prior_draws", _prior_draws)
register_latent_draw("prior_mode", _prior_mode)
register_latent_draw("belief_quantiles", _belief_quantiles)
register_futures("constant_velocity", _constant_velocity)
register_futures("frozen", _frozen)
BUILTIN_DRAWS: tuple[str, ...] = (*_LATENT, *_FUTURES)
