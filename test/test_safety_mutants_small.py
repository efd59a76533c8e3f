"""What `make mutation` found untested in the supervisor, command gate and axis monitor.

The window and limit boundaries, the reasons an operator reads, the gate's sequence rule
from the first sample and its graph check on a matched count alone.

Each test pins what a surviving mutant changed (a ``>`` become ``>=``, a reason dropped, a
verdict's ``False`` become ``None``); docs/design/testing.md, "Mutation testing", lists the
survivors left and why. Explicit time, no ROS.
"""

from __future__ import annotations

import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.axis_monitor import AxisMonitor
from fdtsmc_ros.can.command_gate import CommandGate
from fdtsmc_ros.control.supervisor import (
    ENGAGED,
    IDLE,
    TRACK_LIMIT,
    WAITING,
    SafetyConfig,
    Supervisor,
)
from fdtsmc_ros.params.rules import ParameterError

pytestmark = pytest.mark.pure

# Binary fractions, so each boundary below is the limit itself, not a rounding of it.
CFG = SafetyConfig(engage_angle=0.125, disengage_angle=0.5, track_limit=0.375, stale_timeout=0.05)
NO_STATE = 'no joint state received yet'


# ------------------------------------------------------------ supervisor


def test_equal_windows_are_allowed_and_the_refusal_carries_the_value():
    SafetyConfig(engage_angle=0.5, disengage_angle=0.5)  # one window, both ways: allowed
    with pytest.raises(ParameterError) as err:
        SafetyConfig(engage_angle=0.5, disengage_angle=0.25)
    assert (err.value.name, err.value.value) == ('disengage_angle', 0.25)
    assert err.value.rule == '>= engage_angle (0.5)'


def test_waiting_says_why_before_and_after_the_first_update():
    s = Supervisor(CFG)
    assert (s.state, s.reason) == (WAITING, NO_STATE)
    s.update(1.0, 1.0, 0.0, 0.0)  # engaged: the reason changes
    assert s.update(2.0, None, 0.0, 0.0) == WAITING
    assert s.reason == NO_STATE


def test_the_window_and_track_boundaries_belong_inside():
    s = Supervisor(CFG)
    assert s.update(1.0, 1.0, 0.125, 0.0) == ENGAGED  # exactly on the engage edge
    assert s.reason == 'pole at +0.125 rad inside the engage window'
    assert s.update(1.01, 1.01, -0.5, 0.0) == ENGAGED  # exactly on the disengage edge
    assert s.update(1.02, 1.02, 0.0, 0.375) == ENGAGED  # exactly on the track limit
    assert s.update(1.03, 1.03, 0.0, -0.375) == ENGAGED
    assert s.update(1.04, 1.04, 0.0, 0.376) == TRACK_LIMIT
    assert s.update(1.05, 1.05, 0.126, 0.0) == IDLE  # from TRACK_LIMIT: engage window again


def test_swing_up_engaged_is_the_state_and_the_reason():
    s = Supervisor(SafetyConfig(swing_up=True))
    assert s.update(1.0, 1.0, 3.0, 0.0) == ENGAGED  # hanging: the mode logic decides
    assert s.state == ENGAGED
    assert s.reason == (
        'sensing fresh, cart inside the track; swing-up on: the mode logic gates the pole angle'
    )


# ------------------------------------------------------------ command gate

BOUND = b'\x01' * 16
OTHER = b'\x02' * 16


def _bound_gate() -> CommandGate:
    g = CommandGate('/r1/effort')
    assert g.bind([BOUND], 1) is None
    return g


def test_a_fresh_gate_is_unbound_with_nothing_counted():
    g = CommandGate('/r1/effort')
    assert (g.bound, g.last_seq, g.rejected, g.violations) == (None, None, 0, 0)


def test_sequence_one_counts_so_a_second_writer_repeating_it_faults():
    g = _bound_gate()
    assert g.on_message(1, 1).accept is True
    assert g.last_seq == 1
    v = g.on_message(1, 1)  # another writer's first sample
    assert v.accept is False
    assert v.fault == 'effort sample out of sequence (1 after 1): a second writer on /r1/effort'
    assert g.bound is None and g.violations == 1


def test_a_second_match_with_only_the_bound_writer_on_the_graph_faults():
    g = _bound_gate()
    assert g.check_graph([BOUND], 1) is None
    fault = g.check_graph([BOUND], 2)  # matched before the graph shows it
    assert fault == (
        'second publisher on /r1/effort while armed (graph: 1, matched: 2; other GID ?)'
    )
    assert g.bound is None and g.rejected == 1


def test_a_violation_verdict_refuses_with_false():
    g = _bound_gate()
    v = g.on_message(5, 2)
    assert v.accept is False
    assert v.fault == '2 publishers matched on /r1/effort while armed'


# ------------------------------------------------------------ axis monitor


def test_the_monitor_keeps_each_reading_it_was_given():
    m = AxisMonitor(0)
    assert m.on_record(p.EncoderCount(0, -7, 1993), 1.0)
    assert (m.raw_count, m.count_in_cpr, m.count, m.count_at) == (-7, 1993, -7, 1.0)
    m.on_count(40, 2.0)
    assert (m.raw_count, m.count, m.count_at) == (40, 40, 2.0)
    assert m.count_in_cpr == 1993  # only Get_Encoder_Count carries it


def test_heartbeats_are_counted_and_06_fields_and_estimates_kept():
    m = AxisMonitor(1)
    for t in (1.0, 1.1, 1.2):
        m.on_record(p.Heartbeat06(1, 0, p.AxisState.IDLE, trajectory_done=True), t)
    assert (m.heartbeats, m.heartbeat_at, m.trajectory_done) == (3, 1.2, True)
    assert m.on_record(p.EncoderEstimates(1, 0.25, -1.5), 1.3)
    assert (m.estimates_at, m.pos_rev, m.vel_rev_s) == (1.3, 0.25, -1.5)
