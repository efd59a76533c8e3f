"""MCAP record encoding and decoding (https://mcap.dev/spec), the subset rosbag2 uses.

Our own small codec rather than the ``mcap`` package's writer because the recorder needs
control the library does not give: schemas and channels outside chunks (as rosbag2's C++
writer puts them, so a linear scan of a crashed file finds them first), a flush after every
chunk, byte counts for size-based splitting, and a per-message cost of a single
``struct.pack``. Decoding here also serves crash recovery, which must parse a file that
has no summary and ends mid-record. Integers are little-endian.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
import struct
import zlib

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

RECORD_PREFIX = struct.Struct('<BQ')
# opcode, record length, channel id, sequence, log time, publish time (data follows).
MESSAGE_PREFIX = struct.Struct('<BQHIQQ')
MESSAGE_FIXED = 2 + 4 + 8 + 8
FOOTER_LENGTH = 1 + 8 + 8 + 8 + 4
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_TIME_OFFSET = struct.Struct('<QQ')


class RecordError(ValueError):
    """A record is truncated or malformed; ``offset`` is where in the file/buffer it started."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.offset = offset


# --------------------------------------------------------------------------- encoding

def _str(value: str) -> bytes:
    raw = value.encode('utf-8')
    return _U32.pack(len(raw)) + raw


def _bytes(value: bytes) -> bytes:
    return _U32.pack(len(value)) + value


def _str_map(values: dict[str, str]) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in sorted(values.items()))
    return _U32.pack(len(body)) + body


def record(opcode: int, body: bytes) -> bytes:
    """One framed record: opcode, u64 length, body."""
    return RECORD_PREFIX.pack(opcode, len(body)) + body


def header(profile: str, library: str) -> bytes:
    return record(OP_HEADER, _str(profile) + _str(library))


def schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, _U16.pack(schema_id) + _str(name) + _str(encoding) + _bytes(data))


def channel(channel_id: int, schema_id: int, topic: str, message_encoding: str,
            metadata: dict[str, str]) -> bytes:
    body = (_U16.pack(channel_id) + _U16.pack(schema_id) + _str(topic)
            + _str(message_encoding) + _str_map(metadata))
    return record(OP_CHANNEL, body)


def chunk(start: int, end: int, uncompressed_size: int, uncompressed_crc: int,
          compression: str, data: bytes) -> bytes:
    body = (struct.pack('<QQQI', start, end, uncompressed_size, uncompressed_crc)
            + _str(compression) + _U64.pack(len(data)))
    return RECORD_PREFIX.pack(OP_CHUNK, len(body) + len(data)) + body + data


def message_index(channel_id: int, times: list[int], offsets: list[int]) -> bytes:
    pairs = [0] * (2 * len(times))
    pairs[0::2] = times
    pairs[1::2] = offsets
    entries = struct.pack(f'<{len(pairs)}Q', *pairs)
    return record(OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(entries)) + entries)


def chunk_index(info: ChunkInfo) -> bytes:
    offsets = b''.join(struct.pack('<HQ', cid, off)
                       for cid, off in sorted(info.message_index_offsets.items()))
    body = (struct.pack('<QQQQ', info.message_start_time, info.message_end_time,
                        info.chunk_start_offset, info.chunk_length)
            + _U32.pack(len(offsets)) + offsets + _U64.pack(info.message_index_length)
            + _str(info.compression)
            + struct.pack('<QQ', info.compressed_size, info.uncompressed_size))
    return record(OP_CHUNK_INDEX, body)


def statistics(stats: Statistics) -> bytes:
    counts = b''.join(struct.pack('<HQ', cid, n)
                      for cid, n in sorted(stats.channel_message_counts.items()))
    body = (struct.pack('<QHIIIIQQ', stats.message_count, stats.schema_count,
                        stats.channel_count, stats.attachment_count, stats.metadata_count,
                        stats.chunk_count, stats.message_start_time, stats.message_end_time)
            + _U32.pack(len(counts)) + counts)
    return record(OP_STATISTICS, body)


def metadata(name: str, values: dict[str, str]) -> bytes:
    return record(OP_METADATA, _str(name) + _str_map(values))


def metadata_index(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, struct.pack('<QQ', offset, length) + _str(name))


def summary_offset(opcode: int, start: int, length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', opcode, start, length))


def data_end(crc: int) -> bytes:
    return record(OP_DATA_END, _U32.pack(crc))


def footer_prefix(summary_start: int, summary_offset_start: int) -> bytes:
    """Footer bytes covered by the summary CRC (everything but the CRC itself)."""
    return RECORD_PREFIX.pack(OP_FOOTER, 20) + struct.pack('<QQ', summary_start,
                                                           summary_offset_start)


def footer(summary_start: int, summary_offset_start: int, summary_crc: int) -> bytes:
    return footer_prefix(summary_start, summary_offset_start) + _U32.pack(summary_crc)


# --------------------------------------------------------------------------- decoding

@dataclass
class SchemaInfo:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelInfo:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkInfo:
    """A chunk's place in its file (the Chunk Index record's fields)."""

    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int] = field(default_factory=dict)
    message_index_length: int = 0
    compression: str = ''
    compressed_size: int = 0
    uncompressed_size: int = 0


@dataclass
class Statistics:
    message_count: int = 0
    schema_count: int = 0
    channel_count: int = 0
    attachment_count: int = 0
    metadata_count: int = 0
    chunk_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    channel_message_counts: dict[int, int] = field(default_factory=dict)


@dataclass
class ChunkBody:
    start: int
    end: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data: memoryview


class _Cursor:
    """Sequential field reader over one record body; raises RecordError on overrun."""

    __slots__ = ('buf', 'pos', 'end', 'origin')

    def __init__(self, buf: memoryview, start: int, end: int, origin: int) -> None:
        self.buf, self.pos, self.end, self.origin = buf, start, end, origin

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > self.end:
            raise RecordError('field runs past the end of its record', self.origin)
        view = self.buf[self.pos:self.pos + n]
        self.pos += n
        return view

    def u8(self) -> int:
        return self.take(1)[0]

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        try:
            return bytes(self.take(self.u32())).decode('utf-8')
        except UnicodeDecodeError:
            raise RecordError('string field is not UTF-8', self.origin) from None

    def blob(self) -> bytes:
        return bytes(self.take(self.u32()))

    def str_map(self) -> dict[str, str]:
        size = self.u32()
        stop = self.pos + size
        if stop > self.end:
            raise RecordError('map runs past the end of its record', self.origin)
        out: dict[str, str] = {}
        while self.pos < stop:
            key = self.string()
            out[key] = self.string()
        return out

    def rest(self) -> memoryview:
        return self.take(self.end - self.pos)


def iter_records(buf: memoryview, start: int = 0, end: int | None = None
                 ) -> Iterator[tuple[int, int, int, int]]:
    """Yield (opcode, record offset, body start, body end) for each complete record.

    Stops silently at a trailing partial record; the caller compares the last end with the
    buffer length to see whether anything was cut off.
    """
    stop = len(buf) if end is None else end
    pos = start
    unpack = RECORD_PREFIX.unpack_from
    while pos + 9 <= stop:
        opcode, length = unpack(buf, pos)
        body = pos + 9
        if body + length > stop:
            return
        yield opcode, pos, body, body + length
        pos = body + length


def parse_schema(buf: memoryview, start: int, end: int, origin: int) -> SchemaInfo:
    c = _Cursor(buf, start, end, origin)
    return SchemaInfo(c.u16(), c.string(), c.string(), c.blob())


def parse_channel(buf: memoryview, start: int, end: int, origin: int) -> ChannelInfo:
    c = _Cursor(buf, start, end, origin)
    return ChannelInfo(c.u16(), c.u16(), c.string(), c.string(), c.str_map())


def parse_header(buf: memoryview, start: int, end: int, origin: int) -> tuple[str, str]:
    c = _Cursor(buf, start, end, origin)
    return c.string(), c.string()


def parse_chunk(buf: memoryview, start: int, end: int, origin: int) -> ChunkBody:
    c = _Cursor(buf, start, end, origin)
    begin, stop, size, crc = c.u64(), c.u64(), c.u64(), c.u32()
    compression = c.string()
    data = c.take(c.u64())
    return ChunkBody(begin, stop, size, crc, compression, data)


def parse_chunk_index(buf: memoryview, start: int, end: int, origin: int) -> ChunkInfo:
    c = _Cursor(buf, start, end, origin)
    info = ChunkInfo(c.u64(), c.u64(), c.u64(), c.u64())
    size = c.u32()
    raw = c.take(size)
    for i in range(0, size - size % 10, 10):
        cid, off = struct.unpack_from('<HQ', raw, i)
        info.message_index_offsets[cid] = off
    info.message_index_length = c.u64()
    info.compression = c.string()
    info.compressed_size = c.u64()
    info.uncompressed_size = c.u64()
    return info


def parse_statistics(buf: memoryview, start: int, end: int, origin: int) -> Statistics:
    c = _Cursor(buf, start, end, origin)
    stats = Statistics(c.u64(), c.u16(), c.u32(), c.u32(), c.u32(), c.u32(), c.u64(), c.u64())
    size = c.u32()
    raw = c.take(size)
    for i in range(0, size - size % 10, 10):
        cid, n = struct.unpack_from('<HQ', raw, i)
        stats.channel_message_counts[cid] = n
    return stats


def parse_metadata(buf: memoryview, start: int, end: int, origin: int
                   ) -> tuple[str, dict[str, str]]:
    c = _Cursor(buf, start, end, origin)
    return c.string(), c.str_map()


def parse_message_index(buf: memoryview, start: int, end: int, origin: int
                        ) -> tuple[int, list[int]]:
    """(channel id, log times) of one Message Index record."""
    c = _Cursor(buf, start, end, origin)
    cid = c.u16()
    size = c.u32()
    raw = c.take(size - size % 16)
    values = struct.unpack(f'<{len(raw) // 8}Q', raw)
    return cid, list(values[0::2])


def parse_footer(buf: memoryview, start: int, end: int, origin: int) -> tuple[int, int, int]:
    c = _Cursor(buf, start, end, origin)
    return c.u64(), c.u64(), c.u32()


def unpack_message(buf: memoryview, start: int, end: int) -> tuple[int, int, int, int, bytes]:
    """(channel id, sequence, log time, publish time, data) of a Message record body."""
    cid, seq, log_time, pub_time = struct.unpack_from('<HIQQ', buf, start)
    return cid, seq, log_time, pub_time, bytes(buf[start + MESSAGE_FIXED:end])


def crc32(data: bytes | memoryview, value: int = 0) -> int:
    return zlib.crc32(data, value)
