"""A mode added through the registry drives one real closed-loop episode (simulator, predictor, MPC)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common import modes
from common.errors import InputError
from common.modes import ModeSpec
from predictor import sampling

CKPT = Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / "sim-prefcvae.pt"
LEVELS = (0.35, 0.65)  # the toy's narrow sweep of the semantic latent


@pytest.fixture
def narrow_mode():
    """``toy-narrow``: K futures with the semantic latent on linspace(0.35, 0.65, K), its own latent draw."""
    calls = []

    def narrow(req: sampling.LatentRequest):
        import torch

        calls.append(req.k)
        z = req.prior_mode(req.k)  # [B, N, k, nz]
        z[..., req.semantic_dims[0]] = torch.linspace(*LEVELS, req.k, dtype=z.dtype, device=z.device)
        return z

    sampling.register_latent_draw("toy_narrow", narrow)
    mode = modes.register(ModeSpec("toy-narrow", "toy_narrow", needs_model=True, sampled=True))
    yield mode, calls
    modes.unregister(mode.value)
    sampling.unregister_draw("toy_narrow")


@pytest.mark.parametrize("scenario", ["highway", "sumo-highway"])
def test_a_registered_mode_runs_one_episode(narrow_mode, scenario):
    from benchmarks.engine.episode import EpisodeSpec, run_episode
    from benchmarks.engine.mpc_agent import AgentCaches

    mode, calls = narrow_mode
    spec = EpisodeSpec(scenario=scenario, mode=mode.value, k=3, episode=0, seed=5, checkpoint=str(CKPT),
                       max_steps=30, sim_options={"duration": 10.0})
    seen = {}

    def observer(step, obs, info, action, agent):
        seen["agent"] = agent

    row = run_episode(spec.to_dict(), AgentCaches(), observers=[observer])
    agent = seen["agent"]
    assert row["status"] == "ok" and row["steps"] == 30 and row["mode"] == "toy-narrow"
    assert agent.mode is mode and agent.k == 3 and agent.planner.cfg.samples == 3  # sampled: the planner gets K
    served = [fut for _, ids, fut in agent.prediction_log if len(ids)]
    assert row["predictions"] == 6 and len(served) == len(calls) >= 5 and set(calls) == {3}
    # the toy's latents, not another mode's: its three futures differ, ordered by the latent's speed
    fut = served[-1]
    assert np.isfinite(fut).all() and fut.shape[1:] == (3, 12, 2)
    spread = np.linalg.norm(fut[:, 2, -1] - fut[:, 0, -1], axis=-1)
    assert (spread > 0.1).all()


def test_an_episode_of_an_unknown_mode_is_an_input_error():
    from benchmarks.engine.episode import EpisodeSpec, run_episode

    spec = EpisodeSpec(scenario="highway", mode="toy-narrow", k=3, episode=0, seed=5, max_steps=5)
    with pytest.raises(InputError, match="unknown mode 'toy-narrow'"):
        run_episode(spec.to_dict())
