"""``fdtsmc identify BAG --out FILE.yaml``: the rig's parameters from a recorded run.

Reads /joint_states (whole encoder counts) and /effort_controller/commands from any bag
(``fdtsmc excite``'s first, an ordinary balancing run too), estimates m_c, m_p, L, the
cart's Coulomb and viscous friction, the pivot damping and the effort-to-motion delay with
95 % intervals (ident.fit: equation error, then simulation error over windows, cluster-
robust covariance), prints the table with the held-out fit, writes a params YAML whose
``fdtsmc_controller`` and ``cartpole_sim`` sections load directly (each written value with
its 95 % interval as a comment; all of them in a side file ``OUT.intervals.yaml``), a PNG of
measured against predicted motion on held-out windows with the residuals, and one of the
intervals. ``--apply PARAMS``: a new params file, PARAMS with only the plant and its
friction changed (controller model and compensation, the sim's plant), and what changed.
Unusable input: one ``error:`` line, exit 1.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

from fdtsmc_ros.runs.entry import standalone


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('bag', help='bag directory (rosbag2 MCAP) or .mcap file')
    p.add_argument(
        '--out',
        default=None,
        help='params YAML to write (with --apply default: PARAMS name + .identified.yaml, '
        'in the current directory)',
    )
    p.add_argument(
        '--apply',
        default=None,
        metavar='PARAMS',
        help='write PARAMS with the fitted plant and friction in the controller (m_c, m_p, '
        'L, friction compensation) and the sim (plant, friction, delay), every other value '
        'as it was, and print what changed',
    )
    p.add_argument(
        '--params',
        default=None,
        help='base params file (e.g. config/rig.yaml): its sections are kept and '
        'the identified values written in',
    )
    p.add_argument('--plot', default=None, help='PNG to write (default: --out with .png)')
    p.add_argument(
        '--friction-compensation',
        action='store_true',
        help="set the controller's friction_coulomb / friction_viscous to the "
        'identified friction (default: only if the base file uses them)',
    )
    p.add_argument(
        '--command-timeout',
        type=float,
        default=0.05,
        help='the receiver zeroes the force this long after the last command, s '
        '(sim_node command_timeout, the bridge effort_stale_periods; 0.05)',
    )
    p.add_argument(
        '--truth',
        default=None,
        help='params file whose cartpole_sim section is the true plant (a '
        'rehearsal): adds truth and error columns',
    )
    p.add_argument('--summary', default=None, help='also write the numbers as JSON here')
    p.add_argument(
        '--family-out',
        default=None,
        help='also write a rig family centred on the identified plant (for fdtsmc tune --family)',
    )
    p.add_argument('--iterations', type=int, default=15, help='refinement iterations (15)')


def run(args: argparse.Namespace) -> int:
    from fdtsmc_ros.ident import report
    from fdtsmc_ros.ident.bagdata import IdentError, read_record, with_command_timeout
    from fdtsmc_ros.ident.fit import identify
    from fdtsmc_ros.params import files

    if args.apply and args.params:
        print('error: --apply PARAMS is the base file; not with --params', file=sys.stderr)
        return 1
    if not (args.out or args.apply):
        print('error: --out FILE or --apply PARAMS is needed', file=sys.stderr)
        return 1
    out = Path(args.out or Path(args.apply).name.removesuffix('.yaml') + '.identified.yaml')
    if args.apply and out.resolve() == Path(args.apply).resolve():
        print(f'error: --out {out} is the --apply file; write a new one', file=sys.stderr)
        return 1
    plot_path = Path(args.plot) if args.plot else out.with_suffix('.png')
    base_path = args.apply or args.params
    try:
        base = files.load_yaml(base_path, 'params file') if base_path else None
        ctl = files.section(base or {}, report.CONTROLLER, required=False)
        sim = files.section(base or {}, report.SIM, required=False)
        truth = None
        if args.truth:
            # the sim's block however the file keys it; none is an error naming the file
            truth_file = files.from_data(files.load_yaml(args.truth, 'truth file'), args.truth)
            truth = report.truth_from_sim_params(files.section(truth_file, report.SIM))
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    t0 = time.monotonic()
    try:
        rec = read_record(args.bag)
        rec = with_command_timeout(rec, args.command_timeout)
        nominal = {k: float(ctl[k]) for k in ('m_p', 'L') if k in ctl}
        if 'pole_damping' in sim:
            nominal['pole_damping'] = float(sim['pole_damping'])
        res = identify(rec, iterations=args.iterations, nominal=nominal)
    except IdentError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    print(
        f'identify: {rec.source}: {rec.duration:.1f} s, {len(rec.t_js)} joint states, '
        f'{len(rec.t_cmd)} commands'
        f'{", excitation " + rec.description.get("kind", "") if rec.description else ""}; '
        f'{len(res.windows.start)} windows, {res.iterations} iterations, '
        f'{time.monotonic() - t0:.1f} s'
    )
    for n in res.notes:
        print(f'note: {n}')
    print(report.table(res, truth))
    if args.apply:
        try:
            text, changed, kept = report.apply_params(
                res, Path(args.apply).read_text(encoding='utf-8'), str(rec.source)
            )
        except ValueError as exc:
            print(f'error: --apply {args.apply}: {exc}', file=sys.stderr)
            return 1
        notes = kept
    else:
        text, notes = report.params_yaml(res, base, args.friction_compensation, str(rec.source))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    side = out.with_suffix('.intervals.yaml')
    side.write_text(report.intervals_yaml(res, str(rec.source)))
    for n in notes:
        print(f'note: {n}')
    if args.apply:
        print(f'changed from {args.apply} ({len(changed)} values; every other line as it was):')
        for c in changed:
            print(f'  {c}')
    report.plot(res, plot_path)
    interval_path = plot_path.with_suffix('.intervals.png')
    report.plot_intervals(res, interval_path, truth)
    print(f'params: {out}\nintervals: {side}\nplots: {plot_path} {interval_path}')
    if args.family_out:
        Path(args.family_out).write_text(report.family_yaml(res))
        print(f'family: {args.family_out}  (fdtsmc tune --family {args.family_out} ...)')
    if args.summary:
        summary = {
            'values': res.values,
            'se': res.se,
            'identified': res.identified,
            'held': list(res.held),
            'notes': res.notes,
            # {parameter: the duration (s) its note advises; inf: a harder excitation}
            'advice': res.advice,
            'fit_pct': res.fit_pct,
            'train_fit_pct': res.train_fit_pct,
            'truth': truth,
            'duration_s': rec.duration,
        }
        if truth:
            summary['within_goal'] = {
                k: report.tolerance_met(k, res.values[k], v) for k, v in truth.items()
            }
        Path(args.summary).write_text(json.dumps(summary, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone(
        'fdtsmc_ros.cli.identify', __doc__, add_arguments, run, argv, prog='fdtsmc identify'
    )


if __name__ == '__main__':
    sys.exit(main())
