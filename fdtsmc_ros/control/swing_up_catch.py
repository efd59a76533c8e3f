"""Would a catch started now keep the cart on the track? A short forward simulation decides.

The fixed catch window (core.swing_up_modes: cart slower than ``catch_cart_rate``, not more
than ``catch_cart`` out on the lean side) refuses many passes over the top that the catch law
could have stopped in time, and accepts some it could not: on the family most never-caught
rigs went over the top with the cart at 0.5-1 m/s, and the lost catches ran the cart past the
track. The region of attraction under a saturated effort and a short track is not a box, so
instead each pass near upright is judged by running the law's nominal model (the plant of the
params file, with the cart friction the swing-up compensates) under the catch law itself, at
the control period with the effort held over a period and one period of dead time, for up to
``horizon`` seconds. The catch is taken if the predicted pole stays inside ``release_angle``,
the predicted cart inside ``track``, and the pole is back near upright at rest by the end.
Deterministic, no ROS: the same state gives the same verdict in the node and in a replay.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
import math

from fdtsmc_ros.control.swing_up import FRICTION_VELOCITY, friction_compensation
from fdtsmc_ros.model.plants import CartPole

SETTLED_ANGLE = 0.03  # rad: the predicted pole counts as caught inside this ...
SETTLED_RATE = 0.3  # rad/s: ... this slow ...
SETTLED_CART_RATE = 0.1  # m/s: ... with the cart this slow


class CatchPredictor:
    """``keeps(x) -> bool``; ``peak`` and ``why`` describe the last prediction (for the log)."""

    def __init__(
        self,
        plant: CartPole,
        gain: Iterable[float],
        u_max: float,
        period: float,
        horizon: float,
        track: float,
        release_angle: float,
        rate_tau: float = 0.0,
        coulomb: float = 0.0,
        viscous: float = 0.0,
    ) -> None:
        # The cart's friction as the catch law believes it (its compensation), on the plant and
        # in the law: they cancel while the effort has room, and the friction is felt in full
        # when the law saturates, which a frictionless prediction missed (a catch predicted to
        # stay inside 0.25 m ran to 0.35 m on a 2.7 N s/m rig). Its tanh has the compensation's
        # width, which also keeps RK4 at the control period stable.
        self.plant = replace(
            plant.nominal(),
            cart_coulomb=float(coulomb),
            cart_viscous=float(viscous),
            coulomb_velocity=FRICTION_VELOCITY,
        )
        self.k = tuple(float(v) for v in gain)
        self.u_max, self.period = float(u_max), float(period)
        self.steps = max(1, int(round(horizon / period)))
        self.track, self.release = float(track), float(release_angle)
        # The catch law sees rates through the swing-up's low-pass: so does the prediction.
        self.rate_gain = period / (rate_tau + period)
        self.peak = 0.0
        self.why = ''

    def set_friction(self, coulomb: float, viscous: float) -> None:
        """The catch law's compensation changed (the on-line estimate): the model follows."""
        if (coulomb, viscous) != (self.plant.cart_coulomb, self.plant.cart_viscous):
            self.plant = replace(self.plant, cart_coulomb=coulomb, cart_viscous=viscous)

    def keeps(self, x: Sequence[float], u_last: float = 0.0) -> bool:
        """Run the catch law on the nominal model from x (u_last acts for the first period)."""
        k0, k1, k2, k3 = self.k
        u_max, h, track, release = self.u_max, self.period, self.track, self.release
        rates = self.plant.rates
        x1, x2, x3, x4 = (float(v) for v in x)
        r2, r4, g = x2, x4, self.rate_gain
        u_applied = u_last
        peak = abs(x3)
        fc, bc = self.plant.cart_coulomb, self.plant.cart_viscous
        for _ in range(self.steps):
            u = -(k0 * x1 + k1 * r2 + k2 * x3 + k3 * r4) + friction_compensation(fc, bc, r4)
            u = u_max if u > u_max else (-u_max if u < -u_max else u)
            uu = u_applied
            u_applied = u
            # One RK4 step with the effort held (the control period's zero-order hold).
            a1, a2, a3, a4 = rates(x1, x2, x3, x4, uu)
            hh = 0.5 * h
            b1, b2, b3, b4 = rates(x1 + hh * a1, x2 + hh * a2, x3 + hh * a3, x4 + hh * a4, uu)
            c1, c2, c3, c4 = rates(x1 + hh * b1, x2 + hh * b2, x3 + hh * b3, x4 + hh * b4, uu)
            d1, d2, d3, d4 = rates(x1 + h * c1, x2 + h * c2, x3 + h * c3, x4 + h * c4, uu)
            s = h / 6.0
            dx1 = s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            dx3 = s * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
            x1 += dx1
            x2 += s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
            x3 += dx3
            x4 += s * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
            r2 += (dx1 / h - r2) * g
            r4 += (dx3 / h - r4) * g
            if abs(x3) > peak:
                peak = abs(x3)
            if peak > track:
                self.peak, self.why = peak, f'the cart would run to {peak:.3f} m'
                return False
            if abs(x1) > release or not math.isfinite(x1):
                self.peak, self.why = peak, 'the pole would fall'
                return False
            if (
                abs(x1) < SETTLED_ANGLE
                and abs(x2) < SETTLED_RATE
                and abs(x4) < SETTLED_CART_RATE
                and abs(x3) < 0.5 * track
            ):
                break  # at rest upright near the middle: the rest is the slow return
        self.peak = peak
        if abs(x1) < SETTLED_ANGLE and abs(x2) < SETTLED_RATE and abs(x4) < SETTLED_CART_RATE:
            self.why = f'caught with the cart at most {peak:.3f} m out'
            return True
        self.why = 'not at rest within the horizon'
        return False
