"""The gym reference's observation and info tables (``docs/gen/envs.py``) name every key a real env and
PredictionWrapper produce."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from docs.gen.envs import INFO, OBSERVATION, WRAPPER_INFO
from predictor.api import DEFAULT_CHECKPOINT, Predictor
from sim.wrappers import PredictionWrapper


def _documented() -> set[str]:
    return set(OBSERVATION) | set(INFO) | set(WRAPPER_INFO)


@pytest.mark.parametrize("mode", ["controlled", "inferred"])
def test_every_observation_and_info_key_is_documented(mode):
    predictor = Predictor.from_checkpoint(DEFAULT_CHECKPOINT.with_name("sim-prefcvae.pt"))
    env = PredictionWrapper(sim.make("cut-in", seed=0, duration=2.0), predictor, mode=mode, k=3)
    try:
        env.reset(seed=0)
        obs, _, _, _, info = env.step(np.zeros(2, np.float32))
    finally:
        env.close()
    missing = (set(obs) | set(info)) - _documented()
    assert not missing, f"docs/gen/envs.py describes no {sorted(missing)}"
