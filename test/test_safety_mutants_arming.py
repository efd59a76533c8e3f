"""What `make mutation` found untested in arming: its boundaries, phases and refusal words.

The heartbeat timeout and the settle and confirm times at their exact edges, a node with no
monitor at all, the refusal kept as ``last_refusal``, a 0.6 procedure result named only when
it says something, and the bridge clearing a latched fault at a confirmed arm (only then).
Binary-fraction times, so each edge is exact. Explicit time, no ROS.
"""

from __future__ import annotations

import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingConfig, ArmingSequence, ArmPhase, Refusal, disarm_frames
from fdtsmc_ros.can.axis_monitor import AxisMonitor
from fdtsmc_ros.can.bridge import BridgeCore
from fdtsmc_ros.can.bridge_config import bridge_config

pytestmark = pytest.mark.pure

CFG = ArmingConfig(heartbeat_timeout_s=0.25, settle_s=0.125, confirm_timeout_s=0.5)
CLOSED = p.AxisState.CLOSED_LOOP_CONTROL


def _monitors(at: float, state: int = p.AxisState.IDLE, **hb) -> dict[int, AxisMonitor]:
    mons = {n: AxisMonitor(n) for n in (0, 1)}
    for n, m in mons.items():
        m.on_heartbeat((p.Heartbeat06 if hb else p.Heartbeat)(n, 0, state, **hb), at)
    return mons


def test_a_heartbeat_exactly_the_timeout_old_is_fresh_and_arming_then_holds():
    seq = ArmingSequence(CFG)
    step = seq.request(1.25, _monitors(1.0))  # 0.25 s old: still fresh
    assert step.phase is ArmPhase.ARMING and seq.phase is ArmPhase.ARMING
    assert seq.request(1.25, _monitors(1.0)).phase is ArmPhase.ARMING  # no second request


def test_a_node_without_a_monitor_refuses_as_never_seen():
    seq = ArmingSequence(CFG)
    mons = _monitors(1.0)
    del mons[1]
    step = seq.request(1.0, mons)
    assert (step.phase, step.refusal, step.detail) == (
        ArmPhase.REFUSED,
        Refusal.NO_HEARTBEAT,
        'node 1: last heartbeat never',
    )
    assert seq.phase is ArmPhase.REFUSED and seq.last_refusal is step
    assert step.frames == ()  # nothing was sent, nothing to undo


def test_a_heartbeat_exactly_at_the_settle_edge_confirms():
    seq = ArmingSequence(CFG)
    seq.request(1.0, _monitors(1.0))
    assert seq.update(1.125, _monitors(1.125, CLOSED)).phase is ArmPhase.ARMED


def test_confirm_timeout_edge_and_the_refusal_words():
    seq = ArmingSequence(CFG)
    seq.request(1.0, _monitors(1.0))
    idle = _monitors(1.25)
    assert seq.update(1.5, idle).phase is ArmPhase.ARMING  # exactly the timeout: not yet
    step = seq.update(1.625, idle)
    assert (step.refusal, step.detail) == (
        Refusal.NOT_CONFIRMED,
        'node 0: state IDLE after 0.625 s',
    )
    assert seq.last_refusal is step


def test_a_zero_procedure_result_is_not_named_a_nonzero_one_is():
    seq = ArmingSequence(CFG)
    seq.request(1.0, _monitors(1.0))
    step = seq.update(1.625, _monitors(1.25, procedure_result=0))
    assert step.detail == 'node 0: state IDLE after 0.625 s'
    seq = ArmingSequence(CFG)
    seq.request(1.0, _monitors(1.0))
    step = seq.update(1.625, _monitors(1.25, procedure_result=1))
    name = p.procedure_result_name(1)
    assert step.detail == f'node 0: state IDLE, procedure result {name} after 0.625 s'


def test_dropping_out_while_armed_names_the_state():
    seq = ArmingSequence(CFG)
    seq.request(1.0, _monitors(1.0))
    seq.update(1.125, _monitors(1.125, CLOSED))
    step = seq.update(1.25, _monitors(1.25))
    assert (step.phase, step.refusal, step.detail) == (
        ArmPhase.DISARMED,
        Refusal.DROPPED_OUT,
        'state IDLE',
    )
    assert seq.phase is ArmPhase.DISARMED and len(step.frames) == 2


def test_the_bridge_clears_a_latched_fault_at_a_confirmed_arm_only():
    core = BridgeCore(bridge_config({'interface': 'virtual', 'protocol': '0.5'}))
    core.external_fault(0.5, 'an earlier fault')
    core.refusal = 'arming refused: an earlier one'
    core.notices.clear()
    core.arming.request(1.0, _monitors(1.0))
    core.monitors = _monitors(1.0)
    core._update_arming(1.001)  # within the settle time: still arming, fault kept
    assert core.fault == 'an earlier fault' and core.armed_at is None and core.notices == []
    core.monitors = _monitors(1.5, CLOSED)
    assert core._update_arming(1.5).phase is ArmPhase.ARMED
    assert (core.fault, core.refusal, core.armed_at) == (None, None, 1.5)
    assert core.notices == [
        ('info', 'armed: CLOSED_LOOP_CONTROL confirmed in the heartbeat; forwarding torque')
    ]
    core.external_fault(1.75, 'a later fault')
    core.arming.phase = ArmPhase.ARMED  # an update while armed is no new arm
    core._update_arming(2.0)
    assert core.fault == 'a later fault' and core.armed_at == 1.5


def test_a_fresh_sequence_and_an_axis_error_while_armed():
    seq = ArmingSequence(CFG)
    assert (seq.phase, seq.requested_at, seq.last_refusal) == (ArmPhase.DISARMED, None, None)
    assert seq.update(1.0, _monitors(1.0)).phase is ArmPhase.DISARMED  # nothing to advance
    seq.request(1.0, _monitors(1.0))
    seq.update(1.125, _monitors(1.125, CLOSED))
    mons = _monitors(1.25, CLOSED)
    mons[1].error = 1
    step = seq.update(1.25, mons)
    assert (step.phase, step.refusal, seq.phase) == (
        ArmPhase.DISARMED,
        Refusal.AXIS_ERROR,
        ArmPhase.DISARMED,
    )
    sent = [(f.arbitration_id, bytes(f.data)) for f in step.frames]
    assert sent == [(f.arbitration_id, bytes(f.data)) for f in disarm_frames(0)]  # zero, IDLE
