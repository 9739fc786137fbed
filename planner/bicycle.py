"""Kinematic bicycle (highway-env's): slip angle beta = atan(tan(steer) / 2), reference at the centre.

    x' = v cos(yaw + beta),  y' = v sin(yaw + beta),  yaw' = v sin(beta) / (wheelbase / 2),  v' = a

One function body serves CasADi (symbolic) and NumPy (roll-outs, tests) through `lib`.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np


def derivative(state, accel, steer, wheelbase: float, lib=np):
    """d/dt of (x, y, yaw, v) for the given acceleration and steering angle."""
    beta = lib.arctan(0.5 * lib.tan(steer))
    yaw, v = state[2], state[3]
    dx = v * lib.cos(yaw + beta)
    dy = v * lib.sin(yaw + beta)
    dyaw = v * lib.sin(beta) / (0.5 * wheelbase)
    if lib is ca:
        return ca.vertcat(dx, dy, dyaw, accel)
    return np.array([dx, dy, dyaw, accel])


def rk4(state, accel, steer, dt: float, wheelbase: float, lib=np):
    """One RK4 step of length dt with controls held (one state in plain floats: ``rk4_floats``)."""
    k1 = derivative(state, accel, steer, wheelbase, lib)
    k2 = derivative(state + 0.5 * dt * k1, accel, steer, wheelbase, lib)
    k3 = derivative(state + 0.5 * dt * k2, accel, steer, wheelbase, lib)
    k4 = derivative(state + dt * k3, accel, steer, wheelbase, lib)
    return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_floats(x, y, yaw, v, accel, steer, dt, wheelbase):
    """``rk4`` for one state in plain floats (NumPy on scalars costs ~20x more; roll-outs run every plan)."""
    beta = math.atan(0.5 * math.tan(steer))
    rate = math.sin(beta) / (0.5 * wheelbase)

    def f(yaw_, v_):
        return v_ * math.cos(yaw_ + beta), v_ * math.sin(yaw_ + beta), v_ * rate

    h = 0.5 * dt
    d1 = f(yaw, v)
    d2 = f(yaw + h * d1[2], v + h * accel)
    d3 = f(yaw + h * d2[2], v + h * accel)
    d4 = f(yaw + dt * d3[2], v + dt * accel)
    w = dt / 6.0
    return (x + w * (d1[0] + 2 * d2[0] + 2 * d3[0] + d4[0]), y + w * (d1[1] + 2 * d2[1] + 2 * d3[1] + d4[1]),
            yaw + w * (d1[2] + 2 * d2[2] + 2 * d3[2] + d4[2]), v + dt * accel)


def lateral_accel(v, steer, wheelbase: float, lib=np):
    """Lateral acceleration v * yaw' of the bicycle (m/s^2)."""
    beta = lib.arctan(0.5 * lib.tan(steer))
    return v * v * lib.sin(beta) / (0.5 * wheelbase)


def simulate(state: np.ndarray, controls: np.ndarray, dt: float, wheelbase: float, substeps: int = 4) -> np.ndarray:
    """Roll out states [N+1, 4] from state [4] under controls [N, 2]; speed clipped at 0 (no reversing)."""
    s = tuple(float(v) for v in state)
    out = [s]
    for a, d in np.asarray(controls, dtype=float).tolist():
        for _ in range(substeps):
            s = rk4_floats(*s, a, d, dt / substeps, wheelbase)
            s = (*s[:3], max(s[3], 0.0))
        out.append(s)
    return np.array(out)
