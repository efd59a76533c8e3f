"""``sim_node`` (node ``cartpole_sim``): the plant in real time, seen through the rig's encoders.

RK4 at ``physics_rate_hz`` on absolute deadlines; every ``publish_every`` steps a
``sensor_msgs/JointState`` on /joint_states whose positions are whole encoder counts
(core.encoder), stamped with the sample time. The latest effort from
/effort_controller/commands is held (zero-order hold); none yet, or none for
``command_timeout``: zero force. ``~/reset`` (std_srvs/Trigger) restarts from x0.
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from fdtsmc_ros.core.config import SIM_PARAMS, sim_config
from fdtsmc_ros.core.disturbance import Disturbance
from fdtsmc_ros.core.integrate import rk4_scalar
from fdtsmc_ros.core.joints import ACTUATED_JOINT, PUBLISHED_JOINTS, STATE_JOINTS
from fdtsmc_ros.core.params import ParameterError
from fdtsmc_ros.core.timing import FixedRateLoop
from fdtsmc_ros.nodes.common import (
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    StartupError,
    declare,
    node_main,
    param_help,
    reliable_qos,
    run,
    sensor_qos,
)

NODE_NAME = 'cartpole_sim'


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        values = {p.name: declare(self, p.name, list(p.default) if isinstance(p.default, tuple)
                                  else p.default, p.description, p.low, p.high, read_only=True)
                  for p in SIM_PARAMS}
        try:
            self.config = c = sim_config(values)
        except ParameterError as exc:
            raise StartupError(f'{NODE_NAME}: bad parameter: {exc}') from exc
        self._disturb = Disturbance(c.disturbance_bound, c.disturbance_seed).sampler()
        self._h = 1.0 / c.physics_rate_hz
        self._command = None  # (perf time received, force)
        self._timed_out = False
        self._reset_state()
        names = PUBLISHED_JOINTS[c.system]
        j1, j3 = STATE_JOINTS[c.system]
        self._order = [(j1, 0), (j3, 2)]
        self._order.sort(key=lambda item: names.index(item[0]))
        self._actuated_index = names.index(ACTUATED_JOINT[c.system])
        self._msg = JointState()
        self._msg.name = list(names)
        self._truth = JointState()
        self._truth.name = list(names)
        self.pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, sensor_qos())
        self.truth_pub = (self.create_publisher(JointState, '~/ground_truth', sensor_qos())
                          if c.publish_ground_truth else None)
        self.create_subscription(Float64MultiArray, EFFORT_TOPIC, self._on_command,
                                 reliable_qos())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.loop = FixedRateLoop(c.physics_rate_hz, self._tick, spin_s=0.0,
                                  name='cartpole-physics')
        sensing = f'encoders {c.pole_encoder.cpr} count/rev' if c.pole_encoder else 'ideal'
        self.get_logger().info(
            f'{c.system} from x0 = {list(c.x0)}; physics {c.physics_rate_hz:g} Hz, joint states '
            f'{c.physics_rate_hz / c.publish_every:g} Hz, {sensing} sensing')

    def _reset_state(self) -> None:
        self.x = self.config.x0
        self.t = 0.0
        self.k = 0
        self._ticks = 0
        self._command = None
        self._holding = True

    def _on_reset(self, request, response):
        self._reset_state()
        response.success = True
        response.message = f'state reset to x0 = {list(self.config.x0)}'
        self.get_logger().info(response.message)
        return response

    def _on_command(self, msg: Float64MultiArray) -> None:
        if len(msg.data) < 1 or not math.isfinite(msg.data[0]):
            self.get_logger().warning(f'ignored effort command {list(msg.data)!r}',
                                      throttle_duration_sec=2.0)
            return
        self._command = (time.perf_counter(), float(msg.data[0]))
        self._timed_out = False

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
        if self._ticks % c.publish_every == 1 or c.publish_every == 1:
            self._publish(self._force(now))
        if self._holding:
            if (c.hold_until_command and self._command is None) or \
                    self.pub.get_subscription_count() < c.wait_for_subscribers:
                return  # x0 held, still published, until a controller (and all) listen
            self._holding = False
            self.get_logger().info('released from x0')
        u = self._force(now)
        d1, d2 = self._disturb(self.t)
        x = rk4_scalar(c.plant.rates, self.x, u, d1, d2, self._h)
        if c.system == 'cartpole' and abs(x[2]) > c.track_limit:
            x = (x[0], x[1], math.copysign(c.track_limit, x[2]), 0.0)
        self.x = x
        self.k += 1
        self.t = self.k * self._h

    def _publish(self, u: float) -> None:
        c = self.config
        stamp = self.get_clock().now().to_msg()
        x = self.x
        enc = {0: c.pole_encoder, 2: c.cart_encoder} if c.system == 'cartpole' else {}
        positions = []
        for _, i in self._order:
            e = enc.get(i)
            positions.append(e.measure(x[i]) if e is not None else x[i])
        self._msg.header.stamp = stamp
        self._msg.position = positions
        effort = [0.0, 0.0]
        effort[self._actuated_index] = u
        self._msg.effort = effort
        self.pub.publish(self._msg)
        if self.truth_pub is not None:
            self._truth.header.stamp = stamp
            self._truth.position = [x[i] for _, i in self._order]
            self._truth.velocity = [x[i + 1] for _, i in self._order]
            self._truth.effort = effort  # non-empty: some readers reject a trailing empty array
            self.truth_pub.publish(self._truth)

    def close(self) -> None:
        self.loop.stop()
        self.get_logger().info(f'stopped at t = {self.t:.3f} s, x = '
                               f'[{", ".join(f"{v:+.4f}" for v in self.x)}]')


def main(args: list[str] | None = None) -> int:
    return node_main('sim_node', NODE_NAME, __doc__, param_help(SIM_PARAMS),
                     lambda argv: run(SimNode, argv), args)


if __name__ == '__main__':
    sys.exit(main())
