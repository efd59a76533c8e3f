"""The controller's per-tick computation, without ROS: measure, then act.

The node calls it every period; ``fdtsmc bag replay-controller`` calls the same code over a
recorded sensor stream, which is why a replay with the same parameters reproduces the
recorded effort bit for bit. The rig remedies (docs/guides/tuning.md) live here too, each
off by default: the state observer (``estimator: observer``), friction compensation
(``friction_coulomb``, ``friction_viscous``) and integral action on the cart
(``cart_integral``).

With ``swing_up: true`` (docs/guides/swing_up.md) the core also stands a hanging pole up:
``measure`` keeps the pole angle continuous across hanging (``PoleUnwrap``) before the estimator or
observer sees it and hands back the state with the angle wrapped to [-pi, pi) again, and
keeps the swing-up's own rates (``swing_state``: first differences of the same counts through
a low-pass of ``swing_up_rate_tau``; the balancing law's observer is tuned for a pole near
upright). ``act`` asks the mode logic (core.swing_up_modes) which law acts: the energy
swing-up, the catch law, or the params file's law in BALANCE (its friction compensation and
cart integral with it). While the swing-up or the catch acts, ``measure`` also steps the
swing-up's on-line friction estimate (core.swing_up_friction, ``swing_up_friction_adapt``) on
``swing_state`` and the force applied, which both compensate; at BALANCE its Coulomb estimate
is handed to the law (``swing_up_friction_handover``). ``engaged`` is then the supervisor's
verdict on sensing and the
track, ``armed`` the operator's: effort is zero unless both hold. With swing-up off none of
this runs and every result is what it was before swing-up existed.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from typing import Any, cast

import numpy as np

from fdtsmc_ros.control.config import ControllerConfig
from fdtsmc_ros.control.estimators import VelocityEstimator
from fdtsmc_ros.control.gains import Gains
from fdtsmc_ros.control.laws import LQR, stack_laws
from fdtsmc_ros.control.observer import StateObserver
from fdtsmc_ros.control.swing_up import EnergySwingUp, PoleUnwrap
from fdtsmc_ros.control.swing_up_catch import CatchPredictor
from fdtsmc_ros.control.swing_up_friction import FrictionEstimator
from fdtsmc_ros.control.swing_up_modes import BALANCE, CATCH, MODE_CODE, SWING_UP, SwingUpModes
from fdtsmc_ros.control.swing_up_params import SwingUpConfig
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.model.integrate import saturate
from fdtsmc_ros.model.numeric import tanh_array, tanh_scalar
from fdtsmc_ros.model.plants import CartPole

ZERO_DIAG = {'sigma1': 0.0, 'sigma2': 0.0, 'z': 0.0}
# Anti-windup: the cart integral never shifts the law's cart position by more than this (m).
INTEGRAL_LIMIT = 0.1
# A gap between samples longer than this restarts the observer from the counts: one RK4
# prediction over a long gap under a stale effort diverges (seen: -2688 rad/s after 0.3 s,
# and a math domain error after 5 s, when a loaded host stalled the sensor stream).
OBSERVER_RESTART_GAP = 0.05
# A spacing above this many control periods (and up to the restart gap) is taken by the
# observer in sub-steps of about one period (ControlCore.measure).
OBSERVER_SUBSTEP = 1.5


def catch_law(plant: CartPole, config: SwingUpConfig, u_max: float) -> LQR:
    """LQR about upright on the law's nominal model: the wide basin a swung-up pole needs."""
    return LQR(plant, Gains(lqr_q=config.catch_q, lqr_r=config.catch_r, u_max=u_max))


def catch_predictor(config: ControllerConfig, catcher: LQR) -> CatchPredictor:
    """The catch law's verdict on a pass, on the law's nominal model at the control rate."""
    su = config.swing_up
    return CatchPredictor(
        cast(CartPole, config.plant),  # swing-up is the cart-pole's only (controller_config)
        catcher.k,
        config.gains.u_max,
        1.0 / config.rate_hz,
        su.catch_predict,
        su.catch_track,
        su.release_angle,
        su.rate_tau,
        su.friction_coulomb,
        su.friction_viscous,
    )


def friction_estimator(
    config: SwingUpConfig, plant: CartPole, start: tuple[float, float] | None = None
) -> FrictionEstimator | None:
    """The swing-up's on-line friction estimate (None with swing_up_friction_adapt 0).

    It starts from ``start`` (an estimate carried over) or the fixed compensation.
    """
    if config.friction_adapt <= 0.0:
        return None
    c, b = start if start is not None else (config.friction_coulomb, config.friction_viscous)
    return FrictionEstimator(
        plant,
        config.friction_adapt,
        c,
        b,
        config.friction_coulomb_max,
        config.friction_viscous_max,
    )


def _observer_key(config: ControllerConfig) -> tuple[object, ...]:
    """What the observer is built from: a change of any of these rebuilds it."""
    return (
        config.estimator,
        config.rate_hz,
        config.observer_force,
        config.observer_disturbance,
        config.friction_coulomb,
        config.friction_viscous,
        config.friction_velocity,
        config.plant,
        config.pole_encoder,
        config.cart_encoder,
    )


def _batch_key(config: ControllerConfig) -> tuple[object, ...]:
    """What the rollouts of a stack share (ControlCore.stacked): one law, one model."""
    return (
        config.law_name,
        config.rate_hz,
        config.estimator,
        config.observer_input,
        config.plant,
        config.pole_encoder,
        config.cart_encoder,
    )


def _swing_rates(config: SwingUpConfig) -> tuple[VelocityEstimator, VelocityEstimator]:
    kind = 'lowpass' if config.rate_tau > 0.0 else 'first_difference'
    return (VelocityEstimator(kind, config.rate_tau), VelocityEstimator(kind, config.rate_tau))


class ControlCore:
    """One tick of the controller (measure, then act) without ROS, so a bag replay reproduces it."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.batch = False  # True for a stack over rollouts (``stacked``)
        self.law = config.make_law()
        self.estimators = config.make_estimators()
        self.observer = config.make_observer()
        self._tick_params([config])
        self._u: Any = 0.0  # the effort act() returned last: what the observer is fed
        self._integral: Any = 0.0  # integral of the cart position while engaged, m s
        self.faulted: Any = False  # a stack's rollouts whose estimate went non-finite
        self._hold_integral: Any = False  # the last sample reported nothing applied
        self._stamp: float | None = None
        self.state = (0.0, 0.0, 0.0, 0.0)
        self._engaged = False
        self._engaged_mask: Any = False  # a stack's rollouts the law acted on last tick
        # One freshness rule for the core and the supervisor: a sample is fresh only if
        # measure() took it (finite positions, a stamp after the last one taken).
        self.fresh = False
        self.rejected = {'non_finite': 0, 'stale_stamp': 0}
        self.modes: SwingUpModes | None = None
        self.swing_state = self.state
        self.friction_est: FrictionEstimator | None = None  # the swing-up's, when on
        if config.swing_up.enabled:
            self._start_swing_up(config)

    @classmethod
    def stacked(cls, configs: Sequence[ControllerConfig]) -> ControlCore:
        """One core ticking N rollouts at once: the same measure/act code on arrays (N,).

        The configs share law, rate, estimator kind, observer input, nominal plant and
        encoders and have swing-up off; gains, velocity_tau, the observer's and the remedies'
        parameters may differ per rollout. ``measure(stamp, p1, p3, applied)`` takes count
        arrays (and the applied forces, one a rollout) and one stamp;
        ``act(x, engaged)`` a bool array. A rollout that disengages stays disengaged (its
        effort is 0 from then on, its law and integral are not reset: they are not used
        again), which is what the batch engine (studies.batch.rig_rollout) needs. A rollout
        whose estimate is not finite is flagged in ``faulted`` instead of raising.
        """
        c0 = configs[0]
        for c in configs:
            if _batch_key(c) != _batch_key(c0):
                raise ValueError(
                    'a batch shares law, rate, estimator, observer input, nominal plant and '
                    'encoders'
                )
            if c.swing_up.enabled:
                raise ValueError('a batch has swing-up off')
        core = cls(c0)
        core.batch = True
        unique: dict[int, ControllerConfig] = {}
        for c in configs:
            unique.setdefault(id(c), c)
        laws = {i: c.make_law() for i, c in unique.items()}
        core.law = stack_laws([laws[id(c)] for c in configs])
        kind = core.estimators[0].kind
        taus = [c.velocity_tau for c in configs]
        core.estimators = (
            VelocityEstimator.stacked(kind, taus),
            VelocityEstimator.stacked(kind, taus),
        )
        if core.observer is not None:
            key = {i: _observer_key(c) for i, c in unique.items()}
            made: dict[tuple[object, ...], StateObserver] = {}
            for i, c in unique.items():
                if key[i] not in made:
                    made[key[i]] = cast(StateObserver, c.make_observer())
            core.observer = StateObserver.stacked([made[key[id(c)]] for c in configs])
        core._tick_params(configs)
        n = len(configs)
        core._u = np.zeros(n)
        core._integral = np.zeros(n)
        core.faulted = np.zeros(n, dtype=bool)
        core._engaged_mask = np.zeros(n, dtype=bool)
        return core

    def _tick_params(self, configs: Sequence[ControllerConfig]) -> None:
        """The remedies' numbers the tick uses: floats, or arrays (N,) over a stack."""

        def val(name: str) -> Any:
            v = [getattr(c, name) for c in configs]
            return v[0] if not self.batch else np.array(v, dtype=float)

        ki = val('cart_integral')
        self._ki = ki
        self._integral_on = bool(np.any(ki))
        self._lim: Any
        if self.batch:
            self._lim = np.where(ki > 0.0, INTEGRAL_LIMIT / np.where(ki > 0.0, ki, 1.0), np.inf)
        else:
            self._lim = INTEGRAL_LIMIT / ki if ki else math.inf
        self._f_coul0, self._f_visc = val('friction_coulomb'), val('friction_viscous')
        self._f_vel = val('friction_velocity')
        self._adapt, self._f_max = val('friction_adapt'), val('friction_adapt_max')
        self._adapt_on = bool(np.any(self._adapt))
        # the Coulomb compensation in use: friction_coulomb, or its adapted estimate
        self._f_coul = self._f_coul0
        self._friction_on = bool(np.any(self._f_coul0) or np.any(self._f_visc) or self._adapt_on)
        # the observer is fed the compensation's excess over its model's friction when the
        # Coulomb in use can differ from friction_coulomb (adapted, or handed over)
        self._shift_on = self._adapt_on
        p = configs[0].plant
        # the cart's effective mass near upright (1 / b2 at x1 = 0): force over cart rate
        self._m_eff = float(getattr(p, 'm_c', 0.0)) + 0.25 * float(getattr(p, 'm_p', 0.0))
        self._u_max: Any = (
            np.array([c.gains.u_max for c in configs]) if self.batch else configs[0].gains.u_max
        )
        self._dt = 1.0 / configs[0].rate_hz

    def _start_swing_up(self, config: ControllerConfig) -> None:
        su, u_max = config.swing_up, config.gains.u_max
        plant = cast(CartPole, config.plant)  # swing-up is the cart-pole's only
        self._unwrap = PoleUnwrap()
        self._swing_rates = _swing_rates(su)
        self.swing = EnergySwingUp(plant, su, u_max)
        self.catcher = catch_law(plant, su, u_max)
        self.predictor = catch_predictor(config, self.catcher)
        self.modes = SwingUpModes(su, self._catch_keeps)
        self.swing_state = self.state
        self.friction_est = friction_estimator(su, plant)

    def _catch_keeps(self, x: Sequence[float]) -> bool:
        """The predictor's verdict; the effort applied last acts for the first period."""
        if self.friction_est is not None:  # the catch law compensates the estimate
            self.predictor.set_friction(self.swing.coulomb, self.swing.viscous)
        return self.predictor.keeps(x, self._u)

    def _estimate_friction(self, applied: Any, dt: float) -> None:
        """One step of the swing-up's friction estimate, while the swing-up or catch acted.

        The force is the one reported applied over the interval (else the one commanded);
        in any other mode the filters restart (nothing of ours was applied, or the
        balancing law's own compensation acts) and the estimate holds.
        """
        est = cast(FrictionEstimator, self.friction_est)
        if cast(SwingUpModes, self.modes).mode not in (SWING_UP, CATCH):
            est.restart()
            return
        u = applied if applied is not None and math.isfinite(applied) else self._u
        est.update(self.swing_state, u, dt)
        self.swing.coulomb, self.swing.viscous = est.coulomb, est.viscous

    @property
    def mode(self) -> str | None:
        """The swing-up's mode (core.swing_up_modes), None with swing-up off."""
        return None if self.modes is None else self.modes.mode

    def reconfigure(self, config: ControllerConfig) -> None:
        """Swap in a new law; z history and velocity estimates carry over, so no glitch.

        The adapted friction estimate carries over while adaptation stays on with the same
        start (friction_coulomb) and tanh width, clipped to the new bound; any other change
        of the friction parameters restarts it from friction_coulomb. The cart integral and
        the disturbance estimate carry over; a new observer key rebuilds the observer (its
        state estimate carries over).
        """
        self._reconfigure_swing_up(config)
        law = config.make_law()
        if hasattr(self.law, '_z') and hasattr(law, '_z'):
            law._z = self.law._z
        if (config.estimator, config.velocity_tau) != (
            self.config.estimator,
            self.config.velocity_tau,
        ):
            est = config.make_estimators()
            for new_e, old_e in zip(est, self.estimators):
                new_e._prev, new_e._v = old_e._prev, old_e._v
            self.estimators = est
        if self.batch:
            raise ValueError('a stacked core is not reconfigured: stack the new configs')
        if _observer_key(config) != _observer_key(self.config):
            observer = config.make_observer()
            if observer is not None and self.observer is not None:
                observer.x = self.observer.x  # the estimate carries over
                if observer.with_disturbance and self.observer.with_disturbance:
                    observer.d = self.observer.d
            self.observer = observer
        self.law = law
        old = self.config
        estimate = self._f_coul
        self.config = config
        self._tick_params([config])
        keep = (old.friction_coulomb, old.friction_velocity) == (
            config.friction_coulomb,
            config.friction_velocity,
        )
        if self._adapt_on and old.friction_adapt > 0.0 and keep:
            self._f_coul = min(max(estimate, 0.0), config.friction_adapt_max)

    def _reconfigure_swing_up(self, config: ControllerConfig) -> None:
        """Swing-up on, off or retuned; the mode and the swing-up's rates carry over."""
        old, new = self.config.swing_up, config.swing_up
        if not new.enabled:
            if old.enabled:
                # The estimators and the observer saw the continuous angle: wrap it back.
                for e in self.estimators[:1]:
                    if e._prev is not None:
                        e._prev = wrap_angle(e._prev)
                if self.observer is not None and self.observer.x is not None:
                    x = self.observer.x
                    self.observer.x = (wrap_angle(x[0]), *x[1:])
                self.modes = None
            return
        if not old.enabled:
            self._start_swing_up(config)
            return
        u_max = config.gains.u_max
        plant = cast(CartPole, config.plant)  # swing-up is the cart-pole's only
        # The estimate carries over while it stays on from the same start; else it restarts.
        est = self.friction_est
        same = (old.friction_coulomb, old.friction_viscous) == (
            new.friction_coulomb,
            new.friction_viscous,
        )
        start = (est.coulomb, est.viscous) if est is not None and same else None
        self.friction_est = friction_estimator(new, plant, start)
        self.swing = EnergySwingUp(plant, new, u_max)
        self.catcher = catch_law(plant, new, u_max)
        self.predictor = catch_predictor(config, self.catcher)
        if self.friction_est is not None:
            self.swing.coulomb = self.friction_est.coulomb
            self.swing.viscous = self.friction_est.viscous
        cast(SwingUpModes, self.modes).reconfigure(new)  # swing-up was on: modes exist
        rates = _swing_rates(new)
        for r_new, r_old in zip(rates, self._swing_rates):
            r_new._prev, r_new._v = r_old._prev, r_old._v
        self._swing_rates = rates

    def measure(
        self, stamp: float, p1: Any, p3: Any, applied: Any = None
    ) -> tuple[float, float, float, float]:
        """Positions as whole encoder counts, rates by the estimator over the stamp interval.

        A sample already seen (same stamp) changes nothing: the rate is a first difference
        over the sample period, not over the control period. A sample that is not a new
        measurement (non-finite position or stamp, stamp 0, or not after the last one taken)
        is dropped and counted in ``rejected``; ``fresh`` says whether this call took one.

        ``applied`` is the cart force the drive reports it applied up to this sample (the
        bridge's JointState effort: 0 while disarmed), None where the sample carries none.
        With ``observer_input: applied`` the observer is fed it instead of the force act()
        commanded, and the cart integral holds while it is exactly 0 (nothing applied), so
        a law that runs while the drive is disarmed neither winds up nor kicks on arming.
        """
        self.fresh = False
        if stamp == self._stamp:
            return self.state
        if self.batch:
            ok = bool(np.all(np.isfinite(p1) & np.isfinite(p3) & (np.abs(p1) < 1e9)))
            ok = ok and bool(np.all(np.abs(p3) < 1e9))
        else:
            ok = math.isfinite(p1) and math.isfinite(p3) and abs(p1) < 1e9 and abs(p3) < 1e9
        if not ok:
            self.rejected['non_finite'] += 1
            return self.state
        if not (math.isfinite(stamp) and stamp > 0.0) or (
            self._stamp is not None and stamp < self._stamp
        ):
            self.rejected['stale_stamp'] += 1
            return self.state
        c = self.config
        swinging = self.modes is not None
        if swinging:
            p1 = self._unwrap.update(p1)  # continuous across hanging (a taken sample only)
        if c.system == 'cartpole':
            rnd = np.round if self.batch else round  # both round half to even
            p1 = rnd(p1 / c.pole_encoder.step) * c.pole_encoder.step
            p3 = rnd(p3 / c.cart_encoder.step) * c.cart_encoder.step
        if self._stamp is None:
            dt = 0.0
        else:
            dt = stamp - self._stamp
            if dt <= 0.0:
                dt = 1.0 / c.rate_hz
        e1, e3 = self.estimators
        v1, v3 = e1.update(p1, dt), e3.update(p3, dt)
        applies = c.observer_input == 'applied' and c.system == 'cartpole'
        fed = applied if applies else None
        if self.batch:
            if fed is not None:  # a report that is not a number: the commanded one, as before
                fed = np.where(np.isfinite(fed), fed, self._u)
            self._hold_integral = False if fed is None else fed == 0.0
        else:
            if fed is not None and not math.isfinite(fed):
                fed = None  # a reported effort that is not a number: the commanded one
            self._hold_integral = fed == 0.0
        obs = self.observer
        if obs is None:
            self.state = (p1, v1, p3, v3)
        else:
            if obs.x is None or dt > OBSERVER_RESTART_GAP:
                obs.x = (p1, v1, p3, v3)  # start from the counts and the low-pass rates
                if obs.with_disturbance:
                    obs.d = 0.0
                x = obs.x
            elif self.batch:
                u_in = self._u if fed is None else fed
                if self._adapt_on:
                    u_in = u_in - self._friction_shift(obs.x[3])
                x = obs.update(p1, p3, u_in, dt, np.sin, np.cos)
                if self._adapt_on:
                    self._adapt_friction(obs.cart_rate_correction, x[3], dt)
            else:
                # Its gain is designed for the control period: a spacing of several periods
                # (a loaded host, a bus hiccup) in one prediction and one correction is
                # unstable (seen: 269 rad/s, then 5.8e27). In sub-steps near the period,
                # each corrected against this sample, every step is the designed stable one.
                period = 1.0 / c.rate_hz
                n = 1 if dt <= OBSERVER_SUBSTEP * period else round(dt / period)
                u_in = self._u if fed is None else fed
                correction = 0.0
                for _ in range(n):
                    u_obs = u_in - self._friction_shift(obs.x[3]) if self._shift_on else u_in
                    x = obs.update(p1, p3, u_obs, dt / n)
                    correction += obs.cart_rate_correction
                if self._adapt_on:
                    self._adapt_friction(correction, x[3], dt)
            self.state = (p1, x[1], p3, x[3])
        if swinging:
            r1, r3 = self._swing_rates
            sdt = 0.0 if self._stamp is None else stamp - self._stamp
            a = wrap_angle(p1)
            self.swing_state = (a, r1.update(p1, sdt), p3, r3.update(p3, sdt))
            if self.friction_est is not None:
                self._estimate_friction(applied, sdt)
            s = self.state
            self.state = (a, s[1], s[2], s[3])
        if self.batch:
            s0, s1, s2, s3 = self.state
            bad = ~(np.isfinite(s0) & np.isfinite(s1) & np.isfinite(s2) & np.isfinite(s3))
            if np.any(bad):  # the rollout's fault: flagged, its estimate held finite
                self.faulted |= bad
                self.state = tuple(np.where(bad, 0.0, v) for v in self.state)  # type: ignore[assignment]
                if obs is not None and obs.x is not None:
                    obs.x = tuple(np.where(bad, 0.0, v) for v in obs.x)  # type: ignore[assignment]
        elif not all(map(math.isfinite, self.state)):
            # e.g. a rate over a nanosecond-apart pair: the caller's fault path (the node's
            # tick, the bag replay) answers with zero effort and a fresh core.
            raise ValueError(f'state estimate not finite: {self.state}')
        self._stamp = stamp
        self.fresh = True
        return self.state

    @property
    def friction_estimate(self) -> Any:
        """The Coulomb compensation in use, N: friction_coulomb, or its adapted estimate."""
        return self._f_coul

    def _friction_shift(self, x4: Any) -> Any:
        """The adapted compensation's excess over the observer model's friction, N."""
        tanh = tanh_array if self.batch else tanh_scalar
        return (self._f_coul - self._f_coul0) * tanh(x4 / self._f_vel)

    def _adapt_friction(self, correction: Any, x4: Any, dt: float) -> None:
        """One gradient step of the Coulomb estimate from the observer's cart-rate correction.

        Why it converges: a friction the model misses by dF (true minus estimate) makes the
        cart fall behind the prediction, and the observer corrects its rate by about
        -dF sign(x4) dt / m per sample. Stepping the estimate by -rate m correction
        tanh(x4 / v_f) gives dF' = -rate |tanh| dF: it closes at ``friction_adapt`` (1/s)
        while the cart moves and holds at rest, where the correction carries no friction.
        It runs only while the law acts and force is applied (not while disarmed: a hand
        moving the cart is not friction), bounded to [0, friction_adapt_max], and no step is
        larger than the rate closing the whole bound would take over the sample's spacing
        (rate max dt): a correction kicked by an engage transient or a host stall that the
        observer's sub-steps absorb cannot throw the estimate.
        """
        if self.batch:
            tanh = tanh_array
            gate = self._engaged_mask & ~np.asarray(self._hold_integral, dtype=bool)
        else:
            tanh = tanh_scalar
            if not self._engaged or self._hold_integral:
                return
        step = self._adapt * self._m_eff * correction * tanh(x4 / self._f_vel)
        cap = self._adapt * self._f_max * dt
        if self.batch:
            step = np.clip(step, -cap, cap)
            c = np.clip(self._f_coul - step, 0.0, self._f_max)
            self._f_coul = np.where(gate & np.isfinite(c), c, self._f_coul)
            return
        step = cap if step > cap else (-cap if step < -cap else step)
        c = self._f_coul - step
        if math.isfinite(c):
            self._f_coul = 0.0 if c < 0.0 else (self._f_max if c > self._f_max else c)

    def act(
        self,
        x: tuple[float, float, float, float],
        engaged: bool,
        now: float | None = None,
        armed: bool = True,
        gap: bool = False,
    ) -> tuple[float, dict[str, float]]:
        """Effort for this period: the law when engaged, else 0 (and a fresh z next time).

        With swing-up on, the mode logic runs on ``swing_state`` at time ``now`` (default:
        the stamp of the last sample taken, which a replay has too) and effort needs both
        ``engaged`` and ``armed``; ``gap`` says that not engaged means stale sensing (the
        supervisor's STALE), which may resume the swing-up (swing_up_resume). With it off,
        ``now``, ``armed`` and ``gap`` are not used.
        """
        if self.modes is not None:
            return self._act_swing_up(x, engaged, now, armed, gap)
        return self._act_law(x, engaged)

    def _act_swing_up(
        self,
        x: tuple[float, float, float, float],
        engaged: bool,
        now: float | None,
        armed: bool,
        gap: bool = False,
    ) -> tuple[float, dict[str, float]]:
        # Called only with swing-up on, when modes exist; no runtime check on the hot path.
        modes: SwingUpModes = self.modes  # type: ignore[assignment]
        if now is None:
            now = self._stamp if self._stamp is not None else 0.0
        xs = self.swing_state
        mode = modes.update(
            now,
            xs,
            engaged and armed,
            'not armed'
            if engaged
            else 'not engaged (stale sensing or the track limit: the supervisor)',
            gap=gap and not engaged and armed,
        )
        energy = self.swing.energy(xs[0], xs[1])
        if mode == BALANCE and modes.changed and self.friction_est is not None:
            self._hand_over_friction()
        if mode == BALANCE:
            u, diag = self._act_law(x, True)
            return u, {
                **diag,
                'mode': MODE_CODE[mode],
                'energy': energy,
                'boost': 0.0,
                'brake': 0.0,
            }
        self._act_law(x, False)  # the law stays reset, ready for the hand-over
        dt = 1.0 / self.config.rate_hz
        if mode == CATCH:
            u, diag = self.catcher.step(xs, dt)
            # The swing-up's friction compensation: the catch acts on the nominal model
            # the predictor runs (up to 1.5 N + 3 N s/m of the family's friction otherwise).
            u = saturate(u + self.swing.friction(xs[3]), self.config.gains.u_max)
            diag = {**diag, 'boost': 0.0, 'brake': 0.0}
        elif mode == SWING_UP:
            if modes.changed and not modes.resumed:
                # a fresh start or a fall-back; a resume after a sensing gap keeps what the
                # energy law has adapted to this rig so far (its boost)
                self.swing.reset()
            u, diag = self.swing.step(xs, dt)
        else:
            return 0.0, {
                **ZERO_DIAG,
                'mode': MODE_CODE[mode],
                'energy': energy,
                'boost': 0.0,
                'brake': 0.0,
            }
        # The observer predicts with the effort last applied: the swing-up's or the catch's.
        self._u = u
        return u, {**diag, 'mode': MODE_CODE[mode], 'energy': energy}

    def _hand_over_friction(self) -> None:
        """At BALANCE: the swing-up's Coulomb estimate to the balancing law (the same cart).

        With the law's own ``friction_adapt`` on, its estimate starts from the swing-up's,
        inside friction_adapt_max; else, with ``swing_up_friction_handover``, it replaces
        friction_coulomb as the law's compensation. The viscous estimate is not handed over
        (the law's model has its own friction_viscous).
        """
        c = cast(FrictionEstimator, self.friction_est).coulomb
        if self._adapt_on:
            self._f_coul = min(max(c, 0.0), self.config.friction_adapt_max)
        elif self.config.swing_up.friction_handover:
            self._f_coul = c
            self._friction_on = self._shift_on = True

    def _act_law(self, x: Any, engaged: Any) -> tuple[Any, dict[str, Any]]:
        """The params file's law (with its remedies) when engaged, else 0 and a reset."""
        if self.batch:
            engaged = engaged & ~self.faulted
            self._engaged_mask = engaged
            u, diag = self._effort(x)
            u = np.where(engaged, u, 0.0)
            self._u = u
            return u, diag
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
        u, diag = self._effort(x)
        self._u = u
        return u, diag

    def _effort(self, x: Any) -> tuple[Any, dict[str, Any]]:
        """The engaged tick, on floats or on a stack's arrays: one code for both.

        Cart integral, law, friction compensation, disturbance cancellation, saturation (NaN
        to 0, +-inf to +-u_max for the node; a stack's non-finite efforts to 0 as well).
        """
        dt = self._dt
        batch = self.batch
        if self._integral_on:
            ki, lim = self._ki, self._lim
            if batch:  # a run with nothing applied (disarmed) holds its integral
                i = np.clip(self._integral + x[2] * dt, -lim, lim)
                self._integral = np.where(self._hold_integral, self._integral, i)
            elif not self._hold_integral:  # nothing applied (disarmed): the integral holds
                i = self._integral + x[2] * dt
                self._integral = lim if i > lim else (-lim if i < -lim else i)
            x = (x[0], x[1], x[2] + ki * self._integral, x[3])
        u, diag = self.law.step(x, dt)
        if self._friction_on:
            tanh = tanh_array if batch else tanh_scalar
            u = u + (self._f_coul * tanh(x[3] / self._f_vel) + self._f_visc * x[3])
        obs = self.observer
        if obs is not None and obs.with_disturbance:
            u = u - obs.d
        u_max = self._u_max
        if batch:
            u = np.clip(np.where(np.isnan(u), 0.0, u), -u_max, u_max)
            u = np.where(np.isfinite(u), u, 0.0)
        else:
            u = saturate(u, u_max)
            if not math.isfinite(u):
                u = 0.0
        return u, diag
