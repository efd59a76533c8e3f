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
from fdtsmc_ros.can.rig_units import RigGeometry, clamp_torque
from fdtsmc_ros.emulator.emulator import EmulatorConfig, OdriveEmulator, main, parse_fault
from fdtsmc_ros.emulator.emulator_runner import run_realtime

pytestmark = pytest.mark.pure

CL, IDLE = p.AxisState.CLOSED_LOOP_CONTROL, p.AxisState.IDLE
_channels = itertools.count()


class Rig:
    """An emulator and a host on one private virtual channel, with the host's monitors."""

    def __init__(self, **cfg) -> None:
        channel = f'emu-test-{next(_channels)}'
        self.drive_bus = can.Bus(interface='virtual', channel=channel)
        self.host = can.Bus(interface='virtual', channel=channel)
        self.emu = OdriveEmulator(self.drive_bus, replace(EmulatorConfig(), **cfg), log_sent=True)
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
                self.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0), p.poll(p.Cmd.GET_ENCODER_COUNT, 1))
                next_feed += feed_every
            self.emu.advance(self.emu.t + 0.001)
            self.drain()

    def drain(self) -> None:
        while (msg := self.host.recv(0.0)) is not None:
            rec = p.decode(msg)
            self.received.append((self.emu.t, rec))
            self.mons[rec.node_id].on_record(rec, self.emu.t)

    def of(self, kind: type, node: int | None = None) -> list[tuple[float, p.Record]]:
        return [
            (t, r)
            for t, r in self.received
            if isinstance(r, kind) and (node is None or r.node_id == node)
        ]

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
    assert [r for _, r in rig.received] == [
        p.EncoderCount(1, 0, 0),
        p.EncoderEstimates(1, 0.0, 0.0),
    ]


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
    assert rig.mons[0].error == 0  # fed: no expiry
    rig.arm()
    rig.run(rig.emu.t + 0.2, feed_every=0.01)
    assert rig.emu.cart.state == CL
    last_feed = rig.emu.cart.last_feed
    rig.run(last_feed + 0.099)  # no more frames
    assert rig.emu.cart.state == CL
    rig.run(last_feed + 0.102)
    assert rig.emu.cart.state == IDLE
    assert rig.emu.cart.error == p.AxisError.WATCHDOG_TIMER_EXPIRED == 0x800
    rig.run(rig.emu.t + 0.11)
    assert rig.mons[0].error & 0x800 and rig.mons[0].state == IDLE  # seen in the heartbeat


def test_clear_errors_then_rearm(rig_factory) -> None:
    rig = rig_factory(watchdog_enabled=True, watchdog_timeout_s=0.05)
    rig.run(0.2)  # starved: expired in IDLE
    assert rig.emu.cart.error == 0x800 and rig.emu.pole.error == 0x800
    rig.send(p.set_axis_state(0, CL))  # refused while in error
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
    assert len(rig.of(p.Heartbeat)) == 2  # the drive itself still talks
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
    assert max(raws) > (1 << 31) - 60 and min(raws) < 0  # the register wrapped
    rig.send(p.poll(p.Cmd.GET_ENCODER_COUNT, 0))
    rig.emu.advance(rig.emu.t)  # answer without stepping
    rig.drain()
    assert rig.mons[0].count > 1 << 31  # continuous on the host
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
    rig.send(
        can.Message(arbitration_id=0x00E, is_extended_id=False, data=b'\x00\x00\xc0\x7f'),
        can.Message(arbitration_id=0x01F, is_extended_id=False, data=bytes(8)),
        can.Message(arbitration_id=0x00E, is_extended_id=False, data=bytes(2)),
    )
    rig.run(0.01)
    assert rig.emu.stats.rejected == {
        p.FrameReason.BAD_VALUE: 1,
        p.FrameReason.UNKNOWN_CMD: 1,
        p.FrameReason.BAD_DLC: 1,
    }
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
    rig = rig_factory(
        initial_state=(0.3, 0.0, 0.05, 0.0),
        cpr=2000,
        r_pulley_m=0.02,
        gear_ratio=3.0,
        cart_sign=-1,
        pole_sign=-1,
    )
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
    worker = threading.Thread(
        target=main,
        args=(
            [
                '--interface',
                'virtual',
                '--channel',
                'emu-cli',
                '--duration',
                '0.8',
                '--inject',
                'drive-error@0.35',
            ],
        ),
    )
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
    assert errors.index(p.AxisError.MOTOR_FAILED) in (3, 4)  # after 0.35 s, 100 ms apart


# --------------------------------------------------------------- the rig behind the drive


def test_cli_defaults_to_the_realistic_rig_and_each_flag_changes_one_value() -> None:
    from fdtsmc_ros.emulator.emulator import build_parser, config_from_args
    from fdtsmc_ros.model.family import realistic_rig, worst_corner

    cfg = config_from_args(build_parser().parse_args(['--channel', 'x']))
    case = realistic_rig()
    assert cfg.case == 'realistic' and cfg.plant() == case.plant
    assert (cfg.actuation_delay, cfg.actuation_lag) == (case.delay, case.lag)
    assert (cfg.pole_zero_offset, cfg.cart_zero_offset) == (
        case.pole_zero_offset,
        case.cart_zero_offset,
    )
    changed = config_from_args(
        build_parser().parse_args(
            ['--channel', 'x', '--cart-coulomb', '1.2', '--actuation-delay', '0.004']
        )
    )
    assert changed.cart_coulomb == 1.2 and changed.actuation_delay == 0.004
    assert changed.cart_viscous == case.plant.cart_viscous
    assert changed.case == 'realistic with cart_coulomb=1.2, actuation_delay=0.004'
    worst = config_from_args(build_parser().parse_args(['--channel', 'x', '--rig', 'worst']))
    assert worst.plant() == worst_corner().plant and worst.case == 'worst'
    ideal = config_from_args(build_parser().parse_args(['--channel', 'x', '--rig', 'ideal']))
    assert ideal.plant().frictionless and ideal.actuation_delay == 0.0
    assert 'cart Coulomb 0.5 N' in cfg.describe() and 'delay 2.5 ms' in cfg.describe()


def test_cli_refuses_a_bad_rig_value(capsys) -> None:
    for argv in (['--cart-coulomb', '-1'], ['--pole-zero-offset', '1.5'], ['--m-c', '0']):
        with pytest.raises(SystemExit) as info:
            main(['--channel', 'x', *argv])
        assert info.value.code == 2, argv
        err = capsys.readouterr().err
        assert 'error:' in err and 'Traceback' not in err, err


def test_the_drive_moves_the_core_plant_through_the_core_actuator(rig_factory) -> None:
    """The emulated rig is rig_physics.RigPhysics: the same trajectory, step for step."""
    from fdtsmc_ros.emulator.emulator_config import named_case
    from fdtsmc_ros.model.actuator import Actuator
    from fdtsmc_ros.model.rig_physics import RigPhysics

    cfg = named_case('realistic')
    # the rig's physics: not its name, nor the encoder zeros (they move counts, not the rig)
    skip = ('case', 'pole_zero_offset', 'cart_zero_offset')
    physics = {k: v for k, v in cfg.rig().items() if k not in skip}
    rig = rig_factory(**physics, initial_state=(0.05, 0.0, 0.0, 0.0))
    rig.arm()
    ref = RigPhysics(
        cfg.plant(), 0.001, tuple(rig.emu.x), Actuator(cfg.actuation_delay, cfg.actuation_lag)
    )
    start = rig.emu.step_index
    forces = []
    for k in range(300):
        tau = 0.02 * math.sin(0.03 * k)
        rig.send(p.set_input_torque(0, tau))
        rig.emu.advance(rig.emu.t + 0.001)
        forces.append(rig.emu.cart_force())
        rig.drain()
    for k, f in enumerate(forces):
        ref.step((start + k) * 0.001, f)
    assert tuple(rig.emu.x) == pytest.approx(ref.x, abs=1e-12)
    assert rig.emu.force_tv == pytest.approx(
        sum(abs(b - a) for a, b in zip([0.0, *forces], forces)), rel=1e-9
    )


def test_coulomb_friction_holds_the_cart_against_a_small_torque(rig_factory) -> None:
    moved = {}
    for coulomb in (0.0, 1.0):
        rig = rig_factory(cart_coulomb=coulomb)  # pole hanging
        rig.arm()
        rig.send(p.set_input_torque(0, 0.4 * 0.0125))  # 0.4 N
        rig.run(rig.emu.t + 0.5)
        moved[coulomb] = abs(rig.emu.x[2])
    assert moved[0.0] > 0.05 and moved[1.0] < 0.002


def test_zero_phase_places_count_edges(rig_factory) -> None:
    # 0.1 m is 636.6 counts: phase 0.5 rounds (637), phase 0.3 floors 636.9 (636), 0.45 -> 637
    for phase, count in ((0.5, 637), (0.3, 636), (0.45, 637), (0.0, 636)):
        rig = rig_factory(initial_state=(math.pi, 0.0, 0.1, 0.0), cart_zero_offset=phase)
        assert rig.emu.linear_count(0) == count, phase


def test_cli_events_name_the_rig_first(capsys) -> None:
    import json

    main(
        [
            '--interface',
            'virtual',
            '--channel',
            'emu-rig-event',
            '--duration',
            '0.2',
            '--events',
            '--cart-viscous',
            '2.5',
        ]
    )
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(
        'emulated ODrive on virtual:emu-rig-event, nodes (0, 1); rig '
        'realistic with cart_viscous=2.5: m_c 0.411 kg'
    )
    rig = json.loads(lines[1])
    assert rig['event'] == 'rig' and rig['cart_viscous'] == 2.5 and rig['cart_coulomb'] == 0.5


def test_a_state_change_is_stamped_no_earlier_than_the_frame_that_caused_it() -> None:
    """An Estop drained late in an iteration is dated after it was handled.

    The runner drains every waiting frame in one iteration. CI of 2eb4663: the change was
    dated at the iteration's start, before the test's own e-stop call, and was missed.
    """
    channel = f'emu-test-{next(_channels)}'
    drive_bus = can.Bus(interface='virtual', channel=channel)
    host = can.Bus(interface='virtual', channel=channel)
    emu = OdriveEmulator(drive_bus, EmulatorConfig())
    ticks = itertools.count()

    def clock() -> float:  # 1 ms a reading: each read is later than the one before
        return next(ticks) * 1e-3

    handled: list[float] = []
    handle = emu.handle

    def timed_handle(msg: can.Message) -> None:
        handle(msg)
        if msg.arbitration_id == p.estop(0).arbitration_id:
            handled.append(clock())

    emu.handle = timed_handle  # type: ignore[method-assign]
    events: list[dict] = []
    stop = threading.Event()

    def on_event(ev: dict) -> None:
        events.append(ev)
        if ev.get('event') == 'state' and 'ESTOP_REQUESTED' in ev['error']:
            stop.set()

    emu.on_event = on_event
    host.send(p.poll(p.Cmd.GET_IQ, 0))
    host.send(p.estop(0))  # waiting behind the poll: drained after the iteration began
    runner = threading.Thread(target=run_realtime, args=(emu, stop), kwargs={'clock': clock})
    runner.start()
    runner.join(5.0)
    stop.set()
    host.shutdown()
    drive_bus.shutdown()
    estop_ev = next(
        e
        for e in events
        if e.get('event') == 'state' and e['node'] == 0 and 'ESTOP_REQUESTED' in e['error']
    )
    assert handled and estop_ev['to'] == 'IDLE'
    assert estop_ev['t'] >= handled[0], (estop_ev['t'], handled[0])
