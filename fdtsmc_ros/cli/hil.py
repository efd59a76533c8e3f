"""``fdtsmc hil``: hardware-in-the-loop rehearsal of the rig over a cross-process CAN bus.

Processes, each its own: the pty hub (the bus), the emulated two-axis ODrive with a rig of
the family behind it (``--rig``, default the realistic rig ``model.family.realistic_rig``:
friction, actuator delay and lag, off-centre encoder zeros; its watchdog on, the pole held
inside the engage window by "a hand" until the drive is armed), ``can_bridge_node`` and
``controller_node`` with config/rig.yaml (or, with ``--composed``, the two in one
``rig_node`` process: nodes.rig_node), and ``recorder_node`` with ``--bag``. This process
(``hil_client``) arms the bridge through ``can_bridge/arm``, watches the controller's
status and /diagnostics, injects the fault, disarms at the end and prints a summary
(``hil_analysis``) that names the plant it ran. Children get their own sessions, so Ctrl-C
reaches only this process, which then disarms and stops them in order (controller, bridge,
drive, hub).

Faults (``--inject FAULT@T``, T in seconds after arming):

- ``controller-crash``: SIGKILL to the controller; the bridge's stale-effort watchdog. With
  ``--composed``, SIGUSR1 to the rig process instead (its fault drill: the next tick raises,
  as a bug in the law would); the bus thread's fail-safe sends zero torque and IDLE.
- ``rig-kill``: SIGKILL to the bridge (with ``--composed``, the one rig process): nothing on
  the host is left to stop the motor, so the drive's own watchdog (``--drive-watchdog``)
  puts it IDLE; judged against that timeout, not the bridge's 100 ms.
- ``encoder-stall``: the drive stops answering Get_Encoder_Count; the bridge's count watchdog.
- ``drive-error``: the drive raises MOTOR_FAILED (and goes IDLE itself); seen in the heartbeat.
- ``bus-off``: the drive goes deaf and silent; the bridge sees a silent drive, and the
  drive's own watchdog, no longer fed, puts it IDLE.

``--swing-up`` (docs/guides/swing_up.md): the emulated rig starts with the pole hanging (a
little off straight down, as the swing-up study starts it), held by the hand until the drive
is armed; the controller runs with ``swing_up: true``. Once the bridge is armed this process
arms the swing-up (``/fdtsmc_controller/swing_up_start``), prints a progress line with the mode and
the pole's energy, and the summary adds the time to upright, the swings, the peak cart, the
fall-backs and the balance after the hand-over (``hil_analysis.swing_up``).

The fault-to-IDLE time is measured on CLOCK_MONOTONIC, shared by all processes: from the
fault (the emulator's event, or the kill) to the emulator's event of the motor axis
entering IDLE. Run it inside a private network namespace (see the package README).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import re
import signal
import sys
import tempfile
import threading
import time
from typing import Any

from fdtsmc_ros.emulator.emulator import RIG_FLAGS, process_command
from fdtsmc_ros.emulator.emulator_config import CASES
from fdtsmc_ros.nodes.realtime import normal_scheduling_here
from fdtsmc_ros.runs import hil_analysis as analysis
from fdtsmc_ros.runs.entry import standalone
from fdtsmc_ros.runs.procs import Child, raise_priority, start, start_node, start_pty_hub

FAULTS = ('controller-crash', 'encoder-stall', 'drive-error', 'bus-off', 'rig-kill')
LIMIT_S = analysis.DEFAULT.fault_to_idle_s
ROOT = Path(__file__).resolve().parents[2]  # the folder holding the package
RIG_PARAMS = {name: flag for flag, name, _ in RIG_FLAGS}
#: Where the hand holds the pole for ``--rig ideal`` (the others: their case's start).
IDEAL_START = 0.05
SWING_UP_DURATION_S = 30.0
#: rig-kill: the drive's watchdog timeout, plus one heartbeat period and the emulator's step
DRIVE_MARGIN_S = 0.05


def _config_path() -> Path:
    """config/rig.yaml of the source tree, else of the installed share directory."""
    from fdtsmc_ros.params.resources import config_file

    return config_file('rig.yaml')


def _split_number(text: str, sep: str) -> tuple[str, float]:
    """'NAME<sep>NUMBER' -> (NAME, NUMBER): NaN where the number does not parse."""
    name, _, number = text.partition(sep)
    try:
        return name, float(number)
    except ValueError:
        return name, math.nan


def parse_inject(text: str) -> tuple[str, float]:
    name, t = _split_number(text, '@')
    if name not in FAULTS or not t >= 0.0:
        raise argparse.ArgumentTypeError(
            f'expected FAULT@T (T >= 0 s after arming) with FAULT '
            f'in {", ".join(FAULTS)}, got {text!r}'
        )
    return name, t


def parse_rig_param(text: str) -> tuple[str, float]:
    """'cart_coulomb=1.2' -> ('cart_coulomb', 1.2): one rig parameter of the emulator."""
    name, v = _split_number(text, '=')
    if name not in RIG_PARAMS or not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(
            f'expected NAME=VALUE (VALUE >= 0) with NAME in {", ".join(RIG_PARAMS)}, got {text!r}'
        )
    return name, v


def start_angle(rig: str, swing_up: bool = False) -> float:
    """Where the hand holds the pole: the rig case's start (inside the engage window).

    With swing-up: hanging, off straight down by a fifth of that (swing_up_study.hanging_x0).
    """
    if rig == 'ideal':
        angle = IDEAL_START
    else:
        from fdtsmc_ros.model import family

        case = family.realistic_rig() if rig == 'realistic' else family.worst_corner()
        angle = float(case.x0[0])
    return math.pi + 0.2 * angle if swing_up else angle


#: --scheduling choices: the loop processes' scheduling.
SCHEDULING = ('fifo', 'normal', 'pinned')
PINNED_CPUS = '1'  # pinned: the loop on the second core, the first keeps the rest


def default_scheduling() -> None:
    """SCHED_OTHER at nice 0, for a loop process under ``--scheduling normal``.

    A child inherits this process's policy (``raise_priority`` in ``run``), so the default
    scheduler has to be asked for, not just left alone.
    """
    normal_scheduling_here()
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    except OSError:
        pass


def scheduling_of(pid: int) -> str:
    """'fifo 10' or 'other nice 0': what a process runs at (its main thread)."""
    try:
        policy = os.sched_getscheduler(pid)
        if policy == os.SCHED_OTHER:
            return f'other nice {os.getpriority(os.PRIO_PROCESS, pid)}'
        name = {os.SCHED_FIFO: 'fifo', os.SCHED_RR: 'rr'}.get(policy, str(policy))
        return f'{name} {os.sched_getparam(pid).sched_priority}'
    except OSError as exc:
        return f'unknown ({exc.strerror})'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--duration',
        type=float,
        default=None,
        help=f'seconds to stay armed (default 10; {SWING_UP_DURATION_S:g} with --swing-up)',
    )
    parser.add_argument(
        '--swing-up',
        action='store_true',
        help='start with the pole hanging; the controller swings it up, catches '
        'it and hands over to the rig law (docs/guides/swing_up.md)',
    )
    parser.add_argument(
        '--composed',
        action='store_true',
        help='the bridge and the controller in one rig_node process: the count reply calls '
        'the tick, no DDS in the loop (docs/design/composed.md)',
    )
    parser.add_argument(
        '--scheduling',
        choices=SCHEDULING,
        default='fifo',
        help='how the loop processes (bridge, controller; rig_node when composed) run: fifo '
        '(default: SCHED_FIFO 10 where permitted, else nice -10), normal (SCHED_OTHER at '
        "nice 0, as an unprivileged user gets), or pinned (fifo, and the bridge's "
        'realtime option: memory locked, on CPU 1). The emulated drive stays fifo '
        '(a real drive is hardware). For measuring what each buys (docs/design/composed.md)',
    )
    parser.add_argument('--can-log', metavar='FILE', help='candump -L log of every frame')
    parser.add_argument('--bag', metavar='DIR', help='record a rosbag2 MCAP bag to DIR')
    parser.add_argument(
        '--inject',
        type=parse_inject,
        metavar='FAULT@T',
        help=f'inject a fault T s after arming; FAULT in {", ".join(FAULTS)}',
    )
    parser.add_argument(
        '--rig',
        choices=CASES,
        default='realistic',
        help='the rig behind the emulated drive: realistic (default; '
        "core.family.realistic_rig), worst (the family's worst corner) "
        'or ideal (Table 1 without friction or actuator dynamics)',
    )
    parser.add_argument(
        '--rig-param',
        type=parse_rig_param,
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='change one rig parameter (repeatable): ' + ', '.join(RIG_PARAMS),
    )
    parser.add_argument(
        '--initial-angle',
        type=float,
        default=None,
        help='pole angle from upright where the hand holds it, rad (default: '
        f"the rig case's start; {IDEAL_START} for ideal; rig engage "
        'window: 0.1)',
    )
    parser.add_argument(
        '--interface',
        default='slcan-fast',
        choices=('slcan', 'slcan-fast'),
        help='python-can interface on the pty hub (default slcan-fast)',
    )
    parser.add_argument(
        '--drive-watchdog',
        type=float,
        default=0.15,
        help="the drive's own watchdog timeout, s (default 0.15: above the "
        "bridge's 0.1 s stall ride-through, as docs/design/safety.md sets "
        'the ODrive)',
    )
    parser.add_argument(
        '--firmware',
        choices=('0.5', '0.6'),
        default='0.5',
        help="the emulated drive's firmware: 0.5 (ODrive v3.6 CANSimple, the default) or 0.6 "
        '(ODrive Pro, S1, Micro); the bridge detects it (protocol auto) as on a real rig',
    )
    parser.add_argument('--json', metavar='FILE', help='also write the summary as JSON')


def _ros_args(params: Path, *overrides: str) -> list[str]:
    args = ['--params-file', str(params)]
    for o in overrides:
        args += ['-p', o]
    return args


class Hil:
    """The rehearsal; ``run()`` returns the summary dict."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.params = _config_path()
        self.logdir = Path(tempfile.mkdtemp(prefix='fdtsmc-hil-'))
        self.env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        self.env['FDTSMC_FAULT_DRILL'] = '1'  # rig_node: SIGUSR1 is --inject controller-crash
        self.children: dict[str, Child] = {}
        self.events: list[dict] = []
        self.summary: dict[str, Any] = {'logs': str(self.logdir)}
        self._events_lock = threading.Lock()
        self._expected_dead: set[str] = set()
        # Ctrl-C, raised as KeyboardInterrupt from _check_children (between two rclpy spins)
        # rather than wherever SIGINT lands: one raised inside rclpy's executor leaves it
        # unable to spin again, and the disarm that follows would hang (rclpy#965).
        self._sigint = threading.Event()
        self._sigint_raised = False
        self.client = None

    # ------------------------------------------------------------ processes

    def emulator_command(self, channel: str) -> list[str]:
        a = self.args
        angle = (
            a.initial_angle
            if a.initial_angle is not None
            else start_angle(a.rig, getattr(a, 'swing_up', False))
        )
        cmd = process_command(
            channel,
            '--watchdog-timeout',
            str(a.drive_watchdog),
            '--firmware',
            getattr(a, 'firmware', '0.5'),
            '--initial-angle',
            str(angle),
            '--rig',
            a.rig,
            '--hold-until-armed',
            '--events',
            '--plant-events',
            '0.01',
            '--control',
            interface=a.interface,
        )
        for name, value in a.rig_param:
            cmd += [RIG_PARAMS[name], repr(value)]
        return cmd

    def start_bus_and_drive(self) -> None:
        self.children['hub'], paths = start_pty_hub(
            self.logdir, 2, env=self.env, cwd=ROOT, new_session=True
        )
        self.paths = paths
        emu = start(
            'odrive_emulator',
            self.emulator_command(paths[1]),
            self.logdir,
            env=self.env,
            stdin=True,
            stdout_pipe=True,
            preexec=raise_priority,
            cwd=ROOT,
            new_session=True,
        )
        self.children['emulator'] = emu
        threading.Thread(target=self._read_events, args=(emu,), daemon=True).start()
        rig = self._wait_for_event('rig', 10.0)
        if rig is None:
            raise RuntimeError(f'the emulated drive did not start:\n{emu.output()[-2000:]}')
        rig.pop('event')
        self.summary['plant'] = rig
        self.summary['firmware'] = getattr(self.args, 'firmware', '0.5')
        print(
            f'hil: rig {rig["case"]}: '
            + ', '.join(f'{k} {v:.4g}' for k, v in rig.items() if k != 'case'),
            flush=True,
        )

    def _wait_for_event(self, kind: str, timeout: float) -> dict | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for ev in self._snapshot():
                if ev.get('event') == kind:
                    return dict(ev)
            if not self.children['emulator'].alive():
                return None
            time.sleep(0.01)
        return None

    def _read_events(self, emu: Child) -> None:
        for line in emu.proc.stdout:
            try:
                event = json.loads(line)
            except ValueError:
                emu.log.write(line)
                continue
            with self._events_lock:
                self.events.append(event)

    def start_nodes(self) -> None:
        a = self.args
        # autostart: configure (find the drive, detect its firmware) and activate at once,
        # as the rig launch's lifecycle events do
        bridge = [
            f'interface:={a.interface}',
            f'channel:={self.paths[0]}',
            'autostart:=true',
            'protocol:=auto',
        ]
        if a.can_log:
            bridge.append(f'can_log:={Path(a.can_log).resolve()}')
        if getattr(a, 'scheduling', 'fifo') == 'pinned':
            bridge += ['realtime:=true', f"realtime_cpus:='{PINNED_CPUS}'"]
        # spin_us 0: no busy-wait before each deadline; under SCHED_FIFO the wake-up is
        # prompt anyway, and the CPU is needed by the other four loop processes.
        controller = ['spin_us:=0'] + (['swing_up:=true'] if a.swing_up else [])
        if getattr(a, 'composed', False):  # one process: each -p reaches the node that has it
            self._start('bridge', 'rig_node', 'rig', bridge + controller)
            self.children['controller'] = self.children['bridge']
        else:
            self._start('bridge', 'can_bridge_node', 'can_bridge', bridge)
            self._start('controller', 'controller_node', 'controller', controller)
        if a.bag:  # not part of the loop: normal priority
            out = f'output:={Path(a.bag).resolve()}'
            self._start('recorder', 'recorder_node', 'recorder', [out], loop=False)

    def _start(
        self, key: str, executable: str, name: str, params: list[str], loop: bool = True
    ) -> None:
        """One node of the run, in its own session; the loop's nodes at raised priority."""
        self.children[key] = start_node(
            executable,
            _ros_args(self.params, *params),
            self.logdir,
            env=self.env,
            name=name,
            preexec=(
                default_scheduling
                if not loop or getattr(self.args, 'scheduling', 'fifo') == 'normal'
                else raise_priority
            ),
            new_session=True,
        )

    def stop_all(self) -> None:
        stopped: list[Child] = []
        for key in ('recorder', 'controller', 'bridge', 'emulator', 'hub'):
            child = self.children.get(key)
            if child is not None and not any(child is c for c in stopped):  # composed: once
                stopped.append(child)
                if key == 'emulator':
                    time.sleep(0.1)  # let the last IDLE frames and heartbeat arrive
                child.stop()

    def _on_sigint(self, signum: int, frame: object) -> None:
        self._sigint.set()
        if self.client is None:  # no rclpy executor spins in this thread yet: at once
            raise KeyboardInterrupt

    def _check_children(self) -> None:
        if self._sigint.is_set() and not self._sigint_raised:
            self._sigint_raised = True  # once: the disarm after it must spin undisturbed
            raise KeyboardInterrupt
        for key in ('controller', 'bridge', 'emulator', 'hub'):
            c = self.children.get(key)
            if c is not None and not c.alive() and key not in self._expected_dead:
                raise RuntimeError(f'{c.name} exited ({c.proc.returncode}):\n{c.output()[-2000:]}')

    # ------------------------------------------------------------ the run

    def run(self) -> dict[str, Any]:
        from fdtsmc_ros.nodes.hil_client import HilClient

        a = self.args
        interrupted = False
        previous = signal.signal(signal.SIGINT, self._on_sigint)
        try:
            raise_priority()  # this process too: a starved service call re-arms late
            self.summary['scheduling'] = getattr(a, 'scheduling', 'fifo')
            self.start_bus_and_drive()
            self.start_nodes()
            self.summary['loop_scheduling'] = {  # as granted, not as asked
                key: scheduling_of(self.children[key].proc.pid) for key in ('bridge', 'controller')
            }
            self.client = client = HilClient(self._check_children)
            t_arm = client.arm_when_engaged(keep_status=a.swing_up)
            self.summary['armed'] = True
            seen = re.search(r'; protocol ([0-9.]+|unknown)', self.children['bridge'].output())
            self.summary['protocol'] = seen.group(1) if seen else None  # what configure found
            if a.swing_up:
                ok, msg = client.call('swing_up_start', 10.0, resend_after=2.0)
                if not ok:
                    raise RuntimeError(f'the controller did not arm the swing-up: {msg}')
                self.summary['swing_up_armed'] = msg
            print(
                f'armed; {"swinging up and balancing" if a.swing_up else "balancing"} for '
                f'{a.duration:g} s'
                + (f', {a.inject[0]} at +{a.inject[1]:g} s' if a.inject else ''),
                flush=True,
            )
            fault_wall = None
            if a.inject:
                self._spin_until(t_arm + a.inject[1], t_arm)
                fault_wall = self._inject(a.inject[0])
            self._spin_until(t_arm + a.duration, t_arm)
            t_end = time.monotonic()
            self.summary['sample_age_us'] = {  # the controller's, from its last diagnostics
                q: float(client.controller_values.get(f'sample_age_us_{q}', 'nan'))
                for q in ('p50', 'p99')
            }
            ok, msg = client.call('disarm') if self.children['bridge'].alive() else (False, '')
            self.summary['disarm'] = msg
            client.spin(0.3)
            self._analyse(t_arm, t_end, fault_wall)
        except KeyboardInterrupt:
            interrupted = True
            self.summary['interrupted'] = True
            print('interrupted: disarming', file=sys.stderr)
            if (
                self.client is not None
                and self.children.get('bridge')
                and self.children['bridge'].alive()
            ):
                try:
                    self.client.call('disarm', 1.0)
                except Exception:  # best effort; the bridge disarms on SIGINT anyway
                    pass
        finally:
            self.stop_all()
            if self.client is not None:
                self.client.close()
            signal.signal(signal.SIGINT, previous)
        self.summary.update(analysis.final_state(self._snapshot()))
        if interrupted:
            raise KeyboardInterrupt
        return self.summary

    def _spin_until(self, t_end: float, t_arm: float) -> None:
        """Spin to t_end; with swing-up, a progress line every 0.5 s from the status."""
        a = self.args
        if not a.swing_up:
            self.client.spin(max(0.0, t_end - time.monotonic()))
            return
        from fdtsmc_ros.model.joints import STATUS_INDEX as f

        while (left := t_end - time.monotonic()) > 0.0:
            self.client.spin(min(0.5, left))
            s = self.client.last_status
            if s is not None:
                print(
                    f'\r t {time.monotonic() - t_arm:5.1f}/{a.duration:g} s  '
                    f'[{analysis.mode_name(s[f["mode"]])} e {s[f["energy"]]:+.2f}]  pole '
                    f'{s[f["x1"]]:+.3f} rad  cart {s[f["x3"]]:+.3f} m  u {s[f["u"]]:+6.2f} N  ',
                    end='',
                    flush=True,
                )
        print(flush=True)

    def _inject(self, fault: str) -> float:
        composed = self.children['controller'] is self.children['bridge']
        if fault == 'rig-kill' or (fault == 'controller-crash' and not composed):
            kind = 'bridge' if fault == 'rig-kill' else 'controller'
            self._expected_dead |= {kind, 'controller'} if composed else {kind}
            t = time.monotonic()
            self.children[kind].proc.kill()
            return t
        if fault == 'controller-crash':  # composed: the rig process's fault drill
            self._expected_dead |= {'controller', 'bridge'}
            t = time.monotonic()
            self.children['controller'].proc.send_signal(signal.SIGUSR1)
            return t
        emu = self.children['emulator'].proc
        emu.stdin.write(fault + '\n')
        emu.stdin.flush()
        t = time.monotonic()
        end = t + 1.0
        while time.monotonic() < end:
            self.client.spin(0.005)
            for ev in self._snapshot():
                if ev.get('event') == 'fault' and ev.get('fault') == fault:
                    return ev['t']
        return t

    def _snapshot(self) -> list[dict]:
        with self._events_lock:
            return list(self.events)

    def _analyse(self, t_arm: float, t_end: float, fault_wall: float | None) -> None:
        events, diags = self._snapshot(), list(self.client.diags)
        upto = fault_wall if fault_wall is not None else t_end
        if self.args.swing_up:
            self.summary.update(
                analysis.swing_up(list(self.client.modes), events, diags, t_arm, upto)
            )
        else:
            self.summary.update(analysis.balance(events, diags, t_arm, upto))
        if fault_wall is None:
            self.summary['faults_seen'] = analysis.faults_seen(diags, t_arm)
            return
        fault = self.summary['fault'] = self.args.inject[0]
        handled = analysis.fault_handling(events, diags, fault_wall)
        if fault == 'rig-kill':  # nobody on the host is left to report: the drive's watchdog
            limit_ms = (self.args.drive_watchdog + DRIVE_MARGIN_S) * 1e3
            handled['fault_handled'] = (
                handled['fault_to_idle_ms'] < limit_ms and handled.get('idle_torque_nm') == 0.0
            )
            handled['fault_limit_ms'] = limit_ms
        self.summary.update(handled)


def _print(summary: dict[str, Any]) -> None:
    print('hil summary:')
    for key, value in summary.items():
        if isinstance(value, dict):
            text = ', '.join(
                f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}' for k, v in value.items()
            )
        else:
            text = f'{value:.4g}' if isinstance(value, float) else str(value)
        print(f'  {key:28s} {text}')


def run(args: argparse.Namespace) -> int:
    if args.duration is None:
        args.duration = SWING_UP_DURATION_S if args.swing_up else 10.0
    hil = Hil(args)
    try:
        summary = hil.run()
    except KeyboardInterrupt:
        _print(hil.summary)
        return 130
    except RuntimeError as exc:
        print(f'fdtsmc hil: {exc}', file=sys.stderr)
        print(f'logs: {hil.logdir}', file=sys.stderr)
        return 1
    _print(summary)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2, default=str))
    return 0 if analysis.passed(summary, bool(args.inject)) else 1


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.cli.hil', __doc__, add_arguments, run, argv, prog='fdtsmc hil')


if __name__ == '__main__':
    sys.exit(main())
