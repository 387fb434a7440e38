"""Moves with their feedforward torques and per-axis figures: one code path for CLI, services, node.

:func:`plan_move` is the paper's section 3 computation: a modified-trapezoid straight line, IK at
every sample, Kane torques split as eq (7). :func:`summarize_move` gives the per-axis figures a
drive engineer reads off Fig 7 (peak |tau| and when, RMS tau, peak speed, peak power).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from os import PathLike
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.dynamics import Effort, inverse_dynamics
from ..core.model import Robot
from ..core.motion import Trajectory, plan_linear_move
from ..io.plots import pyplot, save_figure

__all__ = [
    'Move',
    'MoveSummary',
    'plan_move',
    'summarize_move',
    'write_move_csv',
    'plot_move',
]


class MoveSummary(NamedTuple):
    """Per-axis figures of a sampled move, each (4,): N*m, s, N*m, rad/s, W."""

    peak_torque: np.ndarray  # max |tau|
    peak_time: np.ndarray  # time of max |tau|
    rms_torque: np.ndarray  # sqrt(1/T int tau^2 dt), trapezoidal
    peak_speed: np.ndarray  # max |qd|
    peak_power: np.ndarray  # max |tau qd|


class Move(NamedTuple):
    """A planned move: samples, torques per sample (eq 7 split) and the per-axis summary."""

    trajectory: Trajectory
    effort: Effort
    summary: MoveSummary
    payload_mass: float


def summarize_move(t: npt.ArrayLike, qd: npt.ArrayLike, torque: npt.ArrayLike) -> MoveSummary:
    """Per-axis peak and RMS figures of sampled torques ``torque`` (n, 4) at times ``t`` (n,)."""
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    torque = np.asarray(torque, dtype=float)
    if t.ndim != 1 or t.size < 2 or qd.shape != (t.size, 4) or torque.shape != (t.size, 4):
        raise ValueError(
            f'Expected t (n,), qd and torque (n, 4) with n >= 2, got {t.shape}, '
            f'{qd.shape}, {torque.shape}'
        )
    span = t[-1] - t[0]
    if not span > 0.0:
        raise ValueError('times must increase')
    abs_tau = np.abs(torque)
    i_peak = np.argmax(abs_tau, axis=0)
    sq = torque**2
    mean_sq = np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)[:, None], axis=0) / span
    return MoveSummary(
        abs_tau[i_peak, np.arange(4)],
        t[i_peak],
        np.sqrt(mean_sq),
        np.max(np.abs(qd), axis=0),
        np.max(np.abs(torque * qd), axis=0),
    )


def plan_move(
    robot: Robot,
    start: npt.ArrayLike,
    goal: npt.ArrayLike,
    duration: float,
    dt: float = 0.001,
    payload_mass: float | None = None,
    branch: str = 'elbow_up',
) -> Move:
    """Plan the modified-trapezoid line ``start -> goal`` and its Kane feedforward.

    Parameters are those of :func:`~pt1300_dynamics.core.motion.plan_linear_move`; ``payload_mass``
    (kg) overrides the configured payload. Raises ``PlanningError`` for an infeasible move.
    """
    traj = plan_linear_move(robot, start, goal, duration, dt=dt, branch=branch)
    effort = inverse_dynamics(robot, traj.q, traj.qd, traj.qdd, payload_mass=payload_mass)
    mass = robot.payload_mass if payload_mass is None else float(payload_mass)
    return Move(traj, effort, summarize_move(traj.t, traj.qd, effort.total), mass)


def write_move_csv(path: str | PathLike, move: Move, joint_names: Sequence[str]) -> None:
    """Write one row per sample: t, pose, q, qd, qdd and the torque split per joint (SI units)."""
    traj, eff = move.trajectory, move.effort
    cols = ['t', 'x', 'y', 'z', 'yaw']
    blocks = [traj.t[:, None], traj.pose]
    for label, arr in (
        ('q', traj.q),
        ('qd', traj.qd),
        ('qdd', traj.qdd),
        ('tau', eff.total),
        ('tau_inertial', eff.inertial),
        ('tau_coriolis', eff.coriolis),
        ('tau_gravity', eff.gravity),
    ):
        cols += [f'{label}_{name}' for name in joint_names]
        blocks.append(arr)
    data = np.hstack(blocks)
    with open(path, 'w', newline='') as fh:
        writer = csv.writer(fh)
        writer.writerow(cols)
        writer.writerows(data.tolist())


def plot_move(
    path: str | PathLike,
    move: Move,
    title: str | None = None,
    paper_peaks: tuple[float, float] = (0.12, 0.36),
) -> None:
    """Fig-7-style plot: tau2 (main arm) and tau3 (forearm) and their eq (7) parts vs time."""
    plt = pyplot()
    t, eff, summ = move.trajectory.t, move.effort, move.summary
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for ax, j, label, t_paper in zip(
        axes, (1, 2), ('main arm $\\tau_2$', 'forearm $\\tau_3$'), paper_peaks
    ):
        ax.plot(t, eff.total[:, j], 'k', lw=2, label='total')
        ax.plot(t, eff.inertial[:, j], '--', label='inertial')
        ax.plot(t, eff.coriolis[:, j], ':', label='Coriolis + centrifugal')
        ax.plot(t, eff.gravity[:, j], '-.', label='gravity')
        ax.axvline(summ.peak_time[j], color='k', lw=0.8)
        ax.axvline(t_paper, color='r', lw=0.8, ls='--', label=f'paper peak {t_paper:.2f} s')
        ax.set_ylabel(f'{label} [N m]')
        ax.set_title(f'{label}: peak {summ.peak_torque[j]:.0f} N m at {summ.peak_time[j]:.3f} s')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc='best')
    axes[-1].set_xlabel('t [s]')
    save_figure(fig, path, title)
