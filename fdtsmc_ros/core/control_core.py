"""The controller's per-tick computation, without ROS: measure, then act.

The node calls it every period; ``fdtsmc bag replay-controller`` calls the same code over a
recorded sensor stream, which is why a replay with the same parameters reproduces the
recorded effort bit for bit. The rig remedies (docs/rig_robustness.md) live here too, each
off by default: the state observer (``estimator: observer``), friction compensation
(``friction_coulomb``, ``friction_viscous``) and integral action on the cart
(``cart_integral``).
"""
from __future__ import annotations

import math

from fdtsmc_ros.core.config import ControllerConfig
from fdtsmc_ros.core.integrate import saturate

ZERO_DIAG = {'sigma1': 0.0, 'sigma2': 0.0, 'z': 0.0}
# Anti-windup: the cart integral never shifts the law's cart position by more than this (m).
INTEGRAL_LIMIT = 0.1
# A gap between samples longer than this restarts the observer from the counts: one RK4
# prediction over a long gap under a stale effort diverges (seen: -2688 rad/s after 0.3 s,
# and a math domain error after 5 s, when a loaded host stalled the sensor stream).
OBSERVER_RESTART_GAP = 0.05


class ControlCore:
    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.law = config.make_law()
        self.estimators = config.make_estimators()
        self.observer = config.make_observer()
        self._u = 0.0          # the effort act() returned last: what the observer is fed
        self._integral = 0.0   # integral of the cart position while engaged, m s
        self._stamp: float | None = None
        self.state = (0.0, 0.0, 0.0, 0.0)
        self._engaged = False
        # One freshness rule for the core and the supervisor: a sample is fresh only if
        # measure() took it (finite positions, a stamp after the last one taken).
        self.fresh = False
        self.rejected = {'non_finite': 0, 'stale_stamp': 0}

    def reconfigure(self, config: ControllerConfig) -> None:
        """Swap in a new law; z history and velocity estimates carry over, so no glitch."""
        law = config.make_law()
        if hasattr(self.law, '_z') and hasattr(law, '_z'):
            law._z = self.law._z
        if (config.estimator, config.velocity_tau) != (self.config.estimator,
                                                       self.config.velocity_tau):
            est = config.make_estimators()
            for new_e, old_e in zip(est, self.estimators):
                new_e._prev, new_e._v = old_e._prev, old_e._v
            self.estimators = est
        obs_key = (config.estimator, config.rate_hz, config.observer_force,
                   config.observer_disturbance,
                   config.friction_coulomb, config.friction_viscous, config.friction_velocity,
                   config.plant, config.pole_encoder, config.cart_encoder)
        old_key = (self.config.estimator, self.config.rate_hz, self.config.observer_force,
                   self.config.observer_disturbance,
                   self.config.friction_coulomb, self.config.friction_viscous,
                   self.config.friction_velocity, self.config.plant, self.config.pole_encoder,
                   self.config.cart_encoder)
        if obs_key != old_key:
            observer = config.make_observer()
            if observer is not None and self.observer is not None:
                observer.x = self.observer.x  # the estimate carries over
                if observer.with_disturbance and self.observer.with_disturbance:
                    observer.d = self.observer.d
            self.observer = observer
        self.law = law
        self.config = config

    def measure(self, stamp: float, p1: float, p3: float) -> tuple[float, float, float, float]:
        """Positions as whole encoder counts, rates by the estimator over the stamp interval.

        A sample already seen (same stamp) changes nothing: the rate is a first difference
        over the sample period, not over the control period. A sample that is not a new
        measurement (non-finite position or stamp, stamp 0, or not after the last one taken)
        is dropped and counted in ``rejected``; ``fresh`` says whether this call took one.
        """
        self.fresh = False
        if stamp == self._stamp:
            return self.state
        if not (math.isfinite(p1) and math.isfinite(p3) and abs(p1) < 1e9 and abs(p3) < 1e9):
            self.rejected['non_finite'] += 1
            return self.state
        if not (math.isfinite(stamp) and stamp > 0.0) or (
                self._stamp is not None and stamp < self._stamp):
            self.rejected['stale_stamp'] += 1
            return self.state
        c = self.config
        if c.system == 'cartpole':
            p1 = round(p1 / c.pole_encoder.step) * c.pole_encoder.step
            p3 = round(p3 / c.cart_encoder.step) * c.cart_encoder.step
        if self._stamp is None:
            dt = 0.0
        else:
            dt = stamp - self._stamp
            if dt <= 0.0:
                dt = 1.0 / c.rate_hz
        e1, e3 = self.estimators
        v1, v3 = e1.update(p1, dt), e3.update(p3, dt)
        obs = self.observer
        if obs is None:
            self.state = (p1, v1, p3, v3)
        else:
            if obs.x is None or dt > OBSERVER_RESTART_GAP:
                obs.x = (p1, v1, p3, v3)  # start from the counts and the low-pass rates
                if obs.with_disturbance:
                    obs.d = 0.0
                x = obs.x
            else:
                x = obs.update(p1, p3, self._u, dt)
            self.state = (p1, x[1], p3, x[3])
        self._stamp = stamp
        self.fresh = True
        return self.state

    def act(self, x: tuple[float, float, float, float], engaged: bool
            ) -> tuple[float, dict[str, float]]:
        """Effort for this period: the law when engaged, else 0 (and a fresh z next time)."""
        if not engaged:
            if self._engaged:
                self.law.reset()
            self._engaged = False
            self._integral = 0.0
            self._u = 0.0
            if self.observer is not None:
                self.observer.d = 0.0
            return 0.0, ZERO_DIAG
        self._engaged = True
        c = self.config
        dt = 1.0 / c.rate_hz
        if c.cart_integral:
            ki = c.cart_integral
            lim = INTEGRAL_LIMIT / ki
            i = self._integral + x[2] * dt
            self._integral = lim if i > lim else (-lim if i < -lim else i)
            x = (x[0], x[1], x[2] + ki * self._integral, x[3])
        u, diag = self.law.step(x, dt)
        if c.friction_coulomb or c.friction_viscous:
            u = u + (c.friction_coulomb * math.tanh(x[3] / c.friction_velocity)
                     + c.friction_viscous * x[3])
        obs = self.observer
        if obs is not None and obs.with_disturbance:
            u = u - obs.d
        u = saturate(u, c.gains.u_max)
        if not math.isfinite(u):
            u = 0.0
        self._u = u
        return u, diag
