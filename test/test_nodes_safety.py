"""Engage window, disengage window, track limits and stale sensing, driven by a real publisher."""

from __future__ import annotations

import time

import pytest
from rosproc import CONTROLLER, RIG_CONTROLLER, collect_status, nodes, spin_for, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

pytestmark = pytest.mark.ros

# engage 0.1 rad, disengage 0.5, track 0.35 m, 200 Hz; stale after 25 periods (125 ms),
# so that a busy test machine's publishing gaps are not mistaken for a dead sensor.


class FakeRig:
    """Publishes joint states the way the sim or the CAN bridge would, from the test."""

    def __init__(self, node):
        self.node = node
        self.pub = node.create_publisher(JointState, '/joint_states', sensor_qos())
        self.efforts: list[float] = []
        self.status = collect_status(node)
        node.create_subscription(
            Float64MultiArray,
            '/effort_controller/commands',
            lambda m: self.efforts.append(m.data[0]),
            reliable_qos(100),
        )

    def hold(self, pole: float, cart: float, seconds: float, rate: float = 500.0) -> None:
        """Publish a constant joint state at ``rate``, as a sensor would."""
        self.hold_until(pole, cart, lambda: False, seconds, rate)

    def hold_until(
        self, pole: float, cart: float, predicate, timeout: float = 15.0, rate: float = 500.0
    ) -> bool:
        """Publish until ``predicate()``: a slow machine waits longer instead of failing."""
        msg = JointState()
        msg.name = ['slider_to_cart', 'cart_to_pole']
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            msg.header.stamp = self.node.get_clock().now().to_msg()
            msg.position = [cart, pole]
            self.pub.publish(msg)
            spin_for(self.node, 1.0 / rate)
        return predicate()

    def settled(self, pole: float, cart: float, engaged: float, n: int = 20) -> bool:
        """The last ``n`` ticks all saw this sample and were (not) engaged."""
        rows = self.status[-n:]
        return len(rows) == n and all(
            r[F['x1']] == pytest.approx(pole, abs=0.02)
            and r[F['x3']] == pytest.approx(cart, abs=0.01)
            and r[F['engaged']] == engaged
            for r in rows
        )

    def recent(self, n: int = 50) -> list[list[float]]:
        return self.status[-n:]


def test_engage_disengage_track_and_stale(ros_node):
    rig = FakeRig(ros_node)
    with nodes((CONTROLLER, RIG_CONTROLLER)) as procs:
        out = procs[0].output
        assert spin_until(ros_node, lambda: len(rig.status) > 10, 20), out()
        assert all(s[F['u']] == 0.0 for s in rig.status)  # waiting: no joint state yet
        # outside the 0.1 rad engage window: idle, zero effort
        assert rig.hold_until(0.3, 0.0, lambda: rig.settled(0.3, 0.0, 0.0)), out()
        assert all(s[F['u']] == 0.0 for s in rig.recent(20))
        # raised by hand into the window: engaged, acting
        assert rig.hold_until(0.05, 0.0, lambda: rig.settled(0.05, 0.0, 1.0)), out()
        assert all(abs(s[F['u']]) > 0.1 for s in rig.recent(20))
        # inside the wider disengage window: still engaged
        assert rig.hold_until(0.3, 0.0, lambda: rig.settled(0.3, 0.0, 1.0)), out()
        # past it: let go
        assert rig.hold_until(0.6, 0.0, lambda: rig.settled(0.6, 0.0, 0.0)), out()
        assert all(s[F['u']] == 0.0 for s in rig.recent(20))
        assert rig.hold_until(0.05, 0.0, lambda: rig.settled(0.05, 0.0, 1.0)), out()
        # past the 0.35 m track limit
        assert rig.hold_until(0.05, 0.4, lambda: rig.settled(0.05, 0.4, 0.0)), out()
        assert all(s[F['u']] == 0.0 for s in rig.recent(20))
        assert rig.hold_until(0.05, 0.0, lambda: rig.settled(0.05, 0.0, 1.0)), out()
        # the sensor goes silent: stale after 25 periods at 200 Hz (125 ms)
        n = len(rig.status)
        assert spin_until(
            ros_node, lambda: any(s[F['sample_age_s']] > 0.3 for s in rig.status[n:]), 20
        ), out()
        after = rig.status[n:]
        assert any(s[F['u']] != 0.0 for s in after if s[F['sample_age_s']] < 0.1)
        assert all(
            s[F['u']] == 0.0 and s[F['engaged']] == 0.0
            for s in after
            if s[F['sample_age_s']] > 0.125
        )
    log = procs[0].output()
    for text in (
        'idle -> engaged: pole at +0.050 rad inside the engage window',
        'left the disengage window +-0.500 rad',
        'past the track limit +-0.350 m',
        'engaged -> stale: joint states stale',
    ):
        assert text in log, log


def test_reliable_sensor_publisher_is_accepted_too(ros_node):
    """A RELIABLE joint-state publisher is matched too (the subscription is best effort).

    A ros2_control joint_state_broadcaster publishes that way.
    """
    status = collect_status(ros_node)
    pub = ros_node.create_publisher(JointState, '/joint_states', reliable_qos())
    msg = JointState()
    msg.name = ['slider_to_cart', 'cart_to_pole']
    with nodes((CONTROLLER, RIG_CONTROLLER)) as procs:
        assert spin_until(ros_node, lambda: pub.get_subscription_count() > 0, 20), procs[0].output()
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            msg.header.stamp = ros_node.get_clock().now().to_msg()
            msg.position = [0.0, 0.05]
            pub.publish(msg)
            spin_for(ros_node, 0.002)
    assert any(s[F['engaged']] == 1.0 and s[F['x1']] != 0.0 for s in status), procs[0].output()
