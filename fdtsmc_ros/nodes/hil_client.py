"""``fdtsmc hil``'s ROS side: one rclpy node that watches the loop and arms and disarms it.

It subscribes to the controller's status (only until armed: to arm once the controller is
engaged; with swing-up for the whole run, for its modes) and to the diagnostics (the bridge's
faults), and calls the bridge's ``~/arm`` and ``~/disarm`` and the controller's
``~/swing_up_start``. Every name is relative (model.names): in a namespace
(``ros_args=['-r', '__ns:=/r1']``) the client reaches that namespace's bridge and controller,
never the root ones. rclpy's own SIGINT handler is off: Ctrl-C must reach the orchestration as
KeyboardInterrupt, so that it disarms first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import os
import time


class HilClient:
    """The rehearsal's probe node; ``check()`` runs at every spin (children still alive?)."""

    def __init__(
        self, check: Callable[[], None] = lambda: None, ros_args: Sequence[str] = ()
    ) -> None:
        """The node; ``ros_args`` are ROS arguments for its context (``['-r', '__ns:=/r1']``).

        Without them rclpy reads the process's own command line, as before.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from fdtsmc_ros.model.joints import STATUS_INDEX
        from fdtsmc_ros.model.names import (
            BRIDGE_NODE,
            CONTROLLER_NODE,
            DIAGNOSTICS_TOPIC,
            STATUS_TOPIC,
            service,
        )
        from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')  # a rehearsal
        self.rclpy = rclpy
        self.Trigger = Trigger
        self.check = check
        rclpy.init(
            args=['fdtsmc_hil', '--ros-args', *ros_args] if ros_args else None,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = rclpy.create_node(f'fdtsmc_hil_{os.getpid()}')
        self.engaged: list[tuple[float, float]] = []
        self.diags: list[tuple[float, int, str]] = []
        self.controller_values: dict[str, str] = {}  # the controller's newest diagnostics
        # With swing-up: (t, mode, energy) of every status row, and the newest row.
        self.modes: list[tuple[float, float, float]] = []
        self.last_status: list[float] | None = None
        i_eng, i_mode, i_energy = (STATUS_INDEX[k] for k in ('engaged', 'mode', 'energy'))

        def on_status(msg: Float64MultiArray) -> None:
            now = time.monotonic()
            self.engaged.append((now, msg.data[i_eng]))
            if len(msg.data) > i_energy:
                self.modes.append((now, msg.data[i_mode], msg.data[i_energy]))
                self.last_status = list(msg.data)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.startswith(CONTROLLER_NODE):
                    self.controller_values = {kv.key: kv.value for kv in st.values}
                if st.name.startswith(BRIDGE_NODE):
                    self.diags.append(
                        (
                            time.monotonic(),
                            st.level[0] if isinstance(st.level, bytes) else int(st.level),
                            st.message,
                        )
                    )

        self.status_sub = self.node.create_subscription(
            Float64MultiArray, STATUS_TOPIC, on_status, sensor_qos(100)
        )
        self.node.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, reliable_qos(100)
        )
        self.clients = {
            k: self.node.create_client(Trigger, service(BRIDGE_NODE, k)) for k in ('arm', 'disarm')
        }
        self.clients['swing_up_start'] = self.node.create_client(
            Trigger, service(CONTROLLER_NODE, 'swing_up_start')
        )

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.01, max(0.0, end - time.monotonic())))
            self.check()

    def call(
        self, name: str, timeout: float = 5.0, resend_after: float | None = None
    ) -> tuple[bool, str]:
        """Call the bridge's ``<name>`` (or the controller's ``swing_up_start``) in our namespace.

        (success, message), or why there was no answer. ``resend_after``: ask again if no
        answer came within it (Fast DDS can drop the first reply; only for idempotent calls).
        """
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=0.0):
            return False, 'service not available'
        end = time.monotonic() + timeout
        while True:
            future = client.call_async(self.Trigger.Request())
            resend = end if resend_after is None else min(end, time.monotonic() + resend_after)
            while not future.done() and time.monotonic() < resend:
                self.spin(0.01)
            if future.done() or time.monotonic() >= end:
                break
        if not future.done():
            return False, 'no answer'
        res = future.result()
        return res.success, res.message

    def arm_when_engaged(
        self, timeout: float = 30.0, engaged_for: float = 0.5, keep_status: bool = False
    ) -> float:
        """Arm once the controller has been engaged for ``engaged_for`` s; when (monotonic).

        Engaged on the bridge's joint states: the hand holds the pole inside the window (with
        swing-up: sensing fresh, the pole hanging). ``keep_status``: go on watching the status.
        """
        end = time.monotonic() + timeout
        message = 'controller never engaged'
        while time.monotonic() < end:
            self.spin(0.1)
            now = time.monotonic()
            recent = [e for t, e in self.engaged if t > now - engaged_for]
            if len(recent) < 100 * engaged_for / 0.5 or not all(recent):
                continue
            ok, message = self.call('arm')
            if ok:
                # From here the pole and cart come from the emulator's true state at 100 Hz:
                # this process competes for the same two cores as the loop.
                if not keep_status:
                    self.node.destroy_subscription(self.status_sub)
                return time.monotonic()
        raise RuntimeError(f'could not arm within {timeout:g} s: {message}')

    def close(self) -> None:
        self.node.destroy_node()
        if self.rclpy.ok():
            self.rclpy.shutdown()
