"""The autoregressive future decoder of beta-AgentFormer, with and without KV caching.

Tokens are laid out time-major (token ``t * N + n`` is agent n at step t). Step t takes, for
every agent and sample, the previous position and displacement (step 0: the last observed
ones), the agent's latent z and its static features, and predicts the next displacement as
a correction to the previous one, or to the last observed one (``cv_residual``): an untrained
decoder is a constant-velocity model. The self-attention sees all agents at steps <= t (causal
in time, agent-aware), the cross-attention sees the context tokens.

The motion is decoded in the scene frame or in each agent's own frame (``agent_frame``: x
along its last heading, origin at its last position; the input then also holds the motion in
the scene frame). Either way the input of a step is linear in the decoded motion ``m`` =
(position, displacement): ``c + A m`` with a per-agent c and A folded once per call from the
input layer and the agent's rotation.

Samples S are a batch dim: a step's tokens are [B * N, S, D] (agent-major, so that the motion
input is one batched product over the agents), so no sample or agent is ever looped over; only
the 12 steps are. ``cached=True`` keeps each layer's self-attention keys of
earlier steps; ``cached=False`` re-runs the whole growing sequence every step (the
straightforward baseline of ``benchmarks/speed_predictor.py``). Both give the same output.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from predictor.data.batch import FUTURE_FRAMES, PAST_FRAMES
from predictor.model.attention import NEG, CrossLayer, same_agent, sinusoid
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

    def memory(self, tokens: torch.Tensor, key_bias: torch.Tensor, same: torch.Tensor) -> list:
        """Each layer's folded cross-attention keys of the context tokens [B, Lc, D] (mask
        [B, Lc]; ``same`` [N, Lc]: each agent's own tokens)."""
        return [layer.cross_att.fold(tokens, key_bias, same) for layer in self.layers]

    def _input_map(self, ctx):
        """(A [B * N, 4, D], c [B, N, D], m0 [B * N, 1, 4]): step input ``c + m A`` of the decoded motion m."""
        w = self.dyn_fc.weight * self.in_scale  # [D, n_dyn]
        b, n = ctx.agent_mask.shape
        if not self.agent_frame:  # the motion is in the scene frame: A is the input layer
            m0 = torch.cat([ctx.last_pos, ctx.last_disp], -1)
            return w.T.expand(b * n, 4, -1), self.dyn_fc.bias.expand(b, n, -1), m0.view(b * n, 1, 4)
        # Scene-frame vectors are R v for agent-frame ones v: fold R into the scene-frame columns.
        c, s = ctx.rot[..., 0, None, None], ctx.rot[..., 1, None, None]  # [B, N, 1, 1]

        def rotated(w2):  # W [D, 2] applied to R v, as rows [2, D] per agent: [B, N, 2, D]
            return torch.stack([w2[:, 0] * c[..., 0] + w2[:, 1] * s[..., 0],
                                w2[:, 1] * c[..., 0] - w2[:, 0] * s[..., 0]], -2)

        a = torch.cat([rotated(w[:, 0:2]) + w[:, 4:6].T, rotated(w[:, 2:4]) + w[:, 6:8].T], -2)
        const = ctx.last_pos @ w[:, 0:2].T + self.dyn_fc.bias  # the origin of the agent frame
        m0 = torch.cat([torch.zeros_like(ctx.last_disp), to_local(ctx.last_disp, ctx.rot)], -1)
        return a.view(b * n, 4, -1), const, m0.view(b * n, 1, 4)

    def forward(self, ctx, z: torch.Tensor, cached: bool = True) -> torch.Tensor:
        """ctx: AgentFormerContext; z [B, N, S, nz] -> scene-frame positions [B, N, S, 12, 2].

        Decoder tokens are [B, N, S, D] per step (agent-major, so that the motion's input ``m A``
        is one batched product over the B * N agents).
        """
        b, n, s = z.shape[:3]
        base = self.z_fc(z)  # [B, N, S, D]: the parts of the input that do not change per step
        if self.static_fc is not None:
            base = base + self.static_fc(ctx.static).unsqueeze(2)
        a, const, m0 = self._input_map(ctx)
        inputs = (base + const.unsqueeze(2)).unsqueeze(0) + self.t_enc[:, None, None, None]  # [12, B, N, S, D]
        inputs = inputs.view(FUTURE_FRAMES, b * n, s, -1)
        same = same_agent(n, FUTURE_FRAMES, z.device)  # [12N, 12N] over the decoder's tokens
        pad = ~ctx.agent_mask
        key_bias = pad.float().mul(NEG).repeat(1, FUTURE_FRAMES)[:, None, None, None, :] if pad.any() else None
        run = (_CachedRun if cached else _UncachedRun)(self, ctx, n, s, same, key_bias)
        ln, w_head, b_head = (self.ln.weight, self.ln.bias), self.head.weight * DISP_SCALE, self.head.bias * DISP_SCALE
        d = ln[0].shape[0]
        motion = m0.expand(-1, s, -1)  # [B * N, S, 4]: position, displacement
        pos, disp = motion[..., :2], motion[..., 2:]
        first = disp
        out = []
        for t, x_t in enumerate(inputs.unbind(0)):
            y = run.step(torch.baddbmm(x_t, motion, a), t)  # [B * N, S, D]
            step = F.linear(torch.layer_norm(y, (d,), *ln), w_head, b_head)
            disp = (first if self.cv_residual else disp) + step
            pos = pos + disp
            motion = torch.cat([pos, disp], -1)
            out.append(pos)
        pos = torch.stack(out, dim=2).view(b, n, s, FUTURE_FRAMES, 2)  # in the decoding frame
        if self.agent_frame:
            pos = to_scene(pos, ctx.rot[:, :, None, None]) + ctx.last_pos[:, :, None, None]
        return pos


class _CachedRun:
    """One decoding pass that runs only the new step's N tokens, over cached keys of steps < t.

    With autograd on, the cache grows by concatenation (in-place writes would break the
    backward pass); without it, each step writes into a preallocated buffer.
    """

    def __init__(self, dec, ctx, n, s, same, key_bias):
        self.dec, self.n, self.key_bias = dec, n, key_bias
        self.same = same[:n]  # [N, 12N]: the new tokens against all
        self.mem, self.dims = ctx.dec_mem, (ctx.agent_mask.shape[0], n, s)
        self.cache: list = [None] * len(dec.layers)
        self.weights = [layer.weights() for layer in dec.layers]
        self.inplace = not torch.is_grad_enabled()

    def _append(self, i, kv, t):
        """Add step t's keys and values kv [3, B, S, H, N, dh] to layer i's cache; return all so far."""
        if not self.inplace:
            self.cache[i] = kv if t == 0 else torch.cat([self.cache[i], kv], dim=-2)
            return self.cache[i]
        if t == 0:
            self.cache[i] = kv.new_empty(*kv.shape[:-2], self.n * FUTURE_FRAMES, kv.shape[-1])
        hi = self.n * (t + 1)
        self.cache[i][..., hi - self.n:hi, :] = kv
        return self.cache[i][..., :hi, :]

    def step(self, x, t):
        length = self.n * (t + 1)
        same = self.same[:, :length]
        bias = None if self.key_bias is None else self.key_bias[..., :length]
        for i, layer in enumerate(self.dec.layers):
            x = layer.step(x, self.dims, lambda kv, i=i: self._append(i, kv, t), same, bias, self.mem[i],
                           self.weights[i])
        return x


class _UncachedRun:
    """One decoding pass that re-runs all steps <= t through every layer, context keys included."""

    def __init__(self, dec, ctx, n, s, same, key_bias):
        self.dec, self.ctx, self.n, self.s, self.same, self.key_bias = dec, ctx, n, s, same, key_bias
        self.inputs: list = []

    def step(self, x, t):
        self.inputs.append(x.view(-1, self.n, *x.shape[1:]))  # [B, N, S, D]
        seq = torch.cat(self.inputs, dim=1)  # [B, N(t+1), S, D], time-major tokens
        length = seq.shape[1]
        tid = torch.arange(length, device=x.device) // self.n
        bias = (tid[None, :] > tid[:, None]).float() * NEG  # [L, L]: no peeking at later steps
        if self.key_bias is not None:
            bias = self.key_bias[..., :length] + bias
        for layer in self.dec.layers:
            seq = layer(seq, self.same[:length, :length], bias, self.ctx.tokens, self.ctx.mem_same, self.ctx.mem_bias)
        return seq[:, -self.n:].reshape(x.shape)
