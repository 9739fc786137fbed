"""Agent-aware attention (AgentFormer, Yuan et al. 2021) and the transformer layers built on it.

A token belongs to one agent at one time step. Agent-aware attention scores a query against
a key with one pair of projections when both tokens belong to the same agent and with another
pair when they do not: ``score = same * (Qs Ks^T) + (1 - same) * (Qo Ko^T)``; values share one
projection. That lets a layer tell "my own past" from "the others' past" without agent ids
being part of the features.

Shapes: ``...`` are leading batch dims (windows, and samples in the decoder), H heads, dh the
head size, Lq / Lk query / key lengths. Masks are additive biases (0 or ``NEG``) that
broadcast to ``[..., H, Lq, Lk]``; ``same`` is a bool ``[Lq, Lk]`` (or broadcastable).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

NEG = -1e9  # additive mask: finite, so a query whose keys are all masked gets no NaN


class AgentAwareAttention(nn.Module):
    """Multi-head attention with separate same-agent / other-agent query and key projections."""

    def __init__(self, d_model: int, n_heads: int):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model {d_model} is not divisible by n_heads {n_heads}")
        self.h, self.dh = n_heads, d_model // n_heads
        self.q = nn.Linear(d_model, 2 * d_model)  # same-agent and other-agent queries
        self.kv = nn.Linear(d_model, 3 * d_model)  # same-agent keys, other-agent keys, values
        self.out = nn.Linear(d_model, d_model)

    def _heads(self, x: torch.Tensor, n: int) -> torch.Tensor:
        """[..., L, n * D] -> [n, ..., H, L, dh] (a view where possible)."""
        *lead, length, _ = x.shape
        return x.view(*lead, length, n, self.h, self.dh).movedim(-3, 0).movedim(-3, -2)

    def keys(self, mem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Project key/value tokens once (cacheable): [..., Lk, D] -> keys [2, ..., H, Lk, dh]
        (same-agent, other-agent) and values [..., H, Lk, dh]."""
        kv = self._heads(self.kv(mem), 3)
        return kv[:2], kv[2]

    def attend(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor], same: torch.Tensor,
               bias: torch.Tensor | None) -> torch.Tensor:
        """Queries ``x`` [..., Lq, D] over projected keys ``kv``: [..., Lq, D]."""
        q = self._heads(self.q(x), 2)  # [2, ..., H, Lq, dh]
        k, v = kv
        scores = q @ k.transpose(-1, -2)  # [2, ..., H, Lq, Lk]: same-agent and other-agent scores
        scores = torch.where(same, scores[0], scores[1])
        scale = 1.0 / math.sqrt(self.dh)
        scores = scores * scale if bias is None else torch.add(bias, scores, alpha=scale)
        att = F.softmax(scores, dim=-1)  # no dropout here: on CPU it costs more than the matmuls
        y = (att @ v).transpose(-3, -2).flatten(-2)  # [..., Lq, D]
        return self.out(y)

    def forward(self, x, mem, same, bias=None):
        return self.attend(x, self.keys(mem), same, bias)


class FeedForward(nn.Module):
    """Position-wise MLP of a transformer layer."""

    def __init__(self, d_model: int, d_ff: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_model, d_ff), nn.ReLU(), nn.Dropout(dropout),
                                 nn.Linear(d_ff, d_model), nn.Dropout(dropout))

    def forward(self, x):
        return self.net(x)


class EncoderLayer(nn.Module):
    """Pre-norm layer: agent-aware self-attention, then feed-forward."""

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.att = AgentAwareAttention(d_model, n_heads)
        self.ff = FeedForward(d_model, d_ff, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, same, bias):
        h = self.ln1(x)
        x = x + self.drop(self.att(h, h, same, bias))
        return x + self.ff(self.ln2(x))


class CrossLayer(nn.Module):
    """Pre-norm layer: agent-aware self-attention, cross-attention to the context, feed-forward.

    The self-attention is split into ``self_keys`` / ``step`` so that an autoregressive decoder
    can cache the keys of earlier steps (the keys of a token depend only on that token).
    """

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float):
        super().__init__()
        self.ln1, self.ln2, self.ln3 = nn.LayerNorm(d_model), nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.self_att = AgentAwareAttention(d_model, n_heads)
        self.cross_att = AgentAwareAttention(d_model, n_heads)
        self.ff = FeedForward(d_model, d_ff, dropout)
        self.drop = nn.Dropout(dropout)

    def self_keys(self, x):
        """Self-attention keys/values of tokens ``x`` [..., L, D] (what a decoder caches)."""
        return self.self_att.keys(self.ln1(x))

    def step(self, x, self_kv, self_same, self_bias, mem_kv, mem_same, mem_bias):
        """Update tokens ``x`` [..., Lq, D] given the self keys (own included) and memory keys.

        ``mem_same`` is [Lq, Lk]; for decoder tokens [B, S, Lq, D] over memory keys shared by
        the samples ([B, 1, ...]) it may be [S * Lq, Lk]: the samples are then folded into the
        queries, one matmul instead of S broadcast ones.
        """
        x = x + self.drop(self.self_att.attend(self.ln1(x), self_kv, self_same, self_bias))
        h = self.ln2(x)
        if mem_same.shape[0] != h.shape[-2]:
            b, s, length, d = h.shape
            h = self.cross_att.attend(h.reshape(b, 1, s * length, d), mem_kv, mem_same, mem_bias)
            h = h.view(b, s, length, d)
        else:
            h = self.cross_att.attend(h, mem_kv, mem_same, mem_bias)
        x = x + self.drop(h)
        return x + self.ff(self.ln3(x))

    def forward(self, x, self_same, self_bias, mem, mem_same, mem_bias):
        return self.step(x, self.self_keys(x), self_same, self_bias,
                         self.cross_att.keys(mem), mem_same, mem_bias)


def sinusoid(t: torch.Tensor, d_model: int) -> torch.Tensor:
    """Temporal encoding of time indices ``t`` [...]: [..., d_model] (models keep a table of it)."""
    half = d_model // 2
    freq = torch.exp(torch.arange(half, dtype=torch.float32, device=t.device) * (-math.log(1e4) / half))
    ang = t.float().unsqueeze(-1) * freq  # [..., half]
    enc = torch.cat([ang.sin(), ang.cos()], dim=-1)
    return F.pad(enc, (0, d_model - 2 * half))
