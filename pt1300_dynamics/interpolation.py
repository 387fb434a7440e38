"""Interpolation of joint trajectories: spline rates, quintic Hermite playback, stream rates.

Numpy only, shared by the node (:mod:`pt1300_dynamics.ros.trajectory` re-exports these names),
the engineering tools (:func:`~pt1300_dynamics.engineering.read_trajectory_csv`) and the
feedforward measurements (:mod:`pt1300_dynamics.feedforward`). Arrays are rows = time steps,
columns = joints; times in s, positions in rad, rates in rad/s and rad/s^2.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ['JointPoints', 'spline_derivatives', 'fill_rates', 'sample_quintic',
           'StreamDifferentiator']


class JointPoints(NamedTuple):
    """Trajectory samples in the node's joint order; rows are points. ``qd``/``qdd`` may be None."""

    t: np.ndarray            # (n,) time_from_start, s
    q: np.ndarray            # (n, 4) rad
    qd: np.ndarray | None    # (n, 4) rad/s
    qdd: np.ndarray | None   # (n, 4) rad/s^2


def spline_derivatives(t, y):
    """First and second derivatives at the knots of the natural cubic spline through ``y(t)``.

    Parameters
    ----------
    t : ndarray (n,), strictly increasing
    y : ndarray (n, m)

    Returns
    -------
    dy, ddy : ndarray (n, m)
        Two points: the straight line (constant slope, zero curvature).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(t)
    if n < 2:
        return np.zeros_like(y), np.zeros_like(y)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    M = np.zeros_like(y)  # second derivatives; natural ends M[0] = M[-1] = 0
    if n > 2:
        M[1:-1] = _solve_spline_system(h, 6.0 * (slope[1:] - slope[:-1]))
    dy = np.empty_like(y)
    dy[:-1] = slope - h[:, None] * (2.0 * M[:-1] + M[1:]) / 6.0
    dy[-1] = slope[-1] + h[-1] * (M[-2] + 2.0 * M[-1]) / 6.0
    return dy, M


def _solve_spline_system(h, rhs):
    """Interior knot curvatures ``M`` of the natural cubic spline: a tridiagonal solve.

    Row ``i`` (knot ``i + 1``): ``h[i] M[i-1] + 2 (h[i] + h[i+1]) M[i] + h[i+1] M[i+1] = rhs[i]``.
    The matrix is symmetric and strictly diagonally dominant, so cyclic reduction is stable
    without pivoting; it is vectorised (log2(n) levels of whole-array operations, O(n) work),
    where the Thomas algorithm is a sequential loop: 100 000 knots take ~5 ms instead of ~100 ms
    on Python floats (the node's longest block, docs/NODE.md).
    """
    h = np.asarray(h, dtype=float)
    off = h[1:-1]
    return _cyclic_reduction(np.concatenate(([0.0], off)), 2.0 * (h[:-1] + h[1:]),
                             np.concatenate((off, [0.0])), np.asarray(rhs, dtype=float))


def _cyclic_reduction(a, d, c, r):
    """Solve the tridiagonal system ``a[i] x[i-1] + d[i] x[i] + c[i] x[i+1] = r[i]``.

    ``a``, ``d``, ``c`` have ``m`` entries (``a[0] = c[m-1] = 0``), ``r`` is (m, k). The odd rows,
    with their neighbours eliminated, form a half-size tridiagonal system, solved the same way;
    the even rows then follow from their neighbours. Strided slices only (no index arrays).
    Needs diagonal dominance (no pivoting).
    """
    m = len(d)
    if m == 1:
        return r / d[0]
    if m % 2 == 0:  # one decoupled row (1 * x = 0) makes the count odd: every odd row has both
        a, d, c = np.append(a, 0.0), np.append(d, 1.0), np.append(c, 0.0)
        r = np.concatenate((r, np.zeros((1, r.shape[1]))))
    n = len(d)
    o, p, q = slice(1, n, 2), slice(0, n - 1, 2), slice(2, n, 2)  # odd rows, before, after
    alpha = -a[o] / d[p]
    gamma = -c[o] / d[q]
    x = np.empty_like(r)
    x[o] = _cyclic_reduction(alpha * a[p], d[o] + alpha * c[p] + gamma * a[q], gamma * c[q],
                             r[o] + alpha[:, None] * r[p] + gamma[:, None] * r[q])
    acc = r[0::2].copy()
    acc[1:] -= a[2::2, None] * x[1::2]
    acc[:-1] -= c[0:n - 1:2, None] * x[1::2]
    x[0::2] = acc / d[0::2, None]
    return x[:m]


def fill_rates(t, q, qd=None, qdd=None):
    """Velocities and accelerations at the knots, missing ones from natural cubic splines.

    No velocities: the first and second derivatives of the spline through the positions (given
    accelerations are kept). Velocities but no accelerations: the derivative of the spline
    through the velocities. Given arrays are returned as they are. A single point gets zeros
    (a stream estimates its rates with :class:`StreamDifferentiator` instead).

    Parameters
    ----------
    t : ndarray (n,)
        Strictly increasing times, s.
    q : ndarray (n, 4)
        Positions, rad.
    qd, qdd : ndarray (n, 4) or None
        Velocities (rad/s) and accelerations (rad/s^2), if known.

    Returns
    -------
    qd, qdd : ndarray (n, 4)
    """
    if len(t) < 2:
        return (np.zeros_like(q) if qd is None else qd,
                np.zeros_like(q) if qdd is None else qdd)
    if qd is None:
        qd, curvature = spline_derivatives(t, q)
        qdd = curvature if qdd is None else qdd
    elif qdd is None:
        qdd, _ = spline_derivatives(t, qd)
    return qd, qdd


def sample_quintic(t, q, qd, qdd, at):
    """Positions, velocities and accelerations at time ``at`` between the knots.

    Quintic Hermite per segment (matches position, velocity and acceleration at both knots, as
    ros2_control's JTC does when accelerations are given); clamped to the first/last knot.
    """
    if at <= t[0]:
        return q[0], qd[0], qdd[0]
    if at >= t[-1]:
        return q[-1], qd[-1], qdd[-1]
    i = int(np.searchsorted(t, at, side='right')) - 1
    h = t[i + 1] - t[i]
    s = (at - t[i]) / h
    p0, v0, a0 = q[i], qd[i] * h, qdd[i] * h * h
    p1, v1, a1 = q[i + 1], qd[i + 1] * h, qdd[i + 1] * h * h
    # Coefficients of p(s) = c0 + c1 s + ... + c5 s^5 on s in [0, 1].
    c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5))))
    vel = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    acc = a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return pos, vel / h, acc / (h * h)


class StreamDifferentiator:
    """Velocity and acceleration of a setpoint stream that carries positions only.

    The parabola through the last three setpoints (by their time), differentiated at the newest:
    a smooth estimate, not zero. Two setpoints give a backward difference; a gap longer than
    ``max_gap`` s or a time going backwards restarts the estimate.
    """

    def __init__(self, max_gap=0.1):
        self.max_gap = max_gap
        self._t = []
        self._q = []

    def reset(self):
        self._t.clear()
        self._q.clear()

    def update(self, t, q):
        """Add the setpoint ``q`` at time ``t`` (s); return ``(qd, qdd)`` at ``t``."""
        ts, qs = self._window(t, q)
        self._t, self._q = ts, qs
        return self._estimate(ts, qs)

    def estimate(self, t, q):
        """``(qd, qdd)`` that :meth:`update` would return, without adding the setpoint.

        The node estimates first and commits with :meth:`update` only once the message is
        accepted, so a refused setpoint leaves no trace in the stream.
        """
        return self._estimate(*self._window(t, q))

    def _window(self, t, q):
        if self._t and not (0.0 < t - self._t[-1] <= self.max_gap):
            ts, qs = [], []
        else:
            ts, qs = self._t[-2:], self._q[-2:]
        return ts + [t], qs + [np.asarray(q, dtype=float)]

    @staticmethod
    def _estimate(ts, qs):
        if len(ts) == 1:
            return np.zeros(4), np.zeros(4)
        if len(ts) == 2:
            return (qs[1] - qs[0]) / (ts[1] - ts[0]), np.zeros(4)
        (t0, t1, t2), (q0, q1, q2) = ts, qs
        h1, h2 = t1 - t0, t2 - t1
        s1, s2 = (q1 - q0) / h1, (q2 - q1) / h2
        qdd = 2.0 * (s2 - s1) / (h1 + h2)
        return s2 + 0.5 * h2 * qdd, qdd
