"""Rotations between the scene frame and each agent's own frame (x along its current heading)."""

from __future__ import annotations

import torch


def heading_rotation(heading: torch.Tensor) -> torch.Tensor:
    """(cos, sin) of headings [...]: [..., 2]."""
    return torch.stack([heading.cos(), heading.sin()], -1)


def to_local(v: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Scene-frame vectors v [..., 2] into the agent frame given by rot [..., 2] (broadcast)."""
    c, s = rot[..., 0], rot[..., 1]
    x, y = v[..., 0], v[..., 1]
    return torch.stack([c * x + s * y, c * y - s * x], -1)


def to_scene(v: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Agent-frame vectors v [..., 2] back into the scene frame."""
    c, s = rot[..., 0], rot[..., 1]
    x, y = v[..., 0], v[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y], -1)
