"""Trajectory CVAEs behind one contract (``interface.TrajectoryCVAE``) and a registry to build them.

``build_model(arch, **cfg)`` is how training and checkpoint loading make a model:
"beta_agentformer" (``agentformer.BetaAgentFormer``, keywords = ``AgentFormerConfig`` fields)
or "mlp_cvae" (``mlp_cvae.MLPCVAE``, the per-agent reference model). ``MODEL_VERSION`` is
stored in checkpoints; bump it when a change makes old weights unloadable. Imported by the rest
of ``predictor`` (training, checkpoints, the Predictor) and by ``benchmarks``; it imports only
``common``, ``predictor.data.batch`` and itself.
"""

from __future__ import annotations

from common.errors import InputError
from predictor.model.interface import TrajectoryCVAE

MODEL_VERSION = 1
ARCHS = ("beta_agentformer", "mlp_cvae")


def build_model(arch: str, **cfg) -> TrajectoryCVAE:
    """A fresh model of architecture ``arch`` with config keywords ``cfg``."""
    if arch == "beta_agentformer":
        from predictor.model.agentformer import BetaAgentFormer

        return BetaAgentFormer(**cfg)
    if arch == "mlp_cvae":
        from predictor.model.mlp_cvae import MLPCVAE  # written by the training side

        return MLPCVAE(**cfg)
    raise InputError(f"model.arch: unknown architecture {arch!r}; known: {', '.join(ARCHS)}")
