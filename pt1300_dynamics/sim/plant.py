"""The simulated cell's physical plant: a MuJoCo truth robot driven one control period at a time.

The robot is the validation prototype's MJCF (:func:`~pt1300_dynamics.validation.mujoco_model.mjcf`:
one MuJoCo body per YAML body, the parallelograms closed by ``<equality><connect>``) with the drive
train on the motor joints, the hinges nearest the base that one motor turns alone
(:func:`~pt1300_dynamics.core.linkage.motor_joints`):

- rotor inertia reflected on the joint, ``armature = N^2 J_m``;
- viscous friction, ``damping`` (joint side);
- Coulomb friction as real stiction, ``frictionloss``: MuJoCo's dry-friction constraint holds a
  joint at rest while the rest of the torque on it stays below the Coulomb level, and opposes the
  motion with that level once it slides. The model's smooth ``F_c tanh(qd / band)``
  (:func:`~pt1300_dynamics.core.drive.drive_torques`) is the same force outside the band and knows
  no stiction inside it.

Stepping. :meth:`Plant.step` clamps the four joint-side motor torques to the joints' effort limits
(the drive's saturation) and holds them for one control period (zero-order hold), over several
physics substeps; :meth:`Plant.state` reports time, position and velocity of the motor joints
(what the encoders and ``joint_state_broadcaster`` give) and the measured effort: the torque the
actuator delivered during the period just simulated (the clamped command, before friction), plus
optional Gaussian noise.

Integration. MuJoCo's ``implicitfast`` integrator with a 0.25 ms step, four substeps per 1 kHz
control period, the loops and the friction constraint at ``solref = (2 timestep, 1)`` and
``solimp = 0.9999`` (the stiffest MuJoCo integrates). Measured on a truth robot under PD plus
feedforward (largest loop-closure gap over a move; measured effort against the drive model in
motion, of the joint's peak; creep of a joint held by stiction at 0.9 of its Coulomb level; CPU
per control period on a loaded 2-core machine):

    ========  ==========  =============  ============  =============
    step      loop gap    effort error   creep         CPU / period
    ========  ==========  =============  ============  =============
    0.10 ms   2e-9 m      1.2e-4         7e-9 rad/s    0.28 ms
    0.25 ms   9e-8 m      2.9e-4         2e-8 rad/s    0.16 ms
    0.50 ms   8e-8 m      5.8e-4         3e-8 rad/s    0.12 ms
    1.00 ms   1e-7 m      1.2e-3         7e-8 rad/s    0.11 ms
    ========  ==========  =============  ============  =============

The effort error and the creep grow with the step (MuJoCo's first-order integration and soft
constraints), the CPU cost of a period flattens out near 0.1 ms (the Python side). Euler (implicit
in the damping) gives the same numbers on this robot.

Payload. The payload is its own MuJoCo body (welded to the gripper in the ``full`` set), its frame
the tool frame at ``tool0``; :meth:`Plant.set_payload` changes its mass, COM and inertia between
steps (``body_mass``, ``body_ipos``, ``body_inertia``/``body_iquat``) and recomputes the model's
derived constants (``mj_setConst``: subtree masses and the constraint solver's inverse weights;
without it the accelerations after a change of 250 kg were off by up to 20 %).

External wrench. :meth:`Plant.apply_wrench` pushes at ``tool0`` in base axes for a stretch of sim
time. MuJoCo's ``xfrc_applied`` acts at the body's COM, so the moment is shifted there:
``M_com = M_tool0 + (p_tool0 - p_com) x F``, recomputed at every substep from that substep's
positions.
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import mujoco
import numpy as np

from ..core.drive import require_drive
from ..core.dynamics import gravity_torque
from ..core.kinematics import as_joint_array, check_joint_limits, inverse_kinematics
from ..core.linkage import joint_positions, motor_joints
from ..core.model import make_payload
from ..validation import mujoco_model

__all__ = [
    'START_POSE',
    'TIMESTEP',
    'PERIOD',
    'INTEGRATOR',
    'JointState',
    'Plant',
]

START_POSE = (1.8, 0.0, 0.8, 0.0)  # [x, y, z, yaw] (m, rad): the paper's start point
TIMESTEP = 2.5e-4  # s, physics substep
PERIOD = 1e-3  # s, control period (1 kHz)
INTEGRATOR = 'implicitfast'
SETTLE = 0.05  # s held at the start so the loops take up the static load (~100 loop time constants)


class JointState(NamedTuple):
    """What the robot reports at ``time`` (s of sim time), each array (4,) in joint order.

    ``position`` (rad) and ``velocity`` (rad/s) of the motor joints; ``effort`` (N*m, joint side)
    the actuators' torque over the period that ended at ``time`` (the clamped command, before
    friction), noise included.
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class _Push(NamedTuple):
    force: np.ndarray
    torque: np.ndarray
    first: int  # substep index the push begins at
    stop: int  # first substep index without it


class Plant:
    """A MuJoCo truth robot with its drive train, stepped in lockstep with a controller.

    Parameters
    ----------
    robot : Robot
        The truth robot (e.g. ``pt.load_robot(truth_config)``); needs a ``drive:`` section.
    initial_positions : array_like, shape (4,), optional
        Joint positions it starts at rest in (rad); default the IK of :data:`START_POSE`.
    payload_mass : float, optional
        Overrides the robot's payload mass (kg); its COM and inertia stay the YAML's.
    period : float
        Default duration of :meth:`step` and :meth:`advance`, s; a multiple of ``timestep``.
    timestep : float
        Physics substep, s.
    integrator : str
        MuJoCo integrator (see the module docstring).
    torque_noise : float or array_like, shape (4,)
        Standard deviation of the Gaussian noise on the measured effort, N*m per joint.
    noise_seed : int, optional
        Seed of the noise (``numpy.random.default_rng``).
    settle : float
        Seconds held at ``initial_positions`` by the holding torque before time 0 (see
        :attr:`command`), so that the soft loops carry the static load as a real linkage does.

    Raises
    ------
    ValueError
        No drive section, initial positions outside the limits, or a period that is not a
        multiple of the timestep.
    """

    def __init__(
        self,
        robot,
        initial_positions=None,
        payload_mass=None,
        *,
        period=PERIOD,
        timestep=TIMESTEP,
        integrator=INTEGRATOR,
        torque_noise=0.0,
        noise_seed=None,
        settle=SETTLE,
    ):
        require_drive(robot)
        if payload_mass is not None:
            robot = robot.with_payload(mass=payload_mass)
        self._robot = robot
        self.timestep = float(timestep)
        if not self.timestep > 0.0:
            raise ValueError(f'timestep must be > 0 s, got {timestep!r}')
        per_second = round(1.0 / self.timestep)
        exact = math.isclose(per_second * self.timestep, 1.0, rel_tol=1e-12)
        self._per_second = per_second if exact else None  # time = count / rate, exactly rounded
        self.period = self.substeps(period) * self.timestep
        proto = mujoco_model.build_model(
            robot, timestep=self.timestep, integrator=integrator, drive=True
        )
        self.model = copy.copy(proto.model)  # own copy: the payload is changed in place
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)  # for mj_setConst, which overwrites its data
        self._link = proto.linkage
        self._qpos_index = proto.qpos_index
        motors = list(motor_joints(self._link))
        self._motor_qpos = proto.qpos_index[motors]
        self._motor_dof = proto.dof_index[motors]
        self._payload_body = self.model.body(robot.payload.name).id
        self._payload_eps = (
            mujoco_model.EPS_INERTIA if robot.payload.name in proto.regularized else 0.0
        )
        self._tool_site = self.model.site(mujoco_model.TOOL_SITE).id
        self._loop_sites = mujoco_model.loop_sites(self.model, self._link)
        sigma = np.broadcast_to(np.asarray(torque_noise, dtype=float), (4,)).copy()
        if not np.all(np.isfinite(sigma)) or np.any(sigma < 0.0):
            raise ValueError(f'torque_noise must be finite and >= 0 N*m, got {torque_noise!r}')
        self._sigma = sigma
        self._noisy = bool(np.any(sigma > 0.0))
        self._upper = np.asarray(robot.limits.effort, dtype=float)
        self._lower = -self._upper
        self._rng = np.random.default_rng(noise_seed)
        self._pushes = []
        self._count = 0  # substeps since time 0

        if initial_positions is None:
            ik = inverse_kinematics(robot, START_POSE)
            if not ik.success:
                raise ValueError(f'the start pose {START_POSE} is out of reach: {ik.reason}')
            q0 = ik.q
        else:
            q0 = as_joint_array(initial_positions, 'initial_positions').astype(float)
            if q0.shape != (4,):
                raise ValueError(f'Expected initial_positions of shape (4,), got {q0.shape}')
            ok, reason = check_joint_limits(robot, q0)
            if not ok:
                raise ValueError(f'initial_positions outside the limits: {reason}')
        self._settle(q0, settle)

    # ----------------------------------------------------------------------------------------
    def _settle(self, q0, settle):
        m, d = self.model, self.data
        d.qpos[self._qpos_index] = joint_positions(self._link, q0)
        d.qvel[:] = 0.0
        self._command = self._clamp(gravity_torque(self._robot, q0))
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self._motor_dof] = self._command
        n = int(round(settle / self.timestep))
        if n > 0:
            mujoco.mj_step(m, d, n)
        d.qvel[:] = 0.0  # at rest, the passive joints where the loaded loops put them
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        mujoco.mj_forward(m, d)
        self._effort = self._measure()

    def _clamp(self, tau):
        return np.minimum(np.maximum(tau, self._lower), self._upper)

    def _measure(self):
        if self._noisy:
            return self._command + self._sigma * self._rng.normal(size=4)
        return self._command.copy()

    def substeps(self, duration):
        """Number of physics substeps in ``duration`` (s); ValueError unless a positive multiple."""
        n = round(float(duration) / self.timestep)
        if n < 1 or not math.isclose(n * self.timestep, float(duration), rel_tol=1e-9):
            raise ValueError(
                f'duration {duration!r} s is not a positive multiple of the timestep '
                f'{self.timestep} s'
            )
        return int(n)

    # ----------------------------------------------------------------------------------------
    @property
    def robot(self):
        """The truth robot with its current payload (:class:`~pt1300_dynamics.core.model.Robot`)."""
        return self._robot

    @property
    def payload(self):
        """The current payload, a :class:`~pt1300_dynamics.core.model.Payload` (tool frame)."""
        return self._robot.payload_spec

    @property
    def time(self):
        """Sim time, s (0 at the end of the settling)."""
        return self._time_of(self._count)

    def _time_of(self, count):
        if self._per_second is not None:
            return count / self._per_second
        return count * self.timestep

    @property
    def command(self):
        """The torque the actuators apply (N*m, joint side, clamped), (4,).

        Until the first :meth:`step` the holding torque of the start: the truth model's gravity
        torque at ``initial_positions``, so that :meth:`advance` alone keeps the arm at rest.
        """
        return self._command.copy()

    @property
    def measured_effort(self):
        """The effort the robot reports, N*m (4,): the last period's :attr:`command` plus noise."""
        return self._effort.copy()

    def state(self):
        """The joint state now: a :class:`JointState` of the motor joints."""
        d = self.data
        return JointState(
            self.time,
            d.qpos[self._motor_qpos].copy(),
            d.qvel[self._motor_dof].copy(),
            self._effort.copy(),
        )

    # ----------------------------------------------------------------------------------------
    def step(self, tau, duration=None):
        """Apply the motor torques ``tau`` (N*m, joint side, (4,)) for ``duration`` s.

        ``tau`` is clamped to ``robot.limits.effort`` and held (zero-order hold) for
        ``duration`` (default :attr:`period`), over its physics substeps.

        Returns
        -------
        JointState
            At the end of the period; its effort is the clamped ``tau`` plus noise.
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (4,) or not np.isfinite(tau).all():
            raise ValueError(f'tau must be 4 finite torques (N*m), got {tau.tolist()!r}')
        self._command = self._clamp(tau)
        return self.advance(duration)

    def advance(self, duration=None):
        """Simulate ``duration`` s (default :attr:`period`) holding the current :attr:`command`.

        Returns
        -------
        JointState
        """
        n = self.substeps(self.period if duration is None else duration)
        m, d = self.model, self.data
        d.qfrc_applied[self._motor_dof] = self._command  # the passive joints' entries stay 0
        end = self._count + n
        if not (self._pushes and any(p.first < end for p in self._pushes)):
            mujoco.mj_step(m, d, n)
            self._count = end
        else:
            for _ in range(n):
                mujoco.mj_step1(m, d)  # positions of this substep, for the wrench's lever arm
                self._set_wrench()
                mujoco.mj_step2(m, d)
                self._count += 1
            d.xfrc_applied[:] = 0.0
            self._pushes = [p for p in self._pushes if p.stop > self._count]
        d.time = self.time
        self._effort = self._measure()
        return self.state()

    # ----------------------------------------------------------------------------------------
    def set_payload(self, mass, com=None, inertia=None):
        """Change the payload between steps (pick and place).

        Parameters
        ----------
        mass : float
            kg, >= 0.
        com : array_like, shape (3,), optional
            COM in the tool frame at ``tool0``, m; default the current one.
        inertia : array_like, shape (3,) or (3, 3), optional
            About the COM in tool axes, kg*m^2; default the current one.

        Returns
        -------
        Payload
            The new payload, as :attr:`payload` reports it.
        """
        now = self._robot.payload_spec
        pay = make_payload(
            mass, now.com if com is None else com, now.inertia if inertia is None else inertia
        )
        moments, axes = np.linalg.eigh(pay.inertia)
        if np.linalg.det(axes) < 0.0:
            axes[:, 0] = -axes[:, 0]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, axes.reshape(-1))
        m, b = self.model, self._payload_body
        m.body_mass[b] = pay.mass + self._payload_eps
        m.body_ipos[b] = pay.com
        m.body_iquat[b] = quat
        m.body_inertia[b] = np.maximum(moments, 0.0) + self._payload_eps
        mujoco.mj_setConst(m, self._scratch)
        self._robot = self._robot.with_payload(pay.mass, pay.com, pay.inertia)
        return self.payload

    def apply_wrench(self, force, torque, duration, start=None):
        """Push at ``tool0``: ``force`` (N) and ``torque`` (N*m, about ``tool0``), base axes.

        Parameters
        ----------
        force, torque : array_like, shape (3,)
        duration : float
            Sim time the push lasts, s; rounded to whole substeps (at least one).
        start : float, optional
            Sim time it begins, s; default (and at the earliest) now, i.e. with the next step.
            Rounded up to the next substep.

        Returns
        -------
        float
            The sim time the push begins.
        """
        force = np.asarray(force, dtype=float).reshape(3)
        torque = np.asarray(torque, dtype=float).reshape(3)
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque))):
            raise ValueError('the wrench must be finite')
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f'duration must be > 0 s, got {duration!r}')
        first = self._count
        if start is not None:
            first = max(first, math.ceil(float(start) / self.timestep - 1e-6))
        count = max(1, round(duration / self.timestep))
        self._pushes.append(_Push(force, torque, first, first + count))
        return self._time_of(first)

    def _set_wrench(self):
        d, b = self.data, self._payload_body
        active = [p for p in self._pushes if p.first <= self._count < p.stop]
        d.xfrc_applied[:] = 0.0
        if not active:
            return
        force = np.sum([p.force for p in active], axis=0)
        torque = np.sum([p.torque for p in active], axis=0)
        lever = d.site_xpos[self._tool_site] - d.xipos[b]
        d.xfrc_applied[b, :3] = force
        d.xfrc_applied[b, 3:] = torque + np.cross(lever, force)

    # ----------------------------------------------------------------------------------------
    def loop_error(self):
        """Largest loop-closure gap now, m: the distance of the two sites of each ``connect``."""
        mujoco.mj_kinematics(self.model, self.data)
        return max(
            (
                float(np.linalg.norm(self.data.site_xpos[a] - self.data.site_xpos[b]))
                for a, b in self._loop_sites
            ),
            default=0.0,
        )
