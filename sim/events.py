"""Scripted traffic events of the hard scenarios: real driver commands at seeded times.

An :class:`EventPlan` says which event a scenario stages (``brake``: the ego's leader brakes
hard; ``cut-in``: a driver beside the ego and ahead of it changes into the ego's lane at once,
braking at ``EventPlan.cut_in_decel`` as it moves in if that is set) and how often. A cut-in is
staged only where it is survivable: the driver's rear is at least :func:`survivable_gap` ahead
of the ego's front, the gap in which the ego, braking at ``EventPlan.survivable_decel`` from the
moment the driver starts to move, stops closing in before it touches. An ego that foresees the event has that
way out; one that notices it late may not. :func:`schedule` turns it into event times from the episode's seed, so every
mode and K sees the same events. From each event time on (for up to ``EVENT_PATIENCE`` s) the env
looks for the vehicle that the event needs (:func:`pick_target`) from the geometry around the ego and hands the command to its
backend: highway-env sets the driver's IDM target speed / lane (lane changes forced, MOBIL off
for the event), SUMO uses ``slowDown`` (its deceleration limit raised) / ``changeSublane`` with its safety checks off. Nothing is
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
    survivable_decel: float = 5.0  # m/s^2 (cut-in): the ego's braking that avoids the cut-in driver
    cut_in_decel: float = 0.0  # m/s^2 (cut-in): the driver brakes at this as it moves in, for `duration` (0: keeps its speed)
    max_gap: float | None = None  # m: the farthest ahead a target may be (None: 60 for a leader, 20 for a cut-in)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"EventPlan.kind: expected one of {KINDS}, got {self.kind!r}")
        if not 0.0 <= self.cut_in_decel < self.survivable_decel:
            raise ValueError(f"EventPlan.cut_in_decel: expected 0 <= it < survivable_decel = {self.survivable_decel}, "
                             f"got {self.cut_in_decel}")


@dataclass
class Event:
    time: float
    kind: str
    vehicle: int | None = None  # filled in when it fires
    started: float = 0.0  # when it fired (at or up to EVENT_PATIENCE after ``time``)
    ends: float = 0.0
    done: bool = False  # ended, or skipped because nobody was in place
    saved: object = None  # what the backend restores at the end
    pinned: int | None = None  # the vehicle chosen ahead of time (DrivingEnv.pin_event); None: picked when due


def schedule(plan: EventPlan, seed: int, duration: float) -> list[Event]:
    """Event times in [0, duration) drawn from ``seed`` (independent of the traffic's own draws)."""
    rng = np.random.default_rng([seed, 0xE7E])
    t, out = float(rng.uniform(*plan.first)), []
    while t < duration:
        out.append(Event(round(t, 1), plan.kind))
        t += float(rng.uniform(*plan.every))
    return out


MIN_CUT_IN_GAP = 1.0  # m: never staged alongside (a side-swipe says nothing about prediction)


def survivable_gap(ego_speed, speed, decel: float, lead_decel: float = 0.0) -> np.ndarray:
    """Gap (m) in which an ego at ``ego_speed`` braking at ``decel`` stops closing in on a driver at
    ``speed`` ahead that brakes at ``lead_decel`` (< decel): (closing speed)^2 / (2 (decel - lead_decel)),
    and at least MIN_CUT_IN_GAP."""
    closing = np.maximum(np.asarray(ego_speed, float) - np.asarray(speed, float), 0.0)
    return np.maximum(closing**2 / (2.0 * (decel - lead_decel)), MIN_CUT_IN_GAP)


def pick_target(kind: str, ego: np.ndarray, ids: np.ndarray, states: np.ndarray, busy: set[int],
                plan: EventPlan | None = None) -> int | None:
    """The vehicle an event needs, or None: for ``brake`` the nearest leader 6 m to ``plan.max_gap``
    (default 60 m) ahead in the ego's corridor; for ``cut-in`` the nearest driver in a lane beside the
    ego whose rear is between :func:`survivable_gap` and ``plan.max_gap`` (default 20 m) ahead of the
    ego's front."""
    if len(ids) == 0:
        return None
    plan = plan or EventPlan(kind)
    lon, lat = to_ego_frame(ego, states[:, :2]).T
    gap = lon - (ego[4] + states[:, 4]) / 2  # signed: < 0 once its rear is behind the ego's front
    free = np.array([int(v) not in busy for v in ids])
    if kind == "brake":
        ok = free & (np.abs(lat) < 1.8) & (gap > 6.0) & (gap < (plan.max_gap or 60.0))
    else:
        need = survivable_gap(ego[3], states[:, 3], plan.survivable_decel, plan.cut_in_decel)
        ok = free & (np.abs(lat) > 2.2) & (np.abs(lat) < 5.5) & (gap >= need) & (gap < (plan.max_gap or 20.0))
    if not ok.any():
        return None
    i = np.flatnonzero(ok)[np.argmin(gap[ok])]
    return int(ids[i])
