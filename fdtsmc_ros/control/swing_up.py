"""Energy-based swing-up of the cart-pole (Astrom and Furuta 2000), the cart kept on a short track.

The pole's own energy, in units of m_p g L and zero upright at rest,

    e = x2^2 / (2 w0^2) + cos x1 - 1,   w0^2 = 3 g / (4 L)

(a uniform pole: pivot inertia 4/3 m_p L^2)

changes only through the cart's acceleration a (and friction at the pivot): in joules,
dE/dt = m_p L a x2 cos x1 (x1 from upright, signed so that b1 > 0). So pushing the cart
with a = k_E g (e_ref - e) sgn(x2 cos x1) drives e to e_ref from either side: from hanging
(e = -2) it pumps, and a pole that comes round too fast is slowed. The pumping term is
limited to ``accel``; a spring-damper ``-k_x x3 - k_v x4`` pulls the cart back to the middle
between pushes. Over both sits a brake envelope: if the cart, decelerating at ``brake_accel``
after ``brake_delay`` of dead time, would stop beyond ``track_limit``, the full effort brakes
it, so the cart stops inside the swing-up track whatever the pumping asks. The acceleration
becomes a force through the law's nominal model (the cart row of the plant inverted), and
the force is saturated at u_max.

``PoleUnwrap`` keeps the pole angle continuous across the hanging position: the bridge and
the sim publish it wrapped to [-pi, pi), and a first difference across the wrap would read a
2 pi jump as a rate of 2 pi / dt.
"""

from __future__ import annotations

from collections.abc import Sequence
import math

from fdtsmc_ros.control.swing_up_params import SwingUpConfig
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.rules import POSITIVE

HANGING = math.pi
ADAPT_RATE = 1.0  # rad/s: a pole slower than this is at an apex (count noise below)
REST_RATE = 1e-3  # rad/s: a pole slower than this is at rest (one count in 12 s)
FRICTION_VELOCITY = 0.05  # m/s: tanh width of the Coulomb compensation (counts flicker below)


def friction_compensation(coulomb: float, viscous: float, x4: float) -> float:
    """The swing-up's friction compensation at cart rate x4 (N).

    The swing-up and the catch law add it; the catch prediction (core.swing_up_catch) adds
    it in its law and runs the same friction on its model.
    """
    return coulomb * math.tanh(x4 / FRICTION_VELOCITY) + viscous * x4


def pole_energy(plant: CartPole, x1: float, x2: float) -> float:
    """Pole energy relative to upright at rest, in units of m_p g L (hanging at rest: -2)."""
    w0sq = 3.0 * plant.g / (4.0 * plant.L)
    return x2 * x2 / (2.0 * w0sq) + math.cos(x1) - 1.0


class EnergySwingUp:
    """``step(x, dt) -> (u, diag)`` like a law in core.laws; its one state is the energy boost."""

    def __init__(self, plant: CartPole, config: SwingUpConfig, u_max: float) -> None:
        if not isinstance(plant, CartPole):
            raise TypeError('swing-up is defined for the cart-pole only')
        self.plant, self.config = plant, config
        self.u_max = POSITIVE.check('u_max', u_max)
        self._w0sq = 3.0 * plant.g / (4.0 * plant.L)
        m_p, L, g = plant.m_p, plant.L, plant.g
        self._model = (4.0 * plant.m_t, 3.0 * m_p, 3.0 * m_p * g, 4.0 * m_p * L)
        # The compensation in use: the fixed swing_up_friction_*, or the on-line estimate
        # (core.swing_up_friction) the core writes here; reset() keeps it (same rig).
        self.coulomb, self.viscous = config.friction_coulomb, config.friction_viscous
        self.reset()

    def reset(self) -> None:
        self.boost = 0.0
        self._x1: float | None = None
        self._moving = 0.0  # sign of the pole rate since it last exceeded ADAPT_RATE

    def adapt(self, x1: float, x2: float) -> None:
        """Move the target after an apex short of the catch window or a pass too fast for it.

        Friction and model error take energy each swing that a fixed target cannot know; the
        pole energy itself swings within a pass (the cart's reaction), so the test is made at
        the two moments that matter: the apex of a swing in the upper half, and the pass
        over the top.
        """
        c = self.config
        prev, self._x1 = self._x1, x1
        if not c.energy_adapt or prev is None:
            return
        b = self.boost
        if x2 * self._moving < 0.0 and abs(x1) < 0.5 * math.pi:
            # The rate reversed in the upper half: an apex, short if outside the window.
            self._moving = 0.0
            if abs(x1) > c.catch_angle:
                b += c.energy_adapt * (math.cos(c.catch_angle) - math.cos(x1))
        if abs(x2) > ADAPT_RATE:
            self._moving = 1.0 if x2 > 0.0 else -1.0
        if prev * x1 < 0.0 and abs(x1) < 0.5 and abs(x2) > c.catch_rate:
            # Over the top, too fast to catch.
            b -= c.energy_adapt * (x2 * x2 - c.catch_rate**2) / (2.0 * self._w0sq)
        lim = c.energy_boost
        self.boost = lim if b > lim else (-lim if b < -lim else b)

    def target(self) -> float:
        """Energy to pump to: the set target plus the adaptation."""
        return self.config.energy_target + self.boost

    def energy(self, x1: float, x2: float) -> float:
        return x2 * x2 / (2.0 * self._w0sq) + math.cos(x1) - 1.0

    def pump_direction(self, x1: float, x2: float) -> float:
        """sat(x2 cos x1 / band); +1 when the pole is at rest (the first push).

        At rest means slower than REST_RATE, not exactly 0: the rates of a pole that hangs
        still after a count's flicker are the low-pass's tail (1e-10 rad/s after 0.5 s), or
        on the wrap of the published angle (+-pi) the unwrap's rounding (1e-14), and sat()
        of that is no push at all (a family rig that never started).
        """
        v = x2 * math.cos(x1)
        if abs(v) < REST_RATE:
            return 1.0
        s = v / self.config.sign_band
        return 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)

    def braking(self, x3: float, x4: float) -> bool:
        """Would the cart, braked now, stop beyond the swing-up track? Then brake fully."""
        c = self.config
        stop = x3 + x4 * c.brake_delay + x4 * abs(x4) / (2.0 * c.brake_accel)
        return abs(stop) >= c.track_limit and stop * x4 > 0.0

    def accel(self, x: Sequence[float], dt: float = 0.0) -> tuple[float, float, bool]:
        """(cart acceleration asked for, pole energy e, braking?); dt > 0 runs the adaptation."""
        x1, x2, x3, x4 = x
        c = self.config
        e = self.energy(x1, x2)
        if dt > 0.0:
            self.adapt(x1, x2)
        e_ref = self.target()
        if self.braking(x3, x4):
            return -math.copysign(math.inf, x4), e, True
        pump = c.energy_gain * self.plant.g * (e_ref - e) * self.pump_direction(x1, x2)
        pump = c.accel if pump > c.accel else (-c.accel if pump < -c.accel else pump)
        return pump - c.cart_gain * x3 - c.cart_damping * x4, e, False

    def force_for_accel(self, x: Sequence[float], a: float) -> float:
        """Force giving cart acceleration a under the nominal model (x4' row inverted)."""
        x1, x2 = x[0], x[1]
        m4, m3, e, f = self._model
        s, co = math.sin(x1), math.cos(x1)
        return (a * (m4 - m3 * co * co) - s * (e * co - f * x2 * x2)) / 4.0

    def friction(self, x4: float) -> float:
        """The friction force the cart must overcome at rate x4 (FRICTION_VELOCITY's tanh)."""
        return friction_compensation(self.coulomb, self.viscous, x4)

    def step(self, x: Sequence[float], dt: float) -> tuple[float, dict[str, float]]:
        a, e, brake = self.accel(x, dt)
        u_max = self.u_max
        if math.isinf(a):
            u = math.copysign(u_max, a)
        else:
            u = self.force_for_accel(x, a) + self.friction(x[3])
            u = u_max if u > u_max else (-u_max if u < -u_max else u)
            if u != u:
                u = 0.0
        return u, {
            'sigma1': 0.0,
            'sigma2': 0.0,
            'z': 0.0,
            'energy': e,
            'boost': self.boost,
            'brake': 1.0 if brake else 0.0,
        }


class PoleUnwrap:
    """Continuous pole angle from wrapped samples: each step taken as the shorter way round.

    Correct while the pole turns less than half a turn between samples (pi rad in a 2 ms
    sample period is 1570 rad/s, far beyond any swing).
    """

    def __init__(self) -> None:
        self._wrapped: float | None = None
        self.angle = 0.0

    def reset(self) -> None:
        self._wrapped = None

    def update(self, p1: float) -> float:
        if self._wrapped is None:
            self.angle = p1
        else:
            self.angle += wrap_angle(p1 - self._wrapped)
        self._wrapped = p1
        return self.angle


def wrapped(x: Sequence[float]) -> tuple[float, float, float, float]:
    """The state with x1 wrapped to [-pi, pi): what the balancing law and the modes take."""
    return (wrap_angle(x[0]), x[1], x[2], x[3])


def from_hanging(x1: float) -> float:
    """Angle from straight down, in [-pi, pi)."""
    return wrap_angle(x1 - math.pi)
