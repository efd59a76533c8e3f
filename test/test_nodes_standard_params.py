"""Standard ROS 2 parameter behaviour on every node, through the real parameter services.

Launch starts each node with ``--ros-args -r __node:=NAME``; these tests pass the same
arguments. ``ros2 param set`` is AsyncParameterClient.set_parameters, ``ros2 param dump``
then ``load`` is list + get, then set of every value back.
"""

from __future__ import annotations

from pathlib import Path
import time

import pytest
from rcl_interfaces.msg import ParameterValue
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rosproc import (
    CONFIG,
    CONTROLLER,
    RIG_CONTROLLER,
    ROOT,
    SIM,
    NodeProcess,
    ask,
    refusal,
    spin_for,
    spin_until,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml

from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

pytestmark = pytest.mark.ros

SAMPLE = ROOT / 'bags' / 'cartpole_sim'
READ_ONLY = 'Trying to set a read-only parameter'


def call(node, send):
    """A parameter service's answer (asked again if a reply is lost, see rosproc.ask)."""
    return ask(node, send)


def node_args(kind: str, tmp: Path) -> tuple[str, str, list[str]]:
    """(executable, node name, ros args) of one node of each kind, as launch starts it."""
    return {
        'sim': (SIM, 'cartpole_sim', ['--params-file', str(CONFIG / 'cartpole_sim.yaml')]),
        'controller': (
            CONTROLLER,
            'fdtsmc_controller',
            ['--params-file', str(CONFIG / 'cartpole_sim.yaml')],
        ),
        'recorder': ('recorder_node', 'mcap_recorder', ['-p', f'output:={tmp / "bag"}']),
        'player': ('player_node', 'bag_player', ['-p', f'path:={SAMPLE}', '-p', 'loop:=true']),
        'bridge': (
            'can_bridge_node',
            'can_bridge',
            ['-p', 'interface:=virtual', '-p', f'channel:=std-params-{id(tmp)}'],
        ),
    }[kind]


def _python(value: ParameterValue):
    v = parameter_value_to_python(value)
    return list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist') else v


@pytest.mark.parametrize('kind', ['sim', 'controller', 'recorder', 'player', 'bridge'])
def test_dump_then_load_round_trip(ros_node, tmp_path, kind):
    """Every parameter read back and set again: writable ones accepted, use_sim_time too."""
    exe, name, args = node_args(kind, tmp_path)
    proc = NodeProcess(exe, ['-r', f'__node:={name}', *args])
    try:
        client = AsyncParameterClient(ros_node, name)
        assert spin_until(ros_node, client.services_are_ready, 20), proc.output()
        assert spin_until(
            ros_node, lambda: (name, '/') in ros_node.get_node_names_and_namespaces(), 10
        )
        spin_for(ros_node, 0.5)
        graph = ros_node.get_node_names_and_namespaces()
        assert graph.count((name, '/')) == 1, graph  # unique under launch's __node remap
        names = call(ros_node, lambda: client.list_parameters([], 0)).result.names
        assert 'use_sim_time' in names
        values = call(ros_node, lambda: client.get_parameters(names)).values
        if len(values) != len(names):  # rclpy answers nothing if one has no value
            unset = [
                n
                for n in names
                if not call(ros_node, lambda n=n: client.get_parameters([n])).values
            ]
            pytest.fail(
                f'{name}: get of every parameter (ros2 param dump) answers nothing: '
                f'declared without a value: {unset}'
            )
        dumped = [Parameter(n, value=_python(v)) for n, v in zip(names, values)]
        descs = call(ros_node, lambda: client.describe_parameters(names)).descriptors
        assert len(descs) == len(names)
        results = call(ros_node, lambda: client.set_parameters(dumped)).results
        for param, desc, res in zip(dumped, descs, results):
            if desc.read_only:  # rclpy refuses any set of a read-only one, as ros2 param
                assert not res.successful and READ_ONLY in res.reason  # load reports it
            else:
                assert res.successful, (param.name, res.reason)
        writable = [p.name for p, d in zip(dumped, descs) if not d.read_only]
        assert 'use_sim_time' in writable
        again = call(ros_node, lambda: client.get_parameters(names)).values
        assert [_python(v) for v in again] == [_python(v) for v in values]
        assert proc.alive(), proc.output()
    finally:
        code = proc.stop()
    assert code == 0, proc.output()
    # ros2 param dump > f, then ros2 run ... --params-file f: every dumped name is accepted.
    dumped_values = {p.name: p.value for p in dumped}
    if kind == 'recorder':
        dumped_values['output'] = str(tmp_path / 'bag2')
    dump = tmp_path / 'dump.yaml'
    dump.write_text(yaml.safe_dump({f'/{name}': {'ros__parameters': dumped_values}}))
    again_proc = NodeProcess(exe, ['-r', f'__node:={name}', '--params-file', str(dump)])
    try:
        client = AsyncParameterClient(ros_node, name)
        assert spin_until(ros_node, client.services_are_ready, 20), again_proc.output()
    finally:
        code = again_proc.stop()
    assert code == 0, again_proc.output()


def test_controller_refuses_sim_time_with_the_reason(ros_node):
    proc = NodeProcess(CONTROLLER, ['-r', '__node:=fdtsmc_controller', *RIG_CONTROLLER])
    try:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, client.services_are_ready, 20), proc.output()
        res = call(ros_node, lambda: client.set_parameters([Parameter('use_sim_time', value=True)]))
        assert not res.results[0].successful
        assert 'steady clock' in res.results[0].reason
        res = call(
            ros_node, lambda: client.set_parameters([Parameter('use_sim_time', value=False)])
        )
        assert res.results[0].successful
    finally:
        proc.stop()
    out = refusal(CONTROLLER, ['-p', 'use_sim_time:=true'])
    assert 'use_sim_time true is refused' in out


@pytest.mark.parametrize(
    'remap', [['-r', '__node:=fdtsmc_controller'], ['-r', '__node:=ctl_b', '-r', '__ns:=/rig2']]
)
def test_remapped_controller_is_one_node_and_live_tuning_reaches_the_loop(ros_node, remap):
    """Launch's ``__node`` remap (and ``__ns``): one node, its input visible, set takes effect."""
    name = remap[1].split(':=')[1]
    ns = remap[3].split(':=')[1] if len(remap) > 2 else '/'
    full = ns.rstrip('/') + '/' + name
    # The nodes' topic names are relative: under a namespace they are the namespace's.
    joint_states = ns.rstrip('/') + '/joint_states'
    efforts: list[float] = []
    ros_node.create_subscription(
        Float64MultiArray,
        ns.rstrip('/') + '/effort_controller/commands',
        lambda m: efforts.append(m.data[0]),
        reliable_qos(100),
    )
    pub = ros_node.create_publisher(JointState, joint_states, sensor_qos())
    msg = JointState()
    msg.name = ['slider_to_cart', 'cart_to_pole']
    args = [*remap, *RIG_CONTROLLER]
    if name != 'fdtsmc_controller':  # the file's section is keyed by the launch name
        args = [
            *remap,
            '-p',
            'stale_periods:=25',
            '-p',
            'engage_angle:=0.1',
            '-p',
            'disengage_angle:=0.5',
        ]
    proc = NodeProcess(CONTROLLER, args)

    def hold(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg.header.stamp = ros_node.get_clock().now().to_msg()
            msg.position = [0.0, 0.05]
            pub.publish(msg)
            spin_for(ros_node, 0.004)

    try:
        client = AsyncParameterClient(ros_node, full)
        assert spin_until(ros_node, client.services_are_ready, 20), proc.output()
        assert spin_until(
            ros_node, lambda: (name, ns) in ros_node.get_node_names_and_namespaces(), 10
        )
        spin_for(ros_node, 0.5)  # a second node of that name would be discovered by now
        graph = ros_node.get_node_names_and_namespaces()
        same = [(n, s) for n, s in graph if n == name]
        assert same == [(name, ns)], graph  # exactly one, no hidden helper
        assert not [n for n, _ in graph if 'sensor' in n], graph
        assert spin_until(
            ros_node, lambda: ros_node.get_subscriptions_info_by_topic(joint_states), 10
        )
        subs = dict(ros_node.get_subscriber_names_and_types_by_node(name, ns))
        assert subs.get(joint_states) == ['sensor_msgs/msg/JointState']  # ros2 node info
        infos = ros_node.get_subscriptions_info_by_topic(joint_states)  # topic info -v
        assert [(i.node_name, i.node_namespace) for i in infos] == [(name, ns)]
        hold(1.0)
        assert max(abs(u) for u in efforts[-50:]) > 0.3, proc.output()  # engaged and acting
        res = call(ros_node, lambda: client.set_parameters([Parameter('u_max', value=0.2)]))
        assert res.results[0].successful, res.results[0].reason
        got = call(ros_node, lambda: client.get_parameters(['u_max'])).values[0].double_value
        assert got == 0.2
        n = len(efforts)
        hold(1.0)
        after = efforts[n + 10 :]
        assert len(after) > 50 and max(abs(u) for u in after) <= 0.2 + 1e-12
        assert max(abs(u) for u in after) > 0.1
    finally:
        proc.stop()
    assert 'parameter u_max set to 0.2' in proc.output()


CASES = {
    'sim': (SIM, [], 'physics_rate_hz', 'physics_rate_hzz', 'abc', 0.0, 'in [10, 20000]'),
    'controller': (CONTROLLER, [], 'rate_hz', 'lamda1', 'abc', 0, 'in [1, 5000]'),
    'recorder': (
        'recorder_node',
        ['-p', 'output:=/nonexistent/x'],
        'queue_depth',
        'queue_dept',
        'abc',
        None,
        None,
    ),
    'player': ('player_node', ['-p', f'path:={SAMPLE}'], 'rate', 'rat', 'abc', None, None),
    'bridge': (
        'can_bridge_node',
        ['-p', 'interface:=virtual'],
        'rate_hz',
        'rate_hzz',
        'abc',
        0.5,
        'in [',
    ),
}


@pytest.mark.parametrize('kind', sorted(CASES))
def test_unknown_type_and_range_errors_exit_2_with_one_line(kind):
    exe, base, good, typo, wrong_type, out_of_range, rule = CASES[kind]
    out = refusal(exe, [*base, '-p', f'{typo}:=1.0'])
    err = [ln for ln in out.splitlines() if ln.startswith('error:')]
    assert len(err) == 1 and f"unknown parameter '{typo}'" in err[0], out
    close = 'lambda1' if typo == 'lamda1' else good
    assert f"did you mean '{close}'?" in err[0], err
    if kind == 'bridge':  # refused before the node is built: the bus was never opened
        assert 'Hz, nodes motor' not in out and 'IDLE sent' not in out
    out = refusal(exe, [*base, '-p', f'{good}:={wrong_type}'])
    assert f'bad parameter: {good} must be ' in out, out
    assert 'Trying to set' not in out and 'Traceback' not in out
    if out_of_range is not None:
        out = refusal(exe, [*base, '-p', f'{good}:={out_of_range}'])
        assert f'bad parameter: {good} must be {rule}' in out, out


def test_unknown_name_in_a_params_file_is_refused(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('fdtsmc_controller:\n  ros__parameters:\n    lamda1: 4.0\n')
    out = refusal(CONTROLLER, ['--params-file', str(f)])
    assert "unknown parameter 'lamda1' (did you mean 'lambda1'?)" in out


def test_wildcard_sections_are_shared_named_sections_are_the_nodes_own(ros_node, tmp_path):
    """One file for a launch of several nodes: '/**' names another node has are not typos."""
    f = tmp_path / 'launch.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    use_sim_time: false\n    lambda1: 2.5\n'
        '    physics_rate_hz: 2000.0\n'
        'fdtsmc_controller:\n  ros__parameters:\n    rate_hz: 250.0\n'
    )
    p = NodeProcess(CONTROLLER, ['--params-file', str(f)])
    try:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, client.services_are_ready, 20), p.output()
        got = call(ros_node, lambda: client.get_parameters(['lambda1', 'rate_hz'])).values
        assert [v.double_value for v in got] == [2.5, 250.0]  # rcl applied both sections
    finally:
        assert p.stop() == 0, p.output()
    assert f"physics_rate_hz from the '/**' section of {f}" in p.output()
    # The same misspelling in the section naming the node is the node's own: refused.
    f.write_text(
        '/**:\n  ros__parameters:\n    physics_rate_hz: 2000.0\n'
        '/fdtsmc_controller:\n  ros__parameters:\n    lamda1: 2.5\n'
    )
    out = refusal(CONTROLLER, ['--params-file', str(f)])
    assert "unknown parameter 'lamda1' (did you mean 'lambda1'?)" in out
    # Under a namespace and a remapped name, '/**/ctl' names the node: its own section.
    f.write_text(
        '/**/ctl:\n  ros__parameters:\n    lamda1: 2.5\n'
        '/other/fdtsmc_controller:\n  ros__parameters:\n    typo: 1.0\n'
    )
    out = refusal(CONTROLLER, ['--params-file', str(f), '-r', '__ns:=/rig', '-r', '__node:=ctl'])
    assert "ctl: unknown parameter 'lamda1'" in out  # not 'typo': not for it


def test_whole_number_for_a_double_is_taken(ros_node):
    p = NodeProcess(CONTROLLER, ['-p', 'rate_hz:=250'])
    try:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, client.services_are_ready, 20), p.output()
        v = call(ros_node, lambda: client.get_parameters(['rate_hz'])).values[0]
        assert v.double_value == 250.0
    finally:
        assert p.stop() == 0, p.output()
