"""The control tick's messages as CDR bytes: a JointState read and two Float64MultiArray writes.

rclpy turns every taken message into Python objects (JointState, Header, Time: about 45 us
of CPU here) and every published one back; the tick needs a stamp, two positions and two
arrays of doubles. Reading the serialized JointState (``take_message(..., raw=True)``) and
publishing bytes built from a template that rclpy serialized once cut that to a few us.
Both are checked byte for byte against rclpy's own (de)serialization in test_tick_cdr.py.
"""
from __future__ import annotations

import struct

from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


class JointStateView:
    """Stamp, joint names and positions of a little-endian CDR JointState (as rmw takes it).

    ``names_key`` is the raw bytes of the name sequence: equal keys mean equal names, so a
    caller decodes the names only when they change.
    """

    __slots__ = ('stamp', 'names_key', 'positions', '_buf', '_names')

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 24 or buf[1] != 1:
            raise ValueError('not a little-endian CDR JointState')
        sec, nsec = _STAMP.unpack_from(buf, 4)
        self.stamp = sec + nsec * 1e-9
        o = 12
        (n,) = _U32.unpack_from(buf, o)          # header.frame_id
        o += 4 + n
        o = (o + 3) & ~3
        start = o
        (count,) = _U32.unpack_from(buf, o)
        o += 4
        for _ in range(count):
            o = (o + 3) & ~3
            (n,) = _U32.unpack_from(buf, o)
            o += 4 + n
        self.names_key = buf[start:o]
        self._names = (start, count)
        o = (o + 3) & ~3
        (m,) = _U32.unpack_from(buf, o)
        o += 4
        if m:
            o = 4 + ((o - 4 + 7) & ~7)              # doubles align to 8 in the CDR body
        self.positions = struct.unpack_from(f'<{m}d', buf, o)   # struct.error if short
        self._buf = buf

    def names(self) -> tuple[str, ...]:
        o, count = self._names
        o += 4
        out = []
        for _ in range(count):
            o = (o + 3) & ~3
            (n,) = _U32.unpack_from(self._buf, o)
            out.append(self._buf[o + 4:o + 3 + n].decode('utf-8', 'replace'))  # drop the NUL
            o += 4 + n
        return tuple(out)


class Float64ArrayWriter:
    """CDR bytes of one Float64MultiArray layout with ``n`` doubles: template + packed data."""

    def __init__(self, template: Float64MultiArray, n: int) -> None:
        msg = Float64MultiArray()
        msg.layout = template.layout
        msg.data = [0.0] * n
        serialized = serialize_message(msg)
        self._prefix = serialized[:len(serialized) - 8 * n]
        self._pack = struct.Struct(f'<{n}d').pack

    def __call__(self, *values: float) -> bytes:
        return self._prefix + self._pack(*values)
