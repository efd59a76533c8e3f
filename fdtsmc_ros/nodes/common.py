"""What every node here shares: QoS, parameter declaration, and a main() that fails clearly."""
from __future__ import annotations

from collections.abc import Callable
import signal
import sys
import threading
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

EFFORT_TOPIC = '/effort_controller/commands'
JOINT_STATES_TOPIC = '/joint_states'
STATUS_TOPIC = '/fdtsmc_controller/status'
DIAGNOSTICS_TOPIC = '/diagnostics'


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort subscriptions match both reliable and best-effort publishers."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Effort commands: RELIABLE, as a ros2_control JointGroupEffortController subscribes."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def declare(node: Node, name: str, default: Any, description: str,
            low: float | None = None, high: float | None = None,
            read_only: bool = False) -> Any:
    """Declare one parameter with a descriptor (and a fixed range where the rule is fixed)."""
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                            to_value=float(high), step=0.0)]
    return node.declare_parameter(name, default, desc).value


def refuse(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)


def run(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """rclpy.init, build the node, spin until SIGINT/SIGTERM, then the node's ``close()``.

    rclpy's own signal handlers are off: they would invalidate the context before
    ``close()`` could publish its last zero command. A bad params file or a refused
    parameter ends the process with one clear line and exit code 2, not a traceback.
    """
    argv = sys.argv if args is None else args
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl raises RCLError for an unparsable params file
        print(f'error: could not start ROS 2: {exc}', file=sys.stderr)
        return 2
    node = None
    code = 0
    executor = SingleThreadedExecutor()
    try:
        node = make_node()
        executor.add_node(node)

        def stopped() -> bool:
            failed = getattr(node, 'failed', None)
            if failed:
                print(f'error: {failed}', file=sys.stderr)
                return True
            return stop.is_set() or not rclpy.ok()
        loop = getattr(node, 'loop', None)
        if hasattr(loop, 'run_here'):
            # The node's fixed-rate loop drives this thread; callbacks run between ticks.
            loop.run_here(lambda t: executor.spin_once(timeout_sec=t), stopped)
        else:
            while not stopped():
                executor.spin_once(timeout_sec=0.05)
        if getattr(node, 'failed', None):
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except Exception as exc:  # noqa: BLE001 - any crash still ends in close() (zero effort)
        print(f'error: {type(exc).__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            executor.remove_node(node)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


class StartupError(RuntimeError):
    """A configuration the node refuses to start with; the message says which and why."""


def wants_help(argv: list[str]) -> bool:
    """``-h``/``--help`` before any ``--ros-args``."""
    head = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return any(a in ('-h', '--help') for a in head)


def param_help(params) -> dict[str, str]:
    """Help lines from a table of core.config.Param-like entries."""
    return {p.name: f'{p.description} [default {p.default!r}]' for p in params}


def node_main(executable: str, node_name: str, doc: str, help_lines: dict[str, str],
              start: Callable[[list[str]], int], args: list[str] | None = None) -> int:
    """A node's console script: ``--help`` lists its parameters, else ``start(argv)``."""
    argv = sys.argv if args is None else args
    if wants_help(argv):
        print_help(executable, node_name, doc, help_lines)
        return 0
    return start(argv)


def print_help(name: str, node_name: str, doc: str, params: dict[str, str]) -> None:
    print(f'usage: {name} [--ros-args [--params-file FILE] [-p NAME:=VALUE] [-r FROM:=TO]]\n')
    print(doc.strip() + '\n')
    print(f'node name: {node_name}\nparameters:')
    for key, text in params.items():
        print(f'  {key:22s} {text}')
