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
when the pty is full, for at most the wait the caller allowed: a frame's send `timeout`
(python-can's meaning: None waits as long as it takes), and for the adapter's commands (the
open sequence 'C', bitrate, 'O', and shutdown's 'C') `FastSlcanBus.COMMAND_TIMEOUT`.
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

    # The longest an adapter command (the open sequence 'C', bitrate, 'O'; shutdown's 'C')
    # waits for room before the open or shutdown fails. python-can's slcan opens its port
    # with no write timeout, so on an adapter that stopped reading its open blocked for ever,
    # and the bridge reopens right after a send failure and in stop(), holding its lock. A
    # command is at most 6 bytes: an adapter that reads at all has room for it within a few
    # byte times (0.5 ms at 115200 baud; a full-speed USB adapter takes data every 1 ms; a pty
    # being read at once), so one with none after 5 ms has stopped, as the bridge's
    # SEND_TIMEOUT judges a frame. Then a failed reopen, every reconnect_period, holds the
    # bridge's lock for 5 ms, and a fault's close adds 5 ms to its two bounded sends.
    COMMAND_TIMEOUT = 0.005

    _batch: list[bytes] | None = None
    _sending = False  # slcanBus.send is writing a frame: its timeout, not COMMAND_TIMEOUT

    def __init__(self, channel: str, *args: Any, **kwargs: Any) -> None:
        """slcanBus's; an open that fails (a command that found no room) closes its port."""
        try:
            super().__init__(channel, *args, **kwargs)
        except BaseException:
            port = getattr(self, 'serialPortOrig', None)  # None: the port did not open
            if port is not None:
                port.close()  # else a bridge retrying every reconnect_period leaks a fd each
            raise

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """python-can's send: the line waits at most `timeout` for room (None: no limit)."""
        self._sending = True
        try:
            super().send(msg, timeout)  # sets the port's write_timeout, which _write reads
        finally:
            self._sending = False

    def _write(self, string: str) -> None:
        line = string.encode() + self.LINE_TERMINATOR
        if self._batch is not None:
            self._batch.append(line)
            return
        port = self.serialPortOrig
        self._write_all(line, port.write_timeout if self._sending else self.COMMAND_TIMEOUT)

    def send_many(self, msgs: Sequence[can.Message], timeout: float | None = None) -> None:
        """Send `msgs` in order with one write, as `send` would each, `timeout` for all.

        `timeout` as python-can's send: None waits for room as long as it takes; a number
        raises CanOperationError once that long has passed without the whole batch written
        (a part may be out, as with pyserial's write timeout). The port's write_timeout is
        left as it is: changing it is a tcsetattr, and the lines are only collected here.
        """
        keep = self.serialPortOrig.write_timeout
        self._batch = []
        try:
            for msg in msgs:
                super().send(msg, keep)
        finally:
            data, self._batch = b''.join(self._batch), None
        if data:
            self._write_all(data, timeout)

    def shutdown(self) -> None:
        """slcanBus's; the port is closed even when the closing 'C' found no room."""
        try:
            super().shutdown()
        finally:
            self.serialPortOrig.close()  # a second close does nothing

    def _write_all(self, data: bytes, timeout: float | None) -> None:
        """All of `data`; wait for room (up to `timeout`; None: no limit) only when full."""
        view = memoryview(data)
        with error_check('Could not write to serial device'):
            fd = self.serialPortOrig.fileno()  # a closed port: a CanOperationError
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
