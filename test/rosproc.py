"""Start package nodes as real processes for tests (``runs.procs``), and spin a probe node."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
import tempfile
import time
from typing import Any

from fdtsmc_ros.runs.procs import Child, start_node

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
SIM, CONTROLLER, RECORDER = 'sim_node', 'controller_node', 'recorder_node'
#: The controller on config/rig.yaml, its stale watchdog at 25 periods (125 ms at 200 Hz):
#: for tests that publish the joint states themselves, from a loaded machine.
RIG_CONTROLLER = ['--params-file', str(CONFIG / 'rig.yaml'), '-p', 'stale_periods:=25']


def NodeProcess(  # noqa: N802 - reads as a class
    executable: str, ros_args: list[str], preexec: Callable[[], None] | None = None
) -> Child:
    """One node process, logging to a fresh temporary directory."""
    log_dir = Path(tempfile.mkdtemp(prefix=executable + '-'))
    return start_node(executable, ros_args, log_dir, preexec=preexec)


def refusal(executable: str, ros_args: list[str]) -> str:
    """The output of a node that refuses ``ros_args`` at start: it must exit 2 within 20 s."""
    p = NodeProcess(executable, ros_args)
    assert p.proc.wait(20) == 2, p.output()
    return p.output()


@contextmanager
def nodes(*specs: tuple[str, list[str]], preexec: Callable[[], None] | None = None):
    """Run several nodes; stop them all (SIGINT) on exit, in reverse order.

    ``preexec`` runs in each child before exec (``runs.procs.raise_priority``: real-time
    from the start, as ``fdtsmc demo`` starts the loop's nodes).
    """
    procs = [NodeProcess(e, a, preexec) for e, a in specs]
    try:
        yield procs
    finally:
        for p in reversed(procs):
            p.stop()


def spin_until(node, predicate, timeout: float) -> bool:
    """Spin an rclpy node until predicate() is true or timeout seconds pass."""
    import rclpy

    end = time.monotonic() + timeout
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return False
        rclpy.spin_once(node, timeout_sec=min(0.02, left))
        if predicate():
            return True


def spin_for(node, seconds: float) -> None:
    spin_until(node, lambda: False, seconds)


def collect(
    node, msg_type, topic: str, depth: int = 100, take: Callable[[Any], Any] | None = None
) -> list:
    """Every message on ``topic`` from now on, as ``take`` reads it (``list(m.data)``).

    A sensor-QoS subscription of ``depth`` on the probe ``node``; the list fills as it spins.
    """
    from fdtsmc_ros.nodes.common import sensor_qos

    got: list = []
    read = take or (lambda m: list(m.data))
    node.create_subscription(msg_type, topic, lambda m: got.append(read(m)), sensor_qos(depth))
    return got


def collect_status(node, depth: int = 100) -> list[list[float]]:
    """The controller's status rows (``model.joints.STATUS_FIELDS``) from now on."""
    from std_msgs.msg import Float64MultiArray

    return collect(node, Float64MultiArray, '/fdtsmc_controller/status', depth)


def ask(node, send, timeout: float = 20.0, resend_after: float = 4.0, wait=None):
    """The result of a service call; ``send()`` makes the (idempotent) call, returns its future.

    Fast DDS can drop a reply while the client's reply reader is still being matched, just
    after the service shows ready (the server logs "failed to send response"): a call that is
    not answered within ``resend_after`` s is asked again. ``wait(predicate, seconds)`` spins
    (default: spin ``node``), so a caller that must keep publishing meanwhile can say how.
    """
    wait = wait or (lambda predicate, seconds: spin_until(node, predicate, seconds))
    end = time.monotonic() + timeout
    while True:
        future = send()
        left = end - time.monotonic()
        if wait(future.done, min(resend_after, max(left, 0.0))):
            return future.result()
        if time.monotonic() >= end:
            raise AssertionError(f'service did not answer within {timeout:g} s')


def service_graph(node: Any, service: str) -> str:
    """What ``node``'s graph holds for ``service``, for a failed wait_for_service.

    rmw_fastrtps calls a server available only when the request readers and the reply
    writers on the two hidden topics are equal in number: a half-removed server elsewhere
    keeps every client waiting.
    """
    name = node.resolve_service_name(service)
    lines = [f'{name}: nodes {sorted(n for n, _ in node.get_node_names_and_namespaces())}']
    for topic in (f'rq{name}Request', f'rr{name}Reply'):
        pubs = node.get_publishers_info_by_topic(topic, no_mangle=True)
        subs = node.get_subscriptions_info_by_topic(topic, no_mangle=True)
        writers, readers = [p.node_name for p in pubs], [s.node_name for s in subs]
        lines.append(f'  {topic}: writers {writers}, readers {readers}')
    return '\n'.join(lines)
