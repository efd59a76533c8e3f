"""Does re-tuning from identified values work? ``python -m fdtsmc_ros.ident.retune``.

The issue's last goal: a controller re-tuned from identified values (``fdtsmc tune`` on a
family centred on them) performs on the true plant within 10 % of one tuned on the true
values. For each family draw (config/rig_family.yaml, seeded) it

1. runs the 60 s excitation on the draw without ROS (ident.rehearse) and identifies it
   (ident.fit), writing the identified params (``config/rig.yaml`` with the estimate in,
   as ``identify --out`` writes it) and the family ``identify --family-out`` writes
   (centred on the estimate, its 95 % intervals as ranges);
2. writes the same two files with the true values in place of the estimate: the same
   params layout and a family of the same widths, centred on the truth, so the two
   tunes differ only by where they are centred;
3. tunes ``--law`` on each with the same budget and seed (``fdtsmc tune``);
4. scores both winners on the same fresh plants of the *exact* true plant (only encoder
   zeros and the pole's start vary; ``--gens 0``: the params file's own gains, no search)
   and prints the ratio identified / truth. ``--control`` also tunes on the truth with
   another search seed and scores it the same way: the ratio that search noise alone gives.

The tuner's cost is the mean worst goal ratio (lower is better); within 10 % means
ratio <= 1.10. Everything is left in ``--workdir``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
from pathlib import Path
import subprocess
import sys
import tempfile

import yaml

from fdtsmc_ros.ident import report
from fdtsmc_ros.ident.excitation import ExcitationDesign
from fdtsmc_ros.ident.fit import identify
from fdtsmc_ros.ident.rehearse import rehearse
from fdtsmc_ros.model.family import FAMILY_FILE, RigCase, load_family
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.runs.entry import standalone


def exact_family(case: RigCase) -> dict:
    """The package family collapsed onto ``case``'s plant, actuator and delay."""
    fam = yaml.safe_load(config_file(FAMILY_FILE).read_text(encoding='utf-8'))
    p = case.plant
    fam['nominal'] = {**fam['nominal'], 'm_c': float(p.m_c), 'm_p': float(p.m_p), 'L': float(p.L)}
    fam['spread'] = {k: 0.0 for k in fam.get('spread', {})}
    fam['ranges'] = {
        **fam['ranges'],
        **{
            k: [float(v), float(v)]
            for k, v in (
                ('cart_coulomb', p.cart_coulomb),
                ('cart_viscous', p.cart_viscous),
                ('pole_damping', p.pole_damping),
                ('delay', case.delay),
                ('lag', case.lag),
            )
        },
    }
    return fam


def tune(
    params: Path,
    family: Path,
    out: Path,
    args: argparse.Namespace,
    gens: int,
    plants: int,
    seed: int,
) -> float:
    cmd = [
        sys.executable,
        '-m',
        'fdtsmc_ros.studies.tune_family',
        '--params',
        str(params),
        '--family',
        str(family),
        '--law',
        args.law,
        '--out',
        str(out),
        '--plants',
        str(plants),
        '--pop',
        str(args.pop),
        '--gens',
        str(gens),
        '--duration',
        f'{args.duration:g}',
        '--check-plants',
        '0',
        '--workers',
        str(args.workers),
        '--seed',
        str(seed),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f'fdtsmc tune failed ({r.returncode}): {r.stderr.strip()[-400:]}')
    return float(json.loads((out / 'result.json').read_text())['cost'])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        '--draws',
        type=int,
        nargs='+',
        default=[0, 1, 2],
        help='which draws of the family sample (0 1 2)',
    )
    p.add_argument('--seed', type=int, default=11, help='family seed (11)')
    p.add_argument('--law', default='LQR', help='law to tune (LQR)')
    p.add_argument('--params', default='config/rig.yaml', help='base params file')
    p.add_argument('--plants', type=int, default=8, help='family plants per score (8)')
    p.add_argument('--pop', type=int, default=16, help='DE population (16)')
    p.add_argument('--gens', type=int, default=8, help='DE generations (8)')
    p.add_argument('--duration', type=float, default=30.0, help='seconds a run (30)')
    p.add_argument(
        '--eval-plants',
        type=int,
        default=12,
        help='fresh true-family plants the winners are scored on (12)',
    )
    p.add_argument('--workers', type=int, default=1, help='tune processes (1)')
    p.add_argument(
        '--control',
        action='store_true',
        help='also tune on the truth with another search seed (search noise)',
    )
    p.add_argument('--workdir', default=None, help='keep everything here (default: a temp dir)')


def run(a: argparse.Namespace) -> int:
    """Identify, tune from the estimate and from the truth, score both; print the ratios."""
    work = Path(a.workdir or tempfile.mkdtemp(prefix='fdtsmc_retune_'))
    base = report.read_params_file(a.params, 'params file')
    n = max(a.draws) + 1
    cases = load_family().sample(n, a.seed)
    print(
        f'retune: {a.law}, draws {a.draws} of seed {a.seed}; tune {a.pop} x {a.gens + 1} '
        f'on {a.plants} plants, {a.duration:g} s; scored on {a.eval_plants} fresh plants of '
        f'the true family; in {work}'
    )
    print(
        f'{"draw":>4s}  {"truth-tuned":>11s}  {"ident-tuned":>11s}  {"ratio":>6s}  within 10 %'
        + ('  control (truth, other seed) ratio' if a.control else '')
    )
    ratios = []
    for i in a.draws:
        case = cases[i]
        d = work / f'draw{i}'
        d.mkdir(parents=True, exist_ok=True)
        res = identify(
            rehearse(case, ExcitationDesign(duration=60.0), seed=i, command_jitter=0.0005)
        )
        pl = case.plant
        # The identified delay is the effective one: + the mean wait for the next tick.
        true = {
            'm_c': pl.m_c,
            'm_p': pl.m_p,
            'L': pl.L,
            'cart_coulomb': pl.cart_coulomb,
            'cart_viscous': pl.cart_viscous,
            'pole_damping': pl.pole_damping,
            'delay': case.delay + case.lag + 0.00075,
        }
        truth = replace(res, values={**res.values, **{k: float(v) for k, v in true.items()}})
        for name, r in (('id', res), ('truth', truth)):
            text, _ = report.params_yaml(r, base, False, f'{name} of draw {i}')
            (d / f'{name}_params.yaml').write_text(text)
            (d / f'{name}_family.yaml').write_text(report.family_yaml(r))
        (d / 'exact_family.yaml').write_text(yaml.safe_dump(exact_family(case)))
        for name in ('truth', 'id'):
            tune(
                d / f'{name}_params.yaml',
                d / f'{name}_family.yaml',
                d / f'tune_{name}',
                a,
                a.gens,
                a.plants,
                3,
            )
        scores = [
            tune(
                d / f'tune_{k}' / 'params.yaml',
                d / 'exact_family.yaml',
                d / f'eval_{k}',
                a,
                0,
                a.eval_plants,
                5,
            )
            for k in ('truth', 'id')
        ]
        ratio = scores[1] / scores[0]
        ratios.append(ratio)
        control = ''
        if a.control:
            tune(
                d / 'truth_params.yaml',
                d / 'truth_family.yaml',
                d / 'tune_control',
                a,
                a.gens,
                a.plants,
                4,
            )
            c = tune(
                d / 'tune_control' / 'params.yaml',
                d / 'exact_family.yaml',
                d / 'eval_control',
                a,
                0,
                a.eval_plants,
                5,
            )
            control = f'  {c:11.3f} {c / scores[0]:6.3f}'
        print(
            f'{i:4d}  {scores[0]:11.3f}  {scores[1]:11.3f}  {ratio:6.3f}  '
            f'{"yes" if ratio <= 1.10 else "NO ":11s}' + control,
            flush=True,
        )
    met = sum(r <= 1.10 for r in ratios)
    print(
        f'within 10 %: {met} of {len(ratios)} draws (ratio identified-tuned / truth-tuned '
        'cost on the true plant, lower is better)'
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.ident.retune', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
