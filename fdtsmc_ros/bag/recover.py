"""Make a crashed recording whole again: rewrite truncated MCAP files, regenerate metadata.yaml.

A recorder killed by SIGKILL, a power cut or a full disk leaves its last file without a
summary, usually cut inside a chunk. Every chunk before the cut is complete and carries its
own CRC, so recovery copies those chunks verbatim (no recompression, no deserialisation),
rebuilds message indexes, statistics and the summary, and drops only the incomplete tail.
Files that already have a valid summary are left alone. No rclpy import.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path

import yaml

from fdtsmc_ros.bag import mcap_records as rec
from fdtsmc_ros.bag.errors import BagError, BagPathError
from fdtsmc_ros.bag.reader import FileScan, _natural_key, open_mcap, read_chunk
from fdtsmc_ros.bag.writer import (
    LIBRARY,
    FileStats,
    McapFileWriter,
    build_metadata,
    write_metadata_yaml,
)


@dataclass
class FileRecovery:
    """What recovery did to one file."""

    path: Path
    intact: bool
    messages_kept: int
    chunks_kept: int = 0
    chunks_dropped: int = 0
    bytes_dropped: int = 0
    messages_lost_at_least: int = 0
    backup: Path | None = None

    def __str__(self) -> str:
        if self.intact:
            return f'{self.path.name}: intact ({self.messages_kept} messages)'
        text = (f'{self.path.name}: recovered {self.messages_kept} messages in '
                f'{self.chunks_kept} chunks; dropped {self.bytes_dropped} bytes')
        if self.chunks_dropped:
            text += f' and {self.chunks_dropped} damaged chunks'
        if self.messages_lost_at_least:
            text += f' (at least {self.messages_lost_at_least} messages lost)'
        if self.backup is not None:
            text += f'; original kept as {self.backup.name}'
        return text


@dataclass
class RecoveryReport:
    path: Path
    files: list[FileRecovery] = field(default_factory=list)
    metadata_written: bool = False

    @property
    def messages_kept(self) -> int:
        return sum(f.messages_kept for f in self.files)

    def __str__(self) -> str:
        lines = [str(f) for f in self.files]
        if self.metadata_written:
            lines.append(f'metadata.yaml regenerated in {self.path}')
        return '\n'.join(lines)


def _chunk_index(raw: bytes) -> dict[int, tuple[list[int], list[int]]]:
    """Per-channel (log times, offsets) of the messages in decompressed chunk records."""
    view = memoryview(raw)
    index: dict[int, tuple[list[int], list[int]]] = {}
    for opcode, pos, start, _end in rec.iter_records(view):
        if opcode == rec.OP_MESSAGE:
            cid = int.from_bytes(view[start:start + 2], 'little')
            log_time = int.from_bytes(view[start + 6:start + 14], 'little')
            times, offsets = index.setdefault(cid, ([], []))
            times.append(log_time)
            offsets.append(pos)
    return index


def recover_file(path: Path, *, keep_backup: bool = True) -> FileRecovery:
    """Rewrite ``path`` in place if it has no valid summary; report what was kept and lost."""
    scan = open_mcap(path)
    try:
        if scan.indexed:
            count = scan.stats.message_count if scan.stats else 0
            return FileRecovery(path, True, count)
        return _rewrite(scan, keep_backup)
    finally:
        scan.close()


def _rewrite(scan: FileScan, keep_backup: bool) -> FileRecovery:
    path = scan.path
    lost = 0
    for problem in scan.problems:
        lost += problem.messages_lost or 0
    good: list[tuple[rec.ChunkInfo, dict[int, tuple[list[int], list[int]]]]] = []
    dropped = 0
    for info in scan.chunks:
        try:
            _messages, raw = read_chunk(scan, info)
        except ValueError:
            dropped += 1
            continue
        good.append((info, _chunk_index(raw)))
    tmp = path.with_name(path.name + '.recovering')
    if tmp.exists():
        tmp.unlink()
    writer = McapFileWriter(tmp, compression='none', library=scan.library or LIBRARY)
    try:
        for schema in sorted(scan.schemas.values(), key=lambda s: s.id):
            writer.add_schema(schema.id, schema.name, schema.encoding, schema.data)
        for channel in sorted(scan.channels.values(), key=lambda c: c.id):
            writer.add_channel(channel.id, channel.schema_id, channel.topic,
                               channel.message_encoding, channel.metadata)
        for info, index in good:
            start = info.chunk_start_offset
            record = bytes(scan.buf[start:start + info.chunk_length])
            writer.add_raw_chunk(record, info.message_start_time, info.message_end_time,
                                 info.compression, info.compressed_size,
                                 info.uncompressed_size, index, count=True)
        for log_time, cid, pub, data in sorted(scan.loose, key=lambda m: m[0]):
            writer.add_message(cid, 0, log_time, pub, data)
        for name, values in scan.metadata.items():
            writer.add_metadata(name, values)
        writer.finish()
    except BaseException:
        writer.abandon()
        tmp.unlink(missing_ok=True)
        raise
    kept = writer.stats.message_count
    backup = None
    try:
        if keep_backup:
            backup = path.with_name(path.name + '.truncated')
            os.replace(path, backup)
        os.replace(tmp, path)
    except OSError as exc:
        raise BagPathError(f'cannot replace {path} with its recovered copy: {exc}') from None
    return FileRecovery(path, False, kept, len(good), dropped, scan.size - scan.readable_end,
                        lost, backup)


def _file_stats(path: Path) -> tuple[FileStats, FileScan]:
    scan = open_mcap(path)
    stats = scan.stats or rec.Statistics()
    return FileStats(path.name, stats.message_count, stats.message_start_time,
                     stats.message_end_time, dict(stats.channel_message_counts)), scan


def recover(path: str | os.PathLike[str], *, keep_backup: bool = True) -> RecoveryReport:
    """Recover a bag directory (all its files, then metadata.yaml) or a single ``.mcap``.

    Raises BagError if ``path`` holds nothing recoverable.
    """
    root = Path(path)
    report = RecoveryReport(root)
    if root.is_file():
        report.files.append(recover_file(root, keep_backup=keep_backup))
        return report
    if not root.is_dir():
        raise BagPathError(f'{root} does not exist')
    listed: list[str] = []
    custom: dict[str, str] | None = None
    try:
        old = yaml.safe_load((root / 'metadata.yaml').read_text(encoding='utf-8'))
        info = old['rosbag2_bagfile_information']
        listed = [Path(p).name for p in info.get('relative_file_paths', [])]
        custom = info.get('custom_data') or None
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        pass
    names = [n for n in listed if (root / n).is_file()]
    names += [p.name for p in sorted(root.glob('*.mcap'), key=_natural_key)
              if p.name not in names]
    if not names:
        raise BagError(f'{root}: no .mcap files to recover')
    for name in names:
        report.files.append(recover_file(root / name, keep_backup=keep_backup))
    topics: dict[str, list] = {}
    files: list[FileStats] = []
    for name in names:
        stats, scan = _file_stats(root / name)
        try:
            files.append(stats)
            for channel in scan.channels.values():
                schema = scan.schemas.get(channel.schema_id)
                entry = topics.setdefault(channel.topic, [
                    channel.topic, schema.name if schema else '',
                    channel.metadata.get('offered_qos_profiles', ''),
                    channel.metadata.get('topic_type_hash', ''), 0])
                entry[4] += stats.channel_counts.get(channel.id, 0)
        finally:
            scan.close()
    write_metadata_yaml(root, build_metadata(root, [tuple(t) for t in topics.values()], files,
                                             custom_data=custom))
    report.metadata_written = True
    return report
