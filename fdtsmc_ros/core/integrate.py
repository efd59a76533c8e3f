"""Fixed-step RK4: the one integrator every simulation in the package uses."""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

Derivative = Callable[[np.ndarray, float], np.ndarray]


def rk4_step(f: Derivative, x: np.ndarray, u: float, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step with the input held constant (zero-order hold)."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def saturate(u: float, u_max: float) -> float:
    """Clamp an effort to +-u_max; NaN becomes 0 so a bad computation never reaches a plant."""
    if u != u:
        return 0.0
    return u_max if u > u_max else (-u_max if u < -u_max else u)


def as_state(x: Sequence[float]) -> np.ndarray:
    """A float64 copy of a length-4 state, refusing anything else."""
    arr = np.array(x, dtype=float).reshape(-1)
    if arr.shape[-1] != 4:
        raise ValueError(f'state must have 4 entries, got {arr.shape[-1]}')
    return arr
