"""Bag writer and reader throughput on this machine, for ``fdtsmc bench``.

The recorder must keep up with 20,000 msg/s (what its subscriptions deliver); this measures
how far above that the writing path is: the bare ``mcap.writer.Writer`` (the library alone)
and :class:`~fdtsmc_ros.bag.writer.BagWriter` over it (chunk closing by time, statistics,
metadata.yaml), with small JointState messages, zstd chunks. Every bag written is read back
by the mcap library's reader and must hold every message. No rclpy import: the message is
fixed CDR bytes of a two-joint JointState.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
import time

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from fdtsmc_ros.bag.reader import BagReader
from fdtsmc_ros.bag.writer import BagWriter
from fdtsmc_ros.runs.entry import standalone

TOPIC = '/joint_states'
TYPE = 'sensor_msgs/msg/JointState'
T0 = 1_700_000_000_000_000_000
REQUIRED_MSGS_PER_S = 20_000


def joint_state_cdr(i: int) -> bytes:
    """CDR of JointState(stamp, name=[slider_to_cart, cart_to_pole], 2 positions, 2 velocities)."""
    import struct

    names = (b'slider_to_cart\x00', b'cart_to_pole\x00')
    out = bytearray(b'\x00\x01\x00\x00')  # CDR little endian header
    out += struct.pack('<iI', 1_700_000_000 + i // 1000, (i % 1000) * 1_000_000)
    out += struct.pack('<I', 1) + b'\x00' + b'\x00' * 3  # frame_id '' + pad
    out += struct.pack('<I', 2)
    for name in names:
        while (len(out) - 4) % 4:
            out += b'\x00'
        out += struct.pack('<I', len(name)) + name
    for values in ((0.001 * i, 0.01), (0.5, -0.25), ()):
        while (len(out) - 4) % 4:
            out += b'\x00'
        out += struct.pack('<I', len(values))
        if values:
            while (len(out) - 4) % 8:
                out += b'\x00'
            out += struct.pack(f'<{len(values)}d', *values)
    return bytes(out)


def _count(file: Path) -> int:
    with open(file, 'rb') as handle:
        summary = make_reader(handle).get_summary()
    return summary.statistics.message_count if summary and summary.statistics else 0


class _Clock:
    """Wall and CPU time of a block: on a shared machine the CPU figure is the steadier one."""

    def __enter__(self) -> _Clock:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() - self.cpu


def _bare_library(path: Path, data: bytes, n: int) -> _Clock:
    clock = _Clock().__enter__()
    with open(path, 'wb') as handle:
        writer = Writer(handle, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile='ros2', library='bench')
        schema = writer.register_schema(TYPE, 'ros2msg', b'')
        channel = writer.register_channel(TOPIC, 'cdr', schema)
        for i in range(n):
            t = T0 + i * 50_000
            writer.add_message(channel, t, data, t, i)
        writer.finish()
    clock.__exit__()
    if _count(path) != n:
        raise RuntimeError(f'{path}: the mcap reader does not find all {n} messages')
    return clock


def _bag_writer(path: Path, data: bytes, n: int) -> tuple[_Clock, int]:
    with _Clock() as clock, BagWriter(path) as bag:
        bag.add_topic(TOPIC, TYPE)
        write = bag.write
        for i in range(n):
            write(TOPIC, data, T0 + i * 50_000)  # 20 kHz of log time: 0.1 s chunks
    file = path / f'{path.name}_0.mcap'
    if _count(file) != n:
        raise RuntimeError(f'{file}: the mcap reader does not find all {n} messages')
    return clock, file.stat().st_size


def _bag_reader(path: Path, n: int) -> _Clock:
    with _Clock() as clock, BagReader(path) as bag:
        got = sum(1 for _ in bag.messages())
    if got != n:
        raise RuntimeError(f'{path}: BagReader read {got} of {n} messages')
    return clock


def measure(quick: bool = False) -> dict:
    """Writer and reader msg/s (best of the runs), bytes per message, and the 20k target.

    ``*_msgs_per_s`` are per second of wall time, ``*_msgs_per_cpu_s`` per second of this
    process's CPU time (what the recorder needs of a core, whatever else runs).
    ``quick``: 20,000 messages once (about a second); else 200,000 messages, best of 3.
    """
    n, runs = (20_000, 1) if quick else (200_000, 3)
    data = joint_state_cdr(12345)
    library, ours, reading = [], [], []
    size = 0
    with tempfile.TemporaryDirectory(prefix='fdtsmc-bag-bench-') as tmp:
        root = Path(tmp)
        for run in range(runs):
            library.append(_bare_library(root / f'lib{run}.mcap', data, n))
            clock, size = _bag_writer(root / f'bag{run}', data, n)
            ours.append(clock)
            reading.append(_bag_reader(root / f'bag{run}', n))

    def best(clocks: list[_Clock], attr: str) -> int:
        return round(n / min(getattr(c, attr) for c in clocks))

    out = {'messages': n, 'runs': runs, 'message_bytes': len(data)}
    for name, clocks in (('mcap_writer', library), ('bag_writer', ours), ('bag_reader', reading)):
        out[f'{name}_msgs_per_s'] = best(clocks, 'wall')
        out[f'{name}_msgs_per_cpu_s'] = best(clocks, 'cpu')
    out.update(
        {
            'bytes_per_message_on_disk': round(size / n, 1),
            'required_msgs_per_s': REQUIRED_MSGS_PER_S,
            'bag_writer_margin': round(out['bag_writer_msgs_per_s'] / REQUIRED_MSGS_PER_S, 1),
            'bag_writer_cpu_share_at_required': round(
                REQUIRED_MSGS_PER_S / out['bag_writer_msgs_per_cpu_s'], 3
            ),
        }
    )
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    parser.add_argument('--quick', action='store_true', help='20,000 messages, one run')


def run(args: argparse.Namespace) -> int:
    print(json.dumps(measure(args.quick), indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bag.throughput', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
