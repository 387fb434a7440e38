"""Every check of the node's input, top to bottom: one table for trajectories, then requests.

ROS-free: messages are read by attribute, so every rule is tested with plain objects.

**Trajectories** (``trajectory_msgs/JointTrajectory``): one ordered table of :class:`Rule`
rows, applied alike to a message object and to its wire bytes (both are read through a
*trajectory view*: :func:`~pt1300_dynamics.control.jtc.trajectory_view` of a message, or
:class:`pt1300_dynamics.io.cdr.JointTrajectoryCdr` of the bytes). First every refusal of the
consuming controller (:data:`~pt1300_dynamics.control.jtc.JTC_RULES`, under its configured
parameters: what a JTC would drop, the node drops too, with the same reason), then what a JTC
accepts but executes badly (:data:`~pt1300_dynamics.control.jtc.EXTRA_RULES`), then the
node's own (:data:`NODE_RULES`): rates in every point or none, every value finite, joint and
elbow limits. Partial goals (``allow_partial_joints_goal``) take the missing joints from the
latest measured state. After the table: the torques finite, the resampled trajectory within
``max_points`` (while computing).

**Cartesian trajectories** (``MultiDOFJointTrajectory`` of the TCP): counts, one name, one
transform per point, finite values, time, the pose reachable and not tilted (``tool0`` as TF
has it, z down), then the joint limits.

Every refusal raises :class:`InputError`, whose ``kind`` (:data:`KINDS`) names the class of
fault; the node counts refusals and rate-limits its log by kind. A refused message changes
nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.interpolation import JointPoints
from ..core.kinematics import (
    BRANCHES,
    check_joint_limits,
    inverse_kinematics,
    joint_acceleration,
    joint_velocity,
    tool0_yaw,
)
from ..core.model import Payload, Robot, payload_from_moments
from .jtc import (
    EXTRA_RULES,
    JTC_RULES,
    Rule,
    TrajectoryView,
    fill_partial_goal,
    validate_trajectory,
)
from .jtc import KINDS as JTC_KINDS

__all__ = [
    'KINDS',
    'InputError',
    'Header',
    'Input',
    'NODE_RULES',
    'plain_setpoint',
    'CONTROLLER_ONLY',
    'trajectory_rules',
    'joint_trajectory',
    'cartesian_trajectory',
    'check_positions',
    'tool0_yaw_of',
    'checked_torque_rows',
    'joint_vector',
    'request_state',
    'payload_override',
    'payload_request',
    'branch_of',
    'line_request',
    'check_plan_size',
]

# Input fault classes, as counted in the node's diagnostics (JTC's first).
KINDS = tuple(JTC_KINDS) + (
    'malformed',
    'too_many_points',
    'not_finite',
    'unreachable',
    'limits',
    'no_measured_state',
    'payload',
    'branch',
    'superseded',
    'internal',
)
NS = 1_000_000_000


class InputError(ValueError):
    """An input the node refuses as a whole; ``kind`` is one of :data:`KINDS`."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class Header(NamedTuple):
    """An input message's header values (``std_msgs/Header`` without ROS)."""

    sec: int
    nanosec: int
    frame_id: str

    @property
    def ns(self) -> int:
        return self.sec * NS + self.nanosec

    def is_zero(self) -> bool:
        return self.sec == 0 and self.nanosec == 0


class Input(NamedTuple):
    """A checked trajectory message.

    ``points`` in the node's joint order (rates None where the message has none); ``tfs``: the
    message's ``time_from_start`` (sec, nanosec) integer arrays, kept so that an answer at the
    same points carries them bit for bit.
    """

    header: Header
    points: JointPoints
    tfs: tuple = None


# ------------------------------------------------------------------------------ the node's rows
def _rates_everywhere(traj, config, now_ns):
    counts = np.asarray(traj.counts)
    for k, name in ((1, 'velocities'), (2, 'accelerations')):
        have = counts[:, k] != 0
        if have.any() and not have.all():
            i = int(np.flatnonzero(have != have[0])[0])
            return i, (
                f'point {i}: {name} in some points but not in all (the node fills missing '
                'rates along the whole trajectory: give them in every point or in none)'
            )
    return None


def _finite(traj, config, now_ns):
    for k, name in enumerate(('positions', 'velocities', 'accelerations', 'effort')):
        values = traj.field(k)
        if isinstance(values, np.ndarray):
            if values.size and not np.isfinite(values).all():
                i = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
                return i, f'point {i}: {name} has NaN or inf'
        else:
            for i, v in enumerate(values):
                if not np.isfinite(v).all():
                    return i, f'point {i}: {name} has NaN or inf'
    return None


NODE_RULES = (
    Rule(
        'array_length',
        'velocities and accelerations each in every point or in none',
        _rates_everywhere,
        per_point=True,
        jtc=False,
    ),
    Rule('not_finite', 'every value finite', _finite, per_point=True, jtc=False),
)


# What the controller refuses of a trajectory it is to execute, not of a message's form: a
# setpoint (one point, answered on the state topics) is never sent to it.
CONTROLLER_ONLY = ('not_at_rest', 'stale_stamp', 'effort_interface')


def trajectory_rules(setpoint: bool = False) -> tuple[Rule, ...]:
    """The whole table for a JointTrajectory, in order (the joint limits follow it).

    A setpoint's table leaves out :data:`CONTROLLER_ONLY`: its answer goes to the state
    topics, not to the controller (a stream's stamps lie in the past by their latency).
    """
    table = JTC_RULES + EXTRA_RULES + NODE_RULES
    return tuple(r for r in table if r.kind not in CONTROLLER_ONLY) if setpoint else table


_TABLES = {False: trajectory_rules(False), True: trajectory_rules(True)}


def _measured_positions(settings, measured, names):
    if measured is None:
        missing = [n for n in settings.names if n not in names]
        raise InputError(
            'no_measured_state',
            f'partial goal without joint(s) {missing}: no measured joint state has arrived yet '
            'to take them from (measured_joint_states_topic)',
        )
    return measured


def plain_setpoint(traj: object, settings: object) -> bool:
    """True if the one-point ``traj`` passes the whole setpoint table: see :func:`_plain_fields`."""
    return _plain_fields(traj, settings) is not None


def _plain_fields(traj, settings):
    """The four fields of a one-point ``traj`` if it passes the whole setpoint table, or None.

    The stream's every message: the node's joint names in its order (the controller's joints,
    none twice), a stamp rclcpp can hold, a position per joint, velocities, accelerations and
    effort each one per joint or none (accelerations only with velocities), every value finite.
    None says only that the table must decide (and word the refusal): it is the table's
    verdict, in a tenth of its time (a setpoint's largest cost), never a different one
    (test_rules.py draws setpoints of every shape and holds the two to it).
    """
    names = tuple(traj.joint_names)
    config = settings.controller
    w = len(names)
    if (
        names != tuple(settings.names)
        or w != config.dof
        or len(set(names)) != w
        or not all(name in config.joints for name in names)
        or int(traj.stamp_sec) < 0
    ):
        return None
    c0, c1, c2, c3 = np.asarray(traj.counts[0]).tolist()
    if c0 != w or c1 not in (0, w) or c2 not in (0, c1) or c3 not in (0, w):
        return None
    fields = [traj.field(k) for k in range(4)]
    finite = math.isfinite  # on 4 floats, a fifth of numpy's isfinite(...).all()
    return fields if all(all(map(finite, f.ravel().tolist())) for f in fields) else None


def joint_trajectory(
    traj: object, settings: object, now_ns: int, measured: npt.ArrayLike | None = None
) -> Input:
    """The whole table on a trajectory view; returns :class:`Input` in the node's joint order.

    Parameters
    ----------
    traj : trajectory view
        A ``JointTrajectoryCdr`` of the bytes, or ``trajectory_view(msg)`` of a message.
    settings : pt1300_dynamics.control.server.Settings
        The robot (limits), names, max_points and the consuming controller.
    now_ns : int or None
        The node's clock at receipt (a non-zero stamp must not end before it); a one-point
        message does not read it (a setpoint is not held to that rule: CONTROLLER_ONLY).
    measured : array_like (4,), optional
        The latest measured joint positions in the node's order: what a partial goal's missing
        joints take (refused while there is none).
    """
    n = len(traj.counts)
    if n > settings.max_points:
        raise InputError(
            'too_many_points', f'trajectory has {n} points, max_points is {settings.max_points}'
        )
    plain = _plain_fields(traj, settings) if n == 1 else None
    if plain is None:
        refusal = validate_trajectory(traj, settings.controller, now_ns, rules=_TABLES[n == 1])
        if refusal is not None:
            raise InputError(refusal.kind, str(refusal))
    names = list(traj.joint_names)
    if plain is not None:
        q, qd, qdd = plain[:3]
    elif names == list(settings.names):
        q, qd, qdd = (np.asarray(traj.field(k), dtype=float) for k in range(3))
    else:  # another order, or a partial goal: JTC's fill and sort into the node's order
        fill = np.full(4, np.nan)
        if len(names) < len(settings.names):
            fill = np.asarray(_measured_positions(settings, measured, names), dtype=float)
        local = fill_partial_goal(traj, settings.names, fill)
        q, qd, qdd = local.positions, local.velocities, local.accelerations
        has = local.has
        qd = qd if has[:, 1].any() else np.empty((n, 0))
        qdd = qdd if has[:, 2].any() else np.empty((n, 0))
    check_positions(settings.robot, q)
    tfs_sec = np.asarray(traj.tfs_sec, dtype=np.int64)
    tfs_nanosec = np.asarray(traj.tfs_nanosec, dtype=np.int64)
    t = tfs_sec + tfs_nanosec * 1e-9
    points = JointPoints(t, q, qd if qd.size else None, qdd if qdd.size else None)
    header = Header(int(traj.stamp_sec), int(traj.stamp_nanosec), str(traj.frame_id))
    return Input(header, points, (tfs_sec, tfs_nanosec))


def check_positions(robot: Robot, q: np.ndarray) -> None:
    """Raise :class:`InputError` (``limits``) at the first point outside the joint limits.

    The core's :func:`~pt1300_dynamics.core.kinematics.check_joint_limits` words the reason; a
    vectorised comparison in front of it passes the common case without building the core's
    per-point reason strings.
    """
    lim = robot.limits
    if len(q) == 1:  # a setpoint: comparisons of floats, a tenth of six array operations
        row = q[0].tolist()
        elbow = row[2] - row[1]
        lo, hi = lim.position_lower.tolist(), lim.position_upper.tolist()
        if lim.elbow_lower <= elbow <= lim.elbow_upper and all(
            a <= x <= b for a, x, b in zip(lo, row, hi)
        ):
            return
    elbow = q[..., 2] - q[..., 1]
    inside = (
        ((q >= lim.position_lower) & (q <= lim.position_upper)).all(axis=-1)
        & (elbow >= lim.elbow_lower)
        & (elbow <= lim.elbow_upper)
    )
    if inside.all():
        return
    ok, reason = check_joint_limits(robot, q)
    if not np.all(ok):
        i = int(np.flatnonzero(~np.atleast_1d(ok))[0])
        raise InputError('limits', f'point {i}: {np.atleast_1d(reason)[i]}')


def checked_torque_rows(total: Iterable[Sequence[float]]) -> None:
    """Raise :class:`InputError` (``not_finite``) at the first row of torques not finite.

    ``total``: rows of 4 floats or an (n, 4) array. Finite but huge rates overflow the
    dynamics: the refusal says so (callers compute under ``np.errstate``).
    """
    if isinstance(total, np.ndarray):  # a trajectory's: one pass; the first bad row worded
        bad = ~np.isfinite(total).all(axis=-1)
        total = total[: int(np.argmax(bad)) + 1] if bad.any() else ()
    finite = math.isfinite
    for i, row in enumerate(total):
        if not all(map(finite, row)):
            raise InputError(
                'not_finite',
                f'point {i}: the torque is not finite (velocities or accelerations too large)',
            )


# ------------------------------------------------------------------------------ Cartesian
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
    t = np.fromiter(
        (p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points),
        float,
        len(points),
    )
    if t[0] < 0.0:
        raise InputError('time', f'time_from_start of point 0 is negative: {t[0]:.9f} s')
    steps = np.diff(t)
    if not np.all(steps > 0.0):
        i = int(np.flatnonzero(~(steps > 0.0))[0])
        raise InputError(
            'time',
            f'time_from_start not strictly increasing at point {i + 1}: '
            f'{t[i + 1]:.9f} s after {t[i]:.9f} s',
        )
    return t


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


def tool0_yaw_of(x: float, y: float, z: float, w: float, tilt_tol: float = 1e-6) -> float:
    """The TCP yaw of a ``tool0`` orientation (z out of the flange, down, as TF has it).

    Raises :class:`InputError`: ``not_finite`` for something that is not a quaternion,
    ``unreachable`` (with the tilt) when the tool's z axis is not straight down: the PT1300
    keeps its flange level.
    """
    yaw, tilt = (float(v) for v in tool0_yaw([x, y, z, w]))
    if not math.isfinite(yaw) or not math.isfinite(tilt):
        raise InputError('not_finite', f'rotation is not a quaternion: {[x, y, z, w]}')
    if tilt > tilt_tol:
        hint = (
            ' (a z-up tool frame: give tool0 as TF has it, z down, i.e. (-sin(yaw/2), '
            'cos(yaw/2), 0, 0))'
            if tilt > math.pi - 1e-3
            else ''
        )
        raise InputError(
            'unreachable',
            f"rotation tilts tool0's z axis {math.degrees(tilt):.3g} deg from straight down"
            f'{hint}; the PT1300 keeps its flange level and only yaws',
        )
    return yaw


def _controller_refusal(msg, settings, now_ns, q, qd):
    """What the consuming controller refuses of the trajectory a Cartesian one becomes.

    The rules of the table that only the controller holds a trajectory to (a stamp that ends in
    the past, a last point with velocity), on the joint points the IK gave.
    """
    n = len(q)
    pts = [_JointPoint(q[i].tolist(), [] if qd is None else qd[i].tolist()) for i in range(n)]
    counts = np.zeros((n, 4), dtype=np.int64)
    counts[:, 0] = 4
    counts[:, 1] = 0 if qd is None else 4
    view = TrajectoryView(
        int(msg.header.stamp.sec),
        int(msg.header.stamp.nanosec),
        list(settings.names),
        counts,
        np.fromiter((p.time_from_start.sec for p in msg.points), np.int64, n),
        np.fromiter((p.time_from_start.nanosec for p in msg.points), np.int64, n),
        pts,
    )
    table = [r for r in JTC_RULES if r.kind in ('not_at_rest', 'stale_stamp')]
    refusal = validate_trajectory(view, settings.controller, now_ns, rules=table)
    if refusal is not None:
        raise InputError(refusal.kind, str(refusal))


class _JointPoint(NamedTuple):
    positions: list
    velocities: list
    accelerations: tuple = ()
    effort: tuple = ()


def cartesian_trajectory(msg: object, settings: object, now_ns: int | None = None) -> Input:
    """Every check of a ``MultiDOFJointTrajectory`` of ``tool0``; returns :class:`Input`.

    One transform per point (``joint_names`` has one entry, the TCP, any name). Translation and
    yaw go through closed-form IK; twists (linear xyz, angular z) and accelerations, when every
    point has them, through ``qd = J^-1 xd`` and ``qdd = J^-1 (xdd - Jdot qd)``. With
    ``now_ns`` (the node's clock at receipt), a trajectory of two points or more is also held
    to what the consuming controller refuses (:data:`CONTROLLER_ONLY`: a stamp that ends in
    the past, a last point with velocity), as a joint trajectory is.
    """
    if msg.header.stamp.sec < 0:
        raise InputError('time', f'header.stamp is negative: {msg.header.stamp.sec} s')
    points = msg.points
    n = _check_count(points, settings.max_points)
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
        tr, r = p.transforms[0].translation, p.transforms[0].rotation
        pose[i, :3] = tr.x, tr.y, tr.z
        if not np.all(np.isfinite(pose[i, :3])):
            raise InputError('not_finite', f'point {i}: translation has NaN or inf')
        try:
            pose[i, 3] = tool0_yaw_of(r.x, r.y, r.z, r.w)
        except InputError as exc:
            raise InputError(exc.kind, f'point {i}: {exc}') from None
    xd, xdd = _twists(points, 'velocities'), _twists(points, 'accelerations')
    t = _times(points)
    robot = settings.robot
    ik = inverse_kinematics(robot, pose, branch=settings.branch)
    if not np.all(ik.success):
        i = int(np.flatnonzero(~ik.success)[0])
        raise InputError(
            'unreachable', f'point {i} {np.round(pose[i], 6).tolist()}: {ik.reason[i]}'
        )
    q = ik.q
    q[:, 3] = np.unwrap(q[:, 3])  # the wrist stays continuous across the yaw wrap
    qd = qdd = None
    if xd is not None:
        qd, singular = joint_velocity(robot, q, xd)
        if xdd is not None:
            qdd, sing_a = joint_acceleration(robot, q, np.nan_to_num(qd), xdd)
            singular = singular | sing_a
        if np.any(singular):
            i = int(np.flatnonzero(singular)[0])
            raise InputError('unreachable', f'point {i}: at a kinematic singularity')
    if n >= 2 and now_ns is not None:
        _controller_refusal(msg, settings, now_ns, q, qd)
    check_positions(robot, q)
    h = msg.header
    return Input(
        Header(int(h.stamp.sec), int(h.stamp.nanosec), str(h.frame_id)), JointPoints(t, q, qd, qdd)
    )


# ------------------------------------------------------------------------------ service requests
def _joint_order(names, expected):
    names = list(names)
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
    return [names.index(n) for n in expected]


def joint_vector(
    names: Sequence[str], values: npt.ArrayLike, expected: Sequence[str], what: str
) -> np.ndarray:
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
        idx = _joint_order(names, expected)
        if values.shape != (len(names),):
            raise InputError('array_length', f'{what}: {values.size} values for {len(names)} names')
        out = values[idx]
    if not np.all(np.isfinite(out)):
        raise InputError('not_finite', f'{what} has NaN or inf')
    return out


def request_state(
    state: object, acceleration: Sequence[float], expected: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _check_mass(mass, payload_max):
    if not (math.isfinite(mass) and 0.0 <= mass <= payload_max):
        raise InputError(
            'payload',
            f'payload_mass must be a finite number in [0, {payload_max:g}], got {mass!r}',
        )
    return mass


def payload_override(override: bool, mass: float, payload_max: float) -> float | None:
    """The request's payload mass (kg) if it overrides the node's, else None."""
    return _check_mass(float(mass), payload_max) if override else None


def payload_request(inertia: object, payload_max: float) -> Payload:
    """A :class:`~pt1300_dynamics.core.model.Payload` from a ``geometry_msgs/Inertia``."""
    _check_mass(float(inertia.m), payload_max)
    c = inertia.com
    try:
        return payload_from_moments(
            inertia.m,
            [c.x, c.y, c.z],
            inertia.ixx,
            inertia.ixy,
            inertia.ixz,
            inertia.iyy,
            inertia.iyz,
            inertia.izz,
        )
    except ValueError as exc:
        raise InputError('payload', str(exc)) from None


def branch_of(branch: str, default: str) -> str:
    """The request's IK branch ('' -> ``default``)."""
    branch = branch or default
    if branch not in BRANCHES:
        raise InputError('branch', f'branch must be one of {BRANCHES}, got {branch!r}')
    return branch


def line_request(request: object, default_branch: str, payload_max: float) -> tuple:
    """Start and goal poses, IK branch and payload of a PlanMove or FastestMove request."""
    s, g = request.start, request.goal
    return (
        [s.x, s.y, s.z, request.start_yaw],
        [g.x, g.y, g.z, request.goal_yaw],
        branch_of(request.branch, default_branch),
        payload_override(request.override_payload, request.payload_mass, payload_max),
    )


def check_plan_size(duration: float, dt: float, max_plan_samples: int) -> None:
    """Refuse a plan of more than ``max_plan_samples`` before the core allocates it."""
    if math.isfinite(duration) and math.isfinite(dt) and duration > 0.0 and dt > 0.0:
        n = duration / dt + 1.0
        if n > max_plan_samples:
            raise InputError(
                'too_many_points',
                f'duration {duration:g} s at sample_period {dt:g} s gives ~{n:.3g} samples, more '
                f'than max_plan_samples {max_plan_samples}',
            )
