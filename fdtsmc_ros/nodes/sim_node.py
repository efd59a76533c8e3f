"""``sim_node`` (node ``cartpole_sim``): the plant in real time, seen through the rig's encoders.

The rig's mechanics (``rig_physics``: the core plant with cart friction and pivot damping,
driven through the core actuator model's delay and lag, between hard stops) stepped by RK4
at ``physics_rate_hz`` on absolute deadlines, kept on the wall clock (a late tick takes the
steps it missed, up to 10; a stall past 50 steps pauses the plant, with a warning); every
``publish_every`` steps a ``sensor_msgs/JointState`` on /joint_states whose positions are
whole encoder counts (core.encoder), stamped with the sample time. The latest effort from
/effort_controller/commands is held (zero-order hold); none yet, or none for
``command_timeout``: zero force. A command of the wrong length or not finite is ignored,
one past ``force_limit`` is clamped, and several publishers at once are reported
(``sim_input``), each with a warning. ``~/reset`` (std_srvs/Trigger) restarts from x0.

The node stands in for rig and CAN bridge together, so a sample's effort is what the bridge
reports (``sim.applied``): the force being commanded, clamped, 0 before the first command,
after ``command_timeout`` and while x0 is held; not the actuator's delayed and lagged
output, which acts on the plant and is what ``~/ground_truth`` and the markers carry.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from fdtsmc_ros.control.config import SIM_PARAMS, sim_config
from fdtsmc_ros.control.timing import FixedRateLoop
from fdtsmc_ros.model.actuator import Actuator
from fdtsmc_ros.model.disturbance import Disturbance
from fdtsmc_ros.model.joints import ACTUATED_JOINT, PUBLISHED_JOINTS, STATE_JOINTS
from fdtsmc_ros.model.names import MARKERS_TOPIC
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.model.rig_physics import RigPhysics, finite, sim_plant
from fdtsmc_ros.nodes.common import (
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    StartupError,
    declare_table,
    reliable_qos,
    sensor_qos,
    table_node_main,
)
from fdtsmc_ros.nodes.markers import make_marker_array
from fdtsmc_ros.nodes.tick_cdr import JointStateWriter
from fdtsmc_ros.params.rules import ParameterError
from fdtsmc_ros.sim.applied import AppliedForce
from fdtsmc_ros.sim.sim_input import InterleaveWatch, KindThrottle, check_effort, publishers_message

NODE_NAME = 'cartpole_sim'
PUBLISHER_CHECK_S = 0.5  # how often the effort topic's publishers are counted
MARKERS_RATE_HZ = 30.0  # the rig as a MarkerArray: enough for a live view, cheap
MAX_CATCH_UP_STEPS = 10  # physics steps one late tick may take to catch the wall clock
MAX_BEHIND_STEPS = 50  # further behind than this (50 ms at 1 kHz): pause, warn


class SimNode(Node):
    """The plant in real time: effort in, encoder counts out on /joint_states.

    Why a node: the controller meets the same topics, QoS and timing faults it meets on a rig.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        values = declare_table(self, SIM_PARAMS, read_only=True)
        try:
            self.config = c = sim_config(values)
            plant = sim_plant(c)
            actuator = Actuator(c.actuation_delay, c.actuation_lag)
        except ParameterError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: {exc}') from exc
        disturb = Disturbance(c.disturbance_bound, c.disturbance_seed).sampler()
        self._h = 1.0 / c.physics_rate_hz
        self.physics = RigPhysics(plant, self._h, c.x0, actuator, c.track_limit, disturb)
        self._unit = 'N' if c.system == 'cartpole' else '(normalised torque)'
        self._command = None  # (perf time received, force)
        self._reported = AppliedForce(0.0)  # the samples' effort, as the bridge reports it
        self._timed_out = False
        self._throttle = KindThrottle(2.0)
        self._interleave = InterleaveWatch()
        self._many_publishers: list[str] = []
        self._diverged_seen = 0
        self._reset_state()
        names = PUBLISHED_JOINTS[c.system]
        j1, j3 = STATE_JOINTS[c.system]
        self._order = [(j1, 0), (j3, 2)]
        self._order.sort(key=lambda item: names.index(item[0]))
        self._actuated_index = names.index(ACTUATED_JOINT[c.system])
        # Published as CDR bytes (nodes.tick_cdr, the wire layout): no Python message
        # objects between the stamp and the send.
        self._write_sample = JointStateWriter(list(names), 2, 0, 2)
        self._write_truth = JointStateWriter(list(names), 2, 2, 2)
        self.pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, sensor_qos())
        self.truth_pub = (
            self.create_publisher(JointState, '~/ground_truth', sensor_qos())
            if c.publish_ground_truth
            else None
        )
        self._effort_sub = self.create_subscription(
            Float64MultiArray, EFFORT_TOPIC, self._on_command, reliable_qos()
        )
        self._effort_topic = self._effort_sub.topic_name  # resolved: namespace and remaps
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(PUBLISHER_CHECK_S, self._check_publishers)
        self.markers_pub = None
        if c.system == 'cartpole':
            self.markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, 1)
            self.create_timer(1.0 / MARKERS_RATE_HZ, self._publish_markers)
        self.loop = FixedRateLoop(
            c.physics_rate_hz, self._tick, spin_s=0.0, name='cartpole-physics'
        )
        sensing = f'encoders {c.pole_encoder.cpr} count/rev' if c.pole_encoder else 'ideal'
        self.get_logger().info(
            f'{c.system} from x0 = {list(c.x0)}; physics {c.physics_rate_hz:g} Hz, joint states '
            f'{c.physics_rate_hz / c.publish_every:g} Hz, {sensing} sensing; '
            f'{self.describe_plant()}'
        )

    def describe_plant(self) -> str:
        c = self.config
        p = self.physics.plant
        if not isinstance(p, CartPole):
            return f'TORA eps {p.eps:g}, force limit {c.force_limit:g}'
        return (
            f'plant m_c {p.m_c:g} kg, m_p {p.m_p:g} kg, L {p.L:g} m, cart Coulomb '
            f'{p.cart_coulomb:g} N, viscous {p.cart_viscous:g} N s/m, pivot '
            f'{p.pole_damping:g} N m s; actuator delay {c.actuation_delay * 1e3:g} ms, '
            f'lag {c.actuation_lag * 1e3:g} ms, force limit {c.force_limit:g} N'
        )

    def _warn(self, kind: str, message: str) -> None:
        """A warning of its kind, at most one per 2 s; other kinds are not held back."""
        held = self._throttle(kind, time.monotonic())
        if held is None:
            return
        self.get_logger().warning(
            message + (f' ({held} more like it since the last)' if held else '')
        )

    def _reset_state(self) -> None:
        self.physics.reset(self.config.x0)
        self.t = 0.0
        self.k = 0
        self._t0: float | None = None  # perf_counter time of plant time 0 (set at release)
        self._ticks = 0
        self._command = None
        self._reported = AppliedForce(0.0)
        self._holding = True
        self._listening = False  # latched: wait_for_subscribers readers were matched once

    @property
    def x(self) -> tuple[float, float, float, float]:
        return self.physics.x

    def _on_reset(self, request, response):
        self._reset_state()
        response.success = True
        response.message = f'state reset to x0 = {list(self.config.x0)}'
        self.get_logger().info(response.message)
        return response

    def _on_command(self, msg: Float64MultiArray, info: dict) -> None:
        now = time.perf_counter()
        seq = info.get('publication_sequence_number')
        # Two writers interleave their sequence numbers; without them, the graph decides.
        interleaved = self._interleave.seen(seq, now) if seq is not None else True
        if interleaved and len(self._many_publishers) > 1:
            self._warn('publishers', publishers_message(self._many_publishers, self._effort_topic))
        verdict = check_effort(msg.data, self.config.force_limit, self._unit)
        if verdict.kind is not None:
            self._warn(verdict.kind, verdict.message)
        if verdict.force is None:
            return
        self._command = (now, verdict.force)
        self._timed_out = False

    def _check_publishers(self) -> None:
        """Who publishes effort: more than one at once is warned about (``_on_command``)."""
        infos = self.get_publishers_info_by_topic(self._effort_topic)
        names = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)
        if len(names) <= 1 and len(self._many_publishers) > 1:
            self.get_logger().info(f'one effort publisher again on {self._effort_topic}')
        self._many_publishers = names

    def _force(self, now: float) -> float:
        cmd = self._command
        if cmd is None or now - cmd[0] > self.config.command_timeout:
            if cmd is not None and not self._timed_out:
                self._timed_out = True
                self.get_logger().warning('effort commands stale: applying zero force')
            return 0.0
        return cmd[1]

    def _tick(self, now: float) -> None:
        c = self.config
        self._ticks += 1
        # Nothing is published before wait_for_subscribers readers are matched (DDS-level,
        # per reader): a reader matched later would miss the first samples the others got,
        # and a bag that lacks the controller's first sample does not replay bit for bit.
        listening = self._listening = (
            self._listening or self.pub.get_subscription_count() >= c.wait_for_subscribers
        )
        if self._holding and not (
            (c.hold_until_command and self._command is None) or not listening
        ):
            self._holding = False
            self.get_logger().info('released from x0')
        u = 0.0 if self._holding else self._force(now)
        self._reported.sent(u, armed=not self._holding)  # held: the drive applies nothing
        if listening and (self._ticks % c.publish_every == 1 or c.publish_every == 1):
            self._publish(self._reported.value, self.physics.applied)
        if self._holding:
            return  # x0 held until a controller (and all) listen
        if self._t0 is None:
            self._t0 = now - self.t
        # A real plant does not wait for a late tick: step up to the wall clock, a few
        # steps at most; a longer stall of this process pauses the plant, with a warning.
        due = int((now - self._t0) / self._h) + 1 - self.k
        if due > MAX_BEHIND_STEPS:
            self._t0 += (due - 1) * self._h
            self._warn(
                'behind',
                f'physics {(due - 1) * self._h * 1e3:.0f} ms behind the wall '
                'clock (this process was not scheduled): the plant paused that long',
            )
            due = 1
        for _ in range(min(max(due, 0), MAX_CATCH_UP_STEPS)):
            self.physics.step(self.t, u)
            self.k += 1
            self.t = self.k * self._h
        if self.physics.diverged != self._diverged_seen:
            self._diverged_seen = self.physics.diverged
            self._warn(
                'diverged',
                f'the plant state became non-finite at t = {self.t:.3f} s: '
                'kept the last finite pose at rest (~/reset restarts from x0)',
            )

    def _publish(self, reported: float, acting: float) -> None:
        """A sample with the ``reported`` effort; the ground truth with the ``acting`` one."""
        c = self.config
        x = self.physics.x
        if not finite(x):  # never: RigPhysics keeps the last finite state; a last guard
            self._warn('nonfinite_state', f'not publishing a non-finite state {list(x)}')
            return
        sec, nanosec = divmod(self.get_clock().now().nanoseconds, 1_000_000_000)
        enc = {0: c.pole_encoder, 2: c.cart_encoder} if c.system == 'cartpole' else {}
        positions = []
        for _, i in self._order:
            e = enc.get(i)
            positions.append(e.measure(x[i]) if e is not None else x[i])
        effort = [0.0, 0.0]
        effort[self._actuated_index] = reported
        self.pub.publish(self._write_sample(sec, nanosec, positions, effort))
        if self.truth_pub is not None:
            effort = [0.0, 0.0]
            effort[self._actuated_index] = acting
            # effort non-empty: some readers reject a trailing empty array
            self.truth_pub.publish(
                self._write_truth(
                    sec,
                    nanosec,
                    [x[i] for _, i in self._order],
                    [x[i + 1] for _, i in self._order],
                    effort,
                )
            )

    def _publish_markers(self) -> None:
        x = self.physics.x
        if finite(x):
            self.markers_pub.publish(
                make_marker_array(
                    x[0],
                    x[2],
                    self.physics.applied,
                    self.get_clock().now().to_msg(),
                    self.physics.plant.L,
                    self.config.track_limit,
                )
            )

    def close(self) -> None:
        self.loop.stop()
        self.get_logger().info(
            f'stopped at t = {self.t:.3f} s, x = [{", ".join(f"{v:+.4f}" for v in self.x)}]'
        )


def main(args: list[str] | None = None) -> int:
    return table_node_main('sim_node', NODE_NAME, __doc__, SIM_PARAMS, SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
