"""Scripted traffic events of the hard scenarios: real driver commands at seeded times.

An :class:`EventPlan` says which event a scenario stages (``brake``: the ego's leader brakes
hard; ``cut-in``: a driver beside the ego, alongside or up to 20 m ahead, changes into the ego's
lane at once)
and how often. :func:`schedule` turns it into event times from the episode's seed, so every
mode and K sees the same events. From each event time on (for up to ``EVENT_PATIENCE`` s) the env
looks for the vehicle that the event needs (:func:`pick_target`) from the geometry around the ego and hands the command to its
backend: highway-env sets the driver's IDM target speed / lane (lane changes forced, MOBIL off
for the event), SUMO uses ``slowDown`` / ``changeLane`` with its safety checks off. Nothing is
replayed: the drivers' own models carry the event out. ``info["events"]`` lists what fired.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.geometry import to_ego_frame

KINDS = ("brake", "cut-in")
EVENT_PATIENCE = 3.0  # s an event waits for a vehicle in place before it is skipped


@dataclass(frozen=True)
class EventPlan:
    """Which event, the window of the first one and the spacing of the next ones (s), how long each lasts."""

    kind: str
    first: tuple[float, float] = (2.0, 4.0)
    every: tuple[float, float] = (4.0, 7.0)
    duration: float = 2.5
    brake_speed: float = 0.0  # m/s the braking leader slows down to
    decel: float = 6.0  # m/s^2 of the braking leader


@dataclass
class Event:
    time: float
    kind: str
    vehicle: int | None = None  # filled in when it fires
    started: float = 0.0  # when it fired (at or up to EVENT_PATIENCE after ``time``)
    ends: float = 0.0
    done: bool = False  # ended, or skipped because nobody was in place
    saved: object = None  # what the backend restores at the end


def schedule(plan: EventPlan, seed: int, duration: float) -> list[Event]:
    """Event times in [0, duration) drawn from ``seed`` (independent of the traffic's own draws)."""
    rng = np.random.default_rng([seed, 0xE7E])
    t, out = float(rng.uniform(*plan.first)), []
    while t < duration:
        out.append(Event(round(t, 1), plan.kind))
        t += float(rng.uniform(*plan.every))
    return out


def pick_target(kind: str, ego: np.ndarray, ids: np.ndarray, states: np.ndarray, busy: set[int]) -> int | None:
    """The vehicle an event needs, or None: for ``brake`` the nearest leader 6-60 m ahead in the ego's
    corridor; for ``cut-in`` the nearest driver in a lane beside the ego whose rear is at most 20 m
    ahead of the ego's front (down to 1 m behind it: alongside)."""
    if len(ids) == 0:
        return None
    lon, lat = to_ego_frame(ego, states[:, :2]).T
    gap = lon - (ego[4] + states[:, 4]) / 2  # signed: < 0 once its rear is behind the ego's front
    free = np.array([int(v) not in busy for v in ids])
    if kind == "brake":
        ok = free & (np.abs(lat) < 1.8) & (gap > 6.0) & (gap < 60.0)
    else:
        ok = free & (np.abs(lat) > 2.2) & (np.abs(lat) < 5.5) & (gap > -1.0) & (gap < 20.0) \
            & (states[:, 3] > 0.6 * ego[3])
    if not ok.any():
        return None
    i = np.flatnonzero(ok)[np.argmin(gap[ok])]
    return int(ids[i])
