"""The loss of one training step: reconstruction, KL, variety and the PrefCVAE term (see ``predictor.training``)."""

from __future__ import annotations

import torch
from torch import nn

from predictor.config import Config
from predictor.model import beta as beta_latent
from predictor.prefcvae import preference_from_predictions, sample_pairs


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (x * mask).sum() / mask.sum().clamp_min(1)


class LossModule(nn.Module):
    """model + config -> (total loss, {term: tensor}); the unit DDP wraps (its forward syncs grads)."""

    def __init__(self, model, cfg: Config):
        super().__init__()
        self.model = model
        self.cfg = cfg

    def forward(self, batch: dict):
        t, p = self.cfg.train, self.cfg.pref
        model = self.model
        fut, fmask = batch["fut"], batch["fut_mask"]
        agents = batch["agent_mask"] & fmask.any(-1)  # [B, N] agents with some future to learn from
        ctx = model.context(batch)
        ap, bp = (x.float() for x in model.prior(ctx))  # [B, N, nz]
        aq, bq = (x.float() for x in model.posterior(ctx, fut, fmask))
        b_, n_ = agents.shape
        use_pref = p.weight > 0 and p.use_rate > 0
        z_post = beta_latent.rsample(aq, bq).unsqueeze(2)  # [B, N, 1, nz]
        z_prior = beta_latent.rsample(ap, bp, n=t.sample_k)  # [B, N, K, nz]
        zs = [z_post, z_prior]
        if use_pref:
            z_pair = sample_pairs((b_, n_), model.nz, p.dims, p.z_range, agents.device,
                                  shared_rest=p.shared_rest)  # [B, N, 2P, nz]
            zs.append(z_pair)
        pred = model.decode(ctx, torch.cat(zs, dim=2)).float()  # [B, N, S, 12, 2]
        sq = ((pred - fut.unsqueeze(2)) ** 2).sum(-1) * fmask.unsqueeze(2)  # [B, N, S, 12]
        recon = _masked_mean(sq[:, :, 0].sum(-1), agents)
        variety = _masked_mean(sq[:, :, 1:1 + t.sample_k].sum(-1).min(-1).values, agents)
        kl = _masked_mean(beta_latent.kl_clipped(aq, bq, ap, bp, t.kl_min_clip), agents)
        terms = {"recon": recon, "kl": kl, "variety": variety}
        total = t.recon_weight * recon + t.kl_weight * kl + t.variety_weight * variety
        if use_pref:
            pref, stats = preference_from_predictions(z_pair, pred[:, :, 1 + t.sample_k:], batch, p)
            total = total + pref
            terms["pref"] = pref
            terms.update({k: torch.tensor(v) for k, v in stats.items()})
        terms["total"] = total
        return total, terms
