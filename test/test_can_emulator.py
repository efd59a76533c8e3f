"""The emulated ODrive in simulated time on a python-can virtual bus."""
import argparse
from dataclasses import replace
import itertools
import math
import threading

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmingSequence, ArmPhase
from fdtsmc_ros.can.axis_monitor import AxisMonitor
from fdtsmc_ros.can.emulator import EmulatorConfig, OdriveEmulator, main, parse_fault
from fdtsmc_ros.can.rig_units import RigGeometry, clamp_torque

CL, IDLE = p.AxisState.CLOSED_LOOP_CONTROL, p.AxisState.IDLE
_channels = itertools.count()


class Rig:
    """An emulator and a host on one private virtual channel, with the host's monitors."""

    def __init__(self, **cfg) -> None:
        channel = f'emu-test-{next(_channels)}'
        self.drive_bus = can.Bus(interface='virtual', channel=channel)
        self.host = can.Bus(interface='virtual', channel=channel)
        self.emu = OdriveEmulator(self.drive_bus, replace(EmulatorConfig(), **cfg),
                                  log_sent=True)
        self.mons = {0: AxisMonitor(0), 1: AxisMonitor(1)}
        self.received: list[tuple[float, p.Record]] = []

    def send(self, *msgs: can.Message) -> None:
        for msg in msgs:
            self.host.send(msg)

    def run(self, t: float, feed_every: float = 0.0) -> None:
        """Advance to t in 1 ms steps, reading replies; optionally poll counts to feed."""
        next_feed = self.emu.t
        while self.emu.t < t - 1e-9:
            if feed_every and self.emu.t >= next_feed - 1e-9:
                self.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0),
                          p.poll(p.Cmd.GET_ENCODER_COUNT, 1))
                next_feed += feed_every
            self.emu.advance(self.emu.t + 0.001)
            self.drain()

    def drain(self) -> None:
        while (msg := self.host.recv(0.0)) is not None:
            rec = p.decode(msg)
            self.received.append((self.emu.t, rec))
            self.mons[rec.node_id].on_record(rec, self.emu.t)

    def of(self, kind: type, node: int | None = None) -> list[tuple[float, p.Record]]:
        return [(t, r) for t, r in self.received
                if isinstance(r, kind) and (node is None or r.node_id == node)]

    def arm(self) -> None:
        seq = ArmingSequence()
        self.run(self.emu.t + 0.15)
        self.send(*seq.request(self.emu.t, self.mons).frames)
        for _ in range(300):
            self.run(self.emu.t + 0.001)
            step = seq.update(self.emu.t, self.mons)
            if step.phase is not ArmPhase.ARMING:
                break
        assert step.phase is ArmPhase.ARMED, step

    def close(self) -> None:
        self.drive_bus.shutdown()
        self.host.shutdown()


@pytest.fixture
def rig_factory():
    rigs = []

    def make(**cfg) -> Rig:
        rigs.append(Rig(**cfg))
        return rigs[-1]
    yield make
    for rig in rigs:
        rig.close()


def test_cyclic_periods_in_simulated_time(rig_factory) -> None:
    rig = rig_factory()
    rig.emu.advance(1.0)
    sent = rig.emu.sent
    hb0 = [t for t, m in sent if m.arbitration_id == 0x001]
    hb1 = [t for t, m in sent if m.arbitration_id == 0x021]
    est0 = [t for t, m in sent if m.arbitration_id == 0x009]
    assert hb0 == pytest.approx([0.1 * k for k in range(1, 11)])
    assert hb1 == hb0
    assert len(est0) == 100
    assert [b - a for a, b in zip(est0, est0[1:])] == pytest.approx([0.01] * 99)
    rig.drain()
    assert len(rig.of(p.Heartbeat)) == 20
    assert all(r.axis_state == IDLE and r.axis_error == 0 for _, r in rig.of(p.Heartbeat))


def test_counts_answer_rtr_with_rig_geometry(rig_factory) -> None:
    # Pole upright (theta 0) while count 0 is hanging: half a turn, -250 of 500 counts.
    rig = rig_factory(initial_state=(0.0, 0.0, 0.1, 0.0), pole_zero_angle=math.pi)
    rig.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0), p.poll(p.Cmd.GET_ENCODER_COUNT, 1))
    rig.emu.advance(0.0)
    rig.drain()
    counts = {r.node_id: r for _, r in rig.of(p.EncoderCount)}
    # cart: 0.1 m / (2 pi 0.0125 m) * 500 counts = 636.6 -> 637 (count 0 spans -0.5..0.5)
    assert counts[0] == p.EncoderCount(0, 637, 137)
    assert counts[1] == p.EncoderCount(1, -250, 250)


def test_counts_start_at_zero_and_estimates_agree(rig_factory) -> None:
    rig = rig_factory()
    rig.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 1), p.poll(p.Cmd.GET_ENCODER_ESTIMATES, 1))
    rig.emu.advance(0.0)
    rig.drain()
    assert [r for _, r in rig.received] == [p.EncoderCount(1, 0, 0),
                                            p.EncoderEstimates(1, 0.0, 0.0)]


def test_torque_ignored_when_idle(rig_factory) -> None:
    rig = rig_factory()
    rig.send(p.set_controller_mode(0), p.set_input_torque(0, 0.2))
    rig.run(0.5)
    assert rig.emu.cart.torque == 0.0
    assert abs(rig.emu.x[2]) < 1e-9 and abs(rig.emu.x[3]) < 1e-9
    assert rig.mons[0].state == IDLE


def test_torque_ignored_in_closed_loop_without_torque_mode(rig_factory) -> None:
    rig = rig_factory()
    rig.run(0.15)
    rig.send(p.set_axis_state(0, CL), p.set_input_torque(0, 0.2))
    rig.run(0.4)
    assert rig.mons[0].state == CL
    assert rig.emu.cart.control_mode == p.ControlMode.POSITION_CONTROL
    assert rig.emu.cart.torque == 0.0 and abs(rig.emu.x[2]) < 1e-9


def test_armed_torque_moves_the_cart_with_pulley_force(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    x0 = rig.emu.x.copy()
    rig.send(p.set_input_torque(0, 0.01))
    rig.run(rig.emu.t + 0.002)
    assert rig.emu.cart.torque == pytest.approx(0.01, rel=1e-6)
    assert rig.emu.cart_force() == pytest.approx(0.01 / 0.0125, rel=1e-6)  # F = tau G / r
    rig.run(rig.emu.t + 0.1)
    assert rig.emu.x[2] > x0[2] + 1e-3
    rig.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0))
    rig.run(rig.emu.t + 0.001)
    expected = round(rig.emu.x[2] / (2 * math.pi * 0.0125) * 500)
    assert rig.of(p.EncoderCount, 0)[-1][1].shadow_count == pytest.approx(expected, abs=1)


def test_current_limit_clamps_torque(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    kt = 8.27 / 270
    rig.send(p.set_limits(0, 50.0, 1.0), p.set_input_torque(0, 5.0))
    rig.run(rig.emu.t + 0.002)
    assert rig.emu.cart.torque == pytest.approx(kt * 1.0)
    rig.send(p.poll(p.Cmd.GET_IQ, 0))
    rig.run(rig.emu.t + 0.001)
    assert rig.of(p.Iq, 0)[-1][1].measured_a == pytest.approx(1.0, rel=1e-6)


def test_watchdog_expiry_sets_0x800_and_idle(rig_factory) -> None:
    rig = rig_factory(watchdog_enabled=True, watchdog_timeout_s=0.1)
    rig.run(0.3, feed_every=0.01)
    assert rig.mons[0].error == 0                              # fed: no expiry
    rig.arm()
    rig.run(rig.emu.t + 0.2, feed_every=0.01)
    assert rig.emu.cart.state == CL
    last_feed = rig.emu.cart.last_feed
    rig.run(last_feed + 0.099)                                 # no more frames
    assert rig.emu.cart.state == CL
    rig.run(last_feed + 0.102)
    assert rig.emu.cart.state == IDLE
    assert rig.emu.cart.error == p.AxisError.WATCHDOG_TIMER_EXPIRED == 0x800
    rig.run(rig.emu.t + 0.11)
    assert rig.mons[0].error & 0x800 and rig.mons[0].state == IDLE   # seen in the heartbeat


def test_clear_errors_then_rearm(rig_factory) -> None:
    rig = rig_factory(watchdog_enabled=True, watchdog_timeout_s=0.05)
    rig.run(0.2)                                               # starved: expired in IDLE
    assert rig.emu.cart.error == 0x800 and rig.emu.pole.error == 0x800
    rig.send(p.set_axis_state(0, CL))                          # refused while in error
    rig.run(0.21, feed_every=0.01)
    assert rig.emu.cart.state == IDLE
    rig.send(p.clear_errors(0), p.clear_errors(1))
    rig.run(0.45, feed_every=0.01)
    assert rig.emu.cart.error == 0 and rig.mons[0].error == 0 and rig.mons[1].error == 0
    seq = ArmingSequence()
    rig.send(*seq.request(rig.emu.t, rig.mons).frames)
    rig.run(rig.emu.t + 0.15, feed_every=0.01)
    assert seq.update(rig.emu.t, rig.mons).phase is ArmPhase.ARMED


def test_estop_sets_error_and_idle(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.send(p.estop(0))
    rig.run(rig.emu.t + 0.11)
    assert rig.emu.cart.state == IDLE
    assert rig.mons[0].error == p.AxisError.ESTOP_REQUESTED and rig.mons[0].state == IDLE


def test_closed_loop_refused_on_motorless_pole_axis(rig_factory) -> None:
    rig = rig_factory()
    rig.send(p.set_axis_state(1, CL))
    rig.run(0.11)
    assert rig.mons[1].state == IDLE and rig.mons[1].error == p.AxisError.INVALID_STATE


def test_encoder_stall_stops_count_replies(rig_factory) -> None:
    rig = rig_factory()
    rig.run(0.05, feed_every=0.01)
    before = len(rig.of(p.EncoderCount))
    assert before == 10
    rig.emu.inject('encoder-stall')
    rig.run(0.15, feed_every=0.01)
    assert len(rig.of(p.EncoderCount)) == before
    assert len(rig.of(p.Heartbeat)) == 2                       # the drive itself still talks
    rig.emu.stall_encoders(False)
    rig.run(0.16, feed_every=0.01)
    assert len(rig.of(p.EncoderCount)) == before + 2


def test_drive_error_injection(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.emu.inject('drive-error')
    rig.run(rig.emu.t + 0.11)
    assert rig.mons[0].error == p.AxisError.MOTOR_FAILED and rig.mons[0].state == IDLE


def test_bus_off_goes_silent_and_deaf(rig_factory) -> None:
    rig = rig_factory()
    rig.emu.inject('bus-off')
    rig.send(p.set_axis_state(0, CL))
    rig.run(0.5, feed_every=0.01)
    assert rig.received == [] and rig.emu.cart.state == IDLE


def test_int32_wrap_of_shadow_count(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.send(p.set_linear_count(0, (1 << 31) - 50))
    rig.run(rig.emu.t + 0.001, feed_every=0.001)
    start = rig.mons[0].count
    assert start == pytest.approx((1 << 31) - 50, abs=2)
    rig.send(p.set_input_torque(0, 0.05))
    rig.run(rig.emu.t + 0.15, feed_every=0.001)
    raws = [r.shadow_count for _, r in rig.of(p.EncoderCount, 0)]
    assert max(raws) > (1 << 31) - 60 and min(raws) < 0           # the register wrapped
    rig.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0))
    rig.emu.advance(rig.emu.t)                                     # answer without stepping
    rig.drain()
    assert rig.mons[0].count > 1 << 31                             # continuous on the host
    assert rig.mons[0].count == rig.emu.linear_count(0)
    travelled = rig.emu.x[2] / (2 * math.pi * 0.0125) * 500
    assert rig.mons[0].count - start == pytest.approx(travelled, abs=2)


def test_hard_stop_at_track_end(rig_factory) -> None:
    rig = rig_factory(track_half_length_m=0.1)
    rig.arm()
    rig.send(p.set_input_torque(0, 0.2))
    rig.run(rig.emu.t + 0.6)
    assert rig.emu.x[2] == 0.1 and rig.emu.x[3] == 0.0


def test_malformed_frames_counted_not_fatal(rig_factory) -> None:
    rig = rig_factory()
    rig.send(can.Message(arbitration_id=0x00E, is_extended_id=False, data=b'\x00\x00\xc0\x7f'),
             can.Message(arbitration_id=0x01F, is_extended_id=False, data=bytes(8)),
             can.Message(arbitration_id=0x00E, is_extended_id=False, data=bytes(2)))
    rig.run(0.01)
    assert rig.emu.stats.rejected == {p.FrameReason.BAD_VALUE: 1, p.FrameReason.UNKNOWN_CMD: 1,
                                      p.FrameReason.BAD_DLC: 1}
    assert rig.emu.cart.input_torque == 0.0


def test_reboot_resets_settings_and_counts(rig_factory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.send(p.set_input_torque(0, 0.05))
    rig.run(rig.emu.t + 0.1)
    assert rig.emu.shadow_count(0) != 0
    rig.send(p.reboot(0))
    rig.emu.advance(rig.emu.t)
    assert rig.emu.cart.state == IDLE and rig.emu.cart.input_torque == 0.0
    assert rig.emu.cart.control_mode == p.ControlMode.POSITION_CONTROL
    assert rig.emu.shadow_count(0) == 0 and rig.emu.shadow_count(1) == 0


def test_cli_help_and_fault_parsing(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(['--help'])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert '--channel' in out and '--inject' in out and '--watchdog-timeout' in out
    assert parse_fault('encoder-stall@2.5') == ('encoder-stall', 2.5)
    with pytest.raises(argparse.ArgumentTypeError):
        parse_fault('meteor@1')


def test_rig_units_invert_the_emulator(rig_factory) -> None:
    geo = RigGeometry(cpr=2000, r_pulley_m=0.02, gear_ratio=3.0, cart_sign=-1, pole_sign=-1)
    rig = rig_factory(initial_state=(0.3, 0.0, 0.05, 0.0), cpr=2000, r_pulley_m=0.02,
                      gear_ratio=3.0, cart_sign=-1, pole_sign=-1)
    assert geo.cart_position(rig.emu.linear_count(0)) == pytest.approx(0.05, abs=2.1e-5)
    assert geo.pole_angle(rig.emu.linear_count(1)) == pytest.approx(0.3, abs=3.2e-3)
    rig.arm()
    tau = geo.torque_for_force(2.0)
    assert tau == pytest.approx(-2.0 * 0.02 / 3.0)
    rig.send(p.set_input_torque(0, tau))
    rig.run(rig.emu.t + 0.002)
    assert rig.emu.cart_force() == pytest.approx(2.0, rel=1e-6)
    assert geo.force_for_torque(tau) == pytest.approx(2.0)
    assert clamp_torque(5.0, 1.0, 0.03, 10.0) == pytest.approx(0.3)
    assert clamp_torque(-0.5, 0.2, 0.03, 10.0) == -0.2
    assert clamp_torque(math.nan, 1.0, 0.03, 10.0) == 0.0


def test_cli_runs_with_injected_fault_on_virtual_bus() -> None:
    host = can.Bus(interface='virtual', channel='emu-cli')
    worker = threading.Thread(target=main, args=(
        ['--interface', 'virtual', '--channel', 'emu-cli', '--duration', '0.8',
         '--inject', 'drive-error@0.35'],))
    worker.start()
    beats = []
    while True:
        alive = worker.is_alive()
        msg = host.recv(0.05)
        if msg is None and not alive:
            break
        if msg is not None and msg.arbitration_id == 0x001:
            beats.append(p.decode(msg))
    worker.join()
    host.shutdown()
    errors = [b.axis_error for b in beats]
    assert 5 <= len(beats) <= 9
    assert errors[0] == 0 and errors[-1] == p.AxisError.MOTOR_FAILED
    assert errors.index(p.AxisError.MOTOR_FAILED) in (3, 4)       # after 0.35 s, 100 ms apart
