"""Sim and controller as separate processes over real DDS: the pole is balanced."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosproc import CONFIG, CONTROLLER, SIM, collect, collect_status, nodes, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fdtsmc_ros.model.joints import STATUS_INDEX as F

pytestmark = pytest.mark.ros

PARAMS = ['--params-file', str(CONFIG / 'cartpole_sim.yaml')]


def _position(m: JointState) -> list[float]:
    return list(m.position)


def _stamped(m: JointState) -> list[float]:
    return [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, *m.position]


def test_closed_loop_balances_from_paper_x0(ros_node):
    truth = collect(ros_node, JointState, '/cartpole_sim/ground_truth', take=_stamped)
    sensed = collect(ros_node, JointState, '/joint_states', take=_position)
    status = collect_status(ros_node)
    with nodes((SIM, PARAMS), (CONTROLLER, PARAMS)) as procs:
        engaged = spin_until(ros_node, lambda: any(s[F['engaged']] == 1.0 for s in status), 20)
        assert engaged, procs[1].output()
        assert spin_until(ros_node, lambda: bool(truth), 10), procs[0].output()
        t0 = truth[-1][0]
        # 12 s of the plant by its stamps: a probe spinning at a loaded host's pace keeps
        # fewer than the 12000 samples sent (5719 of ~12500 seen at load 5), not fewer seconds.
        ran = spin_until(ros_node, lambda: truth[-1][0] > t0 + 12.0, 30)
        assert ran, procs[0].output()
    x = np.array(truth)[:, 1:]  # [cart, pole] as published
    tail = x[np.array(truth)[:, 0] > truth[-1][0] - 2.0]  # the last 2 s of 12 s
    assert len(tail) > 200, len(tail)  # of the ~2000 sent
    # Balanced: within 8 counts of upright with 500 count/rev sensing and the printed gains
    # (README "Realistic sensing" for how close each law and estimator gets).
    assert np.max(np.abs(tail[:, 1])) < 0.1, (tail[:, 1], procs[1].output()[-2000:])
    assert np.max(np.abs(tail[:, 0])) < 1.0
    # Started at the paper's x0, not somewhere convenient; engaged there.
    assert 'from x0 = [-0.5235987755982988, 0.0, 0.0, 0.0]' in procs[0].output()
    assert 'waiting -> engaged: pole at -0.52' in procs[1].output(), procs[1].output()
    u = np.array([s[F['u']] for s in status])
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= 40.0 + 1e-9
    assert np.max(np.abs(u)) > 1.0
    # Published pole angles are whole encoder counts.
    q = 2 * math.pi / 500
    pole = np.array([s[1] for s in sensed])
    np.testing.assert_allclose(pole / q, np.round(pole / q), atol=1e-9)
    assert procs[0].returncode == 0 and procs[1].returncode == 0


def test_sim_reset_service_restarts_from_x0(ros_node):
    """~/reset (std_srvs/Trigger) puts the plant back at x0, held until commands resume."""
    from std_srvs.srv import Trigger

    truth = collect(ros_node, JointState, '/cartpole_sim/ground_truth', take=_position)
    pub = ros_node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
    with nodes((SIM, PARAMS)) as procs:
        client = ros_node.create_client(Trigger, '/cartpole_sim/reset')
        assert client.wait_for_service(timeout_sec=20), procs[0].output()
        # A zero command releases the sim; the pole then falls from -pi/6.
        assert spin_until(ros_node, lambda: pub.get_subscription_count() > 0, 20)
        for _ in range(50):
            pub.publish(Float64MultiArray(data=[0.0]))
            spin_until(ros_node, lambda: False, 0.01)
        assert spin_until(ros_node, lambda: bool(truth) and truth[-1][1] < -0.7, 10)
        future = client.call_async(Trigger.Request())
        assert spin_until(ros_node, future.done, 10)
        assert future.result().success
        assert 'reset to x0' in future.result().message
        n = len(truth)
        assert spin_until(ros_node, lambda: len(truth) > n + 50, 10)
    assert abs(truth[-1][1] + math.pi / 6) < 1e-9  # held at x0 again (no commands)
    assert truth[-1][0] == 0.0
