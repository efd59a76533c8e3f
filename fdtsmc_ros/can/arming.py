"""Arming and disarming the drive as a pure state machine (no I/O, no sleeping).

Nothing energises on start. `ArmingSequence.request` returns the frames that arm the motor
axis: Clear_Errors on every watched axis, Set_Limits, Set_Controller_Mode(TORQUE_CONTROL,
PASSTHROUGH), Set_Input_Torque(0), Set_Axis_State(CLOSED_LOOP_CONTROL). The zero torque is
there because ODrive 0.5.x keeps input_torque across IDLE: a drive that dropped out while
pushing would resume pushing the moment it re-entered closed loop. The caller sends the
frames and keeps calling `update` with fresh `AxisMonitor`s. Only a heartbeat received after
the request, showing CLOSED_LOOP_CONTROL and no error, arms; torque must not be forwarded
before `armed` is True.

Heartbeats received within `settle_s` of the request are ignored: they may have been sent
before the drive processed Clear_Errors and would refuse on an error that is already gone.

Every refusal and every disarm returns `disarm_frames` (zero torque, then IDLE), so a
half-armed drive is never left in closed loop. The frames are those of the firmware
generation in ``ArmingConfig.protocol`` (``protocol.V05`` or ``V06``); zero torque and IDLE
are byte-identical in both, so the disarm is right even before the generation is known.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.axis_monitor import AxisMonitor


class ArmPhase(str, Enum):
    """Where arming stands: torque may be forwarded only in ARMED."""

    DISARMED = 'disarmed'
    ARMING = 'arming'
    ARMED = 'armed'
    REFUSED = 'refused'


class Refusal(str, Enum):
    """Why arming was refused or dropped, in words the operator reads in the log."""

    NO_HEARTBEAT = 'no heartbeat seen'
    AXIS_ERROR = 'axis error present'
    NOT_CONFIRMED = 'closed loop not confirmed within timeout'
    DROPPED_OUT = 'drive left closed loop while armed'


@dataclass(frozen=True)
class ArmStep:
    """What to do now: the phase reached and the frames to send, in order."""

    phase: ArmPhase
    frames: tuple[can.Message, ...] = ()
    refusal: Refusal | None = None
    detail: str = ''


@dataclass(frozen=True)
class ArmingConfig:
    """The nodes to arm and watch, the limits sent while arming, and its timeouts."""

    motor_node: int = 0
    watched_nodes: tuple[int, ...] = (0, 1)
    vel_limit_rev_s: float = 50.0
    current_limit_a: float = 10.0
    confirm_timeout_s: float = 0.5
    heartbeat_timeout_s: float = 0.25
    settle_s: float = 0.005
    protocol: p.Protocol = p.V05


def disarm_frames(motor_node: int, proto: p.Protocol = p.V05) -> tuple[can.Message, ...]:
    """Zero torque first (a drive left in torque mode keeps its last input), then IDLE."""
    return (
        proto.set_input_torque(motor_node, 0.0),
        proto.set_axis_state(motor_node, p.AxisState.IDLE),
    )


def arm_frames(cfg: ArmingConfig) -> tuple[can.Message, ...]:
    nodes = dict.fromkeys((*cfg.watched_nodes, cfg.motor_node))
    pr = cfg.protocol
    return (
        *(pr.clear_errors(n) for n in nodes),
        pr.set_limits(cfg.motor_node, cfg.vel_limit_rev_s, cfg.current_limit_a),
        pr.set_controller_mode(
            cfg.motor_node, p.ControlMode.TORQUE_CONTROL, p.InputMode.PASSTHROUGH
        ),
        pr.set_input_torque(cfg.motor_node, 0.0),
        pr.set_axis_state(cfg.motor_node, p.AxisState.CLOSED_LOOP_CONTROL),
    )


class ArmingSequence:
    """Arm request -> frames -> heartbeat confirmation -> armed, or a refusal with a reason."""

    def __init__(self, config: ArmingConfig | None = None) -> None:
        self.config = config or ArmingConfig()
        self.phase = ArmPhase.DISARMED
        self.requested_at: float | None = None
        self.last_refusal: ArmStep | None = None

    @property
    def armed(self) -> bool:
        return self.phase is ArmPhase.ARMED

    def _disarm_frames(self) -> tuple[can.Message, ...]:
        return disarm_frames(self.config.motor_node, self.config.protocol)

    def _error(self, error: int) -> str:
        return self.config.protocol.describe_error(error)

    def _nodes(self) -> Sequence[int]:
        return tuple(dict.fromkeys((self.config.motor_node, *self.config.watched_nodes)))

    def _refuse(self, reason: Refusal, detail: str) -> ArmStep:
        self.phase = ArmPhase.REFUSED
        step = ArmStep(ArmPhase.REFUSED, self._disarm_frames(), reason, detail)
        self.last_refusal = step
        return step

    def _drop(self, reason: Refusal, detail: str) -> ArmStep:
        """Armed, then an axis error or a state change: disarmed, sending the disarm frames."""
        self.phase = ArmPhase.DISARMED
        return ArmStep(ArmPhase.DISARMED, self._disarm_frames(), reason, detail)

    def request(self, now: float, monitors: Mapping[int, AxisMonitor]) -> ArmStep:
        """Start arming; refuses at once if any watched axis has no fresh heartbeat."""
        if self.phase in (ArmPhase.ARMING, ArmPhase.ARMED):
            return ArmStep(self.phase)
        cfg = self.config
        for node in self._nodes():
            mon = monitors.get(node)
            age = mon.heartbeat_age(now) if mon is not None else float('inf')
            if not age <= cfg.heartbeat_timeout_s:
                when = 'never' if age == float('inf') else f'{age:.3f} s ago'
                self.phase = ArmPhase.REFUSED
                step = ArmStep(
                    ArmPhase.REFUSED,
                    (),
                    Refusal.NO_HEARTBEAT,
                    f'node {node}: last heartbeat {when}',
                )
                self.last_refusal = step
                return step
        self.phase = ArmPhase.ARMING
        self.requested_at = now
        return ArmStep(ArmPhase.ARMING, arm_frames(cfg))

    def update(self, now: float, monitors: Mapping[int, AxisMonitor]) -> ArmStep:
        """Advance on new heartbeats or time; call after every heartbeat and on a timer."""
        if self.phase is ArmPhase.ARMING:
            return self._confirm(now, monitors)
        if self.phase is ArmPhase.ARMED:
            mon = monitors[self.config.motor_node]
            for node in self._nodes():
                if monitors[node].error:
                    return self._drop(
                        Refusal.AXIS_ERROR, f'node {node}: {self._error(monitors[node].error)}'
                    )
            if mon.state != p.AxisState.CLOSED_LOOP_CONTROL:
                return self._drop(
                    Refusal.DROPPED_OUT, f'state {p.state_name(mon.state)}{_procedure(mon)}'
                )
        return ArmStep(self.phase)

    def _confirm(self, now: float, monitors: Mapping[int, AxisMonitor]) -> ArmStep:
        cfg = self.config
        assert self.requested_at is not None
        after = self.requested_at + cfg.settle_s
        fresh = {
            n: m
            for n in self._nodes()
            if (m := monitors.get(n)) is not None
            and m.heartbeat_at is not None
            and m.heartbeat_at >= after
        }
        for node, mon in fresh.items():
            if mon.error:
                return self._refuse(Refusal.AXIS_ERROR, f'node {node}: {self._error(mon.error)}')
        motor = fresh.get(cfg.motor_node)
        if motor is not None and motor.state == p.AxisState.CLOSED_LOOP_CONTROL:
            self.phase = ArmPhase.ARMED
            return ArmStep(ArmPhase.ARMED)
        if now - self.requested_at > cfg.confirm_timeout_s:
            if motor is None:
                return self._refuse(
                    Refusal.NO_HEARTBEAT, f'node {cfg.motor_node}: no heartbeat since the request'
                )
            return self._refuse(
                Refusal.NOT_CONFIRMED,
                f'node {cfg.motor_node}: state {p.state_name(motor.state)}{_procedure(motor)} '
                f'after {now - self.requested_at:.3f} s',
            )
        return ArmStep(ArmPhase.ARMING)

    def disarm(self) -> ArmStep:
        """Always returns the disarm frames, whatever the phase (idempotent and safe)."""
        self.phase = ArmPhase.DISARMED
        return ArmStep(ArmPhase.DISARMED, self._disarm_frames())


def _procedure(mon: AxisMonitor) -> str:
    """', procedure result DISARMED' from a 0.6 heartbeat; '' otherwise."""
    if mon.procedure_result is None or mon.procedure_result == 0:
        return ''
    return f', procedure result {p.procedure_result_name(mon.procedure_result)}'
