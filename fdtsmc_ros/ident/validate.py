"""``fdtsmc identify-validate``: identification checked on known plants, notes included.

Draws ``--n`` rigs from the family (config/rig_family.yaml, seeded), runs the default
excitation on each without ROS (ident.rehearse: the core plant, actuator and encoders as
sim_node steps them, commands with transport jitter and, with ``--host-stalls K``, the
stalls of a loaded host on the ROS path at K times this machine's rate: rehearse.HostStalls),
identifies each record as ``fdtsmc identify`` does, and prints per parameter

* coverage: how often the 95 % interval holds the truth (the goal: >= 90 %);
* errors: median, 95th percentile and worst |error| (% of the truth; delay in ms) and how
  often they are within the goal (5 % masses and length, 20 % friction or 0.05 N /
  0.1 N s/m, delay 2 ms; >= 95 % of truths);
* notes: every parameter held at nominal or wider than the goal, judged against the truth
  (the free fit's error, whether its interval, the one the note quotes, held the truth),
  the advice followed on a few of them (the same rig at the duration the note names), and
  every *silent miss* (a parameter reported identified whose error misses the goal);
* one line per goal, met or not. ``--duration D1 D2 ...``: all of it at each duration,
  then a table of the goals by duration (what fixes excitation.MIN_IDENT_DURATION).

``--emulator M`` also excites the first M draws on the emulated ODrive over the CAN hub
(ident.emulated: ``fdtsmc excite --rig`` through can_bridge_node, the drive's own timing),
``--ros M`` through ROS as a user would (``fdtsmc excite --sim-params``: sim_node, the
recorder and the excite node on this host); both run inside scripts/netns and are judged
against the sim's figures (SUBSET_MARGIN). Each draw's result is kept in ``--workdir``
(``--reuse`` reads them back instead of running again); ``--figure`` and ``--results``
write the figure and a docs/results page.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import platform
import sys
import tempfile
import time

import numpy as np

PHYS = ('m_c', 'm_p', 'L', 'cart_coulomb', 'cart_viscous', 'pole_damping', 'delay')
SHORT = {
    'm_c': 'm_c',
    'm_p': 'm_p',
    'L': 'L',
    'cart_coulomb': 'F_c',
    'cart_viscous': 'b_c',
    'pole_damping': 'b_p',
    'delay': 'delay',
}
COVERAGE_GOAL = 0.90
ERROR_GOAL = 0.95
# A subset of real runs (the emulated ODrive, or ROS on this host) agrees with the sim when
# its coverage and within-goal shares are no more than this below the sim's: a handful of
# draws, so one miss in 4 is 25 points (and 26 fails it).
SUBSET_MARGIN = 0.25
EMULATOR_LABEL = 'emulated ODrive over the CAN hub'
ROS_LABEL = 'ROS on this host (sim_node, recorder, excite node)'
SUBSET_SHORT = {EMULATOR_LABEL: 'on the emulated ODrive', ROS_LABEL: 'through ROS'}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--n', type=int, default=48, help='family draws, offline (48)')
    p.add_argument('--seed', type=int, default=7, help='family seed (7)')
    p.add_argument(
        '--duration',
        type=float,
        nargs='+',
        default=None,
        help='excitation, s; several: the family at each, and a table of the goals by '
        "duration (default: fdtsmc excite's default; the emulator subset runs at the first)",
    )
    p.add_argument(
        '--jitter', type=float, default=0.0005, help='command transport jitter, s (0.0005)'
    )
    p.add_argument(
        '--host-stalls',
        type=float,
        default=1.0,
        metavar='K',
        help="stalls of a loaded host on the ROS path at K times this machine's (1; 0: none)",
    )
    p.add_argument(
        '--emulator',
        type=int,
        default=0,
        metavar='M',
        help='also excite the first M draws on the emulated ODrive over the CAN hub, at the '
        'first --duration (inside scripts/netns)',
    )
    p.add_argument(
        '--ros',
        type=int,
        default=0,
        metavar='M',
        help='also excite the first M draws through ROS as a user would (fdtsmc excite '
        '--sim-params: sim_node, the recorder and the excite node on this host; at the first '
        '--duration, inside scripts/netns)',
    )
    p.add_argument('--rearm', type=int, default=20, help='with --emulator: excite --rearm (20)')
    p.add_argument('--workers', type=int, default=1, help='processes for the offline draws (1)')
    p.add_argument('--workdir', default=None, help='keep per-draw results here (a temp dir)')
    p.add_argument('--reuse', action='store_true', help='read results already in --workdir')
    p.add_argument(
        '--reidentify',
        action='store_true',
        help='with --emulator/--ros: identify the bags an earlier run left in --workdir again '
        'instead of exciting (the offline draws: --reuse, or run again)',
    )
    p.add_argument(
        '--follow-advice',
        type=int,
        default=4,
        metavar='N',
        help='re-run up to N draws that got a note at the first --duration at the duration '
        'the note advises, and say whether that pinned them (4; 0: do not)',
    )
    p.add_argument('--figure', default=None, help='write the figure (PNG) here')
    p.add_argument('--results', default=None, help='write a docs/results page (Markdown) here')
    p.add_argument('--json', default=None, help='write the statistics (JSON) here')


def truth_of(case, jitter: float, physics_hz: float = 1000.0) -> dict[str, float]:
    """What identify should find on a rehearsal of ``case``.

    The delay: transport + lag, + the wait for the next physics tick of a command that
    arrives within one (1 / physics_hz less the mean jitter).
    """
    from fdtsmc_ros.ident.report import case_truth

    wait = 1.0 / physics_hz - jitter / 2.0 if jitter else 0.0
    return case_truth(case, wait)


def _summary(res, truth: dict[str, float], extra: dict | None = None) -> dict:
    return {
        'truth': truth,
        'values': res.values,
        'se': res.se,
        'identified': res.identified,
        'held': list(res.held),
        'free_values': res.free_values,
        'free_se': res.free_se,
        'notes': res.notes,
        'advice': res.advice,
        'fit_pct': res.fit_pct,
        'windows': int(len(res.windows.start)),
        **(extra or {}),
    }


def offline_draw(job: tuple) -> dict:
    """One family draw rehearsed and identified; its summary (or its error).

    ``job``: (case, draw index, duration, jitter, host-stall factor). The rehearsal's
    randomness (jitter, stalls) is seeded by the draw index; the multisine's phases are
    fdtsmc excite's default (seed 0).
    """
    from fdtsmc_ros.ident.bagdata import IdentError, with_command_timeout
    from fdtsmc_ros.ident.excitation import ExcitationDesign
    from fdtsmc_ros.ident.fit import identify
    from fdtsmc_ros.ident.rehearse import COMMAND_TIMEOUT, HostStalls, rehearse

    case, i, duration, jitter, stalls = job
    t0 = time.monotonic()
    host = HostStalls().scaled(stalls) if stalls > 0 else None
    rec = rehearse(
        case, ExcitationDesign(duration=duration), seed=i, command_jitter=jitter, host=host
    )
    if host is not None:
        rec = with_command_timeout(rec, COMMAND_TIMEOUT)
    truth = truth_of(case, jitter)
    try:
        res = identify(rec)
    except IdentError as exc:
        return {'draw': i, 'duration': duration, 'error': str(exc), 'truth': truth}
    extra = {'duration': duration, 'seconds': time.monotonic() - t0}
    return {'draw': i, **_summary(res, truth, extra)}


def emulated(case, i: int, duration: float, work: Path, rearm: int, again: bool = False) -> dict:
    """One draw excited on the emulated ODrive and identified; its summary (or error).

    ``again``: identify the bag an earlier run left instead of exciting (an estimator
    change re-measured on the same records).
    """
    from fdtsmc_ros.ident.bagdata import IdentError, read_record, with_command_timeout
    from fdtsmc_ros.ident.emulated import excite_on_emulator
    from fdtsmc_ros.ident.excitation import MIN_IDENT_DURATION
    from fdtsmc_ros.ident.fit import identify

    t0 = time.monotonic()
    out = work / f'emu{i}_{duration:g}s'
    if again and (out / 'bag').is_dir():
        from fdtsmc_ros.ident.emulated import EmulatedRun, case_truth

        run = EmulatedRun(out / 'bag', case_truth(case), 0, '', '', -1)
    else:
        run = excite_on_emulator(
            case, duration, out, rearm=rearm, seed=i, short=duration < MIN_IDENT_DURATION
        )
    if run.returncode != 0:
        tail = (run.stdout + run.stderr).strip().splitlines()[-1:] or ['']
        return {'draw': i, 'error': f'excite exit {run.returncode}: {tail[0]}', 'truth': run.truth}
    try:
        res = identify(with_command_timeout(read_record(run.bag), 0.05))
    except IdentError as exc:
        return {'draw': i, 'error': str(exc), 'truth': run.truth}
    return {
        'draw': i,
        **_summary(res, run.truth, {'rearmed': run.rearmed, 'seconds': time.monotonic() - t0}),
    }


def ros_sim(case, i: int, duration: float, work: Path, again: bool = False) -> dict:
    """One draw excited through ROS as a user would, then identified; its summary or error.

    ``fdtsmc excite --sim-params`` (sim_node, recorder_node, the excite node on this host,
    the excite default seed, as offline). The truth: the draw's plant, and as the delay its
    transport delay + lag + half a physics step (report.truth_from_sim_params). Inside
    scripts/netns.
    """
    import subprocess

    import yaml

    from fdtsmc_ros.ident.bagdata import IdentError, read_record, with_command_timeout
    from fdtsmc_ros.ident.excitation import MIN_IDENT_DURATION
    from fdtsmc_ros.ident.fit import identify
    from fdtsmc_ros.ident.report import SIM, sim_params_of, truth_from_sim_params
    from fdtsmc_ros.params import files

    t0 = time.monotonic()
    out = work / f'ros{i}_{duration:g}s'
    out.mkdir(parents=True, exist_ok=True)
    sim = sim_params_of(case)
    plant = out / 'plant.yaml'
    plant.write_text(yaml.safe_dump(files.document({SIM: sim})))
    truth = truth_from_sim_params(sim)
    bag = out / 'bag'
    if not (again and bag.is_dir()):
        if bag.exists():
            import shutil

            shutil.rmtree(bag)
        argv = ['--duration', f'{duration:g}', '--bag', str(bag), '--sim-params', str(plant)]
        if duration < MIN_IDENT_DURATION:
            argv.append('--short')
        r = subprocess.run(
            [sys.executable, '-m', 'fdtsmc_ros.cli.excite', *argv],
            capture_output=True,
            text=True,
            timeout=duration + 180.0,
        )
        (out / 'excite.out').write_text(r.stdout + r.stderr)
        if r.returncode != 0:
            tail = (r.stdout + r.stderr).strip().splitlines()[-1:] or ['']
            return {'draw': i, 'error': f'excite exit {r.returncode}: {tail[0]}', 'truth': truth}
    try:
        rec = with_command_timeout(read_record(bag), 0.05)
        res = identify(rec)
    except IdentError as exc:
        return {'draw': i, 'error': str(exc), 'truth': truth}
    rate = len(rec.t_js) / max(rec.duration, 1e-9)
    extra = {'seconds': time.monotonic() - t0, 'joint_state_hz': rate}
    return {'draw': i, **_summary(res, truth, extra)}


def error_of(k: str, est: float, truth: float) -> float:
    """|error| as the goal counts it: % of the truth (delay: ms)."""
    if k == 'delay':
        return abs(est - truth) * 1e3
    return 100.0 * abs(est - truth) / abs(truth) if abs(truth) > 1e-12 else math.nan


def goal_ratio(k: str, est: float, truth: float) -> float:
    """|error| over the goal's tolerance (fit.goal_limit of the truth): <= 1 meets it."""
    from fdtsmc_ros.ident.fit import goal_limit

    return abs(est - truth) / goal_limit(k, truth)


def stats(rows: list[dict]) -> dict:
    """Coverage, errors, goal shares and note checks over ``rows`` (completed draws).

    Coverage counts fitted values only (a held one has no interval of its own). Errors
    count every draw, a held value's too: a held value is the nominal one, and misses the
    goal if the nominal does. Each note is checked against the truth: *needed* when the
    free fit (every parameter free, what the note measured) missed the goal; its stated
    half-width *honest* when that free interval held the truth. A *silent miss* is a value
    reported identified whose error misses the goal.
    """
    from fdtsmc_ros.ident.report import tolerance_met

    ok = [r for r in rows if 'values' in r]
    out: dict = {'draws': len(rows), 'completed': len(ok), 'per': {}, 'notes': []}
    for k in PHYS:
        inside, goal, errs, z, ratio, fitted, held = 0, 0, [], [], [], 0, 0
        for r in ok:
            v, se, tv = r['values'][k], r['se'][k], r['truth'][k]
            goal += tolerance_met(k, v, tv)
            errs.append(error_of(k, v, tv))
            ratio.append(goal_ratio(k, v, tv))
            if k in r['held']:
                held += 1
                continue
            fitted += 1
            inside += abs(v - tv) <= 2.0 * se
            z.append((v - tv) / se if se > 0 else math.inf)
        e = np.array([x for x in errs if math.isfinite(x)])
        out['per'][k] = {
            'fitted': fitted,
            'held': held,
            'inside': inside,
            'coverage': inside / fitted if fitted else math.nan,
            'within_goal': goal,
            'goal_share': goal / len(ok) if ok else math.nan,
            'median': float(np.median(e)) if len(e) else math.nan,
            'p95': float(np.quantile(e, 0.95)) if len(e) else math.nan,
            'worst': float(np.max(e)) if len(e) else math.nan,
            'z': z,
            'errors': errs,
            'goal_ratio': ratio,
        }
    silent = []
    n_identified = 0
    for r in ok:
        for k in PHYS:
            held = k in r['held']
            n_identified += not held and bool(r['identified'][k])
            if held or not r['identified'][k]:
                fv, fse, tv = r['free_values'][k], r['free_se'][k], r['truth'][k]
                out['notes'].append(
                    {
                        'draw': r['draw'],
                        'param': k,
                        'kind': 'held' if held else 'wide',
                        'free_error': error_of(k, fv, tv),
                        'free_half_width': error_of(k, fv + 2.0 * fse, fv),
                        'needed': not tolerance_met(k, fv, tv),
                        'honest': abs(fv - tv) <= 2.0 * fse,
                        'advice': (r.get('advice') or {}).get(k, math.inf),
                    }
                )
            elif not tolerance_met(k, r['values'][k], r['truth'][k]):
                silent.append({'draw': r['draw'], 'param': k})
    out['silent_misses'] = silent
    out['identified_values'] = n_identified
    out['failed'] = [{'draw': r['draw'], 'error': r['error']} for r in rows if 'values' not in r]
    return out


def follow_advice(
    rows: list[dict],
    cases: list,
    jitter: float,
    stalls: float,
    most: int,
    work: Path | None = None,
    reuse: bool = False,
):
    """Re-run up to ``most`` noted draws at the duration their notes advise.

    The same truth and rehearsal seed at the longest duration its notes name (a note that
    advises a harder excitation instead is not followed). Returns (draw, duration, the
    noted parameters, of them now identified, of them now within the goal) per run. Each
    run is kept in ``work`` (``reuse`` reads it back: an advised run is up to 300 s long).
    """
    done = []
    for r in rows:
        if len(done) >= most or 'values' not in r:
            continue
        noted = [k for k in PHYS if k in r['held'] or not r['identified'][k]]
        advice = [(r.get('advice') or {}).get(k, math.inf) for k in noted]
        finite = [a for a in advice if math.isfinite(a)]
        if not noted or not finite:
            continue
        duration = max(finite)
        job = (cases[r['draw']], r['draw'], duration, jitter, stalls)
        if work is None:
            again = offline_draw(job)
        else:
            kept = work / f'advice{r["draw"]}_{duration:g}s_x{stalls:g}_j{jitter:g}.json'
            again = _load_or_run(kept, reuse, lambda job=job: offline_draw(job))
        if 'values' not in again:
            done.append((r['draw'], duration, noted, [], []))
            continue
        from fdtsmc_ros.ident.report import tolerance_met

        pinned = [k for k in noted if again['identified'][k] and k not in again['held']]
        within = [k for k in noted if tolerance_met(k, again['values'][k], again['truth'][k])]
        done.append((r['draw'], duration, noted, pinned, within))
        print(
            f'  advice: draw {r["draw"]} at {duration:.0f} s: {len(pinned)} of {len(noted)} '
            f'noted now identified, {len(within)} within the goal',
            flush=True,
        )
    return done


def _unit(k: str) -> str:
    return 'ms' if k == 'delay' else '%'


def format_stats(s: dict, label: str) -> list[str]:
    lines = [f'{label}: {s["completed"]} of {s["draws"]} draws identified']
    head = f'{"":24s}' + ''.join(f'{SHORT[k]:>12s}' for k in PHYS)
    lines.append(head)
    per = s['per']
    lines.append(
        f'{"truth in 95 % interval":24s}'
        + ''.join(
            f'{per[k]["inside"]:>6d}/{per[k]["fitted"]:<2d}{_pct(per[k]["coverage"])}' for k in PHYS
        )
    )
    lines.append(
        f'{"error within goal":24s}'
        + ''.join(
            f'{per[k]["within_goal"]:>6d}/{s["completed"]:<2d}{_pct(per[k]["goal_share"])}'
            for k in PHYS
        )
    )
    lines.append(f'{"held at nominal":24s}' + ''.join(f'{per[k]["held"]:>12d}' for k in PHYS))
    for name in ('median', 'p95', 'worst'):
        lines.append(
            f'{"|error| " + name:24s}'
            + ''.join(f'{per[k][name]:>9.3g} {_unit(k):2s}' for k in PHYS)
        )
    notes = s['notes']
    lines.append(
        f'notes: {sum(n["kind"] == "held" for n in notes)} held at nominal, '
        f'{sum(n["kind"] == "wide" for n in notes)} wider than the goal; the free fit missed '
        f'the goal on {sum(n["needed"] for n in notes)} of them, and its interval held the '
        f'truth on {sum(n["honest"] for n in notes)}; silent misses (identified, error '
        f'outside the goal): {len(s["silent_misses"])}'
        + ''.join(f'; draw {m["draw"]} {m["param"]}' for m in s['silent_misses'])
    )
    for n in notes:
        adv = f'advised {n["advice"]:.0f} s' if math.isfinite(n['advice']) else 'advised: harder'
        lines.append(
            f'  draw {n["draw"]} {n["param"]} {n["kind"]}: free-fit error '
            f'{n["free_error"]:.3g} {_unit(n["param"])}, half-width {n["free_half_width"]:.3g} '
            f'{_unit(n["param"])}, '
            + ('missed the goal' if n['needed'] else 'within the goal')
            + (', interval held the truth' if n['honest'] else ', interval MISSED the truth')
            + f', {adv}'
        )
    for f in s['failed']:
        lines.append(f'  draw {f["draw"]}: {f["error"]}')
    return lines


def _pct(x: float) -> str:
    return '    ' if not math.isfinite(x) else f'{100 * x:3.0f}%'


def verdict(sim: dict, subsets: dict | None = None, advice: list | None = None) -> list[str]:
    """One line per goal: met or not, with the figure that decides it."""
    per = sim['per']
    cov = min((per[k]['coverage'] for k in PHYS if per[k]['fitted']), default=math.nan)
    low_cov = [k for k in PHYS if per[k]['fitted'] and per[k]['coverage'] < COVERAGE_GOAL]
    err = min(per[k]['goal_share'] for k in PHYS)
    low_err = [k for k in PHYS if per[k]['goal_share'] < ERROR_GOAL]
    failed = sim['draws'] - sim['completed']
    out = [
        f'goal: 95 % intervals hold the truth on >= {COVERAGE_GOAL:.0%} of each parameter: '
        + ('met' if not low_cov else 'NOT met on ' + ', '.join(SHORT[k] for k in low_cov))
        + f' (lowest {100 * cov:.0f} %)',
        f'goal: errors within the goal on >= {ERROR_GOAL:.0%} of draws, each parameter: '
        + ('met' if not low_err and not failed else 'NOT met')
        + (' on ' + ', '.join(SHORT[k] for k in low_err) if low_err else '')
        + f' (lowest {100 * err:.0f} %'
        + (f'; {failed} draws not identified at all' if failed else '')
        + ')',
        # Not one of the goals (its error goal allows 5 % outside, and a 95 %
        # interval misses now and then): the count, and its share of what was identified.
        f'check: silent misses (identified, outside the goal): {len(sim["silent_misses"])} '
        f'of {sim.get("identified_values", 0)} identified values'
        + ''.join(f'; draw {m["draw"]} {SHORT[m["param"]]}' for m in sim['silent_misses']),
    ]
    notes = sim['notes']
    if notes:
        honest = sum(n['honest'] for n in notes)
        line = (
            f'notes: {len(notes)}, each with its measured half-width; that half-width held the '
            f"free fit's truth on {honest} of {len(notes)}"
        )
        if advice:
            n_noted = sum(len(a[2]) for a in advice)
            line += (
                f'; advice followed on {len(advice)} draws: {sum(len(a[3]) for a in advice)} '
                f'of {n_noted} noted parameters then identified, '
                f'{sum(len(a[4]) for a in advice)} within the goal'
            )
        out.append(line)
    else:
        out.append('notes: none (every parameter of every draw identified)')
    for label, st in (subsets or {}).items():
        lost = st['draws'] - st['completed']
        if not st['completed']:
            out.append(f'goal: {label}: NOT met (no run completed)')
            continue
        bad = [
            k
            for k in PHYS
            if st['per'][k]['goal_share'] < per[k]['goal_share'] - SUBSET_MARGIN
            or (
                st['per'][k]['fitted']
                and st['per'][k]['coverage'] < per[k]['coverage'] - SUBSET_MARGIN
            )
        ]
        out.append(
            f'goal: {label} within {100 * SUBSET_MARGIN:.0f} points of the sim (coverage '
            'and within-goal share, each parameter): '
            + ('met' if not bad and not lost else 'NOT met')
            + (' on ' + ', '.join(SHORT[k] for k in bad) if bad else '')
            + (f' ({lost} of {st["draws"]} runs did not complete)' if lost else '')
        )
    return out


def figure(sim: dict, subsets: dict | None, path: Path, title: str) -> None:
    """|error| / goal, and error / reported SE, per parameter: sim draws and each subset."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 7.5))
    rng = np.random.default_rng(0)
    sets = [('sim (rehearsal)', sim, 'o', 'C0')] + [
        (label, st, mark, colour)
        for (label, st), mark, colour in zip((subsets or {}).items(), '^s', ('C3', 'C2'))
    ]
    width = 0.6 / len(sets)
    for i, k in enumerate(PHYS):
        for j, (_, st, mark, colour) in enumerate(sets):
            if not st or not st['completed']:
                continue
            dx = (j - (len(sets) - 1) / 2) * width
            ratio = np.maximum(np.array(st['per'][k]['goal_ratio'], float), 1e-4)
            jitter = rng.uniform(-0.25, 0.25, len(ratio)) * width
            ax[0].plot(i + dx + jitter, ratio, mark, ms=3, color=colour)
            z = np.clip(np.array(st['per'][k]['z'], float), -8, 8)
            ax[1].plot(
                i + dx + rng.uniform(-0.25, 0.25, len(z)) * width, z, mark, ms=3, color=colour
            )
            cov = st['per'][k]['coverage']
            if math.isfinite(cov):
                ax[1].text(i + dx, 8.6, f'{100 * cov:.0f}%', ha='center', fontsize=6, color=colour)
    ax[0].axhline(1.0, color='k', lw=0.8, ls='--')
    ax[0].set_yscale('log')
    ax[0].set_ylabel('|error| / goal (dashed: the goal)')
    ax[0].set_title(title, fontsize=9)
    for y in (-2, 2):
        ax[1].axhline(y, color='k', lw=0.8, ls='--')
    ax[1].set_ylim(-9, 9.6)
    ax[1].set_ylabel('error / reported SE (clipped at 8)')
    for a in ax:
        a.set_xticks(range(len(PHYS)), [SHORT[k] for k in PHYS])
        a.grid(alpha=0.3)
    for label, st, mark, colour in sets:
        if st and st['completed']:
            ax[1].plot([], [], mark, color=colour, label=f'{label}: {st["completed"]} draws')
    ax[1].legend(loc='lower right', fontsize=7)
    ax[1].text(
        0.01,
        0.02,
        'numbers on top: share inside the 95 % interval',
        transform=ax[1].transAxes,
        fontsize=7,
    )
    ax[0].text(
        0.01,
        0.02,
        'goal: 5 % masses and length, 20 % or 0.05 N / 0.1 N s/m friction, 20 % or '
        '3e-4 N m s pivot, 2 ms delay (floored at 1e-4)',
        transform=ax[0].transAxes,
        fontsize=7,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _load_or_run(path: Path, reuse: bool, fn) -> dict:
    if reuse and path.is_file():
        return json.loads(path.read_text())
    r = fn()
    path.write_text(json.dumps(r, default=float))
    return r


def family_at(args, cases: list, duration: float, work: Path) -> list[dict]:
    """Every draw rehearsed and identified at ``duration`` (kept in ``work``)."""
    tag = f'{duration:g}s_x{args.host_stalls:g}_j{args.jitter:g}'
    jobs = [(c, i, duration, args.jitter, args.host_stalls) for i, c in enumerate(cases)]
    done = {}
    for j in jobs:
        f = work / f'sim{j[1]}_{tag}.json'
        if args.reuse and f.is_file():
            done[j[1]] = json.loads(f.read_text())
    todo = [j for j in jobs if j[1] not in done]

    def keep(r: dict) -> None:
        done[r['draw']] = r
        (work / f'sim{r["draw"]}_{tag}.json').write_text(json.dumps(r, default=float))
        _progress(r, f'{duration:g} s ')

    if args.workers > 1 and len(todo) > 1:
        from multiprocessing import get_context

        with get_context('spawn').Pool(args.workers) as pool:
            for r in pool.imap_unordered(offline_draw, todo):
                keep(r)
    else:
        for j in todo:
            keep(offline_draw(j))
    return [done[i] for i in range(len(cases))]


def met(sim: dict) -> dict[str, bool]:
    """The issue's goals at one duration: coverage and errors (verdict's).

    Silent misses are counted beside them, not a goal of their own: the error goal (95 % of
    draws within it) allows a few, and a 95 % interval misses the truth now and then.
    """
    per = sim['per']
    return {
        'coverage': all(per[k]['coverage'] >= COVERAGE_GOAL for k in PHYS if per[k]['fitted']),
        'errors': sim['completed'] == sim['draws']
        and all(per[k]['goal_share'] >= ERROR_GOAL for k in PHYS),
    }


def sweep_table(by_duration: dict[float, dict]) -> list[str]:
    """One line per duration: the lowest coverage and within-goal share, notes, verdict."""
    lines = [
        'duration   lowest coverage   lowest within goal   held   wide   silent misses   goals',
    ]
    for d, sim in sorted(by_duration.items()):
        per = sim['per']
        cov = min((per[k]['coverage'] for k in PHYS if per[k]['fitted']), default=math.nan)
        kc = min((k for k in PHYS if per[k]['fitted']), key=lambda k: per[k]['coverage'])
        share = min(per[k]['goal_share'] for k in PHYS)
        ks = min(PHYS, key=lambda k: per[k]['goal_share'])
        n_held = sum(n['kind'] == 'held' for n in sim['notes'])
        n_wide = sum(n['kind'] == 'wide' for n in sim['notes'])
        ok = all(met(sim).values())
        lines.append(
            f'{d:6g} s   {100 * cov:5.1f} % ({SHORT[kc]:>5s})   {100 * share:5.1f} % '
            f'({SHORT[ks]:>5s})      {n_held:4d}   {n_wide:4d}   {len(sim["silent_misses"]):13d}'
            f'   {"met" if ok else "NOT met"}'
        )
    return lines


def run(args: argparse.Namespace) -> int:
    from fdtsmc_ros.ident.excitation import ExcitationDesign
    from fdtsmc_ros.model.family import load_family

    if args.n < 1 or args.emulator < 0 or args.emulator > args.n or args.workers < 1:
        print('error: --n >= 1, 0 <= --emulator <= --n, --workers >= 1', file=sys.stderr)
        return 2
    durations = args.duration or [ExcitationDesign().duration]
    if not all(math.isfinite(d) and d > 0 for d in durations):
        print('error: --duration must be > 0', file=sys.stderr)
        return 2
    work = Path(args.workdir or tempfile.mkdtemp(prefix='fdtsmc_ident_validate_'))
    work.mkdir(parents=True, exist_ok=True)
    cases = load_family().sample(args.n, args.seed)
    first = durations[0]
    print(
        f'identify-validate: {args.n} draws of config/rig_family.yaml (family seed '
        f'{args.seed}; rehearsal seed = draw index) at '
        + ', '.join(f'{d:g}' for d in durations)
        + f' s of excitation, jitter {args.jitter * 1e3:g} ms, host stalls '
        f'x{args.host_stalls:g}'
        + (
            f'; the first {args.emulator} also on the emulated ODrive at {first:g} s'
            if args.emulator
            else ''
        )
        + f'; results in {work}',
        flush=True,
    )
    t0, c0 = time.monotonic(), time.process_time()
    by_duration: dict[float, dict] = {}
    lines: list[str] = []
    advice_all = {}
    subsets_all: dict[float, dict] = {}
    for d in durations:
        rows = family_at(args, cases, d, work)
        sim = by_duration[d] = stats(rows)
        # The advice is followed at the first duration only (the default's notes; an advised
        # run is long), as the subsets are.
        advice = (
            follow_advice(
                rows, cases, args.jitter, args.host_stalls, args.follow_advice, work, args.reuse
            )
            if args.follow_advice and d == first
            else None
        )
        advice_all[d] = advice
        subsets: dict[str, dict] = {}
        for label, count, tag, fn in (
            (EMULATOR_LABEL, args.emulator, 'emu', emulated),
            (ROS_LABEL, args.ros, 'ros', None),
        ):
            rows_k = []
            for i in range(count if d == first else 0):  # the subsets at the first only

                def one(i: int = i, d: float = d, fn=fn) -> dict:
                    if fn is None:
                        return ros_sim(cases[i], i, d, work, args.reidentify)
                    return fn(cases[i], i, d, work, args.rearm, args.reidentify)

                reuse = args.reuse and not args.reidentify
                r = _load_or_run(work / f'{tag}{i}_{d:g}s.json', reuse, one)
                _progress(r, f'{tag} {d:g} s ')
                rows_k.append(r)
            if rows_k:
                subsets[label] = stats(rows_k)
        lines += format_stats(sim, f'sim ({d:g} s, host stalls x{args.host_stalls:g})')
        for label, st in subsets.items():
            lines += [''] + format_stats(st, f'{label} ({d:g} s)')
        lines += [''] + verdict(sim, subsets, advice) + ['']
        subsets_all[d] = subsets
        if d == first:
            first_sim, first_subsets = sim, subsets
    if len(durations) > 1:
        lines += sweep_table(by_duration) + ['']
    lines.append(
        f'{time.monotonic() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU in this '
        'process (the emulator runs in its own)'
    )
    print('\n'.join(lines))
    argv = getattr(args, 'argv', None) or sys.argv[1:]
    # How it was run, as a user would type it again (the module, or the fdtsmc command).
    prog = (
        '.venv/bin/python -m fdtsmc_ros.ident.validate'
        if Path(sys.argv[0]).name == 'validate.py'
        else 'fdtsmc identify-validate'
    )
    netns = 'scripts/netns ' if (args.emulator or args.ros) else ''
    niceness = os.nice(0)  # as it ran: the header says how
    nice = f'nice -n {niceness} ' if niceness > 0 else ''
    command = f'{netns}{nice}{prog} ' + ' '.join(a for a in argv if a != 'identify-validate')
    title = (
        f'{first_sim["completed"]} family draws (family seed {args.seed}), {first:g} s '
        f'excitation, host stalls x{args.host_stalls:g}'
        + ''.join(
            f'; {st["completed"]} {SUBSET_SHORT[label]}' for label, st in first_subsets.items()
        )
    )
    if args.figure:
        figure(first_sim, first_subsets, Path(args.figure), title)
        print(f'figure: {args.figure}')
    if args.results:
        write_results(Path(args.results), command, args, lines, title)
        print(f'results: {args.results}')
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    'durations': {f'{d:g}': by_duration[d] for d in durations},
                    'subsets': {f'{d:g}': subsets_all[d] for d in durations},
                    'advice': {f'{d:g}': advice_all[d] for d in durations},
                },
                default=float,
            )
        )
    return 0


def _progress(r: dict, what: str = '') -> None:
    """One line per draw as it completes: each error (* outside its interval), held ones."""
    if 'values' not in r:
        print(f'  {what}draw {r["draw"]}: {r["error"]}', flush=True)
        return
    cells = []
    for k in PHYS:
        v, tv = r['values'][k], r['truth'][k]
        mark = '' if k in r['held'] or abs(v - tv) <= 2 * r['se'][k] else '*'
        cells.append(f'{SHORT[k]} {error_of(k, v, tv):.2g}{_unit(k)}{mark}')
    held = f' held {"/".join(r["held"])}' if r['held'] else ''
    print(f'  {what}draw {r["draw"]}: ' + ', '.join(cells) + held, flush=True)


def write_results(path: Path, command: str, args, lines: list[str], title: str) -> None:
    """A docs/results page: the header ``fdtsmc docs --check`` reads, the figure, the table."""
    figure_name = (
        os.path.relpath(Path(args.figure).resolve(), path.resolve().parent) if args.figure else ''
    )
    load = os.getloadavg()[0]
    head = (
        '<!-- results\n'
        f'command: {command}\n'
        'sources: fdtsmc_ros/ident/fit.py fdtsmc_ros/ident/model.py '
        'fdtsmc_ros/ident/rehearse.py fdtsmc_ros/ident/excitation.py '
        'fdtsmc_ros/ident/validate.py fdtsmc_ros/ident/emulated.py '
        'fdtsmc_ros/config/rig_family.yaml\n'
        f'machine: {platform.node()}, {os.cpu_count()} cores, {platform.platform()}, '
        f'Python {platform.python_version()} (shared; 1-min load {load:.1f} at the end)\n'
        f'date: {time.strftime("%Y-%m-%d")}\n'
        '-->\n'
    )
    body = [
        '# Identification validation',
        '',
        f'{title}. Written by the command above (`fdtsmc_ros/ident/validate.py`; what it '
        'does and how to read it: [identification.md](../identification.md#validation-'
        'fdtsmc-identify-validate-fdtsmc_rosidentvalidatepy)). Family draws from '
        f'`config/rig_family.yaml` with family seed {args.seed}, each rehearsal seeded by its '
        "draw index; the excitation is `fdtsmc excite`'s default (multisine seed 0).",
        '',
        'How to read it: *truth in 95 % interval* counts fitted values only (a held one has '
        'no interval of its own); *error within goal* counts every draw (a held value is the '
        'nominal one, and misses if the nominal does): 5 % masses and length, 20 % or '
        '0.05 N / 0.1 N s/m friction, 20 % or 3e-4 N m s pivot damping, 2 ms delay; a '
        '*silent miss* is a value reported identified whose error misses the goal. Each note '
        "(held, or wider than the goal) is judged against the truth: did the free fit's "
        'interval, the one the note quotes, hold the truth, and did the free fit miss the '
        'goal; *advice followed* re-runs a noted draw at the duration its note names.',
        '',
    ]
    if figure_name:
        body += [f'![validation]({figure_name})', '']
    body += ['```', *lines, '```', '']
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(head + '\n'.join(body))


def main(argv: list[str] | None = None) -> int:
    from fdtsmc_ros.runs.entry import standalone

    given = list(sys.argv[1:] if argv is None else argv)

    def run_as_given(args: argparse.Namespace) -> int:
        args.argv = given  # the results header's command: what was typed, not sys.argv
        return run(args)

    return standalone(
        'fdtsmc_ros.ident.validate',
        __doc__,
        add_arguments,
        run_as_given,
        given,
        prog='fdtsmc identify-validate',
    )


if __name__ == '__main__':
    sys.exit(main())
