"""Fuzzing of dynamics_node's callbacks and services, in process (hypothesis).

The node object is built in this process (rclpy initialised, no executor) and its subscription
callbacks and service handlers are called directly with real message objects; what it publishes
is captured (:class:`ros_fixtures.InProcessNode`). Per run class at least 10^4 generated messages
or requests: a hypothesis example is a short stream of them (a controller sends streams, and the
node keeps state between messages: the setpoint differentiator, the playback).

Every message is checked against an oracle written here from the rules (JTC's refusals, then the
node's; not from the node's code): a message with faults must be refused whole, with the kind of
one of its faults and a reason, counted, nothing published; a message without must be answered
with the torque each joint must deliver as the core computes it (rigid body and drive train),
and every trajectory the node publishes must pass the JTC port's checks. Any exception fails the
test.

Values are drawn by hypothesis as discrete choices (how many points, which names, which fault)
plus a seed for numpy, so that 10^4 messages take seconds; derandomized, so CI is reproducible.
"""

import functools
import math
import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_fixtures import InProcessNode, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.control.jtc import trajectory_view, validate_trajectory
from pt1300_dynamics.control.rules import KINDS
from pt1300_dynamics.core.drive import joint_torques
from pt1300_dynamics.core.interpolation import fill_rates, rest_to_rest_spline, sample_quintic
from pt1300_dynamics.io import cdr

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
MAX_POINTS = 12
MAX_PLAN = 60
PAYLOAD = 300.0
PAYLOAD_MAX = 5000.0
START_LEAD = 0.1  # s, the parameter's default
CONTROLLER_PERIOD = 0.001  # s, the parameter's default; [effort]: the effort of t - period
PER_EXAMPLE = 10
EXAMPLES = 1000  # x PER_EXAMPLE = 10^4 messages per class
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
NASTY = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-320, 1e16)
NS = 1_000_000_000
FLOAT32_EPSILON = float(np.finfo(np.float32).eps)  # what JTC takes as "at rest"


@pytest.fixture(scope='module')
def fuzz(ros_workspace):
    # resample_period 0: the oracle below checks the answer at the input's own points (and the
    # two knots the rest-to-rest spline adds)
    node = InProcessNode(
        {
            'max_points': MAX_POINTS,
            'max_plan_samples': MAX_PLAN,
            'payload_mass': PAYLOAD,
            'frame_id': 'fuzz_base',
            'resample_period': 0.0,
        }
    )
    yield node
    node.close()


@pytest.fixture(scope='module')
def robot():
    return pt.load_robot(model='full').with_payload(mass=PAYLOAD)


def _q_home(robot):
    return pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q


def _close(got, want, what):
    want = np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(want)))) if want.size else 1.0
    np.testing.assert_allclose(
        np.asarray(got, dtype=float), want, rtol=0, atol=1e-9 * scale, err_msg=what
    )


def _rotation(quat):
    """The rotation matrix of a quaternion ``(x, y, z, w)`` (normalised here)."""
    x, y, z, w = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _tool0(yaw):
    """tool0 as TF has it from the URDF: Rz(yaw) Ry(pi) (z out of the flange, down)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([-1.0, 1.0, -1.0])


def _tool0_quaternion(yaw):
    return [-math.sin(0.5 * yaw), math.cos(0.5 * yaw), 0.0, 0.0]


def _check_tool0(orientation, yaw, what):
    o = orientation
    np.testing.assert_allclose(
        _rotation([o.x, o.y, o.z, o.w]), _tool0(yaw), atol=1e-9, err_msg=what
    )


def _rejection_checked(fuzz, before, kinds, what):
    """The message was refused: counted, with one of ``kinds`` and a reason, nothing published."""
    node = fuzz.node
    assert node.accounting.rejected == before['rejected'] + 1, f'{what}: not refused'
    assert fuzz.published() == before['published'], f'{what}: published although refused'
    kind, _, reason = node.accounting.last_rejection.partition(': ')
    assert kind in KINDS and reason.strip(), (
        f'{what}: no kind/reason: {node.accounting.last_rejection!r}'
    )
    if kinds is not None:
        assert kind in kinds, f'{what}: refused as {kind!r} ({reason}), expected one of {kinds}'


def _snapshot(fuzz):
    return {'rejected': fuzz.node.accounting.rejected, 'published': fuzz.published()}


def _passes_the_controller(fuzz, traj):
    """A published trajectory passes the JTC port with the node's controller, on publication."""
    view = trajectory_view(traj)
    now = fuzz.node.get_clock().now().nanoseconds
    refusal = validate_trajectory(view, fuzz.node.server.settings.controller, now)
    assert refusal is None, f'a JTC would refuse the answer: {refusal.kind}: {refusal}'


# ------------------------------------------------------------------------------ joint streams
@st.composite
def joint_message_specs(draw):
    """A description of one JointTrajectory message (built with a numpy seed)."""
    return {
        # Each fault is one choice among mostly valid ones, so that about half the messages
        # are valid and the other half carry one or more faults.
        'n': draw(st.sampled_from([1] * 12 + [2, 3, 5, MAX_POINTS] + [0, MAX_POINTS + 1])),
        'names': draw(
            st.sampled_from(
                ['ok'] * 10
                + ['shuffled'] * 8
                + ['duplicate', 'unknown', 'missing', 'extra', 'empty', 'unicode']
            )
        ),
        'values': draw(st.sampled_from(['home'] * 12 + ['limits', 'wide', 'nasty'])),
        'rates': draw(
            st.sampled_from(
                ['both'] * 8
                + ['none'] * 6
                + ['vel', 'acc'] * 2
                + ['some', 'wrong_len', 'nasty', 'huge']
            )
        ),
        'end': draw(st.sampled_from(['rest'] * 3 + ['moving'])),
        'lengths': draw(st.sampled_from(['ok'] * 20 + ['short', 'long', 'empty'])),
        'times': draw(
            st.sampled_from(['increasing'] * 16 + ['equal', 'decreasing', 'negative', 'huge'])
        ),
        # 'zero' (start on receipt) for trajectories only: a setpoint's zero stamp takes the
        # node's clock into the stream estimate (proved in test_server.py)
        'stamp': draw(
            st.sampled_from(
                ['past'] * 6 + ['stream'] * 6 + ['ahead'] * 4 + ['zero'] * 3 + ['negative', 'max']
            )
        ),
        'seed': draw(st.integers(0, 2**32 - 1)),
    }


def _names(kind, rng):
    names = list(NAMES)
    if kind == 'shuffled':
        rng.shuffle(names)
    elif kind == 'duplicate':
        names[rng.integers(1, 4)] = names[0]
    elif kind == 'unknown':
        names[rng.integers(0, 4)] = 'elbow'
    elif kind == 'missing':
        names = names[:3]
    elif kind == 'extra':
        names = names + ['joint_5']
    elif kind == 'empty':
        names = []
    elif kind == 'unicode':
        names[rng.integers(0, 4)] = 'joint_\u00e9\u2603'
    return names


def _values(kind, rng, n, width, q_home, lim):
    if kind == 'home':
        out = q_home + rng.normal(0.0, 0.05, (n, 4))
    elif kind == 'limits':
        out = lim.position_lower + rng.uniform(-0.1, 1.1, (n, 4)) * (
            lim.position_upper - lim.position_lower
        )
    elif kind == 'wide':
        out = rng.uniform(-1e3, 1e3, (n, 4))
    else:
        out = q_home + rng.normal(0.0, 0.05, (n, 4))
        if out.size:
            out.flat[rng.integers(0, out.size)] = NASTY[rng.integers(0, len(NASTY))]
    if width != 4:  # the message lists the names in its own order and count
        out = np.resize(out, (n, max(width, 0)))
    return out


def build_joint_message(spec, q_home, lim, clock):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    rng = np.random.default_rng(spec['seed'])
    msg = JointTrajectory()
    names = _names(spec['names'], rng)
    msg.joint_names = names
    n, width = spec['n'], len(names)
    node_order = [names.index(nm) if nm in names else 0 for nm in NAMES]
    q_node = _values(spec['values'], rng, n, 4, q_home, lim)
    q_msg = np.zeros((n, width))
    if width == 4 and sorted(names) == sorted(NAMES):
        q_msg[:, node_order] = q_node
    else:
        q_msg = _values(spec['values'], rng, n, width, q_home, lim)
    rates = {'velocities': None, 'accelerations': None}
    mode = spec['rates']
    for attr in rates:
        want = (
            mode in ('both', 'some', 'wrong_len', 'nasty', 'huge')
            or (mode == 'vel' and attr == 'velocities')
            or (mode == 'acc' and attr == 'accelerations')
        )
        if want:
            r = rng.uniform(-2.0, 2.0, (n, width))
            if mode == 'nasty' and r.size:
                r.flat[rng.integers(0, r.size)] = NASTY[rng.integers(0, 3)]
            if mode == 'huge' and r.size:
                r.flat[rng.integers(0, r.size)] = 1e200
            if attr == 'velocities' and spec['end'] == 'rest' and n > 1:
                r[-1] = 0.0  # a trajectory that ends at rest (a JTC refuses one that does not)
            rates[attr] = r
    dt = rng.uniform(1e-4, 0.05)
    t = np.arange(n) * dt + (0.0 if rng.random() < 0.7 else rng.uniform(0.0, 2.0))
    if spec['times'] == 'equal' and n > 1:
        t[rng.integers(1, n)] = t[0]
    elif spec['times'] == 'decreasing' and n > 1:
        t = t[::-1].copy()
    elif spec['times'] == 'negative':
        t = t - 1.0
    elif spec['times'] == 'huge':
        t = t + 2.0e9
    for i in range(n):
        p = JointTrajectoryPoint()
        row = q_msg[i]
        if spec['lengths'] == 'short' and i == n - 1:
            row = row[:-1]
        elif spec['lengths'] == 'long' and i == n - 1:
            row = np.append(row, 0.0)
        elif spec['lengths'] == 'empty' and i == 0:
            row = row[:0]
        p.positions = row.tolist()
        for attr, r in rates.items():
            if r is not None and not (mode == 'some' and attr == 'velocities' and i % 2):
                vals = r[i]
                if mode == 'wrong_len' and attr == 'velocities' and i == 0:
                    vals = vals[:2]
                setattr(p, attr, vals.tolist())
        ns = int(round(t[i] * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(ns, NS)
        msg.points.append(p)
    stamp = spec['stamp']
    if stamp == 'zero' and n == 1:
        stamp = 'stream'
    if stamp == 'past':
        clock[0] += 1000
        sec, nanosec = clock[0], int(rng.integers(0, NS))
    elif stamp == 'stream':
        clock[1] += 0.001
        sec, nanosec = divmod(int(round(clock[1] * 1e9)), NS)
    elif stamp == 'ahead':
        sec, nanosec = divmod(time.time_ns() + 1000 * NS + int(rng.integers(0, NS)), NS)
    elif stamp == 'zero':
        sec, nanosec = 0, 0
    elif stamp == 'negative':
        sec, nanosec = -int(rng.integers(1, 2**31)), 0
    else:
        sec, nanosec = 2**31 - 1, 999_999_999
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = 'f'
    return msg


def _field(pts, attr):
    return [list(getattr(p, attr)) for p in pts]


def expected_joint(msg, robot, now_ns):
    """The oracle: ``(faults, points)``.

    ``faults``: the kinds of every fault the message has (the node must refuse it with one of
    them); empty for a message to be answered, and then ``points`` are its points in the node's
    joint order (rates None where it has none).
    """
    from pt1300_dynamics.core.interpolation import JointPoints

    pts, names = msg.points, list(msg.joint_names)
    n, width = len(pts), len(names)
    faults = set()
    stamp = msg.header.stamp
    start = stamp.sec * NS + stamp.nanosec
    tfs = [p.time_from_start.sec * NS + p.time_from_start.nanosec for p in pts]
    if stamp.sec < 0:
        faults.add('time')  # rclcpp::Time cannot hold it
    if n == 0:
        faults.add('empty')
    if n > MAX_POINTS:
        faults.add('too_many_points')
    if sorted(names) != sorted(NAMES):  # partial, extra, unknown, duplicate or no names
        faults.add('joint_names')
    if any(b <= a for a, b in zip(tfs, tfs[1:])):
        faults.add('time')
    rows = {attr: _field(pts, attr) for attr in ('positions', 'velocities', 'accelerations')}
    if any(len(r) != width for r in rows['positions']):
        faults.add('array_length')
    for attr in ('velocities', 'accelerations'):
        lengths = {len(r) for r in rows[attr]}
        if lengths - {0, width} or len(lengths) > 1:  # wrong widths, or in some points only
            faults.add('array_length')
    if any(len(a) and not len(v) for a, v in zip(rows['accelerations'], rows['velocities'])):
        faults.add('array_length')  # accelerations without velocities
    if not all(math.isfinite(v) for r in rows.values() for row in r for v in row):
        faults.add('not_finite')
    if n > 1:  # what only the controller refuses, of a trajectory it is to execute
        last = np.asarray(rows['velocities'][-1], dtype=float)
        if np.any(np.abs(last) > FLOAT32_EPSILON):
            faults.add('not_at_rest')
        if start != 0 and start + tfs[-1] < now_ns:
            faults.add('stale_stamp')
    if faults:
        return faults, None
    order = [names.index(nm) for nm in NAMES]
    fields = {}
    for attr, values in rows.items():
        fields[attr] = np.array(values, dtype=float)[:, order] if len(values[0]) else None
    ok, _ = pt.check_joint_limits(robot, fields['positions'])
    if not np.all(ok):
        return {'limits'}, None
    t = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in pts])
    return set(), JointPoints(t, fields['positions'], fields['velocities'], fields['accelerations'])


def expected_trajectory(robot, points):
    """What a trajectory is answered with: ``(knots, effort)`` or None if a torque overflows.

    The knots: positions only, the rest-to-rest spline (two knots added); else the given
    rates, missing accelerations from the spline through the velocities. The effort of each
    point: the torque of the state one controller period earlier (``[effort]``), the last
    point's its own.
    """
    from pt1300_dynamics.core.interpolation import JointPoints

    t, q, qd, qdd = points
    if qd is None and qdd is None:
        knots = rest_to_rest_spline(t, q)
    else:
        knots = JointPoints(t, q, *fill_rates(t, q, qd, qdd))
    at = np.clip(knots.t - CONTROLLER_PERIOD, knots.t[0], knots.t[-1])
    at[-1] = knots.t[-1]
    with np.errstate(over='ignore', invalid='ignore'):
        own = joint_torques(robot, knots.q, knots.qd, knots.qdd).total
        effort = joint_torques(robot, *sample_quintic(*knots, at)).total
    if not (np.all(np.isfinite(own)) and np.all(np.isfinite(effort))):
        return None
    return knots, effort


def _check_joint_answer(fuzz, msg, points, answer, robot, mirror, before, now_ns):
    """An accepted message: the outputs equal the core's numbers."""
    node, box = fuzz.node, fuzz.outbox
    assert node.accounting.rejected == before['rejected'], (
        f'refused: {node.accounting.last_rejection}'
    )
    stamp = msg.header.stamp
    if len(points.t) == 1:
        q = points.q[0]
        t = (stamp.sec * NS + stamp.nanosec) * 1e-9 + points.t[0]  # the stamp's ns, in s
        if points.qd is None or points.qdd is None:
            qd_s, qdd_s = mirror.update(t, q)
        qd = points.qd[0] if points.qd is not None else qd_s
        qdd = points.qdd[0] if points.qdd is not None else qdd_s
        want = joint_torques(robot, q, qd, qdd)
        state, effort, pose = box['state'][-1], box['effort'][-1], box['pose'][-1]
        assert fuzz.published() == before['published'] + 3
        assert list(state.name) == NAMES and list(effort.name) == NAMES
        assert state.header.stamp == stamp and pose.header.stamp == stamp
        assert state.header.frame_id == 'f' and pose.header.frame_id == 'fuzz_base'
        _close(state.position, q, 'position')
        _close(state.velocity, qd, 'velocity')
        _close(state.effort, want.total, 'effort')
        for part in want._fields:
            _close(getattr(effort, part), getattr(want, part), part)
        x = pt.forward_kinematics(robot, q)
        p = pose.pose
        _close([p.position.x, p.position.y, p.position.z], x[:3], 'pose')
        _check_tool0(p.orientation, x[3], 'pose orientation')
        return
    mirror.reset()
    knots, effort = answer
    assert fuzz.published() == before['published'] + 1
    traj = box['trajectory'][-1]
    got = traj.header.stamp.sec * NS + traj.header.stamp.nanosec
    if stamp.sec == stamp.nanosec == 0:  # an explicit start: receipt + start_lead
        assert got >= now_ns + int(START_LEAD * NS), (got, now_ns)
    else:
        assert traj.header.stamp == stamp
    assert node.server.playback.start_ns == got
    assert list(traj.joint_names) == NAMES and len(traj.points) == len(knots.t)
    t = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points]
    _close(t, knots.t, 'trajectory times')
    _close([p.positions for p in traj.points], knots.q, 'trajectory positions')
    _close([p.velocities for p in traj.points], knots.qd, 'trajectory velocities')
    _close([p.effort for p in traj.points], effort, 'trajectory effort')
    _passes_the_controller(fuzz, traj)


@requires_ros
def test_fuzz_joint_trajectory_stream(fuzz, robot):
    from pt1300_dynamics.control.stream import StreamDifferentiator

    q_home, lim = _q_home(robot), robot.limits
    clock = [1_000_000, 5_000.0]
    mirror = StreamDifferentiator()
    counts = {'messages': 0, 'accepted': 0, 'refused': 0, 'trajectories': 0}
    node = fuzz.node

    @FUZZ
    @given(st.lists(joint_message_specs(), min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    def run(specs):
        node.server.stop_playback()
        node.server.stream.reset()
        mirror.reset()
        for spec in specs:
            msg = build_joint_message(spec, q_home, lim, clock)
            now_ns = time.time_ns()  # before receipt
            faults, points = expected_joint(msg, robot, now_ns)
            answer = None
            if not faults and len(points.t) > 1:
                answer = expected_trajectory(robot, points)
                faults = {'not_finite'} if answer is None else faults
            elif not faults:  # a setpoint's torque, with its rates or the stream's
                qd, qdd = points.qd, points.qdd
                if qd is not None:
                    with np.errstate(over='ignore', invalid='ignore'):
                        tau = joint_torques(
                            robot, points.q, qd, np.zeros_like(qd) if qdd is None else qdd
                        ).total
                    faults = set() if np.all(np.isfinite(tau)) else {'not_finite'}
            before = _snapshot(fuzz)
            node.on_joint_trajectory(msg)
            counts['messages'] += 1
            if not faults:
                _check_joint_answer(fuzz, msg, points, answer, robot, mirror, before, now_ns)
                counts['accepted'] += 1
                if len(points.t) > 1:
                    counts['trajectories'] += 1
                    node.playback_tick()  # the playback of whatever was accepted
            else:
                _rejection_checked(fuzz, before, faults, f'spec {spec}')
                counts['refused'] += 1
        fuzz.clear()

    run()
    assert counts['messages'] >= 10_000
    # The generator must exercise both sides, not only one.
    assert counts['accepted'] > 1500 and counts['refused'] > 1500, counts
    assert counts['trajectories'] > 100, counts


# ------------------------------------------------------------------------------ Cartesian
@st.composite
def cartesian_specs(draw):
    return {
        'n': draw(st.sampled_from([1, 1, 1, 2, 4, 0, MAX_POINTS + 1])),
        'where': draw(st.sampled_from(['inside', 'inside', 'inside', 'outside', 'nasty', 'below'])),
        'rotation': draw(
            st.sampled_from(['yaw', 'yaw', 'yaw', 'scaled', 'tilted', 'z_up', 'zero', 'nasty'])
        ),
        'transforms': draw(st.sampled_from([1] * 8 + [0, 2])),
        'names': draw(st.sampled_from([['tcp']] * 8 + [[], ['a', 'b']])),
        'twists': draw(st.sampled_from(['none', 'none', 'vel', 'both', 'nasty', 'partial'])),
        'times': draw(st.sampled_from(['increasing'] * 4 + ['decreasing', 'negative'])),
        'end': draw(st.sampled_from(['rest'] * 3 + ['moving'])),
        'seed': draw(st.integers(0, 2**32 - 1)),
    }


def build_cartesian_message(spec, robot, q_home, clock):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    rng = np.random.default_rng(spec['seed'])
    msg = MultiDOFJointTrajectory()
    msg.joint_names = spec['names']
    clock[0] += 1  # a start ahead (one that ends in the past is refused), each its own
    ahead = time.time_ns() + 1000 * NS + 1000 * clock[0]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ahead, NS)
    n = spec['n']
    q = q_home + rng.normal(0.0, 0.1, (n, 4))
    x = pt.forward_kinematics(robot, q) if n else np.zeros((0, 4))
    if spec['where'] == 'outside' and n:
        # reach is l0 + l1 + l2 + l3 = 3.19 m from the waist axis
        x[rng.integers(0, n), :3] = [rng.choice([-1, 1]) * rng.uniform(3.5, 50.0), 0.0, 0.8]
    elif spec['where'] == 'below' and n:
        x[rng.integers(0, n), 2] = -rng.uniform(3.0, 10.0)  # the arm reaches 0.8 - 2.9 m
    elif spec['where'] == 'nasty' and n:
        x.flat[rng.integers(0, x.size)] = NASTY[rng.integers(0, len(NASTY))]
    t = np.arange(n) * rng.uniform(1e-3, 0.05)
    if spec['times'] == 'decreasing' and n > 1:
        t = t[::-1].copy()
    elif spec['times'] == 'negative':
        t = t - 0.5
    for i in range(n):
        p = MultiDOFJointTrajectoryPoint()
        tfs = []
        for _ in range(spec['transforms']):
            tf = Transform()
            tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in x[i, :3])
            yaw = float(x[i, 3]) if math.isfinite(x[i, 3]) else 0.0
            quat = _tool0_quaternion(yaw)  # as TF has it
            if spec['rotation'] == 'scaled':
                quat = [2.5 * v for v in quat]
            elif spec['rotation'] == 'tilted':
                quat[3] = 0.2
            elif spec['rotation'] == 'z_up':  # the frame a z-up convention would give
                quat = [0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)]
            elif spec['rotation'] == 'zero':
                quat = [0.0, 0.0, 0.0, 0.0]
            elif spec['rotation'] == 'nasty':
                quat[rng.integers(0, 4)] = NASTY[rng.integers(0, 3)]
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = quat
            tfs.append(tf)
        p.transforms = tfs
        if spec['twists'] != 'none' and not (spec['twists'] == 'partial' and i == 0):
            v = Twist()
            v.linear.x, v.linear.y, v.linear.z, v.angular.z = rng.uniform(-0.5, 0.5, 4)
            if spec['end'] == 'rest' and i == n - 1 and n > 1:  # a move that ends at rest
                v.linear.x = v.linear.y = v.linear.z = v.angular.z = 0.0
            if spec['twists'] == 'nasty':
                v.linear.z = NASTY[rng.integers(0, len(NASTY))]
            p.velocities = [v]
            if spec['twists'] in ('both', 'nasty'):
                a = Twist()
                a.linear.x, a.linear.y, a.linear.z, a.angular.z = rng.uniform(-2.0, 2.0, 4)
                p.accelerations = [a]
        ns = int(round(t[i] * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(ns, 1_000_000_000)
        msg.points.append(p)
    return msg


def _certainly_valid(spec):
    return (
        spec['n'] in (1, 2, 4)
        and spec['where'] == 'inside'
        and spec['rotation'] in ('yaw', 'scaled')
        and spec['transforms'] == 1
        and spec['names'] == ['tcp']
        and spec['twists'] == 'none'
        and spec['times'] == 'increasing'
    )


def _certainly_invalid(spec):
    """The kind the message must be refused with, when the spec alone decides it."""
    if spec['n'] == 0:
        return 'empty'
    if spec['n'] > MAX_POINTS:
        return 'too_many_points'
    if spec['names'] != ['tcp']:
        return 'joint_names'
    if spec['transforms'] != 1:
        return 'array_length'
    if spec['rotation'] in ('tilted', 'z_up') and spec['where'] != 'nasty':
        return 'unreachable'  # tool0's z axis not straight down, at every point
    if (
        spec['where'] in ('outside', 'below')
        and spec['rotation'] in ('yaw', 'scaled')
        and spec['twists'] in ('none', 'vel', 'both')
        and spec['times'] == 'increasing'
    ):
        return 'unreachable'
    return None


def _yaw_of(r):
    """The yaw of Rz(yaw) Ry(pi) = (-sin(yaw/2), cos(yaw/2), 0, 0), any norm."""
    return math.atan2(-2 * r.x * r.y, r.y * r.y - r.x * r.x)


def _ik_of(msg, robot):
    pose = []
    for p in msg.points:
        tf = p.transforms[0]
        yaw = _yaw_of(tf.rotation)
        pose.append([tf.translation.x, tf.translation.y, tf.translation.z, yaw])
    ik = pt.inverse_kinematics(robot, np.array(pose), branch='elbow_up')
    return ik


@requires_ros
def test_fuzz_cartesian_trajectory(fuzz, robot):
    q_home = _q_home(robot)
    clock = [3_000_000]
    counts = {'messages': 0, 'accepted': 0, 'refused': 0, 'valid_by_construction': 0}
    node = fuzz.node

    @FUZZ
    @given(st.lists(cartesian_specs(), min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    def run(specs):
        node.server.stop_playback()
        node.server.stream.reset()
        for spec in specs:
            msg = build_cartesian_message(spec, robot, q_home, clock)
            before = _snapshot(fuzz)
            node.on_cartesian_trajectory(msg)
            counts['messages'] += 1
            refused = node.accounting.rejected > before['rejected']
            kind = _certainly_invalid(spec)
            if kind is not None or refused:
                _rejection_checked(fuzz, before, None if kind is None else {kind}, f'spec {spec}')
                counts['refused'] += 1
                continue
            counts['accepted'] += 1
            ik = _ik_of(msg, robot)
            assert np.all(ik.success), f'accepted an unreachable pose: {spec}'
            q = ik.q.copy()
            q[:, 3] = np.unwrap(q[:, 3])
            if len(msg.points) == 1:
                state = fuzz.outbox['state'][-1]
                _close(state.position, q[0], 'Cartesian setpoint: IK')
                ok, _ = pt.check_joint_limits(robot, q[0])
                assert ok
                want = joint_torques(
                    robot, q[0], np.array(state.velocity), _qdd_from(fuzz, robot, q[0])
                )
                _close(state.effort, want.total, 'Cartesian setpoint: effort')
                _check_tool0(
                    fuzz.outbox['pose'][-1].pose.orientation,
                    _yaw_of(msg.points[0].transforms[0].rotation),
                    'pose',
                )
            else:
                traj = fuzz.outbox['trajectory'][-1]
                t = np.array(
                    [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
                )
                if spec['twists'] == 'none':  # the rest-to-rest spline through the IK
                    knots = rest_to_rest_spline(t, q)
                    t, q = knots.t, knots.q  # (published rounded to the ns: compared as knots)
                _close([p.positions for p in traj.points], q, 'Cartesian trajectory: IK')
                got_qd = np.array([p.velocities for p in traj.points])
                got_qdd = np.array([p.accelerations for p in traj.points])
                if spec['twists'] in ('vel', 'both'):
                    xd = np.array(
                        [
                            [
                                p.velocities[0].linear.x,
                                p.velocities[0].linear.y,
                                p.velocities[0].linear.z,
                                p.velocities[0].angular.z,
                            ]
                            for p in msg.points
                        ]
                    )
                    qd, _ = pt.joint_velocity(robot, q, xd)
                    _close(got_qd, qd, 'Cartesian trajectory: J^-1 xd')
                at = np.clip(t - CONTROLLER_PERIOD, t[0], t[-1])
                at[-1] = t[-1]
                fq = np.array([p.positions for p in traj.points])
                state = sample_quintic(t, fq, got_qd, got_qdd, at)
                _close(
                    [p.effort for p in traj.points],
                    joint_torques(robot, *state).total,
                    'Cartesian trajectory: effort',
                )
                _passes_the_controller(fuzz, traj)
        fuzz.clear()

    run()
    assert counts['messages'] >= 10_000
    # Both classes in volume. ~10 % of the specs are valid; the exact count moves with the
    # examples hypothesis draws, which also depend on the constants it collects from the
    # project's loaded modules (959 alone, over 1000 in the whole suite, same code), hence 500.
    assert counts['accepted'] > 500 and counts['refused'] > 5000, counts


def _qdd_from(fuzz, robot, q):
    """The acceleration the node used, from its inertial torque: M(q)^-1 tau_inertial."""
    comp = fuzz.outbox['effort'][-1]
    return np.linalg.solve(pt.mass_matrix(robot, q), np.array(comp.inertial))


def test_cartesian_valid_by_construction_is_accepted(fuzz, robot):
    """The other half of the Cartesian oracle: a reachable level pose is always answered."""
    q_home = _q_home(robot)
    clock = [7_000_000]
    node = fuzz.node

    @settings(max_examples=300, deadline=None, derandomize=True, database=None)
    @given(cartesian_specs().filter(_certainly_valid))
    def run(spec):
        msg = build_cartesian_message(spec, robot, q_home, clock)
        ik = _ik_of(msg, robot)
        ok, _ = pt.check_joint_limits(robot, ik.q)
        if not (np.all(ik.success) and np.all(ok)):
            return  # the random walk left the limits: not valid by construction
        before = _snapshot(fuzz)
        node.on_cartesian_trajectory(msg)
        assert node.accounting.rejected == before['rejected'], node.accounting.last_rejection
        assert fuzz.published() > before['published']
        fuzz.clear()

    run()


# ------------------------------------------------------------------------------ services
@st.composite
def service_specs(draw):
    return {
        'service': draw(st.sampled_from(['fk', 'ik', 'id', 'id', 'plan'])),
        'names': draw(
            st.sampled_from(['ok', 'ok', 'shuffled', 'none', 'duplicate', 'unknown', 'missing'])
        ),
        'values': draw(st.sampled_from(['home', 'home', 'limits', 'wide', 'nasty'])),
        'lengths': draw(st.sampled_from(['ok'] * 6 + ['short', 'empty_rates'])),
        'payload': draw(st.sampled_from(['none', 'none', 'ok', 'negative', 'nan', 'huge'])),
        'branch': draw(st.sampled_from(['', '', 'elbow_up', 'elbow_down', 'sideways'])),
        'orientation': draw(st.sampled_from(['yaw', 'zero', 'tool0', 'tool0', 'z_up', 'tilted'])),
        'plan': draw(
            st.sampled_from(['ok', 'ok', 'far', 'zero', 'negative', 'nan', 'too_long', 'tiny_dt'])
        ),
        'seed': draw(st.integers(0, 2**32 - 1)),
    }


def _payload(spec):
    return {
        'none': (False, 0.0),
        'ok': (True, 120.0),
        'negative': (True, -1.0),
        'nan': (True, math.nan),
        'huge': (True, 1e9),
    }[spec['payload']]


def _service_vector(spec, rng, q_home, lim):
    names = NAMES if spec['names'] == 'none' else _names(spec['names'], rng)
    q = _values(spec['values'], rng, 1, 4, q_home, lim)[0]
    if spec['names'] == 'none':
        return [], q, q
    msg = np.resize(q, len(names)).copy()
    if sorted(names) == sorted(NAMES) and len(names) == 4:
        msg[[names.index(nm) for nm in NAMES]] = q
    if spec['lengths'] == 'short':
        msg = msg[:-1]
    return names, msg, q


def _vector_ok(spec, names, values):
    if spec['names'] != 'none' and (len(names) != 4 or sorted(names) != sorted(NAMES)):
        return False
    return len(values) == 4 and all(math.isfinite(v) for v in values)


def _check_service(fuzz, robot, spec, q_home):
    from pt1300_dynamics.srv import ComputeFK, ComputeIK, InverseDynamics, PlanMove

    node, lim = fuzz.node, robot.limits
    rng = np.random.default_rng(spec['seed'])
    branch = spec['branch'] or 'elbow_up'
    branch_ok = branch in pt.BRANCHES
    override, mass = _payload(spec)
    mass_ok = not override or (math.isfinite(mass) and 0.0 <= mass <= PAYLOAD_MAX)
    if spec['service'] == 'fk':
        names, values, q = _service_vector(spec, rng, q_home, lim)
        res = node.service_callbacks['compute_fk'](
            ComputeFK.Request(name=names, position=values.tolist()), ComputeFK.Response()
        )
        with np.errstate(over='ignore', invalid='ignore'):  # the oracle, on huge angles too
            x = pt.forward_kinematics(robot, q)
        finite = _vector_ok(spec, names, values) and bool(np.all(np.isfinite(x)))
        assert res.success == finite, (spec, res.message)
        if _vector_ok(spec, names, values) and not finite:  # a clear refusal, not a NaN pose
            assert 'not finite' in res.message, res.message
        if res.success:
            _close(
                [res.pose.position.x, res.pose.position.y, res.pose.position.z, res.yaw],
                x,
                'FK service',
            )
            _check_tool0(res.pose.orientation, x[3], 'FK service orientation')
            ok, why = pt.check_joint_limits(robot, q)
            assert (res.message == '') == ok and (ok or why in res.message)
        return res
    if spec['service'] == 'ik':
        names, values, q = _service_vector({**spec, 'names': 'none'}, rng, q_home, lim)
        with np.errstate(over='ignore', invalid='ignore'):  # a target from any q, inf too
            x = pt.forward_kinematics(robot, q)
        if spec['plan'] == 'far':
            x[0] = 10.0
        orientation = spec['orientation']
        yaw = float(x[3]) if math.isfinite(x[3]) else 0.0
        use_yaw = orientation in ('yaw', 'zero')
        req = ComputeIK.Request(yaw=float(x[3]) if use_yaw else 7.0)
        req.branch = spec['branch']
        req.position.x, req.position.y, req.position.z = (float(v) for v in x[:3])
        quat = {
            'yaw': [0.0, 0.0, 0.0, 1.0],  # the message's default: the yaw field is used
            'zero': [0.0] * 4,  # likewise
            'tool0': _tool0_quaternion(yaw),
            'z_up': [0.0, 0.0, math.sin(0.5 * yaw + 0.1), math.cos(0.5 * yaw + 0.1)],
            'tilted': _tool0_quaternion(yaw)[:3] + [0.3],
        }[orientation]
        o = req.orientation
        o.x, o.y, o.z, o.w = quat
        res = node.service_callbacks['compute_ik'](req, ComputeIK.Response())
        if orientation in ('z_up', 'tilted'):  # tool0's z axis not straight down
            assert not res.success and 'straight down' in res.message, res.message
            assert ('z-up' in res.message) == (orientation == 'z_up'), res.message
        elif not branch_ok:
            assert not res.success and 'branch' in res.message
        else:
            if orientation == 'tool0':  # the yaw of the orientation, wrapped to (-pi, pi]
                x[3] = math.atan2(math.sin(yaw), math.cos(yaw))
            ik = pt.inverse_kinematics(robot, x, branch=branch)
            assert res.success == bool(ik.success), (spec, res.message)
            if res.success:
                _close(res.position, ik.q, 'IK service')
                assert list(res.name) == NAMES
        return res
    if spec['service'] == 'id':
        names, values, q = _service_vector(spec, rng, q_home, lim)
        qd, qdd = rng.uniform(-2, 2, 4), rng.uniform(-5, 5, 4)
        if spec['values'] == 'nasty':
            qd[rng.integers(0, 4)] = 1e200
        req = InverseDynamics.Request(override_payload=override, payload_mass=mass)
        req.state.name, req.state.position = names, values.tolist()
        order = (
            [names.index(nm) for nm in NAMES]
            if spec['names'] != 'none' and sorted(names) == sorted(NAMES) and len(names) == 4
            else list(range(4))
        )
        msg_qd, msg_qdd = np.empty(4), np.empty(4)
        msg_qd[order], msg_qdd[order] = qd, qdd
        if spec['lengths'] != 'empty_rates':
            req.state.velocity, req.acceleration = msg_qd.tolist(), msg_qdd.tolist()
        else:
            qd, qdd = np.zeros(4), np.zeros(4)
        res = node.service_callbacks['inverse_dynamics'](req, InverseDynamics.Response())
        valid = _vector_ok(spec, names, values) and mass_ok
        want = None
        if valid:
            with np.errstate(over='ignore', invalid='ignore'):
                want = joint_torques(robot, q, qd, qdd, payload_mass=mass if override else None)
            valid = bool(np.all(np.isfinite(want.total)))
        assert res.success == valid, (spec, res.message)
        if valid:  # the torque each joint must deliver: rigid body and drive train
            for part in want._fields:
                _close(getattr(res.effort, part), getattr(want, part), f'ID service {part}')
        return res
    # plan_move
    start = pt.forward_kinematics(robot, q_home + rng.normal(0, 0.05, 4))
    goal = pt.forward_kinematics(robot, q_home + rng.normal(0, 0.05, 4))
    duration, dt = float(rng.uniform(0.05, 0.5)), 0.0
    dt = {
        'ok': duration / 20,
        'too_long': duration / (2 * MAX_PLAN),
        'tiny_dt': 1e-12,
        'zero': 0.0,
        'negative': -0.01,
        'nan': math.nan,
        'far': duration / 20,
    }[spec['plan']]
    if spec['plan'] == 'far':
        goal[0] = 9.0
    if spec['plan'] == 'zero':
        duration = 0.0
    req = PlanMove.Request(
        duration=duration,
        sample_period=dt,
        start_yaw=float(start[3]),
        goal_yaw=float(goal[3]),
        branch=spec['branch'],
        override_payload=override,
        payload_mass=mass,
    )
    req.start.x, req.start.y, req.start.z = (float(v) for v in start[:3])
    req.goal.x, req.goal.y, req.goal.z = (float(v) for v in goal[:3])
    res = node.service_callbacks['plan_move'](req, PlanMove.Response())
    must_fail = spec['plan'] != 'ok' or not branch_ok or not mass_ok
    assert not (must_fail and res.success), (spec, 'planned although invalid')
    if must_fail:
        return res
    from pt1300_dynamics.design import analysis

    try:  # the oracle for a well-formed request: the core itself
        move = analysis.plan_move(
            robot,
            start,
            goal,
            duration,
            dt=dt,
            payload_mass=mass if override else None,
            branch=branch,
        )
    except ValueError as exc:
        assert not res.success and res.message == str(exc), (spec, res.message)
        return res
    assert res.success, (spec, res.message)
    assert len(res.trajectory.points) == len(move.trajectory.t) <= MAX_PLAN
    _close([p.effort for p in res.trajectory.points], move.effort.total, 'plan effort')
    _close(res.peak_effort, move.summary.peak_torque, 'plan peak')
    return res


@requires_ros
def test_fuzz_services(fuzz, robot):
    q_home = _q_home(robot)
    counts = {'requests': 0, 'success': 0, 'refused': 0}

    @FUZZ
    @given(st.lists(service_specs(), min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    def run(specs):
        for spec in specs:
            res = _check_service(fuzz, robot, spec, q_home)
            counts['requests'] += 1
            if res.success:
                counts['success'] += 1
            else:
                counts['refused'] += 1
                assert res.message.strip(), f'refused without a reason: {spec}'
        assert fuzz.published() == 0  # services answer, they publish nothing
        fuzz.clear()

    run()
    assert counts['requests'] >= 10_000
    assert counts['success'] > 1500 and counts['refused'] > 1500, counts


@requires_ros
def test_fk_service_refuses_a_pose_that_is_not_finite(fuzz):
    """Finite angles whose pose overflows (yaw = q1 + q4 = inf) are refused with the reason,
    not answered with an inf pose; silent (no numpy warning in the node's log)."""
    import warnings

    from pt1300_dynamics.srv import ComputeFK

    call = fuzz.node.service_callbacks['compute_fk']
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        res = call(ComputeFK.Request(position=[1e308, 0.0, 0.0, 1e308]), ComputeFK.Response())
        assert not res.success and 'not finite' in res.message, res.message
        res = call(ComputeFK.Request(position=[0.1, 1.2, -0.3, 0.2]), ComputeFK.Response())
    assert res.success and res.message == '' and math.isclose(res.yaw, 0.3)


# ------------------------------------------------------------------------------ parameters
@requires_ros
def test_fuzz_payload_parameter(fuzz, robot):
    """payload_mass set at run time: accepted exactly when finite and in range."""
    from rclpy.parameter import Parameter

    node = fuzz.node

    @settings(max_examples=2000, deadline=None, derandomize=True, database=None)
    @given(st.one_of(st.floats(), st.integers(-(10**6), 10**6), st.text(max_size=5), st.booleans()))
    def run(value):
        before = node.server.robot.payload_mass
        try:
            res = node.set_parameters([Parameter('payload_mass', value=value)])[0]
        except Exception as exc:  # rclpy refuses a type change itself, before the node
            assert type(exc).__name__ in (
                'InvalidParameterTypeException',
                'InvalidParameterValueException',
            ), repr(exc)
            assert node.server.robot.payload_mass == before
            return
        ok = isinstance(value, float) and math.isfinite(value) and 0.0 <= value <= PAYLOAD_MAX
        assert res.successful == ok, (value, res.reason)
        if ok:
            assert node.server.robot.payload_mass == value
        else:
            assert res.reason and node.server.robot.payload_mass == before

    try:
        run()
    finally:
        node.set_parameters([Parameter('payload_mass', value=PAYLOAD)])


# ------------------------------------------------------------------------------ objects and bytes
# The node subscribes joint_trajectory with raw=True (io/cdr.py); a message object handed to
# on_joint_trajectory is serialized and takes the same path. Two in-process nodes get the same
# generated sequence, one the message objects, one their serialized bytes; and the rule table
# on the object itself (its trajectory view, no bytes) must refuse what the node refuses, with
# the same kind and reason. Every answer is the same published messages (the feedforward
# trajectory: bytes built by io/cdr.py, read back by rclpy), with both the point walk and the
# computed uniform layout of the parser. Here rather than in a module of its own: it reuses
# this module's colcon workspace.

CDR_PARAMS = {
    'max_points': 4000,  # resampled every 0.004 s (the default): answers of a few hundred points
    'max_plan_samples': MAX_PLAN,
    'payload_mass': PAYLOAD,
    'frame_id': 'fuzz_base',
}


@pytest.fixture(scope='module')
def pair(ros_workspace):
    by_msg, by_cdr = (
        InProcessNode(CDR_PARAMS, name='by_msg'),
        InProcessNode(CDR_PARAMS, name='by_cdr'),
    )
    yield by_msg, by_cdr
    by_msg.close()
    by_cdr.close()


def _state(node):
    a = node.node.accounting
    return (
        a.received,
        a.published,
        a.rejected,
        a.last_rejection.split(' < now ')[0],  # a stale stamp's reason says when it came
        dict(a.rejected_by_kind),
        {k: len(v) for k, v in node.outbox.items() if k != 'diagnostics'},
    )


def _table_verdict(msg, node, now_ns):
    """The rule table on the message object's own view: None, or ``kind: reason``."""
    from pt1300_dynamics.control import rules

    try:
        rules.joint_trajectory(trajectory_view(msg), node.server.settings, now_ns)
    except rules.InputError as exc:
        return f'{exc.kind}: {exc}'
    return None


def _without_start(traj):
    """A trajectory answer with its header stamp zeroed (a zero stamp starts on receipt)."""
    traj.header.stamp.sec = traj.header.stamp.nanosec = 0
    return traj


@pytest.mark.parametrize('walk_below', [cdr._WALK_BELOW, 0], ids=['walked', 'uniform_layout'])
def test_a_message_object_and_its_bytes_get_the_same_verdict_and_answer(
    pair, walk_below, monkeypatch
):
    from rclpy.serialization import serialize_message

    monkeypatch.setattr(cdr, '_WALK_BELOW', walk_below)
    by_msg, by_cdr = pair
    robot = pt.load_robot(model='full').with_payload(mass=PAYLOAD)
    q_home, lim = _q_home(robot), robot.limits
    clock = [1_000_000, 5_000.0]
    seen = {'accepted': 0, 'refused': 0, 'trajectories': 0}

    @settings(FUZZ, max_examples=300)
    @given(st.lists(joint_message_specs(), min_size=10, max_size=10))
    def run(specs):
        for node in (by_msg, by_cdr):
            node.node.server.stop_playback()
            node.node.server.stream.reset()
            node.clear()
        for spec in specs:
            try:
                msg = build_joint_message(spec, q_home, lim, clock)
                data = serialize_message(msg)
            except (AssertionError, ValueError, OverflowError):
                continue  # not representable as a message (e.g. sec beyond int32)
            rejected = by_msg.node.accounting.rejected
            table = _table_verdict(msg, by_cdr.node, time.time_ns())
            by_msg.node.on_joint_trajectory(msg)
            by_cdr.node.on_joint_trajectory(data)
            assert _state(by_msg)[2:] == _state(by_cdr)[2:], spec
            if by_msg.node.accounting.rejected > rejected:
                seen['refused'] += 1
                got = by_cdr.node.accounting.last_rejection
                # the table's verdict (a stale stamp's reason says when: not compared); past
                # the table only what computing finds: a torque not finite, a resampled
                # trajectory longer than max_points
                if table is None:
                    assert got.startswith(('not_finite', 'too_many_points: resampled')), got
                elif table.startswith('stale_stamp'):
                    assert got.startswith('stale_stamp'), (got, table, spec)
                else:
                    assert got == table, spec
                continue
            assert table is None, (table, spec)
            seen['accepted'] += 1
            for key in ('state', 'pose', 'effort'):
                assert by_msg.outbox[key][-1:] == by_cdr.outbox[key][-1:], (key, spec)
            if len(msg.points) > 1:
                seen['trajectories'] += 1
                a, b = by_msg.outbox['trajectory'][-1], by_cdr.outbox['trajectory'][-1]
                if msg.header.stamp.sec == msg.header.stamp.nanosec == 0:
                    a, b = _without_start(a), _without_start(b)  # each node's own receipt
                assert a == b, spec
                ka, kb = by_msg.node.server.playback, by_cdr.node.server.playback
                for x, y in zip(ka.knots, kb.knots):
                    assert np.array_equal(x, y)

    run()
    assert seen['accepted'] > 50 and seen['refused'] > 50 and seen['trajectories'] > 30, seen


@functools.cache
def _good_bytes(n=3):
    """A trajectory (zero stamp: it starts on receipt) of ``n`` points at rest."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    robot = pt.load_robot(model='full')
    q = _q_home(robot)
    msg = JointTrajectory(joint_names=['joint_1', 'joint_2', 'joint_3', 'joint_4'])
    for i in range(n):
        p = JointTrajectoryPoint(positions=(q + 0.01 * i).tolist())
        p.time_from_start.nanosec = 1_000_000 * (i + 1)
        msg.points.append(p)
    return serialize_message(msg)


@given(st.data())
@settings(FUZZ, max_examples=300)
def test_garbage_bytes_refused_as_malformed_then_a_good_message_answered(pair, data):
    _, node = pair
    raw = bytearray(_good_bytes())
    how = data.draw(st.sampled_from(['cut', 'count', 'random']))
    if how == 'cut':
        raw = raw[: data.draw(st.integers(0, 80))]
    elif how == 'count':  # a point count or array length far beyond the bytes
        at = data.draw(st.sampled_from([48, 72, 76]))  # a name, the points, positions
        raw[at : at + 4] = struct.pack('<I', data.draw(st.sampled_from([5, 2**20, 2**32 - 1])))
    else:
        raw = bytearray(data.draw(st.binary(max_size=120)))
    before = node.node.accounting.rejected, node.published()
    node.node.on_joint_trajectory(bytes(raw))
    n = node.node
    if n.accounting.rejected == before[0] + 1:
        kind, _, reason = n.accounting.last_rejection.partition(': ')
        assert kind in KINDS and reason.strip()
        assert node.published() == before[1]
    else:  # a mutation can still be a valid message: then it was answered
        assert node.published() > before[1]
    published = node.published()
    node.node.on_joint_trajectory(_good_bytes())
    assert node.published() == published + 1


def test_truncated_bytes_name_the_fault(pair):
    _, node = pair
    node.node.on_joint_trajectory(_good_bytes()[:40])
    assert node.node.accounting.last_rejection.startswith('malformed: CDR: truncated in ')
    assert node.node.accounting.rejected_by_kind['malformed'] >= 1
