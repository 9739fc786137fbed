"""The PrefCVAE preference loss (paper Sec. "Weakly Labelling Preference" and "Preference Loss").

Model-agnostic: the training term only calls ``model.decode(ctx, z)`` of the
``predictor.model.interface.TrajectoryCVAE`` contract, so any CVAE with a decoder can use it
(tests train the MLP reference CVAE with it as well as beta-AgentFormer).

* ``preference_probability(z0, z1, m0, m1, eta)`` — the oracle preference P (paper Eq. for P̂):
  ((z1 - z0) * sigmoid(eta * (m0 - m1)) + z0) / (z0 + z1).
* ``preference_loss(z0, z1, m0, m1, eta)`` — the cross entropy (paper Eq. for L_pref):
  -[P log(z0 / (z0 + z1)) + (1 - P) log(z1 / (z0 + z1))].

Both are element-wise on tensors, with z0 < z1 the two sampled semantic latents and m0, m1 the
semantic metric of the two decoded predictions. The loss is small when m0 < m1 (the smaller
latent gives the smaller metric: "aligned") and large otherwise.

``preference_term(model, ctx, batch, cfg)`` is the training term lambda * mean(b * L_pref),
b ~ Bernoulli(nu) per pair (nu = the "use rate"; a dropped pair contributes nothing).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from predictor.metrics import SEMANTIC_METRICS


def preference_probability(z0, z1, m0, m1, eta: float):
    """Oracle preference P̂ in [z0/(z0+z1), z1/(z0+z1)]: high when m0 > m1 (misaligned)."""
    return ((z1 - z0) * torch.sigmoid(eta * (m0 - m1)) + z0) / (z0 + z1)


def preference_loss(z0, z1, m0, m1, eta: float):
    """Cross entropy between P̂ and the latent ratio z0/(z0+z1); element-wise."""
    p = preference_probability(z0, z1, m0, m1, eta)
    total = z0 + z1
    return -(p * torch.log(z0 / total) + (1.0 - p) * torch.log(z1 / total))


@dataclass
class SemanticDim:
    """One semantic latent dimension and the metric it is taught to mean."""

    dim: int = 0
    metric: str = "average_velocity"
    weight: float = 1.0  # this dim's share of lambda: its term is lambda * weight * L_pref
    eta: float | None = None  # this dim's oracle sharpness per metric unit (None: PrefConfig.eta)


@dataclass
class PrefConfig:
    """Options of the preference term (the ``pref`` section of the training config)."""

    weight: float = 16.0  # lambda
    use_rate: float = 0.25  # nu, Bernoulli probability that a pair is used
    eta: float = 10.0  # sigmoid sharpness of the oracle preference
    z_range: tuple[float, float] = (0.05, 0.95)  # U(z_min, z_max) for the auxiliary latents
    dims: list[SemanticDim] = field(default_factory=lambda: [SemanticDim()])
    # the pair's other latent dims: "independent" (the paper: each of the two samples draws its own) or
    # "shared" (both samples carry the same values there, so only the semantic dim differs, as when the
    # knob is traversed with the rest held; with two knobs, the other knob no longer confounds the pair)
    pair_rest: str = "independent"

    @property
    def shared_rest(self) -> bool:
        """Whether the two samples of a pair share every dim but their own (``pair_rest == "shared"``)."""
        return self.pair_rest == "shared"


PAIR_REST = ("independent", "shared")


def sample_pairs(shape: tuple[int, int], nz: int, dims: list[SemanticDim], z_range, device,
                 generator: torch.Generator | None = None, shared_rest: bool = False) -> torch.Tensor:
    """Auxiliary latents [B, N, 2P, nz]: pair p (slots 2p, 2p+1) is sorted on semantic dim p only.

    Each semantic dimension gets its own pair so that its ordering is not confounded with the
    ordering of another semantic dimension; all other dims are independent uniforms, or (``shared_rest``)
    one uniform draw that both samples of the pair carry.
    """
    lo, hi = z_range
    n_pairs = len(dims)
    z = torch.rand(*shape, 2 * n_pairs, nz, device=device, generator=generator) * (hi - lo) + lo
    z = z.view(*shape, n_pairs, 2, nz)
    for p, sd in enumerate(dims):
        if shared_rest:  # the second sample takes the first's values on every dim but its own
            own = z[..., p, 1, sd.dim].clone()
            z[..., p, 1, :] = z[..., p, 0, :]
            z[..., p, 1, sd.dim] = own
        sorted_d, _ = z[..., p, :, sd.dim].sort(dim=-1)  # [B, N, 2], z0 < z1
        z[..., p, :, sd.dim] = sorted_d
    return z.view(*shape, 2 * n_pairs, nz)


def preference_term(model, ctx, batch: dict, cfg: PrefConfig, generator: torch.Generator | None = None):
    """lambda * weight_d * mean over agents of b * L_pref, summed over semantic dims d; returns (loss, stats).

    Needs only ``model.decode``: this is what makes the term model-agnostic.
    """
    mask = batch["agent_mask"]  # [B, N]
    z = sample_pairs(tuple(mask.shape), model.nz, cfg.dims, cfg.z_range, mask.device, generator,
                     cfg.shared_rest)  # [B, N, 2P, nz]
    return preference_from_predictions(z, model.decode(ctx, z), batch, cfg, generator)


def preference_from_predictions(z: torch.Tensor, pred: torch.Tensor, batch: dict, cfg: PrefConfig,
                                generator: torch.Generator | None = None):
    """The term from pairs ``z`` [B, N, 2P, nz] already decoded to expected futures ``pred`` [B, N, 2P, 12, 2].

    Every real agent (``agent_mask``) gives one pair per semantic dim: the metric needs only the
    observed past and the two decoded futures, not the ground-truth future. Stats: the fraction
    of aligned pairs (m0 < m1) and the mean L_pref over all pairs, per semantic dim.
    """
    mask = batch["agent_mask"]  # [B, N]
    n_valid = mask.sum().clamp_min(1)
    b_, n_ = mask.shape
    pred = pred.float()
    s = z.shape[2]
    past = batch["past"].unsqueeze(2).expand(b_, n_, s, *batch["past"].shape[2:])  # [B, N, 2P, 4, 2]
    heading = batch["heading"][..., -1].unsqueeze(2).expand(b_, n_, s)  # [B, N, 2P]
    loss = pred.new_zeros(())
    stats: dict[str, float] = {}
    for p, sd in enumerate(cfg.dims):
        sl = slice(2 * p, 2 * p + 2)
        m = SEMANTIC_METRICS[sd.metric](past[:, :, sl], pred[:, :, sl], heading[:, :, sl])  # [B, N, 2]
        z0, z1 = z[:, :, 2 * p, sd.dim], z[:, :, 2 * p + 1, sd.dim]
        lp = preference_loss(z0, z1, m[..., 0], m[..., 1], cfg.eta if sd.eta is None else sd.eta)  # [B, N]
        keep = (torch.rand(b_, n_, device=mask.device, generator=generator) < cfg.use_rate) & mask
        loss = loss + cfg.weight * sd.weight * (lp * keep).sum() / n_valid
        with torch.no_grad():
            tag = sd.metric if len(cfg.dims) == 1 else f"{sd.metric}_{sd.dim}"
            stats[f"aligned_{tag}"] = float(((m[..., 0] < m[..., 1]) & mask).sum() / n_valid)
            stats[f"lpref_{tag}"] = float((lp * mask).sum() / n_valid)
    return loss, stats
