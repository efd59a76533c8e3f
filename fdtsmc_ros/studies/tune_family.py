"""``fdtsmc tune``: search a law's gains and estimator settings against the rig family.

Each candidate parameter set runs on ``--plants`` rigs drawn from the family with
``--seed`` (``model.family``), as ControlCore runs it, through ``studies.batch.rig_rollout``:
1 ms RK4 physics, friction, actuator delay and lag, off-centre encoder zeros; the same
arithmetic as ``fdtsmc study`` and ``sim.simulate.simulate_rig``, so the search's score is
the study's check. The search is the package's DE (``studies.tune.de_minimise``) over log-
or linear-scaled boxes; the starting set competes in the population. Rollouts run in a
local process pool (``--workers``) or on a Dask cluster (``--dask ADDRESS``) through the
same ``concurrent.futures`` interface, so a seed gives the same answer on either. After
each generation ``state.json`` in ``--out`` holds the population and the generator's
state: rerunning the same command resumes. The winner, rounded, is checked on the study's
plants and written as ``params.yaml`` (loadable by the nodes) with ``report.md`` and
``distribution.png`` beside LQR under the same sensing.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
import hashlib
import json
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np

from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.control.gains import LAWS
from fdtsmc_ros.model.family import Family, RigCase, load_family
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.runs.progress import Progress
from fdtsmc_ros.sim.metrics import RIG_GOAL, rig_goal_ratio
from fdtsmc_ros.studies.batch import rig_rollout
from fdtsmc_ros.studies.tune import de_generation

NODE = 'fdtsmc_controller'
STUDY_SEED = 0  # the study's 48 plants: the check every tuned set is quoted on
CHECK_PLANTS = 48
LQR_BASELINE = {'law': 'LQR', 'lqr_q': [100.0, 1.0, 10.0, 1.0], 'lqr_r': 0.1}
# Boxes of what the search moves besides the law's gains: (lo, hi, log-scaled).
SETTING_BOXES = {
    'velocity_tau': (0.002, 0.1, True),
    'observer_force': (0.05, 20.0, True),
    'observer_disturbance': (0.5, 500.0, True),
    'friction_coulomb': (0.0, 1.5, False),
    'cart_integral': (0.0, 2.0, False),
    'friction_adapt': (0.0, 2.0, False),  # linear from 0: the search may turn it off
}
LQR_BOXES = {f'lqr_q{i}': (0.1, 3000.0, True) for i in range(4)}
FAIL_COST = 30.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--params',
        required=True,
        type=Path,
        help='controller params YAML to start from (ros__parameters)',
    )
    parser.add_argument(
        '--family',
        type=Path,
        default=None,
        help='rig family YAML (default: the package config/rig_family.yaml)',
    )
    parser.add_argument('--law', required=True, choices=LAWS)
    parser.add_argument('--out', required=True, type=Path, help='output directory')
    parser.add_argument('--seed', type=int, default=1, help='plants and search seed (1)')
    parser.add_argument(
        '--dask',
        metavar='ADDRESS',
        default=None,
        help='run the rollouts on this dask.distributed scheduler',
    )
    parser.add_argument('--workers', type=int, default=2, help='local processes (2)')
    parser.add_argument('--plants', type=int, default=24, help='family plants per score (24)')
    parser.add_argument('--duration', type=float, default=60.0, help='seconds a run (60)')
    parser.add_argument('--pop', type=int, default=24, help='DE population (24)')
    parser.add_argument(
        '--gens', type=int, default=20, help='DE generations (20; 0: check the starting set only)'
    )
    parser.add_argument(
        '--check-plants',
        type=int,
        default=CHECK_PLANTS,
        help=f'study plants (seed {STUDY_SEED}) the winner is checked on ({CHECK_PLANTS}; 0: none)',
    )
    parser.add_argument(
        '--no-remedies',
        action='store_true',
        help='keep friction_coulomb, friction_adapt and cart_integral as in --params',
    )


def read_params(path: Path) -> dict[str, Any]:
    """The controller's values from a params file (bag.replay.load_params, the one reader).

    However the file keys its block (plain, ``/**/``, ``/ns/``, ``/**``); ParameterError
    (one line naming the file) when it is unreadable or has no block for the controller.
    """
    from fdtsmc_ros.bag.replay import load_params

    return load_params(path, NODE)


class Space:
    """DE vectors <-> parameter overrides (law gains, estimator settings, remedies)."""

    def __init__(self, base: dict, law: str, remedies: bool = True) -> None:
        from fdtsmc_ros.studies.tune import _box, tunable

        self.base = dict(base, law=law)
        boxes: dict[str, tuple[float, float, bool]] = {}
        if law == 'LQR':
            boxes.update(LQR_BOXES)
        else:
            boxes.update({n: _box('cartpole', n) for n in tunable('cartpole', law)})
        est = self.base.get('estimator', 'first_difference')
        if est == 'lowpass':
            boxes['velocity_tau'] = SETTING_BOXES['velocity_tau']
        elif est == 'observer':
            boxes['observer_force'] = SETTING_BOXES['observer_force']
            if float(self.base.get('observer_disturbance', 0.0)) > 0.0:  # a mode: on stays on
                boxes['observer_disturbance'] = SETTING_BOXES['observer_disturbance']
        if remedies:
            boxes['friction_coulomb'] = SETTING_BOXES['friction_coulomb']
            boxes['cart_integral'] = SETTING_BOXES['cart_integral']
            if est == 'observer':  # the adaptation reads the observer's correction
                boxes['friction_adapt'] = SETTING_BOXES['friction_adapt']
        self.names = list(boxes)
        self.logs = [boxes[n][2] for n in self.names]
        self.lo = np.array(
            [math.log(boxes[n][0]) if lg else boxes[n][0] for n, lg in zip(self.names, self.logs)]
        )
        self.hi = np.array(
            [math.log(boxes[n][1]) if lg else boxes[n][1] for n, lg in zip(self.names, self.logs)]
        )

    def contain_start(self, keep_floor: Sequence[str] = ()) -> Space:
        """Widen each box to hold the starting set with a margin (x/÷ 2, or 10 % of a width).

        A search seeded from a set outside the boxes would start from a clipped set, not the
        seed: the LQR-matched seeds put k1 at 55 where the paper's box ends at 30. Names in
        ``keep_floor`` keep their lower bound (the exponents' 1.01: the paper's open bound),
        and so does a linear box that starts at 0 or above (cart_integral >= 0: a start near
        0 must not open the box to values its rule refuses).
        """
        raw = self._raw_start()
        for i, (n, lg) in enumerate(zip(self.names, self.logs)):
            margin = math.log(2.0) if lg else 0.1 * (self.hi[i] - self.lo[i])
            floored = n in keep_floor or (not lg and self.lo[i] >= 0.0)
            if not floored:
                self.lo[i] = min(self.lo[i], raw[i] - margin)
            self.hi[i] = max(self.hi[i], raw[i] + margin)
        return self

    def _raw_start(self) -> np.ndarray:
        cfg = controller_config(self.base)
        vals = []
        for n, lg in zip(self.names, self.logs):
            if n.startswith('lqr_q'):
                v = cfg.gains.lqr_q[int(n[-1])]
            elif hasattr(cfg.gains, n):
                v = getattr(cfg.gains, n)
            else:
                v = getattr(cfg, n)
            vals.append(math.log(max(v, 1e-9)) if lg else v)
        return np.array(vals)

    def start(self) -> np.ndarray:
        """The starting set's vector (clipped into the boxes)."""
        return np.clip(self._raw_start(), self.lo, self.hi)

    def overrides(self, row: np.ndarray, digits: int | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {}
        q = list(controller_config(self.base).gains.lqr_q)
        for n, c, lg in zip(self.names, row, self.logs):
            v = float(math.exp(c) if lg else c)
            if digits:
                v = float(f'{v:.{digits}g}')
            if n.startswith('lqr_q'):
                q[int(n[-1])] = v
            else:
                out[n] = v
        if any(n.startswith('lqr_q') for n in self.names):
            out['lqr_q'] = q
        return out

    def params(self, row: np.ndarray, digits: int | None = None) -> dict[str, Any]:
        return {**self.base, **self.overrides(row, digits)}


def evaluate_task(
    param_sets: Sequence[dict],
    cases: Sequence[RigCase],
    duration: float,
    window: float | None = None,
    per_case: Sequence[dict] | None = None,
) -> dict[str, np.ndarray]:
    """Every parameter set on every case, one batch: arrays (sets, cases). A worker's unit.

    ``window``: the scored tail (s; None: the rig goal's 30 s, capped at half the run).
    ``per_case``: parameters laid over every set on each case (one dict a case: what
    ``identify --apply`` writes for that rig, studies.identified).
    """
    res = rig_rollout(
        [c for _ in param_sets for c in cases],
        per_run_configs(param_sets, cases, per_case),
        duration,
        window=window,
    )
    shape = (len(param_sets), len(cases))
    return {k: np.asarray(v).reshape(shape) for k, v in res.items()}


def per_run_configs(
    param_sets: Sequence[dict], cases: Sequence[RigCase], per_case: Sequence[dict] | None
) -> list:
    """One config a run, sets outer and cases inner; one per set when nothing is laid over."""
    if per_case is None:
        return [cfg for cfg in map(controller_config, param_sets) for _ in cases]
    return [controller_config({**p, **o}) for p in param_sets for o in per_case]


def cost(res: dict[str, np.ndarray], duration: float) -> np.ndarray:
    """Per set: mean over plants of the worst goal ratio, steeply past 1.

    A fall costs 30 plus up to 10 for falling early, so that sets which all fall still rank.
    """
    r = rig_goal_ratio(res)
    r = np.where(r <= 1.0, r, 1.0 + 4.0 * (r - 1.0))
    early = 10.0 * (1.0 - np.minimum(res['fell_at'], duration) / duration)
    r = np.where(res['survived'] & np.isfinite(r), np.minimum(r, FAIL_COST), FAIL_COST + early)
    return r.mean(axis=1)


class Evaluator:
    """Scores populations through an Executor, in chunks a worker batches together."""

    def __init__(
        self,
        executor: Executor | None,
        cases: Sequence[RigCase],
        duration: float,
        chunk: int,
        bar: Progress | None = None,
        window: float | None = None,
    ) -> None:
        self.executor, self.cases, self.duration = executor, list(cases), duration
        self.chunk, self.bar, self.window = max(1, chunk), bar, window

    def results(self, param_sets: Sequence[dict]) -> dict[str, np.ndarray]:
        parts = [
            list(param_sets[i : i + self.chunk]) for i in range(0, len(param_sets), self.chunk)
        ]
        if self.executor is None:
            outs = []
            for p in parts:
                outs.append(evaluate_task(p, self.cases, self.duration, self.window))
                if self.bar:
                    self.bar.advance(len(p))
        else:
            futures = [
                self.executor.submit(evaluate_task, p, self.cases, self.duration, self.window)
                for p in parts
            ]
            outs = []
            for p, f in zip(parts, futures):  # in order: the answer cannot depend on timing
                outs.append(f.result())
                if self.bar:
                    self.bar.advance(len(p))
        return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def summary(res: dict[str, np.ndarray], i: int = 0) -> dict[str, Any]:
    """Distribution of one set's verdicts over the plants: counts, median and worst."""
    s = res['survived'][i]
    out: dict[str, Any] = {
        'plants': int(s.size),
        'survived': int(s.sum()),
        'tight': int(res['tight'][i].sum()),
    }
    for k, scale in (('pole_counts', 1.0), ('cart_m', 1.0), ('tv_per_s', 1.0)):
        v = res[k][i]
        out[k] = {
            'median': float(np.median(v)) * scale,
            'worst': float(np.max(v)) * scale if s.all() else None,
            'p90': float(np.percentile(v, 90)) * scale,
        }
    return out


def _state_key(args: argparse.Namespace, base: dict, family: Family, space: Space) -> str:
    text = json.dumps(
        {
            'base': base,
            'law': args.law,
            'seed': args.seed,
            'plants': args.plants,
            'duration': args.duration,
            'pop': args.pop,
            'names': space.names,
            'family': repr(family),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def search(args: argparse.Namespace, executor: Executor | None) -> dict[str, Any]:
    """DE against the family; resumable through ``state.json``. Returns the result record."""
    family = load_family(args.family)
    base = read_params(args.params)
    base['law'] = args.law
    if args.law == 'LQR':
        base.setdefault('lqr_q', LQR_BASELINE['lqr_q'])
        base.setdefault('lqr_r', LQR_BASELINE['lqr_r'])
    controller_config(base)  # refuse a broken params file before any work
    space = Space(base, args.law, remedies=not args.no_remedies)
    cases = family.sample(args.plants, args.seed)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    key = _state_key(args, base, family, space)
    state_path = out / 'state.json'
    state = None
    if state_path.is_file():
        state = json.loads(state_path.read_text())
        if state.get('key') != key:
            raise ParameterError(
                'out',
                f'a directory of this search (state.json in {out} '
                'is another search: pick a new --out)',
                str(out),
            )
    gens = max(0, args.gens)
    done = state['gen'] if state else -1
    total = args.pop * (gens - max(done, 0) + (1 if state is None else 0)) if gens else 1
    bar = Progress(total, f'tune {args.law}')
    workers = getattr(executor, '_max_workers', 2) if executor is not None else 1
    ev = Evaluator(executor, cases, args.duration, math.ceil(args.pop / max(workers, 1)), bar)

    def fun(rows: np.ndarray) -> np.ndarray:
        return cost(ev.results([space.params(r) for r in rows]), args.duration)

    best, best_cost, history = de_search(
        fun, space, args.pop, gens, args.seed, state_path, key, state, bar
    )
    bar.close()
    return {
        'space': space,
        'best': best,
        'cost': best_cost,
        'history': history,
        'family': family,
        'cases': cases,
        'evaluator': ev,
    }


def de_search(
    fun: Any,
    space: Space,
    pop: int,
    gens: int,
    seed: int,
    state_path: Path | None = None,
    key: str = '',
    state: dict | None = None,
    bar: Progress | None = None,
    spread: float | None = None,
) -> tuple[np.ndarray, float, list[tuple[int, float]]]:
    """The package's DE over ``space`` from its starting set: (best, cost, history).

    The first population is uniform over the boxes (``spread`` None), or drawn around the
    starting set with a normal spread of that fraction of each box's width (clipped): a
    search that starts from a good set (an LQR-matched seed) then refines it instead of
    spending its budget far from it. Either way member 0 is the starting set itself.

    ``fun`` scores a (pop, dim) array of vectors. ``history`` is (evaluations so far, best
    cost) after the first population and after each generation: the convergence record.
    With ``state_path`` each generation is saved there (and ``state``, read from it,
    resumes), so an interrupted search goes on where it stopped with the same answer.
    """
    rng = np.random.default_rng(seed)
    if gens == 0:
        best = space.start()
        c = float(fun(best[None, :])[0])
        return best, c, [(1, c)]
    if state is None:
        width = space.hi - space.lo
        if spread is None:
            x = space.lo + width * rng.random((pop, len(space.names)))
        else:
            x = space.start() + spread * width * rng.standard_normal((pop, len(space.names)))
            x = np.clip(x, space.lo, space.hi)
        x[0] = space.start()
        fx = fun(x)
        history = [(pop, float(fx.min()))]
        done = 0
        if state_path is not None:
            _save(state_path, key, 0, x, fx, rng, history)
    else:
        x, fx = np.array(state['x']), np.array(state['fx'])
        rng.bit_generator.state = state['rng']
        history = [(int(e), float(c)) for e, c in state.get('history', [])]
        done = int(state['gen'])
    for gen in range(done, gens):
        x, fx = de_generation(fun, x, fx, space.lo, space.hi, rng)
        history.append((history[-1][0] + pop if history else pop, float(fx.min())))
        if state_path is not None:
            _save(state_path, key, gen + 1, x, fx, rng, history)
        if bar:
            bar.advance(0.0, f'gen {gen + 1}/{gens} best {fx.min():.3f}')
    i = int(np.argmin(fx))
    return x[i], float(fx[i]), history


def _save(path: Path, key: str, gen: int, x, fx, rng, history=()) -> None:
    tmp = path.with_suffix('.tmp')
    tmp.write_text(
        json.dumps(
            {
                'key': key,
                'gen': gen,
                'x': x.tolist(),
                'fx': fx.tolist(),
                'rng': rng.bit_generator.state,
                'history': [list(h) for h in history],
            }
        )
    )
    tmp.replace(path)


def check(
    params: dict, family: Family, n: int, duration: float, executor: Executor | None = None
) -> dict[str, Any]:
    """The study's check: ``params`` and LQR under the same sensing on the study's plants."""
    cases = family.sample(n, STUDY_SEED)
    lqr = {
        **params,
        **LQR_BASELINE,
        'friction_coulomb': 0.0,
        'friction_viscous': 0.0,
        'cart_integral': 0.0,
        'observer_disturbance': 0.0,
    }
    ev = Evaluator(executor, cases, duration, 1)
    res = ev.results([params, lqr])
    return {
        'tuned': summary(res, 0),
        'lqr_same_sensing': summary(res, 1),
        'raw': {k: v.tolist() for k, v in res.items()},
    }


def complete_params(params: dict, base_path: Path | None = None) -> dict[str, Any]:
    """A whole params file: every section of ``base_path``, the controller's updated.

    The controller section keeps every key of the base file's (also those the tuner does
    not read) with ``params`` on top; the other nodes' sections are copied as they are, so
    the file the tuner writes runs the same launch as the one it started from. The keys
    stay as the base file has them (params.files.block: a ``/**/`` file stays ``/**/``, a
    plain one plain); without a base, the one block is ``/**/fdtsmc_controller`` (any
    namespace, as the shipped files).
    """
    import copy

    from fdtsmc_ros.params import files

    data = copy.deepcopy(files.load_yaml(base_path)) if base_path is not None else {}
    key = files.node_key(data, NODE)
    if key not in data:  # the controller's block first, as the shipped files have it
        data = {key: {files.PARAMS_KEY: {}}, **data}
    files.block(data, NODE).update(params)
    return data


def write_params(path: Path, params: dict, note: str, base_path: Path | None = None) -> None:
    """``complete_params`` as YAML with ``note`` as a comment on top (one per line)."""
    import yaml

    head = ''.join(f'# {line}\n' if line else '#\n' for line in note.splitlines())
    text = head + yaml.safe_dump(
        complete_params(params, base_path), sort_keys=False, default_flow_style=None, width=100
    )
    Path(path).write_text(text)


def _row(label: str, s: dict) -> str:
    def f(d, k, scale=1.0, digits=1):
        v = d[k]
        return '-' if v is None else f'{v * scale:.{digits}f}'

    p, c, t = s['pole_counts'], s['cart_m'], s['tv_per_s']
    return (
        f'| {label} | {s["survived"]}/{s["plants"]} | {s["tight"]}/{s["plants"]} '
        f'| {f(p, "median")} / {f(p, "worst")} | {f(c, "median", 100)} / '
        f'{f(c, "worst", 100)} | {f(t, "median", digits=0)} / {f(t, "worst", digits=0)} |'
    )


TABLE_HEAD = (
    '| set | survived 60 s | tight last 30 s | pole counts median / worst '
    '| cart cm median / worst | sum abs(du) N/s median / worst |\n'
    '|---|---|---|---|---|---|'
)


def report(out: Path, result: dict, checked: dict | None, args: argparse.Namespace) -> None:
    lines = [
        f'# fdtsmc tune: {args.law} against the rig family',
        '',
        f'Search: {args.plants} plants (seed {args.seed}), {args.duration:g} s runs, '
        f'pop {args.pop}, {args.gens} generations; cost {result["cost"]:.3f} '
        '(mean worst goal ratio; <= 1 on a plant means tight there).',
        '',
    ]
    if checked:
        lines += [
            f"Check on the study's {checked['tuned']['plants']} plants (seed "
            f'{STUDY_SEED}): survive 60 s, tight = pole within 2 counts, cart within '
            '3 cm, sum abs(du) <= 50 N/s over the last 30 s.',
            '',
            TABLE_HEAD,
            _row(f'tuned {args.law}', checked['tuned']),
            _row('LQR, same sensing', checked['lqr_same_sensing']),
            '',
        ]
    (out / 'report.md').write_text('\n'.join(lines) + '\n')
    if checked:
        figure(out / 'distribution.png', checked, args.law)


def figure(path: Path, checked: dict, law: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    raw = checked['raw']
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    goals = (
        ('pole_counts', 1.0, 'max |pole| (counts)', RIG_GOAL['pole_counts']),
        ('cart_m', 100.0, 'max |cart| (cm)', 100 * RIG_GOAL['cart_m']),
        ('tv_per_s', 1.0, 'sum |du| per s (N/s)', RIG_GOAL['tv_per_s']),
    )
    for ax, (k, scale, label, goal) in zip(axes, goals):
        for i, name in enumerate((f'tuned {law}', 'LQR, same sensing')):
            v = np.sort(np.array(raw[k][i], dtype=float) * scale)
            v = np.where(np.array(raw['survived'][i])[np.argsort(raw[k][i])], v, np.nan)
            ax.step(v, np.arange(1, v.size + 1) / v.size, where='post', label=name)
        ax.axvline(goal, color='k', ls=':', lw=1)
        ax.set(xlabel=label + ', last 30 s', ylabel='fraction of plants', xscale='log')
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle('Distribution over the rig family (study plants)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def make_executor(args: argparse.Namespace) -> tuple[Executor | None, Any]:
    """(executor, closer): dask's concurrent.futures view, a process pool, or inline (1)."""
    if args.dask:
        from distributed import Client

        client = Client(args.dask)
        ex = client.get_executor()
        ex._max_workers = max(1, sum(client.nthreads().values()))
        return ex, client.close
    if args.workers <= 1:
        return None, lambda: None
    import multiprocessing

    pool = ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context('spawn'))
    return pool, lambda: stop_pool(pool)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Shut a pool down without waiting on rollouts nobody will read (interrupt, error)."""
    procs = list((getattr(pool, '_processes', None) or {}).values())  # shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()


def run(args: argparse.Namespace) -> int:
    import signal

    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:  # stop like Ctrl-C: pool workers too
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        executor, close = make_executor(args)
    except (OSError, ValueError, TimeoutError) as e:
        print(f'fdtsmc tune: cannot reach the dask scheduler {args.dask}: {e}', file=sys.stderr)
        return 2
    try:
        result = search(args, executor)
        space: Space = result['space']
        params = space.params(result['best'], digits=4)
        controller_config(params)
        checked = (
            check(params, result['family'], args.check_plants, args.duration, executor)
            if args.check_plants > 0
            else None
        )
    except ParameterError as e:
        print(f'fdtsmc tune: {e}', file=sys.stderr)
        return 2
    finally:
        close()
    out: Path = args.out
    note = (
        f'fdtsmc tune --law {args.law} --seed {args.seed}: cost {result["cost"]:.3f} on '
        f'{args.plants} family plants'
    )
    if checked:
        t = checked['tuned']
        note += (
            f'; study plants: {t["survived"]}/{t["plants"]} survive, {t["tight"]} tight '
            f'(LQR same sensing {checked["lqr_same_sensing"]["tight"]})'
        )
    write_params(out / 'params.yaml', params, note, args.params)
    (out / 'result.json').write_text(
        json.dumps(
            {
                'law': args.law,
                'cost': result['cost'],
                'params': params,
                'check': {k: v for k, v in (checked or {}).items() if k != 'raw'},
            },
            indent=2,
        )
        + '\n'
    )
    report(out, result, checked, args)
    print(f'wrote {out / "params.yaml"}, {out / "report.md"}')
    if checked:
        print(TABLE_HEAD)
        print(_row(f'tuned {args.law}', checked['tuned']))
        print(_row('LQR, same sensing', checked['lqr_same_sensing']))
    return 0


def main(argv: list[str] | None = None) -> int:
    from fdtsmc_ros.runs.entry import standalone

    return standalone('fdtsmc_ros.studies.tune_family', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
