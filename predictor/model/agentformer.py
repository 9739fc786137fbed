"""beta-AgentFormer: a transformer CVAE over agents x time with a Beta latent (PrefCVAE paper).

Implements ``predictor.model.interface.TrajectoryCVAE`` over the batch contract of
``predictor.data.batch`` (world-frame positions in, world-frame positions out):

- inputs are normalised inside: positions relative to a scene origin (the mean current
  position of the window's real agents; no rotation, as in AgentFormer's nuScenes setting);
  each past token carries position, velocity, heading (sin, cos), and the agent's static
  features (size, category, map CNN feature of its patch), plus a temporal encoding;
- ``context``: agent-aware transformer encoder over the N x 4 past tokens;
- ``prior``: p(z | x) from each agent's pooled context (``prior="learned"``), or a fixed,
  near-uniform Beta (``prior="fixed"``: 1 + 1e-3 for both concentrations, so that the
  contract's "alpha, beta > 1" and the mode 0.5 stay defined);
- ``posterior``: q(z | x, y), future tokens attending to themselves and to the context,
  pooled per agent;
- ``decode``: the autoregressive decoder of ``predictor.model.decoder`` (KV-cached by default).

Two options depart from AgentFormer where a small CPU model needs the help (both default to
AgentFormer's behaviour, which the first trained checkpoints use): ``frame="agent"`` adds each
token's motion in its agent's own frame (x along the current heading; the map patches already
are in that frame) and lets the decoder predict its steps in that frame; ``residual=
"constant_velocity"`` makes each decoded step a correction of the last observed displacement
instead of the previous step's, so corrections do not compound over the 12 steps.

Padded agents (``agent_mask`` False) and unobserved frames are masked out of every attention
as keys, so they cannot influence real agents. ``SMALL`` and ``PAPER`` are the presets.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn
from torch.nn import functional as F

from common.errors import InputError
from predictor.data.batch import CATEGORIES, FRAME_DT, FUTURE_FRAMES, PAST_FRAMES
from predictor.model import beta as beta_latent
from predictor.model.attention import NEG, CrossLayer, EncoderLayer, same_agent, sinusoid
from predictor.model.decoder import DISP_SCALE, POS_SCALE, FutureDecoder
from predictor.model.frames import heading_rotation, to_local
from predictor.model.interface import TrajectoryCVAE
from predictor.model.map_encoder import MapEncoder

VEL_SCALE = 10.0  # m/s
SIZE_SCALE = 5.0  # m
FIXED_CONCENTRATION = 1.0 + 1e-3  # "uniform" Beta(1, 1), nudged so that its mode (0.5) exists


@dataclass
class AgentFormerConfig:
    """Hyper-parameters of beta-AgentFormer (the presets below are dicts of these fields)."""

    d_model: int = 64
    n_heads: int = 4
    d_ff: int = 128
    n_layers: int = 1  # per block: context encoder, future encoder, decoder
    dropout: float = 0.1
    nz: int = 2
    prior: str = "learned"  # "learned" | "fixed"
    use_map: bool = True
    map_patch: int = 32  # px: patches are resized to this before the CNN
    map_dim: int = 32
    map_dropout: float = 0.3  # training only: fraction of windows that see "no map"
    use_agent_attrs: bool = True  # size and category as inputs
    kv_cache: bool = True  # decode with KV caching (False = re-run the growing sequence)
    # "agent": tokens also carry their motion in the agent's own frame (x along its current
    # heading) and the decoder predicts its steps in that frame; "scene": scene frame only
    frame: str = "scene"
    # what a decoded step corrects: "previous" displacement (errors compound over the steps)
    # or the last observed one, "constant_velocity" (each step's correction stands alone)
    residual: str = "previous"

    def __post_init__(self):
        for name, allowed in (("prior", ("learned", "fixed")), ("frame", ("scene", "agent")),
                              ("residual", ("previous", "constant_velocity"))):
            if getattr(self, name) not in allowed:
                raise InputError(f"model.{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        for name in ("d_model", "n_heads", "d_ff", "n_layers", "nz", "map_patch", "map_dim"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"model.{name}: must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.n_heads:
            raise InputError(f"model.d_model: {self.d_model} is not divisible by n_heads {self.n_heads}")
        for name in ("dropout", "map_dropout"):
            if not 0.0 <= float(getattr(self, name)) < 1.0:
                raise InputError(f"model.{name}: must lie in [0, 1), got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, cfg: dict) -> AgentFormerConfig:
        """Build from a dict, naming any unknown field in the error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise InputError(f"model: unknown beta_agentformer option(s) {unknown}; known: {sorted(known)}")
        return cls(**cfg)


# AgentFormer's nuScenes size (model dim 256, 8 heads, ff 512, 2 layers per block, nz 2), in the
# scene frame as AgentFormer; each step predicts its displacement (as AgentFormer) plus the CV guess.
PAPER = dict(d_model=256, n_heads=8, d_ff=512, n_layers=2, dropout=0.1, nz=2, prior="learned",
             use_map=True, map_patch=64, map_dim=32, map_dropout=0.3, frame="scene",
             residual="constant_velocity")
# Sized for one CPU thread (~0.5 s per batch of 32 windows of 4 agents with 8 decoded samples).
# The agent frame and the CV residual are there because the first small model (scene frame,
# "previous" residual) learned slowly: 2.81 m val minADE_5 after 8 epochs, no better than the
# per-agent MLP reference, which works in the agent frame.
SMALL = dict(d_model=64, n_heads=2, d_ff=128, n_layers=1, dropout=0.0, nz=2, prior="learned",
             use_map=True, map_patch=32, map_dim=32, map_dropout=0.3, frame="agent",
             residual="constant_velocity")


@dataclass
class AgentFormerContext:
    """What ``context`` computes once per batch and every other call reuses."""

    tokens: torch.Tensor  # [B, 4N, D] encoded past tokens, time-major
    mem_same: torch.Tensor  # [N, 4N] bool, agent n vs the agent of each context token
    mem_bias: torch.Tensor  # [B, 4N] key mask: NEG for a padded agent or an unobserved frame, else 0
    pooled: torch.Tensor  # [B, N, D] per-agent mean of its valid context tokens
    static: torch.Tensor  # [B, N, A] per-agent static features (size, category, map)
    origin: torch.Tensor  # [B, 2] world position of the scene frame's origin
    last_pos: torch.Tensor  # [B, N, 2] last observed position, scene frame
    last_disp: torch.Tensor  # [B, N, 2] last observed displacement per 0.5 s step
    rot: torch.Tensor  # [B, N, 2] (cos, sin) of the heading at the last observed frame
    agent_mask: torch.Tensor  # [B, N] bool
    dec_mem: list  # per decoder layer: its cross-attention's ``fold`` of ``tokens``


def _masked_mean(x: torch.Tensor, valid: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean of ``x`` over ``dim`` where ``valid`` (x without its last dim); 0 where none."""
    w = valid.to(x.dtype).unsqueeze(-1)
    return (x * w).sum(dim) / w.sum(dim).clamp_min(1.0)


def _time_major(x: torch.Tensor) -> torch.Tensor:
    """[B, N, T, ...] -> [B, T * N, ...] (token t * N + n = agent n at step t)."""
    return x.transpose(1, 2).flatten(1, 2)


class BetaAgentFormer(TrajectoryCVAE):
    """beta-AgentFormer over the batch contract; see the module docstring."""

    arch = "beta_agentformer"

    def __init__(self, **cfg):
        super().__init__()
        self.cfg = AgentFormerConfig.from_dict(cfg)
        c = self.cfg
        self.nz = c.nz
        self.map_enc = MapEncoder(c.map_dim, c.map_patch) if c.use_map else None
        static_dim = (2 + len(CATEGORIES) if c.use_agent_attrs else 0) + (c.map_dim if c.use_map else 0)
        self.static_dim = static_dim
        local = 4 if c.frame == "agent" else 0  # agent-frame position and velocity
        self.ctx_fc = nn.Linear(6 + local + static_dim, c.d_model)
        self.ctx_layers = nn.ModuleList(EncoderLayer(c.d_model, c.n_heads, c.d_ff, c.dropout)
                                        for _ in range(c.n_layers))
        self.ctx_ln = nn.LayerNorm(c.d_model)
        self.fut_fc = nn.Linear(4 + local + static_dim, c.d_model)
        self.fut_layers = nn.ModuleList(CrossLayer(c.d_model, c.n_heads, c.d_ff, c.dropout)
                                        for _ in range(c.n_layers))
        self.fut_ln = nn.LayerNorm(c.d_model)
        self.q_net = nn.Sequential(nn.Linear(2 * c.d_model, c.d_model), nn.GELU(), nn.Linear(c.d_model, 2 * c.nz))
        self.p_net = (nn.Sequential(nn.Linear(c.d_model, c.d_model), nn.GELU(), nn.Linear(c.d_model, 2 * c.nz))
                      if c.prior == "learned" else None)
        t_enc = sinusoid(torch.arange(PAST_FRAMES + FUTURE_FRAMES), c.d_model)  # past, then future frames
        self.register_buffer("t_enc", t_enc, persistent=False)
        self.decoder = FutureDecoder(c.d_model, c.n_heads, c.d_ff, c.n_layers, c.dropout, c.nz, static_dim,
                                     agent_frame=c.frame == "agent", cv_residual=c.residual == "constant_velocity")

    def config_dict(self) -> dict:
        """The constructor keywords that rebuild this model (stored in checkpoints)."""
        return asdict(self.cfg)

    # ----- context ---------------------------------------------------------------------------
    def _static(self, batch: dict, agent_mask: torch.Tensor) -> torch.Tensor:
        """Per-agent static features [B, N, A]: size, category one-hot, map feature."""
        parts = []
        if self.cfg.use_agent_attrs:
            cat = F.one_hot(batch["category"].clamp(0, len(CATEGORIES) - 1), len(CATEGORIES))
            parts += [batch["size"] / SIZE_SCALE, cat.to(batch["size"].dtype)]
        if self.map_enc is not None:
            b = agent_mask.shape[0]
            has_map = batch.get("has_map")
            has_map = torch.zeros(b, dtype=torch.bool) if has_map is None else has_map.bool()
            if self.training and self.cfg.map_dropout > 0:  # so the model also copes without a map
                has_map = has_map & (torch.rand(b, device=has_map.device) >= self.cfg.map_dropout)
            maps = batch.get("map")
            if maps is None:
                has_map = torch.zeros_like(has_map)
            parts.append(self.map_enc(maps, has_map, agent_mask))
        if not parts:
            return agent_mask.new_zeros((*agent_mask.shape, 0), dtype=torch.float32)
        return torch.cat(parts, -1) * agent_mask.unsqueeze(-1)

    def context(self, batch: dict) -> AgentFormerContext:
        """Encode the past, the map and the neighbours of every agent of every window."""
        past, past_mask = batch["past"], batch["past_mask"].bool()
        agent_mask = batch["agent_mask"].bool()
        b, n = agent_mask.shape
        valid = past_mask & agent_mask[..., None]  # [B, N, 4]
        now = valid[..., -1]  # [B, N]
        origin = _masked_mean(past[:, :, -1], now, dim=1)  # [B, 2]
        pos = (past - origin[:, None, None]) * valid[..., None]  # [B, N, 4, 2] scene frame
        heading, vel = batch["heading"], batch["vel"]
        last_pos, last_disp, last = self._last_motion(pos, valid, vel)
        rot = heading_rotation(heading.gather(2, last[..., None]).squeeze(2))  # [B, N, 2]
        parts = [pos / POS_SCALE, vel / VEL_SCALE, heading.sin()[..., None], heading.cos()[..., None]]
        if self.cfg.frame == "agent":
            r = rot[:, :, None]
            parts += [to_local(pos - last_pos[:, :, None], r) / POS_SCALE, to_local(vel, r) / VEL_SCALE]
        dyn = torch.cat(parts, -1) * valid[..., None]
        static = self._static(batch, agent_mask)  # [B, N, A]
        feat = torch.cat([dyn, static[:, :, None].expand(-1, -1, PAST_FRAMES, -1)], -1)
        x = _time_major(self.ctx_fc(feat) + self.t_enc[:PAST_FRAMES])  # [B, 4N, D]
        same = same_agent(n, PAST_FRAMES, past.device)  # [4N, 4N]
        bias = (~_time_major(valid)).float().mul(NEG)  # [B, 4N]
        for layer in self.ctx_layers:
            x = layer(x, same, bias)
        tokens = self.ctx_ln(x)
        pooled = _masked_mean(tokens.view(b, PAST_FRAMES, n, -1), valid.transpose(1, 2), dim=1)  # [B, N, D]
        return AgentFormerContext(
            tokens=tokens, mem_same=same[:n], mem_bias=bias, pooled=pooled,
            static=static, origin=origin, last_pos=last_pos, last_disp=last_disp, rot=rot,
            agent_mask=agent_mask, dec_mem=self.decoder.memory(tokens, bias, same[:n]))

    @staticmethod
    def _last_motion(pos, valid, vel):
        """Last observed position [B, N, 2], displacement per step [B, N, 2] (scene frame), frame index [B, N]."""
        idx = (valid * torch.arange(1, PAST_FRAMES + 1, device=pos.device)).argmax(-1)  # [B, N]
        last_pos = pos.gather(2, idx[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
        prev_ok = valid[..., -1] & valid[..., -2]
        diff = pos[:, :, -1] - pos[:, :, -2]
        last_disp = torch.where(prev_ok[..., None], diff, vel[:, :, -1] * FRAME_DT * valid[..., -1, None])
        return last_pos, last_disp.clamp(-3 * DISP_SCALE, 3 * DISP_SCALE), idx

    # ----- latent distributions ----------------------------------------------------------
    def prior(self, ctx: AgentFormerContext) -> tuple[torch.Tensor, torch.Tensor]:
        """p(z | x): (alpha, beta) [B, N, nz]."""
        if self.p_net is None:
            shape = (*ctx.agent_mask.shape, self.nz)
            full = ctx.pooled.new_full(shape, FIXED_CONCENTRATION)
            return full, full.clone()
        return beta_latent.concentrations(self.p_net(ctx.pooled))

    def posterior(self, ctx: AgentFormerContext, fut: torch.Tensor, fut_mask: torch.Tensor):
        """q(z | x, y) for world-frame futures ``fut`` [B, N, 12, 2]: (alpha, beta) [B, N, nz]."""
        b, n = ctx.agent_mask.shape
        valid = fut_mask.bool() & ctx.agent_mask[..., None]  # [B, N, 12]
        pos = (fut - ctx.origin[:, None, None]) * valid[..., None]
        prev = torch.cat([ctx.last_pos[:, :, None], pos[:, :, :-1]], 2)
        prev_ok = torch.cat([ctx.agent_mask[..., None], valid[..., :-1]], -1)
        vel = (pos - prev) / FRAME_DT * (valid & prev_ok)[..., None]
        parts = [pos / POS_SCALE, vel / VEL_SCALE]
        if self.cfg.frame == "agent":
            r = ctx.rot[:, :, None]
            local = to_local(pos - ctx.last_pos[:, :, None], r) * valid[..., None]
            parts += [local / POS_SCALE, to_local(vel, r) / VEL_SCALE]
        feat = torch.cat([*parts, ctx.static[:, :, None].expand(-1, -1, FUTURE_FRAMES, -1)], -1)
        x = _time_major(self.fut_fc(feat) + self.t_enc[PAST_FRAMES:])  # [B, 12N, D]
        same = same_agent(n, FUTURE_FRAMES, fut.device)  # [12N, 12N]
        bias = (~_time_major(valid)).float().mul(NEG)[:, None, None, None, :]  # [B, S=1, H, Lq, 12N]
        x = x.unsqueeze(2)  # [B, 12N, 1, D]: one "sample"
        for layer in self.fut_layers:
            x = layer(x, same, bias, ctx.tokens, ctx.mem_same, ctx.mem_bias)
        x = self.fut_ln(x).view(b, FUTURE_FRAMES, n, -1)
        pooled = _masked_mean(x, valid.transpose(1, 2), dim=1)  # [B, N, D]
        return beta_latent.concentrations(self.q_net(torch.cat([pooled, ctx.pooled], -1)))

    # ----- decoding ------------------------------------------------------------------------
    def decode(self, ctx: AgentFormerContext, z: torch.Tensor, use_cache: bool | None = None) -> torch.Tensor:
        """Expected futures for latents ``z`` [B, N, S, nz]: world positions [B, N, S, 12, 2]."""
        if z.dim() != 4 or z.shape[-1] != self.nz or z.shape[:2] != ctx.agent_mask.shape:
            raise InputError(f"decode: z must be [B, N, S, {self.nz}] with B, N = "
                             f"{tuple(ctx.agent_mask.shape)}, got {tuple(z.shape)}")
        cached = self.cfg.kv_cache if use_cache is None else use_cache
        return self.decoder(ctx, z, cached=cached) + ctx.origin[:, None, None, None]  # [B, N, S, 12, 2]
