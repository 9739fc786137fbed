"""Agent-aware attention: the folded cross-attention against the paper's formula, written out."""

from __future__ import annotations

import math

import torch

from predictor.model.attention import NEG, AgentAwareAttention, EncoderLayer, attend_folded, same_agent


def reference_attention(att: AgentAwareAttention, x, mem, same, bias):
    """Queries x [B, Lq, D] over mem [B, Lk, D]: per head, the same-agent projections score a
    query against its own agent's keys, the other-agent ones against the rest; softmax; values."""
    b, lq, d = x.shape
    h, dh = att.h, att.dh
    q = att.q(x).view(b, lq, 2, h, dh)
    k = att.kv(mem).view(b, -1, 3, h, dh)
    s_same = torch.einsum("bqhe,bkhe->bhqk", q[:, :, 0], k[:, :, 0])
    s_other = torch.einsum("bqhe,bkhe->bhqk", q[:, :, 1], k[:, :, 1])
    scores = torch.where(same, s_same, s_other) / math.sqrt(dh) + bias[:, None, None, :]
    y = torch.einsum("bhqk,bkhe->bqhe", scores.softmax(-1), k[:, :, 2]).reshape(b, lq, d)
    return att.out(y)


def test_folded_cross_attention_equals_the_formula():
    torch.manual_seed(0)
    b, n, frames, queries_per_agent, d = 2, 3, 4, 5, 32
    att = AgentAwareAttention(d, n_heads=4)
    mem = torch.randn(b, frames * n, d)
    bias = torch.zeros(b, frames * n)
    bias[1, n - 1::n] = NEG  # window 1: the last agent is padding
    own = same_agent(n, frames, torch.device("cpu"))[:n]  # [N, 4N]
    x = torch.randn(b, n, queries_per_agent, d)  # grouped by agent, as attend_folded wants them
    with torch.no_grad():
        folded = attend_folded(x.view(b * n, queries_per_agent, d), att.fold(mem, bias, own))
        ref = reference_attention(att, x.view(b, -1, d), mem, own.repeat_interleave(queries_per_agent, 0), bias)
    torch.testing.assert_close(folded, ref, rtol=1e-5, atol=1e-5)
    # the same-agent projections matter: swapping them for the other-agent ones changes the answer
    with torch.no_grad():
        mixed = attend_folded(x.view(b * n, queries_per_agent, d), att.fold(mem, bias, ~own))
    assert (mixed - ref).abs().max() > 1e-3


def test_same_agent_masks_made_at_inference_serve_training():
    with torch.inference_mode():
        mask = same_agent(5, 3, torch.device("cpu"))
    assert not mask.is_inference()
    assert mask.shape == (15, 15) and mask[0, 5] and mask[0, 10] and not mask[0, 1]
    assert same_agent(5, 3, torch.device("cpu")) is mask  # cached
    layer = EncoderLayer(16, n_heads=2, d_ff=32, dropout=0.1)
    x = torch.randn(1, 15, 16, requires_grad=True)
    layer(x, mask, torch.zeros(1, 15)).sum().backward()  # an inference tensor would refuse to be saved for backward
    assert x.grad is not None and x.grad.abs().sum() > 0
