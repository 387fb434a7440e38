"""Fuzzing of dynamics_node's callbacks and services, in process (hypothesis).

The node object is built in this process (rclpy initialised, no executor) and its subscription
callbacks and service handlers are called directly with real message objects; what it publishes
is captured (:class:`ros_fixtures.InProcessNode`). Per run class at least 10^4 generated messages
or requests: a hypothesis example is a short stream of them (a controller sends streams, and the
node keeps state between messages: the setpoint differentiator, the playback).

Every message is checked against an oracle written here from the rules (not from the node's
code): a refused one must be refused whole, with a reason, counted, nothing published; an
accepted one must be answered with what the core computes. Any exception fails the test.

Values are drawn by hypothesis as discrete choices (how many points, which names, which fault)
plus a seed for numpy, so that 10^4 messages take seconds; derandomized, so CI is reproducible.
"""

import functools
import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_fixtures import InProcessNode, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.io import cdr

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
MAX_POINTS = 12
MAX_PLAN = 60
PAYLOAD = 300.0
PAYLOAD_MAX = 5000.0
KINDS = (
    'empty',
    'too_many_points',
    'joint_names',
    'array_length',
    'not_finite',
    'time',
    'unreachable',
    'limits',
)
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


@pytest.fixture(scope='module')
def fuzz(ros_workspace):
    # resample_period 0: the oracle below checks the answer at the input's own points (the
    # resampled path is fuzzed side by side with the raw one, CDR_PARAMS)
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


def _rejection_checked(fuzz, before, kind_expected, what):
    """The message was refused: counted, with a kind and a reason, nothing published."""
    node = fuzz.node
    assert node.accounting.rejected == before['rejected'] + 1, f'{what}: not refused'
    assert fuzz.published() == before['published'], f'{what}: published although refused'
    kind, _, reason = node.accounting.last_rejection.partition(': ')
    assert kind in KINDS and reason.strip(), (
        f'{what}: no kind/reason: {node.accounting.last_rejection!r}'
    )
    if kind_expected is not None:
        assert kind == kind_expected, (
            f'{what}: refused as {kind!r} ({reason}), expected {kind_expected!r}'
        )


def _snapshot(fuzz):
    return {'rejected': fuzz.node.accounting.rejected, 'published': fuzz.published()}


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
        'lengths': draw(st.sampled_from(['ok'] * 20 + ['short', 'long', 'empty'])),
        'times': draw(
            st.sampled_from(['increasing'] * 16 + ['equal', 'decreasing', 'negative', 'huge'])
        ),
        'stamp': draw(st.sampled_from(['past'] * 8 + ['stream'] * 8 + ['negative', 'max'])),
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
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(ns, 1_000_000_000)
        msg.points.append(p)
    if spec['stamp'] == 'past':
        clock[0] += 1000
        sec, nanosec = clock[0], int(rng.integers(0, 10**9))
    elif spec['stamp'] == 'stream':
        clock[1] += 0.001
        sec, nanosec = divmod(int(round(clock[1] * 1e9)), 1_000_000_000)
    elif spec['stamp'] == 'negative':
        sec, nanosec = -int(rng.integers(1, 2**31)), 0
    else:
        sec, nanosec = 2**31 - 1, 999_999_999
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = 'f'
    return msg


def expected_joint(msg, robot):
    """The oracle: ``(kind, None)`` for a refusal, ``(None, points)`` for an accepted message."""
    from pt1300_dynamics.core.interpolation import JointPoints

    pts = msg.points
    if msg.header.stamp.sec < 0:
        return 'time', None
    if len(pts) == 0:
        return 'empty', None
    if len(pts) > MAX_POINTS:
        return 'too_many_points', None
    names = list(msg.joint_names)
    if len(names) != 4 or sorted(names) != sorted(NAMES):
        return 'joint_names', None
    fields = {}
    for attr, optional in (('positions', False), ('velocities', True), ('accelerations', True)):
        rows = [list(getattr(p, attr)) for p in pts]
        if optional and all(len(r) == 0 for r in rows):
            fields[attr] = None
            continue
        if any(len(r) != 4 for r in rows):
            return 'array_length', None
        if not all(math.isfinite(v) for r in rows for v in r):
            return 'not_finite', None
        arr = np.array(rows, dtype=float)
        fields[attr] = arr[:, [names.index(nm) for nm in NAMES]]
    t = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in pts])
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        return 'time', None
    ok, _ = pt.check_joint_limits(robot, fields['positions'])
    if not np.all(ok):
        return 'limits', None
    return None, JointPoints(t, fields['positions'], fields['velocities'], fields['accelerations'])


def _check_joint_answer(fuzz, msg, points, robot, mirror, before):
    """An accepted message: the outputs equal the core's numbers."""
    from pt1300_dynamics.core.interpolation import fill_rates

    node, box = fuzz.node, fuzz.outbox
    assert node.accounting.rejected == before['rejected'], (
        f'refused: {node.accounting.last_rejection}'
    )
    if len(points.t) == 1:
        q = points.q[0]
        stamp = msg.header.stamp
        t = stamp.sec + stamp.nanosec * 1e-9 + points.t[0]
        if points.qd is None or points.qdd is None:
            qd_s, qdd_s = mirror.update(t, q)
        qd = points.qd[0] if points.qd is not None else qd_s
        qdd = points.qdd[0] if points.qdd is not None else qdd_s
        want = pt.inverse_dynamics(robot, q, qd, qdd)
        state, effort, pose = box['state'][-1], box['effort'][-1], box['pose'][-1]
        assert fuzz.published() == before['published'] + 3
        assert list(state.name) == NAMES and list(effort.name) == NAMES
        assert state.header.stamp == stamp and pose.header.stamp == stamp
        assert pose.header.frame_id == 'fuzz_base'
        _close(state.position, q, 'position')
        _close(state.velocity, qd, 'velocity')
        _close(state.effort, want.total, 'effort')
        for part in ('inertial', 'coriolis', 'gravity'):
            _close(getattr(effort, part), getattr(want, part), part)
        x = pt.forward_kinematics(robot, q)
        p = pose.pose
        _close([p.position.x, p.position.y, p.position.z], x[:3], 'pose')
        yaw = 2 * math.atan2(p.orientation.z, p.orientation.w)
        assert abs(math.remainder(yaw - x[3], 2 * math.pi)) < 1e-9, (yaw, x[3])
    else:
        mirror.reset()
        qd, qdd = fill_rates(*points)
        want = pt.inverse_dynamics(robot, points.q, qd, qdd)
        assert fuzz.published() == before['published'] + 1
        traj = box['trajectory'][-1]
        assert list(traj.joint_names) == NAMES and len(traj.points) == len(points.t)
        _close([p.positions for p in traj.points], points.q, 'trajectory positions')
        _close([p.effort for p in traj.points], want.total, 'trajectory effort')


@requires_ros
def test_fuzz_joint_trajectory_stream(fuzz, robot):
    from pt1300_dynamics.control.stream import StreamDifferentiator

    q_home, lim = _q_home(robot), robot.limits
    clock = [1_000_000, 5_000.0]
    mirror = StreamDifferentiator()
    counts = {'messages': 0, 'accepted': 0, 'refused': 0}
    node = fuzz.node

    @FUZZ
    @given(st.lists(joint_message_specs(), min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    def run(specs):
        node.engine.stop_playback()
        node.engine.stream.reset()
        mirror.reset()
        for spec in specs:
            msg = build_joint_message(spec, q_home, lim, clock)
            kind, points = expected_joint(msg, robot)
            if kind is None:  # huge finite rates may still overflow the torque
                qd, qdd = points.qd, points.qdd
                with np.errstate(over='ignore', invalid='ignore'):  # what is probed here
                    if qd is not None and not np.all(
                        np.isfinite(
                            pt.inverse_dynamics(
                                robot, points.q, qd, np.zeros_like(qd) if qdd is None else qdd
                            ).total
                        )
                    ):
                        kind = 'not_finite'
            before = _snapshot(fuzz)
            node.on_joint_trajectory(msg)
            counts['messages'] += 1
            if kind is None:
                _check_joint_answer(fuzz, msg, points, robot, mirror, before)
                counts['accepted'] += 1
                if len(points.t) > 1:
                    node.playback_tick()  # the playback of whatever was accepted
            else:
                _rejection_checked(fuzz, before, kind, f'spec {spec}')
                counts['refused'] += 1
        fuzz.clear()

    run()
    assert counts['messages'] >= 10_000
    # The generator must exercise both sides, not only one.
    assert counts['accepted'] > 1500 and counts['refused'] > 1500, counts


# ------------------------------------------------------------------------------ Cartesian
@st.composite
def cartesian_specs(draw):
    return {
        'n': draw(st.sampled_from([1, 1, 1, 2, 4, 0, MAX_POINTS + 1])),
        'where': draw(st.sampled_from(['inside', 'inside', 'inside', 'outside', 'nasty', 'below'])),
        'rotation': draw(
            st.sampled_from(['yaw', 'yaw', 'yaw', 'scaled', 'tilted', 'zero', 'nasty'])
        ),
        'transforms': draw(st.sampled_from([1] * 8 + [0, 2])),
        'names': draw(st.sampled_from([['tcp']] * 8 + [[], ['a', 'b']])),
        'twists': draw(st.sampled_from(['none', 'none', 'vel', 'both', 'nasty', 'partial'])),
        'times': draw(st.sampled_from(['increasing'] * 4 + ['decreasing', 'negative'])),
        'seed': draw(st.integers(0, 2**32 - 1)),
    }


def build_cartesian_message(spec, robot, q_home, clock):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    rng = np.random.default_rng(spec['seed'])
    msg = MultiDOFJointTrajectory()
    msg.joint_names = spec['names']
    clock[0] += 1000
    msg.header.stamp.sec = clock[0]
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
            half = 0.5 * float(x[i, 3]) if math.isfinite(x[i, 3]) else 0.0
            quat = [0.0, 0.0, math.sin(half), math.cos(half)]
            if spec['rotation'] == 'scaled':
                quat = [2.5 * v for v in quat]
            elif spec['rotation'] == 'tilted':
                quat[0] = 0.2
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
    if (
        spec['where'] in ('outside', 'below')
        and spec['rotation'] in ('yaw', 'scaled')
        and spec['twists'] in ('none', 'vel', 'both')
        and spec['times'] == 'increasing'
    ):
        return 'unreachable'
    return None


def _ik_of(msg, robot):
    pose = []
    for p in msg.points:
        tf = p.transforms[0]
        r = tf.rotation
        pose.append(
            [tf.translation.x, tf.translation.y, tf.translation.z, 2 * math.atan2(r.z, r.w)]
        )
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
        node.engine.stop_playback()
        node.engine.stream.reset()
        for spec in specs:
            msg = build_cartesian_message(spec, robot, q_home, clock)
            before = _snapshot(fuzz)
            node.on_cartesian_trajectory(msg)
            counts['messages'] += 1
            refused = node.accounting.rejected > before['rejected']
            kind = _certainly_invalid(spec)
            if kind is not None or refused:
                _rejection_checked(fuzz, before, kind, f'spec {spec}')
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
                want = pt.inverse_dynamics(
                    robot, q[0], np.array(state.velocity), _qdd_from(fuzz, robot, q[0])
                )
                _close(state.effort, want.total, 'Cartesian setpoint: effort')
            else:
                traj = fuzz.outbox['trajectory'][-1]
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
                _close(
                    [p.effort for p in traj.points],
                    pt.inverse_dynamics(robot, q, got_qd, got_qdd).total,
                    'Cartesian trajectory: effort',
                )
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
            ok, why = pt.check_joint_limits(robot, q)
            assert (res.message == '') == ok and (ok or why in res.message)
        return res
    if spec['service'] == 'ik':
        names, values, q = _service_vector({**spec, 'names': 'none'}, rng, q_home, lim)
        with np.errstate(over='ignore', invalid='ignore'):  # a target from any q, inf too
            x = pt.forward_kinematics(robot, q)
        if spec['plan'] == 'far':
            x[0] = 10.0
        req = ComputeIK.Request(yaw=float(x[3]), branch=spec['branch'])
        req.position.x, req.position.y, req.position.z = (float(v) for v in x[:3])
        res = node.service_callbacks['compute_ik'](req, ComputeIK.Response())
        if not branch_ok:
            assert not res.success and 'branch' in res.message
        else:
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
            want = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=mass if override else None)
            valid = bool(np.all(np.isfinite(want.total)))
        assert res.success == valid, (spec, res.message)
        if valid:
            for part in ('total', 'inertial', 'coriolis', 'gravity'):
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
        before = node.engine.robot.payload_mass
        try:
            res = node.set_parameters([Parameter('payload_mass', value=value)])[0]
        except Exception as exc:  # rclpy refuses a type change itself, before the node
            assert type(exc).__name__ in (
                'InvalidParameterTypeException',
                'InvalidParameterValueException',
            ), repr(exc)
            assert node.engine.robot.payload_mass == before
            return
        ok = isinstance(value, float) and math.isfinite(value) and 0.0 <= value <= PAYLOAD_MAX
        assert res.successful == ok, (value, res.reason)
        if ok:
            assert node.engine.robot.payload_mass == value
        else:
            assert res.reason and node.engine.robot.payload_mass == before

    try:
        run()
    finally:
        node.set_parameters([Parameter('payload_mass', value=PAYLOAD)])


# ------------------------------------------------------------------------------ raw CDR input
# The node subscribes joint_trajectory with raw=True (io/cdr.py). Two in-process nodes get the
# same generated sequence: one the message objects (the path the tests above drive), one their
# serialized bytes (what the subscription delivers). Every refusal must have the same kind and
# reason, every answer the same published messages (the feedforward trajectory: bytes built by
# io/cdr.py, read back by rclpy), with both the point walk and the computed uniform layout.
# Here rather than in a module of its own: it reuses this module's colcon workspace.

CDR_PARAMS = {
    'max_points': MAX_POINTS,
    'max_plan_samples': MAX_PLAN,
    'payload_mass': PAYLOAD,
    'frame_id': 'fuzz_base',
}


def _capture_bytes(node):
    """Let ``node``'s trajectory publisher take bytes: publish them, keep rclpy's reading."""
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    pub = node.node.outputs.publishers['trajectory']
    publish = type(pub).publish.__get__(pub)
    box = node.outbox['trajectory']

    def capture(msg):
        publish(msg)
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        box.append(deserialize_message(data, JointTrajectory))

    pub.publish = capture


@pytest.fixture(scope='module')
def pair(ros_workspace):
    by_msg, by_cdr = (
        InProcessNode(CDR_PARAMS, name='by_msg'),
        InProcessNode(CDR_PARAMS, name='by_cdr'),
    )
    _capture_bytes(by_cdr)
    yield by_msg, by_cdr
    by_msg.close()
    by_cdr.close()


def _state(node):
    a = node.node.accounting
    return (
        a.received,
        a.published,
        a.rejected,
        a.last_rejection,
        dict(a.rejected_by_kind),
        {k: len(v) for k, v in node.outbox.items() if k != 'diagnostics'},
    )


@pytest.mark.parametrize('walk_below', [cdr._WALK_BELOW, 0], ids=['walked', 'uniform_layout'])
def test_raw_path_refuses_and_answers_as_the_message_path(pair, walk_below, monkeypatch):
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
            node.node.engine.stop_playback()
            node.node.engine.stream.reset()
            node.clear()
        for spec in specs:
            try:
                msg = build_joint_message(spec, q_home, lim, clock)
                data = serialize_message(msg)
            except (AssertionError, ValueError, OverflowError):
                continue  # not representable as a message (e.g. sec beyond int32)
            rejected = by_msg.node.accounting.rejected
            by_msg.node.on_joint_trajectory(msg)
            by_cdr.node.on_joint_trajectory(data)
            assert _state(by_msg)[2:] == _state(by_cdr)[2:], spec
            if by_msg.node.accounting.rejected > rejected:
                seen['refused'] += 1
                continue
            seen['accepted'] += 1
            for key in ('state', 'pose', 'effort', 'trajectory'):
                assert by_msg.outbox[key][-1:] == by_cdr.outbox[key][-1:], (key, spec)
            if len(msg.points) > 1:
                seen['trajectories'] += 1
                a, b = by_msg.node.engine.playback, by_cdr.node.engine.playback
                assert a.start_ns == b.start_ns and a.header == b.header
                for x, y in zip(a.knots, b.knots):
                    assert np.array_equal(x, y)

    run()
    assert min(seen.values()) > 50, seen


@functools.cache
def _good_bytes(n=3):
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    robot = pt.load_robot(model='full')
    q = _q_home(robot)
    msg = JointTrajectory(joint_names=['joint_1', 'joint_2', 'joint_3', 'joint_4'])
    msg.header.stamp.sec = 1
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
        assert kind in pt1300_kinds() and reason.strip()
        assert node.published() == before[1]
    else:  # a mutation can still be a valid message: then it was answered
        assert node.published() > before[1]
    published = node.published()
    node.node.on_joint_trajectory(_good_bytes())
    assert node.published() == published + 1


def pt1300_kinds():
    from pt1300_dynamics.ros.validate import KINDS

    return KINDS


def test_truncated_bytes_name_the_fault(pair):
    _, node = pair
    node.node.on_joint_trajectory(_good_bytes()[:40])
    assert node.node.accounting.last_rejection.startswith('malformed: CDR: truncated in ')
    assert node.node.accounting.rejected_by_kind['malformed'] >= 1
