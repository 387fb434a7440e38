"""Replay a measurement through a model: measured vs predicted joint torques (``pt1300 replay``).

The model's ``drive_torques`` (rigid body, rotors, friction; joint side) at the measured states,
rates by the same filter as identification (:func:`~.identification.filtered_rates`), against
the measured efforts: how well a robot YAML (the packaged one, an identified one) explains a
recording it was not fitted to.
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from typing import NamedTuple

import numpy as np

from ..core.drive import drive_torques
from ..core.model import Robot
from .identification import Measurement

__all__ = ['Replay', 'replay', 'plot_replay']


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


def plot_replay(
    path: str | PathLike, result: Replay, joint_names: Sequence[str], title: str | None = None
) -> None:
    """Measured vs predicted joint torques, one panel per joint, and the residual."""
    from ..io.plots import pyplot, save_figure

    plt = pyplot()
    meas = result.measurement
    fig, axes = plt.subplots(len(joint_names), 1, figsize=(10, 9), sharex=True)
    for j, ax in enumerate(axes):
        residual = meas.tau[:, j] - result.predicted[:, j]
        ax.plot(meas.t, meas.tau[:, j], lw=0.8, label='measured')
        ax.plot(meas.t, result.predicted[:, j], lw=0.8, label='model')
        ax.plot(meas.t, residual, lw=0.6, label=f'residual (RMS {result.rms[j]:.3g} N m)')
        ax.set_ylabel(f'{joint_names[j]} [N m]')
        ax.legend(loc='upper right', fontsize=7)
    axes[-1].set_xlabel('t [s]')
    save_figure(fig, path, title or 'replay: measured vs model joint torques')
