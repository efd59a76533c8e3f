"""Search over a law's gains: how the TUNED sets in control/presets.py were found.

``python -m fdtsmc_ros.studies.tune tora FDTSMC13`` reruns a differential evolution (DE);
``--gens 0`` polishes the recommended set with a (1+lambda) evolution strategy instead, and
``--z-max`` lets z_max move in [1, 1.5] (the paper's structure is z_max = 1). use_zdot stays
False. Positive gains move in log space inside wide boxes, exponents linearly inside
(1, 2] and rho in [0.3, 0.95], so every candidate passes ``control.gains.validate``. The cost
is the settling time (mean over disturbance seeds or perturbed initial states), with
unsettled runs ranked by how far out they end, plus small effort and IAE terms. The
starting set competes in the population, so the search never ends worse than it began.
Runs are batched (``studies.batch``) at a coarse control rate. The winner is re-checked at
1 kHz with the scalar ``sim.simulate`` path (``verify``) before anything is quoted.

The DE is plain rand/1/bin (Storn and Price 1997) in numpy rather than scipy. The search
is only needed to regenerate presets, and a short loop keeps the package's dependencies
as they are.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
import sys
import time

import numpy as np

from fdtsmc_ros.control.gains import Gains, rules_for, validate
from fdtsmc_ros.control.laws import make_law
from fdtsmc_ros.control.presets import CARTPOLE_X0, TORA_X0, recommended
from fdtsmc_ros.model.disturbance import Disturbance
from fdtsmc_ros.model.plants import PAPER_DISTURBANCE_BOUND, CartPole, Tora
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.sim.metrics import metrics
from fdtsmc_ros.sim.simulate import simulate
from fdtsmc_ros.studies.batch import rollout

# Log-space search boxes: wide enough to hold the printed values with room either side.
BOXES = {
    'tora': {
        'lambda1': (0.05, 1000),
        'lambda2': (0.05, 100),
        'lambda3': (0.05, 50),
        'lambda4': (0.01, 50),
        'k1': (0.01, 10),
        'k2': (0.01, 10),
        'K': (0.01, 5),
        'phi1': (0.05, 10),
        'phi_z': (0.02, 100),
    },
    'cartpole': {
        'lambda1': (0.1, 30),
        'lambda2': (0.1, 30),
        'lambda3': (0.05, 30),
        'lambda4': (0.05, 30),
        'k1': (0.05, 30),
        'k2': (0.05, 30),
        'K': (0.05, 20),
        'phi1': (0.1, 20),
        'phi_z': (0.1, 50),
    },
}

# Exponents move in linear space, inside (1, 2] so that every law's rule holds; rho in (0, 1).
# rho below 0.3 makes k2 sig^rho nearly a relay: it chatters at 1 kHz (TV 1144 seen).
EXPONENTS = {
    'gamma1': (1.01, 2.0),
    'gamma2': (1.01, 2.0),
    'gamma3': (1.01, 2.0),
    'gamma4': (1.01, 2.0),
    'rho': (0.3, 0.95),
}
# z_max = 1 is the paper's structure; searched only with --z-max (pi/2 caps sin x3).
Z_MAX_BOX = (1.0, 1.5)


@dataclass(frozen=True)
class Problem:
    """Where and how a law is scored while tuning."""

    system: str
    law: str
    duration: float
    control_rate: float
    peak_cap: float  # effort above this costs extra (TORA: printed sets peak at 2-2.5)
    tv_weight: float

    @property
    def plant(self):
        return CartPole() if self.system == 'cartpole' else Tora()

    @property
    def x0(self):
        return CARTPOLE_X0 if self.system == 'cartpole' else TORA_X0

    seeds: tuple[int, ...] = (0,)
    x1_scales: tuple[float, ...] = (1.0,)  # x0[0] multipliers: score near, not only at, x0


PROBLEMS = {
    # Settling of a bang-bang cart is sensitive to the exact switching: score x1(0) = 1 +- 5 %.
    'tora': dict(
        duration=45.0, control_rate=200.0, peak_cap=3.0, tv_weight=0.05, x1_scales=(1.0, 0.95, 1.05)
    ),
    # Disturbance-driven cart wander decides cart-pole settling: score the mean over 4 seeds.
    'cartpole': dict(
        duration=15.0, control_rate=500.0, peak_cap=40.0, tv_weight=0.02, seeds=(0, 1, 2, 3)
    ),
}


def problem(system: str, law: str) -> Problem:
    return Problem(system, law, **PROBLEMS[system])


def tunable(system: str, law: str, exponents: bool = True, z_max: bool = False) -> list[str]:
    """The gains this law reads that the search moves (u_max never; z_max on request)."""
    rules = rules_for(system, law)
    names = [name for name in BOXES[system] if name in rules]
    if exponents:
        names += [name for name in EXPONENTS if name in rules]
    if z_max:
        names.append('z_max')
    return names


def _box(system: str, name: str) -> tuple[float, float, bool]:
    """(lo, hi, log-scaled) search interval of one gain."""
    if name in EXPONENTS:
        return (*EXPONENTS[name], False)
    if name == 'z_max':
        return (*Z_MAX_BOX, False)
    return (*BOXES[system][name], True)


def cost(p: Problem, gains: list[Gains]) -> np.ndarray:
    """Settling time (s), mean over seeds; unsettled runs cost duration + 10 x tail excursion."""
    bound = PAPER_DISTURBANCE_BOUND if p.system == 'cartpole' else 0.0
    cases = [(s, a) for s in p.seeds for a in p.x1_scales]
    dists = [Disturbance(bound, s) for s, _ in cases for _ in gains]
    x0s = np.array([(p.x0[0] * a, *p.x0[1:]) for _, a in cases for _ in gains])
    r = rollout(
        p.plant,
        p.law,
        list(gains) * len(cases),
        x0s,
        p.duration,
        p.control_rate,
        1.0 / p.control_rate,
        dists,
    )
    c = np.where(
        np.isnan(r.settle_time_s), p.duration + 10.0 * np.minimum(r.tail_max, 10.0), r.settle_time_s
    )
    c = c + 5.0 * np.maximum(0.0, r.peak_effort - p.peak_cap) + p.tv_weight * r.effort_tv_per_s
    # Settling moves in steps of a half oscillation; the IAE term orders sets within a step.
    c = c + 0.02 * r.iae
    c = np.where(np.isfinite(c), c, 1e6)
    return c.reshape(len(cases), len(gains)).mean(axis=0)


def de_minimise(
    fun,
    lo: np.ndarray,
    hi: np.ndarray,
    x0: np.ndarray | None = None,
    pop: int = 48,
    gens: int = 40,
    seed: int = 0,
    f: float = 0.7,
    cr: float = 0.9,
    log=None,
) -> tuple[np.ndarray, float, list[float]]:
    """rand/1/bin DE on a box; ``fun(X)`` scores a whole (pop, dim) population at once."""
    rng = np.random.default_rng(seed)
    dim = len(lo)
    x = lo + (hi - lo) * rng.random((pop, dim))
    if x0 is not None:  # the starting set competes too: the search cannot end worse
        x[0] = np.clip(x0, lo, hi)
    fx = fun(x)
    history = [float(fx.min())]
    for gen in range(gens):
        x, fx = de_generation(fun, x, fx, lo, hi, rng, f, cr)
        history.append(float(fx.min()))
        if log:
            log(f'gen {gen + 1}/{gens}: best {fx.min():.3f}')
    i = int(np.argmin(fx))
    return x[i].copy(), float(fx[i]), history


def de_generation(fun, x, fx, lo, hi, rng, f: float = 0.7, cr: float = 0.9):
    """One rand/1/bin generation; returns new arrays (the caller's stay as they were)."""
    pop, dim = x.shape
    idx = np.array(
        [rng.choice([j for j in range(pop) if j != i], 3, replace=False) for i in range(pop)]
    )
    mutant = x[idx[:, 0]] + f * (x[idx[:, 1]] - x[idx[:, 2]])
    cross = rng.random((pop, dim)) < cr
    cross[np.arange(pop), rng.integers(0, dim, pop)] = True
    trial = np.clip(np.where(cross, mutant, x), lo, hi)
    ft = fun(trial)
    better = ft <= fx
    x, fx = x.copy(), fx.copy()
    x[better], fx[better] = trial[better], ft[better]
    return x, fx


def es_refine(
    fun,
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lam: int = 32,
    rounds: int = 10,
    sigma: float = 0.15,
    seed: int = 0,
    log=None,
) -> tuple[np.ndarray, float]:
    """Elitist (1+lambda) evolution strategy around x0, step halved after a failed round.

    DE explores; this polishes a set the DE found, where its rugged cost has plateaus.
    """
    rng = np.random.default_rng(seed)
    best = np.clip(x0, lo, hi)
    fbest = float(fun(best[None, :])[0])
    for r in range(rounds):
        trial = np.clip(
            best + sigma * (hi - lo) / 4.0 * rng.standard_normal((lam, len(x0))), lo, hi
        )
        ft = fun(trial)
        i = int(np.argmin(ft))
        if ft[i] < fbest:
            best, fbest = trial[i].copy(), float(ft[i])
        else:
            sigma *= 0.5
        if log:
            log(f'es round {r + 1}/{rounds}: best {fbest:.3f} (sigma {sigma:.3f})')
    return best, fbest


class GainSpace:
    """Maps DE vectors to Gains: log space for gains, linear for exponents."""

    def __init__(
        self,
        system: str,
        names: list[str],
        start: Gains,
        extra: dict[str, tuple[float, float, bool]] | None = None,
    ) -> None:
        self.names = names
        self.start = start
        self.boxes = [(extra or {}).get(n) or _box(system, n) for n in names]
        self.logs = [b[2] for b in self.boxes]
        self.lo = np.array([math.log(b[0]) if b[2] else b[0] for b in self.boxes])
        self.hi = np.array([math.log(b[1]) if b[2] else b[1] for b in self.boxes])

    def encode(self, values: dict[str, float]) -> np.ndarray:
        return np.array(
            [math.log(values[n]) if lg else values[n] for n, lg in zip(self.names, self.logs)]
        )

    def decode(self, row: np.ndarray) -> dict[str, float]:
        return {n: float(math.exp(c) if lg else c) for n, c, lg in zip(self.names, row, self.logs)}

    def gains(self, rows: np.ndarray) -> list[Gains]:
        return [
            self.start.with_values(
                **{k: v for k, v in self.decode(r).items() if hasattr(self.start, k)}
            )
            for r in rows
        ]


def differential_evolution(
    p: Problem,
    start: Gains,
    pop: int = 48,
    gens: int = 40,
    seed: int = 0,
    log=None,
    z_max: bool = False,
) -> tuple[Gains, float, list[float]]:
    """DE over the law's tunable gains, the printed/recommended set seeding the population."""
    names = tunable(p.system, p.law, z_max=z_max)
    space = GainSpace(p.system, names, start)
    x0 = space.encode({n: getattr(start, n) for n in names})

    def fun(x):
        return cost(p, space.gains(x))

    if gens > 0:
        best, c, history = de_minimise(fun, space.lo, space.hi, x0, pop, gens, seed, log=log)
    else:  # polish only
        best, c = es_refine(fun, x0, space.lo, space.hi, pop, 12, seed=seed, log=log)
        history = [c]
    g = space.gains(best[None, :])[0]
    return validate(p.system, p.law, _rounded(g, names, start)), c, history


def _rounded(g: Gains, names: list[str], start: Gains | None = None) -> Gains:
    """Three significant figures for typed gains; untouched exponents keep exact fractions.

    (TORA FDTSMC12 settling moved 2.4 s when 21/19 was rounded to 1.11.)
    """
    out = {}
    for n in names:
        v = getattr(g, n)
        if n in EXPONENTS and start is not None and abs(v - getattr(start, n)) < 1e-9:
            out[n] = getattr(start, n)
        else:
            out[n] = float(f'{v:.4g}' if n in EXPONENTS else f'{v:.3g}')
    return g.with_values(**out)


def verify(system: str, law: str, g: Gains, duration: float, seed: int = 0) -> dict:
    """The 1 kHz scalar-path metrics that presets and the README quote."""
    plant = CartPole() if system == 'cartpole' else Tora()
    x0 = CARTPOLE_X0 if system == 'cartpole' else TORA_X0
    dist = Disturbance(PAPER_DISTURBANCE_BOUND, seed) if system == 'cartpole' else None
    m = metrics(simulate(plant, make_law(plant, law, g), x0, duration, disturbance=dist))
    return {
        'settle_time_s': m.settle_time_s,
        'peak_effort': m.peak_effort,
        'effort_tv_per_s': m.effort_tv_per_s,
    }


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    ap.add_argument('system', choices=('cartpole', 'tora'))
    ap.add_argument('law', choices=('FDTSMC12', 'FDTSMC13', 'NDTSMC'))
    ap.add_argument('--pop', type=int, default=48)
    ap.add_argument('--gens', type=int, default=40, help='0: (1+pop)-ES polish instead of DE')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--z-max', action='store_true', help='search z_max in [1, 1.5] too')


def run(args: argparse.Namespace) -> int:
    p = problem(args.system, args.law)
    start = recommended(args.system, args.law)[1]
    t0 = time.time()
    best, c, _ = differential_evolution(
        p,
        start,
        args.pop,
        args.gens,
        args.seed,
        log=lambda s: print(s, file=sys.stderr),
        z_max=args.z_max,
    )
    names = tunable(args.system, args.law, z_max=args.z_max)
    print(f'# {args.system} {args.law}: cost {c:.3f} in {time.time() - t0:.0f} s')
    print('Gains(' + ', '.join(f'{n}={getattr(best, n)!r}' for n in names) + ')')
    dur = 80.0 if args.system == 'tora' else 20.0
    print('# 1 kHz verify:', verify(args.system, args.law, best, dur))
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.studies.tune', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
