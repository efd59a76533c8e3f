"""The controller's parameters through the real parameter services, as ``ros2 param`` uses them."""

from __future__ import annotations

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosproc import (
    CONFIG,
    CONTROLLER,
    SIM,
    NodeProcess,
    ask,
    collect_status,
    nodes,
    refusal,
    spin_for,
    spin_until,
)

from fdtsmc_ros.control.config import CONTROLLER_PARAMS
from fdtsmc_ros.control.gains import LAWS
from fdtsmc_ros.model.joints import STATUS_FIELDS

pytestmark = pytest.mark.ros

PARAMS = ['--params-file', str(CONFIG / 'cartpole_sim.yaml')]
U = STATUS_FIELDS.index('u')


def call(node, send):
    """A parameter service's answer (asked again if a reply is lost, see rosproc.ask)."""
    return ask(node, send)


@pytest.fixture
def controller(ros_node):
    with nodes((CONTROLLER, PARAMS)) as procs:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, lambda: client.services_are_ready(), 20), procs[0].output()
        yield ros_node, client, procs[0]


def get(node, client, name):
    return call(node, lambda: client.get_parameters([name])).values[0]


def test_set_get_describe_and_refuse(controller):
    node, client, proc = controller
    ok = call(node, lambda: client.set_parameters([Parameter('lambda1', value=4.0)])).results[0]
    assert ok.successful
    assert get(node, client, 'lambda1').double_value == 4.0
    bad = call(node, lambda: client.set_parameters([Parameter('lambda1', value=-1.0)])).results[0]
    assert not bad.successful
    assert bad.reason == 'lambda1 must be > 0 (got -1.0)'
    assert get(node, client, 'lambda1').double_value == 4.0
    bad = call(node, lambda: client.set_parameters([Parameter('rho', value=1.5)])).results[0]
    assert not bad.successful and 'rho' in bad.reason
    bad = call(node, lambda: client.set_parameters([Parameter('law', value='PID')])).results[0]
    assert not bad.successful and 'law must be one of FDTSMC12' in bad.reason
    bad = call(node, lambda: client.set_parameters([Parameter('timer', value='rclpy')])).results[0]
    assert not bad.successful
    assert bad.reason == 'timer is read at start; restart the node to change it'
    desc = call(node, lambda: client.describe_parameters(['lambda1', 'rate_hz'])).descriptors
    assert desc[0].description == next(
        p.description for p in CONTROLLER_PARAMS if p.name == 'lambda1'
    )
    assert desc[0].type == ParameterType.PARAMETER_DOUBLE
    assert desc[1].floating_point_range[0].to_value == 5000.0
    listed = call(node, lambda: client.list_parameters([], 1)).result.names
    for name in (
        'law',
        'lambda1',
        'lambda4',
        'gamma4',
        'k1',
        'k2',
        'K',
        'rho',
        'phi1',
        'phi_z',
        'u_max',
        'rate_hz',
        'estimator',
        'm_c',
        'pole_cpr',
    ):
        assert name in listed
    proc.stop()
    log = proc.output()
    assert 'parameter lambda1 set to 4.0' in log
    assert 'refused parameter change: lambda1 must be > 0' in log


def test_atomic_set_with_one_bad_value_changes_nothing(controller):
    node, client, _ = controller
    before = [get(node, client, n).double_value for n in ('lambda1', 'gamma2')]
    res = call(
        node,
        lambda: client.set_parameters_atomically(
            [Parameter('lambda1', value=3.0), Parameter('gamma2', value=2.5)]
        ),
    )
    assert not res.result.successful
    assert 'gamma2 must be in (1, 2]' in res.result.reason
    after = [get(node, client, n).double_value for n in ('lambda1', 'gamma2')]
    assert after == before
    res = call(
        node,
        lambda: client.set_parameters_atomically(
            [Parameter('lambda1', value=3.0), Parameter('gamma2', value=1.5)]
        ),
    )
    assert res.result.successful
    assert get(node, client, 'lambda1').double_value == 3.0


def test_gain_change_mid_run_changes_the_loop(ros_node):
    """Lowering u_max mid-run bounds the effort from the next steps on, while balancing."""
    status = collect_status(ros_node)
    with nodes((SIM, PARAMS), (CONTROLLER, PARAMS)) as procs:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, lambda: client.services_are_ready(), 20), procs[1].output()
        assert spin_until(ros_node, lambda: len(status) > 1000, 20), procs[1].output()
        before = np.abs([s[U] for s in status])
        assert before.max() > 8.0  # the first second, from -pi/6, pushes hard
        res = call(ros_node, lambda: client.set_parameters([Parameter('u_max', value=3.0)]))
        assert res.results[0].successful
        n = len(status)
        spin_for(ros_node, 3.0)
        after = np.abs([s[U] for s in status[n + 20 :]])
    assert after.size > 500
    assert after.max() <= 3.0 + 1e-12
    assert procs[1].returncode == 0


def test_bad_params_file_is_a_clear_error_at_start(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('fdtsmc_controller:\n  ros__parameters:\n    lambda1: -2.0\n')
    out = refusal(CONTROLLER, ['--params-file', str(bad)])
    assert 'bad parameter: lambda1 must be > 0 (got -2.0)' in out
    malformed = tmp_path / 'malformed.yaml'
    malformed.write_text('fdtsmc_controller:\n  ros__parameters:\n    lambda1: [1.0\n')
    out = refusal(CONTROLLER, ['--params-file', str(malformed)])
    assert 'error: could not start ROS 2' in out
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text('fdtsmc_controller:\n  ros__parameters:\n    disengage_angle: 0.1\n')
    out = refusal(CONTROLLER, ['--params-file', str(wrong)])
    assert 'disengage_angle must be >= engage_angle' in out


@pytest.mark.parametrize('name', ['cartpole_sim.yaml', 'tora_sim.yaml', 'rig.yaml'])
def test_shipped_params_files_start(ros_node, name):
    p = NodeProcess(CONTROLLER, ['--params-file', str(CONFIG / name)])
    try:
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, lambda: client.services_are_ready(), 20), p.output()
        law = call(ros_node, lambda: client.get_parameters(['law'])).values[0].string_value
        assert law in LAWS
    finally:
        assert p.stop() == 0, p.output()
