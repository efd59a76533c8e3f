"""Bad sensor input into controller_node over real DDS: no crash, zero within stale_timeout.

The controller never dies, never publishes a non-finite or unbounded effort, goes to zero
within the stale timeout and recovers when good samples return.

The rig parameters (200 Hz, engage 0.1 rad, u_max 10 N) with stale after 25 periods
(125 ms), so that a busy test machine's publishing gaps are not a dead sensor.
"""

from __future__ import annotations

import math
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

STALE_S = 25 / 200.0
U_MAX = 10.0
JOINTS = ['slider_to_cart', 'cart_to_pole']


class Probe:
    """Publishes joint states from the test; records each effort with its arrival time."""

    def __init__(self, node, timer: str = 'deadline'):
        self.node = node
        self.pub = node.create_publisher(JointState, '/joint_states', sensor_qos())
        self.efforts: list[tuple[float, float]] = []
        self.status = collect_status(node, 1000)
        node.create_subscription(
            Float64MultiArray,
            '/effort_controller/commands',
            lambda m: self.efforts.append((time.monotonic(), m.data[0])),
            reliable_qos(1000),
        )
        self.args = [*RIG_CONTROLLER, '-p', 'rt_priority:=0', '-p', f'timer:={timer}']
        self.k = 0

    def send(
        self,
        pole: float,
        cart: float = 0.0,
        stamp: float | None = None,
        names: list[str] | None = None,
    ) -> None:
        msg = JointState()
        msg.name = JOINTS if names is None else names
        if stamp is None:
            msg.header.stamp = self.node.get_clock().now().to_msg()
        else:
            msg.header.stamp.sec = int(stamp)
            msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9)) % 1000000000
        msg.position = [cart, pole]
        self.pub.publish(msg)

    def hold(self, seconds: float, rate: float = 500.0, **kw) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send(**kw)
            spin_for(self.node, 1.0 / rate)

    def hold_until(self, predicate, timeout: float = 15.0, rate: float = 500.0, **kw) -> bool:
        """Publish until ``predicate()``: counts, not durations, so a slow machine waits."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.send(**kw)
            spin_for(self.node, 1.0 / rate)
        return predicate()

    def rows_after(self, wall: float) -> list[list[float]]:
        """Status rows the controller published after ``wall`` (its clock: time.time())."""
        return [r for r in self.status if r[F['stamp']] > wall]

    def check_bounded(self) -> None:
        u = np.array([e[1] for e in self.efforts])
        assert u.size > 0 and np.all(np.isfinite(u)) and np.max(np.abs(u)) <= U_MAX + 1e-9
        s = np.array([r[F['u']] for r in self.status])
        assert np.all(np.isfinite(s)) and np.max(np.abs(s)) <= U_MAX + 1e-9


def acting(rows: list[list[float]]) -> bool:
    return any(r[F['engaged']] == 1.0 and abs(r[F['u']]) > 0.1 for r in rows)


def engage(probe: Probe, proc) -> None:
    assert spin_until(probe.node, lambda: len(probe.status) > 5, 20), proc.output()
    t = time.time()
    assert probe.hold_until(lambda: acting(probe.rows_after(t)), pole=0.05), proc.output()


def expect_zero_within_stale(probe: Probe, bad_from: float, proc, **bad) -> None:
    """Zero effort on every tick whose last fresh sample is older than stale_timeout.

    Such ticks must come (the bad stream is not fresh); on the wall clock, zero from the
    stale timeout (plus slack for a loaded machine) after the bad stream began.
    """
    assert probe.hold_until(lambda: len(probe.rows_after(bad_from + STALE_S + 0.2)) >= 30, **bad), (
        proc.output()[-3000:]
    )
    rows = probe.rows_after(bad_from)
    old = [r for r in rows if r[F['sample_age_s']] > STALE_S]
    assert len(old) >= 20, proc.output()[-3000:]
    assert all(r[F['u']] == 0.0 and r[F['engaged']] == 0.0 for r in old)
    late = probe.rows_after(bad_from + STALE_S + 0.2)
    assert all(r[F['u']] == 0.0 for r in late), [r[F['u']] for r in late][:20]


def expect_recovery(probe: Probe, proc) -> None:
    t = time.time()
    assert probe.hold_until(lambda: acting(probe.rows_after(t)), pole=0.05), proc.output()[-3000:]


@pytest.mark.parametrize('timer', ['deadline', 'sample'])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, 1e308])
def test_non_finite_or_absurd_position_goes_stale_and_recovers(ros_node, bad, timer):
    probe = Probe(ros_node, timer)
    with nodes((CONTROLLER, probe.args)) as procs:
        engage(probe, procs[0])
        expect_zero_within_stale(probe, time.time(), procs[0], pole=bad)
        expect_recovery(probe, procs[0])
        assert procs[0].alive(), procs[0].output()
    probe.check_bounded()
    assert procs[0].returncode == 0, procs[0].output()
    assert 'engaged -> stale: joint states stale' in procs[0].output()


@pytest.mark.parametrize('timer', ['deadline', 'sample'])
def test_frozen_stamp_goes_stale_while_messages_keep_coming(ros_node, timer):
    """A stream repeating one stamp is not fresh sensing."""
    probe = Probe(ros_node, timer)
    with nodes((CONTROLLER, probe.args)) as procs:
        engage(probe, procs[0])
        frozen = time.time()  # same stamp, pole "still"
        expect_zero_within_stale(probe, frozen, procs[0], pole=0.05, stamp=frozen)
        expect_recovery(probe, procs[0])
        expect_zero_within_stale(probe, time.time(), procs[0], pole=0.05, stamp=0.0)
        expect_recovery(probe, procs[0])
    probe.check_bounded()
    assert procs[0].returncode == 0, procs[0].output()


def test_fuzzed_joint_states_never_kill_the_controller(ros_node):
    """10,000 random JointState messages: names, lengths, values, stamps."""
    rng = np.random.default_rng(10)
    probe = Probe(ros_node)
    specials = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 5e-324, 1e9, -0.05]
    with nodes((CONTROLLER, probe.args)) as procs:
        assert spin_until(ros_node, lambda: len(probe.status) > 5, 20), procs[0].output()
        for k in range(10000):
            msg = JointState()
            n = int(rng.integers(0, 4))
            pool = [*JOINTS, 'other', '', 'cart_to_pole']
            msg.name = (
                [pool[i] for i in rng.integers(0, len(pool), n)]
                if rng.random() < 0.3
                else list(JOINTS)
            )
            m = int(rng.integers(0, 4)) if rng.random() < 0.3 else 2
            msg.position = [
                float(specials[rng.integers(0, len(specials))])
                if rng.random() < 0.3
                else float(rng.normal(0, 0.05))
                for _ in range(m)
            ]
            if rng.random() < 0.2:
                msg.velocity = [float(rng.normal())] * int(rng.integers(0, 3))
            r = rng.random()
            if r < 0.1:
                msg.header.stamp.sec = 0
            elif r < 0.2:
                msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
                msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
            else:
                msg.header.stamp = ros_node.get_clock().now().to_msg()
            probe.pub.publish(msg)
            if k % 4 == 0:
                spin_for(ros_node, 0.001)
        t_end = time.time()
        assert spin_until(ros_node, lambda: len(probe.rows_after(t_end + STALE_S + 0.2)) > 30, 20)
        assert procs[0].alive(), procs[0].output()[-3000:]
        assert all(r[F['u']] == 0.0 for r in probe.rows_after(t_end + STALE_S + 0.2))
        expect_recovery(probe, procs[0])
    probe.check_bounded()
    s = np.array(probe.status)[:, [F['u'], F['x1'], F['x2'], F['x3'], F['x4']]]
    assert np.all(np.isfinite(s)), s[~np.all(np.isfinite(s), axis=1)][:5]
    assert procs[0].returncode == 0, procs[0].output()[-3000:]


def test_live_rate_change_retimes_the_loop_and_the_stale_timeout(ros_node):
    """rate_hz 200 -> 100 over the parameter service: periods of 10 ms, stale after 25 of them."""
    probe = Probe(ros_node)
    with nodes((CONTROLLER, probe.args)) as procs:
        engage(probe, procs[0])
        client = AsyncParameterClient(ros_node, 'fdtsmc_controller')
        assert spin_until(ros_node, client.services_are_ready, 20)
        res = ask(
            ros_node,
            lambda: client.set_parameters([Parameter('rate_hz', value=100.0)]),
            wait=lambda done, seconds: probe.hold_until(done, seconds, pole=0.05),
        )
        assert res.results[0].successful
        t_set = time.time()
        assert probe.hold_until(lambda: len(probe.rows_after(t_set + 0.1)) >= 60, pole=0.05)
        periods = np.array([r[F['period_s']] for r in probe.rows_after(t_set + 0.1)])
        assert abs(np.median(periods) - 0.01) < 0.001, np.median(periods)
        # The sensor stops: the timeout is now 25 x 10 ms, not 25 x 5 ms.
        t_stop = time.time()
        assert spin_until(
            ros_node, lambda: any(r[F['sample_age_s']] > 0.3 for r in probe.rows_after(t_stop)), 20
        )
        rows = probe.rows_after(t_stop)
        assert any(0.13 < r[F['sample_age_s']] < 0.24 and r[F['u']] != 0.0 for r in rows), [
            (round(r[F['sample_age_s']], 3), r[F['u']]) for r in rows
        ]
        assert all(r[F['u']] == 0.0 for r in rows if r[F['sample_age_s']] > 0.25)
    assert 'parameter rate_hz set to 100.0' in procs[0].output()
