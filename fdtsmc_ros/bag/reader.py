"""Read rosbag2 MCAP bags (a bag directory or a bare ``.mcap``), tolerating damage.

Messages come out as raw CDR in log-time order across chunks and split files, for replay
and offline re-runs of the controller. Each file is opened by :mod:`fdtsmc_ros.bag.scan`
(the mcap library's summary and record parsers, plus damage reporting); this module adds
the bag layer: which files make the bag (``metadata.yaml``, or the ``.mcap`` files when it
is missing or damaged), topics across files, and a merge in log-time order that decodes a
chunk only when its time is reached. Every loss is a :class:`Problem` in
:attr:`BagReader.problems`; :attr:`BagReader.read_counts` counts what was actually read.
``strict=True`` turns the first problem into a CorruptBagError. No rclpy import.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
import heapq
import os
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from fdtsmc_ros.bag.errors import (
    BagPathError,
    ClosedOnExit,
    CorruptBagError,
    MissingTopicError,
    UnsupportedEncodingError,
)
from fdtsmc_ros.bag.rosbag2 import natural_key, read_metadata_yaml
from fdtsmc_ros.bag.scan import ChunkRef, FileScan, LoadedMessage, Problem, open_mcap

SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')

__all__ = ['BagMessage', 'BagReader', 'Problem', 'TopicSummary']


class BagMessage(NamedTuple):
    """One recorded message: raw CDR plus when it was received and published."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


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
        if (
            self.first_ns is None
            or self.last_ns is None
            or self.message_count < 2
            or self.last_ns <= self.first_ns
        ):
            return 0.0
        return (self.message_count - 1) * 1e9 / (self.last_ns - self.first_ns)

    @property
    def readable(self) -> bool:
        return self.schema_encoding in SCHEMA_ENCODINGS and self.message_encoding == 'cdr'


@dataclass
class _Source:
    """A chunk (or a file's loose messages) waiting in the merge."""

    file: int
    start: int
    chunk: ChunkRef | None = None
    loose: list[LoadedMessage] | None = None


class BagReader(ClosedOnExit):
    """A bag directory (``metadata.yaml`` + ``*.mcap``) or one ``.mcap`` file, opened for reading.

    Use as a context manager. ``topics``, ``message_count``, ``start_ns``/``end_ns`` come from
    the summaries (or a walk of an unfinished file); :meth:`messages` yields
    :class:`BagMessage` in log-time order and counts them in :attr:`read_counts`;
    :attr:`problems` lists damage found so far (grows while iterating damaged chunks).
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        self.problems: list[Problem] = []
        self.metadata: dict[str, Any] = {}
        self.scans: list[FileScan] = []
        self.read_counts: dict[str, int] = {}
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
        present = sorted(path.glob('*.mcap'), key=natural_key)
        meta_path = path / 'metadata.yaml'
        listed: list[Path] = []
        if meta_path.is_file():
            self.metadata, reason = read_metadata_yaml(meta_path)
            if reason is not None:
                self._problem(
                    Problem(
                        meta_path,
                        0,
                        f'metadata.yaml unreadable ({reason}); '
                        'reading the .mcap files found instead',
                    )
                )
            else:
                storage = self.metadata.get('storage_identifier', 'mcap')
                if storage != 'mcap':
                    raise CorruptBagError(
                        f'{path}: storage {storage!r} is not supported (only mcap)'
                    )
                listed = [path / Path(str(p)).name for p in self.metadata['relative_file_paths']]
        else:
            self._problem(
                Problem(
                    meta_path,
                    0,
                    'metadata.yaml missing; reading the .mcap files found in the directory',
                )
            )
        files: list[Path] = []
        for file in listed:
            if file.is_file():
                files.append(file)
            else:
                lost = next(
                    (
                        f.get('message_count')
                        for f in self.metadata.get('files') or []
                        if isinstance(f, dict) and Path(str(f.get('path', ''))).name == file.name
                    ),
                    None,
                )
                self._problem(
                    Problem(
                        file,
                        0,
                        'listed in metadata.yaml but missing',
                        messages_lost=lost if isinstance(lost, int) else None,
                    )
                )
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
            for channel in scan.channels.values():
                self._register_channel(index, scan, channel)
            for cid, count in scan.counts.items():
                name = self._channel_topic.get((index, cid))
                if name is not None:
                    self.topics[name].message_count += count

    def _register_channel(self, index: int, scan: FileScan, channel) -> None:  # noqa: ANN001
        if (index, channel.id) in self._channel_topic:
            return
        schema = scan.schemas.get(channel.schema_id)
        if channel.topic not in self.topics:
            self.topics[channel.topic] = TopicSummary(
                channel.topic,
                schema.name if schema else '',
                schema_encoding=schema.encoding if schema else '',
                message_encoding=channel.message_encoding,
                offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
            )
        self._channel_topic[(index, channel.id)] = channel.topic

    def _chunk_problem(self, index: int, ref: ChunkRef, reason: str) -> None:
        key = (index, ref.offset)
        if key in self._reported:
            return
        self._reported.add(key)
        scan = self.scans[index]
        self._problem(
            Problem(
                scan.path,
                ref.offset,
                f'chunk skipped: {reason}',
                messages_lost=scan.indexed_count(ref),
            )
        )

    # ----------------------------------------------------------------- figures

    @property
    def files(self) -> list[Path]:
        return [s.path for s in self.scans]

    @property
    def message_count(self) -> int:
        """Messages the summaries (or the walk of an unfinished file) list."""
        return sum(t.message_count for t in self.topics.values())

    @property
    def read_count(self) -> int:
        """Messages :meth:`messages` actually delivered so far."""
        return sum(self.read_counts.values())

    @property
    def start_ns(self) -> int:
        return min((s.start for s in self.scans if s.message_count), default=0)

    @property
    def end_ns(self) -> int:
        return max((s.end for s in self.scans if s.message_count), default=0)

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
            raise MissingTopicError(
                f'{self.path} has no topic {", ".join(missing)} (it has: {have})'
            )

    def fill_topic_times(self) -> None:
        """Set each topic's first/last log time (for rates).

        From message indexes where every file has them, else by reading the bag once.
        """
        if all(t.first_ns is not None for t in self.topics.values() if t.message_count):
            return
        spans = self._index_spans()
        if spans is not None:
            for name, lo, hi in spans:
                self._widen(self.topics[name], lo, hi)
            return
        for message in self.messages(skip_unreadable=True, count=False):
            t = message.log_time_ns
            self._widen(self.topics[message.topic], t, t)

    def _index_spans(self) -> list[tuple[str, int, int]] | None:
        """(topic, first, last) per chunk and channel from message indexes (None: no index)."""
        spans = []
        for index, scan in enumerate(self.scans):
            if not scan.indexed:
                return None
            for ref in scan.chunks:
                times = scan.index_times(ref)
                if times is None:
                    return None
                spans += [
                    (self._channel_topic[(index, cid)], lo, hi)
                    for cid, (lo, hi) in times.items()
                    if (index, cid) in self._channel_topic
                ]
        return spans

    @staticmethod
    def _widen(topic: TopicSummary, first: int, last: int) -> None:
        topic.first_ns = first if topic.first_ns is None else min(topic.first_ns, first)
        topic.last_ns = last if topic.last_ns is None else max(topic.last_ns, last)

    # ----------------------------------------------------------------- messages

    def _wanted(self, topics: Iterable[str] | None, skip_unreadable: bool) -> set[str]:
        if topics is None:
            wanted = set()
            for name, topic in self.topics.items():
                if topic.readable:
                    wanted.add(name)
                elif not skip_unreadable:
                    self._problem(
                        Problem(
                            self.path,
                            0,
                            f'topic {name} skipped: schema '
                            f'encoding {topic.schema_encoding!r} / message '
                            f'encoding {topic.message_encoding!r} is not '
                            'ros2msg/cdr',
                        )
                    )
            return wanted
        wanted = set(topics)
        self.require_topics(wanted)
        for name in wanted:
            topic = self.topics[name]
            if not topic.readable:
                raise UnsupportedEncodingError(
                    f'{self.path}: topic {name} has schema encoding '
                    f'{topic.schema_encoding!r} and message encoding '
                    f'{topic.message_encoding!r}; only ros2msg/ros2idl + cdr are supported'
                )
        return wanted

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        *,
        skip_unreadable: bool = False,
        count: bool = True,
    ) -> Iterator[BagMessage]:
        """Yield messages in log-time order across files, ``start_ns <= t < end_ns``.

        ``topics`` None means every topic with cdr/ros2msg encoding; naming a topic that is
        absent raises MissingTopicError, one with another encoding UnsupportedEncodingError
        (topics=None skips such topics and records a Problem, or silently with
        ``skip_unreadable``). Damaged chunks are skipped and recorded in :attr:`problems`;
        what is delivered is counted per topic in :attr:`read_counts` (unless ``count`` is
        False).
        """
        wanted = self._wanted(topics, skip_unreadable)
        sources: list[_Source] = []
        for index, scan in enumerate(self.scans):
            for ref in scan.chunks:
                if end_ns is not None and ref.start >= end_ns:
                    continue
                if start_ns is not None and ref.end < start_ns:
                    continue
                if ref.index_offsets and not any(
                    self._channel_topic.get((index, cid)) in wanted for cid in ref.index_offsets
                ):
                    continue
                sources.append(_Source(index, ref.start, chunk=ref))
            if scan.loose:
                loose = sorted(scan.loose, key=lambda m: m[0])
                sources.append(_Source(index, loose[0][0], loose=loose))
        sources.sort(key=lambda s: (s.start, s.file, s.chunk.offset if s.chunk else -1))
        lo = -1 if start_ns is None else start_ns
        counts = self.read_counts
        for log_time, file_index, cid, pub, data in self._merge(sources):
            if log_time < lo or end_ns is not None and log_time >= end_ns:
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
                if count:
                    counts[name] = counts.get(name, 0) + 1
                yield BagMessage(name, self.topics[name].type, data, log_time, pub)

    def _load(self, source: _Source) -> list[LoadedMessage]:
        if source.loose is not None:
            return source.loose
        assert source.chunk is not None
        try:
            return self.scans[source.file].read_chunk(source.chunk)
        except ValueError as exc:
            self._chunk_problem(source.file, source.chunk, str(exc))
            return []

    def _merge(self, sources: list[_Source]) -> Iterator[tuple[int, int, int, int, bytes]]:
        """K-way merge that decodes a chunk only when its time range is reached."""
        heap: list[tuple[int, int, int, int, list[LoadedMessage]]] = []
        following = 0
        serial = 0
        while following < len(sources) or heap:
            while following < len(sources) and (not heap or sources[following].start <= heap[0][0]):
                source = sources[following]
                following += 1
                messages = self._load(source)
                if not messages:
                    continue
                if not heap and (
                    following == len(sources) or sources[following].start > messages[-1][0]
                ):
                    # Fast path: nothing else overlaps this chunk.
                    for log_time, cid, pub, data in messages:
                        yield log_time, source.file, cid, pub, data
                    continue
                heapq.heappush(heap, (messages[0][0], serial, 0, source.file, messages))
                serial += 1
            if not heap:
                continue
            log_time, order, position, file_index, messages = heap[0]
            _t, cid, pub, data = messages[position]
            if position + 1 < len(messages):
                heapq.heapreplace(
                    heap, (messages[position + 1][0], order, position + 1, file_index, messages)
                )
            else:
                heapq.heappop(heap)
            yield log_time, file_index, cid, pub, data

    def close(self) -> None:
        for scan in self.scans:
            scan.close()
        self.scans = []
