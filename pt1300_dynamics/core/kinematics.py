"""Forward and inverse kinematics of the PT1300, paper eq (2)-(5), velocity and acceleration maps.

Joint space ``q = [q1, q2, q3, q4]`` (rad): waist, main arm above horizontal, forearm above
horizontal (the drive crank angle, paper's theta_2'), wrist yaw. The paper's D-H angle is
theta_3 = q3 - q2. Task space ``x = [x, y, z, yaw]`` (m, rad) of the TCP, the flange kept level by
the levelling linkage.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .model import Robot

__all__ = [
    'IKResult',
    'BRANCHES',
    'forward_kinematics',
    'inverse_kinematics',
    'jacobian',
    'jacobian_dot',
    'joint_velocity',
    'joint_acceleration',
    'check_joint_limits',
    'tool0_quaternion',
    'tool0_yaw',
    'as_joint_array',
    'as_rows',
    'broadcast_joint_arrays',
]

BRANCHES = ('elbow_up', 'elbow_down')
_FK_TOL = 1e-9  # m: an IK solution whose FK misses the target by more is a numerical failure


def as_joint_array(value: npt.ArrayLike, name: str = 'q', n: int = 4) -> np.ndarray:
    """Return ``value`` as a float array of shape (..., n); a ValueError names a wrong shape."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f'Expected `{name}` to have shape (..., {n}), got {arr.shape}')
    return arr


def broadcast_joint_arrays(
    *arrays: npt.ArrayLike, names: tuple[str, ...] = ('q', 'qd', 'qdd')
) -> list[np.ndarray] | tuple[np.ndarray, ...]:
    """Joint arrays (..., 4) broadcast together; ValueError naming them when they cannot."""
    arrs = [as_joint_array(a, n) for a, n in zip(arrays, names)]
    if all(a.shape == arrs[0].shape for a in arrs):
        return arrs
    try:
        return np.broadcast_arrays(*arrs)
    except ValueError:
        raise ValueError(
            f'Expected `{"`, `".join(names[: len(arrs)])}` to broadcast together, '
            'got shapes ' + ', '.join(str(a.shape) for a in arrs)
        ) from None


def as_rows(values: npt.ArrayLike | None) -> list | tuple | None:
    """Rows of Python numbers: an array as (nested) lists; lists, tuples and None as they are.

    For the callers that answer one or a few states at a time in Python floats
    (:func:`pt1300_dynamics.inverse_dynamics_rows`).
    """
    return values.tolist() if isinstance(values, np.ndarray) else values


def _arm_plane(geometry, q2, q3, trig=np):
    """TCP radius from the waist axis and height, eq (4); ``trig=math`` for Python floats."""
    g = geometry
    rho = g.l0 + g.l3 + g.l1 * trig.cos(q2) + g.l2 * trig.cos(q3)
    z = g.d0 - g.d3 - g.d4 + g.l1 * trig.sin(q2) + g.l2 * trig.sin(q3)
    return rho, z


def forward_kinematics(robot: Robot, q: npt.ArrayLike) -> np.ndarray:
    """TCP pose ``[x, y, z, yaw]`` from joint positions, paper eq (4).

    Parameters
    ----------
    robot : Robot
    q : array_like, shape (..., 4)
        Joint positions, rad.

    Returns
    -------
    ndarray, shape (..., 4)
        ``x, y, z`` in m (base frame), ``yaw = q1 + q4`` in rad.
    """
    q = as_joint_array(q)
    one = q.ravel().tolist() if q.size == 4 else None
    if one is not None and all(map(math.isfinite, one)):
        # one pose (a node's setpoint): the same operations on Python floats, the same numbers
        # (math's and numpy's cos/sin agree) without numpy's per-call overhead. math.cos(inf)
        # raises where numpy gives NaN: those go the array way.
        q1, q2, q3, q4 = one
        rho, z = _arm_plane(robot.geometry, q2, q3, math)
        return np.array([rho * math.cos(q1), rho * math.sin(q1), z, q1 + q4]).reshape(q.shape)
    rho, z = _arm_plane(robot.geometry, q[..., 1], q[..., 2])
    return np.stack(
        [rho * np.cos(q[..., 0]), rho * np.sin(q[..., 0]), z, q[..., 0] + q[..., 3]], axis=-1
    )


def tool0_quaternion(yaw: npt.ArrayLike) -> np.ndarray:
    """Orientation of ``tool0`` in ``base_link`` for a TCP yaw, as TF has it from the URDF.

    ``tool0`` is ``Rz(yaw) @ Ry(pi)`` (``z`` out of the flange, pointing down; ROS-I), so its
    quaternion is ``(x, y, z, w) = (-sin(yaw / 2), cos(yaw / 2), 0, 0)``.

    Parameters
    ----------
    yaw : float or array_like, shape (...)
        ``q1 + q4`` (the last entry of :func:`forward_kinematics`), rad.

    Returns
    -------
    ndarray, shape (..., 4)
        ``[x, y, z, w]``.
    """
    half = 0.5 * np.asarray(yaw, dtype=float)
    zero = np.zeros_like(half)
    return np.stack([-np.sin(half), np.cos(half), zero, zero], axis=-1)


def tool0_yaw(quaternion: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """TCP yaw (rad) and tilt (rad) of a ``tool0`` orientation ``[x, y, z, w]`` (any norm > 0).

    The inverse of :func:`tool0_quaternion` (``q`` and ``-q`` alike): ``yaw = atan2(-2 x y,
    y^2 - x^2)``, in (-pi, pi]. ``tilt`` is
    the angle between the tool's ``z`` axis and straight down: the PT1300 keeps its flange
    level, so only a tilt of (near) 0 is reachable; a quaternion written for a ``z``-up tool
    frame has a tilt of pi.

    Returns
    -------
    yaw, tilt : ndarray, shape (...)
        NaN where the quaternion is not finite or has zero norm.
    """
    quat = as_joint_array(quaternion, 'quaternion')
    with np.errstate(invalid='ignore', divide='ignore'):
        u = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(u, -1, 0)
    tilt = 2.0 * np.arcsin(np.minimum(1.0, np.hypot(z, w)))
    return np.arctan2(-2.0 * x * y, y * y - x * x), tilt


class IKResult(NamedTuple):
    """Closed-form IK result, per sample.

    ``q`` has shape (..., 4) (NaN where ``success`` is False), ``success`` is a bool array of shape
    (...), ``reason`` a str array of shape (...) (empty where ``success``). For a single pose the
    last two are a plain bool and str.
    """

    q: np.ndarray
    success: np.ndarray
    reason: np.ndarray


def check_joint_limits(
    robot: Robot, q: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray] | tuple[bool, str]:
    """Check positions against the joint and elbow (q3 - q2) limits.

    Returns
    -------
    ok : bool ndarray, shape (...)
    reason : str ndarray, shape (...), empty where ``ok``
        For a single ``q`` of shape (4,), a plain bool and str.
    """
    q = as_joint_array(q)
    lim = robot.limits
    reason = np.full(q.shape[:-1], '', dtype=object)
    deg = np.degrees
    elbow = q[..., 2] - q[..., 1]
    bad_elbow = ~((elbow >= lim.elbow_lower) & (elbow <= lim.elbow_upper))
    reason[bad_elbow] = [
        f'elbow angle q3 - q2 = {deg(e):.3f} deg outside '
        f'[{deg(lim.elbow_lower):.3f}, {deg(lim.elbow_upper):.3f}] deg'
        for e in elbow[bad_elbow]
    ]
    for j in range(3, -1, -1):  # report the first joint out of limits
        qj = q[..., j]
        bad = ~((qj >= lim.position_lower[j]) & (qj <= lim.position_upper[j]))
        reason[bad] = [
            f'{robot.joint_names[j]} = {deg(v):.3f} deg outside '
            f'[{deg(lim.position_lower[j]):.3f}, {deg(lim.position_upper[j]):.3f}] deg'
            for v in qj[bad]
        ]
    ok = reason == ''
    if q.ndim == 1:
        return bool(ok), str(reason.item())
    return ok, reason


def inverse_kinematics(
    robot: Robot, pose: npt.ArrayLike, branch: str = 'elbow_up', check_limits: bool = True
) -> IKResult:
    """Closed-form inverse kinematics, paper eq (5).

    With ``a = sqrt(x^2 + y^2) - l0 - l3`` and ``b = z - d0 + d3 + d4`` the wrist centre must
    satisfy ``l1 u(q2) + l2 u(q3) = (a, b)``. Squaring ``|(a, b) - l1 u(q2)| = l2`` gives
    ``c cos q2 + d sin q2 = -g`` with ``c = 2 a l1``, ``d = 2 b l1`` and

        g = l2^2 - l1^2 - a^2 - b^2

    (the symbol the paper uses without defining it; ``h`` is its twin with l1 and l2 swapped), whose
    half-angle solution is eq (5)'s ``q2 = 2 atan2(d +- sqrt(c^2 + d^2 - g^2), c - g)``. Likewise
    ``q3 = 2 atan2(f -+ sqrt(e^2 + f^2 - h^2), e - h)`` is the absolute forearm angle (the paper
    subtracts q2 to get its D-H theta_3). Both discriminants equal
    ``(D^2 - (l1 - l2)^2)((l1 + l2)^2 - D^2)``, ``D^2 = a^2 + b^2``: negative means out of reach.

    Parameters
    ----------
    robot : Robot
    pose : array_like, shape (..., 4)
        ``[x, y, z, yaw]``, m and rad.
    branch : {'elbow_up', 'elbow_down'}
        ``elbow_up`` (the paper's signs, the palletizing assembly) has q3 - q2 < 0.
    check_limits : bool
        Fail samples outside the joint limits (default True).

    Returns
    -------
    IKResult
        Failures (out of reach, on the waist axis, out of limits) carry a reason; no exception.
    """
    if branch not in BRANCHES:
        raise ValueError(f'unknown IK branch {branch!r}; expected one of {", ".join(BRANCHES)}')
    pose = as_joint_array(pose, 'pose')
    # NaN, inf and far-away targets are expected input here: each is reported with a reason
    with np.errstate(invalid='ignore', over='ignore'):
        return _inverse_kinematics(robot, pose, branch, check_limits)


def _inverse_kinematics(robot, pose, branch, check_limits):
    g_ = robot.geometry
    x, y, z, yaw = np.moveaxis(pose, -1, 0)
    rho = np.hypot(x, y)
    q1 = np.arctan2(y, x)
    a = rho - g_.l0 - g_.l3
    b = z - g_.d0 + g_.d3 + g_.d4
    c, d = 2.0 * a * g_.l1, 2.0 * b * g_.l1
    e, f = 2.0 * a * g_.l2, 2.0 * b * g_.l2
    g = g_.l2**2 - g_.l1**2 - a**2 - b**2
    h = g_.l1**2 - g_.l2**2 - a**2 - b**2
    disc = c**2 + d**2 - g**2
    root = np.sqrt(np.maximum(disc, 0.0))
    sign = 1.0 if branch == 'elbow_up' else -1.0
    q2 = _wrap(2.0 * np.arctan2(d + sign * root, c - g))
    q3 = _wrap(2.0 * np.arctan2(f - sign * root, e - h))
    q4 = yaw - q1
    lim = robot.limits
    outside = (q4 < lim.position_lower[3]) | (q4 > lim.position_upper[3])
    q4 = np.where(outside, q4 - 2.0 * np.pi * np.round(q4 / (2.0 * np.pi)), q4)  # yaw is an angle
    q = np.stack([q1, q2, q3, q4], axis=-1)

    reason = np.full(pose.shape[:-1], '', dtype=object)
    finite = np.all(np.isfinite(pose), axis=-1)
    miss = np.max(np.abs(forward_kinematics(robot, q)[..., :3] - pose[..., :3]), axis=-1)
    reach = np.hypot(a, b).ravel()
    miss_flat = miss.ravel()
    causes = [  # (mask, message for flat index i); the first matching cause wins
        (~finite, lambda i: 'pose has NaN or inf'),
        (finite & (rho < 1e-9), lambda i: 'target on the waist axis: q1 undefined'),
        (
            finite & ~(disc >= 0.0),
            lambda i: (  # also NaN: overflow far out of reach
                f'target out of reach: wrist at {reach[i]:.4f} m from the shoulder, reachable '
                f'[{abs(g_.l1 - g_.l2):.4f}, {g_.l1 + g_.l2:.4f}] m'
            ),
        ),
        (
            finite & (disc >= 0.0) & ~(miss <= _FK_TOL),
            lambda i: f'numerical failure: IK solution misses the target by {miss_flat[i]:.3g} m',
        ),
    ]
    if check_limits:
        ok_lim, why = check_joint_limits(robot, np.where(np.isfinite(q), q, 0.0))
        why_flat = np.ravel(why)
        causes.append((finite & ~np.asarray(ok_lim), lambda i: why_flat[i]))
    reason_flat = reason.reshape(-1)
    for mask, message in reversed(causes):
        for i in np.flatnonzero(mask):
            reason_flat[i] = message(i)
    success = reason == ''
    q = np.where(success[..., None], q, np.nan)
    if q.ndim == 1:
        return IKResult(q, bool(success), str(reason.item()))
    return IKResult(q, success, reason.astype(str))


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def jacobian(robot: Robot, q: npt.ArrayLike) -> np.ndarray:
    """Analytic Jacobian ``d[x, y, z, yaw]/dq``, shape (..., 4, 4)."""
    q = as_joint_array(q)
    g = robot.geometry
    s1, c1 = np.sin(q[..., 0]), np.cos(q[..., 0])
    s2, c2 = np.sin(q[..., 1]), np.cos(q[..., 1])
    s3, c3 = np.sin(q[..., 2]), np.cos(q[..., 2])
    rho, _ = _arm_plane(g, q[..., 1], q[..., 2])
    J = np.zeros(q.shape[:-1] + (4, 4))
    J[..., 0, 0] = -s1 * rho
    J[..., 0, 1] = -c1 * g.l1 * s2
    J[..., 0, 2] = -c1 * g.l2 * s3
    J[..., 1, 0] = c1 * rho
    J[..., 1, 1] = -s1 * g.l1 * s2
    J[..., 1, 2] = -s1 * g.l2 * s3
    J[..., 2, 1] = g.l1 * c2
    J[..., 2, 2] = g.l2 * c3
    J[..., 3, 0] = 1.0
    J[..., 3, 3] = 1.0
    return J


def jacobian_dot(robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
    """Time derivative of :func:`jacobian` along ``qd``, shape (..., 4, 4)."""
    q = as_joint_array(q)
    qd = as_joint_array(qd, 'qd')
    g = robot.geometry
    s1, c1 = np.sin(q[..., 0]), np.cos(q[..., 0])
    s2, c2 = np.sin(q[..., 1]), np.cos(q[..., 1])
    s3, c3 = np.sin(q[..., 2]), np.cos(q[..., 2])
    w1, w2, w3 = qd[..., 0], qd[..., 1], qd[..., 2]
    rho, _ = _arm_plane(g, q[..., 1], q[..., 2])
    rho_d = -g.l1 * s2 * w2 - g.l2 * s3 * w3
    Jd = np.zeros(np.broadcast_shapes(q.shape, qd.shape)[:-1] + (4, 4))
    Jd[..., 0, 0] = -c1 * w1 * rho - s1 * rho_d
    Jd[..., 0, 1] = g.l1 * (s1 * w1 * s2 - c1 * c2 * w2)
    Jd[..., 0, 2] = g.l2 * (s1 * w1 * s3 - c1 * c3 * w3)
    Jd[..., 1, 0] = -s1 * w1 * rho + c1 * rho_d
    Jd[..., 1, 1] = -g.l1 * (c1 * w1 * s2 + s1 * c2 * w2)
    Jd[..., 1, 2] = -g.l2 * (c1 * w1 * s3 + s1 * c3 * w3)
    Jd[..., 2, 1] = -g.l1 * s2 * w2
    Jd[..., 2, 2] = -g.l2 * s3 * w3
    return Jd


def _solve(robot, q, rhs, singular_tol):
    """Solve ``J(q) dq = rhs`` in closed form; report where J is singular.

    ``det J = rho l1 l2 sin(q3 - q2)`` up to sign: singular on the waist axis (rho = 0) and with
    the arm stretched or folded (q3 - q2 = 0 or pi).
    """
    g = robot.geometry
    s1, c1 = np.sin(q[..., 0]), np.cos(q[..., 0])
    s2, c2 = np.sin(q[..., 1]), np.cos(q[..., 1])
    s3, c3 = np.sin(q[..., 2]), np.cos(q[..., 2])
    rho, _ = _arm_plane(g, q[..., 1], q[..., 2])
    sin_elbow = np.sin(q[..., 2] - q[..., 1])
    singular = (np.abs(rho) < singular_tol * (g.l1 + g.l2)) | (np.abs(sin_elbow) < singular_tol)
    rho_s = np.where(singular, 1.0, rho)
    det = g.l1 * g.l2 * np.where(singular, 1.0, sin_elbow)
    xd, yd, zd, yawd = np.moveaxis(rhs, -1, 0)
    r_d = c1 * xd + s1 * yd  # radial rate
    dq1 = (-s1 * xd + c1 * yd) / rho_s  # tangential rate / radius
    dq2 = g.l2 * (c3 * r_d + s3 * zd) / det
    dq3 = -g.l1 * (c2 * r_d + s2 * zd) / det
    out = np.stack([dq1, dq2, dq3, yawd - dq1], axis=-1)
    return np.where(singular[..., None], np.nan, out), singular


def _solve_quiet(robot, q, rhs, singular_tol):
    with np.errstate(invalid='ignore', over='ignore', divide='ignore'):  # reported as singular
        return _solve(robot, q, rhs, singular_tol)


def joint_velocity(
    robot: Robot, q: npt.ArrayLike, xd: npt.ArrayLike, singular_tol: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Joint velocities from a TCP twist: ``qd = J^-1 xd``.

    Returns
    -------
    qd : ndarray (..., 4)
        NaN where singular.
    singular : bool ndarray (...)
        On the waist axis or with the elbow stretched/folded (``|sin(q3 - q2)| < singular_tol``).
    """
    q = as_joint_array(q)
    xd = as_joint_array(xd, 'xd')
    return _solve_quiet(robot, q, xd, singular_tol)


def joint_acceleration(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    xdd: npt.ArrayLike,
    singular_tol: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint accelerations from TCP accelerations: ``qdd = J^-1 (xdd - Jdot qd)``.

    Returns ``(qdd, singular)`` as :func:`joint_velocity`.
    """
    q = as_joint_array(q)
    qd = as_joint_array(qd, 'qd')
    xdd = as_joint_array(xdd, 'xdd')
    bias = np.einsum('...ij,...j->...i', jacobian_dot(robot, q, qd), qd)
    return _solve_quiet(robot, q, xdd - bias, singular_tol)
