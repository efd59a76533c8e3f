"""BridgeRunner's sends are bounded: an adapter that stops draining faults the bridge.

A send with no bound, on a serial adapter that stopped reading, holds the bus thread and the
runner's lock as long as the adapter does, and no watchdog of ours runs meanwhile. Each send
waits at most ``BridgeRunner.send_timeout``, then raises, and the bus is failed (fault, zero
torque and IDLE tried once, closed, reopened).

Real python-can buses only. ``virtual`` blocks when a receiver's queue is bounded
(``rx_queue_size``) and nobody reads it: the peer here is that receiver. ``slcan`` on a pty
whose other end nobody reads: the pty is filled first (its buffer holds some tens of kB).
``slcan-fast`` the same: its ``send_many`` takes the bound, and its open sequence and close
wait at most ``FastSlcanBus.COMMAND_TIMEOUT`` (can/buses.py), so a reopen on a pty that is
still full (the loop reopens at once after a failure, stop() for its zero torque and IDLE)
fails within that too. Strict xfails pin what stays unbounded: python-can's stock ``slcan``
opened on a pty that is still full. Pure tier like test_slcan_fast_write: no ROS; the waits
are bounded on the wall clock, with SLACK for a loaded host.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import itertools
import os
import threading
import time
import tty

import can
import pytest

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.bridge import BridgeRunner
from fdtsmc_ros.can.bridge_config import BridgeConfig, bridge_config
from fdtsmc_ros.can.buses import FastSlcanBus

pytestmark = pytest.mark.pure

FRAME = p.poll(p.Cmd.GET_ENCODER_COUNT, 0)
SLACK = 0.5  # s: a bounded wait, however loaded the host; the old code's was unbounded
_channels = itertools.count()


def _config(**values: object) -> BridgeConfig:
    """Protocol 0.5 known from the start, so every tick polls both axes (two frames)."""
    return bridge_config({'protocol': '0.5', **values})


def finishes(fn: Callable[[], object], limit: float) -> tuple[bool, float]:
    """Run ``fn`` in a thread; whether it returned within ``limit`` s, and how long it took."""
    took: list[float] = []

    def run() -> None:
        t0 = time.monotonic()
        fn()
        took.append(time.monotonic() - t0)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(limit)
    return (not th.is_alive(), took[0] if took else limit)


def _wait(cond: Callable[[], bool], limit: float) -> bool:
    end = time.monotonic() + limit
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


def test_the_bound_is_a_few_ms_or_a_tenth_of_the_shortest_watchdog() -> None:
    cfg = _config(interface='virtual', channel='unused')
    assert (cfg.encoder_timeout, cfg.effort_timeout) == (0.05, 0.05)
    assert BridgeRunner(cfg).send_timeout == BridgeRunner.SEND_TIMEOUT == 0.005
    fast = _config(interface='virtual', channel='unused', encoder_timeout=0.02)
    assert BridgeRunner(fast).send_timeout == pytest.approx(0.002)
    twitchy = _config(interface='virtual', channel='unused', effort_stale_periods=5)  # 10 ms
    assert BridgeRunner(twitchy).send_timeout == pytest.approx(0.001)
    slow = _config(interface='virtual', channel='unused', encoder_timeout=1.0, rate_hz=10.0)
    assert BridgeRunner(slow).send_timeout == 0.005


# ---------------------------------------------------------------- virtual


@pytest.fixture
def full_peer() -> Iterator[tuple[str, can.BusABC]]:
    """A virtual channel whose other receiver holds 4 frames and is never read."""
    channel = f'send-bound-{os.getpid()}-{next(_channels)}'
    peer = can.Bus(interface='virtual', channel=channel, rx_queue_size=4)
    try:
        yield channel, peer
    finally:
        while peer.recv(0.0) is not None:  # frees a send the old code left waiting
            pass
        peer.shutdown()


def test_a_send_that_finds_no_room_fails_within_the_bound(full_peer) -> None:
    channel, peer = full_peer
    runner = BridgeRunner(_config(interface='virtual', channel=channel))
    runner.open()
    with runner.lock:
        runner._send([FRAME] * 4)  # the peer's queue is full now
    assert (runner.tx, runner.send_errors) == (4, 0) and runner.bus is not None

    def send_one() -> None:
        with runner.lock:
            runner._send([FRAME])

    done, took = finishes(send_one, 2.0)
    drained = 0
    while peer.recv(0.0) is not None:
        drained += 1
    assert done, 'send blocked with the receiver full'
    # The frame waited its bound and failed, the fault's zero torque waited once more (and
    # failed: IDLE is not tried), then the bus was closed: twice the bound, not for ever
    # (the upper limit is what scheduling on a loaded 2-core host at nice 19 may add).
    assert 2 * runner.send_timeout <= took < SLACK, took
    assert drained == 4  # neither the frame nor the zero torque got through
    assert (runner.tx, runner.send_errors, runner.bus) == (4, 1, None)
    assert runner.core.fault is not None
    assert runner.core.fault.startswith('bus error: send failed: Could not send message')
    assert runner.stop(confirm_timeout=0.0) is False  # reopened, sent, closed: no drive


def test_the_bus_thread_faults_reopens_and_stops_when_nothing_drains(full_peer) -> None:
    channel, peer = full_peer
    cfg = _config(interface='virtual', channel=channel, reconnect_period=0.05)
    faults: list[str] = []
    runner = BridgeRunner(cfg, on_fault=faults.append).start()
    try:
        # 4 frames fill the peer (two ticks); every send after that fails within its bound,
        # on the first bus and on each one reopened every reconnect_period.
        assert _wait(lambda: runner.send_errors >= 3, 2.0), (runner.tx, runner.send_errors)
        assert runner.alive and runner.reconnects >= 2 and runner.tx == 4
        assert len(faults) == 1 and faults[0].startswith('bus error: send failed')
        assert runner.lock.acquire(timeout=0.1)  # held for a bounded send at most
        runner.lock.release()
    finally:
        done, took = finishes(lambda: runner.stop(timeout=1.0, confirm_timeout=0.0), 3.0)
        if not done:
            while peer.recv(0.0) is not None:
                pass
    assert done and took < 2 * SLACK and not runner.alive, took


# ---------------------------------------------------------------- slcan on a pty


class Pty:
    """A raw pty pair; the bus opens the slave, nobody reads the master unless told to."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self._reading = threading.Event()
        self._reader: threading.Thread | None = None

    def fill(self) -> int:
        """Write into the pty from a second descriptor until not one more byte fits.

        The kernel moves what was written towards the master's side in the background, so
        room can appear after a write was refused: fill again until a pass fits nothing.
        """
        fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)
        total = 0
        try:
            for _ in range(100):
                got, chunk = 0, 4096
                while chunk:
                    try:
                        got += os.write(fd, b'x' * chunk)
                    except BlockingIOError:
                        chunk //= 2
                total += got
                if not got and total:
                    return total
                time.sleep(0.05)
        finally:
            os.close(fd)
        raise AssertionError(f'the pty never filled ({total} bytes written)')

    def read_from_now_on(self) -> None:
        """The adapter drains again: read the master until close()."""
        os.set_blocking(self.master, False)

        def run() -> None:
            while not self._reading.is_set():
                try:
                    os.read(self.master, 65536)
                except BlockingIOError:
                    time.sleep(0.001)
                except OSError:
                    return

        self._reader = threading.Thread(target=run, daemon=True)
        self._reader.start()

    def close(self) -> None:
        self._reading.set()
        if self._reader is not None:
            self._reader.join(2.0)
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def pty() -> Iterator[Pty]:
    pair = Pty()
    try:
        yield pair
    finally:
        pair.close()


def _runner_on_full_pty(pty: Pty, interface: str, **values: object) -> BridgeRunner:
    """A runner whose bus opened while there was room; then the pty is filled."""
    cfg = _config(interface=interface, channel=pty.path, **values)
    runner = BridgeRunner(cfg)
    runner.open()
    assert pty.fill() > 1000
    return runner


def _stop_after_draining(pty: Pty, runner: BridgeRunner) -> tuple[bool, float]:
    """The adapter reads again, so a send the old code left waiting returns; then stop."""
    pty.read_from_now_on()
    return finishes(lambda: runner.stop(timeout=2.0, confirm_timeout=0.0), 5.0)


REOPEN_UNBOUNDED = pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="python-can's slcan opens its port (serial_for_url, no write_timeout) and writes "
    "'C', the bitrate and 'O' to it inside __init__, before it returns: only replacing its "
    'private _write (as FastSlcanBus does) or patching serial_for_url could bound those '
    "writes, so a reopen on a pty that is still full waits for ever under the runner's lock",
)


@pytest.mark.parametrize('interface', ['slcan', 'slcan-fast'])
def test_slcan_a_send_that_finds_the_pty_full_fails_within_the_bound(pty, interface) -> None:
    runner = _runner_on_full_pty(pty, interface)

    def send_one() -> None:
        with runner.lock:
            runner._send([FRAME])

    done, took = finishes(send_one, 2.0)
    state = (runner.tx, runner.send_errors, runner.bus, runner.core.fault)
    _stop_after_draining(pty, runner)  # closes the bus the old code's late send left open
    assert done, 'send blocked on the full pty'
    # The frame, the fault's zero torque and closing the port ('C') each waited its bound
    # and failed: slcan's close the write_timeout the zero torque's send set, slcan-fast's
    # its COMMAND_TIMEOUT.
    close = runner.send_timeout if interface == 'slcan' else FastSlcanBus.COMMAND_TIMEOUT
    assert 2 * runner.send_timeout + close <= took < SLACK, took
    assert state == (0, 1, None, 'bus error: send failed: Could not write to serial device')


def _started_on_full_pty(pty, interface: str) -> tuple[BridgeRunner, list[str]]:
    """The runner's bus thread started on the full pty, and the faults it reports."""
    runner = _runner_on_full_pty(pty, interface)
    faults: list[str] = []
    runner.on_fault = faults.append
    runner.start()
    return runner, faults


@pytest.mark.parametrize('interface', ['slcan', 'slcan-fast'])
def test_slcan_on_a_pty_nobody_reads_the_bus_thread_faults(pty, interface) -> None:
    runner, faults = _started_on_full_pty(pty, interface)
    try:
        assert _wait(lambda: bool(faults), 2.0), 'no fault: the first send is still waiting'
        assert faults == ['bus error: send failed: Could not write to serial device']
        assert runner.send_errors == 1 and runner.tx == 0
    finally:
        done, took = _stop_after_draining(pty, runner)
    assert done and not runner.alive, took


@pytest.mark.parametrize('interface', [pytest.param('slcan', marks=REOPEN_UNBOUNDED), 'slcan-fast'])
def test_reopened_on_a_pty_still_full_the_bus_thread_leaves_the_lock_free(pty, interface) -> None:
    runner, faults = _started_on_full_pty(pty, interface)
    try:
        assert _wait(lambda: bool(faults), 2.0), 'no fault: the first send is still waiting'
        # The loop reopens at once after a failure, then every reconnect_period.
        assert runner.lock.acquire(timeout=0.2), 'the bus thread holds the lock in the reopen'
        runner.lock.release()
        assert _wait(lambda: runner.open_failures >= 1, 1.0)  # it tried, and gave up
        assert runner.bus is None and runner.reconnects == 0
    finally:
        done, took = _stop_after_draining(pty, runner)
    assert done and not runner.alive, took


@pytest.mark.parametrize('interface', [pytest.param('slcan', marks=REOPEN_UNBOUNDED), 'slcan-fast'])
def test_stopped_on_a_pty_still_full_stop_returns_after_a_bounded_reopen(pty, interface) -> None:
    """stop() reopens a failed bus for its zero torque and IDLE; on a full pty that fails.

    No bus thread: a send has failed the bus (as in the loop), then stop() is called.
    """
    runner = _runner_on_full_pty(pty, interface)
    notices: list[str] = []
    runner.on_notice = lambda level, text: notices.append(text)

    def fail_the_bus() -> None:
        with runner.lock:
            runner._send([FRAME])

    done, _ = finishes(fail_the_bus, 2.0)
    if not done:
        _stop_after_draining(pty, runner)  # frees the old code's send, closes its bus
    assert done, 'send blocked on the full pty'
    assert runner.bus is None and runner.send_errors == 1
    result: list[bool] = []
    done, took = finishes(lambda: result.append(runner.stop(confirm_timeout=0.0)), 2.0)
    if not done:  # the adapter reads again: the reopen the old code left waiting returns
        pty.read_from_now_on()
        _wait(lambda: bool(result), 5.0)
    assert done, "stop() waits in the reopen's writes"
    assert FastSlcanBus.COMMAND_TIMEOUT <= took < SLACK, took
    assert result == [False] and runner.bus is None
    assert [t for t in notices if t.startswith('shutdown: cannot reopen the bus')] == [
        'shutdown: cannot reopen the bus for zero torque and IDLE (Could not write to serial '
        "device); the drive's own watchdog must disarm it"
    ]
