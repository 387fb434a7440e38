"""JTC's trajectory: partial goals, local joint order, and ``Trajectory::sample``.

Follows ``fill_partial_goal`` / ``sort_to_local_joint_order`` of
``src/joint_trajectory_controller.cpp`` and ``src/trajectory.cpp`` (``sample``,
``interpolate_between_points``, ``deduce_from_derivatives``, ``set_point_before_trajectory_msg``)
at the commit named in :mod:`pt1300_dynamics.control.jtc`, read, not copied.

Times are integer nanoseconds, as JTC's ``rclcpp::Time`` / ``rclcpp::Duration``: segments are
found by integer comparison, and a segment's elapsed and total times enter the polynomials as
``ns / 1e9`` seconds (``Duration::seconds``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    'FIELDS',
    'Point',
    'LocalTrajectory',
    'MessageArrays',
    'message_arrays',
    'fill_partial_goal',
    'Sampled',
    'Trajectory',
    'JtcSample',
    'jtc_sample',
]

FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
_NS = 1_000_000_000


class Point(NamedTuple):
    """A ``JointTrajectoryPoint`` of the controller's joints: (dof,) arrays, None where empty."""

    positions: np.ndarray | None = None
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None
    effort: np.ndarray | None = None


class LocalTrajectory(NamedTuple):
    """A trajectory as JTC runs it: every joint, in the controller's joint order.

    ``has[i, k]``: point ``i`` carries field ``FIELDS[k]`` (JTC keeps empty fields empty); the
    value arrays hold 0 where a point has none.
    """

    stamp_ns: int  # header.stamp; 0: start at the first update that samples it
    tfs_ns: np.ndarray  # (n,) int64, time_from_start
    positions: np.ndarray  # (n, dof), rad
    velocities: np.ndarray  # (n, dof), rad/s
    accelerations: np.ndarray  # (n, dof), rad/s^2
    effort: np.ndarray  # (n, dof), N*m
    has: np.ndarray  # (n, 4) bool


class MessageArrays(NamedTuple):
    """A checked trajectory's values in the message's joint order, copied out of the view.

    ``values``: positions, velocities, accelerations, effort, each (n, m) for m names, 0 where
    a point has none; ``has`` (n, 4): which fields each point carries.
    """

    joint_names: list
    stamp_ns: int
    tfs_ns: np.ndarray  # (n,) int64
    values: tuple
    has: np.ndarray


def message_arrays(traj):
    """:class:`MessageArrays` of a trajectory view that passed JTC's rules.

    Parameters
    ----------
    traj : trajectory view
        :func:`~.rules.trajectory_view` of a message, or a ``io.cdr.JointTrajectoryCdr``:
        every non-empty field has one value per joint name.

    Raises
    ------
    ValueError
        A non-empty field with another length than the names (JTC leaves such a point
        unsorted and reads past its end).
    """
    n, m = len(traj.counts), len(traj.joint_names)
    counts = np.asarray(traj.counts).reshape(n, 4)
    has = counts != 0
    values = []
    for k in range(4):
        if not has[:, k].any():
            values.append(np.zeros((n, m)))
            continue
        bad = has[:, k] & (counts[:, k] != m)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f'point {i}: {FIELDS[k]} has {int(counts[i, k])} values for {m} joint names'
            )
        got = traj.field(k)
        if isinstance(got, np.ndarray) and got.shape == (n, m):
            values.append(np.array(got, dtype=float))
            continue
        out = np.zeros((n, m))
        for i in np.flatnonzero(has[:, k]).tolist():
            out[i] = got[i]
        values.append(out)
    tfs = np.asarray(traj.tfs_sec, dtype=np.int64) * _NS + np.asarray(
        traj.tfs_nanosec, dtype=np.int64
    )
    stamp = int(traj.stamp_sec) * _NS + int(traj.stamp_nanosec)
    return MessageArrays(list(traj.joint_names), stamp, tfs, tuple(values), has)


def fill_partial_goal(traj, joints, positions):
    """JTC's ``fill_partial_goal`` then ``sort_to_local_joint_order``: all joints, local order.

    A trajectory naming fewer joints than the controller (``allow_partial_joints_goal``) gets
    the missing joints appended: in every point that has positions, the joint's position from
    ``positions``; in every point that has velocities, accelerations or effort, 0 for the
    missing joint. Points keep their empty fields empty. Then every field is reordered to
    ``joints``. A trajectory naming every joint is only reordered.

    Parameters
    ----------
    traj : trajectory view or MessageArrays
        Checked by JTC's rules (:func:`~.rules.validate_trajectory`), naming a subset of
        ``joints`` without duplicates.
    joints : sequence of str
        The controller's joints.
    positions : array-like (dof,)
        What JTC fills missing joints with, in ``joints`` order: the position command
        interface's value when the controller has a position command interface, else the
        position state (the measured position), read when the controller takes the trajectory
        up (its next update).

    Returns
    -------
    LocalTrajectory

    Raises
    ------
    ValueError
        Duplicate or unknown names, field lengths that are not the names' (JTC's result is
        undefined), or a NaN position to fill with (JTC then appends nothing and the point is
        malformed).
    """
    arrays = traj if isinstance(traj, MessageArrays) else message_arrays(traj)
    names = list(arrays.joint_names)
    joints = list(joints)
    if len(set(names)) != len(names):
        raise ValueError(f'duplicate joint names {names}: JTC maps two of them to one joint')
    unknown = [j for j in names if j not in joints]
    if unknown:
        raise ValueError(f'unknown joint name(s) {unknown}; the controller has {joints}')
    has = arrays.has
    n, dof = len(has), len(joints)
    cols = [joints.index(j) for j in names]
    missing = [c for c in range(dof) if c not in set(cols)]
    fill = np.asarray(positions, dtype=float).reshape(dof)
    if missing and has[:, 0].any() and not np.all(np.isfinite(fill[missing])):
        bad = [joints[c] for c in missing if not np.isfinite(fill[c])]
        raise ValueError(f'no position to fill the missing joint(s) {bad} with')
    local = []
    for k, v in enumerate(arrays.values):
        out = np.zeros((n, dof))
        out[:, cols] = v
        if k == 0 and missing:
            out[np.ix_(has[:, 0], missing)] = fill[missing]
        local.append(out)
    return LocalTrajectory(arrays.stamp_ns, arrays.tfs_ns.copy(), *local, has.copy())


class Sampled(NamedTuple):
    """What ``Trajectory::sample`` gives at m sample times: each (m, dof), or (m,).

    ``valid`` is its return value (False before the state it started from); ``start`` and
    ``end`` its segment iterators as point indices: ``(0, 0)`` before the first point,
    ``(i, i + 1)`` between points i and i + 1, ``(n - 1, n)`` after the last (n = ``end()``).
    """

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    effort: np.ndarray
    valid: np.ndarray
    start: np.ndarray
    end: np.ndarray


class Trajectory:
    """JTC's ``Trajectory``: a local trajectory, its start time and the point before it.

    Parameters
    ----------
    local : LocalTrajectory
    start_ns : int, optional
        The trajectory's start time; default its stamp, where 0 means the time of the first
        :meth:`sample` (JTC starts a zero-stamp trajectory at its first update after receipt).
    interpolation_method : {'splines', 'none'}
    """

    def __init__(self, local, start_ns=None, interpolation_method='splines'):
        self.local = local
        self.start_ns = int(local.stamp_ns if start_ns is None else start_ns)
        self._start_at_first_sample = start_ns is None and local.stamp_ns == 0
        self.method = interpolation_method
        self.sampled_already = False
        self.before = None  # (time_ns, Point)
        self._ext = None

    def __len__(self):
        return len(self.local.tfs_ns)

    def set_point_before(self, time_ns, state):
        """``set_point_before_trajectory_msg``: the state the first segment starts from.

        ``state`` is a :class:`Point`: positions, and velocities / accelerations / effort or
        None. Where it has no velocities (accelerations) but the first point has, they are
        taken as zeros, so the first segment has the trajectory's polynomial degree.
        """
        self.before = (int(time_ns), state)
        self._ext = None

    def sample(self, times_ns):
        """``Trajectory::sample`` at each of ``times_ns`` (int or (m,) ints, ns).

        Before the first point: the segment from the point before (:meth:`set_point_before`)
        at its time to the first point at ``start + time_from_start[0]``. Between points: the
        segment's polynomial by what both points carry -- positions only: linear (velocity its
        slope, acceleration 0); with velocities: cubic; with velocities and accelerations:
        quintic; accelerations without velocities: positions, velocities and accelerations 0
        (no branch of ``interpolate_between_points`` takes them) -- and effort linear (missing
        effort as 0). At or after the last point: the last point, its missing fields as 0.
        With ``interpolation_method`` 'none': the point before, then the segment's end point.

        The first call fixes a zero start at its first time. Positions that a point lacks
        (``allow_integration_in_goal_trajectories``) are deduced from the rates once, segment
        by segment from the point before, where JTC deduces each segment when it first
        samples it (the same values when no segment is skipped).

        Raises
        ------
        ValueError
            A sample before the first point and no point before was set.
        """
        times = np.atleast_1d(np.asarray(times_ns, dtype=np.int64))
        if not self.sampled_already:
            if self._start_at_first_sample:
                self.start_ns = int(times[0])
            self.sampled_already = True
        ext = self._extended()
        if len(times) <= _FEW:  # the controller's update: per sample, the same arithmetic
            return _sample_few(ext, times, self.method, len(self))
        return _sample(ext, times, self.method, len(self))

    def _extended(self):
        if self._ext is None:
            self._ext = _extend(self.local, self.start_ns, self.before)
        return self._ext


class _Ext(NamedTuple):
    """The point before (row 0, if set) and the points, on the controller's clock."""

    times: np.ndarray  # (n + 1,) int64; times[0] = the point before's (or None)
    values: list  # 4 x (n + 1, dof)
    has: np.ndarray  # (n + 1, 4)
    vel: np.ndarray  # (n,) bool, segment k (row k -> k + 1) has velocities at both ends
    acc: np.ndarray  # (n,) bool, ... accelerations
    before: bool  # row 0 is a real state
    coef: np.ndarray  # (n, 6, dof) power coefficients of the position on segment k, in s
    effort: np.ndarray  # (n, 2, dof) effort's
    point_times: np.ndarray  # (n,) int64, times[1:]


def _extend(local, start_ns, before):
    n, dof = local.positions.shape
    times = np.empty(n + 1, dtype=np.int64)
    times[1:] = start_ns + local.tfs_ns
    values = [
        np.vstack([np.zeros((1, dof)), v])
        for v in (local.positions, local.velocities, local.accelerations, local.effort)
    ]
    has = np.vstack([np.zeros((1, 4), dtype=bool), local.has])
    if before is not None:
        times[0] = before[0]
        state = before[1]
        for k, x in enumerate(state):
            if x is not None:
                values[k][0] = np.asarray(x, dtype=float).reshape(dof)
                has[0, k] = True
        for k in (1, 2):  # a state without rates the first point has: zeros of that degree
            if not has[0, k] and has[1, k]:
                has[0, k] = True
    else:
        times[0] = times[1]
    pos, vel, acc, _ = values
    seg_vel = np.zeros(n, dtype=bool)
    seg_acc = np.zeros(n, dtype=bool)
    for k in range(n):  # deduce_from_derivatives, then the segment's degree as it is sampled
        if not has[k + 1, 0] and (k > 0 or before is not None):
            dt = (times[k + 1] - times[k]) / 1e9
            if not has[k, 1]:
                vel[k] = 0.0
                has[k, 1] = True
            if not has[k + 1, 1]:
                if not has[k, 2]:
                    acc[k] = 0.0
                    has[k, 2] = True
                vel[k + 1] = vel[k] + (acc[k] + acc[k + 1]) * 0.5 * dt
                has[k + 1, 1] = True
            pos[k + 1] = pos[k] + (vel[k] + vel[k + 1]) * 0.5 * dt
            has[k + 1, 0] = True
        seg_vel[k] = has[k, 1] and has[k + 1, 1]
        seg_acc[k] = has[k, 2] and has[k + 1, 2]
    coef, effort = _coefficients(times, values, seg_vel, seg_acc)
    return _Ext(
        times, values, has, seg_vel, seg_acc, before is not None, coef, effort, times[1:].copy()
    )


def _sample(ext, times, method, n):
    m = len(times)
    e = ext.times
    # j: how many points are at or before the sample; ext segment j is points j-1 -> j
    j = np.searchsorted(ext.point_times, times, side='right')
    after = j >= n
    if ext.before:
        valid = times >= e[0]
    else:
        valid = np.ones(m, dtype=bool)
        if np.any(j == 0):
            raise ValueError(
                f'a sample at {int(times[j == 0].min())} ns is before the first point '
                f'({int(e[1])} ns) and the trajectory has no point before it'
            )
    start = np.where(after, n - 1, np.maximum(j - 1, 0))
    end = np.where(after, n, j)
    inside = valid & ~after
    if method != 'none' and inside.all():  # the common case: every sample inside a segment
        return Sampled(*_interpolate(ext, j, times), valid, start, end)
    dof = ext.values[0].shape[1]
    out = [np.zeros((m, dof)) for _ in range(4)]
    if inside.any():
        k = j[inside]
        if method == 'none':
            rows = np.where(k == 0, 0, k + 1)  # the point before, then the segment's end
            for f in range(4):
                out[f][inside] = ext.values[f][rows]
        else:
            for f, x in enumerate(_interpolate(ext, k, times[inside])):
                out[f][inside] = x
    last = valid & after
    if last.any():
        for f in range(4):
            out[f][last] = ext.values[f][n]  # zeros where the last point has none
    return Sampled(*out, valid, start, end)


def _coefficients(times, values, seg_vel, seg_acc):
    """``interpolate_between_points``' polynomial coefficients of every segment.

    The same formulas and order of operations as JTC, which computes them at every sample;
    here once per segment (the same numbers). Linear with positions only, cubic with
    velocities, quintic with velocities and accelerations, all zero with accelerations without
    velocities (JTC's function has no branch for them); effort linear.
    """
    pos, vel, acc, eff = values
    p0, v0, a0, e0 = pos[:-1], vel[:-1], acc[:-1], eff[:-1]
    p1, v1, a1, e1 = pos[1:], vel[1:], acc[1:], eff[1:]
    T1 = (np.diff(times) / 1e9)[:, None]
    ok = T1 != 0.0
    one = np.where(ok, T1, 1.0)
    T1 = np.where(ok, T1, 0.0)
    T2 = T1 * T1
    z = np.zeros_like(p0)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        lin = [p0, np.where(ok, (p1 - p0) / one, 0.0), z, z, z, z]
        cub = [
            p0,
            v0,
            np.where(ok, (-3.0 * p0 + 3.0 * p1 - 2.0 * v0 * T1 - v1 * T1) / (one * one), 0.0),
            np.where(ok, (2.0 * p0 - 2.0 * p1 + v0 * T1 + v1 * T1) / (one * one * one), 0.0),
            z,
            z,
        ]
        o3 = one * one * one
        qui = [
            p0,
            v0,
            0.5 * a0,
            np.where(
                ok,
                (-20.0 * p0 + 20.0 * p1 - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * T1 - 8.0 * v1 * T1)
                / (2.0 * o3),
                0.0,
            ),
            np.where(
                ok,
                (
                    30.0 * p0
                    - 30.0 * p1
                    + 3.0 * a0 * T2
                    - 2.0 * a1 * T2
                    + 16.0 * v0 * T1
                    + 14.0 * v1 * T1
                )
                / (2.0 * (o3 * one)),
                0.0,
            ),
            np.where(
                ok,
                (-12.0 * p0 + 12.0 * p1 - a0 * T2 + a1 * T2 - 6.0 * v0 * T1 - 6.0 * v1 * T1)
                / (2.0 * (o3 * one * one)),
                0.0,
            ),
        ]
        effort = np.stack([e0, np.where(ok, (e1 - e0) / one, 0.0)], axis=1)
    v = seg_vel[:, None]
    a = seg_acc[:, None]
    coef = np.stack(
        [
            np.where(v & a, qc, np.where(v, cc, np.where(a, 0.0, lc)))
            for lc, cc, qc in zip(lin, cub, qui)
        ],
        axis=1,
    )
    return coef, effort


_FEW = 4  # samples up to which :func:`_sample_few` is used (numpy's per-call cost dominates)


def _sample_few(ext, times, method, n):
    """:func:`_sample` one sample at a time: the same values bit for bit, without the overhead.

    Each sample's segment is found by bisection and its polynomials evaluated joint by joint in
    :func:`_interpolate`'s order of operations (powers by repeated multiplication, terms summed
    from i = 0) on Python floats, which round as numpy's float64 do.
    """
    js = np.searchsorted(ext.point_times, times, side='right').tolist()
    times = times.tolist()
    if not ext.before and 0 in js:
        first = min(x for x, j in zip(times, js) if j == 0)
        raise ValueError(
            f'a sample at {first} ns is before the first point ({int(ext.times[1])} ns) '
            'and the trajectory has no point before it'
        )
    dof = ext.values[0].shape[1]
    zero = [0.0] * dof
    t0 = int(ext.times[0])
    rows = ([], [], [], [])
    valid, start, end = [], [], []
    for ti, j in zip(times, js):
        after = j >= n
        ok = ti >= t0 if ext.before else True
        valid.append(ok)
        start.append(n - 1 if after else max(j - 1, 0))
        end.append(n if after else j)
        if not ok:
            got = (zero, zero, zero, zero)
        elif after or method == 'none':
            row = n if after else (0 if j == 0 else j + 1)
            got = [v[row].tolist() for v in ext.values]
        else:
            t = (ti - int(ext.times[j])) / 1e9
            t2 = t * t
            t3 = t2 * t
            t4 = t3 * t
            t5 = t4 * t
            c0, c1, c2, c3, c4, c5 = ext.coef[j].tolist()
            e0, e1 = ext.effort[j].tolist()
            v1, v2, v3, v4 = t * 2.0, t2 * 3.0, t3 * 4.0, t4 * 5.0
            a1, a2, a3 = t * 6.0, t2 * 12.0, t3 * 20.0
            got = (
                [
                    ((((a + t * b) + t2 * c) + t3 * d) + t4 * e) + t5 * f
                    for a, b, c, d, e, f in zip(c0, c1, c2, c3, c4, c5)
                ],
                [
                    (((b + v1 * c) + v2 * d) + v3 * e) + v4 * f
                    for b, c, d, e, f in zip(c1, c2, c3, c4, c5)
                ],
                [((2.0 * c + a1 * d) + a2 * e) + a3 * f for c, d, e, f in zip(c2, c3, c4, c5)],
                [a + t * b for a, b in zip(e0, e1)],
            )
        for r, x in zip(rows, got):
            r.append(x)
    m = len(times)
    out = [np.array(r, dtype=float).reshape(m, dof) for r in rows]
    return Sampled(
        *out,
        np.array(valid, dtype=bool),
        np.array(start, dtype=np.int64),
        np.array(end, dtype=np.int64),
    )


_VEL_FACTORS = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
_ACC_FACTORS = np.array([2.0, 6.0, 12.0, 20.0])


def _interpolate(ext, k, times):
    """``interpolate_between_points`` on ext segments ``k`` (rows k -> k + 1) at ``times``.

    Powers by repeated multiplication and sums left to right (``np.add.accumulate``), in JTC's
    order: ``t^i * factor * c_i`` summed from i = 0.
    """
    t = (times - ext.times[k]) / 1e9
    powers = np.ones((len(t), 6))
    powers[:, 1:] = np.multiply.accumulate(np.repeat(t[:, None], 5, axis=1), axis=1)
    c = ext.coef[k]  # (m, 6, dof)
    pos = np.add.accumulate(powers[:, :, None] * c, axis=1)[:, -1]
    vel = np.add.accumulate((powers[:, :5] * _VEL_FACTORS)[:, :, None] * c[:, 1:], axis=1)[:, -1]
    acc = np.add.accumulate((powers[:, :4] * _ACC_FACTORS)[:, :, None] * c[:, 2:], axis=1)[:, -1]
    e = ext.effort[k]
    return pos, vel, acc, e[:, 0] + t[:, None] * e[:, 1]


class JtcSample(NamedTuple):
    """What ros2_controllers' joint_trajectory_controller samples at each time, (m, dof)."""

    q: np.ndarray  # rad
    qd: np.ndarray  # rad/s
    qdd: np.ndarray  # rad/s^2
    effort: np.ndarray  # N*m (zeros when the trajectory has none)


def _ns(seconds):
    return np.rint(np.asarray(seconds, dtype=float) * 1e9).astype(np.int64)


def jtc_sample(t, q, qd, qdd, effort, at, before=None):
    """JTC's ``Trajectory::sample`` of full-width point arrays at times ``at`` (s).

    The array form of :meth:`Trajectory.sample` for a trajectory whose points all carry the
    same fields: times in s from the trajectory's start, rounded to the nanosecond as JTC's
    clock has them.

    Parameters
    ----------
    t : ndarray (n,)
        Point times (``time_from_start``), s, strictly increasing.
    q : ndarray (n, dof)
        Positions, rad.
    qd, qdd, effort : ndarray (n, dof) or None
        Velocities (rad/s), accelerations (rad/s^2), efforts (N*m), when the points have them.
        Accelerations without velocities sample as JTC does: positions, velocities and
        accelerations 0.
    at : float or ndarray (m,)
        Sample times, s.
    before : tuple or None
        ``(time, q, qd, qdd, effort)`` of the controller's state when the trajectory started,
        each of ``qd``, ``qdd``, ``effort`` (dof,) or None; needed only for samples before
        ``t[0]``.

    Returns
    -------
    JtcSample
        Each field (m, dof) (a scalar ``at`` gives m = 1).

    Raises
    ------
    ValueError
        A sample before ``t[0]`` without ``before``, or before ``before``'s time (JTC gives no
        sample there).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n, dof = q.shape
    arrays = [q] + [None if x is None else np.asarray(x, dtype=float) for x in (qd, qdd, effort)]
    has = np.array([[x is not None for x in arrays]] * n, dtype=bool).reshape(n, 4)
    full = [np.zeros((n, dof)) if x is None else x.reshape(n, dof) for x in arrays]
    local = LocalTrajectory(0, _ns(t).reshape(n), *full, has)
    traj = Trajectory(local, start_ns=0)
    at_ns = np.atleast_1d(_ns(at))
    if before is not None:
        t_b, *state = before
        traj.set_point_before(int(_ns(t_b)), Point(*state))
        if np.any(at_ns < int(_ns(t_b))):
            raise ValueError(
                f'a sample at {at_ns.min() / 1e9:.9g} s is before the controller state '
                f'({float(t_b):.9g} s): JTC gives no sample'
            )
    elif np.any(at_ns < local.tfs_ns[0]):
        raise ValueError(
            f'a sample at {at_ns.min() / 1e9:.9g} s is before the first point '
            f'({local.tfs_ns[0] / 1e9:.9g} s): give the controller state `before`'
        )
    got = traj.sample(at_ns)
    return JtcSample(got.positions, got.velocities, got.accelerations, got.effort)
