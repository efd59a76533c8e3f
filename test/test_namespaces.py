"""Two namespaced rigs (sim + controller in /r1 and /r2) side by side, without crosstalk.

Each node is started as ``ros2 run`` starts it, with ``-r __ns:=/rN`` (what a launch
``namespace`` does). The topic names are relative (model.names), so each rig's joint
states, effort commands and status live under its namespace; every publisher and
subscriber of a rig's topics belongs to that rig, nothing is left on the root names, and
each rig's own parameters (a different x0 in /r2) reach its own simulator. The params file
is the shipped config/cartpole_sim.yaml as it is: its ``/**/node`` keys reach nodes in any
namespace, so each node starts with the file's values (not its defaults), and its relative
recorder topics make a recorder in /r1 record /r1's topics. Run inside scripts/netns.
"""

from __future__ import annotations

from pathlib import Path
import tempfile

import pytest
from rosproc import CONFIG, nodes, spin_until

rclpy = pytest.importorskip('rclpy')
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from fdtsmc_ros.bag.reader import BagReader  # noqa: E402
from fdtsmc_ros.model.names import (  # noqa: E402
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    STATUS_TOPIC,
    absolute,
)
from fdtsmc_ros.nodes.common import sensor_qos  # noqa: E402
from fdtsmc_ros.nodes.recorder_node import NODE_NAME as RECORDER_NODE  # noqa: E402
from fdtsmc_ros.params import files  # noqa: E402

pytestmark = pytest.mark.ros

RIGS = ('/r1', '/r2')
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's name for an endpoint whose node is not known yet
X0_R2 = 0.25
SHIPPED = CONFIG / 'cartpole_sim.yaml'  # as shipped: /**/ keys, relative recorder topics


def test_absolute_names() -> None:
    assert absolute(JOINT_STATES_TOPIC) == '/joint_states'
    assert absolute(EFFORT_TOPIC, '/r1') == '/r1/effort_controller/commands'
    assert absolute('/diagnostics', '/r1') == '/diagnostics'
    with pytest.raises(ValueError):
        absolute('~/arm')
    with pytest.raises(ValueError):
        absolute('joint_states', 'r1')


def test_two_namespaced_rigs_run_side_by_side_without_crosstalk() -> None:
    params = str(SHIPPED)
    bag = Path(tempfile.mkdtemp(prefix='ns-')) / 'r1_bag'
    specs = []
    for ns in RIGS:
        extra = ['-p', f'x0:=[{X0_R2}, 0.0, 0.0, 0.0]'] if ns == '/r2' else []
        base = ['--params-file', params, '-r', f'__ns:={ns}']
        specs += [('sim_node', [*base, *extra]), ('controller_node', base)]
    # one recorder, in /r1: it must record /r1's topics only
    specs.append(
        ('recorder_node', ['--params-file', params, '-r', '__ns:=/r1', '-p', f'output:={bag}'])
    )
    file_gamma1 = files.section(SHIPPED, '/r1/fdtsmc_controller')['gamma1']
    file_topics = files.section(SHIPPED, '/r1/mcap_recorder')['topics']
    assert file_gamma1 != 1.0 and not any(t.startswith('/') for t in file_topics)
    rclpy.init()
    try:
        probe = rclpy.create_node('namespace_probe')
        status = {ns: 0 for ns in RIGS}
        for ns in RIGS:
            probe.create_subscription(
                Float64MultiArray,
                absolute(STATUS_TOPIC, ns),
                lambda m, ns=ns: status.__setitem__(ns, status[ns] + 1),
                sensor_qos(50),
            )
        with nodes(*specs) as procs:

            def named(ns: str) -> bool:
                # An endpoint is discovered before its node's name arrives (rmw's
                # ros_discovery_info): until then it reads _NODE_NAME_UNKNOWN_ (seen in CI).
                ends = []
                for topic in (JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC):
                    ends += probe.get_publishers_info_by_topic(absolute(topic, ns))
                    ends += probe.get_subscriptions_info_by_topic(absolute(topic, ns))
                return all(e.node_name != UNKNOWN_NODE for e in ends)

            def recording() -> bool:
                # The recorder subscribes once it has discovered a topic's publisher, and
                # DDS discovers pairwise: a sim the probe sees may not be known to the
                # recorder for up to an announcement period (CI: the recorder ran 2.7 s
                # without seeing the sim, and the bag had no /r1/joint_states).
                return all(
                    any(
                        (e.node_namespace, e.node_name) == ('/r1', RECORDER_NODE)
                        for e in probe.get_subscriptions_info_by_topic(absolute(t, '/r1'))
                    )
                    for t in (JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC)
                )

            def ready() -> bool:
                return recording() and all(
                    probe.count_publishers(absolute(JOINT_STATES_TOPIC, ns)) == 1
                    and probe.count_publishers(absolute(EFFORT_TOPIC, ns)) == 1
                    and status[ns] > 20
                    and named(ns)
                    for ns in RIGS
                )

            assert spin_until(probe, ready, 60.0), [p.tail() for p in procs]
            for ns in RIGS:
                for topic in (JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC):
                    name = absolute(topic, ns)
                    ends = probe.get_publishers_info_by_topic(name)
                    ends += probe.get_subscriptions_info_by_topic(name)
                    owners = {
                        (e.node_namespace, e.node_name)
                        for e in ends
                        if e.node_name != 'namespace_probe'
                    }
                    assert owners and {o[0] for o in owners} == {ns}, (name, owners)
                effort = probe.get_publishers_info_by_topic(absolute(EFFORT_TOPIC, ns))
                assert [(e.node_namespace, e.node_name) for e in effort] == [
                    (ns, 'fdtsmc_controller')
                ]
            for topic in (JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC):
                root = absolute(topic)
                assert probe.count_publishers(root) == 0, root
                assert probe.count_subscribers(root) == 0, root
            # each rig's parameters reached its own simulator
            x0 = {}
            for ns in RIGS:
                client = AsyncParameterClient(probe, f'{ns}/cartpole_sim')
                assert client.wait_for_services(timeout_sec=20.0)
                future = client.get_parameters(['x0'])
                assert spin_until(probe, future.done, 10.0)
                x0[ns] = list(future.result().values[0].double_array_value)
            assert x0['/r2'][0] == X0_R2
            assert x0['/r1'][0] == pytest.approx(-0.5235987755982988)
            # the file's values, not the defaults (gamma1 1.0, the recorder's 5 topics)
            for ns in RIGS:
                assert _get(probe, f'{ns}/fdtsmc_controller', 'gamma1').double_value == (
                    pytest.approx(file_gamma1)
                )
            recorded = _get(probe, '/r1/mcap_recorder', 'topics').string_array_value
            assert list(recorded) == file_topics
            # both loops keep running: status still arrives from each controller
            before = dict(status)
            assert spin_until(probe, lambda: all(status[ns] > before[ns] + 20 for ns in RIGS), 20.0)
            assert all(p.alive() for p in procs), [p.tail() for p in procs]
        probe.destroy_node()
    finally:
        rclpy.shutdown()
    # the /r1 recorder's bag: /r1's loop topics, with messages, and nothing from /r2 or /
    with BagReader(bag) as reader:
        counts = {name: t.message_count for name, t in reader.topics.items()}
    for topic in (JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC):
        assert counts.get(absolute(topic, '/r1'), 0) > 20, counts
    assert all(name.startswith('/r1/') for name in counts), counts


def _get(probe, node: str, name: str):
    """One parameter's value (rcl_interfaces ParameterValue) of a running node."""
    client = AsyncParameterClient(probe, node)
    assert client.wait_for_services(timeout_sec=20.0), node
    future = client.get_parameters([name])
    assert spin_until(probe, future.done, 10.0), node
    return future.result().values[0]
