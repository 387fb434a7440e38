"""Every check of the node's input, top to bottom: messages, then service requests.

ROS-free (numpy, the core and :mod:`pt1300_dynamics.ros.cdr`): messages are read by attribute,
so the checks are unit-tested with plain objects. Every refusal raises :class:`InputError`
whose ``kind`` (:data:`KINDS`) names the class of fault; the node counts refusals and
rate-limits its log lines by kind. A refused message changes nothing.

A trajectory message (``JointTrajectory`` as a message or as raw CDR bytes; the Cartesian
``MultiDOFJointTrajectory``), in this order, as ros2_controllers' ``validate_trajectory_msg``:

1. the bytes are a well-formed JointTrajectory (raw path)            ``malformed``
2. ``header.stamp`` is not negative                                  ``time``
3. at least one point, at most ``max_points``                         ``empty``, ``too_many_points``
4. joint names: no duplicates, none unknown, none missing            ``joint_names``
5. every point: positions of the names' length; velocities and
   accelerations in every point or in none (Cartesian: one
   transform, twists in every point or none)                         ``array_length``
6. every value finite                                                ``not_finite``
7. ``time_from_start`` >= 0 and strictly increasing                  ``time``
8. Cartesian: the pose is reachable, not tilted, not singular         ``unreachable``
9. every position inside the joint and elbow limits                  ``limits``
10. (computing) the torques are finite,                            ``not_finite``
    the resampled trajectory fits ``max_points``                     ``too_many_points``

A service request: joint vectors by name (empty names: node order) with matching lengths and
finite values, a payload override inside [0, payload_mass_max], a known IK branch, a plan that
fits ``max_plan_samples``.
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.core.interpolation import JointPoints
from pt1300_dynamics.ros import cdr, parameters

__all__ = [
    'InputError',
    'KINDS',
    'Header',
    'Input',
    'joint_order',
    'joint_trajectory',
    'joint_trajectory_bytes',
    'cartesian_trajectory',
    'parse_joint_trajectory',
    'parse_joint_trajectory_cdr',
    'parse_cartesian_trajectory',
    'check_positions',
    'checked_torques',
    'checked_torque_rows',
    'joint_vector',
    'request_state',
    'payload_override',
    'branch_of',
    'line_request',
    'check_plan_size',
    'yaw_from_quaternion',
    'duration_to_sec',
    'Setpoints',
    'SetpointReader',
]

# Input fault classes, as counted in the node's diagnostics.
KINDS = (
    'empty',
    'too_many_points',
    'joint_names',
    'array_length',
    'not_finite',
    'time',
    'unreachable',
    'limits',
    'malformed',
    'payload',
    'branch',
)


class InputError(ValueError):
    """A message the node refuses as a whole; ``kind`` is one of :data:`KINDS`."""

    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind


def duration_to_sec(d):
    """``builtin_interfaces/Duration`` (or Time) as float seconds."""
    return d.sec + d.nanosec * 1e-9


def joint_order(names, expected):
    """Column index of each expected joint in a message's ``names``.

    Returns ``idx`` (read-only) with ``q_node = q_msg[..., idx]``. Raises :class:`InputError` for
    duplicate, unknown or missing names. A stream repeats the same names in every message: the
    answer for a valid ordering is cached (at most the 24 orders of 4 names per expected set;
    refusals are not cached, so hostile names cannot grow it).
    """
    key = (tuple(names), tuple(expected))
    idx = _ORDER_CACHE.get(key)
    if idx is None:
        idx = _joint_order(list(key[0]), key[1])
        idx.setflags(write=False)
        if len(_ORDER_CACHE) >= 256:
            _ORDER_CACHE.clear()
        _ORDER_CACHE[key] = idx
    return idx


_ORDER_CACHE = {}


def _joint_order(names, expected):
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError('joint_names', f'duplicate joint name(s) {dup}')
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise InputError(
            'joint_names', f'unknown joint name(s) {unknown}; expected {list(expected)}'
        )
    missing = [n for n in expected if n not in names]
    if missing:
        raise InputError('joint_names', f'missing joint(s) {missing}; got {names}')
    return np.array([names.index(n) for n in expected])


def _check_count(points, max_points):
    n = len(points)
    if n == 0:
        raise InputError('empty', 'trajectory has no points')
    if n > max_points:
        raise InputError(
            'too_many_points', f'trajectory has {n} points, max_points is {max_points}'
        )
    return n


def _times(points):
    return _check_times(
        np.fromiter((duration_to_sec(p.time_from_start) for p in points), float, len(points))
    )


def _check_times(t):
    if t[0] < 0.0:
        raise InputError('time', f'time_from_start of point 0 is negative: {t[0]:.9f} s')
    if len(t) > 1:
        steps = np.diff(t)
        if not np.all(steps > 0.0):
            i = int(np.flatnonzero(~(steps > 0.0))[0])
            raise InputError(
                'time',
                f'time_from_start not strictly increasing at point {i + 1}: '
                f'{t[i + 1]:.9f} s after {t[i]:.9f} s',
            )
    return t


def _field(points, attr, width, optional):
    """Stack ``points[i].<attr>`` into (n, width); None if every one is empty and ``optional``."""
    seqs = [getattr(p, attr) for p in points]
    lengths = set(map(len, seqs))
    if optional and lengths == {0}:
        return None
    if lengths != {width}:
        i = next(i for i, v in enumerate(seqs) if len(v) != width)
        _length_error(i, attr, len(seqs[i]), width, optional)
    try:  # messages hold array.array('d'): one buffer copy instead of a float per element
        out = np.frombuffer(b''.join(seqs), dtype=float).reshape(len(seqs), width)
    except (TypeError, ValueError):
        out = np.array(seqs, dtype=float)
    return _check_finite(out, attr)


def _length_error(i, attr, got, width, optional):
    raise InputError(
        'array_length',
        f'point {i}: {attr} has {got} '
        f'values, expected {width} (one per joint name)'
        + (' or none in every point' if optional else ''),
    )


def _check_finite(out, attr):
    if not np.all(np.isfinite(out)):
        i = int(np.flatnonzero(~np.all(np.isfinite(out), axis=1))[0])
        raise InputError('not_finite', f'point {i}: {attr} has NaN or inf')
    return out


def parse_joint_trajectory(msg, expected_names, max_points):
    """Validate a ``trajectory_msgs/JointTrajectory`` and return :class:`JointPoints`.

    Joints are matched by name; velocities and accelerations must be given in every point or in
    none. Positions are not limit-checked here (see :func:`check_positions`).
    """
    points = msg.points
    _check_count(points, max_points)
    idx = joint_order(msg.joint_names, expected_names)
    width = len(msg.joint_names)
    q = _field(points, 'positions', width, optional=False)[:, idx]
    qd = _field(points, 'velocities', width, optional=True)
    qdd = _field(points, 'accelerations', width, optional=True)
    t = _times(points)
    return JointPoints(
        t, q, None if qd is None else qd[:, idx], None if qdd is None else qdd[:, idx]
    )


def _cdr_field(traj, k, width, optional):
    """:func:`_field` on a parsed CDR message: the same checks, the same reasons."""
    have = traj.widths[k]
    if optional and have == 0:
        return None
    if have != width:
        counts = traj.counts[:, k]
        i = int(np.flatnonzero(counts != width)[0])
        _length_error(i, cdr.FIELDS[k], int(counts[i]), width, optional)
    return _check_finite(traj.field(k), cdr.FIELDS[k])


def parse_joint_trajectory_cdr(traj, expected_names, max_points):
    """:func:`parse_joint_trajectory` on a :class:`~pt1300_dynamics.ros.cdr.JointTrajectoryCdr`.

    The node's ``raw=True`` path: the same checks in the same order with the same reasons as
    for the deserialized message, on arrays read straight from the bytes.
    """
    _check_count(traj, max_points)
    idx = joint_order(traj.joint_names, expected_names)
    width = len(traj.joint_names)
    q = _cdr_field(traj, 0, width, optional=False)[:, idx]
    qd = _cdr_field(traj, 1, width, optional=True)
    qdd = _cdr_field(traj, 2, width, optional=True)
    t = _check_times(traj.tfs_sec + traj.tfs_nanosec * 1e-9)
    return JointPoints(
        t, q, None if qd is None else qd[:, idx], None if qdd is None else qdd[:, idx]
    )


def yaw_from_quaternion(x, y, z, w, tilt_tol=1e-6):
    """Yaw (rad) of a rotation about z; raise :class:`InputError` if it tilts the tool.

    The PT1300 keeps its flange level (4 axes): a roll or pitch is not reachable.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise InputError('not_finite', f'rotation is not a quaternion: {[x, y, z, w]}')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    if math.hypot(x, y) > tilt_tol:
        raise InputError(
            'unreachable', 'rotation tilts the tool (roll/pitch); the PT1300 TCP only yaws about z'
        )
    return 2.0 * math.atan2(z, w)


def parse_cartesian_trajectory(robot, msg, max_points, branch):
    """``trajectory_msgs/MultiDOFJointTrajectory`` of the TCP -> :class:`JointPoints` via IK.

    One transform per point (``joint_names`` has one entry, the TCP, any name). Translation and
    yaw go through closed-form IK; twists (linear xyz, angular z) and accelerations, when every
    point has them, through ``qd = J^-1 xd`` and ``qdd = J^-1 (xdd - Jdot qd)``.
    """
    points = msg.points
    n = _check_count(points, max_points)
    if len(msg.joint_names) != 1:
        raise InputError(
            'joint_names', f'expected one joint name (the TCP), got {list(msg.joint_names)}'
        )
    for i, p in enumerate(points):
        if len(p.transforms) != 1:
            raise InputError(
                'array_length', f'point {i}: {len(p.transforms)} transforms, expected 1'
            )
    pose = np.empty((n, 4))
    for i, p in enumerate(points):
        tr = p.transforms[0].translation
        r = p.transforms[0].rotation
        pose[i, :3] = tr.x, tr.y, tr.z
        if not np.all(np.isfinite(pose[i, :3])):
            raise InputError('not_finite', f'point {i}: translation has NaN or inf')
        try:
            pose[i, 3] = yaw_from_quaternion(r.x, r.y, r.z, r.w)
        except InputError as exc:
            raise InputError(exc.kind, f'point {i}: {exc}') from None
    xd = _twists(points, 'velocities')
    xdd = _twists(points, 'accelerations')
    t = _times(points)
    ik = pt.inverse_kinematics(robot, pose, branch=branch)
    if not np.all(ik.success):
        i = int(np.flatnonzero(~ik.success)[0])
        raise InputError(
            'unreachable', f'point {i} {np.round(pose[i], 6).tolist()}: {ik.reason[i]}'
        )
    q = ik.q
    q[:, 3] = np.unwrap(q[:, 3])  # the wrist stays continuous across the yaw wrap
    qd = qdd = None
    if xd is not None:
        qd, singular = pt.joint_velocity(robot, q, xd)
        if xdd is not None:
            qdd, sing_a = pt.joint_acceleration(robot, q, np.nan_to_num(qd), xdd)
            singular = singular | sing_a
        if np.any(singular):
            i = int(np.flatnonzero(singular)[0])
            raise InputError('unreachable', f'point {i}: at a kinematic singularity')
    return JointPoints(t, q, qd, qdd)


def _twists(points, attr):
    lengths = {len(getattr(p, attr)) for p in points}
    if lengths == {0}:
        return None
    if lengths != {1}:
        i = next(i for i, p in enumerate(points) if len(getattr(p, attr)) != 1)
        raise InputError(
            'array_length',
            f'point {i}: {len(getattr(points[i], attr))} {attr}, expected 1 in every point or none',
        )
    out = np.array(
        [
            [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.z]
            for tw in (getattr(p, attr)[0] for p in points)
        ],
        dtype=float,
    )
    if not np.all(np.isfinite(out)):
        i = int(np.flatnonzero(~np.all(np.isfinite(out), axis=1))[0])
        raise InputError('not_finite', f'point {i}: {attr} has NaN or inf')
    return out


def check_positions(robot, q):
    """Raise :class:`InputError` (``limits``) at the first point outside the joint limits.

    The core's :func:`pt1300_dynamics.check_joint_limits` decides and words the reason; in front
    of it, a vectorised comparison with the same limits passes the common case (every point
    inside) without building the core's per-point reason strings (~25 us for one setpoint).
    """
    lim = robot.limits
    elbow = q[..., 2] - q[..., 1]
    inside = (
        ((q >= lim.position_lower) & (q <= lim.position_upper)).all(axis=-1)
        & (elbow >= lim.elbow_lower)
        & (elbow <= lim.elbow_upper)
    )
    if inside.all():
        return
    ok, reason = pt.check_joint_limits(robot, q)
    if not np.all(ok):
        i = int(np.flatnonzero(~np.atleast_1d(ok))[0])
        raise InputError('limits', f'point {i}: {np.atleast_1d(reason)[i]}')


# ------------------------------------------------------------------------------ messages whole
class Header(NamedTuple):
    """An input message's header values (``std_msgs/Header`` without ROS)."""

    sec: int
    nanosec: int
    frame_id: str

    @classmethod
    def of(cls, header):
        return cls(int(header.stamp.sec), int(header.stamp.nanosec), str(header.frame_id))

    def is_zero(self):
        return self.sec == 0 and self.nanosec == 0


class Input(NamedTuple):
    """A checked trajectory message.

    ``points`` in the node's joint order (rates None where the message has none); ``tfs``: the
    raw path's ``time_from_start`` (sec, nanosec) integer arrays, kept so that an answer at the
    same points carries them bit for bit; ``msg``: the message (message path), whose points an
    answer at the same points may reuse.
    """

    header: Header
    points: JointPoints
    tfs: tuple = None
    msg: object = None


def _check_stamp(sec):
    if sec < 0:
        raise InputError('time', f'header.stamp is negative: {sec} s')


def joint_trajectory(msg, settings):
    """Checks 2-7 and 9 of a ``trajectory_msgs/JointTrajectory``; returns :class:`Input`."""
    _check_stamp(msg.header.stamp.sec)
    points = parse_joint_trajectory(msg, settings.names, settings.max_points)
    check_positions(settings.robot, points.q)
    return Input(Header.of(msg.header), points, None, msg)


def joint_trajectory_bytes(data, settings, parsed=None):
    """Checks 1-7 and 9 of serialized JointTrajectory bytes; returns :class:`Input`.

    The same checks in the same order with the same reasons as :func:`joint_trajectory`, on
    arrays read straight from the bytes (``parsed``: the bytes already parsed).
    """
    if parsed is None:
        try:
            parsed = cdr.parse_joint_trajectory(data, settings.max_points)
        except cdr.TooManyPointsError as exc:
            _check_stamp(exc.header[0])
            raise InputError(
                'too_many_points',
                f'trajectory has {exc.count} points, max_points is {settings.max_points}',
            ) from None
        except cdr.CdrError as exc:
            raise InputError('malformed', str(exc)) from None
    _check_stamp(parsed.stamp_sec)
    points = parse_joint_trajectory_cdr(parsed, settings.names, settings.max_points)
    check_positions(settings.robot, points.q)
    return Input(
        Header(parsed.stamp_sec, parsed.stamp_nanosec, parsed.frame_id),
        points,
        (parsed.tfs_sec, parsed.tfs_nanosec),
    )


class Setpoints(NamedTuple):
    """Checked one-point messages of a stream, many at once (:class:`SetpointReader`).

    ``rows``: their indices in the list read; ``sec``, ``nanosec``: their header stamps;
    ``frame_id``: theirs (one layout, one frame); ``points``: t = time_from_start (m floats),
    q, qd, qdd (m rows of 4 floats) in the node's joint order (rates None when the messages
    have none). All are Python lists, not arrays: a pass usually holds one or a few
    setpoints, where numpy's per-call overhead would cost several times their arithmetic
    (:func:`pt1300_dynamics.inverse_dynamics_rows` answers them as rows).
    """

    rows: list
    sec: list
    nanosec: list
    frame_id: str
    points: JointPoints


class SetpointReader:
    """Checks 1-7 and 9 of many one-point JointTrajectory bytes at once, by their layout.

    A stream's setpoints repeat the layout of the first one (:func:`cdr.setpoint_layout`): a
    message laid out as one that passed every check has passed the checks of its names, counts
    and array lengths too, so only its stamp, values and time are left to check, row by row
    (``_row_check``). The node :meth:`learn` s the layout of each accepted setpoint it parsed
    whole (a few are kept); :meth:`read` returns what passes, and every other message (another
    layout, or any check failed) is left for :func:`joint_trajectory_bytes`, which words the
    reason.
    """

    KEEP = 4

    def __init__(self):
        self._layouts = []

    def learn(self, parsed):
        """Remember the layout of ``parsed`` (a :class:`cdr.JointTrajectoryCdr`, accepted)."""
        if len(parsed) != 1 or any(
            cdr.read_setpoints(lay, [parsed.data]) for lay, _ in self._layouts
        ):
            return
        self._layouts = [(cdr.setpoint_layout(parsed), {})] + self._layouts[: self.KEEP - 1]

    def read(self, messages, settings):
        """The messages (bytes) that pass, as a list of :class:`Setpoints` (one per layout)."""
        out = []
        left = list(range(len(messages)))
        for lay, checks in self._layouts:
            whole = len(left) == len(messages)  # the row numbers are then the messages'
            got = cdr.read_setpoints(lay, messages if whole else [messages[i] for i in left])
            if got is None:
                continue
            rows = got.rows if whole else [left[r] for r in got.rows]
            if len(rows) < len(left):
                taken = set(rows)
                left = [i for i in left if i not in taken]
            else:
                left = []
            lim = settings.robot.limits  # held in the cache: its identity is the key
            if checks.get('for') != (settings.names, lim):
                try:
                    checks['check'] = _row_check(lay, settings)
                except InputError:  # names that are not the node's: one by one
                    continue
                checks['for'] = (settings.names, lim)
            passed = checks['check'](got.numbers)
            if passed is not None:
                out.append(
                    passed._replace(rows=[rows[r] for r in passed.rows], frame_id=lay.frame_id)
                )
            if not left:
                break
        return out


def _row_check(layout, settings):
    """The checks of messages with ``layout`` for ``settings``: table rows -> Setpoints.

    Checks 2, 6, 7 and 9 per row on Python floats (a few microseconds a row, where numpy's
    per-call overhead would cost more than the checks for the one or few rows of a pass), then
    the passing rows as arrays in the node's joint order.
    """
    idx = [int(j) for j in joint_order(layout.joint_names, settings.names)]
    cols, col = [], 2  # first column of each field in the table
    for w in layout.widths:
        cols.append(col if w else None)
        col += w
    n_cols = col + 2
    q_cols = [cols[0] + j for j in idx]
    rate_cols = [None if cols[k] is None else [cols[k] + j for j in idx] for k in (1, 2)]
    lim = settings.robot.limits
    bounds = list(zip(q_cols, lim.position_lower.tolist(), lim.position_upper.tolist()))
    e_lo, e_hi = float(lim.elbow_lower), float(lim.elbow_upper)
    q2, q3 = q_cols[1], q_cols[2]
    finite = math.isfinite

    def passes(row):
        return (
            row[0] >= 0
            and row[n_cols - 2] >= 0
            and all(map(finite, row))
            and all(lo <= row[c] <= hi for c, lo, hi in bounds)
            and e_lo <= row[q3] - row[q2] <= e_hi
        )

    q_of = operator.itemgetter(*q_cols)
    rates_of = [None if c is None else operator.itemgetter(*c) for c in rate_cols]

    def check(numbers):
        keep = [i for i, row in enumerate(numbers) if passes(row)]
        if not keep:
            return None
        rows = numbers if len(keep) == len(numbers) else [numbers[i] for i in keep]
        return Setpoints(
            keep,
            [row[0] for row in rows],
            [row[1] for row in rows],
            '',
            JointPoints(
                [row[n_cols - 2] + row[n_cols - 1] * 1e-9 for row in rows],
                [q_of(row) for row in rows],
                *(None if get is None else [get(row) for row in rows] for get in rates_of),
            ),
        )

    return check


def cartesian_trajectory(msg, settings):
    """Checks 2-9 of a ``MultiDOFJointTrajectory`` of the TCP; returns :class:`Input`."""
    _check_stamp(msg.header.stamp.sec)
    points = parse_cartesian_trajectory(settings.robot, msg, settings.max_points, settings.branch)
    check_positions(settings.robot, points.q)
    return Input(Header.of(msg.header), points)


def checked_torque_rows(robot, q, qd, qdd):
    """:func:`checked_torques` of m states as rows of floats (``inverse_dynamics_rows``)."""
    with np.errstate(over='ignore', invalid='ignore'):  # see checked_torques
        effort = pt.inverse_dynamics_rows(robot, q, qd, qdd)
    finite = math.isfinite
    for i, row in enumerate(effort.total):
        if not all(map(finite, row)):
            raise _not_finite(i)
    return effort


def _not_finite(i):
    return InputError(
        'not_finite', f'point {i}: the torque is not finite (velocities or accelerations too large)'
    )


def checked_torques(robot, q, qd, qdd, payload_mass=None, effort=None):
    """The core's inverse dynamics (or ``effort`` already computed), refused unless finite.

    Finite but huge rates overflow the dynamics: the refusal (``not_finite``) says so, so
    numpy's overflow warnings are silenced here (``np.errstate`` is per thread) instead of
    reaching stderr.
    """
    if effort is None:
        with np.errstate(over='ignore', invalid='ignore'):
            effort = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload_mass)
    finite = np.isfinite(effort.total)
    if not finite.all():
        raise _not_finite(int(np.flatnonzero(~finite.reshape(-1, 4).all(axis=1))[0]))
    return effort


# ------------------------------------------------------------------------------ service requests
def joint_vector(names, values, expected, what):
    """Values in ``expected`` joint order from a (names, values) pair; empty names: that order."""
    values = np.asarray(values, dtype=float)
    if len(names) == 0:
        if values.shape != (4,):
            raise InputError(
                'array_length',
                f'{what}: expected 4 values in the order {list(expected)}, got {values.size}',
            )
        out = values
    else:
        idx = joint_order(names, expected)
        if values.shape != (len(names),):
            raise InputError('array_length', f'{what}: {values.size} values for {len(names)} names')
        out = values[idx]
    if not np.all(np.isfinite(out)):
        raise InputError('not_finite', f'{what} has NaN or inf')
    return out


def request_state(state, acceleration, expected):
    """``q, qd, qdd`` in ``expected`` order from a request's JointState and accelerations.

    Empty velocity or acceleration arrays mean zero (a static request).
    """
    q = joint_vector(state.name, state.position, expected, 'state.position')
    qd = (
        np.zeros(4)
        if len(state.velocity) == 0
        else joint_vector(state.name, state.velocity, expected, 'state.velocity')
    )
    qdd = (
        np.zeros(4)
        if len(acceleration) == 0
        else joint_vector(state.name, acceleration, expected, 'acceleration')
    )
    return q, qd, qdd


def payload_override(override, mass, payload_max):
    """The request's payload mass (kg) if it overrides the node's, else None."""
    if not override:
        return None
    reason = parameters.check('payload_mass', float(mass), high=payload_max)
    if reason:
        raise InputError('payload', reason)
    return float(mass)


def branch_of(branch, default):
    """The request's IK branch ('' -> ``default``)."""
    branch = branch or default
    if branch not in pt.BRANCHES:
        raise InputError('branch', f'branch must be one of {pt.BRANCHES}, got {branch!r}')
    return branch


def line_request(request, default_branch, payload_max):
    """Start and goal poses, IK branch and payload of a PlanMove or FastestMove request."""
    s, g = request.start, request.goal
    return (
        [s.x, s.y, s.z, request.start_yaw],
        [g.x, g.y, g.z, request.goal_yaw],
        branch_of(request.branch, default_branch),
        payload_override(request.override_payload, request.payload_mass, payload_max),
    )


def check_plan_size(duration, dt, max_plan_samples):
    """Refuse a plan of more than ``max_plan_samples`` before the core allocates it."""
    if math.isfinite(duration) and math.isfinite(dt) and duration > 0.0 and dt > 0.0:
        n = duration / dt + 1.0
        if n > max_plan_samples:
            raise InputError(
                'too_many_points',
                f'duration {duration:g} s at sample_period '
                f'{dt:g} s gives ~{n:.3g} samples, more than '
                f'max_plan_samples {max_plan_samples}',
            )
