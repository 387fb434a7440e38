"""A feedforward trajectory ready for joint_trajectory_controller (JTC), and what JTC makes of it.

JTC interpolates positions and rates by splines between the points it is sent, but effort
linearly (:func:`~pt1300_dynamics.control.jtc.jtc_sample`). Between points 100 ms apart the
Kane torque is far from linear, so the feedforward trajectory is resampled in steps of at most
:data:`RESAMPLE_PERIOD`, keeping the input's points (:func:`~pt1300_dynamics.core.interpolation.
knot_grid`), with the Kane torque at every sample (:func:`feedforward_trajectory`);
:func:`jtc_effort_error` measures the gap. Measurements and the bound: docs/FEEDFORWARD.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.drive import JointTorques, joint_torques
from ..core.dynamics import inverse_dynamics
from ..core.interpolation import (
    JointPoints,
    fill_rates,
    resample_uniform,
    rest_to_rest_spline,
    uniform_times,
)
from ..core.model import Robot
from .jtc import jtc_sample

__all__ = [
    'RESAMPLE_PERIOD',
    'Feedforward',
    'feedforward_trajectory',
    'EffortError',
    'jtc_effort_error',
]

# Grid step of the published feedforward trajectory, s: JTC's linear effort then stays within
# 0.1 % of the peak torque (measured: docs/FEEDFORWARD.md).
RESAMPLE_PERIOD = 0.004


class Feedforward(NamedTuple):
    """The trajectory to publish and the torque each joint must deliver at every point.

    ``knots``: the input points with every rate (missing ones completed); ``points``: the
    published points, ``knots`` itself when not resampled; ``torques``: a
    :class:`~pt1300_dynamics.core.drive.JointTorques` at ``points``.
    """

    knots: JointPoints
    points: JointPoints
    torques: JointTorques

    @property
    def resampled(self) -> bool:
        return self.points is not self.knots


def feedforward_trajectory(
    robot: Robot,
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    qdd: npt.ArrayLike | None = None,
    period: float = RESAMPLE_PERIOD,
    max_points: int = 100_000,
    drive: bool = False,
    at_rest: bool = False,
) -> Feedforward:
    """Fill missing rates, resample every ``period`` s (0: keep the points), add the torques.

    Parameters
    ----------
    robot : Robot
        With the payload the torques are for.
    t : ndarray (n,)
        Point times, s, strictly increasing.
    q : ndarray (n, 4)
        Positions, rad.
    qd, qdd : ndarray (n, 4) or None
        Rates (rad/s, rad/s^2); missing ones from :func:`~pt1300_dynamics.core.interpolation.
        fill_rates` (the node's splines).
    period : float
        Largest grid step, s (:func:`~pt1300_dynamics.core.interpolation.knot_grid`); 0, or input
        points already at most ``period`` apart, keep the input points as they are.
    max_points : int
        Largest resampled trajectory accepted.
    drive : bool
        Torques with the drive train (:func:`~pt1300_dynamics.core.drive.joint_torques`).
    at_rest : bool
        Positions only: the spline that starts and ends at rest
        (:func:`~pt1300_dynamics.core.interpolation.rest_to_rest_spline`; it adds a knot inside
        the first and the last segment).

    Returns
    -------
    Feedforward
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if at_rest and qd is None and qdd is None and len(t) >= 2:
        knots = points = rest_to_rest_spline(t, q)
    else:
        knots = points = JointPoints(t, q, *fill_rates(t, q, qd, qdd))
    t, q, qd, qdd = knots
    # resampled where a segment is longer than the period (knot_grid's rule); else as they are
    if period != 0 and not np.all(np.diff(t) <= period * (1.0 + 1e-9)):
        points = resample_uniform(t, q, qd, qdd, period, max_points)
    return Feedforward(
        knots, points, joint_torques(robot, points.q, points.qd, points.qdd, drive=drive)
    )


class EffortError(NamedTuple):
    """JTC's effort against the Kane torque of the state JTC commands, per joint, each (4,)."""

    relative: np.ndarray  # max |error| / peak |tau| (a joint with no torque: / the largest peak)
    absolute: np.ndarray  # max |error|, N*m
    peak: np.ndarray  # max |tau| of the sampled states, N*m


def jtc_effort_error(
    robot: Robot,
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    effort: npt.ArrayLike,
    rate: float = 1000.0,
) -> EffortError:
    """Sample a published trajectory as JTC does at ``rate`` Hz and compare its effort with Kane.

    JTC's commanded state at every tick from ``t[0]`` to ``t[-1]`` (positions and rates by its
    splines, effort linear between the points, :func:`~pt1300_dynamics.control.jtc.
    jtc_sample`) against ``inverse_dynamics`` of that state: the feedforward error a
    controller sees although every published point is exact.

    Parameters
    ----------
    robot : Robot
    t : ndarray (n,)
        Point times, s.
    q, qd, qdd : ndarray (n, 4)
        The published positions (rad) and rates (rad/s, rad/s^2); ``qd``/``qdd`` may be None.
    effort : ndarray (n, 4)
        The published effort, N*m.
    rate : float
        JTC's update rate, Hz.

    Returns
    -------
    EffortError
    """
    at = uniform_times(t[0], t[-1], 1.0 / rate, max_points=10_000_000)
    cmd = jtc_sample(t, q, qd, qdd, effort, at)
    tau = inverse_dynamics(robot, cmd.q, cmd.qd, cmd.qdd).total
    absolute = np.max(np.abs(cmd.effort - tau), axis=0)
    peak = np.max(np.abs(tau), axis=0)
    scale = np.where(peak > 0.0, peak, np.max(peak))
    return EffortError(absolute / scale, absolute, peak)
