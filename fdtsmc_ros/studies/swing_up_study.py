"""Seeded swing-up runs on the rig family: ``python -m fdtsmc_ros.studies.swing_up_study``.

Each drawn rig (core.family: friction, transport delay, lag, model error, encoder zeros) starts
with the pole hanging at rest and the cart in the middle. The controller is the one the node
runs: ControlCore built from the params file (config/rig.yaml by default) with
``swing_up: true``, fed whole encoder counts with the pole angle wrapped to [-pi, pi) the way
the bridge publishes it, at the params file's rate, each tick's time the sample's stamp (as
the node passes it); the supervisor checks sensing and the track limit but not the pole
angle (what it does with swing-up on). The force passes through the
rig's actuator (delay, lag) and is integrated with the package's RK4 at 1 ms.

The swing-up goal: caught within ``CATCH_BY`` s, the cart never beyond ``CART_GOAL``, no
catch that falls back, and the rig-robustness tight criteria (core.metrics.RIG_GOAL: pole
within 2 counts, cart 3 cm, sum |du| <= 50 N/s over the last 30 s of 60 s) after the catch.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import json
import math
from pathlib import Path
import subprocess
import sys
from typing import Any

import numpy as np

from fdtsmc_ros.control.config import ControllerConfig
from fdtsmc_ros.control.control_core import ControlCore
from fdtsmc_ros.control.supervisor import ENGAGED, Supervisor
from fdtsmc_ros.control.swing_up_modes import BALANCE, CATCH, MODE_CODE, MODES, SWING_UP
from fdtsmc_ros.control.swing_up_params import SWING_UP_NAMES, SwingUpConfig
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.model.family import RigCase, load_family, realistic_rig
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.sim.applied import AppliedForce

DURATION = 60.0
WINDOW = 30.0
CATCH_BY = 10.0
CART_GOAL = 0.30
POLE_COUNTS = 2.0
CART_TIGHT = 0.03
TV_GOAL = 50.0
PHYSICS_DT = 1e-3


def read_params(params: str | Path | None) -> dict:
    """A params file's whole mapping (config/rig.yaml when None; params.files.load_yaml).

    The whole file, not the controller's values (tune_family.read_params): identified_params
    writes the identified plant into every section of it. ValueError if unreadable.
    """
    from fdtsmc_ros.params.files import load_yaml
    from fdtsmc_ros.params.resources import config_file

    return load_yaml(params if params is not None else config_file('rig'))


def controller_from(
    params: str | Path | dict | None, overrides: dict[str, Any] | None = None
) -> tuple[ControllerConfig, SwingUpConfig, dict]:
    """(controller config, swing-up config, flat values) from a params file plus overrides.

    ``params``: a path, a params file's contents already read, or None (config/rig.yaml).
    Swing-up is on unless the file or the overrides say otherwise; the swing-up config is
    also the controller config's ``swing_up``.
    """
    from fdtsmc_ros.bag.replay import make_config
    from fdtsmc_ros.control.config import PARAM_NAMES
    from fdtsmc_ros.params.files import section as node_section

    data = params if isinstance(params, dict) else read_params(params)
    section = node_section(data, 'fdtsmc_controller')
    section.setdefault('swing_up', True)
    section.update(overrides or {})
    unknown = sorted(k for k in section if k not in PARAM_NAMES)
    if unknown:
        raise ParameterError(unknown[0], 'a controller parameter', section[unknown[0]])
    ctrl = make_config(section)
    return ctrl, ctrl.swing_up, section


def hanging_x0(case: RigCase) -> tuple[float, float, float, float]:
    """Hanging at rest, a little off straight down (a fifth of the family's start angle)."""
    return (math.pi + 0.2 * case.x0[0], 0.0, case.x0[2], 0.0)


def run_case(
    case: RigCase,
    ctrl: ControllerConfig,
    su: SwingUpConfig,
    duration: float = DURATION,
    x0: tuple | None = None,
    stop_after_fall: bool = False,
) -> dict[str, np.ndarray]:
    """One closed-loop run from hanging: arrays at the control instants."""
    plant, act = case.plant, case.actuator()
    enc_pole, enc_cart = case.encoders(
        ctrl.pole_encoder.cpr, ctrl.cart_encoder.cpr, ctrl.cart_encoder.scale
    )
    cfg = replace(ctrl, swing_up=su, safety=replace(ctrl.safety, swing_up=su.enabled))
    core = ControlCore(cfg)
    sup = Supervisor(cfg.safety)
    period = 1.0 / ctrl.rate_hz
    sub = max(1, round(period / PHYSICS_DT))
    h = period / sub
    n = int(round(duration / period)) + 1
    x = tuple(float(v) for v in (x0 or hanging_x0(case)))
    rates = plant.rates
    ts, us, modes, boost, brake = (np.zeros(n) for _ in range(5))
    xs, ms = np.empty((n, 4)), np.empty((n, 4))
    applied = AppliedForce(0.0)  # as the bridge reports it (sim.applied)
    for k in range(n):
        t = k * period
        stamp = t + period  # stamps must be > 0
        p1 = wrap_angle(enc_pole.measure(x[0]))  # as the bridge publishes it
        p3 = enc_cart.measure(x[2])
        meas = core.measure(stamp, p1, p3, applied.value)
        engaged = sup.update(stamp, stamp, meas[0], meas[2]) == ENGAGED
        u, diag = core.act(meas, engaged, stamp, armed=True)
        applied.sent(u)
        boost[k], brake[k] = diag.get('boost', 0.0), diag.get('brake', 0.0)
        ts[k], xs[k], ms[k], us[k], modes[k] = t, x, meas, u, MODE_CODE[core.mode]
        for j in range(sub):
            force = act.step(t + j * h, u, h)
            x = rk4_scalar(rates, x, force, 0.0, 0.0, h)
        if not math.isfinite(sum(x)):
            raise FloatingPointError(f'{case.label}: state diverged at t = {t:.3f} s')
    return {
        't': ts,
        'x': xs,
        'measured': ms,
        'u': us,
        'mode': modes,
        'boost': boost,
        'brake': brake,
        'events': [(e.t - period, e.old, e.new, e.reason) for e in core.modes.events],
        'falls': core.modes.falls,
        'catches': core.modes.catches,
        # the swing-up's on-line friction estimate at the end (None with it off)
        'friction_estimate': None
        if core.friction_est is None
        else (core.friction_est.coulomb, core.friction_est.viscous),
        'pole_step': ctrl.pole_encoder.step,
    }


def verdict(run: dict, window: float = WINDOW) -> dict[str, Any]:
    """The issue's numbers for one run."""
    t, x, u, mode = run['t'], run['x'], run['u'], run['mode']
    code = {m: MODE_CODE[m] for m in MODES}
    law = (mode == code[CATCH]) | (mode == code[BALANCE])
    first_catch = float(t[np.argmax(law)]) if law.any() else None
    swinging = mode == code[SWING_UP]
    start = float(t[np.argmax(swinging)]) if swinging.any() else None
    upright = np.abs(np.vectorize(wrap_angle)(x[:, 0]))
    # Swings: reversals of the pole's rate while the swing-up acts, two a full swing.
    v = x[swinging, 1]
    reversals = int(np.sum(np.diff(np.sign(v[np.abs(v) > 1e-3])) != 0)) if v.size else 0
    tail = t >= t[-1] - window - 1e-9
    pole = float(np.max(upright[tail])) / run['pole_step']
    cart_tail = float(np.max(np.abs(x[tail, 2])))
    tv = float(np.sum(np.abs(np.diff(u[tail])))) / window
    peak_cart = float(np.max(np.abs(x[:, 2])))
    peak_cart_swing = float(np.max(np.abs(x[swinging, 2]))) if swinging.any() else 0.0
    held = bool(law[tail].all())
    caught = first_catch is not None and first_catch <= CATCH_BY
    tight = held and pole <= POLE_COUNTS and cart_tail <= CART_TIGHT and tv <= TV_GOAL
    ok = caught and run['falls'] == 0 and peak_cart <= CART_GOAL and tight
    return {
        'start_s': start,
        'catch_s': first_catch,
        'time_to_upright_s': None if first_catch is None or start is None else first_catch - start,
        'reversals': reversals,
        'swings': reversals / 2.0,
        'falls': run['falls'],
        'catches': run['catches'],
        'peak_cart_m': peak_cart,
        'peak_cart_swing_m': peak_cart_swing,
        'peak_u': float(np.max(np.abs(u))),
        'pole_counts': pole,
        'cart_tail_m': cart_tail,
        'tv_per_s': tv,
        'held': held,
        'caught_in_time': caught,
        'tight': tight,
        'ok': ok,
    }


BASIN_STARTS = [
    (x1, x2, x3, x4)
    for x1, x2 in ((0.15, -1.0), (0.15, 1.0))
    for x3 in (0.0, 0.1)
    for x4 in (-0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6)
]


def basin(
    params: str | Path | None = None, overrides: dict[str, Any] | None = None, duration: float = 4.0
) -> dict[str, list[bool]]:
    """Which BASIN_STARTS each catcher keeps on the realistic rig.

    A start is a swung-up pole entering the catch window with the cart moving; kept: never
    past CART_GOAL and the law still acting at the end.
    ``catch law``: the swing-up's CATCH mode, then the hand-over; ``balancing law``: the
    params file's law from the first tick (hand-over at once).
    """
    ctrl, su, _ = controller_from(params, overrides)
    # The law's basin, not the window's: the first tick's rates are 0 (a fresh estimator), so
    # a prediction there would judge a start other than the one set; catch at once instead.
    su = replace(su, catch_predict=0.0)
    at_once = replace(
        su,
        balance_angle=su.catch_angle,
        balance_rate=1e3,
        balance_cart=1e3,
        balance_cart_rate=1e3,
        hold=0.0,
    )
    out: dict[str, list[bool]] = {}
    for label, cfg in (('catch law', su), ('balancing law', at_once)):
        kept = []
        for x0 in BASIN_STARTS:
            v = verdict(run_case(realistic_rig(), ctrl, cfg, duration, x0=x0), window=1.0)
            kept.append(bool(v['held'] and v['peak_cart_m'] <= CART_GOAL))
        out[label] = kept
    return out


def pivot_accel(case: RigCase) -> float:
    """Least mean cart acceleration that can pump the pole over the top against its pivot.

    Energy balance over one pass from upright to upright on the upright energy level
    (x2^2 = 2 w0^2 (1 - cos x1)): bang-bang acceleration a gains at most m_p L a 4 (the
    integral of |cos x1| dx1 over a turn), the pivot takes b_p times the integral of x2 dx1,
    8 w0. So a >= 2 b_p w0 / (m_p L), before friction takes its share of the force.
    """
    p = case.plant
    w0 = math.sqrt(3.0 * p.g / (4.0 * p.L))
    return 2.0 * p.pole_damping * w0 / (p.m_p * p.L)


IDENT_DURATION = 60.0
# excite's default --u-max, then what docs/identification.md says to do when `identify`
# reports a parameter unidentifiable: raise it (the family's stickiest carts, 1.4-1.5 N of
# Coulomb friction, barely swing the pole at 5 N, and m_p, L and the pivot stay unknown).
IDENT_U_MAX = (5.0, 8.0)


def identified_params(case: RigCase, base: dict, seed: int = 0) -> tuple[dict, dict[str, Any]]:
    """(params, identified values): what ``fdtsmc identify --out`` writes for ``case``.

    The 60 s excitation of ``fdtsmc excite`` is run on the rig without ROS (ident.rehearse:
    the plant, actuator and encoders as sim_node steps them, commands arriving with up to
    0.5 ms of jitter), at 5 N and again at 8 N if anything came out unidentifiable, fitted
    from its whole counts (ident.fit) and written into ``base``
    (ident.report.params_yaml): the law's m_c, m_p, L, the balancing law's friction
    compensation where ``base`` uses it, the observer's model-error force, and the swing-up's
    friction compensation. The truth is never read. The values also say at which
    ``excite_u_max`` they were found and what stayed ``unidentifiable``.
    """
    import yaml

    from fdtsmc_ros.ident import report
    from fdtsmc_ros.ident.excitation import ExcitationDesign
    from fdtsmc_ros.ident.fit import identify
    from fdtsmc_ros.ident.rehearse import rehearse

    for u_max in IDENT_U_MAX:
        res = identify(
            rehearse(
                case,
                ExcitationDesign(duration=IDENT_DURATION, u_max=u_max),
                seed=seed,
                command_jitter=0.0005,
            )
        )
        if all(res.identified.values()):
            break
    text, _ = report.params_yaml(res, base, False, case.label or 'a rehearsal')
    values = {k: float(v) for k, v in res.values.items()}
    values['excite_u_max'] = u_max
    values['unidentifiable'] = sorted(k for k, ok in res.identified.items() if not ok)
    return yaml.safe_load(text), values


def _one(args: tuple) -> dict[str, Any]:
    case, params, overrides, duration, ident_seed = args
    ident = None
    if ident_seed is not None:
        params, ident = identified_params(case, params, ident_seed)
    ctrl, su, _ = controller_from(params, overrides)
    out = run_case(case, ctrl, su, duration)
    r = verdict(out, window=min(WINDOW, duration / 2.0))
    r['rig'] = case.describe()
    r['friction_estimate'] = out['friction_estimate']
    r['friction_truth'] = (case.plant.cart_coulomb, case.plant.cart_viscous)
    r['pivot_accel'] = pivot_accel(case)
    if ident is not None:
        r['identified'] = ident
    return r


def study(
    n: int,
    seed: int,
    params: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    duration: float = DURATION,
    jobs: int = 1,
    realistic: bool = True,
    identified: bool = False,
) -> dict[str, Any]:
    """The swing-up on ``n`` rigs of the family (and the realistic rig first).

    ``identified``: each rig runs the params ``fdtsmc identify`` writes for it from a
    rehearsed excitation (identified_params), ``overrides`` on top; else the one params
    file on every rig.
    """
    base = read_params(params)
    ctrl, su, section = controller_from(base, overrides)  # checked once, up front
    family = load_family()
    cases = ([realistic_rig()] if realistic else []) + family.sample(n, seed)
    work = [(c, base, overrides, duration, i if identified else None) for i, c in enumerate(cases)]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            rows = list(pool.map(_one, work))
    else:
        rows = []
        for i, w in enumerate(work):
            rows.append(_one(w))
            print(f'\r{i + 1}/{len(work)} rigs', end='', file=sys.stderr, flush=True)
        print(file=sys.stderr)
    fam = rows[1:] if realistic else rows
    return {
        'n': n,
        'seed': seed,
        'duration_s': duration,
        'params': str(params or 'rig.yaml'),
        'identified': identified,
        'params_commit': _commit(params),
        'swing_up': {k: section.get(k) for k in SWING_UP_NAMES if k in section},
        'swing_up_config': su.__dict__,
        'summary': summary(fam),
        'realistic_rig': rows[0] if realistic else None,
        'family': fam,
    }


OUTCOMES = ('ok', 'never caught', 'lost', 'late', 'beyond 0.30 m', 'not tight')


def outcome(r: dict) -> str:
    """The first goal a run misses, in the order of docs/results/swing_up.md's family table.

    ``lost``: a catch that fell back, or one within CATCH_BY that the law no longer holds at
    the end (the cart ran past the track: the supervisor cut the effort); ``late``: the
    first catch after CATCH_BY.
    """
    if r['ok']:
        return 'ok'
    if r['catch_s'] is None:
        return 'never caught'
    if r['falls']:
        return 'lost'
    if not r['caught_in_time']:
        return 'late'
    if not r['held']:
        return 'lost'
    if r['peak_cart_m'] > CART_GOAL:
        return 'beyond 0.30 m'
    return 'not tight'


def summary(rows: list[dict]) -> dict[str, Any]:
    tu = [r['time_to_upright_s'] for r in rows if r['time_to_upright_s'] is not None]
    ok = sum(r['ok'] for r in rows)
    return {
        'rigs': len(rows),
        'ok': ok,
        'ok_pct': 100.0 * ok / max(1, len(rows)),
        'outcomes': {o: sum(outcome(r) == o for r in rows) for o in OUTCOMES},
        'caught_in_time': sum(r['caught_in_time'] for r in rows),
        'falls': sum(r['falls'] for r in rows),
        'tight': sum(r['tight'] for r in rows),
        'time_to_upright_median_s': float(np.median(tu)) if tu else None,
        'time_to_upright_worst_s': float(np.max(tu)) if tu else None,
        'swings_median': float(np.median([r['swings'] for r in rows])),
        'swings_max': float(np.max([r['swings'] for r in rows])),
        'peak_cart_worst_m': float(np.max([r['peak_cart_m'] for r in rows])),
        'peak_cart_median_m': float(np.median([r['peak_cart_m'] for r in rows])),
        'pole_counts_median': float(np.median([r['pole_counts'] for r in rows])),
        'cart_tail_median_m': float(np.median([r['cart_tail_m'] for r in rows])),
        'tv_median': float(np.median([r['tv_per_s'] for r in rows])),
        'failures': [
            {
                'rig': r['rig'],
                **{
                    k: r[k]
                    for k in (
                        'catch_s',
                        'falls',
                        'peak_cart_m',
                        'pole_counts',
                        'cart_tail_m',
                        'tv_per_s',
                        'held',
                        'pivot_accel',
                        'identified',
                    )
                    if k in r
                },
            }
            for r in rows
            if not r['ok']
        ],
    }


def _commit(params: str | Path | None) -> str:
    """The last commit of the params file the study ran (and whether it is modified)."""
    from fdtsmc_ros.params.resources import config_file

    path = str(Path(params if params is not None else config_file('rig')).resolve())
    try:
        out = subprocess.run(
            ['git', 'log', '-1', '--format=%h', '--', path],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=Path(__file__).resolve().parents[2],
        )
        dirty = subprocess.run(
            ['git', 'status', '--porcelain', '--', path],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=Path(__file__).resolve().parents[2],
        ).stdout.strip()
        return out.stdout.strip() + (' (modified in the working tree)' if dirty else '')
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def _fmt(v: Any, scale: float = 1.0, d: int = 2) -> str:
    return '-' if v is None else f'{v * scale:.{d}f}'


def markdown(res: dict) -> str:
    s = res['summary']
    how = ', each on the params `fdtsmc identify` wrote for it' if res.get('identified') else ''
    lines = [
        f'Swing-up on {s["rigs"]} rigs of the family (seed {res["seed"]}), '
        f'{res["duration_s"]:g} s each, {Path(res["params"]).name} at '
        f'{res.get("params_commit", res.get("rig_yaml_commit"))}{how}:',
        '',
        f'- meets every goal: {s["ok"]} of {s["rigs"]} ({s["ok_pct"]:.0f} %); caught within '
        f'{CATCH_BY:g} s: {s["caught_in_time"]}; tight: {s["tight"]}; fall-backs: '
        f'{s["falls"]}',
        f'- time to upright (swing-up start to catch): median '
        f'{_fmt(s["time_to_upright_median_s"])} s, worst '
        f'{_fmt(s["time_to_upright_worst_s"])} s',
        '- outcomes: ' + ', '.join(f'{o} {k}' for o, k in s['outcomes'].items()),
        f'- swings (two rate reversals each): median {s["swings_median"]:.1f}, '
        f'most {s["swings_max"]:.1f}',
        f'- peak cart excursion: median {_fmt(s["peak_cart_median_m"], 100, 1)} cm, worst '
        f'{_fmt(s["peak_cart_worst_m"], 100, 1)} cm',
        f'- last {min(WINDOW, res["duration_s"] / 2):g} s: pole median '
        f'{s["pole_counts_median"]:.1f} counts, cart {_fmt(s["cart_tail_median_m"], 100, 1)}'
        f' cm, sum |du| {s["tv_median"]:.1f} N/s',
        '',
    ]
    if res.get('realistic_rig'):
        r = res['realistic_rig']
        lines += [
            f'Realistic rig: caught at {_fmt(r["catch_s"])} s, {r["swings"]:.1f} swings, '
            f'cart peak {_fmt(r["peak_cart_m"], 100, 1)} cm, pole {r["pole_counts"]:.1f} '
            f'counts, cart {_fmt(r["cart_tail_m"], 100, 1)} cm, {r["tv_per_s"]:.1f} N/s, '
            f'ok {r["ok"]}',
            '',
        ]
    if s['failures']:
        lines.append('Failures:')
        for f in s['failures']:
            lines.append(
                f'- {f["rig"]} (pivot needs {f["pivot_accel"]:.1f} m/s^2): catch '
                f'{_fmt(f["catch_s"])} s, falls {f["falls"]}, '
                f'cart peak {_fmt(f["peak_cart_m"], 100, 1)} cm, pole '
                f'{f["pole_counts"]:.1f} counts, cart {_fmt(f["cart_tail_m"], 100, 1)} '
                f'cm, {f["tv_per_s"]:.1f} N/s, held {f["held"]}'
            )
    return '\n'.join(lines) + '\n'


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    ap.add_argument('--n', type=int, default=48, help='rigs drawn from the family (48)')
    ap.add_argument('--seed', type=int, default=0, help='family seed (0)')
    ap.add_argument('--out', type=Path, default=None, help='write swing_up.json and .md here')
    ap.add_argument('--params', type=Path, default=None, help='params file (config/rig.yaml)')
    ap.add_argument(
        '--set',
        nargs='+',
        action='extend',
        default=[],
        metavar='NAME=VALUE',
        help='override controller or swing_up* parameters (several after one --set, or '
        '--set repeated: every one is applied)',
    )
    ap.add_argument('--duration', type=float, default=DURATION, help='seconds a run (60)')
    ap.add_argument('--jobs', type=int, default=1, help='local processes (1)')
    ap.add_argument(
        '--identified',
        action='store_true',
        help='each rig first identified as `fdtsmc identify` does (a rehearsed 60 s '
        'excitation, fitted from counts) and run on the params it writes',
    )
    ap.add_argument(
        '--basin',
        action='store_true',
        help='only the catch basin on the realistic rig: the catch law against the balancing law',
    )


def run(args: argparse.Namespace) -> int:
    import yaml

    try:
        overrides = {}
        for item in args.set:
            name, sep, text = item.partition('=')
            if not sep or not name:
                raise ParameterError('--set', 'NAME=VALUE', item)
            overrides[name] = yaml.safe_load(text)
        if args.basin:
            kept = basin(args.params, overrides)
            for label, k in kept.items():
                print(
                    f'{label}: kept {sum(k)} of {len(k)} starts (x1 0.15 rad, x2 +-1 rad/s, '
                    f'x3 0 or 0.1 m, x4 -0.6..0.6 m/s)'
                )
            return 0
        res = study(
            args.n,
            args.seed,
            args.params,
            overrides,
            args.duration,
            args.jobs,
            identified=args.identified,
        )
    except (ParameterError, OSError, ValueError) as e:
        print(f'swing_up_study: {e}', file=sys.stderr)
        return 2
    text = markdown(res)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / 'swing_up.json').write_text(json.dumps(res, indent=1, default=str))
        (args.out / 'swing_up.md').write_text(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.studies.swing_up_study', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
