"""Vehicle kinematics, the one model every part uses, and the two plain drivers built on it.

**Kinematic bicycle** (highway-env's), slip angle beta = atan(tan(steer) / 2), reference at
the centre, both axles ``wheelbase / 2`` from it::

    x' = v cos(yaw + beta),  y' = v sin(yaw + beta),  yaw' = v sin(beta) / (wheelbase / 2),  v' = a

:func:`derivative` serves NumPy and CasADi (pass ``lib=casadi``); :func:`rk4` integrates it
(the MPC), :func:`rk4_floats` does the same on plain floats (roll-outs run every plan),
:func:`simulate` rolls out a control sequence, :func:`euler_step` is the simulator's own
10 Hz step (as highway-env integrates its vehicles).

**IDM** (:func:`idm_accel`) and **pure pursuit** (:func:`pure_pursuit_steer`): the
car-following and lane-keeping laws of the planner's initial guess and fallback, and of the
simulator's scripted ego (warm-up, recorder).
"""

from __future__ import annotations

import math

import numpy as np

IDM_ACCEL = 1.5  # m/s^2, maximum acceleration a
IDM_DECEL = 3.0  # m/s^2, comfortable deceleration b
IDM_GAP = 2.0  # m, jam distance s0
IDM_HEADWAY = 1.5  # s, time headway T


def derivative(state, accel, steer, wheelbase: float, lib=np):
    """d/dt of (x, y, yaw, v) for the given acceleration and steering angle (``lib``: numpy or casadi)."""
    beta = lib.arctan(0.5 * lib.tan(steer))
    yaw, v = state[2], state[3]
    dx = v * lib.cos(yaw + beta)
    dy = v * lib.sin(yaw + beta)
    dyaw = v * lib.sin(beta) / (0.5 * wheelbase)
    if hasattr(lib, "vertcat"):  # casadi: a symbolic column
        return lib.vertcat(dx, dy, dyaw, accel)
    return np.array([dx, dy, dyaw, accel])


def rk4(state, accel, steer, dt: float, wheelbase: float, lib=np):
    """One RK4 step of length dt with the controls held."""
    k1 = derivative(state, accel, steer, wheelbase, lib)
    k2 = derivative(state + 0.5 * dt * k1, accel, steer, wheelbase, lib)
    k3 = derivative(state + 0.5 * dt * k2, accel, steer, wheelbase, lib)
    k4 = derivative(state + dt * k3, accel, steer, wheelbase, lib)
    return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_floats(x, y, yaw, v, accel, steer, dt, wheelbase):
    """:func:`rk4` for one state in plain floats (NumPy on scalars costs ~20x more)."""
    beta = math.atan(0.5 * math.tan(steer))
    return _rk4_step(x, y, yaw, v, accel, beta, math.sin(beta) / (0.5 * wheelbase), dt)


def _rk4_step(x, y, yaw, v, accel, beta, rate, dt):
    """One RK4 step with the slip angle ``beta`` and yaw rate per speed ``rate`` of the held steering
    (what :func:`derivative` computes from it), written out: the same arithmetic in the same order."""
    h = 0.5 * dt
    c1, v1 = yaw + beta, v
    dx1, dy1, dw1 = v1 * math.cos(c1), v1 * math.sin(c1), v1 * rate
    c2, v2 = yaw + h * dw1 + beta, v + h * accel
    dx2, dy2, dw2 = v2 * math.cos(c2), v2 * math.sin(c2), v2 * rate
    c3, v3 = yaw + h * dw2 + beta, v + h * accel
    dx3, dy3, dw3 = v3 * math.cos(c3), v3 * math.sin(c3), v3 * rate
    c4, v4 = yaw + dt * dw3 + beta, v + dt * accel
    dx4, dy4, dw4 = v4 * math.cos(c4), v4 * math.sin(c4), v4 * rate
    w = dt / 6.0
    return (x + w * (dx1 + 2 * dx2 + 2 * dx3 + dx4), y + w * (dy1 + 2 * dy2 + 2 * dy3 + dy4),
            yaw + w * (dw1 + 2 * dw2 + 2 * dw3 + dw4), v + dt * accel)


def lateral_accel(v, steer, wheelbase: float, lib=np):
    """Lateral acceleration v * yaw' of the bicycle (m/s^2)."""
    beta = lib.arctan(0.5 * lib.tan(steer))
    return v * v * lib.sin(beta) / (0.5 * wheelbase)


def simulate(state: np.ndarray, controls: np.ndarray, dt: float, wheelbase: float, substeps: int = 4) -> np.ndarray:
    """Roll out states [N+1, 4] from state [4] under controls [N, 2]; speed clipped at 0 (no reversing)."""
    s = tuple(float(v) for v in state)
    out = [s]
    for a, d in np.asarray(controls, dtype=float).tolist():
        s = hold_controls(s, a, d, dt, wheelbase, substeps)
        out.append(s)
    return np.array(out)


def hold_controls(state: tuple, accel: float, steer: float, dt: float, wheelbase: float, substeps: int = 4) -> tuple:
    """One step of :func:`simulate` in plain floats: the state (x, y, yaw, v) after dt with the controls held."""
    x, y, yaw, v = state
    beta = math.atan(0.5 * math.tan(steer))
    rate, h = math.sin(beta) / (0.5 * wheelbase), dt / substeps
    for _ in range(substeps):
        x, y, yaw, v = _rk4_step(x, y, yaw, v, accel, beta, rate, h)
        v = max(v, 0.0)
    return x, y, yaw, v


def euler_step(state: np.ndarray, accel: float, steer: float, wheelbase: float, dt: float) -> np.ndarray:
    """One explicit-Euler step of (x, y, yaw, v); speed kept >= 0 (no reversing), yaw wrapped to (-pi, pi]."""
    x, y, yaw, v = np.asarray(state, dtype=np.float64) + dt * derivative(state, accel, steer, wheelbase)
    v = max(v, 0.0)
    return np.array([x, y, np.arctan2(np.sin(yaw), np.cos(yaw)), v])


def idm_accel(v: float, v_desired: float, gap: float | None = None, closing: float = 0.0,
              a_max: float = IDM_ACCEL, b: float = IDM_DECEL, s0: float = IDM_GAP,
              headway: float = IDM_HEADWAY) -> float:
    """Intelligent-driver acceleration at speed ``v`` behind a leader ``gap`` m ahead (None: free road).

    ``closing`` = v - v_leader. The caller keeps ``v_desired`` and ``gap`` away from zero.
    """
    free = a_max * (1.0 - (v / v_desired) ** 4)
    if gap is None:
        return free
    wanted = s0 + headway * v + v * closing / (2.0 * math.sqrt(a_max * b))
    return free - a_max * (max(wanted, 0.0) / gap) ** 2


def pure_pursuit_steer(pose, target, wheelbase: float, steer_bound: float) -> float:
    """Steering angle that puts the bicycle ``pose`` (x, y, yaw) on an arc through ``target`` (x, y).

    The arc's curvature 2 sin(alpha) / d is turned into the steering angle of this bicycle
    exactly (yaw rate = v sin(beta) / (wheelbase / 2)), then clipped to +-steer_bound.
    """
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    dx, dy = float(target[0]) - x, float(target[1]) - y
    curvature = 2.0 * math.sin(math.atan2(dy, dx) - yaw) / max(math.hypot(dx, dy), 1e-3)
    beta = math.asin(min(max(curvature * 0.5 * wheelbase, -1.0), 1.0))
    return min(max(math.atan(2.0 * math.tan(beta)), -steer_bound), steer_bound)
