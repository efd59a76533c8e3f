"""Can a decoupled law's nonlinear terms buy knock recovery from the tuned LQR? The front.

``fdtsmc recovery-front --compare DIR/compare.json`` takes the sets a ``fdtsmc compare`` run
tuned and scores variants of the paper laws that move only what the linearisation leaves
free (docs/design/linearisation.md): a superlinear cart term lambda3 sig^gamma3 beside
FDTSMC12's linear lambda4 x3 (no slope at upright, so precision at rest is the shipped
set's; more force the farther the cart is), and the bound z_max of the pole's target with
phi_z scaled alike (the same slope z_max / phi_z, a lower ceiling), and the power reaching
term k2 sig^rho(sigma) the tuned sets switched off (k2 ~ 1e-9; rho < 1: most force, against
the linear term, where sigma is small), alone and with a cart term. Each runs the knock
staircase of ``compare`` and the 60 s precision run on a draw of the family, against the
tuned LQR on the same rigs (paired: the per-rig recovery cost of ``compare.recovery_cost``).

The default draw (seed 7) is the exploration draw: neither the training draw nor the
held-out one (``compare.HELDOUT_SEED`` is refused), so nothing here is a held-out figure.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
from pathlib import Path
import time
from typing import Any

import numpy as np

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.studies import compare

EXPLORATION_SEED = 7
CART_TERMS = tuple((lam, gam) for lam in (1.0, 2.0, 3.0, 5.0) for gam in (1.3, 1.5, 2.0))
Z_MAX = (1.0, 0.5, 0.3)
REACHING_K2 = (1.0, 5.0, 20.0)
#: The cart term the reaching gains are also tried with (the lowest recovery cost of the
#: cart grid on seed 7: docs/results/recovery_front.md).
REACHING_WITH_CART = (1.0, 1.5)


def cart_term(base: dict, lam: float, gam: float) -> dict:
    """``base`` (an FDTSMC12 set) with lambda3 sig^gamma3 beside its linear cart term."""
    return {**base, 'lambda3': float(lam), 'gamma3': float(gam)}


def z_bound(base: dict, z_max: float) -> dict:
    """``base`` with the pole target bounded at ``z_max``, its slope z_max / phi_z kept."""
    cfg = controller_config(base)
    slope = cfg.gains.z_max / cfg.gains.phi_z
    return {**base, 'z_max': float(z_max), 'phi_z': float(z_max / slope)}


def reaching(base: dict, k2: float) -> dict:
    """``base`` with the power reaching term k2 sig^rho(sigma) at ``k2`` (rho as tuned)."""
    return {**base, 'k2': float(k2)}


def variants(sets: dict[str, dict]) -> dict[str, dict]:
    """The sets scored: the tuned LQR first (the reference), then each paper law's."""
    out = {'LQR': sets['LQR']}
    for law in compare.PAPER_LAWS:
        base = sets[law]
        out[f'{law} as tuned'] = base
        if law == 'FDTSMC12':
            for lam, gam in CART_TERMS:
                out[f'{law} + cart {lam:g} sig^{gam:g}'] = cart_term(base, lam, gam)
        for zm in Z_MAX:
            if zm != 1.0:
                out[f'{law} z_max {zm:g}'] = z_bound(base, zm)
        for k2 in REACHING_K2:
            out[f'{law} + reach k2 {k2:g}'] = reaching(base, k2)
            if law == 'FDTSMC12':
                lam, gam = REACHING_WITH_CART
                with_cart = cart_term(base, lam, gam)
                out[f'{law} + cart {lam:g} sig^{gam:g} + reach k2 {k2:g}'] = reaching(with_cart, k2)
    for p in out.values():
        controller_config(p)  # refused here, with the reason, rather than mid-run
    return out


def rows(
    prec: dict[str, np.ndarray],
    knocks: dict[str, np.ndarray],
    ref_cost: np.ndarray,
    i: int,
    sizes: Sequence[float] = compare.KNOCKS,
) -> dict[str, Any]:
    """Set ``i``'s figures from the batched runs, in compare's own summaries and pairing.

    Paired with the reference on the per-rig recovery cost (lower is better): wins, losses,
    the sign test's p and the win share's interval (``compare.paired``).
    """
    pr = compare.precision_summary({k: np.asarray(v)[i] for k, v in prec.items()})
    ks = compare.knock_scores({k: np.asarray(v)[i] for k, v in knocks.items()}, sizes)
    kn = compare.knock_summary(ks, sizes)
    vs = compare.paired(ks['cost'], ref_cost, higher_better=False)
    return {
        'tight': pr['tight'],
        'survived': pr['survived'],
        'largest_median': kn['largest_median'],
        'survive_largest': kn['survive_all'],
        'back_median_s': dict(zip(map(str, sorted(sizes)), kn['recover_median_s'])),
        'recovery_cost': float(ks['cost'].mean()),
        'better': vs['wins'],
        'worse': vs['losses'],
        'p': vs['p'],
    }


def front(
    sets: dict[str, dict],
    cases: Sequence,
    duration: float,
    sizes: Sequence[float] = compare.KNOCKS,
) -> dict[str, dict]:
    """Every variant's figures, paired with the first set (`variants`: the tuned LQR).

    The sets of one law share a batch (``compare.score_all``); the reference's batch runs
    first, so its per-rig recovery cost is there for every other set.
    """
    from fdtsmc_ros.studies.tune_family import evaluate_task

    by_law: dict[str, list[str]] = {}
    for name, p in sets.items():  # dict order: the reference's law is the first key
        by_law.setdefault(controller_config(p).law_name, []).append(name)
    reference = next(iter(sets))
    out: dict[str, dict] = {}
    ref_cost = np.zeros(0)
    for names in by_law.values():
        ps = [sets[n] for n in names]
        prec = evaluate_task(ps, cases, duration, None, None)
        kn = compare.knock_task(ps, cases, sizes)
        if reference in names:
            ref_cost = compare.recovery_cost(kn, per_rig=True)[names.index(reference)]
        for i, n in enumerate(names):
            out[n] = rows(prec, kn, ref_cost, i, sizes)
    return out


def markdown(
    res: dict[str, dict], n: int, seed: int, sizes: Sequence[float] = compare.KNOCKS
) -> str:
    """The table; time back for the four smallest knocks (the large ones are mostly lost)."""
    order = sorted(sizes)
    shown = [str(s) for s in order[:4]]
    head = (
        f'{n} rigs of the family, seed {seed}; knocks {", ".join(map(str, order))} '
        'rad/s; paired with the tuned LQR on the per-rig recovery cost\n\n'
        '| set | tight | largest knock, median | survive the largest | back to tight, '
        f'median s ({" / ".join(shown)} rad/s) | recovery cost | better / worse than LQR |\n'
        '|---|---|---|---|---|---|---|\n'
    )
    lines = []
    for name, r in res.items():
        back = ' / '.join(_s(r['back_median_s'][s]) for s in shown)
        lines.append(
            f'| {name} | {r["tight"]}/{n} | {r["largest_median"]:g} | {r["survive_largest"]} '
            f'| {back} | {r["recovery_cost"]:.3f} | {r["better"]} / {r["worse"]} |'
        )
    return head + '\n'.join(lines) + '\n'


def _s(v: float | None) -> str:
    return 'inf' if v is None else f'{v:.2f}'  # None: the median rig was not back in time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--compare',
        required=True,
        type=Path,
        help="compare.json written by 'fdtsmc compare --out DIR' (its tuned sets)",
    )
    parser.add_argument('--rigs', type=int, default=24, help='rigs drawn (default 24)')
    parser.add_argument(
        '--seed',
        type=int,
        default=EXPLORATION_SEED,
        help=f'the draw (default {EXPLORATION_SEED}, the exploration draw; the held-out '
        f'{compare.HELDOUT_SEED} is refused)',
    )
    parser.add_argument(
        '--duration', type=float, default=compare.DURATION, help='precision run, s (60)'
    )
    parser.add_argument(
        '--knocks',
        type=float,
        nargs='+',
        default=list(compare.KNOCKS),
        help=f"knock sizes, rad/s (default {' '.join(map(str, compare.KNOCKS))}: compare's)",
    )
    parser.add_argument('--out', type=Path, help='write the figures as JSON here')


def run(args: argparse.Namespace) -> int:
    from fdtsmc_ros.model.family import load_family

    if args.seed == compare.HELDOUT_SEED:
        raise SystemExit(
            f'recovery-front: seed {args.seed} is the held-out draw of fdtsmc compare; an '
            'exploration must not look at it'
        )
    if args.rigs < 1:
        raise SystemExit('recovery-front: --rigs must be at least 1')
    if args.duration <= 0 or not all(k > 0 for k in args.knocks):
        raise SystemExit('recovery-front: --duration and every --knocks size must be > 0')
    try:
        tuned = json.loads(args.compare.read_text())['sets']
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f'recovery-front: cannot read the sets of {args.compare}: {exc}') from exc
    missing = [n for n in ('LQR', *compare.PAPER_LAWS) if n not in tuned]
    if missing:
        raise SystemExit(f'recovery-front: {args.compare} has no set for {", ".join(missing)}')
    sets = variants(tuned)
    cases = load_family(None).sample(args.rigs, args.seed)
    t0 = time.monotonic()
    res = front(sets, cases, args.duration, args.knocks)
    print(markdown(res, len(cases), args.seed, args.knocks))
    print(f'{len(sets)} sets on {len(cases)} rigs in {time.monotonic() - t0:.0f} s')
    if args.out is not None:
        args.out.write_text(json.dumps({'seed': args.seed, 'rigs': len(cases), 'sets': res}))
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.studies.recovery_front', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    raise SystemExit(main())
