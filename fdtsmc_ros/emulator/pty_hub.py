"""A virtual CAN bus across processes: slcan over pseudo-terminals, joined by a tiny hub.

There is no SocketCAN here, and python-can's `slcan` interface talks to one serial device.
A pty pair alone joins exactly two ends, and the master end does not speak slcan. So the
hub owns N pty pairs: each process opens python-can `slcan` on its own pty *slave* path
(`/dev/pts/K`), and the hub, holding the masters, plays the part of N slcan adapters on one
bus: a frame line (`t`, `T`, `r`, `R`) written by one port goes to every other open port
(not back to its sender, as a CAN controller does not receive its own frames).

    python -m fdtsmc_ros.emulator.pty_hub --ports 3          # prints the three slave paths
    bus = open_bus('slcan', '/dev/pts/5')               # in each process

Details that matter:

- A port forwards and receives only between the adapter commands `O` (open) and `C`
  (close), like a real adapter. A `C` on an open port discards what is still queued for it:
  its user is closing, or a new user starts after one that died open (python-can sends `C`
  first when given a bitrate; pyserial also empties the pty's input as it opens), so a new
  user does not read an old one's frames. Nothing is discarded on `O`: a client may then be
  reading the replies to its own configuration commands, and pyserial (VMIN 0) raises
  "readiness to read but returned no data" when they vanish between its select and read.
  Frames sent before a port is open do not reach it (`wait_open` helps tests).
  Config commands (`S8`, an empty line, ...) get the slcan OK (a CR); a malformed or
  unknown line gets a BEL; both are ignored by python-can's reader.
- The hub keeps every slave fd open itself, and sets it raw at once: otherwise the pty
  echoes what the hub writes before the client has opened it, and the master reads EIO
  whenever no client has the slave open.
- python-can's slcan sleeps 2 s after opening the port (for USB adapters that reset);
  pass `sleep_after_open=0` (`open_bus` does). `tty_baudrate` and `rtscts` are irrelevant
  on a pty (pyserial ignores the failing modem-line ioctls).
- A client that stops reading fills its pty; the hub buffers up to `max_backlog` bytes for
  it and then drops whole frames for that port only (counted in `stats.dropped`).
- No bit timing is modelled: frames move as fast as the processes can exchange them.

Measured (2026-12-13, this 2-core container with other jobs running, load ~3.5; python-can
4.6.1) with `python -m fdtsmc_ros.emulator.pty_hub --bench [--bench-interface slcan-fast]`:
hub thread plus one client in the bench process, the peer in a second process; round trip
= one 8-byte frame out and its echo back, 1000 pings; rate = a 20000-frame burst from the
peer, first to last frame received, none dropped.

    stock slcan:  round trip median 0.63 ms (p99 0.8-3.2 ms), receive ~3200 frames/s
    slcan-fast:   round trip median 0.26 ms (p99 ~3.6 ms),   receive ~29900 frames/s

A bridge-shaped loop (`python -m fdtsmc_ros.bench.loop_bench --rate R --interface I`: hub,
emulator and host in three processes; per period one torque command and two count polls):
at 1 kHz, stock slcan cannot hold the period (3 s of periods
took 3.7 s at load 2.6, reply latency median 1.8 ms; at load 4 the backlog grew to ~0.5 s)
while slcan-fast holds it (5998/6000 replies, the rest in flight at the end; median
0.6-1.5 ms, p99 8-34 ms depending on load). At 500 Hz both keep up (median 1.6 / 0.4 ms).
Use `slcan-fast` (see `buses`) for loops above a few hundred Hz.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
import os
import select
import signal
import sys
import termios
import threading
import time
import tty

import can

from fdtsmc_ros.can.buses import open_bus

__all__ = ['PtyHub', 'open_bus', 'valid_frame_line', 'bench']

OK = b'\r'
BEL = b'\a'
_HEX = frozenset(b'0123456789abcdefABCDEF')
_FRAME_FORMS = {
    ord('t'): (3, True, 0x7FF),
    ord('T'): (8, True, 0x1FFFFFFF),
    ord('r'): (3, False, 0x7FF),
    ord('R'): (8, False, 0x1FFFFFFF),
}
_REPLIES = {ord('V'): b'V1013\r', ord('v'): b'v1013\r', ord('N'): b'NPTYH\r', ord('F'): b'F00\r'}


def valid_frame_line(line: bytes) -> bool:
    """True for a well-formed classic slcan frame line (without its terminator)."""
    form = _FRAME_FORMS.get(line[0]) if line else None
    if form is None:
        return False
    id_len, has_data, id_max = form
    if len(line) < id_len + 2:
        return False
    ident, dlc_ch = line[1 : 1 + id_len], line[1 + id_len]
    if not (set(ident) <= _HEX and 0x30 <= dlc_ch <= 0x38):
        return False
    dlc = dlc_ch - 0x30
    data = line[2 + id_len :]
    if int(ident, 16) > id_max:
        return False
    if has_data:
        return len(data) == 2 * dlc and set(data) <= _HEX
    return not data


@dataclass
class HubStats:
    forwarded: int = 0
    malformed: int = 0
    dropped: list[int] = field(default_factory=list)


class _Port:
    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.open = False

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class PtyHub:
    """N slcan ports on one virtual bus; `with PtyHub(3) as hub: hub.paths` runs a thread."""

    def __init__(self, n_ports: int = 2, max_backlog: int = 1 << 16) -> None:
        if n_ports < 2:
            raise ValueError('a bus needs at least two ports')
        self.ports = [_Port() for _ in range(n_ports)]
        self.max_backlog = max_backlog
        self.stats = HubStats(dropped=[0] * n_ports)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None

    @property
    def paths(self) -> list[str]:
        return [port.path for port in self.ports]

    def wait_open(self, indices: Sequence[int] | None = None, timeout: float = 2.0) -> bool:
        """Wait until the given ports (default all) have been opened by their clients.

        Frames sent before a port is open are not delivered to it, as on a real bus whose
        adapter is not yet on; tests that must see the first frames wait here first.
        """
        ports = [self.ports[i] for i in (range(len(self.ports)) if indices is None else indices)]
        end = time.monotonic() + timeout
        while not all(port.open for port in ports):
            if time.monotonic() > end:
                return False
            time.sleep(0.001)
        return True

    def _queue(self, port: _Port, index: int, data: bytes) -> None:
        if len(port.outbuf) + len(data) > self.max_backlog:
            self.stats.dropped[index] += 1
            return
        port.outbuf += data

    def _flush(self, port: _Port) -> None:
        if port.outbuf:
            try:
                n = os.write(port.master, port.outbuf)
            except (BlockingIOError, InterruptedError):
                return
            del port.outbuf[:n]

    def _line(self, index: int, line: bytes) -> None:
        port = self.ports[index]
        if line.endswith(b'\n'):
            line = line[:-1]
        head = line[0] if line else 0
        if head in _FRAME_FORMS:
            if not (port.open and valid_frame_line(line)):
                self.stats.malformed += 1
                self._queue(port, index, BEL)
                return
            data = line + OK
            for j, other in enumerate(self.ports):
                if j != index and other.open:
                    self._queue(other, j, data)
            self.stats.forwarded += 1
            return
        if head in (ord('O'), ord('L')):
            port.open = True
        elif head == ord('C'):
            if port.open:  # its user closes, or a new one starts after one that died open
                termios.tcflush(port.slave, termios.TCIFLUSH)
                port.outbuf.clear()
            port.open = False
        elif head in _REPLIES:
            self._queue(port, index, _REPLIES[head])
            return
        self._queue(port, index, OK)

    def _read(self, index: int) -> None:
        port = self.ports[index]
        try:
            chunk = os.read(port.master, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        port.inbuf += chunk
        while True:
            cut = port.inbuf.find(OK)
            if cut < 0:
                if len(port.inbuf) > 256:  # garbage without terminator
                    port.inbuf.clear()
                    self.stats.malformed += 1
                return
            line = bytes(port.inbuf[:cut])
            del port.inbuf[: cut + 1]
            self._line(index, line)

    def serve(self) -> None:
        """Forward until `stop()`; usually run by `start()` in a thread."""
        masters = {port.master: i for i, port in enumerate(self.ports)}
        while not self._stop.is_set():
            writers = [port.master for port in self.ports if port.outbuf]
            readable, writable, _ = select.select([*masters, self._wake_r], writers, [], 0.5)
            for fd in readable:
                if fd == self._wake_r:
                    os.read(fd, 64)
                else:
                    self._read(masters[fd])
            for port in self.ports:
                self._flush(port)

    def start(self) -> PtyHub:
        self._thread = threading.Thread(target=self.serve, name='pty-hub', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b'x')
        if self._thread is not None:
            self._thread.join(2.0)
        for port in self.ports:
            port.close()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def __enter__(self) -> PtyHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _bench_peer(path: str, ready: object, pings: int, burst: int, interface: str) -> None:
    """Bench peer (own process): answer `pings` frames with id + 1, then send `burst` frames."""
    bus = open_bus(interface, path)
    ready.set()  # type: ignore[attr-defined]
    for _ in range(pings):
        msg = bus.recv(2.0)
        if msg is None:
            break
        bus.send(
            can.Message(
                arbitration_id=(msg.arbitration_id + 1) & 0x7FF, is_extended_id=False, data=msg.data
            )
        )
    blast = can.Message(arbitration_id=0x200, is_extended_id=False, data=bytes(8))
    for _ in range(burst):
        bus.send(blast)
    time.sleep(0.2)
    bus.shutdown()


def bench(pings: int = 1000, burst: int = 20000, interface: str = 'slcan') -> dict[str, float]:
    """Round trip (ping-pong) and one-way receive rate between two processes through a hub.

    The receive rate is python-can slcan's reader at full load (the hub buffers the burst,
    so nothing is dropped): the first to the last frame of the burst.
    """
    import multiprocessing as mp
    import statistics

    ctx = mp.get_context('spawn')
    with PtyHub(2, max_backlog=64 * burst) as hub:
        ready = ctx.Event()
        peer = ctx.Process(target=_bench_peer, args=(hub.paths[1], ready, pings, burst, interface))
        peer.start()
        ready.wait(10.0)
        bus = open_bus(interface, hub.paths[0])
        hub.wait_open()
        rtts = []
        ping = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(range(8)))
        for k in range(pings):
            t0 = time.perf_counter()
            bus.send(ping)
            reply = bus.recv(1.0)
            rtts.append(time.perf_counter() - t0)
            if reply is None or reply.arbitration_id != 0x101:
                raise RuntimeError(f'ping {k}: bad reply {reply}')
        got, first, last = 0, 0.0, 0.0
        while got < burst and bus.recv(2.0) is not None:
            last = time.perf_counter()
            first = first or last
            got += 1
        bus.shutdown()
        peer.join(5.0)
    rtts.sort()
    return {
        'rtt_median_ms': 1e3 * statistics.median(rtts),
        'rtt_p99_ms': 1e3 * rtts[int(0.99 * (len(rtts) - 1))],
        'rx_frames_per_s': (got - 1) / (last - first) if got > 1 else 0.0,
        'burst_received': got,
        'burst_sent': burst,
        'dropped': sum(hub.stats.dropped),
    }


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    ap.add_argument('--ports', type=int, default=2, help='number of ports (default 2)')
    ap.add_argument(
        '--link',
        metavar='PREFIX',
        help='also create symlinks PREFIX0, PREFIX1, ... to the pty paths',
    )
    ap.add_argument(
        '--bench',
        action='store_true',
        help='instead, measure round trip and throughput between two processes',
    )
    ap.add_argument('--bench-interface', default='slcan', choices=('slcan', 'slcan-fast'))


def run(args: argparse.Namespace) -> int:
    if args.bench:
        for key, value in bench(interface=args.bench_interface).items():
            print(f'{key}: {value:.3f}' if isinstance(value, float) else f'{key}: {value}')
        return 0
    hub = PtyHub(args.ports)
    links = []
    if args.link:
        for i, path in enumerate(hub.paths):
            link = f'{args.link}{i}'
            if os.path.islink(link):
                os.unlink(link)
            os.symlink(path, link)
            links.append(link)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    hub.start()
    for path in hub.paths:
        print(path, flush=True)
    while not stop.wait(0.5):
        pass
    hub.stop()
    for link in links:
        os.unlink(link)
    print(
        f'forwarded {hub.stats.forwarded}, malformed {hub.stats.malformed}, '
        f'dropped {hub.stats.dropped}',
        file=sys.stderr,
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m fdtsmc_ros.emulator.pty_hub',
        description='Virtual CAN bus for python-can slcan: prints one pty path per port, '
        'then forwards frames between them until SIGINT/SIGTERM.',
    )
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
