"""sim_node: the rig's plant (friction, actuator, hard stops) and every bad effort it is sent.

The rclpy-free parts (effort checks, throttle, the physics stepper) are tested directly; the
node itself as a process, driven by rclpy publishers in this test over DDS, its log read.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest
from rosproc import SIM, NodeProcess, collect, spin_for, spin_until

from fdtsmc_ros.model.actuator import Actuator
from fdtsmc_ros.model.integrate import rk4_scalar
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.model.rig_physics import RigPhysics, hard_stop
from fdtsmc_ros.sim.sim_input import InterleaveWatch, KindThrottle, check_effort

pytestmark = pytest.mark.ros

# --------------------------------------------------------------- rclpy-free


def test_check_effort_clamps_and_refuses_with_reasons() -> None:
    assert check_effort([3.0], 200.0).force == 3.0 and check_effort([3.0], 200.0).kind is None
    v = check_effort([1e12], 200.0)
    assert v.force == 200.0 and v.kind == 'clamp' and 'applied +200 N' in v.message
    assert check_effort([-1e12], 200.0).force == -200.0
    for bad, kind in (
        ([1.0, 2.0, 3.0], 'length'),
        ([], 'length'),
        ([math.nan], 'nonfinite'),
        ([math.inf], 'nonfinite'),
    ):
        v = check_effort(bad, 200.0)
        assert v.force is None and v.kind == kind, bad
        assert 'last good command stays applied' in v.message
    assert 'of 3 elements (expected 1' in check_effort([1.0, 2.0, 3.0], 200.0).message


def test_throttle_is_per_kind_and_counts_what_it_held_back() -> None:
    th = KindThrottle(2.0)
    assert th('clamp', 0.0) == 0
    assert th('clamp', 0.5) is None and th('clamp', 1.0) is None
    assert th('length', 1.1) == 0  # another kind is never held back
    assert th('clamp', 2.1) == 2  # and the next one of a kind says how many


def test_interleave_watch_tells_two_writers_from_one() -> None:
    one = InterleaveWatch()
    assert not any(one.seen(s, s * 0.002) for s in range(1, 500))
    restart = InterleaveWatch()
    assert not any(restart.seen(s, i * 0.002) for i, s in enumerate([*range(1, 50), *range(1, 50)]))
    two = InterleaveWatch()
    seqs = [s for k in range(1, 50) for s in (1000 + k, k)]
    assert any(two.seen(s, i * 0.002) for i, s in enumerate(seqs))


def test_hard_stop_matches_the_hand_derivation() -> None:
    # Uniform pole on a cart stopped dead by an impulse: the pole's rate jumps by
    # 3 cos(x1) dv / (4 L) with dv = -x4 (impulse-momentum on the Lagrangian's mass matrix).
    plant = CartPole(m_c=0.411, m_p=0.078, L=0.175, cart_coulomb=1.0, cart_viscous=2.0)
    x = (0.3, 0.5, 0.41, 0.8)
    x1, x2, x3, x4 = hard_stop(plant, x, 0.4)
    assert (x3, x4) == (0.4, 0.0)
    assert x2 == pytest.approx(0.5 + 3.0 * math.cos(0.3) * -0.8 / (4.0 * 0.175), rel=1e-12)
    assert hard_stop(plant, (0.3, 0.5, 0.41, -0.8), 0.4) == (0.3, 0.5, 0.4, -0.8)  # leaving
    assert hard_stop(plant, x[:2] + (0.2, 0.8), 0.4) == x[:2] + (0.2, 0.8)  # inside


def test_physics_is_the_core_plant_through_the_core_actuator() -> None:
    plant = CartPole(
        m_c=0.411, m_p=0.078, L=0.175, cart_coulomb=0.5, cart_viscous=1.0, pole_damping=0.001
    )
    rig = RigPhysics(plant, 0.001, (0.05, 0.0, 0.0, 0.0), Actuator(0.0025, 0.0005))
    ref_act = Actuator(0.0025, 0.0005)
    x = (0.05, 0.0, 0.0, 0.0)
    for k in range(500):
        u_cmd = 2.0 * math.sin(k * 0.02)
        u = ref_act.step(k * 0.001, u_cmd, 0.001)
        assert rig.step(k * 0.001, u_cmd) == u
        x = rk4_scalar(plant.rates, x, u, 0.0, 0.0, 0.001)
    assert rig.x == x


def test_physics_never_keeps_a_non_finite_state() -> None:
    rig = RigPhysics(CartPole(), 0.001, (0.0, 1e160, 0.0, 0.0))
    rig.step(0.0, 0.0)
    assert rig.diverged == 1 and rig.x == (0.0, 0.0, 0.0, 0.0)
    rig.step(0.001, 1.0)
    assert rig.diverged == 1 and all(math.isfinite(v) for v in rig.x)


def test_docs_list_every_sim_parameter_with_its_default() -> None:
    """The sim guide links the generated reference, whose sim_node table has every parameter."""
    from pathlib import Path

    from fdtsmc_ros.control.config import SIM_PARAMS

    docs = Path(__file__).resolve().parent.parent / 'docs'
    assert 'reference/parameters.md' in (docs / 'guides' / 'simulation.md').read_text()
    text = (docs / 'reference' / 'parameters.md').read_text()
    section = text.split('## sim_node', 1)[1].split('\n## ', 1)[0]
    for p in SIM_PARAMS:
        d = tuple(p.default) if isinstance(p.default, list) else p.default
        row = [ln for ln in section.splitlines() if ln.startswith(f'| `{p.name}` |')]
        assert row, p.name
        assert row[0].split('|')[2].strip() == f'`{d!r}`', (p.name, row[0])


# --------------------------------------------------------------- the node over DDS

ROS = pytest.importorskip('rclpy')


def sim(*params: str) -> list[str]:
    args = ['-p', 'hold_until_command:=false', '-p', 'disturbance_bound:=0.0']
    for p in params:
        args += ['-p', p]
    return args


class Probe:
    """Effort publishers and a ground-truth subscriber in this test process."""

    def __init__(self, node, publishers: int = 1) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from fdtsmc_ros.nodes.common import reliable_qos, sensor_qos

        self.node = node
        self.msg_type = Float64MultiArray
        self.pubs = [
            node.create_publisher(Float64MultiArray, '/effort_controller/commands', reliable_qos())
            for _ in range(publishers)
        ]
        self.truth: list[tuple[list[float], list[float]]] = []
        self.sensed: list[list[float]] = []
        node.create_subscription(
            JointState,
            '/cartpole_sim/ground_truth',
            lambda m: self.truth.append((list(m.position), list(m.velocity))),
            sensor_qos(100),
        )
        node.create_subscription(
            JointState,
            '/joint_states',
            lambda m: self.sensed.append(list(m.position)),
            sensor_qos(100),
        )

    def send(self, data: list[float], pub: int = 0) -> None:
        self.pubs[pub].publish(self.msg_type(data=data))

    def stream(self, seconds: float, *datas: list[float], until=None) -> bool:
        """Publish each data in turn (publisher i the i-th) at ~500 Hz for ``seconds``.

        With ``until``: stop once it holds; False if it never did.
        """
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for i, d in enumerate(datas):
                self.send(d, min(i, len(self.pubs) - 1))
            ROS.spin_once(self.node, timeout_sec=0.002)
            if until is not None and until():
                return True
        return until is None


def wait_for(proc, probe: Probe, ros_node, timeout: float = 60.0) -> None:
    assert spin_until(ros_node, lambda: len(probe.truth) > 20, timeout), proc.output()
    assert spin_until(ros_node, lambda: probe.pubs[0].get_subscription_count() > 0, timeout)


def all_finite(rows) -> bool:
    return all(
        math.isfinite(v)
        for row in rows
        for part in row
        for v in (part if isinstance(part, list) else [part])
    )


def test_huge_and_malformed_efforts_are_clamped_or_ignored_with_warnings(ros_node) -> None:
    probe = Probe(ros_node)
    proc = NodeProcess(SIM, sim('x0:=[0.0, 0.0, 0.0, 0.0]', 'track_limit:=0.4'))
    try:
        wait_for(proc, probe, ros_node)

        def logged(text: str, n: int = 1):
            return lambda: proc.output().count(text) >= n

        # Each until the sim says so (a loaded machine may drop a burst): clamped to 200 N
        # (it hits the stop, finite), then two other kinds within the clamp's 2 s throttle,
        # not hidden by it, then the clamp again past its throttle.
        assert probe.stream(20, [1e12], until=logged('past the actuator limit')), proc.output()
        assert probe.stream(20, [1.0, 2.0, 3.0], until=logged('of 3 elements')), proc.output()
        assert probe.stream(20, [math.nan], until=logged('non-finite effort')), proc.output()
        assert probe.stream(20, [1e12], until=logged('past the actuator limit', 2))
        spin_for(ros_node, 0.3)
        assert proc.alive(), proc.output()
        assert all_finite(probe.truth) and all_finite([[r] for r in probe.sensed])
        assert max(abs(p[0]) for p, _ in probe.truth) <= 0.4 + 1e-9  # the track's stop
    finally:
        proc.stop()
    log = proc.output()
    assert 'effort 1e+12 N is past the actuator limit force_limit = 200 N: applied +200 N' in log, (
        log
    )
    assert 'ignored an effort command of 3 elements (expected 1' in log, log
    assert 'ignored a non-finite effort command (nan)' in log, log
    lines = log.splitlines()
    clamp = [i for i, ln in enumerate(lines) if 'past the actuator limit' in ln]
    other = [i for i, ln in enumerate(lines) if 'ignored' in ln]
    assert len(clamp) == 2 and clamp[0] < min(other) and max(other) < clamp[1], lines
    assert 'more like it since the last' in lines[clamp[1]], lines  # the throttle's count


def test_two_publishers_at_once_are_named_in_a_warning(ros_node) -> None:
    probe = Probe(ros_node, publishers=2)
    proc = NodeProcess(SIM, sim('x0:=[0.0, 0.0, 0.0, 0.0]'))
    try:
        wait_for(proc, probe, ros_node)
        probe.stream(0.6, [0.1])  # one stream only: no warning
        probe.stream(1.5, [0.1], [-0.1])  # two at once
    finally:
        proc.stop()
    log = proc.output()
    lines = [ln for ln in log.splitlines() if 'publishers at once' in ln]
    assert lines, log
    assert 'effort from 2 publishers at once on /effort_controller/commands' in lines[0]
    assert 'applied as it arrives, so theirs alternate' in lines[0]
    assert log.index('publishers at once') > log.index('released from x0')


def test_runaway_state_is_never_published(ros_node) -> None:
    probe = Probe(ros_node)
    proc = NodeProcess(SIM, sim('x0:=[0.0, 1e160, 0.0, 0.0]'))
    try:
        wait_for(proc, probe, ros_node)
        probe.stream(0.3, [0.0])
        assert proc.alive(), proc.output()
    finally:
        proc.stop()
    assert all_finite(probe.truth[5:]) and all_finite([[r] for r in probe.sensed])
    assert 'the plant state became non-finite' in proc.output()


def test_cart_friction_holds_the_cart_against_a_small_force(ros_node) -> None:
    """0.4 N on a cart with 1 N of Coulomb friction: it sticks; without friction it runs."""
    travelled = {}
    for coulomb in (0.0, 1.0):
        probe = Probe(ros_node)
        proc = NodeProcess(
            SIM,
            sim(
                'x0:=[3.141592653589793, 0.0, 0.0, 0.0]',  # hanging
                'm_c:=0.411',
                'm_p:=0.078',
                'L:=0.175',
                f'cart_coulomb:={coulomb}',
                'actuation_delay:=0.003',
                'actuation_lag:=0.001',
            ),
        )
        try:
            wait_for(proc, probe, ros_node)
            n = len(probe.truth)
            probe.stream(0.5, [0.4])
            spin_for(ros_node, 1.0)  # zero force after command_timeout
            travelled[coulomb] = abs(probe.truth[-1][0][0] - probe.truth[n][0][0])
        finally:
            proc.stop()
        assert f'cart Coulomb {coulomb:g} N' in proc.output()
        assert 'actuator delay 3 ms, lag 1 ms' in proc.output()
    assert travelled[0.0] > 0.1  # 0.4 N / 0.49 kg for 0.5 s, then coasting
    assert travelled[1.0] < 0.002  # creeps at v_c atanh(0.4), < 1 mm


def _stamped_effort(m) -> tuple[float, float]:
    """(stamp s, the cart's effort) of a JointState (cart first: the cart-pole's order)."""
    return (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.effort[0])


def test_samples_report_the_command_as_the_bridge_does_not_the_delayed_force(ros_node) -> None:
    """A step through a 0.2 s transport delay: /joint_states reports it at once, clamped.

    The bridge reports the last torque sent (0 before the first, clamped to its limits);
    the node stands in for rig and bridge, so its samples carry the command and only the
    plant (~/ground_truth) sees the actuator's delayed force.
    """
    from sensor_msgs.msg import JointState

    sensed = collect(ros_node, JointState, '/joint_states', take=_stamped_effort)
    truth = collect(ros_node, JointState, '/cartpole_sim/ground_truth', take=_stamped_effort)
    probe = Probe(ros_node)
    args = ['-p', 'x0:=[3.141592653589793, 0.0, 0.0, 0.0]', '-p', 'disturbance_bound:=0.0']
    args += ['-p', 'actuation_delay:=0.2', '-p', 'force_limit:=1.0']  # hold_until_command
    proc = NodeProcess(SIM, args)
    try:
        assert spin_until(ros_node, lambda: len(sensed) > 50, 60), proc.output()
        assert spin_until(ros_node, lambda: probe.pubs[0].get_subscription_count() > 0, 60)
        assert 'released from x0' not in proc.output()
        held = len(sensed)
        probe.stream(0.6, [0.5])
        probe.stream(0.3, [2.0])  # past force_limit: clamped to 1 N
        t_last = time.time()
        spin_for(ros_node, 0.5)  # none for command_timeout (50 ms): zero force
    finally:
        proc.stop()
    assert all(u == 0.0 for _, u in sensed[:held])  # held at x0, no command yet: 0
    assert {u for _, u in sensed} <= {0.0, 0.5, 1.0}, sorted({u for _, u in sensed})
    t_rep, u_rep = next((t, u) for t, u in sensed if u != 0.0)
    assert u_rep == 0.5  # the command itself, from the first sample after it
    assert any(u == 1.0 for _, u in sensed)  # 2 N reported as the 1 N applied
    t_act = next(t for t, u in truth if abs(u) > 0.25)  # the actuator's output
    assert t_act - t_rep >= 0.19, (t_rep, t_act)  # the delay is the plant's, not the report's
    late = [u for t, u in sensed if t > t_last + 0.2]
    assert late and all(u == 0.0 for u in late), late


@pytest.mark.parametrize(
    'params, text',
    [
        (['cart_coulomb:=-1.0'], 'cart_coulomb'),
        (['system:=tora', 'pole_damping:=0.001'], 'pole_damping must be 0 for system tora'),
        (['force_limit:=0.0'], 'force_limit'),
    ],
)
def test_bad_plant_parameters_are_refused_with_the_rule(params, text, ros_env) -> None:
    args = []
    for p in params:
        args += ['-p', p]
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.nodes.sim_node', '--ros-args', *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_env,
    )
    assert res.returncode == 2, res.stderr
    assert text in res.stderr and 'Traceback' not in res.stderr, res.stderr


def test_markers_are_published(ros_node) -> None:
    from visualization_msgs.msg import MarkerArray

    from fdtsmc_ros.model.names import MARKERS_TOPIC

    got: list[tuple[float, MarkerArray]] = []
    ros_node.create_subscription(
        MarkerArray, MARKERS_TOPIC, lambda m: got.append((time.monotonic(), m)), 10
    )
    proc = NodeProcess(SIM, sim('x0:=[0.2, 0.0, 0.1, 0.0]', 'L:=0.175'))
    try:
        assert spin_until(ros_node, lambda: len(got) > 40, 60), proc.output()
    finally:
        proc.stop()
    rate = (len(got) - 11) / (got[-1][0] - got[10][0])
    assert 15.0 < rate < 45.0, rate  # 30 Hz, on a busy machine
    markers = {m.id: m for m in got[-1][1].markers}
    assert set(markers) == {0, 1, 2, 3} and markers[2].scale.z == pytest.approx(0.35)
    assert markers[1].header.frame_id == 'world'
