"""Cart-pole and TORA in the paper's affine form x2' = f1 + b1 u + d1, x4' = f2 + b2 u + d2.

Both are derived from their Lagrangians (README, "Errata"), not copied from the paper:

* Cart-pole: uniform pole of half-length L (inertia m_p L^2 / 3 about its centre), pole
  angle x1 from upright, signed so that b1 > 0 as in eq. (30), i.e. x1 grows when the pole
  leans towards -x3. Eq. (31) has a stray L in its denominator; the physical f2 is
  m_p sin x1 (3 g cos x1 - 4 L x2^2) / (4 m_t - 3 m_p cos^2 x1).
* TORA: eq. (33) with the coupling term's sign corrected (Jankovic et al. 1996), so that
  E = [x2^2 + (1 - eps^2 cos^2 x3) x4^2 + (x1 - eps sin x3)^2] / 2 is conserved.

Every function accepts one state (shape (4,)) or a batch (shape (N, 4)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fdtsmc_ros.core.params import check_positive

PAPER_DISTURBANCE_BOUND = 0.0873


@dataclass(frozen=True)
class CartPole:
    """Cart-pole with force u on the cart (N); defaults are the paper's simulation values."""

    m_c: float = 1.0
    m_p: float = 0.05
    L: float = 0.5
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ('m_c', 'm_p', 'L', 'g'):
            check_positive(name, getattr(self, name))

    @property
    def m_t(self) -> float:
        return self.m_c + self.m_p

    def affine(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(f1, b1, f2, b2) at x: the terms the control laws cancel."""
        x1, x2 = x[..., 0], x[..., 1]
        s, c = np.sin(x1), np.cos(x1)
        den = 4.0 * self.m_t - 3.0 * self.m_p * c * c
        f1 = 3.0 * (self.m_t * self.g * s - self.m_p * self.L * x2 * x2 * s * c) / (self.L * den)
        b1 = 3.0 * c / (self.L * den)
        f2 = self.m_p * s * (3.0 * self.g * c - 4.0 * self.L * x2 * x2) / den
        b2 = 4.0 / den
        return f1, b1, f2, b2

    def derivative(self, x, u, d=(0.0, 0.0)) -> np.ndarray:
        """x-dot for force u and additive disturbances d = (d1, d2)."""
        x = np.asarray(x, dtype=float)
        f1, b1, f2, b2 = self.affine(x)
        out = np.empty_like(x)
        out[..., 0] = x[..., 1]
        out[..., 1] = f1 + b1 * u + d[0]
        out[..., 2] = x[..., 3]
        out[..., 3] = f2 + b2 * u + d[1]
        return out

    def energy(self, x) -> np.ndarray:
        """Kinetic plus potential energy (J), zero-referenced at the cart's height."""
        x = np.asarray(x, dtype=float)
        x1, x2, x4 = x[..., 0], x[..., 1], x[..., 3]
        kinetic = (0.5 * self.m_t * x4 * x4 - self.m_p * self.L * np.cos(x1) * x4 * x2
                   + (2.0 / 3.0) * self.m_p * self.L * self.L * x2 * x2)
        return kinetic + self.m_p * self.g * self.L * np.cos(x1)

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        """Analytic A, B about the upright equilibrium."""
        den = 4.0 * self.m_t - 3.0 * self.m_p
        a = np.zeros((4, 4))
        a[0, 1] = a[2, 3] = 1.0
        a[1, 0] = 3.0 * self.m_t * self.g / (self.L * den)
        a[3, 0] = 3.0 * self.m_p * self.g / den
        b = np.array([0.0, 3.0 / (self.L * den), 0.0, 4.0 / den])
        return a, b


@dataclass(frozen=True)
class Tora:
    """Translational oscillator with rotational actuator in normalised coordinates (eq. 33)."""

    eps: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eps) and 0.0 < self.eps < 1.0):
            raise ValueError(f'eps must satisfy 0 < eps < 1 (got {self.eps!r})')

    def affine(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(f1, b1, f2, b2): the cart subsystem is unactuated (b1 = 0)."""
        x1, x3, x4 = x[..., 0], x[..., 2], x[..., 3]
        s, c = np.sin(x3), np.cos(x3)
        den = 1.0 - self.eps * self.eps * c * c
        f1 = -x1 + self.eps * s
        f2 = self.eps * c * (x1 - self.eps * (1.0 + x4 * x4) * s) / den
        return f1, np.zeros_like(f1), f2, 1.0 / den

    def derivative(self, x, u, d=(0.0, 0.0)) -> np.ndarray:
        """x-dot for torque u and disturbance force F_d = d[0] on the cart."""
        x = np.asarray(x, dtype=float)
        f_d = d[0]
        f1, _, f2, b2 = self.affine(x)
        c = np.cos(x[..., 2])
        out = np.empty_like(x)
        out[..., 0] = x[..., 1]
        out[..., 1] = f1 + f_d
        out[..., 2] = x[..., 3]
        out[..., 3] = f2 + b2 * (u - self.eps * c * f_d)
        return out

    def energy(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        x1, x2, x3, x4 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        c = np.cos(x3)
        return 0.5 * (x2 * x2 + (1.0 - self.eps ** 2 * c * c) * x4 * x4
                      + (x1 - self.eps * np.sin(x3)) ** 2)

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        e = self.eps
        den = 1.0 - e * e
        a = np.array([[0.0, 1.0, 0.0, 0.0],
                      [-1.0, 0.0, e, 0.0],
                      [0.0, 0.0, 0.0, 1.0],
                      [e / den, 0.0, -e * e / den, 0.0]])
        b = np.array([0.0, 0.0, 0.0, 1.0 / den])
        return a, b


Plant = CartPole | Tora
