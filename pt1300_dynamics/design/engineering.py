"""Answers for a palletizing-cell designer, from the same Kane core.

* :func:`motor_sizing` - per-axis peak/RMS torque (joint and motor side), speeds, power, energy
  per cycle, and the margin to every limit, for a move or a recorded trajectory.
* :func:`max_payload` / :func:`max_payload_along` - the largest payload within the joint torque
  limits at a state or along a path: torques are affine in the payload mass, so it is solved
  exactly, not searched.
* :func:`fastest_duration` - the shortest modified-trapezoid move time within torque and speed
  limits: on a fixed path the dynamic torques scale exactly as ``1/T^2`` (``qd ~ 1/T``,
  ``qdd ~ 1/T^2``), so every sample gives a bound on ``1/T^2`` in closed form.
* :func:`cycle_time` - the standard pick-lift-swing-place cycle and its cycles per hour.
* :func:`simulate_tracking` - forward dynamics under PD with and without the Kane feedforward.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from os import PathLike
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.drive import drive_torques, require_drive
from ..core.dynamics import forward_dynamics, inverse_dynamics
from ..core.interpolation import fill_rates
from ..core.kinematics import as_joint_array
from ..core.model import Payload, Robot
from ..core.motion import PlanningError, Trajectory, linear_move_at
from ..io.plots import pyplot, save_figure
from ..io.tables import read_joint_csv

__all__ = [
    'Sizing',
    'motor_sizing',
    'read_trajectory_csv',
    'PayloadLimit',
    'max_payload',
    'max_payload_along',
    'FastestMove',
    'fastest_duration',
    'CycleTime',
    'STANDARD_CYCLE',
    'cycle_time',
    'Tracking',
    'simulate_tracking',
    'write_sizing_csv',
    'plot_sizing',
    'plot_tracking',
]


# --------------------------------------------------------------------------------------------
class Sizing(NamedTuple):
    """Per-axis motor sizing figures, each (4,) unless noted; margins are ``1 - use / limit``."""

    peak_torque_joint: np.ndarray  # N*m
    rms_torque_joint: np.ndarray
    peak_torque_motor: np.ndarray  # N*m, motor side
    rms_torque_motor: np.ndarray
    peak_speed_joint: np.ndarray  # rad/s
    peak_speed_motor: np.ndarray  # rad/s
    peak_power: np.ndarray  # W, |tau qd| at the joint = at the motor shaft
    energy_motoring: np.ndarray  # J per cycle, int max(P, 0) dt (no regeneration)
    energy_net: np.ndarray  # J per cycle, int P dt
    margin_joint_torque: np.ndarray  # to joints.effort
    margin_motor_peak: np.ndarray  # to drive.motor_peak_torque
    margin_motor_rated: np.ndarray  # RMS to drive.motor_rated_torque
    margin_motor_speed: np.ndarray  # to drive.motor_max_speed
    margin_joint_speed: np.ndarray  # to joints.velocity
    t: np.ndarray  # (n,) samples, for plots
    torque_motor: np.ndarray  # (n, 4)
    speed_motor: np.ndarray  # (n, 4)


def _trapz(y, t):
    return np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)[:, None], axis=0)


def motor_sizing(
    robot: Robot,
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> Sizing:
    """Motor sizing report of a sampled trajectory (rows = samples), drive train included."""
    drive = require_drive(robot)
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0.0):
        raise ValueError(f'Expected `t` strictly increasing with >= 2 samples, got {t.shape}')
    eff = drive_torques(robot, q, qd, qdd, payload_mass)
    qd = np.asarray(qd, dtype=float)
    span = t[-1] - t[0]
    power = eff.total * qd
    peak_j = np.max(np.abs(eff.total), axis=0)
    peak_m = np.max(np.abs(eff.motor), axis=0)
    rms_j = np.sqrt(_trapz(eff.total**2, t) / span)
    rms_m = np.sqrt(_trapz(eff.motor**2, t) / span)
    speed_j = np.max(np.abs(qd), axis=0)
    speed_m = np.max(np.abs(eff.motor_speed), axis=0)
    return Sizing(
        peak_j,
        rms_j,
        peak_m,
        rms_m,
        speed_j,
        speed_m,
        np.max(np.abs(power), axis=0),
        _trapz(np.maximum(power, 0.0), t),
        _trapz(power, t),
        1.0 - peak_j / robot.limits.effort,
        1.0 - peak_m / drive.motor_peak_torque,
        1.0 - rms_m / drive.motor_rated_torque,
        1.0 - speed_m / drive.motor_max_speed,
        1.0 - speed_j / robot.limits.velocity,
        t,
        eff.motor,
        np.asarray(eff.motor_speed),
    )


def read_trajectory_csv(
    path: str | PathLike, joint_names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read a recorded trajectory: columns ``t`` and ``q_<joint>`` (``pt1300 move --csv``).

    ``qd_<joint>`` and ``qdd_<joint>`` are used when present; missing ones come from
    :func:`~pt1300_dynamics.core.interpolation.fill_rates`, as the node fills messages without them
    (spline through the positions; with velocities only, the derivative of the spline through
    the velocities).
    Returns ``(t, q, qd, qdd)``.
    """
    t, columns = read_joint_csv(path, joint_names)
    q = columns('q')
    qd, qdd = fill_rates(t, q, columns('qd'), columns('qdd'))
    return t, q, qd, qdd


# --------------------------------------------------------------------------------------------
class PayloadLimit(NamedTuple):
    """Largest payload (kg) within the joint torque limits and where it binds.

    ``joint`` binds it at ``sample`` (along a path). ``mass`` is ``inf`` when no joint is loaded
    by the payload, and 0 with ``feasible=False`` when the arm exceeds a limit even without one.
    """

    mass: float
    joint: int
    sample: int
    feasible: bool


def _affine_in_mass(robot, q, qd, qdd, drive):
    """Torques ``tau0 + m tau1`` (exactly affine in the payload mass m)."""
    if drive:
        t0 = drive_torques(robot, q, qd, qdd, payload_mass=0.0).total
        t1 = drive_torques(robot, q, qd, qdd, payload_mass=1.0).total - t0
    else:
        t0 = inverse_dynamics(robot, q, qd, qdd, payload_mass=0.0).total
        t1 = inverse_dynamics(robot, q, qd, qdd, payload_mass=1.0).total - t0
    return t0, t1


def _max_mass(robot, t0, t1):
    lim = robot.limits.effort
    t0 = np.atleast_2d(t0)
    t1 = np.atleast_2d(t1)
    if np.any(np.abs(t0) > lim):
        i, j = np.argwhere(np.abs(t0) > lim)[0]
        return PayloadLimit(0.0, int(j), int(i), False)
    with np.errstate(divide='ignore', invalid='ignore'):
        # |t0 + m t1| <= lim with m >= 0: m <= (lim - sign(t1) t0) / |t1|
        bound = np.where(np.abs(t1) > 0.0, (lim - np.sign(t1) * t0) / np.abs(t1), np.inf)
    i, j = np.unravel_index(np.argmin(bound), bound.shape)
    return PayloadLimit(float(bound[i, j]), int(j), int(i), True)


def _shaped(robot, payload):
    """``robot`` carrying ``payload``'s COM offset and inertia (its mass is what is solved for)."""
    if payload is None:
        return robot
    return robot.with_payload(com=payload.com, inertia=payload.inertia)


def max_payload(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    qdd: npt.ArrayLike | None = None,
    drive: bool = False,
    payload: Payload | None = None,
) -> PayloadLimit:
    """Largest payload mass at the TCP holding every joint within its torque limit.

    At rest by default (static); give ``qd``/``qdd`` for a moving state. The counterpart of
    MoveIt's ``getMaxPayload`` for the closed chain. ``drive=True`` adds the drive train.
    ``payload`` (a :class:`~pt1300_dynamics.core.model.Payload`) gives the COM offset and inertia
    the payload has whatever its mass (its own mass is ignored); default the configured ones
    (a point mass). Torques stay affine in the mass with COM and inertia held.
    """
    robot = _shaped(robot, payload)
    q = as_joint_array(q)
    zero = np.zeros_like(q)
    qd = zero if qd is None else qd
    qdd = zero if qdd is None else qdd
    return _max_mass(robot, *_affine_in_mass(robot, q, qd, qdd, drive))


def max_payload_along(
    robot: Robot, trajectory: Trajectory, drive: bool = False, payload: Payload | None = None
) -> PayloadLimit:
    """Largest payload such that every sample of ``trajectory`` stays within the torque limits.

    The path's q(t), qd, qdd do not depend on the payload, so the bound is exact per sample.
    ``payload``: COM offset and inertia held while the mass is solved, as :func:`max_payload`.
    """
    robot = _shaped(robot, payload)
    return _max_mass(
        robot, *_affine_in_mass(robot, trajectory.q, trajectory.qd, trajectory.qdd, drive)
    )


# --------------------------------------------------------------------------------------------
class FastestMove(NamedTuple):
    """Shortest feasible modified-trapezoid duration (s) and what binds it."""

    duration: float
    joint: int  # the binding joint
    limit: str  # 'torque' or 'speed'
    check_margin: float  # smallest margin to any limit when the move is evaluated at `duration`


def _normalised_path(robot, start, goal, samples, branch):
    """The move at T = 1 s on ``samples + 1`` points of normalised time; limits on positions."""
    tau = np.linspace(0.0, 1.0, samples + 1)
    return linear_move_at(robot, start, goal, 1.0, tau, branch=branch, check_limits=False)


def _check_positions(robot, traj):
    from ..core.kinematics import check_joint_limits

    ok, why = check_joint_limits(robot, traj.q)
    if not np.all(ok):
        i = int(np.flatnonzero(~ok)[0])
        raise PlanningError(f'path sample {i} leaves the joint limits: {why[i]}')


def _margins(robot, eff, qd, drive):
    """Smallest ``1 - use/limit`` over samples per joint, torque and speed; (4,), (4,)."""
    torque = 1.0 - np.max(np.abs(eff), axis=0) / robot.limits.effort
    speed = 1.0 - np.max(np.abs(qd), axis=0) / robot.limits.velocity
    if drive:
        d = robot.drive
        speed = np.minimum(
            speed, 1.0 - np.max(np.abs(qd * d.gear_ratio), axis=0) / d.motor_max_speed
        )
    return torque, speed


def _torques(robot, traj, payload_mass, drive):
    if drive:
        return drive_torques(robot, traj.q, traj.qd, traj.qdd, payload_mass).total
    return inverse_dynamics(robot, traj.q, traj.qd, traj.qdd, payload_mass).total


def fastest_duration(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    payload_mass: float | None = None,
    drive: bool = False,
    samples: int = 2000,
    branch: str = 'elbow_up',
    payload: Payload | None = None,
) -> FastestMove:
    """Smallest T such that the modified-trapezoid line stays within every torque and speed limit.

    Rigid body: with the path evaluated once at T = 1 (gravity ``g``, dynamic part ``d`` at T =
    1, speeds ``v``), at T the torque is ``g + d / T^2`` and the speed ``v / T``, so each sample
    and joint bounds ``x = 1/T^2`` in closed form; T is the largest of those bounds. With the
    drive train, viscous friction adds a ``1/T`` term (a quadratic in ``1/T``, still closed form)
    and the smooth Coulomb sign is taken as ``sign(qd)``; the answer is then checked, and refined
    by bisection only if the smooth sign makes the closed form miss.

    The returned duration is checked by evaluating the move at T on the same samples.
    ``payload`` (a :class:`~pt1300_dynamics.core.model.Payload`) replaces the configured payload
    whole (mass, COM offset, inertia); ``payload_mass``, if also given, overrides its mass.
    """
    if payload is not None:
        robot = robot.with_payload(*payload)
    path = _normalised_path(robot, start, goal, samples, branch)
    _check_positions(robot, path)
    m = robot.payload_mass if payload_mass is None else float(payload_mass)
    lim = robot.limits.effort
    rigid = inverse_dynamics(robot, path.q, path.qd, path.qdd, payload_mass=m)
    g = rigid.gravity
    d = rigid.inertial + rigid.coriolis  # at T = 1
    b = np.zeros_like(g)  # coefficient of 1/T
    vmax = robot.limits.velocity
    if drive:
        dr = require_drive(robot)
        g = g + dr.coulomb * np.sign(path.qd)
        b = dr.viscous * path.qd
        d = d + dr.gear_ratio**2 * dr.rotor_inertia * path.qdd
        vmax = np.minimum(vmax, dr.motor_max_speed / dr.gear_ratio)
    if np.any(np.abs(rigid.gravity) > lim):
        i, j = np.argwhere(np.abs(rigid.gravity) > lim)[0]
        raise PlanningError(
            f'{robot.joint_names[j]} exceeds its torque limit at rest on the '
            f'path (sample {i}): no duration is feasible'
        )
    # speed: |v| / T <= vmax
    T_speed = np.max(np.abs(path.qd), axis=0) / vmax
    # torque: |g + b y + d y^2| <= lim with y = 1/T >= 0: the largest y where both
    # d y^2 + b y + g - lim <= 0 and d y^2 + b y + g + lim >= 0 hold from y = 0 on
    y_max = np.minimum(_first_root(d, b, g - lim), _first_root(-d, -b, -g - lim))
    T_torque = np.where(np.isfinite(y_max) & (y_max > 0), 1.0 / y_max, 0.0)
    T_t = np.max(T_torque, axis=0)
    T_all = np.maximum(T_speed, T_t)
    j = int(np.argmax(T_all))
    T = float(T_all[j])
    kind = 'speed' if T_speed[j] >= T_t[j] else 'torque'

    def margin(T):
        traj = linear_move_at(robot, start, goal, T, path.t * T, branch=branch, check_limits=False)
        tq, sp = _margins(robot, _torques(robot, traj, m, drive), traj.qd, drive)
        return float(min(np.min(tq), np.min(sp)))

    check = margin(T)
    if check < -1e-9:  # only the smooth Coulomb sign can make the closed form optimistic
        lo, hi = T, 2.0 * T
        while margin(hi) < 0.0:
            hi *= 2.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if margin(mid) >= 0.0 else (mid, hi)
        T, check = hi, margin(hi)
    return FastestMove(T, j, kind, check)


def _first_root(a, b, c):
    """Smallest y >= 0 where ``a y^2 + b y + c`` turns positive, given ``c <= 0`` (inf: never).

    a > 0: the roots straddle 0 (product c/a <= 0), the upper one is it. a < 0: both roots have
    the sign of -b/a, so they matter only for b > 0 (and real), the smaller being
    ``(-b + sqrt(disc)) / 2a``. a = 0: the linear root if b > 0.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        disc = b * b - 4.0 * a * c
        quad = (-b + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
        root = np.where(
            a > 0,
            quad,
            np.where(
                a < 0,
                np.where((disc >= 0) & (b > 0), quad, np.inf),
                np.where(b > 0, -c / b, np.inf),
            ),
        )
    return np.where(np.isfinite(root) & (root >= 0), root, np.inf)


# --------------------------------------------------------------------------------------------
# The industry's palletizing benchmark cycle: 400 mm up, 2000 mm across, 400 mm down, and back.
STANDARD_CYCLE = {'pick': (1.8, -1.0, 0.6), 'lift': 0.4, 'across': (0.0, 2.0, 0.0)}


class CycleTime(NamedTuple):
    """Segment durations (s), the payload carried on each, total time and cycles per hour."""

    segments: tuple  # ((start, goal, payload_kg, duration_s), ...)
    total: float
    cycles_per_hour: float


def cycle_time(
    robot: Robot,
    payload_mass: float | None = None,
    pick: npt.ArrayLike = STANDARD_CYCLE['pick'],
    lift: float = STANDARD_CYCLE['lift'],
    across: npt.ArrayLike = STANDARD_CYCLE['across'],
    dwell: float = 0.0,
    drive: bool = False,
    payload: Payload | None = None,
) -> CycleTime:
    """Pick-lift-swing-place cycle at the fastest feasible speed of every segment.

    Loaded: lift ``lift`` m, move ``across`` (m, straight line), lower; unloaded: the same back.
    Each segment is a modified-trapezoid line at its :func:`fastest_duration`; ``dwell`` (s) is
    added at the pick and at the place (gripper time). ``payload`` (a
    :class:`~pt1300_dynamics.core.model.Payload`) replaces the configured payload whole on the
    loaded legs; the unloaded legs carry no payload at all (no mass, no inertia).
    """
    if payload is not None:
        robot = robot.with_payload(*payload)
    empty = robot.with_payload(0.0, np.zeros(3), np.zeros(3))
    m = robot.payload_mass if payload_mass is None else float(payload_mass)
    p0 = np.asarray(pick, dtype=float)
    up = p0 + [0.0, 0.0, lift]
    over = up + np.asarray(across, dtype=float)
    place = over - [0.0, 0.0, lift]
    legs = [
        (p0, up, m),
        (up, over, m),
        (over, place, m),
        (place, over, 0.0),
        (over, up, 0.0),
        (up, p0, 0.0),
    ]
    segments = []
    for a, b, mass in legs:
        fast = fastest_duration(robot if mass else empty, a, b, payload_mass=mass, drive=drive)
        segments.append((tuple(a), tuple(b), mass, fast.duration))
    total = sum(s[3] for s in segments) + 2.0 * dwell
    return CycleTime(tuple(segments), total, 3600.0 / total)


# --------------------------------------------------------------------------------------------
class Tracking(NamedTuple):
    """Closed-loop simulation: time, reference, simulated joints and applied torque."""

    t: np.ndarray
    q_ref: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    torque: np.ndarray
    error: np.ndarray  # q - q_ref


def simulate_tracking(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    duration: float,
    kp: npt.ArrayLike,
    kd: npt.ArrayLike,
    feedforward: bool = True,
    q0_offset: npt.ArrayLike | None = None,
    dt: float = 1e-3,
    payload_mass: float | None = None,
) -> Tracking:
    """Forward dynamics of the arm (classical RK4) under PD plus, optionally, Kane feedforward.

    ``tau = tau_ff(t) + kp (q_ref - q) + kd (qd_ref - qd)``, with ``tau_ff`` the inverse dynamics
    of the reference (the modified-trapezoid line). The reference is evaluated at every RK4 stage.
    Needs a body set with inertia on every joint (``full``).
    """
    kp = np.broadcast_to(np.asarray(kp, dtype=float), (4,))
    kd = np.broadcast_to(np.asarray(kd, dtype=float), (4,))
    steps = max(1, math.ceil(duration / dt - 1e-9))
    h = duration / steps
    ts = np.linspace(0.0, duration, 2 * steps + 1)  # samples and RK4 midpoints
    ref = linear_move_at(robot, start, goal, duration, ts)
    ff = (
        inverse_dynamics(robot, ref.q, ref.qd, ref.qdd, payload_mass).total
        if feedforward
        else np.zeros_like(ref.q)
    )

    def control(k, q, qd):
        return ff[k] + kp * (ref.q[k] - q) + kd * (ref.qd[k] - qd)

    def accel(k, q, qd):
        return forward_dynamics(robot, q, qd, control(k, q, qd), payload_mass)

    q = ref.q[0] + (0.0 if q0_offset is None else np.asarray(q0_offset, dtype=float))
    qd = ref.qd[0].copy()
    qs, qds, taus = [q.copy()], [qd.copy()], [control(0, q, qd)]
    for n in range(steps):
        k = 2 * n
        a1 = accel(k, q, qd)
        a2 = accel(k + 1, q + 0.5 * h * qd, qd + 0.5 * h * a1)
        a3 = accel(k + 1, q + 0.5 * h * (qd + 0.5 * h * a1), qd + 0.5 * h * a2)
        a4 = accel(k + 2, q + h * (qd + 0.5 * h * a2), qd + h * a3)
        q = q + h * qd + h * h / 6.0 * (a1 + a2 + a3)
        qd = qd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        qs.append(q.copy())
        qds.append(qd.copy())
        taus.append(control(k + 2, q, qd))
    q_ref = ref.q[::2]
    qs = np.array(qs)
    return Tracking(ts[::2], q_ref, qs, np.array(qds), np.array(taus), qs - q_ref)


# --------------------------------------------------------------------------------------------
def write_sizing_csv(path: str | PathLike, robot: Robot, sizing: Sizing) -> None:
    """One row per joint with every figure of :class:`Sizing` (SI units; margins as fractions)."""
    fields = [f for f in Sizing._fields if f not in ('t', 'torque_motor', 'speed_motor')]
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['joint'] + fields)
        for j, name in enumerate(robot.joint_names):
            w.writerow([name] + [float(getattr(sizing, f)[j]) for f in fields])


def plot_sizing(
    path: str | PathLike, robot: Robot, sizing: Sizing, title: str | None = None
) -> None:
    """Motor torque/speed operating points over each motor's limit envelope (PNG)."""
    plt = pyplot()

    d = require_drive(robot)
    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    for j, ax in enumerate(axes.ravel()):
        rpm = 30.0 / math.pi
        ax.plot(
            np.abs(sizing.speed_motor[:, j]) * rpm,
            np.abs(sizing.torque_motor[:, j]),
            '.',
            ms=2,
            label='operating points',
        )
        ws, tp, tr = d.motor_max_speed[j] * rpm, d.motor_peak_torque[j], d.motor_rated_torque[j]
        ax.plot([0, ws, ws], [tp, tp, 0], 'r-', label='peak torque / max speed')
        ax.plot([0, ws], [tr, tr], 'r--', label='rated (continuous) torque')
        ax.axhline(sizing.rms_torque_motor[j], color='k', ls=':', label='RMS torque of the move')
        ax.set_title(f'{robot.joint_names[j]} (N = {d.gear_ratio[j]:g})')
        ax.set_xlabel('motor speed [rpm]')
        ax.set_ylabel('motor torque [N m]')
        ax.set_xlim(0, ws * 1.1)
        ax.set_ylim(0, tp * 1.15)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc='upper right')
    save_figure(fig, path, title, dpi=110)


def plot_tracking(
    path: str | PathLike,
    robot: Robot,
    with_ff: Tracking,
    without_ff: Tracking,
    title: str | None = None,
) -> None:
    """Tracking error of joints 2 and 3 with and without the feedforward (PNG)."""
    plt = pyplot()

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, j in zip(axes, (1, 2)):
        ax.plot(without_ff.t, np.degrees(without_ff.error[:, j]), label='PD only')
        ax.plot(with_ff.t, np.degrees(with_ff.error[:, j]), label='PD + Kane feedforward')
        ax.set_ylabel(f'{robot.joint_names[j]} error [deg]')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel('t [s]')
    save_figure(fig, path, title, dpi=110)
