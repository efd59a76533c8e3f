"""can_bridge_node as a process over a cross-process CAN bus (pty hub) with the emulated ODrive.

Processes: pty hub, emulator (events with CLOCK_MONOTONIC stamps on stdout, faults on stdin),
can_bridge_node; this test process is the controller (effort at 500 Hz), calls the services
and reads /joint_states and /diagnostics over real DDS. Times to IDLE are measured from the
fault (emulator event, last effort published, signal sent) to the emulator's event of the
motor axis entering IDLE. The loop processes run SCHED_FIFO where permitted (as in
`fdtsmc hil`): on a loaded 2-core machine they otherwise stall for tens of ms.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import can
import pytest
from rosproc import CONFIG, ROOT

from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.emulator.emulator import process_command
from fdtsmc_ros.runs.procs import raise_priority, start_pty_hub

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos  # noqa: E402

pytestmark = pytest.mark.ros

LIMIT = 0.100


def level(st) -> int:
    """DiagnosticStatus.level arrives as one byte in rclpy."""
    return st.level[0] if isinstance(st.level, bytes) else int(st.level)


BRIDGE = 'fdtsmc_ros.nodes.can_bridge_node'
COMPOSED = 'fdtsmc_ros.nodes.rig_node'


class Rig:
    def __init__(
        self,
        env: dict[str, str],
        logdir,
        drive_watchdog: float = 0.06,
        bridge_params: tuple[str, ...] = (),
        firmware: str = '0.5',
        composed: bool = False,
    ) -> None:
        """``composed``: rig_node (bridge and controller in one process), not can_bridge_node.

        The controller in it is then the effort's one writer, and this process publishes none.
        """
        self.env = env
        self.firmware = firmware
        self.composed = composed
        self.logdir = logdir
        self.bridge_params = bridge_params
        self.hub, self.paths = start_pty_hub(logdir, 3, env=env, cwd=ROOT)
        self.emu = subprocess.Popen(
            process_command(
                self.paths[1],
                '--watchdog-timeout',
                str(drive_watchdog),
                '--firmware',
                firmware,
                '--initial-angle',
                '3.141592653589793',
                '--events',
                '--plant-events',
                '0.01',
                '--control',
                interface='slcan-fast',
            ),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            preexec_fn=raise_priority,
        )
        self.events: list[dict] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read_events, daemon=True).start()
        self.port = open_bus('slcan-fast', self.paths[2])
        self.bridge = None
        self.start_bridge()
        # the ROS side of this test: a controller stand-in
        self.node = rclpy.create_node(f'test_can_bridge_{os.getpid()}')
        self.effort: float | None = None
        self.last_effort_at = 0.0
        self.joint_states: list[tuple[float, JointState]] = []
        self.diags: list[tuple[float, object]] = []
        self.pub = (
            None
            if composed
            else self.node.create_publisher(
                Float64MultiArray, '/effort_controller/commands', reliable_qos()
            )
        )
        self.node.create_subscription(JointState, '/joint_states', self._on_js, sensor_qos(50))
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag, reliable_qos(100)
        )
        self.clients = {
            k: self.node.create_client(Trigger, f'/can_bridge/{k}')
            for k in ('arm', 'disarm', 'estop')
        }
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._spin, daemon=True),
            threading.Thread(target=self._publish, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def start_bridge(self) -> None:
        log = open(self.logdir / f'bridge-{time.monotonic_ns()}.log', 'w')  # noqa: SIM115 - the bridge's stdout
        self.bridge_log = log.name
        self.bridge = subprocess.Popen(
            [
                sys.executable,
                '-m',
                COMPOSED if self.composed else BRIDGE,
                '--ros-args',
                '--params-file',
                str(CONFIG / 'rig.yaml'),
                '-p',
                'interface:=slcan-fast',
                '-p',
                f'channel:={self.paths[0]}',
                '-p',
                'autostart:=true',  # configure and activate at start (a lifecycle node)
                *(a for prm in self.bridge_params for a in ('-p', prm)),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=self.env,
            cwd=ROOT,
            preexec_fn=raise_priority,
        )

    def bridge_output(self) -> str:
        return open(self.bridge_log).read()

    # --- threads ------------------------------------------------------------------------
    def _read_events(self) -> None:
        for line in self.emu.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            with self._lock:
                self.events.append(ev)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def _publish(self) -> None:
        msg = Float64MultiArray()
        next_t = time.monotonic()
        while not self._stop.is_set():
            value = self.effort
            if value is not None and self.pub is not None:
                msg.data = [value]
                self.pub.publish(msg)
                self.last_effort_at = time.monotonic()
            next_t += 0.002
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _on_js(self, msg: JointState) -> None:
        self.joint_states.append((time.monotonic(), msg))
        del self.joint_states[:-200]

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith('can_bridge'):
                self.diags.append((time.monotonic(), st))

    # --- helpers ------------------------------------------------------------------------
    def call(self, name: str, timeout: float = 5.0) -> tuple[bool, str]:
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=20.0), self.bridge_output()
        future = client.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.005)
        assert future.done(), f'{name}: no answer'
        res = future.result()
        return res.success, res.message

    def settled(self) -> bool:
        """The last 0.5 s of joint states without a gap of 5 periods (startup is over)."""
        now = time.monotonic()
        ts = [t for t, _ in self.joint_states if t > now - 0.5]
        return len(ts) > 150 and max(b - a for a, b in zip(ts, ts[1:])) < 0.010

    def snapshot(self) -> list[dict]:
        with self._lock:
            return list(self.events)

    def wait(self, predicate, timeout: float, what: str = ''):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = predicate()
            if value:
                return value
            time.sleep(0.005)
        raise AssertionError(f'timed out waiting for {what}\n{self.bridge_output()[-3000:]}')

    def control(self, fault: str) -> float:
        """Inject a fault in the emulator; returns its CLOCK_MONOTONIC time."""
        n = len(self.snapshot())
        self.emu.stdin.write(fault + '\n')
        self.emu.stdin.flush()
        ev = self.wait(
            lambda: next(
                (
                    e
                    for e in self.snapshot()[n:]
                    if e.get('event') == 'fault' and e['fault'] == fault
                ),
                None,
            ),
            2.0,
            fault,
        )
        return ev['t']

    def motor_idle_after(self, t0: float, timeout: float = 1.0) -> dict:
        return self.wait(
            lambda: next(
                (
                    e
                    for e in self.snapshot()
                    if e.get('event') == 'state'
                    and e['node'] == 0
                    and e['to'] == 'IDLE'
                    and e['t'] >= t0
                ),
                None,
            ),
            timeout,
            'motor IDLE',
        )

    def motor_state(self) -> str:
        states = [e for e in self.snapshot() if e.get('event') == 'state' and e['node'] == 0]
        return states[-1]['to'] if states else 'IDLE'

    def error_diag_after(self, t0: float, text: str, timeout: float = 1.0):
        return self.wait(
            lambda: next(
                (
                    st
                    for t, st in list(self.diags)
                    if t >= t0 and level(st) == 2 and text in st.message
                ),
                None,
            ),
            timeout,
            f'/diagnostics ERROR with {text!r}',
        )

    def plant(self) -> dict:
        return [e for e in self.snapshot() if e.get('event') == 'plant'][-1]

    def arm(self, effort: float = 0.0) -> None:
        """Re-centre the cart at rest (the emulator's 'home'), then arm."""
        self.control('home')
        self.effort = effort
        time.sleep(0.1)
        ok, message = self.call('arm')  # once: a stall is the rerun policy's (conftest.py)
        assert ok, message
        assert self.wait(lambda: self.motor_state() == 'CLOSED_LOOP_CONTROL', 1.0, 'armed')

    def steady_since(self, t0: float) -> bool:
        """Still armed, and no ERROR on /diagnostics since t0."""
        return self.motor_state() == 'CLOSED_LOOP_CONTROL' and not any(
            t >= t0 and level(st) == 2 for t, st in list(self.diags)
        )

    def arm_steadily(self, effort: float, hold: float = 0.3) -> float:
        """Arm and stay armed for `hold` s; returns the arm time.

        Once: a watchdog tripping before the fault under test fails the test, unless the
        stall probe measured a host stall in it (the rerun policy, test/conftest.py).
        """
        self.arm(effort)
        t0 = time.monotonic()
        time.sleep(hold)
        assert self.steady_since(t0), 'a watchdog tripped before the fault under test'
        return t0

    def close(self) -> None:
        self.effort = None
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        if self.bridge.poll() is None:
            self.bridge.send_signal(signal.SIGINT)
            self.bridge.wait(10)
        self.port.shutdown()
        self.emu.terminate()
        self.emu.wait(5)
        self.hub.stop()


#: The emulator's motor failure, named by each firmware (AxisError, ODriveError).
MOTOR_FAILED = {'0.5': 'MOTOR_FAILED', '0.6': 'DRV_FAULT'}


@contextmanager
def running_rig(logdir: Path, firmware: str, **kw) -> Iterator[Rig]:
    """A Rig (``kw`` as Rig takes them) once its joint states stream steadily; then closed.

    This thread and those it starts (effort publisher, executor) run real-time meanwhile,
    where permitted, in an rclpy context of their own.
    """
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError:
        old = None
    rclpy.init()
    r = Rig(env, logdir, firmware=firmware, **kw)
    try:
        r.wait(lambda: len(r.joint_states) > 20, 30.0, 'joint states')
        r.wait(r.settled, 20.0, 'a steady 500 Hz joint state stream')
        yield r
    finally:
        r.close()
        rclpy.shutdown()
        if old is not None:
            os.sched_setscheduler(0, old[0], old[1])


@pytest.fixture(scope='module', params=('0.5', '0.6'))
def rig(tmp_path_factory, request):
    """One rig per firmware generation; every test of the module runs against each."""
    with running_rig(tmp_path_factory.mktemp('can_bridge'), request.param) as r:
        yield r


def test_starts_disarmed_and_publishes_joint_states(rig: Rig) -> None:
    t, js = rig.joint_states[-1]
    assert list(js.name) == ['slider_to_cart', 'cart_to_pole']
    cart, pole = js.position
    assert abs(cart) < 1e-9
    assert abs(abs(pole) - 3.141592653589793) < 0.02  # hanging: pi from upright
    assert list(js.effort) == [0.0, 0.0]
    stamp = js.header.stamp.sec + js.header.stamp.nanosec * 1e-9
    assert abs(stamp - time.time()) < 0.5  # stamped at reception (ROS time)
    # 500 Hz: count the messages over half a second
    n0 = len(rig.joint_states)
    t0 = rig.joint_states[-1][0]
    time.sleep(0.5)
    recent = [x for x, _ in rig.joint_states if x > t0]
    assert len(recent) > 150, (n0, len(recent))
    assert rig.motor_state() == 'IDLE'
    assert not any(e.get('to') == 'CLOSED_LOOP_CONTROL' for e in rig.snapshot())
    st = rig.wait(lambda: rig.diags and rig.diags[-1][1], 2.0, 'diagnostics')
    values = {kv.key: kv.value for kv in st.values}
    assert level(st) == 0 and st.message == 'disarmed'
    assert values['bus_load_pct'] == '28.7' and values['phase'] == 'disarmed'


def test_markers_from_the_encoder_counts_at_30hz(rig: Rig) -> None:
    from visualization_msgs.msg import MarkerArray

    from fdtsmc_ros.model.names import MARKER_FRAME, MARKERS_TOPIC

    got: list[tuple[float, MarkerArray]] = []
    sub = rig.node.create_subscription(
        MarkerArray, MARKERS_TOPIC, lambda m: got.append((time.monotonic(), m)), sensor_qos(50)
    )
    try:
        rig.wait(lambda: len(got) > 3, 5.0, 'markers')
        n0, t0 = len(got), time.monotonic()
        time.sleep(1.0)
        rate = (len(got) - n0) / (time.monotonic() - t0)
        print(f'markers: {rate:.1f} Hz')
        assert 24.0 < rate < 31.0, rate
        _, arr = got[-1]
        assert [m.id for m in arr.markers] == [0, 1, 2, 3]
        assert {m.header.frame_id for m in arr.markers} == {MARKER_FRAME}
        track, cart, pole, _ = arr.markers
        assert track.scale.x == pytest.approx(0.8)  # 2 x track_half_length
        js = rig.joint_states[-1][1]
        assert cart.pose.position.x == pytest.approx(js.position[0], abs=1e-3)
        # hanging: the pole's axis points down, its centre L below the pivot
        assert abs(pole.pose.orientation.y) == pytest.approx(1.0, abs=0.02)
        assert pole.pose.position.z < cart.pose.position.z
    finally:
        rig.node.destroy_subscription(sub)


def test_arm_refusals(rig: Rig) -> None:
    rig.effort = None
    time.sleep(0.1)
    ok, message = rig.call('arm')
    assert not ok and 'no effort commands' in message
    rig.effort = 0.0
    rig.control('undervoltage')
    time.sleep(0.3)
    ok, message = rig.call('arm')
    assert not ok and 'axis error present' in message and 'DC_BUS_UNDER_VOLTAGE' in message
    rig.control('recover')
    rig.control('encoder-stall')
    time.sleep(0.1)
    ok, message = rig.call('arm')
    assert not ok and 'no fresh encoder counts' in message
    rig.control('recover')
    time.sleep(0.2)
    assert rig.motor_state() == 'IDLE'


def test_arm_forwards_clamped_torque_then_disarm(rig: Rig) -> None:
    rig.arm(effort=1.0)
    time.sleep(0.1)
    assert rig.plant()['torque'] == pytest.approx(1.0 * 0.0125, rel=1e-3)
    assert list(rig.joint_states[-1][1].effort) == pytest.approx([1.0, 0.0])
    rig.effort = 1000.0
    time.sleep(0.05)
    assert rig.plant()['torque'] == pytest.approx(0.3, rel=1e-3)  # torque_limit
    rig.effort = 0.0
    t0 = time.monotonic()
    ok, message = rig.call('disarm')
    assert ok
    ev = rig.motor_idle_after(t0)
    assert ev['input_torque'] == 0.0 and ev['torque'] == 0.0
    time.sleep(0.1)
    assert rig.plant()['torque'] == 0.0


@pytest.mark.parametrize(
    'fault, reason',
    [
        ('effort-stale', 'effort commands stale'),
        ('encoder-stall', 'encoder replies stale'),
        ('drive-error', 'drive error: node 0: '),
        # silent drive: the last frames in flight decide which of the two is seen first
        ('bus-off', ('drive silent', 'encoder replies stale')),
    ],
)
def test_fault_gives_zero_torque_and_idle_within_100ms(rig: Rig, fault: str, reason) -> None:
    rig.arm_steadily(effort=0.05)
    try:
        if fault == 'effort-stale':
            rig.effort = None
            time.sleep(0.01)
            t_fault = rig.last_effort_at
        else:
            t_fault = rig.control(fault)
        ev = rig.motor_idle_after(t_fault)
        took = ev['t'] - t_fault
        st = rig.error_diag_after(t_fault, '')
        print(f'{fault}: fault to IDLE {took * 1e3:.1f} ms; /diagnostics: {st.message}')
        reasons = (reason,) if isinstance(reason, str) else reason
        if fault == 'encoder-stall' and rig.firmware == '0.6':
            # 0.6's counts are its Encoder_Estimates, its only frequent frames: with them
            # stopped, only a heartbeat every 100 ms remains, and a silent 50 ms may come first
            reasons = (*reasons, 'drive silent')
        assert any(r in st.message for r in reasons), st.message
        assert took < LIMIT, took
        assert ev['torque'] == 0.0
        if fault in ('effort-stale', 'encoder-stall'):
            assert ev['input_torque'] == 0.0  # the bridge's zero torque came first
            assert took > 0.045  # the 50 ms limit, not earlier
        if fault == 'bus-off':
            assert ev['error'] == 'WATCHDOG_TIMER_EXPIRED'  # the drive's own watchdog
        if fault == 'drive-error':
            assert ev['error'] == MOTOR_FAILED[rig.firmware]
            assert MOTOR_FAILED[rig.firmware] in st.message
    finally:  # a failure must not leave the next test a fault
        rig.effort = 0.0
        if fault != 'effort-stale':
            rig.control('recover')
        time.sleep(0.2)


def test_track_limit(rig: Rig) -> None:
    rig.arm(effort=3.0)
    t_armed = time.monotonic()
    cross = rig.wait(
        lambda: next(
            (
                e
                for e in rig.snapshot()
                if e.get('event') == 'plant' and e['t'] > t_armed and abs(e['cart']) > 0.38
            ),
            None,
        ),
        3.0,
        'cart past 0.38 m',
    )
    ev = rig.motor_idle_after(cross['t'] - 0.02)
    st = rig.error_diag_after(cross['t'] - 0.02, 'past the track limit +-0.380 m')
    took = ev['t'] - cross['t']
    print(
        f'track limit: crossing to IDLE {took * 1e3:.1f} ms '
        f'(crossing seen at 10 ms resolution); {st.message}'
    )
    assert -0.012 < took < LIMIT
    rig.effort = 0.0
    ok, message = rig.call('arm')
    assert not ok and 'outside the track limit' in message
    rig.control('home')  # a hand pushes the cart back
    time.sleep(0.1)
    assert abs(rig.joint_states[-1][1].position[0]) < 0.01


def test_malformed_frames_are_counted_not_fatal(rig: Rig) -> None:
    bad = [
        # Get_Iq reply (both firmware) 3 bytes long
        can.Message(arbitration_id=0x014, is_extended_id=False, dlc=3, data=bytes(3)),
        can.Message(arbitration_id=0x01D, is_extended_id=False, data=bytes(8)),
        can.Message(
            arbitration_id=0x009, is_extended_id=False, data=bytes.fromhex('0000c07f00000000')
        ),
        can.Message(arbitration_id=0x12345, is_extended_id=True, data=bytes(8)),
    ]
    t0 = time.monotonic()
    for _ in range(5):
        for msg in bad:
            rig.port.send(msg)
    st = rig.wait(
        lambda: next(
            (
                s
                for t, s in list(rig.diags)
                if t > t0 + 0.05 and int({kv.key: kv.value for kv in s.values}['malformed']) >= 20
            ),
            None,
        ),
        3.0,
        'malformed',
    )
    values = {kv.key: kv.value for kv in st.values}
    assert 'wrong DLC: 5' in values['malformed_by_reason']
    assert 'unknown command id: 5' in values['malformed_by_reason']
    assert 'value out of range: 5' in values['malformed_by_reason']
    assert 'extended id: 5' in values['malformed_by_reason']
    assert rig.bridge.poll() is None
    rig.arm(effort=0.0)  # and it still works
    ok, _ = rig.call('disarm')
    assert ok


def test_estop(rig: Rig) -> None:
    rig.arm(effort=0.0)
    t0 = time.monotonic()
    ok, message = rig.call('estop')
    assert ok
    ev = rig.motor_idle_after(t0)
    assert 'ESTOP_REQUESTED' in ev['error'] or rig.wait(
        lambda: any(
            e.get('node') == 0 and 'ESTOP_REQUESTED' in e.get('error', '')
            for e in rig.snapshot()
            if e.get('t', -math.inf) >= t0  # the rig line and errors carry no time
        ),
        1.0,
        'estop error',
    )
    rig.error_diag_after(t0, 'e-stop requested')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_leaves_the_drive_idle(rig: Rig, sig: int) -> None:
    if rig.bridge.poll() is not None:
        rig.start_bridge()
        rig.wait(lambda: rig.clients['arm'].wait_for_service(timeout_sec=0.1), 20.0, 'bridge')
        time.sleep(0.5)
    rig.arm_steadily(effort=0.05, hold=0.2)
    t0 = time.monotonic()
    rig.bridge.send_signal(sig)
    ev = rig.motor_idle_after(t0, timeout=3.0)
    assert rig.bridge.wait(10) == 0
    print(f'{signal.Signals(sig).name}: signal to IDLE {(ev["t"] - t0) * 1e3:.1f} ms')
    assert ev['t'] - t0 < LIMIT
    assert ev['input_torque'] == 0.0 and ev['torque'] == 0.0
    # Two paths disarm on a signal: the signal thread's (fast) and the node's shutdown.
    # Which logs first is a race a loaded machine can decide either way (seen in CI); the
    # behaviour that matters, IDLE in time with zero torque, is asserted above, and the
    # shutdown path always runs.
    assert 'shutdown: zero torque, IDLE' in rig.bridge_output()
