"""The rclpy side of ``fdtsmc excite``: one node that applies the excitation over ROS 2.

It takes /joint_states (the sim's or the bridge's whole counts), publishes the force the
rclpy-free ident.excitation.Excitation computes on /effort_controller/commands (reliable,
as the controller does) at a fixed rate on absolute deadlines, and publishes the
excitation's description as JSON on /fdtsmc_excite/description (reliable, latched, and
again every second so a recorder that subscribes late still records it). On the rig it
reads the bridge's /diagnostics and calls its ``~/arm`` and ``~/disarm``. rclpy's signal
handler is off, so Ctrl-C reaches the command as KeyboardInterrupt and it can send zero
effort and disarm before anything else. Every exit path calls ``stop()``: zero effort.
"""
from __future__ import annotations

from collections.abc import Callable
import json
import math
import os
import time

from fdtsmc_ros.ident.bagdata import DESCRIPTION_TOPIC
from fdtsmc_ros.ident.excitation import Excitation

BRIDGE = 'can_bridge'
STALE_S = 0.05       # no joint state for this long: zero effort until they come back
ABORT_S = 2.0        # ... and for this long: the run ends (a loaded host stalls ~1 s)


class ExciteFault(RuntimeError):
    """Something ended the excitation early; the message says what (zero effort was sent)."""


class ExciteNode:
    def __init__(self, excitation: Excitation, rate_hz: float, rig: bool = False,
                 check: Callable[[], None] = lambda: None, description: dict | None = None
                 ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import Trigger

        from fdtsmc_ros.core.joints import CART_JOINT, POLE_JOINT
        from fdtsmc_ros.core.names import DIAGNOSTICS_TOPIC, EFFORT_TOPIC, JOINT_STATES_TOPIC
        from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos
        self.rclpy = rclpy
        self.Trigger = Trigger
        self.excitation = excitation
        self.period = 1.0 / rate_hz
        self.rig = rig
        self.check = check
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'fdtsmc_excite_{os.getpid()}')
        self._Float = Float64MultiArray
        self.effort_pub = self.node.create_publisher(Float64MultiArray, EFFORT_TOPIC,
                                                     reliable_qos())
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.desc_pub = self.node.create_publisher(String, DESCRIPTION_TOPIC, latched)
        self._desc = String()
        self._desc.data = json.dumps(description or excitation.design.describe())
        self.sample: tuple[float, float, float] | None = None   # (monotonic, pole, cart)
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
                if st.name.startswith(BRIDGE):
                    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                    self.diag = (time.monotonic(), level, st.message,
                                 {kv.key: kv.value for kv in st.values})

        self.node.create_subscription(JointState, JOINT_STATES_TOPIC, on_js, sensor_qos(10))
        if rig:
            self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag,
                                          reliable_qos(10))
            self.clients = {k: self.node.create_client(Trigger, f'/{BRIDGE}/{k}')
                            for k in ('arm', 'disarm')}
        self.log: list[tuple[float, float, str]] = []   # (t, u, segment)
        self.armed = False
        self.blind = 0          # ticks sent as zero effort for want of a fresh joint state

    # ------------------------------------------------------------------ plumbing
    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.01, left)))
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
        """Call ``/can_bridge/<name>`` while streaming zero effort; (success, message)."""
        client = self.clients[name]
        end = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.0):
            if time.monotonic() > end:
                return False, 'service not available'
            self.spin(0.02)
        future = client.call_async(self.Trigger.Request())
        while not future.done() and time.monotonic() < end:
            self.publish(0.0)
            self.rclpy.spin_once(self.node, timeout_sec=self.period)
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

    # ------------------------------------------------------------------ the run
    def run(self, duration: float) -> str:
        """Apply the excitation for ``duration`` s; returns how it ended ('done' or 'cutoff')."""
        exc = self.excitation
        t0 = time.monotonic()
        k = 0
        next_desc = t0
        while True:
            now = time.monotonic()
            t = now - t0
            if t >= duration:
                return 'done'
            s = self.sample
            if self.rig and self.diag is not None and self.diag[1] >= 2:
                raise ExciteFault(f'bridge fault: {self.diag[2]}')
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
            deadline = t0 + k * self.period
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.rclpy.spin_once(self.node, timeout_sec=left)
            self.check()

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
