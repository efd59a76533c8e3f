"""``fdtsmc hil``: hardware-in-the-loop rehearsal of the rig over a cross-process CAN bus.

Processes, each its own: the pty hub (the bus), the emulated two-axis ODrive with the rig's
cart-pole behind it (its watchdog on, the pole held near upright by "a hand" until the
drive is armed), ``can_bridge_node`` and ``controller_node`` with config/rig.yaml, and
``recorder_node`` with ``--bag``. This process arms the bridge through ``/can_bridge/arm``,
watches /joint_states, the controller's status and /diagnostics, injects the fault, disarms
at the end and prints a summary. Children get their own sessions, so Ctrl-C reaches only
this process, which then disarms and stops them in order (controller, bridge, drive, hub).

Faults (``--inject FAULT@T``, T in seconds after arming):

- ``controller-crash``: SIGKILL to the controller; the bridge's stale-effort watchdog.
- ``encoder-stall``: the drive stops answering Get_Encoder_Count; the bridge's count watchdog.
- ``drive-error``: the drive raises MOTOR_FAILED (and goes IDLE itself); seen in the heartbeat.
- ``bus-off``: the drive goes deaf and silent; the bridge sees a silent drive, and the
  drive's own watchdog, no longer fed, puts it IDLE.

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
import sys
import tempfile
import threading
import time
from typing import Any

from fdtsmc_ros.core.encoder import wrap_angle
from fdtsmc_ros.procs import Child, raise_priority, start, start_node

FAULTS = ('controller-crash', 'encoder-stall', 'drive-error', 'bus-off')
LIMIT_S = 0.100
ROOT = Path(__file__).resolve().parent.parent


def _config_path() -> Path:
    """config/rig.yaml of the source tree, else of the installed share directory."""
    from fdtsmc_ros.resources import config_file
    return config_file('rig.yaml')


def parse_inject(text: str) -> tuple[str, float]:
    name, _, at = text.partition('@')
    try:
        t = float(at)
    except ValueError:
        t = math.nan
    if name not in FAULTS or not t >= 0.0:
        raise argparse.ArgumentTypeError(f'expected FAULT@T (T >= 0 s after arming) with FAULT '
                                         f'in {", ".join(FAULTS)}, got {text!r}')
    return name, t


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--duration', type=float, default=10.0,
                        help='seconds to stay armed (default 10)')
    parser.add_argument('--can-log', metavar='FILE', help='candump -L log of every frame')
    parser.add_argument('--bag', metavar='DIR', help='record a rosbag2 MCAP bag to DIR')
    parser.add_argument('--inject', type=parse_inject, metavar='FAULT@T',
                        help=f'inject a fault T s after arming; FAULT in {", ".join(FAULTS)}')
    parser.add_argument('--initial-angle', type=float, default=0.05,
                        help='pole angle from upright where the hand holds it, rad '
                             '(rig engage window: 0.1)')
    parser.add_argument('--interface', default='slcan-fast', choices=('slcan', 'slcan-fast'),
                        help='python-can interface on the pty hub (default slcan-fast)')
    parser.add_argument('--drive-watchdog', type=float, default=0.06,
                        help="the drive's own watchdog timeout, s (default 0.06)")
    parser.add_argument('--json', metavar='FILE', help='also write the summary as JSON')


def _ros_args(params: Path, *overrides: str) -> list[str]:
    args = ['--params-file', str(params)]
    for o in overrides:
        args += ['-p', o]
    return args


class Hil:
    """The rehearsal; `run()` returns the summary dict."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.params = _config_path()
        self.logdir = Path(tempfile.mkdtemp(prefix='fdtsmc-hil-'))
        self.env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                        PYTHONUNBUFFERED='1')
        self.children: dict[str, Child] = {}
        self.events: list[dict] = []
        self.diags: list[tuple[float, int, str]] = []
        self.engaged: list[tuple[float, float]] = []
        self.summary: dict[str, Any] = {'logs': str(self.logdir)}
        self._events_lock = threading.Lock()

    # ------------------------------------------------------------ processes

    def _python(self, *module_args: str) -> list[str]:
        return [sys.executable, *module_args]

    def start_bus_and_drive(self) -> None:
        hub = start('pty_hub', self._python('-m', 'fdtsmc_ros.can.pty_hub', '--ports', '2'),
                    self.logdir, env=self.env, stdout_pipe=True, preexec=raise_priority,
                    cwd=ROOT, new_session=True)
        self.children['hub'] = hub
        paths = [hub.proc.stdout.readline().strip() for _ in range(2)]
        if not all(p.startswith('/dev/') for p in paths):
            raise RuntimeError(f'pty hub did not start: {paths} {hub.output()}')
        self.paths = paths
        a = self.args
        emu = start('odrive_emulator', self._python(
            '-m', 'fdtsmc_ros.can.emulator', '--interface', a.interface, '--channel', paths[1],
            '--watchdog-timeout', str(a.drive_watchdog), '--initial-angle',
            str(a.initial_angle), '--hold-until-armed', '--events', '--plant-events', '0.01',
            '--control'),
            self.logdir, env=self.env, stdin=True, stdout_pipe=True, preexec=raise_priority,
            cwd=ROOT, new_session=True)
        self.children['emulator'] = emu
        threading.Thread(target=self._read_events, args=(emu,), daemon=True).start()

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
        bridge = [f'interface:={a.interface}', f'channel:={self.paths[0]}']
        if a.can_log:
            bridge.append(f'can_log:={Path(a.can_log).resolve()}')
        self.children['bridge'] = start_node(
            'can_bridge_node', _ros_args(self.params, *bridge), self.logdir, env=self.env,
            name='can_bridge', preexec=raise_priority, new_session=True)
        # spin_us 0: no busy-wait before each deadline; under SCHED_FIFO the wake-up is
        # prompt anyway, and the CPU is needed by the other four loop processes.
        self.children['controller'] = start_node(
            'controller_node', _ros_args(self.params, 'spin_us:=0'), self.logdir, env=self.env,
            name='controller', preexec=raise_priority, new_session=True)
        if a.bag:
            self.children['recorder'] = start_node(   # not part of the loop: normal priority
                'recorder_node', _ros_args(self.params, f'output:={Path(a.bag).resolve()}'),
                self.logdir, env=self.env, name='recorder', new_session=True)

    def stop_all(self) -> None:
        for key in ('recorder', 'controller', 'bridge', 'emulator', 'hub'):
            child = self.children.get(key)
            if child is not None:
                if key == 'emulator':
                    time.sleep(0.1)      # let the last IDLE frames and heartbeat arrive
                child.stop()

    # ------------------------------------------------------------ ROS side

    def _ros(self):
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from fdtsmc_ros.core.joints import STATUS_FIELDS
        from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos
        # rclpy's own SIGINT handler would shut the context down under our feet; Ctrl-C
        # must instead reach the code below as KeyboardInterrupt, to disarm first.
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')  # a rehearsal
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(f'fdtsmc_hil_{os.getpid()}')
        i_eng = STATUS_FIELDS.index('engaged')

        # The controller's status only until armed (to arm once it is engaged); after that
        # the pole and cart come from the emulator's true state at 100 Hz: this process
        # competes for the same two cores as the loop.
        def on_status(msg: Float64MultiArray) -> None:
            self.engaged.append((time.monotonic(), msg.data[i_eng]))

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.startswith('can_bridge'):
                    self.diags.append((time.monotonic(), st.level[0] if isinstance(
                        st.level, bytes) else int(st.level), st.message))

        self.status_sub = node.create_subscription(
            Float64MultiArray, '/fdtsmc_controller/status', on_status, sensor_qos(100))
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, reliable_qos(100))
        clients = {k: node.create_client(Trigger, f'/can_bridge/{k}')
                   for k in ('arm', 'disarm')}
        return rclpy, node, clients, Trigger

    def _spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.01, end - time.monotonic()))
            for key in ('controller', 'bridge', 'emulator', 'hub'):
                c = self.children.get(key)
                if c is not None and not c.alive() and key not in self._expected_dead:
                    raise RuntimeError(f'{c.name} exited ({c.proc.returncode}):\n'
                                       f'{c.output()[-2000:]}')

    def _call(self, name: str, timeout: float = 5.0) -> tuple[bool, str]:
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=0.0):
            return False, 'service not available'
        future = client.call_async(self.Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            self._spin(0.01)
        if not future.done():
            return False, 'no answer'
        res = future.result()
        return res.success, res.message

    def _arm(self, timeout: float = 30.0) -> float:
        """Arm once the controller has been engaged on bridge joint states for 0.5 s."""
        end = time.monotonic() + timeout
        message = 'controller never engaged'
        while time.monotonic() < end:
            self._spin(0.1)
            now = time.monotonic()
            recent = [e for t, e in self.engaged if t > now - 0.5]
            if len(recent) < 100 or not all(recent):
                continue
            ok, message = self._call('arm')
            if ok:
                self.node.destroy_subscription(self.status_sub)
                return time.monotonic()
        raise RuntimeError(f'could not arm within {timeout:g} s: {message}')

    # ------------------------------------------------------------ the run

    def run(self) -> dict[str, Any]:
        a = self.args
        self._expected_dead: set[str] = set()
        interrupted = False
        self.rclpy = None
        try:
            raise_priority()      # this process too: a starved service call re-arms late
            self.start_bus_and_drive()
            self.start_nodes()
            self.rclpy, self.node, self.clients, self.Trigger = self._ros()
            t_arm = self._arm()
            self.summary['armed'] = True
            print(f'armed; balancing for {a.duration:g} s'
                  + (f', {a.inject[0]} at +{a.inject[1]:g} s' if a.inject else ''), flush=True)
            fault_wall = None
            if a.inject:
                self._spin(max(0.0, t_arm + a.inject[1] - time.monotonic()))
                fault_wall = self._inject(a.inject[0])
            self._spin(max(0.0, t_arm + a.duration - time.monotonic()))
            t_end = time.monotonic()
            ok, msg = self._call('disarm') if self.children['bridge'].alive() else (False, '')
            self.summary['disarm'] = msg
            self._spin(0.3)
            self._analyse(t_arm, t_end, fault_wall)
        except KeyboardInterrupt:
            interrupted = True
            self.summary['interrupted'] = True
            print('interrupted: disarming', file=sys.stderr)
            if self.rclpy is not None and self.children.get('bridge') and \
                    self.children['bridge'].alive():
                try:
                    self._call('disarm', 1.0)
                except Exception:  # best effort; the bridge disarms on SIGINT anyway
                    pass
        finally:
            self.stop_all()
            if self.rclpy is not None:
                self.node.destroy_node()
                if self.rclpy.ok():
                    self.rclpy.shutdown()
        self._final_state()
        if interrupted:
            raise KeyboardInterrupt
        return self.summary

    def _inject(self, fault: str) -> float:
        if fault == 'controller-crash':
            self._expected_dead.add('controller')
            t = time.monotonic()
            self.children['controller'].proc.kill()
            return t
        emu = self.children['emulator'].proc
        emu.stdin.write(fault + '\n')
        emu.stdin.flush()
        t = time.monotonic()
        end = t + 1.0
        while time.monotonic() < end:
            self._spin(0.005)
            for ev in self._snapshot():
                if ev.get('event') == 'fault' and ev.get('fault') == fault:
                    return ev['t']
        return t

    def _snapshot(self) -> list[dict]:
        with self._events_lock:
            return list(self.events)

    def _analyse(self, t_arm: float, t_end: float, fault_wall: float | None) -> None:
        s = self.summary
        upto = fault_wall if fault_wall is not None else t_end
        plant = [ev for ev in self._snapshot() if ev.get('event') == 'plant']
        armed = [(ev['t'], ev['cart'], wrap_angle(ev['pole'])) for ev in plant
                 if t_arm <= ev['t'] <= upto]
        if armed:
            s['samples'] = len(armed)
            s['pole_max_abs_rad'] = max(abs(th) for _, _, th in armed)
            s['pole_rms_rad'] = math.sqrt(sum(th * th for _, _, th in armed) / len(armed))
            s['cart_max_abs_m'] = max(abs(x) for _, x, _ in armed)
            tail = [th for t, _, th in armed if t >= upto - 1.0]
            s['pole_last_s_max_abs_rad'] = max(abs(th) for th in tail) if tail else math.nan
        s['balanced_s'] = upto - t_arm
        s['balanced'] = bool(armed) and s['pole_max_abs_rad'] < 0.5 and \
            self._armed_throughout(t_arm, upto)
        if fault_wall is None:
            s['faults_seen'] = sorted({m for t, lvl, m in self.diags if lvl == 2 and t >= t_arm})
            return
        s['fault'] = self.args.inject[0]
        idle = [ev for ev in self._snapshot() if ev.get('event') == 'state'
                and ev.get('node') == 0 and ev.get('to') == 'IDLE' and ev['t'] >= fault_wall - 0.5]
        if idle:
            ev = idle[0]
            s['fault_to_idle_ms'] = (ev['t'] - fault_wall) * 1e3
            s['idle_error'] = ev['error']
            s['idle_torque_nm'] = ev['torque']
            s['idle_input_torque_nm'] = ev['input_torque']
        else:
            s['fault_to_idle_ms'] = math.inf
        reasons = [(t, m) for t, lvl, m in self.diags if lvl == 2 and t >= fault_wall]
        if reasons:
            s['diagnostics_reason'] = reasons[0][1]
            s['fault_to_diagnostics_ms'] = (reasons[0][0] - fault_wall) * 1e3
        s['fault_handled'] = (s['fault_to_idle_ms'] < LIMIT_S * 1e3 and bool(reasons)
                              and s.get('idle_torque_nm', 1.0) == 0.0)

    def _armed_throughout(self, t0: float, t1: float) -> bool:
        """No ERROR on /diagnostics and the motor axis in closed loop from t0 to t1."""
        if any(lvl == 2 and t0 < t < t1 for t, lvl, _ in self.diags):
            return False
        return all(ev['state'] == 'CLOSED_LOOP_CONTROL' for ev in self._snapshot()
                   if ev.get('event') == 'plant' and t0 + 0.05 <= ev['t'] < t1)

    def _final_state(self) -> None:
        states = [ev for ev in self._snapshot() if ev.get('event') == 'state'
                  and ev.get('node') == 0]
        self.summary['drive_final_state'] = states[-1]['to'] if states else 'unknown'
        self.summary['drive_final_input_torque_nm'] = (states[-1]['input_torque'] if states
                                                       else math.nan)


def _print(summary: dict[str, Any]) -> None:
    print('hil summary:')
    for key, value in summary.items():
        text = f'{value:.4g}' if isinstance(value, float) else str(value)
        print(f'  {key:28s} {text}')


def run(args: argparse.Namespace) -> int:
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
    ok = summary.get('fault_handled') if args.inject else summary.get('balanced')
    ok = ok and summary.get('drive_final_state') == 'IDLE'
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fdtsmc hil', description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
