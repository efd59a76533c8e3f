"""The ``fdtsmc`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their subcommand runs, so
``fdtsmc paper`` never loads rclpy.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = {
    'paper': ('fdtsmc_ros.studies.reproduce', "the paper's Section 4: figures, table, JSON"),
    'study': ('fdtsmc_ros.studies.study', 'laws x estimators on plants drawn from the rig family'),
    'tune': (
        'fdtsmc_ros.studies.tune_family',
        'search gains and estimator settings against a '
        'rig family; writes a params YAML and a report',
    ),
    'compare': (
        'fdtsmc_ros.studies.compare',
        'the five laws tuned alike on the rig family, scored on held-out rigs (precision, '
        'knocks, the swing-up catch)',
    ),
    'engage': (
        'fdtsmc_ros.studies.engage',
        'the first 100 ms after arming, with the observer fed the applied or the commanded force',
    ),
    'excite': (
        'fdtsmc_ros.cli.excite',
        'excitation run for identification (sim, or the rig with --rig), recorded to a bag',
    ),
    'identify': (
        'fdtsmc_ros.cli.identify',
        'identify masses, length, friction and delay from a bag; writes a params YAML',
    ),
    'identify-validate': (
        'fdtsmc_ros.ident.validate',
        'identification over simulated truths from the family: coverage and error distributions',
    ),
    'demo': ('fdtsmc_ros.cli.demo', 'closed loop: sim, controller and recorder as ROS 2 processes'),
    'hil': (
        'fdtsmc_ros.cli.hil',
        'hardware-in-the-loop rehearsal over CAN with an emulated ODrive',
    ),
    'bag': ('fdtsmc_ros.cli.bag', 'inspect, play, plot and replay recorded bags'),
    'bench': ('fdtsmc_ros.cli.bench', 'benchmarks: speed, timing and throughput'),
    'docs': (
        'fdtsmc_ros.cli.docs',
        'write the generated reference (docs/reference) or check that docs/ is current',
    ),
    'rig': (
        'fdtsmc_ros.cli.rig',
        'bring up a real rig: the guided check of bus, firmware, encoders, torque sign and track',
    ),
    'soak': (
        'fdtsmc_ros.runs.soak',
        'the closed loop run after run under flood, parameter storm and CPU hogs, each trip named',
    ),
    'swing-up-study': (
        'fdtsmc_ros.studies.swing_up_study',
        'the swing-up and its catch on rigs drawn from the family (or identified first)',
    ),
    'recovery-front': (
        'fdtsmc_ros.studies.recovery_front',
        "the paper laws' nonlinear terms against the tuned LQR on knock recovery (a front)",
    ),
    'tune-paper': (
        'fdtsmc_ros.studies.tune',
        "differential evolution of a law's gains on the paper's plant (the TUNED presets)",
    ),
    'why-tora': (
        'fdtsmc_ros.studies.why_tora',
        'why the printed TORA sets settle in 46-56 s: the bound and the measurements',
    ),
    'emulator': (
        'fdtsmc_ros.emulator.emulator',
        'an emulated two-axis ODrive with the rig behind it, on a python-can bus',
    ),
    'can-hub': (
        'fdtsmc_ros.emulator.pty_hub',
        'a virtual CAN bus across processes (slcan over pseudo-terminals)',
    ),
    'loop-bench': (
        'fdtsmc_ros.bench.loop_bench',
        'bridge-shaped CAN load over the hub: what the transport sustains',
    ),
    'rig-latency': (
        'fdtsmc_ros.bench.rig_latency',
        'count reply to torque frame latency, from a candump log of the bridge',
    ),
    'stamped-publisher': (
        'fdtsmc_ros.bench.stamped_publisher',
        "stamped JointState at 1 kHz: the far end of the bench's DDS latency floor",
    ),
}


def build_parser(load: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='fdtsmc', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == load:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    try:
        parser = build_parser(command)
    except ModuleNotFoundError as exc:
        print(f'fdtsmc {command}: not available in this install ({exc})', file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
