"""BridgeRunner: the bridge's bus thread against the emulated drive on a python-can virtual bus.

Real threads against the wall clock (deadlines, a watchdog), so ``ros`` tier: the stall
rerun policy (test/conftest.py) applies, nothing here retries.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
import math
import threading
import time

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.arming import ArmPhase
from fdtsmc_ros.can.bridge import BridgeRunner
from fdtsmc_ros.can.bridge_config import BridgeConfig, bridge_config
from fdtsmc_ros.emulator.emulator import EmulatorConfig, OdriveEmulator
from fdtsmc_ros.emulator.emulator_runner import run_realtime

pytestmark = pytest.mark.ros


# ---------------------------------------------------------------- the runner's threads


@contextmanager
def _virtual_rig(
    channel: str, emu: dict | None = None, **params
) -> Iterator[tuple[BridgeConfig, OdriveEmulator]]:
    """The bridge's config and the emulated drive's thread in this process, then shut down.

    The drive's watchdog is off unless ``emu`` says otherwise: a loaded machine's GIL would
    trip it, and these tests are about the bridge's own paths.
    """
    # the generation fixed as configure would settle it (find_drive is not called here)
    cfg = bridge_config({'interface': 'virtual', 'channel': channel, 'protocol': '0.5', **params})
    drive_bus = can.Bus(interface='virtual', channel=channel)
    drive = OdriveEmulator(
        drive_bus, replace(EmulatorConfig(), **{'watchdog_enabled': False, **(emu or {})})
    )
    stop = threading.Event()
    th = threading.Thread(target=run_realtime, args=(drive, stop), daemon=True)
    th.start()
    try:
        yield cfg, drive
    finally:
        stop.set()
        th.join(2.0)
        drive_bus.shutdown()


@contextmanager
def _fed(runner: BridgeRunner, effort: float = 0.2) -> Iterator[BridgeRunner]:
    """The started runner, fed ``effort`` every 2 ms from a thread (a controller), then stopped."""
    feeding = threading.Event()

    def feed() -> None:
        while not feeding.is_set():
            runner.set_effort(effort)
            time.sleep(0.002)

    threading.Thread(target=feed, daemon=True).start()
    try:
        yield runner
    finally:
        feeding.set()
        runner.stop()


def _arm(runner) -> None:
    """Arm once: a refusal fails the test (a host stall inside it is the rerun policy's)."""
    req = runner.submit('arm')
    assert req.done.wait(2.0) and req.ok, f'could not arm: {req.message}'


def test_runner_thread_dying_leaves_the_drive_idle() -> None:
    channel = f'die-{time.monotonic_ns()}'
    faults = []
    with (
        _virtual_rig(channel) as (cfg, emu),
        _fed(BridgeRunner(cfg, on_fault=faults.append).start()) as runner,
    ):
        time.sleep(0.3)
        _arm(runner)
        time.sleep(0.05)
        assert emu.cart.state == p.AxisState.CLOSED_LOOP_CONTROL and emu.cart.input_torque > 0

        def broken(now):
            raise RuntimeError('a bug in the tick')

        runner.core.tick = broken
        deadline = time.monotonic() + 1.0
        while runner.alive and time.monotonic() < deadline:
            time.sleep(0.001)
        assert not runner.alive and isinstance(runner.error, RuntimeError)
        deadline = time.monotonic() + 0.5  # the emulator thread acts on its next step
        while emu.cart.state != p.AxisState.IDLE and time.monotonic() < deadline:
            time.sleep(0.001)
        assert emu.cart.state == p.AxisState.IDLE and emu.cart.input_torque == 0.0
        assert faults and 'bridge thread died' in faults[-1]
        assert runner.submit('arm').message == 'bridge not running'
        assert not runner.set_effort(math.nan)


def test_disarm_acts_in_the_callers_thread_even_while_arming() -> None:
    channel = f'act-{time.monotonic_ns()}'
    with _virtual_rig(channel) as (cfg, emu), _fed(BridgeRunner(cfg).start()) as runner:
        time.sleep(0.3)
        for kind in ('disarm', 'estop'):
            for _ in range(5):  # until caught between closed loop and confirm
                arm = runner.submit('arm')
                deadline = time.monotonic() + 1.0
                while (
                    emu.cart.state != p.AxisState.CLOSED_LOOP_CONTROL
                    and time.monotonic() < deadline
                ):
                    time.sleep(0.0005)
                if runner.core.arming.phase is ArmPhase.ARMING:
                    break
                runner.act('disarm')
                emu.recover()
                time.sleep(0.3)
            assert runner.core.arming.phase is ArmPhase.ARMING  # not yet confirmed
            t0 = time.monotonic()
            req = runner.act(kind)
            took = time.monotonic() - t0
            assert req.ok and took < 0.005, took  # no tick was waited for
            assert (
                arm.done.wait(1.0) and not arm.ok and kind.replace('estop', 'e-stop') in arm.message
            )
            deadline = time.monotonic() + 0.5  # the emulator thread's next step
            while emu.cart.state != p.AxisState.IDLE and time.monotonic() < deadline:
                time.sleep(0.0005)
            assert emu.cart.state == p.AxisState.IDLE
            emu.recover()
            time.sleep(0.3)


def test_runner_excuses_its_own_stall() -> None:
    """A clock that jumps 78 ms stands for the thread not running; nothing trips."""
    offset = [0.0]
    channel = f'stall-{time.monotonic_ns()}'
    # ride-through 0.3 s: room for the machine's own stalls on top of the 78 ms jump
    with (
        _virtual_rig(channel, stall_ride_through=0.3) as (cfg, emu),
        _fed(BridgeRunner(cfg, clock=lambda: time.monotonic() + offset[0]).start()) as runner,
    ):
        time.sleep(0.3)
        _arm(runner)
        time.sleep(0.05)
        with runner.lock:  # the bus thread is between two iterations
            offset[0] += 0.078
        time.sleep(0.1)
        assert runner.core.fault is None and runner.core.arming.armed
        assert runner.stalls >= 1 and 0.07 < runner.stall_max < 0.3


class FlakyBus(can.BusABC):
    """A virtual bus whose sends fail while `broken` is set."""

    def __init__(self, channel: str, broken: threading.Event) -> None:
        self.inner = can.Bus(interface='virtual', channel=channel)
        self.broken = broken
        super().__init__(channel=channel)

    def send(self, msg, timeout=None) -> None:
        if self.broken.is_set():
            raise can.CanOperationError('Transmit buffer full')
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def test_runner_send_failure_faults_and_reconnects(tmp_path) -> None:
    broken = threading.Event()
    opened = []
    channel = f'flaky-{time.monotonic_ns()}'

    def factory(cfg):
        if broken.is_set() and opened:
            raise can.CanInitializationError('adapter gone')
        opened.append(1)
        return FlakyBus(channel, broken)

    log = tmp_path / 'frames.log'
    faults = []
    watchdog = {'watchdog_enabled': True, 'watchdog_timeout_s': 0.06}
    with (
        _virtual_rig(channel, watchdog, reconnect_period=0.1, can_log=str(log)) as (cfg, emu),
        _fed(BridgeRunner(cfg, on_fault=faults.append, bus_factory=factory).start(), 0.0) as runner,
    ):
        time.sleep(0.3)
        _arm(runner)
        broken.set()
        t_break = time.monotonic()
        deadline = time.monotonic() + 2.0
        while not faults and time.monotonic() < deadline:
            time.sleep(0.005)
        assert faults and faults[0].startswith('bus error: send failed'), faults
        assert runner.send_errors >= 1 and not runner.core.arming.armed
        time.sleep(0.3)
        assert runner.open_failures >= 1 and runner.bus is None
        # the drive, no longer fed, disarms itself through its own watchdog
        assert emu.cart.state == p.AxisState.IDLE
        assert emu.cart.error & p.AxisError.WATCHDOG_TIMER_EXPIRED
        broken.clear()
        deadline = time.monotonic() + 2.0
        while runner.reconnects == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert runner.reconnects == 1 and runner.core.bus_up
        assert time.monotonic() - t_break < 2.0
        time.sleep(0.2)
        assert not runner.core.arming.armed  # reconnecting never re-arms
    frames = list(can.CanutilsLogReader(log))
    assert len(frames) > 100
    assert any(f.is_remote_frame and f.arbitration_id == 0x00A for f in frames)
    assert any(f.arbitration_id == 0x001 and f.is_rx for f in frames)
    assert any(f.arbitration_id == 0x007 and not f.is_rx for f in frames)
