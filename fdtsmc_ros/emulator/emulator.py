"""``python -m fdtsmc_ros.emulator.emulator``: the emulated ODrive with its rig, as a process.

The command line of the emulated ODrive (firmware 0.5.x CANSimple, a two-axis v3.6; or
``--firmware 0.6``, two single-axis 0.6.x drives; see ``odrive_firmware``), optionally
miswired (``--miswire``, for ``fdtsmc rig check``), with the cart-pole rig behind it
(``rig_physics``, the same plant as ``sim_node``'s), run on the wall clock
(``emulator_runner``) on a python-can bus. The rig is a case of the rig family (``--rig``,
default ``realistic``: ``model.family.realistic_rig``), each of its parameters changeable
by a flag. ``--events`` prints state changes, faults and (``--plant-events``) the true
state as JSON lines; ``--control`` reads faults to inject from stdin, one a line.

The drive's model, config and runner are re-exported here, where callers have always
imported them from.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
import json
import math
import signal
import sys
import threading

import can

from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.emulator.emulator_config import CASES, EmulatorConfig, named_case
from fdtsmc_ros.emulator.emulator_runner import Pace, run_realtime
from fdtsmc_ros.emulator.emulator_runner import run as run_emulator
from fdtsmc_ros.emulator.odrive_firmware import CONTROLS, FAULTS, AxisSim, OdriveEmulator

__all__ = [
    'CONTROLS',
    'FAULTS',
    'AxisSim',
    'EmulatorConfig',
    'OdriveEmulator',
    'main',
    'parse_fault',
    'run',
    'run_realtime',
]

#: Rig flags: (flag, EmulatorConfig field, unit) -- each overrides the chosen case.
RIG_FLAGS = (
    ('--m-c', 'm_c', 'kg'),
    ('--m-p', 'm_p', 'kg'),
    ('--pole-length', 'L', 'm, half-length'),
    ('--cart-coulomb', 'cart_coulomb', 'N'),
    ('--cart-viscous', 'cart_viscous', 'N s/m'),
    ('--pole-damping', 'pole_damping', 'N m s'),
    ('--actuation-delay', 'actuation_delay', 's, on top of the bus latency'),
    ('--actuation-lag', 'actuation_lag', 's, first-order'),
    ('--pole-zero-offset', 'pole_zero_offset', 'zero phase, 0-1 of a count'),
    ('--cart-zero-offset', 'cart_zero_offset', 'zero phase, 0-1 of a count'),
)


def _print_event(event: dict) -> None:
    print(json.dumps(event), flush=True)


def _stdin_control(emu: OdriveEmulator) -> None:
    """One fault name (or 'recover', 'undervoltage') a line; unknown ones are reported.

    ``hand POLE CART`` holds the rig at that pose (rad from upright, m), ``hand`` lets go:
    a person's hand for ``fdtsmc rig check`` across processes.
    """
    for line in sys.stdin:
        name = line.strip()
        if not name:
            continue
        try:
            if name.split()[0] == 'hand':
                pose = [float(v) for v in name.split()[1:]]
                if len(pose) not in (0, 2) or not all(math.isfinite(v) for v in pose):
                    raise ValueError(f'expected "hand POLE CART" or "hand", got {name!r}')
                emu.request_hand(*pose)
            else:
                emu.request(name)
        except ValueError as exc:
            print(json.dumps({'event': 'error', 'message': str(exc)}), flush=True)


def parse_fault(text: str) -> tuple[str, float]:
    """'encoder-stall@2.5' -> ('encoder-stall', 2.5)."""
    name, _, at = text.partition('@')
    if name not in FAULTS or not at:
        raise argparse.ArgumentTypeError(f'expected FAULT@T with FAULT in {FAULTS}, got {text!r}')
    return name, float(at)


def _non_negative(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f'expected a finite number >= 0, got {text!r}')
    return v


DESCRIPTION = (
    'Emulated ODrive (CANSimple of firmware 0.5.x, or 0.6.x with --firmware 0.6) with the '
    'cart-pole rig behind it, in real time on a python-can bus.'
)


def process_command(channel: str, *flags: str, interface: str | None = None) -> list[str]:
    """The command line that runs the emulator as a process of its own on ``channel``.

    ``interface`` None keeps the parser's default (slcan); ``flags`` are further options of
    ``build_parser``. The one spelling of how to start it, for the hil run, the loop bench
    and the tests.
    """
    via = () if interface is None else ('--interface', interface)
    return [
        sys.executable,
        '-m',
        'fdtsmc_ros.emulator.emulator',
        *via,
        '--channel',
        channel,
        *flags,
    ]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='python -m fdtsmc_ros.emulator.emulator', description=DESCRIPTION
    )
    add_arguments(ap)
    return ap


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc emulator`` and ``python -m`` share them)."""
    ap.add_argument(
        '--interface', default='slcan', help='python-can interface, or slcan-fast (default slcan)'
    )
    ap.add_argument('--channel', required=True, help='e.g. a pty path from pty_hub')
    ap.add_argument('--bitrate', type=int, default=1000000)
    ap.add_argument('--node-ids', type=int, nargs=2, default=(0, 1), metavar=('CART', 'POLE'))
    ap.add_argument('--cpr', type=int, default=500, help='counts per rev (ODrive: 4 x PPR)')
    ap.add_argument(
        '--firmware',
        choices=('0.5', '0.6'),
        default='0.5',
        help='CANSimple of firmware 0.5.x (ODrive v3.6, the default) or 0.6.x (ODrive Pro, S1, '
        'Micro: Get_Version, Get_Error, SDO endpoints)',
    )
    ap.add_argument(
        '--miswire',
        action='append',
        default=[],
        choices=MISWIRES,
        help='emulate a miswired rig (repeatable): motor-sign (phases swapped), '
        'cart-encoder/pole-encoder (reversed), cart-cpr/pole-cpr (the encoder has 4x the '
        'configured cpr), pole-zero (count 0 a quarter turn from hanging)',
    )
    ap.add_argument(
        '--watchdog-timeout',
        type=float,
        default=0.0,
        help='enable the drive watchdog with this timeout in s (0: disabled)',
    )
    ap.add_argument(
        '--initial-angle',
        type=float,
        default=math.pi,
        help='pole angle from upright at start, rad (count 0 stays at hanging)',
    )
    ap.add_argument('--track-half-length', type=float, default=0.4)
    ap.add_argument('--kt', type=float, default=8.27 / 270.0, help='torque constant Nm/A')
    ap.add_argument('--gear-ratio', type=float, default=1.0)
    ap.add_argument('--r-pulley', type=float, default=0.0125)
    ap.add_argument(
        '--rig',
        choices=CASES,
        default='realistic',
        help='the rig behind the drive: realistic (core.family.realistic_rig, the '
        "default), worst (the family's worst corner) or ideal (Table 1, no "
        'friction, perfect actuator); the flags below change single values',
    )
    for flag, name, unit in RIG_FLAGS:
        ap.add_argument(
            flag,
            dest=name,
            type=_non_negative,
            default=None,
            help=f"{name} ({unit}; default: the --rig case's)",
        )
    ap.add_argument('--duration', type=float, default=0.0, help='stop after S seconds (0: never)')
    ap.add_argument(
        '--inject',
        type=parse_fault,
        action='append',
        default=[],
        metavar='FAULT@T',
        help=f'inject a fault at T s; FAULT in {FAULTS}',
    )
    ap.add_argument(
        '--hold-until-armed',
        action='store_true',
        help='hold cart and pole at the start pose until the motor axis is armed',
    )
    ap.add_argument(
        '--events',
        action='store_true',
        help='print the rig, state changes and faults as JSON lines (CLOCK_MONOTONIC t)',
    )
    ap.add_argument(
        '--plant-events',
        type=float,
        default=0.0,
        metavar='PERIOD',
        help='with --events, also the true pole angle and cart position every PERIOD s (0: never)',
    )
    ap.add_argument(
        '--control',
        action='store_true',
        help=f'read faults to inject from stdin, one a line: {", ".join(CONTROLS)}; '
        "or 'hand POLE CART' (hold the rig there) and 'hand' (let go)",
    )


MISWIRES = ('motor-sign', 'cart-encoder', 'pole-encoder', 'cart-cpr', 'pole-cpr', 'pole-zero')


def miswired(cfg: EmulatorConfig, faults: Sequence[str]) -> EmulatorConfig:
    """``cfg`` with the named wiring faults (``MISWIRES``), for ``fdtsmc rig check`` drills."""
    changes: dict[str, object] = {}
    for fault in faults:
        if fault == 'motor-sign':
            changes['motor_sign'] = -cfg.motor_sign
        elif fault == 'cart-encoder':
            changes['cart_sign'] = -cfg.cart_sign
        elif fault == 'pole-encoder':
            changes['pole_sign'] = -cfg.pole_sign
        elif fault == 'cart-cpr':
            changes['cart_encoder_cpr'] = 4 * cfg.cpr
        elif fault == 'pole-cpr':
            changes['pole_encoder_cpr'] = 4 * cfg.cpr
        elif fault == 'pole-zero':
            changes['pole_zero_angle'] = cfg.pole_zero_angle - math.pi / 2
        else:
            raise ValueError(f'unknown miswiring {fault!r}; known: {", ".join(MISWIRES)}')
    return replace(cfg, **changes)  # type: ignore[arg-type]


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    """The rig case, then every rig flag given, then the drive's and the run's settings."""
    cfg = named_case(args.rig)
    changed = {
        name: getattr(args, name) for _, name, _ in RIG_FLAGS if getattr(args, name) is not None
    }
    if changed:
        cfg = replace(
            cfg,
            **changed,
            case=f'{cfg.case} with ' + ', '.join(f'{k}={v:g}' for k, v in changed.items()),
        )
    cfg.plant()  # masses and length must make a plant: fail here, with the rule
    for name in ('pole_zero_offset', 'cart_zero_offset'):
        if not 0.0 <= getattr(cfg, name) < 1.0:
            raise ValueError(f'{name} must be in [0, 1) of a count (got {getattr(cfg, name)})')
    cfg = miswired(cfg, getattr(args, 'miswire', ()))
    return replace(
        cfg,
        firmware=getattr(args, 'firmware', '0.5'),
        node_ids=tuple(args.node_ids),
        cpr=args.cpr,
        watchdog_enabled=args.watchdog_timeout > 0,
        watchdog_timeout_s=args.watchdog_timeout or 0.1,
        initial_state=(args.initial_angle, 0.0, 0.0, 0.0),
        track_half_length_m=args.track_half_length,
        kt_nm_per_a=args.kt,
        gear_ratio=args.gear_ratio,
        r_pulley_m=args.r_pulley,
        hold_until_armed=args.hold_until_armed,
        plant_event_period_s=args.plant_events,
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        config_from_args(args)
    except ValueError as exc:
        ap.error(str(exc))  # a usage error, exit 2, as argparse's own
    return run(args)


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f'fdtsmc emulator: error: {exc}', file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    if args.duration > 0:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    bus = open_bus(args.interface, args.channel, args.bitrate)
    print(
        f'emulated ODrive on {args.interface}:{args.channel}, nodes {cfg.node_ids}; rig '
        f'{cfg.describe()}; firmware {cfg.firmware}',
        flush=True,
    )
    if args.events:
        _print_event({'event': 'rig', **cfg.rig()})
    pace = Pace()
    try:
        emu = run_emulator(
            bus,
            stop,
            cfg,
            args.inject,
            _print_event if args.events else None,
            _stdin_control if args.control else None,
            pace,
        )
    finally:
        try:
            bus.shutdown()
        except can.CanError as exc:  # the hub went first: nothing left to close
            print(f'bus shutdown: {exc}', file=sys.stderr)
    print(
        f'stopped at t={emu.t:.3f} s: received {emu.stats.received}, sent {emu.stats.sent}, '
        f'rejected {dict(emu.stats.rejected)}; pace: {pace.describe()}',
        file=sys.stderr,
    )
    if emu.bus_lost is not None:
        print(f'fdtsmc emulator: the bus went away: {emu.bus_lost}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
