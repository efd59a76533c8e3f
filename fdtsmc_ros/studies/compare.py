"""``fdtsmc compare``: the five laws tuned alike on the rig family, scored on held-out rigs.

FDTSMC12, FDTSMC13, NDTSMC, DSMC and LQR each get the same search (the package's DE,
``studies.tune_family``: same population, generations, training rigs and cost) under the
same sensing (the base file's: 500 cpr, observer, 200 Hz) and the same remedies (observer
force, Coulomb friction compensation and its on-line adaptation, cart integral; every other
remedy key the base file sets is shared as it is). LQR is tuned first; each decoupled
law's search starts from the set whose local gain about upright matches the tuned LQR's K
(``control.linearise``: ``match_lqr`` + ``seed_gains``), so no law starts from a worse
place than LQR's optimum allows its structure.

The tuned sets, rounded as they ship, are then scored on rigs no search saw: the held-out
draw (``HELDOUT_SEED``, fixed once, asserted never to be a training seed) and the package's
own draw (``PACKAGE_SEED``, the one ``fdtsmc study`` quotes), 60 s each:

* precision: survive 60 s; tight over the last 30 s (pole <= 2 counts, cart <= 3 cm,
  sum |du| <= 50 N/s); the worst goal ratio per rig (max of the three over its goal);
* recovery: a staircase of pole-rate knocks (``KNOCKS``) on every rig (``rig_rollout``'s
  ``knocks``): the largest knock survived, the time back to tight after each;
* the swing-up catch (``studies.swing_up_study``, read-only) by each law from hanging.

Paired statistics over the same rigs (wins/losses against the tuned LQR, exact sign test,
Clopper-Pearson interval of the win share), median/worst, and how far each figure moves
between the two draws. Writes ``compare.json``, ``laws.md`` and CDF / convergence figures
in ``--out`` (``--docs`` also: docs/results/laws.md and its figures) and, with ``--ship``,
``config/rig_fdtsmc12.yaml`` / ``config/rig_fdtsmc13.yaml`` as complete params files.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
import datetime
import hashlib
import json
import math
import os
from pathlib import Path
import platform
import sys
import time
from typing import Any

import numpy as np

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.model.family import Family, RigCase, load_family
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.sim.metrics import RIG_GOAL, judged_window, rig_goal_ratio
from fdtsmc_ros.studies.tune_family import (
    STUDY_SEED,
    Evaluator,
    Space,
    complete_params,
    cost,
    de_search,
    evaluate_task,
    make_executor,
    per_run_configs,
    read_params,
    write_params,
)

# The held-out draw: fixed once and never a training seed; asserted in
# ``training_seeds`` and in test/test_compare.py. Chosen before any compare run was scored.
HELDOUT_SEED = 190_419
PACKAGE_SEED = STUDY_SEED  # the package's draw (fdtsmc study / tune --check): the second one
TRAIN_SEED = 19  # the training draw's seed (and the search's)
LAWS = ('LQR', 'FDTSMC12', 'FDTSMC13', 'NDTSMC', 'DSMC')
PAPER_LAWS = ('FDTSMC12', 'FDTSMC13')
# The knock staircase: pole-rate impulses (rad/s), the first at KNOCK_FIRST s, one every
# KNOCK_GAP s; the run ends KNOCK_GAP s after the last. Recovery is timed to the next knock.
KNOCKS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
KNOCK_FIRST = 5.0
KNOCK_GAP = 8.0
# Training knocks (rad/s): every training rig also runs a staircase of these, and the
# search's cost adds its recovery cost (``recovery_cost``), so each law is tuned for what it
# is scored on (precision and recovery), not for precision alone. Chosen where the laws
# tuned for precision alone parted: all survived 2, most fell at 3 (docs/results/laws.md).
TRAIN_KNOCKS = (2.0, 3.0)
KNOCK_FELL_COST = 1.5  # a knock not survived (and every later one): more than any recovery
DURATION = 60.0
CATCH_DURATION = 20.0
SPREAD = 0.1  # the first population around each law's start, this fraction of a box
GAMMAS = ('gamma1', 'gamma2', 'gamma3', 'gamma4')
# What every law's search also moves (the sensing and the remedies): a decoupled law's search
# starts from the tuned LQR's values of these.
REMEDIES = ('observer_force', 'observer_disturbance', 'velocity_tau', 'friction_coulomb',
            'friction_adapt', 'cart_integral')  # fmt: skip
GAMMA_BOUND = 1.01  # the search's floor on every gamma: the paper's open bound gamma > 1
GAMMA_INSIDE = 1.2  # a point well inside the paper's range, for the bound check
IDENTIFIED = ' + identify'  # a set scored with each rig's identified friction (--identified)
IDENT_DURATION = 60.0  # s: fdtsmc excite's default excitation, rehearsed per scoring rig
ROOT = Path(__file__).resolve().parents[2]
DOCS_RESULTS = ROOT / 'docs' / 'results'
SHIP = {'FDTSMC12': 'rig_fdtsmc12', 'FDTSMC13': 'rig_fdtsmc13'}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--params',
        type=Path,
        default=None,
        help='base params file: sensing, remedies and the other nodes (config/rig.yaml)',
    )
    parser.add_argument('--family', type=Path, default=None, help='rig family YAML (package)')
    parser.add_argument('--out', type=Path, required=True, help='output directory')
    parser.add_argument(
        '--laws', nargs='+', default=list(LAWS), choices=LAWS, help='laws to tune (all five)'
    )
    parser.add_argument('--pop', type=int, default=12, help='DE population per law (12)')
    parser.add_argument('--gens', type=int, default=8, help='DE generations per law (8)')
    parser.add_argument(
        '--refine',
        type=int,
        default=0,
        help="rounds of an elitist (1+pop) evolution strategy from each law's DE winner "
        '(studies.tune.es_refine: the polish a seeded search needs; pop sets a round; 0: none)',
    )
    parser.add_argument('--train-plants', type=int, default=8, help='training rigs (8)')
    parser.add_argument(
        '--train-seed',
        type=int,
        default=TRAIN_SEED,
        help=f'seed of the training draw and the search ({TRAIN_SEED}; never a scoring seed)',
    )
    parser.add_argument(
        '--train-duration', type=float, default=20.0, help='seconds a training run (20)'
    )
    parser.add_argument(
        '--train-window', type=float, default=10.0, help='scored tail of a training run (10)'
    )
    parser.add_argument('--plants', type=int, default=48, help='rigs per scoring draw (48)')
    parser.add_argument('--duration', type=float, default=DURATION, help='scoring run (60)')
    parser.add_argument(
        '--knocks', type=float, nargs='*', default=list(KNOCKS), help='knock sizes, rad/s'
    )
    parser.add_argument(
        '--train-knocks',
        type=float,
        nargs='*',
        default=list(TRAIN_KNOCKS),
        help='knock staircase every training rig also runs; its recovery cost is added to '
        'the search cost (rad/s; default '
        + ' '.join(f'{k:g}' for k in TRAIN_KNOCKS)
        + '; none: tune for precision alone)',
    )
    parser.add_argument(
        '--catch-rigs', type=int, default=12, help='held-out rigs the catch is run on (12)'
    )
    parser.add_argument(
        '--catch-duration',
        type=float,
        default=CATCH_DURATION,
        help=f'seconds a swing-up run ({CATCH_DURATION:g})',
    )
    parser.add_argument(
        '--identified',
        action='store_true',
        help='also score every law with the friction compensation fdtsmc identify --apply '
        'writes for each scoring rig (a rehearsed 60 s excitation per rig, ~10 s CPU each)',
    )
    parser.add_argument('--workers', type=int, default=2, help='local processes (2)')
    parser.add_argument('--dask', metavar='ADDRESS', default=None, help='dask scheduler')
    parser.add_argument('--docs', action='store_true', help='also write docs/results/laws.md')
    parser.add_argument(
        '--ship', action='store_true', help='write config/rig_fdtsmc12.yaml, rig_fdtsmc13.yaml'
    )


# --- seeds and draws -----------------------------------------------------------------------


def training_seeds(train_seed: int) -> list[int]:
    """The seeds tuning draws rigs (and its search) from; never a scoring draw's."""
    seeds = [train_seed]
    assert HELDOUT_SEED not in seeds, 'the held-out seed must never be used in tuning'
    assert PACKAGE_SEED not in seeds, "the package's draw is scored, not trained on"
    return seeds


# --- the searches --------------------------------------------------------------------------


def lqr_k(params: dict) -> np.ndarray:
    """The gain the LQR set applies on its nominal plant."""
    from fdtsmc_ros.control.laws import LQR

    cfg = controller_config(params)
    return np.asarray(LQR(cfg.plant, cfg.gains).k, dtype=float)


def seeded_base(base: dict, law: str, k_lqr: np.ndarray | None) -> tuple[dict, dict]:
    """(``base`` with ``law`` and its starting gains, what the seed is): LQR-matched ones."""
    from fdtsmc_ros.control.linearise import match_lqr, seed_gains

    b = dict(base, law=law)
    if law == 'DSMC':  # its rule is z_max < 1 (Lo and Kuo); seed_gains takes min(z_max, 0.5)
        b['z_max'] = min(float(b.get('z_max', 0.5)), 0.5)
    if law == 'LQR' or k_lqr is None:
        return b, {}
    cfg = controller_config(b)
    match = match_lqr(cfg.plant, k_lqr)
    seed = seed_gains(cfg.plant, law, match, cfg.gains)
    info = {
        'exact': bool(match.exact),
        'why': match.why,
        'distance': float(seed.distance),
        'K_lqr': [float(v) for v in k_lqr],
        'K_seed': [float(v) for v in seed.K],
        'k': float(match.k),
        'M': float(match.M),
        'beta': float(match.beta),
        'C': float(match.C),
    }
    return {**b, **seed.overrides}, info


def _key(*parts: Any) -> str:
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def tune_law(
    law: str,
    base: dict,
    k_lqr: np.ndarray | None,
    cases: Sequence[RigCase],
    executor: Executor | None,
    args: argparse.Namespace,
) -> dict[str, Any]:
    """One law's search on the training rigs: the rounded winner, its cost and the history.

    DE first (rand/1/bin: it explores, but a seeded start is one member among ``pop`` and
    its neighbourhood gets no more trials than any other's), then ``--refine`` rounds of
    the elitist ES around the DE's best, every law alike. The history counts every
    parameter set scored.
    """
    start, seed_info = seeded_base(base, law, k_lqr)
    space = Space(start, law, remedies=True)
    if seed_info:  # a decoupled law's boxes hold its LQR-matched seed (not its clipped one)
        space.contain_start(keep_floor=GAMMAS)
    ev = Evaluator(executor, cases, args.train_duration, args.pop, None, args.train_window)
    knocks = sorted(args.train_knocks)

    def fun(rows: np.ndarray) -> np.ndarray:
        ps = [space.params(r) for r in rows]
        # the knock runs are queued first, so the workers take them while precision runs
        jobs = [_submit(executor, knock_task, ps[i : i + args.pop], cases, knocks)
                for i in range(0, len(ps), args.pop)] if knocks else []  # fmt: skip
        c = cost(ev.results(ps), args.train_duration)
        if jobs:
            parts = [j.result() for j in jobs]
            raw = {k: np.concatenate([r[k] for r in parts]) for k in ('survived', 'recover_s')}
            c = c + recovery_cost(raw)
        return c

    key = _key(start, law, space.names, space.lo.tolist(), space.hi.tolist(), SPREAD,
               args.pop, args.train_seed, args.train_plants,
               args.train_duration, args.train_window, knocks)  # fmt: skip
    state_path = Path(args.out) / f'state_{law}.json'
    state = None
    if state_path.is_file():
        state = json.loads(state_path.read_text())
        if state.get('key') != key:
            state = None
    t0 = time.monotonic()
    best, best_cost, history = de_search(
        fun, space, args.pop, args.gens, args.train_seed, state_path, key, state, None, SPREAD
    )
    if args.refine:
        best, best_cost, history = refine(fun, space, best, history, args, key, law)
    params = space.params(best, digits=4)
    controller_config(params)
    at_start = history[0][1] if history else float('nan')
    return {
        'law': law,
        'params': params,
        'overrides': space.overrides(best, digits=4),
        'names': space.names,
        'cost': best_cost,
        'start_cost': float(fun(space.start()[None, :])[0]) if args.gens else at_start,
        'history': history,
        'seed': seed_info,
        'wall_s': time.monotonic() - t0,
        'evaluations': history[-1][0] if history else 0,
    }


def refine(
    fun: Any,
    space: Space,
    best: np.ndarray,
    history: list,
    args: argparse.Namespace,
    key: str,
    law: str,
) -> tuple[np.ndarray, float, list]:
    """``--refine`` rounds of ``es_refine`` from the DE's best; cached beside its state."""
    from fdtsmc_ros.studies.tune import es_refine

    rkey = _key(key, 'refine', args.refine, best.tolist())
    path = Path(args.out) / f'refine_{law}.json'
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get('key') == rkey:
            return np.array(saved['x']), float(saved['fx']), [*history, *saved['history']]
    done = history[-1][0] if history else 0
    so_far = history[-1][1] if history else math.inf
    added: list[list[float]] = []

    def counted(rows: np.ndarray) -> np.ndarray:
        nonlocal done, so_far
        c = fun(rows)
        done += len(rows)
        so_far = min(so_far, float(np.min(c)))
        added.append([done, so_far])
        return c

    x, fx = es_refine(
        counted, best, space.lo, space.hi, args.pop, args.refine, seed=args.train_seed
    )
    path.write_text(json.dumps({'key': rkey, 'x': x.tolist(), 'fx': fx, 'history': added}))
    return x, fx, [*history, *added]


def tune_all(
    laws: Sequence[str],
    base: dict,
    cases: Sequence[RigCase],
    executor: Executor | None,
    args: argparse.Namespace,
) -> dict[str, dict]:
    """LQR first (the decoupled laws start from its match), then the others side by side.

    A decoupled law starts from the tuned LQR's whole set: the gains that match its local
    gain and the LQR's tuned remedies (observer force, friction compensation, cart
    integral). Those were tuned for that local gain; the base file's are not (on the
    training draw, FDTSMC12's seed cost 1.24 with the LQR's remedies, 1.99 with rig.yaml's).
    """
    out: dict[str, dict] = {}
    k_ref = lqr_k({**base, 'law': 'LQR'}) if base.get('law') == 'LQR' else None
    if 'LQR' in laws:
        out['LQR'] = tune_law('LQR', base, None, cases, executor, args)
        k_ref = lqr_k(out['LQR']['params'])
        tuned = out['LQR']['overrides']
        base = {**base, **{n: v for n, v in tuned.items() if n in REMEDIES}}
    rest = [law for law in laws if law != 'LQR']
    if k_ref is None:
        lqr_base = {**base, 'law': 'LQR'}
        lqr_base.setdefault('lqr_q', [100.0, 1.0, 300.0, 1.0])
        k_ref = lqr_k(lqr_base)
    with ThreadPoolExecutor(max(1, len(rest))) as threads:  # the pool does the work
        jobs = {law: threads.submit(tune_law, law, base, k_ref, cases, executor, args)
                for law in rest}  # fmt: skip
        for law in rest:
            out[law] = jobs[law].result()
    return out


# --- the scores ----------------------------------------------------------------------------


def knock_schedule(sizes: Sequence[float]) -> list[tuple[float, float]]:
    """(time_s, impulse) of the staircase: ascending sizes, KNOCK_GAP s apart."""
    return [(KNOCK_FIRST + j * KNOCK_GAP, float(s)) for j, s in enumerate(sorted(sizes))]


def knock_task(
    param_sets: Sequence[dict],
    cases: Sequence[RigCase],
    sizes: Sequence[float],
    per_case: Sequence[dict] | None = None,
) -> dict[str, np.ndarray]:
    """The knock staircase, every set on every case: arrays (sets, cases, knocks).

    ``per_case``: parameters laid over every set on each case (as evaluate_task's).
    """
    from fdtsmc_ros.studies.batch import rig_rollout

    sched = knock_schedule(sizes)
    res = rig_rollout(
        [c for _ in param_sets for c in cases],
        per_run_configs(param_sets, cases, per_case),
        KNOCK_FIRST + len(sched) * KNOCK_GAP,
        knocks=sched,
    )
    shape = (len(param_sets), len(cases), len(sched))
    return {
        'survived': np.asarray(res['knock_survived']).reshape(shape),
        'recover_s': np.asarray(res['knock_recover_s']).reshape(shape),
        'peak_pole': np.asarray(res['knock_peak_pole']).reshape(shape),
    }


def recovery_cost(raw: dict[str, np.ndarray], per_rig: bool = False) -> np.ndarray:
    """Per set (arrays (sets, cases, knocks) in): mean over rigs and knocks of each knock's cost.

    Recovered: the time back to tight over the gap to the next knock (below 1); survived
    but not back to tight before the next knock: 1; not survived: KNOCK_FELL_COST, and so
    is every later knock of that staircase (the run has ended). ``per_rig``: the mean over
    knocks only (the paired comparison's recovery score: lower is better).
    """
    alive = np.cumprod(np.asarray(raw['survived'], dtype=bool), axis=-1).astype(bool)
    rec = np.asarray(raw['recover_s'], dtype=float)
    c = np.where(alive, np.minimum(rec / KNOCK_GAP, 1.0), KNOCK_FELL_COST)
    return c.mean(axis=-1 if per_rig else (-2, -1))


def knock_scores(raw: dict, sizes: Sequence[float]) -> dict[str, Any]:
    """Per rig: the largest knock survived (0: none) and the recovery at every size."""
    s = np.asarray(sorted(sizes), dtype=float)
    alive = np.asarray(raw['survived'], dtype=bool)
    # the staircase ascends: a rig survives knocks 0..j-1 and (maybe) falls at knock j
    count = np.cumprod(alive, axis=1).sum(axis=1)
    largest = np.where(count > 0, s[np.maximum(count - 1, 0)], 0.0)
    rec = np.asarray(raw['recover_s'], dtype=float)
    return {
        'largest': largest,
        'recover_s': rec,
        'recovered': np.isfinite(rec),
        'cost': recovery_cost(raw, per_rig=True),
    }


def catch_task(full: dict, law_params: dict, case: RigCase, duration: float) -> dict:
    """The swing-up on one rig with ``law_params`` as the catch and balance law."""
    from fdtsmc_ros.studies import swing_up_study as su

    ctrl, sw, _ = su.controller_from(full, dict(law_params, swing_up=True))
    try:
        v = su.verdict(su.run_case(case, ctrl, sw, duration), window=duration / 2.0)
    except FloatingPointError:
        return {'ok': False, 'caught': False, 'tight': False, 'outcome': 'diverged'}
    return {
        'ok': bool(v['ok']),
        'caught': bool(v['caught_in_time'] and v['falls'] == 0),
        'tight': bool(v['tight']),
        'outcome': su.outcome(v),
        'time_to_upright_s': v['time_to_upright_s'],
    }


def goal_ratio(res: dict[str, np.ndarray]) -> np.ndarray:
    """Per rig: the worst of pole / 2 counts, cart / 3 cm, TV / 50 N/s (inf if it fell)."""
    return np.where(res['survived'], rig_goal_ratio(res), np.inf)


def _submit(executor: Executor | None, fn: Any, *a: Any) -> Any:
    if executor is None:
        done: Future = Future()
        done.set_result(fn(*a))
        return done
    return executor.submit(fn, *a)


def score_all(
    sets: dict[str, dict],
    full: dict,
    draws: dict[str, list[RigCase]],
    executor: Executor | None,
    args: argparse.Namespace,
    catch_sets: Sequence[str] = (),
    per_case: dict[str, dict[str, list[dict]]] | None = None,
) -> dict[str, dict]:
    """Precision and knocks on every draw, the catch on the held-out draw's first rigs.

    Sets of one law share a batch (and both draws do): a rollout's cost is per step, so
    one batch of 3 x 96 runs costs little more than one of 48. ``per_case``: for a set
    named there, parameters laid over it on each rig of each draw (``--identified``); those
    sets batch apart from the others.
    """
    per_case = per_case or {}
    order = list(draws)
    groups: dict[tuple[str, str, bool], list[str]] = {}  # a batch: law, estimator, overlay
    for name, p in sets.items():
        cfg = controller_config(p)
        groups.setdefault((cfg.law_name, cfg.estimator, name in per_case), []).append(name)
    cases = [c for d in order for c in draws[d]]
    # One overlay for every set of a group: each draw's identified rigs (the same for all).
    overlay = next(iter(per_case.values()), None)
    over = [o for d in order for o in overlay[d]] if overlay else None
    jobs: dict[tuple, Any] = {}
    for law, names in groups.items():
        ps = [sets[n] for n in names]
        pc = over if law[2] else None
        jobs[('precision', law)] = _submit(
            executor, evaluate_task, ps, cases, args.duration, None, pc
        )
        if args.knocks:
            jobs[('knocks', law)] = _submit(executor, knock_task, ps, cases, args.knocks, pc)
    for name in catch_sets:
        for i, case in enumerate(draws['heldout'][: args.catch_rigs]):
            laid = (
                {**sets[name], **per_case[name]['heldout'][i]} if name in per_case else sets[name]
            )
            jobs[('catch', name, i)] = _submit(
                executor, catch_task, full, laid, case, args.catch_duration
            )
    out: dict[str, dict] = {name: {} for name in sets}
    for key, f in jobs.items():  # in submission order: timing cannot matter
        r = f.result()
        if key[0] == 'catch':
            out[key[1]].setdefault('catch', {})[key[2]] = r
            continue
        kind, law = key
        for i, name in enumerate(groups[law]):
            slot = out[name].setdefault(kind, {})
            j0 = 0
            for d in order:
                sl = slice(j0, j0 + len(draws[d]))
                j0 += len(draws[d])
                one = {k: np.asarray(v)[i, sl] for k, v in r.items()}
                slot[d] = one if kind == 'precision' else knock_scores(one, args.knocks)
    return out


# --- statistics ----------------------------------------------------------------------------


def _binom_cdf(k: int, n: int, p: float) -> float:
    return float(sum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k + 1)))


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided sign-test p-value (ties dropped)."""
    n = wins + losses
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * _binom_cdf(min(wins, losses), n, 0.5))


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for k successes in n (bisection on the binomial CDF)."""
    if n == 0:
        return (0.0, 1.0)
    a = (1.0 - level) / 2.0

    def solve(f: Any) -> float:
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) else (lo, mid)
        return 0.5 * (lo + hi)

    lower = 0.0 if k == 0 else solve(lambda p: 1.0 - _binom_cdf(k - 1, n, p) < a)
    upper = 1.0 if k == n else solve(lambda p: _binom_cdf(k, n, p) > a)
    return (lower, upper)


def paired(a: np.ndarray, b: np.ndarray, higher_better: bool) -> dict[str, Any]:
    """Law a vs law b on the same rigs: wins, losses, ties, sign test, win-share interval."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both_inf = np.isinf(a) & np.isinf(b) & (np.sign(a) == np.sign(b))
    d = np.where(both_inf, 0.0, a - b)
    if not higher_better:
        d = -d
    wins, losses = int(np.sum(d > 0)), int(np.sum(d < 0))
    lo, hi = clopper_pearson(wins, wins + losses)
    return {
        'wins': wins,
        'losses': losses,
        'ties': int(a.size - wins - losses),
        'p': sign_test(wins, losses),
        'win_share_ci': [lo, hi],
        'favours': 'a' if lo > 0.5 else ('b' if hi < 0.5 else 'neither'),
    }


def precision_summary(r: dict[str, np.ndarray]) -> dict[str, Any]:
    """Counts over every rig; medians over the rigs that survived (NaN if none did)."""
    g = goal_ratio(r)
    alive = np.asarray(r['survived'], dtype=bool)

    def median(v: np.ndarray) -> float:
        return float(np.median(np.asarray(v)[alive])) if alive.any() else math.nan

    return {
        'plants': int(g.size),
        'survived': int(np.sum(r['survived'])),
        'tight': int(np.sum(r['tight'])),
        'ratio_median': float(np.median(g)),
        'ratio_worst': float(np.max(g)),
        'pole_median': median(r['pole_counts']),
        'cart_cm_median': 100 * median(r['cart_m']),
        'tv_median': median(r['tv_per_s']),
        'pole_worst': float(np.max(np.where(r['survived'], r['pole_counts'], np.inf))),
        'cart_cm_worst': float(100 * np.max(np.where(r['survived'], r['cart_m'], np.inf))),
        'tv_worst': float(np.max(np.where(r['survived'], r['tv_per_s'], np.inf))),
    }


def knock_summary(k: dict, sizes: Sequence[float]) -> dict[str, Any]:
    s = sorted(sizes)
    rec = k['recover_s']
    return {
        'largest_median': float(np.median(k['largest'])),
        'largest_worst': float(np.min(k['largest'])),
        'survive_all': int(np.sum(k['largest'] >= s[-1])),
        'recover_median_s': [
            float(np.median(rec[:, j])) if np.isfinite(np.median(rec[:, j])) else None
            for j in range(len(s))
        ],
        'recovered': [int(np.sum(np.isfinite(rec[:, j]))) for j in range(len(s))],
    }


def catch_summary(rows: dict[int, dict]) -> dict[str, Any]:
    vals = [rows[i] for i in sorted(rows)]
    outcomes: dict[str, int] = {}
    for v in vals:
        outcomes[v['outcome']] = outcomes.get(v['outcome'], 0) + 1
    return {
        'rigs': len(vals),
        'ok': sum(v['ok'] for v in vals),
        'caught': sum(v['caught'] for v in vals),
        'outcomes': outcomes,
    }


# --- the bound check -----------------------------------------------------------------------


def exponent_variant(params: dict, to: float) -> dict:
    """``params`` with every gamma moved to ``to`` and its lambda refit (describing function).

    lambda' = lambda band_scale(to) / band_scale(gamma) over the error's amplitude band
    (control.linearise.BANDS: the pole's for gamma1/2, the cart's for gamma3), so the law's
    average gain over the band a rig sees is kept and only the exponent changes.
    """
    from fdtsmc_ros.control.linearise import BANDS, band_scale

    pole_band, cart_band = BANDS['cartpole']
    cfg = controller_config(params)
    out = dict(params)
    used = {'gamma1': 'lambda1', 'gamma2': 'lambda2', 'gamma3': 'lambda3'}
    law = cfg.law_name
    for g_name, l_name in used.items():
        if g_name not in out and g_name not in _gain_names(law):
            continue
        if g_name not in _gain_names(law):
            continue
        g = float(getattr(cfg.gains, g_name))
        lam = float(getattr(cfg.gains, l_name))
        band = cart_band if g_name == 'gamma3' else pole_band
        out[g_name] = float(to)
        out[l_name] = float(f'{lam * band_scale(to, band) / band_scale(g, band):.4g}')
    controller_config(out)
    return out


FIRST_DIFFERENCE = 'first difference'  # the paper's Sec. 4.3 sensing: no filter, no observer


def paper_sensing_sets(law: str, tuned: dict, base: dict) -> dict[str, dict]:
    """The paper's Sec. 4.3 sensing (first-difference rates, no filter) for one paper law.

    The tuned set with only its estimator changed, and the printed gains (Sec. 4.1) on the
    base file's rig with that sensing and neither friction compensation nor cart integral
    (the paper omits friction).
    """
    from fdtsmc_ros.control.presets import as_printed

    fd = {'estimator': 'first_difference', 'observer_disturbance': 0.0, 'friction_adapt': 0.0}
    out = {f'{law} tuned, {FIRST_DIFFERENCE}': {**tuned, **fd}}
    printed = as_printed('cartpole', law)
    if printed is not None:
        gains = {k: v for k, v in vars(printed).items() if k not in ('lqr_q', 'u_max')}
        out[f'{law} printed, {FIRST_DIFFERENCE}'] = {
            **base,
            'law': law,
            **gains,
            **fd,
            'friction_coulomb': 0.0,
            'cart_integral': 0.0,
        }
    for p in out.values():
        controller_config(p)
    return out


def paper_claims(table: dict[str, dict], scores: dict[str, dict]) -> list[dict[str, Any]]:
    """The paper's Sec. 4.3 claims, one by one, measured on the held-out draw."""
    a, b = 'FDTSMC12', 'FDTSMC13'
    if a not in table or b not in table:
        return []
    h = {n: table[n]['heldout'] for n in table}
    claims: list[dict[str, Any]] = []
    fd = [n for n in table if n.endswith(FIRST_DIFFERENCE)]
    if fd:
        alive = {n: (h[n]['survived'], h[n]['plants']) for n in fd}
        claims.append(
            {
                'claim': 'Both FDTSMC12 and FDTSMC13 stabilise the rig with 500 count/rev '
                'encoders and first-difference rates, no filter',
                'holds': all(s == n for s, n in alive.values()),
                'figures': '; '.join(
                    f'{n}: {s}/{k} survive, {h[n]["tight"]} tight' for n, (s, k) in alive.items()
                ),
            }
        )
    ca = scores[a]['precision']['heldout']['cart_m']
    cb = scores[b]['precision']['heldout']['cart_m']
    wider = int(np.sum(ca > cb))
    claims.append(
        {
            'claim': "FDTSMC12's cart moves over a larger range than FDTSMC13's",
            'holds': bool(h[a]['cart_cm_median'] > h[b]['cart_cm_median'] and 2 * wider > ca.size),
            'figures': f'cart at rest median {h[a]["cart_cm_median"]:.2f} cm (FDTSMC12) against '
            f'{h[b]["cart_cm_median"]:.2f} cm (FDTSMC13); wider on {wider}/{ca.size} rigs',
        }
    )
    ka, kb = h[a].get('knocks'), h[b].get('knocks')
    if ka and kb and ka['recover_median_s'] and kb['recover_median_s']:
        ra, rb = ka['recover_median_s'][0], kb['recover_median_s'][0]
        claims.append(
            {
                'claim': 'FDTSMC12 converges faster than FDTSMC13',
                'holds': ra is not None and rb is not None and ra < rb,
                'figures': f'median time back to tight after the smallest knock: {_n(ra)} s '
                f'(FDTSMC12) against {_n(rb)} s (FDTSMC13)',
            }
        )
    claims.append(chattering_claim(table))
    return claims


def chattering_claim(table: dict[str, dict]) -> dict[str, Any]:
    """'A little chattering, small': under the paper's sensing, and with the observer."""
    h = {n: table[n]['heldout'] for n in table}
    goal = RIG_GOAL['tv_per_s']
    fd = [f'{law} tuned, {FIRST_DIFFERENCE}' for law in PAPER_LAWS]
    fd = [n for n in fd if n in h]
    sensed = fd or [law for law in PAPER_LAWS if law in h]
    return {
        'claim': 'A little chattering near upright, small (with first-difference rates)',
        'holds': all(h[n]['tv_median'] <= goal for n in sensed),
        'figures': '; '.join(
            f'{n}: sum abs(du) at rest median {h[n]["tv_median"]:.0f} N/s over the '
            f'{h[n]["survived"]} rigs that survived'
            for n in [*fd, *(law for law in PAPER_LAWS if law in h)]
        )
        + f' (goal {goal:g})',
    }


def _gain_names(law: str) -> set[str]:
    from fdtsmc_ros.control.gains import rules_for

    return set(rules_for('cartpole', law))


# --- the whole comparison ------------------------------------------------------------------


def compare(args: argparse.Namespace, executor: Executor | None) -> dict[str, Any]:
    """Tune every law on the training draw, score all on the two scoring draws."""
    from fdtsmc_ros.params.resources import config_file

    t0 = time.monotonic()
    base_path = Path(args.params) if args.params else config_file('rig')
    base = read_params(base_path)
    controller_config(base)
    family: Family = load_family(args.family)
    seeds = training_seeds(args.train_seed)
    train = family.sample(args.train_plants, seeds[0])
    tuned = tune_all(args.laws, base, train, executor, args)
    t_tune = time.monotonic() - t0
    sets = {law: tuned[law]['params'] for law in args.laws}
    sets['rig.yaml'] = dict(base)
    for law in PAPER_LAWS:
        if law in tuned:
            sets[f'{law} gamma {GAMMA_BOUND}'] = exponent_variant(sets[law], GAMMA_BOUND)
            sets[f'{law} gamma {GAMMA_INSIDE}'] = exponent_variant(sets[law], GAMMA_INSIDE)
            sets.update(paper_sensing_sets(law, sets[law], base))
    draws = {
        'heldout': family.sample(args.plants, HELDOUT_SEED),
        'package': family.sample(args.plants, PACKAGE_SEED),
    }
    full = complete_params(base, base_path)
    catch_sets = [n for n in sets if n in LAWS or n == 'rig.yaml']
    per_case: dict[str, dict[str, list[dict]]] = {}
    identification: dict[str, Any] = {}
    if args.identified:
        from fdtsmc_ros.studies.identified import draw_overrides

        rows = {
            d: draw_overrides(
                cases, executor, Path(args.out) / f'identified_{d}.json', IDENT_DURATION
            )
            for d, cases in draws.items()
        }
        identification = {
            'duration_s': IDENT_DURATION,
            'errors': {d: [r['error'] for r in rs if r['error']] for d, rs in rows.items()},
            'friction': {d: [r['params'] for r in rs] for d, rs in rows.items()},
        }
        overlay = {d: [r['params'] for r in rs] for d, rs in rows.items()}
        for name in list(catch_sets):
            sets[name + IDENTIFIED] = sets[name]
            per_case[name + IDENTIFIED] = overlay
            catch_sets.append(name + IDENTIFIED)
    scores = score_all(sets, full, draws, executor, args, catch_sets, per_case)
    t_score = time.monotonic() - t0 - t_tune
    res = analyse(args, base_path, tuned, sets, scores, t_tune, t_score)
    res['identification'] = identification
    return res


def analyse(
    args: argparse.Namespace,
    base_path: Path,
    tuned: dict[str, dict],
    sets: dict[str, dict],
    scores: dict[str, dict],
    t_tune: float,
    t_score: float,
) -> dict[str, Any]:
    """Summaries, paired statistics, goals: everything the page and the JSON say."""
    table: dict[str, dict] = {}
    for name, s in scores.items():
        row: dict[str, Any] = {}
        for d in ('heldout', 'package'):
            row[d] = precision_summary(s['precision'][d])
            if 'knocks' in s:
                row[d]['knocks'] = knock_summary(s['knocks'][d], args.knocks)
        if s.get('catch'):
            row['catch'] = catch_summary(s['catch'])
        table[name] = row
    ref = 'LQR' if 'LQR' in scores else None
    pairs: dict[str, dict] = {}
    if ref:
        for name in scores:
            # each against LQR under the same friction: identified ones against LQR identified
            own = ref + IDENTIFIED if name.endswith(IDENTIFIED) else ref
            if name == own or own not in scores:
                continue
            pr: dict[str, Any] = {'against': own}
            for d in ('heldout', 'package'):
                a, b = scores[name]['precision'][d], scores[own]['precision'][d]
                pr[d] = {
                    'tight': paired(a['tight'], b['tight'], True),
                    'ratio': paired(goal_ratio(a), goal_ratio(b), False),
                }
                if 'knocks' in scores[name]:
                    ka, kb = scores[name]['knocks'][d], scores[own]['knocks'][d]
                    pr[d]['largest_knock'] = paired(ka['largest'], kb['largest'], True)
                    # the search's recovery score per rig: time back to tight, falls
                    pr[d]['recovery'] = paired(ka['cost'], kb['cost'], False)
            pairs[name] = pr
    goals = {law: goal_check(table, law, ref) for law in PAPER_LAWS if law in table}
    if ref and ref + IDENTIFIED in table:
        for law in PAPER_LAWS:
            if law + IDENTIFIED in table:
                goals[law + IDENTIFIED] = goal_check(table, law + IDENTIFIED, ref + IDENTIFIED)
    claims = paper_claims(table, scores)
    return {
        'budget': {
            'laws': list(args.laws),
            'pop': args.pop,
            'gens': args.gens,
            'evaluations_per_law': args.pop * (args.gens + 1)
            + (args.pop * args.refine + 1 if args.refine else 0),
            'refine_rounds': args.refine,
            'train_plants': args.train_plants,
            'train_seed': args.train_seed,
            'train_duration_s': args.train_duration,
            'train_window_s': args.train_window,
            'rollouts_per_law': (
                args.pop * (args.gens + 1) + (args.pop * args.refine + 1 if args.refine else 0)
            )
            * args.train_plants,
            'train_knocks': sorted(args.train_knocks),
            'workers': args.workers,
            'tune_wall_s': t_tune,
            'score_wall_s': t_score,
        },
        'seeds': {'heldout': HELDOUT_SEED, 'package': PACKAGE_SEED, 'train': [args.train_seed]},
        'plants': args.plants,
        'duration_s': args.duration,
        'window_s': judged_window(args.duration),
        'knocks': sorted(args.knocks),
        'knock_first_s': KNOCK_FIRST,
        'knock_gap_s': KNOCK_GAP,
        'catch_rigs': args.catch_rigs,
        'catch_duration_s': args.catch_duration,
        'base': str(base_path),
        'tuned': {k: _jsonable(v) for k, v in tuned.items()},
        'sets': sets,
        'table': table,
        'paired_vs_lqr': pairs,
        'goals': goals,
        'paper_claims': claims,
        'per_rig': {
            name: {
                d: {
                    'ratio': [_f(v) for v in goal_ratio(s['precision'][d])],
                    'tight': [bool(v) for v in s['precision'][d]['tight']],
                    'largest_knock': [float(v) for v in s['knocks'][d]['largest']]
                    if 'knocks' in s
                    else None,
                    'recovery': [float(v) for v in s['knocks'][d]['cost']]
                    if 'knocks' in s
                    else None,
                }
                for d in ('heldout', 'package')
            }
            for name, s in scores.items()
        },
    }


def goal_check(table: dict, law: str, ref: str | None) -> dict[str, Any]:
    """The goals for one paper law on the held-out draw (and the second draw)."""
    h, p = table[law]['heldout'], table[law]['package']
    n = h['plants']
    lqr_tight = table[ref]['heldout']['tight'] if ref else None
    need_tight = math.ceil(44 * n / 48)
    g = {
        'survive_all': h['survived'] == n,
        'tight_at_least_44_of_48': h['tight'] >= need_tight,
        'no_fewer_tight_than_lqr': lqr_tight is not None and h['tight'] >= lqr_tight,
        'second_draw_within_2': abs(h['tight'] - p['tight']) <= 2
        and abs(h['survived'] - p['survived']) <= 2,
    }
    g['met'] = all(g.values())
    g['figures'] = {
        'survived': h['survived'],
        'tight': h['tight'],
        'lqr_tight': lqr_tight,
        'second_draw_tight': p['tight'],
        'second_draw_survived': p['survived'],
        'plants': n,
    }
    return g


def _f(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        return _f(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


# --- outputs -------------------------------------------------------------------------------


def figures(res: dict, out: Path, prefix: str = 'laws') -> list[Path]:
    """CDFs of the goal ratio and the largest knock (held-out draw) and the convergence."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = [n for n in res['per_rig'] if n.removesuffix(IDENTIFIED) in LAWS or n == 'rig.yaml']
    colours = {n: f'C{i}' for i, n in enumerate(n for n in names if not n.endswith(IDENTIFIED))}

    def style(name: str) -> dict[str, Any]:
        # an identified set dashed, in its law's colour
        base = name.removesuffix(IDENTIFIED)
        return {'color': colours.get(base), 'ls': '--' if name.endswith(IDENTIFIED) else '-'}

    paths = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        paths.append(out / f'{prefix}_{name}.png')
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)

    def cdf_pair(key: str, survival: bool, mark: float | None, name: str, **axis: Any) -> None:
        """A panel a draw (held-out, package), a step line a set: the CDF of per_rig[key]."""
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
        for d, ax in zip(('heldout', 'package'), axes):
            for n in names:
                v = np.sort(
                    np.array([np.inf if x is None else x for x in res['per_rig'][n][d][key]])
                )
                i = np.arange(v.size)
                frac = 1.0 - i / v.size if survival else (i + 1) / v.size
                ax.step(v, frac, where='post', label=n, **style(n))
            if mark is not None:
                ax.axvline(mark, color='k', ls=':', lw=1)
            ax.set(**axis, title=f'{d} draw (seed {res["seeds"][d]})')
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        save(fig, name)

    cdf_pair(
        'ratio',
        False,
        1.0,
        'precision_cdf',
        xscale='log',
        xlabel='worst goal ratio over the last 30 s (<= 1: tight)',
        ylabel='fraction of rigs',
    )
    if res['per_rig'][names[0]]['heldout']['largest_knock'] is not None:
        cdf_pair(
            'largest_knock',
            True,
            None,
            'knock_cdf',
            xlabel='largest pole-rate knock survived (rad/s)',
            ylabel='fraction of rigs surviving at least',
        )
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for law, t in res['tuned'].items():
        h = np.array(t['history'], dtype=float)
        if h.size:
            ax.plot(h[:, 0], h[:, 1], marker='o', ms=3, label=law)
    ax.set(
        xlabel='evaluations (parameter sets scored)',
        ylabel='best training cost',
        yscale='log',
        title='search convergence (training draw)',
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, 'convergence')
    return paths


def _n(v: Any, d: int = 2) -> str:
    if v is None:
        return '-'
    if isinstance(v, float) and not math.isfinite(v):
        return 'fell'
    return f'{v:.{d}f}'


def _train_knocks_text(b: dict) -> str:
    ks = b.get('train_knocks') or []
    if not ks:
        return '; the cost: precision alone'
    return (
        f'; every training rig also ran the knock staircase {", ".join(f"{k:g}" for k in ks)}'
        ' rad/s, and the cost is the mean precision cost plus the mean recovery cost '
        f'(`recovery_cost`: time back to tight over the {KNOCK_GAP:g} s gap, 1 if not back, '
        f'{KNOCK_FELL_COST:g} a knock not survived)'
    )


def markdown(res: dict, command: str, figs: Sequence[str]) -> str:
    """The results page: header, budget, tables, paired statistics, goals, figures."""
    b = res['budget']
    machine = (
        f'{os.cpu_count()}-core {platform.machine()} (Linux {platform.release()}, Python '
        f'{platform.python_version()}), shared; 1-min load average {os.getloadavg()[0]:.1f}'
    )
    sources = (
        'fdtsmc_ros/studies/compare.py fdtsmc_ros/studies/tune_family.py '
        'fdtsmc_ros/studies/batch.py fdtsmc_ros/control fdtsmc_ros/config/rig_family.yaml'
    )
    L = [
        '<!-- results',
        f'command: {command}',
        f'sources: {sources}',
        f'machine: {machine}',
        f'date: {datetime.date.today().isoformat()}',
        '-->',
        '# The laws on the rig family: `fdtsmc compare`',
        '',
        f'Each law tuned by the same DE (`studies.tune_family`): population {b["pop"]}, '
        f'{b["gens"]} generations'
        + (
            f', then {b["refine_rounds"]} rounds of the elitist (1+{b["pop"]}) ES from its '
            'best (`studies.tune.es_refine`)'
            if b.get('refine_rounds')
            else ''
        )
        + f' ({b["evaluations_per_law"]} parameter sets, '
        f'{b["rollouts_per_law"]} rollouts of {b["train_duration_s"]:g} s, tail '
        f'{b["train_window_s"]:g} s) on {b["train_plants"]} training rigs (seed '
        f"{b['train_seed']}){_train_knocks_text(b)}, with the base file's sensing and the "
        'same remedies (observer force, Coulomb friction compensation and its adaptation, '
        'cart integral). '
        'LQR first; each '
        "decoupled law's search starts at the set whose local gain matches the tuned LQR "
        f'(`control.linearise.match_lqr`). Tuning took {b["tune_wall_s"] / 60:.1f} min, '
        f'scoring {b["score_wall_s"] / 60:.1f} min on {b["workers"]} worker(s).',
        '',
        f'Scored on {res["plants"]} rigs of the held-out draw (seed {res["seeds"]["heldout"]},'
        f" never used in tuning) and of the package's draw (seed {res['seeds']['package']}), "
        f'{res["duration_s"]:g} s each; tight = pole <= 2 counts, cart <= 3 cm, sum |du| <= '
        f'50 N/s over the last {res["window_s"]:g} s; ratio = the worst of the three over its '
        'goal (<= 1: tight).',
        '',
    ]
    head = (
        '| set | draw | survive | tight | ratio median / worst | pole counts med / worst '
        '| cart cm med / worst | sum abs(du) N/s med / worst |'
    )
    L += [head, '|---|---|---|---|---|---|---|---|']
    for name, row in res['table'].items():
        for d in ('heldout', 'package'):
            s = row[d]
            L.append(
                f'| {name} | {d} | {s["survived"]}/{s["plants"]} | {s["tight"]}/{s["plants"]} '
                f'| {_n(s["ratio_median"])} / {_n(s["ratio_worst"])} '
                f'| {_n(s["pole_median"], 1)} / {_n(s["pole_worst"], 1)} '
                f'| {_n(s["cart_cm_median"])} / {_n(s["cart_cm_worst"])} '
                f'| {_n(s["tv_median"], 0)} / {_n(s["tv_worst"], 0)} |'
            )
    L += ['', '## Between the two draws', '']
    L += ['| set | survive held-out -> package | tight | ratio median | ratio worst |']
    L += ['|---|---|---|---|---|']
    for name, row in res['table'].items():
        h, p = row['heldout'], row['package']
        L.append(
            f'| {name} | {h["survived"]} -> {p["survived"]} | {h["tight"]} -> {p["tight"]} '
            f'({p["tight"] - h["tight"]:+d}) | {_n(h["ratio_median"])} -> '
            f'{_n(p["ratio_median"])} | {_n(h["ratio_worst"])} -> {_n(p["ratio_worst"])} |'
        )
    if res['knocks']:
        ks = res['knocks']
        L += [
            '',
            '## Recovery: the knock staircase',
            '',
            f'Pole-rate impulses {", ".join(f"{k:g}" for k in ks)} rad/s, the first at '
            f'{res["knock_first_s"]:g} s, one every {res["knock_gap_s"]:g} s (ascending; a '
            'rig that falls at one has survived the ones before). Recovery: time from the '
            'knock until pole <= 2 counts and cart <= 3 cm hold to the next knock.',
            '',
            '| set | draw | largest survived median / worst | all survived | '
            + ' | '.join(f'recover {k:g}: median s (n)' for k in ks)
            + ' |',
            '|---|---|---|---|' + '---|' * len(ks),
        ]
        for name, row in res['table'].items():
            for d in ('heldout', 'package'):
                k = row[d].get('knocks')
                if not k:
                    continue
                rec = ' | '.join(
                    f'{_n(m)} ({c})' for m, c in zip(k['recover_median_s'], k['recovered'])
                )
                L.append(
                    f'| {name} | {d} | {k["largest_median"]:g} / {k["largest_worst"]:g} '
                    f'| {k["survive_all"]} | {rec} |'
                )
    catches = {n: r['catch'] for n, r in res['table'].items() if r.get('catch')}
    if catches:
        L += [
            '',
            '## The swing-up catch',
            '',
            f"The swing-up study (`studies.swing_up_study`, the base file's swing-up) from "
            f'hanging on the first {res["catch_rigs"]} held-out rigs, {res["catch_duration_s"]:g}'
            ' s runs (tight over the last half), each law as the catch and balance law.',
            '',
            '| set | ok | caught in 10 s, held | outcomes |',
            '|---|---|---|---|',
        ]
        for name, c in catches.items():
            oc = ', '.join(f'{k}: {v}' for k, v in sorted(c['outcomes'].items()))
            L.append(f'| {name} | {c["ok"]}/{c["rigs"]} | {c["caught"]}/{c["rigs"]} | {oc} |')
    if res['paired_vs_lqr']:
        L += [
            '',
            '## Paired against the tuned LQR (same rigs)',
            '',
            'wins / losses / ties per rig, exact two-sided sign test p, 95 % Clopper-Pearson '
            'interval of the win share among untied rigs (above 0.5: better than LQR); a set '
            f'scored with identified friction ({IDENTIFIED.strip()}) against LQR{IDENTIFIED}. '
            "Recovery: the search's recovery score per rig (the mean over the staircase of "
            f'the time back to tight over the {KNOCK_GAP:g} s gap; 1 not back, '
            f'{KNOCK_FELL_COST:g} fell), lower is better.',
            '',
            '| set | draw | tight | goal ratio | largest knock | recovery |',
            '|---|---|---|---|---|---|',
        ]

        def cell(s: dict | None) -> str:
            if not s:
                return '-'
            lo, hi = s['win_share_ci']
            return f'{s["wins"]}/{s["losses"]}/{s["ties"]}, p {s["p"]:.2g}, [{lo:.2f}, {hi:.2f}]'

        for name, pr in res['paired_vs_lqr'].items():
            for d in ('heldout', 'package'):
                q = pr[d]
                L.append(
                    f'| {name} | {d} | {cell(q["tight"])} | {cell(q["ratio"])} '
                    f'| {cell(q.get("largest_knock"))} | {cell(q.get("recovery"))} |'
                )
    ident = res.get('identification') or {}
    if ident:
        errors = {d: len(e) for d, e in ident['errors'].items()}
        L += [
            '',
            "## With each rig's identified friction",
            '',
            f'Rows named `{IDENTIFIED.strip()}`: each scoring rig rehearsed through the default '
            f'{ident["duration_s"]:g} s excitation (`fdtsmc excite`) with command jitter and host '
            'stalls, identified (`fdtsmc identify`), and the friction compensation `--apply` '
            'writes (balancing: 90 % of the Coulomb friction and the viscous; swing-up: both) '
            "laid over the set on that rig; the nominal model stays the file's (the batched "
            'rollout runs one nominal model a batch). Identifications that failed (the set ran '
            'as shipped there): ' + ', '.join(f'{d} {n}' for d, n in errors.items()) + '.',
        ]
    L += [
        '',
        '## The goals',
        '',
        'On the held-out draw every rig survives, at least 44 of 48 are tight and no fewer '
        'than the tuned LQR; on the second draw within 2 rigs of the first.',
        '',
    ]
    for law, g in res['goals'].items():
        f = g['figures']
        L.append(
            f'- {law}: {"met" if g["met"] else "NOT met"}: survive {f["survived"]}/'
            f'{f["plants"]} ({"ok" if g["survive_all"] else "short"}), tight {f["tight"]} '
            f'(need {math.ceil(44 * f["plants"] / 48)}: '
            f'{"ok" if g["tight_at_least_44_of_48"] else "short"}), tuned LQR tight '
            f'{f["lqr_tight"]} ({"ok" if g["no_fewer_tight_than_lqr"] else "fewer"}), '
            f'second draw tight {f["second_draw_tight"]} survive {f["second_draw_survived"]} '
            f'({"within 2" if g["second_draw_within_2"] else "off by more than 2"}).'
        )
    if res.get('paper_claims'):
        L += ['', "## The paper's Sec. 4.3 claims, on the held-out draw", '']
        L += ['| claim | holds on the family | figures |', '|---|---|---|']
        for c in res['paper_claims']:
            L.append(f'| {c["claim"]} | {"yes" if c["holds"] else "no"} | {c["figures"]} |')
    L += ['', '## Convergence', '']
    L += [
        '| law | start cost | best cost after each generation or ES round (evaluations: best) |',
        '|---|---|---|',
    ]
    for law, t in res['tuned'].items():
        hist = ', '.join(f'{e}: {c:.3f}' for e, c in t['history'])
        L.append(f'| {law} | {_n(t["start_cost"], 3)} | {hist} |')
    L += ['', '## The seeds (local gain matched to the tuned LQR)', '']
    for law, t in res['tuned'].items():
        s = t.get('seed') or {}
        if s:
            L.append(
                f'- {law}: match {"exact" if s["exact"] else "nearest"}'
                f'{" (" + s["why"] + ")" if s["why"] else ""}; seed gain within '
                f'{100 * s["distance"]:.1f} % of LQR K = '
                f'[{", ".join(f"{v:.3g}" for v in s["K_lqr"])}]'
            )
    L += ['', '## The tuned sets', '']
    for law, t in res['tuned'].items():
        ov = ', '.join(f'{k} {v:g}' if isinstance(v, float) else f'{k} {v}'
                       for k, v in t['overrides'].items())  # fmt: skip
        L.append(f'- {law}: {ov}')
    L += ['']
    for p in figs:
        L.append(f'![{Path(p).stem}]({Path(p).name})')
    return '\n'.join(L) + '\n'


def ship(res: dict, base_path: Path, config_dir: Path) -> list[Path]:
    """config/rig_fdtsmc12.yaml and rig_fdtsmc13.yaml: complete files with the tuned sets."""
    written = []
    for law, stem in SHIP.items():
        if law not in res['tuned']:
            continue
        g = res['goals'].get(law, {})
        f = g.get('figures', {})
        note = (
            f'{law} for the rig: the base file ({base_path.name}) with the set `fdtsmc compare`'
            f' tuned (seed {res["budget"]["train_seed"]}, pop {res["budget"]["pop"]}, '
            f'{res["budget"]["gens"]} generations'
            + (
                f', then {res["budget"]["refine_rounds"]} ES rounds'
                if res['budget'].get('refine_rounds')
                else ''
            )
            + ').\n'
            f'Held-out draw (seed {HELDOUT_SEED}): {f.get("survived")}/{f.get("plants")} '
            f'survive {res["duration_s"]:g} s, {f.get("tight")} tight (tuned LQR '
            f"{f.get('lqr_tight')}); package's draw {f.get('second_draw_tight')} tight. "
            f'Precision goals {"met" if g.get("met") else "not met"}'
        )
        rec = res.get('paired_vs_lqr', {}).get(law, {}).get('heldout', {}).get('recovery')
        if rec:  # the recovery goal: the paired time back to tight after the knocks
            note += (
                f'; recovery against the tuned LQR (time back to tight after the knocks, '
                f'wins/losses/ties) {rec["wins"]}/{rec["losses"]}/{rec["ties"]}, '
                + ('in its favour' if rec['favours'] == 'a' else 'goal not met')
            )
        gi = res['goals'].get(law + IDENTIFIED)
        if gi:  # the same set with each rig's friction from fdtsmc identify --apply
            fi = gi.get('figures', {})
            note += (
                f'; with `fdtsmc identify --apply`: {fi.get("tight")} tight (tuned LQR '
                f'{fi.get("lqr_tight")}), precision goals {"met" if gi.get("met") else "not met"}'
            )
        note += ': docs/results/laws.md.'
        path = config_dir / f'{stem}.yaml'
        write_params(path, res['sets'][law], note, base_path)
        written.append(path)
    return written


def run(args: argparse.Namespace) -> int:
    import signal

    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    if args.pop < 4:
        print('fdtsmc compare: --pop must be at least 4 (DE needs 3 others)', file=sys.stderr)
        return 2
    try:
        executor, close = make_executor(args)
    except (OSError, ValueError, TimeoutError) as e:
        print(f'fdtsmc compare: cannot reach the dask scheduler {args.dask}: {e}', file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    try:
        res = compare(args, executor)
    except ParameterError as e:
        print(f'fdtsmc compare: {e}', file=sys.stderr)
        return 2
    finally:
        close()
    given = sys.argv[1:]
    if given[:1] == ['compare']:  # run as `fdtsmc compare ...`, not python -m
        given = given[1:]
    command = 'fdtsmc compare ' + ' '.join(given) if args.docs else 'fdtsmc compare'
    (out / 'compare.json').write_text(json.dumps(_jsonable(res), indent=1) + '\n')
    figs = figures(res, out)
    (out / 'laws.md').write_text(markdown(res, command, [p.name for p in figs]))
    if args.docs:
        DOCS_RESULTS.mkdir(parents=True, exist_ok=True)
        figs = figures(res, DOCS_RESULTS)
        (DOCS_RESULTS / 'laws.md').write_text(markdown(res, command, [p.name for p in figs]))
    if args.ship:
        from fdtsmc_ros.params.resources import config_file

        base_path = Path(args.params) if args.params else config_file('rig')
        for p in ship(res, base_path, config_file('rig').parent):
            print(f'wrote {p}')
    for law, g in res['goals'].items():
        print(f'{law}: goals {"met" if g["met"] else "not met"}: {g["figures"]}')
    print(f'wrote {out / "laws.md"}, {out / "compare.json"}')
    return 0


def main(argv: list[str] | None = None) -> int:
    from fdtsmc_ros.runs.entry import standalone

    return standalone('fdtsmc_ros.studies.compare', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
