"""Test helpers: a synthetic batch laid out exactly as ``predictor.data.batch`` (tests, speed benchmarks).

Agents drive straight at random constant velocities with a little noise, inside a 40 m
square far from the world origin (so that forgetting to normalise shows), with random binary
map patches. Real windows come from ``predictor.data``; this is for when shapes, masks and
timings matter more than realism.
"""

from __future__ import annotations

import torch

from common.timegrid import FRAME_DT, FUTURE_FRAMES, PAST_FRAMES


def example_batch(counts=(3, 1, 2), seed: int = 0, patch: int = 32, has_map: bool = True) -> dict:
    """B = len(counts) windows holding counts[i] real agents each, padded to max(counts)."""
    g = torch.Generator().manual_seed(seed)
    b, n = len(counts), max(counts)
    agent_mask = torch.zeros(b, n, dtype=torch.bool)
    for i, c in enumerate(counts):
        agent_mask[i, :c] = True
    m = agent_mask[..., None]  # [B, N, 1]
    start = 600.0 + 40.0 * torch.rand(b, n, 1, 2, generator=g)
    vel = 2.0 + 8.0 * torch.rand(b, n, 1, 2, generator=g)  # m/s
    steps = torch.arange(-PAST_FRAMES + 1, FUTURE_FRAMES + 1).view(1, 1, -1, 1) * FRAME_DT  # s
    track = start + vel * steps + 0.3 * torch.randn(b, n, PAST_FRAMES + FUTURE_FRAMES, 2, generator=g)
    track = track * m[..., None]  # [B, N, 16, 2], padding at 0
    maps = (torch.rand(b, n, 3, patch, patch, generator=g) > 0.5).float() * m[..., None, None]
    return {
        "past": track[:, :, :PAST_FRAMES].contiguous(),
        "past_mask": m.expand(b, n, PAST_FRAMES).clone(),
        "fut": track[:, :, PAST_FRAMES:].contiguous(),
        "fut_mask": m.expand(b, n, FUTURE_FRAMES).clone(),
        "heading": torch.atan2(vel[..., 1], vel[..., 0]).expand(b, n, PAST_FRAMES) * m,
        "vel": vel.expand(b, n, PAST_FRAMES, 2) * m[..., None],
        "size": torch.tensor([4.5, 1.9]).expand(b, n, 2) * m,
        "category": torch.zeros(b, n, dtype=torch.long),
        "challenge": agent_mask.clone(),
        "agent_mask": agent_mask,
        "agent_id": torch.where(agent_mask, torch.arange(n).expand(b, n), torch.full((b, n), -1)),
        "map": maps if has_map else torch.zeros_like(maps),
        "has_map": torch.full((b,), has_map, dtype=torch.bool),
        "frame": torch.arange(b, dtype=torch.int64),
        "scene": [f"scene-{i:04d}" for i in range(b)],
    }
