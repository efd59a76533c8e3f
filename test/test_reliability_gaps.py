"""Issue 21: the emulated ODrive notices that its bus went away, on a clock of the test's own.

``emulator_runner.run_realtime`` with a stand-in bus and clock: the bus works, then its
adapter goes (every receive and send fails, or, as a hung-up pty does, reads return nothing
at once and writes fail). The runner must stop by itself ``bus_lost_after_s`` later, say why
in ``emu.bus_lost`` and in one 'bus-lost' event; a quiet healthy bus and a glitch shorter than
that limit must not stop it, nor a glitch long after an earlier one on a bus where the
drive's own sends succeed (a failure is over when a frame comes in or goes out). The
process half (the hub killed under a running emulator) is in test_reliability_gaps_ros.py.
"""

from __future__ import annotations

from dataclasses import replace
import threading

import can
import pytest

from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
from fdtsmc_ros.emulator.emulator_runner import run_realtime
from fdtsmc_ros.emulator.odrive_firmware import OdriveEmulator

pytestmark = pytest.mark.pure

LOST_AFTER = 0.5  # s, bus_lost_after_s in these runs
GIVE_UP = 5.0  # s of the stand-in clock: the runner has not stopped by itself
READ_ERROR = 'Could not read from serial device'
WRITE_ERROR = 'Could not write to serial device'
# A frame for no node of this drive (ignored by it): other traffic on a healthy bus.
INF = float('inf')
OTHER = can.Message(arbitration_id=0x7E1, data=b'\x00' * 8, is_extended_id=False)


class Clock:
    """Time moves only when the bus waits: the run is the same on any host."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class StandInBus:
    """Healthy outside the ``gone`` windows (s from the start); inside one, the adapter is gone.

    ``mode`` 'errors': receive and send raise (a USB adapter unplugged); 'hangup': receive
    returns nothing at once and send raises (a pty whose hub died reads EOF, writes EIO).
    While healthy it carries OTHER every ``every`` s and sends succeed.
    """

    def __init__(
        self,
        clock: Clock,
        stop: threading.Event,
        gone: list[tuple[float, float]],
        mode: str = 'errors',
        every: float | None = 0.01,
    ) -> None:
        self.clock, self.stop = clock, stop
        self.windows = [(clock.t + a, clock.t + b) for a, b in gone]
        self.mode, self.every = mode, every
        self.next_frame = clock.t + (every or 0.0)
        self.sent = 0

    def gone(self) -> bool:
        return any(a <= self.clock.t < b for a, b in self.windows)

    def _advance(self, dt: float) -> None:
        self.clock.t += dt
        if self.windows and self.clock.t - self.windows[-1][0] > GIVE_UP:
            self.stop.set()  # a runner that never notices ends the test instead of hanging

    def recv(self, timeout: float | None = None) -> can.Message | None:
        wait = timeout or 0.0
        if self.gone():
            self._advance(1e-4)
            if self.mode == 'errors':
                raise can.CanOperationError(READ_ERROR)
            return None
        if self.every is not None and self.clock.t + wait >= self.next_frame:
            self._advance(max(0.0, self.next_frame - self.clock.t))
            self.next_frame += self.every
            return OTHER
        self._advance(max(wait, 1e-5))
        return None

    def send(self, msg: can.Message) -> None:
        if self.gone():
            raise can.CanOperationError(WRITE_ERROR)
        self.sent += 1


def run(bus_kw: dict, stop_at: float | None = None):
    """Run a drive on a StandInBus; returns (emu, events, clock start, stop_event)."""
    clock, stop = Clock(), threading.Event()
    start = clock.t
    bus = StandInBus(clock, stop, **bus_kw)
    if stop_at is not None:
        timer_bus_recv = bus.recv

        def recv(timeout=None):  # noqa: ANN001, ANN202 - the bus's signature
            if clock.t - start >= stop_at:
                stop.set()
            return timer_bus_recv(timeout)

        bus.recv = recv  # type: ignore[method-assign]
    emu = OdriveEmulator(bus, replace(EmulatorConfig(), bus_lost_after_s=LOST_AFTER))
    events: list[dict] = []
    emu.on_event = events.append
    run_realtime(emu, stop, clock=clock)
    return emu, [e for e in events if e['event'] == 'bus-lost'], start, stop, bus


@pytest.mark.parametrize('mode', ['errors', 'hangup'])
def test_runner_stops_by_itself_when_the_bus_is_gone_and_says_why(mode: str) -> None:
    gone_at = 1.0
    emu, lost, start, stop, bus = run({'gone': [(gone_at, INF)], 'mode': mode})
    assert not stop.is_set(), 'the runner kept going on a dead bus'
    assert bus.sent > 0  # it was talking before the bus went
    assert emu.bus_lost is not None
    (event,) = lost
    assert event['reason'] == emu.bus_lost
    # within a heartbeat (0.1 s: the drive's own sends) of the limit, never before it
    waited = event['t'] - (start + gone_at)
    assert LOST_AFTER <= waited <= LOST_AFTER + 0.15, waited
    assert f'bus failed for {LOST_AFTER:.1f} s' in emu.bus_lost
    # the last failure named: what a user reads to find the cause (a hung-up pty's reads
    # return nothing, so only its sends fail)
    assert (READ_ERROR if mode == 'errors' else 'last: send failed') in emu.bus_lost


def test_a_quiet_healthy_bus_never_stops_the_runner() -> None:
    emu, lost, _, stop, _ = run({'gone': [], 'every': None}, stop_at=3.0)
    assert stop.is_set() and emu.t >= 2.9
    assert emu.bus_lost is None and lost == []


def test_a_glitch_shorter_than_the_limit_does_not_stop_the_runner() -> None:
    # the adapter is gone twice for 60 % of the limit, with traffic flowing in between: the
    # two glitches together are longer than the limit, but no failure lasted that long
    short = 0.6 * LOST_AFTER
    glitches = {'gone': [(1.0, 1.0 + short), (1.0 + 2 * short, 1.0 + 3 * short)]}
    emu, lost, _, stop, _ = run(glitches, stop_at=3.0)
    assert stop.is_set() and emu.t >= 2.9
    assert emu.bus_lost is None and lost == []
    assert emu.stats.rejected['bus receive error'] > 0  # it did see the glitch


def test_a_glitch_long_ago_on_a_quiet_bus_does_not_make_the_next_one_fatal() -> None:
    # no other traffic (the bridge not started yet); the drive's own heartbeats go out fine
    glitches = {'gone': [(1.0, 1.3), (20.0, 20.001)], 'every': None}
    emu, lost, _, stop, _ = run(glitches, stop_at=25.0)
    assert emu.bus_lost is None and lost == []
    assert stop.is_set() and emu.t >= 24.9
