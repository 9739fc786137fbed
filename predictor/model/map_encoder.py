"""A small CNN that turns each agent's map patch into a feature vector.

The patch (``batch["map"]``, [B, N, 3, P, P], agent-centred and heading-aligned, channels
drivable / road divider / lane divider in [0, 1]) is resized to ``patch`` pixels, so the
network's cost does not depend on the data layer's patch size. Windows without a map
(``has_map`` False, e.g. simulator traffic) get a learned "no map" vector instead of the
CNN's answer to an all-zero image, which keeps the two cases apart.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class MapEncoder(nn.Module):
    """Map patch [3, P, P] -> feature [out_dim], for the real agents of a batch only."""

    def __init__(self, out_dim: int, patch: int = 32, channels: tuple[int, ...] = (16, 32, 32)):
        super().__init__()
        layers, c_in = [], 3
        for c in channels:  # each conv halves the resolution
            layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            c_in = c
        self.conv = nn.Sequential(*layers).to(memory_format=torch.channels_last)  # ~15 % faster on CPU
        self.patch = patch
        self.pool = nn.AdaptiveAvgPool2d(2)  # keeps a coarse left/right/ahead/behind layout
        self.fc = nn.Linear(c_in * 4, out_dim)
        self.no_map = nn.Parameter(torch.zeros(out_dim))

    def forward(self, maps: torch.Tensor, has_map: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
        """maps [B, N, 3, P, P], has_map [B] bool, agent_mask [B, N] bool -> [B, N, out_dim]."""
        b, n = agent_mask.shape
        out = self.no_map.expand(b, n, -1)
        sel = agent_mask & has_map[:, None]  # [B, N]: agents whose patch is worth encoding
        if not bool(sel.any()):
            return out
        every = bool(sel.all())  # the usual case at inference: no gather and scatter
        x = maps.flatten(0, 1) if every else maps[sel]  # [M, 3, P, P]
        if x.shape[-1] != self.patch or x.shape[-2] != self.patch:
            x = F.interpolate(x, size=(self.patch, self.patch), mode="area")
        feat = self.fc(self.pool(self.conv(x)).flatten(1))  # [M, out_dim]
        if every:
            return feat.view(b, n, -1)
        out = out.clone()
        out[sel] = feat
        return out
