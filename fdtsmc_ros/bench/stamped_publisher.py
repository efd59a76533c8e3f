"""A plain rclpy publisher of stamped JointState at 1 kHz: the DDS latency floor's far end."""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from sensor_msgs.msg import JointState

from fdtsmc_ros.nodes.common import sensor_qos
from fdtsmc_ros.runs.entry import standalone


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc stamped-publisher`` and ``python -m`` share them)."""
    parser.add_argument('seconds', type=float, help='how long to publish at 1 kHz')


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bench.stamped_publisher', __doc__, add_arguments, run, argv)


def run(args: argparse.Namespace) -> int:
    seconds = args.seconds
    rclpy.init()
    node = rclpy.create_node('bench_stamped_publisher')
    pub = node.create_publisher(JointState, '/bench/stamped', sensor_qos())
    msg = JointState()
    msg.name = ['slider_to_cart']
    msg.position = [0.0]
    msg.effort = [0.0]
    t0 = time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < seconds:
        k += 1
        due = t0 + k * 1e-3
        while time.perf_counter() < due:
            time.sleep(2e-4)
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
