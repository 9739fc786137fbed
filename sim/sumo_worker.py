"""The SUMO worker process: owns one libsumo simulation and answers requests over a pipe.

libsumo runs one simulation per process, so every SUMO env talks to its own worker
(``python -m sim.sumo_worker FD``, FD = its end of a socket pair). Protocol, one request -> one reply:

- ``("load", args: list[str])`` -> ``("ok", None)``: (re)start SUMO with these options.
- ``("step", {"styles": {sumo_id: DriverParams fields}, "add_ego": dict | None,
  "ego": (x, y, yaw, speed) | None})`` -> ``("ok", snapshot)``: apply the new styles, add / move
  the ego, advance 0.1 s, and report every vehicle except the ego: ``ids`` (list of str),
  ``states`` float64[N, 6] (centre x, y, yaw, speed, length, width), ``ego_colliders``
  (ids SUMO saw colliding with the ego this step) and ``ego_in_sumo`` (centre x, y, lane id,
  speed of the ego as SUMO placed it, or None).
- ``("run", {"steps": n, "styles": [DriverParams fields, ...]})`` -> ``("ok", snapshot)``: advance
  n steps in one request (the traffic pre-run), giving each departing vehicle the next style of
  the list; the snapshot adds ``assigned``, the vehicles that got them, in order.
- ``("fork", None)`` -> ``("ok", pid)`` followed by a socket handle: a child process (``os.fork``)
  holding an exact copy of the simulation, in memory, random number generators included, that
  answers the same requests on that socket (the ``oracle`` mode's look-ahead; this simulation is
  not touched). SUMO's own ``saveState`` / ``loadState`` is not exact enough for that: it drops
  lane-change modes and ``slowDown`` commands, and a twin loaded from it was 13 m off after 6 s
  (median over the vehicles).
- ``("close", None)`` -> ``("ok", None)`` and the process exits.

Any exception is sent back as ``("error", "Type: message")``; the client turns it into an error.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import sys
from multiprocessing import reduction
from multiprocessing.connection import Connection

import numpy as np

EGO = "ego"


def _apply_style(traci, vid: str, p: dict) -> None:
    """Per-vehicle car-following (Krauss) and lane-change (LC2013) parameters from a style."""
    v = traci.vehicle
    v.setTau(vid, p["time_headway"])
    v.setMinGap(vid, p["min_gap"])
    v.setAccel(vid, p["max_accel"])
    v.setDecel(vid, p["comfort_decel"])
    v.setParameter(vid, "laneChangeModel.lcAssertive", str(p["assertiveness"]))
    v.setParameter(vid, "laneChangeModel.lcCooperative", str(p["politeness"]))
    v.setParameter(vid, "laneChangeModel.lcSpeedGain", str(1.0 + 2.0 * p["aggressiveness"]))
    # last: the first per-vehicle type change (setTau) gives the vehicle its own type and draws its speed
    # factor again from that type (1.0 here), so a factor set before it is lost
    v.setSpeedFactor(vid, p["speed_factor"])


def _add_ego(traci, spec: dict) -> None:
    traci.route.add("ego_route", spec["route"])
    traci.vehicle.add(EGO, "ego_route", typeID="ego_type", depart="now", departLane=str(spec["lane"]),
                      departPos=str(spec["pos"]), departSpeed=str(spec["speed"]))
    traci.vehicle.setSpeedMode(EGO, 0)  # the ego obeys our integration only
    traci.vehicle.setLaneChangeMode(EGO, 0)


# vehicle -> its own deceleration while a "brake" event overrides it (a vehicle that leaves mid-event
# keeps its entry until the next "load")
_SAVED_DECEL: dict[str, float] = {}


def _command(traci, action: str, vid: str, args: list) -> None:
    """A scripted event (sim.events): brake to args[0] m/s over args[1] s at up to args[2] m/s^2, or
    change into lane args[0] now; "restore" hands the vehicle back to its own driver model."""
    v = traci.vehicle
    if action == "brake":
        _SAVED_DECEL.setdefault(vid, v.getDecel(vid))
        v.setDecel(vid, max(float(args[2]), _SAVED_DECEL[vid]))  # slowDown keeps within the vehicle's decel
        v.slowDown(vid, float(args[0]), float(args[1]))
    elif action == "cut-in":
        v.setLaneChangeMode(vid, 0)  # no safety checks: it changes lanes whoever is there
        # (sublane model) up to 3 m/s, not SUMO's 1 m/s; reached at SUMO's lateral acceleration (1 m/s^2), so
        # a lane is crossed in about 3 s, smoothly (a faster swerve is easier to foresee from its velocity)
        v.setMaxSpeedLat(vid, 3.0)
        v.setMinGapLat(vid, 0.0)
        here = v.getLaneIndex(vid)
        width = traci.lane.getWidth(v.getLaneID(vid))
        # the sublane model's own command: straight across to the target lane's centre (changeLane
        # stops half-way, at the lane border)
        v.changeSublane(vid, (int(args[0]) - here) * width - v.getLateralLanePosition(vid))
    elif action == "restore":
        v.setLaneChangeMode(vid, 1621)  # SUMO's defaults
        v.setMaxSpeedLat(vid, 1.0)
        v.setMinGapLat(vid, 0.6)
        if vid in _SAVED_DECEL:
            v.setDecel(vid, _SAVED_DECEL.pop(vid))
    else:
        raise ValueError(f"unknown command {action!r}")


def _move_ego(traci, pose) -> None:
    x, y, yaw, speed = pose
    length = traci.vehicletype.getLength("ego_type")
    # SUMO positions a vehicle by its front bumper and measures angles clockwise from north in degrees
    fx, fy = x + math.cos(yaw) * length / 2, y + math.sin(yaw) * length / 2
    # keepRoute=1: map onto the closest lane of the ego's route edges, any lane (lane changes allowed)
    traci.vehicle.moveToXY(EGO, "", -1, fx, fy, angle=90.0 - math.degrees(yaw), keepRoute=1)
    traci.vehicle.setSpeed(EGO, speed)


def _snapshot(traci) -> dict:
    v = traci.vehicle
    ids = [i for i in v.getIDList() if i != EGO]
    states = np.zeros((len(ids), 6))
    for k, vid in enumerate(ids):
        fx, fy = v.getPosition(vid)
        yaw = math.radians(90.0 - v.getAngle(vid))
        length = v.getLength(vid)
        states[k] = (fx - math.cos(yaw) * length / 2, fy - math.sin(yaw) * length / 2, yaw,
                     v.getSpeed(vid), length, v.getWidth(vid))
    colliders = []
    for c in traci.simulation.getCollisions():
        if c.collider == EGO:
            colliders.append(c.victim)
        elif c.victim == EGO:
            colliders.append(c.collider)
    ego = None
    if EGO in v.getIDList():  # where SUMO placed the ego (its lane, its centre), for checks
        fx, fy = v.getPosition(EGO)
        yaw = math.radians(90.0 - v.getAngle(EGO))
        ego = (fx - math.cos(yaw) * 2.5, fy - math.sin(yaw) * 2.5, v.getLaneID(EGO), v.getSpeed(EGO))
    return {"ids": ids, "states": states, "ego_colliders": colliders, "ego_in_sumo": ego}


def _fork(conn) -> Connection | None:
    """Fork a twin of this process ("fork"): in the twin its new Connection, here None (the client got its end)."""
    ours, theirs = socket.socketpair()
    pid = os.fork()
    if pid == 0:
        ours.close()
        conn.close()
        return Connection(theirs.detach())
    theirs.close()
    conn.send(("ok", pid))
    reduction.send_handle(conn, ours.fileno(), pid)
    ours.close()
    return None


def serve(conn, started: bool = False) -> None:
    """Answer requests until "close" or the pipe breaks."""
    import libsumo as traci

    while True:
        try:
            cmd, payload = conn.recv()
        except (EOFError, OSError):
            break
        try:
            if cmd == "load":
                _SAVED_DECEL.clear()  # vehicle ids repeat from one simulation to the next
                if started:
                    traci.load(payload[1:])
                else:
                    traci.start(payload)
                    started = True
                reply = None
            elif cmd == "step":
                for vid, params in payload["styles"].items():
                    if vid in traci.vehicle.getIDList():
                        _apply_style(traci, vid, params)
                if payload.get("add_ego"):
                    _add_ego(traci, payload["add_ego"])
                # moveToXY also inserts a just-added ego at once, where it is: without it SUMO keeps the
                # ego pending until its own insertion checks find a gap, and the traffic does not see it
                if payload.get("ego") is not None and (payload.get("add_ego") or EGO in traci.vehicle.getIDList()):
                    _move_ego(traci, payload["ego"])  # (absent once SUMO let it arrive at its route end)
                for action, vid, args in payload.get("commands", ()):
                    if vid in traci.vehicle.getIDList():
                        _command(traci, action, vid, args)
                traci.simulationStep()
                reply = _snapshot(traci)
            elif cmd == "run":
                queue = list(payload["styles"])
                assigned = []
                for _ in range(payload["steps"]):
                    traci.simulationStep()
                    for vid in traci.simulation.getDepartedIDList():
                        if vid != EGO and queue:
                            _apply_style(traci, vid, queue.pop(0))
                            assigned.append(vid)
                reply = _snapshot(traci)
                reply["assigned"] = assigned
            elif cmd == "remove":  # take vehicles out now (an unsafe start), no simulation step
                for vid in payload:
                    if vid in traci.vehicle.getIDList():
                        traci.vehicle.remove(vid)
                reply = _snapshot(traci)
            elif cmd == "fork":
                twin = _fork(conn)
                if twin is not None:  # the twin: serve its own socket, then end without closing the copy
                    serve(twin, started=False)
                    os._exit(0)
                continue
            elif cmd == "close":
                conn.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown request {cmd!r}")
            conn.send(("ok", reply))
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the client as text
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
    if started:  # (a twin passes started=False: its copy is simply dropped with the process)
        try:
            traci.close()
        except Exception:  # noqa: BLE001 - closing a broken simulation may fail; the process ends anyway
            pass
    conn.close()


if __name__ == "__main__":
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # finished twins are reaped by the kernel
    serve(Connection(int(sys.argv[1])))
