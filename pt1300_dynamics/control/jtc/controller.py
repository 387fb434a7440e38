"""JTC's control law: activation, trajectory replacement, ``update()`` and its holds.

Follows ``on_activate``, ``topic_callback``, ``update``, ``read_state_from_state_interfaces``,
``update_state_from_command_interfaces``, ``compute_error_for_joint``, ``set_hold_position`` /
``init_hold_position_msg`` and ``on_deactivate`` of ``src/joint_trajectory_controller.cpp`` and
``check_state_tolerance_per_joint`` / ``get_segment_tolerances`` of ``tolerances.hpp``, at the
commit named in :mod:`pt1300_dynamics.control.jtc` (read, not copied). The topic path only: no
action server, so no action goals, cancel or preemption (:meth:`JointTrajectoryController.hold`
does what a cancel does).
"""

from __future__ import annotations

import math

import numpy as np

from .pid import Pid
from .rules import FLOAT32_EPSILON, JTC_RULES, UNDEFINED_RULES, validate_trajectory
from .trajectory import LocalTrajectory, Point, Trajectory, fill_partial_goal, message_arrays

__all__ = ['JointTrajectoryController']


def _copy(point):
    return Point(*(None if x is None else np.array(x, dtype=float) for x in point))


class JointTrajectoryController:
    """A JTC on the topic ``~/joint_trajectory``, stepped by the caller.

    The caller plays ros2_control: it calls :meth:`on_activate` once with the measured state,
    then :meth:`update` every controller period with the time, the period and the measured
    state (what the hardware's ``read()`` put on the state interfaces), and writes the returned
    command to the robot; :meth:`receive` is the topic callback. Times are integer ns on the
    controller's clock.

    What one update does (``update()``):

    1. A trajectory received since the last update replaces the running one: joints it lacks
       are filled (:func:`~.trajectory.fill_partial_goal`, from the position command, or the
       measured position without a position command interface) and it is sorted to the local
       joint order.
    2. The state is read: positions; velocities with a velocity state interface; accelerations
       with velocity and acceleration state interfaces; effort = the effort command written
       last (JTC has no effort state; zeros without an effort command interface).
    3. On a trajectory's first update, the point before it is this state at this time (or,
       with ``interpolate_from_desired_state`` / ``open_loop_control``, the last command at the
       time it was written) and the trajectory time ``t`` is this update's time; later
       ``t += period``. A zero stamp starts the trajectory at this first update; a future
       stamp at the stamp, blending from the state at the first update to the first point,
       reached at ``stamp + time_from_start[0]``.
    4. ``desired`` = the trajectory at ``t``; ``command_next`` = the trajectory at ``t`` + one
       nominal period (``1e9 // update_rate`` ns).
    5. ``cmd_timeout`` (after the last point, if not holding): hold. Tolerances
       (``constraints``): a state tolerance violated while moving, or the goal tolerance not
       met ``goal_time`` after the last point: no command this update, then hold.
    6. Commands: position = ``command_next`` positions; velocity = ``command_next`` velocities,
       or with ``[velocity]`` (closed loop) ``ff_velocity_scale * v_next + PID``; acceleration =
       ``command_next`` accelerations; effort = ``desired`` effort (at ``t``), or with
       ``[effort]``: ``ff_velocity_scale * v_next + effort_next + PID(e, e_dot)`` with the
       feedforward from ``command_next`` (at ``t`` + period) and the PID on
       ``e = desired - measured`` positions and velocities (at ``t``) over the actual period.

    Holds: after the last point of a received trajectory JTC keeps sampling it, so it commands
    that point for ever -- its positions, velocities and effort (missing ones as 0). Its own
    holds (activation, :meth:`hold`, ``cmd_timeout``, tolerances) are a one-point trajectory at
    the measured position (the position command, on activation with
    ``set_last_command_interface_value_as_state_on_activation`` and finite commands), with
    velocity and acceleration 0 (where a command interface needs them) and effort 0: with
    ``[effort]`` the command is the PID alone.

    The effort commanded is not clamped to the joint's limits: in ros2_control that is the
    hardware's (or a limiter's) job; the PID's own ``u_clamp_max`` / ``u_clamp_min`` bound its
    term only. Apply the limits to the returned command.

    Parameters
    ----------
    config : JtcConfig
    """

    def __init__(self, config):
        self.config = config
        dof = config.dof
        self.pids = []
        self.ff_velocity_scale = np.zeros(dof)
        if config.uses_pid:
            for k, joint in enumerate(config.joints):
                g = config.gains[joint]
                self.pids.append(Pid(g.p, g.i, g.d, g.u_clamp_max, g.u_clamp_min, g.antiwindup()))
                self.ff_velocity_scale[k] = g.ff_velocity_scale
        self.state_tolerance = np.array([config.constraints[j].trajectory for j in config.joints])
        self.goal_tolerance = np.array([config.constraints[j].goal for j in config.joints])
        self._state_checked = bool(np.any(self.state_tolerance > 0.0))
        self.active = False
        self.trajectory = None
        self.holding = False
        self.traj_time_ns = 0
        self.command = self._nan_command()
        self.state = Point(np.zeros(dof), None, None, np.zeros(dof))
        self.desired = Point(*(np.zeros(dof) for _ in range(4)))
        self.command_next = self.desired
        self.error = Point(np.zeros(dof), np.zeros(dof), np.zeros(dof), None)
        self.last_commanded_state = Point(np.full(dof, math.nan), None, None, np.zeros(dof))
        self.last_commanded_time_ns = 0
        self._pending = None

    # ------------------------------------------------------------------------------ lifecycle
    def on_activate(self, now_ns, positions, velocities=None, accelerations=None, command=None):
        """Activate, holding the current position (JTC's ``on_activate``).

        Parameters
        ----------
        now_ns : int
            The controller's clock, ns (unused by JTC here; kept for symmetry).
        positions, velocities, accelerations : array-like (dof,) or None
            The measured state; velocities / accelerations when the state interfaces have them.
        command : Point, optional
            What the command interfaces hold at activation (default NaN, as ros2_control
            starts them). With ``set_last_command_interface_value_as_state_on_activation``,
            a command interface whose values are all finite stands for the state, so a
            position command becomes the held position.
        """
        del now_ns
        cfg = self.config
        if command is not None:
            self.command = self._command_from(command)
        state = self._read_state(positions, velocities, accelerations)
        last = state
        if cfg.set_last_command_interface_value_as_state_on_activation:
            state = self._state_from_commands(state)
            last = state
        self.state = state
        self.last_commanded_state = _copy(last)
        for pid in self.pids:
            pid.reset()
        self.last_commanded_time_ns = 0
        self.trajectory = None
        self.active = True
        self.hold()

    def on_deactivate(self):
        """Deactivate; returns what JTC writes: position kept, velocity, acceleration, effort 0."""
        self.active = False
        self.trajectory = None
        self._pending = None
        c = self.command
        zero = np.zeros(self.config.dof)
        self.command = Point(
            c.positions,
            None if c.velocities is None else zero.copy(),
            None if c.accelerations is None else zero.copy(),
            None if c.effort is None else zero.copy(),
        )
        return _copy(self.command)

    # ----------------------------------------------------------------------------- the topic
    def receive(self, traj, now_ns, rules=JTC_RULES):
        """The topic callback: check ``traj``, then let the next update replace the trajectory.

        Parameters
        ----------
        traj : trajectory view
            A ``io.cdr.JointTrajectoryCdr`` or :func:`~.rules.trajectory_view` of a message.
        now_ns : int
            The controller's clock at receipt, ns.
        rules : sequence of Rule
            Default JTC's (:data:`~.rules.JTC_RULES`). Messages whose execution JTC leaves
            undefined (:data:`~.rules.UNDEFINED_RULES`) are refused after them.

        Returns
        -------
        RefusalError or None
            None: accepted (dropped without a word while inactive, as JTC does). Several
            messages between two updates: the last one wins.
        """
        refusal = validate_trajectory(traj, self.config, now_ns, tuple(rules) + UNDEFINED_RULES)
        if refusal is not None:
            return refusal
        if self.active:
            self._pending = message_arrays(traj)
            self.holding = False
        return None

    def hold(self):
        """Hold the position last read (JTC's ``set_hold_position``, as on cancel or abort)."""
        self._pending = self._hold_trajectory(self.state.positions)
        self.holding = True

    # --------------------------------------------------------------------------------- update
    def update(self, now_ns, period_ns, positions, velocities=None, accelerations=None):
        """One controller update; returns the command interfaces' values.

        Parameters
        ----------
        now_ns : int
            The controller's clock, ns.
        period_ns : int
            Time since the last update, ns (the PID's dt and the trajectory clock's step).
        positions, velocities, accelerations : array-like (dof,) or None
            The measured state (velocities / accelerations with those state interfaces).

        Returns
        -------
        Point
            ``positions``, ``velocities``, ``accelerations``, ``effort`` for the configured
            command interfaces (None for the others), (dof,) each: unchanged from the last
            update when JTC writes nothing (a tolerance violated, no valid sample).
        """
        if not self.active:
            raise RuntimeError('the controller is not active (call on_activate first)')
        cfg = self.config
        now_ns, period_ns = int(now_ns), int(period_ns)
        if self._pending is not None:
            self._take_up(self._pending, positions)
            self._pending = None
        state = self._read_state(positions, velocities, accelerations)
        self.state = state
        traj = self.trajectory
        if traj is None:
            return _copy(self.command)
        first_sample = not traj.sampled_already
        if first_sample:
            if cfg.interpolate_from_desired_state or cfg.open_loop_control:
                if abs(self.last_commanded_time_ns / 1e9) < FLOAT32_EPSILON:
                    self.last_commanded_time_ns = now_ns
                traj.set_point_before(self.last_commanded_time_ns, self.last_commanded_state)
            else:
                traj.set_point_before(now_ns, state)
            self.traj_time_ns = now_ns
        else:
            self.traj_time_ns += period_ns
        t = self.traj_time_ns
        got = traj.sample([t, t + cfg.update_period_ns])
        self.desired = Point(*(x[0].copy() for x in got[:4]))
        nxt = Point(*(x[1].copy() for x in got[:4]))
        self.command_next = nxt
        if not got.valid[1]:
            return _copy(self.command)
        start, end = int(got.start[1]), int(got.end[1])
        segment_ns = traj.start_ns + int(traj.local.tfs_ns[start])
        time_difference = t / 1e9 - segment_ns / 1e9
        before_last_point = end != len(traj)
        timeout = cfg.effective_cmd_timeout
        if not before_last_point and not self.holding and timeout > 0.0:
            if time_difference > timeout:
                self.hold()
        self._compute_error(state)
        violated, within_goal_time = self._check_tolerances(
            before_last_point, first_sample, time_difference
        )
        if not violated and within_goal_time:
            self._write(nxt, period_ns / 1e9)
            self.last_commanded_state = nxt
            self.last_commanded_time_ns = now_ns
        if violated or (not before_last_point and not within_goal_time):
            self.hold()
        return _copy(self.command)

    # ------------------------------------------------------------------------------- helpers
    def _nan_command(self):
        dof = self.config.dof
        return Point(
            *(
                np.full(dof, math.nan) if self.config.has_command(name) else None
                for name in ('position', 'velocity', 'acceleration', 'effort')
            )
        )

    def _command_from(self, command):
        out = []
        for name, x in zip(('position', 'velocity', 'acceleration', 'effort'), command):
            if not self.config.has_command(name):
                out.append(None)
            elif x is None:
                out.append(np.full(self.config.dof, math.nan))
            else:
                out.append(np.array(x, dtype=float).reshape(self.config.dof))
        return Point(*out)

    def _read_state(self, positions, velocities, accelerations):
        cfg = self.config
        dof = cfg.dof

        def vec(x, what):
            if x is None:
                raise ValueError(f'{what} are needed: the controller has a {what} state interface')
            return np.array(x, dtype=float).reshape(dof)

        q = vec(positions, 'positions')
        qd = qdd = None
        if cfg.has_state('velocity'):
            qd = vec(velocities, 'velocities')
            if cfg.has_state('acceleration'):
                qdd = vec(accelerations, 'accelerations')
        effort = self.command.effort.copy() if cfg.has_command('effort') else np.zeros(dof)
        return Point(q, qd, qdd, effort)

    def _state_from_commands(self, state):
        """``update_state_from_command_interfaces``: finite commands stand for the state."""
        out = list(state)
        for k, x in enumerate(self.command):
            if x is not None and np.all(np.isfinite(x)):
                out[k] = x.copy()
        return Point(*out)

    def _hold_trajectory(self, positions):
        """``init_hold_position_msg`` + ``set_hold_position``: one point at tfs 0, stamp 0."""
        cfg = self.config
        dof = cfg.dof
        vel = cfg.has_command('velocity') or cfg.has_command('acceleration')
        has = np.array([[True, vel, cfg.has_command('acceleration'), cfg.has_command('effort')]])
        q = np.array(positions, dtype=float).reshape(1, dof)
        zeros = np.zeros((1, dof))
        return LocalTrajectory(0, np.zeros(1, dtype=np.int64), q, zeros, zeros, zeros, has)

    def _take_up(self, pending, positions):
        cfg = self.config
        if isinstance(pending, LocalTrajectory):
            local = pending
        else:
            # fill_partial_goal reads the position command, else the position state; a NaN
            # command (nothing written yet) falls back to the measured position here
            measured = np.array(positions, dtype=float).reshape(cfg.dof)
            fill = measured
            if cfg.has_command('position'):
                cmd = self.command.positions
                fill = np.where(np.isfinite(cmd), cmd, measured)
            local = fill_partial_goal(pending, cfg.joints, fill)
        self.trajectory = Trajectory(local, interpolation_method=cfg.interpolation_method)

    def _compute_error(self, state):
        cfg = self.config
        d = self.desired
        e_vel, e_acc = self.error.velocities, self.error.accelerations
        if cfg.has_state('velocity') and (cfg.has_command('velocity') or cfg.has_command('effort')):
            e_vel = d.velocities - state.velocities
        if cfg.has_state('acceleration') and cfg.has_command('acceleration'):
            e_acc = d.accelerations - state.accelerations
        self.error = Point(d.positions - state.positions, e_vel, e_acc, None)

    def _check_tolerances(self, before_last_point, first_sample, time_difference):
        cfg = self.config
        if self.holding:
            return False, True
        e = self.error
        ep = np.abs(e.positions)
        ev = np.abs(e.velocities) if cfg.has_state('velocity') else np.zeros_like(ep)
        violated = False
        if (before_last_point or first_sample) and self._state_checked:
            tol = self.state_tolerance
            violated = bool(np.any((tol > 0.0) & (ep > tol)))
        within_goal_time = True
        # outside the goal tolerance acts only after goal_time (0: wait for ever)
        if not before_last_point and cfg.goal_time != 0.0:
            tol = self.goal_tolerance
            vtol = cfg.stopped_velocity_tolerance
            outside = np.any((tol > 0.0) & (ep > tol)) or (vtol > 0.0 and np.any(ev > vtol))
            if outside and time_difference > cfg.goal_time:
                within_goal_time = False
        return violated, within_goal_time

    def _write(self, nxt, period_s):
        cfg = self.config
        c = self.command
        tmp = None
        if cfg.uses_pid:
            e = self.error
            tmp = np.empty(cfg.dof)
            for k, pid in enumerate(self.pids):
                ff = nxt.velocities[k] * self.ff_velocity_scale[k]
                if cfg.has_command('effort'):
                    ff = ff + nxt.effort[k]
                tmp[k] = ff + pid.compute_command(
                    float(e.positions[k]), float(e.velocities[k]), period_s
                )
        self.command = Point(
            nxt.positions.copy() if c.positions is not None else None,
            (tmp if cfg.uses_pid else nxt.velocities.copy()) if c.velocities is not None else None,
            nxt.accelerations.copy() if c.accelerations is not None else None,
            (tmp if cfg.uses_pid else self.desired.effort.copy()) if c.effort is not None else None,
        )
