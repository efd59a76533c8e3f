"""The arming state machine and its refusals, driven with explicit times and fake heartbeats."""

import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingConfig, ArmingSequence, ArmPhase, Refusal, disarm_frames
from fdtsmc_ros.can.axis_monitor import AxisMonitor

pytestmark = pytest.mark.pure

CL, IDLE = p.AxisState.CLOSED_LOOP_CONTROL, p.AxisState.IDLE


def monitors(at: float | None = 0.0, state: int = IDLE, error: int = 0) -> dict:
    mons = {0: AxisMonitor(0), 1: AxisMonitor(1)}
    if at is not None:
        for n, mon in mons.items():
            mon.on_record(p.Heartbeat(n, error, state), at)
    return mons


def beat(mons: dict, node: int, at: float, state: int, error: int = 0) -> None:
    assert mons[node].on_record(p.decode(p.heartbeat(node, error, state)), at)


def test_arm_frames_in_order_then_confirm() -> None:
    seq = ArmingSequence(ArmingConfig(vel_limit_rev_s=40.0, current_limit_a=8.0))
    mons = monitors(at=0.95)
    step = seq.request(1.0, mons)
    assert step.phase is ArmPhase.ARMING and not seq.armed
    recs = [p.decode(m) for m in step.frames]
    assert recs == [
        p.ClearErrors(0),
        p.ClearErrors(1),
        p.SetLimits(0, 40.0, 8.0),
        p.SetControllerMode(0, 1, 1),
        p.SetInputTorque(0, 0.0),
        p.SetAxisState(0, 8),
    ]
    assert seq.update(1.05, mons).phase is ArmPhase.ARMING  # old heartbeats don't count
    beat(mons, 0, 1.002, CL, error=0x800)  # within settle: ignored
    assert seq.update(1.002, mons).phase is ArmPhase.ARMING
    beat(mons, 0, 1.1, CL)
    beat(mons, 1, 1.1, IDLE)
    step = seq.update(1.1, mons)
    assert step.phase is ArmPhase.ARMED and step.frames == () and seq.armed
    assert seq.request(1.2, mons).frames == ()  # already armed: nothing sent


def test_refused_without_any_heartbeat() -> None:
    seq = ArmingSequence()
    step = seq.request(1.0, monitors(at=None))
    assert step.phase is ArmPhase.REFUSED and step.refusal is Refusal.NO_HEARTBEAT
    assert step.frames == () and 'never' in step.detail and not seq.armed


def test_refused_with_stale_pole_heartbeat() -> None:
    mons = monitors(at=1.0)
    mons[1].heartbeat_at = 0.6
    step = ArmingSequence().request(1.0, mons)
    assert step.refusal is Refusal.NO_HEARTBEAT and 'node 1' in step.detail
    assert '0.400 s ago' in step.detail


@pytest.mark.parametrize(
    ('node', 'at', 'error'),
    [(0, 1.1, p.AxisError.WATCHDOG_TIMER_EXPIRED), (1, 1.05, p.AxisError.ENCODER_FAILED)],
)
def test_refused_on_axis_error_after_request(node: int, at: float, error: p.AxisError) -> None:
    """An error on the motor axis or on the pole's: refused, naming it, the motor disarmed."""
    seq = ArmingSequence()
    mons = monitors(at=0.9)
    seq.request(1.0, mons)
    beat(mons, node, at, IDLE, error=error)
    step = seq.update(at, mons)
    assert step.phase is ArmPhase.REFUSED and step.refusal is Refusal.AXIS_ERROR
    assert f'node {node}: {error.name}' in step.detail
    assert [p.decode(m) for m in step.frames] == [p.SetInputTorque(0, 0.0), p.SetAxisState(0, IDLE)]
    assert seq.last_refusal == step


def test_refused_when_state_not_confirmed_in_time() -> None:
    seq = ArmingSequence(ArmingConfig(confirm_timeout_s=0.5))
    mons = monitors(at=0.9)
    seq.request(1.0, mons)
    for k in range(1, 5):
        beat(mons, 0, 1.0 + 0.1 * k, IDLE)
        assert seq.update(1.0 + 0.1 * k, mons).phase is ArmPhase.ARMING
    step = seq.update(1.51, mons)
    assert step.refusal is Refusal.NOT_CONFIRMED and 'IDLE' in step.detail
    assert len(step.frames) == 2


def test_refused_when_heartbeat_stops_after_request() -> None:
    seq = ArmingSequence(ArmingConfig(confirm_timeout_s=0.3))
    mons = monitors(at=0.95)
    seq.request(1.0, mons)
    assert seq.update(1.29, mons).phase is ArmPhase.ARMING
    step = seq.update(1.31, mons)
    assert step.refusal is Refusal.NO_HEARTBEAT and 'since the request' in step.detail


def test_armed_drive_dropping_out_disarms() -> None:
    seq = ArmingSequence()
    mons = monitors(at=0.9)
    seq.request(1.0, mons)
    beat(mons, 0, 1.1, CL)
    assert seq.update(1.1, mons).phase is ArmPhase.ARMED
    beat(mons, 0, 1.2, IDLE)
    step = seq.update(1.2, mons)
    assert step.phase is ArmPhase.DISARMED and step.refusal is Refusal.DROPPED_OUT
    assert [m.arbitration_id for m in step.frames] == [0x00E, 0x007]


def test_armed_axis_error_disarms() -> None:
    seq = ArmingSequence()
    mons = monitors(at=0.9)
    seq.request(1.0, mons)
    beat(mons, 0, 1.1, CL)
    seq.update(1.1, mons)
    beat(mons, 1, 1.2, IDLE, error=p.AxisError.ENCODER_FAILED)
    step = seq.update(1.2, mons)
    assert step.refusal is Refusal.AXIS_ERROR and not seq.armed


def test_disarm_always_sends_zero_torque_then_idle() -> None:
    seq = ArmingSequence(ArmingConfig(motor_node=3, watched_nodes=(3, 4)))
    step = seq.disarm()
    assert step.phase is ArmPhase.DISARMED
    assert [(m.arbitration_id, bytes(m.data)) for m in step.frames] == [
        (0x06E, bytes(8)),
        (0x067, bytes([1, 0, 0, 0, 0, 0, 0, 0])),
    ]
    assert [p.decode(m) for m in disarm_frames(3)] == [p.decode(m) for m in step.frames]


def test_re_arm_after_refusal() -> None:
    seq = ArmingSequence()
    mons = monitors(at=0.9)
    seq.request(1.0, mons)
    beat(mons, 0, 1.1, IDLE, error=0x800)
    assert seq.update(1.1, mons).phase is ArmPhase.REFUSED
    step = seq.request(2.0, monitors(at=1.95))
    assert step.phase is ArmPhase.ARMING and len(step.frames) == 6


def test_monitor_ignores_other_nodes_and_commands() -> None:
    mon = AxisMonitor(0)
    assert not mon.on_record(p.Heartbeat(1, 0, 8), 1.0)
    assert not mon.on_record(p.SetInputTorque(0, 1.0), 1.0)
    assert mon.heartbeat_age(1.0) == float('inf') and mon.count is None
    assert mon.on_record(p.EncoderCount(0, (1 << 31) - 1, 0), 1.0)
    assert mon.on_record(p.EncoderCount(0, -(1 << 31), 0), 1.001)
    assert mon.count == 1 << 31 and mon.raw_count == -(1 << 31)
    assert mon.count_age(1.101) == pytest.approx(0.1)
