"""CANSimple 0.5.x frames: byte layouts written out by hand, round trips, rejections, budget."""

import math
import struct

import can
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.axis_monitor import CountUnwrapper, int32_delta, wrap_int32

pytestmark = pytest.mark.ros

Z = '00 ' * 8


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text)


# (message, expected arbitration id, expected 8 data bytes) -- written from the spec by hand
LAYOUTS = [
    (p.heartbeat(3, 0x800, 8), 0x061, '00 08 00 00 08 00 00 00'),
    (p.heartbeat(0, 0x12345678, 1, 1, 2, 3), 0x001, '78 56 34 12 01 01 02 03'),
    (p.estop(0), 0x002, Z),
    (p.set_axis_state(1, p.AxisState.CLOSED_LOOP_CONTROL), 0x027, '08 00 00 00 00 00 00 00'),
    (p.set_axis_state(0, p.AxisState.IDLE), 0x007, '01 00 00 00 00 00 00 00'),
    (p.encoder_estimates(0, 1.5, -2.0), 0x009, '00 00 C0 3F 00 00 00 C0'),
    (p.encoder_count(1, -2, 499), 0x02A, 'FE FF FF FF F3 01 00 00'),
    (p.set_controller_mode(0), 0x00B, '01 00 00 00 01 00 00 00'),
    (
        p.set_controller_mode(2, p.ControlMode.POSITION_CONTROL, p.InputMode.TRAP_TRAJ),
        0x04B,
        '03 00 00 00 05 00 00 00',
    ),
    (p.set_input_torque(0, 0.25), 0x00E, '00 00 80 3E 00 00 00 00'),
    (p.set_input_torque(0, -0.0), 0x00E, '00 00 00 80 00 00 00 00'),
    (p.set_limits(0, 50.0, 10.0), 0x00F, '00 00 48 42 00 00 20 41'),
    (p.iq(0, 1.0, 0.5), 0x014, '00 00 80 3F 00 00 00 3F'),
    (p.reboot(2), 0x056, Z),
    (p.bus_voltage_current(0, 24.0, -1.0), 0x017, '00 00 C0 41 00 00 80 BF'),
    (p.clear_errors(1), 0x038, Z),
    (p.set_linear_count(0, 0x12345678), 0x019, '78 56 34 12 00 00 00 00'),
    (p.set_linear_count(63, -1), 0x7F9, 'FF FF FF FF 00 00 00 00'),
]


@pytest.mark.parametrize('msg, arb, data', LAYOUTS)
def test_exact_layout(msg: can.Message, arb: int, data: str) -> None:
    assert msg.arbitration_id == arb
    assert not msg.is_extended_id and not msg.is_remote_frame
    assert msg.dlc == 8
    assert bytes(msg.data) == hexbytes(data)


def test_every_command_has_a_layout_test() -> None:
    covered = {arb & 0x1F for _, arb, _ in LAYOUTS}
    assert covered == set(p.SPECS)


@pytest.mark.parametrize('msg, arb, data', LAYOUTS)
def test_round_trip(msg: can.Message, arb: int, data: str) -> None:
    rec = p.decode(msg)
    assert rec.node_id == arb >> 5
    again = p.encode(
        p.Cmd(arb & 0x1F),
        rec.node_id,
        *[getattr(rec, f) for f in rec.__dataclass_fields__ if f != 'node_id'],
    )
    assert bytes(again.data) == bytes(msg.data) and again.arbitration_id == arb


def test_decoded_values() -> None:
    assert p.decode(p.heartbeat(3, 0x800, 8)) == p.Heartbeat(3, 0x800, 8, 0, 0, 0)
    assert p.decode(p.encoder_count(1, -2, 499)) == p.EncoderCount(1, -2, 499)
    assert p.decode(p.set_limits(0, 50.0, 10.0)) == p.SetLimits(0, 50.0, 10.0)


def test_rtr_poll() -> None:
    msg = p.poll(p.Cmd.GET_ENCODER_COUNT, 1)
    assert msg.arbitration_id == 0x02A and msg.is_remote_frame and msg.dlc == 0
    assert len(msg.data) == 0
    assert p.decode(msg) == p.Poll(1, p.Cmd.GET_ENCODER_COUNT)
    # Some hosts poll with DLC 8, which the drive also answers.
    rtr8 = can.Message(arbitration_id=0x009, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert p.decode(rtr8) == p.Poll(0, p.Cmd.GET_ENCODER_ESTIMATES)
    with pytest.raises(ValueError):
        p.poll(p.Cmd.SET_INPUT_TORQUE, 0)


def test_short_host_commands_accepted() -> None:
    msg = can.Message(arbitration_id=0x007, is_extended_id=False, data=hexbytes('08000000'))
    assert p.decode(msg) == p.SetAxisState(0, 8)
    assert p.decode(
        can.Message(arbitration_id=0x018, is_extended_id=False, data=b'')
    ) == p.ClearErrors(0)


def _reason(msg: can.Message, **kw) -> p.FrameReason:
    with pytest.raises(p.FrameError) as info:
        p.decode(msg, **kw)
    return info.value.reason


def _data(arb: int, data: bytes, **kw) -> can.Message:
    return can.Message(arbitration_id=arb, is_extended_id=False, data=data, **kw)


NAN = struct.pack('<f', math.nan)
INF = struct.pack('<f', math.inf)


@pytest.mark.parametrize(
    'msg, reason',
    [
        (_data(0x00E, bytes(3)), p.FrameReason.BAD_DLC),  # torque needs 4
        (_data(0x001, bytes(7)), p.FrameReason.BAD_DLC),  # heartbeat is 8
        (_data(0x009, bytes(4)), p.FrameReason.BAD_DLC),
        (_data(0x009, NAN + bytes(4)), p.FrameReason.BAD_VALUE),
        (_data(0x009, bytes(4) + INF), p.FrameReason.BAD_VALUE),
        (_data(0x00E, NAN + bytes(4)), p.FrameReason.BAD_VALUE),
        (_data(0x00F, struct.pack('<ff', 1.0, -1.0)), p.FrameReason.BAD_VALUE),
        (_data(0x001, hexbytes('0000000005000000')), p.FrameReason.BAD_VALUE),  # state 5 is gone
        (_data(0x001, hexbytes('0000000063000000')), p.FrameReason.BAD_VALUE),
        (_data(0x007, struct.pack('<I', 99)), p.FrameReason.BAD_VALUE),
        (_data(0x00B, struct.pack('<ii', 7, 1)), p.FrameReason.BAD_VALUE),
        (_data(0x00B, struct.pack('<ii', 1, 42)), p.FrameReason.BAD_VALUE),
        (_data(0x01F, bytes(8)), p.FrameReason.UNKNOWN_CMD),
        (_data(0x003, bytes(8)), p.FrameReason.UNKNOWN_CMD),
        (
            can.Message(arbitration_id=0x00E, is_extended_id=True, data=bytes(8)),
            p.FrameReason.EXTENDED_ID,
        ),
        (_data(0x800, bytes(8), check=False), p.FrameReason.ID_RANGE),
        (_data(0x00E, b'', is_remote_frame=True, dlc=0), p.FrameReason.NOT_POLLABLE),
        (_data(0x00E, bytes(8), is_error_frame=True), p.FrameReason.ERROR_FRAME),
        (_data(0x00E, bytes(8), is_fd=True), p.FrameReason.FD_FRAME),
        (_data(0x00E, bytes(4), dlc=8, check=False), p.FrameReason.BAD_DLC),  # DLC > data
    ],
)
def test_malformed_frames_raise_frame_error(msg: can.Message, reason: p.FrameReason) -> None:
    assert _reason(msg) is reason


def test_frame_error_is_a_value_error_with_detail() -> None:
    with pytest.raises(ValueError, match='wrong DLC'):
        p.decode(_data(0x00E, bytes(3)))


def test_receiver_filters() -> None:
    hb = p.heartbeat(5, 0, 1)
    assert _reason(hb, nodes=frozenset({0, 1})) is p.FrameReason.UNEXPECTED
    assert _reason(p.set_input_torque(0, 1.0), cmds=p.FROM_DRIVE) is p.FrameReason.UNEXPECTED
    assert p.decode(p.heartbeat(1, 0, 1), nodes={0, 1}, cmds=p.FROM_DRIVE).node_id == 1
    assert {
        p.Cmd.HEARTBEAT,
        p.Cmd.GET_ENCODER_ESTIMATES,
        p.Cmd.GET_ENCODER_COUNT,
        p.Cmd.GET_IQ,
        p.Cmd.GET_BUS_VOLTAGE_CURRENT,
    } == p.FROM_DRIVE


@pytest.mark.parametrize(
    'make',
    [
        lambda: p.set_input_torque(0, math.nan),
        lambda: p.set_input_torque(0, math.inf),
        lambda: p.set_input_torque(0, 1e39),  # beyond float32
        lambda: p.set_input_torque(64, 0.0),  # node id is 6 bits
        lambda: p.set_axis_state(0, 5),
        lambda: p.set_limits(0, -1.0, 10.0),
        lambda: p.set_linear_count(0, 1 << 31),  # int32 overflow
        lambda: p.encode(p.Cmd.SET_LIMITS, 0, 1.0),  # missing a value
    ],
)
def test_encode_refuses_bad_values(make) -> None:
    with pytest.raises(ValueError):
        make()


@given(
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    st.integers(0, p.MAX_NODE_ID),
)
def test_float_round_trip_is_exact_for_float32(a: float, b: float, node: int) -> None:
    rec = p.decode(p.encoder_estimates(node, a, b))
    assert (rec.node_id, rec.pos_rev, rec.vel_rev_s) == (node, a, b)


@given(st.integers(-(1 << 31), (1 << 31) - 1), st.integers(-(1 << 31), (1 << 31) - 1))
def test_int32_round_trip(a: int, b: int) -> None:
    assert p.decode(p.encoder_count(7, a, b)) == p.EncoderCount(7, a, b)


# ---------------------------------------------------------------- malformed frames, as a property

# From the CANSimple 0.5 spec by hand (the LAYOUTS above): payload bytes a data frame must
# carry, its struct layout, and which commands an RTR may poll (the Get_* replies).
PAYLOAD = {
    0x001: '<IBBBB',
    0x002: '<',
    0x007: '<I',
    0x009: '<ff',
    0x00A: '<ii',
    0x00B: '<ii',
    0x00E: '<f',
    0x00F: '<ff',
    0x014: '<ff',
    0x016: '<',
    0x017: '<ff',
    0x018: '<',
    0x019: '<i',
}
POLLABLE = {0x009, 0x00A, 0x014, 0x017}
STATES = {int(s) for s in p.AxisState}


def _expected(cmd: int, node: int, data: bytes) -> p.Record | None:
    """The record a well-formed frame's payload stands for, or None for a bad value."""
    values = struct.unpack_from(PAYLOAD[cmd], data)
    finite = all(math.isfinite(v) for v in values if isinstance(v, float))
    if cmd == 0x001:
        return p.Heartbeat(node, *values) if values[1] in STATES else None
    if cmd == 0x007:
        return p.SetAxisState(node, *values) if values[0] in STATES else None
    if cmd == 0x00B:
        ok = values[0] in {int(m) for m in p.ControlMode}
        ok = ok and values[1] in {int(m) for m in p.InputMode}
        return p.SetControllerMode(node, *values) if ok else None
    if cmd == 0x00F:
        return p.SetLimits(node, *values) if finite and min(values) >= 0.0 else None
    make = {
        0x002: p.Estop,
        0x009: p.EncoderEstimates,
        0x00A: p.EncoderCount,
        0x00E: p.SetInputTorque,
        0x014: p.Iq,
        0x016: p.Reboot,
        0x017: p.BusVoltageCurrent,
        0x018: p.ClearErrors,
        0x019: p.SetLinearCount,
    }[cmd]
    return make(node, *values) if finite else None


def _structural(
    msg: can.Message, nodes: frozenset[int] | None, cmds: frozenset[int] | None
) -> set[p.FrameReason]:
    """Every documented reason that applies to this frame, apart from its values."""
    r = p.FrameReason
    out = set()
    arb = msg.arbitration_id
    node, cmd = arb >> 5, arb & 0x1F
    if msg.is_error_frame:
        out.add(r.ERROR_FRAME)
    if msg.is_fd:
        out.add(r.FD_FRAME)
    if msg.is_extended_id:
        out.add(r.EXTENDED_ID)
    if not 0 <= arb <= 0x7FF:
        out.add(r.ID_RANGE)
    if cmd not in PAYLOAD:
        out.add(r.UNKNOWN_CMD)
        return out
    if (nodes is not None and node not in nodes) or (cmds is not None and cmd not in cmds):
        out.add(r.UNEXPECTED)
    size = struct.calcsize(PAYLOAD[cmd])
    if msg.is_remote_frame:
        if cmd not in POLLABLE:
            out.add(r.NOT_POLLABLE)
        if not 0 <= msg.dlc <= 8:
            out.add(r.BAD_DLC)
    elif not (size <= msg.dlc <= 8 and len(msg.data) >= msg.dlc):
        out.add(r.BAD_DLC)
    return out


def _rare() -> st.SearchStrategy[bool]:
    return st.integers(0, 7).map(lambda i: i == 0)


PAYLOADS = st.one_of(
    st.binary(max_size=12),
    st.binary(min_size=8, max_size=16),
    st.sampled_from([hexbytes(d) for _, _, d in LAYOUTS]),
    st.tuples(st.floats(width=32), st.floats(width=32)).map(lambda ab: struct.pack('<ff', *ab)),
    st.tuples(st.integers(0, 15), st.integers(0, 15)).map(lambda ab: struct.pack('<ii', *ab)),
)


Frame = tuple[can.Message, frozenset[int] | None, frozenset[int] | None]


KINDS = ('data', 'remote', 'flagged', 'any id')


@st.composite
def received_frames(draw: st.DrawFn, kind: str) -> Frame:
    """Frames as a bus might deliver them, unchecked, of one ``kind`` of KINDS.

    A known or unknown command on a valid id with no flags (data) or as RTR (remote), with
    random flags (flagged), or on any id.
    """
    if kind == 'any id':  # anywhere, or either side of the 11-bit limit
        arb = draw(st.integers(-4, (1 << 29) + 4) | st.integers(0x7C0, 0x83F))
    else:
        cmd = draw(st.sampled_from([*PAYLOAD, 0x000, 0x003, 0x01F]))
        arb = draw(st.integers(0, p.MAX_NODE_ID)) << 5 | cmd
    data = draw(PAYLOADS)
    dlc = draw(st.one_of(st.none(), st.integers(-2, 16)))  # None: the data's length
    flags = kind == 'flagged'
    msg = can.Message(
        arbitration_id=arb,
        is_extended_id=flags and draw(_rare()),
        is_remote_frame=kind == 'remote' or (flags and draw(_rare())),
        is_error_frame=flags and draw(_rare()),
        is_fd=flags and draw(_rare()),
        dlc=dlc,
        data=data,
        check=False,
    )
    unfiltered = draw(st.integers(0, 3)) > 0  # a receiver's filters, now and then
    nodes = None if unfiltered else draw(st.frozensets(st.integers(0, p.MAX_NODE_ID), max_size=3))
    cmds = None if unfiltered else draw(st.frozensets(st.sampled_from(sorted(PAYLOAD)), max_size=5))
    return msg, nodes, cmds


@pytest.mark.parametrize('kind', KINDS)
@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(data=st.data())
def test_decode_gives_a_valid_record_or_the_documented_frame_error(
    kind: str, data: st.DataObject
) -> None:
    """Any frame: FrameError with a reason that applies, or the record the frame encodes.

    No other exception; no record from a frame whose DLC is outside its payload's size..8,
    whose data is shorter than its DLC, or that fails any other check the module lists.
    The record is built from the bytes within the DLC only.
    """
    msg, nodes, cmds = data.draw(received_frames(kind))
    node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
    reasons = _structural(msg, nodes, cmds)
    try:
        rec = p.decode(msg, nodes=nodes, cmds=cmds)
    except p.FrameError as exc:
        assert str(exc).startswith(exc.reason.value)
        if reasons:
            assert exc.reason in reasons, (msg, reasons, exc)
        else:
            assert exc.reason is p.FrameReason.BAD_VALUE and not msg.is_remote_frame, (msg, exc)
            size = struct.calcsize(PAYLOAD[cmd])
            assert _expected(cmd, node, bytes(msg.data[:size])) is None, (msg, exc)
        return
    assert not reasons, (msg, reasons, rec)
    if msg.is_remote_frame:
        assert rec == p.Poll(node, p.Cmd(cmd))
    else:
        size = struct.calcsize(PAYLOAD[cmd])
        want = _expected(cmd, node, bytes(msg.data[:size]))
        assert want is not None and rec == want, (msg, rec, want)


def test_describe_axis_error() -> None:
    assert p.describe_axis_error(0) == 'NONE'
    assert p.describe_axis_error(0x800) == 'WATCHDOG_TIMER_EXPIRED'
    assert p.describe_axis_error(0x4801) == 'INVALID_STATE|WATCHDOG_TIMER_EXPIRED|ESTOP_REQUESTED'
    assert p.describe_axis_error(0x100000) == '0x100000'
    assert p.AxisError.WATCHDOG_TIMER_EXPIRED == 0x800
    assert p.AxisState.CLOSED_LOOP_CONTROL == 8 and p.AxisState.IDLE == 1


# ---------------------------------------------------------------- int32 wrap


def test_wrap_helpers() -> None:
    assert wrap_int32(1 << 31) == -(1 << 31)
    assert wrap_int32(-(1 << 31) - 1) == (1 << 31) - 1
    assert int32_delta(-(1 << 31) + 5, (1 << 31) - 10) == 15
    assert int32_delta((1 << 31) - 10, -(1 << 31) + 5) == -15
    assert int32_delta(100, -100) == 200


def test_unwrapper_crosses_both_ways() -> None:
    u = CountUnwrapper()
    top = (1 << 31) - 10
    assert u.update(top) == top
    assert u.update(-(1 << 31) + 5) == top + 15  # wrapped forward
    assert u.update(-(1 << 31) + 5 + 1000) == top + 1015
    assert u.update(top - 3) == top - 3  # and back again
    u.reset()
    assert u.update(7) == 7


# ---------------------------------------------------------------- bus budget


def test_frame_bits_match_the_textbook_bounds() -> None:
    assert p.frame_bits(8) == 135 and p.frame_bits(8, worst_case=False) == 111
    assert p.frame_bits(0) == 55 and p.frame_bits(0, worst_case=False) == 47
    assert p.frame_bits(8, extended=True) == 160
    assert p.frame_bits(8, extended=True, worst_case=False) == 131
    with pytest.raises(ValueError):
        p.frame_bits(9)


def test_bus_load() -> None:
    assert 7400 < 1e6 / p.frame_bits(8) < 7410  # design: about 7400-9000
    assert 9000 < 1e6 / p.frame_bits(8, worst_case=False) < 9010
    assert p.bus_load(3000, 1_000_000) == pytest.approx(0.405)
    assert p.bus_load(3000, 500_000) == pytest.approx(0.81)
    # 1 kHz: 3000 data frames + 2 x (10 + 100) cyclic at 135 bits, 2000 RTR polls at 55 bits.
    assert p.bridge_bus_load(1000, 1_000_000) == pytest.approx((3220 * 135 + 2000 * 55) / 1e6)
    assert p.bridge_bus_load(1000, 1_000_000, rtr_polls=False) == pytest.approx(0.4347)


def test_can_layer_imports_without_ros() -> None:
    import subprocess
    import sys

    code = (
        'import sys, importlib\n'
        'for m in ("protocol", "axis_monitor", "arming", "rig_units", "buses", "bridge", '
        '"bridge_config", "command_gate"):\n'
        '    importlib.import_module("fdtsmc_ros.can." + m)\n'
        'print(sorted(k for k in sys.modules if k.split(".")[0] == "rclpy"))'
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == '[]'
