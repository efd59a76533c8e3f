"""ControlCore with swing-up: the measure/act path the node gets once swing-up is integrated.

A composition, so that ControlCore itself stays as its owner has it: ``measure`` keeps the
pole angle continuous across hanging before ControlCore's estimator (or observer) sees it
and hands back the state with the angle wrapped again; ``act`` asks the mode logic which law
acts. The swing-up and the modes read their own rates (``swing_state``: first differences
of the same counts through a low-pass of ``rate_tau``), because the balancing law's
estimator is tuned for a pole near upright: the observer's constant gain is the upright
Kalman gain and misreads a swinging pole by 2 rad/s, and the rig's old low-pass lags 83 ms.
docs/swing_up.md, "Integration", says how these lines move into ControlCore.act and
Supervisor.update; until then the study and the tests run exactly this.

``engaged`` is the supervisor's verdict on everything but the pole angle (fresh sensing, cart
inside the track limit), ``armed`` the operator's and the bridge's: effort is zero unless
both hold. The balancing law starts fresh at every catch (ControlCore resets it whenever it
is not engaged).
"""
from __future__ import annotations

import math
from typing import Sequence

from fdtsmc_ros.core.control_core import ZERO_DIAG, ControlCore
from fdtsmc_ros.core.encoder import wrap_angle
from fdtsmc_ros.core.estimators import VelocityEstimator
from fdtsmc_ros.core.gains import Gains
from fdtsmc_ros.core.laws import LQR
from fdtsmc_ros.core.plants import CartPole
from fdtsmc_ros.core.swing_up import EnergySwingUp, PoleUnwrap, wrapped
from fdtsmc_ros.core.swing_up_modes import BALANCE, CATCH, SWING_UP, SwingUpModes
from fdtsmc_ros.core.swing_up_params import SwingUpConfig


def catch_law(plant: CartPole, config: SwingUpConfig, u_max: float) -> LQR:
    """LQR about upright on the law's nominal model: wide basin, sees the cart (see module)."""
    return LQR(plant, Gains(lqr_q=config.catch_q, lqr_r=config.catch_r, u_max=u_max))


class SwingUpCore:
    def __init__(self, core: ControlCore, config: SwingUpConfig) -> None:
        c = core.config
        if c.system != 'cartpole':
            raise ValueError('swing-up is defined for the cart-pole only')
        self.core = core
        self.config = config
        self.swing = EnergySwingUp(c.plant, config, c.gains.u_max)
        self.catcher = catch_law(c.plant, config, c.gains.u_max)
        self.modes = SwingUpModes(config)
        self._unwrap = PoleUnwrap()
        self._rates = self._estimators(config)
        self._stamp: float | None = None
        self.state = core.state
        self.swing_state = core.state

    @staticmethod
    def _estimators(config: SwingUpConfig) -> tuple[VelocityEstimator, VelocityEstimator]:
        kind = 'lowpass' if config.rate_tau > 0.0 else 'first_difference'
        return (VelocityEstimator(kind, config.rate_tau), VelocityEstimator(kind, config.rate_tau))

    def reconfigure(self, config: SwingUpConfig) -> None:
        c = self.core.config
        self.config = config
        self.swing = EnergySwingUp(c.plant, config, c.gains.u_max)
        self.catcher = catch_law(c.plant, config, c.gains.u_max)
        self.modes.reconfigure(config)
        rates = self._estimators(config)
        for new, old in zip(rates, self._rates):
            new._prev, new._v = old._prev, old._v
        self._rates = rates

    @property
    def mode(self) -> str:
        return self.modes.mode

    def measure(self, stamp: float, p1: float, p3: float) -> tuple[float, float, float, float]:
        """ControlCore.measure on the continuous angle; the state's angle wrapped to [-pi, pi)."""
        u = self._unwrap
        if math.isfinite(p1) and abs(p1) < 1e9:
            prev = (u._wrapped, u.angle)
            cont = u.update(p1)
        else:
            prev, cont = None, p1
        state = self.core.measure(stamp, cont, p3)
        if prev is not None and not self.core.fresh:   # not taken: forget it
            u._wrapped, u.angle = prev
        if self.core.fresh:
            dt = 0.0 if self._stamp is None else stamp - self._stamp
            self._stamp = stamp
            r1, r3 = self._rates
            self.swing_state = (wrap_angle(state[0]), r1.update(state[0], dt), state[2],
                                r3.update(state[2], dt))
        self.state = wrapped(state)
        return self.state

    def act(self, now: float, x: Sequence[float], engaged: bool, armed: bool = True
            ) -> tuple[float, dict[str, float]]:
        """Effort for this period and the law's diagnostics.

        x (measure's state) feeds the balancing law; swing_state the modes, the swing-up and
        the catch.
        """
        xs = self.swing_state
        mode = self.modes.update(now, xs, engaged and armed)
        if mode == BALANCE:
            return self.core.act(x, True)
        self.core.act(x, False)             # the law stays reset, ready for the hand-over
        dt = 1.0 / self.core.config.rate_hz
        if mode == CATCH:
            u, diag = self.catcher.step(xs, dt)
        elif mode == SWING_UP:
            if self.modes.changed:
                self.swing.reset()
            u, diag = self.swing.step(xs, dt)
        else:
            return 0.0, ZERO_DIAG
        if hasattr(self.core, '_u'):
            # The observer predicts with the effort last applied; ControlCore.act records it
            # only for its own law, so the swing-up's effort is recorded here (docs/swing_up.md).
            self.core._u = u
        return u, diag
