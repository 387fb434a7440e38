"""Tracking error of a recorded run against the planned motion, ROS-free.

A run is a sequence of planned moves (:class:`Move`: a TCP line or a joint move, each timed by
the modified trapezoid, started at a sim time), at rest between them. :func:`reference` gives
the planned joint positions at any times (the last goal held between moves);
:func:`tracking_error` compares measured joint positions with it, in the joints (rad) and at
the TCP (m, the distance between the measured and the planned TCP positions).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.kinematics import forward_kinematics
from ..core.model import Robot
from ..core.motion import linear_move_at, modified_trapezoid

__all__ = ['Move', 'joint_move_at', 'reference', 'TrackingError', 'tracking_error']


class Move:
    """One planned move: a TCP line (``start``/``goal`` poses) or a joint move (joint positions).

    Parameters
    ----------
    start, goal : array_like
        Poses ``[x, y, z, yaw]`` (m, rad) with ``kind='line'``, joint positions (rad) with
        ``kind='joints'``.
    duration : float
        s.
    kind : {'line', 'joints'}
    t0 : float
        Sim time it starts at, s (known once the controller has its stamp).
    """

    def __init__(
        self,
        start: npt.ArrayLike,
        goal: npt.ArrayLike,
        duration: float,
        kind: str = 'line',
        t0: float = 0.0,
    ) -> None:
        if kind not in ('line', 'joints'):
            raise ValueError(f"kind must be 'line' or 'joints', got {kind!r}")
        self.start = np.asarray(start, dtype=float)
        self.goal = np.asarray(goal, dtype=float)
        self.duration = float(duration)
        self.kind = kind
        self.t0 = float(t0)

    def sample(self, robot: Robot, t: npt.ArrayLike) -> tuple[np.ndarray, ...]:
        """``(q, qd, qdd)`` at ``t`` s from the move's start (clipped to ``[0, duration]``)."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        if self.kind == 'line':
            got = linear_move_at(robot, self.start, self.goal, self.duration, tt)
            return got.q, got.qd, got.qdd
        return joint_move_at(self.start, self.goal, self.duration, tt)


def joint_move_at(
    q0: npt.ArrayLike, q1: npt.ArrayLike, duration: float, t: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest joint move ``q0 -> q1`` by the modified trapezoid, at ``t`` (s): q, qd, qdd."""
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    T = float(duration)
    law = modified_trapezoid(np.asarray(t, dtype=float) / T)
    dq = q1 - q0
    return q0 + law.s[:, None] * dq, (law.v / T)[:, None] * dq, (law.a / T**2)[:, None] * dq


def reference(robot: Robot, moves: Sequence[Move], t: npt.ArrayLike) -> np.ndarray:
    """Planned joint positions at sim times ``t`` (n,): each move from its ``t0``, at rest between.

    Before the first move its start, between two moves the earlier one's goal.
    """
    t = np.asarray(t, dtype=float)
    if not moves:
        raise ValueError('no moves')
    order = sorted(moves, key=lambda m: m.t0)
    q = np.empty((len(t), 4))
    first = order[0].sample(robot, np.zeros(1))[0][0]
    q[:] = first
    for move in order:
        at = t >= move.t0
        if at.any():
            q[at] = move.sample(robot, t[at] - move.t0)[0]
    return q


class TrackingError(NamedTuple):
    """Tracking error over a window: TCP in m, joints in rad.

    ``tcp_max``, ``tcp_rms``: of the distance between measured and planned TCP positions;
    ``joint_max``, ``joint_rms``: per joint (4,); ``t`` (n,), ``joint`` (n, 4) measured -
    planned, ``tcp`` (n,) the distances.
    """

    tcp_max: float
    tcp_rms: float
    joint_max: np.ndarray
    joint_rms: np.ndarray
    t: np.ndarray
    joint: np.ndarray
    tcp: np.ndarray


def tracking_error(
    robot: Robot, t: npt.ArrayLike, q: npt.ArrayLike, q_ref: npt.ArrayLike
) -> TrackingError:
    """Measured joint positions ``q`` (n, 4) against the planned ``q_ref`` (n, 4) at ``t``."""
    t = np.asarray(t, dtype=float)
    q, q_ref = np.asarray(q, dtype=float), np.asarray(q_ref, dtype=float)
    if q.shape != q_ref.shape or q.shape != (len(t), 4):
        raise ValueError(f'expected (n, 4) positions at n times, got {q.shape} and {q_ref.shape}')
    e = q - q_ref
    tcp = np.linalg.norm(
        forward_kinematics(robot, q)[:, :3] - forward_kinematics(robot, q_ref)[:, :3], axis=1
    )
    return TrackingError(
        float(tcp.max()),
        float(np.sqrt(np.mean(tcp**2))),
        np.abs(e).max(axis=0),
        np.sqrt(np.mean(e**2, axis=0)),
        t,
        e,
        tcp,
    )
