"""Many ideal-sensing rollouts at once: one law, a batch of gain sets, numpy arrays throughout.

The tuner needs thousands of closed-loop runs; the scalar ``core.simulate`` takes about
20 us a step, so a population of 60 gain sets would cost a minute a generation. Here the
law's own per-step closure (``core.laws.make_core`` with numpy ops) runs with every gain
an array of shape (N,), so one step advances all N runs. Same ZOH, same RK4, same
saturation and same disturbance sampler as ``core.simulate``; the tuner's answers are
always re-checked with ``core.simulate`` before they are quoted.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from fdtsmc_ros.core.disturbance import Disturbance
from fdtsmc_ros.core.gains import Gains
from fdtsmc_ros.core.integrate import rk4_scalar
from fdtsmc_ros.core.laws import NUMPY_OPS, make_core
from fdtsmc_ros.core.metrics import SETTLE_BAND
from fdtsmc_ros.core.plants import Plant

_FLOAT_FIELDS = tuple(f.name for f in fields(Gains) if f.name not in ('use_zdot', 'lqr_q'))


@dataclass
class BatchResult:
    settle_time_s: np.ndarray  # NaN where the run ends outside the band
    peak_effort: np.ndarray
    effort_tv_per_s: np.ndarray
    tail_max: np.ndarray  # max(|x1|, |x3|) over the last 10 % of the run
    final_state: np.ndarray  # (N, 4)
    iae: np.ndarray  # integral of |x1| + |x3| (s): a smooth tie-breaker between equal settles


def stack_gains(gains: Sequence[Gains]) -> Gains:
    """One Gains whose float fields are arrays of shape (N,): what make_core broadcasts over."""
    zdot = {g.use_zdot for g in gains}
    if len(zdot) != 1:
        raise ValueError('a batch must share use_zdot')
    values = {name: np.array([getattr(g, name) for g in gains], dtype=float)
              for name in _FLOAT_FIELDS}
    return Gains(use_zdot=zdot.pop(), **values)


def rollout(plant: Plant, law: str, gains: Sequence[Gains], x0: Sequence[float],
            duration: float, control_rate: float = 1000.0, physics_dt: float = 1e-3,
            disturbance: Disturbance | Sequence[Disturbance] | None = None,
            band: float = SETTLE_BAND) -> BatchResult:
    """Run every gain set from x0; metrics as ``core.metrics`` computes them, online.

    ``disturbance`` is one for all runs or one per run (to score a set over several seeds).
    """
    n = len(gains)
    g = stack_gains(gains)
    core = make_core(NUMPY_OPS, plant, law, g)
    period = 1.0 / control_rate
    substeps = max(1, round(period / physics_dt))
    h = period / substeps
    steps = int(round(duration * control_rate)) + 1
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
    return BatchResult(settle, peak, tv / max(duration, period), tail, np.stack(x, axis=1),
                       np.where(finite, iae, np.inf))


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
