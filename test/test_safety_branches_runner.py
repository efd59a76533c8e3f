"""BridgeRunner's branches in simulated time: its loop, requests, bus failures, find_drive.

The runner is driven in this thread, never on the wall clock: `SimClock` is its clock, the
bus (`EmuBus`) is the in-memory emulated drive, whose ``recv`` advances the clock by the
timeout the loop asks for, and `SimStop` replaces the stop event (its ``wait`` advances the
clock too). So the loop, a stall, a receive or send failure and the reopen after it run
exactly as in the bus thread, deterministically. Each test checks what reached the drive
(zero torque, then IDLE), the fault or refusal named, and the state after.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmPhase
from fdtsmc_ros.can.bridge import BridgeRunner, JointSample
from fdtsmc_ros.can.bridge_config import BridgeConfig, bridge_config
from fdtsmc_ros.emulator.emulator import EmulatorConfig, OdriveEmulator

pytestmark = pytest.mark.pure

MOTOR = 0
ZERO = (p.set_input_torque(MOTOR, 0.0).arbitration_id, bytes(p.set_input_torque(MOTOR, 0.0).data))
IDLE_FRAME = p.set_axis_state(MOTOR, p.AxisState.IDLE)
IDLE = (IDLE_FRAME.arbitration_id, bytes(IDLE_FRAME.data))
PERIOD = 0.002


def _ids(frames) -> list[tuple[int, bytes]]:
    return [(f.arbitration_id, bytes(f.data)) for f in frames]


def _disarmed_in_order(frames) -> bool:
    """Zero torque, then IDLE to the motor axis, among ``frames``."""
    ids = _ids(frames)
    return ZERO in ids and IDLE in ids and ids.index(ZERO) < ids.index(IDLE)


class SimClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class SimStop:
    """The runner's stop event; ``wait`` lets simulated time pass, then calls ``on_wait(t)``."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self._set = False
        self.on_wait: Callable[[float], None] = lambda t: None

    def is_set(self) -> bool:
        return self._set

    def set(self) -> None:
        self._set = True

    def wait(self, timeout: float | None = None) -> bool:
        dt = timeout or 0.0
        self.clock.t += dt
        self.on_wait(self.clock.t)
        return self._set


class EmuBus:
    """A python-can bus that is the emulated drive; ``recv`` lets simulated time pass.

    ``drop``: the drive's frames that never arrive (a silent node);
    ``each``: called with the clock after every recv (the controller's effort, a stall);
    ``fail_recv``/``fail_send``: the exception the next call raises (an adapter pulled).
    """

    def __init__(self, emu: OdriveEmulator, clock: SimClock, send_many: bool = True) -> None:
        self.emu, self.clock = emu, clock
        self.sent: list[can.Message] = []
        self.queue: list[can.Message] = []
        self.fail_recv: Exception | None = None
        self.fail_send: Exception | None = None
        self.fail_shutdown = False
        self.closed = False
        self.drop: Callable[[can.Message], bool] = lambda msg: False
        self.each: Callable[[float], None] = lambda t: None
        if not send_many:
            self.send_many = None  # type: ignore[assignment]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_send is not None:
            raise self.fail_send
        self.sent.append(msg)
        self.emu.handle(msg)

    def send_many(self, msgs: list[can.Message], timeout: float | None = None) -> None:
        for m in msgs:
            self.send(m)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.fail_recv is not None:
            raise self.fail_recv
        if not self.queue:
            self.clock.t += timeout or 0.0
            self.emu.run_to(self.clock.t)
            assert self.emu.sent is not None
            self.queue += [m for _, m in self.emu.sent if not self.drop(m)]
            self.emu.sent[:] = []
        self.each(self.clock.t)
        return self.queue.pop(0) if self.queue else None

    def shutdown(self) -> None:
        self.closed = True
        if self.fail_shutdown:
            raise can.CanOperationError('shutdown failed')


class Sim:
    """A BridgeRunner on the emulated drive in simulated time, with everything it reports."""

    def __init__(
        self, firmware: str = '0.5', emu: dict | None = None, send_many: bool = True, **params
    ) -> None:
        params = {'interface': 'virtual', 'protocol': firmware, **params}
        self.clock = SimClock()
        cfg = replace(EmulatorConfig(), firmware=firmware, **(emu or {}))
        self.emu = OdriveEmulator(None, cfg, log_sent=True)
        self.buses: list[EmuBus | Exception] = []
        self.send_many = send_many
        self.notices: list[tuple[str, str]] = []
        self.faults: list[str] = []
        self.samples: list[JointSample] = []
        self.runner = BridgeRunner(
            bridge_config(params),
            on_sample=self.samples.append,
            on_notice=lambda level, text: self.notices.append((level, text)),
            on_fault=self.faults.append,
            bus_factory=self._factory,
            clock=self.clock,
        )
        self.runner._stop = SimStop(self.clock)  # type: ignore[assignment]
        self._each: Callable[[float], None] = lambda t: None

    def new_bus(self) -> EmuBus:
        bus = EmuBus(self.emu, self.clock, self.send_many)
        bus.each = lambda t: self._each(t)  # a bus reopened mid-loop serves the same loop
        return bus

    def _factory(self, config: BridgeConfig) -> can.BusABC:
        nxt = self.buses.pop(0) if self.buses else self.new_bus()
        if isinstance(nxt, Exception):
            raise nxt
        return nxt  # type: ignore[return-value]

    @property
    def bus(self) -> EmuBus:
        assert isinstance(self.runner.bus, EmuBus)
        return self.runner.bus

    def loop(self, seconds: float, effort: float | None = 0.1) -> None:
        """The bus thread's loop for `seconds` of simulated time (the controller at 500 Hz)."""
        runner = self.runner
        runner._stop = stop = SimStop(self.clock)  # type: ignore[assignment]
        end = self.clock.t + seconds
        last = [self.clock.t]

        def each(t: float) -> None:
            if effort is not None and t - last[0] >= PERIOD:
                last[0] = t
                runner.set_effort(effort)
            if t >= end:
                stop.set()

        stop.on_wait = each
        for bus in [runner.bus, *[b for b in self.buses if isinstance(b, EmuBus)]]:
            if bus is not None:
                bus.each = each  # type: ignore[union-attr]
        self._each = each
        runner._loop()

    def alive(self) -> None:
        """As if the bus thread were running (find_drive and submit look at it)."""
        self.runner._thread = _Alive()  # type: ignore[assignment]

    def arm(self, effort: float = 0.1) -> None:
        self.alive()
        self.loop(0.2, effort)
        req = self.runner.submit('arm')
        self.loop(0.15, effort)
        assert req.done.is_set() and req.ok, req.message
        assert self.runner.core.arming.armed


class _Alive:
    def is_alive(self) -> bool:
        return True

    def join(self, timeout: float | None = None) -> None:
        pass


# ---------------------------------------------------------------- the loop


@pytest.mark.parametrize('send_many', [True, False])
def test_loop_arms_forwards_torque_and_faults_when_the_controller_stops(send_many) -> None:
    sim = Sim(send_many=send_many)
    sim.runner.open()
    sim.arm(effort=2.0)
    assert sim.emu.cart.state == p.AxisState.CLOSED_LOOP_CONTROL
    assert sim.emu.cart.input_torque == pytest.approx(2.0 * 0.0125, rel=1e-6)
    assert sim.samples and sim.samples[-1].force_n == pytest.approx(2.0, rel=1e-6)
    assert abs(sim.runner.ticks - 0.35 / PERIOD) <= 1  # one tick a period, 0.35 s armed
    assert sim.runner.samples == len(sim.samples) >= 0.35 / PERIOD - 2
    assert sim.runner.sample_gaps_over_5_periods == 0
    assert sim.runner.sample_gap_max <= 2 * PERIOD + 1e-9
    before = len(sim.bus.sent)
    sim.loop(0.1, effort=None)  # the controller died
    assert len(sim.faults) == 1 and sim.faults[0].startswith('effort commands stale')
    assert sim.emu.cart.state == p.AxisState.IDLE and sim.emu.cart.input_torque == 0.0
    assert _disarmed_in_order(sim.bus.sent[before:])
    assert ('error', f'FAULT: {sim.faults[0]}: zero torque, IDLE') in sim.notices


def _stall_once(sim: Sim, seconds: float) -> None:
    """The next recv returns `seconds` late: the thread was descheduled in the driver call."""
    bus, each, done = sim.bus, sim._each, []

    def late(t: float) -> None:
        if not done:
            done.append(t)
            sim.clock.t += seconds
        each(sim.clock.t)

    bus.each = late


def test_a_stall_in_recv_is_excused_and_a_long_one_faults() -> None:
    sim = Sim()
    sim.runner.open()
    sim.arm()
    sim.loop(0.0)  # sets up `each` for this bus; stops at once
    sim.runner._stop = SimStop(sim.clock)  # type: ignore[assignment]
    end = sim.clock.t + 0.1
    stop = sim.runner._stop
    base = sim._each
    sim._each = lambda t: (base(t), stop.set() if t >= end else None)  # type: ignore[func-returns-value]
    stop.on_wait = sim._each  # type: ignore[attr-defined]
    _stall_once(sim, 0.040)
    sim.runner._loop()
    assert sim.runner.stalls == 1 and sim.runner.stall_max == pytest.approx(0.040, abs=0.003)
    assert sim.runner.late_ticks >= 1  # the tick grid resynced after the stall
    assert any(
        'bridge stalled' in t and 'not counted against the drive' in t for _, t in sim.notices
    )
    assert sim.faults == [] and sim.runner.core.arming.armed  # 40 ms rides through
    # a stall past stall_ride_through (100 ms) is a fault of its own: zero torque, IDLE
    sim.runner._stop = stop = SimStop(sim.clock)  # type: ignore[assignment]
    end = sim.clock.t + 0.2  # past the stall's end, or the loop would stop inside it
    _stall_once(sim, 0.150)
    sim.runner._loop()
    # measured from when the loop expected to run again (up to a period after its last run)
    stalled_ms = int(sim.faults[0].split()[2]) if len(sim.faults) == 1 else -1
    assert sim.faults[0].startswith('bridge stalled ')
    assert 150 - 1000 * PERIOD <= stalled_ms <= 150, sim.faults
    assert 'more than stall_ride_through 100 ms' in sim.faults[0]
    sim.emu.run_to(sim.clock.t + 0.01)
    assert sim.emu.cart.state == p.AxisState.IDLE and sim.emu.cart.input_torque == 0.0


def test_a_stall_between_two_clock_reads_is_excused_too() -> None:
    """The thread stopped under the lock (here: inside a send), not in recv."""
    sim = Sim()
    sim.runner.open()
    sim.arm()
    bus = sim.bus
    real_send, done = bus.send, []

    def slow_send(msg: can.Message, timeout: float | None = None) -> None:
        real_send(msg)
        if not done and msg.arbitration_id & 0x1F == p.Cmd.GET_ENCODER_COUNT:
            done.append(True)
            sim.clock.t += 0.030

    bus.send = slow_send  # type: ignore[method-assign]
    sim.loop(0.05)
    assert sim.runner.stalls == 1 and sim.runner.stall_max == pytest.approx(0.030)
    assert sim.faults == [] and sim.runner.core.arming.armed


def test_a_receive_failure_faults_then_the_loop_reopens_the_bus_still_disarmed() -> None:
    sim = Sim(reconnect_period=0.01)
    sim.runner.open()
    sim.arm()
    first = sim.bus
    first.fail_recv = can.CanOperationError('adapter unplugged')
    first.fail_shutdown = True  # and its shutdown fails too: ignored, the bus is dropped
    # 20 reopen attempts fail (warned at the 1st and the 20th), the 21st opens
    sim.buses = [OSError('no such device')] * 20
    sim.loop(0.25)
    core = sim.runner.core
    assert sim.faults[0] == 'bus error: receive failed: adapter unplugged'
    assert _disarmed_in_order(first.sent[-2:]) and first.closed
    assert sim.emu.cart.input_torque == 0.0 and sim.emu.cart.state == p.AxisState.IDLE
    warned = [t for lv, t in sim.notices if 'reopening the bus failed' in t]
    assert warned == [
        'reopening the bus failed (1x): no such device',
        'reopening the bus failed (20x): no such device',
    ]
    assert sim.runner.open_failures == 20 and sim.runner.reconnects == 1
    assert ('info', 'bus reopened (virtual:can0); still disarmed') in sim.notices
    assert sim.runner.bus is not first and core.bus_up and not core.arming.armed
    assert not any(
        f.arbitration_id & 0x1F == p.Cmd.SET_INPUT_TORQUE and bytes(f.data) != ZERO[1]
        for f in sim.bus.sent
    )  # effort kept arriving: nothing but zero torque goes out until armed again


def test_an_arm_request_while_the_bus_is_down_is_refused() -> None:
    sim = Sim(reconnect_period=1.0)
    sim.runner.open()
    sim.alive()
    sim.loop(0.2)
    sim.bus.fail_recv = can.CanOperationError('gone')
    sim.buses = [OSError('no such device')] * 5
    sim.loop(0.01)
    assert sim.runner.bus is None
    req = sim.runner.submit('arm')
    sim.loop(0.01)
    assert req.done.is_set() and not req.ok
    assert req.message == 'arming refused: bus down'
    assert sim.runner.core.arming.phase is ArmPhase.REFUSED


def test_a_send_failure_faults_and_the_bus_is_dropped() -> None:
    sim = Sim()
    sim.runner.open()
    sim.arm()
    bus = sim.bus
    bus.fail_send = can.CanOperationError('tx buffer full')
    bus.fail_shutdown = True
    assert sim.runner.set_effort(1.0) is True
    assert sim.runner.send_errors == 1 and sim.runner.bus is None and bus.closed
    assert sim.faults == ['bus error: send failed: tx buffer full']
    core = sim.runner.core
    assert not core.bus_up and not core.arming.armed and core.torque == 0.0
    # the zero torque and IDLE could not be written either: the drive's watchdog must act
    assert not _disarmed_in_order(bus.sent[-2:])
    with sim.runner.lock:
        sim.runner._bus_failed('again')  # with the bus already gone: nothing to close
    assert sim.runner.bus is None


def test_a_bug_in_the_loop_still_sends_zero_torque_and_idle() -> None:
    sim = Sim()
    sim.runner.open()
    sim.arm()

    def broken(sample: JointSample) -> None:
        raise RuntimeError('callback bug')

    sim.runner.on_sample = broken
    sim.runner._stop = SimStop(sim.clock)  # type: ignore[assignment]
    sim.bus.each = lambda t: None
    sim.runner._run()
    assert isinstance(sim.runner.error, RuntimeError)
    assert ('error', "bridge thread died: RuntimeError('callback bug')") in sim.notices
    assert sim.faults == ["bus error: bridge thread died: RuntimeError('callback bug')"]
    assert _disarmed_in_order(sim.bus.sent[-2:])
    assert sim.emu.cart.input_torque == 0.0
    sim.emu.run_to(sim.clock.t + 0.01)
    assert sim.emu.cart.state == p.AxisState.IDLE


@pytest.mark.parametrize('took, faults', [(0.03, False), (0.08, True)])
def test_a_composed_tick_slower_than_the_effort_timeout_faults_the_drive(took, faults) -> None:
    """Composed: the tick runs in the bus thread, so its slowness is no host stall to excuse."""
    sim = Sim()
    sim.runner.sample_budget = sim.runner.config.effort_timeout  # 50 ms at the rig defaults
    sim.runner.open()
    sim.arm()
    slow = [took]

    def tick(sample: JointSample) -> None:
        if slow:
            sim.clock.t += slow.pop()  # this one tick takes `took` of simulated time

    sim.runner.on_sample = tick
    sim.loop(0.05)
    if faults:
        assert sim.faults == [
            f'the bus thread was held {took * 1e3:.0f} ms in the controller tick (limit 50 ms: '
            'a slow tick, or the process stopped meanwhile)'
        ]
        assert sim.emu.cart.input_torque == 0.0
        sim.emu.run_to(sim.clock.t + 0.01)
        assert sim.emu.cart.state == p.AxisState.IDLE
    else:
        assert sim.faults == [] and sim.runner.core.arming.armed


def test_the_work_after_the_tick_is_outside_its_budget() -> None:
    """Composed: the gate, graph check and markers (after_sample) are not the tick.

    A graph query that takes 80 ms once is a stall the bridge rides through (under 100 ms),
    not a slow controller tick (the budget, 50 ms, judges on_sample alone); every sample
    reaches after_sample, after on_sample.
    """
    sim = Sim()
    sim.runner.sample_budget = sim.runner.config.effort_timeout
    order: list[str] = []
    slow = [0.08]

    def tick(sample: JointSample) -> None:
        order.append('tick')

    def after(sample: JointSample) -> None:
        order.append('after')
        if slow:
            sim.clock.t += slow.pop()

    sim.runner.on_sample, sim.runner.after_sample = tick, after
    sim.runner.open()
    sim.arm()
    sim.loop(0.05)
    assert sim.faults == [] and sim.runner.core.arming.armed
    assert not slow and order.count('tick') == order.count('after') > 10
    assert all(a == 'tick' and b == 'after' for a, b in zip(order[::2], order[1::2]))


def test_sample_gaps_over_five_periods_are_counted() -> None:
    sim = Sim()
    sim.runner._count_sample(0.0)
    sim.runner._count_sample(5 * PERIOD)  # exactly five periods: not over
    sim.runner._count_sample(10 * PERIOD + 1e-6)
    assert sim.runner.samples == 3 and sim.runner.sample_gaps_over_5_periods == 1
    assert sim.runner.sample_gap_max == pytest.approx(5 * PERIOD + 1e-6)


# ---------------------------------------------------------------- requests


def test_submit_and_act_every_kind_reach_the_drive_at_once() -> None:
    sim = Sim()
    sim.runner.open()
    req = sim.runner.submit('arm')  # no bus thread
    assert req.done.is_set() and not req.ok and req.message == 'bridge not running'
    sim.arm()
    for kind, text in (
        ('disarm', 'disarmed: zero torque, then IDLE sent'),
        ('signal', 'disarmed on a signal'),
        ('estop', 'e-stop sent: zero torque, IDLE, Estop on both axes'),
        ('fault', 'fault: a second publisher'),
    ):
        sim.arm()
        before = len(sim.bus.sent)
        if kind == 'fault':
            r = sim.runner.act('fault', 'a second publisher')
        else:
            r = sim.runner.submit(kind)
        assert r.done.is_set() and r.ok and r.message == text
        sent = sim.bus.sent[before:]
        assert _disarmed_in_order(sent) and not sim.runner.core.arming.armed
        if kind == 'estop':
            assert [f.arbitration_id for f in sent[-2:]] == [
                p.arbitration_id(n, p.Cmd.ESTOP) for n in (0, 1)
            ]
    assert sim.faults == ['e-stop requested', 'a second publisher']
    r = sim.runner.act('reboot')
    assert r.done.is_set() and not r.ok and r.message == "unknown request 'reboot'"


def test_a_newer_arm_request_supersedes_the_pending_one() -> None:
    sim = Sim()
    sim.runner.open()
    sim.alive()
    sim.loop(0.2)
    first = sim.runner.submit('arm')
    with sim.runner.lock:
        sim.runner._serve_requests(sim.clock.t)  # arming, not confirmed yet
    assert not first.done.is_set() and sim.runner.core.arming.phase is ArmPhase.ARMING
    sim.runner.core.arming.phase = ArmPhase.DISARMED  # as if a disarm had raced it
    second = sim.runner.submit('arm')
    with sim.runner.lock:
        sim.runner._serve_requests(sim.clock.t)
    assert first.done.is_set() and not first.ok
    assert first.message == 'superseded by a newer arm request'
    sim.loop(0.15)
    assert second.done.is_set() and second.ok and sim.runner.core.arming.armed


# ---------------------------------------------------------------- find_drive and start


def _configure(sim: Sim) -> tuple[bool, str]:
    sim.alive()
    stop = sim.runner._stop
    assert isinstance(stop, SimStop)

    def pump(t: float) -> None:  # what the bus thread does meanwhile
        with sim.runner.lock:
            sim.runner._send(sim.runner.core.tick(sim.clock.t))
        while sim.runner._receive(0.0):
            pass

    stop.on_wait = pump
    sim.bus.each = lambda t: None
    return sim.runner.find_drive(timeout=0.5)


def test_find_drive_detects_06_and_reads_the_drive() -> None:
    sim = Sim(firmware='0.6', protocol='auto', emu={'watchdog_enabled': True})
    sim.runner.open()
    found, summary = _configure(sim)
    assert found and summary.endswith('; protocol 0.6')
    assert 'motor node 0: IDLE, error none' in summary or 'motor node 0: IDLE' in summary
    assert 'firmware 0.6.10' in summary and 'node 0: cpr 500' in summary
    assert 'arming refused' not in summary


def test_find_drive_names_a_refusal_a_silent_pole_and_a_wrong_cpr() -> None:
    sim = Sim(firmware='0.6', protocol='0.5')  # the drive contradicts the parameter
    sim.runner.open()
    found, summary = _configure(sim)
    assert found and summary.endswith(f'; protocol unknown ({sim.runner.core.protocol_problem})')
    sim = Sim(firmware='0.6', protocol='auto', cart_cpr=2000)
    sim.runner.open()
    found, summary = _configure(sim)
    assert found and summary.endswith(
        '; arming refused: node 0 counts 500 per rev (inc_encoder0.config.cpr), the params '
        'say cart_cpr 2000 (fdtsmc rig check)'
    )
    sim = Sim(firmware='0.5', protocol='auto')
    sim.runner.open()
    sim.bus.drop = lambda msg: msg.arbitration_id >> 5 == 1
    found, summary = _configure(sim)
    assert not found and 'pole node 1: silent' in summary and 'protocol unknown' in summary


def test_find_drive_asks_again_when_the_first_probe_replies_are_lost() -> None:
    """A late or lost probe reply (a busy host, a booting drive) is asked again, not refused."""
    sim = Sim(firmware='0.5', protocol='auto')
    sim.runner.open()
    lost: list[int] = []

    def drop(msg: can.Message) -> bool:  # the first Get_Encoder_Count reply of each node
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        if cmd == p.Cmd.GET_ENCODER_COUNT and node not in lost:
            lost.append(node)
            return True
        return False

    sim.bus.drop = drop
    found, summary = _configure(sim)
    assert sorted(lost) == [0, 1]
    assert found and summary.endswith('; protocol 0.5'), summary
    probes = [m for m in sim.bus.sent if m.is_remote_frame]
    assert len(probes) == 8  # both probes to both axes, twice
    assert 0.2 <= sim.clock.t < 0.5  # asked again after `settle`, not at the timeout


def test_find_drive_refuses_after_the_timeout_when_no_probe_is_ever_answered() -> None:
    sim = Sim(firmware='0.5', protocol='auto')
    sim.runner.open()
    sim.bus.drop = lambda msg: msg.arbitration_id & 0x1F == p.Cmd.GET_ENCODER_COUNT
    found, summary = _configure(sim)
    assert found and 'protocol unknown (node 0 answered neither' in summary
    assert sim.clock.t == pytest.approx(0.5, abs=0.02)  # the timeout (0.5: no SDO reads)
    probes = [m for m in sim.bus.sent if m.is_remote_frame]
    assert len(probes) == 4 * 3  # at 0, 0.2 and 0.4 s


def test_find_drive_returns_when_the_bus_thread_has_died() -> None:
    sim = Sim(protocol='auto')
    sim.runner.open()  # no thread: nothing answers the probes, and nothing waits
    found, summary = sim.runner.find_drive(timeout=10.0)
    assert not found and summary.startswith('motor node 0: silent; pole node 1: silent')
    assert sim.clock.t == 0.0


def test_start_opens_the_bus_and_starts_the_thread() -> None:
    sim = Sim()
    ran = []
    sim.runner._run = lambda: ran.append(True)  # type: ignore[method-assign]
    assert sim.runner.start() is sim.runner
    assert sim.runner._thread is not None and sim.runner._thread.name == 'can-bridge'
    sim.runner._thread.join(5.0)
    assert ran == [True] and isinstance(sim.runner.bus, EmuBus) and sim.runner.core.bus_up
    assert not sim.runner.alive


# ---------------------------------------------------------------- stop and the frame log


def test_the_can_log_holds_both_directions_and_stop_closes_it(tmp_path: Path) -> None:
    log = tmp_path / 'bridge.log'
    sim = Sim(can_log=str(log))
    sim.runner.open()
    sim.alive()
    sim.loop(0.05)
    sim.bus.queue.append(p.heartbeat(MOTOR, 0, p.AxisState.IDLE))
    assert sim.runner.stop(timeout=0.0, confirm_timeout=1.0) is True
    assert sim.runner._log_writer is None
    lines = log.read_text().splitlines()
    tx = [ln for ln in lines if ln.endswith(' T')]
    rx = [ln for ln in lines if ln.endswith(' R')]
    assert tx and rx, lines[:4]
    zero_hex = f'{ZERO[0]:03X}#{ZERO[1].hex().upper()}'
    assert any(zero_hex in ln for ln in tx)


def test_stop_that_cannot_reopen_the_bus_says_the_drive_watchdog_must_act() -> None:
    sim = Sim()
    sim.runner.open()
    with sim.runner.lock:
        sim.runner._bus_failed('receive failed: test')
    sim.buses = [OSError('device gone')]
    assert sim.runner.stop(confirm_timeout=0.0) is False
    assert any(
        lv == 'error' and 'cannot reopen the bus for zero torque and IDLE (device gone)' in t
        for lv, t in sim.notices
    )


def test_stop_skips_a_malformed_frame_while_waiting_for_idle() -> None:
    sim = Sim()
    sim.runner.open()
    bus = sim.bus
    bus.queue += [
        can.Message(arbitration_id=0x01D, is_extended_id=False, data=bytes(8)),  # unknown cmd
        p.heartbeat(MOTOR, 0, p.AxisState.IDLE),
    ]
    bus.fail_shutdown = True  # and the close fails: ignored, the bus is dropped
    assert sim.runner.stop(confirm_timeout=1.0) is True
    assert _ids(bus.sent) == [ZERO, IDLE] and sim.runner.bus is None and bus.closed


# ---------------------------------------------------------------- the rarer paths


def test_start_keeps_a_bus_already_open() -> None:
    sim = Sim()
    sim.runner.open()
    bus = sim.bus
    sim.buses = [OSError('a second open must not happen')]
    sim.runner._run = lambda: None  # type: ignore[method-assign]
    sim.runner.start()
    assert sim.runner._thread is not None
    sim.runner._thread.join(5.0)
    assert sim.runner.bus is bus and sim.buses  # the factory was not called again


def test_stop_with_the_drive_silent_for_the_whole_wait_resends_and_returns_false() -> None:
    sim = Sim()
    sim.runner.open()
    bus = sim.bus
    bus.drop = lambda msg: True  # powered off: nothing answers
    assert sim.runner.stop(confirm_timeout=0.05) is False
    assert _ids(bus.sent) == [ZERO, IDLE, ZERO, IDLE] and bus.closed
    assert sim.clock.t == pytest.approx(0.05)  # waited the bounded time, no more
    assert any('no heartbeat confirmed IDLE within 50 ms' in t for _, t in sim.notices)


def test_a_short_stall_is_excused_silently_and_a_babbling_backlog_is_read_in_bounds() -> None:
    sim = Sim()
    sim.runner.open()
    sim.arm()
    start = sim.clock.t
    sim.runner._stalled(start, start + 0.020)  # below half the encoder timeout: no warning
    assert sim.runner.stalls == 1 and not any('bridge stalled' in t for _, t in sim.notices)
    assert sim.runner.core.stalls[-1] == (start, start + 0.020)
    # a node that floods the bus: the stall handler reads at most 10000 frames, then the
    # loop goes on (and judges), rather than reading forever
    flood = p.encoder_estimates(1, 0.0, 0.0)
    sim.bus.queue += [flood] * 10001
    rx = sim.runner.core.rx
    sim.runner._stalled(start + 0.020, start + 0.021)
    assert sim.runner.core.rx - rx == 10000 and len(sim.bus.queue) == 1
    assert sim.runner.core.arming.armed and sim.faults == []


def test_a_send_failure_in_the_tick_faults_and_the_loop_reopens() -> None:
    """The tick's polls fail to go out: fault, the bus dropped, no receive on it, reopened."""
    sim = Sim(reconnect_period=0.01)
    sim.runner.open()
    sim.arm()
    first = sim.bus
    at, end = sim.clock.t + 0.01, sim.clock.t + 0.04  # before the effort could go stale
    sim.runner._stop = stop = SimStop(sim.clock)  # type: ignore[assignment]

    def each(t: float) -> None:  # no effort in between: the tick is the one that sends
        if t >= at:
            first.fail_send = can.CanOperationError('tx timeout')
        if t >= end:
            stop.set()

    sim._each = stop.on_wait = first.each = each
    recvs = []
    real_recv = first.recv
    first.recv = lambda timeout=None: (recvs.append(first.fail_send), real_recv(timeout))[1]  # type: ignore[method-assign]
    sim.runner._loop()
    assert sim.faults == ['bus error: send failed: tx timeout'] and first.closed
    assert all(r is None for r in recvs)  # never read from after the failure
    assert sim.runner.send_errors == 1 and sim.runner.reconnects == 1
    core = sim.runner.core
    assert not core.arming.armed and core.torque == 0.0 and core.bus_up
    assert isinstance(sim.runner.bus, EmuBus) and sim.runner.bus is not first


def test_a_receive_failure_after_another_thread_closed_the_bus_faults_once() -> None:
    """A send failure elsewhere closed the bus while this thread waited in recv."""
    sim = Sim()
    sim.runner.open()
    sim.arm()
    bus = sim.bus
    real_recv = bus.recv

    def recv(timeout: float | None = None) -> can.Message | None:
        with sim.runner.lock:
            sim.runner._bus_failed('send failed: from the effort thread')
        bus.fail_recv = can.CanOperationError('closed under us')
        return real_recv(timeout)

    bus.recv = recv  # type: ignore[method-assign]
    assert sim.runner._receive(0.001) is False
    assert sim.faults == ['bus error: send failed: from the effort thread']
    assert sim.runner.core.faults == 1 and sim.runner.bus is None and bus.closed
