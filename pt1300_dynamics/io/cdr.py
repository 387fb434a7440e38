"""CDR codec for ``trajectory_msgs/JointTrajectory`` with numpy (no rclpy, no message objects).

rclpy turns a serialized trajectory into one Python object per point and per array, and back
again on ``publish``: ~30 us per point, 3.3 s for a 100 000-point message, during which a
single-threaded node answers nothing (docs/RELIABILITY.md). Here the bytes are read and written
with numpy: the node subscribes with ``raw=True`` and publishes the ``bytes`` it builds.

Wire format (XCDR1, little endian, as rmw_fastrtps writes it): a 4-byte encapsulation header
(``00 01 00 00``), then the payload, aligned relative to the payload start: int32/uint32 on 4,
float64 on 8; a sequence is a uint32 count then its elements (an empty float64 sequence has no
alignment padding); a string is a uint32 length that counts the terminating NUL, the bytes, the
NUL. ``JointTrajectory`` is::

    header      {stamp {int32 sec, uint32 nanosec}, string frame_id}
    joint_names sequence<string>
    points      sequence<{positions, velocities, accelerations, effort: sequence<float64>;
                          time_from_start {int32 sec, uint32 nanosec}}>

A point starts on a 4-byte boundary, so its layout depends only on its start modulo 8 and its
four counts: when every point has the same counts (the common case), the start of every point
follows from the first two, and each field is one gather over the whole buffer. Otherwise the
points are walked one by one. Truncated or inconsistent bytes raise :class:`CdrError`.

Messages of a fixed layout (a header, strings, float64 arrays of fixed length: the node's state
answers, the simulated cell's ``/joint_states``) are written many at once by
:class:`MessageWriter`, one ``struct`` call each.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

__all__ = [
    'CdrError',
    'TooManyPointsError',
    'JointTrajectoryCdr',
    'parse_joint_trajectory',
    'build_joint_trajectory',
    'with_stamp',
    'string_bytes',
    'FIELDS',
    'ENCAPSULATION',
    'MessageWriter',
]

ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR_LE, options 0
FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
_HEAD = 4  # payload offsets below are relative to the end of the encapsulation header
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
# Up to this many points, reading them one by one with struct is cheaper than the numpy set-up
# of the uniform layout (a setpoint: ~20 us instead of ~150 us).
_WALK_BELOW = 16


class CdrError(ValueError):
    """Bytes that are not a well-formed serialized message (truncated, bad counts, bad text)."""


class JointTrajectoryCdr(NamedTuple):
    """A parsed ``JointTrajectory``: header and names as Python values, points as arrays.

    ``counts[i, k]`` is the number of values of field ``FIELDS[k]`` in point ``i``;
    ``starts[i, k]`` the payload offset of its first value (a multiple of 8 when non-empty);
    ``widths[k]`` the count every point has, or None if they differ. Use :meth:`field` for the
    values.
    """

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    joint_names: list
    counts: np.ndarray  # (n, 4) int64
    starts: np.ndarray  # (n, 4) int64, payload offsets
    tfs_sec: np.ndarray  # (n,) int64, time_from_start.sec
    tfs_nanosec: np.ndarray  # (n,) int64, time_from_start.nanosec
    widths: tuple  # 4 x (int | None)
    data: bytes

    def __len__(self):
        return len(self.counts)

    def field(self, k):
        """Values of field ``k`` (index into :data:`FIELDS` or its name).

        Returns an (n, width) float array when every point has the same count, else a list of
        (count,) arrays, one per point. Fresh arrays: they do not hold on to ``data``.
        """
        if isinstance(k, str):
            k = FIELDS.index(k)
        n, width = len(self.counts), self.widths[k]
        if width == 0:
            return np.empty((n, 0))
        if width is not None and n == 1:  # a setpoint: one contiguous run
            return np.frombuffer(
                self.data, dtype='<f8', count=width, offset=_HEAD + int(self.starts[0, k])
            ).reshape(1, width)
        values = _doubles(self.data)
        if width is not None:
            return values[(self.starts[:, k] // 8)[:, None] + np.arange(width)]
        return [
            values[s // 8 : s // 8 + c].copy()
            for s, c in zip(self.starts[:, k].tolist(), self.counts[:, k].tolist())
        ]


def _doubles(data):
    """The payload as float64 words: payload offset ``8 j`` is element ``j``."""
    return np.frombuffer(data, dtype='<f8', offset=_HEAD, count=(len(data) - _HEAD) // 8)


def _words(data):
    """The payload as uint32 words: payload offset ``4 j`` is element ``j``."""
    return np.frombuffer(data, dtype='<u4', offset=_HEAD, count=(len(data) - _HEAD) // 4)


class _Reader:
    """Sequential reads of payload-relative, aligned primitives, bounds-checked."""

    def __init__(self, data):
        self.data = data
        self.end = len(data) - _HEAD
        self.pos = 0

    def need(self, size, what):
        if self.pos + size > self.end:
            raise CdrError(
                f'CDR: truncated in {what} (needs {size} bytes at payload offset '
                f'{self.pos}, {self.end - self.pos} left)'
            )

    def align(self, size):
        self.pos += -self.pos % size

    def u32(self, what):
        self.align(4)
        self.need(4, what)
        (value,) = _U32.unpack_from(self.data, _HEAD + self.pos)
        self.pos += 4
        return value

    def string(self, what):
        n = self.u32(what)
        self.need(n, what)
        raw = self.data[_HEAD + self.pos : _HEAD + self.pos + n]
        self.pos += n
        if n and raw[-1] != 0:
            raise CdrError(f'CDR: {what} is not NUL-terminated')
        try:  # a C string, as rclpy reads it: up to the first NUL
            return raw[: raw.index(0)].decode('utf-8') if n else ''
        except UnicodeDecodeError as exc:
            raise CdrError(f'CDR: {what} is not UTF-8 ({exc.reason})') from None


def _point_layout(phase, counts):
    """Offsets inside one point starting at ``phase`` (its payload offset modulo 8).

    Returns ``(count_offsets, data_offsets, time_offset, size)``, all relative to the point's
    start; ``counts`` are the four sequence lengths.
    """
    pos = phase
    count_offs, data_offs = [], []
    for c in counts:
        pos += -pos % 4
        count_offs.append(pos - phase)
        pos += 4
        if c:
            pos += -pos % 8
        data_offs.append(pos - phase)
        pos += 8 * c
    pos += -pos % 4
    return count_offs, data_offs, pos - phase, pos + 8 - phase


def _uniform_points(data, first, n, counts):
    """Point layout if all ``n`` points have ``counts``; None if the bytes say otherwise.

    The points form at most two arithmetic runs (:func:`_runs`); every count and time is read
    through a strided view per run, so the check that the bytes agree costs a few array passes.
    """
    runs, end = _runs(first, n, counts)
    if end > len(data) - _HEAD:
        return None
    starts = np.empty((n, 4), dtype=np.int64)
    sec = np.empty(n, dtype=np.int64)
    nsec = np.empty(n, dtype=np.int64)
    for rows, start, stride, (count_offs, data_offs, time_off, _) in runs:
        m = len(range(n)[rows])
        for k in range(4):
            if not (_view(data, '<u4', start + count_offs[k], m, stride, 1) == counts[k]).all():
                return None
        offsets = start + stride * np.arange(m, dtype=np.int64)
        starts[rows] = offsets[:, None] + np.asarray(data_offs, dtype=np.int64)
        times = _view(data, '<u4', start + time_off, m, stride, 2)
        sec[rows] = times[:, 0].view(np.int32)
        nsec[rows] = times[:, 1]
    return (
        np.broadcast_to(np.asarray(counts, dtype=np.int64), (n, 4)).copy(),
        starts,
        sec,
        nsec,
        tuple(counts),
    )


def _walk_points(reader, n):
    """Point layout read point by point (any counts); plain Python, fast for a few points."""
    data, end, pos = reader.data, reader.end, reader.pos
    unpack = _STAMP.unpack_from
    counts, starts, times = [], [], []
    for i in range(n):
        row, at = [], []
        for name in FIELDS:
            pos += -pos % 4
            if pos + 4 > end:
                reader.pos = pos
                reader.need(4, f'points[{i}].{name}')
            (c,) = _U32.unpack_from(data, _HEAD + pos)
            pos += 4
            if c:
                pos += -pos % 8
                if pos + 8 * c > end:
                    reader.pos = pos
                    reader.need(8 * c, f'points[{i}].{name}')
            row.append(c)
            at.append(pos)
            pos += 8 * c
        pos += -pos % 4
        if pos + 8 > end:
            reader.pos = pos
            reader.need(8, f'points[{i}].time_from_start')
        times.append(unpack(data, _HEAD + pos))
        pos += 8
        counts.append(row)
        starts.append(at)
    reader.pos = pos
    widths = (
        tuple(col[0] if col.count(col[0]) == n else None for col in zip(*counts))
        if n
        else (0, 0, 0, 0)
    )
    shape = (n, 4)
    times = np.array(times, dtype=np.int64).reshape(n, 2)
    return (
        np.array(counts, dtype=np.int64).reshape(shape),
        np.array(starts, dtype=np.int64).reshape(shape),
        times[:, 0],
        times[:, 1],
        widths,
    )


# The last message's frame_id and joint names, with their bytes: a stream repeats them byte for
# byte, and decoding its five strings is a third of a setpoint's parse. Equal bytes parse equal.
_last_strings = (b'', '', ())


def parse_joint_trajectory(data, max_points=None):
    """Parse serialized ``trajectory_msgs/JointTrajectory`` bytes.

    Parameters
    ----------
    data : bytes
        What ``rclpy.serialization.serialize_message`` returns, or a ``raw=True`` subscription
        delivers. Bytes after the message are ignored (as the deserializer does).
    max_points : int, optional
        Raise :class:`TooManyPointsError` as soon as the point count is read and exceeds it, so a
        huge message is refused without walking its points.

    Returns
    -------
    JointTrajectoryCdr

    Raises
    ------
    CdrError
        Truncated bytes, a wrong encapsulation header, counts larger than the bytes, strings
        that are not NUL-terminated UTF-8.
    TooManyPointsError
        More than ``max_points`` points (a :class:`CdrError` is raised first if the bytes
        before the points are malformed).
    """
    data = bytes(data)
    if len(data) < _HEAD or data[:2] != ENCAPSULATION[:2]:
        raise CdrError(f'CDR: not a little-endian CDR message (header {data[:4].hex()!r})')
    r = _Reader(data)
    r.need(8, 'header.stamp')
    sec, nsec = _STAMP.unpack_from(data, _HEAD)
    r.pos = 8
    global _last_strings
    known, known_frame, known_names = _last_strings
    if known and data[_HEAD + 8 : _HEAD + 8 + len(known)] == known:
        frame_id, names = known_frame, list(known_names)
        r.pos = 8 + len(known)
    else:
        frame_id = r.string('header.frame_id')
        n_names = r.u32('joint_names')
        r.need(4 * n_names, 'joint_names')  # each name takes at least its length word
        names = [r.string(f'joint_names[{i}]') for i in range(n_names)]
        _last_strings = (data[_HEAD + 8 : _HEAD + r.pos], frame_id, tuple(names))
    n = r.u32('points')
    if max_points is not None and n > max_points:
        raise TooManyPointsError(n, (sec, nsec, frame_id))
    r.need(24 * n, 'points')  # each point takes at least four counts and its time
    if n <= _WALK_BELOW:
        return JointTrajectoryCdr(sec, nsec, frame_id, names, *_walk_points(r, n), data)
    first = r.pos
    probe = _Reader(data)
    probe.pos = first
    try:
        counts0 = [_probe_count(probe) for _ in FIELDS]
    except CdrError:
        counts0 = None  # the walk below says where the bytes end
    layout = None if counts0 is None else _uniform_points(data, first, n, counts0)
    if layout is None:
        layout = _walk_points(r, n)
    return JointTrajectoryCdr(sec, nsec, frame_id, names, *layout, data)


def _probe_count(reader):
    """Read one count of the first point and skip its values (bounds-checked)."""
    c = reader.u32('points[0]')
    if c:
        reader.align(8)
    reader.need(8 * c, 'points[0]')
    reader.pos += 8 * c
    return c


class TooManyPointsError(CdrError):
    """More points than the caller's ``max_points``.

    ``count`` is the message's point count, ``header`` its ``(stamp_sec, stamp_nanosec,
    frame_id)`` (well-formed: everything before the points was read).
    """

    def __init__(self, count, header):
        super().__init__(f'{count} points')
        self.count = count
        self.header = header


# --------------------------------------------------------------------------------- building
def string_bytes(text):
    """A CDR string: its uint32 length (counting the NUL), the UTF-8 bytes, the NUL."""
    raw = text.encode('utf-8') + b'\x00'
    return _U32.pack(len(raw)) + raw


def build_joint_trajectory(
    stamp_sec,
    stamp_nanosec,
    frame_id,
    joint_names,
    tfs_sec,
    tfs_nanosec,
    positions,
    velocities,
    accelerations,
    effort,
):
    """Serialized ``trajectory_msgs/JointTrajectory`` bytes, every point with the same widths.

    Parameters
    ----------
    stamp_sec, stamp_nanosec : int
        ``header.stamp``.
    frame_id : str
    joint_names : sequence of str
    tfs_sec, tfs_nanosec : array-like (n,)
        ``time_from_start`` of each point.
    positions, velocities, accelerations, effort : array-like (n, m_k)
        One row per point; a field may have width 0 (empty in every point).

    Returns
    -------
    bytes
        What ``publisher.publish(bytes)`` sends as is. Padding bytes are zero
        (``serialize_message`` leaves them uninitialised); the values are bit for bit.
    """
    head = bytearray(ENCAPSULATION)
    head += _STAMP.pack(int(stamp_sec), int(stamp_nanosec))
    head += string_bytes(frame_id)
    head += b'\x00' * (-(len(head) - _HEAD) % 4)
    head += _U32.pack(len(joint_names))
    for name in joint_names:
        head += b'\x00' * (-(len(head) - _HEAD) % 4)
        head += string_bytes(name)
    head += b'\x00' * (-(len(head) - _HEAD) % 4)
    tfs_sec = np.asarray(tfs_sec, dtype=np.int64)
    n = len(tfs_sec)
    head += _U32.pack(n)
    if n == 0:
        return bytes(head)
    fields = []
    for values in (positions, velocities, accelerations, effort):
        v = np.asarray(values, dtype=float)
        fields.append(v.reshape(n, -1) if v.size else np.empty((n, 0)))
    counts = [f.shape[1] for f in fields]
    first = len(head) - _HEAD
    runs, end = _runs(first, n, counts)
    # The payload start 8-byte aligned in memory, so that the float64 views are aligned
    # (unaligned strided copies are ~3x slower).
    raw = np.zeros(_HEAD + end + 8, dtype=np.uint8)
    skip = (-(raw.ctypes.data + _HEAD)) % 8
    buf = raw[skip : skip + _HEAD + end]
    buf[: len(head)] = np.frombuffer(bytes(head), dtype=np.uint8)
    for rows, start, stride, layout in runs:
        count_offs, data_offs, time_off, _ = layout
        m = len(range(n)[rows])
        for k, f in enumerate(fields):
            _view(buf, '<u4', start + count_offs[k], m, stride, 1)[:, 0] = counts[k]
            if counts[k]:
                _view(buf, '<f8', start + data_offs[k], m, stride, counts[k])[...] = f[rows]
        times = _view(buf, '<u4', start + time_off, m, stride, 2)
        times[:, 0] = tfs_sec[rows].astype(np.int32).view(np.uint32)
        times[:, 1] = np.asarray(tfs_nanosec, dtype=np.int64)[rows].astype(np.uint32)
    return buf.tobytes()


def with_stamp(data, stamp_sec, stamp_nanosec):
    """Serialized message bytes (any message starting with a ``std_msgs/Header``) restamped."""
    return data[:_HEAD] + _STAMP.pack(int(stamp_sec), int(stamp_nanosec)) + data[_HEAD + 8 :]


def _runs(first, n, counts):
    """Points as at most two arithmetic runs, and the payload offset after the last point.

    Returns ``([(rows, start, stride, layout), ...], end)``: the points ``rows`` (a slice)
    start at ``start + j * stride``, ``j = 0, 1, ...``. A point's layout depends on its start
    modulo 8 (the phase); the phase of the next point follows, so the phases are constant,
    alternating, or constant after the first point.
    """
    layouts = {s: _point_layout(s, counts) for s in (0, 4)}
    s0 = first % 8
    size0 = layouts[s0][3]
    s1 = (s0 + size0) % 8
    if s1 == s0:
        return [(slice(0, n), first, size0, layouts[s0])], first + n * size0
    size1 = layouts[s1][3]
    if (s1 + size1) % 8 == s0:
        pair = size0 + size1
        runs = [(slice(0, n, 2), first, pair, layouts[s0])]
        if n > 1:
            runs.append((slice(1, n, 2), first + size0, pair, layouts[s1]))
        return runs, first + (n // 2) * pair + (n % 2) * size0
    runs = [(slice(0, 1), first, size0, layouts[s0])]
    if n > 1:
        runs.append((slice(1, n), first + size0, size1, layouts[s1]))
    return runs, first + size0 + (n - 1) * size1


def _view(buf, dtype, offset, count, stride, width):
    """``count`` rows of ``width`` values at payload ``offset``, rows ``stride`` bytes apart."""
    dtype = np.dtype(dtype)
    return np.ndarray(
        (count, width),
        dtype=dtype,
        buffer=buf,
        offset=_HEAD + offset,
        strides=(stride, dtype.itemsize),
    )


_HEAD = len(ENCAPSULATION)  # payload offsets count from the end of the encapsulation header
_U32 = struct.Struct('<I')


class MessageWriter:
    """Serialized bytes of a message whose layout is fixed once its strings are: many at once.

    The message is a ``std_msgs/Header`` followed by ``parts``, each ``('strings', names)``
    (a ``string[]``), ``('doubles', name, n)`` (a ``float64[]`` of ``n`` values) or
    ``('fixed', name, n)`` (``n`` float64 fields in a row, e.g. a Pose). The template (frame_id,
    strings, counts) is built once with one ``struct`` format for the whole message;
    :meth:`pack_rows` packs each message with one call and returns one ``bytes`` per message,
    what ``publisher.publish`` sends as is.
    """

    def __init__(self, frame_id, parts):
        buf = bytearray(ENCAPSULATION) + bytes(8) + string_bytes(frame_id)

        def align(n):
            buf.extend(bytes(-(len(buf) - _HEAD) % n))

        offsets = {}
        for part in parts:
            if part[0] == 'strings':
                align(4)
                buf += _U32.pack(len(part[1]))
                for text in part[1]:
                    align(4)
                    buf += string_bytes(text)
            elif part[0] == 'doubles':
                _, name, n = part
                align(4)
                buf += _U32.pack(n)
                if n:
                    align(8)
                offsets[name] = (len(buf), n)
                buf += bytes(8 * n)
            elif part[0] == 'fixed':
                _, name, n = part
                align(8)
                offsets[name] = (len(buf), n)
                buf += bytes(8 * n)
            else:
                raise ValueError(f'unknown message part {part[0]!r}')
        self.frame_id = frame_id
        self.size = len(buf)
        # One struct for the whole message: the template's bytes between the stamp and the
        # values as 's' items, so a message is one pack(chunk, sec, nanosec, chunk, values...).
        cuts = sorted((o, n, name) for name, (o, n) in offsets.items() if n)
        fmt, self._chunks, self._names = ['<4siI'], [bytes(buf[:_HEAD])], []
        pos = _HEAD + 8
        for offset, n, name in cuts:
            fmt.append(f'{offset - pos}s{n}d')
            self._chunks.append(bytes(buf[pos:offset]))
            self._names.append(name)
            pos = offset + 8 * n
        fmt.append(f'{len(buf) - pos}s')
        self._tail = bytes(buf[pos:])
        self._pack = struct.Struct(''.join(fmt)).pack

    @property
    def names(self):
        """The value parts in the order :meth:`pack_rows` takes their columns."""
        return tuple(self._names)

    def pack_rows(self, sec, nanosec, columns):
        """One message per row, as a list of bytes.

        ``sec``, ``nanosec``: the m stamps, lists of ints; ``columns``: per part of
        :attr:`names`, its m rows (lists of n floats).
        """
        head, chunks, tail, pack = self._chunks[0], self._chunks[1:], self._tail, self._pack
        out = []
        for i in range(len(sec)):
            args = [head, sec[i], nanosec[i]]
            for chunk, column in zip(chunks, columns):
                args.append(chunk)
                args += column[i]
            args.append(tail)
            out.append(pack(*args))
        return out
