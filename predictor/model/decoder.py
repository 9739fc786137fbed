"""The autoregressive future decoder of beta-AgentFormer, with and without KV caching.

Tokens are laid out time-major (token ``t * N + n`` is agent n at step t). Step t takes, for
every agent and sample, the previous position and displacement (step 0: the last observed
ones), the agent's latent z and its static features, and predicts the next displacement as
a correction to the previous one (an untrained decoder is a constant-velocity model). The
self-attention sees all agents at steps <= t (causal in time, agent-aware), the
cross-attention sees the context tokens.

Samples S are a batch dim: decoder tensors are [B, S, L, D] and the context keys [B, 1, H,
L, dh] broadcast over S, so no sample or agent is ever looped over; only the 12 steps are.
``cached=True`` keeps each layer's self-attention keys of earlier steps and the context
projections; ``cached=False`` re-runs the whole growing sequence every step (the
straightforward baseline of ``benchmarks/speed_predictor.py``). Both give the same output.
"""

from __future__ import annotations

import torch
from torch import nn

from predictor.data.batch import FUTURE_FRAMES, PAST_FRAMES
from predictor.model.attention import NEG, CrossLayer, sinusoid
from predictor.model.frames import to_local, to_scene

POS_SCALE = 10.0  # m: scene-frame positions enter the networks divided by this
DISP_SCALE = 5.0  # m per 0.5 s step: displacement inputs and outputs are in these units


class FutureDecoder(nn.Module):
    """p(y | x, z): expected future positions given the context and per-agent latents."""

    def __init__(self, d_model, n_heads, d_ff, n_layers, dropout, nz, static_dim,
                 agent_frame: bool = False, cv_residual: bool = False):
        super().__init__()
        self.agent_frame, self.cv_residual = agent_frame, cv_residual
        n_dyn = 8 if agent_frame else 4
        self.dyn_fc = nn.Linear(n_dyn, d_model)  # previous position and displacement (+ in the agent frame)
        self.z_fc = nn.Linear(nz, d_model, bias=False)
        self.static_fc = nn.Linear(static_dim, d_model, bias=False) if static_dim else None
        self.layers = nn.ModuleList(CrossLayer(d_model, n_heads, d_ff, dropout) for _ in range(n_layers))
        self.ln = nn.LayerNorm(d_model)
        self.head = nn.Linear(d_model, 2)
        nn.init.zeros_(self.head.weight)  # start as constant velocity: a sane first guess
        nn.init.zeros_(self.head.bias)
        steps = torch.arange(PAST_FRAMES - 1, PAST_FRAMES - 1 + FUTURE_FRAMES)  # input time of each step
        self.register_buffer("t_enc", sinusoid(steps, d_model), persistent=False)  # [12, D]
        scale = [1 / POS_SCALE] * 2 + [1 / DISP_SCALE] * 2
        self.register_buffer("in_scale", torch.tensor(scale * (n_dyn // 4)), persistent=False)

    def memory_keys(self, tokens: torch.Tensor) -> list:
        """Cross-attention keys of the context tokens [B, Lc, D], per layer (broadcast over S)."""
        mem = tokens.unsqueeze(1)  # [B, 1, Lc, D]
        return [layer.cross_att.keys(mem) for layer in self.layers]

    def forward(self, ctx, z: torch.Tensor, cached: bool = True) -> torch.Tensor:
        """ctx: AgentFormerContext; z [B, N, S, nz] -> scene-frame positions [B, S, 12, N, 2]."""
        n, s = ctx.agent_mask.shape[1], z.shape[2]
        z = z.transpose(1, 2)  # [B, S, N, nz]
        base = self.z_fc(z)  # [B, S, N, D]: the parts of the input that do not change per step
        if self.static_fc is not None:
            base = base + self.static_fc(ctx.static).unsqueeze(1)
        ids = torch.arange(n, device=z.device).repeat(FUTURE_FRAMES)  # agent of each decoder token
        key_bias = (~ctx.agent_mask).float().mul(NEG).repeat(1, FUTURE_FRAMES)[:, None, None, None, :]
        run = _CachedRun(self, ctx, n, s, ids, key_bias) if cached else _UncachedRun(self, ctx, n, s, ids, key_bias)
        if self.agent_frame:
            return self._decode_agent_frame(ctx, base, run)
        motion = torch.cat([ctx.last_pos, ctx.last_disp], -1).unsqueeze(1).expand(*base.shape[:-1], 4)
        first_disp = ctx.last_disp.unsqueeze(1)  # [B, 1, N, 2]
        out = []
        for t in range(FUTURE_FRAMES):
            x = base + self.dyn_fc(motion * self.in_scale) + self.t_enc[t]
            step = self.head(self.ln(run.step(x, t))) * DISP_SCALE  # [B, S, N, 2]
            disp = (first_disp if self.cv_residual else motion[..., 2:]) + step
            motion = torch.cat([motion[..., :2] + disp, disp], -1)
            out.append(motion[..., :2])
        return torch.stack(out, dim=2)  # [B, S, 12, N, 2]

    def _decode_agent_frame(self, ctx, base: torch.Tensor, run) -> torch.Tensor:
        """The agent-frame decoder, run in each agent's frame (x along its heading, origin at its last position).

        Step t's input is dyn_fc of the motion in the scene frame and in the agent frame; both
        are linear in the agent-frame motion m = (position, displacement), so the input is
        ``base + c + A m`` with a per-agent c [B, N, D] and A [B, N, D, 4] folded from dyn_fc
        and the agent's rotation once, instead of rotating the motion every step.
        """
        rot = ctx.rot  # [B, N, 2] (cos, sin)
        w = self.dyn_fc.weight * self.in_scale  # [D, 8]: scene position, displacement, local ones
        c, sn = rot[..., 0, None, None], rot[..., 1, None, None]  # [B, N, 1, 1]

        def rotated(w2):  # W [D, 2] applied to R v, as a matrix on v: [B, N, D, 2]
            return torch.stack([w2[:, 0] * c[..., 0] + w2[:, 1] * sn[..., 0],
                                w2[:, 1] * c[..., 0] - w2[:, 0] * sn[..., 0]], -1)

        a = torch.cat([rotated(w[:, 0:2]) + w[:, 4:6], rotated(w[:, 2:4]) + w[:, 6:8]], -1)  # [B, N, D, 4]
        const = ctx.last_pos @ w[:, 0:2].T + self.dyn_fc.bias  # [B, N, D]
        base = base + const.unsqueeze(1)  # [B, S, N, D]
        first = to_local(ctx.last_disp, rot).unsqueeze(1)  # [B, 1, N, 2]
        motion = torch.cat([torch.zeros_like(first), first], -1).expand(*base.shape[:-1], 4)  # local (pos, disp)
        out = []
        for t in range(FUTURE_FRAMES):
            x = base + torch.einsum("bnde,bsne->bsnd", a, motion) + self.t_enc[t]
            step = self.head(self.ln(run.step(x, t))) * DISP_SCALE  # agent frame
            disp = (first if self.cv_residual else motion[..., 2:]) + step
            motion = torch.cat([motion[..., :2] + disp, disp], -1)
            out.append(motion[..., :2])
        local = torch.stack(out, dim=2)  # [B, S, 12, N, 2]
        return to_scene(local, rot[:, None, None]) + ctx.last_pos[:, None, None]


class _CachedRun:
    """One decoding pass that runs only the new step's N tokens, over cached keys of steps < t.

    With autograd on, the cache grows by concatenation (in-place writes would break the
    backward pass); without it, each step writes into preallocated buffers.
    """

    def __init__(self, dec, ctx, n, s, ids, key_bias):
        self.dec, self.n, self.key_bias = dec, n, key_bias
        self.same = ids[:n, None] == ids[None, :]  # [N, 12N]
        self.mem_same = ctx.mem_same.repeat(s, 1)  # [S * N, Lc]: samples folded into the queries
        self.mem_kv, self.mem_bias = ctx.dec_mem_kv, ctx.mem_bias
        self.cache: list = [None] * len(dec.layers)
        self.inplace = not torch.is_grad_enabled()

    def _append(self, i, k, v, t):
        """Add step t's keys k [2, B, S, H, N, dh] and values v [B, S, H, N, dh] to layer i's cache."""
        if not self.inplace:
            if t:
                k = torch.cat([self.cache[i][0], k], dim=-2)
                v = torch.cat([self.cache[i][1], v], dim=-2)
            self.cache[i] = (k, v)
            return k, v
        if t == 0:
            total = self.n * FUTURE_FRAMES
            self.cache[i] = (k.new_empty(*k.shape[:-2], total, k.shape[-1]),
                             v.new_empty(*v.shape[:-2], total, v.shape[-1]))
        kb, vb = self.cache[i]
        lo, hi = self.n * t, self.n * (t + 1)
        kb[..., lo:hi, :] = k
        vb[..., lo:hi, :] = v
        return kb[..., :hi, :], vb[..., :hi, :]

    def step(self, x, t):
        length = self.n * (t + 1)
        for i, layer in enumerate(self.dec.layers):
            k, v = self._append(i, *layer.self_keys(x), t)  # [2, B, S, H, L, dh], [B, S, H, L, dh]
            x = layer.step(x, (k, v), self.same[:, :length], self.key_bias[..., :length],
                           self.mem_kv[i], self.mem_same, self.mem_bias)
        return x


class _UncachedRun:
    """One decoding pass that re-runs all steps <= t through every layer, context keys included."""

    def __init__(self, dec, ctx, n, s, ids, key_bias):
        self.dec, self.ctx, self.n, self.s, self.ids, self.key_bias = dec, ctx, n, s, ids, key_bias
        self.inputs: list = []

    def step(self, x, t):
        self.inputs.append(x)
        seq = torch.cat(self.inputs, dim=-2)  # [B, S, N(t+1), D]
        length = seq.shape[-2]
        tid = torch.arange(length, device=x.device) // self.n
        causal = (tid[None, :] > tid[:, None]).float() * NEG  # [L, L]: no peeking at later steps
        self_same = self.ids[:length, None] == self.ids[None, :length]
        mem_same = self.ctx.mem_same[self.ids[:length]].repeat(self.s, 1)  # [S * L, Lc]
        mem = self.ctx.tokens.unsqueeze(1)  # [B, 1, Lc, D]
        for layer in self.dec.layers:
            seq = layer(seq, self_same, self.key_bias[..., :length] + causal, mem, mem_same, self.ctx.mem_bias)
        return seq[..., -self.n:, :]
