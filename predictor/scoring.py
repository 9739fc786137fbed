"""The scoring pieces that evaluation, validation during training and the figures share.

K prior samples and a latent traversal per agent (:func:`sample_latents`), scored against
the truth (:func:`score_decodes`: minADE/minFDE over the K samples, ADE/FDE and the semantic
metric per traversal level), and the split a report is computed on (:func:`open_split`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from common.errors import InputError
from predictor.data.batch import eval_mask
from predictor.metrics import SEMANTIC_METRICS, along_levels, displacement_errors, min_ade_fde
from predictor.model import beta as beta_latent

K_SAMPLES = 5


@dataclass
class Semantic:
    """The latent dimension that is traversed and the metric it should control."""

    dim: int = 0
    metric: str = "average_velocity"




def traversal_latents(base: torch.Tensor, dim: int, levels) -> torch.Tensor:
    """``base`` [..., nz] repeated per level with the semantic ``dim`` set to it: [..., L, nz]."""
    z = base.unsqueeze(-2).expand(*base.shape[:-1], len(levels), base.shape[-1]).clone()
    z[..., dim] = torch.as_tensor(levels, dtype=torch.float32).to(z.device, z.dtype)
    return z


def prior_traversal(alpha, beta_, dim: int, levels, gen: torch.Generator) -> torch.Tensor:
    """The report's traversal: one prior draw per agent, repeated per level: [B, N, L, nz]."""
    return traversal_latents(beta_latent.rsample(alpha, beta_, n=1, generator=gen)[..., 0, :], dim, levels)


def sample_latents(alpha, beta_, dim: int, levels, gen: torch.Generator,
                   base: torch.Tensor | None = None) -> torch.Tensor:
    """K_SAMPLES prior draws, then the traversal of ``base`` (default: one more prior draw): [B, N, K + L, nz]."""
    samples = beta_latent.rsample(alpha, beta_, n=K_SAMPLES, generator=gen)  # [B, N, K, nz]
    trav = prior_traversal(alpha, beta_, dim, levels, gen) if base is None else traversal_latents(base, dim, levels)
    return torch.cat([samples, trav], dim=2)


def score_decodes(batch: dict, decoded: torch.Tensor, semantic: Semantic) -> dict[str, np.ndarray]:
    """Accuracy and traversal of one batch's decodes [B, N, K + L, 12, 2] (``sample_latents`` order).

    Per evaluated agent (A of them): ``min_ade`` / ``min_fde`` (best of the K samples), ``ade`` /
    ``fde`` and ``metric`` (the semantic metric) per traversal level, the window within the batch
    (``win``), ``agent_id`` and ``scene``.
    """
    samples, trav = decoded[:, :, :K_SAMPLES], decoded[:, :, K_SAMPLES:]
    metric = along_levels(SEMANTIC_METRICS[semantic.metric], batch["past"], trav, batch["heading"][..., -1])
    m = eval_mask(batch)  # [B, N]
    gt = batch["fut"][m].cpu().numpy()  # [A, 12, 2]
    min_ade, min_fde = min_ade_fde(samples[m].cpu().numpy(), gt)
    ade, fde = displacement_errors(trav[m].cpu().numpy(), gt[:, None])  # [A, L]
    win = torch.nonzero(m, as_tuple=True)[0].cpu().numpy()  # window index within the batch, per agent
    return {
        "win": win, "agent_id": batch["agent_id"][m].cpu().numpy(),
        "scene": np.asarray(batch["scene"], dtype=object)[win],
        "min_ade": min_ade, "min_fde": min_fde, "ade": ade, "fde": fde, "metric": metric[m].cpu().numpy(),
    }



def open_split(data_root, split: str, options: dict, scenes: list[str] | None = None):
    """The split's TrajectoryDataset; InputError for a missing split folder or a split without windows."""
    from predictor.data import TrajectoryDataset

    folder = Path(data_root) / "label" / split
    if not folder.is_dir():
        raise InputError(f"{folder}: split folder not found")
    ds = TrajectoryDataset(data_root, split, scenes=scenes, **options)
    if len(ds) == 0:
        raise InputError(f"{folder}: split has no prediction windows")
    return ds
