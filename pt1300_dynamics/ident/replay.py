"""Replay a measurement through a model: measured vs predicted joint torques (``pt1300 replay``).

The model's ``drive_torques`` (rigid body, rotors, friction; joint side) at the measured states,
rates by the same filter as identification (:func:`~.identification.filtered_rates`), against
the measured efforts: how well a robot YAML (the packaged one, an identified one) explains a
recording it was not fitted to.

:func:`monitor_replay` runs the node's monitoring (:class:`~pt1300_dynamics.control.monitor.
Monitor`) over the same recording, one sample at a time as the node takes ``/joint_states``:
the observer's external torque, the bands, collisions and the payload check over time, what
``pt1300 replay`` plots beside the torque residuals and ``pt1300 monitor-calibrate`` learns
the bands from.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..control.monitor import Monitor, MonitorSettings
from ..core.drive import drive_torques
from ..core.model import Robot
from .identification import Measurement

__all__ = [
    'Replay',
    'replay',
    'plot_replay',
    'MonitorReplay',
    'monitor_replay',
    'plot_monitor_joint',
]


class Replay(NamedTuple):
    """Per-joint residuals of a model on a measurement.

    ``predicted`` (n, 4) N*m at the measurement's states; ``rms`` (4,) N*m the RMS of
    ``measured - predicted``; ``peak`` (4,) the largest measured ``|tau|``; ``rms_percent``
    ``100 rms / peak``; ``measurement`` the input.
    """

    measurement: Measurement
    predicted: np.ndarray
    rms: np.ndarray
    peak: np.ndarray
    rms_percent: np.ndarray


def replay(robot: Robot, measurement: Measurement, payload_mass: float = 0.0) -> Replay:
    """The torques ``robot`` predicts for ``measurement`` and the per-joint residual RMS.

    Parameters
    ----------
    robot : Robot
    measurement : Measurement
        From :func:`~.identification.read_measurement_csv` or
        :func:`~.bag.read_measurement_bag`.
    payload_mass : float
        Mass held during the measurement, kg (the robot's payload shape).

    Returns
    -------
    Replay
    """
    m = measurement
    predicted = drive_torques(robot, m.q, m.qd, m.qdd, payload_mass=payload_mass).total
    rms = np.sqrt(np.mean((m.tau - predicted) ** 2, axis=0))
    peak = np.max(np.abs(m.tau), axis=0)
    with np.errstate(divide='ignore', invalid='ignore'):
        percent = np.where(peak > 0.0, 100.0 * rms / peak, np.inf)
    return Replay(m, predicted, rms, peak, percent)


class MonitorReplay(NamedTuple):
    """The node's monitoring over a recording, per sample (n,) or (n, 4), N*m where a torque.

    ``residual``: the observer's external torque; ``threshold``: the bands; ``commanded``: the
    torque they scale with; ``collision`` (bool) and ``loss`` (kg a lost payload explains);
    ``consistent``: the payload check; ``mass``: the payload fit or bound's middle, kg (NaN
    without data); ``assumed``: the mass in force; ``settings``: what it ran with.
    """

    t: np.ndarray
    residual: np.ndarray
    threshold: np.ndarray
    commanded: np.ndarray
    collision: np.ndarray
    loss: np.ndarray
    consistent: np.ndarray
    mass: np.ndarray
    assumed: np.ndarray
    settings: MonitorSettings

    @property
    def collisions(self) -> int:
        """Collision onsets."""
        c = self.collision.astype(int)
        return int(c[0] + np.count_nonzero(np.diff(c) == 1)) if len(c) else 0


def monitor_replay(
    robot: Robot,
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    tau: npt.ArrayLike,
    settings: MonitorSettings,
    payload: object = None,
) -> MonitorReplay:
    """The node's :class:`~pt1300_dynamics.control.monitor.Monitor` over recorded samples.

    Parameters
    ----------
    robot : Robot
        The model the node runs with.
    t, q, qd, tau : array_like
        Stamps (n,) s and the measured positions, velocities and efforts (n, 4) as the node
        takes them (the velocities the drives report, not filtered ones).
    settings : MonitorSettings
    payload : float or PayloadSchedule, optional
        The payload mass in force: a constant (kg), or an object with ``t`` and ``mass``
        arrays (:class:`~.bag.PayloadSchedule`) whose entry ``i`` is in force from the sample
        stamped ``t[i]`` on; default the robot's payload mass.
    """
    t = np.asarray(t, dtype=float)
    q, qd, tau = (np.asarray(x, dtype=float) for x in (q, qd, tau))
    if payload is None or np.ndim(payload) == 0:
        mass = robot.payload_mass if payload is None else float(payload)
        times, masses = np.array([-np.inf]), np.array([mass])
    else:
        times, masses = np.asarray(payload.t, dtype=float), np.asarray(payload.mass, dtype=float)
    first = masses[0] if len(masses) else robot.payload_mass
    monitor = Monitor(robot.with_payload(mass=float(first)), settings)
    n = len(t)
    out = {k: np.empty((n, 4)) for k in ('residual', 'threshold', 'commanded')}
    collision, consistent = np.zeros(n, dtype=bool), np.ones(n, dtype=bool)
    loss, mass_est, assumed = np.zeros(n), np.full(n, np.nan), np.empty(n)
    nxt = 1 if len(times) else 0
    rows = q.tolist(), qd.tolist(), tau.tolist()
    for k in range(n):
        while nxt < len(times) and times[nxt] <= t[k]:
            if masses[nxt] != monitor.observer.payload_mass:
                monitor.set_payload_mass(masses[nxt])
            nxt += 1
        up = monitor.update(t[k], rows[0][k], rows[1][k], rows[2][k])
        st = up.state
        out['residual'][k], out['threshold'][k], out['commanded'][k] = (
            st.residual,
            st.threshold,
            st.commanded,
        )
        collision[k], loss[k] = st.collision, st.payload_loss
        consistent[k] = monitor.consistent()
        mass_est[k] = monitor.estimate().mass
        assumed[k] = monitor.observer.payload_mass
    return MonitorReplay(
        t,
        out['residual'],
        out['threshold'],
        out['commanded'],
        collision,
        loss,
        consistent,
        mass_est,
        assumed,
        settings,
    )


def plot_replay(
    path: str | PathLike,
    result: Replay,
    joint_names: Sequence[str],
    title: str | None = None,
    monitor: MonitorReplay | None = None,
) -> None:
    """Measured vs predicted joint torques, one panel per joint, and the residual.

    With ``monitor``, a second column: the observer's external torque over time with its band
    (+-), the samples flagged as a collision and those a lost payload explains.
    """
    from ..io.plots import pyplot, save_figure

    plt = pyplot()
    meas = result.measurement
    cols = 1 if monitor is None else 2
    fig, axes = plt.subplots(
        len(joint_names), cols, figsize=(10 * cols, 9), sharex=True, squeeze=False
    )
    for j in range(len(joint_names)):
        ax = axes[j, 0]
        residual = meas.tau[:, j] - result.predicted[:, j]
        ax.plot(meas.t, meas.tau[:, j], lw=0.8, label='measured')
        ax.plot(meas.t, result.predicted[:, j], lw=0.8, label='model')
        ax.plot(meas.t, residual, lw=0.6, label=f'residual (RMS {result.rms[j]:.3g} N m)')
        ax.set_ylabel(f'{joint_names[j]} [N m]')
        ax.legend(loc='upper right', fontsize=7)
        if monitor is not None:
            plot_monitor_joint(axes[j, 1], monitor, j)
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    save_figure(fig, path, title or 'replay: measured vs model joint torques')


def plot_monitor_joint(ax: object, monitor: MonitorReplay, j: int) -> None:
    """One joint's external torque, band and flags on a matplotlib axis."""
    t, r, band = monitor.t, monitor.residual[:, j], monitor.threshold[:, j]
    ax.fill_between(t, -band, band, color='0.85', lw=0, label='band')
    ax.plot(t, r, lw=0.7, color='C3', label='external torque (observer)')
    hit = monitor.collision
    if hit.any():
        ax.plot(t[hit], r[hit], '.', ms=2, color='k', label='collision')
    lost = monitor.loss > 0.0
    if lost.any():
        ax.plot(t[lost], r[lost], '.', ms=2, color='C2', label='payload loss')
    ax.set_ylabel('N m')
    ax.legend(loc='upper right', fontsize=7)
