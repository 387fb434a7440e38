"""Interpolation of joint trajectories: spline rates, quintic Hermite playback, stream rates.

Numpy only, shared by the node (:mod:`pt1300_dynamics.ros.engine`),
the engineering tools (:func:`~pt1300_dynamics.design.engineering.read_trajectory_csv`) and the
feedforward measurements (:mod:`pt1300_dynamics.control.feedforward`). Arrays are rows = time steps,
columns = joints; times in s, positions in rad, rates in rad/s and rad/s^2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = [
    'JointPoints',
    'spline_derivatives',
    'fill_rates',
    'sample_quintic',
    'uniform_times',
    'knot_grid',
    'rest_to_rest_spline',
    'resample_uniform',
]


class JointPoints(NamedTuple):
    """Trajectory samples in the node's joint order; rows are points. ``qd``/``qdd`` may be None."""

    t: np.ndarray  # (n,) time_from_start, s
    q: np.ndarray  # (n, 4) rad
    qd: np.ndarray | None  # (n, 4) rad/s
    qdd: np.ndarray | None  # (n, 4) rad/s^2


def spline_derivatives(
    t: npt.ArrayLike, y: npt.ArrayLike, end_slopes: tuple | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives at the knots of the cubic spline through ``y(t)``.

    The natural spline (zero curvature at both ends), or with ``end_slopes`` the clamped one
    (the given first derivatives at both ends, e.g. zeros for a trajectory from rest to rest).

    Parameters
    ----------
    t : ndarray (n,), strictly increasing
    y : ndarray (n, m)
    end_slopes : (array_like (m,), array_like (m,)), optional
        ``dy`` at the first and at the last knot.

    Returns
    -------
    dy, ddy : ndarray (n, m)
        Two points, natural: the straight line (constant slope, zero curvature).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(t)
    if n < 2:
        return np.zeros_like(y), np.zeros_like(y)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    M = np.zeros_like(y)  # second derivatives; natural ends M[0] = M[-1] = 0
    if end_slopes is not None:
        v0, v1 = (np.broadcast_to(np.asarray(v, dtype=float), y.shape[1:]) for v in end_slopes)
        rhs = np.concatenate(
            [[6.0 * (slope[0] - v0)], 6.0 * (slope[1:] - slope[:-1]), [6.0 * (v1 - slope[-1])]]
        )
        # rows 0 and n-1 are the end conditions 2 h0 M0 + h0 M1 = 6 (s0 - v0) and likewise
        M = _cyclic_reduction(
            np.concatenate(([0.0], h)),
            2.0 * np.concatenate(([h[0]], h[:-1] + h[1:], [h[-1]])),
            np.concatenate((h, [0.0])),
            rhs.reshape(n, -1),
        ).reshape(y.shape)
    elif n > 2:
        M[1:-1] = _solve_spline_system(h, 6.0 * (slope[1:] - slope[:-1]))
    dy = np.empty_like(y)
    dy[:-1] = slope - h[:, None] * (2.0 * M[:-1] + M[1:]) / 6.0
    dy[-1] = slope[-1] + h[-1] * (M[-2] + 2.0 * M[-1]) / 6.0
    if end_slopes is not None:  # equal up to rounding; exact, as asked (e.g. 0 to be at rest)
        dy[0], dy[-1] = v0, v1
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
    return _cyclic_reduction(
        np.concatenate(([0.0], off)),
        2.0 * (h[:-1] + h[1:]),
        np.concatenate((off, [0.0])),
        np.asarray(rhs, dtype=float),
    )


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
    x[o] = _cyclic_reduction(
        alpha * a[p],
        d[o] + alpha * c[p] + gamma * a[q],
        gamma * c[q],
        r[o] + alpha[:, None] * r[p] + gamma[:, None] * r[q],
    )
    acc = r[0::2].copy()
    acc[1:] -= a[2::2, None] * x[1::2]
    acc[:-1] -= c[0 : n - 1 : 2, None] * x[1::2]
    x[0::2] = acc / d[0::2, None]
    return x[:m]


def fill_rates(
    t: np.ndarray, q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations at the knots, missing ones from natural cubic splines.

    No velocities: the first and second derivatives of the spline through the positions (given
    accelerations are kept). Velocities but no accelerations: the derivative of the spline
    through the velocities. Given arrays are returned as they are. A single point gets zeros
    (a stream estimates its rates with
    :class:`~pt1300_dynamics.control.stream.StreamDifferentiator` instead). For a trajectory
    that must start and end at rest, see :func:`rest_to_rest_spline`.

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
        return (np.zeros_like(q) if qd is None else qd, np.zeros_like(q) if qdd is None else qdd)
    if qd is None:
        qd, curvature = spline_derivatives(t, q)
        qdd = curvature if qdd is None else qdd
    elif qdd is None:
        qdd, _ = spline_derivatives(t, qd)
    return qd, qdd


def rest_to_rest_spline(t: npt.ArrayLike, q: npt.ArrayLike) -> JointPoints:
    """The C2 cubic spline through positions that starts and ends at rest: knots with rates.

    Velocity *and* acceleration are zero at both ends. A cubic spline through ``n`` points has
    two free conditions only, so one knot is added inside the first segment and one inside the
    last (their midpoints; the thirds of a lone segment), at positions solved with the spline
    (Biagiotti and Melchiorri, Trajectory Planning for Automatic Machines and Robots, 2008,
    sec. 4.4.4): the system stays tridiagonal and diagonally dominant. Every given point is a
    knot; the quintic Hermite through the returned knots (:func:`sample_quintic`) is the spline.

    Parameters
    ----------
    t : ndarray (n,), n >= 2, strictly increasing
    q : ndarray (n, m)

    Returns
    -------
    JointPoints
        ``t``, ``q``, ``qd``, ``qdd`` at the ``n + 2`` knots (the given points and the two added).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(q, dtype=float)
    n = len(t)
    if n < 2:
        raise ValueError(f'a rest-to-rest spline needs >= 2 points, got {n}')
    if n == 2:
        added = t[0] + (t[1] - t[0]) * np.array([1.0 / 3.0, 2.0 / 3.0])
        tau = np.array([t[0], added[0], added[1], t[1]])
    else:
        tau = np.concatenate(([t[0], 0.5 * (t[0] + t[1])], t[1:-1], [0.5 * (t[-2] + t[-1]), t[-1]]))
    m = len(tau)
    yk = np.empty((m,) + y.shape[1:])
    yk[0], yk[-1] = y[0], y[-1]
    yk[2:-2] = y[1:-1]
    yk[1] = y[0]  # placeholders: the added knots' positions are solved below
    yk[-2] = y[-1]
    h = np.diff(tau)
    # y[1] = y[0] + h0^2 M[1] / 6 and y[-2] = y[-1] + h[-1]^2 M[-2] / 6 (zero end velocity and
    # curvature); rows 1 .. m-2 of the curvature equations with those substituted
    alpha, beta = h[0] ** 2 / 6.0, h[-1] ** 2 / 6.0
    k = m - 2  # unknowns M[1] .. M[m-2]
    a = np.concatenate(([0.0], h[1:-1]))
    d = 2.0 * (h[:-1] + h[1:])
    c = np.concatenate((h[1:-1], [0.0]))
    d[0] += 6.0 * alpha * (1.0 / h[1] + 1.0 / h[0])
    d[-1] += 6.0 * beta * (1.0 / h[-2] + 1.0 / h[-1])
    if k > 1:
        a[1] -= 6.0 * alpha / h[1]  # row 2's M[1] term, through y[1]
        c[-2] -= 6.0 * beta / h[-2]  # row m-3's M[m-2] term, through y[-2]
    slope = np.diff(yk, axis=0) / h[:, None]  # with the added knots' placeholders
    rhs = 6.0 * (slope[1:] - slope[:-1])  # the added knots' own part is in a, c and d
    M = np.zeros_like(yk)
    M[1:-1] = _cyclic_reduction(a, d, c, rhs.reshape(k, -1)).reshape(rhs.shape)
    yk[1] = y[0] + alpha * M[1]
    yk[-2] = y[-1] + beta * M[-2]
    slope = np.diff(yk, axis=0) / h[:, None]
    dy = np.empty_like(yk)
    dy[:-1] = slope - h[:, None] * (2.0 * M[:-1] + M[1:]) / 6.0
    dy[-1] = slope[-1] + h[-1] * (M[-2] + 2.0 * M[-1]) / 6.0
    dy[0] = dy[-1] = 0.0  # zero by construction, exact as asked (a JTC checks it)
    return JointPoints(tau, yk, dy, M)


def sample_quintic(
    t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, at: float | npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities and accelerations at time(s) ``at`` between the knots.

    Quintic Hermite per segment (matches position, velocity and acceleration at both knots, as
    ros2_control's JTC does when accelerations are given); clamped to the first/last knot.

    Parameters
    ----------
    t : ndarray (n,)
        Knot times, s, strictly increasing.
    q, qd, qdd : ndarray (n, 4)
        Knot positions (rad), velocities (rad/s), accelerations (rad/s^2).
    at : float or ndarray (m,)
        Sample time(s), s.

    Returns
    -------
    pos, vel, acc : ndarray (4,) for a scalar ``at``, else (m, 4)
    """
    if np.ndim(at) == 0:  # the node's playback tick: no array bookkeeping
        if at <= t[0]:
            return q[0], qd[0], qdd[0]
        if at >= t[-1]:
            return q[-1], qd[-1], qdd[-1]
        i = int(np.searchsorted(t, at, side='right')) - 1
        h, dt = float(t[i + 1] - t[i]), float(at - t[i])
        ends = (q[i], qd[i], qdd[i], q[i + 1], qd[i + 1], qdd[i + 1])
        # per joint on Python floats: the same operations, without numpy's per-call overhead
        out = [_quintic(h, dt, *v) for v in zip(*(np.asarray(e).tolist() for e in ends))]
        return tuple(np.array(v) for v in zip(*out))
    at = np.asarray(at, dtype=float)
    n = len(t)
    if n < 2:
        return (np.repeat(np.asarray(x)[:1], len(at), axis=0) for x in (q, qd, qdd))
    at = np.clip(at, t[0], t[-1])
    i = np.clip(np.searchsorted(t, at, side='right') - 1, 0, n - 2)
    h = (t[i + 1] - t[i])[:, None]
    pos, vel, acc = _quintic(
        h, (at - t[i])[:, None], q[i], qd[i], qdd[i], q[i + 1], qd[i + 1], qdd[i + 1]
    )
    end = at >= t[-1]  # exactly the last knot, not its value through the last segment
    pos[end], vel[end], acc[end] = q[-1], qd[-1], qdd[-1]
    return pos, vel, acc


def _quintic(h, dt, q0, qd0, qdd0, q1, qd1, qdd1):
    """The quintic Hermite segment of length ``h`` at ``dt`` from its start (broadcasting)."""
    s = dt / h
    p0, v0, a0 = q0, qd0 * h, qdd0 * h * h
    p1, v1, a1 = q1, qd1 * h, qdd1 * h * h
    # Coefficients of p(s) = c0 + c1 s + ... + c5 s^5 on s in [0, 1].
    c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5))))
    vel = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    acc = a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return pos, vel / h, acc / (h * h)


def uniform_times(
    start: float, stop: float, period: float, max_points: int = 100_000
) -> np.ndarray:
    """Sample times from ``start`` to ``stop`` (s) every ``period`` s, ``stop`` exactly included.

    The rule: ``start + k * period`` for ``k = 0, 1, ...`` while before ``stop``, then ``stop``
    itself; so every interval is ``period`` except the last, which is in (0, period]. A grid
    point within 1e-9 ``period`` of ``stop`` is taken as ``stop`` (no sliver interval from
    rounding: the last interval is then up to (1 + 1e-9) ``period``). ``start == stop`` gives
    the one time ``[start]``.

    Raises
    ------
    ValueError
        ``period`` not finite and > 0, ``stop < start``, or more than ``max_points`` times.
    """
    start, stop, period = float(start), float(stop), float(period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f'period must be finite and > 0 s, got {period}')
    if not (math.isfinite(start) and math.isfinite(stop) and stop >= start):
        raise ValueError(f'Expected finite start <= stop, got {start}, {stop}')
    intervals = (stop - start) / period - 1e-9
    if not intervals < max_points - 1:  # also catches inf (a period far below the span)
        raise ValueError(
            f'{stop - start:.9g} s every {period:.9g} s is more than max_points = '
            f'{max_points} samples'
        )
    k = max(0, math.ceil(intervals))
    return np.append(start + period * np.arange(k), stop)


def knot_grid(t: npt.ArrayLike, period: float, max_points: int = 100_000) -> np.ndarray:
    """Sample times that keep every knot: each segment split into equal steps <= ``period``.

    Segment ``[t[i], t[i+1]]`` of length ``h`` gets ``ceil(h / period)`` equal steps (a step
    within 1e-9 ``period`` of fitting counts as fitting), so the grid is uniform wherever the
    knots are ``period`` apart or a multiple of it, and every knot is a grid point. Keeping the
    knots matters: the node's splines through positions-only points jump in jerk there, and a
    grid interval straddling a knot would make JTC's quintic between grid points miss the
    spline's acceleration (docs/FEEDFORWARD.md).

    Raises
    ------
    ValueError
        ``period`` not finite and > 0, or more than ``max_points`` times.
    """
    t = np.asarray(t, dtype=float)
    period = float(period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f'period must be finite and > 0 s, got {period}')
    if t.size < 2:
        return t.copy()
    h = np.diff(t)
    with np.errstate(over='ignore'):
        steps = np.maximum(1.0, np.ceil(h / period - 1e-9))
    total = float(np.sum(steps)) + 1.0
    if not total <= max_points:
        raise ValueError(
            f'{t[-1] - t[0]:.9g} s every {period:.9g} s is more than max_points '
            f'= {max_points} samples'
        )
    steps = steps.astype(np.int64)
    seg = np.repeat(np.arange(h.size), steps)
    first = np.cumsum(steps) - steps
    k = np.arange(seg.size) - first[seg]
    return np.append(t[seg] + h[seg] * (k / steps[seg]), t[-1])


def resample_uniform(
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    period: float,
    max_points: int = 100_000,
) -> JointPoints:
    """The trajectory through the knots resampled every ``period`` s or less (quintic Hermite).

    The grid is :func:`knot_grid`: every knot kept, each segment split in equal steps <=
    ``period``. Positions, velocities and accelerations are those of the node's playback
    (quintic Hermite between the knots), so the resampled trajectory is the input trajectory,
    sampled more densely.

    Parameters
    ----------
    t : ndarray (n,)
        Knot times, s, finite and strictly increasing.
    q, qd, qdd : ndarray (n, 4)
        Knot positions (rad), velocities (rad/s) and accelerations (rad/s^2); fill missing
        rates first with :func:`fill_rates`.
    period : float
        Largest grid step, s, finite and > 0.
    max_points : int
        Largest grid accepted (a guard against a tiny period on a long trajectory).

    Returns
    -------
    JointPoints
        ``t`` (m,) and ``q``, ``qd``, ``qdd`` (m, 4) on the grid.

    Raises
    ------
    ValueError
        Bad shapes, times not strictly increasing, or a bad period / too many points.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise ValueError(
            f'Expected `t` finite and strictly increasing with shape (n,), got {t.shape}'
        )
    arrays = [np.asarray(x, dtype=float) for x in (q, qd, qdd)]
    for name, x in zip(('q', 'qd', 'qdd'), arrays):
        if x.shape != (t.size, 4):
            raise ValueError(f'Expected `{name}` to have shape ({t.size}, 4), got {x.shape}')
    grid = knot_grid(t, period, max_points)
    return JointPoints(grid, *sample_quintic(t, *arrays, grid))
