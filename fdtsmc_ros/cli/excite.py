"""``fdtsmc excite``: a bounded, track-safe excitation run, recorded for ``fdtsmc identify``.

Simulation (default): ``sim_node`` with the pole hanging (x0 = [pi, 0, 0, 0]) and the plant
of ``--sim-params FILE`` (its ``cartpole_sim`` section; default: the family's realistic rig
with no disturbance), ``recorder_node`` writing ``--bag``, and this process applying the
excitation (ident.excitation) through nodes.excite_node. ``--rig``: ``can_bridge_node`` with
``--params`` (config/rig.yaml) instead of the sim; the run refuses to start unless the
bridge reports a healthy, disarmed drive, arms through the bridge's own ``~/arm`` checks,
and disarms at the end. Ctrl-C and every fault end in zero effort (and IDLE on the rig).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import tempfile

import yaml

from fdtsmc_ros.ident.bagdata import DESCRIPTION_TOPIC, TRUTH_CHANNEL
from fdtsmc_ros.ident.excitation import (
    CUTOFF,
    MIN_IDENT_DURATION,
    MIN_IDENT_EVIDENCE,
    Excitation,
    ExcitationDesign,
)
from fdtsmc_ros.ident.report import HANGING, default_sim_params
from fdtsmc_ros.model.names import DIAGNOSTICS_TOPIC, EFFORT_TOPIC, JOINT_STATES_TOPIC, absolute
from fdtsmc_ros.params import files
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.runs.procs import raise_priority, start_node

SIM_TRACK_LIMIT = 0.35  # m: the family's track when the sim params give none


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        '--duration',
        type=float,
        default=60.0,
        help=f'seconds of excitation (60). Identification needs at least '
        f'{MIN_IDENT_DURATION:g} s (measured: docs/results/identification.md); a shorter '
        'one is refused unless --short',
    )
    p.add_argument(
        '--short',
        action='store_true',
        help=f'allow a --duration under {MIN_IDENT_DURATION:g} s (a smoke test, not for '
        'identification: fdtsmc identify then says what it could not pin)',
    )
    p.add_argument('--bag', required=True, help='bag directory to record (must not exist)')
    p.add_argument(
        '--sim-params',
        default=None,
        help='params file whose cartpole_sim section is the simulated plant '
        "(default: the family's realistic rig, no disturbance)",
    )
    p.add_argument(
        '--rig',
        action='store_true',
        help='excite the real rig through can_bridge_node (needs --params)',
    )
    p.add_argument(
        '--params',
        default=None,
        help='params file: the nominal m_c, m_p, L (fdtsmc_controller) and, with '
        '--rig, the can_bridge section (e.g. config/rig.yaml)',
    )
    p.add_argument(
        '--u-max',
        type=float,
        default=5.0,
        help='bound on the force, N (5; the bridge clamps at its torque limit too)',
    )
    p.add_argument(
        '--track-limit',
        type=float,
        default=None,
        help='cart travel either side, m (default: the params file, else 0.35)',
    )
    p.add_argument('--rate', type=float, default=200.0, help='command rate, Hz (200)')
    p.add_argument('--seed', type=int, default=0, help='multisine phase seed (0)')
    p.add_argument('--out', default=None, help="directory for the logs (default: the bag's parent)")
    p.add_argument(
        '--rearm',
        type=int,
        default=0,
        metavar='N',
        help='with --rig: after a timing fault of the bridge (a stalled host: '
        'bridge stalled, drive silent, counts, heartbeat or effort stale, the '
        "drive's watchdog), arm again through its checks and go on, at most N "
        'times (0: every fault ends the run); never after any other fault',
    )
    p.add_argument(
        '--can-interface',
        default=None,
        help='with --rig: override the bridge interface (a rehearsal: slcan-fast)',
    )
    p.add_argument(
        '--can-channel',
        default=None,
        help='with --rig: override the bridge channel (a pty of fdtsmc pty_hub)',
    )


def _section(data: dict, node: str) -> dict:
    """What ``data`` gives ``node`` however it is keyed (params.files.section); {} if nothing."""
    return files.section(data, node, required=False)


def design_from(args: argparse.Namespace, params: dict, sim: dict) -> ExcitationDesign:
    from fdtsmc_ros.model.family import TABLE1

    ctl = _section(params, 'fdtsmc_controller')
    nominal = {k: float(ctl.get(k, TABLE1[k])) for k in ('m_c', 'm_p', 'L')}
    track = args.track_limit
    if track is None:
        candidates = [
            float(v)
            for v in (
                ctl.get('track_limit'),
                _section(params, 'can_bridge').get('track_limit'),
                sim.get('track_limit'),
            )
            if v is not None
        ]
        track = min([v for v in candidates if v > 0] + [SIM_TRACK_LIMIT])
    return ExcitationDesign(
        duration=args.duration, u_max=args.u_max, track_limit=track, seed=args.seed, **nominal
    )


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.duration) and args.duration > 0):
        print('error: --duration must be > 0', file=sys.stderr)
        return 2
    if args.duration < MIN_IDENT_DURATION and not args.short:
        print(
            f'error: --duration {args.duration:g} s is shorter than identification needs: '
            f'{MIN_IDENT_DURATION:g} s at least ({MIN_IDENT_EVIDENCE}; '
            'docs/results/identification.md). Use --duration '
            f'{MIN_IDENT_DURATION:g} or more (default 60), or --short for a run that is not '
            'for identification',
            file=sys.stderr,
        )
        return 2
    if args.rig and not args.params:
        print(
            'error: --rig needs --params (the rig params file, e.g. config/rig.yaml)',
            file=sys.stderr,
        )
        return 2
    if args.rig and args.sim_params:
        print('error: --sim-params is for simulation; not with --rig', file=sys.stderr)
        return 2
    bag = Path(args.bag).resolve()
    if bag.exists():
        print(f'error: {bag} exists; choose another --bag', file=sys.stderr)
        return 2
    try:
        params = files.load_yaml(args.params) if args.params else {}
        sim_file = files.load_yaml(args.sim_params, 'sim params') if args.sim_params else {}
        sim = _section(sim_file, 'cartpole_sim') if args.sim_params else default_sim_params()
        if args.sim_params and not sim:
            raise ValueError(f'{args.sim_params}: no cartpole_sim section')
        design = design_from(args, params, sim)
        if not (math.isfinite(args.u_max) and args.u_max > 0 and args.rate > 0):
            raise ValueError('--u-max and --rate must be > 0')
        if args.rearm < 0 or (args.rearm and not args.rig):
            raise ValueError('--rearm takes N >= 0 and is for --rig')
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if design.u_max < ExcitationDesign().u_max:
        print(
            f'note: the {MIN_IDENT_DURATION:g} s minimum was measured at --u-max '
            f'{ExcitationDesign().u_max:g} N; at {design.u_max:g} N the excitation is weaker '
            '(fdtsmc identify says what it then cannot pin, and how long would)',
            flush=True,
        )
    out = Path(args.out) if args.out else bag.parent
    out.mkdir(parents=True, exist_ok=True)
    desc = design.describe('rig' if args.rig else 'simulation')
    print(
        f'excite: {"rig" if args.rig else "simulation"}, {design.duration:g} s, '
        f'|u| <= {design.u_max:g} N, track +-{design.track_limit:g} m (multisine '
        f'{desc["multisine"]["freq_hz"][0]:g}-{desc["multisine"]["freq_hz"][-1]:g} Hz, '
        f'peak {desc["multisine"]["peak_n"]:.2f} N, cart bound '
        f'{desc["multisine"]["cart_bound_m"] * 100:.1f} cm by design; guard from '
        f'{desc["guard"]["ramp_from_m"] * 100:.0f} cm, cut-off '
        f'{CUTOFF * design.track_limit * 100:.0f} cm); logs in {out}',
        flush=True,
    )
    from fdtsmc_ros.nodes.excite_node import ExciteFault, ExciteNode

    children = {}
    node = None
    code = 0
    ended = ''

    def check() -> None:
        for name, child in children.items():
            if not child.alive():
                raise ExciteFault(f'{name} stopped early:\n{child.tail()}')

    try:
        # The recorder matches graph names: the resolved ones (the nodes run in /).
        topics = [
            absolute(t)
            for t in (JOINT_STATES_TOPIC, EFFORT_TOPIC, DESCRIPTION_TOPIC, DIAGNOSTICS_TOPIC)
        ]
        if not args.rig:
            topics.append(TRUTH_CHANNEL)
        rec_args = ['-p', f'output:={bag}', '-p', 'topics:=' + json.dumps(topics)]
        if args.params:
            rec_args = ['--params-file', str(Path(args.params).resolve())] + rec_args
        children['recorder'] = start_node('recorder_node', rec_args, out, name='recorder')
        if args.rig:
            raise_priority()  # the bridge faults on 50 ms without a command: keep up with it
        node = ExciteNode(
            Excitation(design),
            args.rate,
            rig=args.rig,
            check=check,
            description=desc,
            rearm=args.rearm,
        )
        node.describe()
        if args.rig:
            # A lifecycle node: configure (find the drive) and activate at start, as fdtsmc
            # hil runs it; arming stays excite's, through ~/arm.
            bridge = ['--params-file', str(Path(args.params).resolve()), '-p', 'autostart:=true']
            if args.can_interface:
                bridge += ['-p', f'interface:={args.can_interface}']
            if args.can_channel:
                bridge += ['-p', f'channel:={args.can_channel}']
            # Real-time where permitted, as fdtsmc hil runs it: its watchdogs are 50 ms.
            children['bridge'] = start_node(
                'can_bridge_node',
                bridge,
                out,
                name='can_bridge',
                new_session=True,
                preexec=raise_priority,
            )
            try:
                node.wait_for(lambda: node.diag is not None, 15.0, 'bridge diagnostics')
                node.wait_for(lambda: node.samples > 0, 5.0, 'joint states from the bridge')
            except ExciteFault as exc:
                raise ExciteFault(f'refusing to start: {exc}') from None
            node.spin(0.5)
            why = node.bridge_ready()
            if why is not None:
                raise ExciteFault(f'refusing to start: {why} (a healthy, disarmed drive is needed)')
        else:
            sim_path = Path(tempfile.mkdtemp(prefix='fdtsmc_excite_')) / 'sim.yaml'
            sim_path.write_text(yaml.safe_dump(files.document({'cartpole_sim': sim})))
            children['sim'] = start_node(
                'sim_node',
                [
                    '--params-file',
                    str(sim_path),
                    '-p',
                    f'x0:={json.dumps(HANGING)}',
                    '-p',
                    'hold_until_command:=true',
                    '-p',
                    'wait_for_subscribers:=2',
                ],
                out,
                name='sim',
            )
            node.wait_for(lambda: node.samples > 0, 30.0, 'joint states from sim_node')
        # Nothing moves before the recorder takes the commands and the description.
        for topic in (absolute(t) for t in (EFFORT_TOPIC, DESCRIPTION_TOPIC, JOINT_STATES_TOPIC)):
            node.wait_for(
                lambda t=topic: f'recording {t} [' in children['recorder'].output(),
                30.0,
                f'the recorder to subscribe to {topic}',
            )
        if args.rig:
            node.stream_zero(0.5)  # the bridge arms only while commands are flowing
            ok, msg = node.call('arm', 5.0)
            if not ok:
                raise ExciteFault(f'arming refused: {msg}')
            node.armed = True
            print(f'armed ({msg}); exciting for {design.duration:g} s', flush=True)
        else:
            print(f'exciting for {design.duration:g} s', flush=True)
        ended = node.run(design.duration)
    except KeyboardInterrupt:
        print('\ninterrupted: zero effort', file=sys.stderr)
        code = 130
    except ExciteFault as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            node.stop()
            if getattr(node, 'armed', False):
                print(
                    'error: the bridge did not confirm the disarm; it goes IDLE as it stops',
                    file=sys.stderr,
                )
        for name in ('sim', 'bridge', 'recorder'):
            child = children.get(name)
            if child is not None:
                rc = child.stop()
                if rc not in (0, None) and code == 0:
                    print(f'error: {name} exited with {rc}:\n{child.tail()}', file=sys.stderr)
                    code = 1
        if node is not None:
            summary(node, bag, ended)
            node.close()
    if (bag / 'metadata.yaml').exists():
        (bag / 'excitation.json').write_text(json.dumps(desc, indent=1))
        print(f'bag: {bag}  (fdtsmc identify {bag} --out params.yaml)')
    return code


def summary(node, bag: Path, ended: str) -> None:
    if not node.log:
        return
    u = [abs(x[1]) for x in node.log]
    t = node.log[-1][0]
    print(
        f'excite: {ended or "stopped"} after {t:.1f} s, {len(u)} commands, peak |u| '
        f'{max(u):.2f} N'
        + (f', {node.blind} sent as zero for stale joint states' if node.blind else '')
        + (
            f', re-armed after {len(node.faults)} timing fault(s) ({node.paused:.2f} s paused)'
            if node.faults
            else ''
        )
    )


def main(argv: list[str] | None = None) -> int:
    return standalone(
        'fdtsmc_ros.cli.excite', __doc__, add_arguments, run, argv, prog='fdtsmc excite'
    )


if __name__ == '__main__':
    sys.exit(main())
