"""The setpoint reader and the message writer of io/cdr.py against rclpy (the oracle).

``read_setpoints``: on randomized one-point messages that ``serialize_message`` wrote (widths
0..6 per field, any frame_id and names, NaN payloads, negative stamps) every value equals
``parse_joint_trajectory``'s bit for bit; messages of any other layout (frame_id, names, a count,
truncated, longer, another point count) are not read; padding and the bytes rclpy appends after
the message do not matter. Every single-bit flip of a message is read only if the parse of the
flipped bytes agrees, and always when it hit a value, padding or trailing byte.
``MessageWriter``: its bytes deserialize (``deserialize_message``) to exactly the values given,
for JointState, PoseStamped and EffortComponents, one row or fifty, odd-length text.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_fixtures import requires_ros
from test_cdr import FLOATS, INT32, TEXT, UINT32, padding_mask

from pt1300_dynamics.io import cdr

pytestmark = requires_ros

NODE_NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
READ_SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def _bits(values):
    return np.asarray(values, dtype=float).tobytes()


@st.composite
def layouts(draw):
    """(frame_id, joint names, the four widths) of a setpoint stream."""
    names = draw(st.one_of(st.permutations(NODE_NAMES), st.lists(TEXT, max_size=5)))
    return draw(TEXT), list(names), draw(st.lists(st.integers(0, 6), min_size=4, max_size=4))


def _message(layout, draw_values, points=1):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    frame_id, names, widths = layout
    msg = JointTrajectory(joint_names=names)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw_values(INT32), draw_values(UINT32)
    for _ in range(points):
        p = JointTrajectoryPoint()
        for name, width in zip(cdr.FIELDS, widths):
            setattr(p, name, draw_values(st.lists(FLOATS, min_size=width, max_size=width)))
        p.time_from_start.sec = draw_values(INT32)
        p.time_from_start.nanosec = draw_values(UINT32)
        msg.points.append(p)
    return msg


def _other_layouts(layout):
    """Layouts that differ from ``layout`` in exactly one thing each."""
    frame_id, names, widths = layout
    out = [
        (frame_id + 'x', names, widths),
        (_last_changed(frame_id), names, widths),
        (frame_id, names + ['joint_5'], widths),
        (frame_id, names[:-1], widths),
    ]
    if names:
        out.append((frame_id, [_last_changed(names[0])] + names[1:], widths))
    if len(set(names)) > 1:
        out.append((frame_id, names[1:] + names[:1], widths))
    for k in range(4):
        for step in (-1, 1):
            if widths[k] + step >= 0:
                out.append((frame_id, names, widths[:k] + [widths[k] + step] + widths[k + 1 :]))
    return [lay for lay in out if lay != layout]


def _last_changed(text):
    """``text`` with its last character replaced (the same length when it is ASCII)."""
    return text[:-1] + ('y' if text[-1:] == 'x' else 'x')


def _assert_read_equals_parse(got, i, parsed):
    row = got.numbers[i]
    assert row[0] == parsed.stamp_sec and row[1] == parsed.stamp_nanosec
    assert row[-2] == parsed.tfs_sec[0] and row[-1] == parsed.tfs_nanosec[0]
    assert len(row) == 4 + sum(got.widths)
    col = 2
    for k, width in enumerate(got.widths):
        assert width == parsed.widths[k], cdr.FIELDS[k]
        if width:
            assert _bits(row[col : col + width]) == _bits(parsed.field(k)[0]), cdr.FIELDS[k]
        col += width


def _value_mask(data):
    """True at the bytes of ``data`` that hold a value: the stamp, the arrays, the time."""
    parsed = cdr.parse_joint_trajectory(data)
    _, size = padding_mask(data)
    mask = np.zeros(len(data), dtype=bool)
    mask[4:12] = True
    for start, count in zip(parsed.starts[0].tolist(), parsed.counts[0].tolist()):
        mask[4 + start : 4 + start + 8 * count] = True
    mask[size - 8 : size] = True
    return mask


@READ_SETTINGS
@given(layouts(), st.integers(1, 6), st.data())
def test_read_setpoints_equals_parse_bit_for_bit_and_reads_no_other_layout(layout, m, data):
    from rclpy.serialization import serialize_message

    same = [serialize_message(_message(layout, data.draw)) for _ in range(m)]
    first = cdr.parse_joint_trajectory(same[0])
    lay = cdr.setpoint_layout(first)
    assert (lay.frame_id, list(lay.joint_names), list(lay.widths)) == layout
    others = [serialize_message(_message(o, data.draw)) for o in _other_layouts(layout)]
    others += [serialize_message(_message(layout, data.draw, points=n)) for n in (0, 2)]
    others += [same[0][:-1], same[0][: lay.size - 8], same[0] + bytes(8), same[0] + b'\x00']
    # the stream with the others between its messages, every message twice
    messages = (
        [x for pair in zip(same, others) for x in pair] + same[len(others) :] + others[len(same) :]
    )
    messages = messages + messages
    got = cdr.read_setpoints(lay, messages)
    want = [i for i, x in enumerate(messages) if any(x is s for s in same)]
    assert got.rows == want
    for i, row in enumerate(got.rows):
        _assert_read_equals_parse(got, i, cdr.parse_joint_trajectory(messages[row]))
    assert all(type(row[k]) is int for row in got.numbers for k in (0, 1, -2, -1))
    assert cdr.read_setpoints(lay, others) is None
    # padding and what rclpy wrote after the message: any bytes
    pad, size = padding_mask(same[0])
    noisy = np.frombuffer(same[0], np.uint8).copy()
    noisy[:size][pad] ^= 0xFF
    noisy[size:] ^= 0x5A
    again = cdr.read_setpoints(lay, [noisy.tobytes()])
    assert again is not None and again.rows == [0]
    _assert_read_equals_parse(again, 0, first)


def test_every_bit_flip_is_read_only_as_its_parse_says():
    """Exhaustive: each bit of a message flipped in turn (header, text, counts, values, pad)."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=['joint_2', 'joint_1', 'joint_4', 'joint_3'])
    msg.header.frame_id = 'odd'  # 4 bytes with the NUL: the names start unpadded
    msg.header.stamp.sec, msg.header.stamp.nanosec = 17, 999
    msg.points = [
        JointTrajectoryPoint(
            positions=[0.1, 1.2, -0.5, 3.0], accelerations=[-0.0, 1e-310, 2.5, -7.0]
        )
    ]
    msg.points[0].time_from_start.nanosec = 1_000_000
    data = serialize_message(msg)
    base = cdr.parse_joint_trajectory(data)
    lay = cdr.setpoint_layout(base)
    pad, size = padding_mask(data)
    free = np.ones(len(data), dtype=bool)  # padding, and the bytes after the message
    free[:size] = pad
    free[2:4] = True  # the encapsulation options: the parse ignores them too
    values = _value_mask(data)
    assert free.any() and values.any()
    read = 0
    for i in range(len(data)):
        for bit in range(8):
            flipped = bytearray(data)
            flipped[i] ^= 1 << bit
            flipped = bytes(flipped)
            got = cdr.read_setpoints(lay, [flipped])
            if free[i] or values[i]:
                assert got is not None, (i, bit)
            if got is None:
                continue
            read += 1
            try:
                parsed = cdr.parse_joint_trajectory(flipped)
            except cdr.CdrError as exc:
                pytest.fail(f'byte {i} bit {bit}: read as a setpoint, but the parse says {exc}')
            assert (parsed.frame_id, parsed.joint_names, parsed.counts.tolist()) == (
                base.frame_id,
                base.joint_names,
                base.counts.tolist(),
            ), (i, bit)
            _assert_read_equals_parse(got, 0, parsed)
    assert read == 8 * int((free | values).sum())


def test_read_setpoints_none_when_nothing_matches():
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(
        joint_names=NODE_NAMES, points=[JointTrajectoryPoint(positions=[0.0, 1.0, -1.0, 0.0])]
    )
    lay = cdr.setpoint_layout(cdr.parse_joint_trajectory(serialize_message(msg)))
    assert cdr.read_setpoints(lay, []) is None
    assert cdr.read_setpoints(lay, [b'', b'\x00\x01\x00\x00', bytes(lay.size)]) is None
    with pytest.raises(ValueError, match='one-point'):
        msg.points = msg.points * 2
        cdr.setpoint_layout(cdr.parse_joint_trajectory(serialize_message(msg)))


# ------------------------------------------------------------------------------ writer
@pytest.fixture(scope='module')
def effort_components(request):
    """The generated EffortComponents type: installed, else built (the ros_workspace fixture)."""
    try:
        from pt1300_dynamics.msg import EffortComponents
    except ImportError:
        request.getfixturevalue('ros_workspace')
        from pt1300_dynamics.msg import EffortComponents
    return EffortComponents


SPECIAL = np.concatenate(
    [
        [np.nan, -np.inf, np.inf, -0.0, 5e-324, -1e308],
        np.frombuffer(b'\x01\x00\x00\x00\x00\x00\xf8\x7f\x01\x00\x00\x00\x00\x00\xf0\xff', '<f8'),
    ]
)
FRAME_IDS = ['', 'a', 'ab', 'abc', 'base_link', 'odd_frame', '\u00fcber', 'x' * 13]
NAME_SETS = [['j'], ['jo', 'joi', 'j', 'join'], ['\u00e4', 'bb', 'ccc'], []]


def _rows(rng, m, n):
    values = rng.normal(0.0, 10.0, (m, n))
    if values.size:  # special values at random places, NaN payloads included
        values.flat[rng.choice(values.size, min(values.size, 5), replace=False)] = rng.choice(
            SPECIAL, min(values.size, 5)
        )
    return values


def _write(writer, sec, nanosec, **values):
    """``writer.pack_rows`` from arrays: stamps (m,), every named part (m, n)."""
    m = len(sec)
    return writer.pack_rows(
        np.asarray(sec).tolist(),
        np.asarray(nanosec).tolist(),
        [np.asarray(values[name], dtype=float).reshape(m, -1).tolist() for name in writer.names],
    )


def _stamps(rng, m):
    sec = rng.integers(-(2**31), 2**31, m)
    sec[0] = -1
    nanosec = rng.integers(0, 2**32, m)
    nanosec[-1] = 2**32 - 1
    return sec, nanosec


def _check_header(msg, sec, nanosec, frame_id):
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nanosec)
    assert msg.header.frame_id == frame_id


@pytest.mark.parametrize('m', [1, 50])
@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_writer_joint_state_and_effort_components_deserialize_to_the_values(
    m, frame_id, effort_components
):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    rng = np.random.default_rng([m, len(frame_id)])
    for names in NAME_SETS:
        n = len(names)
        sec, nanosec = _stamps(rng, m)
        kinds = (
            (JointState, ('name', 'position', 'velocity', 'effort'), (n, 0, n)),
            (JointState, ('name', 'position', 'velocity', 'effort'), (n, n, n)),
            (effort_components, ('name', 'total', 'inertial', 'coriolis', 'gravity'), (n, n, n, n)),
        )
        for msg_type, (strings, *fields), widths in kinds:
            writer = cdr.MessageWriter(
                frame_id, [('strings', names)] + [('doubles', f, w) for f, w in zip(fields, widths)]
            )
            values = {f: _rows(rng, m, w) for f, w in zip(fields, widths) if w}
            out = _write(writer, sec, nanosec, **values)
            assert len(out) == m and all(isinstance(b, bytes) for b in out)
            for i, data in enumerate(out):
                msg = deserialize_message(data, msg_type)
                _check_header(msg, int(sec[i]), int(nanosec[i]), frame_id)
                assert list(getattr(msg, strings)) == names
                for f, w in zip(fields, widths):
                    got = np.asarray(getattr(msg, f), dtype=float)
                    assert got.shape == (w,), (msg_type, f)
                    if w:
                        assert _bits(got) == _bits(values[f][i]), (msg_type, f, i)


@pytest.mark.parametrize('m', [1, 50])
def test_writer_pose_stamped_deserializes_to_the_values(m):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(m)
    for frame_id in FRAME_IDS:
        sec, nanosec = _stamps(rng, m)
        pose = _rows(rng, m, 7)
        out = _write(cdr.MessageWriter(frame_id, [('fixed', 'pose', 7)]), sec, nanosec, pose=pose)
        assert len(out) == m
        for i, data in enumerate(out):
            msg = deserialize_message(data, PoseStamped)
            _check_header(msg, int(sec[i]), int(nanosec[i]), frame_id)
            p, o = msg.pose.position, msg.pose.orientation
            assert _bits([p.x, p.y, p.z, o.x, o.y, o.z, o.w]) == _bits(pose[i]), (frame_id, i)


def test_writer_refuses_an_unknown_part():
    with pytest.raises(ValueError, match='unknown message part'):
        cdr.MessageWriter('f', [('ints', 'x', 3)])
