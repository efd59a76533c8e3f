"""Load for the soak and the tests: a foreign JointState flood and a parameter storm.

Why real processes: the faults of issue 21 came from other nodes on the same graph (a
robot arm's joint states at 5-30 kHz, a GUI slider's 200 set_parameters a second); an
in-process imitation would share the controller's GIL and measure something else.

``python -m fdtsmc_ros.nodes.load_sources flood SECONDS`` publishes JointState for
``arm_joint``/``gripper_joint`` as fast as it can; ``storm SECONDS [--rate RATE]`` sets the
controller's ``u_max`` back and forth RATE times a second. Each ends after SECONDS or on
SIGINT/SIGTERM and prints one line with its counts (``flood sent N`` / ``storm sent N,
answered M, refused K``).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from fdtsmc_ros.model.names import CONTROLLER_NODE, JOINT_STATES_TOPIC
from fdtsmc_ros.nodes.common import sensor_qos

FOREIGN_JOINTS = ['arm_joint', 'gripper_joint']
CONTROLLER = CONTROLLER_NODE  # relative: a storm in namespace /r1 sets /r1's controller
STORM_VALUES = (10.0, 9.5)  # u_max back and forth: both inside the rig's rules


def flood(
    node: Node, seconds: float, stop: threading.Event, topic: str = JOINT_STATES_TOPIC
) -> int:
    """JointState for other joints, unthrottled, for ``seconds``; returns the count sent."""
    pub = node.create_publisher(JointState, topic, sensor_qos())
    msg = JointState(name=FOREIGN_JOINTS, position=[0.0, 0.0])
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end and not stop.is_set():
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.position[0] = float(n)
        pub.publish(msg)
        n += 1
    return n


def storm(
    node: Node,
    seconds: float,
    stop: threading.Event,
    rate: float = 200.0,
    controller: str = CONTROLLER,
    values: tuple[float, float] = STORM_VALUES,
) -> tuple[int, int, int]:
    """``rate`` set_parameters calls a second (u_max), not waiting for each reply.

    Waits (within ``seconds``) for the controller's service first; returns (sent,
    answered, refused).
    """
    client = node.create_client(SetParameters, f'{controller.rstrip("/")}/set_parameters')
    end = time.monotonic() + seconds
    while not client.service_is_ready():
        if stop.is_set() or time.monotonic() > end:
            return 0, 0, 0
        rclpy.spin_once(node, timeout_sec=0.05)
    answered, refused = [0], [0]

    def done(future) -> None:  # type: ignore[no-untyped-def]
        answered[0] += 1
        result = future.result()
        if result is not None and not all(r.successful for r in result.results):
            refused[0] += 1

    period = 1.0 / rate
    n, due = 0, time.monotonic()
    while time.monotonic() < end and not stop.is_set():
        req = SetParameters.Request()
        req.parameters = [Parameter('u_max', value=values[n % 2]).to_parameter_msg()]
        client.call_async(req).add_done_callback(done)
        n += 1
        due += period
        while (left := due - time.monotonic()) > 0:
            rclpy.spin_once(node, timeout_sec=left)
    settle = time.monotonic() + 1.0  # the last replies
    while answered[0] < n and time.monotonic() < settle and not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)
    return n, answered[0], refused[0]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('kind', choices=('flood', 'storm'))
    p.add_argument('seconds', type=float, help='how long to load, s')
    p.add_argument('--rate', type=float, default=200.0, help='storm: calls a second (200)')
    p.add_argument(
        '--controller', default=CONTROLLER, help=f'storm: the node to set ({CONTROLLER})'
    )
    p.add_argument('--topic', default=JOINT_STATES_TOPIC, help='flood: the topic')


def run(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'foreign_{args.kind}')
    try:
        if args.kind == 'flood':
            print(f'flood sent {flood(node, args.seconds, stop, args.topic)}', flush=True)
        else:
            sent, answered, refused = storm(node, args.seconds, stop, args.rate, args.controller)
            print(f'storm sent {sent}, answered {answered}, refused {refused}', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog='python -m fdtsmc_ros.nodes.load_sources', description=__doc__.split('\n')[0]
    )
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
