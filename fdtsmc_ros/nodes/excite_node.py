"""The rclpy side of ``fdtsmc excite``: one node that applies the excitation over ROS 2.

It takes /joint_states (the sim's or the bridge's whole counts), publishes the force the
rclpy-free ident.excitation.Excitation computes on /effort_controller/commands (reliable,
as the controller does) at a fixed rate on absolute deadlines, and publishes the
excitation's description as JSON on /fdtsmc_excite/description (reliable, latched, and
again every second so a recorder that subscribes late still records it). On the rig it
reads the bridge's diagnostics and calls its ``~/arm`` and ``~/disarm`` by relative names
(``can_bridge/arm``, model.names), so in a namespace (``ros_args=['-r', '__ns:=/r1']``)
it reaches that namespace's bridge, never the root one. rclpy's signal
handler is off, so Ctrl-C reaches the command as KeyboardInterrupt and it can send zero
effort and disarm before anything else. Every exit path calls ``stop()``: zero effort.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import json
import math
import os
import signal
import time

from fdtsmc_ros.ident.bagdata import DESCRIPTION_TOPIC
from fdtsmc_ros.ident.excitation import Excitation
from fdtsmc_ros.model.names import BRIDGE_NODE, service

STALE_S = 0.05  # no joint state for this long: zero effort until they come back
ABORT_S = 2.0  # ... and for this long: the run ends (a loaded host stalls ~1 s)
#: Bridge faults that say a process was late, not that the rig misbehaved: a stalled host
#: (the bridge's own stall, or the drive's or the sender's as the bridge sees it) or the
#: drive's watchdog tripping on one. Only these may be re-armed after (``rearm``).
TIMING_FAULTS = (
    'bridge stalled',
    'drive silent',
    'encoder replies stale',
    'heartbeat lost',
    'effort commands stale',
)
SETTLE_S = 0.3  # zero effort streamed before a re-arm (the bridge wants a live stream)


def timing_fault(reason: str) -> bool:
    """Whether a bridge fault is one of timing (see TIMING_FAULTS), never the rig's own.

    The drive's watchdog counts only alone ('drive error: node 0: WATCHDOG_TIMER_EXPIRED'):
    with any other error bit it is the rig's fault.
    """
    return reason.startswith(TIMING_FAULTS) or (
        reason.startswith('drive error') and reason.endswith(': WATCHDOG_TIMER_EXPIRED')
    )


class ExciteFault(RuntimeError):
    """Something ended the excitation early; the message says what (zero effort was sent)."""


class ExciteNode:
    def __init__(
        self,
        excitation: Excitation,
        rate_hz: float,
        rig: bool = False,
        check: Callable[[], None] = lambda: None,
        description: dict | None = None,
        rearm: int = 0,
        ros_args: Sequence[str] = (),
    ) -> None:
        """The node; ``ros_args`` are ROS arguments for its context (``['-r', '__ns:=/r1']``).

        Without them rclpy reads the process's own command line, as before.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import Trigger

        from fdtsmc_ros.model.joints import CART_JOINT, POLE_JOINT
        from fdtsmc_ros.model.names import DIAGNOSTICS_TOPIC, EFFORT_TOPIC, JOINT_STATES_TOPIC
        from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

        self.rclpy = rclpy
        self.Trigger = Trigger
        self.excitation = excitation
        self.period = 1.0 / rate_hz
        self.rig = rig
        self.check = check
        rclpy.init(
            args=['fdtsmc_excite', '--ros-args', *ros_args] if ros_args else None,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        # Ctrl-C while rclpy turns a taken message into Python objects would surface as
        # pybind11's RuntimeError from inside spin_once, not as KeyboardInterrupt: inside a
        # spin the handler only notes it, and _spin raises it once the spin has returned.
        self._in_spin = False
        self.interrupted = False
        signal.signal(signal.SIGINT, self._on_sigint)
        self.node = rclpy.create_node(f'fdtsmc_excite_{os.getpid()}')
        self._Float = Float64MultiArray
        self.effort_pub = self.node.create_publisher(
            Float64MultiArray, EFFORT_TOPIC, reliable_qos()
        )
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.desc_pub = self.node.create_publisher(String, DESCRIPTION_TOPIC, latched)
        self._desc = String()
        self._desc.data = json.dumps(description or excitation.design.describe())
        self.sample: tuple[float, float, float] | None = None  # (monotonic, pole, cart)
        self.samples = 0
        self.diag: tuple[float, int, str, dict] | None = None
        names = (POLE_JOINT, CART_JOINT)

        def on_js(msg: JointState) -> None:
            try:
                pole = msg.position[list(msg.name).index(names[0])]
                cart = msg.position[list(msg.name).index(names[1])]
            except (ValueError, IndexError):
                return
            self.sample = (time.monotonic(), pole, cart)
            self.samples += 1

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.startswith(BRIDGE_NODE):
                    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                    self.diag = (
                        time.monotonic(),
                        level,
                        st.message,
                        {kv.key: kv.value for kv in st.values},
                    )

        self.node.create_subscription(JointState, JOINT_STATES_TOPIC, on_js, sensor_qos(10))
        if rig:
            self.node.create_subscription(
                DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, reliable_qos(10)
            )
            self.clients = {
                k: self.node.create_client(Trigger, service(BRIDGE_NODE, k))
                for k in ('arm', 'disarm')
            }
        self.log: list[tuple[float, float, str]] = []  # (t, u, segment)
        self.armed = False
        self.blind = 0  # ticks sent as zero effort for want of a fresh joint state
        self.rearm = rearm  # timing faults that may be re-armed after, at most
        self.faults: list[tuple[float, str]] = []  # (excitation t, reason) re-armed after
        self.paused = 0.0  # s spent disarmed by those faults (the excitation waited)
        self._faults_seen = 0  # the bridge's fault counter when the run last armed

    # ------------------------------------------------------------------ plumbing
    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            self._spin(max(0.0, min(0.01, left)))
            self.check()
            if left <= 0:
                return

    def publish(self, u: float) -> None:
        msg = self._Float()
        msg.data = [float(u)]
        self.effort_pub.publish(msg)

    def describe(self) -> None:
        self.desc_pub.publish(self._desc)

    def wait_for(self, what: Callable[[], bool], timeout: float, text: str) -> None:
        end = time.monotonic() + timeout
        while not what():
            if time.monotonic() > end:
                raise ExciteFault(f'timed out after {timeout:g} s waiting for {text}')
            self.spin(0.02)

    def stream_zero(self, seconds: float) -> None:
        """Publish zero effort at the command rate (the bridge arms only with a live stream)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.publish(0.0)
            self.spin(self.period)

    def call(self, name: str, timeout: float = 5.0) -> tuple[bool, str]:
        """Call the bridge's ``<name>`` while streaming zero effort; (success, message).

        ``can_bridge/<name>``, relative: the bridge in this node's namespace.
        """
        client = self.clients[name]
        end = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.0):
            if time.monotonic() > end:
                return False, 'service not available'
            self.spin(0.02)
        future = client.call_async(self.Trigger.Request())
        while not future.done() and time.monotonic() < end:
            self.publish(0.0)
            self._spin(self.period)
        if not future.done():
            return False, 'no answer'
        res = future.result()
        return res.success, res.message

    # ------------------------------------------------------------------ the rig's checks
    def bridge_ready(self) -> str | None:
        """None if the bridge reports a healthy, disarmed drive; else why not."""
        if self.diag is None:
            return 'no diagnostics from the bridge'
        t, level, message, values = self.diag
        if time.monotonic() - t > 2.0:
            return 'the bridge diagnostics are stale'
        if level != 0:
            return f'bridge reports {message!r}'
        if message != 'disarmed':
            return f'the drive is not disarmed ({message!r})'
        if values.get('bus_up', 'True') != 'True':
            return 'the CAN bus is down'
        return None

    def bridge_faults(self) -> int:
        """The bridge's fault counter (its diagnostics' ``faults``), 0 before any."""
        try:
            return int(self.diag[3].get('faults', 0)) if self.diag is not None else 0
        except ValueError:
            return 0

    def new_fault(self) -> str | None:
        """The bridge's fault reason if it faulted since the run last armed, else None."""
        if not self.rig or self.diag is None or self.diag[1] < 2:
            return None
        if 'faults' in self.diag[3] and self.bridge_faults() <= self._faults_seen:
            return None  # diagnostics from before the last arm, still carrying its fault
        return self.diag[2]

    def rearm_after(self, reason: str, t: float) -> None:
        """Arm again through the bridge's checks after a timing fault; else ExciteFault.

        The bridge has already sent zero torque and IDLE. Only timing faults (a stalled
        host) qualify, at most ``rearm`` of them in a run; the drive must report no axis
        error but a watchdog's in the bridge's next diagnostics, and the arm must pass the
        bridge's own checks (fresh counts, a live effort stream, the cart inside the track)
        within 5 s, zero effort streaming meanwhile.
        """
        if not timing_fault(reason):
            raise ExciteFault(f'bridge fault: {reason}')
        if len(self.faults) >= self.rearm:
            raise ExciteFault(
                f'bridge fault: {reason} (a timing fault: the host or a process '
                f'stalled; re-armed {len(self.faults)} times, --rearm '
                f'{self.rearm})'
            )
        self.armed = False
        self.faults.append((t, reason))
        print(
            f'excite: bridge fault at {t:.2f} s: {reason}; zero effort, re-arming '
            f'({len(self.faults)} of {self.rearm})',
            flush=True,
        )
        # The bridge's arm clears the drive's errors first: look before it does. Only
        # diagnostics published after the fault count (they come every 0.5 s).
        seen = self.diag[0] if self.diag is not None else time.monotonic()
        end = time.monotonic() + 2.0
        while self.diag is None or self.diag[0] <= seen:
            if time.monotonic() > end:
                raise ExciteFault(
                    f'bridge fault: {reason}; no diagnostics from the bridge '
                    'after it: not re-arming'
                )
            self.stream_zero(self.period)
        errors = {
            k: v
            for k, v in self.diag[3].items()
            if k.endswith('_error') and v not in ('', 'NONE', 'WATCHDOG_TIMER_EXPIRED')
        }
        if errors:
            raise ExciteFault(
                f'bridge fault: {reason}; not re-arming: the drive reports '
                + ', '.join(f'{k} {v}' for k, v in errors.items())
            )
        end = time.monotonic() + 5.0
        while True:
            self.stream_zero(SETTLE_S)
            ok, msg = self.call('arm', 2.0)
            if ok:
                break
            if time.monotonic() > end:
                raise ExciteFault(f'bridge fault: {reason}; re-arming refused: {msg}')
        self.armed = True
        self._faults_seen = max(self.bridge_faults(), self._faults_seen + 1)
        self.diag = None  # only diagnostics from after this arm count
        self.excitation.resume(t)

    # ------------------------------------------------------------------ the run
    def run(self, duration: float) -> str:
        """Apply the excitation for ``duration`` s; returns how it ended ('done' or 'cutoff').

        After a timing fault of the bridge (up to ``rearm`` of them) the excitation's clock
        waits while it re-arms, so the whole excitation is still applied.
        """
        exc = self.excitation
        t0 = tick0 = time.monotonic()
        k = 0
        next_desc = t0
        self._faults_seen = self.bridge_faults()
        while True:
            now = time.monotonic()
            t = now - t0 - self.paused
            if t >= duration:
                return 'done'
            reason = self.new_fault()
            if reason is not None:
                self.publish(0.0)
                self.log.append((t, 0.0, 'fault'))
                self.rearm_after(reason, t)
                self.paused += time.monotonic() - now
                tick0, k = time.monotonic(), 0
                continue
            s = self.sample
            if s is None or now - s[0] > STALE_S:
                # Blind: zero effort until samples return; give up if they do not.
                age = math.inf if s is None else now - s[0]
                if age > ABORT_S:
                    raise ExciteFault(f'no joint states for {age:.2f} s: zero effort')
                u, seg = 0.0, 'blind'
                self.blind += 1
            else:
                u, seg = exc.command(t, s[1], s[2])
            if not math.isfinite(u):
                raise ExciteFault('non-finite effort computed')
            self.publish(u)
            self.log.append((t, u, seg))
            if seg == 'cutoff':
                raise ExciteFault(f'track guard: {exc.stopped_reason}')
            if now >= next_desc:
                self.describe()
                next_desc += 1.0
            k += 1
            deadline = tick0 + k * self.period
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._spin(left)
            self.check()

    def _on_sigint(self, signum, frame) -> None:
        self.interrupted = True
        if not self._in_spin:
            raise KeyboardInterrupt

    def _spin(self, timeout: float) -> None:
        """One rclpy spin; a Ctrl-C that came meanwhile is raised after it returns."""
        self._in_spin = True
        try:
            self.rclpy.spin_once(self.node, timeout_sec=timeout)
        finally:
            self._in_spin = False
        if self.interrupted:
            raise KeyboardInterrupt

    def stop(self) -> None:
        """Zero effort (a few times: reliable, but the subscriber may be slow), then disarm."""
        for _ in range(5):
            try:
                self.publish(0.0)
                self.rclpy.spin_once(self.node, timeout_sec=0.01)
            except Exception:  # noqa: BLE001 - shutting down: keep sending what we can
                break
        if self.rig and self.armed:
            ok, msg = self.call('disarm', 2.0)
            self.armed = not ok
            self.disarm_message = msg

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            if self.rclpy.ok():
                self.rclpy.shutdown()
