"""What `make mutation` found untested in BridgeCore: watchdog edges, fault and refusal words.

Every timeout at its exact edge (a binary-fraction clock and limits, so the edge is the limit
itself), each watchdog reason and arm refusal as the operator reads it, the stall list's
pruning, the joint sample's velocities and force, the fault time and the notice levels.
Explicit time, no ROS, no emulator: the core's inputs are set as the frames would set them.
"""

from __future__ import annotations

import math

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmPhase
from fdtsmc_ros.can.bridge import BridgeCore
from fdtsmc_ros.can.bridge_config import bridge_config

pytestmark = pytest.mark.pure

# 512 Hz and 25 periods: the effort timeout is 25/512 s, exact in binary like the others.
PARAMS = {
    'interface': 'virtual',
    'protocol': '0.5',
    'rate_hz': 512.0,
    'encoder_timeout': 0.0625,
    'heartbeat_timeout': 0.25,
    'stall_ride_through': 0.125,
}
EFFORT_TIMEOUT = 25 / 512


def _core(**over) -> BridgeCore:
    return BridgeCore(bridge_config({**PARAMS, **over}))


def _fresh(core: BridgeCore, at: float, count: int = 0) -> None:
    """Every evidence age zero at `at`: a frame, a count and a heartbeat from both axes."""
    core.last_rx_at = at
    for n, m in core.monitors.items():
        m.on_count(count, at)
        m.on_heartbeat(p.Heartbeat(n, 0, p.AxisState.IDLE), at)
    core.effort = (at, 0.0)


def _armed(now: float = 1.0) -> BridgeCore:
    core = _core()
    _fresh(core, now)
    core.arming.phase = ArmPhase.ARMED
    return core


# ------------------------------------------------------------ watchdog


def test_every_watchdog_age_exactly_at_its_limit_is_no_fault():
    core = _armed(1.0)
    core.effort = (1.0625 - EFFORT_TIMEOUT, 0.0)
    assert core.watchdog(1.0625) is None  # frames and counts 62.5 ms old: the limit
    for m in core.monitors.values():
        m.heartbeat_at = 1.0625 - 0.25
    assert core.watchdog(1.0625) is None


def test_each_watchdog_reason_in_full():
    core = _armed(1.0)
    core.bus_up = False
    assert core.watchdog(1.0) == 'bus error: bus down'
    core.bus_up = True
    assert core.watchdog(1.125) == (
        'drive silent: no frame from nodes 0,1 for 125.0 ms (bus off, cable or drive power?)'
    )
    core.last_rx_at = 1.125
    core.effort = (1.125, 0.0)
    core.monitors[0].count_at = 1.125
    assert core.watchdog(1.125) == (
        'encoder replies stale: node 1 last count 125.0 ms ago (limit 62 ms)'
    )
    for m in core.monitors.values():
        m.count_at = 1.375
    core.last_rx_at = 1.375
    core.effort = (1.375, 0.0)
    assert core.watchdog(1.375) == 'heartbeat lost: node 0 last heartbeat 375 ms ago (limit 250 ms)'
    for m in core.monitors.values():
        m.heartbeat_at = 1.375
    core.effort = (1.25, 0.0)
    assert core.watchdog(1.375) == (
        'effort commands stale: last 125.0 ms ago (limit 49 ms); controller down?'
    )
    core.effort = None
    assert core.watchdog(1.375) == (
        'effort commands stale: never received (limit 49 ms); controller down?'
    )


# ------------------------------------------------------------ arm requests


def test_each_arm_refusal_in_full_and_its_edges():
    core = _core()
    _fresh(core, 1.0)
    core.effort = None
    assert core.request_arm(1.0625) == (
        [],
        'arming refused: no effort commands (is the controller running?)',
    )
    assert core.notices[-1] == ('error', core.refusal)
    core.effort = (1.0, 0.0)
    assert (
        core.request_arm(1.125)[1] == 'arming refused: no fresh encoder counts from node 0 (125 ms)'
    )
    for m in core.monitors.values():
        m.count_at = 1.125
    assert core.request_arm(1.125)[1] == 'arming refused: effort commands stale (125 ms)'
    assert core.arming.phase is ArmPhase.REFUSED
    # counts exactly encoder_timeout old and effort exactly effort_timeout old: armable
    core.effort = (1.1875 - EFFORT_TIMEOUT, 0.0)
    core.torque, core.refusal = 0.5, 'arming refused: before'
    core.notices.clear()
    frames, refusal = core.request_arm(1.1875)
    assert refusal is None and core.arming.phase is ArmPhase.ARMING and frames
    assert (core.torque, core.refusal) == (0.0, None)
    assert core.notices == [
        (
            'info',
            'arming: Clear_Errors, Set_Limits, Set_Controller_Mode(TORQUE, PASSTHROUGH), '
            'Set_Axis_State(CLOSED_LOOP_CONTROL)',
        )
    ]


def test_a_refusal_by_the_arming_sequence_is_named_and_sends_nothing():
    core = _core()
    _fresh(core, 1.0)
    core.monitors[1].heartbeat_at = 0.5  # 500 ms old
    frames, refusal = core.request_arm(1.0)
    assert frames == []
    assert refusal == 'arming refused: no heartbeat seen: node 1: last heartbeat 0.500 s ago'
    assert core.arming.phase is ArmPhase.REFUSED


def test_the_track_refusal_names_the_cart_and_the_limit():
    core = _core()
    cpr = core.config.cart.cpr
    count = round(0.5 * cpr / core.config.cart.cart_position(cpr))  # about 0.5 m
    _fresh(core, 1.0, count)
    x = core.config.cart.cart_position(count)
    assert core.request_arm(1.0)[1] == (
        f'arming refused: cart at {x:+.3f} m is outside the track limit +-0.38 m'
    )


# ------------------------------------------------------------ stalls


def test_a_stall_exactly_the_limit_is_excused_a_longer_one_faults_at_its_end():
    core = _armed(1.0)
    assert core.excuse(1.0, 1.125) == []  # the ride-through itself: excused
    assert core.arming.armed and core.stalled_s == 0.125
    frames = core.excuse(2.0, 2.25)
    assert len(frames) == 2 and not core.arming.armed
    assert (
        core.fault
        == 'bridge stalled 250 ms, more than stall_ride_through 125 ms (host overloaded?)'
    )
    assert core.fault_at == 2.25
    assert core.notices[-1] == ('error', f'FAULT: {core.fault}: zero torque, IDLE')


def test_old_stalls_are_forgotten_past_twice_the_longest_age_they_may_shorten():
    core = _core()  # cutoff: end - 2 (stall_ride_through + heartbeat_timeout) = end - 0.75
    core.excuse(1.0, 1.0625)
    core.excuse(1.75, 1.8125)  # cutoff 1.0625: the first ends on it, kept
    assert core.stalls == [(1.0, 1.0625), (1.75, 1.8125)]
    core.excuse(1.8125, 1.875)  # cutoff 1.125: the first is older, forgotten
    assert core.stalls == [(1.75, 1.8125), (1.8125, 1.875)]


# ------------------------------------------------------------ samples and faults


def test_the_sample_converts_both_velocities_and_reports_force_only_while_armed():
    core = _core()
    c = core.config
    _fresh(core, 1.0)
    core.monitors[0].vel_rev_s, core.monitors[1].vel_rev_s = 2.0, -0.5
    core.torque = 0.25
    s = core.sample(1.5)
    assert s.received_at == 1.5 and s.force_n == 0.0
    cart_vel = c.cart.cart_sign * 2.0 * 2 * math.pi * c.cart.r_pulley_m / c.cart.gear_ratio
    assert s.cart_vel == pytest.approx(cart_vel, rel=1e-12)
    assert s.pole_vel == pytest.approx(c.pole.pole_sign * -0.5 * 2 * math.pi, rel=1e-12)
    core.arming.phase = ArmPhase.ARMED
    assert core.sample(1.5).force_n == pytest.approx(c.cart.force_for_torque(0.25), rel=1e-12)


def test_faults_are_timed_at_now_and_a_bus_error_marks_the_bus_down():
    for act in ('estop', 'external', 'bus'):
        core = _armed(1.0)
        if act == 'estop':
            core.estop(1.5)
        elif act == 'external':
            core.external_fault(1.5, 'a second publisher')
        else:
            core.on_bus_error(1.5, 'send failed')
            assert core.bus_up is False and core.fault == 'bus error: send failed'
        assert core.fault_at == 1.5 and core.faults == 1


def test_error_frames_are_counted_and_bus_off_faults_at_its_time():
    core = _armed(1.0)
    warn = can.Message(arbitration_id=0x04, is_error_frame=True, data=bytes(8))
    core.on_frame(warn, 1.1)
    core.on_frame(warn, 1.2)
    assert core.error_frames == 2 and core.arming.armed
    core.on_frame(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8)), 1.3)
    assert core.error_frames == 3 and core.fault_at == 1.3
    assert core.fault == 'bus error: CAN controller bus-off (error frame)'


def test_disarm_says_what_it_was_and_an_interrupted_arm_says_why():
    core = _core()
    core.notices.clear()
    core.disarm(1.0)
    assert core.notices == [('info', 'disarm requested: zero torque, IDLE (was disarmed)')]
    core.arming.phase = ArmPhase.ARMING
    core.disarm(1.0)
    assert core.refusal == 'arming interrupted: disarm requested'


def test_a_version_reply_is_named_in_full():
    core = _core(protocol='auto')
    ver = can.Message(
        arbitration_id=(1 << 5) | 0x000, is_extended_id=False, data=bytes([3, 6, 2, 0, 0, 6, 10, 1])
    )
    assert core.on_frame(ver, 2.0) == ([], None)
    assert (
        core.version_seen == 'firmware 0.6.10-dev (CANSimple protocol 3, hardware 6.2.0) on node 1'
    )
    assert (core.rx, core.last_rx_at) == (1, 2.0)
    short = can.Message(
        arbitration_id=0x000, is_extended_id=False, data=bytes([3, 4, 0, 0, 0, 6, 8])
    )
    core.on_frame(short, 2.5)
    assert core.version_seen == 'firmware 0.6.8 (CANSimple protocol 3, hardware 4.0.0) on node 0'
    assert core.rx == 2
