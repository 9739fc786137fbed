"""Semantic metrics (what a latent dimension is taught to mean) and evaluation metrics.

Semantic metrics take the observed past [..., 4, 2], the current heading [...] and a
(predicted) future [..., 12, 2], all in world frame, and return one number per
trajectory [...]. They are differentiable, so the PrefCVAE term can use them.
"""

from __future__ import annotations

import torch

from predictor.data.batch import FRAME_DT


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
