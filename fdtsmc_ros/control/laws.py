"""Control laws: the decoupled sliding-mode family (FDTSMC12/13, NDTSMC, DSMC) and LQR.

All decoupled laws share one structure (Lo and Kuo 1998; paper Section 3): a secondary
surface sigma_s = v_s + S_s(p_s) sets the intermediate target z = z_max sat(sigma_s / phi_z),
and the control makes the main surface sigma_m = v_m + S_m(p_m - z) slide:

    u = -[f + S_m'(e)(v_m - z') + k1 sigma_m + k2 sig^rho(sigma_m)] / b - K sat(sigma_m b / phi1)

with e = p_m - z and each surface S(e) = c1 sig^p1(e) + c2 sig^p2(e). The laws differ only in
the surface shapes (eqs. 22, 27, 34, 35; s3 on both for NDTSMC; linear for DSMC). Cart-pole:
main = pole (x1, x2), secondary = cart. TORA: main = rotor (x3, x4), secondary = cart.

The per-step code is one closure built for either ``math`` scalars (the fast path a node
runs, a few microseconds in CPython) or numpy arrays (many rollouts at once).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
import math
from types import SimpleNamespace
from typing import cast

import numpy as np

from fdtsmc_ros.control.gains import Gains, validate
from fdtsmc_ros.model.numeric import Real, Real4
from fdtsmc_ros.model.plants import CartPole, Plant

B_MIN = 1e-6  # |b| floor: b1 ~ cos x1 vanishes with the pole horizontal


@dataclass(frozen=True)
class Surface:
    """S(e) = c1 sig^p1(e) + c2 sig^p2(e), p >= 1, so S'(e) never blows up."""

    c1: float
    p1: float
    c2: float = 0.0
    p2: float = 1.0


def surfaces(system: str, law: str, g: Gains) -> tuple[Surface, Surface]:
    """(secondary, main) surfaces of a law, as the paper defines them."""
    if system == 'cartpole':  # the cart (x3, x4) is the secondary subsystem, the pole main
        table = _law_surfaces(
            (g.lambda3, g.gamma3, g.lambda4), (g.lambda1, g.gamma1, g.lambda2, g.gamma2)
        )
    else:  # TORA: the cart (x1, x2) is secondary, the rotor main
        table = _law_surfaces(
            (g.lambda1, g.gamma1, g.lambda2), (g.lambda3, g.gamma3, g.lambda4, g.gamma4)
        )
    return table[law]


def _law_surfaces(
    sec: tuple[float, float, float], main: tuple[float, float, float, float]
) -> dict[str, tuple[Surface, Surface]]:
    """Each law's (secondary, main) surfaces from the two subsystems' (lambda, gamma) gains.

    The paper builds the laws alike on both systems; only which subsystem is the secondary one
    differs, so one table serves both.
    """
    c_s, p_s, lin_s = sec
    c_m, p_m, lin_m, pow_m = main
    return {
        'FDTSMC12': (Surface(c_s, p_s, lin_s, 1.0), Surface(c_m, p_m, lin_m, pow_m)),
        'FDTSMC13': (Surface(c_s, p_s), Surface(c_m, p_m, lin_m, pow_m)),
        'NDTSMC': (Surface(c_s, p_s), Surface(c_m, p_m)),
        'DSMC': (Surface(c_s, 1.0), Surface(c_m, 1.0)),
    }


def _sat_scalar(v: float) -> float:
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


def _sat_array(v: Real) -> Real:
    return np.clip(v, -1.0, 1.0)


def _clamp_scalar(v: float, m: float) -> float:
    return m if v > m else (-m if v < -m else v)


def _clamp_array(v: Real, m: Real) -> Real:
    return np.clip(v, -m, m)


MATH_OPS = SimpleNamespace(
    copysign=math.copysign,
    sat=_sat_scalar,
    sin=math.sin,
    cos=math.cos,
    absolute=abs,
    bfloor=lambda b: b if abs(b) > B_MIN else math.copysign(B_MIN, b),
    clamp=_clamp_scalar,
)
NUMPY_OPS = SimpleNamespace(
    copysign=np.copysign,
    sat=_sat_array,
    sin=np.sin,
    cos=np.cos,
    absolute=np.abs,
    bfloor=lambda b: np.where(np.abs(b) > B_MIN, b, np.copysign(B_MIN, b)),
    clamp=_clamp_array,
)
# Every Gains field that is a float: what stack_gains turns into arrays (N,).
_FLOAT_FIELDS = tuple(
    f.name for f in dataclass_fields(Gains) if f.name not in ('use_zdot', 'lqr_q')
)


def stack_gains(gains: Sequence[Gains]) -> Gains:
    """One Gains whose float fields are arrays of shape (N,): what make_core broadcasts over."""
    zdot = {g.use_zdot for g in gains}
    if len(zdot) != 1:
        raise ValueError('a batch must share use_zdot')
    values = {
        name: np.array([getattr(g, name) for g in gains], dtype=float) for name in _FLOAT_FIELDS
    }
    return Gains(use_zdot=zdot.pop(), **values)  # type: ignore[arg-type]  # arrays broadcast


def system_of(plant: Plant) -> str:
    return 'cartpole' if isinstance(plant, CartPole) else 'tora'


# core(x1, x2, x3, x4, z_prev, dt) -> (u, sigma1, sigma2, z), floats or arrays alike.
Core = Callable[[Real, Real, Real, Real, Real, float], Real4]


def make_core(ops: SimpleNamespace, plant: Plant, law: str, g: Gains) -> Core:
    """Build core(x1, x2, x3, x4, z_prev, dt) -> (u, sigma1, sigma2, z) for one law."""
    system = system_of(plant)
    sec, main = surfaces(system, law, g)
    copysign, sat, absolute, bfloor = ops.copysign, ops.sat, ops.absolute, ops.bfloor
    sin, cos = ops.sin, ops.cos
    terms = plant.terms
    sa1, sp1, sa2, sp2 = sec.c1, sec.p1, sec.c2, sec.p2
    ma1, mp1, ma2, mp2 = main.c1, main.p1, main.c2, main.p2
    md1, md2 = ma1 * mp1, ma2 * mp2
    mq1, mq2 = mp1 - 1.0, mp2 - 1.0
    k1, k2, rho, big_k = g.k1, g.k2, g.rho, g.K
    inv_phi1, inv_phiz, z_max = 1.0 / g.phi1, 1.0 / g.phi_z, g.z_max
    use_zdot = g.use_zdot
    u_max = g.u_max
    cartpole = system == 'cartpole'

    def core(x1: Real, x2: Real, x3: Real, x4: Real, z_prev: Real, dt: float) -> Real4:
        if cartpole:
            ps, vs, pm, vm = x3, x4, x1, x2
        else:
            ps, vs, pm, vm = x1, x2, x3, x4
        aps = absolute(ps)
        sigma_s = vs + sa1 * copysign(aps**sp1, ps) + sa2 * copysign(aps**sp2, ps)
        z = z_max * sat(sigma_s * inv_phiz)
        zdot = (z - z_prev) / dt if use_zdot else 0.0
        e = pm - z
        ae = absolute(e)
        sigma_m = vm + ma1 * copysign(ae**mp1, e) + ma2 * copysign(ae**mp2, e)
        slope = md1 * ae**mq1 + md2 * ae**mq2
        f1, b1, f2, b2 = terms(x1, x2, x3, x4, sin, cos)
        f, b = (f1, b1) if cartpole else (f2, b2)
        b = bfloor(b)
        reach = k1 * sigma_m + k2 * copysign(absolute(sigma_m) ** rho, sigma_m)
        u = -(f + slope * (vm - zdot) + reach) / b - big_k * sat(sigma_m * b * inv_phi1)
        u = u_max * sat(u / u_max)
        if cartpole:
            return u, sigma_m, sigma_s, z
        return u, sigma_s, sigma_m, z

    return core


class DecoupledSMC:
    """One decoupled sliding-mode law with its z history: ``step(x, dt) -> (u, diagnostics)``."""

    def __init__(
        self, plant: Plant, law: str, gains: Gains, ops: SimpleNamespace = MATH_OPS
    ) -> None:
        if ops is MATH_OPS:  # a stack's gains are arrays of sets each already validated
            validate(system_of(plant), law, gains)
        self.plant, self.law, self.gains = plant, law, gains
        self._core = make_core(ops, plant, law, gains)
        self._z: Real | None = None

    @classmethod
    def stacked(cls, laws: Sequence[DecoupledSMC]) -> DecoupledSMC:
        """One law over N rollouts (same law and nominal plant, gains per rollout)."""
        first = laws[0]
        if any((w.law, w.plant) != (first.law, first.plant) for w in laws):
            raise ValueError('a stack of laws shares the law and the nominal plant')
        return cls(first.plant, first.law, stack_gains([w.gains for w in laws]), NUMPY_OPS)

    def reset(self) -> None:
        self._z = None

    def step(self, x: Sequence[Real], dt: float) -> tuple[Real, dict[str, Real]]:
        x1, x2, x3, x4 = x
        z_prev = self._z
        if z_prev is None:  # first step: no history, so z' = 0 (for every rollout of a stack)
            self._z = 0.0
            u, s1, s2, z = self._core(x1, x2, x3, x4, 0.0, dt)
            if self.gains.use_zdot:
                u, s1, s2, z = self._core(x1, x2, x3, x4, z, dt)
        else:
            u, s1, s2, z = self._core(x1, x2, x3, x4, z_prev, dt)
        self._z = z
        return u, {'sigma1': s1, 'sigma2': s2, 'z': z}


def lqr_gain(a: np.ndarray, b: np.ndarray, q: Sequence[float], r: float) -> np.ndarray:
    """Continuous-time LQR gain from the stable invariant subspace of the Hamiltonian."""
    b = b.reshape(-1, 1)
    qm = np.diag(np.asarray(q, dtype=float))
    n = a.shape[0]
    ham = np.block([[a, -(b @ b.T) / r], [-qm, -a.T]])
    w, v = np.linalg.eig(ham)
    stable = v[:, w.real < 0]
    if stable.shape[1] != n:
        raise ValueError('LQR: the Hamiltonian has no n-dimensional stable subspace')
    p = np.real(stable[n:] @ np.linalg.inv(stable[:n]))
    gain: np.ndarray = (b.T @ p / r).reshape(-1)
    return gain


class LQR:
    """u = -K x about the upright equilibrium, saturated; sigma and z reported as 0."""

    def __init__(self, plant: Plant, gains: Gains) -> None:
        validate(system_of(plant), 'LQR', gains)
        self.plant, self.law, self.gains = plant, 'LQR', gains
        a, b = plant.linearization()
        self.k = lqr_gain(a, b, gains.lqr_q, gains.lqr_r)
        self._k: tuple[Real, Real, Real, Real] = tuple(float(v) for v in self.k)  # type: ignore[assignment]
        self._u_max: Real = gains.u_max
        self._clamp = _clamp_scalar

    @classmethod
    def stacked(cls, laws: Sequence[LQR]) -> LQR:
        """One LQR over N rollouts: its gain vector and u_max arrays (N,)."""
        out = object.__new__(cls)
        out.plant, out.law, out.gains = laws[0].plant, 'LQR', laws[0].gains
        out.k = np.array([w.k for w in laws])
        out._k = tuple(out.k[:, j].copy() for j in range(4))
        out._u_max = np.array([w.gains.u_max for w in laws])
        out._clamp = _clamp_array
        return out

    def reset(self) -> None:
        pass

    def step(self, x: Sequence[Real], dt: float) -> tuple[Real, dict[str, Real]]:
        k0, k1, k2, k3 = self._k
        u = self._clamp(-(k0 * x[0] + k1 * x[1] + k2 * x[2] + k3 * x[3]), self._u_max)
        return u, {'sigma1': 0.0, 'sigma2': 0.0, 'z': 0.0}


Law = DecoupledSMC | LQR


def stack_laws(laws: Sequence[Law]) -> Law:
    """One law object stepping N rollouts at once: the same step code on arrays (N,)."""
    if all(isinstance(w, LQR) for w in laws):
        return LQR.stacked(cast(Sequence[LQR], laws))
    if all(isinstance(w, DecoupledSMC) for w in laws):
        return DecoupledSMC.stacked(cast(Sequence[DecoupledSMC], laws))
    raise ValueError('a stack of laws shares the law')


def make_law(plant: Plant, law: str, gains: Gains) -> Law:
    """The one constructor nodes, simulations and benchmarks use."""
    if law == 'LQR':
        return LQR(plant, gains)
    return DecoupledSMC(plant, law, gains)
