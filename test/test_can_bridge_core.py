"""The bridge's logic without ROS: BridgeCore against an in-memory emulated drive, simulated time.

Every period the test hands the core's frames to the emulator and the emulator's replies
back to the core, so watchdog reaction times are exact multiples of the period and the
numbers asserted here do not depend on the machine's load. Every test runs against the
emulated drive at firmware 0.5 (ODrive v3.6) and 0.6 (Pro, S1, Micro): the ``firmware``
fixture; the 0.6-only ones (detection, Get_Error, SDO) are at the end.
"""

from __future__ import annotations

from dataclasses import replace
import math

from bridge_rig import BridgeRig
import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmPhase
from fdtsmc_ros.can.axis_monitor import wrap_int32
from fdtsmc_ros.can.bridge import BridgeCore, BridgeRunner
from fdtsmc_ros.can.bridge_config import BUS_LOAD_WARNING, bridge_config
from fdtsmc_ros.model.encoder import wrap_angle
from fdtsmc_ros.params.rules import ParameterError

pytestmark = pytest.mark.pure

FIRMWARES = ('0.5', '0.6')
#: The emulator's motor failure (raise_axis_error's default), named by each firmware.
MOTOR_FAILED = {'0.5': 'MOTOR_FAILED', '0.6': 'DRV_FAULT'}


@pytest.fixture(autouse=True, params=FIRMWARES)
def firmware(request, monkeypatch) -> str:
    """Every test of this module once per firmware generation (BridgeRig's default)."""
    monkeypatch.setattr(BridgeRig, 'firmware', request.param)
    return request.param


def test_config_defaults_and_refusals() -> None:
    c = bridge_config({})
    assert (c.interface, c.channel, c.bitrate, c.nodes, c.rate_hz) == (
        'socketcan',
        'can0',
        1000000,
        (0, 1),
        500.0,
    )
    assert c.effort_timeout == pytest.approx(25 / 500.0)
    assert c.bus_load() == pytest.approx(0.2872, abs=1e-4)
    for bad in (
        {'pole_node': 0},
        {'torque_sign': 2},
        {'heartbeat_timeout': 0.1},
        {'rate_hz': 5000.0},
        {'cart_cpr': 0},
        {'pulley_radius': -1.0},
        {'nonsense': 1},
        {'encoder_timeout': float('nan')},
    ):
        with pytest.raises(ParameterError):
            bridge_config(bad)


def test_bus_load_logged_and_warned_above_70_percent() -> None:
    notices = []
    BridgeRunner(bridge_config({'rate_hz': 500.0}), on_notice=lambda *a: notices.append(a))
    low = BridgeRunner(bridge_config({'rate_hz': 500.0})).core.notices
    assert low[0][0] == 'info' and '28.7 %' in low[0][1]
    high_cfg = bridge_config({'rate_hz': 2000.0, 'bitrate': 500000})
    assert high_cfg.bus_load() > BUS_LOAD_WARNING
    level, text = BridgeRunner(high_cfg).core.notices[0]
    assert level == 'warn' and 'above 70 %' in text


def test_joint_sample_units_and_hanging_zero() -> None:
    rig = BridgeRig(angle=0.05)
    rig.run(0.1)
    s = rig.samples[0]
    # pole hung at count 0: upright is pi away, one count is 2 pi / 500 rad
    assert abs(s.pole_rad - 0.05) <= 2 * math.pi / 500
    assert s.cart_m == 0.0 and s.force_n == 0.0
    assert rig.samples[-1].pole_rad > s.pole_rad  # falling away from upright, +
    assert len(rig.samples) >= 45  # one sample per 2 ms period
    assert wrap_angle(2 * math.pi - 0.1) == pytest.approx(-0.1)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)


def test_nothing_energises_until_armed_and_torque_then_follows_force() -> None:
    rig = BridgeRig()
    rig.run(0.3, effort=4.0)
    assert not any(f.arbitration_id & 0x1F == p.Cmd.SET_INPUT_TORQUE for f in rig.to_drive)
    assert rig.emu.cart.state == p.AxisState.IDLE
    rig.arm(effort=4.0)
    rig.run(0.02, effort=4.0)
    assert rig.emu.cart.state == p.AxisState.CLOSED_LOOP_CONTROL
    assert rig.emu.cart.input_torque == pytest.approx(4.0 * 0.0125, rel=1e-6)
    assert rig.samples[-1].force_n == pytest.approx(4.0, rel=1e-6)
    rig.run(0.02, effort=100.0)  # clamped to torque_limit 0.3 Nm
    assert rig.emu.cart.input_torque == pytest.approx(0.3, rel=1e-6)
    rig.core.config = replace(rig.core.config, torque_limit=1.0, current_limit=2.0)
    rig.run(0.02, effort=-100.0)  # Kt * 2 A = 0.0613 Nm is lower
    assert rig.emu.cart.input_torque == pytest.approx(-2.0 * 8.27 / 270.0, rel=1e-5)


def test_torque_sign_parameter() -> None:
    rig = BridgeRig(torque_sign=-1)
    rig.arm(effort=2.0)
    rig.run(0.02, effort=2.0)
    assert rig.emu.cart.input_torque == pytest.approx(-0.025, rel=1e-6)


def test_refusals_before_any_frame_is_sent() -> None:
    rig = BridgeRig()
    frames, refusal = rig.core.request_arm(0.0)
    assert frames == [] and 'no fresh encoder counts' in refusal
    rig.run(0.2)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and 'no effort commands' in refusal


def test_refusal_on_a_persistent_axis_error() -> None:
    rig = BridgeRig()
    rig.emu.undervoltage()
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert refusal is None  # the heartbeat decides, after Clear_Errors
    rig.send(frames)
    rig.run(0.3, effort=0.0)
    assert rig.core.arming.phase is ArmPhase.REFUSED
    assert 'axis error present' in rig.core.refusal
    assert 'DC_BUS_UNDER_VOLTAGE' in rig.core.refusal
    assert rig.emu.cart.state == p.AxisState.IDLE


def test_refusal_without_heartbeat() -> None:
    rig = BridgeRig()
    rig.emu.config = replace(rig.emu.config, heartbeat_period_s=0.0)
    rig.emu._hb_every = 0
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and 'no heartbeat seen' in refusal


@pytest.mark.parametrize(
    'fault, reason',
    [
        ('effort', 'effort commands stale'),
        ('encoder-stall', 'encoder replies stale'),
        ('bus-off', 'drive silent'),
        ('drive-error', 'drive error: node 0: '),
    ],
)
def test_watchdogs_fault_to_idle_in_simulated_time(fault: str, reason: str, firmware) -> None:
    # the drive's watchdog is set at power-on (an endpoint written before closed loop)
    rig = BridgeRig(emu={'watchdog_enabled': True, 'watchdog_timeout_s': 0.06})
    rig.arm(effort=0.1)
    rig.run(0.1, effort=0.1)
    t_fault = rig.t
    effort = None if fault == 'effort' else 0.1
    if fault != 'effort':
        rig.emu.inject(fault)
    rig.run(0.2, effort=effort)
    assert rig.core.fault is not None and reason in rig.core.fault
    if fault == 'drive-error':
        assert MOTOR_FAILED[firmware] in rig.core.fault
    assert rig.idle_at is not None
    took = rig.idle_at - t_fault
    assert took < 0.100, (fault, took)
    assert rig.emu.cart.torque == 0.0
    if fault in ('effort', 'encoder-stall'):
        # limit 50 ms, plus at most two periods
        assert 0.048 <= took <= 0.056, took
        assert rig.emu.cart.input_torque == 0.0  # zero torque was sent before IDLE
    if fault == 'bus-off':
        assert rig.emu.cart.error & rig.emu.error_bit('watchdog')


def test_track_limit_fault() -> None:
    rig = BridgeRig()
    rig.arm(effort=2.0)
    t_cross = None
    for _ in range(1000):
        rig.step(2.0)
        if t_cross is None and rig.samples[-1].cart_m > 0.38:
            t_cross = rig.t
        if rig.core.fault:
            break
    assert 'past the track limit +-0.380 m' in rig.core.fault
    assert rig.idle_at is not None and rig.idle_at - t_cross <= 0.004


def test_malformed_frames_counted_never_raised() -> None:
    core = BridgeCore(bridge_config({}))
    bad = [
        can.Message(arbitration_id=0x1, is_extended_id=True, data=bytes(8)),
        can.Message(arbitration_id=0x00A, is_extended_id=False, dlc=3, data=bytes(3)),
        can.Message(arbitration_id=0x01D, is_extended_id=False, data=bytes(8)),
        p.encode(p.Cmd.GET_ENCODER_COUNT, 5, 1, 1),  # another node
        can.Message(
            arbitration_id=0x009, is_extended_id=False, data=bytes.fromhex('0000c07f00000000')
        ),  # NaN position
        p.set_input_torque(0, 1.0),  # a host command
    ]
    for msg in bad:
        assert core.on_frame(msg, 0.0) == ([], None)
    assert sum(core.malformed.values()) == len(bad)
    assert core.malformed[p.FrameReason.UNEXPECTED.value] == 2
    assert core.rx == 0


def test_count_wrap_keeps_the_cart_continuous(firmware) -> None:
    if firmware != '0.5':
        pytest.skip('0.5 only: an int32 shadow_count (0.6 counts are pos_estimate x cpr)')
    rig = BridgeRig()
    rig.run(0.05)
    rig.emu.handle(p.set_linear_count(0, (1 << 31) - 3))  # 3 counts below the int32 edge
    rig.run(0.02)
    before = rig.samples[-1].cart_m
    rig.emu.cart.count_offset += 10  # ten counts on, across the edge
    rig.run(0.01)
    assert wrap_int32(rig.emu.linear_count(0)) < 0  # the register wrapped
    count_m = 2 * math.pi * 0.0125 / 500
    assert rig.samples[-1].cart_m - before == pytest.approx(10 * count_m, abs=1.5 * count_m)


# ---------------------------------------------------------------- every path to zero/IDLE


def _torques(frames) -> list[float]:
    return [
        p.decode(f).torque_nm for f in frames if f.arbitration_id & 0x1F == p.Cmd.SET_INPUT_TORQUE
    ]


def _is_disarm(frames) -> bool:
    """Zero torque, then IDLE, in that order (arming.disarm_frames)."""
    ids = [(f.arbitration_id, bytes(f.data)) for f in frames]
    zero = (p.set_input_torque(0, 0.0).arbitration_id, bytes(p.set_input_torque(0, 0.0).data))
    idle = (
        p.set_axis_state(0, p.AxisState.IDLE).arbitration_id,
        bytes(p.set_axis_state(0, p.AxisState.IDLE).data),
    )
    return zero in ids and idle in ids and ids.index(zero) < ids.index(idle)


def test_torque_goes_out_with_the_effort_not_on_the_tick() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.5)
    ok, frames = rig.core.on_effort(2.0, rig.t + 0.0001)
    assert ok and _torques(frames) == pytest.approx([2.0 * 0.0125])
    assert _torques(rig.core.tick(rig.t + 0.0002)) == []  # the tick only polls
    ok, frames = BridgeCore(bridge_config({})).on_effort(2.0, 0.0)
    assert ok and frames == []  # disarmed: nothing


def test_nan_effort_rejected_and_the_watchdog_then_trips() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    for bad in (math.nan, math.inf, -math.inf):
        ok, frames = rig.core.on_effort(bad, rig.t)
        assert not ok and frames == []
    assert rig.core.rejected_efforts == 3
    t0 = rig.t
    for _ in range(40):  # only NaNs from here on: stale after 50 ms
        rig.core.on_effort(math.nan, rig.t)
        rig.step()
        if rig.core.fault:
            break
    assert 'effort commands stale' in rig.core.fault
    assert 0.048 <= rig.t - t0 <= 0.054
    assert rig.emu.cart.state == p.AxisState.IDLE and rig.emu.cart.input_torque == 0.0


def test_bus_off_error_frame_faults_other_error_frames_only_count() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    other = can.Message(arbitration_id=0x004, is_error_frame=True, dlc=8, data=bytes(8))
    assert rig.core.on_frame(other, rig.t) == ([], None)
    assert rig.core.arming.armed and rig.core.error_frames == 1
    busoff = can.Message(arbitration_id=0x040, is_error_frame=True, dlc=8, data=bytes(8))
    frames, sample = rig.core.on_frame(busoff, rig.t)
    assert sample is None and _is_disarm(frames)
    assert rig.core.fault == 'bus error: CAN controller bus-off (error frame)'
    assert not rig.core.arming.armed and rig.core.torque == 0.0


def test_heartbeat_lost_faults_after_its_timeout() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    last_hb = max(m.heartbeat_at for m in rig.core.monitors.values())
    rig.emu._hb_every = 0  # the drive keeps answering polls, no heartbeat
    rig.run(0.4, effort=0.1)
    assert rig.core.fault.startswith('heartbeat lost: node ')
    assert 0.25 < rig.core.fault_at - last_hb <= 0.25 + 2 * rig.core.config.period
    assert rig.emu.cart.state == p.AxisState.IDLE


def test_closed_loop_while_disarmed_gets_zero_torque_and_idle() -> None:
    rig = BridgeRig()
    rig.run(0.2, effort=0.0)
    # another host (or a lost IDLE frame) leaves the motor in closed loop, pushing
    rig.emu.handle(p.set_controller_mode(0, p.ControlMode.TORQUE_CONTROL, p.InputMode.PASSTHROUGH))
    rig.emu.handle(p.set_axis_state(0, p.AxisState.CLOSED_LOOP_CONTROL))
    rig.emu.handle(p.set_input_torque(0, 0.1))
    assert rig.emu.cart.state == p.AxisState.CLOSED_LOOP_CONTROL
    rig.run(0.15, effort=0.0)  # one heartbeat (100 ms) shows it
    assert rig.emu.cart.state == p.AxisState.IDLE and rig.emu.cart.input_torque == 0.0
    assert any('closed loop while disarmed' in t for _, t in rig.core.notices)
    assert rig.core.fault is None  # not a fault: nothing of ours was armed


def test_drive_leaving_closed_loop_while_armed_faults() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    rig.emu.handle(p.set_axis_state(0, p.AxisState.IDLE))  # e.g. someone else's IDLE
    rig.run(0.15, effort=0.1)
    assert rig.core.fault.startswith('drive left closed loop: state IDLE')
    assert not rig.core.arming.armed


def test_effort_is_not_forwarded_while_the_bus_thread_is_not_ticking() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    t = rig.core.loop_at + 0.051  # no tick for 51 ms: the bus thread is stuck
    ok, frames = rig.core.on_effort(3.0, t)
    assert ok and frames == []  # stored, but no torque feeds the drive's watchdog
    assert rig.core.fault is None  # judged by the next tick, after any excuse
    assert _is_disarm(rig.core.tick(t)) and rig.core.fault.startswith('drive silent')


def test_bus_down_and_track_limit_refuse_arming() -> None:
    rig = BridgeRig()
    rig.run(0.2, effort=0.0)
    rig.emu.cart.count_offset += round(0.4 / (2 * math.pi * 0.0125 / 500))
    rig.run(0.02, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and 'outside the track limit' in refusal
    rig.core.on_bus_error(rig.t, 'adapter gone')
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and refusal == 'arming refused: bus down'
    assert rig.core.watchdog(rig.t) == 'bus error: bus down'


def test_estop_disarm_and_external_fault_frames() -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    frames = rig.core.external_fault(rig.t, 'second publisher on /effort_controller/commands')
    assert _is_disarm(frames) and 'second publisher' in rig.core.fault
    rig.arm(effort=0.1)
    frames = rig.core.estop(rig.t)
    assert _is_disarm(frames)
    assert [f.arbitration_id for f in frames][-2:] == [
        p.arbitration_id(n, p.Cmd.ESTOP) for n in (0, 1)
    ]
    assert rig.core.fault == 'e-stop requested'
    assert _is_disarm(rig.core.disarm(rig.t))
    # a second fault while disarmed sends the frames again but keeps the first reason
    faults = rig.core.faults
    assert _is_disarm(rig.core.external_fault(rig.t, 'later'))
    assert rig.core.faults == faults and rig.core.fault == 'e-stop requested'
    rig.arm(effort=0.1)
    assert rig.core.request_arm(rig.t) == ([], None)  # already armed: nothing again


# ---------------------------------------------------------------- stall policy


def _stall(rig: BridgeRig, seconds: float, excuse: bool) -> None:
    """The bridge does not run for `seconds`; the drive does, and its frames queue up."""
    t0 = rig.t
    rig.emu.run_to(t0 + seconds)
    rig.t = t0 + seconds
    if excuse:
        rig.send(rig.core.excuse(t0, rig.t))
    sent, rig.emu.sent[:] = list(rig.emu.sent), []
    for _, msg in sent:  # the backlog is read before anything is judged
        rig.core.on_frame(msg, rig.t)


@pytest.mark.parametrize(
    'stall, excuse, trips',
    [
        (0.078, True, None),  # the 78 ms stall of the issue rides through
        (0.078, False, 'encoder replies stale'),  # every stall counted (ride-through 0)
        (0.150, True, 'bridge stalled 150 ms, more than stall_ride_through 100 ms'),
    ],
)
def test_a_stall_of_the_bridge_itself(
    stall: float, excuse: bool, trips: str | None, firmware: str
) -> None:
    if firmware == '0.6' and trips == 'encoder replies stale':
        # 0.6 sends Encoder_Estimates every 10 ms unasked: the backlog read after the stall
        # holds counts at most 10 ms old, so nothing is stale (0.5 answers polls only).
        trips = None
    rig = BridgeRig()
    rig.arm(effort=0.1)
    rig.run(0.05, effort=0.1)
    _stall(rig, stall, excuse)
    rig.step(0.1)
    if trips is None:
        assert rig.core.fault is None and rig.core.arming.armed
        rig.run(0.2, effort=0.1)  # and the watchdogs work again afterwards
        assert rig.core.arming.armed
        rig.run(0.1)  # no effort: stale after 50 ms, as ever
        assert 'effort commands stale' in rig.core.fault
    else:
        assert trips in rig.core.fault


def test_a_stall_never_hides_a_fault_seen_in_a_frame(firmware) -> None:
    rig = BridgeRig()
    rig.arm(effort=0.1)
    rig.emu.inject('drive-error')
    _stall(rig, 0.078, excuse=True)
    assert f'drive error: node 0: {MOTOR_FAILED[firmware]}' in rig.core.fault


def test_excused_time_is_capped_per_age() -> None:
    """Many short stalls in a row: no more than stall_ride_through comes off any age."""
    core = BridgeCore(bridge_config({'stall_ride_through': 0.05}))
    core.excuse(1.0, 1.03)
    core.excuse(1.05, 1.09)  # 70 ms excused in all, capped at 50
    assert core.age(0.99, 1.10) == pytest.approx(0.11 - 0.05)
    assert core.age(1.04, 1.10) == pytest.approx(0.06 - 0.04)
    assert core.age(None, 1.0) == math.inf
    assert BridgeCore(bridge_config({'stall_ride_through': 0.0})).age(0.5, 1.0) == 0.5
    assert core.excuse(2.0, 2.0) == [] and len(core.stalls) == 2  # nothing to excuse
    core.excuse(5.0, 5.02)  # the old ones are forgotten
    assert core.stalls == [(5.0, 5.02)] and core.stalled_s == pytest.approx(0.09)


def test_estimates_frames_update_the_monitor_but_make_no_sample() -> None:
    core = BridgeCore(bridge_config({}))
    assert core.on_frame(p.encoder_estimates(0, 1.5, -2.0), 0.1) == ([], None)
    assert core.monitors[0].vel_rev_s == pytest.approx(-2.0) and core.rx == 1


# ---------------------------------------------------------------- one publisher only


def test_command_gate_binds_one_writer_and_refuses_otherwise() -> None:
    from fdtsmc_ros.can.command_gate import CommandGate

    a, b = bytes(range(16)), bytes(range(1, 17))
    gate = CommandGate('/effort_controller/commands')
    assert gate.on_message(7, 3).accept  # unbound: nothing is forwarded
    for writers, matched in (([], 0), ([a, b], 2), ([a], 2), ([a, b], 1)):
        reason = gate.bind(writers, matched)
        assert reason is not None and 'exactly one' in reason and gate.bound is None
    assert gate.bind([a], 1) is None and gate.bound == a
    assert gate.on_message(10, 1).accept and gate.on_message(12, 1).accept  # gaps are fine
    v = gate.on_message(3, 1)  # another writer's numbering
    assert not v.accept and 'out of sequence (3 after 12)' in v.fault and gate.bound is None
    assert gate.bind([a], 1) is None
    v = gate.on_message(13, 2)
    assert not v.accept and '2 publishers matched' in v.fault
    assert gate.bind([a], 1) is None
    assert gate.check_graph([a], 1) is None and gate.check_graph([], 0) is None
    reason = gate.check_graph([a, b], 1)
    assert 'second publisher' in reason and b.hex() in reason and gate.bound is None
    assert gate.check_graph([a, b], 2) is None  # unbound: arming refuses instead
    assert gate.violations == 3


# ---------------------------------------------------------------- firmware 0.6 at configure


def _only_06(firmware: str) -> None:
    if firmware != '0.6':
        pytest.skip('firmware 0.6: Get_Version, Get_Error and SDO')


def test_auto_detects_each_firmware_and_polls_nothing_before(firmware: str) -> None:
    rig = BridgeRig(protocol='auto', emu={'watchdog_enabled': True, 'watchdog_timeout_s': 0.2})
    assert rig.core.protocol is None and rig.core.tick(0.0) == []  # nothing to poll yet
    frames, refusal = rig.core.request_arm(0.0)
    assert frames == [] and 'protocol unknown' in refusal
    assert rig.configure() == firmware
    assert rig.core.arming.config.protocol.firmware == firmware
    polled = {f.arbitration_id & 0x1F for f in rig.core.tick(rig.t)}
    assert polled == {p.Cmd.GET_ENCODER_COUNT if firmware == '0.5' else p.Cmd.GET_ENCODER_ESTIMATES}
    rig.arm(effort=1.0)  # and it drives the drive: torque follows the force
    rig.run(0.02, effort=1.0)
    assert rig.emu.cart.input_torque == pytest.approx(1.0 * 0.0125, rel=1e-6)
    if firmware == '0.6':
        assert rig.core.drive_problem is None
        assert 'node 0: cpr 500' in rig.core.drive_notes
        assert any('watchdog on, 0.2 s' in n for n in rig.core.drive_notes)


def test_a_fixed_protocol_the_drive_contradicts_is_refused(firmware: str) -> None:
    other = '0.6' if firmware == '0.5' else '0.5'
    rig = BridgeRig(protocol=other)
    assert rig.configure() is None
    assert f'protocol {other} was asked for' in rig.core.protocol_problem
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and 'protocol unknown' in refusal


@pytest.mark.parametrize(
    'fw, words', [((0, 6, 11), 'no flat endpoint list'), ((0, 7, 0), 'not supported')]
)
def test_an_unknown_06_version_never_arms(firmware: str, fw, words: str) -> None:
    _only_06(firmware)
    rig = BridgeRig(protocol='auto', emu={'fw_version': fw})
    assert rig.configure() is None
    version = '.'.join(map(str, fw))
    assert words in rig.core.protocol_problem and version in rig.core.protocol_problem
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and version in refusal
    assert not any(f.arbitration_id & 0x1F == p.Cmd.SET_AXIS_STATE for f in rig.to_drive)


def test_06_cpr_read_by_sdo_must_match(firmware: str) -> None:
    _only_06(firmware)
    rig = BridgeRig(protocol='auto', cart_cpr=2000)
    assert rig.configure() == '0.6'
    assert 'node 0 counts 500 per rev' in rig.core.drive_problem
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and 'drive settings: node 0 counts 500' in refusal


def test_06_drive_watchdog_written_by_sdo_at_configure(firmware: str) -> None:
    _only_06(firmware)
    rig = BridgeRig(protocol='auto', drive_watchdog_timeout=0.15)
    assert not rig.emu.cart.watchdog_enabled
    assert rig.configure() == '0.6'
    assert rig.emu.cart.watchdog_enabled
    assert rig.emu.cart.watchdog_timeout_s == pytest.approx(0.15, rel=1e-6)
    assert any('watchdog on, 0.15 s' in n for n in rig.core.drive_notes)
    assert not rig.emu.pole.watchdog_enabled  # the pole drive has no motor to stop


def test_06_get_error_logged_at_configure_and_after_a_fault(firmware: str) -> None:
    _only_06(firmware)
    rig = BridgeRig(protocol='auto')
    rig.emu.raise_axis_error(1)  # the pole drive: an old error, before configure
    rig.configure()
    texts = [t for _, t in rig.core.notices]
    assert any('node 1 Get_Error: active DRV_FAULT, disarm reason DRV_FAULT' in t for t in texts)
    rig.core.notices.clear()
    rig.arm(effort=0.1)
    rig.emu.inject('drive-error')
    rig.run(0.15, effort=0.1)
    assert 'drive error: node 0: DRV_FAULT' in rig.core.fault
    texts = [t for _, t in rig.core.notices]
    assert any('node 0 Get_Error: active DRV_FAULT, disarm reason DRV_FAULT' in t for t in texts)
    assert rig.core.monitors[0].disarm_reason == int(p.ODriveError.DRV_FAULT)


def test_06_heartbeat_fields_reach_the_monitor_and_a_refusal(firmware: str) -> None:
    _only_06(firmware)
    rig = BridgeRig()
    rig.run(0.2, effort=0.0)
    assert rig.core.monitors[0].procedure_result == p.ProcedureResult.SUCCESS
    rig.emu.cart.has_motor = False  # closed loop refused: procedure result INVALID_STATE
    frames, refusal = rig.core.request_arm(rig.t)
    assert refusal is None
    rig.send(frames)
    rig.run(0.7, effort=0.0)
    assert rig.core.arming.phase is ArmPhase.REFUSED
    assert 'procedure result INVALID_STATE' in rig.core.refusal
