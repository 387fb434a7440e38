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
from ..core.interpolation import (
    JointPoints,
    fill_rates,
    knot_grid,
    rest_to_rest_spline,
    sample_quintic,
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
    published points, ``knots`` itself when nothing was added; ``torques``: a
    :class:`~pt1300_dynamics.core.drive.JointTorques` at ``points``; ``effort``: the effort to
    publish at ``points``, (n, 4): the total torque of the state ``effort_lead`` later (the
    last point's own).
    """

    knots: JointPoints
    points: JointPoints
    torques: JointTorques
    effort: np.ndarray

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
    effort_lead: float = 0.0,
    effort_tolerance: float | None = None,
    min_step: float = 0.001,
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
        Largest grid step, s (:func:`~pt1300_dynamics.core.interpolation.knot_grid`); 0 keeps
        the knots only (nothing of ``effort_lead`` and ``effort_tolerance`` below but the shift),
        as do knots already at most ``period`` apart.
    max_points : int
        Largest resampled trajectory accepted (the rest-to-rest spline's two knots and the point
        at rest after the end are not counted: an input of max_points points is answered); the
        effort's refinement (``effort_tolerance``) may add up to as many again.
    drive : bool
        Torques with the drive train (:func:`~pt1300_dynamics.core.drive.joint_torques`).
    at_rest : bool
        Positions only: the spline that starts and ends at rest
        (:func:`~pt1300_dynamics.core.interpolation.rest_to_rest_spline`; it adds a knot inside
        the first and the last segment).
    effort_lead : float
        s by which the published effort is the torque of a later state (negative: earlier), so
        that a controller that applies a point's effort with another instant's state applies
        the right one (control/server.Settings.effort_lead). The grid then also holds the knots
        shifted by it (where the effort's torque changes slope), and a trajectory that ends at
        rest with a negative lead gets one more point at rest ``-effort_lead`` after its end,
        which carries the hold torque.
    effort_tolerance : float, optional
        Refine the grid (halving steps, down to ``min_step``) wherever the effort between two
        points is farther than this fraction of its joint's peak from the straight line a
        controller interpolates (checked at the middle): friction's smooth sign turns within a
        few ms where a joint starts or stops. None: the grid of ``period`` only.
    min_step : float
        Smallest step the refinement makes, s. A controller samples the effort at its own
        update instants, which the grid does not know: a fraction of its period (the node
        takes an eighth) makes what it samples there the torque, where a Coulomb reversal turns
        it by twice the friction within a few ms.

    Returns
    -------
    Feedforward
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if at_rest and qd is None and qdd is None and len(t) >= 2:
        knots = rest_to_rest_spline(t, q)
    else:
        knots = JointPoints(t, q, *fill_rates(t, q, qd, qdd))
    n_input = len(t)
    t, q, qd, qdd = knots
    times = t
    if effort_lead and period and len(t) >= 2:
        # where the effort's torque changes slope: the knots, shifted; only in the segments that
        # are resampled (denser ones are as smooth as their points)
        long = np.flatnonzero(np.diff(t) > period * (1.0 + 1e-9))
        lo, hi = np.tile(t[long], 2), np.tile(t[long + 1], 2)
        shifted = np.concatenate([t[long], t[long + 1]]) - effort_lead
        shifted = shifted[(shifted > lo) & (shifted < hi)]
        times = np.union1d(t, shifted)
        times = times[np.r_[True, np.diff(times) > 1e-9 * max(1.0, abs(effort_lead))]]
        times[-1] = t[-1]
    points = knots
    # resampled where a segment is longer than the period (knot_grid's rule); else as they are
    if period != 0 and not np.all(np.diff(times) <= period * (1.0 + 1e-9)):
        grid = knot_grid(times, period, max_points + (len(t) - n_input))
        points = JointPoints(grid, *sample_quintic(t, q, qd, qdd, grid))
    elif len(times) != len(t):
        points = JointPoints(times, *sample_quintic(t, q, qd, qdd, times))
    at_end = not (np.any(qd[-1]) or np.any(qdd[-1]))
    if effort_lead < 0.0 and period and len(t) >= 2 and at_end:
        zero = np.zeros((1, q.shape[1]))
        points = JointPoints(
            np.append(points.t, t[-1] - effort_lead),
            np.vstack([points.q, q[-1:]]),
            np.vstack([points.qd, zero]),
            np.vstack([points.qdd, zero]),
        )

    def effort_at(times):
        at = np.clip(times + effort_lead, t[0], t[-1])
        return joint_torques(robot, *sample_quintic(t, q, qd, qdd, at), drive=drive).total

    if not effort_lead and effort_tolerance is None:  # the points' own torques
        torques = joint_torques(robot, points.q, points.qd, points.qdd, drive=drive)
        return Feedforward(knots, points, torques, torques.total)
    effort = effort_at(points.t)
    if effort_tolerance is not None and len(points.t) >= 2:
        points, effort = _refine(
            knots, points, effort, effort_at, effort_tolerance, min_step, 2 * max_points + 3
        )
    torques = joint_torques(robot, points.q, points.qd, points.qdd, drive=drive)
    effort[-1] = torques.total[-1]  # what the controller keeps commanding after the end
    return Feedforward(knots, points, torques, effort)


def _refine(knots, points, effort, effort_at, tolerance, min_step, max_points, levels=8):
    """Halve the steps where the effort leaves its chord by more than ``tolerance`` x peak."""
    t, e = points.t, effort
    tol = tolerance * np.maximum(np.max(np.abs(e), axis=0), 1e-12)
    end = len(t) - 1  # the last point (the hold after the end) is not refined against
    for _ in range(levels):
        h = np.diff(t[: end + 1])
        can = np.flatnonzero(h >= 2.0 * min_step * (1.0 - 1e-9))
        if can.size == 0:
            break
        mid = t[can] + 0.5 * h[can]
        e_mid = effort_at(mid)
        bad = np.any(np.abs(e_mid - 0.5 * (e[can] + e[can + 1])) > tol, axis=1)
        if not bad.any():
            break
        if len(t) + int(bad.sum()) > max_points:
            raise ValueError(
                f'{len(t) + int(bad.sum())} points is more than max_points = {max_points}'
            )
        order = np.argsort(np.concatenate([t, mid[bad]]), kind='stable')
        t = np.concatenate([t, mid[bad]])[order]
        e = np.concatenate([e, e_mid[bad]])[order]
        end += int(bad.sum())
    if len(t) == len(points.t):  # nothing added: the points as they were
        return points, e
    kt = knots.t
    inside = t <= kt[-1]
    q, qd, qdd = (np.empty((len(t), knots.q.shape[1])) for _ in range(3))
    q[inside], qd[inside], qdd[inside] = sample_quintic(kt, *knots[1:], t[inside])
    if not inside.all():  # the point at rest after the end
        q[~inside], qd[~inside], qdd[~inside] = knots.q[-1], 0.0, 0.0
    return JointPoints(t, q, qd, qdd), e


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
    lead: float = 0.0,
    drive: bool = False,
) -> EffortError:
    """Sample a published trajectory as JTC does at ``rate`` Hz and compare its effort with Kane.

    JTC's commanded state at every tick from ``t[0]`` to ``t[-1]`` (positions and rates by its
    splines, effort linear between the points, :func:`~pt1300_dynamics.control.jtc.
    jtc_sample`) against the torque of that state: the feedforward error a controller sees
    although every published point is exact.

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
    lead : float
        s by which the effort JTC applies with a state is sampled later than that state: one
        period with ``[effort]`` (JTC's effort of ``t + period`` with its PID on the error at
        ``t``), minus one with ``[position, effort]`` (its effort of ``t`` with its position
        command of ``t + period``), 0 to compare point by point. Only the ticks whose effort
        sample lies in the trajectory are compared.
    drive : bool
        Compare with the torque including the drive train
        (:func:`~pt1300_dynamics.core.drive.joint_torques`), as the node publishes it.

    Returns
    -------
    EffortError
    """
    t = np.asarray(t, dtype=float)
    at = uniform_times(t[0], t[-1], 1.0 / rate, max_points=10_000_000)
    if lead:  # the ticks whose effort comes from the trajectory (not from before its start)
        at = at[(at + lead >= t[0]) & (at + lead <= t[-1])]
    cmd = jtc_sample(t, q, qd, qdd, effort, at)
    if lead:
        cmd = cmd._replace(effort=jtc_sample(t, q, qd, qdd, effort, at + lead).effort)
    tau = joint_torques(robot, cmd.q, cmd.qd, cmd.qdd, drive=drive).total
    absolute = np.max(np.abs(cmd.effort - tau), axis=0)
    peak = np.max(np.abs(tau), axis=0)
    scale = np.where(peak > 0.0, peak, np.max(peak))
    return EffortError(absolute / scale, absolute, peak)
