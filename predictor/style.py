"""Each driver's style, inferred online: a Beta belief over the semantic latent per tracked vehicle.

A PrefCVAE model orders its semantic latent by a metric of the future (average velocity).
What a vehicle has been *seen* to do then says where on that latent it drives: the posterior
q(z | past, observed future) of its last 6 s (4 past frames and the 12 that followed, 2 Hz).

:class:`StyleEstimator` keeps every vehicle's track on a 2 Hz clock and, at each frame, asks
the model's posterior for the vehicles seen for the whole 8 s window (all of them in one
:meth:`Predictor.posterior` call). The belief is an exponentially weighted mixture of those
posteriors (weight ``smoothing`` on the old belief per frame), moment-matched to a Beta: its mean
follows what the vehicle does, its spread holds both the posterior's own uncertainty and how
much the recent posteriors disagree. A vehicle seen for less than the window has no belief
(:meth:`beliefs` gives a NaN row), and ``Predictor.predict(mode="inferred")`` uses its prior.

The posterior ranks a vehicle's future against what the model expects *from its own past*, so
this level is relative: a driver cruising at its own desired speed, whatever that is, gets a
middling level, and only the transients (how hard it closes a gap, how fast it pulls away) show
its style. ``reading="reference"`` asks the same posterior with every vehicle's past replaced by
one common past: arriving at its current pose, straight along its current heading, at the road's
speed (``reference_speed``, m/s: what a normal driver wants there, the recorder's ``road_speed``)
or, without one, at the traffic's (the median of every speed the estimator has seen). The level
then places the vehicle's observed speed on the latent's velocity scale against the same
reference for everyone, an absolute reading of its style. The ``inferred`` mode uses the default
``reading="own"``: its futures are decoded from each vehicle's own past, where the relative
level is the one that applies (:func:`validate` measures both).

The estimator reads positions only (no map: the patches of the past frame would lie outside
the lanes the loop observes now). Used by the closed-loop agent, the prediction wrapper and
:func:`validate` (``prefcvae evaluate`` on recorded simulator data with ``styles/`` sidecars:
``style_spearman``).
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr
from tqdm import tqdm

from common.errors import InputError
from common.labels import read_label_file
from common.modes import Mode
from common.timegrid import FRAME_DT, FUTURE_FRAMES, PAST_FRAMES
from predictor.data.windows import SceneTracks
from predictor.inputs import DEFAULT_SIZE

WINDOW = PAST_FRAMES + FUTURE_FRAMES  # 16 frames: 4 past + 12 observed future (8 s at 2 Hz)
SMOOTHING = 0.8  # weight of the old belief per 0.5 s frame (a memory of ~5 frames)
MIN_VAR = 1e-6
READINGS = ("own", "reference")


@dataclass
class Belief:
    """A vehicle's belief: the weighted first and second moments of its posteriors."""

    m1: float
    m2: float
    updates: int = 1

    def concentrations(self) -> tuple[float, float]:
        """The Beta (alpha, beta) with this mean and variance."""
        m = min(max(self.m1, 1e-4), 1 - 1e-4)
        var = min(max(self.m2 - self.m1 ** 2, MIN_VAR), m * (1 - m) * 0.999)
        nu = m * (1 - m) / var - 1.0
        return m * nu, (1 - m) * nu


@dataclass
class _Track:
    frame: int  # clock frame of the newest entry
    xy: deque = field(default_factory=lambda: deque(maxlen=WINDOW))
    yaw: deque = field(default_factory=lambda: deque(maxlen=WINDOW))
    size: np.ndarray | None = None


class StyleEstimator:
    """Online semantic level per vehicle id (see the module docstring).

    ``observe(t, ids, positions, headings, sizes)`` may be called at any rate: a frame is taken
    on the 2 Hz clock (the first call is frame 0; a call at least 0.5 s after the last frame
    takes the next). A vehicle missing from a frame starts its track again (its belief stays).
    """

    def __init__(self, predictor, smoothing: float = SMOOTHING, frame_dt: float = FRAME_DT, reading: str = "own",
                 reference_speed: float | None = None):
        if predictor.model is None:
            raise ValueError("StyleEstimator needs a predictor with a model (a checkpoint)")
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        if reading not in READINGS:
            raise ValueError(f"reading must be one of {', '.join(READINGS)}, got {reading!r}")
        self.predictor, self.smoothing, self.frame_dt = predictor, float(smoothing), float(frame_dt)
        if reference_speed is not None and not (np.isfinite(reference_speed) and reference_speed > 0):
            raise ValueError(f"reference_speed must be a speed > 0 (m/s) or None, got {reference_speed}")
        self.reading, self.reference_speed = reading, reference_speed
        self._wants_speeds = reading == "reference" and reference_speed is None
        self.dim = predictor.semantic_dim
        self.reset()

    def reset(self) -> None:
        self.tracks: dict[int, _Track] = {}
        self.belief: dict[int, Belief] = {}
        self.speeds: list[float] = []  # every frame-to-frame speed seen (kept for the reference reading's traffic speed)
        self.frame, self.last_t = -1, None

    def traffic_speed(self) -> float:
        """The median of every frame-to-frame speed seen so far (m/s; NaN before any; kept only for
        ``reading="reference"`` without a ``reference_speed``)."""
        return float(np.median(self.speeds)) if self.speeds else float("nan")

    def observe(self, t: float, ids, positions, headings, sizes=None) -> int:
        """Take a frame if the clock says so; returns the number of beliefs updated (0 between frames)."""
        steps = 1 if self.last_t is None else int(np.floor((t - self.last_t) / self.frame_dt + 1e-6))
        if steps < 1:
            return 0
        self.frame += steps
        self.last_t = float(t) if self.last_t is None else self.last_t + steps * self.frame_dt
        ids = np.asarray(ids, np.int64).reshape(-1)
        positions = np.asarray(positions, np.float64).reshape(-1, 2)
        headings = np.asarray(headings, np.float64).reshape(-1)
        for i, vid in enumerate(ids.tolist()):
            if not (np.isfinite(positions[i]).all() and np.isfinite(headings[i])):
                continue
            tr = self.tracks.get(vid)
            if tr is None or tr.frame != self.frame - 1:
                tr = self.tracks[vid] = _Track(self.frame)
            elif tr.xy and self._wants_speeds:
                self.speeds.append(float(np.hypot(*(positions[i] - tr.xy[-1]))) / self.frame_dt)
            tr.frame = self.frame
            tr.xy.append(positions[i].copy())
            tr.yaw.append(float(headings[i]))
            if sizes is not None:
                tr.size = np.asarray(sizes[i], np.float64)
        for vid in [v for v, tr in self.tracks.items() if tr.frame < self.frame - 1]:
            del self.tracks[vid]  # gone for two frames: no window can use it any more
        return self._update()

    def _update(self) -> int:
        full = [vid for vid, tr in self.tracks.items() if tr.frame == self.frame and len(tr.xy) == WINDOW]
        if not full:
            return 0
        xy = np.stack([np.stack(self.tracks[v].xy) for v in full])  # [A, 16, 2]
        yaw = np.stack([np.array(self.tracks[v].yaw) for v in full])  # [A, 16]
        sizes = np.stack([self.tracks[v].size if self.tracks[v].size is not None else DEFAULT_SIZE for v in full])
        past, head = xy[:, :PAST_FRAMES], yaw[:, :PAST_FRAMES]
        if self.reading == "reference":
            speed = self.traffic_speed() if self.reference_speed is None else self.reference_speed
            past, head = reference_past(past[:, -1], head[:, -1], speed, self.frame_dt)
        alpha, beta = self.predictor.posterior(past, xy[:, PAST_FRAMES:], headings=head, sizes=sizes)
        a, b = alpha[:, self.dim], beta[:, self.dim]
        mean, var = a / (a + b), a * b / ((a + b) ** 2 * (a + b + 1))
        rho = self.smoothing
        for i, vid in enumerate(full):
            if not np.isfinite(mean[i]):
                continue
            m1, m2 = float(mean[i]), float(var[i] + mean[i] ** 2)
            old = self.belief.get(vid)
            if old is None:
                self.belief[vid] = Belief(m1, m2)
            else:
                self.belief[vid] = Belief(rho * old.m1 + (1 - rho) * m1, rho * old.m2 + (1 - rho) * m2,
                                          old.updates + 1)
        return len(full)

    def beliefs(self, ids) -> np.ndarray:
        """float64 [A, 2]: each vehicle's Beta (alpha, beta); a NaN row for one without a belief."""
        out = np.full((len(ids), 2), np.nan)
        for i, vid in enumerate(np.asarray(ids, np.int64).reshape(-1).tolist()):
            if vid in self.belief:
                out[i] = self.belief[vid].concentrations()
        return out

    def levels(self, ids) -> np.ndarray:
        """float64 [A]: each vehicle's inferred level (the belief's mean); NaN without a belief."""
        out = np.full(len(ids), np.nan)
        for i, vid in enumerate(np.asarray(ids, np.int64).reshape(-1).tolist()):
            if vid in self.belief:
                out[i] = self.belief[vid].m1
        return out


def reference_past(now: np.ndarray, heading: np.ndarray, speed: float, frame_dt: float = FRAME_DT):
    """Pasts [A, 4, 2] and headings [A, 4] of vehicles arriving at ``now`` along ``heading`` at ``speed``."""
    back = (np.arange(PAST_FRAMES) - (PAST_FRAMES - 1)) * frame_dt * speed  # m along the heading, 0 = now
    unit = np.stack([np.cos(heading), np.sin(heading)], -1)  # [A, 2]
    return now[:, None, :] + back[None, :, None] * unit[:, None, :], np.repeat(heading[:, None], PAST_FRAMES, 1)


# ------------------------------------------------------------------ open-loop validation


def _scene_styles(data_root, split: str) -> list[tuple[object, dict]]:
    """(SceneTracks, sidecar) of every scene of the split that has a ``styles/<scene>.json``."""
    root = Path(data_root)
    out = []
    for label in sorted((root / "label" / split).glob("*.txt")):
        side = root / "styles" / f"{label.stem}.json"
        if not side.is_file():
            continue
        try:
            sidecar = json.loads(side.read_text())
            agents = {int(a): float(v["aggressiveness"]) for a, v in sidecar["agents"].items()}
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{side}: not a style sidecar ({exc})") from None
        road = sidecar.get("road_speed")
        if road is not None and (isinstance(road, bool) or not isinstance(road, int | float)
                                 or not np.isfinite(road) or road <= 0):
            raise InputError(f"{side}: road_speed must be a speed > 0 (m/s), got {road!r}")
        backend = sidecar.get("backend")
        if backend is not None and (not isinstance(backend, str) or not backend):
            raise InputError(f"{side}: backend must name the simulator that recorded the scene, got {backend!r}")
        sidecar["agents"] = agents
        out.append((SceneTracks.from_table(label.stem, read_label_file(label)), sidecar))
    return out


def has_styles(data_root, split: str) -> bool:
    """True when some scene of the split carries a styles sidecar."""
    root = Path(data_root)
    return any((root / "styles" / f"{p.stem}.json").is_file() for p in (root / "label" / split).glob("*.txt"))


def validate(predictor, data_root, split: str = "val", progress: bool = True) -> dict:
    """Does the inferred level recover the true style? Runs the estimator along every scene with styles.

    Per vehicle with a style, its inferred level is the mean of its belief over the frames it had
    one. Returns ``style_spearman`` (Spearman rho of level vs aggressiveness, all vehicles) and
    ``by_backend`` (by the sidecar's ``backend``, the simulator that recorded the scene:
    ``highway`` / ``sumo``; a scene recorded without one counts in the overall rho only) for the default reading (``own``: the level the
    ``inferred`` mode uses); ``reference_spearman``, the same for ``reading="reference"`` at each
    scene's ``road_speed`` (all vehicles, and ``by_backend``); ``speed_spearman``, the same rho for each vehicle's mean
    observed speed (how much of the style shows in velocity at all); ``n_vehicles``, the
    ``points`` (aggressiveness, level, backend, mean speed, reference level) for the calibration
    plot, and ``accuracy``: minADE_1 / minFDE_1 of the futures at the inferred level (the
    belief's median, as known at that frame) against the prior mode, over the windows of the
    vehicles that had a belief then (``n_windows``).
    """
    scenes = _scene_styles(data_root, split)
    points, err = [], {Mode.INFERRED.value: [], Mode.MODE.value: []}
    for tracks, sidecar in tqdm(scenes, desc="style inference", unit="scene", disable=not progress):
        backend = sidecar.get("backend")  # the recorder's scenario class says; older recordings name none
        road = sidecar.get("road_speed")  # older recordings have none: the traffic's speed
        est = {"own": StyleEstimator(predictor),
               "reference": StyleEstimator(predictor, reading="reference", reference_speed=road)}
        seen: dict[str, dict[int, list[float]]] = {r: {} for r in READINGS}
        for t in range(len(tracks.frames)):
            here = np.flatnonzero(tracks.present[t])
            ids = tracks.agents[here]
            for r, e in est.items():
                e.observe(t * e.frame_dt, ids, tracks.xy[t, here], tracks.yaw[t, here], tracks.size[t, here])
                for a, lvl in zip(ids.tolist(), e.levels(ids).tolist()):
                    if np.isfinite(lvl):
                        seen[r].setdefault(a, []).append(lvl)
            if t >= PAST_FRAMES - 1:
                _score_frame(predictor, est["own"], tracks, t, err)
        for a, levels in seen["own"].items():
            if a in sidecar["agents"]:
                col = int(np.searchsorted(tracks.agents, a))
                both = tracks.present[1:, col] & tracks.present[:-1, col]
                step = np.linalg.norm(np.diff(tracks.xy[:, col], axis=0), axis=-1)[both]
                points.append((sidecar["agents"][a], float(np.mean(levels)), backend, float(step.mean() / FRAME_DT),
                               float(np.mean(seen["reference"].get(a, [np.nan])))))

    def rho(pts, col=1):
        pts = [p for p in pts if np.isfinite(p[col])]
        if len(pts) < 3:
            return None
        r = spearmanr([p[0] for p in pts], [p[col] for p in pts]).statistic
        return None if not np.isfinite(r) else float(r)

    backends = ("highway", "sumo", *sorted({p[2] for p in points} - {"highway", "sumo", None}))

    def per_backend(col):
        return {b: rho([p for p in points if p[2] == b], col) for b in backends}

    acc = {}
    for name, rows in err.items():
        e = np.array(rows).reshape(-1, 2)
        acc[name] = {"minADE_1": float(e[:, 0].mean()) if len(e) else None,
                     "minFDE_1": float(e[:, 1].mean()) if len(e) else None}
    return {"style_spearman": rho(points), "by_backend": per_backend(1),
            "reference_spearman": {"all": rho(points, 4), "by_backend": per_backend(4)},
            "speed_spearman": per_backend(3),
            "n_vehicles": len(points), "n_scenes": len(scenes), "n_windows": len(err[Mode.MODE.value]),
            "accuracy": acc, "points": [list(p) for p in points]}


def _score_frame(predictor, est: StyleEstimator, tracks, t: int, err: dict) -> None:
    """ADE/FDE at frame t of the inferred (k = 1) and mode futures, for the vehicles with a belief and a full future."""
    cols = np.flatnonzero(tracks.present[t])
    beliefs = est.beliefs(tracks.agents[cols])
    scored = tracks.full[t, cols] & np.isfinite(beliefs[:, 0])
    if not scored.any():
        return
    past = np.full((len(cols), PAST_FRAMES, 2), np.nan)
    head = np.zeros((len(cols), PAST_FRAMES))
    for j in range(PAST_FRAMES):
        row = t - (PAST_FRAMES - 1) + j
        ok = tracks.present[row, cols]
        past[ok, j] = tracks.xy[row, cols[ok]]
        head[ok, j] = tracks.yaw[row, cols[ok]]
    size = tracks.size[t, cols]
    truth = tracks.xy[t + 1:t + 1 + FUTURE_FRAMES, cols[scored]].transpose(1, 0, 2)  # [S, 12, 2]
    for mode, extra in ((Mode.INFERRED, {"beliefs": beliefs}), (Mode.MODE, {})):
        fut = predictor.predict(past, mode, 1, headings=head, sizes=size, **extra)[scored, 0]
        d = np.linalg.norm(fut - truth, axis=-1)  # [S, 12]
        err[mode.value].extend(np.stack([d.mean(-1), d[:, -1]], 1).tolist())
