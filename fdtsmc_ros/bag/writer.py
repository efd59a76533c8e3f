"""rosbag2-compatible bag writer: a directory with ``metadata.yaml`` (version 9) and MCAP files.

What ``ros2 bag record -s mcap`` on Jazzy writes, so that ``ros2 bag info/play``, Foxglove,
rosbags and mcap_ros2 read our recordings: profile ``ros2``; one ``ros2msg`` schema per type
with all dependent definitions; channels with ``cdr`` encoding and ``offered_qos_profiles`` /
``topic_type_hash`` metadata; chunked messages with message indexes; a ``rosbag2`` metadata
record; a summary with statistics and chunk indexes. Serialized CDR goes to disk as given:
the recorder never deserializes.

Crash safety: schemas and channels are written before any chunk, each chunk is handed to the
OS as soon as it is closed (by size or by ``chunk_duration_ns`` of log time), so a killed
recorder leaves every closed chunk readable; :func:`fdtsmc_ros.bag.recover.recover` adds the
missing summary. ``metadata.yaml`` is rewritten atomically at open, at every split and at close.
No rclpy import.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import errno
import os
from pathlib import Path
import threading
from types import TracebackType
from typing import Any, BinaryIO
import zlib

import yaml

from fdtsmc_ros.bag import mcap_records as rec
from fdtsmc_ros.bag.errors import (
    BagError,
    BagExistsError,
    BagPathError,
    BagWriteError,
    DiskFullError,
)
from fdtsmc_ros.bag.msgdef import full_definition, normalize_type_name, type_hash

LIBRARY = 'fdtsmc_ros-bag/0.1'
ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
COMPRESSIONS = ('zstd', 'lz4', 'none')
# RMW_DURATION_INFINITE as rosbag2 on Jazzy writes it.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


# --------------------------------------------------------------------------- QoS

def qos_profile(reliability: str = 'reliable', durability: str = 'volatile',
                history: str = 'keep_last', depth: int = 10,
                deadline: Mapping[str, int] = INFINITE, lifespan: Mapping[str, int] = INFINITE,
                liveliness: str = 'automatic',
                liveliness_lease_duration: Mapping[str, int] = INFINITE,
                avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (policy names, not enum numbers)."""
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability,
        'deadline': {'sec': int(deadline['sec']), 'nsec': int(deadline['nsec'])},
        'lifespan': {'sec': int(lifespan['sec']), 'nsec': int(lifespan['nsec'])},
        'liveliness': liveliness,
        'liveliness_lease_duration': {'sec': int(liveliness_lease_duration['sec']),
                                      'nsec': int(liveliness_lease_duration['nsec'])},
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The YAML string rosbag2 stores in the channel's ``offered_qos_profiles`` metadata."""
    if not profiles:
        return ''
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False).rstrip('\n')


def parse_qos_profiles(text: str) -> list[dict[str, Any]]:
    """Inverse of :func:`qos_profiles_yaml`; BagWriteError if it is not a list of mappings."""
    if not text or not text.strip():
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagWriteError(f'offered_qos_profiles is not valid YAML: {exc}') from None
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise BagWriteError('offered_qos_profiles must be a YAML list of QoS mappings')
    return value


# --------------------------------------------------------------------------- one MCAP file

def _io_error(exc: OSError, what: str) -> BagError:
    """Map an OSError to the bag error a user can act on."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return DiskFullError(f'disk full while {what}: {reason}. Data up to the last complete '
                             'chunk is on disk; free space and run `fdtsmc bag recover`.')
    if isinstance(exc, PermissionError) or exc.errno in (errno.EROFS, errno.EACCES,
                                                         errno.ENOTDIR, errno.EISDIR,
                                                         errno.ENOENT, errno.EPERM):
        return BagPathError(f'cannot write while {what}: {reason}')
    return BagWriteError(f'I/O error while {what}: {reason}')


@dataclass
class FileStats:
    """What ``metadata.yaml`` says about one split file."""

    path: str
    message_count: int = 0
    start: int = 0
    end: int = 0
    channel_counts: dict[int, int] = field(default_factory=dict)


class McapFileWriter:
    """Writes one complete MCAP file; used by :class:`BagWriter` and by recovery."""

    def __init__(self, path: Path, *, compression: str = 'zstd', chunk_size: int = 256 * 1024,
                 chunk_duration_ns: int = 1_000_000_000, fsync: bool = False,
                 library: str = LIBRARY) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(f'compression must be one of {COMPRESSIONS}, not {compression!r}')
        self.path = path
        self.compression = compression
        self.chunk_size = max(1024, int(chunk_size))
        self.chunk_duration_ns = int(chunk_duration_ns)
        self.fsync = fsync
        self.stats = FileStats(path.name)
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[rec.ChunkInfo] = []
        self._metadata_indexes: list[bytes] = []
        self._metadata_count = 0
        self._buf = bytearray()
        self._index: dict[int, tuple[list[int], list[int]]] = {}
        self._chunk_start = 0
        self._chunk_end = 0
        self._pos = 0
        self._crc = 0
        self._compress = _compressor(compression)
        try:
            self._file: BinaryIO = open(path, 'xb')  # noqa: SIM115 - closed in finish()
        except FileExistsError:
            raise BagExistsError(f'{path} exists already; not overwriting it') from None
        except OSError as exc:
            raise _io_error(exc, f'creating {path}') from None
        self._emit(rec.MAGIC)
        self._emit(rec.header('ros2', library))

    @property
    def size(self) -> int:
        """Bytes on disk plus the open chunk (uncompressed): the split criterion."""
        return self._pos + len(self._buf)

    def _emit(self, data: bytes | bytearray) -> None:
        try:
            self._file.write(data)
        except OSError as exc:
            raise _io_error(exc, f'writing {self.path}') from None
        self._pos += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        record = rec.schema(schema_id, name, encoding, data)
        self._schemas.append(record)
        self._emit(record)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                    metadata: dict[str, str]) -> None:
        record = rec.channel(channel_id, schema_id, topic, encoding, metadata)
        self._channels.append(record)
        self._emit(record)

    def add_message(self, channel_id: int, sequence: int, log_time: int, publish_time: int,
                    data: bytes | bytearray | memoryview) -> None:
        """Append one message to the open chunk; close the chunk when it is full or old."""
        buf = self._buf
        offset = len(buf)
        if offset == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        buf += rec.MESSAGE_PREFIX.pack(rec.OP_MESSAGE, rec.MESSAGE_FIXED + len(data),
                                       channel_id, sequence, log_time, publish_time)
        buf += data
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = ([], [])
        index[0].append(log_time)
        index[1].append(offset)
        stats = self.stats
        if stats.message_count == 0:
            stats.start = stats.end = log_time
        elif log_time < stats.start:
            stats.start = log_time
        elif log_time > stats.end:
            stats.end = log_time
        stats.message_count += 1
        counts = stats.channel_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        if len(buf) >= self.chunk_size or self._chunk_end - self._chunk_start \
                >= self.chunk_duration_ns:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes, then hand it to the OS."""
        if not self._buf:
            return
        raw = bytes(self._buf)
        crc = zlib.crc32(raw)
        data = self._compress(raw)
        name = '' if self.compression == 'none' else self.compression
        self.add_raw_chunk(rec.chunk(self._chunk_start, self._chunk_end, len(raw), crc, name,
                                     data),
                           self._chunk_start, self._chunk_end, name, len(data), len(raw),
                           self._index)
        self._buf = bytearray()
        self._index = {}

    def add_raw_chunk(self, chunk_record: bytes, start: int, end: int, compression: str,
                      compressed_size: int, uncompressed_size: int,
                      index: Mapping[int, tuple[list[int], list[int]]], *,
                      count: bool = False) -> None:
        """Write an already framed Chunk record plus message indexes built from ``index``.

        ``count`` adds the chunk's messages to the statistics (recovery copies chunks
        verbatim; chunks built here were counted message by message).
        """
        if count:
            stats = self.stats
            for cid, (times, _offsets) in index.items():
                if not times:
                    continue
                first, last = min(times), max(times)
                if stats.message_count == 0:
                    stats.start, stats.end = first, last
                else:
                    stats.start, stats.end = min(stats.start, first), max(stats.end, last)
                stats.message_count += len(times)
                stats.channel_counts[cid] = stats.channel_counts.get(cid, 0) + len(times)
        info = rec.ChunkInfo(start, end, self._pos, len(chunk_record), {}, 0, compression,
                             compressed_size, uncompressed_size)
        self._emit(chunk_record)
        index_start = self._pos
        for cid in sorted(index):
            times, offsets = index[cid]
            info.message_index_offsets[cid] = self._pos
            self._emit(rec.message_index(cid, times, offsets))
        info.message_index_length = self._pos - index_start
        self._chunk_indexes.append(info)
        self.flush()

    def flush(self) -> None:
        try:
            self._file.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise _io_error(exc, f'writing {self.path}') from None

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        self.close_chunk()
        offset = self._pos
        record = rec.metadata(name, values)
        self._emit(record)
        self._metadata_indexes.append(rec.metadata_index(offset, len(record), name))
        self._metadata_count += 1

    def finish(self) -> None:
        """Close the last chunk, write Data End, the summary and the footer, close the file."""
        try:
            self.close_chunk()
            self._emit(rec.data_end(self._crc))
            summary_start = self._pos
            parts: list[bytes] = []
            offsets: list[bytes] = []
            position = summary_start

            def group(opcode: int, records: list[bytes]) -> None:
                nonlocal position
                if not records:
                    return
                length = sum(len(r) for r in records)
                parts.extend(records)
                offsets.append(rec.summary_offset(opcode, position, length))
                position += length

            stats = self.stats
            group(rec.OP_SCHEMA, self._schemas)
            group(rec.OP_CHANNEL, self._channels)
            group(rec.OP_STATISTICS, [rec.statistics(rec.Statistics(
                stats.message_count, len(self._schemas), len(self._channels), 0,
                self._metadata_count, len(self._chunk_indexes), stats.start, stats.end,
                dict(stats.channel_counts)))])
            group(rec.OP_CHUNK_INDEX, [rec.chunk_index(c) for c in self._chunk_indexes])
            group(rec.OP_METADATA_INDEX, self._metadata_indexes)
            summary_offset_start = position
            summary = b''.join(parts) + b''.join(offsets)
            crc = zlib.crc32(summary)
            crc = zlib.crc32(rec.footer_prefix(summary_start, summary_offset_start), crc)
            self._emit(summary)
            self._emit(rec.footer(summary_start, summary_offset_start, crc))
            self._emit(rec.MAGIC)
            self.flush()
        finally:
            self.abandon()

    def abandon(self) -> None:
        """Close the file without a summary (after an error); it stays recoverable."""
        try:
            self._file.close()
        except OSError:
            pass


def _compressor(name: str):  # noqa: ANN202 - a bytes -> bytes callable
    if name == 'zstd':
        import zstandard
        return zstandard.ZstdCompressor(level=1).compress
    if name == 'lz4':
        import lz4.frame
        return lz4.frame.compress
    return bytes


# --------------------------------------------------------------------------- the bag

@dataclass
class TopicEntry:
    """One recorded topic: its metadata.yaml fields and its MCAP ids."""

    name: str
    type: str
    qos_yaml: str
    type_hash: str
    definition: str
    channel_id: int
    schema_id: int
    message_count: int = 0
    sequence: int = 0


class BagWriter:
    """Write a rosbag2 (MCAP, metadata version 9) bag directory.

    ``BagWriter(path)`` then ``add_topic`` and ``write``; ``close()`` (or leaving a ``with``
    block) finalises. Split with ``max_file_size`` (bytes) or ``max_file_duration_ns``.
    Not re-entrant across processes; thread-safe within one.
    """

    def __init__(self, path: str | os.PathLike[str], *, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024, chunk_duration_ns: int = 1_000_000_000,
                 max_file_size: int = 0, max_file_duration_ns: int = 0, fsync: bool = False,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(f'compression must be one of {COMPRESSIONS}, not {compression!r}')
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        if max_file_size:
            # Keep chunks well below the split size so files come out near the limit.
            self.chunk_size = max(1024, min(self.chunk_size, int(max_file_size) // 4))
        self.chunk_duration_ns = int(chunk_duration_ns)
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(max_file_duration_ns)
        self.fsync = fsync
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, TopicEntry] = {}
        self._schema_ids: dict[str, int] = {}
        self._files: list[FileStats] = []
        self._file: McapFileWriter | None = None
        self._lock = threading.Lock()
        self._failed: BagError | None = None
        self._closed = False
        self._open_dir()
        self._start_file()

    # ----------------------------------------------------------------- setup

    def _open_dir(self) -> None:
        path = self.path
        try:
            if path.exists():
                if not path.is_dir():
                    raise BagPathError(f'{path} exists and is not a directory')
                if any(path.iterdir()):
                    raise BagExistsError(f'{path} exists and is not empty; recordings are '
                                         'never overwritten, choose a new bag directory')
            else:
                path.mkdir(parents=True)
        except BagError:
            raise
        except OSError as exc:
            raise _io_error(exc, f'creating bag directory {path}') from None
        if not os.access(path, os.W_OK | os.X_OK):
            raise BagPathError(f'bag directory {path} is not writable')

    def _start_file(self) -> None:
        name = f'{self.path.name}_{len(self._files)}.mcap'
        writer = McapFileWriter(self.path / name, compression=self.compression,
                                chunk_size=self.chunk_size,
                                chunk_duration_ns=self.chunk_duration_ns, fsync=self.fsync)
        written: set[int] = set()
        for topic in self.topics.values():
            if topic.schema_id not in written:
                writer.add_schema(topic.schema_id, topic.type, 'ros2msg',
                                  topic.definition.encode())
                written.add(topic.schema_id)
            writer.add_channel(topic.channel_id, topic.schema_id, topic.name, 'cdr',
                               self._channel_metadata(topic))
        writer.flush()
        self._file = writer
        self._files.append(writer.stats)
        self._write_metadata_yaml()

    @staticmethod
    def _channel_metadata(topic: TopicEntry) -> dict[str, str]:
        return {'offered_qos_profiles': topic.qos_yaml, 'topic_type_hash': topic.type_hash}

    def add_topic(self, name: str, type_name: str, qos_profiles_yaml: str = '', *,
                  definition: str | None = None, type_description_hash: str | None = None
                  ) -> None:
        """Register a topic before writing to it.

        ``type_name`` as ``pkg/msg/Name`` (``pkg/Name`` accepted); ``qos_profiles_yaml`` as
        :func:`qos_profiles_yaml` makes it. The schema text comes from the installed ``.msg``
        files unless ``definition`` is given. Adding a known topic with the same type is a
        no-op; with another type it is a BagWriteError.
        """
        with self._lock:
            self._check_usable()
            msgtype = normalize_type_name(type_name)
            known = self.topics.get(name)
            if known is not None:
                if known.type != msgtype:
                    raise BagWriteError(f'topic {name} already recorded as {known.type}, '
                                        f'cannot add it again as {msgtype}')
                return
            parse_qos_profiles(qos_profiles_yaml)
            text = full_definition(msgtype) if definition is None else definition
            digest = type_hash(msgtype) if type_description_hash is None \
                else type_description_hash
            new_schema = msgtype not in self._schema_ids
            if new_schema:
                self._schema_ids[msgtype] = len(self._schema_ids) + 1
            topic = TopicEntry(name, msgtype, qos_profiles_yaml, digest, text,
                               len(self.topics) + 1, self._schema_ids[msgtype])
            self.topics[name] = topic
            assert self._file is not None
            try:
                if new_schema:
                    self._file.add_schema(topic.schema_id, msgtype, 'ros2msg', text.encode())
                self._file.add_channel(topic.channel_id, topic.schema_id, name, 'cdr',
                                       self._channel_metadata(topic))
                self._file.flush()
            except BagError as exc:
                self._failed = exc
                raise

    # ----------------------------------------------------------------- writing

    def write(self, topic: str, data: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` is the receive time."""
        with self._lock:
            if self._failed is not None or self._closed:
                self._check_usable()
            entry = self.topics.get(topic)
            if entry is None:
                raise BagWriteError(f'topic {topic} was not added to {self.path}; call '
                                    'add_topic first')
            file = self._file
            assert file is not None
            try:
                if self.max_file_duration_ns and file.stats.message_count and \
                        log_time_ns - file.stats.start >= self.max_file_duration_ns:
                    file = self._split()
                file.add_message(entry.channel_id, entry.sequence, log_time_ns,
                                 log_time_ns if publish_time_ns is None else publish_time_ns,
                                 data)
                entry.sequence += 1
                entry.message_count += 1
                if self.max_file_size and file.size >= self.max_file_size:
                    self._split()
            except BagError as exc:
                self._failed = exc
                raise

    def flush(self) -> None:
        """Close the open chunk now (e.g. from a 1 s timer) so a crash loses nothing older."""
        with self._lock:
            self._check_usable()
            assert self._file is not None
            try:
                self._file.close_chunk()
            except BagError as exc:
                self._failed = exc
                raise

    def _split(self) -> McapFileWriter:
        assert self._file is not None
        self._finish_file(self._file)
        self._start_file()
        assert self._file is not None
        return self._file

    def _finish_file(self, file: McapFileWriter) -> None:
        file.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            self._metadata()['rosbag2_bagfile_information'], sort_keys=False)})
        file.finish()

    def _check_usable(self) -> None:
        if self._failed is not None:
            raise type(self._failed)(f'{self._failed} (bag {self.path} stopped at that error)')
        if self._closed:
            raise BagWriteError(f'bag {self.path} is closed')

    # ----------------------------------------------------------------- metadata

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self._files)

    @property
    def files(self) -> list[Path]:
        return [self.path / f.path for f in self._files]

    def _metadata(self) -> dict[str, Any]:
        return build_metadata(self.path, [
            (t.name, t.type, t.qos_yaml, t.type_hash, t.message_count)
            for t in self.topics.values()], self._files,
            compression=self.compression, custom_data=self.custom_data)

    def _write_metadata_yaml(self) -> None:
        write_metadata_yaml(self.path, self._metadata())

    # ----------------------------------------------------------------- closing

    def close(self) -> None:
        """Finalise the current file (summary, footer) and write the final metadata.yaml.

        After a write error the file is closed without a summary (run ``recover``) and the
        metadata.yaml is updated if the disk allows; the original error is not raised again.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            file, self._file = self._file, None
            if file is None:
                return
            if self._failed is None:
                try:
                    self._finish_file(file)
                    self._write_metadata_yaml()
                except BagError as exc:
                    self._failed = exc
                    file.abandon()
                    raise
            else:
                file.abandon()
                try:
                    self._write_metadata_yaml()
                except BagError:
                    pass

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            try:
                self.close()
            except BagError:
                pass


def build_metadata(path: Path, topics: Sequence[tuple[str, str, str, str, int]],
                   files: Sequence[FileStats], *, compression: str = 'zstd',
                   custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The ``metadata.yaml`` mapping rosbag2 Jazzy writes (key order as it writes them).

    ``topics`` are (name, type, qos YAML, type hash, count). Chunk compression is internal
    to MCAP, so ``compression_format``/``compression_mode`` stay empty as with
    ``ros2 bag record -s mcap --storage-preset-profile zstd_fast``.
    """
    del path, compression
    counted = [f for f in files if f.message_count]
    start = min((f.start for f in counted), default=0)
    end = max((f.end for f in counted), default=0)
    info: dict[str, Any] = {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': msgtype, 'serialization_format': 'cdr',
                                'offered_qos_profiles': parse_qos_profiles(qos),
                                'type_description_hash': digest},
             'message_count': count}
            for name, msgtype, qos, digest, count in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [{'path': f.path,
                   'starting_time': {'nanoseconds_since_epoch': f.start},
                   'duration': {'nanoseconds': f.end - f.start},
                   'message_count': f.message_count} for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }
    return {'rosbag2_bagfile_information': info}


def write_metadata_yaml(path: Path, metadata: Mapping[str, Any]) -> None:
    """Atomically replace ``path/metadata.yaml`` (a crash never leaves half a file)."""
    target = path / 'metadata.yaml'
    tmp = path / '.metadata.yaml.tmp'
    try:
        tmp.write_text(yaml.safe_dump(dict(metadata), sort_keys=False), encoding='utf-8')
        os.replace(tmp, target)
    except OSError as exc:
        raise _io_error(exc, f'writing {target}') from None
