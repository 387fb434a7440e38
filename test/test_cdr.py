"""The numpy CDR codec of JointTrajectory against rclpy's serializer (the oracle).

Parser: on randomized messages (lengths incl. 0, mixed per-point array lengths, names, stamps,
NaN/inf, non-ASCII text) every field equals ``deserialize_message``'s, bit for bit.
Builder: its bytes deserialize to the identical message, and equal ``serialize_message``'s at
every byte that is not alignment padding (rclpy leaves padding uninitialised and appends bytes
after the message end, so those cannot be compared; ours are zero).
Garbage: truncations, bit flips and random bytes raise CdrError or parse; never anything else.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_fixtures import requires_ros

from pt1300_dynamics.io import cdr

pytestmark = requires_ros

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
TEXT = st.text(
    st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=12
)
INT32 = st.integers(-(2**31), 2**31 - 1)
UINT32 = st.integers(0, 2**32 - 1)
CDR_SETTINGS = settings(
    max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@st.composite
def trajectories(draw, uniform=None):
    """A JointTrajectory message: uniform per-point lengths or mixed, 0..40 points."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw(INT32), draw(UINT32)
    msg.header.frame_id = draw(TEXT)
    msg.joint_names = draw(st.lists(TEXT, max_size=6))
    n = draw(st.integers(0, 40))
    same = draw(st.booleans()) if uniform is None else uniform
    widths = draw(st.lists(st.integers(0, 6), min_size=4, max_size=4))
    points = []
    for _ in range(n):
        p = JointTrajectoryPoint()
        w = widths if same else draw(st.lists(st.integers(0, 6), min_size=4, max_size=4))
        for name, width in zip(cdr.FIELDS, w):
            setattr(p, name, draw(st.lists(FLOATS, min_size=width, max_size=width)))
        p.time_from_start.sec, p.time_from_start.nanosec = draw(INT32), draw(UINT32)
        points.append(p)
    msg.points = points
    return msg


def _same_floats(a, b):
    """Bit-for-bit equality (NaN payloads included; NaN != NaN under ==)."""
    return np.asarray(a, dtype=float).tobytes() == np.asarray(b, dtype=float).tobytes()


def assert_parsed_equal(parsed, msg):
    assert parsed.stamp_sec == msg.header.stamp.sec
    assert parsed.stamp_nanosec == msg.header.stamp.nanosec
    assert parsed.frame_id == msg.header.frame_id
    assert parsed.joint_names == list(msg.joint_names)
    assert len(parsed) == len(msg.points)
    for k, name in enumerate(cdr.FIELDS):
        values = parsed.field(k)
        got_widths = {len(getattr(p, name)) for p in msg.points}
        want_width = (
            0 if not msg.points else next(iter(got_widths)) if len(got_widths) == 1 else None
        )
        assert parsed.widths[k] == want_width, name
        for i, p in enumerate(msg.points):
            assert _same_floats(values[i], getattr(p, name)), (name, i)
    assert parsed.tfs_sec.tolist() == [p.time_from_start.sec for p in msg.points]
    assert parsed.tfs_nanosec.tolist() == [p.time_from_start.nanosec for p in msg.points]


def padding_mask(data):
    """True at every byte of ``data`` that alignment padding: found by walking the layout."""
    parsed = cdr.parse_joint_trajectory(data)
    used = np.zeros(len(data), dtype=bool)
    used[:4] = True

    def mark(offset, size):
        used[4 + offset : 4 + offset + size] = True

    mark(0, 8)
    pos = 8

    def string(pos):
        pos += -pos % 4
        (size,) = struct.unpack_from('<I', data, 4 + pos)
        mark(pos, 4 + size)
        return pos + 4 + size

    pos = string(pos)
    pos += -pos % 4
    mark(pos, 4)
    pos += 4
    for _ in parsed.joint_names:
        pos = string(pos)
    pos += -pos % 4
    mark(pos, 4)
    pos += 4
    for i in range(len(parsed)):
        for k in range(4):
            pos += -pos % 4
            mark(pos, 4)
            pos += 4
            c = int(parsed.counts[i, k])
            if c:
                pos += -pos % 8
                assert pos == parsed.starts[i, k]
                mark(pos, 8 * c)
                pos += 8 * c
        pos += -pos % 4
        mark(pos, 8)
        pos += 8
    return ~used[: 4 + pos], 4 + pos


@CDR_SETTINGS
@given(trajectories())
def test_parse_equals_deserialize_message(msg):
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    data = serialize_message(msg)
    assert_parsed_equal(
        cdr.parse_joint_trajectory(data), deserialize_message(data, JointTrajectory)
    )


@CDR_SETTINGS
@given(trajectories(uniform=True))
def test_build_equals_serialize_message_except_padding(msg):
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    ref = serialize_message(msg)
    n = len(msg.points)
    fields = [
        np.array([getattr(p, name) for p in msg.points], dtype=float).reshape(
            n, len(getattr(msg.points[0], name)) if n else 0
        )
        for name in cdr.FIELDS
    ]
    out = cdr.build_joint_trajectory(
        msg.header.stamp.sec,
        msg.header.stamp.nanosec,
        msg.header.frame_id,
        msg.joint_names,
        [p.time_from_start.sec for p in msg.points],
        [p.time_from_start.nanosec for p in msg.points],
        *fields,
    )
    pad, size = padding_mask(out)
    assert len(out) == size and len(ref) >= size
    ours, theirs = np.frombuffer(out, np.uint8), np.frombuffer(ref[:size], np.uint8)
    assert np.array_equal(ours[~pad], theirs[~pad])
    assert not ours[pad].any()
    assert_parsed_equal(cdr.parse_joint_trajectory(out), deserialize_message(out, JointTrajectory))


def test_uniform_and_walked_layouts_agree_on_a_long_message():
    """Above the walk threshold the layout is computed, not walked: both must agree."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    rng = np.random.default_rng(1)
    for widths in ([4, 4, 4, 0], [4, 0, 0, 0], [3, 1, 0, 5], [1, 2, 3, 4], [0, 0, 0, 0]):
        msg = JointTrajectory(joint_names=['a', 'bb', 'ccc'])
        pts = []
        for i in range(257):
            p = JointTrajectoryPoint()
            for name, w in zip(cdr.FIELDS, widths):
                setattr(p, name, rng.normal(size=w).tolist())
            p.time_from_start.sec, p.time_from_start.nanosec = i, 7 * i
            pts.append(p)
        msg.points = pts
        data = serialize_message(msg)
        fast = cdr.parse_joint_trajectory(data)
        walked = _walked(data)
        assert np.array_equal(fast.starts, walked.starts) and np.array_equal(
            fast.counts, walked.counts
        )
        assert fast.widths == walked.widths == tuple(widths)
        assert_parsed_equal(fast, msg)


def _walked(data):
    """Parse with the point-by-point walk forced."""
    old = cdr._WALK_BELOW
    cdr._WALK_BELOW = 10**9
    try:
        return cdr.parse_joint_trajectory(data)
    finally:
        cdr._WALK_BELOW = old


def test_mixed_lengths_after_uniform_start_fall_back_to_the_walk():
    """A message whose first points look uniform but a later one differs is walked."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=['a'])
    pts = [JointTrajectoryPoint(positions=[float(i)] * 4) for i in range(100)]
    pts[77].positions = [1.0, 2.0, 3.0]
    msg.points = pts
    parsed = cdr.parse_joint_trajectory(serialize_message(msg))
    assert parsed.widths[0] is None and parsed.counts[77, 0] == 3
    assert_parsed_equal(parsed, msg)


def test_the_strings_of_one_message_are_never_those_of_the_one_before():
    # the parse reuses the last message's frame_id and names when their bytes repeat
    one = np.zeros((1, 4))
    empty = np.empty((1, 0))

    def build(frame, names):
        return cdr.build_joint_trajectory(1, 2, frame, names, [0], [0], one, empty, empty, empty)

    a = build('base', ['j1', 'j2', 'j3', 'j4'])
    b = build('tool', ['j1', 'j2', 'j3', 'j5'])  # the same lengths, other bytes
    c = build('base', ['j1', 'j2', 'j3'])
    for data, frame, names in [(a, 'base', 4), (a, 'base', 4), (b, 'tool', 4), (c, 'base', 3)]:
        got = cdr.parse_joint_trajectory(data)
        want = ['j1', 'j2', 'j3', 'j5' if frame == 'tool' else 'j4'][:names]
        assert got.frame_id == frame and got.joint_names == want
        got.joint_names.append('x')  # the caller's list is its own
    assert cdr.parse_joint_trajectory(a).joint_names == ['j1', 'j2', 'j3', 'j4']


def _valid_bytes():
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=['joint_1', 'joint_2', 'joint_3', 'joint_4'])
    msg.header.frame_id = 'base_link'
    msg.points = [
        JointTrajectoryPoint(positions=[0.1 * i] * 4, velocities=[0.0] * 4) for i in range(20)
    ]
    return serialize_message(msg)


def test_every_truncation_is_refused_with_a_reason():
    data = _valid_bytes()
    _, size = padding_mask(data)
    for cut in range(size):
        with pytest.raises(cdr.CdrError, match='CDR: '):
            cdr.parse_joint_trajectory(data[:cut])


def test_too_many_points_refused_before_the_points_are_read():
    data = _valid_bytes()
    with pytest.raises(cdr.TooManyPointsError) as info:
        cdr.parse_joint_trajectory(data[:120], max_points=5)  # truncated points: not read
    assert info.value.count == 20
    assert info.value.header == (0, 0, 'base_link')


@pytest.mark.parametrize(
    'data, match',
    [
        (b'', 'not a little-endian'),
        (b'\x00\x00\x00\x00' + bytes(40), 'not a little-endian'),  # big-endian CDR
        (
            b'\x00\x01\x00\x00' + struct.pack('<iII', 0, 0, 5) + b'abcde' + bytes(12),
            'not NUL-terminated',
        ),
        (
            b'\x00\x01\x00\x00' + struct.pack('<iII', 0, 0, 3) + b'\xff\xfe\x00' + bytes(12),
            'not UTF-8',
        ),
        (
            b'\x00\x01\x00\x00'
            + struct.pack('<iII', 0, 0, 1)
            + b'\x00' * 4
            + struct.pack('<I', 2**31),
            'joint_names',
        ),  # huge name count, few bytes
        (b'\x00\x01\x00\x00' + struct.pack('<iIIIII', 0, 0, 1, 0, 0, 2**32 - 1), 'points'),
    ],
)
def test_malformed_bytes_name_the_fault(data, match):
    with pytest.raises(cdr.CdrError, match=match):
        cdr.parse_joint_trajectory(data)


@settings(max_examples=600, deadline=None)
@given(st.data())
def test_garbage_never_crashes_and_agrees_with_rclpy_when_rclpy_parses(data):
    """Random mutations of valid bytes: CdrError, or a parse equal to rclpy's when it has one."""
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory

    raw = bytearray(_valid_bytes())
    how = data.draw(st.sampled_from(['flip', 'cut', 'random', 'splice']))
    if how == 'flip':
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(4, len(raw) - 1))
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
    elif how == 'cut':
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    elif how == 'random':
        raw = bytearray(b'\x00\x01\x00\x00' + data.draw(st.binary(max_size=200)))
    else:
        i = data.draw(st.integers(4, len(raw)))
        raw[i : i + 4] = struct.pack('<I', data.draw(st.sampled_from([0, 1, 7, 2**16, 2**32 - 1])))
    raw = bytes(raw)
    try:
        parsed = cdr.parse_joint_trajectory(raw, max_points=10**5)
    except cdr.CdrError as exc:
        assert str(exc).strip()
        return
    try:
        ref = deserialize_message(raw, JointTrajectory)
    except Exception:  # noqa: BLE001 (rclpy raises various types; ours parsed, that is allowed)
        return
    assert_parsed_equal(parsed, ref)
