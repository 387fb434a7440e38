"""The simulated cell, ROS-free: the truth robot behind a joint_trajectory_controller, in lockstep.

A :class:`SimCell` is what ros2_control with a JTC (``command_interfaces: [effort]``) and the
robot would be, one control period at a time: the controller is the port of
:mod:`pt1300_dynamics.control.jtc` (its rules on receipt, its sampling, its PID, its holds), the
robot a :class:`~pt1300_dynamics.sim.plant.Plant`. Each :meth:`SimCell.step` is one update of
the controller manager: read the state at ``t``, update the controller at ``t`` with the period
since the last update, clamp its effort to the joints' limits (the hardware's job, not JTC's)
and hold it on the robot until ``t + period``.

Trajectories may arrive from another thread (a ROS subscription's): :meth:`SimCell.receive`
checks them with JTC's rules at the cell's time of receipt, as JTC's topic callback does, and the
controller takes the accepted one up at its next update. A lock makes receipt, payload changes,
pushes and the step mutually exclusive.

Default gains (:func:`rule_gains`): a PD per joint that places both poles of the joint's own
inertia at ``-omega`` (critical damping, ``zeta = 1``): ``p = omega^2 m``, ``d = 2 zeta omega
m``, ``i = 0``, with ``m`` the diagonal of the mass matrix plus the reflected rotor inertia
``N^2 J_m`` of the nominal robot at the paper's start pose, ``omega = 2 pi 5 Hz``; rounded to
three significant figures, as a controllers.yaml carries them.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from ..control.jtc import (
    Gains,
    JointTrajectoryController,
    JtcConfig,
    Point,
    RefusalError,
)
from ..control.jtc.rules import stamp_ns
from ..core.dynamics import mass_matrix
from ..core.kinematics import inverse_kinematics
from ..core.model import Robot

if TYPE_CHECKING:  # the plant needs MuJoCo; importing this module must not
    from .plant import JointState, Plant

__all__ = [
    'BANDWIDTH',
    'DAMPING',
    'GAIN_POSE',
    'NS',
    'rule_gains',
    'Counters',
    'ControllerSnapshot',
    'SimCell',
    'controller_parameters',
    'gains_parameters',
]

BANDWIDTH = 5.0  # Hz, the default gains' bandwidth
DAMPING = 1.0  # the default gains' damping ratio
GAIN_POSE = (1.8, 0.0, 0.8, 0.0)  # [x, y, z, yaw] (m, rad): the paper's start, where m is read
NS = 1_000_000_000


def _round(x, digits):
    if x == 0.0 or not math.isfinite(x):
        return float(x)
    return float(round(x, digits - 1 - math.floor(math.log10(abs(x)))))


def rule_gains(
    robot: Robot,
    q: npt.ArrayLike | None = None,
    bandwidth: float = BANDWIDTH,
    damping: float = DAMPING,
    digits: int = 3,
) -> dict[str, Gains]:
    """The PD gains of the rule, per joint: ``p = omega^2 m``, ``d = 2 zeta omega m``, ``i = 0``.

    Parameters
    ----------
    robot : Robot
        The nominal robot (with its payload and a ``drive:`` section).
    q : array_like, shape (4,), optional
        Where the inertia is read, rad; default the IK of :data:`GAIN_POSE`.
    bandwidth : float
        Hz; ``omega = 2 pi bandwidth``.
    damping : float
        ``zeta``.
    digits : int
        Significant figures kept (0: exact).

    Returns
    -------
    dict
        Joint name -> :class:`~pt1300_dynamics.control.jtc.Gains` (``ff_velocity_scale`` 0).
    """
    if robot.drive is None:
        raise ValueError(f'{robot.source}: the gain rule needs the drive (rotor inertia)')
    if q is None:
        ik = inverse_kinematics(robot, GAIN_POSE)
        if not ik.success:
            raise ValueError(f'{GAIN_POSE} is out of reach: {ik.reason}')
        q = ik.q
    d = robot.drive
    m = np.diag(mass_matrix(robot, q)) + d.gear_ratio**2 * d.rotor_inertia
    w = 2.0 * math.pi * float(bandwidth)
    kp, kd = w * w * m, 2.0 * float(damping) * w * m
    keep = (lambda x: float(x)) if digits <= 0 else (lambda x: _round(float(x), digits))
    return {
        name: Gains(p=keep(kp[j]), i=0.0, d=keep(kd[j])) for j, name in enumerate(robot.joint_names)
    }


@dataclass
class Counters:
    """What the cell counts (since it started)."""

    updates: int = 0
    received: int = 0  # trajectories that arrived
    accepted: int = 0
    refused: int = 0
    late: int = 0  # arrived after their (non-zero) header.stamp
    saturated: int = 0  # updates whose effort was clamped to a limit on some joint
    not_finite: int = 0  # updates whose effort was not finite (the last torque kept)
    pushes: int = 0


class ControllerSnapshot(NamedTuple):
    """The controller after an update, as JTC's ``~/controller_state`` reports it.

    ``time_ns``: the update's time (the state it read); ``reference``: the desired state then
    (positions, velocities, accelerations,
    effort); ``feedback``: the measured state; ``error``: reference - feedback (positions,
    velocities); ``output``: the effort JTC commanded (before the limits); ``applied``: the
    effort the robot got (clamped). ``trajectory_start_ns``: when the trajectory being sampled
    started (0: none sampled yet); ``holding``: JTC's own hold (activation, cancel) is active.
    Arrays in the controller's joint order.
    """

    time_ns: int
    reference: Point
    feedback: Point
    error: Point
    output: np.ndarray
    applied: np.ndarray
    trajectory_start_ns: int
    holding: bool


class SimCell:
    """A :class:`~pt1300_dynamics.sim.plant.Plant` driven by a JTC port in lockstep.

    Parameters
    ----------
    plant : Plant
        The robot; its :attr:`~pt1300_dynamics.sim.plant.Plant.period` is the controller's.
    config : JtcConfig
        The controller: ``command_interfaces`` ``[effort]``, ``state_interfaces`` ``[position,
        velocity]``, ``joints`` the robot's joint names in any order, ``update_rate`` one over
        the plant's period.

    Raises
    ------
    ValueError
        Another interface set, joints that are not the robot's, or an update period that is not
        the plant's.
    """

    def __init__(self, plant: Plant, config: JtcConfig) -> None:
        if tuple(config.command_interfaces) != ('effort',):
            raise ValueError(
                'the cell drives joint torques: command_interfaces must be [effort], got '
                f'{list(config.command_interfaces)}'
            )
        if tuple(config.state_interfaces) != ('position', 'velocity'):
            raise ValueError(
                'the cell reports positions and velocities: state_interfaces must be '
                f'[position, velocity], got {list(config.state_interfaces)}'
            )
        names = list(plant.robot.joint_names)
        if sorted(config.joints) != sorted(names):
            raise ValueError(f'joints must be the robot joints {names}, got {list(config.joints)}')
        self.period_ns = int(round(plant.period * NS))
        if config.update_period_ns != self.period_ns:
            raise ValueError(
                f'update_rate {config.update_rate} Hz: its period {config.update_period_ns} ns is '
                f"not the plant's {self.period_ns} ns"
            )
        self.plant = plant
        self.config = config
        self.controller = JointTrajectoryController(config)
        self.counters = Counters()
        # controller order -> robot order and back
        self._to_robot = np.array([list(config.joints).index(n) for n in names])
        self._to_controller = np.array([names.index(n) for n in config.joints])
        self._upper = np.asarray(plant.robot.limits.effort, dtype=float)
        self._lock = threading.Lock()
        self._time_ns = self._ns(plant.time)
        self._update_ns = self._time_ns  # time of the latest controller update
        self._state = plant.state()
        self._applied = self._state.effort.copy()
        q, qd = self._controller_state(self._state)
        self.controller.on_activate(self._time_ns, q, qd)

    @staticmethod
    def _ns(seconds):
        return int(round(float(seconds) * NS))

    def _controller_state(self, state):
        return state.position[self._to_controller], state.velocity[self._to_controller]

    # ------------------------------------------------------------------------------- reading
    @property
    def time_ns(self) -> int:
        """Sim time of the latest state, ns."""
        return self._time_ns

    @property
    def state(self) -> JointState:
        """The latest state (robot joint order): what ``/joint_states`` reports."""
        return self._state

    @property
    def joint_names(self) -> list:
        """The robot's joint names, the order of :attr:`state`."""
        return list(self.plant.robot.joint_names)

    def snapshot(self) -> ControllerSnapshot:
        """The controller after the latest update (controller joint order)."""
        with self._lock:
            c = self.controller
            traj = c.trajectory
            start = traj.start_ns if traj is not None and traj.sampled_already else 0
            effort = c.command.effort
            return ControllerSnapshot(
                self._update_ns,
                Point(*(None if x is None else x.copy() for x in c.desired)),
                Point(c.state.positions.copy(), c.state.velocities.copy()),
                Point(c.error.positions.copy(), c.error.velocities.copy()),
                np.array(effort, dtype=float),
                self._applied[self._to_controller].copy(),
                int(start),
                bool(c.holding),
            )

    # ------------------------------------------------------------------------------- inputs
    def receive(self, traj: object) -> tuple[RefusalError | None, bool]:
        """A trajectory arrives now (any thread): JTC's checks, then the next update takes it.

        Parameters
        ----------
        traj : trajectory view
            :func:`~pt1300_dynamics.control.jtc.trajectory_view` of a message.

        Returns
        -------
        (RefusalError or None, bool)
            The refusal (None: accepted) and whether it arrived after its non-zero stamp.
        """
        with self._lock:
            now = self._time_ns
            stamp = stamp_ns(traj)
            late = stamp != 0 and stamp < now
            refusal = self.controller.receive(traj, now)
            n = self.counters
            n.received += 1
            n.late += late
            if refusal is None:
                n.accepted += 1
            else:
                n.refused += 1
            return refusal, late

    def set_payload(self, mass: float) -> None:
        """The payload's mass from the next period on (its COM and inertia kept), kg."""
        with self._lock:
            self.plant.set_payload(float(mass))

    def apply_wrench(self, force: npt.ArrayLike, torque: npt.ArrayLike, duration: float) -> int:
        """Push at ``tool0`` from the next period on (base axes, N and N*m); its start, ns."""
        with self._lock:
            start = self.plant.apply_wrench(force, torque, duration)
            self.counters.pushes += 1
            return self._ns(start)

    # ------------------------------------------------------------------------------- stepping
    def step(self) -> JointState:
        """One update of the controller at the current time, then one period of the robot.

        Returns
        -------
        JointState
            The state at the end of the period (its effort: the clamped command plus noise).
        """
        with self._lock:
            q, qd = self._controller_state(self._state)
            self._update_ns = self._time_ns
            command = self.controller.update(self._time_ns, self.period_ns, q, qd)
            tau = np.asarray(command.effort, dtype=float)[self._to_robot]
            n = self.counters
            n.updates += 1
            if not np.all(np.isfinite(tau)):
                n.not_finite += 1
                tau = self.plant.command  # a drive keeps its last torque
            if np.any(np.abs(tau) > self._upper):
                n.saturated += 1
            self._state = self.plant.step(tau)
            self._applied = self.plant.command
            self._time_ns = self._ns(self._state.time)
            return self._state


def _flatten(prefix, value, out):
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f'{prefix}.{key}' if prefix else str(key), item, out)
    else:
        out[prefix] = value


def controller_parameters(
    controllers: Mapping,
    controller_type: str = 'joint_trajectory_controller/JointTrajectoryController',
) -> tuple[str, int, dict]:
    """The trajectory controller of a parsed controllers.yaml, as the cell's parameters.

    Parameters
    ----------
    controllers : Mapping
        The parsed file: ``controller_manager.ros__parameters`` with ``update_rate`` and the
        controllers' ``type`` entries, and each controller's ``<name>.ros__parameters``.
    controller_type : str
        The type looked for (exactly one controller of it).

    Returns
    -------
    (name, update_rate, parameters)
        The controller's name, the manager's update rate (Hz) and the controller's parameters
        with dotted names (``gains.joint_1.p``), as ROS flattens a parameter file.
    """
    manager = controllers.get('controller_manager', {}).get('ros__parameters', {})
    names = [
        name
        for name, entry in manager.items()
        if isinstance(entry, Mapping) and entry.get('type') == controller_type
    ]
    if len(names) != 1:
        raise ValueError(f'expected one controller of type {controller_type}, found {names}')
    (name,) = names
    params = {}
    _flatten('', controllers.get(name, {}).get('ros__parameters', {}), params)
    return name, int(manager.get('update_rate', 100)), params


def gains_parameters(gains: Mapping[str, Gains], names: Sequence[str] = ('p', 'i', 'd')) -> dict:
    """``{'gains.<joint>.<name>': value}`` of ``gains`` for the fields ``names``."""
    return {
        f'gains.{joint}.{field}': float(getattr(g, field))
        for joint, g in gains.items()
        for field in names
    }
