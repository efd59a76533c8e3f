"""slcan-fast's writes: straight to the pty, waiting for room only when it is full.

The composed rig loop sends its torque frame from the tick (docs/design/composed.md); a
write that returns without a second system call is what these check keeps true, and that
nothing is lost or reordered when the pty is full (the reader late), and that a reader who
never comes ends in the port's write timeout as a python-can error, not a hang.
"""

from __future__ import annotations

import os
import threading
import time
import tty

import can
import pytest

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
    monkeypatch.undo()
    expected = _line(one) + _line(batch[0]) + _line(batch[1])
    assert calls == [len(_line(one)), len(_line(batch[0]) + _line(batch[1]))]
    assert _drain(master, expected, 2.0) == expected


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
