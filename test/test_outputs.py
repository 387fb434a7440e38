"""Messages as bytes (io/cdr.MessageWriter) against rclpy's deserializer, and the node's answers.

``MessageWriter`` (the simulated cell's ``/joint_states``): its bytes deserialize
(``deserialize_message``) to exactly the values given, for JointState, PoseStamped and
EffortComponents, one row or fifty, odd-length text, NaN payloads and extreme stamps.
``NodeOutputs.state_messages``: the three messages of a server answer (``sensor_msgs/JointState``,
``EffortComponents`` with all six parts, ``PoseStamped`` of ``tool0``), as the bytes the node
publishes, deserialize to the answer's values, the pose's orientation as TF has it from the URDF
(``Rz(yaw) Ry(pi)``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ros_fixtures import requires_ros

from pt1300_dynamics.io import cdr

pytestmark = requires_ros

SPECIAL = np.concatenate(
    [
        [np.nan, -np.inf, np.inf, -0.0, 5e-324, -1e308],
        np.frombuffer(b'\x01\x00\x00\x00\x00\x00\xf8\x7f\x01\x00\x00\x00\x00\x00\xf0\xff', '<f8'),
    ]
)
FRAME_IDS = ['', 'a', 'ab', 'abc', 'base_link', 'odd_frame', '\u00fcber', 'x' * 13]
NAME_SETS = [['j'], ['jo', 'joi', 'j', 'join'], ['\u00e4', 'bb', 'ccc'], []]
EFFORT_PARTS = ('total', 'inertial', 'coriolis', 'gravity', 'rotor_inertia', 'friction')


@pytest.fixture(scope='module')
def outputs(ros_workspace):
    """ros/outputs.py, importable once the generated EffortComponents is (the workspace)."""
    from pt1300_dynamics.ros import outputs

    return outputs


@pytest.fixture(scope='module')
def effort_components(outputs):
    from pt1300_dynamics.msg import EffortComponents

    return EffortComponents


def _bits(values):
    return np.asarray(values, dtype=float).tobytes()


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
    m, frame_id, outputs, effort_components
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
            (effort_components, ('name', *EFFORT_PARTS), (n,) * 6),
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
def test_writer_pose_stamped_deserializes_to_the_values(m, outputs):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(m)
    for frame_id in FRAME_IDS:
        sec, nanosec = _stamps(rng, m)
        pose = _rows(rng, m, 7)
        writer = cdr.MessageWriter(frame_id, [('fixed', 'pose', 7)])
        out = _write(writer, sec, nanosec, pose=pose)
        assert len(out) == m
        for i, data in enumerate(out):
            msg = deserialize_message(data, PoseStamped)
            _check_header(msg, int(sec[i]), int(nanosec[i]), frame_id)
            p, o = msg.pose.position, msg.pose.orientation
            assert _bits([p.x, p.y, p.z, o.x, o.y, o.z, o.w]) == _bits(pose[i]), (frame_id, i)


def test_writer_refuses_an_unknown_part(outputs):
    with pytest.raises(ValueError, match='unknown message part'):
        cdr.MessageWriter('f', [('ints', 'x', 3)])


def _rotation(quat):
    """The rotation matrix of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.parametrize('m', [1, 7])
def test_state_answers_carry_the_state_all_six_torque_parts_and_tool0(
    m, outputs, effort_components
):
    import pt1300_dynamics as pt
    from pt1300_dynamics.control.server import StateAnswer
    from pt1300_dynamics.core.drive import joint_torque_rows

    robot = pt.load_robot().with_payload(mass=300.0)
    names = list(robot.joint_names)
    rng = np.random.default_rng(m)
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q + rng.normal(0.0, 0.3, (m, 4))
    qd, qdd = rng.normal(0.0, 0.5, (m, 4)), rng.normal(0.0, 2.0, (m, 4))
    torques = joint_torque_rows(robot, q.tolist(), qd.tolist(), qdd.tolist())
    x = pt.forward_kinematics(robot, q)
    sec, nanosec = _stamps(rng, m)
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    out = object.__new__(outputs.NodeOutputs)  # only what the message builder reads
    out._names, out.pose_frame_id, out._writers = names, 'cell', {}
    stamps = (sec * 1_000_000_000 + nanosec).tolist()
    answer = StateAnswer(stamps, 'ctrl', q.tolist(), qd.tolist(), torques)
    states, splits, poses = out.state_messages(sec.tolist(), nanosec.tolist(), answer, x.tolist())
    assert len(states) == len(splits) == len(poses) == m
    for i in range(m):
        state = deserialize_message(states[i], JointState)
        split = deserialize_message(splits[i], effort_components)
        pose = deserialize_message(poses[i], PoseStamped)
        for msg, frame in ((state, 'ctrl'), (split, 'ctrl'), (pose, 'cell')):
            _check_header(msg, int(sec[i]), int(nanosec[i]), frame)
        assert list(state.name) == names == list(split.name)
        assert _bits(state.position) == _bits(q[i]) and _bits(state.velocity) == _bits(qd[i])
        assert _bits(state.effort) == _bits(torques.total[i])
        for part in EFFORT_PARTS:
            assert _bits(getattr(split, part)) == _bits(getattr(torques, part)[i]), part
        total = sum(np.asarray(getattr(split, p)) for p in EFFORT_PARTS[1:])
        np.testing.assert_allclose(split.total, total, rtol=0, atol=1e-9)  # the parts add up
        assert np.any(np.abs(split.rotor_inertia) > 0) and np.any(np.abs(split.friction) > 0)
        p, o = pose.pose.position, pose.pose.orientation
        assert _bits([p.x, p.y, p.z]) == _bits(x[i, :3])
        # tool0 as TF has it: Rz(yaw) Ry(pi), its z axis straight down
        yaw = x[i, 3]
        rz = np.array(
            [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        )
        ry_pi = np.diag([-1.0, 1.0, -1.0])
        np.testing.assert_allclose(_rotation([o.x, o.y, o.z, o.w]), rz @ ry_pi, atol=1e-12)
        assert math.isclose(math.hypot(o.x, o.y), 1.0, abs_tol=1e-12) and o.z == o.w == 0.0
