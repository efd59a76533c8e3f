"""The safety core's branches the other pure tests leave out (issue 20: 100 % branch coverage).

BridgeCore (configure, SDO, detection, arm results, a disarm mid-arm), the command gate
with no sequence number and AxisMonitor's helpers, each checked for its behaviour: the
frames sent (zero torque, then IDLE), the refusal or fault named, the state after. Simulated
time against the in-memory emulated drive: no wall clock, no ROS. `make coverage` measures
these with the other pure tests of the safety core (docs/design/testing.md).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from bridge_rig import BridgeRig
import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmPhase
from fdtsmc_ros.can.axis_monitor import AxisMonitor, CountUnwrapper
from fdtsmc_ros.can.bridge import BridgeCore, Request
from fdtsmc_ros.can.bridge_config import bridge_config
from fdtsmc_ros.can.command_gate import CommandGate

pytestmark = pytest.mark.pure

MOTOR = 0
ZERO = (p.set_input_torque(MOTOR, 0.0).arbitration_id, bytes(p.set_input_torque(MOTOR, 0.0).data))
IDLE_FRAME = p.set_axis_state(MOTOR, p.AxisState.IDLE)
IDLE = (IDLE_FRAME.arbitration_id, bytes(IDLE_FRAME.data))


def _ids(frames) -> list[tuple[int, bytes]]:
    return [(f.arbitration_id, bytes(f.data)) for f in frames]


def _is_sdo_reply(msg: can.Message) -> bool:
    return msg.arbitration_id & 0x1F == p.Cmd06.TX_SDO


# ---------------------------------------------------------------- configure and detection


def test_detect_refuses_while_a_node_is_silent_and_arming_is_refused() -> None:
    rig = BridgeRig('0.6', protocol='auto')
    rig.drop = lambda msg: msg.arbitration_id >> 5 == 1  # the pole drive says nothing
    assert rig.configure() is None
    assert rig.core.protocol_problem == 'no heartbeat from node(s) [1]'
    assert ('error', 'protocol unknown: no heartbeat from node(s) [1]') in rig.core.notices
    assert rig.core.tick(rig.t) == []  # nothing polled while the generation is unknown
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and refusal == 'arming refused: protocol unknown: no heartbeat ' + (
        'from node(s) [1]'
    )
    assert rig.core.arming.phase is ArmPhase.REFUSED
    assert not any(f.arbitration_id & 0x1F == p.Cmd.SET_AXIS_STATE for f in rig.to_drive)


def test_05_cannot_write_the_drive_watchdog_and_says_so() -> None:
    rig = BridgeRig(firmware='0.5', protocol='0.5', drive_watchdog_timeout=0.15)
    assert rig.core.configure_frames() == []
    level, text = rig.core.notices[-1]
    assert level == 'warn' and 'CANSimple 0.5 cannot write it' in text
    assert rig.core.configure_reads_done() is True  # nothing to wait for on 0.5
    assert rig.core.check_drive() == [] and rig.core.drive_problem is None


def test_an_endpoints_file_detects_an_unshipped_06_but_unanswered_reads_refuse_arming(
    tmp_path: Path,
) -> None:
    """An unshipped 0.6.11 detected from the user's endpoints_file; no SDO answer refuses.

    The drive then answers no SDO read, which leaves the cpr unchecked: arming is refused.
    """
    shipped = Path(p.__file__).parent / 'endpoints' / 'odrive_fw0.6.10_hw6.2.0.json'
    data = json.loads(shipped.read_text())
    data['fw_version'] = '0.6.11'
    own = tmp_path / 'flat_endpoints.json'
    own.write_text(json.dumps(data))
    rig = BridgeRig('0.6', protocol='auto', endpoints_file=str(own), emu={'fw_version': (0, 6, 11)})
    tables = rig.core.endpoint_tables()
    assert len(tables) == len(p.shipped_endpoints()) + 1 and tables[-1].source == str(own)
    assert rig.configure() == '0.6'
    assert rig.core.configure_reads_done() is False  # the emulator has no 0.6.11 table
    problem = rig.core.drive_problem
    assert problem == (
        'node 0 did not answer the SDO read of its cpr; '
        'node 1 did not answer the SDO read of its cpr'
    )
    texts = [t for _, t in rig.core.notices]
    assert any("drive's own watchdog is off" in t for t in texts)
    assert not any('current_soft_max' in n for n in rig.core.drive_notes)  # none read
    rig.run(0.2, effort=0.0)
    frames, refusal = rig.core.request_arm(rig.t)
    assert frames == [] and refusal == f'arming refused: drive settings: {problem}'


def test_configure_reads_done_only_once_every_sdo_read_is_answered() -> None:
    rig = BridgeRig('0.6', protocol='auto')
    rig.drop = _is_sdo_reply
    assert rig.configure() == '0.6'
    assert rig.core.configure_reads_done() is False
    assert rig.core.drive_problem is not None and 'did not answer' in rig.core.drive_problem
    rig.drop = lambda msg: False
    rig.send(rig.core.configure_frames())
    rig.run(0.02)
    assert rig.core.configure_reads_done() is True
    assert rig.core.check_drive() and rig.core.drive_problem is None


def test_a_drive_current_limit_below_the_bridge_clamp_is_warned() -> None:
    rig = BridgeRig('0.6', protocol='auto', emu={'current_limit_a': 4.0}, current_limit=8.0)
    assert rig.configure() == '0.6'
    assert 'node 0: current_soft_max 4 A' in rig.core.drive_notes
    warn = [t for lv, t in rig.core.notices if lv == 'warn' and 'limits the current' in t]
    assert warn == [
        'node 0: the drive limits the current to 4 A, below the bridge current_limit 8 A: '
        'the torque clamp assumes more than the drive gives'
    ]
    assert rig.core.drive_problem is None  # a warning, not a refusal


def test_sdo_replies_the_core_cannot_read_are_counted_never_stored() -> None:
    fixed = BridgeCore(bridge_config({'protocol': '0.6'}))  # no Get_Version: no table
    table = p.shipped_endpoints()[0]
    reply = table.reply(MOTOR, p.ENDPOINT_ROLES['cpr'], 500)
    assert fixed.on_frame(reply, 0.0) == ([], None)
    assert fixed.malformed[p.FrameReason.UNEXPECTED.value] == 1 and fixed.drive_values == {}
    rig = BridgeRig('0.6', protocol='auto')
    assert rig.configure() == '0.6'
    core = rig.core
    core.drive_values.clear()
    unknown = p.encode06(p.Cmd06.TX_SDO, MOTOR, 0, 0xFFFF, 0, bytes(4))
    cpr_id = table[p.ENDPOINT_ROLES['cpr']].id
    short = can.Message(  # a 4-byte reply: the cpr's value bytes missing
        arbitration_id=p.arbitration_id(MOTOR, p.Cmd06.TX_SDO),
        is_extended_id=False,
        data=bytes([0, cpr_id & 0xFF, cpr_id >> 8, 0]),
    )
    for msg in (unknown, short):
        assert core.on_frame(msg, rig.t) == ([], None)
    assert core.malformed[p.FrameReason.BAD_VALUE.value] == 2 and core.drive_values == {}


def test_describe_error_names_the_bits_of_the_generation_in_use() -> None:
    core = BridgeCore(bridge_config({'protocol': '0.5'}))
    assert 'MOTOR_FAILED' in core.describe_error(int(p.AxisError.MOTOR_FAILED))
    core06 = BridgeCore(bridge_config({'protocol': '0.6'}))
    assert 'DRV_FAULT' in core06.describe_error(int(p.ODriveError.DRV_FAULT))


# ---------------------------------------------------------------- arm results and disarm


def test_arm_result_through_every_phase_and_a_disarm_while_arming() -> None:
    rig = BridgeRig(firmware='0.5', protocol='0.5')
    core = rig.core
    assert core.arm_result() == (False, 'not armed (disarmed)')
    rig.run(0.2, effort=0.0)
    frames, refusal = core.request_arm(rig.t)
    assert refusal is None and core.arming.phase is ArmPhase.ARMING
    assert core.arm_result() is None  # pending
    # the operator disarms before the heartbeat confirmed: zero torque, IDLE, and the
    # request answered with why (the drive did get CLOSED_LOOP_CONTROL, so IDLE matters)
    rig.send(frames)
    out = core.disarm(rig.t, 'disarm requested')
    assert _ids(out) == [ZERO, IDLE]
    assert core.arming.phase is ArmPhase.DISARMED and core.torque == 0.0
    assert core.arm_result() == (False, 'arming interrupted: disarm requested')
    rig.run(0.2, effort=0.0)
    assert rig.emu.cart.state == p.AxisState.IDLE and rig.emu.cart.input_torque == 0.0
    # armed, then a fault: the result names the fault (refusal cleared by the arm)
    frames, refusal = core.request_arm(rig.t)
    rig.send(frames)
    rig.run(0.15, effort=0.0)
    assert core.arm_result() == (True, 'armed: CLOSED_LOOP_CONTROL confirmed in the heartbeat')
    assert _ids(core.external_fault(rig.t, 'second publisher')) == [ZERO, IDLE]
    assert core.arm_result() == (False, 'second publisher')


def test_request_finishes_once_with_its_result() -> None:
    req = Request('arm')
    assert (req.kind, req.ok, req.message, req.done.is_set()) == ('arm', False, '', False)
    req.finish(True, 'armed')
    assert req.done.is_set() and (req.ok, req.message) == (True, 'armed')


# ---------------------------------------------------------------- command gate, monitor


def test_gate_without_sequence_numbers_relies_on_the_match_count_alone() -> None:
    """No publication_sequence_number (None, or 0): accepted on the matched count alone.

    The sequence check resumes with the next numbered message; a second matched writer
    still faults.
    """
    a = bytes(range(16))
    gate = CommandGate('/effort_controller/commands')
    assert gate.bind([a], 1) is None
    assert gate.on_message(None, 1) == gate.on_message(0, 1)
    assert gate.on_message(None, 1).accept and gate.last_seq is None
    assert gate.on_message(5, 1).accept and gate.last_seq == 5
    assert gate.on_message(None, 1).accept and gate.last_seq == 5  # unnumbered: no change
    v = gate.on_message(5, 1)
    assert not v.accept and 'out of sequence (5 after 5)' in (v.fault or '')
    assert gate.bind([a], 1) is None
    v = gate.on_message(None, 2)
    assert not v.accept and v.fault == (
        '2 publishers matched on /effort_controller/commands while armed'
    )
    assert gate.bound is None and gate.rejected == gate.violations == 2


def test_count_unwrapper_reset_takes_the_next_reading_as_is() -> None:
    u = CountUnwrapper()
    assert u.update((1 << 31) - 1) == (1 << 31) - 1
    assert u.update(-(1 << 31)) == 1 << 31  # one count on, across the wrap
    u.reset()
    assert u.count is None
    assert u.update(-(1 << 31)) == -(1 << 31)  # no delta from before the reset


def test_is_closed_loop_needs_the_state_and_no_error() -> None:
    mon = AxisMonitor(MOTOR)
    assert not mon.is_closed_loop() and mon.heartbeat_age(1.0) == math.inf
    mon.on_heartbeat(p.Heartbeat(MOTOR, 0, p.AxisState.CLOSED_LOOP_CONTROL), 1.0)
    assert mon.is_closed_loop()
    mon.on_heartbeat(p.Heartbeat(MOTOR, 0x40, p.AxisState.CLOSED_LOOP_CONTROL), 1.1)
    assert not mon.is_closed_loop()
    mon.on_heartbeat(p.Heartbeat(MOTOR, 0, p.AxisState.IDLE), 1.2)
    assert not mon.is_closed_loop()
