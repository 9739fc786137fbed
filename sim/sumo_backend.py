"""SUMO backend: the simulation runs in a worker process (:mod:`sim.sumo_worker`), the ego here.

libsumo allows one simulation per process, so each env owns a worker process (a fresh
interpreter) and talks to it over a socket-pair Connection with timeouts: a SUMO crash or hang becomes a :class:`SumoError`, never a
hung process; ``reset`` restarts a dead worker (one retry) and ``close`` stops it.

The ego is a SUMO vehicle (so SUMO drivers see and react to it) whose pose comes from our
kinematic bicycle (:func:`common.kinematics.euler_step`, same model as highway-env's ego): each
step it is placed with ``moveToXY(keepRoute=1)``, i.e. on the nearest lane of its route edges,
so lane changes work; its speed mode and lane-change mode are 0 so SUMO never moves it itself.
SUMO runs with 0.1 s steps, ``--collision.action warn``, junction collision checks on and
``--collision.mingap-factor 0`` and, by default, the sublane model (``lateral_resolution``
0.8 m), so that followers and lane changers react to the ego's true lateral position. The
ego's collisions are our rectangle-overlap test alone (it catches the side-by-side overlaps
SUMO's lane-based check misses); what SUMO reports is only passed on in ``info``. Traffic is inserted by flows and pre-run (``prerun`` s) before the ego enters in
the largest gap near its start.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import signal
import socket
import subprocess
import sys
from multiprocessing import reduction
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from common.errors import InputError
from common.kinematics import euler_step
from common.timegrid import SIM_DT
from sim.base import DrivingEnv
from sim.geometry import Lane
from sim.styles import driver_params
from sim.sumo_network import binary, build_network, cache_dir, lane_chains, sumo_home

_LANES_CACHE: dict[str, list[Lane]] = {}


class SumoError(RuntimeError):
    """The SUMO worker failed, hung or died."""


class SumoWorker:
    """Client side of one worker process."""

    def __init__(self, timeout: float = 20.0):
        # A fresh interpreter (like multiprocessing's "spawn") joined by a socket pair wrapped in
        # multiprocessing's Connection; unlike mp.Process it never re-imports the user's
        # __main__, so scripts without an `if __name__ == "__main__"` guard work too.
        ours, theirs = socket.socketpair()
        self.conn = Connection(ours.detach())
        env = {**os.environ, "SUMO_HOME": str(sumo_home())}
        fd = theirs.fileno()
        self.proc = subprocess.Popen([sys.executable, "-m", "sim.sumo_worker", str(fd)], pass_fds=[fd],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env,
                                     cwd=str(Path(__file__).resolve().parents[1]))
        theirs.close()
        self.timeout = timeout
        self.pid = self.proc.pid

    @classmethod
    def _attach(cls, conn: Connection, pid: int, timeout: float) -> SumoWorker:
        """A client for a twin process forked by a worker (not our child: no Popen)."""
        self = cls.__new__(cls)
        self.conn, self.proc, self.pid, self.timeout = conn, None, pid, timeout
        return self

    def fork(self) -> SumoWorker:
        """A twin worker holding an exact in-memory copy of this simulation (see sim.sumo_worker, "fork")."""
        pid = self.request("fork")
        return SumoWorker._attach(Connection(reduction.recv_handle(self.conn)), pid, self.timeout)

    def alive(self) -> bool:
        if self.proc is None:
            return not self.conn.closed
        return self.proc.poll() is None

    def request(self, cmd: str, payload=None, timeout: float | None = None):
        """Send one request and wait for its reply (SumoError on failure, death or timeout)."""
        try:
            self.conn.send((cmd, payload))
            if not self.conn.poll(timeout or self.timeout):
                self.kill()
                raise SumoError(f"SUMO worker did not answer {cmd!r} within {timeout or self.timeout:.0f} s")
            status, reply = self.conn.recv()
        except (EOFError, OSError, BrokenPipeError) as exc:
            self.kill()
            raise SumoError(f"SUMO worker died during {cmd!r} (exit code {self.proc.returncode})") from exc
        if status != "ok":
            raise SumoError(f"SUMO failed during {cmd!r}: {reply}")
        return reply

    def kill(self) -> None:
        if self.proc is None:  # a twin
            if not self.conn.closed:
                try:
                    os.kill(self.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.conn.close()
            return
        if self.alive():
            self.proc.kill()
        self.proc.wait(timeout=5)
        self.conn.close()

    def close(self) -> None:
        if self.alive():
            try:
                self.request("close", timeout=5)
                if self.proc is not None:
                    self.proc.wait(timeout=5)
            except (SumoError, subprocess.TimeoutExpired):
                pass
        self.kill()


def _flow(fid: str, src: str, dst: str, per_hour: float) -> str:
    return (f'    <flow id="{fid}" type="car" begin="0" end="36000" vehsPerHour="{per_hour:.1f}" '
            f'from="{src}" to="{dst}" departLane="random" departSpeed="desired" departPos="base"/>')


class SumoScenario(DrivingEnv):
    """Base of the SUMO scenarios: subclasses name the network, flows and the ego's start."""

    backend = "sumo"  # the simulator behind every subclass (sim.backend_of reads it)
    network: str = ""
    ego_route_edges: tuple[str, ...] = ()
    ego_start_lane = 0  # SUMO lane index on the first route edge
    ego_start_pos = 300.0  # m along the first route edge
    route_lane: str | None = None  # name of the ego's route chain (junction scenarios)
    prerun = 30.0  # s of traffic before the ego enters
    # SUMO's sublane model (m per sublane; 0 = off): other drivers see the ego's true lateral
    # position instead of the lane it is snapped to
    backend_config = {"lateral_resolution": 0.8,
                      # a path: SUMO's own SSM device rides on the ego and writes there (_ssm_args)
                      "ssm_output": None}
    revision = 2  # 2: the drivers' speed factors take effect (before, SUMO reset them to 1 on styling)

    def flows(self, density: float) -> list[tuple[str, str, float]]:
        """(from edge, to edge, vehicles per hour) of the traffic."""
        raise NotImplementedError

    def _routes_file(self) -> Path:
        body = ['<routes>',
                '    <vType id="car" length="4.5" width="1.8" minGap="2.5" sigma="0.3" speedDev="0" '
                'lcStrategic="1.0"/>',
                '    <vType id="ego_type" length="5.0" width="2.0" minGap="2.0" vClass="passenger"/>']
        for k, (src, dst, per_hour) in enumerate(self.flows(float(self.config["density"]))):
            body.append(_flow(f"f{k}", src, dst, per_hour))
        text = "\n".join(body + ["</routes>", ""])
        path = cache_dir() / f"{self.network}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.rou.xml"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        return path

    def _sumo_args(self, seed: int) -> list[str]:
        return [binary("sumo"), "-n", str(self.net_file), "-r", str(self._routes_file()),
                "--step-length", str(SIM_DT), "--seed", str(seed % (2**31 - 1)), "--begin", "0",
                "--collision.action", "warn", "--collision.check-junctions", "true",
                "--collision.mingap-factor", "0", "--time-to-teleport", "-1",
                *(["--lateral-resolution", str(self.config["lateral_resolution"])]
                  if self.config["lateral_resolution"] > 0 else []),
                "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
                *self._ssm_args()]

    def _ssm_args(self) -> list[str]:
        """SUMO's surrogate safety measures device (``device.ssm``) on the ego alone, when the option
        ``ssm_output`` names a file: TTC and DRAC of every encounter within 100 m whose TTC falls below
        100 s or whose DRAC exceeds 0, at every step (``trajectories``), written when SUMO closes or reloads
        (each reset starts the file anew). SUMO measures along its lanes (centre-line gaps, its own
        encounter types); :mod:`benchmarks.metrics.ssm` measures the same quantities on boxes. Forks of
        the world (the oracle's look-ahead) share the file's descriptor: use it on runs without forks."""
        path = self.config["ssm_output"]
        if path is None:
            return []
        if not isinstance(path, (str, os.PathLike)) or not str(path):
            raise InputError(f"{self.name}: option ssm_output must be a file path, got {path!r}")
        return ["--device.ssm.explicit", "ego", "--device.ssm.file", str(Path(path).resolve()),
                "--device.ssm.measures", "TTC DRAC", "--device.ssm.thresholds", "100 0",
                "--device.ssm.trajectories", "true", "--device.ssm.range", "100"]

    def _load(self, seed: int) -> None:
        """(Re)start the simulation; a dead or failing worker is replaced once."""
        for attempt in range(2):
            try:
                if getattr(self, "worker", None) is None or not self.worker.alive():
                    self.worker = SumoWorker()
                self.worker.request("load", self._sumo_args(seed), timeout=60)
                return
            except SumoError:
                if getattr(self, "worker", None) is not None:
                    self.worker.kill()
                self.worker = None
                if attempt == 1:
                    raise

    def _start(self, seed: int) -> None:
        self.net_file = build_network(self.network)
        key = str(self.net_file)
        if key not in _LANES_CACHE:
            _LANES_CACHE[key] = lane_chains(self.net_file)
        self.lanes = _LANES_CACHE[key]
        self.route = next(ln for ln in self.lanes if ln.name == self.route_lane) if self.route_lane else None
        self._load(seed)
        self._sid: dict[str, int] = {}
        self._pending_styles: dict[str, dict] = {}
        self._ego_state = None
        self._ego_colliders: list[str] = []
        self._commands: list[tuple] = []  # event commands for the next step (sim.events)
        self._prerun()
        self._enter_ego()

    def _prerun(self) -> None:
        """Run the traffic alone for ``prerun`` s in one request; styles go out in departure order."""
        steps = int(round(self.prerun / SIM_DT))
        budget = int(steps * SIM_DT * sum(f[2] for f in self.flows(float(self.config["density"]))) / 3600) + 20
        draws = [self.population.draw() for _ in range(budget)]  # fixed count: the stream stays seeded
        params = [dataclasses.asdict(driver_params(a)) for a in draws]
        snap = self.worker.request("run", {"steps": steps, "styles": params}, timeout=120)
        for sid, a in zip(snap["assigned"], draws):
            self._sid[sid] = len(self._sid)
            self.styles[self._sid[sid]] = a
        self._take(snap)

    def _start_lane(self) -> Lane:
        first = f"{self.ego_route_edges[0]}_{self.ego_start_lane}"
        return next(ln for ln in self.lanes if ln.name.split("/")[0] == first)

    def _enter_ego(self) -> None:
        """Insert the ego in the middle of the largest gap within 60 m of its nominal start."""
        lane = self._start_lane()
        ids, states = self._traffic()
        s_near = []
        for st in states:
            s, lat, _ = lane.project(st[:2])
            if abs(lat) < lane.width / 2:
                s_near.append(s)
        lo, hi = self.ego_start_pos - 60.0, self.ego_start_pos + 60.0
        marks = np.sort(np.array([lo - 10.0, hi + 10.0] + [s for s in s_near if lo - 10 <= s <= hi + 10]))
        gaps = np.diff(marks)
        i = int(np.argmax(gaps))
        s0 = float(np.clip((marks[i] + marks[i + 1]) / 2, lo, hi))
        speed = self.config["ego_speed"] if self.config["ego_speed"] is not None else 0.8 * lane.speed_limit
        p = lane.sample(np.array([s0, s0 + 1.0]))
        yaw = float(np.arctan2(*(p[1] - p[0])[::-1]))
        self._ego_state = np.array([p[0, 0], p[0, 1], yaw, float(speed)])
        spec = {"route": list(self.ego_route_edges), "lane": self.ego_start_lane, "pos": s0 + 2.5, "speed": speed}
        self._exchange(tuple(self._ego_state), add_ego=spec)

    def _exchange(self, ego_pose, add_ego=None) -> None:
        styles, self._pending_styles = self._pending_styles, {}
        commands, self._commands = self._commands, []
        self._take(self.worker.request("step", {"styles": styles, "ego": ego_pose, "add_ego": add_ego,
                                                "commands": commands}))

    def _take(self, snap: dict) -> None:
        """Adopt a worker snapshot: integer ids, styles for vehicles seen for the first time."""
        ids = np.empty(len(snap["ids"]), np.int64)
        for k, sid in enumerate(snap["ids"]):
            if sid not in self._sid:
                self._sid[sid] = len(self._sid)
                self._pending_styles[sid] = dataclasses.asdict(driver_params(self._style_of(self._sid[sid])))
            ids[k] = self._sid[sid]
        self._snap_ids, self._snap_states = ids, snap["states"]
        self._ego_colliders = [self._sid[c] for c in snap["ego_colliders"] if c in self._sid]
        self.ego_in_sumo = snap["ego_in_sumo"]

    def _advance(self, accel: float, steer: float) -> None:
        self._ego_state = euler_step(self._ego_state, accel, steer, 5.0, SIM_DT)
        self._exchange(tuple(float(v) for v in self._ego_state))

    def _ego(self) -> np.ndarray:
        if self._ego_state is None:
            return np.array([0.0, 0.0, 0.0, 0.0, 5.0, 2.0])
        return np.concatenate([self._ego_state, [5.0, 2.0]])

    def _traffic(self) -> tuple[np.ndarray, np.ndarray]:
        return self._snap_ids, self._snap_states

    def _sumo_id(self, vid: int) -> str | None:
        return next((sid for sid, i in self._sid.items() if i == vid), None)

    def _event_start(self, ev) -> None:
        sid, plan = self._sumo_id(ev.vehicle), self.event_plan
        if sid is None:
            return
        ids, states = self._traffic()
        speed = float(states[ids == ev.vehicle][0, 3]) if (ids == ev.vehicle).any() else 0.0
        if ev.kind == "brake":
            slow = max(plan.brake_speed, speed - plan.decel * plan.duration)
            self._commands.append(("brake", sid, [slow, plan.duration, plan.decel]))
        elif self.ego_in_sumo is not None:
            lane = int(str(self.ego_in_sumo[2]).rsplit("_", 1)[-1])
            self._commands.append(("cut-in", sid, [lane]))
            if plan.cut_in_decel > 0:  # and it brakes as it moves in
                slow = max(0.0, speed - plan.cut_in_decel * plan.duration)
                self._commands.append(("brake", sid, [slow, plan.duration, plan.cut_in_decel]))

    def _event_end(self, ev) -> None:
        sid = self._sumo_id(ev.vehicle)
        if sid is not None:
            self._commands.append(("restore", sid, []))

    def _fork(self) -> SumoScenario:
        """A copy of this env on a twin of its SUMO process (``os.fork``: the simulation copied in
        memory, exactly, random number generators included; this one is not touched)."""
        memo = self._shared_memo()
        memo[id(self.worker)] = self.worker.fork()
        return copy.deepcopy(self, memo)

    def _unfork(self, twin: SumoScenario) -> None:
        twin.worker.close()  # the twin process ends
        twin.worker = None

    def _remove(self, vids: list[int]) -> None:
        sids = [self._sumo_id(v) for v in vids]
        self._take(self.worker.request("remove", [sid for sid in sids if sid is not None]))

    def reported_collision(self) -> int | None:
        """The vehicle SUMO's own collision list pairs with the ego (not trusted: it misses side-by-side
        overlaps and names partners tens of metres away); the env decides collisions by box overlap."""
        return self._ego_colliders[0] if self._ego_colliders else None

    def close(self):
        if getattr(self, "worker", None) is not None:
            self.worker.close()
            self.worker = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: the daemon worker dies with us
            pass
