"""Why the printed TORA sets need 46-56 s: the measurements the README quotes.

``python -m fdtsmc_ros.studies.why_tora`` prints, for each set, the settling time, how often
z sits at its bound, how far the rotor lags z, and the same set with the z' term kept.

The argument it supports: the cart is reached only through eps sin x3, and x3 is steered
to z with |z| <= z_max = 1, so the force on the cart is at most eps sin 1 = 0.084. Even a
bang-bang force of that size, always against x2, shrinks the cart amplitude only by
2 F / pi = 0.054 per second (Coulomb-damped oscillator, omega = 1), so 1 -> 0.02 takes
18 s at best. And z = sat(sigma1 / phi_z) with sigma1 = x2 + ... carries x2 with a plus
sign: a rotor that tracked z exactly would pump energy into the cart (linearised: damping
-eps / phi_z). All the damping comes from the rotor's lag behind z, which is why keeping
z' (tighter tracking) makes every set slower.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from fdtsmc_ros.control.laws import make_law
from fdtsmc_ros.control.presets import TORA_X0, TUNED, as_printed
from fdtsmc_ros.model.plants import Tora
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.sim.metrics import metrics
from fdtsmc_ros.sim.simulate import simulate

EPS = 0.1


def bang_bang_bound(a0: float = 1.0, band: float = 0.02, z_max: float = 1.0) -> float:
    """Seconds for the best |force| <= eps sin z_max against x2 to bring amplitude a0 to band."""
    return (a0 - band) / (2.0 * EPS * math.sin(z_max) / math.pi)


def lag_s(t: np.ndarray, z: np.ndarray, x3: np.ndarray, max_lag: float = 3.0) -> float:
    """Shift (s) that best aligns x3 behind z over the first 20 s (cross-correlation)."""
    dt = t[1] - t[0]
    n = int(20.0 / dt)
    zz, xx = z[:n] - z[:n].mean(), x3[:n] - x3[:n].mean()
    best, arg = -np.inf, 0
    for s in range(0, int(max_lag / dt), max(1, int(0.01 / dt))):
        c = float(np.dot(zz[: n - s], xx[s:n]))
        if c > best:
            best, arg = c, s
    return arg * dt


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.nonzero(mask)[0]
    return float(t[idx[0]]) if idx.size else None


def measure(law: str, g, duration: float = 80.0) -> dict:
    plant = Tora()
    r = simulate(plant, make_law(plant, law, g), TORA_X0, duration)
    rz = simulate(plant, make_law(plant, law, g.with_values(use_zdot=True)), TORA_X0, duration)
    x = r.x
    power = EPS * x[:, 1] * np.sin(x[:, 2])
    amp = np.hypot(x[:, 0], x[:, 1])
    early = r.t < 20.0
    return {
        'settle_s': metrics(r).settle_time_s,
        't_cart_amp_below_0.3': _first(r.t, amp < 0.3),
        't_cart_amp_below_0.02': _first(r.t, amp < 0.02),
        'z_at_bound_0_20s': float(np.mean(np.abs(r.z[early]) >= 0.999 * g.z_max)),
        'rotor_lag_s': float(lag_s(r.t, r.z, x[:, 2])),
        'mean_cart_power_0_20s': float(power[r.t < 20].mean()),
        'max_abs_x3': float(np.abs(x[:, 2]).max()),
        'settle_s_with_zdot': metrics(rz).settle_time_s,
        'cart_amplitude_at_40s_with_zdot': float(np.hypot(*rz.x[int(40 * 1000), :2])),
    }


def sensitivity(law: str, g, scales=(0.9, 0.95, 1.0, 1.05, 1.1), duration: float = 60.0):
    """Settling from x1(0) = scale (1 kHz): a bang-bang cart settles in half-cycle steps."""
    plant = Tora()
    out = {}
    for a in scales:
        r = simulate(plant, make_law(plant, law, g), (a, *TORA_X0[1:]), duration)
        out[a] = metrics(r).settle_time_s
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No options: the study is fixed (the printed and tuned TORA sets)."""


def run(args: argparse.Namespace) -> int:
    print(
        f'bang-bang bound, |z| <= 1: {bang_bang_bound():.1f} s; '
        f'|z| <= pi/2: {bang_bang_bound(z_max=math.pi / 2):.1f} s'
    )
    rows = [(law, 'printed', as_printed('tora', law)) for law in ('NDTSMC', 'FDTSMC12', 'FDTSMC13')]
    rows += [(law, 'tuned', TUNED['tora'][law]) for law in TUNED['tora']]
    for law, label, g in rows:
        if g is None:
            continue
        m = measure(law, g)
        print(law, label, {k: (round(v, 4) if isinstance(v, float) else v) for k, v in m.items()})
    for law, g in TUNED['tora'].items():
        print(law, 'tuned, settle (s) by x1(0):', sensitivity(law, g))
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.studies.why_tora', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
