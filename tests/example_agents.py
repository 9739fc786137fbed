"""Agents for the tests: the worked agent of ``examples/my_agent.py``, an object that is not an agent, an agent
that raises. ``prefcvae bench --agent example_agents:lane_keeper`` runs the worked one from the tests folder."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("examples_my_agent",
                                               Path(__file__).resolve().parents[1] / "examples" / "my_agent.py")
_module = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_module)
LaneKeeper = _module.LaneKeeper


def lane_keeper(spec) -> LaneKeeper:
    """The factory ``--agent`` calls with the episode spec."""
    return LaneKeeper(spec)


class NoAct:
    """Not an agent: it has no act()."""

    def reset(self, seed, info):
        pass


class Raising:
    """An agent whose act() raises on its third call."""

    def __init__(self, spec=None) -> None:
        self.calls = 0

    def reset(self, seed, info):
        self.calls = 0

    def act(self, obs, info):
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("the agent's own bug")
        return [0.0, 0.0]
