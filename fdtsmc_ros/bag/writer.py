"""rosbag2 bag writer: ``mcap.writer.Writer`` files plus ``metadata.yaml``, closed on time too.

What ``ros2 bag record -s mcap`` on Jazzy writes, so that ``ros2 bag info/play``, Foxglove,
rosbags and mcap_ros2 read our recordings: profile ``ros2``, one ``ros2msg`` schema per type
with all dependent definitions, ``cdr`` channels with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, a ``rosbag2`` metadata record, zstd chunks with message
indexes and a summary (all of that is the mcap library's). Serialized CDR goes to disk as
given: the recorder never deserializes.

What this module adds to the library:

* Bounded loss on a crash. A chunk closes when it reaches ``chunk_size`` bytes or spans
  ``chunk_duration_ns`` of log time (default 0.1 s; :meth:`BagWriter.close_stale_chunk`
  closes an idle one from a timer), and the library writes into an unbuffered file, so
  every closed chunk is with the OS at once: a SIGKILL loses only the open chunk, i.e. at
  most ``chunk_duration_ns`` of messages. ``fdtsmc bag recover`` adds the missing summary.
* The bag directory: file naming ``<bag>_<i>.mcap``, splits by size or duration, and
  ``metadata.yaml`` rewritten atomically at open, at every split and at close.
* Errors a user can act on (disk full, not writable, exists) instead of an OSError.
No rclpy import.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import errno
import os
from pathlib import Path
import threading

from mcap.writer import CompressionType, Writer
from mcap.writer import __version__ as MCAP_VERSION
import yaml

from fdtsmc_ros.bag.errors import (
    BagError,
    BagExistsError,
    BagPathError,
    BagWriteError,
    ClosedOnExit,
    DiskFullError,
)
from fdtsmc_ros.bag.msgdef import full_definition, normalize_type_name, type_hash
from fdtsmc_ros.bag.rosbag2 import (
    FileStats,
    QosError,
    TopicRecord,
    build_metadata,
    parse_qos_profiles,
    qos_profile,
    qos_profiles_yaml,
    write_metadata_yaml,
)

LIBRARY = f'fdtsmc_ros-bag/0.2 (mcap-python/{MCAP_VERSION})'
COMPRESSIONS = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}
CHUNK_SIZE = 256 * 1024
CHUNK_DURATION_NS = 100_000_000  # a crash loses at most this much of the recording
WRITER_METADATA = 'fdtsmc_writer'  # MCAP metadata record: the chunk limits, for recovery
RECOVER_HINT = (
    '; whatever was written before it is recoverable with `fdtsmc bag recover` (if the bag '
    'was created)'
)
METADATA_TMP = '.metadata.yaml.tmp'  # bag.rosbag2.write_metadata_yaml's temporary file

__all__ = ['BagWriter', 'McapFile', 'parse_qos_profiles', 'qos_profile', 'qos_profiles_yaml']


def io_error(exc: OSError, what: str) -> BagError:
    """Map an OSError to the bag error a user can act on."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return DiskFullError(
            f'disk full while {what}: {reason}. Data up to the last complete '
            'chunk is on disk; free space and run `fdtsmc bag recover`.'
        )
    if exc.errno == errno.EFBIG:
        return BagWriteError(
            f'file too large while {what}: {reason} (a file size limit: ulimit -f, or the '
            "filesystem's). Data up to the last complete chunk is on disk; run "
            '`fdtsmc bag recover`, and record with max_bag_size under the limit.'
        )
    if isinstance(exc, PermissionError) or exc.errno in (
        errno.EROFS,
        errno.EACCES,
        errno.ENOTDIR,
        errno.EISDIR,
        errno.ENOENT,
        errno.EPERM,
    ):
        return BagPathError(f'cannot write while {what}: {reason}{RECOVER_HINT}')
    return BagWriteError(f'I/O error while {what}: {reason}{RECOVER_HINT}')


class _UnbufferedSink:
    """The stream mcap's Writer writes to: every write goes to the OS before it returns.

    (Given a raw file, the library would wrap it in a BufferedWriter, and a closed chunk
    could then sit in a Python buffer when the process is killed.)
    """

    def __init__(self, path: Path, fsync: bool) -> None:
        self.raw = open(path, 'xb', buffering=0)  # noqa: SIM115 - closed in close()
        self.position = 0
        self.fsync = fsync

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = self.raw.write(view)
            view = view[written:]
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        if self.fsync:
            os.fsync(self.raw.fileno())

    def close(self) -> None:
        self.raw.close()


class McapFile:
    """One MCAP file through the mcap library, with chunks closed by size or by duration."""

    def __init__(
        self,
        path: Path,
        *,
        compression: str = 'zstd',
        chunk_size: int = CHUNK_SIZE,
        chunk_duration_ns: int = CHUNK_DURATION_NS,
        fsync: bool = False,
        library: str = LIBRARY,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(
                f'compression must be one of {tuple(COMPRESSIONS)}, not {compression!r}'
            )
        self.path = path
        self.chunk_duration_ns = int(chunk_duration_ns)
        self.stats = FileStats(path.name)
        self.pending = 0  # messages in the open chunk: lost if killed now
        self.pending_by_channel: dict[int, int] = {}  # the same, per channel id
        self.on_disk: dict[int, int] = {}  # channel id -> messages in chunks handed to the OS
        self._chunk_first = 0
        try:
            self._sink = _UnbufferedSink(path, fsync)
        except FileExistsError:
            raise BagExistsError(f'{path} exists already; not overwriting it') from None
        except OSError as exc:
            raise io_error(exc, f'creating {path}') from None
        self._mcap = Writer(
            self._sink, chunk_size=max(1024, int(chunk_size)), compression=COMPRESSIONS[compression]
        )
        self._guard(self._mcap.start, 'ros2', library)
        self.add_metadata(
            WRITER_METADATA,
            {'chunk_size': str(int(chunk_size)), 'chunk_duration_ns': str(self.chunk_duration_ns)},
        )

    def _guard(self, fn, *args):  # noqa: ANN001, ANN202 - any library call
        try:
            return fn(*args)
        except OSError as exc:
            raise io_error(exc, f'writing {self.path}') from None

    @property
    def size(self) -> int:
        """Bytes handed to the OS (the open chunk is not counted): the split criterion."""
        return self._sink.position

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        return self._guard(self._mcap.register_schema, name, encoding, data)

    def add_channel(
        self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        return self._guard(self._mcap.register_channel, topic, encoding, schema_id, metadata)

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        """Append one message; the library closes the chunk when full, this when it is old."""
        before = self._sink.position
        try:
            self._mcap.add_message(channel_id, log_time, data, publish_time, sequence)
        except OSError as exc:
            raise io_error(exc, f'writing {self.path}') from None
        self.stats.add(channel_id, log_time)
        by = self.pending_by_channel
        by[channel_id] = by.get(channel_id, 0) + 1
        if self._sink.position != before:  # the library closed a chunk (by size), this in it
            self._chunk_written()
        elif self.pending == 0:
            self._chunk_first = log_time
            self.pending = 1
        else:
            self.pending += 1
            if abs(log_time - self._chunk_first) >= self.chunk_duration_ns:
                try:
                    self.close_chunk()
                except BagError:
                    # The caller is told this message failed: it is neither pending (lost)
                    # nor counted, like a message the library's own chunk write refused.
                    by[channel_id] -= 1
                    self.pending -= 1
                    self.stats.message_count -= 1
                    self.stats.channel_counts[channel_id] -= 1
                    raise

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """An MCAP metadata record (written at once, outside chunks)."""
        self._guard(self._mcap.add_metadata, name, dict(values))

    def close_chunk(self) -> None:
        """Write the open chunk (if any) now."""
        if self.pending:
            self._guard(self._mcap.flush)
            self._chunk_written()

    def _chunk_written(self) -> None:
        """The open chunk reached the OS: its messages count as on disk (readable)."""
        for ch, n in self.pending_by_channel.items():
            self.on_disk[ch] = self.on_disk.get(ch, 0) + n
        self.pending_by_channel = {}
        self.pending = 0

    def chunk_age_ns(self, now_ns: int) -> int:
        """How long ago (log-time clock) the open chunk started; 0 if none is open."""
        return now_ns - self._chunk_first if self.pending else 0

    def finish(self, metadata: Mapping[str, str] | None = None) -> None:
        """Close the last chunk, add the ``rosbag2`` record, the summary and the footer."""
        try:
            self.close_chunk()
            if metadata is not None:
                self.add_metadata('rosbag2', metadata)
            self._guard(self._mcap.finish)
            self._guard(self._sink.flush)
        finally:
            self.abandon()

    def abandon(self) -> None:
        """Close the file without a summary (after an error); it stays recoverable."""
        try:
            self._sink.close()
        except OSError:
            pass


@dataclass
class TopicEntry:
    """One recorded topic: its metadata.yaml fields and its ids in the current file."""

    name: str
    type: str
    qos_yaml: str
    type_hash: str
    definition: str
    channel_id: int = 0
    message_count: int = 0
    sequence: int = 0


class BagWriter(ClosedOnExit):
    """Write a rosbag2 (MCAP, metadata version 9) bag directory.

    ``BagWriter(path)`` then ``add_topic`` and ``write``; ``close()`` (or leaving a ``with``
    block) finalises. Split with ``max_file_size`` (bytes) or ``max_file_duration_ns``.
    Not re-entrant across processes; thread-safe within one.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: str = 'zstd',
        chunk_size: int = CHUNK_SIZE,
        chunk_duration_ns: int = CHUNK_DURATION_NS,
        max_file_size: int = 0,
        max_file_duration_ns: int = 0,
        fsync: bool = False,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriteError(
                f'compression must be one of {tuple(COMPRESSIONS)}, not {compression!r}'
            )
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
        self._files: list[FileStats] = []
        self._file: McapFile | None = None
        self._lock = threading.Lock()
        self._failed: BagError | None = None
        self._closed = False
        self.lost = 0  # messages accepted but not on disk at a write error (the open chunk)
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
                    raise BagExistsError(
                        f'{path} exists and is not empty; recordings are '
                        'never overwritten, choose a new bag directory'
                    )
            else:
                path.mkdir(parents=True)
        except BagError:
            raise
        except OSError as exc:
            raise io_error(exc, f'creating bag directory {path}') from None
        if not os.access(path, os.W_OK | os.X_OK):
            raise BagPathError(f'bag directory {path} is not writable')

    def _start_file(self) -> None:
        name = f'{self.path.name}_{len(self._files)}.mcap'
        file = McapFile(
            self.path / name,
            compression=self.compression,
            chunk_size=self.chunk_size,
            chunk_duration_ns=self.chunk_duration_ns,
            fsync=self.fsync,
        )
        schemas: dict[str, int] = {}
        for topic in self.topics.values():
            self._declare(file, topic, schemas)
        self._file = file
        self._schema_ids = schemas
        self._files.append(file.stats)
        self._write_metadata_yaml()

    @staticmethod
    def _declare(file: McapFile, topic: TopicEntry, schemas: dict[str, int]) -> None:
        if topic.type not in schemas:
            schemas[topic.type] = file.add_schema(topic.type, 'ros2msg', topic.definition.encode())
        topic.channel_id = file.add_channel(
            topic.name,
            'cdr',
            schemas[topic.type],
            {'offered_qos_profiles': topic.qos_yaml, 'topic_type_hash': topic.type_hash},
        )

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profiles_yaml: str = '',
        *,
        definition: str | None = None,
        type_description_hash: str | None = None,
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
                    raise BagWriteError(
                        f'topic {name} already recorded as {known.type}, '
                        f'cannot add it again as {msgtype}'
                    )
                return
            try:
                parse_qos_profiles(qos_profiles_yaml)
            except QosError as exc:
                raise BagWriteError(str(exc)) from None
            text = full_definition(msgtype) if definition is None else definition
            digest = type_hash(msgtype) if type_description_hash is None else type_description_hash
            topic = TopicEntry(name, msgtype, qos_profiles_yaml, digest, text)
            assert self._file is not None
            try:
                self._declare(self._file, topic, self._schema_ids)
            except BagError as exc:
                self._fail(exc)
                raise
            self.topics[name] = topic

    # ----------------------------------------------------------------- writing

    def write(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` is the receive time."""
        with self._lock:
            if self._failed is not None or self._closed:
                self._check_usable()
            entry = self.topics.get(topic)
            if entry is None:
                raise BagWriteError(
                    f'topic {topic} was not added to {self.path}; call add_topic first'
                )
            file = self._file
            assert file is not None
            try:
                if (
                    self.max_file_duration_ns
                    and file.stats.message_count
                    and log_time_ns - file.stats.start >= self.max_file_duration_ns
                ):
                    file = self._split()
                file.add_message(
                    entry.channel_id,
                    log_time_ns,
                    data,
                    log_time_ns if publish_time_ns is None else publish_time_ns,
                    entry.sequence,
                )
                entry.sequence += 1
                entry.message_count += 1
                if self.max_file_size and file.size >= self.max_file_size:
                    self._split()
            except BagError as exc:
                self._fail(exc)
                raise

    def flush(self) -> None:
        """Close the open chunk now, so a crash loses nothing older."""
        with self._lock:
            self._check_usable()
            self._close_chunk()

    def close_stale_chunk(self, now_ns: int) -> bool:
        """Close the open chunk if it started ``chunk_duration_ns`` or more before ``now_ns``.

        A chunk otherwise closes only when a message arrives; a timer calling this bounds
        the loss of a recorder whose topics went quiet. True if a chunk was closed.
        """
        with self._lock:
            if self._failed is not None or self._closed or self._file is None:
                return False
            if self._file.chunk_age_ns(now_ns) < self.chunk_duration_ns:
                return False
            self._close_chunk()
            return True

    def _close_chunk(self) -> None:
        """Close the open chunk (the lock held); a write error stops the bag (``_fail``)."""
        assert self._file is not None
        try:
            self._file.close_chunk()
        except BagError as exc:
            self._fail(exc)
            raise

    @property
    def pending_messages(self) -> int:
        """Messages in the open chunk: what a SIGKILL right now would lose."""
        return self._file.pending if self._file is not None else 0

    def _split(self) -> McapFile:
        assert self._file is not None
        self._finish_file(self._file)
        self._start_file()
        assert self._file is not None
        return self._file

    def _finish_file(self, file: McapFile) -> None:
        file.finish(
            {
                'serialized_metadata': yaml.safe_dump(
                    self._metadata()['rosbag2_bagfile_information'], sort_keys=False
                )
            }
        )

    def _fail(self, exc: BagError, file: McapFile | None = None) -> None:
        """Stop at a write error and count only what is readable: the open chunk is lost.

        Its messages come off the topic and file counts (metadata.yaml then says what
        ``fdtsmc bag info`` reads after ``recover``), into ``lost``.
        """
        self._failed = exc
        file = file or self._file
        if file is None:
            return
        for entry in self.topics.values():
            entry.message_count -= file.pending_by_channel.get(entry.channel_id, 0)
        for ch, n in file.pending_by_channel.items():
            file.stats.channel_counts[ch] = file.stats.channel_counts.get(ch, 0) - n
        file.stats.message_count -= file.pending
        self.lost += file.pending
        file.pending_by_channel = {}
        file.pending = 0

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

    def _metadata(self) -> dict:
        return build_metadata(
            [
                TopicRecord(t.name, t.type, t.qos_yaml, t.type_hash, t.message_count)
                for t in self.topics.values()
            ],
            self._files,
            custom_data=self.custom_data,
        )

    def _write_metadata_yaml(self) -> None:
        try:
            write_metadata_yaml(self.path, self._metadata())
        except OSError as exc:
            try:  # a full disk leaves a 0-byte temporary file: not part of the bag
                (self.path / METADATA_TMP).unlink(missing_ok=True)
            except OSError:
                pass
            raise io_error(exc, f'writing {self.path / "metadata.yaml"}') from None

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
                    self._fail(exc, file)
                    file.abandon()
                    raise
            else:
                file.abandon()
                try:
                    self._write_metadata_yaml()
                except BagError:
                    pass
