"""``fdtsmc rig check``: the guided bring-up of a real rig, step by step, ending in a params file.

Against the real bus (``--interface socketcan --channel can0``, the default) it asks the
user to move the cart and the pole by hand, pulses the motor once after an explicit "yes"
(bounded: ``can.rig_check.MAX_PULSE_*``), and writes the base params file with the findings
in its ``can_bridge`` section (``--out``), which ``ros2 launch fdtsmc_ros rig.launch.xml
params:=FILE`` loads. A failed step writes nothing and exits 1. ``--drill`` runs the same
check against the emulated drive in this process with a scripted hand, optionally miswired
(``--drill motor-sign``), to see what each fault looks like: no hardware, no prompts.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
import sys
from typing import Any

import yaml

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can import rig_check as rc
from fdtsmc_ros.model.names import BRIDGE_NODE
from fdtsmc_ros.params import files

DESCRIPTION = 'bring up a real rig: a guided check that writes the params file the launch loads'


class TerminalUser:
    """The person at the rig: steps printed, prompts answered on stdin."""

    def say(self, text: str) -> None:
        print(text, flush=True)

    def ask(self, key: str, text: str) -> str:
        try:
            return input(f'>> {text} ')
        except EOFError:
            return ''  # no terminal: nothing is confirmed


def _fraction(low: float, high: float) -> Any:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
        if not low < v <= high:
            raise argparse.ArgumentTypeError(f'expected a number in ({low}, {high}], got {v}')
        return v

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``rig`` and its subcommand ``check``."""
    sub = parser.add_subparsers(dest='rig_command', metavar='RIG_COMMAND', required=True)
    c = sub.add_parser(
        'check',
        help='guided check: drives, firmware, encoders, pole zero, torque sign, track ends',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument('--interface', default='socketcan', help='python-can interface (socketcan)')
    c.add_argument('--channel', default='can0', help='python-can channel (can0)')
    c.add_argument('--bitrate', type=int, default=None, help="bit/s (default: the params file's)")
    c.add_argument(
        '--params',
        type=Path,
        default=None,
        help='base params file: nodes, cpr, pulley and gear to check against (default: the '
        "package's config/rig.yaml)",
    )
    c.add_argument(
        '--out',
        type=Path,
        default=Path('rig_checked.yaml'),
        help='params file to write when every step passed (default rig_checked.yaml)',
    )
    c.add_argument(
        '--protocol',
        choices=p.PROTOCOL_CHOICES,
        default=None,
        help="CANSimple generation (default: the params file's, else auto: detected)",
    )
    c.add_argument(
        '--endpoints',
        type=Path,
        default=None,
        help="a 0.6 drive's flat_endpoints.json, for a firmware not shipped with the package",
    )
    c.add_argument(
        '--move-cm',
        type=_fraction(1.9, 50.0),
        default=10.0,
        help='how far you will move the cart by hand, cm (default 10)',
    )
    c.add_argument(
        '--pulse-torque',
        type=_fraction(0.0, rc.MAX_PULSE_TORQUE_NM),
        default=0.02,
        help=f'torque pulse, N m (default 0.02, at most {rc.MAX_PULSE_TORQUE_NM})',
    )
    c.add_argument(
        '--pulse-current',
        type=_fraction(0.0, rc.MAX_PULSE_CURRENT_A),
        default=1.0,
        help=f'current limit during the pulse, A (default 1, at most {rc.MAX_PULSE_CURRENT_A})',
    )
    c.add_argument(
        '--pulse-time',
        type=_fraction(0.0, rc.MAX_PULSE_S),
        default=0.2,
        help=f'longest pulse, s (default 0.2, at most {rc.MAX_PULSE_S}); it ends at 5 mm',
    )
    c.add_argument(
        '--drill',
        nargs='*',
        default=None,
        metavar='MISWIRE',
        help='no hardware: check the emulated drive with a scripted hand, miswired as named '
        '(motor-sign, cart-encoder, pole-encoder, cart-cpr, pole-cpr, pole-zero; none: a '
        'correct rig)',
    )
    c.add_argument(
        '--firmware',
        choices=('0.5', '0.6'),
        default='0.5',
        help="with --drill: the emulated drive's firmware (default 0.5)",
    )


def _base(path: Path | None) -> tuple[Path, dict[str, Any]]:
    from fdtsmc_ros.params.resources import config_file

    path = path or config_file('rig.yaml')
    return path, files.load_yaml(path)


def expect_from(base: dict[str, Any], args: argparse.Namespace) -> rc.Expect:
    """What the check compares the rig with: the base file's can_bridge values and the flags."""
    bridge = files.section(base, BRIDGE_NODE, required=False)  # however the file keys it
    endpoints = None
    if args.endpoints is not None:
        endpoints = (*p.shipped_endpoints(), p.load_endpoints_file(str(args.endpoints)))
    return rc.Expect(
        motor_node=int(bridge.get('motor_node', 0)),
        pole_node=int(bridge.get('pole_node', 1)),
        cart_cpr=int(bridge.get('cart_cpr', 500)),
        pole_cpr=int(bridge.get('pole_cpr', 500)),
        pulley_radius=float(bridge.get('pulley_radius', 0.0125)),
        gear_ratio=float(bridge.get('gear_ratio', 1.0)),
        protocol=args.protocol or str(bridge.get('protocol', 'auto')),
        move_m=args.move_cm / 100.0,
        pulse_torque_nm=args.pulse_torque,
        pulse_current_a=args.pulse_current,
        pulse_s=args.pulse_time,
        endpoints=endpoints,
    )


def _drill(args: argparse.Namespace, expect: rc.Expect) -> tuple[rc.Link, rc.User]:
    from fdtsmc_ros.emulator.emulator import miswired
    from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
    from fdtsmc_ros.emulator.odrive_firmware import OdriveEmulator
    from fdtsmc_ros.emulator.sim_link import ScriptedHand, SimLink

    cfg = miswired(
        replace(
            EmulatorConfig(),
            firmware=args.firmware,
            node_ids=(expect.motor_node, expect.pole_node),
            cpr=expect.cart_cpr,
            r_pulley_m=expect.pulley_radius,
            gear_ratio=expect.gear_ratio,
        ),
        args.drill,
    )
    emu = OdriveEmulator(None, cfg)

    class EchoHand(ScriptedHand):
        def say(self, text: str) -> None:
            super().say(text)
            print(text, flush=True)

        def ask(self, key: str, text: str) -> str:
            answer = super().ask(key, text)
            print(f'>> {text} [{answer or "Enter"}]', flush=True)
            return answer

    return SimLink(emu), EchoHand(emu, move_m=expect.move_m)


def write_params(path: Path, doc: dict[str, Any], base: Path, report: rc.Report) -> None:
    """The params file, with a header saying where it came from and what was found."""
    lines = [
        f'# Written by fdtsmc rig check from {base}: every step passed.',
        f'# {report.protocol.describe() if report.protocol else ""}',
        *(f'# {s.name}: {s.status}; ' + '; '.join(s.saw) for s in report.steps),
        '',
    ]
    path.write_text(
        '\n'.join(lines) + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None),
        encoding='utf-8',
    )


def run(args: argparse.Namespace) -> int:
    if args.rig_command != 'check':
        print(f'fdtsmc rig: unknown command {args.rig_command!r}', file=sys.stderr)
        return 2
    try:
        base_path, base = _base(args.params)
        expect = expect_from(base, args)
    except (ValueError, OSError) as exc:
        print(f'fdtsmc rig check: error: {exc}', file=sys.stderr)
        return 2
    bus = None
    if args.drill is not None:
        link, user = _drill(args, expect)
    else:
        from fdtsmc_ros.can.buses import open_bus

        bitrate = args.bitrate or files.section(base, BRIDGE_NODE, required=False).get('bitrate')
        try:
            bus = open_bus(args.interface, args.channel, bitrate)
        except Exception as exc:  # noqa: BLE001 - python-can raises many types for a device
            print(
                f'fdtsmc rig check: cannot open {args.interface}:{args.channel}: {exc}\n'
                '  bring the bus up first: sudo ip link set can0 up type can bitrate 1000000 '
                '(docs/guides/rig_bring_up.md)',
                file=sys.stderr,
            )
            return 1
        link, user = rc.BusLink(bus), TerminalUser()
    try:
        report = rc.RigCheck(link, user, expect).run()
    finally:
        if bus is not None:
            bus.shutdown()
    if not report.ok:
        print(f'\nNOT written: {args.out} (failed: {", ".join(s.name for s in report.failed())})')
        for fault in report.faults():
            print(f'  {fault}')
        return 1
    doc = rc.params_document(report, base, expect)
    write_params(args.out, doc, base_path, report)
    print(
        f'\nwritten: {args.out}; launch with: ros2 launch fdtsmc_ros rig.launch.xml '
        f'params:={args.out.resolve()}'
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m fdtsmc_ros.cli.rig', description=DESCRIPTION)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
