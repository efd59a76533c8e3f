"""The bridge stamps its joint samples on the ROS clock: the system clock, or /clock with sim time.

``CanBridgeNode._now_ns`` reads the system clock directly while no /clock override is active
(it saves rclpy's Time object in the composed chain before the tick), so both branches are
checked against what ``get_clock().now()`` says: the wall clock without sim time, the /clock
topic's time with ``use_sim_time`` true.
"""

from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.ros


def test_joint_sample_stamps_follow_the_ros_clock(ros_node) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from fdtsmc_ros.nodes.can_bridge_node import CanBridgeNode

    bridge = CanBridgeNode()  # unconfigured: no bus, only the node and its clock
    executor = SingleThreadedExecutor()
    try:
        before = time.time_ns()
        got = bridge._now_ns()
        assert before <= got <= time.time_ns()  # the system clock, as rclpy's ROS time reads it
        assert abs(got - bridge.get_clock().now().nanoseconds) < 50_000_000
        bridge.set_parameters([Parameter('use_sim_time', value=True)])
        pub = ros_node.create_publisher(Clock, '/clock', 10)
        executor.add_node(bridge)
        executor.add_node(ros_node)
        sim = Clock()
        sim.clock.sec, sim.clock.nanosec = 1234, 500_000_000
        deadline = time.monotonic() + 10.0
        while bridge._now_ns() != 1_234_500_000_000 and time.monotonic() < deadline:
            pub.publish(sim)
            executor.spin_once(timeout_sec=0.02)
        assert bridge._now_ns() == 1_234_500_000_000  # /clock's time, not the wall clock
        assert bridge.get_clock().now().nanoseconds == 1_234_500_000_000
    finally:
        executor.shutdown()
        bridge.close()  # its command thread and executor, as the node's main does
        bridge.destroy_node()
