"""Excitation trajectories for identification: periodic finite Fourier series (Swevers et al. 1997).

Each joint follows ::

    q_j(t) = q0_j + sum_l  a_jl / (w l) sin(w l t) - b_jl / (w l) cos(w l t),   w = 2 pi / T

so that ``qd_j = sum_l a_jl cos(w l t) + b_jl sin(w l t)``: periodic in ``T`` with its rates, so
measurements can be averaged over periods and a trajectory can be repeated without a jump. The
coefficients minimize the condition number of the base regressor (unit-norm columns, so units
do not weigh in) on the sampled period, inside the position, velocity, acceleration, elbow
(``q3 - q2``) and joint torque limits of the nominal model (drive train included), each with a
relative margin. scipy's SLSQP does the constrained minimization (imported here only) on a
coarse grid; every iterate is a candidate, brought inside the limits on the returned grid by
scaling its amplitudes about its centre, and the best of them by the returned grid's own
condition number is the design (SLSQP's iterates need not be feasible, nor its last one).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.model import Robot
from . import regressor as reg

__all__ = ['Excitation', 'fourier_series', 'design_excitation', 'excitation_margins']


class Excitation(NamedTuple):
    """A designed excitation: one period sampled at ``dt`` (rows = samples, ``t`` from 0).

    ``coefficients`` are ``(q0 (4,), a (4, N), b (4, N))`` of :func:`fourier_series`;
    ``condition`` the condition number of the base regressor on the samples; ``margins`` the
    smallest relative margin of these samples to each limit kind (position, velocity,
    acceleration, elbow, torque), never below the margin asked for. ``improved`` is False when
    the optimization found nothing clearly (1 %) better than its feasible start, so that the
    design is the start or as good as it; ``message`` says what was found, in words.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    period: float
    coefficients: tuple
    condition: float
    margins: dict
    improved: bool
    message: str


def fourier_series(
    coefficients: Sequence[npt.ArrayLike], period: float, t: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q, qd, qdd)``, each (n, 4), of the finite Fourier series at times ``t`` (s)."""
    q0, a, b = (np.asarray(c, dtype=float) for c in coefficients)
    t = np.asarray(t, dtype=float)
    N = a.shape[-1]
    wl = 2.0 * np.pi / period * np.arange(1, N + 1)  # (N,)
    s, c = np.sin(t[:, None] * wl), np.cos(t[:, None] * wl)  # (n, N)
    q = q0 + (s / wl) @ a.T - (c / wl) @ b.T
    qd = c @ a.T + s @ b.T
    qdd = (-s * wl) @ a.T + (c * wl) @ b.T
    return q, qd, qdd


def _limits(robot, max_acceleration):
    lim = robot.limits
    return dict(
        lower=lim.position_lower,
        upper=lim.position_upper,
        velocity=lim.velocity,
        acceleration=np.broadcast_to(np.asarray(max_acceleration, dtype=float), (4,)),
        elbow=(lim.elbow_lower, lim.elbow_upper),
        effort=lim.effort,
    )


def excitation_margins(
    robot: Robot,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    payload_mass: float = 0.0,
    max_acceleration: float = 6.0,
    torque: bool = True,
) -> np.ndarray:
    """Per-sample relative margins to every limit, (n, 34): >= 0 inside.

    Position (8: lower, upper), velocity (8), acceleration (8), elbow (2) and joint torque (8,
    the nominal model with its drive train and ``payload_mass``; left out with
    ``torque=False``), each divided by its limit (positions and the elbow by the range).
    """
    from ..core.drive import drive_torques

    L = _limits(robot, max_acceleration)
    tau = drive_torques(robot, q, qd, qdd, payload_mass=payload_mass).total if torque else None
    return _relative_margins(L, q, qd, qdd, tau)


def _relative_margins(L, q, qd, qdd, tau):
    span = L['upper'] - L['lower']
    elbow = q[:, 2] - q[:, 1]
    e_span = L['elbow'][1] - L['elbow'][0]
    parts = [
        (q - L['lower']) / span,
        (L['upper'] - q) / span,
        1.0 - qd / L['velocity'],
        1.0 + qd / L['velocity'],
        1.0 - qdd / L['acceleration'],
        1.0 + qdd / L['acceleration'],
        ((elbow - L['elbow'][0]) / e_span)[:, None],
        ((L['elbow'][1] - elbow) / e_span)[:, None],
    ]
    if tau is not None:
        parts += [1.0 - tau / L['effort'], 1.0 + tau / L['effort']]
    return np.concatenate(parts, axis=1)


_KINDS = (
    ('position', slice(0, 8)),
    ('velocity', slice(8, 16)),
    ('acceleration', slice(16, 24)),
    ('elbow', slice(24, 26)),
    ('torque', slice(26, 34)),
)


def _condition(robot, base, q, qd, qdd):
    return _condition_of(reg.regressor(robot, q, qd, qdd), base)


def _condition_of(Y, base):
    Y = Y[..., base.columns][..., base.independent]
    A = Y.reshape(-1, Y.shape[-1])
    # einsum, not BLAS: this Gram is above OpenBLAS's threading threshold, whose thread hand-off
    # costs ~100x the product on a loaded 2-core machine (and SLSQP asks for it ~50x an iteration)
    gram = np.einsum('ij,ik->jk', A, A)
    d = 1.0 / np.sqrt(np.maximum(np.diag(gram), 1e-300))  # unit-norm columns
    ev = np.linalg.eigvalsh(gram * d[:, None] * d[None, :])
    return float(np.sqrt(ev[-1] / max(ev[0], 1e-300 * ev[-1])))


# A design counts as improved when its condition number is below this fraction of the start's
# (smaller gains are within what the returned grid alone moves it by)
_IMPROVED = 0.99
# How far past the asked margin (relative to a limit) the amplitude scale that brings a
# candidate inside aims, so that the exact check after it is never decided by rounding
_INSIDE = 1e-6


def design_excitation(
    robot: Robot,
    period: float = 10.0,
    harmonics: int = 5,
    dt: float = 0.005,
    payload_mass: float = 0.0,
    max_acceleration: float = 6.0,
    margin: float = 0.05,
    samples: int = 120,
    seed: int = 0,
    maxiter: int = 30,
    restarts: int = 1,
    friction: bool = True,
) -> Excitation:
    """Design a periodic excitation minimizing the base regressor's condition number.

    SLSQP minimizes the condition number on ``samples`` points per period, within the limits
    there. Its iterates are not always feasible, and it may end far outside the limits when it
    runs out of iterations, so every iterate (and the start) is a candidate: its amplitudes
    about its centre ``q0`` are scaled down until every sample of the returned grid (spacing
    ``dt``) keeps ``margin`` to every limit (positions, rates and the elbow shrink linearly with
    the scale; the torque is checked), and the candidate with the smallest condition number on
    the returned grid is the design.

    Parameters
    ----------
    robot : Robot
        The nominal model: its limits, and its torques for the torque limit.
    period : float
        T, s (the fundamental frequency is 1 / T).
    harmonics : int
        N, harmonics per joint (4 (2N + 1) coefficients).
    dt : float
        Sample spacing of the returned period, s: the design's limits and condition number are
        those of these samples.
    payload_mass : float
        The mass held during the measurement, kg (torque limit).
    max_acceleration : float or array_like (4,)
        rad/s^2; the YAML has no acceleration limit. The default is the paper's move (peaks near
        6 rad/s^2).
    margin : float
        Relative margin kept to every limit.
    samples : int
        Samples per period the optimization checks the limits and the condition number on.
    seed : int
        The random start.
    maxiter : int
        SLSQP iterations per start.
    restarts : int
        Random starts (the best design over all is kept).
    friction : bool
        Include the friction columns in the base regressor.

    Returns
    -------
    Excitation
        ``improved`` is False, and ``message`` says so, when no candidate has a condition number
        clearly (1 %) below the start's: the design is then the start or as good as it.

    Raises
    ------
    ValueError
        Bad arguments, or no random start fits inside the limits with ``margin``.
    """
    from scipy.optimize import minimize

    from .identification import base_parameters, unknown_columns

    if period <= 0.0 or harmonics < 1 or dt <= 0.0 or restarts < 1:
        raise ValueError(
            f'expected period > 0 s, harmonics >= 1, dt > 0 s, restarts >= 1; got '
            f'{period}, {harmonics}, {dt}, {restarts}'
        )
    base = base_parameters(robot, unknown_columns(robot, friction), seed=seed)
    L = _limits(robot, max_acceleration)
    rng = np.random.default_rng(seed)
    N = int(harmonics)
    ts = np.arange(samples) * period / samples
    t = np.arange(int(round(period / dt))) * dt  # the returned grid
    centre = 0.5 * (L['lower'] + L['upper'])
    elbow_mid = 0.5 * (L['elbow'][0] + L['elbow'][1])
    centre[2] = np.clip(centre[1] + elbow_mid, L['lower'][2], L['upper'][2])

    def unpack(x):
        return x[:4], x[4 : 4 + 4 * N].reshape(4, N), x[4 + 4 * N :].reshape(4, N)

    def states(x):
        return fourier_series(unpack(x), period, ts)

    pi = reg.standard_parameters(robot, payload_mass)  # Y @ pi: the torques of drive_torques
    memo = {}

    def evaluated(x):  # SLSQP asks the objective and the constraints at the same points
        key = x.tobytes()
        if key not in memo:
            if len(memo) >= 256:
                memo.clear()
            q, qd, qdd = states(x)
            Y = reg.regressor(robot, q, qd, qdd)
            memo[key] = (q, qd, qdd, np.log(_condition_of(Y, base)), Y @ pi)
        return memo[key]

    def objective(x):
        return evaluated(x)[3]

    def constraints(x):
        q, qd, qdd, _, tau = evaluated(x)
        return _relative_margins(L, q, qd, qdd, tau).ravel() - margin

    def joint_margin(x, j):  # the limits of joint j alone: position, velocity, acceleration
        q, qd, qdd = states(x)
        m = excitation_margins(robot, q, qd, qdd, payload_mass, max_acceleration, torque=False)
        return np.min(m[:, [j, 4 + j, 8 + j, 12 + j, 16 + j, 20 + j]]) - margin

    def fill(x):
        # each joint's amplitude scaled to its own limits (bisection), then all together shrunk
        # until the coupled ones (elbow, torque) hold: a start that moves a lot
        x = x.copy()
        for j in range(4):
            idx = np.concatenate([4 + j * N + np.arange(N), 4 + 4 * N + j * N + np.arange(N)])
            lo, hi = 0.0, 64.0
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                trial = x.copy()
                trial[idx] *= mid
                lo, hi = (mid, hi) if joint_margin(trial, j) >= 0.0 else (lo, mid)
            x[idx] *= lo
        for _ in range(60):
            if np.min(constraints(x)) >= 0.0:
                return x
            x[4:] *= 0.9
        return None

    def scaled(x, s):
        y = x.copy()
        y[4:] *= s
        return y

    def inside(x):
        return (
            np.min(
                excitation_margins(
                    robot, *fourier_series(unpack(x), period, t), payload_mass, max_acceleration
                )
            )
            >= margin
        )

    def brought_inside(x):
        # x with its amplitudes scaled by the largest s in [0, 1] found for which the returned
        # grid keeps the margin; None when not even its centre (s = 0) does
        if inside(x):
            return x
        # position, velocity, acceleration and elbow margins are affine in s: c + s (m1 - c)
        rest = np.zeros((1, 4))
        c = excitation_margins(
            robot, x[None, :4], rest, rest, payload_mass, max_acceleration, torque=False
        )
        d = (
            excitation_margins(
                robot,
                *fourier_series(unpack(x), period, t),
                payload_mass,
                max_acceleration,
                torque=False,
            )
            - c
        )
        with np.errstate(divide='ignore', invalid='ignore'):
            bound = np.where(d < 0.0, (margin + _INSIDE - c) / d, np.inf)
        hi = float(np.clip(np.min(bound), 0.0, 1.0))
        if inside(scaled(x, hi)):
            return scaled(x, hi)
        if not inside(scaled(x, 0.0)):
            return None
        lo = 0.0  # the torque binds, not monotone in s: bisection, lo always checked inside
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if inside(scaled(x, mid)) else (lo, mid)
        return scaled(x, lo)

    # SLSQP: one dense QP per iteration suits a few dozen unknowns under thousands of smooth
    # constraints; that its iterates may leave the limits is what the candidates below absorb
    starts, iterates = [], []
    for _ in range(4 * restarts):
        x0 = fill(np.concatenate([centre, rng.normal(size=8 * N)]))
        if x0 is None:
            continue
        starts.append(x0)
        res = minimize(
            objective,
            x0,
            method='SLSQP',
            constraints=[{'type': 'ineq', 'fun': constraints}],
            callback=lambda xk: iterates.append(np.array(xk, dtype=float)),
            options={'maxiter': maxiter, 'ftol': 1e-6},
        )
        iterates.append(np.asarray(res.x, dtype=float))
        if len(starts) == restarts:
            break
    candidates = {x.tobytes(): x for x in starts + iterates}

    def design(x):  # (condition on the returned grid, coefficients) of x brought inside
        y = brought_inside(x)
        if y is None:
            return None
        return _condition(robot, base, *fourier_series(unpack(y), period, t)), y

    scored = {key: design(x) for key, x in candidates.items()}
    from_starts = [scored[x.tobytes()] for x in starts if scored[x.tobytes()] is not None]
    if not from_starts:
        raise ValueError(
            f'no random start fits inside the limits with a margin of {margin:g} '
            f'(period {period:g} s, {N} harmonics, payload {payload_mass:g} kg)'
        )
    condition, x = min((s for s in scored.values() if s is not None), key=lambda s: s[0])
    start = min(s[0] for s in from_starts)
    improved = condition < _IMPROVED * start
    if improved:
        message = f'condition number {condition:.4g}, from {start:.4g} at the start'
    else:
        message = (
            f'no design better than the start found ({maxiter} SLSQP iterations, '
            f"{len(starts)} start(s)): condition number {condition:.4g}, the start's "
            f'{start:.4g}; more iterations, restarts or another seed may find one'
        )
    q, qd, qdd = fourier_series(unpack(x), period, t)
    m = excitation_margins(robot, q, qd, qdd, payload_mass, max_acceleration)
    margins = {k: float(np.min(m[:, s])) for k, s in _KINDS}
    return Excitation(
        t, q, qd, qdd, float(period), unpack(x), float(condition), margins, bool(improved), message
    )


# Playing an excitation on a robot at rest: faded in and out (ROS-free; ros/ sends it).
__all__ += ['FadedExcitation', 'fade_window', 'faded_excitation']


class FadedExcitation(NamedTuple):
    """An excitation played from rest to rest: see :func:`faded_excitation`.

    ``t`` (n,) s from 0; ``q``, ``qd``, ``qdd`` (n, 4); ``start`` (4,) the pose it starts and
    ends at, at rest; ``fade`` s; ``periods``; ``margins`` the smallest relative margin to each
    limit kind (as :attr:`Excitation.margins`, >= 0 inside).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    start: np.ndarray
    fade: float
    periods: int
    margins: dict


def fade_window(s: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quintic smoothstep ``10 s^3 - 15 s^4 + 6 s^5`` and its first two derivatives in ``s``.

    0 at ``s <= 0`` and 1 at ``s >= 1`` with zero slope and curvature at both ends, so a
    trajectory multiplied by it starts at rest (velocity and acceleration zero) and joins the
    unfaded one with continuous velocity and acceleration.
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    w = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    dw = 30.0 * s**2 * (1.0 - s) ** 2
    ddw = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return w, dw, ddw


def faded_excitation(
    robot: Robot,
    excitation: Excitation,
    periods: int = 1,
    fade: float | None = None,
    dt: float | None = None,
    payload_mass: float = 0.0,
    max_acceleration: npt.ArrayLike = 6.0,
) -> FadedExcitation:
    """The excitation's ``periods`` whole periods, faded in from rest and out to rest.

    The Fourier amplitudes are windowed, ``q(t) = q0 + w(t) (q_exc(t - fade) - q0)``, with ``w``
    the smoothstep :func:`fade_window` rising over the first ``fade`` seconds and falling over
    the last, and 1 between: the trajectory starts and ends at rest at ``q0`` (the series'
    offset, the middle of the joint ranges), and for ``fade <= t <= fade + periods T`` it *is*
    the excitation from its phase 0 (all rates included). Positions and the elbow stay inside
    their limits by construction (each sample lies between ``q0`` and the excitation's); the
    window's own rates add to velocity, acceleration and torque, so every sample is checked
    against every limit (no margin required) and a fade too short is refused.

    Parameters
    ----------
    robot : Robot
        The nominal model the excitation was designed on (limits, torques).
    excitation : Excitation
    periods : int
        Whole periods at full amplitude, >= 1.
    fade : float, optional
        Seconds of each fade; default one period.
    dt : float, optional
        Sample spacing, s; default the excitation's.
    payload_mass, max_acceleration
        As given to :func:`design_excitation` (torque and acceleration limits).

    Returns
    -------
    FadedExcitation

    Raises
    ------
    ValueError
        A fade that leaves a limit, naming the limit and the shortest fade (of 1.25x steps)
        that keeps all of them.
    """
    T = excitation.period
    fade = T if fade is None else float(fade)
    dt = float(excitation.t[1] - excitation.t[0]) if dt is None else float(dt)
    if int(periods) != periods or periods < 1 or not fade > 0.0 or not dt > 0.0:
        raise ValueError(
            f'expected whole periods >= 1, fade > 0 s, dt > 0 s; got {periods}, {fade}, {dt}'
        )
    periods = int(periods)

    def build(fade):
        total = 2.0 * fade + periods * T
        n = int(np.ceil(total / dt - 1e-9))
        t = np.append(np.arange(n) * dt, total)  # the last sample at the end, at rest
        q0 = np.asarray(excitation.coefficients[0], dtype=float)
        q, qd, qdd = fourier_series(excitation.coefficients, T, t - fade)
        p = q - q0
        rise, drise, ddrise = fade_window(t / fade)
        fall, dfall, ddfall = fade_window((total - t) / fade)
        w = (rise * fall)[:, None]  # one of them is 1 wherever the other is not
        dw = ((drise * fall - rise * dfall) / fade)[:, None]
        ddw = ((ddrise * fall - 2.0 * drise * dfall + rise * ddfall) / fade**2)[:, None]
        return (
            t,
            q0 + w * p,
            w * qd + dw * p,
            w * qdd + 2.0 * dw * qd + ddw * p,
            q0,
        )

    def margins(traj):
        m = excitation_margins(robot, *traj[1:4], payload_mass, max_acceleration)
        return {k: float(np.min(m[:, s])) for k, s in _KINDS}

    traj = build(fade)
    got = margins(traj)
    if min(got.values()) < 0.0:
        worst = min(got, key=got.get)
        longer = fade
        for _ in range(20):
            longer *= 1.25
            if min(margins(build(longer)).values()) >= 0.0:
                break
        else:
            longer = None
        hint = f'; {longer:.3g} s keeps every limit' if longer else ''
        raise ValueError(
            f'a fade of {fade:g} s leaves the {worst} limit by {-100.0 * got[worst]:.2f} %{hint}'
        )
    t, q, qd, qdd, q0 = traj
    return FadedExcitation(t, q, qd, qdd, q0, fade, periods, got)
