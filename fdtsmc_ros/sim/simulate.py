"""Closed-loop simulation: RK4 physics, zero-order hold at the control rate, sensing, saturation."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from fdtsmc_ros.control.estimators import VelocityEstimator
from fdtsmc_ros.control.laws import Law
from fdtsmc_ros.model.disturbance import Disturbance
from fdtsmc_ros.model.encoder import Encoder
from fdtsmc_ros.model.integrate import rk4_scalar, saturate
from fdtsmc_ros.model.plants import Plant
from fdtsmc_ros.sim.applied import AppliedForce

if TYPE_CHECKING:
    from fdtsmc_ros.control.config import ControllerConfig
    from fdtsmc_ros.model.family import RigCase

RIG_PULLEY_RADIUS = 0.0125  # m; assumed (the paper does not give it)


@dataclass(frozen=True)
class Sensing:
    """How the controller sees the plant: ideal (encoders None) or through encoders."""

    pole: Encoder | None = None
    cart: Encoder | None = None
    estimator: str = 'first_difference'
    tau: float = 0.02

    @property
    def ideal(self) -> bool:
        return self.pole is None and self.cart is None


def rig_sensing(
    cpr: int = 500,
    centred: bool = False,
    estimator: str = 'first_difference',
    tau: float = 0.02,
    pulley_radius: float = RIG_PULLEY_RADIUS,
) -> Sensing:
    """The rig's two 500 count/rev encoders."""
    return Sensing(
        Encoder(cpr=cpr, centred=centred),
        Encoder(cpr=cpr, centred=centred, scale=pulley_radius),
        estimator,
        tau,
    )


def control_steps(rate: float, physics_dt: float, duration: float) -> tuple[float, int, float, int]:
    """(control period, physics steps a period, physics step, control ticks) of a run.

    The physics step is shortened so that a whole number of steps fits one control period;
    the ticks are t = 0 to ``duration``. The scalar runs here and the batch engine
    (studies.batch) take them from this one place, so that they step the plant alike.
    """
    period = 1.0 / rate
    substeps = max(1, round(period / physics_dt))
    return period, substeps, period / substeps, int(round(duration * rate)) + 1


@dataclass
class Run:
    """Samples at the control instants: true state, what the law saw, its output and surfaces."""

    t: np.ndarray
    x: np.ndarray
    measured: np.ndarray
    u: np.ndarray
    sigma1: np.ndarray
    sigma2: np.ndarray
    z: np.ndarray
    control_dt: float
    meta: dict[str, Any] = field(default_factory=dict)


def simulate(
    plant: Plant,
    law: Law,
    x0: Sequence[float],
    duration: float,
    control_rate: float = 1000.0,
    physics_dt: float = 1e-3,
    sensing: Sensing | None = None,
    disturbance: Disturbance | None = None,
    stop: Callable[[tuple[float, ...]], bool] | None = None,
    progress: Callable[[float], None] | None = None,
) -> Run:
    """Run law on plant from x0; the law is reset first, so runs are reproducible.

    The physics step is shortened so that a whole number of steps fits one control period.
    ``stop(x)`` ends the run early (e.g. the pole fell).
    """
    sensing = sensing or Sensing()
    disturbance = disturbance or Disturbance()
    period, substeps, h, n = control_steps(control_rate, physics_dt, duration)
    d_of_t = disturbance.sampler()
    rates = plant.rates
    u_max = law.gains.u_max
    law.reset()
    est_pole = VelocityEstimator(sensing.estimator, sensing.tau)
    est_cart = VelocityEstimator(sensing.estimator, sensing.tau)
    enc_pole, enc_cart = sensing.pole, sensing.cart
    ts, xs, ms, us, s1s, s2s, zs = ([] for _ in range(7))
    x = tuple(float(v) for v in x0)
    step = law.step
    t = 0.0
    for k in range(n):
        t = k * period
        if enc_pole is None and enc_cart is None:
            meas = x
        else:
            p1 = enc_pole.measure(x[0]) if enc_pole else x[0]
            p3 = enc_cart.measure(x[2]) if enc_cart else x[2]
            v1 = est_pole.update(p1, period) if enc_pole else x[1]
            v3 = est_cart.update(p3, period) if enc_cart else x[3]
            meas = (p1, v1, p3, v3)
        u, diag = step(meas, period)
        u = saturate(u, u_max)
        ts.append(t)
        xs.append(x)
        ms.append(meas)
        us.append(u)
        s1s.append(diag['sigma1'])
        s2s.append(diag['sigma2'])
        zs.append(diag['z'])
        if k == n - 1 or (stop is not None and stop(x)):
            break
        for j in range(substeps):
            d1, d2 = d_of_t(t + j * h)
            x = rk4_scalar(rates, x, u, d1, d2, h)
        if progress is not None and k % 1000 == 0:
            progress(t)
        if not math.isfinite(x[0] + x[1] + x[2] + x[3]):  # any inf or nan poisons the sum
            raise FloatingPointError(f'state diverged at t = {t:.3f} s')
    return Run(
        np.asarray(ts),
        np.asarray(xs),
        np.asarray(ms),
        np.asarray(us),
        np.asarray(s1s),
        np.asarray(s2s),
        np.asarray(zs),
        period,
        {'law': law.law, 'control_rate': control_rate, 'physics_dt': h},
    )


# --- a rig as the node runs it: ControlCore, encoders with off-centre zeros, actuator --------


def simulate_rig(
    case: RigCase,
    config: ControllerConfig,
    duration: float,
    physics_dt: float = 1e-3,
    track_limit: float = 0.35,
    fell: float = 0.5,
    armed_at: float = 0.0,
) -> Run:
    """Run ``ControlCore(config)`` exactly as the node does on one RigCase (core.family).

    Each control tick: the encoders' counts of the true state (zeros where the case puts
    them) go through ``measure(stamp, p1, p3)``, then ``act(x, engaged)``; the effort
    passes the case's actuator and the friction plant is stepped by RK4 at physics_dt. The
    law engages at t = 0 (the pole starts inside the engage window) and lets go, for good,
    once the pole is past ``fell`` rad or the cart past ``track_limit``: as the rig's
    supervisor does. ``meta['survived']`` says whether that never happened.

    ``armed_at`` > 0: the drive is disarmed until then. Nothing is applied, a hand holds the
    rig at its start pose at rest (the emulator's ``hold_until_armed``), the law runs all
    the same. Each sample reports the force applied over its interval as the bridge's
    JointState effort does: 0 until armed (and before the first command), the command sent
    last after that (what ``observer_input: applied`` feeds the observer; ``sim.applied``,
    which the batch engine and the swing-up study use too).
    """
    from fdtsmc_ros.control.control_core import ControlCore

    core = ControlCore(config)
    plant = case.plant
    enc_pole = Encoder(cpr=config.pole_encoder.cpr, zero_phase=case.pole_zero_offset)
    enc_cart = Encoder(
        cpr=config.cart_encoder.cpr,
        scale=config.cart_encoder.scale,
        zero_phase=case.cart_zero_offset,
    )
    act = case.actuator()
    period, substeps, h, n = control_steps(config.rate_hz, physics_dt, duration)
    rates = plant.rates
    x = tuple(float(v) for v in case.x0)
    engaged = True
    ts, xs, ms, us = [], [], [], []
    applied = AppliedForce(0.0)
    for k in range(n):
        t = k * period
        armed = t >= armed_at
        if engaged and (abs(x[0]) > fell or abs(x[2]) > track_limit):
            engaged = False
        p1, p3 = enc_pole.measure(x[0]), enc_cart.measure(x[2])
        meas = core.measure(t + period, p1, p3, applied.value)
        u, _ = core.act(meas, engaged)
        applied.sent(u, armed)
        ts.append(t)
        xs.append(x)
        ms.append(meas)
        us.append(u)
        if k == n - 1:
            break
        if not armed:  # held by hand: at the start pose, at rest; the drive applies nothing
            for j in range(substeps):
                act.step(t + j * h, 0.0, h)
            continue
        for j in range(substeps):
            x = rk4_scalar(rates, x, act.step(t + j * h, u, h), 0.0, 0.0, h)
        if not math.isfinite(x[0] + x[1] + x[2] + x[3]):
            raise FloatingPointError(f'state diverged at t = {t:.3f} s')
    z = np.zeros(len(ts))
    return Run(
        np.asarray(ts),
        np.asarray(xs),
        np.asarray(ms),
        np.asarray(us),
        z,
        z,
        z,
        period,
        {
            'law': config.law_name,
            'control_rate': config.rate_hz,
            'physics_dt': h,
            'survived': engaged,
            'case': case.describe(),
        },
    )
