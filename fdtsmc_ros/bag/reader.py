"""Read rosbag2 MCAP bags (a bag directory or a bare ``.mcap``), tolerating damage.

Messages come out as raw CDR in log-time order across chunks and split files, for replay
and offline re-runs of the controller. A file with a summary is read through its chunk
index; a file without one (a recorder that was killed, a disk that filled) is scanned record
by record up to the first incomplete record. Damage is reported, not hidden: every skipped
chunk or truncated tail becomes a :class:`Problem` naming the file, the byte offset and how
many messages were lost (exactly when an index says so, else a lower bound), and the rest of
the bag is still read. ``strict=True`` turns the first problem into a CorruptBagError.
No rclpy import.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
import datetime as _dt
import heapq
import mmap
import os
from pathlib import Path
import re
from types import TracebackType
from typing import Any, NamedTuple
import zlib

import yaml

from fdtsmc_ros.bag import mcap_records as rec
from fdtsmc_ros.bag.errors import (
    BagError,
    BagPathError,
    CorruptBagError,
    MissingTopicError,
    UnsupportedEncodingError,
)

SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')


class BagMessage(NamedTuple):
    """One recorded message: raw CDR plus when it was received and published."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class Problem:
    """Damage found while reading: where, what, and how much was lost."""

    file: Path
    offset: int
    message: str
    messages_lost: int | None = None
    at_least: bool = False

    def __str__(self) -> str:
        text = f'{self.file}: {self.message} (at byte {self.offset})'
        if self.messages_lost is not None:
            bound = 'at least ' if self.at_least else ''
            text += f'; {bound}{self.messages_lost} messages lost'
        return text


@dataclass
class TopicSummary:
    """Per-topic figures for ``bag info``."""

    name: str
    type: str
    message_count: int = 0
    schema_encoding: str = 'ros2msg'
    message_encoding: str = 'cdr'
    offered_qos_profiles: str = ''
    type_description_hash: str = ''
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float:
        """Mean rate between the first and last message (0 if fewer than two)."""
        if self.first_ns is None or self.last_ns is None or self.message_count < 2 \
                or self.last_ns <= self.first_ns:
            return 0.0
        return (self.message_count - 1) * 1e9 / (self.last_ns - self.first_ns)

    @property
    def readable(self) -> bool:
        return self.schema_encoding in SCHEMA_ENCODINGS and self.message_encoding == 'cdr'


# --------------------------------------------------------------------------- one file

@dataclass
class _Chunk:
    """A chunk to read: where it is and (when indexed) how many messages per channel."""

    file: int
    offset: int
    start: int
    end: int
    counts: dict[int, int] | None = None
    loose: list[tuple[int, int, int, bytes]] | None = None   # unchunked files


@dataclass
class FileScan:
    """What one MCAP file holds, found from its summary or by scanning it."""

    path: Path
    size: int
    buf: memoryview
    profile: str = ''
    library: str = ''
    schemas: dict[int, rec.SchemaInfo] = field(default_factory=dict)
    channels: dict[int, rec.ChannelInfo] = field(default_factory=dict)
    chunks: list[rec.ChunkInfo] = field(default_factory=list)
    loose: list[tuple[int, int, int, bytes]] = field(default_factory=list)
    stats: rec.Statistics | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    indexed: bool = False
    readable_end: int = 0
    problems: list[Problem] = field(default_factory=list)
    _mmap: mmap.mmap | None = None

    def close(self) -> None:
        self.buf.release()
        if self._mmap is not None:
            self._mmap.close()
            self._mmap = None


def open_mcap(path: Path) -> FileScan:
    """Map ``path`` and read its summary, or scan it if it has none (crashed writer)."""
    try:
        with open(path, 'rb') as handle:
            size = os.fstat(handle.fileno()).st_size
            if size == 0:
                raise CorruptBagError(f'{path}: empty file, not an MCAP file')
            mapped = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
    except BagError:
        raise
    except OSError as exc:
        raise BagPathError(f'cannot open {path}: {exc.strerror or exc}') from None
    scan = FileScan(path, size, memoryview(mapped), _mmap=mapped)
    try:
        if bytes(scan.buf[:8]) != rec.MAGIC:
            raise CorruptBagError(f'{path}: not an MCAP file (bad magic bytes)')
        for opcode, pos, start, end in rec.iter_records(scan.buf, 8, min(size, 8 + 1 << 20)):
            if opcode == rec.OP_HEADER:
                scan.profile, scan.library = rec.parse_header(scan.buf, start, end, pos)
            break
        if not _read_summary(scan):
            _scan_linear(scan)
    except rec.RecordError as exc:
        scan.close()
        raise CorruptBagError(f'{path}: malformed record at byte {exc.offset}: {exc}') from None
    except BaseException:
        scan.close()
        raise
    return scan


def _definition(scan: FileScan, buf, opcode: int, pos: int, start: int, end: int) -> bool:
    """Note a schema or channel record (summary and linear scan both meet them)."""
    if opcode == rec.OP_SCHEMA:
        info = rec.parse_schema(buf, start, end, pos)
        scan.schemas[info.id] = info
        return True
    if opcode == rec.OP_CHANNEL:
        channel = rec.parse_channel(buf, start, end, pos)
        scan.channels[channel.id] = channel
        return True
    return False


def _read_summary(scan: FileScan) -> bool:
    """Use the footer and summary if they are intact and complete; False means scan."""
    buf, size = scan.buf, scan.size
    footer_at = size - 8 - rec.FOOTER_LENGTH
    if footer_at < 8 or bytes(buf[size - 8:]) != rec.MAGIC or buf[footer_at] != rec.OP_FOOTER:
        return False
    summary_start, offset_start, crc = rec.parse_footer(buf, footer_at + 9,
                                                        footer_at + rec.FOOTER_LENGTH, footer_at)
    if summary_start == 0 or summary_start > footer_at:
        return False
    if crc and zlib.crc32(buf[footer_at:footer_at + 1 + 8 + 16],
                          zlib.crc32(buf[summary_start:footer_at])) != crc:
        scan.problems.append(Problem(scan.path, summary_start,
                                     'summary CRC mismatch; scanned the file instead'))
        return False
    for opcode, pos, start, end in rec.iter_records(buf, summary_start, footer_at):
        if _definition(scan, buf, opcode, pos, start, end):
            continue
        if opcode == rec.OP_STATISTICS:
            scan.stats = rec.parse_statistics(buf, start, end, pos)
        elif opcode == rec.OP_CHUNK_INDEX:
            scan.chunks.append(rec.parse_chunk_index(buf, start, end, pos))
        elif opcode == rec.OP_METADATA_INDEX:
            offset = int.from_bytes(buf[start:start + 8], 'little')
            _read_metadata_at(scan, offset)
    stats = scan.stats
    if stats is None or len(scan.chunks) != stats.chunk_count or not scan.channels:
        if stats is not None and stats.message_count == 0:
            scan.indexed = True
            return True
        scan.schemas.clear()
        scan.channels.clear()
        scan.chunks.clear()
        scan.metadata.clear()
        scan.stats = None
        return False
    scan.chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    scan.indexed = True
    scan.readable_end = size
    return True


def _read_metadata_at(scan: FileScan, offset: int) -> None:
    for opcode, pos, start, end in rec.iter_records(scan.buf, offset, scan.size):
        if opcode == rec.OP_METADATA:
            name, values = rec.parse_metadata(scan.buf, start, end, pos)
            scan.metadata[name] = values
        return


def _scan_linear(scan: FileScan) -> None:
    """Walk the records from the start; stop at Data End or the first incomplete record."""
    buf, size = scan.buf, scan.size
    position = 8
    finished = False
    for opcode, pos, start, end in rec.iter_records(buf, 8, size):
        position = end
        if _definition(scan, buf, opcode, pos, start, end):
            continue
        if opcode == rec.OP_CHUNK:
            head = rec.parse_chunk(buf, start, end, pos)
            scan.chunks.append(rec.ChunkInfo(head.start, head.end, pos, end - pos,
                                             compression=head.compression,
                                             compressed_size=len(head.data),
                                             uncompressed_size=head.uncompressed_size))
        elif opcode == rec.OP_MESSAGE:
            cid, _seq, log_time, pub_time, data = rec.unpack_message(buf, start, end)
            scan.loose.append((log_time, cid, pub_time, data))
        elif opcode == rec.OP_METADATA:
            name, values = rec.parse_metadata(buf, start, end, pos)
            scan.metadata[name] = values
        elif opcode in (rec.OP_DATA_END, rec.OP_FOOTER):
            finished = True
            break
        elif opcode == 0 or opcode > rec.OP_DATA_END and opcode < 0x80:
            # Not a record type at all: the bytes here are damaged.
            position = pos
            break
    scan.readable_end = position
    if not finished and position < size:
        lost = _count_partial_chunk(buf, position, size)
        scan.problems.append(Problem(
            scan.path, position,
            f'file is truncated or damaged: {size - position} of {size} bytes after the last '
            'complete record are unreadable (no summary: the writer did not finish; '
            '`fdtsmc bag recover` rewrites the readable part)',
            messages_lost=lost or None, at_least=True))
    elif not finished:
        scan.problems.append(Problem(scan.path, position,
                                     'file has no summary (the writer did not finish)'))
    scan.chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))


def _count_partial_chunk(buf: memoryview, pos: int, size: int) -> int:
    """Complete messages inside a cut-off trailing chunk: a lower bound of what was lost."""
    if pos + 9 + 8 * 3 + 4 + 4 > size or buf[pos] != rec.OP_CHUNK:
        return 0
    try:
        head = rec.parse_chunk(buf, pos + 9, size, pos)
    except rec.RecordError:
        # The records field is cut short: take what is there.
        fixed = pos + 9 + 28
        name_len = int.from_bytes(buf[fixed:fixed + 4], 'little')
        data_at = fixed + 4 + name_len + 8
        if data_at > size:
            return 0
        compression = bytes(buf[fixed + 4:fixed + 4 + name_len]).decode('utf-8', 'replace')
        data = bytes(buf[data_at:size])
    else:
        compression, data = head.compression, bytes(head.data)
    try:
        if compression == 'zstd':
            import zstandard
            raw = zstandard.ZstdDecompressor().decompressobj().decompress(data)
        elif compression == 'lz4':
            import lz4.frame
            raw = lz4.frame.LZ4FrameDecompressor().decompress(data)
        elif compression == '':
            raw = data
        else:
            return 0
    except Exception:  # noqa: BLE001 - a damaged stream just means we cannot count
        return 0
    view = memoryview(raw)
    return sum(1 for op, *_ in rec.iter_records(view) if op == rec.OP_MESSAGE)


def _message_index_times(scan: FileScan, offset: int) -> list[int]:
    """Log times listed by the Message Index record at ``offset``."""
    buf = scan.buf
    if offset + 9 > scan.size or buf[offset] != rec.OP_MESSAGE_INDEX:
        raise rec.RecordError('no message index record at the indexed offset', offset)
    length = int.from_bytes(buf[offset + 1:offset + 9], 'little')
    if offset + 9 + length > scan.size:
        raise rec.RecordError('message index record cut short', offset)
    return rec.parse_message_index(buf, offset + 9, offset + 9 + length, offset)[1]


def decompress(compression: str, data: memoryview | bytes, size: int) -> bytes:
    """Decompress one chunk's records; ValueError for an unknown or broken stream."""
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        try:
            return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
        except zstandard.ZstdError as exc:
            raise ValueError(f'zstd: {exc}') from None
    if compression == 'lz4':
        import lz4.frame
        try:
            return lz4.frame.decompress(bytes(data))
        except RuntimeError as exc:
            raise ValueError(f'lz4: {exc}') from None
    raise ValueError(f'unsupported chunk compression {compression!r}')


def read_chunk(scan: FileScan, info: rec.ChunkInfo
               ) -> tuple[list[tuple[int, int, int, bytes]], bytes]:
    """Messages (log, channel, publish, data) of one chunk, sorted by log time, and raw bytes.

    Schemas and channels found inside the chunk (other writers put them there) are added to
    ``scan``. ValueError if the chunk is damaged (bad CRC, bad compression, bad records).
    """
    buf = scan.buf
    pos = info.chunk_start_offset
    if pos + 9 > scan.size or buf[pos] != rec.OP_CHUNK:
        raise ValueError('no chunk record at the indexed offset')
    length = int.from_bytes(buf[pos + 1:pos + 9], 'little')
    try:
        head = rec.parse_chunk(buf, pos + 9, min(pos + 9 + length, scan.size), pos)
    except rec.RecordError as exc:
        raise ValueError(str(exc)) from None
    raw = decompress(head.compression, head.data, head.uncompressed_size)
    if len(raw) != head.uncompressed_size:
        raise ValueError(f'chunk decompressed to {len(raw)} bytes, expected '
                         f'{head.uncompressed_size}')
    if head.uncompressed_crc and zlib.crc32(raw) != head.uncompressed_crc:
        raise ValueError('chunk CRC mismatch')
    view = memoryview(raw)
    out: list[tuple[int, int, int, bytes]] = []
    end = 0
    unpack = rec.MESSAGE_PREFIX.unpack_from
    for opcode, rpos, start, stop in rec.iter_records(view):
        end = stop
        if opcode == rec.OP_MESSAGE:
            _op, _len, cid, _seq, log_time, pub_time = unpack(view, rpos)
            out.append((log_time, cid, pub_time, bytes(view[start + rec.MESSAGE_FIXED:stop])))
        elif opcode == rec.OP_SCHEMA:
            schema = rec.parse_schema(view, start, stop, rpos)
            scan.schemas.setdefault(schema.id, schema)
        elif opcode == rec.OP_CHANNEL:
            channel = rec.parse_channel(view, start, stop, rpos)
            scan.channels.setdefault(channel.id, channel)
    if end != len(raw):
        raise ValueError('chunk records are cut short')
    if any(out[i][0] > out[i + 1][0] for i in range(len(out) - 1)):
        out.sort(key=lambda m: m[0])
    return out, raw


# --------------------------------------------------------------------------- the bag

def _natural_key(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', path.name)]


class BagReader:
    """A bag directory (``metadata.yaml`` + ``*.mcap``) or one ``.mcap`` file, opened for reading.

    Use as a context manager. ``topics``, ``message_count``, ``start_ns``/``end_ns`` come from
    the summaries (or a scan); :meth:`messages` yields :class:`BagMessage` in log-time order;
    :attr:`problems` lists damage found so far (grows while iterating damaged chunks).
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        self.problems: list[Problem] = []
        self.metadata: dict[str, Any] = {}
        self.scans: list[FileScan] = []
        self._reported: set[tuple[int, int]] = set()
        try:
            for file in self._locate_files():
                scan = open_mcap(file)
                self.scans.append(scan)
                for problem in scan.problems:
                    self._problem(problem)
            self._collect_topics()
        except BaseException:
            self.close()
            raise

    # ----------------------------------------------------------------- opening

    def _locate_files(self) -> list[Path]:
        path = self.path
        if not path.exists():
            raise BagPathError(f'{path} does not exist')
        if path.is_file():
            return [path]
        if not path.is_dir():
            raise BagPathError(f'{path} is neither a bag directory nor an .mcap file')
        present = sorted(path.glob('*.mcap'), key=_natural_key)
        meta_path = path / 'metadata.yaml'
        listed: list[Path] = []
        if meta_path.is_file():
            try:
                data = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
                self.metadata = dict(data['rosbag2_bagfile_information'])
                listed = [path / Path(p).name for p in self.metadata['relative_file_paths']]
            except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
                self._problem(Problem(meta_path, 0, f'metadata.yaml unreadable ({exc}); '
                                      'reading the .mcap files found instead'))
                self.metadata = {}
            storage = self.metadata.get('storage_identifier', 'mcap')
            if storage != 'mcap':
                raise CorruptBagError(f'{path}: storage {storage!r} is not supported '
                                      '(only mcap)')
        else:
            self._problem(Problem(meta_path, 0, 'metadata.yaml missing; reading the .mcap '
                                  'files found in the directory'))
        files: list[Path] = []
        for file in listed:
            if file.is_file():
                files.append(file)
            else:
                lost = next((f.get('message_count') for f in self.metadata.get('files', [])
                             if Path(f.get('path', '')).name == file.name), None)
                self._problem(Problem(file, 0, 'listed in metadata.yaml but missing',
                                      messages_lost=lost))
        for file in present:
            if file not in files:
                if listed:
                    self._problem(Problem(file, 0, 'not listed in metadata.yaml; read anyway'))
                files.append(file)
        if not files:
            raise CorruptBagError(f'{path}: no readable .mcap files in the bag')
        return files

    def _problem(self, problem: Problem) -> None:
        self.problems.append(problem)
        if self.strict:
            raise CorruptBagError(str(problem))

    def _collect_topics(self) -> None:
        self.topics: dict[str, TopicSummary] = {}
        self._channel_topic: dict[tuple[int, int], str] = {}
        for index, scan in enumerate(self.scans):
            if not scan.indexed:
                self._deep_scan(index)
            for channel in scan.channels.values():
                self._register_channel(index, scan, channel)
            if scan.stats is not None:
                for cid, count in scan.stats.channel_message_counts.items():
                    name = self._channel_topic.get((index, cid))
                    if name is not None:
                        self.topics[name].message_count += count

    def _register_channel(self, index: int, scan: FileScan, channel: rec.ChannelInfo) -> None:
        if (index, channel.id) in self._channel_topic:
            return
        schema = scan.schemas.get(channel.schema_id)
        summary = self.topics.get(channel.topic)
        if summary is None:
            summary = self.topics[channel.topic] = TopicSummary(
                channel.topic, schema.name if schema else '',
                schema_encoding=schema.encoding if schema else '',
                message_encoding=channel.message_encoding,
                offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
                type_description_hash=channel.metadata.get('topic_type_hash', ''))
        self._channel_topic[(index, channel.id)] = channel.topic

    def _deep_scan(self, index: int) -> None:
        """Count messages of an unindexed file by reading every chunk (no summary to trust)."""
        scan = self.scans[index]
        stats = rec.Statistics()
        counts: dict[int, int] = {}
        times: list[int] = []
        good: list[rec.ChunkInfo] = []
        for info in scan.chunks:
            try:
                messages, _raw = read_chunk(scan, info)
            except ValueError as exc:
                self._chunk_problem(index, info, str(exc))
                continue
            good.append(info)
            for _log_time, cid, _pub, _data in messages:
                counts[cid] = counts.get(cid, 0) + 1
            if messages:
                times += (messages[0][0], messages[-1][0])
        for log_time, cid, _pub, _data in scan.loose:
            counts[cid] = counts.get(cid, 0) + 1
            times.append(log_time)
        scan.chunks = good
        stats.channel_message_counts = counts
        stats.message_count = sum(counts.values())
        stats.chunk_count = len(good)
        if times:
            stats.message_start_time, stats.message_end_time = min(times), max(times)
        scan.stats = stats

    def _chunk_problem(self, index: int, info: rec.ChunkInfo, reason: str) -> None:
        key = (index, info.chunk_start_offset)
        if key in self._reported:
            return
        self._reported.add(key)
        lost = None
        if info.message_index_offsets:
            lost = 0
            scan = self.scans[index]
            for offset in info.message_index_offsets.values():
                try:
                    lost += len(_message_index_times(scan, offset))
                except rec.RecordError:
                    lost = None
                    break
        self._problem(Problem(self.scans[index].path, info.chunk_start_offset,
                              f'chunk skipped: {reason}', messages_lost=lost))

    # ----------------------------------------------------------------- figures

    @property
    def files(self) -> list[Path]:
        return [s.path for s in self.scans]

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    @property
    def start_ns(self) -> int:
        times = [s.stats.message_start_time for s in self.scans if s.stats and
                 s.stats.message_count]
        return min(times, default=0)

    @property
    def end_ns(self) -> int:
        times = [s.stats.message_end_time for s in self.scans if s.stats and
                 s.stats.message_count]
        return max(times, default=0)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def size_bytes(self) -> int:
        return sum(s.size for s in self.scans)

    @property
    def ros_distro(self) -> str:
        distro = self.metadata.get('ros_distro')
        if distro:
            return str(distro)
        for scan in self.scans:
            text = scan.metadata.get('rosbag2', {}).get('serialized_metadata')
            if text:
                try:
                    return str(yaml.safe_load(text).get('ros_distro') or 'unknown')
                except (yaml.YAMLError, AttributeError):
                    pass
        return 'unknown'

    def definition(self, type_name: str) -> tuple[str, str]:
        """(schema encoding, schema text) recorded for ``type_name``; KeyError if absent."""
        for scan in self.scans:
            for schema in scan.schemas.values():
                if schema.name == type_name:
                    return schema.encoding, schema.data.decode('utf-8')
        raise KeyError(f'{self.path}: no schema for {type_name}')

    def require_topics(self, names: Iterable[str]) -> None:
        """MissingTopicError naming what is absent and what the bag has."""
        missing = [n for n in names if n not in self.topics]
        if missing:
            have = ', '.join(sorted(self.topics)) or 'no topics'
            raise MissingTopicError(f'{self.path} has no topic {", ".join(missing)} '
                                    f'(it has: {have})')

    def fill_topic_times(self) -> None:
        """Set each topic's first/last log time (for rates) from message indexes or a read."""
        if all(t.first_ns is not None for t in self.topics.values() if t.message_count):
            return
        indexed = all(s.indexed and all(c.message_index_offsets for c in s.chunks)
                      for s in self.scans)
        if indexed:
            for index, scan in enumerate(self.scans):
                for info in scan.chunks:
                    for cid, offset in info.message_index_offsets.items():
                        name = self._channel_topic.get((index, cid))
                        if name is None:
                            continue
                        try:
                            times = _message_index_times(scan, offset)
                        except rec.RecordError:
                            continue
                        if times:
                            self._widen(self.topics[name], min(times), max(times))
            return
        for message in self.messages(skip_unreadable=True):
            self._widen(self.topics[message.topic], message.log_time_ns, message.log_time_ns)

    @staticmethod
    def _widen(topic: TopicSummary, first: int, last: int) -> None:
        topic.first_ns = first if topic.first_ns is None else min(topic.first_ns, first)
        topic.last_ns = last if topic.last_ns is None else max(topic.last_ns, last)

    # ----------------------------------------------------------------- messages

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None, *, skip_unreadable: bool = False
                 ) -> Iterator[BagMessage]:
        """Yield messages in log-time order across files, ``start_ns <= t < end_ns``.

        ``topics`` None means every topic with cdr/ros2msg encoding; naming a topic that is
        absent raises MissingTopicError, one with another encoding UnsupportedEncodingError
        (topics=None skips such topics and records a Problem, or silently with
        ``skip_unreadable``). Damaged chunks are skipped and recorded in :attr:`problems`.
        """
        if topics is None:
            wanted = set()
            for name, topic in self.topics.items():
                if topic.readable:
                    wanted.add(name)
                elif not skip_unreadable:
                    self._problem(Problem(self.path, 0, f'topic {name} skipped: schema '
                                          f'encoding {topic.schema_encoding!r} / message '
                                          f'encoding {topic.message_encoding!r} is not '
                                          'ros2msg/cdr'))
        else:
            wanted = set(topics)
            self.require_topics(wanted)
            for name in wanted:
                topic = self.topics[name]
                if not topic.readable:
                    raise UnsupportedEncodingError(
                        f'{self.path}: topic {name} has schema encoding '
                        f'{topic.schema_encoding!r} and message encoding '
                        f'{topic.message_encoding!r}; only ros2msg/ros2idl + cdr are supported')
        chunks: list[_Chunk] = []
        for index, scan in enumerate(self.scans):
            for info in scan.chunks:
                if end_ns is not None and info.message_start_time >= end_ns:
                    continue
                if start_ns is not None and info.message_end_time < start_ns:
                    continue
                if info.message_index_offsets and not any(
                        self._channel_topic.get((index, cid)) in wanted
                        for cid in info.message_index_offsets):
                    continue
                chunks.append(_Chunk(index, info.chunk_start_offset, info.message_start_time,
                                     info.message_end_time))
            if scan.loose:
                loose = sorted(scan.loose, key=lambda m: m[0])
                chunks.append(_Chunk(index, -1, loose[0][0], loose[-1][0], loose=loose))
        chunks.sort(key=lambda c: (c.start, c.file, c.offset))
        lo = -1 if start_ns is None else start_ns
        hi = None if end_ns is None else end_ns
        for log_time, file_index, cid, pub, data in self._merge(chunks):
            if log_time < lo:
                continue
            if hi is not None and log_time >= hi:
                continue
            name = self._channel_topic.get((file_index, cid))
            if name is None:
                scan = self.scans[file_index]
                channel = scan.channels.get(cid)
                if channel is None:
                    continue
                self._register_channel(file_index, scan, channel)
                name = channel.topic
            if name in wanted:
                yield BagMessage(name, self.topics[name].type, data, log_time, pub)

    def _load(self, chunk: _Chunk) -> list[tuple[int, int, int, bytes]]:
        if chunk.loose is not None:
            return chunk.loose
        scan = self.scans[chunk.file]
        info = next(c for c in scan.chunks if c.chunk_start_offset == chunk.offset)
        try:
            return read_chunk(scan, info)[0]
        except ValueError as exc:
            self._chunk_problem(chunk.file, info, str(exc))
            return []

    def _merge(self, chunks: list[_Chunk]) -> Iterator[tuple[int, int, int, int, bytes]]:
        """K-way merge that decompresses a chunk only when its time range is reached."""
        heap: list[tuple[int, int, int, int, list[tuple[int, int, int, bytes]]]] = []
        next_chunk = 0
        serial = 0
        while next_chunk < len(chunks) or heap:
            while next_chunk < len(chunks) and (not heap or chunks[next_chunk].start
                                                <= heap[0][0]):
                chunk = chunks[next_chunk]
                next_chunk += 1
                messages = self._load(chunk)
                if not messages:
                    continue
                if not heap and (next_chunk == len(chunks)
                                 or chunks[next_chunk].start > messages[-1][0]):
                    # Fast path: nothing else overlaps this chunk.
                    for log_time, cid, pub, data in messages:
                        yield log_time, chunk.file, cid, pub, data
                    continue
                heapq.heappush(heap, (messages[0][0], serial, 0, chunk.file, messages))
                serial += 1
            if not heap:
                continue
            log_time, order, position, file_index, messages = heap[0]
            _t, cid, pub, data = messages[position]
            if position + 1 < len(messages):
                heapq.heapreplace(heap, (messages[position + 1][0], order, position + 1,
                                         file_index, messages))
            else:
                heapq.heappop(heap)
            yield log_time, file_index, cid, pub, data

    def close(self) -> None:
        for scan in self.scans:
            scan.close()
        self.scans = []

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


# --------------------------------------------------------------------------- bag info

def _format_size(size: int) -> str:
    value = float(size)
    units = ('B', 'KiB', 'MiB', 'GiB', 'TiB')
    index = 0
    while value >= 1024 and index < len(units) - 1:
        value /= 1024
        index += 1
    return f'{value:.0f} {units[index]}' if index == 0 else f'{value:.1f} {units[index]}'


def _format_stamp(ns: int) -> str:
    seconds, rest = divmod(ns, 1_000_000_000)
    local = _dt.datetime.fromtimestamp(seconds)
    return (f'{local.strftime("%b %e %Y %H:%M:%S")}.{rest // 1_000_000:03d} '
            f'({seconds}.{rest // 1_000_000:03d})')


def info_text(path: str | os.PathLike[str], *, verify: bool = False) -> str:
    """``ros2 bag info``-style report, with a rate per topic and any damage found.

    ``verify`` reads every chunk first (CRC, decompression), so damage inside a chunk that
    the summary cannot show is reported too. Raises BagError (with a message for the user)
    if nothing in ``path`` is readable.
    """
    indent = ' ' * 19
    with BagReader(path) as bag:
        if verify:
            for _message in bag.messages(skip_unreadable=True):
                pass
        bag.fill_topic_times()
        lines = ['']
        names = [str(f.relative_to(bag.path)) if bag.path.is_dir() else f.name
                 for f in bag.files]
        lines.append('Files:             ' + ('\n' + indent).join(names))
        lines.append(f'Bag size:          {_format_size(bag.size_bytes)}')
        lines.append('Storage id:        mcap')
        lines.append(f'ROS Distro:        {bag.ros_distro}')
        duration = bag.duration_ns
        lines.append(f'Duration:          {duration // 1_000_000_000}.'
                     f'{duration % 1_000_000_000 // 1_000_000:03d}s')
        lines.append(f'Start:             {_format_stamp(bag.start_ns)}')
        lines.append(f'End:               {_format_stamp(bag.end_ns)}')
        lines.append(f'Messages:          {bag.message_count}')
        topics = [
            f'Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | '
            f'Serialization Format: {t.message_encoding} | Rate: {t.rate_hz:.1f} Hz'
            + ('' if t.readable else f' | Schema encoding: {t.schema_encoding} (unsupported)')
            for t in bag.topics.values()]
        lines.append('Topic information: ' + ('\n' + indent).join(topics))
        if bag.problems:
            lines.append('Problems:          ' + ('\n' + indent).join(
                str(p) for p in bag.problems))
        return '\n'.join(lines) + '\n'
