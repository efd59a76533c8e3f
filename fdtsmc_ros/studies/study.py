"""``fdtsmc study --out DIR``: every law the package ships, on the same drawn family of rigs.

Rows: printed FDTSMC12, printed FDTSMC13, the shipped rig defaults (config/rig.yaml),
NDTSMC (printed FDTSMC13's gains, presets) and LQR (Q = diag(100, 1, 10, 1), R = 0.1);
columns: first difference, low-pass and the observer. Every row runs on the rig's
controller settings (rate, encoders, effort limit, engage and track limits from
config/rig.yaml); only the rig defaults row carries its remedies (friction compensation,
cart integral, the observer's disturbance-force cancellation and its tuned Kalman gain; the
compensation's on-line adaptation only in the observer column, since it reads the
observer's force). The other rows' observer assumes 1 N of force its model misses. Each
cell is the distribution over the same 48 plants drawn from config/rig_family.yaml with seed 0
(``--quick``: 4 plants, 10 s), 60 s each, through
``studies.batch.rig_rollout`` (ControlCore's arithmetic on arrays, 1 ms RK4, the plant with
friction, actuator delay and lag, encoder zeros off-centre): the same check ``fdtsmc tune``
quotes. The rig goal: all survive 60 s, >= 90 % tight over the last 30 s (pole within 2
counts, cart within 3 cm, sum abs(du) <= 50 N/s), no fewer tight than LQR.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from fdtsmc_ros.control.gains import Gains
from fdtsmc_ros.control.presets import PRINTED
from fdtsmc_ros.model.family import load_family
from fdtsmc_ros.runs.progress import Progress
from fdtsmc_ros.studies.tune_family import (
    LQR_BASELINE,
    STUDY_SEED,
    Evaluator,
    read_params,
    summary,
)

PLANTS, DURATION = 48, 60.0
QUICK_PLANTS, QUICK_DURATION = 4, 10.0
ESTIMATOR_COLUMNS = ('first_difference', 'lowpass', 'observer')
REMEDIES = (
    'friction_coulomb',
    'friction_viscous',
    'friction_adapt',
    'cart_integral',
    'observer_disturbance',
)
# The observer's Kalman gain for a row without remedies: the rms force its model misses is
# then the family's whole cart friction (0-1.5 N). A tuned file's own value trusts a model
# whose friction it compensates (FDTSMC13's 0.068 N drops LQR on 12 of the 48 rigs).
BARE_OBSERVER_FORCE = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', required=True, type=Path, help='output directory')
    parser.add_argument(
        '--quick', action='store_true', help=f'{QUICK_PLANTS} plants, {QUICK_DURATION:g} s runs'
    )
    parser.add_argument(
        '--params',
        type=Path,
        default=None,
        help='rig defaults to compare (default: the package config/rig.yaml)',
    )
    parser.add_argument('--family', type=Path, default=None, help='rig family YAML')
    parser.add_argument('--workers', type=int, default=2, help='local processes (2)')
    parser.add_argument('--no-figures', action='store_true', help='table and JSON only')


def _gains(g: Gains) -> dict[str, Any]:
    d = g.as_dict()
    d.pop('u_max')  # every row drives the same rig: its effort limit
    d['lqr_q'] = list(d['lqr_q'])
    return d


def rows(rig: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(label, parameter overrides) of the table's rows, on the rig's settings."""
    off = {**{k: 0.0 for k in REMEDIES}, 'observer_force': BARE_OBSERVER_FORCE}
    return [
        ('printed FDTSMC12', {'law': 'FDTSMC12', **_gains(PRINTED['cartpole']['FDTSMC12']), **off}),
        ('printed FDTSMC13', {'law': 'FDTSMC13', **_gains(PRINTED['cartpole']['FDTSMC13']), **off}),
        (f'rig defaults ({rig["law"]})', {}),
        ('NDTSMC', {'law': 'NDTSMC', **_gains(PRINTED['cartpole']['FDTSMC13']), **off}),
        ('LQR', {**LQR_BASELINE, **off}),
    ]


def compute(
    quick: bool = False,
    params: Path | None = None,
    family: Path | None = None,
    workers: int = 2,
    show_progress: bool = True,
) -> dict[str, Any]:
    from fdtsmc_ros.params.resources import config_file

    rig = read_params(params or config_file('rig'))
    fam = load_family(family)
    n, duration = (QUICK_PLANTS, QUICK_DURATION) if quick else (PLANTS, DURATION)
    cases = fam.sample(n, STUDY_SEED)
    table_rows = rows(rig)
    sets, where = [], []
    for label, over in table_rows:
        for est in ESTIMATOR_COLUMNS:
            cell = {**rig, **over, 'estimator': est}
            if est != 'observer':
                cell['friction_adapt'] = 0.0  # the adaptation reads the observer's force
            sets.append(cell)
            where.append((label, est))
    bar = Progress(len(sets), 'study') if show_progress else None
    executor = None
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        import multiprocessing

        executor = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('spawn'))
    try:
        # One task per law and estimator: a batch shares both.
        res = Evaluator(executor, cases, duration, 1, bar).results(sets)
    finally:
        if executor is not None:
            executor.shutdown()
    if bar:
        bar.close()
    table: dict[str, Any] = {
        'plants': n,
        'seed': STUDY_SEED,
        'duration_s': duration,
        'rig_params': str(params or 'config/rig.yaml'),
        'rows': {},
    }
    for i, (label, est) in enumerate(where):
        table['rows'].setdefault(label, {})[est] = summary(res, i)
    lqr = table['rows']['LQR']
    rig_label = table_rows[2][0]
    mine = table['rows'][rig_label][rig.get('estimator', 'first_difference')]
    same = lqr[rig.get('estimator', 'first_difference')]
    table['goal'] = {
        'estimator': rig.get('estimator', 'first_difference'),
        'all_survive': mine['survived'] == n,
        'tight_fraction': mine['tight'] / n,
        'at_least_90_percent_tight': mine['tight'] >= 0.9 * n,
        'no_fewer_tight_than_lqr': mine['tight'] >= same['tight'],
    }
    table['raw'] = {
        f'{label} | {est}': {k: np.asarray(v[i]).tolist() for k, v in res.items()}
        for i, (label, est) in enumerate(where)
    }
    return table


def _cell(s: dict) -> str:
    p, c, t = s['pole_counts'], s['cart_m'], s['tv_per_s']

    def w(d, scale=1.0, digits=1):
        return 'fell' if d['worst'] is None else f'{d["worst"] * scale:.{digits}f}'

    return (
        f'{s["survived"]}/{s["plants"]} | {s["tight"]}/{s["plants"]} | '
        f'{p["median"]:.1f} / {w(p)} | {100 * c["median"]:.1f} / {w(c, 100)} | '
        f'{t["median"]:.0f} / {w(t, digits=0)}'
    )


def markdown(table: dict) -> str:
    n, d = table['plants'], table['duration_s']
    lines = [
        '# Rig family study',
        '',
        f'{n} plants drawn from config/rig_family.yaml (seed {table["seed"]}), '
        f"{d:g} s each from a pole inside the engage window; the rig's controller "
        f'settings from {table["rig_params"]}. Tight: over the last '
        f'{min(30.0, d / 2):g} s the pole within 2 counts, the cart within 3 cm and '
        'sum abs(du) <= 50 N/s. Medians and worsts over the plants (worst "fell" when '
        'some plant fell).',
        '',
        '| law | rates | survived | tight | pole counts median / worst '
        '| cart cm median / worst | sum abs(du) N/s median / worst |',
        '|---|---|---|---|---|---|---|',
    ]
    for label, cols in table['rows'].items():
        for est, s in cols.items():
            lines.append(f'| {label} | {est} | {_cell(s)} |')
    g = table['goal']
    lines += [
        '',
        f'Goal for the rig defaults ({g["estimator"]}): all survive: '
        f'{"yes" if g["all_survive"] else "no"}; tight {100 * g["tight_fraction"]:.0f} % '
        f'(>= 90 %: {"yes" if g["at_least_90_percent_tight"] else "no"}); no fewer '
        f'tight than LQR: {"yes" if g["no_fewer_tight_than_lqr"] else "no"}.',
    ]
    return '\n'.join(lines) + '\n'


def figure(out: Path, table: dict) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 5))
    labels = list(table['raw'])
    keys = (
        ('pole_counts', 1.0, 'max |pole| (counts)', 2.0),
        ('cart_m', 100.0, 'max |cart| (cm)', 3.0),
        ('tv_per_s', 1.0, 'sum |du| per s (N/s)', 50.0),
    )
    for ax, (k, scale, name, goal) in zip(axes, keys):
        data = []
        for lab in labels:
            r = table['raw'][lab]
            v = np.array(r[k], dtype=float) * scale
            data.append(np.where(np.array(r['survived']), v, np.nan))
        ax.boxplot(
            [d[np.isfinite(d)] if np.isfinite(d).any() else [np.nan] for d in data],
            orientation='horizontal',
            tick_labels=labels if ax is axes[0] else [''] * len(labels),
        )
        ax.axvline(goal, color='k', ls=':', lw=1)
        ax.set(xscale='log', xlabel=name + ' (survivors)')
        ax.grid(alpha=0.3)
    axes[0].tick_params(axis='y', labelsize=7)
    fig.suptitle(f'Rig family: {table["plants"]} plants, seed {table["seed"]}')
    fig.tight_layout()
    path = out / 'study_family.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    table = compute(args.quick, args.params, args.family, args.workers)
    (out / 'study.json').write_text(json.dumps(table, indent=2) + '\n')
    md = markdown(table)
    (out / 'study.md').write_text(md)
    if not args.no_figures:
        figure(out, table)
    print(md)
    print(f'wrote {out / "study.json"}, {out / "study.md"}')
    return 0
