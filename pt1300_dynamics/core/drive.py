"""Joint- and motor-side torques with the drive train (the YAML's ``drive:`` section).

The rigid-body Kane torque plus what the motor and gearbox add: reflected rotor inertia
``N^2 J_m qdd`` (in the inertial part), viscous and smooth-sign Coulomb friction.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .dynamics import Effort, inverse_dynamics
from .kinematics import as_joint_array
from .model import Drive, Robot

__all__ = ['DriveEffort', 'drive_torques', 'require_drive']


def require_drive(robot: Robot) -> Drive:
    """The robot's :class:`~pt1300_dynamics.core.model.Drive`; ValueError if it has none."""
    if robot.drive is None:
        raise ValueError(f'{robot.source}: no `drive:` section, the drive train is not modelled')
    return robot.drive


class DriveEffort(NamedTuple):
    """Torques with the drive train, each (..., 4).

    Joint side: ``total = inertial + coriolis + gravity + friction``, where ``inertial``
    includes the reflected rotor inertia ``N^2 J_m qdd``. Motor side: ``motor = total / N``
    (equivalently ``(rigid + friction) / N + J_m N qdd``) at ``motor_speed = N qd``.
    """

    total: np.ndarray
    inertial: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    friction: np.ndarray
    rigid: Effort
    motor: np.ndarray
    motor_speed: np.ndarray


def drive_torques(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> DriveEffort:
    """Joint- and motor-side torques of the arm with its drive train (see :class:`DriveEffort`).

    Coulomb friction is ``F_c tanh(qd / band)``: continuous, within 1 % of ``F_c sign(qd)`` for
    ``|qd| > 2.65 band`` (``drive.friction_band`` in the YAML, default 0.01 rad/s).
    """
    drive = require_drive(robot)
    rigid = inverse_dynamics(robot, q, qd, qdd, payload_mass=payload_mass)
    qd = as_joint_array(qd, 'qd')
    qdd = as_joint_array(qdd, 'qdd')
    N = drive.gear_ratio
    inertial = rigid.inertial + N**2 * drive.rotor_inertia * qdd
    friction = drive.viscous * qd + drive.coulomb * np.tanh(qd / drive.friction_band)
    total = inertial + rigid.coriolis + rigid.gravity + friction
    return DriveEffort(
        total,
        inertial,
        rigid.coriolis,
        rigid.gravity,
        friction,
        rigid,
        total / N,
        np.broadcast_to(N * qd, total.shape),
    )
