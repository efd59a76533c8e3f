"""On-line estimate of the cart's friction while the swing-up pumps (``swing_up_friction_adapt``).

The swing-up's fixed compensation (``swing_up_friction_coulomb``, ``_viscous``) is one value
for a family whose carts span 0-1.5 N and 0-3 N s/m: too little and the pole never gets
over the top, too much and the cart is over-driven against the brake envelope. While the
swing-up pumps, the cart moves fast both ways, so its friction is observable from the cart
row of the law's nominal model:

    x4' = a_nom(x, u) - (4 / den(x1)) F(x4),   F = C tanh(x4 / w) + B x4

(``CartPole.rates``: friction subtracts from the force). The measured acceleration is not
differentiated from counts directly (one count a period is 6 m/s^2 at 200 Hz): both sides go
through the same first-order filter 1 / (tau s + 1), which turns the measured side into the
derivative of the filtered rate (a state-variable filter), so the regression

    y = m (L[a_nom] - d/dt L[v]) = C m L[(4/den) tanh(v/w)] + B m L[(4/den) v]

holds sample by sample (m the cart row's mass at hanging, to put y in newtons). C and B
follow a normalised gradient at ``rate`` (1/s) and are clipped to [0, C_max] x [0, B_max].
Pure and deterministic: a replay with the same samples reproduces the estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
import math

from fdtsmc_ros.model.plants import CartPole

FILTER_TAU = 0.05  # s: the regression's filter (a few counts of rate noise averaged)
ESTIMATE_VELOCITY = 0.01  # m/s: tanh width of the regressor (the plant's friction is ~sign)
VISCOUS_SCALE = 0.5  # m/s: the cart rates of a swing, so C and B close at similar rates
MAX_GAP = 0.05  # s: a longer spacing (a stall) restarts the filters: no regression over it


class FrictionEstimator:
    """``update(x, u, dt)`` a sample while the swing-up or catch acts; ``coulomb``, ``viscous``.

    ``x`` is the swing-up's state (x1 from upright, its own rates, x3 in whole counts), ``u``
    the force applied over the interval that ended at this sample.
    """

    def __init__(
        self,
        plant: CartPole,
        rate: float,
        coulomb: float,
        viscous: float,
        coulomb_max: float,
        viscous_max: float,
    ) -> None:
        self.model = plant.nominal()
        self.rate = float(rate)
        self.c_max, self.b_max = float(coulomb_max), float(viscous_max)
        self.coulomb = min(max(float(coulomb), 0.0), self.c_max)
        self.viscous = min(max(float(viscous), 0.0), self.b_max)
        self.samples = 0  # regression steps taken (for the log)
        # cart row's force-to-acceleration gain at hanging: 4 / den(pi) = 1 / (m_t - 3 m_p / 4)
        self._m = plant.m_c + 0.25 * plant.m_p
        self.restart()

    def restart(self) -> None:
        """Forget the filters (a gap, a fresh start); the estimate is kept."""
        self._x3: float | None = None
        self._vf = self._gf = self._p1 = self._p2 = 0.0
        self._warm = 0.0  # s of filtered history since the restart

    def update(self, x: Sequence[float], u: float, dt: float) -> None:
        x1, x2, x3 = float(x[0]), float(x[1]), float(x[2])
        if not (math.isfinite(x3) and math.isfinite(u) and math.isfinite(x1)):
            self.restart()
            return
        prev, self._x3 = self._x3, x3
        if prev is None or not (0.0 < dt <= MAX_GAP):
            self._x3 = x3
            self._warm = 0.0
            if prev is None or dt > MAX_GAP:
                self._vf = self._gf = self._p1 = self._p2 = 0.0
            return
        v = (x3 - prev) / dt  # the interval's mean rate
        m = self._m
        c = math.cos(x1)
        k = 4.0 / (4.0 * self.model.m_t - 3.0 * self.model.m_p * c * c)  # 4 / den
        g = self.model.rates(x1, x2, x3, v, u)[3]  # a_nom: no friction
        al = dt / (FILTER_TAU + dt)
        vf0 = self._vf
        self._vf += al * (v - self._vf)
        self._gf += al * (g - self._gf)
        self._p1 += al * (m * k * math.tanh(v / ESTIMATE_VELOCITY) - self._p1)
        self._p2 += al * (m * k * v / VISCOUS_SCALE - self._p2)
        self._warm += dt
        if self._warm < 3.0 * FILTER_TAU or self.rate <= 0.0:
            return  # the filters still hold the restart's zeros
        y = m * (self._gf - (self._vf - vf0) / dt)
        p1, p2 = self._p1, self._p2
        b = self.viscous * VISCOUS_SCALE
        e = y - self.coulomb * p1 - b * p2
        gain = self.rate * dt / (1.0 + p1 * p1 + p2 * p2)
        c_new = self.coulomb + gain * p1 * e
        b_new = (b + gain * p2 * e) / VISCOUS_SCALE
        if math.isfinite(c_new) and math.isfinite(b_new):
            self.coulomb = min(max(c_new, 0.0), self.c_max)
            self.viscous = min(max(b_new, 0.0), self.b_max)
            self.samples += 1
