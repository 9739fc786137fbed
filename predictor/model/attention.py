"""Agent-aware attention (AgentFormer, Yuan et al. 2021) and the transformer layers built on it.

A token belongs to one agent at one time step. Agent-aware attention scores a query against
a key with one pair of projections when both tokens belong to the same agent and with another
pair when they do not: ``score = same * (Qs Ks^T) + (1 - same) * (Qo Ko^T)``; values share one
projection. That lets a layer tell "my own past" from "the others' past" without agent ids
being part of the features.

Shapes: B windows, L tokens (time-major over N agents: token ``t * N + n``), S samples (the
decoder's; 1 elsewhere), H heads, dh the head size. Masks are additive biases (0 or ``NEG``);
``same`` is a bool ``[Lq, Lk]``.

The decoder runs its layers 12 times per call on a few hundred tokens, where the cost is the
number of small operators rather than arithmetic. So the layers run as plain functions over
weights gathered once per call (``CrossLayer.weights``), the self-attention projects queries,
keys and values with one product, and the cross-attention to the fixed context is folded into
two dense products per step (``AgentAwareAttention.fold``).
"""

from __future__ import annotations

import functools
import math

import torch
from torch import nn
from torch.nn import functional as F

NEG = -1e9  # additive mask: finite, so a query whose keys are all masked gets no NaN


@functools.lru_cache(maxsize=128)
def same_agent(n: int, frames: int, device: torch.device) -> torch.Tensor:
    """[frames * n, frames * n] bool: do two time-major tokens belong to the same agent?

    Cached (it depends on n only), and made outside inference mode so that training can use it.
    """
    with torch.inference_mode(False):
        ids = torch.arange(n, device=device).repeat(frames)
        return ids[:, None] == ids[None, :]


def _attend(q, k, v, same, bias):
    """Agent-aware attention of projected heads: queries ``q`` [2, ..., H, Lq, dh] (scaled by
    1 / sqrt(dh)) and keys ``k`` [2, ..., H, Lk, dh] (same-agent, other-agent), values ``v``
    [..., H, Lk, dh], additive key mask ``bias`` or None: [..., H, Lq, dh]."""
    scores = torch.where(same, *(q @ k.transpose(-1, -2)).unbind(0))  # [..., H, Lq, Lk]
    if bias is not None:
        scores = scores + bias
    return F.softmax(scores, dim=-1) @ v  # no dropout here: on CPU it costs more than the matmuls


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

    def fused(self) -> tuple[torch.Tensor, torch.Tensor]:
        """One projection [5D, D] (+ bias) for self-attention: the same-agent and other-agent
        queries, already scaled by 1 / sqrt(dh), then the two keys and the values."""
        scale = 1.0 / math.sqrt(self.dh)
        return (torch.cat([self.q.weight * scale, self.kv.weight]),
                torch.cat([self.q.bias * scale, self.kv.bias]))

    def fold(self, mem: torch.Tensor, bias: torch.Tensor, same: torch.Tensor) -> tuple:
        """Fold the query and output projections into fixed key tokens ``mem`` [B, Lk, D] with
        additive key mask ``bias`` [B, Lk], for the queries of each of N agents; ``same`` [N, Lk]
        tells which keys are the agent's own.

        A score is linear in its query token: ``(W_q x + b_q) . k = x . (W_q^T k) + b_q . k``,
        and the output is linear in the values: ``W_o sum_h a_h v_h = sum_h a_h (W_o,h v_h)``.
        So keys that many queries attend to (the context, for every decoder step and sample)
        can be projected once, per agent with its same-agent or other-agent projection already
        chosen for every key, into ``kq`` [B N, D, H Lk] (scaled), ``kq_bias`` [B N, 1, H Lk]
        (the mask included) and ``vo`` [B, H Lk, D]. Attending (``attend_folded``) is then two
        dense products and a softmax.
        """
        b, lk, d = mem.shape
        kv = self.kv(mem).view(b, lk, 3, self.h, self.dh).permute(2, 0, 3, 1, 4)
        k, v = kv[:2], kv[2]  # [2, B, H, Lk, dh], [B, H, Lk, dh]
        scale = 1.0 / math.sqrt(self.dh)
        kq = torch.einsum("ched,cbhje->cbdhj", self.q.weight.view(2, self.h, self.dh, d) * scale, k).contiguous()
        kq_bias = torch.einsum("che,cbhje->cbhj", self.q.bias.view(2, self.h, self.dh) * scale, k)
        own = same[:, None, :]  # [N, 1, Lk] over [B, 1, D or 1, H, Lk]
        kq = torch.where(own[:, None], kq[0, :, None], kq[1, :, None]).flatten(0, 1).flatten(-2)  # no copy
        kq_bias = (torch.where(own, kq_bias[0, :, None], kq_bias[1, :, None]) + bias[:, None, None])
        vo = torch.einsum("bhje,dhe->bhjd", v, self.out.weight.view(d, self.h, self.dh)).reshape(b, -1, d)
        return kq, kq_bias.flatten(0, 1).flatten(-2).unsqueeze(1), vo, self.out.bias, self.h


def attend_folded(x: torch.Tensor, folded: tuple) -> torch.Tensor:
    """Queries ``x`` [B N, X, D], X per agent, over ``AgentAwareAttention.fold``: [B, N X, D]."""
    kq, kq_bias, vo, out_bias, h = folded
    bn, nx, _ = x.shape
    att = torch.baddbmm(kq_bias, x, kq).view(bn, nx, h, -1).softmax(-1)  # [B N, X, H, Lk]
    return torch.baddbmm(out_bias, att.view(vo.shape[0], -1, kq.shape[-1]), vo)


class FeedForward(nn.Module):
    """The position-wise MLP of a transformer layer (applied by ``_feed_forward_block``)."""

    def __init__(self, d_model: int, d_ff: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_model, d_ff), nn.ReLU(), nn.Dropout(dropout),
                                 nn.Linear(d_ff, d_model), nn.Dropout(dropout))


def _self_attention_weights(att: AgentAwareAttention, ln: nn.LayerNorm, drop: float) -> tuple:
    return (att.h, att.dh, drop, ln.weight, ln.bias, *att.fused(), att.out.weight, att.out.bias)


def _feed_forward_weights(ff: FeedForward, ln: nn.LayerNorm, drop: float) -> tuple:
    return (drop, ln.weight, ln.bias, ff.net[0].weight, ff.net[0].bias, ff.net[3].weight, ff.net[3].bias)


def _dropout(x, p: float):
    return F.dropout(x, p) if p else x


def _self_attention_block(x, dims, keys, same, bias, weights):
    """``x + SelfAttention(LN(x))`` for tokens ``x``, contiguous, of ``dims`` = (B, L, S) in that
    order; ``keys`` as in ``CrossLayer.step``; ``bias`` broadcasts to [B, S, H, L, Lk]."""
    b, length, s = dims
    h, dh, drop, g, c, wp, bp, wo, bo = weights
    p = F.linear(torch.layer_norm(x, (h * dh,), g, c), wp, bp)
    p = p.view(b, length, s, 5, h, dh).permute(3, 0, 2, 4, 1, 5)  # [5, B, S, H, L, dh]
    q, kv = p[:2], keys(p[2:])
    y = _attend(q, kv[:2], kv[2], same, bias).permute(0, 3, 1, 2, 4).reshape(x.shape)
    return x + _dropout(F.linear(y, wo, bo), drop)


def _feed_forward_block(x, weights):
    """``x + FeedForward(LN(x))``."""
    drop, g, c, w1, b1, w2, b2 = weights
    y = F.relu(F.linear(torch.layer_norm(x, (x.shape[-1],), g, c), w1, b1))
    return x + _dropout(F.linear(_dropout(y, drop), w2, b2), drop)


class EncoderLayer(nn.Module):
    """Pre-norm layer: agent-aware self-attention, then feed-forward."""

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.att = AgentAwareAttention(d_model, n_heads)
        self.ff = FeedForward(d_model, d_ff, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, same, bias):
        """Tokens x [B, L, D], ``same`` [L, L], key mask ``bias`` [B, L]."""
        drop = self.drop.p if self.training else 0.0
        x = _self_attention_block(x.contiguous(), (x.shape[0], x.shape[1], 1), lambda kv: kv, same,
                                  bias[:, None, None, None], _self_attention_weights(self.att, self.ln1, drop))
        return _feed_forward_block(x, _feed_forward_weights(self.ff, self.ln2, drop))


class CrossLayer(nn.Module):
    """Pre-norm layer: agent-aware self-attention, cross-attention to the context, feed-forward.

    ``step`` takes the self-attention's keys through a callback so that an autoregressive
    decoder can cache the keys of earlier steps (the keys of a token depend only on that token),
    and the cross-attention's keys folded once (``cross_att.fold``).
    """

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float):
        super().__init__()
        self.ln1, self.ln2, self.ln3 = nn.LayerNorm(d_model), nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.self_att = AgentAwareAttention(d_model, n_heads)
        self.cross_att = AgentAwareAttention(d_model, n_heads)
        self.ff = FeedForward(d_model, d_ff, dropout)
        self.drop = nn.Dropout(dropout)

    def weights(self) -> tuple:
        """What ``step`` reads, gathered once per decoding pass (a module attribute lookup costs
        about as much as one of the decoder's small ops)."""
        drop = self.drop.p if self.training else 0.0
        return (_self_attention_weights(self.self_att, self.ln1, drop), drop, self.ln2.weight, self.ln2.bias,
                _feed_forward_weights(self.ff, self.ln3, drop))

    def step(self, x, dims, keys, self_same, self_bias, mem_fold, weights=None):
        """Update tokens ``x``, contiguous, of ``dims`` = (B, L, S) (S: the decoder's samples; 1
        elsewhere) in that order, and D features. The L tokens are time-major over N agents.

        ``keys(kv)`` gets the tokens' self-attention keys and values [3, B, S, H, L, dh]
        (same-agent keys, other-agent keys, values) and returns those to attend to, own
        included; ``weights`` is ``self.weights()`` if gathered already. ``mem_fold`` is
        ``cross_att.fold`` of the memory for the N agents.
        """
        b, length, s = dims
        self_w, drop, g, c, ff_w = weights or self.weights()
        x = _self_attention_block(x, dims, keys, self_same, self_bias, self_w)
        d = x.shape[-1]
        y = torch.layer_norm(x, (d,), g, c)
        n = mem_fold[0].shape[0] // b
        if length == n:  # one step of the decoder: [B, N, S, D] is already grouped by agent
            y = attend_folded(y.view(b * n, s, d), mem_fold).view(x.shape)
        else:  # time-major full sequences: group the queries by agent and back
            y = y.view(b, -1, n, s, d).transpose(1, 2).reshape(b * n, -1, d)
            y = attend_folded(y, mem_fold).view(b, n, -1, s, d).transpose(1, 2).reshape(x.shape)
        return _feed_forward_block(x + _dropout(y, drop), ff_w)

    def forward(self, x, self_same, self_bias, mem, mem_same, mem_bias):
        """Full sequences x [B, L, S, D]: ``mem`` [B, Lk, D] with key mask ``mem_bias`` [B, Lk];
        ``mem_same`` [N, Lk] marks each agent's own memory tokens."""
        return self.step(x.contiguous(), x.shape[:3], lambda kv: kv, self_same, self_bias,
                         self.cross_att.fold(mem, mem_bias, mem_same))


def sinusoid(t: torch.Tensor, d_model: int) -> torch.Tensor:
    """Temporal encoding of time indices ``t`` [...]: [..., d_model] (models keep a table of it)."""
    half = d_model // 2
    freq = torch.exp(torch.arange(half, dtype=torch.float32, device=t.device) * (-math.log(1e4) / half))
    ang = t.float().unsqueeze(-1) * freq  # [..., half]
    enc = torch.cat([ang.sin(), ang.cos()], dim=-1)
    return F.pad(enc, (0, d_model - 2 * half))
