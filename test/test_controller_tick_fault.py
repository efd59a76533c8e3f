"""controller_node's last lines over real DDS: a tick that cannot compute, and close().

A tick whose computation raises (ArithmeticError, ValueError) publishes zero effort, counts
``tick_faults``, says state 'fault' and goes on with a fresh core; ``close()`` (SIGINT)
publishes zero effort as the node's last command. The joint states come from this process
(test_nodes_bad_input.Probe: config/rig.yaml's controller, 200 Hz, stale after 125 ms).

The failing tick: one joint state whose applied force (its effort field, which
config/rig.yaml's observer takes: observer_input applied) reads 1e8 N. It is finite, so the
core's input check takes it, and the measured positions stay inside every limit (engaged,
the law saturating); the observer's correction then leaves its domain two ticks later
(ControlCore on config/rig.yaml: ValueError 'math domain error' at the second tick after
it). test_bag_replay_faults runs the same path offline, from a corrupt cart reading.
"""

from __future__ import annotations

import math
import os
import threading
import time

import pytest
from rosproc import CONTROLLER, nodes, spin_for, spin_until
from test_nodes_bad_input import JOINTS, STALE_S, Probe, acting, engage

from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.runs.procs import raise_priority

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from fdtsmc_ros.nodes.common import reliable_qos  # noqa: E402

pytestmark = pytest.mark.ros

#: Finite (the core's input check takes it) and past what the observer can take.
CORRUPT_APPLIED_N = 1e8
LOOP_STATUS = 'fdtsmc_controller: loop'


@pytest.fixture
def realtime():
    """This process SCHED_FIFO where permitted (before ros_node: DDS threads inherit it).

    Its joint states are the controller's sensor: at the test's ``nice -n 19`` beside two
    CPU-bound jobs they came 140 ms apart, and the controller rightly went stale. The
    controller runs real-time too (``raise_priority``), as ``fdtsmc demo`` starts it.
    """
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError:
        old = None
    yield
    if old is not None:
        os.sched_setscheduler(0, old[0], old[1])


def _loop_diagnostics(node) -> list[tuple[float, dict[str, str]]]:
    """The controller's loop diagnostics from now on: (time.time() received, key -> value)."""
    got: list[tuple[float, dict[str, str]]] = []

    def take(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == LOOP_STATUS:
                got.append((time.time(), {kv.key: kv.value for kv in st.values}))

    node.create_subscription(DiagnosticArray, '/diagnostics', take, reliable_qos(100))
    return got


def test_a_tick_that_cannot_compute_publishes_zero_counts_it_and_restarts(
    realtime, ros_node
) -> None:
    probe = Probe(ros_node)
    diags = _loop_diagnostics(ros_node)
    with nodes((CONTROLLER, probe.args), preexec=raise_priority) as procs:
        proc = procs[0]
        engage(probe, proc)
        t_bad, mono_bad = time.time(), time.monotonic()
        corrupt = JointState()
        corrupt.name = list(JOINTS)  # cart, pole
        corrupt.header.stamp.sec, ns = divmod(round(t_bad * 1e9), 1_000_000_000)
        corrupt.header.stamp.nanosec = ns
        corrupt.position = [0.0, 0.05]
        corrupt.effort = [CORRUPT_APPLIED_N, 0.0]  # the drive's applied force, the cart's
        probe.pub.publish(corrupt)
        # nothing after it until a tick has measured it: the subscription keeps the newest
        # sample only, and a tick (200 Hz) takes one of the probe's 500 Hz at most
        assert spin_until(
            ros_node,
            lambda: any(abs(r[F['sample_stamp']] - t_bad) < 1e-6 for r in probe.rows_after(t_bad)),
            1.0,
        ), proc.output()[-3000:]

        def recovered() -> bool:
            out = proc.output()
            return 'tick failed' in out and acting(probe.rows_after(t_bad + STALE_S))

        assert probe.hold_until(recovered, pole=0.05), proc.output()[-3000:]
        # the fresh core acting again, and the loop's diagnostics (1 Hz) after it
        assert probe.hold_until(lambda: any(t > t_bad + 1.0 for t, _ in diags), pole=0.05), (
            proc.output()[-3000:]
        )
        assert proc.alive(), proc.output()
    out = proc.output()
    assert proc.returncode == 0, out
    # counted once, said once, with what failed; the state went to 'fault' and back
    assert out.count('tick failed (') == 1, out
    assert (
        'tick failed (ValueError: math domain error); zero effort, core restarted (1 so far)' in out
    )
    assert 'state engaged -> fault: ' in out and 'state fault -> ' in out, out
    assert [d['tick_faults'] for t, d in diags if t < t_bad] == ['0'] * sum(
        t < t_bad for t, _ in diags
    )
    late = [d for t, d in diags if t > t_bad + 1.0]
    assert late and all(d['tick_faults'] == '1' for d in late), late
    assert late[-1]['state'] == 'engaged', late[-1]
    # Zero effort on the failed tick: its status row is the one without a sample (no
    # sample stamp, no age) between engaged rows; every such row's effort is exactly 0 N.
    rows = probe.rows_after(t_bad)
    first = next(i for i, r in enumerate(rows) if math.isnan(r[F['sample_stamp']]))
    assert rows[first - 1][F['engaged']] == 1.0  # engaged up to the failed tick
    blind = [r for r in rows if math.isnan(r[F['sample_stamp']])]
    assert all(r[F['u']] == 0.0 and r[F['engaged']] == 0.0 for r in blind), blind
    # ... and on the effort topic: the efforts of the ticks from the corrupt sample's to the
    # failed one, in order (each tick publishes its effort beside its status row), the last 0 N
    bad = next(i for i, r in enumerate(rows) if abs(r[F['sample_stamp']] - t_bad) < 1e-6)
    ticks = [r[F['u']] for r in rows[bad : first + 1]]
    sent = [u for t, u in probe.efforts if t > mono_bad]
    assert ticks[-1] == 0.0 and abs(ticks[0]) > 0.1, ticks
    assert any(sent[i : i + len(ticks)] == ticks for i in range(len(sent))), (ticks, sent[:20])
    probe.check_bounded()


def test_close_leaves_zero_effort_as_the_last_command(realtime, ros_node) -> None:
    """SIGINT while engaged and fed: the last efforts are close()'s zeros, not a stale zero.

    The samples keep coming until the process has exited, so the supervisor never goes
    stale (125 ms) and only close() can leave 0 N behind.
    """
    probe = Probe(ros_node)
    with nodes((CONTROLLER, probe.args), preexec=raise_priority) as procs:
        proc = procs[0]
        engage(probe, proc)
        probe.hold(0.3, pole=0.05)
        assert acting(probe.rows_after(time.time() - 0.2)), proc.output()[-3000:]
        t_stop = time.monotonic()
        stopper = threading.Thread(target=proc.stop)
        stopper.start()
        while stopper.is_alive():  # fed until it has exited
            probe.send(pole=0.05)
            spin_for(ros_node, 0.002)
        stopper.join()
    spin_for(ros_node, 0.5)  # the last commands still in flight
    assert proc.returncode == 0, proc.output()
    assert 'stopped; period error' in proc.output(), proc.output()
    sent = [u for _, u in probe.efforts]
    last = max(i for i, u in enumerate(sent) if u != 0.0)
    # the law acted up to the stop (engaged at 0.05 rad, |u| > 0.1 N; within the stale
    # timeout of the SIGINT, so no stale zero came between) ...
    assert abs(sent[last]) > 0.1 and probe.efforts[last][0] > t_stop - STALE_S, sent[-20:]
    # ... and close() published its three zeros after the last of them, and nothing after
    assert sent[last + 1 :] == [0.0, 0.0, 0.0], sent[-20:]
