"""``timer: sample``: ticks clocked by joint-state arrivals, the deadline as a timeout.

A real publisher in this process drives controller_node over DDS at the rig's 200 Hz
control rate; parameters and services keep working (they run in the executor thread).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosproc import (
    CONTROLLER,
    RIG_CONTROLLER,
    ask,
    collect_status,
    nodes,
    spin_for,
    spin_until,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

pytestmark = pytest.mark.ros

ARGS = [*RIG_CONTROLLER, '-p', 'rt_priority:=0', '-p', 'timer:=sample']


def test_sample_mode_ticks_on_samples_keeps_the_rate_and_goes_stale_without_them(ros_node):
    status = collect_status(ros_node, 1000)
    efforts: list[tuple[float, float]] = []
    ros_node.create_subscription(
        Float64MultiArray,
        '/effort_controller/commands',
        lambda m: efforts.append((time.monotonic(), m.data[0])),
        reliable_qos(1000),
    )
    pub = ros_node.create_publisher(JointState, '/joint_states', sensor_qos())
    msg = JointState()
    msg.name = ['slider_to_cart', 'cart_to_pole']

    def publish_for(seconds: float, rate: float, until=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until():
                return True
            msg.header.stamp = ros_node.get_clock().now().to_msg()
            msg.position = [0.0, 0.05]
            pub.publish(msg)
            spin_for(ros_node, 1.0 / rate)
        return until()

    with nodes((CONTROLLER, ARGS)) as procs:
        # No sensor at all: the deadline still ticks (zero effort, waiting).
        assert spin_until(ros_node, lambda: len(status) > 40, 20), procs[0].output()
        quiet = np.array(status[-30:])
        assert np.all(quiet[:, F['u']] == 0.0) and np.all(quiet[:, F['engaged']] == 0.0)
        # 200 Hz deadlines: on the controller's clock, 29 periods of 5 ms (late wake-ups on
        # a loaded machine move single ticks, not the grid)
        span = quiet[-1, F['stamp']] - quiet[0, F['stamp']]
        assert 29 * 0.005 * 0.8 < span < 29 * 0.005 * 1.5, span
        # A sensor faster than the loop (about 400 Hz): 200 Hz ticks, each on a new sample.
        n = len(status)
        publish_for(1.5, 400.0)
        live = np.array(status[n + 50 :])
        assert live.shape[0] > 100, procs[0].output()
        assert np.all(live[:, F['engaged']] == 1.0), procs[0].output()
        span = live[-1, F['stamp']] - live[0, F['stamp']]
        assert abs(span / (len(live) - 1) - 0.005) < 0.001, span / (len(live) - 1)
        new = np.diff(live[:, F['sample_stamp']]) != 0
        assert new.mean() > 0.9, new.mean()  # acts on a fresh sample each tick
        # Parameters work while the loop waits on samples (executor in its own thread).
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, client.services_are_ready, 10)
        res = ask(
            ros_node,
            lambda: client.set_parameters([Parameter('u_max', value=0.3)]),
            wait=lambda done, seconds: publish_for(seconds, 400.0, until=done),
        )
        assert res.results[0].successful
        t_set = time.monotonic()
        publish_for(0.5, 400.0)
        after = [u for at, u in efforts if at > t_set + 0.05]
        assert after and max(abs(u) for u in after) <= 0.3 + 1e-12
        # The sensor stops: the deadline path goes stale to zero within 25 periods.
        t_stop = time.monotonic()
        spin_for(ros_node, 0.6)
        late = [u for at, u in efforts if at > t_stop + 0.125 + 0.06]
        assert len(late) > 40 and all(u == 0.0 for u in late)
    log = procs[0].output()
    assert '(sample timer)' in log
    assert 'state waiting -> engaged' in log and 'engaged -> stale: joint states stale' in log
    assert procs[0].returncode == 0, log
