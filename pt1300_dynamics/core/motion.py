"""Modified trapezoidal motion law and straight-line Cartesian moves (the paper's section 3 move).

The modified trapezoid (b = d = 1/4, c = 1/2 of each half) accelerates over the first half of the
normalised time ``tau = t / T``: a quarter-sine ramp on [0, 1/8], constant ``Ca`` on [1/8, 3/8], a
quarter-sine ramp down on [3/8, 1/2]; the second half mirrors it (``a(tau) = -a(1 - tau)``).
``Ca = 8 pi / (pi + 2)`` makes ``s(1) = 1``; the peak velocity is ``Cv = 2`` at ``tau = 1/2``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .kinematics import (
    forward_kinematics,
    inverse_kinematics,
    joint_acceleration,
    joint_velocity,
)
from .model import Robot

__all__ = [
    'CA',
    'CV',
    'CJ',
    'modified_trapezoid',
    'MotionLaw',
    'Trajectory',
    'PlanningError',
    'plan_linear_move',
    'plan_joint_path',
    'sample_times',
    'linear_move_at',
    'plan_joint_move',
]

CA = 8.0 * math.pi / (math.pi + 2.0)  # peak normalised acceleration, ~4.888
CV = 2.0  # peak normalised velocity
CJ = 4.0 * math.pi * CA  # peak normalised jerk, ~61.4

_W = 4.0 * math.pi  # ramp angular rate: a quarter sine over 1/8
_T1, _T2, _T3 = 0.125, 0.375, 0.5
_V1 = CA / _W  # v(1/8)
_S1 = CA * (_T1 / _W - 1.0 / _W**2)
_V2 = _V1 + CA * (_T2 - _T1)
_S2 = _S1 + _V1 * (_T2 - _T1) + 0.5 * CA * (_T2 - _T1) ** 2


class MotionLaw(NamedTuple):
    """Normalised position, velocity, acceleration and jerk (d/dtau), each shaped like ``tau``."""

    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


def _first_half(tau):
    """The law on [0, 1/2]."""
    x1 = tau
    x3 = tau - _T2
    seg1 = tau < _T1
    seg3 = tau >= _T2
    s = np.where(
        seg1,
        CA * (x1 / _W - np.sin(_W * x1) / _W**2),
        np.where(
            seg3,
            _S2 + _V2 * x3 + CA * (1.0 - np.cos(_W * x3)) / _W**2,
            _S1 + _V1 * (tau - _T1) + 0.5 * CA * (tau - _T1) ** 2,
        ),
    )
    v = np.where(
        seg1,
        CA * (1.0 - np.cos(_W * x1)) / _W,
        np.where(seg3, _V2 + CA * np.sin(_W * x3) / _W, _V1 + CA * (tau - _T1)),
    )
    a = np.where(seg1, CA * np.sin(_W * x1), np.where(seg3, CA * np.cos(_W * x3), CA))
    j = np.where(seg1, CA * _W * np.cos(_W * x1), np.where(seg3, -CA * _W * np.sin(_W * x3), 0.0))
    return s, v, a, j


def modified_trapezoid(tau: npt.ArrayLike) -> MotionLaw:
    """The modified trapezoidal law at normalised times ``tau`` (clipped to [0, 1]).

    Returns
    -------
    MotionLaw
        ``s`` from 0 to 1, ``v = ds/dtau`` (peak ``CV = 2``), ``a`` (peak ``CA``), ``j``.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    second = tau > 0.5
    s, v, a, j = _first_half(np.where(second, 1.0 - tau, tau))
    return MotionLaw(np.where(second, 1.0 - s, s), v, np.where(second, -a, a), j)


class Trajectory(NamedTuple):
    """Samples of a move: rows are samples, columns are joints (SI units, rad)."""

    t: np.ndarray  # (n,)
    q: np.ndarray  # (n, 4)
    qd: np.ndarray  # (n, 4)
    qdd: np.ndarray  # (n, 4)
    pose: np.ndarray  # (n, 4) TCP [x, y, z, yaw] on the path


class PlanningError(ValueError):
    """A move that cannot be executed; the message says which sample and why."""


def _pose(p, where):
    p = np.asarray(p, dtype=float)
    if p.shape not in ((3,), (4,)):
        raise ValueError(f'Expected `{where}` to have shape (3,) or (4,), got {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError(f'`{where}` has NaN or inf: {p.tolist()}')
    return np.append(p, 0.0) if p.shape == (3,) else p


def sample_times(duration: float, dt: float) -> np.ndarray:
    """Uniform sample times from 0 to ``duration`` inclusive, spacing at most ``dt``."""
    duration, dt = float(duration), float(dt)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f'duration must be > 0 s, got {duration}')
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be > 0 s, got {dt}')
    n = max(1, math.ceil(duration / dt - 1e-9))
    return np.linspace(0.0, duration, n + 1)


def plan_linear_move(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    duration: float,
    dt: float = 0.001,
    branch: str = 'elbow_up',
    check_limits: bool = True,
) -> Trajectory:
    """A straight TCP line from ``start`` to ``goal`` timed by the modified trapezoid.

    ``x(t) = start + (goal - start) s(t / T)``; joint positions by closed-form IK at every sample,
    ``qd = J^-1 xd`` and ``qdd = J^-1 (xdd - Jdot qd)`` from the law's analytic derivatives.

    Parameters
    ----------
    start, goal : array_like, shape (3,) or (4,)
        ``[x, y, z]`` or ``[x, y, z, yaw]`` (m, rad); a missing yaw is 0.
    duration : float
        Move time T, s.
    dt : float
        Largest sample spacing, s; samples fall exactly at 0 and T.
    branch : str
        IK branch, see :func:`inverse_kinematics`.
    check_limits : bool
        Refuse moves leaving the position or velocity limits (default True).

    Raises
    ------
    PlanningError
        A sample is unreachable, singular or outside the limits.
    """
    return linear_move_at(
        robot, start, goal, duration, sample_times(duration, dt), branch, check_limits
    )


def linear_move_at(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    duration: float,
    t: npt.ArrayLike,
    branch: str = 'elbow_up',
    check_limits: bool = True,
) -> Trajectory:
    """The move of :func:`plan_linear_move` evaluated at given times ``t`` (s, increasing).

    Used where a reference is needed between samples (integrator stages).
    """
    start, goal = _pose(start, 'start'), _pose(goal, 'goal')
    T = float(duration)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f'duration must be > 0 s, got {duration}')
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f'Expected `t` to be a non-empty 1-D array of finite times, got {t.shape}')
    law = modified_trapezoid(t / T)
    delta = goal - start
    pose = start + law.s[:, None] * delta
    xd = (law.v / T)[:, None] * delta
    xdd = (law.a / T**2)[:, None] * delta
    ik = inverse_kinematics(robot, pose, branch=branch, check_limits=check_limits)
    if not np.all(ik.success):
        i = int(np.flatnonzero(~ik.success)[0])
        raise PlanningError(
            f'sample {i} at t = {t[i]:.4f} s, pose {np.round(pose[i], 6).tolist()}: {ik.reason[i]}'
        )
    q = ik.q.copy()
    q[:, 3] = np.unwrap(q[:, 3])  # keep the wrist continuous across the yaw wrap
    lim = robot.limits
    outside = (q[:, 3] < lim.position_lower[3]) | (q[:, 3] > lim.position_upper[3])
    if check_limits and np.any(outside):  # continuity may carry q4 past a limit IK respected
        i = int(np.flatnonzero(outside)[0])
        raise PlanningError(
            f'sample {i} at t = {t[i]:.4f} s: {robot.joint_names[3]} = '
            f'{np.degrees(q[i, 3]):.3f} deg outside its limits when kept '
            'continuous along the move'
        )
    return plan_joint_path(robot, t, q, xd, xdd, pose, check_limits)


def plan_joint_path(
    robot: Robot,
    t: np.ndarray,
    q: np.ndarray,
    xd: np.ndarray,
    xdd: np.ndarray,
    pose: np.ndarray,
    check_limits: bool = True,
) -> Trajectory:
    """Joint rates of a sampled Cartesian path: ``qd = J^-1 xd``, ``qdd = J^-1 (xdd - Jdot qd)``.

    Raises :class:`PlanningError` at the first singular sample or, with ``check_limits``, the
    first joint speed over its limit.
    """
    qd, sing_v = joint_velocity(robot, q, xd)
    qdd, sing_a = joint_acceleration(robot, q, np.nan_to_num(qd), xdd)
    singular = sing_v | sing_a
    if np.any(singular):
        i = int(np.flatnonzero(singular)[0])
        raise PlanningError(f'sample {i} at t = {t[i]:.4f} s is at a kinematic singularity')
    if check_limits:
        over = np.abs(qd) > robot.limits.velocity
        if np.any(over):
            i, j = np.argwhere(over)[0]
            raise PlanningError(
                f'sample {i} at t = {t[i]:.4f} s: {robot.joint_names[j]} speed '
                f'{abs(qd[i, j]):.4f} rad/s over the limit {robot.limits.velocity[j]:.4f} rad/s'
            )
    return Trajectory(t, q, qd, qdd, pose)


def plan_joint_move(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    duration: float,
    dt: float = 0.001,
    branch: str = 'elbow_up',
) -> Trajectory:
    """The modified trapezoid applied to the joints: ``q(t) = q_s + (q_g - q_s) s(t / T)``.

    The alternative to :func:`plan_linear_move` between the same end poses: every joint follows
    the law itself (``qd = dq v / T``, ``qdd = dq a / T^2``), so the TCP leaves the straight
    line. ``start``/``goal`` are poses as in :func:`plan_linear_move`; ``pose`` is the FK.

    Raises
    ------
    PlanningError
        An end pose is unreachable on ``branch``.
    """
    start, goal = _pose(start, 'start'), _pose(goal, 'goal')
    t = sample_times(duration, dt)
    ik = inverse_kinematics(robot, np.stack([start, goal]), branch=branch)
    if not np.all(ik.success):
        i = int(np.flatnonzero(~ik.success)[0])
        raise PlanningError(f'{("start", "goal")[i]} pose: {ik.reason[i]}')
    q0, dq = ik.q[0], ik.q[1] - ik.q[0]
    T = float(duration)
    law = modified_trapezoid(t / T)
    q = q0 + law.s[:, None] * dq
    return Trajectory(
        t, q, (law.v / T)[:, None] * dq, (law.a / T**2)[:, None] * dq, forward_kinematics(robot, q)
    )
