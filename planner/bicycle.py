"""Kinematic bicycle (highway-env's): slip angle beta = atan(tan(steer) / 2), reference at the centre.

    x' = v cos(yaw + beta),  y' = v sin(yaw + beta),  yaw' = v sin(beta) / (wheelbase / 2),  v' = a

One function body serves CasADi (symbolic) and NumPy (roll-outs, tests) through `lib`.
"""

from __future__ import annotations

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
    """One RK4 step of length dt with controls held."""
    k1 = derivative(state, accel, steer, wheelbase, lib)
    k2 = derivative(state + 0.5 * dt * k1, accel, steer, wheelbase, lib)
    k3 = derivative(state + 0.5 * dt * k2, accel, steer, wheelbase, lib)
    k4 = derivative(state + dt * k3, accel, steer, wheelbase, lib)
    return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def lateral_accel(v, steer, wheelbase: float, lib=np):
    """Lateral acceleration v * yaw' of the bicycle (m/s^2)."""
    beta = lib.arctan(0.5 * lib.tan(steer))
    return v * v * lib.sin(beta) / (0.5 * wheelbase)


def simulate(state: np.ndarray, controls: np.ndarray, dt: float, wheelbase: float, substeps: int = 4) -> np.ndarray:
    """Roll out states [N+1, 4] from state [4] under controls [N, 2]; speed clipped at 0 (no reversing)."""
    out = [np.asarray(state, dtype=float)]
    for a, d in np.asarray(controls, dtype=float):
        s = out[-1]
        for _ in range(substeps):
            s = rk4(s, a, d, dt / substeps, wheelbase)
            s[3] = max(s[3], 0.0)
        out.append(s)
    return np.array(out)
