"""The agent protocol of the closed loop, and loading a user's agent from ``module:factory``.

An *agent* drives the ego. It is any object with::

    reset(seed: int, info: dict) -> None      # a new episode starts (info from env.reset)
    act(obs: dict, info: dict) -> action      # one 0.1 s step: [acceleration m/s^2, steering rad]

and optionally ``episode_stats() -> dict`` with any of ``solve_ms`` (list of ms per plan),
``fallbacks`` (int), ``predict_ms`` (list of ms per prediction), ``predict_non_finite``
(int): the metrics report them (see :mod:`benchmarks.metrics.episode`), and optionally
``attach(env)``, called with the unwrapped env before every episode, for an agent that reads
the simulator itself (the built-in agent does so in the ``oracle`` mode only, through
``env.foresee``).

A *factory* makes the agent of one episode from its :class:`~benchmarks.engine.episode.EpisodeSpec`
(scenario, K, seed, options...). ``prefcvae bench --agent package.module:factory`` runs a
user's factory through the same loop, metrics and report as the built-in
predictor + MPC agent (:class:`benchmarks.engine.mpc_agent.PredictionMPCAgent`); from Python,
:func:`benchmarks.engine.episode.run_agent` runs one episode of any agent.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

from common.errors import InputError


@runtime_checkable
class Agent(Protocol):
    """What the closed loop calls (see the module docstring)."""

    def reset(self, seed: int, info: dict) -> None: ...

    def act(self, obs: dict, info: dict) -> Any: ...


AgentFactory = Callable[[Any], Agent]


def load_factory(target: str) -> AgentFactory:
    """The callable named by ``package.module:attribute`` (InputError naming what is missing)."""
    module_name, sep, attr = str(target).partition(":")
    if not sep or not module_name or not attr:
        raise InputError(f"--agent: expected package.module:factory, got {target!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"--agent: cannot import module {module_name!r} ({exc})") from None
    factory = module
    for part in attr.split("."):
        factory = getattr(factory, part, None)
        if factory is None:
            raise InputError(f"--agent: module {module_name!r} has no attribute {attr!r}")
    if not callable(factory):
        raise InputError(f"--agent: {target!r} is not callable")
    return factory


def check_agent(agent: object, target: str) -> Agent:
    """``agent`` if it has reset() and act(); InputError otherwise."""
    missing = [m for m in ("reset", "act") if not callable(getattr(agent, m, None))]
    if missing:
        raise InputError(f"--agent: {target} made a {type(agent).__name__} without {' and '.join(missing)}()")
    return agent  # type: ignore[return-value]
