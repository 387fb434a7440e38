"""The node's feedforward engine: setpoint and trajectory answers, playback, order, payload.

ROS-free (numpy and the core): the node turns messages into checked points
(:mod:`pt1300_dynamics.ros.validate`), asks the engine, and turns its answers into messages. The
rules it keeps:

- **Settings in force** (:class:`Settings`: the robot with its payload, joint names, max_points,
  IK branch, resample period) are snapshot when a message arrives (:meth:`arrive`): a message is
  answered with one robot, and a payload change applies from the next message on.
- **Latest wins, in arrival order.** Every message gets a sequence number; a setpoint that is
  answered, or a trajectory whose playback starts, *takes effect*. A trajectory computed while
  newer messages arrived starts its playback only if none of them took effect; a refused
  message changes nothing.
- **Setpoints**: rates as given, or estimated from the stream (:class:`~pt1300_dynamics.
  interpolation.StreamDifferentiator`); torques checked finite; a setpoint stops a playback.
- **Trajectories** (:func:`trajectory`, any thread): rates filled by the node's splines, the
  feedforward resampled for JTC
  (:func:`~pt1300_dynamics.control.feedforward.feedforward_trajectory`, ``resample_period``; 0 keeps
  the points), Kane torques at every published point, checked.
- **Playback**: the trajectory's knots sampled when asked (quintic Hermite), torques with the
  trajectory's robot; the last point once, then it ends.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.control.feedforward import feedforward_trajectory
from pt1300_dynamics.control.stream import StreamDifferentiator
from pt1300_dynamics.core.interpolation import (
    JointPoints,
    fill_rates,
    sample_quintic,
)
from pt1300_dynamics.core.kinematics import as_rows
from pt1300_dynamics.ros.validate import InputError, checked_torque_rows, checked_torques

__all__ = [
    'Settings',
    'Setpoint',
    'TrajectoryAnswer',
    'Playback',
    'PlaybackSample',
    'FeedforwardEngine',
    'trajectory',
]


class Settings(NamedTuple):
    """What a message is answered with, as it was when the message arrived."""

    robot: object  # Robot, with the payload in force
    names: tuple  # joint names in the node's order
    max_points: int
    branch: str  # IK branch for Cartesian input
    resample_period: float  # s; 0 keeps the input's points


class Setpoint(NamedTuple):
    """A setpoint answer: position, velocity, acceleration and the Kane effort.

    Of one setpoint (:meth:`FeedforwardEngine.setpoint`) each a row of 4 floats; of m
    (:meth:`FeedforwardEngine.setpoints`) each m such rows.
    """

    q: list
    qd: list
    qdd: list
    effort: pt.Effort  # of rows likewise


class TrajectoryAnswer(NamedTuple):
    """A multi-point answer.

    ``knots``: the input points with every rate (playback samples between them); ``points`` and
    ``effort``: what is published (``points is knots`` when not resampled); ``robot``: the one
    the torques are for.
    """

    knots: JointPoints
    points: JointPoints
    effort: pt.Effort
    robot: object

    @property
    def resampled(self):
        return self.points is not self.knots


class Playback(NamedTuple):
    """The trajectory being played: its header (any object), knots, start (ns), robot."""

    header: object
    knots: JointPoints
    start_ns: int
    robot: object


class PlaybackSample(NamedTuple):
    """One playback sample at ``stamp_ns``; ``finished`` is the playback that ended with it."""

    stamp_ns: int
    header: object
    q: np.ndarray
    qd: np.ndarray
    effort: pt.Effort
    finished: object


def trajectory(settings, points):
    """Answer checked multi-point ``points`` (:class:`JointPoints`, rates may be None).

    Pure: any thread, no engine state. Raises :class:`InputError` (``too_many_points`` when
    the resampled trajectory would exceed ``max_points``; ``not_finite`` for torques).
    """
    t, q, qd, qdd = points
    qd, qdd = fill_rates(t, q, qd, qdd)
    knots = JointPoints(t, q, qd, qdd)
    period = settings.resample_period
    try:
        with np.errstate(over='ignore', invalid='ignore'):
            ff = feedforward_trajectory(
                settings.robot, t, q, qd, qdd, period=period, max_points=settings.max_points
            )
    except ValueError as exc:  # the grid would be larger than max_points
        raise InputError('too_many_points', f'resampled every {period:g} s: {exc}') from None
    checked_torques(settings.robot, *ff.points[1:], effort=ff.effort)
    out = ff.points if ff.points.t.size != t.size else knots  # resampled, or as they came
    return TrajectoryAnswer(knots, out, ff.effort, settings.robot)


class FeedforwardEngine:
    """The node's state: settings in force, arrival order, the stream, the playback.

    Parameters
    ----------
    settings : Settings
        The initial settings; :meth:`configure` changes them from the next message on.
    """

    def __init__(self, settings):
        self._settings = settings
        self._seq = 0  # arrival number of the latest input message
        self._effective = 0  # arrival number of the latest one that took effect
        self.stream = StreamDifferentiator()
        self.playback = None

    # ------------------------------------------------------------------------- settings
    @property
    def settings(self):
        return self._settings

    @property
    def robot(self):
        """The robot with the payload in force (what the next message is answered with)."""
        return self._settings.robot

    def configure(self, **changes):
        """Change settings (fields of :class:`Settings`) from the next message on."""
        self._settings = self._settings._replace(**changes)

    def set_payload(self, mass=None, com=None, inertia=None):
        """The payload from the next message on (a running playback keeps its own)."""
        self.configure(robot=self._settings.robot.with_payload(mass, com, inertia))

    # ------------------------------------------------------------------------- answers
    def arrive(self, count=1):
        """``count`` messages arrived: the last one's sequence number and the settings in force."""
        self._seq += count
        return self._seq, self._settings

    def setpoint(self, seq, settings, points, t):
        """Answer a checked one-point message; it takes effect (stops a running playback).

        ``t`` (s) is the point's absolute time, for the stream's rate estimate when the message
        has none. Returns ``(Setpoint, replaced playback or None)``; a refusal
        (:class:`InputError`) changes nothing. :meth:`setpoints` with one row.
        """
        answer, replaced = self.setpoints(seq, settings, points, [float(t)])
        return Setpoint(
            answer.q[0], answer.qd[0], answer.qdd[0], pt.Effort(*(e[0] for e in answer.effort))
        ), replaced

    def setpoints(self, seq, settings, points, t):
        """Answer checked one-point messages, in arrival order, in one computation.

        ``points``: one row per message (:class:`JointPoints` of rows of 4 floats, as the
        :class:`~pt1300_dynamics.ros.validate.SetpointReader` gives them, or of (m, 4) arrays;
        rates None where the messages have none); ``t``: their m absolute times (s, a sequence
        of floats); ``seq``: the last one's number. The stream's rates are estimated row by
        row, as if they had come one at a time. Returns ``(Setpoint, replaced playback or
        None)``, its fields m rows (lists of 4 floats; :func:`pt1300_dynamics.
        inverse_dynamics_rows`). If any torque is not finite, :class:`InputError` is raised and
        nothing changes (the stream included).
        """
        q, qd, qdd = (as_rows(v) for v in points[1:])
        rated = qd is not None and qdd is not None
        saved = None
        if not rated:
            saved = self.stream.state()
            est = [self.stream.update(float(ti), qi) for ti, qi in zip(t, q)]
            qd = [e[0].tolist() for e in est] if qd is None else qd
            qdd = [e[1].tolist() for e in est] if qdd is None else qdd
        try:
            effort = checked_torque_rows(settings.robot, q, qd, qdd)
        except InputError:
            if saved is not None:
                self.stream.restore(saved)
            raise
        replaced = self.stop_playback()
        self._effective = seq
        return Setpoint(q, qd, qdd, effort), replaced

    def start_playback(self, seq, answer, header, start_ns):
        """Play ``answer`` from ``start_ns`` unless a newer message took effect.

        Returns ``(started, replaced playback or None)``.
        """
        if seq <= self._effective:
            return False, None
        self._effective = seq
        self.stream.reset()
        replaced, self.playback = (
            self.playback,
            Playback(header, answer.knots, int(start_ns), answer.robot),
        )
        return True, replaced

    def stop_playback(self):
        """End the playback; returns it (or None)."""
        replaced, self.playback = self.playback, None
        return replaced

    def sample(self, now_ns):
        """The playback sample at ``now_ns``, or None (nothing playing, or not started yet).

        Past the end it is the last point, once; the playback has then ended.
        """
        play = self.playback
        if play is None:
            return None
        elapsed = (int(now_ns) - play.start_ns) * 1e-9
        if elapsed < 0.0:
            return None
        t = play.knots.t
        finished = None
        if elapsed >= t[-1]:
            elapsed = float(t[-1])
            finished = self.stop_playback()
        q, qd, qdd = sample_quintic(t, play.knots.q, play.knots.qd, play.knots.qdd, elapsed)
        with np.errstate(over='ignore', invalid='ignore'):
            effort = pt.inverse_dynamics(play.robot, q, qd, qdd)
        return PlaybackSample(
            play.start_ns + int(round(elapsed * 1e9)), play.header, q, qd, effort, finished
        )
