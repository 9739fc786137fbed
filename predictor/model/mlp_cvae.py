"""The MLP reference CVAE: per-agent MLPs, no map, no interaction, Beta latent.

A deliberately simple TrajectoryCVAE: each agent is encoded on its own from its past in its
own frame (origin at the current position, x along the current heading), so it shows what
the map and agent-aware attention of beta-AgentFormer add, and that the PrefCVAE term is
model-agnostic. Build it with ``MLPCVAE(nz=2, hidden=128, depth=2)`` or through
``predictor.checkpoint.build(arch="mlp_cvae", ...)``.
"""

from __future__ import annotations

import torch
from torch import nn

from predictor.data.batch import CATEGORIES, FUTURE_FRAMES, PAST_FRAMES
from predictor.model.beta import concentrations
from predictor.model.frames import heading_rotation, to_local, to_scene
from predictor.model.interface import TrajectoryCVAE

ARCH = "mlp_cvae"
MODEL_VERSION = 1
POS_SCALE = 10.0  # m; keeps network inputs and outputs near unit size


def _mlp(n_in: int, hidden: int, n_out: int, depth: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(depth):
        layers += [nn.Linear(n_in if i == 0 else hidden, hidden), nn.ReLU()]
    layers.append(nn.Linear(hidden, n_out))
    return nn.Sequential(*layers)


def _broadcast(xy: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor):
    """The origin [B, N, 2] and the heading's rotation [B, N, 2], shaped to broadcast against xy [B, N, ..., 2]."""
    rot = heading_rotation(heading)
    for _ in range(xy.dim() - origin.dim()):
        origin, rot = origin.unsqueeze(-2), rot.unsqueeze(-2)
    return origin, rot


def to_agent_frame(xy: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """World points [B, N, ..., 2] into each agent's frame (origin [B, N, 2], heading [B, N])."""
    origin, rot = _broadcast(xy, origin, heading)
    return to_local(xy - origin, rot)


def to_world_frame(xy: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """Inverse of ``to_agent_frame``."""
    origin, rot = _broadcast(xy, origin, heading)
    return to_scene(xy, rot) + origin


class MLPCVAE(TrajectoryCVAE):
    """Per-agent MLP CVAE with a Beta latent (the reference model)."""

    arch = ARCH

    def __init__(self, nz: int = 2, hidden: int = 128, depth: int = 2):
        super().__init__()
        self.nz = nz
        n_past = PAST_FRAMES * 3 + len(CATEGORIES)  # positions, mask, category one-hot
        self.encoder = _mlp(n_past, hidden, hidden, depth)
        self.prior_head = _mlp(hidden, hidden, 2 * nz, 1)
        self.posterior_head = _mlp(hidden + FUTURE_FRAMES * 3, hidden, 2 * nz, depth)
        self.decoder = _mlp(hidden + nz, hidden, FUTURE_FRAMES * 2, depth)

    def context(self, batch: dict) -> dict:
        """Agent-frame encoding h [B, N, H] plus the frame (origin, heading) to map back."""
        origin = batch["past"][..., -1, :]  # [B, N, 2]
        heading = batch["heading"][..., -1]  # [B, N]
        m = batch["past_mask"].float()  # [B, N, 4]
        past = to_agent_frame(batch["past"], origin, heading) / POS_SCALE * m.unsqueeze(-1)  # [B, N, 4, 2]
        cat = nn.functional.one_hot(batch["category"].clamp(0, len(CATEGORIES) - 1), len(CATEGORIES)).float()
        feats = torch.cat([past.flatten(-2), m, cat], dim=-1)  # [B, N, 22]
        return {"h": self.encoder(feats), "origin": origin, "heading": heading}

    def prior(self, ctx: dict):
        return concentrations(self.prior_head(ctx["h"]))

    def posterior(self, ctx: dict, fut: torch.Tensor, fut_mask: torch.Tensor):
        m = fut_mask.float()
        rel = to_agent_frame(fut, ctx["origin"], ctx["heading"]) / POS_SCALE * m.unsqueeze(-1)  # [B, N, 12, 2]
        return concentrations(self.posterior_head(torch.cat([ctx["h"], rel.flatten(-2), m], dim=-1)))

    def decode(self, ctx: dict, z: torch.Tensor) -> torch.Tensor:
        s = z.shape[2]
        h = ctx["h"].unsqueeze(2).expand(*ctx["h"].shape[:2], s, ctx["h"].shape[-1])  # [B, N, S, H]
        out = self.decoder(torch.cat([h, z.to(h.dtype)], dim=-1))  # [B, N, S, 24]
        rel = out.view(*out.shape[:3], FUTURE_FRAMES, 2) * POS_SCALE
        return to_world_frame(rel, ctx["origin"].unsqueeze(2), ctx["heading"].unsqueeze(2))
