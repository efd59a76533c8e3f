"""slcan-fast's writes: straight to the pty, waiting for room only when it is full.

The composed rig loop sends its torque frame from the tick (docs/design/composed.md); a
write that returns without a second system call is what these check keeps true, and that
nothing is lost or reordered when the pty is full (the reader late), and that a reader who
never comes ends in the send's timeout (send_many's too) as a python-can error, not a hang.
The adapter commands (the open sequence, shutdown's 'C') wait at most COMMAND_TIMEOUT, and
a bus that fails to open or close that way leaves no descriptor open.
"""

from __future__ import annotations

from collections.abc import Iterator
import os
import threading
import time
import tty

import can
import pytest
from test_bridge_send_bound import SLACK, Pty, finishes

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.buses import FastSlcanBus, open_bus

pytestmark = pytest.mark.pure


@pytest.fixture
def pty_bus():
    """A FastSlcanBus on one end of a raw pty pair, and the other end's descriptor."""
    master, slave = os.openpty()
    tty.setraw(slave)
    bus = open_bus('slcan-fast', os.ttyname(slave))
    assert isinstance(bus, FastSlcanBus)
    try:
        yield bus, master
    finally:
        bus.shutdown()
        os.close(master)
        os.close(slave)


def _line(m: can.Message) -> bytes:
    """The slcan line python-can writes for a standard-id frame."""
    if m.is_remote_frame:
        return b'r%03X%d\r' % (m.arbitration_id, m.dlc)
    return b't%03X%d%s\r' % (m.arbitration_id, m.dlc, bytes(m.data).hex().upper().encode())


def _drain(fd: int, until: bytes, limit_s: float = 10.0) -> bytes:
    """Everything the bus wrote, read until `until` ends it (or the limit)."""
    out = bytearray()
    end = time.monotonic() + limit_s
    os.set_blocking(fd, False)
    while not out.endswith(until) and time.monotonic() < end:
        try:
            out += os.read(fd, 65536)
        except BlockingIOError:
            time.sleep(0.001)
    return bytes(out)


def test_the_line_goes_out_in_one_write_call(pty_bus, monkeypatch) -> None:
    bus, master = pty_bus
    _drain(master, b'O\r', 2.0)  # the open sequence
    calls: list[int] = []
    real_write = os.write

    def counting_write(fd: int, data) -> int:
        calls.append(len(data))
        return real_write(fd, data)

    def no_select(*_):
        raise AssertionError('select after a complete write')

    monkeypatch.setattr(os, 'write', counting_write)
    monkeypatch.setattr('fdtsmc_ros.can.buses.select.select', no_select)
    one = p.set_input_torque(0, 0.25)
    batch = [p.set_input_torque(0, 0.5), p.poll(p.Cmd.GET_ENCODER_COUNT, 0)]
    bus.send(one)
    bus.send_many(batch)
    bus.send_many(batch, timeout=0.005)  # bounded: still one write, no select
    monkeypatch.undo()
    two = _line(batch[0]) + _line(batch[1])
    expected = _line(one) + two + two
    assert calls == [len(_line(one)), len(two), len(two)]
    assert _drain(master, expected, 2.0) == expected
    assert bus.serialPortOrig.write_timeout is None  # send_many left the port's setting


def test_a_full_pty_waits_for_the_reader_and_loses_nothing(pty_bus, monkeypatch) -> None:
    bus, master = pty_bus
    import select as select_module

    waits: list[object] = []
    real_select = select_module.select

    def counting_select(*args):
        waits.append(args[3] if len(args) > 3 else None)
        return real_select(*args)

    monkeypatch.setattr('fdtsmc_ros.can.buses.select.select', counting_select)
    _drain(master, b'O\r', 2.0)
    # ~440 kB: more than any pty holds (Linux caps its buffer near 64 kB; 20 kB here)
    frames = [p.encoder_count(i % 2, i, 0) for i in range(20000)]
    expected = b''.join(_line(m) for m in frames)
    got = bytearray()

    def late_reader() -> None:
        time.sleep(0.3)
        got.extend(_drain(master, expected[-24:]))

    reader = threading.Thread(target=late_reader)
    reader.start()
    bus.send_many(frames)  # write_timeout None: waits for room, as pyserial did
    reader.join(15.0)
    monkeypatch.undo()
    assert bytes(got) == expected
    assert waits and all(w is None for w in waits)  # it waited for room, without a bound


def test_a_reader_that_never_comes_ends_in_the_write_timeout(pty_bus) -> None:
    bus, master = pty_bus
    _drain(master, b'O\r', 2.0)
    frame = p.encoder_count(0, 1, 0)
    with pytest.raises(can.CanOperationError, match='Could not write'):
        for _ in range(10000):  # ~220 kB, ten times what the pty holds
            bus.send(frame, timeout=0.05)
    os.set_blocking(master, False)
    while True:  # room again for the close sequence
        try:
            os.read(master, 65536)
        except BlockingIOError:
            break


@pytest.fixture
def pair() -> Iterator[Pty]:
    """A raw pty pair nobody reads until told to (test_bridge_send_bound.Pty)."""
    pty = Pty()
    try:
        yield pty
    finally:
        pty.close()


def _open_on(path: str) -> int:
    """How many of this process's descriptors are open on `path`."""
    n = 0
    for fd in os.listdir('/proc/self/fd'):
        try:
            n += os.readlink(f'/proc/self/fd/{fd}') == path
        except OSError:  # the listing's own descriptor, closed by now
            pass
    return n


@pytest.mark.parametrize('timeout', [0.0, 0.02])
def test_a_batch_that_finds_the_pty_full_fails_within_its_timeout(pair, timeout) -> None:
    bus = open_bus('slcan-fast', pair.path)
    try:
        assert pair.fill() > 1000
        batch = [p.set_input_torque(0, 0.5), p.poll(p.Cmd.GET_ENCODER_COUNT, 0)]
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError, match='Could not write to serial device'):
            bus.send_many(batch, timeout=timeout)
        took = time.monotonic() - t0
        assert timeout <= took < timeout + SLACK, took
        assert bus.serialPortOrig.write_timeout is None  # bounded without a tcsetattr
    finally:
        pair.read_from_now_on()
        bus.shutdown()


def test_a_frame_sent_without_a_timeout_waits_past_the_command_bound(pair) -> None:
    """A frame is not an adapter command: send(msg) waits for room as long as it takes."""
    bus = open_bus('slcan-fast', pair.path)
    reader = threading.Timer(0.2, pair.read_from_now_on)
    try:
        assert pair.fill() > 1000
        t0 = time.monotonic()
        reader.start()
        bus.send(p.encoder_count(0, 1, 0))
        took = time.monotonic() - t0
        reader.join()
        assert took > 10 * FastSlcanBus.COMMAND_TIMEOUT, took
    finally:
        reader.cancel()
        bus.shutdown()


@pytest.mark.parametrize('bitrate', [None, 1000000])
def test_opening_on_a_full_pty_fails_within_the_command_bound_and_closes_it(pair, bitrate) -> None:
    """The open sequence ('C', bitrate, 'O'; 'O' alone without a bitrate) is bounded."""
    assert pair.fill() > 1000
    before = _open_on(pair.path)
    result: list[object] = []

    def open_it() -> None:
        try:
            result.append(open_bus('slcan-fast', pair.path, bitrate))
        except can.CanError as exc:
            result.append(exc)

    done, took = finishes(open_it, 2.0)
    if not done:  # frees the open the old code left waiting, and closes what it opened
        pair.read_from_now_on()
        end = time.monotonic() + 2.0
        while not result and time.monotonic() < end:
            time.sleep(0.01)
        for bus in result:
            if isinstance(bus, can.BusABC):
                bus.shutdown()
    assert done, 'open blocked on the full pty'
    assert FastSlcanBus.COMMAND_TIMEOUT <= took < SLACK, took
    assert len(result) == 1 and isinstance(result[0], can.CanInitializationError)
    assert str(result[0]) == 'Could not write to serial device'
    assert _open_on(pair.path) == before  # the port it opened is closed again


def test_shutdown_on_a_full_pty_is_bounded_and_closes_the_port(pair) -> None:
    bus = open_bus('slcan-fast', pair.path, 1000000)
    before = _open_on(pair.path)
    assert pair.fill() > 1000
    errors: list[can.CanError] = []

    def shut() -> None:
        try:
            bus.shutdown()
        except can.CanError as exc:
            errors.append(exc)

    done, took = finishes(shut, 2.0)
    if not done:
        pair.read_from_now_on()  # frees the 'C' the old code left waiting
    assert done, "shutdown's 'C' blocked on the full pty"
    assert FastSlcanBus.COMMAND_TIMEOUT <= took < SLACK, took
    assert [str(e) for e in errors] == ['Could not write to serial device']
    assert not bus.serialPortOrig.is_open and _open_on(pair.path) == before - 1
