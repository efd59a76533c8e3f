"""The baseline: a plain rclpy ``create_timer`` loop doing the controller's publishing work.

Run as its own process next to the sim, like the controller node; prints its period
errors as one JSON line on SIGINT.
"""
from __future__ import annotations

import json
import signal
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos


def main() -> int:
    rate = float(sys.argv[1])
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_timer_loop')
    pub = node.create_publisher(Float64MultiArray, '/bench/timer_effort', reliable_qos())
    latest = [None]
    node.create_subscription(JointState, '/joint_states', lambda m: latest.__setitem__(0, m),
                             sensor_qos())
    ticks: list[float] = []
    msg = Float64MultiArray()

    def tick() -> None:
        ticks.append(time.perf_counter())
        msg.data = [0.0]
        pub.publish(msg)
    node.create_timer(1.0 / rate, tick)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    while not stop:
        ex.spin_once(timeout_sec=0.05)
    periods = np.diff(np.array(ticks[10:]))
    err = np.abs(periods - 1.0 / rate) * 1e6
    print(json.dumps({'n': int(err.size), 'p50': float(np.percentile(err, 50)),
                      'p99': float(np.percentile(err, 99)), 'max': float(err.max())}),
          flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
