"""can_bridge as a managed node: every transition, a fault in each, zero torque unless armed.

The bridge node runs in this process (its own executor thread) beside the emulated ODrive on
a python-can virtual bus, with a spy on that bus recording every frame the bridge sends. A
client node drives it over real DDS through the lifecycle_msgs services and std_srvs
Trigger, and publishes the effort stream as a controller would. Zero torque is checked on
the wire: every Set_Input_Torque sent outside an armed window carries 0 Nm.
Run inside scripts/netns.
"""

from __future__ import annotations

from dataclasses import replace
import struct
import threading
import time

import can
import pytest
from rosproc import CONFIG, service_graph

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.emulator.emulator import EmulatorConfig, OdriveEmulator
from fdtsmc_ros.emulator.emulator_runner import run_realtime

rclpy = pytest.importorskip('rclpy')
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fdtsmc_ros.nodes.can_bridge_node import CanBridgeNode  # noqa: E402
from fdtsmc_ros.nodes.common import reliable_qos  # noqa: E402

pytestmark = pytest.mark.ros

MOTOR = 0
TORQUE_ID = p.arbitration_id(MOTOR, p.Cmd.SET_INPUT_TORQUE)
STATE_ID = p.arbitration_id(MOTOR, p.Cmd.SET_AXIS_STATE)


class Spy:
    """Every frame on the virtual channel from the others (bridge and drive), timestamped."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface='virtual', channel=channel)
        self.frames: list[tuple[float, can.Message]] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                with self.lock:
                    self.frames.append((time.monotonic(), msg))

    def mark(self) -> int:
        with self.lock:
            return len(self.frames)

    def since(self, mark: int) -> list[can.Message]:
        with self.lock:
            return [m for _, m in self.frames[mark:]]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.bus.shutdown()


def torques(frames: list[can.Message]) -> list[float]:
    return [
        struct.unpack_from('<f', bytes(m.data))[0]
        for m in frames
        if m.arbitration_id == TORQUE_ID and not m.is_remote_frame
    ]


def states_requested(frames: list[can.Message]) -> list[int]:
    return [
        struct.unpack_from('<I', bytes(m.data))[0]
        for m in frames
        if m.arbitration_id == STATE_ID and not m.is_remote_frame
    ]


class Rig:
    """The bridge node, the emulated drive, the spy and the client, all in this process."""

    def __init__(
        self,
        channel: str,
        drive: bool = True,
        extra: tuple[str, ...] = (),
        firmware: str = '0.5',
        namespace: str = '',
    ) -> None:
        self.channel = channel
        self.emu_stop = threading.Event()
        self.emu = None
        self.spy = Spy(channel)
        if drive:
            self.drive_bus = can.Bus(interface='virtual', channel=channel)
            self.emu = OdriveEmulator(
                self.drive_bus,
                replace(EmulatorConfig(), watchdog_enabled=False, firmware=firmware),
            )
            self.emu_thread = threading.Thread(
                target=run_realtime, args=(self.emu, self.emu_stop), daemon=True
            )
            self.emu_thread.start()
        args = [
            '--ros-args',
            '--params-file',
            str(CONFIG / 'rig.yaml'),
            '-p',
            'interface:=virtual',
            '-p',
            f'channel:={channel}',
            '-p',
            'configure_timeout:=0.5',
            *(('-r', f'__ns:={namespace}') if namespace else ()),
            *extra,
        ]
        self.bridge = CanBridgeNode(cli_args=args)
        self.bridge_exec = SingleThreadedExecutor()
        self.bridge_exec.add_node(self.bridge)
        # the client in the bridge's namespace: its relative names reach that rig's bridge
        self.node = rclpy.create_node(f'lifecycle_client_{channel}', namespace=namespace or '/')
        self.exec = SingleThreadedExecutor()
        self.exec.add_node(self.node)
        self.stop = threading.Event()
        self.effort: float | None = None
        self.pub = self.node.create_publisher(
            Float64MultiArray, 'effort_controller/commands', reliable_qos()
        )
        self.change = self.node.create_client(ChangeState, 'can_bridge/change_state')
        self.get = self.node.create_client(GetState, 'can_bridge/get_state')
        self.transitions = self.node.create_client(
            GetAvailableTransitions, 'can_bridge/get_available_transitions'
        )
        self.trig = {
            k: self.node.create_client(Trigger, f'can_bridge/{k}')
            for k in ('arm', 'disarm', 'estop')
        }
        self.threads = [
            threading.Thread(target=self._spin, args=(self.bridge_exec,), daemon=True),
            threading.Thread(target=self._spin, args=(self.exec,), daemon=True),
            threading.Thread(target=self._publish, daemon=True),
        ]
        for t in self.threads:
            t.start()

    def _spin(self, executor) -> None:
        while not self.stop.is_set():
            executor.spin_once(timeout_sec=0.02)

    def _publish(self) -> None:
        msg = Float64MultiArray()
        while not self.stop.is_set():
            if self.effort is not None:
                msg.data = [self.effort]
                self.pub.publish(msg)
            time.sleep(0.002)

    def _call(self, client, request, timeout: float = 10.0):
        assert client.wait_for_service(timeout_sec=20.0), service_graph(self.node, client.srv_name)
        future = client.call_async(request)
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.005)
        assert future.done(), f'{client.srv_name}: no answer'
        return future.result()

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label

    def transition(self, tid: int) -> bool:
        req = ChangeState.Request()
        req.transition.id = tid
        return self._call(self.change, req).success

    def trigger(self, name: str) -> tuple[bool, str]:
        res = self._call(self.trig[name], Trigger.Request())
        return res.success, res.message

    def motor_state(self) -> int:
        return int(self.emu.cart.state)

    def wait(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.005)
        return predicate()

    def close(self) -> None:
        self.effort = None
        self.bridge.close()
        self.stop.set()
        for t in self.threads:
            t.join(2.0)
        self.bridge_exec.remove_node(self.bridge)
        self.bridge.destroy_node()
        self.node.destroy_node()
        self.emu_stop.set()
        if self.emu is not None:
            self.emu_thread.join(2.0)
            self.drive_bus.shutdown()
        self.spy.close()


@pytest.fixture
def ros():
    rclpy.init()
    try:
        yield
    finally:
        rclpy.shutdown()


def _rig(request, **kw) -> Rig:
    rig = Rig(f'lc_{time.monotonic_ns()}', **kw)
    request.addfinalizer(rig.close)
    return rig


def close_loop_behind_the_bridge(rig: Rig) -> None:
    """Another host puts the motor axis in closed loop (a fault while disarmed)."""
    rig.spy.bus.send(p.set_axis_state(MOTOR, p.AxisState.CLOSED_LOOP_CONTROL))


@pytest.mark.parametrize('firmware', ('0.5', '0.6'))
def test_every_transition_with_a_fault_in_each_state(ros, request, firmware: str) -> None:
    rig = _rig(request, firmware=firmware)
    idle, closed = int(p.AxisState.IDLE), int(p.AxisState.CLOSED_LOOP_CONTROL)

    # unconfigured: services answer, the bus is closed, arming refused
    assert rig.state() == 'unconfigured'
    avail = rig._call(rig.transitions, GetAvailableTransitions.Request())
    assert {t.transition.label for t in avail.available_transitions} >= {'configure'}
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert not ok and 'unconfigured' in msg
    mark = rig.spy.mark()
    time.sleep(0.2)
    assert rig.spy.since(mark) == [] or all(
        m.arbitration_id >> 5 in (0, 1) and m.arbitration_id & 0x1F in (0x001, 0x009)
        for m in rig.spy.since(mark)
    ), 'the bridge sent frames while unconfigured'
    # fault while unconfigured: the drive closed loop by another host; nothing answers it,
    # and no torque goes out (the bridge has no bus)
    close_loop_behind_the_bridge(rig)
    assert rig.wait(lambda: rig.motor_state() == closed, 1.0)
    time.sleep(0.2)
    assert torques(rig.spy.since(mark)) == []
    rig.spy.bus.send(p.set_axis_state(MOTOR, p.AxisState.IDLE))
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)

    # configure: drive found, protocol detected (0.5: a Get_Encoder_Count reply and no
    # Get_Version; 0.6: its Get_Version, then Get_Error and the SDO reads), inactive
    mark = rig.spy.mark()
    assert rig.transition(Transition.TRANSITION_CONFIGURE)
    assert rig.state() == 'inactive'
    assert rig.bridge.runner is not None and rig.bridge.runner.core.protocol == firmware
    if firmware == '0.6':
        core = rig.bridge.runner.core
        assert core.drive_problem is None and 'node 0: cpr 500' in core.drive_notes
    sent = rig.spy.since(mark)
    assert any(m.is_remote_frame and m.arbitration_id & 0x1F == 0 for m in sent)  # Get_Version
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert not ok and 'inactive' in msg
    rig.effort = 0.05
    time.sleep(0.2)
    # fault while inactive: closed loop behind the bridge -> zero torque and IDLE again
    close_loop_behind_the_bridge(rig)
    assert rig.wait(lambda: idle in states_requested(rig.spy.since(mark)), 1.0)
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)
    assert all(t == 0.0 for t in torques(rig.spy.since(mark)))

    # activate: arming permitted, still disarmed; the same fault is answered the same way
    mark = rig.spy.mark()
    assert rig.transition(Transition.TRANSITION_ACTIVATE)
    assert rig.state() == 'active'
    time.sleep(0.2)
    close_loop_behind_the_bridge(rig)
    assert rig.wait(lambda: idle in states_requested(rig.spy.since(mark)), 1.0)
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)
    assert all(t == 0.0 for t in torques(rig.spy.since(mark)))

    # active and armed: torque flows; the fault here: effort stops -> zero torque, IDLE
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert ok, msg
    armed_mark = rig.spy.mark()
    assert rig.wait(lambda: any(t != 0.0 for t in torques(rig.spy.since(armed_mark))), 1.0), (
        rig.bridge.runner.core.fault,
        torques(rig.spy.since(armed_mark))[:5],
    )
    rig.effort = None
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)
    assert rig.bridge.runner.core.fault.startswith('effort commands stale')
    time.sleep(0.1)
    mark = rig.spy.mark()
    rig.effort = 0.05
    time.sleep(0.2)
    assert all(t == 0.0 for t in torques(rig.spy.since(mark)))  # faulted: not re-armed

    # deactivate while armed: zero torque, then IDLE; arming refused again
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert ok, msg
    assert rig.wait(lambda: rig.motor_state() == closed, 1.0)
    assert rig.transition(Transition.TRANSITION_DEACTIVATE)
    mark = rig.spy.mark()
    assert rig.state() == 'inactive'
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)
    assert rig.emu.cart.torque == 0.0
    time.sleep(0.2)
    assert all(t == 0.0 for t in torques(rig.spy.since(mark)))
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert not ok and 'inactive' in msg

    # cleanup: zero torque and IDLE sent, the bus closed (the bridge falls silent)
    mark = rig.spy.mark()
    assert rig.transition(Transition.TRANSITION_CLEANUP)
    assert rig.state() == 'unconfigured'
    assert rig.bridge.runner is None
    sent = rig.spy.since(mark)
    assert torques(sent)[:1] == [0.0] and idle in states_requested(sent)
    time.sleep(0.1)
    mark = rig.spy.mark()
    time.sleep(0.2)
    host = [m for m in rig.spy.since(mark) if m.is_remote_frame or m.arbitration_id & 0x1F > 1]
    assert [m for m in host if m.arbitration_id & 0x1F != 0x009] == []  # drive's own only

    # configure again from a fresh core, activate, arm, then shutdown from active
    assert rig.transition(Transition.TRANSITION_CONFIGURE)
    assert rig.bridge.runner.core.fault is None
    assert rig.transition(Transition.TRANSITION_ACTIVATE)
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert ok, msg
    assert rig.wait(lambda: rig.motor_state() == closed, 1.0)
    mark = rig.spy.mark()
    assert rig.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert rig.state() == 'finalized'
    assert rig.wait(lambda: rig.motor_state() == idle, 1.0)
    sent = rig.spy.since(mark)
    assert 0.0 in torques(sent) and idle in states_requested(sent)
    rig.emu.request('home')  # the frictionless cart back in the middle
    time.sleep(0.01)
    ok, msg = rig.trigger('arm')
    assert not ok and 'finalized' in msg


@pytest.mark.parametrize('start', ('unconfigured', 'inactive'))
def test_shutdown_from_unconfigured_and_inactive(ros, request, start: str) -> None:
    """The two shutdown transitions the main test does not take: finalized, nothing energised.

    From inactive with the drive put in closed loop behind the bridge (the fault), shutdown
    still sends zero torque, then IDLE, and closes the bus; from unconfigured it sends
    nothing at all (no bus). Arming is refused afterwards, naming the state.
    """
    rig = _rig(request)
    idle = int(p.AxisState.IDLE)
    if start == 'inactive':
        assert rig.transition(Transition.TRANSITION_CONFIGURE)
        assert rig.state() == 'inactive'
        close_loop_behind_the_bridge(rig)
        assert rig.wait(lambda: rig.motor_state() == idle, 1.0)  # the guard answered it
    mark = rig.spy.mark()
    tid = {
        'unconfigured': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
        'inactive': Transition.TRANSITION_INACTIVE_SHUTDOWN,
    }[start]
    assert rig.transition(tid)
    assert rig.state() == 'finalized'
    assert rig.bridge.runner is None
    sent = rig.spy.since(mark)
    host = [m for m in sent if m.is_remote_frame or m.arbitration_id & 0x1F > 1]
    if start == 'unconfigured':
        assert [m for m in host if m.arbitration_id & 0x1F != 0x009] == []  # drive's own only
    else:
        assert torques(sent)[:1] == [0.0] and idle in states_requested(sent)
        assert all(t == 0.0 for t in torques(sent))
    assert rig.motor_state() == idle
    time.sleep(0.1)
    mark = rig.spy.mark()
    time.sleep(0.2)
    quiet = [m for m in rig.spy.since(mark) if m.is_remote_frame or m.arbitration_id & 0x1F > 1]
    assert [m for m in quiet if m.arbitration_id & 0x1F != 0x009] == []  # the bus closed
    ok, msg = rig.trigger('arm')
    assert not ok and 'finalized' in msg


def test_configure_fails_without_a_drive_and_stays_unconfigured(ros, request) -> None:
    rig = _rig(request, drive=False)
    mark = rig.spy.mark()
    assert not rig.transition(Transition.TRANSITION_CONFIGURE)
    assert rig.state() == 'unconfigured'
    assert rig.bridge.runner is None
    assert 'drive not found' in rig.bridge._problem
    sent = rig.spy.since(mark)
    assert torques(sent) in ([], [0.0], [0.0, 0.0])  # stop()'s zero torque at most
    assert all(s == int(p.AxisState.IDLE) for s in states_requested(sent))
    ok, msg = rig.trigger('arm')
    assert not ok and 'unconfigured' in msg
    ok, _ = rig.trigger('estop')  # answers in any state
    assert ok


def test_unknown_firmware_answering_get_version_is_never_armed(ros, request) -> None:
    """A 0.5 drive (Get_Encoder_Count answered) and a Get_Version reply for 0.6.9: both.

    Two devices on one node id, or an unknown firmware: refused, with the version seen.
    """
    rig = _rig(request)

    def answer_version() -> None:  # a 0.6-like Get_Version reply: protocol 2, fw 0.6.9
        while not rig.stop.is_set():
            for m in rig.spy.since(0)[-50:]:
                if m.is_remote_frame and m.arbitration_id & 0x1F == 0:
                    rig.spy.bus.send(
                        can.Message(
                            arbitration_id=m.arbitration_id,
                            data=bytes([2, 4, 4, 0, 0, 6, 9, 0]),
                            is_extended_id=False,
                        )
                    )
                    return
            time.sleep(0.002)

    threading.Thread(target=answer_version, daemon=True).start()
    assert rig.transition(Transition.TRANSITION_CONFIGURE)
    assert rig.transition(Transition.TRANSITION_ACTIVATE)
    core = rig.bridge.runner.core
    assert core.protocol is None
    assert 'firmware 0.6.9' in core.protocol_problem
    rig.effort = 0.5
    time.sleep(0.2)
    ok, msg = rig.trigger('arm')
    assert not ok and 'protocol unknown' in msg and 'firmware 0.6.9' in msg
    assert all(t == 0.0 for t in torques(rig.spy.since(0)))


def test_two_namespaced_bridges_side_by_side(ros, request) -> None:
    """Two rigs' bridges in /r1 and /r2 (``-r __ns:=``), side by side without crosstalk.

    Each one's services and topics in its namespace, nothing on the root names, and arming
    one leaves the other's drive IDLE.
    """
    rigs = {ns: _rig(request, namespace=ns) for ns in ('/r1', '/r2')}
    for rig in rigs.values():
        assert rig.transition(Transition.TRANSITION_CONFIGURE)
        assert rig.transition(Transition.TRANSITION_ACTIVATE)
    r1, r2 = rigs['/r1'], rigs['/r2']
    r1.effort = 0.5  # only rig 1's controller publishes
    time.sleep(0.3)
    mark = r1.spy.mark()
    ok, msg = r1.trigger('arm')
    assert ok, msg  # confirmed by rig 1's drive heartbeat in closed loop
    assert r1.wait(lambda: any(t != 0.0 for t in torques(r1.spy.since(mark))), 1.0)
    ok, msg = r2.trigger('arm')
    assert not ok and 'no effort commands' in msg  # rig 1's effort never reached rig 2
    assert r2.motor_state() == int(p.AxisState.IDLE)
    closed = int(p.AxisState.CLOSED_LOOP_CONTROL)
    assert closed not in states_requested(r2.spy.since(0))
    assert all(t == 0.0 for t in torques(r2.spy.since(0)))
    graph = r1.node
    for ns in rigs:
        pubs = graph.get_publishers_info_by_topic(f'{ns}/joint_states')
        assert [i.node_namespace for i in pubs] == [ns], (ns, pubs)
        subs = graph.get_subscriptions_info_by_topic(f'{ns}/effort_controller/commands')
        assert [i.node_namespace for i in subs] == [ns], (ns, subs)
        services = dict(graph.get_service_names_and_types())
        for name in ('arm', 'disarm', 'estop', 'change_state', 'get_state'):
            assert f'{ns}/can_bridge/{name}' in services, (ns, name)
    assert graph.get_publishers_info_by_topic('/joint_states') == []
    assert graph.get_subscriptions_info_by_topic('/effort_controller/commands') == []
    assert '/can_bridge/arm' not in dict(graph.get_service_names_and_types())
    ok, _ = r1.trigger('disarm')
    assert ok and r1.wait(lambda: r1.motor_state() == int(p.AxisState.IDLE), 1.0)


def test_a_closed_bridge_leaves_nothing_on_the_graph() -> None:
    """A bridge closed and destroyed takes its DDS participant with it.

    rclpy's LifecycleNode leaves its state machine (which holds the rcl node) to the
    garbage collector, and the bridge's signal watcher held the node for good: a closed
    bridge then stayed on the graph of every later context in the process, and a later
    bridge's clients (same names) could wait for its services forever.
    """
    rclpy.init()
    try:
        old = Rig(f'lc_{time.monotonic_ns()}')
        try:
            assert old.transition(Transition.TRANSITION_CONFIGURE)
            assert old.state() == 'inactive'
        finally:
            old.close()
    finally:
        rclpy.shutdown()
    rclpy.init()
    try:
        rig = Rig(f'lc_{time.monotonic_ns()}')
        try:
            assert rig.state() == 'unconfigured'
            time.sleep(1.5)  # discovery of any other participant on loopback
            names = [n for n, _ in rig.node.get_node_names_and_namespaces()]
            assert names.count('can_bridge') == 1, names
        finally:
            rig.close()
    finally:
        rclpy.shutdown()
