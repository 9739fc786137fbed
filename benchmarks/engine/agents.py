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

The module is imported as ``python -m`` would find it: from sys.path, else from the current
folder (``cd examples && prefcvae bench --agent my_agent:make`` works). A user's agent has no
K: its rows carry the run's headline K only as a placeholder (the plots name no K for it).
An episode whose agent raises is retried once, then recorded as an error row with its
traceback; :func:`save_tracebacks` writes each to ``OUT/tracebacks/<key>.txt`` and the run
says where.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from common import atomic
from common.errors import InputError


@runtime_checkable
class Agent(Protocol):
    """What the closed loop calls (see the module docstring)."""

    def reset(self, seed: int, info: dict) -> None: ...

    def act(self, obs: dict, info: dict) -> Any: ...


AgentFactory = Callable[[Any], Agent]


def _import(module_name: str):
    """The module, looked up as ``python -m`` would: on sys.path, then in the current folder.

    The ``prefcvae`` console script's sys.path holds the script's own folder, not the one it runs
    from: that one is added when the module is not found elsewhere (spawned workers inherit
    sys.path, so they find the module too).
    """
    top, cwd = module_name.split(".")[0], os.getcwd()
    for attempt in ("installed", "cwd"):
        if attempt == "cwd":
            if cwd in sys.path:
                break
            sys.path.append(cwd)
            importlib.invalidate_caches()
        try:
            return importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != top:  # the module was found; something it imports was not
                raise InputError(f"--agent: cannot import module {module_name!r} ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - the user's module raised while importing
            raise InputError(f"--agent: importing {module_name!r} raised {type(exc).__name__}: {exc}") from None
    raise InputError(f"--agent: cannot import module {module_name!r}: no {top}.py (nor package {top}/) in the "
                     f"current folder {cwd} or on sys.path; run from the folder that holds it, or set "
                     f"PYTHONPATH to that folder")


def load_factory(target: str) -> AgentFactory:
    """The callable named by ``package.module:attribute`` (InputError naming what is missing)."""
    module_name, sep, attr = str(target).partition(":")
    if not sep or not module_name or not attr:
        raise InputError(f"--agent: expected package.module:factory, got {target!r}")
    module = _import(module_name)
    factory = module
    for part in attr.split("."):
        factory = getattr(factory, part, None)
        if factory is None:
            raise InputError(f"--agent: module {module_name!r} has no attribute {attr!r}")
    if not callable(factory):
        raise InputError(f"--agent: {target!r} is not callable")
    return factory


def traceback_file(out: Path, key: str) -> Path:
    """Where :func:`save_tracebacks` writes the traceback of episode ``key`` (its key, file-name safe)."""
    return out / "tracebacks" / (re.sub(r"[^A-Za-z0-9._-]+", "_", key).strip("_") + ".txt")


def save_tracebacks(rows: list[dict], out: Path) -> list[Path]:
    """Each failed episode's traceback (its error row carries it) as ``OUT/tracebacks/<key>.txt``."""
    paths = []
    for row in rows:
        if row.get("status") == "error" and row.get("traceback"):
            path = traceback_file(out, row["key"])
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic.write_text(path, f"{row['key']} (attempts: {row.get('attempts')})\n\n{row['traceback']}")
            paths.append(path)
    return paths


def check_agent(agent: object, target: str) -> Agent:
    """``agent`` if it has reset() and act(); InputError otherwise."""
    missing = [m for m in ("reset", "act") if not callable(getattr(agent, m, None))]
    if missing:
        raise InputError(f"--agent: {target} made a {type(agent).__name__} without {' and '.join(missing)}()")
    return agent  # type: ignore[return-value]
