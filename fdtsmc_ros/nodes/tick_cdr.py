"""The loops' messages as CDR bytes: a JointState read and write, and Float64MultiArray writes.

rclpy turns every taken message into Python objects (JointState, Header, Time: about 45 us
of CPU here) and every published one back; the tick needs a stamp, two positions and two
arrays of doubles. Reading the serialized JointState (``take_message(..., raw=True)``) and
publishing bytes built from a template that rclpy serialized once cut that to a few us.
The sim publishes its JointState the same way (``JointStateWriter``), so the sample leaves
it as soon after its stamp as the controller's command leaves the controller. All are
checked byte for byte against rclpy's own (de)serialization in test_tick_cdr.py.
"""
from __future__ import annotations

import struct

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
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


class JointStateWriter:
    """CDR bytes of a JointState with fixed names and array lengths: stamp and values patched.

    The template is serialized by rclpy once with sentinel values, so the arrays' offsets
    (alignment after the names) come from rclpy's own layout, not from a second encoder.
    """

    def __init__(self, names: list[str], n_position: int, n_velocity: int = 0,
                 n_effort: int = 0) -> None:
        msg = JointState()
        msg.name = list(names)
        sentinel = iter(range(1, 1 + n_position + n_velocity + n_effort))
        arrays = []
        for field, n in (('position', n_position), ('velocity', n_velocity),
                         ('effort', n_effort)):
            values = [-1.0e-300 * next(sentinel) for _ in range(n)]
            setattr(msg, field, values)
            arrays.append(struct.pack(f'<{n}d', *values))
        raw = serialize_message(msg)
        pieces, at = [], 12                     # after the encapsulation header and the stamp
        for packed in arrays:
            if not packed:
                continue
            start = raw.index(packed, at)
            pieces.append(raw[at:start])
            at = start + len(packed)
        self._between = pieces                  # bytes before each non-empty array
        self._tail = raw[at:]
        self._head = raw[:4]
        self._lengths = [n for n in (n_position, n_velocity, n_effort) if n]
        self._packs = [struct.Struct(f'<{n}d').pack for n in self._lengths]

    def __call__(self, sec: int, nanosec: int, *arrays: list[float] | tuple[float, ...]
                 ) -> bytes:
        """The non-empty arrays of the template, in the order position, velocity, effort."""
        out = [self._head, _STAMP.pack(sec, nanosec)]
        for between, pack, values in zip(self._between, self._packs, arrays, strict=True):
            out.append(between)
            out.append(pack(*values))
        out.append(self._tail)
        return b''.join(out)
