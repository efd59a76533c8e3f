"""The service clients of ``fdtsmc hil`` and ``fdtsmc excite`` call their own namespace's rig.

A stand-in rig in another process serves the bridge's ``~/arm`` and ``~/disarm`` and the
controller's ``~/swing_up_start`` twice over: nodes ``can_bridge`` and ``fdtsmc_controller``
in the root namespace and again in ``/r1``. Each answer names the service that gave it, and
the process logs every call. A HilClient or ExciteNode started with ``-r __ns:=/r1`` must
resolve its clients to ``/r1/...``, be answered by the ``/r1`` nodes and never call the
root ones; started without, it calls the root ones as it always did. Real rclpy nodes over
real DDS; run inside scripts/netns.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from fdtsmc_ros.ident.excitation import Excitation, ExcitationDesign  # noqa: E402
from fdtsmc_ros.model.names import (  # noqa: E402
    BRIDGE_NODE,
    CONTROLLER_NODE,
    EFFORT_TOPIC,
    absolute,
    service,
)

pytestmark = pytest.mark.ros

NS = '/r1'
R1 = ['-r', f'__ns:={NS}']
BRIDGE_SERVICES = ('arm', 'disarm')
# (node, service) of every client HilClient holds, by its key there
HIL_SERVICES = {k: (BRIDGE_NODE, k) for k in BRIDGE_SERVICES} | {
    'swing_up_start': (CONTROLLER_NODE, 'swing_up_start')
}

# The stand-in rig: both namespaces' nodes in one process, each answer names its service.
RIG = f"""
import sys
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from std_srvs.srv import Trigger

rclpy.init()
executor = SingleThreadedExecutor()
keep = []
for ns in ('/', {NS!r}):
    for node_name, names in (
        ({BRIDGE_NODE!r}, {BRIDGE_SERVICES!r}),
        ({CONTROLLER_NODE!r}, ('swing_up_start',)),
    ):
        node = rclpy.create_node(node_name, namespace=ns)
        for name in names:
            full = node.resolve_service_name('~/' + name)

            def answer(request, response, full=full):
                print('called', full, flush=True)
                response.success = True
                response.message = full
                return response

            keep.append(node.create_service(Trigger, '~/' + name, answer))
        executor.add_node(node)
print('serving', flush=True)
try:
    executor.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


class Rig:
    """The stand-in rig's process and its log (``called /r1/can_bridge/arm`` per call)."""

    def __init__(self) -> None:
        self.log = Path(tempfile.mkdtemp(prefix='srv-ns-')) / 'rig.log'
        self._out = self.log.open('w')
        self.proc = subprocess.Popen(
            [sys.executable, '-c', RIG], stdout=self._out, stderr=subprocess.STDOUT
        )
        end = time.monotonic() + 30.0
        while 'serving' not in self.text():
            assert self.proc.poll() is None and time.monotonic() < end, self.text()
            time.sleep(0.05)

    def text(self) -> str:
        return self.log.read_text()

    def called(self) -> set[str]:
        return {ln.split()[1] for ln in self.text().splitlines() if ln.startswith('called ')}

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._out.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.stop()
    assert r.proc.returncode == 0, r.text()


def _hil_calls(rig: Rig, ros_args: list[str], ns: str) -> None:
    """A HilClient with ``ros_args`` resolves, reaches and is answered by ``ns``'s nodes."""
    from fdtsmc_ros.nodes.hil_client import HilClient

    client = HilClient(ros_args=ros_args)
    try:
        want = {k: absolute(service(*ns_srv), ns) for k, ns_srv in HIL_SERVICES.items()}
        assert {k: c.service_name for k, c in client.clients.items()} == want
        end = time.monotonic() + 30.0
        while not all(c.service_is_ready() for c in client.clients.values()):
            assert time.monotonic() < end, f'services not seen: {rig.text()}'
            client.spin(0.05)
        for k, full in want.items():
            assert client.call(k, 10.0, resend_after=2.0) == (True, full), rig.text()
    finally:
        client.close()
    assert rig.called() == set(want.values()), rig.text()


def test_a_hil_client_in_r1_calls_r1s_bridge_and_controller_never_the_roots(rig: Rig) -> None:
    _hil_calls(rig, R1, NS)
    assert not any(c.startswith(f'/{BRIDGE_NODE}/') for c in rig.called())
    assert not any(c.startswith(f'/{CONTROLLER_NODE}/') for c in rig.called())


def test_a_hil_client_in_the_root_namespace_calls_the_root_ones(rig: Rig) -> None:
    _hil_calls(rig, [], '/')  # rclpy reads the command line: pytest's, no --ros-args
    assert not any(c.startswith(f'{NS}/') for c in rig.called())


def test_an_excite_node_in_r1_calls_r1s_bridge_never_the_roots(rig: Rig) -> None:
    from fdtsmc_ros.nodes.excite_node import ExciteNode

    sigint = signal.getsignal(signal.SIGINT)  # ExciteNode installs its own
    node = ExciteNode(Excitation(ExcitationDesign(duration=10.0)), 100.0, rig=True, ros_args=R1)
    try:
        want = {k: absolute(service(BRIDGE_NODE, k), NS) for k in BRIDGE_SERVICES}
        assert {k: c.service_name for k, c in node.clients.items()} == want
        assert node.effort_pub.topic_name == absolute(EFFORT_TOPIC, NS)
        node.wait_for(
            lambda: all(c.service_is_ready() for c in node.clients.values()),
            30.0,
            f'the /r1 bridge services ({rig.text()})',
        )
        # As excite does before it arms: zero effort streams while the graph settles.
        node.stream_zero(1.0)
        for k, full in want.items():
            assert node.call(k, 10.0) == (True, full), rig.text()
    finally:
        node.close()
        signal.signal(signal.SIGINT, sigint)
    assert rig.called() == set(want.values()), rig.text()
