"""Joint- and motor-side torques with the drive train (the YAML's ``drive:`` section).

The rigid-body Kane torque plus what the motor and gearbox add: reflected rotor inertia
``N^2 J_m qdd``, viscous and smooth-sign Coulomb friction. :func:`joint_torques` is the torque
each joint must deliver, split by cause (what the node publishes as feedforward);
:func:`drive_torques` adds the motor side (what motor sizing reads).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .dynamics import Effort, inverse_dynamics, inverse_dynamics_rows
from .kinematics import as_joint_array
from .model import Drive, Robot

__all__ = [
    'JointTorques',
    'joint_torques',
    'joint_torque_rows',
    'DriveEffort',
    'drive_torques',
    'require_drive',
]


def require_drive(robot: Robot) -> Drive:
    """The robot's :class:`~pt1300_dynamics.core.model.Drive`; ValueError if it has none."""
    if robot.drive is None:
        raise ValueError(f'{robot.source}: no `drive:` section, the drive train is not modelled')
    return robot.drive


class JointTorques(NamedTuple):
    """The torque each joint must deliver, by cause, N*m, each (..., 4) (or rows of 4 floats).

    ``total = inertial + coriolis + gravity + rotor_inertia + friction``. The first three are
    the rigid-body split of eq (7) (:class:`~pt1300_dynamics.core.dynamics.Effort`);
    ``rotor_inertia = N^2 J_m qdd`` is the motors' reflected inertia and ``friction = viscous
    qd + coulomb tanh(qd / friction_band)`` the drive's friction, both zero without a drive.
    """

    total: np.ndarray
    inertial: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    rotor_inertia: np.ndarray
    friction: np.ndarray


def joint_torques(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
    drive: bool = True,
) -> JointTorques:
    """The torque each joint must deliver: Kane's rigid body plus the drive train.

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (..., 4)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
    payload_mass : float, optional
        Overrides the configured payload mass (kg).
    drive : bool
        Add the robot's drive train (rotor inertia, friction) when it has a ``drive:`` section;
        False, or no section: the rigid body alone (the drive parts are zeros).

    Returns
    -------
    JointTorques
    """
    rigid = inverse_dynamics(robot, q, qd, qdd, payload_mass=payload_mass)
    if not drive or robot.drive is None:
        zero = np.zeros_like(rigid.total)
        return JointTorques(*rigid, zero, zero.copy())
    d = robot.drive
    qd, qdd = np.broadcast_arrays(as_joint_array(qd, 'qd'), as_joint_array(qdd, 'qdd'))
    rotor = d.gear_ratio**2 * d.rotor_inertia * qdd
    friction = d.viscous * qd + d.coulomb * np.tanh(qd / d.friction_band)
    rotor, friction = np.broadcast_arrays(rotor, friction, rigid.total)[:2]
    return JointTorques(
        rigid.total + rotor + friction, *rigid[1:], np.array(rotor), np.array(friction)
    )


def joint_torque_rows(
    robot: Robot,
    q: Sequence[Sequence[float]],
    qd: Sequence[Sequence[float]],
    qdd: Sequence[Sequence[float]],
    payload_mass: float | None = None,
    drive: bool = True,
) -> JointTorques:
    """:func:`joint_torques` of m states given and returned as rows of Python floats.

    The rigid part is :func:`~pt1300_dynamics.core.dynamics.inverse_dynamics_rows` (a few
    states without building arrays: the node's setpoints); the drive parts are a few float
    operations per joint. Equal to :func:`joint_torques` to rounding.
    """
    rigid = inverse_dynamics_rows(robot, q, qd, qdd, payload_mass)
    if not drive or robot.drive is None:
        zero = [[0.0] * 4 for _ in rigid.total]
        return JointTorques(*rigid, zero, [list(r) for r in zero])
    d = robot.drive
    reflected = (d.gear_ratio**2 * d.rotor_inertia).tolist()
    viscous, coulomb, band = d.viscous.tolist(), d.coulomb.tolist(), float(d.friction_band)
    tanh = math.tanh
    rotor = [[c * a for c, a in zip(reflected, row)] for row in qdd]
    friction = [
        [b * v + f * tanh(v / band) for b, f, v in zip(viscous, coulomb, row)] for row in qd
    ]
    total = [
        [t + r + f for t, r, f in zip(tr, rr, fr)]
        for tr, rr, fr in zip(rigid.total, rotor, friction)
    ]
    return JointTorques(total, rigid.inertial, rigid.coriolis, rigid.gravity, rotor, friction)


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
