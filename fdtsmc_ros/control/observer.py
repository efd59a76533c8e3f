"""A state observer on the law's nominal model, fed by encoder counts and the applied effort.

Why: a low-pass on first differences lags (83 ms at the old rig defaults' tau), and a first
difference of 0.0126 rad counts is all noise. The observer predicts the state one sample
ahead with the nominal plant (RK4, the package's one integrator, nonlinear so the hanging
pole is predicted right too) under the effort the controller last sent, then corrects with
a constant gain: the steady-state Kalman gain of the model linearised upright, discretised
at the control period, with the force as the process noise input (``observer_force`` N rms:
friction, model error and delay all look like a force the model does not know) and the
quantisers' count^2 / 12 as the measurement noise. With ``disturbance_rate`` > 0 it also
estimates a force d on the cart that the model lacks (a random walk of that rms rate, N/s):
friction, model error and a force bias, which ControlCore then cancels (u - d). The same
arithmetic runs on scalars (ControlCore) or arrays (the batched rollouts).
"""

from __future__ import annotations

import math

import numpy as np

from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.numeric import Elementwise, Real, Real4
from fdtsmc_ros.model.plants import CartPole


def discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Ad, Bd) by the exponential of the augmented matrix (Taylor, squared)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * dt
    m[:n, n] = b * dt
    squarings = max(0, int(math.ceil(math.log2(max(np.abs(m).sum(axis=1).max(), 1e-12)))) + 4)
    m = m / (2**squarings)
    e = np.eye(n + 1)
    term = np.eye(n + 1)
    for k in range(1, 16):
        term = term @ m / k
        e = e + term
    for _ in range(squarings):
        e = e @ e
    return e[:n, :n], e[:n, n]


def kalman_gain(
    ad: np.ndarray, c: np.ndarray, q: np.ndarray, r: np.ndarray, iterations: int = 5000
) -> np.ndarray:
    """Steady-state Kalman gain (filter form) by iterating the Riccati recursion."""
    bd = ad[0]
    q = q + 1e-12 * np.eye(len(bd))
    p = np.eye(len(bd)) * 1e-2
    for _ in range(iterations):
        pp = ad @ p @ ad.T + q  # predicted covariance
        s = c @ pp @ c.T + r
        k = pp @ c.T @ np.linalg.inv(s)
        p_new = (np.eye(len(bd)) - k @ c) @ pp
        if np.max(np.abs(p_new - p)) < 1e-16:
            p = p_new
            break
        p = p_new
    pp = ad @ p @ ad.T + q
    gain: np.ndarray = pp @ c.T @ np.linalg.inv(c @ pp @ c.T + r)
    return gain


class StateObserver:
    """Predict with the nominal plant under u, correct with counts: ``update(p1, p3, u, dt)``.

    Holds the estimate (x1, x2, x3, x4); ``reset(p1, p3)`` starts it at rest at the counts.
    """

    def __init__(
        self,
        plant: CartPole,
        period: float,
        pole_step: float,
        cart_step: float,
        force_rms: float,
        disturbance_rate: float = 0.0,
    ) -> None:
        self.plant = plant
        self.period = period
        a, b = plant.linearization()
        r = np.diag([pole_step**2 / 12.0, cart_step**2 / 12.0])
        self.with_disturbance = disturbance_rate > 0.0
        if self.with_disturbance:  # the force d enters as u does, and walks
            a5 = np.zeros((5, 5))
            a5[:4, :4] = a
            a5[:4, 4] = b
            ad, bd = discretise(a5, np.append(b, 0.0), period)
            q = np.outer(bd, bd) * force_rms**2
            q[4, 4] += disturbance_rate**2 * period
            c = np.zeros((2, 5))
        else:
            ad, bd = discretise(a, b, period)
            q = np.outer(bd, bd) * force_rms**2
            c = np.zeros((2, 4))
        c[0, 0] = c[1, 2] = 1.0
        k = kalman_gain(ad, c, q, r)
        self.gain = k
        self._k: tuple[Real, ...] = tuple(float(v) for v in k.reshape(-1))  # row-major (n, 2)
        self.x: Real4 | None = None
        self.d: Real = 0.0
        self.cart_rate_correction: Real = 0.0  # the last update's, m/s

    @classmethod
    def stacked(cls, observers: list[StateObserver]) -> StateObserver:
        """One observer over N rollouts: plant constants and gains arrays (N,) where they differ.

        ``update`` then takes arrays (N,) with numpy sin/cos: the same arithmetic per rollout.
        """
        first = observers[0]
        if (
            len({o.with_disturbance for o in observers}) != 1
            or len({o.period for o in observers}) != 1
        ):
            raise ValueError('a stack of observers shares the period and the disturbance state')
        out = object.__new__(cls)
        out.__dict__.update(first.__dict__)
        if any(o is not first for o in observers):
            out.plant = CartPole.stack([o.plant for o in observers])
            out._k = tuple(np.array([o._k[j] for o in observers]) for j in range(len(first._k)))
            out.gain = np.array([o.gain for o in observers])
        out.x = None
        out.d = 0.0
        return out

    def reset(self) -> None:
        self.x = None
        self.d = 0.0

    def update(
        self,
        p1: Real,
        p3: Real,
        u: Real,
        dt: float,
        sin: Elementwise = math.sin,
        cos: Elementwise = math.cos,
    ) -> Real4:
        """One sample: predict over dt under u (the effort held since the last sample), correct.

        Works on floats or on arrays (N,) with numpy sin/cos; the first call starts at rest.
        """
        x = self.x
        if x is None:
            zero = p1 * 0.0
            self.x = (p1, zero, p3, zero)
            return self.x
        if dt > 0.0:
            x = rk4_scalar(
                self.plant.rates,
                x,
                u + self.d if self.with_disturbance else u,
                0.0,
                0.0,
                dt,
                sin,
                cos,
            )
        e1 = p1 - x[0]
        e3 = p3 - x[2]
        if sin is math.sin:
            e1 = (e1 + math.pi) % (2.0 * math.pi) - math.pi  # the angle wraps at +-pi
        else:
            e1 = (e1 + np.pi) % (2.0 * np.pi) - np.pi
        k = self._k
        x1 = x[0] + k[0] * e1 + k[1] * e3
        if sin is math.sin:
            x1 = (x1 + math.pi) % (2.0 * math.pi) - math.pi
        else:
            x1 = (x1 + np.pi) % (2.0 * np.pi) - np.pi
        # the correction of the cart rate: what ControlCore's friction adaptation reads
        self.cart_rate_correction = k[6] * e1 + k[7] * e3
        self.x = (
            x1,
            x[1] + k[2] * e1 + k[3] * e3,
            x[2] + k[4] * e1 + k[5] * e3,
            x[3] + self.cart_rate_correction,
        )
        if self.with_disturbance:
            self.d = self.d + k[8] * e1 + k[9] * e3
        return self.x
