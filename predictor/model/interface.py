"""What every trajectory CVAE in this project offers (beta-AgentFormer, the MLP reference).

The PrefCVAE loss (`predictor.prefcvae`), training (`predictor.training`), evaluation
(`predictor.evaluate`) and inference (`predictor.api`) only use these four calls, which
is what makes the preference term model-agnostic.

Shapes: B windows, N agents (padded), S samples per agent, nz latent dims, T = 12.
The latent is Beta-distributed on [0, 1]^nz; (alpha, beta) are the concentrations.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class TrajectoryCVAE(nn.Module):
    """Abstract CVAE over the batch contract of ``predictor.data.batch``."""

    nz: int  # latent size
    arch: str  # architecture name stored in checkpoints ("beta_agentformer", "mlp_cvae")

    def context(self, batch: dict) -> Any:
        """Encode the past (and map, neighbours); computed once, reused for all samples."""
        raise NotImplementedError

    def prior(self, ctx: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """p(z | x): Beta concentrations (alpha, beta), each [B, N, nz], both > 1."""
        raise NotImplementedError

    def posterior(self, ctx: Any, fut: torch.Tensor, fut_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | x, y) for a future ``fut`` [B, N, 12, 2] in world frame: (alpha, beta) [B, N, nz]."""
        raise NotImplementedError

    def decode(self, ctx: Any, z: torch.Tensor) -> torch.Tensor:
        """The expected future for latents ``z`` [B, N, S, nz]: world positions [B, N, S, 12, 2]."""
        raise NotImplementedError
