"""``fdtsmc study --out DIR``: the cart-pole as the rig senses it, at control rates 50-1000 Hz.

Table 1 plant (L = 0.175 m, m_c = 0.411 kg, m_p = 0.078 kg), both axes through 500
count/rev encoders (``core.simulate.rig_sensing``), 30 s from a 0.1 rad pole angle. Side by
side: the printed gains with the paper's sensing (floor quantiser, first differences), the
recommended rig defaults (``presets.RIG``, ``RIG_SENSING``), and LQR under both sensings.
Pass/fail is the goal of the issue: after 20 s the pole within +-2 counts and the cart
within +-3 cm, sum |du| <= 300 N/s over the run, |u| <= 40 N, and no worse than LQR
under the same sensing.

``rig_rollout`` is the batched twin of ``core.simulate`` with the encoder and estimator in
the loop; ``optimise`` is the search that produced the rig defaults.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Sequence

import numpy as np

from fdtsmc_ros.core.gains import Gains, validate
from fdtsmc_ros.core.integrate import rk4_scalar
from fdtsmc_ros.core.laws import NUMPY_OPS, make_core, make_law
from fdtsmc_ros.core.metrics import limit_cycle, metrics
from fdtsmc_ros.core.plants import CartPole
from fdtsmc_ros.core.presets import PRINTED, RIG, RIG_RATE_HZ, RIG_SENSING, recommended
from fdtsmc_ros.core.simulate import RIG_PULLEY_RADIUS, Run, rig_sensing, simulate
from fdtsmc_ros.paper.progress import Progress

RIG_PLANT = CartPole(m_c=0.411, m_p=0.078, L=0.175)
RATES = (50, 100, 200, 500, 1000)
X0 = (0.1, 0.0, 0.0, 0.0)
DURATION = 30.0
AFTER = 20.0
CPR = 500
POLE_COUNT = 2.0 * math.pi / CPR
GOAL = {'pole_counts': 2.0, 'cart_m': 0.03, 'tv_per_s': 300.0, 'u_max': 40.0}
FELL = 0.6  # rad: past this the pole is down for any law here
PAPER_SENSING = {'centred': False, 'estimator': 'first_difference', 'tau': 0.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', required=True, type=Path, help='output directory')
    parser.add_argument('--quick', action='store_true', help='6 s runs at 100 and 500 Hz')
    parser.add_argument('--no-figures', action='store_true', help='table and JSON only')


def rig_run(law: str, gains: Gains, rate: float, sensing: dict, duration: float = DURATION,
            x0: Sequence[float] = X0, progress=None) -> Run:
    """One scalar-path run on the rig plant (``core.simulate``), stopped if the pole falls."""
    s = rig_sensing(cpr=CPR, centred=sensing['centred'], estimator=sensing['estimator'],
                    tau=sensing['tau'])
    return simulate(RIG_PLANT, make_law(RIG_PLANT, law, gains), x0, duration, rate,
                    physics_dt=1e-3, sensing=s, stop=lambda x: abs(x[0]) > FELL,
                    progress=progress)


def score(run: Run, duration: float = DURATION, after: float = AFTER) -> dict:
    """The study's numbers for one run; the window is t >= after (or the last third if short)."""
    fell = bool(run.t[-1] < duration - 1.5 * run.control_dt)
    start = after if duration > after else duration * 2.0 / 3.0
    tail = run.t >= start
    m = metrics(run)
    pole = float(np.abs(run.x[tail, 0]).max()) / POLE_COUNT if not fell else None
    cart = float(np.abs(run.x[tail, 2]).max()) if not fell else None
    lc = limit_cycle(run.t, run.x, window=min(10.0, duration / 3.0))
    out = {'fell': fell, 'pole_counts_after_20s': pole, 'cart_m_after_20s': cart,
           'limit_cycle_pole_rad': lc[0], 'limit_cycle_cart_m': lc[1],
           'effort_tv_per_s': m.effort_tv_per_s, 'peak_effort': m.peak_effort}
    out['meets_goal'] = (not fell and pole <= GOAL['pole_counts'] and cart <= GOAL['cart_m']
                         and m.effort_tv_per_s <= GOAL['tv_per_s']
                         and m.peak_effort <= GOAL['u_max'] + 1e-9)
    return out


def configurations() -> list[tuple[str, str, Gains, dict]]:
    """(label, law, gains, sensing) rows of the study."""
    rig_law = next(iter(RIG))
    return [
        ('printed FDTSMC12, paper sensing', 'FDTSMC12', PRINTED['cartpole']['FDTSMC12'],
         PAPER_SENSING),
        ('printed FDTSMC13, paper sensing', 'FDTSMC13', PRINTED['cartpole']['FDTSMC13'],
         PAPER_SENSING),
        ('LQR, paper sensing', 'LQR', recommended('cartpole', 'LQR')[1], PAPER_SENSING),
        (f'printed {rig_law}, rig sensing', rig_law, PRINTED['cartpole'][rig_law], RIG_SENSING),
        (f'recommended {rig_law}, rig sensing', rig_law, RIG[rig_law], RIG_SENSING),
        ('LQR, rig sensing', 'LQR', recommended('cartpole', 'LQR')[1], RIG_SENSING),
    ]


def compute(quick: bool = False, show_progress: bool = True) -> tuple[dict, dict]:
    rates = (100, 500) if quick else RATES
    duration = 6.0 if quick else DURATION
    configs = configurations()
    bar = Progress(duration * len(rates) * len(configs)) if show_progress else None
    table: dict = {}
    runs: dict = {}
    for label, law, g, sensing in configs:
        table[label] = {'law': law, 'sensing': sensing, 'rates': {}}
        for rate in rates:
            state = {'t': 0.0}

            def tick(t, state=state, label=label):
                if bar:
                    bar.advance(t - state['t'], label)
                state['t'] = t
            r = rig_run(law, g, rate, sensing, duration, progress=tick)
            if bar:
                bar.advance(duration - state['t'])
            table[label]['rates'][str(rate)] = score(r, duration)
            runs[(label, rate)] = r
    if bar:
        bar.close()
    rec = next(lab for lab in table if lab.startswith('recommended'))
    for rate in map(str, rates):
        mine, lqr = table[rec]['rates'][rate], table['LQR, rig sensing']['rates'][rate]
        pole_ok = lqr['fell'] or (mine['pole_counts_after_20s']
                                  <= max(lqr['pole_counts_after_20s'], 1.0))
        mine['no_worse_than_lqr'] = not mine['fell'] and (
            lqr['fell'] or (mine['cart_m_after_20s'] <= lqr['cart_m_after_20s'] and pole_ok))
    return table, runs


def _f(v, scale=1.0, d=2):
    return '-' if v is None else f'{v * scale:.{d}f}'


def markdown(table: dict, quick: bool) -> str:
    lines = ['# Realistic sensing study', '',
             f'Rig plant (Table 1), 500 count/rev on both axes, pulley radius '
             f'{RIG_PULLEY_RADIUS * 1000:g} mm, from x1 = 0.1 rad for '
             f'{6 if quick else 30} s. Rig sensing: {json.dumps(RIG_SENSING)}; paper '
             'sensing: floor quantiser, first differences. Goal: pole within 2 counts and cart '
             'within 3 cm after 20 s, sum abs(du) <= 300 N/s, abs(u) <= 40 N.', '',
             '| configuration | rate (Hz) | pole (counts) | cart (cm) | cart limit cycle (cm) '
             '| sum abs(du)/s | peak abs(u) | goal |',
             '|---|---|---|---|---|---|---|---|']
    for label, row in table.items():
        for rate, s in row['rates'].items():
            if s['fell']:
                lines.append(f'| {label} | {rate} | fell | | | | | no |')
                continue
            goal = 'yes' if s['meets_goal'] else 'no'
            if 'no_worse_than_lqr' in s:
                goal += ', <= LQR' if s['no_worse_than_lqr'] else ', worse than LQR'
            lines.append(f"| {label} | {rate} | {_f(s['pole_counts_after_20s'], d=1)} "
                         f"| {_f(s['cart_m_after_20s'], 100)} "
                         f"| {_f(s['limit_cycle_cart_m'], 100)} "
                         f"| {_f(s['effort_tv_per_s'], d=0)} | {_f(s['peak_effort'], d=1)} "
                         f'| {goal} |')
    return '\n'.join(lines) + '\n'


def figure(out: Path, table: dict, runs: dict) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    rates = sorted({int(r) for row in table.values() for r in row['rates']})
    for label, row in table.items():
        cart = [np.nan if row['rates'][str(r)]['fell'] else
                100 * row['rates'][str(r)]['cart_m_after_20s'] for r in rates]
        tv = [row['rates'][str(r)]['effort_tv_per_s'] for r in rates]
        axes[0, 0].plot(rates, cart, 'o-', label=label)
        axes[0, 1].plot(rates, tv, 'o-', label=label)
    axes[0, 0].axhline(3.0, color='k', ls=':', lw=1)
    axes[0, 1].axhline(300.0, color='k', ls=':', lw=1)
    axes[0, 0].set(xscale='log', yscale='log', xlabel='control rate (Hz)',
                   ylabel='max |cart| after 20 s (cm)')
    axes[0, 1].set(xscale='log', yscale='log', xlabel='control rate (Hz)',
                   ylabel='sum |du| per s (N/s)')
    axes[0, 0].legend(fontsize=7)
    rate = RIG_RATE_HZ if any((lab, RIG_RATE_HZ) in runs for lab in table) else rates[0]
    for label in table:
        r = runs.get((label, rate))
        if r is None or 'paper sensing' in label:  # their chatter would hide the rest
            continue
        axes[1, 0].plot(r.t, 100 * r.x[:, 2], lw=0.8, label=label)
        axes[1, 1].plot(r.t, r.u, lw=0.6, label=label)
    axes[1, 0].set(xlabel='t (s)', ylabel=f'cart (cm) at {rate} Hz')
    axes[1, 1].set(xlabel='t (s)', ylabel=f'u (N) at {rate} Hz')
    axes[1, 0].legend(fontsize=7)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle('Realistic sensing: 500 count/rev encoders')
    fig.tight_layout()
    path = out / 'study_rates.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    table, runs = compute(args.quick)
    (out / 'study.json').write_text(json.dumps(table, indent=2) + '\n')
    (out / 'study.md').write_text(markdown(table, args.quick))
    if not getattr(args, 'no_figures', False):
        figure(out, table, runs)
    print(f'wrote {out / "study.json"}, {out / "study.md"}')
    return 0


# --- the search behind presets.RIG -------------------------------------------------------

def rig_rollout(law: str, gains: Sequence[Gains], rate: float, centred: bool,
                taus: np.ndarray, x0s: Sequence[Sequence[float]],
                duration: float = DURATION, physics_dt: float = 2.5e-3) -> dict:
    """Batched rig runs, encoders and low-pass rates in the loop; one row per (gains, tau, x0)."""
    from fdtsmc_ros.paper.batch import stack_gains
    n = len(gains)
    g = stack_gains(gains)
    core = make_core(NUMPY_OPS, RIG_PLANT, law, g)
    period = 1.0 / rate
    sub = max(1, round(period / physics_dt))
    h = period / sub
    steps = int(round(duration * rate)) + 1
    qp, qc = POLE_COUNT, POLE_COUNT * RIG_PULLEY_RADIUS
    off = 0.5 if centred else 0.0
    alpha = period / (np.asarray(taus, dtype=float) + period)
    x = [np.array([s[i] for s in x0s], dtype=float) for i in range(4)]
    prev1 = prev3 = None
    v1 = np.zeros(n)
    v3 = np.zeros(n)
    z = np.zeros(n)
    u_prev = None
    tv = np.zeros(n)
    peak = np.zeros(n)
    pole = np.zeros(n)
    cart = np.zeros(n)
    fell = np.zeros(n, dtype=bool)
    after = int(AFTER * rate)
    rates = RIG_PLANT.rates
    with np.errstate(all='ignore'):
        for k in range(steps):
            p1 = np.floor(x[0] / qp + off) * qp
            p3 = np.floor(x[2] / qc + off) * qc
            if prev1 is not None:
                v1 = v1 + ((p1 - prev1) / period - v1) * alpha
                v3 = v3 + ((p3 - prev3) / period - v3) * alpha
            prev1, prev3 = p1, p3
            u, _, _, z = core(p1, v1, p3, v3, z, period)
            u = np.clip(np.nan_to_num(u, nan=0.0), -g.u_max, g.u_max)
            fell |= np.abs(x[0]) > FELL
            u = np.where(fell, 0.0, u)
            peak = np.maximum(peak, np.abs(u))
            if u_prev is not None:
                tv += np.abs(u - u_prev)
            u_prev = u
            if k >= after:
                pole = np.maximum(pole, np.abs(x[0]))
                cart = np.maximum(cart, np.abs(x[2]))
            if k == steps - 1:
                break
            for _ in range(sub):
                x = list(rk4_scalar(rates, x, u, 0.0, 0.0, h, np.sin, np.cos))
                x[0] = np.where(fell, np.clip(x[0], -3.0, 3.0), x[0])
    return {'pole_counts': pole / POLE_COUNT, 'cart_m': cart, 'tv_per_s': tv / duration,
            'peak': peak, 'fell': fell}


def rig_cost(res: dict, lqr_cart: float) -> np.ndarray:
    """Goal ratios (pole, cart, du, and cart vs LQR): mean, plus a steep price past 1."""
    ratios = np.stack([res['pole_counts'] / GOAL['pole_counts'], res['cart_m'] / GOAL['cart_m'],
                       res['tv_per_s'] / GOAL['tv_per_s'], res['cart_m'] / max(lqr_cart, 1e-3)])
    c = ratios.mean(axis=0) + 3.0 * np.maximum(0.0, ratios - 1.0).sum(axis=0)
    return np.where(res['fell'] | ~np.isfinite(c), 100.0, c)


def optimise(law: str = 'FDTSMC13', rate: float = 200.0, pop: int = 40, gens: int = 30,
             seed: int = 0, log=None, physics_dt: float = 2.5e-3) -> tuple[Gains, float, float]:
    """DE over the law's gains and the low-pass tau, centred quantiser, at one rate.

    Scored from +-0.1 rad (the floor quantiser is asymmetric, the centred one is not, but a
    set should not rely on which side the pole starts). Returns (gains, tau, cost).
    """
    from fdtsmc_ros.paper.tune import GainSpace, _rounded, tunable
    start = RIG.get(law, PRINTED['cartpole'][law])
    names = tunable('cartpole', law) + ['tau']
    space = GainSpace('cartpole', names, start, extra={'tau': (0.002, 0.1, True)})
    x0s = [(0.1, 0.0, 0.0, 0.0), (-0.1, 0.0, 0.0, 0.0)]
    lqr_g = recommended('cartpole', 'LQR')[1]
    lqr_cart = max(score(rig_run('LQR', lqr_g, rate, dict(RIG_SENSING, tau=t)))['cart_m_after_20s']
                   or 1.0 for t in (0.01, 0.02, 0.03))

    def fun(xs):
        gs = space.gains(xs)
        taus = np.array([space.decode(r)['tau'] for r in xs])
        m = len(x0s)
        res = rig_rollout(law, [g for g in gs for _ in range(m)], rate, True,
                          np.repeat(taus, m), x0s * len(gs), physics_dt=physics_dt)
        return rig_cost(res, lqr_cart).reshape(len(gs), m).max(axis=1)

    from fdtsmc_ros.paper.tune import de_minimise
    x_init = space.encode({**{n: getattr(start, n) for n in names if n != 'tau'},
                           'tau': RIG_SENSING['tau']})
    best, c, _ = de_minimise(fun, space.lo, space.hi, x_init, pop, gens, seed, log=log)
    g = validate('cartpole', law, _rounded(space.gains(best[None, :])[0], names[:-1], start))
    return g, float(f"{space.decode(best)['tau']:.3g}"), c


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description='search for the rig defaults (presets.RIG)')
    ap.add_argument('--law', default='FDTSMC13', choices=('FDTSMC12', 'FDTSMC13'))
    ap.add_argument('--rate', type=float, default=200.0)
    ap.add_argument('--pop', type=int, default=40)
    ap.add_argument('--gens', type=int, default=30)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--physics-dt', type=float, default=2.5e-3,
                    help='limit cycles depend on it: 1e-3 matches the study')
    a = ap.parse_args(argv)
    g, tau, c = optimise(a.law, a.rate, a.pop, a.gens, a.seed,
                         log=lambda s: print(s, file=sys.stderr), physics_dt=a.physics_dt)
    names = [n for n in g.as_dict() if g.as_dict()[n] != Gains().as_dict()[n]]
    print(f'# {a.law} at {a.rate:g} Hz: cost {c:.3f}, tau {tau}')
    print('Gains(' + ', '.join(f'{n}={getattr(g, n)!r}' for n in names) + ')')
    return 0


if __name__ == '__main__':
    sys.exit(main())
