"""The scripted events as the env runs them: due events get their vehicle and command, ended ones hand it back.

:class:`ScriptedEvents` is mixed into :class:`sim.base.DrivingEnv` (the plans and their targets are
:mod:`sim.events`; the commands are backend hooks). Imported by ``sim.base`` only.
"""

from __future__ import annotations

from sim.events import EVENT_PATIENCE, Event, pick_target


class ScriptedEvents:
    """Starting, pinning, cancelling and ending the episode's scripted events (``self.events``)."""

    def _run_events(self) -> None:
        """Start the scripted events due now (:mod:`sim.events`) and end the ones whose time is up."""
        now = self.time + 1e-9
        for ev in self.events:
            if ev.vehicle is not None and ev.ends <= now and not ev.done:
                self._event_end(ev)
                ev.done = True
        due = [ev for ev in self.events if ev.time <= now and ev.vehicle is None and not ev.done]
        if not due:
            return
        ids, states = self._traffic()
        busy = {ev.vehicle for ev in self.events if ev.vehicle is not None and not ev.done}
        for ev in due:
            if ev.pinned is None:
                vid = pick_target(ev.kind, self._ego(), ids, states, busy, self.event_plan)
                ev.done = vid is None and now > ev.time + EVENT_PATIENCE  # nobody in place for a while: skipped
            else:  # chosen ahead of time: that vehicle, or nobody once it has left the road
                vid = ev.pinned if ev.pinned in ids.tolist() and ev.pinned not in busy else None
                ev.done = vid is None
            if vid is not None:
                ev.vehicle, ev.started = vid, round(self.time, 3)
                ev.ends = ev.started + self.event_plan.duration
                busy.add(vid)
                self._event_start(ev)

    def pin_event(self, index: int) -> int | None:
        """Choose now, from this moment's state, the vehicle that scheduled event ``index`` will command
        (:func:`sim.events.pick_target` on the current geometry); it then carries the command out at the
        event's time whatever the ego does meanwhile (or nobody, if it has left the road). Returns its id,
        or None when no vehicle is in place now (the event is then skipped)."""
        ev = self.events[index]
        ids, states = self._traffic()
        busy = {e.vehicle for e in self.events if e.vehicle is not None and not e.done}
        ev.pinned = pick_target(ev.kind, self._ego(), ids, states, busy, self.event_plan)
        ev.done = ev.pinned is None
        return ev.pinned

    def cancel_events_after(self, index: int) -> None:
        """Cancel every scheduled event after ``index`` that has not fired (an event branch holds one event)."""
        for ev in self.events[index + 1:]:
            if ev.vehicle is None:
                ev.done = True

    def _event_start(self, ev: Event) -> None:
        """Give the event's vehicle its command (backend hook)."""
        raise NotImplementedError

    def _event_end(self, ev: Event) -> None:
        """Hand the vehicle back to its own driver model (backend hook)."""
        raise NotImplementedError
