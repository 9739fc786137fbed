"""Coverage at equal K: with the same number of futures, which sampler covers what really happens?

For K in COVERAGE_K and every sampler the project offers, per evaluated agent, the best of its
K futures against the truth: minADE_K, minFDE_K, and a miss when minFDE_K > MISS_M. The samplers
are the prediction modes of :mod:`common.modes` that a predictor serves:

* ``random`` — K draws from the prior (the paper's protocol; the first K of one set of
  max(COVERAGE_K) draws, so K = 3 is a prefix of K = 5);
* ``controlled`` — the semantic latent on ``Mode.CONTROLLED.default_levels(K)`` (a model with two
  semantic dims: both, on the plane layout), the other dims at the prior mode, exactly as
  ``Predictor`` places them;
* ``inferred`` — what the inferred mode gives a vehicle without a belief yet (a window holds no
  more than the 2 s the model conditions on, less than the 8 s a belief needs): the semantic
  latent at the prior's quantiles ``Mode.INFERRED.belief_quantiles(K)``, the other dims at the
  prior mode;
* ``mode`` — the prior mode; ``cv`` and ``static`` — the Predictor's model-free baselines
  (:func:`predictor.api.baseline_futures` on the gap-filled history). These give one future
  whatever K is, so their value is the same at every K.

``report["coverage"][mode][K] = {"minADE", "minFDE", "miss_rate"}`` (K as a string key in JSON).
"""

from __future__ import annotations

import numpy as np
import torch

from common.modes import Mode
from predictor.api import baseline_futures
from predictor.data.batch import eval_mask
from predictor.inputs import fill_missing
from predictor.metrics import displacement_errors
from predictor.model import beta as beta_latent

COVERAGE_K = (1, 3, 5, 9)
MISS_M = 2.0  # m: a miss when the best of the K final positions is farther than this


def coverage_latents(alpha: torch.Tensor, beta_: torch.Tensor, dims, gen: torch.Generator) -> torch.Tensor:
    """Latents [B, N, S, nz] of the model samplers, in :func:`coverage_slices` order.

    ``dims``: the semantic dim, or the list of them (two: the controlled set is the plane layout
    of ``Mode.CONTROLLED.default_levels(K, 2)``).
    """
    dims = [int(dims)] if np.ndim(dims) == 0 else [int(d) for d in dims]
    mode = beta_latent.mode(alpha, beta_)  # [B, N, nz]
    parts = [beta_latent.rsample(alpha, beta_, n=max(COVERAGE_K), generator=gen)]  # random
    for k in COVERAGE_K:  # controlled
        z = mode.unsqueeze(2).repeat(1, 1, k, 1)
        levels = Mode.CONTROLLED.default_levels(k, len(dims)).reshape(k, len(dims))
        z[..., dims] = torch.as_tensor(levels, dtype=z.dtype)
        parts.append(z)
    a0, b0 = alpha[..., dims[0]].double().numpy(), beta_[..., dims[0]].double().numpy()  # [B, N]
    for k in COVERAGE_K:  # inferred, for a vehicle not seen long enough: its prior's quantiles
        z = mode.unsqueeze(2).repeat(1, 1, k, 1)
        q = beta_latent.quantiles(a0[..., None], b0[..., None], Mode.INFERRED.belief_quantiles(k))  # [B, N, k]
        z[..., dims[0]] = torch.as_tensor(q, dtype=z.dtype)
        parts.append(z)
    parts.append(mode.unsqueeze(2))  # mode
    return torch.cat(parts, dim=2)


def coverage_slices() -> dict[tuple[str, int], slice]:
    """Where each (sampler, K) set lies along the sample axis of :func:`coverage_latents`."""
    out, start = {}, max(COVERAGE_K)
    for k in COVERAGE_K:
        out[(Mode.RANDOM.value, k)] = slice(0, k)
        out[(Mode.CONTROLLED.value, k)] = slice(start, start + k)
        start += k
    for k in COVERAGE_K:
        out[(Mode.INFERRED.value, k)] = slice(start, start + k)
        start += k
    for k in COVERAGE_K:
        out[(Mode.MODE.value, k)] = slice(start, start + 1)
    return out


def best_of(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """minADE and minFDE per agent over the K futures: pred [A, K, 12, 2], gt [A, 12, 2] -> [A], [A]."""
    ade, fde = displacement_errors(pred, gt[:, None])
    return ade.min(1), fde.min(1)


def score_coverage(batch: dict, decoded: torch.Tensor) -> dict[str, np.ndarray]:
    """Per evaluated agent, ``cov_ade/<mode>/<K>`` and ``cov_fde/<mode>/<K>`` from the decodes of
    :func:`coverage_latents` [B, N, S, 12, 2] and the model-free baselines."""
    m = eval_mask(batch)
    gt = batch["fut"][m].cpu().numpy()
    out = {}
    for (mode, k), sl in coverage_slices().items():
        out[f"cov_ade/{mode}/{k}"], out[f"cov_fde/{mode}/{k}"] = best_of(decoded[:, :, sl][m].cpu().numpy(), gt)
    mask = batch["past_mask"][m].cpu().numpy()
    filled = fill_missing(batch["past"][m].cpu().numpy(), mask)
    for mode in (Mode.CV, Mode.STATIC):  # the Predictor's own baselines
        ade, fde = best_of(baseline_futures(filled, mask, mode, 1), gt)
        for k in COVERAGE_K:
            out[f"cov_ade/{mode.value}/{k}"], out[f"cov_fde/{mode.value}/{k}"] = ade, fde
    return out


def summarize_coverage(res: dict[str, np.ndarray]) -> dict[str, dict[str, dict[str, float]]]:
    """``coverage[mode][K] = {minADE, minFDE, miss_rate}`` from the per-agent arrays."""
    cov: dict[str, dict[str, dict[str, float]]] = {}
    for key in res:
        if not key.startswith("cov_ade/"):
            continue
        _, mode, k = key.split("/")
        fde = res[f"cov_fde/{mode}/{k}"]
        cov.setdefault(mode, {})[k] = {"minADE": float(res[key].mean()), "minFDE": float(fde.mean()),
                                       "miss_rate": float((fde > MISS_M).mean())}
    order = [m.value for m in Mode if m.value in cov]
    return {m: dict(sorted(cov[m].items(), key=lambda kv: int(kv[0]))) for m in order}
