"""Opening python-can buses by name, plus `slcan-fast`: python-can's slcan without its costs.

python-can 4.6's `slcan` reads one byte per `read()` call (two syscalls a byte, ~22 bytes a
frame) and follows every write with pyserial's `flush()`, which is `tcdrain()`: on a pty
that blocks until the other end has read the line. Through `pty_hub` that tops out near
3000 received frames/s on this 2-core machine, too little for a 1 kHz loop polling two
axes. `FastSlcanBus` keeps the stock class (same wire format, same constructor arguments)
and replaces only `_read` (read whatever is waiting, split lines in the buffer) and
`_write` (no drain), and adds `send_many` (several frames in one write: a pty write costs
~90 us here, so a bridge period's three frames in one call save two thirds of that). Use it
with `open_bus('slcan-fast', path)`; `open_bus('slcan', ...)` is the stock interface.

Writes go to the descriptor directly. pyserial's `write` follows every `os.write` with a
`select` for writability, even when all was written: a second system call, and a second
release of the GIL, in the composed rig loop between the tick and its torque frame (where
another thread then holds the interpreter); there it was about half of the frame's send
time and most of the chain's tail (docs/design/composed.md). `select` is used here only
when the pty is full, bounded by the port's `write_timeout` as pyserial bounds it.
"""

from __future__ import annotations

from collections.abc import Sequence
import os
import re
import select
import time
from typing import Any

import can
from can.exceptions import error_check
from can.interfaces.slcan import slcanBus
from serial import SerialTimeoutException

_LINE_END = re.compile(rb'[\r\a]')


class FastSlcanBus(slcanBus):
    """slcan with buffered reads and undrained writes; otherwise python-can's slcanBus."""

    _batch: list[bytes] | None = None

    def _write(self, string: str) -> None:
        line = string.encode() + self.LINE_TERMINATOR
        if self._batch is not None:
            self._batch.append(line)
            return
        self._write_all(line)

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Send `msgs` in order with one write (all or, on an error, an exception)."""
        self._batch = []
        try:
            for msg in msgs:
                self.send(msg)
        finally:
            data, self._batch = b''.join(self._batch), None
        if data:
            self._write_all(data)

    def _write_all(self, data: bytes) -> None:
        """All of `data`; wait for room (up to the port's write_timeout) only when full."""
        view = memoryview(data)
        with error_check('Could not write to serial device'):
            port = self.serialPortOrig
            fd = port.fileno()  # a closed port: a CanOperationError like any failed write
            timeout = port.write_timeout  # None: as long as it takes, as pyserial waits
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                try:
                    view = view[os.write(fd, view) :]
                except BlockingIOError:  # the port is opened non-blocking: full
                    pass
                if not view:
                    return
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0.0:
                    raise SerialTimeoutException('Write timeout')
                _, ready, _ = select.select([], [fd], [], left)
                if not ready:
                    raise SerialTimeoutException('Write timeout')

    def _read(self, timeout: float | None) -> str | None:
        buf = self._buffer
        fd = self.serialPortOrig.fileno()
        deadline = None if timeout is None else time.monotonic() + timeout
        with error_check('Could not read from serial device'):
            while True:
                end = _LINE_END.search(buf)
                if end is not None:
                    line = buf[: end.end()].decode()
                    del buf[: end.end()]
                    return line
                left = None if deadline is None else max(0.0, deadline - time.monotonic())
                ready, _, _ = select.select([fd], [], [], left)
                if not ready:
                    return None
                chunk = os.read(fd, 65536)
                if not chunk:
                    return None
                buf += chunk


def open_bus(interface: str, channel: str, bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus; slcan variants skip the 2 s post-open sleep a pty does not need."""
    if interface in ('slcan', 'slcan-fast'):
        kwargs.setdefault('sleep_after_open', 0.0)
    if bitrate:
        kwargs['bitrate'] = bitrate
    if interface == 'slcan-fast':
        return FastSlcanBus(channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, **kwargs)
