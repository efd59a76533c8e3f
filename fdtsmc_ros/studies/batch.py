"""Many ideal-sensing rollouts at once: one law, a batch of gain sets, numpy arrays throughout.

The tuner needs thousands of closed-loop runs; the scalar ``sim.simulate`` takes about
20 us a step, so a population of 60 gain sets would cost a minute a generation. Here the
law's own per-step closure (``control.laws.make_core`` with numpy ops) runs with every gain
an array of shape (N,), so one step advances all N runs. Same ZOH, same RK4, same
saturation and same disturbance sampler as ``sim.simulate``; the tuner's answers are
always re-checked with ``sim.simulate`` before they are quoted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fdtsmc_ros.control.gains import Gains
from fdtsmc_ros.control.laws import NUMPY_OPS, make_core, stack_gains
from fdtsmc_ros.model.disturbance import Disturbance
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.plants import Plant
from fdtsmc_ros.sim.applied import AppliedForce
from fdtsmc_ros.sim.metrics import SETTLE_BAND
from fdtsmc_ros.sim.simulate import control_steps


@dataclass
class BatchResult:
    """Per-rollout metrics of a batch, as arrays (N,): what the tuner ranks candidates by."""

    settle_time_s: np.ndarray  # NaN where the run ends outside the band
    peak_effort: np.ndarray
    effort_tv_per_s: np.ndarray
    tail_max: np.ndarray  # max(|x1|, |x3|) over the last 10 % of the run
    final_state: np.ndarray  # (N, 4)
    iae: np.ndarray  # integral of |x1| + |x3| (s): a smooth tie-breaker between equal settles


def rollout(
    plant: Plant,
    law: str,
    gains: Sequence[Gains],
    x0: Sequence[float],
    duration: float,
    control_rate: float = 1000.0,
    physics_dt: float = 1e-3,
    disturbance: Disturbance | Sequence[Disturbance] | None = None,
    band: float = SETTLE_BAND,
) -> BatchResult:
    """Run every gain set from x0; metrics as ``sim.metrics`` computes them, online.

    ``disturbance`` is one for all runs or one per run (to score a set over several seeds).
    """
    n = len(gains)
    g = stack_gains(gains)
    core = make_core(NUMPY_OPS, plant, law, g)
    period, substeps, h, steps = control_steps(control_rate, physics_dt, duration)
    d_of_t = batch_sampler(disturbance, n)
    u_max = g.u_max
    x0 = np.broadcast_to(np.asarray(x0, dtype=float), (n, 4))  # one x0, or one per run
    x = [x0[:, i].copy() for i in range(4)]
    z = np.zeros(n)
    last_out = np.full(n, -1, dtype=np.int64)
    peak = np.zeros(n)
    tv = np.zeros(n)
    tail = np.zeros(n)
    iae = np.zeros(n)
    tail_from = int(0.9 * steps)
    u_prev = None
    rates = plant.rates
    sin, cos = np.sin, np.cos
    with np.errstate(all='ignore'):
        for k in range(steps):
            t = k * period
            u, _, _, z = core(x[0], x[1], x[2], x[3], z, period)
            u = np.clip(np.nan_to_num(u, nan=0.0), -u_max, u_max)
            out = (np.abs(x[0]) > band) | (np.abs(x[2]) > band)
            last_out[out] = k
            iae += (np.abs(x[0]) + np.abs(x[2])) * period
            peak = np.maximum(peak, np.abs(u))
            if u_prev is not None:
                tv += np.abs(u - u_prev)
            u_prev = u
            if k >= tail_from:
                tail = np.maximum(tail, np.maximum(np.abs(x[0]), np.abs(x[2])))
            if k == steps - 1:
                break
            for j in range(substeps):
                d1, d2 = d_of_t(t + j * h)
                x = rk4_scalar(rates, x, u, d1, d2, h, sin, cos)
    finite = np.all(np.isfinite(np.stack(x)), axis=0)
    settled = (last_out < steps - 1) & finite
    settle = np.where(settled, (last_out + 1) * period, np.nan)
    tail = np.where(finite, tail, np.inf)
    return BatchResult(
        settle,
        peak,
        tv / max(duration, period),
        tail,
        np.stack(x, axis=1),
        np.where(finite, iae, np.inf),
    )


def batch_sampler(disturbance, n: int):
    """A function of t giving (d1, d2): scalars for one Disturbance, arrays (N,) for a list."""
    if disturbance is None or isinstance(disturbance, Disturbance):
        return (disturbance or Disturbance()).sampler()
    if len(disturbance) != n:
        raise ValueError('one disturbance per run')
    tones = [d.tones() if d.bound else [[(0.0, 0.0, 0.0)] * 3] * 2 for d in disturbance]
    arr = np.array(tones)  # (N, channel, tone, (a, w, phi))
    bound = np.array([d.bound for d in disturbance])[:, None]
    amp, w, phi = arr[..., 0], arr[..., 1], arr[..., 2]

    def d(t: float):
        v = bound * np.sum(amp * np.sin(w * t + phi), axis=-1)
        return v[:, 0], v[:, 1]

    return d


# --- rigs: the controller as ControlCore runs it, on a batch of family plants ---------------


def rig_rollout(
    cases: Sequence,
    configs: Sequence,
    duration: float,
    physics_dt: float = 1e-3,
    track_limit: float = 0.35,
    fell: float = 0.5,
    window: float | None = None,
    record: bool = False,
    knocks: Sequence[tuple[float, float | Sequence[float] | np.ndarray]] = (),
) -> dict[str, np.ndarray]:
    """``sim.simulate.simulate_rig`` for N (case, config) pairs at once, scored online.

    Run i is ``configs[i]`` (a core.config.ControllerConfig) on ``cases[i]`` (a
    core.family.RigCase). The configs must share law, rate, estimator kind, observer input,
    nominal plant and encoders; gains, velocity_tau, observer_force, friction compensation
    and cart_integral may differ per run. Every tick is ``ControlCore.stacked(configs)``:
    the node's own measure/act code on arrays (test_batch_agreement holds it to the scalar
    core), so the tuner scores the controller the node runs. A rollout whose estimate goes
    non-finite (the node's fault path) counts as fallen there.
    Returns core.metrics.rig_verdict's fields as arrays (N,) and 'fell_at' (s, inf if it
    survived): when the pole or cart first left its bound; ``record`` adds the true
    state 'x' (steps, N, 4) and effort 'u' (steps, N) at the control instants.

    ``knocks``: (time_s, impulse) pairs, each an impulse on the true pole rate (rad/s, a
    float for every run or one per run) added at the control instant nearest time_s,
    before that tick's measurement (a knock the controller learns of through the counts).
    Per knock j (arrays (N, K), K knocks in time order) the result adds
    'knock_survived' (still engaged at the next knock or the end), 'knock_recover_s' (from
    the knock to the first instant after which the tight criteria, true pole within
    ``RIG_GOAL['pole_counts']`` counts and cart within ``RIG_GOAL['cart_m']``, hold until
    the next knock or the end: inf if they never do or it fell) and 'knock_peak_pole'
    (largest true |pole| in that interval while engaged, rad).
    """
    from fdtsmc_ros.control.control_core import ControlCore
    from fdtsmc_ros.model.actuator import Actuator
    from fdtsmc_ros.model.plants import CartPole
    from fdtsmc_ros.sim.metrics import RIG_GOAL, judged_window, within_rig_goal

    n = len(cases)
    if len(configs) != n:
        raise ValueError('one config per case')
    core = ControlCore.stacked(configs)  # the node's measure/act, on arrays (N,)
    c0 = configs[0]
    rate = c0.rate_hz
    period, substeps, h, steps = control_steps(rate, physics_dt, duration)
    qp, qc = c0.pole_encoder.step, c0.cart_encoder.step
    fp = np.array([cs.pole_zero_offset for cs in cases])
    fc = np.array([cs.cart_zero_offset for cs in cases])
    plant = CartPole.stack([cs.plant for cs in cases])
    rates = plant.rates
    act = Actuator(np.array([cs.delay for cs in cases]), np.array([cs.lag for cs in cases]))
    x = [np.array([cs.x0[i] for cs in cases], dtype=float) for i in range(4)]
    xs: list = []
    us: list = []
    window = judged_window((steps - 1) * period, RIG_GOAL['window_s'] if window is None else window)
    t_end = (steps - 1) * period
    engaged = np.ones(n, dtype=bool)
    survived = np.ones(n, dtype=bool)
    fell_at = np.full(n, np.inf)
    pole = np.zeros(n)
    cart = np.zeros(n)
    tv = np.zeros(n)
    u_tail_prev = None
    applied = AppliedForce(np.zeros(n))
    kn = knock_schedule(knocks, n, rate, steps)
    kj = -1  # the knock interval the run is in (-1: before the first)
    last_loose = np.full((n, len(kn)), -1, dtype=np.int64)
    knock_alive = np.ones((n, len(kn)), dtype=bool)
    knock_peak = np.zeros((n, len(kn)))
    tight_pole, tight_cart = RIG_GOAL['pole_counts'] * qp, RIG_GOAL['cart_m']
    sin, cos = np.sin, np.cos
    with np.errstate(all='ignore'):
        for k in range(steps):
            t = k * period
            if kj + 1 < len(kn) and k == kn[kj + 1][0]:
                kj += 1
                x[1] = x[1] + kn[kj][1]
            out = (np.abs(x[0]) > fell) | (np.abs(x[2]) > track_limit) | core.faulted
            survived &= ~out
            newly = engaged & out
            fell_at = np.where(newly, t, fell_at)
            engaged &= ~out
            if kj >= 0:
                loose = (np.abs(x[0]) > tight_pole) | (np.abs(x[2]) > tight_cart) | ~engaged
                last_loose[loose, kj] = k
                knock_alive[:, kj] = engaged
                peak_now = np.where(engaged, np.abs(x[0]), 0.0)
                knock_peak[:, kj] = np.maximum(knock_peak[:, kj], peak_now)
            # The encoders' counts (model.encoder.Encoder.measure on arrays), then the core.
            p1 = np.floor(x[0] / qp + fp) * qp
            p3 = np.floor(x[2] / qc + fc) * qc
            m = core.measure(t + period, p1, p3, applied.value)
            u, _ = core.act(m, engaged)
            applied.sent(u)
            if record:
                xs.append(np.stack(x, axis=-1))
                us.append(u)
            if t >= t_end - window - 1e-9:
                pole = np.maximum(pole, np.abs(x[0]))
                cart = np.maximum(cart, np.abs(x[2]))
                if u_tail_prev is not None:
                    tv += np.abs(u - u_tail_prev)
                u_tail_prev = u
            if k == steps - 1:
                break
            for j in range(substeps):
                x = rk4_scalar(rates, x, act.step(t + j * h, u, h), 0.0, 0.0, h, sin, cos)
                x = [np.where(np.isfinite(v), v, 1e3) for v in x]
    pole = pole / qp
    tv = tv / window
    tight = survived & within_rig_goal(pole, cart, tv)
    res = {
        'survived': survived,
        'tight': tight,
        'pole_counts': pole,
        'cart_m': cart,
        'tv_per_s': tv,
        'fell_at': fell_at,
    }
    if kn:
        ends = np.array([kn[j + 1][0] for j in range(len(kn) - 1)] + [steps], dtype=np.int64)
        starts = np.array([j[0] for j in kn], dtype=np.int64)
        back = np.where(last_loose < starts, starts, last_loose + 1)
        res['knock_survived'] = knock_alive
        res['knock_recover_s'] = np.where(
            knock_alive & (back < ends), (back - starts) * period, np.inf
        )
        res['knock_peak_pole'] = knock_peak
    if record:
        res['x'], res['u'] = np.array(xs), np.array(us)
    return res


def knock_schedule(
    knocks: Sequence[tuple[float, float | Sequence[float] | np.ndarray]],
    n: int,
    rate: float,
    steps: int,
) -> list[tuple[int, np.ndarray]]:
    """(control step, impulse (N,)) per knock, in time order; clear errors for bad input."""
    out = []
    for t_s, imp in knocks:
        if not (np.isfinite(t_s) and t_s >= 0.0):
            raise ValueError(f'knock time must be finite and >= 0: {t_s}')
        k = int(round(t_s * rate))
        if k >= steps:
            raise ValueError(f'knock at {t_s} s is after the run ends')
        v = np.broadcast_to(np.asarray(imp, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(v)):
            raise ValueError('knock impulses must be finite')
        out.append((k, v))
    out.sort(key=lambda kv: kv[0])
    if len({k for k, _ in out}) != len(out):
        raise ValueError('two knocks on the same control instant')
    return out
