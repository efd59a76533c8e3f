"""ODrive CANSimple frames of firmware 0.5.x and 0.6.x: table-driven encode/decode, strict checks.

The module-level functions (``encode``, ``decode``, ``heartbeat``, ...) are firmware 0.5.x
(ODrive v3.6), unchanged. Firmware 0.6.x (ODrive Pro, S1, Micro) has its own table
(``SPECS06``) and both generations are reached through one interface, ``Protocol``
(``V05``, ``V06``): what a bridge polls for counts, how it reads them, how errors are named.
``detect_firmware`` picks one from what the drive answered, and refuses what it does not know.

Arbitration id = node_id << 5 | cmd_id (standard 11-bit id), payloads little-endian,
floats IEEE-754 single. Every frame a drive sends is 8 bytes long in 0.5.x; commands are
encoded zero-padded to 8 bytes too (what ODrive's DBC file and its python-can examples
send). A received data frame must carry at least its payload and at most 8 bytes.

Decoding never trusts the wire: extended ids, error/FD frames, ids above 0x7FF, unknown
command ids, wrong DLC, non-finite floats and unknown enum values each raise `FrameError`
with a `FrameReason`, so that a bridge can count and report bad frames instead of crashing.

Speed: one precompiled `struct.Struct` per command, looked up in a dict; `decode` does one
dict lookup, one `unpack_from` and a range check.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from enum import Enum, IntEnum, IntFlag
import math
import struct
from typing import Any, Union, cast

import can

MAX_NODE_ID = 0x3F
MAX_STD_ID = 0x7FF
FRAME_DLC = 8
_F32_MAX = 3.4028234663852886e38


class Cmd(IntEnum):
    """CANSimple command ids (the low 5 bits of the arbitration id) used by this package."""

    HEARTBEAT = 0x001
    ESTOP = 0x002
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    GET_ENCODER_COUNT = 0x00A
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_TORQUE = 0x00E
    SET_LIMITS = 0x00F
    GET_IQ = 0x014
    REBOOT = 0x016
    GET_BUS_VOLTAGE_CURRENT = 0x017
    CLEAR_ERRORS = 0x018
    SET_LINEAR_COUNT = 0x019


class AxisState(IntEnum):
    """Axis.AxisState of firmware 0.5.x (5, sensorless control, was removed in 0.5.0)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13


class AxisError(IntFlag):
    """Axis.Error bits of firmware 0.5.x (union of 0.5.1 and 0.5.2+; values never moved)."""

    NONE = 0
    INVALID_STATE = 0x1
    DC_BUS_UNDER_VOLTAGE = 0x2
    DC_BUS_OVER_VOLTAGE = 0x4
    CURRENT_MEASUREMENT_TIMEOUT = 0x8
    BRAKE_RESISTOR_DISARMED = 0x10
    MOTOR_DISARMED = 0x20
    MOTOR_FAILED = 0x40
    SENSORLESS_ESTIMATOR_FAILED = 0x80
    ENCODER_FAILED = 0x100
    CONTROLLER_FAILED = 0x200
    POS_CTRL_DURING_SENSORLESS = 0x400
    WATCHDOG_TIMER_EXPIRED = 0x800
    MIN_ENDSTOP_PRESSED = 0x1000
    MAX_ENDSTOP_PRESSED = 0x2000
    ESTOP_REQUESTED = 0x4000
    HOMING_WITHOUT_ENDSTOP = 0x20000
    OVER_TEMP = 0x40000
    UNKNOWN_POSITION = 0x80000


class ControlMode(IntEnum):
    """Controller.ControlMode of firmware 0.5.x: Set_Controller_Mode's first field."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    """Controller.InputMode of firmware 0.5.x: Set_Controller_Mode's second field."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


def _describe_flags(error: int, flags: type[IntFlag]) -> str:
    """``error``'s set bits by their names in ``flags``, unknown ones as hex (both firmwares)."""
    if error == 0:
        return 'NONE'
    # Iterating a Flag yields its named members: a name is never None.
    names = [cast(str, f.name) for f in flags if f and error & f]
    unknown = error & ~sum(flags)
    if unknown:
        names.append(f'0x{unknown:X}')
    return '|'.join(names)


def describe_axis_error(error: int) -> str:
    """'WATCHDOG_TIMER_EXPIRED|ESTOP_REQUESTED' (unknown bits as hex) for diagnostics."""
    return _describe_flags(error, AxisError)


def state_name(state: int) -> str:
    try:
        return AxisState(state).name
    except ValueError:
        return f'UNKNOWN({state})'


class FrameReason(str, Enum):
    """Why a received frame was rejected; the bridge counts frames by these."""

    ERROR_FRAME = 'error frame'
    FD_FRAME = 'CAN FD frame'
    EXTENDED_ID = 'extended id'
    ID_RANGE = 'id out of 11-bit range'
    UNKNOWN_CMD = 'unknown command id'
    NOT_POLLABLE = 'RTR for a command that cannot be polled'
    BAD_DLC = 'wrong DLC'
    BAD_VALUE = 'value out of range'
    UNEXPECTED = 'unexpected frame'


class FrameError(ValueError):
    """A received frame that must not be acted upon; `reason` says which check failed."""

    def __init__(self, reason: FrameReason, detail: str = '') -> None:
        super().__init__(f'{reason.value}: {detail}' if detail else reason.value)
        self.reason = reason
        self.detail = detail


# ---------------------------------------------------------------- decoded records


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The drive's periodic Heartbeat: axis error and state, the bridge's liveness evidence."""

    node_id: int
    axis_error: int
    axis_state: int
    motor_flags: int = 0
    encoder_flags: int = 0
    controller_flags: int = 0


@dataclass(frozen=True, slots=True)
class Estop:
    """Estop to a node: the axis goes IDLE with ESTOP_REQUESTED latched."""

    node_id: int


@dataclass(frozen=True, slots=True)
class SetAxisState:
    """Set_Axis_State: ask the axis for a state (IDLE, CLOSED_LOOP_CONTROL, ...)."""

    node_id: int
    state: int


@dataclass(frozen=True, slots=True)
class EncoderEstimates:
    """Get_Encoder_Estimates reply: position (rev) and velocity (rev/s)."""

    node_id: int
    pos_rev: float
    vel_rev_s: float


@dataclass(frozen=True, slots=True)
class EncoderCount:
    """Get_Encoder_Count reply: raw counts, what the controller quantises from."""

    node_id: int
    shadow_count: int
    count_in_cpr: int


@dataclass(frozen=True, slots=True)
class SetControllerMode:
    """Set_Controller_Mode: control and input mode (torque passthrough for this rig)."""

    node_id: int
    control_mode: int
    input_mode: int


@dataclass(frozen=True, slots=True)
class SetInputTorque:
    """Set_Input_Torque: the effort command, in N m at the motor."""

    node_id: int
    torque_nm: float


@dataclass(frozen=True, slots=True)
class SetLimits:
    """Set_Limits: velocity (rev/s) and current (A) limits the drive enforces."""

    node_id: int
    vel_limit_rev_s: float
    current_limit_a: float


@dataclass(frozen=True, slots=True)
class Iq:
    """Get_Iq reply: commanded and measured motor current (A)."""

    node_id: int
    setpoint_a: float
    measured_a: float


@dataclass(frozen=True, slots=True)
class Reboot:
    """Reboot a node: the drive powers on afresh, its settings reset and encoders re-zeroed."""

    node_id: int


@dataclass(frozen=True, slots=True)
class BusVoltageCurrent:
    """Get_Bus_Voltage_Current reply: DC bus voltage (V) and current (A)."""

    node_id: int
    voltage_v: float
    current_a: float


@dataclass(frozen=True, slots=True)
class ClearErrors:
    """Clear_Errors: the axis's latched errors cleared (after an estop or a watchdog)."""

    node_id: int


@dataclass(frozen=True, slots=True)
class SetLinearCount:
    """Set_Linear_Count: the encoder's shadow count becomes ``count`` here (a zero, set)."""

    node_id: int
    count: int


@dataclass(frozen=True, slots=True)
class Poll:
    """An RTR frame asking `node_id` for the `Get_*` reply `cmd`."""

    node_id: int
    cmd: Cmd | Cmd06


Record = Union[
    Heartbeat,
    Estop,
    SetAxisState,
    EncoderEstimates,
    EncoderCount,
    SetControllerMode,
    SetInputTorque,
    SetLimits,
    Iq,
    Reboot,
    BusVoltageCurrent,
    ClearErrors,
    SetLinearCount,
    Poll,
    'Heartbeat06',
    'ClearErrors06',
    'Reboot06',
    'Version',
    'ErrorStatus',
    'SdoRequest',
    'SdoReply',
    'SetAbsolutePosition',
    'Torques',
    'Temperature',
]


# ---------------------------------------------------------------- value checks

# A frame's unpacked fields, as struct gives them.
Values = tuple[Any, ...]

_AXIS_STATES = frozenset(int(s) for s in AxisState)
_CONTROL_MODES = frozenset(int(m) for m in ControlMode)
_INPUT_MODES = frozenset(int(m) for m in InputMode)


def _finite(values: Values) -> str | None:
    for v in values:
        if not math.isfinite(v):
            return f'non-finite float {v!r}'
    return None


def _finite_nonneg(values: Values) -> str | None:
    bad = _finite(values)
    if bad is None and min(values) < 0.0:
        bad = f'negative limit {min(values)!r}'
    return bad


def _known_state(values: Values) -> str | None:
    return None if values[0] in _AXIS_STATES else f'unknown axis state {values[0]}'


def _heartbeat_check(values: Values) -> str | None:
    return None if values[1] in _AXIS_STATES else f'unknown axis state {values[1]}'


def _modes(values: Values) -> str | None:
    if values[0] not in _CONTROL_MODES:
        return f'unknown control mode {values[0]}'
    if values[1] not in _INPUT_MODES:
        return f'unknown input mode {values[1]}'
    return None


def _any(values: Values) -> str | None:
    return None


@dataclass(frozen=True)
class _Spec:
    cmd: Cmd | Cmd06
    layout: struct.Struct
    record: Callable[..., Record]
    check: Callable[[Values], str | None]
    pollable: bool
    from_drive: bool
    tail: bool = False  # trailing value bytes (SDO), passed to the record as bytes

    @property
    def n_values(self) -> int:
        return len(self.layout.unpack(bytes(self.layout.size)))


def _spec(
    cmd: Cmd | Cmd06,
    fmt: str,
    record: Callable[..., Record],
    check: Callable[[Values], str | None] = _any,
    pollable: bool = False,
    from_drive: bool = False,
) -> _Spec:
    return _Spec(cmd, struct.Struct(fmt), record, check, pollable, from_drive)


SPECS: dict[int, _Spec] = {
    s.cmd: s
    for s in (
        _spec(Cmd.HEARTBEAT, '<IBBBB', Heartbeat, _heartbeat_check, from_drive=True),
        _spec(Cmd.ESTOP, '<', Estop),
        _spec(Cmd.SET_AXIS_STATE, '<I', SetAxisState, _known_state),
        _spec(Cmd.GET_ENCODER_ESTIMATES, '<ff', EncoderEstimates, _finite, True, True),
        _spec(Cmd.GET_ENCODER_COUNT, '<ii', EncoderCount, _any, True, True),
        _spec(Cmd.SET_CONTROLLER_MODE, '<ii', SetControllerMode, _modes),
        _spec(Cmd.SET_INPUT_TORQUE, '<f', SetInputTorque, _finite),
        _spec(Cmd.SET_LIMITS, '<ff', SetLimits, _finite_nonneg),
        _spec(Cmd.GET_IQ, '<ff', Iq, _finite, True, True),
        _spec(Cmd.REBOOT, '<', Reboot),
        _spec(Cmd.GET_BUS_VOLTAGE_CURRENT, '<ff', BusVoltageCurrent, _finite, True, True),
        _spec(Cmd.CLEAR_ERRORS, '<', ClearErrors),
        _spec(Cmd.SET_LINEAR_COUNT, '<i', SetLinearCount),
    )
}

#: Commands a host expects to receive from a drive (telemetry); the rest are host commands.
FROM_DRIVE = frozenset(c for c, s in SPECS.items() if s.from_drive)
_N_VALUES = {c: s.n_values for c, s in SPECS.items()}
_PAD = bytes(FRAME_DLC)


def arbitration_id(node_id: int, cmd: int) -> int:
    if not 0 <= node_id <= MAX_NODE_ID:
        raise ValueError(f'node_id must be 0..{MAX_NODE_ID}, got {node_id}')
    return node_id << 5 | cmd


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node_id, cmd_id) of a standard id."""
    return arbitration_id >> 5, arbitration_id & 0x1F


def _rtr(node_id: int, cmd: int) -> can.Message:
    """An RTR request (DLC 0, set explicitly: python-can would otherwise infer it from data)."""
    return can.Message(
        arbitration_id=arbitration_id(node_id, cmd),
        is_extended_id=False,
        is_remote_frame=True,
        dlc=0,
    )


# ---------------------------------------------------------------- encoding


def _checked_pack(spec: _Spec, n_values: int, values: Values, head: Values) -> bytes:
    """``head`` packed by ``spec``; ``values`` (head, and an SDO's value bytes) checked first.

    Both firmwares' encoders refuse (ValueError) a count, a float32 or a value that the
    decoder's check for this command would reject, by this one sequence of checks.
    """
    name = spec.cmd.name
    if len(head) != n_values:
        raise ValueError(f'{name} takes {n_values} values, got {len(head)}')
    if any(isinstance(v, float) and not abs(v) <= _F32_MAX for v in head):
        raise ValueError(f'{name}: value not a finite float32: {values}')
    bad = spec.check(values)
    if bad is not None:
        raise ValueError(f'{name}: {bad}')
    try:
        return spec.layout.pack(*head)
    except struct.error as exc:
        raise ValueError(f'{name}: {exc}') from None


def encode(cmd: Cmd, node_id: int, *values: float | int) -> can.Message:
    """A data frame for `cmd` (zero-padded to 8 bytes); values are checked like received ones."""
    spec = SPECS[cmd]
    payload = _checked_pack(spec, _N_VALUES[cmd], values, values) + _PAD[spec.layout.size :]
    return can.Message(
        arbitration_id=arbitration_id(node_id, cmd),
        is_extended_id=False,
        dlc=FRAME_DLC,
        data=payload,
    )


def poll(cmd: Cmd, node_id: int) -> can.Message:
    """The RTR request for a 0.5 ``Get_*`` reply; refused for a command that cannot be polled."""
    if not SPECS[cmd].pollable:
        raise ValueError(f'{cmd.name} cannot be polled')
    return _rtr(node_id, cmd)


def estop(node_id: int) -> can.Message:
    return encode(Cmd.ESTOP, node_id)


def set_axis_state(node_id: int, state: AxisState | int) -> can.Message:
    return encode(Cmd.SET_AXIS_STATE, node_id, int(state))


def set_controller_mode(
    node_id: int,
    control_mode: int = ControlMode.TORQUE_CONTROL,
    input_mode: int = InputMode.PASSTHROUGH,
) -> can.Message:
    return encode(Cmd.SET_CONTROLLER_MODE, node_id, int(control_mode), int(input_mode))


def set_input_torque(node_id: int, torque_nm: float) -> can.Message:
    return encode(Cmd.SET_INPUT_TORQUE, node_id, float(torque_nm))


def set_limits(node_id: int, vel_limit_rev_s: float, current_limit_a: float) -> can.Message:
    return encode(Cmd.SET_LIMITS, node_id, float(vel_limit_rev_s), float(current_limit_a))


def clear_errors(node_id: int) -> can.Message:
    return encode(Cmd.CLEAR_ERRORS, node_id)


def reboot(node_id: int) -> can.Message:
    return encode(Cmd.REBOOT, node_id)


def set_linear_count(node_id: int, count: int) -> can.Message:
    return encode(Cmd.SET_LINEAR_COUNT, node_id, int(count))


def heartbeat(
    node_id: int,
    axis_error: int,
    axis_state: int,
    motor_flags: int = 0,
    encoder_flags: int = 0,
    controller_flags: int = 0,
) -> can.Message:
    return encode(
        Cmd.HEARTBEAT,
        node_id,
        int(axis_error),
        int(axis_state),
        motor_flags,
        encoder_flags,
        controller_flags,
    )


def encoder_estimates(node_id: int, pos_rev: float, vel_rev_s: float) -> can.Message:
    return encode(Cmd.GET_ENCODER_ESTIMATES, node_id, float(pos_rev), float(vel_rev_s))


def encoder_count(node_id: int, shadow_count: int, count_in_cpr: int) -> can.Message:
    return encode(Cmd.GET_ENCODER_COUNT, node_id, int(shadow_count), int(count_in_cpr))


def iq(node_id: int, setpoint_a: float, measured_a: float) -> can.Message:
    return encode(Cmd.GET_IQ, node_id, float(setpoint_a), float(measured_a))


def bus_voltage_current(node_id: int, voltage_v: float, current_a: float) -> can.Message:
    return encode(Cmd.GET_BUS_VOLTAGE_CURRENT, node_id, float(voltage_v), float(current_a))


# ---------------------------------------------------------------- decoding


def decode(
    msg: can.Message, *, nodes: Iterable[int] | None = None, cmds: Iterable[int] | None = None
) -> Record:
    """The typed record of a received frame, or `FrameError`.

    `nodes` and `cmds`, when given (ideally as frozensets), restrict what is acceptable:
    a frame from another node or of a command this receiver should never see raises
    FrameError(UNEXPECTED).
    """
    return _decode(msg, SPECS, nodes, cmds)


def _decode(
    msg: can.Message,
    specs: dict[int, _Spec],
    nodes: Iterable[int] | None,
    cmds: Iterable[int] | None,
) -> Record:
    if msg.is_error_frame:
        raise FrameError(FrameReason.ERROR_FRAME)
    if msg.is_fd:
        raise FrameError(FrameReason.FD_FRAME)
    arb = msg.arbitration_id
    if msg.is_extended_id:
        raise FrameError(FrameReason.EXTENDED_ID, f'0x{arb:08X}')
    if not 0 <= arb <= MAX_STD_ID:
        raise FrameError(FrameReason.ID_RANGE, f'0x{arb:X}')
    node_id = arb >> 5
    cmd = arb & 0x1F
    spec = specs.get(cmd)
    if spec is None:
        raise FrameError(FrameReason.UNKNOWN_CMD, f'cmd 0x{cmd:03X} from node {node_id}')
    if nodes is not None and node_id not in nodes:
        raise FrameError(FrameReason.UNEXPECTED, f'node {node_id}')
    if cmds is not None and cmd not in cmds:
        raise FrameError(FrameReason.UNEXPECTED, f'{spec.cmd.name} from node {node_id}')
    dlc = msg.dlc
    if msg.is_remote_frame:
        if not spec.pollable:
            raise FrameError(FrameReason.NOT_POLLABLE, spec.cmd.name)
        if not 0 <= dlc <= FRAME_DLC:
            raise FrameError(FrameReason.BAD_DLC, f'RTR {spec.cmd.name} DLC {dlc}')
        return Poll(node_id, spec.cmd)
    size = spec.layout.size
    if not size <= dlc <= FRAME_DLC or len(msg.data) < dlc:
        raise FrameError(
            FrameReason.BAD_DLC, f'{spec.cmd.name} DLC {dlc} (data {len(msg.data)}), need {size}..8'
        )
    values = spec.layout.unpack_from(msg.data)
    if spec.tail:  # SDO: the value's bytes follow the header, as many as the DLC says
        values = (*values, bytes(msg.data[size:dlc]))
    bad = spec.check(values)
    if bad is not None:
        raise FrameError(FrameReason.BAD_VALUE, f'{spec.cmd.name}: {bad}')
    return spec.record(node_id, *values)


# ---------------------------------------------------------------- bus budget


def frame_bits(dlc: int = FRAME_DLC, *, extended: bool = False, worst_case: bool = True) -> int:
    """Bits a classic CAN frame occupies on the wire, including the 3-bit interframe space.

    Stuff bits (one after every 5 equal bits, worst case one per 4 after the first) apply
    from SOF to the end of the CRC; 8 data bytes give 111 bits unstuffed, 135 worst case.
    """
    if not 0 <= dlc <= FRAME_DLC:
        raise ValueError(f'classic CAN DLC must be 0..8, got {dlc}')
    stuffed_region = (54 if extended else 34) + 8 * dlc  # SOF .. CRC
    fixed_tail = 1 + 2 + 7 + 3  # CRC delim, ACK, EOF, IFS
    stuff = (stuffed_region - 1) // 4 if worst_case else 0
    return stuffed_region + fixed_tail + stuff


def bus_load(
    frames_per_s: float, bitrate: float, dlc: int = FRAME_DLC, *, worst_case: bool = True
) -> float:
    """Fraction of the bus (0..1+) used by `frames_per_s` frames of `dlc` data bytes."""
    if bitrate <= 0:
        raise ValueError('bitrate must be positive')
    return frames_per_s * frame_bits(dlc, worst_case=worst_case) / bitrate


def bridge_bus_load(
    loop_hz: float,
    bitrate: float,
    *,
    n_axes: int = 2,
    rtr_polls: bool = True,
    heartbeat_hz: float = 10.0,
    estimates_hz: float = 100.0,
    worst_case: bool = True,
) -> float:
    """Fraction of the bus the bridge's traffic uses.

    Per period: one torque command and, per axis, a count reply (plus its DLC-0 RTR poll);
    per axis: the cyclic heartbeat and encoder estimates.
    """
    data_frames = loop_hz * (1 + n_axes) + n_axes * (heartbeat_hz + estimates_hz)
    load = bus_load(data_frames, bitrate, worst_case=worst_case)
    if rtr_polls:
        load += bus_load(loop_hz * n_axes, bitrate, 0, worst_case=worst_case)
    return load


# ================================================================ firmware 0.6.x
#
# Sources (checked 2025 for this module): ODrive's CAN protocol page for firmware 0.6
# (docs.odriverobotics.com/v/latest/manual/can-protocol.html), the DBC-generated
# can_simple_messages.hpp and odrive_enums.h of odriverobotics/ros_odrive (odrive_base/).
# What differs from 0.5.x here: 0x000 Get_Version; Heartbeat = u32 axis_error (ODriveError
# bits), u8 axis_state, u8 procedure_result, bit 0 of byte 6 trajectory_done; 0x003
# Get_Error = u32 active_errors, u32 disarm_reason; 0x004/0x005 RxSdo/TxSdo; Clear_Errors
# and Reboot take one u8; 0x019 is Set_Absolute_Position (f32 rev), not Set_Linear_Count;
# no Get_Encoder_Count (0x00A), so counts come from Get_Encoder_Estimates (rev x cpr).
# Host commands are sent with the DBC's lengths (Estop 0, Clear_Errors 1, Reboot 1, RxSdo
# 4 + value, the rest 8), drive frames are 8 bytes.


class Cmd06(IntEnum):
    """CANSimple command ids of firmware 0.6.x used by this package."""

    GET_VERSION = 0x000
    HEARTBEAT = 0x001
    ESTOP = 0x002
    GET_ERROR = 0x003
    RX_SDO = 0x004
    TX_SDO = 0x005
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_TORQUE = 0x00E
    SET_LIMITS = 0x00F
    GET_IQ = 0x014
    GET_TEMPERATURE = 0x015
    REBOOT = 0x016
    GET_BUS_VOLTAGE_CURRENT = 0x017
    CLEAR_ERRORS = 0x018
    SET_ABSOLUTE_POSITION = 0x019
    GET_TORQUES = 0x01C


class ODriveError(IntFlag):
    """ODrive.Error of firmware 0.6.x: Heartbeat axis_error and Get_Error's two fields."""

    NONE = 0
    INITIALIZING = 0x1
    SYSTEM_LEVEL = 0x2
    TIMING_ERROR = 0x4
    MISSING_ESTIMATE = 0x8
    BAD_CONFIG = 0x10
    DRV_FAULT = 0x20
    MISSING_INPUT = 0x40
    DC_BUS_OVER_VOLTAGE = 0x100
    DC_BUS_UNDER_VOLTAGE = 0x200
    DC_BUS_OVER_CURRENT = 0x400
    DC_BUS_OVER_REGEN_CURRENT = 0x800
    CURRENT_LIMIT_VIOLATION = 0x1000
    MOTOR_OVER_TEMP = 0x2000
    INVERTER_OVER_TEMP = 0x4000
    VELOCITY_LIMIT_VIOLATION = 0x8000
    POSITION_LIMIT_VIOLATION = 0x10000
    WATCHDOG_TIMER_EXPIRED = 0x1000000
    ESTOP_REQUESTED = 0x2000000
    SPINOUT_DETECTED = 0x4000000
    BRAKE_RESISTOR_DISARMED = 0x8000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


class ProcedureResult(IntEnum):
    """ODrive.ProcedureResult of firmware 0.6.x: the Heartbeat's third field."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15


#: Axis states of 0.6.x: those of 0.5.x plus ANTICOGGING_CALIBRATION (14).
AXIS_STATES_06 = frozenset((*(int(s) for s in AxisState), 14))
SDO_READ, SDO_WRITE = 0, 1


def describe_odrive_error(error: int) -> str:
    """'WATCHDOG_TIMER_EXPIRED|DRV_FAULT' (unknown bits as hex): 0.6's error bits, named."""
    return _describe_flags(error, ODriveError)


def procedure_result_name(result: int) -> str:
    try:
        return ProcedureResult(result).name
    except ValueError:
        return f'UNKNOWN({result})'


@dataclass(frozen=True, slots=True)
class Heartbeat06(Heartbeat):
    """0.6 Heartbeat: a ``Heartbeat`` (error bits are ``ODriveError``) with two more fields.

    A bridge that handles ``Heartbeat`` handles this one; the 0.5 flags stay 0.
    """

    procedure_result: int = 0
    trajectory_done: bool = False


@dataclass(frozen=True, slots=True)
class ClearErrors06(ClearErrors):
    """0.6 Clear_Errors: ``identify`` also blinks the drive's LED."""

    identify: int = 0


@dataclass(frozen=True, slots=True)
class Reboot06(Reboot):
    """0.6 Reboot: ``action`` 0 reboot, 1 save configuration, 2 erase configuration."""

    action: int = 0


@dataclass(frozen=True, slots=True)
class Version:
    """Get_Version reply (0.6): which protocol, board and firmware the drive runs."""

    node_id: int
    protocol_version: int
    hw_major: int
    hw_minor: int
    hw_variant: int
    fw_major: int
    fw_minor: int
    fw_revision: int
    fw_unreleased: int

    @property
    def fw(self) -> str:
        return f'{self.fw_major}.{self.fw_minor}.{self.fw_revision}' + (
            '-dev' if self.fw_unreleased else ''
        )

    @property
    def hw(self) -> str:
        return f'{self.hw_major}.{self.hw_minor}.{self.hw_variant}'

    def describe(self) -> str:
        return f'firmware {self.fw} on hardware {self.hw} (protocol {self.protocol_version})'


@dataclass(frozen=True, slots=True)
class ErrorStatus:
    """Get_Error reply (0.6): the errors active now and why the axis last disarmed."""

    node_id: int
    active_errors: int
    disarm_reason: int

    def describe(self) -> str:
        return (
            f'active {describe_odrive_error(self.active_errors)}, '
            f'disarm reason {describe_odrive_error(self.disarm_reason)}'
        )


@dataclass(frozen=True, slots=True)
class SdoRequest:
    """RxSdo (0.6): read (opcode 0) or write (1) the endpoint ``endpoint_id``."""

    node_id: int
    opcode: int
    endpoint_id: int
    value: bytes = b''


@dataclass(frozen=True, slots=True)
class SdoReply:
    """TxSdo (0.6): an endpoint's value (raw little-endian bytes; ``Endpoints`` types it)."""

    node_id: int
    endpoint_id: int
    value: bytes = b''


@dataclass(frozen=True, slots=True)
class SetAbsolutePosition:
    """Set_Absolute_Position (0.6): the axis's position estimate becomes ``pos_rev`` here."""

    node_id: int
    pos_rev: float


@dataclass(frozen=True, slots=True)
class Torques:
    """Get_Torques reply (0.6): target and estimated torque, N m."""

    node_id: int
    target_nm: float
    estimate_nm: float


@dataclass(frozen=True, slots=True)
class Temperature:
    """Get_Temperature reply (0.6): FET and motor temperature, deg C."""

    node_id: int
    fet_c: float
    motor_c: float


def _heartbeat06(node_id: int, error: int, state: int, result: int, flags: int) -> Heartbeat:
    return Heartbeat06(
        node_id, error, state, procedure_result=result, trajectory_done=bool(flags & 1)
    )


def _clear06(node_id: int, identify: int) -> ClearErrors06:
    return ClearErrors06(node_id, identify=identify)


def _reboot06(node_id: int, action: int) -> Reboot06:
    return Reboot06(node_id, action=action)


def _heartbeat06_check(values: Values) -> str | None:
    return None if values[1] in AXIS_STATES_06 else f'unknown axis state {values[1]}'


def _known_state06(values: Values) -> str | None:
    return None if values[0] in AXIS_STATES_06 else f'unknown axis state {values[0]}'


def _sdo_request_check(values: Values) -> str | None:
    if values[0] not in (SDO_READ, SDO_WRITE):
        return f'unknown SDO opcode {values[0]}'
    if values[0] == SDO_WRITE and not values[3]:
        return 'SDO write without a value'
    return None


def _sdo_request(node_id: int, opcode: int, endpoint_id: int, value: bytes) -> SdoRequest:
    return SdoRequest(node_id, opcode, endpoint_id, value)


def _sdo_reply(node_id: int, _r0: int, endpoint_id: int, _r1: int, value: bytes) -> SdoReply:
    return SdoReply(node_id, endpoint_id, value)


def _sdo_req_record(node_id: int, opcode: int, endpoint_id: int, _r: int, value: bytes) -> Record:
    return _sdo_request(node_id, opcode, endpoint_id, value)


SPECS06: dict[int, _Spec] = {
    s.cmd: s
    for s in (
        _spec(Cmd06.GET_VERSION, '<BBBBBBBB', Version, _any, True, True),
        _spec(Cmd06.HEARTBEAT, '<IBBBx', _heartbeat06, _heartbeat06_check, from_drive=True),
        _spec(Cmd06.ESTOP, '<', Estop),
        _spec(Cmd06.GET_ERROR, '<II', ErrorStatus, _any, True, True),
        _Spec(
            Cmd06.RX_SDO,
            struct.Struct('<BHB'),
            _sdo_req_record,
            _sdo_request_check,
            False,
            False,
            tail=True,
        ),
        _Spec(Cmd06.TX_SDO, struct.Struct('<BHB'), _sdo_reply, _any, False, True, tail=True),
        _spec(Cmd06.SET_AXIS_STATE, '<I', SetAxisState, _known_state06),
        _spec(Cmd06.GET_ENCODER_ESTIMATES, '<ff', EncoderEstimates, _finite, True, True),
        _spec(Cmd06.SET_CONTROLLER_MODE, '<ii', SetControllerMode, _modes),
        _spec(Cmd06.SET_INPUT_TORQUE, '<f', SetInputTorque, _finite),
        _spec(Cmd06.SET_LIMITS, '<ff', SetLimits, _finite_nonneg),
        _spec(Cmd06.GET_IQ, '<ff', Iq, _finite, True, True),
        _spec(Cmd06.GET_TEMPERATURE, '<ff', Temperature, _finite, True, True),
        _spec(Cmd06.REBOOT, '<B', _reboot06),
        _spec(Cmd06.GET_BUS_VOLTAGE_CURRENT, '<ff', BusVoltageCurrent, _finite, True, True),
        _spec(Cmd06.CLEAR_ERRORS, '<B', _clear06),
        _spec(Cmd06.SET_ABSOLUTE_POSITION, '<f', SetAbsolutePosition, _finite),
        _spec(Cmd06.GET_TORQUES, '<ff', Torques, _finite, True, True),
    )
}
FROM_DRIVE06 = frozenset(c for c, s in SPECS06.items() if s.from_drive)
#: DBC lengths of the host commands (the rest: 8 bytes, zero-padded).
_DLC06 = {Cmd06.ESTOP: 0, Cmd06.CLEAR_ERRORS: 1, Cmd06.REBOOT: 1}
#: Bytes that ``encode06`` sends, per SDO value type (flat_endpoints.json's type names).
SDO_FORMATS = {
    'bool': '<?',
    'uint8': '<B',
    'int8': '<b',
    'uint16': '<H',
    'int16': '<h',
    'uint32': '<I',
    'int32': '<i',
    'float': '<f',
}


def encode06(cmd: Cmd06, node_id: int, *values: float | int | bytes) -> can.Message:
    """A 0.6 data frame for ``cmd``, values checked as received ones are; DBC lengths."""
    spec = SPECS06[cmd]
    if spec.tail:
        head, tail = values[:-1], values[-1]
        if not isinstance(tail, bytes) or len(tail) > 4:
            raise ValueError(f'{cmd.name}: value must be 0..4 bytes, got {tail!r}')
    else:
        head, tail = values, b''
    payload = _checked_pack(spec, spec.n_values, values, head) + tail
    if cmd == Cmd06.TX_SDO:  # the drive's reply: 8 bytes
        payload = payload + _PAD[len(payload) :]
    elif not spec.tail:
        payload = (payload + _PAD)[: _DLC06.get(cmd, FRAME_DLC)]
    return can.Message(
        arbitration_id=arbitration_id(node_id, cmd),
        is_extended_id=False,
        dlc=len(payload),
        data=payload,
    )


def decode06(
    msg: can.Message, *, nodes: Iterable[int] | None = None, cmds: Iterable[int] | None = None
) -> Record:
    """The typed record of a received 0.6 frame, or ``FrameError`` (the checks of ``decode``)."""
    return _decode(msg, SPECS06, nodes, cmds)


def version06(
    node_id: int,
    fw: tuple[int, int, int],
    hw: tuple[int, int, int],
    protocol_version: int = 2,
    unreleased: int = 0,
) -> can.Message:
    """A Get_Version reply (the emulator's, and tests')."""
    return encode06(Cmd06.GET_VERSION, node_id, protocol_version, *hw, *fw, unreleased)


# ---------------------------------------------------------------- flat endpoints (SDO)


@dataclass(frozen=True)
class Endpoint:
    """One endpoint of a firmware's flat endpoint list: its id and value type."""

    name: str
    id: int
    type: str


class Endpoints:
    """A firmware's endpoints by name (from ODrive's flat_endpoints.json, for one fw and hw).

    Ids change between firmware versions and boards, so a table is only used on the drive
    whose Get_Version matches its ``fw_version`` and ``hw_version``.
    """

    def __init__(
        self, fw_version: str, hw_version: str, endpoints: dict[str, Endpoint], source: str = ''
    ) -> None:
        self.fw_version = fw_version
        self.hw_version = hw_version
        self.by_name = endpoints
        self.by_id = {e.id: e for e in endpoints.values()}
        self.source = source

    @classmethod
    def from_json(cls, data: dict[str, Any], source: str = '') -> Endpoints:
        eps = {}
        for name, e in data['endpoints'].items():
            if e.get('type') in SDO_FORMATS:
                eps[name] = Endpoint(name, int(e['id']), str(e['type']))
        return cls(str(data['fw_version']), str(data['hw_version']), eps, source)

    def matches(self, version: Version) -> bool:
        fw = f'{version.fw_major}.{version.fw_minor}.{version.fw_revision}'
        return fw == self.fw_version and version.hw == self.hw_version

    def __getitem__(self, name: str) -> Endpoint:
        try:
            return self.by_name[name]
        except KeyError:
            raise KeyError(
                f'endpoint {name!r} not in the flat endpoint list of firmware '
                f'{self.fw_version} (hw {self.hw_version})'
            ) from None

    def read(self, node_id: int, name: str) -> can.Message:
        """RxSdo read request for ``name`` (4 bytes: opcode, endpoint id, reserved)."""
        return encode06(Cmd06.RX_SDO, node_id, SDO_READ, self[name].id, 0, b'')

    def write(self, node_id: int, name: str, value: float | int | bool) -> can.Message:
        """RxSdo write of ``value`` to ``name``, packed as the endpoint's type."""
        ep = self[name]
        try:
            raw = struct.pack(SDO_FORMATS[ep.type], value)
        except struct.error as exc:
            raise ValueError(f'{name} ({ep.type}): {exc}') from None
        if ep.type == 'float' and not math.isfinite(float(value)):
            raise ValueError(f'{name}: not a finite float: {value!r}')
        return encode06(Cmd06.RX_SDO, node_id, SDO_WRITE, ep.id, 0, raw)

    def reply(self, node_id: int, name: str, value: float | int | bool) -> can.Message:
        """The drive's TxSdo answer carrying ``value`` (the emulator's)."""
        ep = self[name]
        return encode06(
            Cmd06.TX_SDO, node_id, 0, ep.id, 0, struct.pack(SDO_FORMATS[ep.type], value)
        )

    def value(self, reply: SdoReply | SdoRequest) -> tuple[str, float | int | bool]:
        """(endpoint name, typed value) of a TxSdo reply or an RxSdo write."""
        ep = self.by_id.get(reply.endpoint_id)
        if ep is None:
            raise KeyError(f'endpoint id {reply.endpoint_id} not in firmware {self.fw_version}')
        fmt = SDO_FORMATS[ep.type]
        size = struct.calcsize(fmt)
        if len(reply.value) < size:
            raise ValueError(f'{ep.name}: {len(reply.value)} value bytes, need {size}')
        v: float | int | bool = struct.unpack_from(fmt, reply.value)[0]
        return ep.name, v


#: The endpoints this package reads or writes, by role (names in 0.6's flat list).
ENDPOINT_ROLES = {
    'watchdog_timeout': 'axis0.config.watchdog_timeout',
    'enable_watchdog': 'axis0.config.enable_watchdog',
    'cpr': 'inc_encoder0.config.cpr',
    'current_limit': 'axis0.config.motor.current_soft_max',
    'current_hard_max': 'axis0.config.motor.current_hard_max',
    'torque_constant': 'axis0.config.motor.torque_constant',
    'vel_limit': 'axis0.controller.config.vel_limit',
    'node_id': 'axis0.config.can.node_id',
    'heartbeat_rate_ms': 'axis0.config.can.heartbeat_msg_rate_ms',
    'encoder_rate_ms': 'axis0.config.can.encoder_msg_rate_ms',
    'pos_estimate': 'axis0.pos_estimate',
}


def shipped_endpoints() -> list[Endpoints]:
    """The endpoint tables shipped in ``fdtsmc_ros/can/endpoints/`` (one per fw and hw)."""
    import importlib.resources
    import json

    out = []
    folder = importlib.resources.files('fdtsmc_ros.can').joinpath('endpoints')
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith('.json'):
            out.append(Endpoints.from_json(json.loads(entry.read_text()), entry.name))
    return out


def load_endpoints_file(path: str) -> Endpoints:
    """An endpoint table from a flat_endpoints.json the user supplies (another fw or board)."""
    import json

    with open(path, encoding='utf-8') as f:
        return Endpoints.from_json(json.load(f), path)


# ---------------------------------------------------------------- one interface, two firmwares


class UnsupportedFirmware(ValueError):
    """The drive's firmware is unknown or unsupported: the message says what was seen."""


@dataclass(frozen=True)
class Protocol:
    """One firmware generation's frames behind one interface (``V05``, ``V06``).

    What differs for a bridge: ``count_poll``/``counts`` (0.5: RTR Get_Encoder_Count and its
    int32 shadow_count; 0.6: RTR Get_Encoder_Estimates and round(pos_rev x cpr)),
    ``describe_error`` (AxisError vs ODriveError bits), the watchdog and estop bits, and
    ``endpoints`` (0.6 only, chosen by the drive's version) for SDO reads and writes.
    """

    firmware: str
    specs: dict[int, _Spec]
    from_drive: frozenset[int]
    count_cmd: int
    watchdog_error: int
    estop_error: int
    version: Version | None = None
    endpoints: Endpoints | None = None

    # -- host -> drive
    def decode(
        self,
        msg: can.Message,
        *,
        nodes: Iterable[int] | None = None,
        cmds: Iterable[int] | None = None,
    ) -> Record:
        return _decode(msg, self.specs, nodes, cmds)

    def poll(self, cmd: int, node_id: int) -> can.Message:
        spec = self.specs.get(cmd)
        if spec is None or not spec.pollable:
            raise ValueError(f'command 0x{cmd:03X} cannot be polled in firmware {self.firmware}')
        return _rtr(node_id, cmd)

    def count_poll(self, node_id: int) -> can.Message:
        """The RTR a bridge sends every period for an axis's position."""
        return self.poll(self.count_cmd, node_id)

    def counts(self, rec: Record, cpr: int) -> int | None:
        """The axis's count from the reply to ``count_poll`` (None for other records)."""
        if self.firmware == '0.5':
            return rec.shadow_count if isinstance(rec, EncoderCount) else None
        if isinstance(rec, EncoderEstimates):
            return round(rec.pos_rev * cpr)
        return None

    def estop(self, node_id: int) -> can.Message:
        return estop(node_id) if self.firmware == '0.5' else encode06(Cmd06.ESTOP, node_id)

    def set_axis_state(self, node_id: int, state: int) -> can.Message:
        if self.firmware == '0.5':
            return set_axis_state(node_id, state)
        return encode06(Cmd06.SET_AXIS_STATE, node_id, int(state))

    def set_controller_mode(
        self,
        node_id: int,
        control_mode: int = ControlMode.TORQUE_CONTROL,
        input_mode: int = InputMode.PASSTHROUGH,
    ) -> can.Message:
        if self.firmware == '0.5':
            return set_controller_mode(node_id, control_mode, input_mode)
        return encode06(Cmd06.SET_CONTROLLER_MODE, node_id, int(control_mode), int(input_mode))

    def set_input_torque(self, node_id: int, torque_nm: float) -> can.Message:
        if self.firmware == '0.5':
            return set_input_torque(node_id, torque_nm)
        return encode06(Cmd06.SET_INPUT_TORQUE, node_id, float(torque_nm))

    def set_limits(
        self, node_id: int, vel_limit_rev_s: float, current_limit_a: float
    ) -> can.Message:
        if self.firmware == '0.5':
            return set_limits(node_id, vel_limit_rev_s, current_limit_a)
        return encode06(Cmd06.SET_LIMITS, node_id, float(vel_limit_rev_s), float(current_limit_a))

    def clear_errors(self, node_id: int, identify: bool = False) -> can.Message:
        if self.firmware == '0.5':
            return clear_errors(node_id)
        return encode06(Cmd06.CLEAR_ERRORS, node_id, int(identify))

    def reboot(self, node_id: int) -> can.Message:
        return reboot(node_id) if self.firmware == '0.5' else encode06(Cmd06.REBOOT, node_id, 0)

    def set_zero(self, node_id: int) -> can.Message:
        """The axis's present position becomes count 0 (0.5 Set_Linear_Count, 0.6 Set_Abs_Pos)."""
        if self.firmware == '0.5':
            return set_linear_count(node_id, 0)
        return encode06(Cmd06.SET_ABSOLUTE_POSITION, node_id, 0.0)

    # -- drive -> host (the emulator's)
    def heartbeat(
        self,
        node_id: int,
        axis_error: int,
        axis_state: int,
        procedure_result: int = 0,
        trajectory_done: bool = False,
    ) -> can.Message:
        if self.firmware == '0.5':
            return heartbeat(node_id, axis_error, axis_state)
        return encode06(
            Cmd06.HEARTBEAT,
            node_id,
            int(axis_error),
            int(axis_state),
            int(procedure_result),
            int(trajectory_done),
        )

    def encoder_estimates(self, node_id: int, pos_rev: float, vel_rev_s: float) -> can.Message:
        if self.firmware == '0.5':
            return encoder_estimates(node_id, pos_rev, vel_rev_s)
        return encode06(Cmd06.GET_ENCODER_ESTIMATES, node_id, float(pos_rev), float(vel_rev_s))

    def iq(self, node_id: int, setpoint_a: float, measured_a: float) -> can.Message:
        if self.firmware == '0.5':
            return iq(node_id, setpoint_a, measured_a)
        return encode06(Cmd06.GET_IQ, node_id, float(setpoint_a), float(measured_a))

    def bus_voltage_current(self, node_id: int, voltage_v: float, current_a: float) -> can.Message:
        if self.firmware == '0.5':
            return bus_voltage_current(node_id, voltage_v, current_a)
        return encode06(Cmd06.GET_BUS_VOLTAGE_CURRENT, node_id, float(voltage_v), float(current_a))

    # -- naming
    def describe_error(self, error: int) -> str:
        return (
            describe_axis_error(error) if self.firmware == '0.5' else describe_odrive_error(error)
        )

    def describe(self) -> str:
        if self.version is not None:
            return f'CANSimple {self.firmware}: {self.version.describe()}'
        return f'CANSimple {self.firmware}' + (' (ODrive v3.6)' if self.firmware == '0.5' else '')

    def with_version(self, version: Version, endpoints: Endpoints | None) -> Protocol:
        return replace(self, version=version, endpoints=endpoints)


V05 = Protocol(
    '0.5',
    SPECS,
    FROM_DRIVE,
    Cmd.GET_ENCODER_COUNT,
    int(AxisError.WATCHDOG_TIMER_EXPIRED),
    int(AxisError.ESTOP_REQUESTED),
)
V06 = Protocol(
    '0.6',
    SPECS06,
    FROM_DRIVE06,
    Cmd06.GET_ENCODER_ESTIMATES,
    int(ODriveError.WATCHDOG_TIMER_EXPIRED),
    int(ODriveError.ESTOP_REQUESTED),
)
PROTOCOLS = {'0.5': V05, '0.6': V06}
PROTOCOL_CHOICES = ('auto', '0.5', '0.6')


def probe_frames(node_ids: Iterable[int]) -> list[can.Message]:
    """What ``detect_firmware`` needs answered: RTR Get_Version and Get_Encoder_Count.

    Sent to every node; each firmware ignores the other's: 0x000 is CANopen NMT in 0.5,
    0x00A does not exist in 0.6.
    """
    out = []
    for n in node_ids:
        for cmd in (Cmd06.GET_VERSION, Cmd.GET_ENCODER_COUNT):
            out.append(_rtr(n, cmd))
    return out


def detect_firmware(
    replies: Iterable[can.Message],
    node_ids: Iterable[int],
    requested: str = 'auto',
    endpoints: Iterable[Endpoints] | None = None,
) -> Protocol:
    """The protocol of the drive(s) from the frames received after ``probe_frames``.

    Positive evidence only: a Get_Version reply naming a supported 0.6 firmware (one whose
    endpoint list is known) gives ``V06`` with that table; a Get_Encoder_Count reply and no
    Get_Version reply gives ``V05``. Anything else raises ``UnsupportedFirmware`` with what
    was seen: silence, both kinds of reply, a version without an endpoint list, nodes that
    disagree, or a ``requested`` protocol ('0.5', '0.6') the drive does not speak.
    """
    if requested not in PROTOCOL_CHOICES:
        raise ValueError(f'protocol must be one of {PROTOCOL_CHOICES}, got {requested!r}')
    nodes = list(node_ids)
    tables = list(shipped_endpoints() if endpoints is None else endpoints)
    versions: dict[int, Version] = {}
    counted: set[int] = set()
    for msg in replies:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            continue
        node, cmd = split_id(msg.arbitration_id)
        if node not in nodes:
            continue
        if cmd == Cmd06.GET_VERSION and msg.dlc == FRAME_DLC:
            rec = decode06(msg)
            assert isinstance(rec, Version)
            versions[node] = rec
        elif cmd == Cmd.GET_ENCODER_COUNT and msg.dlc == FRAME_DLC:
            counted.add(node)
    found: dict[int, Protocol] = {}
    for n in nodes:
        if n in versions and n in counted:
            raise UnsupportedFirmware(
                f'node {n} answered both Get_Version (0.6) and Get_Encoder_Count (0.5): '
                'two devices share the node id, or an unknown firmware'
            )
        if n in versions:
            v = versions[n]
            if (v.fw_major, v.fw_minor) != (0, 6):
                raise UnsupportedFirmware(
                    f'node {n}: {v.describe()} is not supported (supported: 0.5.x, '
                    f'0.6 with a shipped endpoint list: {_supported(tables)})'
                )
            table = next((t for t in tables if t.matches(v)), None)
            if table is None:
                raise UnsupportedFirmware(
                    f'node {n}: {v.describe()}: no flat endpoint list for it (shipped: '
                    f"{_supported(tables)}); pass its flat_endpoints.json from ODrive's "
                    'release page, or update the drive to a supported firmware'
                )
            found[n] = V06.with_version(v, table)
        elif n in counted:
            found[n] = V05
        else:
            raise UnsupportedFirmware(
                f'node {n} answered neither Get_Version (0.6) nor Get_Encoder_Count (0.5): '
                'check the node id, the bitrate and that the drive is powered'
            )
    kinds = {p.firmware for p in found.values()}
    if len(kinds) > 1:
        raise UnsupportedFirmware(
            'the nodes run different firmware: '
            + ', '.join(f'node {n} {p.describe()}' for n, p in found.items())
        )
    proto = found[nodes[0]]
    if requested != 'auto' and requested != proto.firmware:
        raise UnsupportedFirmware(
            f'protocol {requested} was asked for but the drive speaks {proto.describe()}'
        )
    return proto


def _supported(tables: list[Endpoints]) -> str:
    return ', '.join(f'{t.fw_version} on hw {t.hw_version}' for t in tables) or 'none'


def probe_firmware(
    bus: can.BusABC,
    node_ids: Iterable[int],
    requested: str = 'auto',
    timeout_s: float = 0.3,
    endpoints: Iterable[Endpoints] | None = None,
    on_frame: Callable[[can.Message], None] | None = None,
) -> Protocol:
    """Send ``probe_frames`` on ``bus``, collect replies for ``timeout_s``, then detect.

    ``on_frame`` sees every frame received meanwhile (a bridge keeps its heartbeats).
    """
    import time

    nodes = list(node_ids)
    for probe in probe_frames(nodes):
        bus.send(probe)
    replies = []
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        got = bus.recv(timeout=left)
        if got is None:
            continue
        if on_frame is not None:
            on_frame(got)
        replies.append(got)
    return detect_firmware(replies, nodes, requested, endpoints)
