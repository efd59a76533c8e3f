"""``can_bridge_node`` (node ``can_bridge``): the cart-pole rig's ODrive (CANSimple) on ROS 2.

A managed (lifecycle) node. It starts *unconfigured* with the bus closed; ``configure``
opens the bus, sends Get_Version to both axes and waits for their heartbeats (the drive
found, its firmware generation and errors logged; failure returns to unconfigured with the
bus closed); ``activate`` only permits arming; ``deactivate`` sends zero torque, then IDLE;
``cleanup`` and ``shutdown`` send zero torque and IDLE and close the bus. The standard
``lifecycle_msgs`` services (``~/change_state``, ``~/get_state``, ...) drive it, so
``ros2 lifecycle set /can_bridge configure`` and launch_ros's lifecycle events work;
``autostart:=true`` runs configure and activate at start (``fdtsmc hil``, tests) and a
failed configure then ends the process (exit 2). Torque can only flow while active *and*
armed; the watchdogs and the guard against a motor axis in closed loop while disarmed run
in every configured state.

effort_controller/commands [force N] becomes Set_Input_Torque (tau = F r / gear, signed,
clamped), sent only while armed. Both axes' encoder counts, polled every period, become
joint_states (slider_to_cart m, cart_to_pole rad, 0 upright), stamped at reception, while
active. Topic names are relative: ``-r __ns:=/r1`` moves them. Nothing energises on
activation: ``~/arm`` (std_srvs/Trigger) runs the arming sequence and answers once the
heartbeat confirms CLOSED_LOOP_CONTROL or the request is refused (also in any state but
active, and while the protocol is unknown); ``~/disarm`` and ``~/estop`` stop the motor in
any state. Every fault, SIGINT and SIGTERM send zero torque, then IDLE; the reason goes to
diagnostics.

Only the controller may drive the motor (fdtsmc_ros.can.command_gate): ``~/arm`` binds the
effort stream to the one publisher on the topic and refuses while there are more; while
armed, every message must come from that writer (one matched writer, its sequence numbers
in order) and a second publisher on the graph faults the drive to zero torque and IDLE.
Only the bound writer's messages feed the stale-effort watchdog.

Threads: ``~/disarm``, ``~/estop`` and the effort topic's graph checks live on a helper node
(``can_bridge_cmd``) spun in a thread of its own, and act directly on the bus under the
bridge's lock, so a disarm or e-stop never waits behind ``~/arm`` (which blocks the main
executor, lifecycle services included, until the heartbeat confirms closed loop). Effort
messages are taken by a thread waiting on that one subscription through rclpy's wait set
(no executor spin per message) and forwarded as a torque at once. Composed (nodes.rig_node)
the effort messages, the graph check and the markers are the bus thread's instead, after
each joint sample (`_between_samples`), and only the services keep the helper's thread.

SIGINT and SIGTERM disarm at once: `signal.set_wakeup_fd` makes the C-level handler write
the signal number to a pipe that a watcher thread waits on, so the drive goes IDLE within a
bridge period, not after the main thread's next executor wake-up (up to 50 ms later);
the usual shutdown (nodes.common.run) follows.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
import math
import os
import select
import signal
import sys
import threading
import time
import weakref

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
)
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.bridge import BridgeRunner, JointSample, Request
from fdtsmc_ros.can.bridge_config import (
    BRIDGE_PARAM_NAMES,
    BRIDGE_PARAMS,
    BridgeConfig,
    bridge_config,
)
from fdtsmc_ros.can.command_gate import CommandGate
from fdtsmc_ros.model.joints import CART_JOINT, POLE_JOINT
from fdtsmc_ros.model.names import BRIDGE_NODE, MARKERS_TOPIC
from fdtsmc_ros.nodes import realtime
from fdtsmc_ros.nodes.common import (
    DIAGNOSTICS_TOPIC,
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    NeverSpun,
    StartupError,
    declare_table,
    diagnostics,
    reliable_qos,
    sensor_qos,
    table_node_main,
    take_loop,
)
from fdtsmc_ros.nodes.markers import make_marker_array
from fdtsmc_ros.nodes.realtime import writable_path_problem
from fdtsmc_ros.params.rules import ParameterError

NODE_NAME = BRIDGE_NODE
GRAPH_CHECK_PERIOD = 0.02  # s: a second publisher that never matches is still found
CMD_SPIN_TIMEOUT = 0.5  # s: the command thread's idle wait (close() wakes it)
MAX_EFFORT_TAKES = 64  # composed: effort messages taken after one joint sample (a bound; depth 10)
LAST_REPORT_WAIT_S = 0.2  # at most, for the readers to acknowledge the last diagnostics


#: The bridges of this process that a SIGINT or SIGTERM disarms. Weak: a bridge closed and
#: dropped must not be kept alive by the watcher, or its lifecycle state machine (services,
#: DDS participant) outlives rclpy.shutdown, and a later bridge of the same name in this
#: process shares the graph with a half-gone one (its clients can wait forever).
_SIGNALLED: weakref.WeakSet[CanBridgeNode] = weakref.WeakSet()
_signalled_lock = threading.Lock()
_signal_watcher: threading.Thread | None = None


def _watch_signals(bridge: CanBridgeNode) -> None:
    """Disarm ``bridge`` on SIGINT/SIGTERM from the C-level handler (one watcher a process)."""
    global _signal_watcher
    if threading.current_thread() is not threading.main_thread():
        return
    with _signalled_lock:
        _SIGNALLED.add(bridge)
    if _signal_watcher is not None and _signal_watcher.is_alive():
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        signal.set_wakeup_fd(w)
    except ValueError:
        os.close(r)
        os.close(w)
        return
    wanted = {int(signal.SIGINT), int(signal.SIGTERM)}

    def watch() -> None:
        while True:
            select.select([r], [], [])
            if not wanted & set(os.read(r, 64)):
                continue
            with _signalled_lock:
                bridges = list(_SIGNALLED)
            for each in bridges:  # one bridge's failure must not spare the others
                try:
                    runner = each.runner
                    if runner is not None:
                        runner.submit('signal')
                except Exception as exc:  # noqa: BLE001 - the next bridge still disarms
                    print(f'can_bridge: signal disarm failed: {exc!r}', file=sys.stderr)

    _signal_watcher = threading.Thread(target=watch, daemon=True, name='can-bridge-signals')
    _signal_watcher.start()


class CanBridgeNode(LifecycleNode):
    """The bridge's ROS shell: lifecycle transitions, services and topics around BridgeRunner.

    The bus, its thread and the drive's state live in a `BridgeRunner` made at configure
    and dropped at cleanup (``self.runner`` is None while unconfigured), so every
    configure starts from a fresh core: nothing latched survives a cleanup.
    """

    def __init__(
        self,
        composed_tick: Callable[[float, float, float, float], None] | None = None,
        **node_kwargs: object,
    ) -> None:
        """``node_kwargs`` go to rclpy's Node (``context``, ``cli_args``: in-process tests).

        ``composed_tick(stamp, pole, cart, force)``: the controller composed into this process
        (nodes.rig_node), called with each joint sample on the bus thread before it is
        published; it sends its effort back through `command_effort`, and effort messages
        on the topic are then checked by the gate but never forwarded.
        """
        super().__init__(NODE_NAME, **node_kwargs)
        self._composed_tick = composed_tick
        values = declare_table(self, BRIDGE_PARAMS, read_only=True)
        try:
            self.config = c = bridge_config({n: values[n] for n in BRIDGE_PARAM_NAMES})
        except ParameterError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: {exc}') from exc
        if c.can_log:  # refused now with a reason, not a traceback when configure opens it
            problem = writable_path_problem(c.can_log, 'can_log')
            if problem:
                raise StartupError(f'{NODE_NAME}: bad parameter: {problem}')
        self.failed: str | None = None
        self._log = self.get_logger()
        self.realtime_line = 'realtime off'
        if c.realtime:  # before the bridge's threads start: they inherit the scheduling
            self._realtime(c)
        self._js = JointState()
        self._js.name = [CART_JOINT, POLE_JOINT]
        # Plain publishers, written only while active (a LifecyclePublisher would log a
        # warning per dropped sample at the bridge rate while inactive); diagnostics in
        # every state.
        self.js_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, sensor_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, reliable_qos())
        self._diag_lock = threading.Lock()
        self.runner: BridgeRunner | None = None
        self._active = False
        self._problem = ''  # why the last configure failed, for diagnostics
        # publish (the controller's DDS source stamp) to torque written, us: the bridge's part
        self._effort_lat_us: deque[float] = deque(maxlen=2000)
        self._gate_lock = threading.Lock()
        # The effort input is this node's own (``ros2 node info`` lists it, topic remaps
        # apply); the effort thread takes it through its own wait set. The helper node only
        # serves disarm/e-stop and the graph check in a thread of its own; it takes no
        # global arguments, so a launch remap (``__node:=``, ``__ns:=``) renames this node
        # alone and the helper keeps a distinct name beside it.
        self._effort_sub = self.create_subscription(
            Float64MultiArray,
            EFFORT_TOPIC,
            self._on_effort,
            reliable_qos(),
            callback_group=NeverSpun(),
        )
        self.gate = CommandGate(self._effort_sub.topic_name)  # resolved: names the namespace
        self._cmd_node = rclpy.create_node(
            f'{self.get_name()}_cmd',
            context=self.context,
            namespace=self.get_namespace(),
            use_global_arguments=False,
            start_parameter_services=False,
        )
        base = self.get_fully_qualified_name()
        self._cmd_node.create_service(Trigger, f'{base}/disarm', self._on_disarm)
        self._cmd_node.create_service(Trigger, f'{base}/estop', self._on_estop)
        # Composed, the graph check, the effort gate and the markers run in the bus thread
        # after each joint sample (`_between_samples`) instead of in threads of their own.
        composed = composed_tick is not None
        if not composed:
            self._cmd_node.create_timer(GRAPH_CHECK_PERIOD, self._check_graph)
        self._cmd_exec = SingleThreadedExecutor(context=self.context)
        self._cmd_exec.add_node(self._cmd_node)
        self._cmd_stop = threading.Event()
        self._cmd_thread = threading.Thread(
            target=self._spin_cmd, daemon=True, name='can-bridge-cmd'
        )
        self._effort_thread = threading.Thread(
            target=self._take_efforts, daemon=True, name='can-bridge-effort'
        )
        self.create_service(Trigger, '~/arm', self._on_arm)
        self.create_timer(c.diagnostics_period, self.publish_diagnostics)
        self._last_sample: tuple[JointSample, object] | None = None
        self._marked: JointSample | None = None
        self._graph_due = self._markers_due = 0.0  # composed: time.monotonic() of the next
        self._marker_period = 1.0 / c.marker_rate_hz if c.marker_rate_hz > 0 else 0.0
        if c.marker_rate_hz > 0:
            self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, sensor_qos(2))
            if not composed:
                self.create_timer(self._marker_period, self.publish_markers)
        self._closed = False
        self._machine_destroyed = False
        self._cmd_thread.start()
        if not composed:
            self._effort_thread.start()
        _watch_signals(self)
        if c.autostart:
            self._autostart()
        else:
            self._log.info(
                f'{c.interface}:{c.channel}: unconfigured, bus closed '
                '(lifecycle: configure, then activate; or autostart:=true)'
            )

    def _realtime(self, c: BridgeConfig) -> None:
        """SCHED_FIFO, memory locked, CPUs where permitted (as the controller's); say so."""
        try:
            cpus = realtime.parse_cpus(c.realtime_cpus)
        except ValueError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: realtime_cpus: {exc}') from exc
        got = realtime.apply(c.rt_priority or realtime.DEFAULT_PRIORITY, True, cpus)
        self.realtime_line = got.line()
        if got.granted:
            self._log.info(self.realtime_line)
        else:
            self._log.warning(self.realtime_line)

    def _autostart(self) -> None:
        """Configure then activate now; a failure is a StartupError (exit 2), as before."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            problem = self._problem
            self.close()
            raise StartupError(f'{NODE_NAME}: autostart: configure failed: {problem}')
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.close()
            raise StartupError(f'{NODE_NAME}: autostart: activate failed')

    # --- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the bus, start the bus thread, find both axes (Get_Version, heartbeats)."""
        c = self.config
        runner = BridgeRunner(
            c,
            on_sample=self._on_sample,
            on_notice=self._on_notice,
            on_fault=self._on_fault,
            # composed: the tick runs in the bus thread; a slow one is the controller's fault
            sample_budget=c.effort_timeout if self._composed_tick is not None else None,
            after_sample=self._between_samples if self._composed_tick is not None else None,
        )
        try:
            runner.open()
        except Exception as exc:  # python-can raises many types for a missing device
            self._problem = f'cannot open {c.interface}:{c.channel}: {exc}'
            self._log.error(f'configure failed: {self._problem}')
            self.publish_diagnostics()
            return TransitionCallbackReturn.FAILURE
        runner.start()
        found, seen = runner.find_drive(c.configure_timeout)
        if not found:
            runner.stop()
            self._problem = (
                f'drive not found on {c.interface}:{c.channel} within '
                f'{c.configure_timeout:g} s: {seen} (drive powered? node ids? bitrate?)'
            )
            self._log.error(f'configure failed: {self._problem}; bus closed')
            self.publish_diagnostics()
            return TransitionCallbackReturn.FAILURE
        self._problem = ''
        self.runner = runner
        self._log.info(
            f'configured: {c.interface}:{c.channel} at {c.rate_hz:g} Hz, nodes motor '
            f'{c.motor_node} pole {c.pole_node}: {seen}; inactive, disarmed'
        )
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Permit ``~/arm`` and publish joint_states; nothing is sent to the drive."""
        if self.runner is None:
            return TransitionCallbackReturn.FAILURE
        self._active = True
        self._log.info('active: disarmed (call ~/arm)')
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero torque, then IDLE; arming refused until activated again."""
        self._active = False
        self._disarm('deactivate')
        self._log.info('inactive: zero torque and IDLE sent; arming refused until activate')
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Zero torque, IDLE, bus closed (BridgeRunner.stop); back to unconfigured."""
        self._release('cleanup')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: zero torque, IDLE, bus closed; the node is finalized."""
        self._release('shutdown')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: zero torque, IDLE, bus closed; back to unconfigured."""
        self._release('error in a transition')
        return TransitionCallbackReturn.SUCCESS

    def _disarm(self, why: str) -> None:
        with self._gate_lock:
            self.gate.unbind()
        runner = self.runner
        if runner is not None:
            runner.act('disarm')

    def _release(self, why: str) -> None:
        self._active = False
        with self._gate_lock:
            self.gate.unbind()
        runner, self.runner = self.runner, None
        if runner is not None:
            confirmed = runner.stop()
            self._log.info(
                f'{why}: zero torque and IDLE sent, bus closed'
                + ('' if confirmed else ' (IDLE not confirmed by a heartbeat)')
            )
        self.publish_diagnostics()

    def lifecycle_state(self) -> str:
        """The current lifecycle state's label (unconfigured, inactive, active, finalized)."""
        if self._machine_destroyed:  # reading a destroyed machine would crash the process
            return 'destroyed'
        return str(self._state_machine.current_state[1])

    # --- ROS -> bridge -------------------------------------------------------------------
    def _spin_cmd(self) -> None:
        try:
            # Woken by a request, the graph timer (two processes), shutdown, or close();
            # otherwise an idle pass every CMD_SPIN_TIMEOUT costs the GIL for nothing
            # (composed, it competes with the tick).
            while not self._cmd_stop.is_set() and self.context.ok():
                self._cmd_exec.spin_once(timeout_sec=CMD_SPIN_TIMEOUT)
        except (ExternalShutdownException, ShutdownException):
            pass

    def _take_efforts(self) -> None:
        """Wait on the effort subscription alone; each message goes through the gate."""
        sub = self._effort_sub
        try:
            with sub.handle:
                take_loop(self.context, [(sub, Float64MultiArray, self._on_effort)], self._cmd_stop)
        except Exception as exc:  # noqa: BLE001 - the stale-effort watchdog then trips
            if not self._cmd_stop.is_set():
                self._log.error(f'effort thread stopped: {exc!r} (effort goes stale)')

    def _writers(self) -> tuple[list[bytes], int]:
        """GIDs of every publisher the graph shows on the effort topic, and DDS matches."""
        infos = self._cmd_node.get_publishers_info_by_topic(self._effort_sub.topic_name)
        return [bytes(i.endpoint_gid) for i in infos], self._effort_sub.get_publisher_count()

    def _on_effort(self, msg: Float64MultiArray, info: dict) -> None:
        with self._gate_lock:
            verdict = self.gate.on_message(
                info.get('publication_sequence_number'), self._effort_sub.get_publisher_count()
            )
        runner = self.runner
        if runner is None:  # unconfigured: no bus, nothing to forward
            return
        if verdict.fault is not None:
            runner.act('fault', verdict.fault)
            return
        if self._composed_tick is not None:  # the composed controller commands directly
            return
        if not msg.data or not runner.set_effort(float(msg.data[0])):
            self._log.warning(
                f'ignored effort command {list(msg.data)!r}', throttle_duration_sec=2.0
            )
            return
        stamp = info.get('source_timestamp')
        if stamp and runner.core.arming.armed:
            self._effort_lat_us.append((time.time_ns() - stamp) * 1e-3)

    def _check_graph(self) -> None:
        if self.gate.bound is None:
            return
        writers, matched = self._writers()
        with self._gate_lock:
            reason = self.gate.check_graph(writers, matched)
        runner = self.runner
        if reason is not None and runner is not None:
            runner.act('fault', reason)

    def _on_arm(self, request: Trigger.Request, response: Trigger.Response):
        runner = self.runner
        if not self._active or runner is None:
            response.success = False
            response.message = (
                f'arming refused: the bridge is {self.lifecycle_state()}, not active '
                '(lifecycle: configure, then activate)'
            )
            self._log.warning(f'~/arm: {response.message}')
            self.publish_diagnostics()
            return response
        writers, matched = self._writers()
        with self._gate_lock:
            refusal = self.gate.bind(writers, matched)
        if refusal is not None:
            response.success, response.message = False, f'arming refused: {refusal}'
            self._log.warning(f'~/arm: {response.message}')
            runner.core.refusal = response.message
            self.publish_diagnostics()
            return response
        req = runner.submit('arm')
        if not req.done.wait(self.config.confirm_timeout + 2.0):
            req.finish(False, 'bridge did not answer')
        if not req.ok:
            with self._gate_lock:
                self.gate.unbind()
        return self._answer('arm', req, response)

    def _answer(self, kind: str, req, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = req.ok, req.message
        if req.ok:
            self._log.info(f'~/{kind}: {req.message}')
        else:
            self._log.warning(f'~/{kind}: {req.message}')
        self.publish_diagnostics()
        return response

    def _on_disarm(self, request: Trigger.Request, response: Trigger.Response):
        with self._gate_lock:
            self.gate.unbind()
        return self._answer('disarm', self._act('disarm'), response)

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response):
        with self._gate_lock:
            self.gate.unbind()
        return self._answer('estop', self._act('estop'), response)

    def _act(self, kind: str) -> Request:
        runner = self.runner
        if runner is not None:
            return runner.act(kind)
        req = Request(kind)
        req.finish(True, f'{kind}: bus closed ({self.lifecycle_state()}): nothing energised')
        return req

    # --- bridge -> ROS (called from the bus thread) -------------------------------------
    def _on_sample(self, s: JointSample) -> None:
        if not self._active:
            return
        js = self._js
        now_ns = self._now_ns()
        if self._composed_tick is not None:  # the tick and its torque frame, then the topic
            self._composed_tick(now_ns * 1e-9, s.pole_rad, s.cart_m, s.force_n)
        js.header.stamp = TimeMsg(sec=now_ns // 1_000_000_000, nanosec=now_ns % 1_000_000_000)
        js.position = [s.cart_m, s.pole_rad]
        js.velocity = (
            [s.cart_vel, s.pole_vel]
            if math.isfinite(s.cart_vel) and math.isfinite(s.pole_vel)
            else []
        )
        js.effort = [s.force_n, 0.0]
        self.js_pub.publish(js)
        self._last_sample = (s, js.header.stamp)

    def _now_ns(self) -> int:
        """The ROS clock's now in ns, as ``get_clock().now()`` reads it, for the sample's stamp.

        Without a /clock override the ROS clock is the system clock: ``time.time_ns()``
        reads the same CLOCK_REALTIME without rclpy's Time object, about 15 us less in
        the composed chain before the tick (docs/design/composed.md).
        """
        clock = self.get_clock()
        if clock.clock_type is ClockType.ROS_TIME and not clock.ros_time_is_active:
            return time.time_ns()
        return clock.now().nanoseconds  # use_sim_time: the /clock topic's time

    def _between_samples(self, _sample: JointSample | None = None) -> None:
        """Composed: the effort gate, the graph check and the markers, in the bus thread.

        In their own threads (as with two processes) they took the GIL at any moment,
        and a thread holding it while the next count reply was ticked and sent was most of
        the composed chain's tail (docs/design/composed.md). Here they run in the gap after
        a sample, where nothing of the loop waits: the gate takes what the effort topic
        holds (the tick's own message and any other writer's) at the sample rate, the
        graph check keeps its period. Only while active (the gate is bound only then). The
        bus thread calls it after the tick's time budget is judged (BridgeRunner.after_sample).
        """
        if not self._active:
            return
        sub = self._effort_sub
        with sub.handle:
            for _ in range(MAX_EFFORT_TAKES):
                taken = sub.handle.take_message(Float64MultiArray, False)
                if not taken:
                    break
                self._on_effort(*taken)
        now = time.monotonic()
        if now >= self._graph_due:
            self._graph_due = now + GRAPH_CHECK_PERIOD
            self._check_graph()
        if self._marker_period and now >= self._markers_due:
            # on a grid, not from the sample's time: the rate stays marker_rate_hz
            self._markers_due = max(self._markers_due + self._marker_period, now)
            self.publish_markers()

    def command_effort(self, force: float) -> None:
        """Composed: the controller's effort for this period, as a torque frame at once."""
        runner = self.runner
        if runner is not None and not runner.set_effort(force):
            self._log.warning(f'ignored effort command {force!r}', throttle_duration_sec=2.0)

    def publish_markers(self) -> None:
        """The rig as RViz/Foxglove markers, from the newest joint sample.

        A timer of the main thread calls it; composed, the bus thread between samples.
        """
        last = self._last_sample
        if last is None or last[0] is self._marked:
            return
        s, stamp = last
        self._marked = s
        c = self.config
        self.marker_pub.publish(
            make_marker_array(
                s.pole_rad, s.cart_m, s.force_n, stamp, c.pole_half_length, c.track_half_length
            )
        )

    def _on_notice(self, level: str, text: str) -> None:
        # rclpy refuses one call site logging at changing severities: one call per level.
        if level == 'info':
            self._log.info(text)
        elif level == 'warn':
            self._log.warning(text)
        else:
            self._log.error(text)

    def _on_fault(self, reason: str) -> None:
        with self._gate_lock:  # disarmed: the next ~/arm binds afresh
            self.gate.unbind()
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if self._closed:
            return
        r, c = self.runner, self.config
        if r is None:
            self._publish_status(
                DiagnosticStatus.WARN if self._problem else DiagnosticStatus.OK,
                f'{self.lifecycle_state()}: bus closed'
                + (f': {self._problem}' if self._problem else ''),
                {'lifecycle_state': self.lifecycle_state(), 'phase': 'disarmed', 'fault': ''},
            )
            return
        core = r.core
        now = r.clock()
        if core.fault is not None:
            level, message = DiagnosticStatus.ERROR, core.fault
        elif core.arming.armed:
            level, message = DiagnosticStatus.OK, 'armed'
        elif core.refusal:
            level, message = DiagnosticStatus.WARN, core.refusal
        else:
            level, message = DiagnosticStatus.OK, 'disarmed'
        if not self._active and level == DiagnosticStatus.OK:
            message = f'{self.lifecycle_state()}: {message}'
        values = {
            'lifecycle_state': self.lifecycle_state(),
            'protocol': core.protocol or f'unknown: {core.protocol_problem}',
            'firmware': core.version_seen or '',
            'drive_settings': '; '.join(core.drive_notes),
            'drive_problem': core.drive_problem or '',
            'phase': core.arming.phase.value,
            'fault': core.fault or '',
            'fault_age_s': '' if core.fault_at is None else f'{now - core.fault_at:.3f}',
            'faults': str(core.faults),
            'refusal': core.refusal or '',
            'torque_nm': f'{core.torque:.4f}',
            'realtime': self.realtime_line,
        }
        for n, mon in core.monitors.items():
            role = 'motor' if n == c.motor_node else 'pole'
            values[f'{role}_state'] = p.state_name(mon.state)
            values[f'{role}_error'] = core.describe_error(mon.error)
            if mon.procedure_result is not None:  # 0.6 heartbeat
                values[f'{role}_procedure_result'] = p.procedure_result_name(mon.procedure_result)
            if mon.disarm_reason is not None:  # 0.6 Get_Error
                values[f'{role}_active_errors'] = core.describe_error(mon.active_errors or 0)
                values[f'{role}_disarm_reason'] = core.describe_error(mon.disarm_reason)
            values[f'{role}_heartbeat_age_ms'] = f'{mon.heartbeat_age(now) * 1e3:.1f}'
            values[f'{role}_count_age_ms'] = f'{mon.count_age(now) * 1e3:.1f}'
            values[f'{role}_count'] = str(mon.count)
        effort_age = math.inf if core.effort is None else now - core.effort[0]
        # what arming checks (exactly one of each); unknown once close() has destroyed the node
        closing = self._cmd_node not in self._cmd_exec.get_nodes()
        writers, matched = ([], -1) if closing else self._writers()
        values.update(
            {
                'effort_age_ms': f'{effort_age * 1e3:.1f}',
                'frames_rx': str(core.rx),
                'frames_tx': str(r.tx),
                'malformed': str(sum(core.malformed.values())),
                'malformed_by_reason': ', '.join(
                    f'{k}: {v}' for k, v in sorted(core.malformed.items())
                ),
                'error_frames': str(core.error_frames),
                'send_errors': str(r.send_errors),
                'reconnects': str(r.reconnects),
                'bus_up': str(core.bus_up),
                'late_ticks': str(r.late_ticks),
                'joint_samples': str(r.samples),
                'sample_gap_max_ms': f'{r.sample_gap_max * 1e3:.1f}',
                'sample_gaps_over_5_periods': str(r.sample_gaps_over_5_periods),
                'bus_load_pct': f'{c.bus_load() * 100:.1f}',
                'rejected_efforts': str(core.rejected_efforts),
                'effort_publishers_rejected': str(self.gate.rejected),
                'effort_writers': '' if closing else str(len(writers)),
                'effort_writers_matched': '' if closing else str(matched),
                'effort_bound_to': '' if self.gate.bound is None else self.gate.bound.hex(),
                **self._latency_values(),
                'host_stalls': str(r.stalls),
                'host_stall_max_ms': f'{r.stall_max * 1e3:.1f}',
            }
        )
        self._publish_status(level, message, values)
        if r.error is not None and self.failed is None:
            self.failed = f'bridge thread died: {r.error!r}'

    def _publish_status(self, level: int, message: str, values: dict[str, str]) -> None:
        c = self.config
        msg = diagnostics(
            self, level, f'{NODE_NAME}: drive', message, f'{c.interface}:{c.channel}', values
        )
        with self._diag_lock:
            self.diag_pub.publish(msg)

    def _latency_values(self) -> dict[str, str]:
        lat = sorted(self._effort_lat_us)
        if not lat:
            return {'publish_to_torque_us_p50': '', 'publish_to_torque_us_p99': ''}
        return {
            'publish_to_torque_us_p50': f'{lat[len(lat) // 2]:.0f}',
            'publish_to_torque_us_p99': f'{lat[min(len(lat) - 1, int(0.99 * len(lat)))]:.0f}',
        }

    def close(self) -> None:
        """Zero torque, then IDLE, then close the bus (SIGINT, SIGTERM, or an error); any state."""
        t0 = time.perf_counter()
        with _signalled_lock:
            _SIGNALLED.discard(self)
        runner, self.runner = self.runner, None
        self._active = False
        if runner is not None:
            runner.stop()
        self._cmd_stop.set()
        self._cmd_exec.wake()  # out of its idle wait now
        self._cmd_thread.join(1.0)
        if self._effort_thread.ident is not None:  # composed: never started
            self._effort_thread.join(1.0)
        if self._cmd_node in self._cmd_exec.get_nodes():
            self._cmd_exec.remove_node(self._cmd_node)
            self._cmd_node.destroy_node()
        if runner is None:
            self._log.info(f'stopped ({self.lifecycle_state()}, bus closed)')
            self._closed = True
            return
        self.runner = runner  # for the last diagnostics
        self.publish_diagnostics()
        # The last report (the fault that ended the process, say) reaches its readers
        # before the node goes: a reliable writer destroyed at once can drop it.
        self.diag_pub.wait_for_all_acked(Duration(seconds=LAST_REPORT_WAIT_S))
        self.runner = None
        self._closed = True
        lat = self._latency_values()
        self._log.info(
            f'stopped: zero torque and IDLE sent in '
            f'{(time.perf_counter() - t0) * 1e3:.1f} ms; frames tx {runner.tx}, '
            f'rx {runner.core.rx}, malformed '
            f'{sum(runner.core.malformed.values())}; joint samples '
            f'{runner.samples}, gaps over 5 periods '
            f'{runner.sample_gaps_over_5_periods}, max gap '
            f'{runner.sample_gap_max * 1e3:.1f} ms; effort publish to torque '
            f'p50 {lat["publish_to_torque_us_p50"] or "-"} us, p99 '
            f'{lat["publish_to_torque_us_p99"] or "-"} us; host stalls '
            f'{runner.stalls} (max {runner.stall_max * 1e3:.1f} ms)'
        )

    def destroy_node(self) -> None:
        """The node, then its lifecycle state machine, which rclpy's LifecycleNode leaves.

        The machine holds the rcl node, and with it the process's DDS participant, until it
        is garbage collected; destroyed here, a closed bridge leaves nothing on the graph.
        """
        super().destroy_node()
        if not self._machine_destroyed:
            self._machine_destroyed = True
            self._state_machine.destroy_when_not_in_use()


def main(args: list[str] | None = None) -> int:
    return table_node_main(
        'can_bridge_node', NODE_NAME, __doc__, BRIDGE_PARAMS, CanBridgeNode, args
    )


if __name__ == '__main__':
    sys.exit(main())
