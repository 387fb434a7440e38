"""The parameters of joint_trajectory_controller that change what it accepts or commands.

Names and defaults of ``src/joint_trajectory_controller_parameters.yaml``; refusals of its
parameter validation (``validate_jtc_parameters.hpp``: interface combinations), of
``on_configure`` (state interfaces an interface set needs) and of control_toolbox's PID
(``update_pids``), each raised as :class:`ConfigError` with the reason JTC logs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from .pid import ANTIWINDUP_STRATEGIES, AntiWindup, check_gains

__all__ = [
    'ConfigError',
    'COMMAND_INTERFACES',
    'STATE_INTERFACES',
    'INTERPOLATION_METHODS',
    'Gains',
    'JointConstraints',
    'JtcConfig',
]

COMMAND_INTERFACES = ('position', 'velocity', 'acceleration', 'effort')
STATE_INTERFACES = ('position', 'velocity', 'acceleration')
INTERPOLATION_METHODS = ('splines', 'none')


class ConfigError(ValueError):
    """Parameters a JTC refuses at configure (or whose first update would throw)."""


@dataclass(frozen=True)
class Gains:
    """``gains.<joint>.*``: the PID of one joint and its velocity feedforward scale.

    Used only when JTC runs its PID (``[effort]``, or ``[velocity]`` without
    ``open_loop_control``). ``i_clamp`` is JTC's deprecated symmetric clamp, used where
    ``i_clamp_max`` / ``i_clamp_min`` are not finite.
    """

    p: float = 0.0
    i: float = 0.0
    d: float = 0.0
    i_clamp: float = math.inf
    i_clamp_max: float = math.inf
    i_clamp_min: float = -math.inf
    ff_velocity_scale: float = 0.0
    u_clamp_max: float = math.inf
    u_clamp_min: float = -math.inf
    antiwindup_strategy: str = 'legacy'
    tracking_time_constant: float = 0.0
    error_deadband: float = 0.0

    def antiwindup(self):
        """The :class:`~.pid.AntiWindup` JTC's ``update_pids`` builds from these gains."""
        return AntiWindup(
            type=self.antiwindup_strategy,
            i_max=self.i_clamp_max if math.isfinite(self.i_clamp_max) else self.i_clamp,
            i_min=self.i_clamp_min if math.isfinite(self.i_clamp_min) else -self.i_clamp,
            tracking_time_constant=self.tracking_time_constant,
            error_deadband=self.error_deadband,
        )


@dataclass(frozen=True)
class JointConstraints:
    """``constraints.<joint>.*``: position tolerances, rad (0: not checked)."""

    trajectory: float = 0.0  # while moving (before the last point)
    goal: float = 0.0  # after the last point


def _names(value, what):
    if isinstance(value, str):
        raise ConfigError(f'{what} must be a list of strings, got the string {value!r}')
    return tuple(str(v) for v in value)


@dataclass(frozen=True)
class JtcConfig:
    """A JTC's parameters, validated as its configure validates them.

    Parameters
    ----------
    joints : sequence of str
        The controller's joints, in its (local) order; unique, at least one.
    command_interfaces, state_interfaces : sequence of str
        As JTC spells them. Accepted command sets: ``[effort]``, ``[velocity]``, ``[position]``
        with optional ``velocity`` and ``acceleration``, ``[position, effort]``. State: position
        with optional velocity, then acceleration; ``[effort]``, ``[velocity]`` and
        ``[position, effort]`` need position and velocity states.
    allow_partial_joints_goal, allow_nonzero_velocity_at_trajectory_end,
    allow_integration_in_goal_trajectories : bool
        What trajectories are accepted (defaults False).
    interpolation_method : {'splines', 'none'}
    open_loop_control : bool
        Deprecated in JTC: start from the last command and, with ``[velocity]``, no PID.
    interpolate_from_desired_state : bool
        Start a new trajectory from the last command instead of the measured state.
    set_last_command_interface_value_as_state_on_activation : bool
        On activation, take finite command interface values as the state (default True).
    cmd_timeout : float
        s after the last point of a trajectory before JTC holds the measured position; 0: never.
        Ignored (as JTC does, with a warning) unless greater than ``goal_time``.
    gains : mapping of joint name to :class:`Gains`
        Joints not named take the defaults (p = i = d = 0, ff_velocity_scale 0).
    constraints : mapping of joint name to :class:`JointConstraints`
    goal_time : float
        ``constraints.goal_time``, s: hold if the goal tolerance is not met this long after the
        last point; 0: wait forever.
    stopped_velocity_tolerance : float
        ``constraints.stopped_velocity_tolerance``, rad/s: the goal's velocity tolerance.
    update_rate : int
        The controller's update rate, Hz (controller_manager's ``update_rate``, default 100):
        JTC samples its command one period ``1e9 // update_rate`` ns ahead.

    Raises
    ------
    ConfigError
        What JTC's parameter validation or configure refuses, or a PID JTC cannot build.
        Parameters this port does not follow (``command_joints``, ``speed_scaling.*``,
        ``constraints.decelerate_on_cancel``, ...) are not fields; :meth:`from_parameters`
        refuses them by name.
    """

    joints: tuple
    command_interfaces: tuple
    state_interfaces: tuple
    allow_partial_joints_goal: bool = False
    allow_nonzero_velocity_at_trajectory_end: bool = False
    allow_integration_in_goal_trajectories: bool = False
    interpolation_method: str = 'splines'
    open_loop_control: bool = False
    interpolate_from_desired_state: bool = False
    set_last_command_interface_value_as_state_on_activation: bool = True
    cmd_timeout: float = 0.0
    gains: Mapping = field(default_factory=dict)
    constraints: Mapping = field(default_factory=dict)
    goal_time: float = 0.0
    stopped_velocity_tolerance: float = 0.01
    update_rate: int = 100

    def __post_init__(self):
        put = object.__setattr__
        put(self, 'joints', _names(self.joints, 'joints'))
        put(self, 'command_interfaces', _names(self.command_interfaces, 'command_interfaces'))
        put(self, 'state_interfaces', _names(self.state_interfaces, 'state_interfaces'))
        _check_list(self.joints, 'joints', None)
        _check_list(self.command_interfaces, 'command_interfaces', COMMAND_INTERFACES)
        _check_list(self.state_interfaces, 'state_interfaces', STATE_INTERFACES)
        _check_command_combination(self.command_interfaces)
        _check_state_combination(self.state_interfaces)
        _check_configure(self.command_interfaces, self.state_interfaces)
        if self.interpolation_method not in INTERPOLATION_METHODS:
            raise ConfigError(
                f'interpolation_method must be one of {INTERPOLATION_METHODS}, '
                f'got {self.interpolation_method!r}'
            )
        if not self.goal_time >= 0.0:
            raise ConfigError(f'constraints.goal_time must be >= 0, got {self.goal_time}')
        rate = self.update_rate
        if isinstance(rate, bool) or not isinstance(rate, int) or rate <= 0:
            raise ConfigError(f'update_rate must be a positive integer (Hz), got {rate!r}')
        put(self, 'gains', _per_joint(self.gains, self.joints, Gains, 'gains'))
        put(
            self,
            'constraints',
            _per_joint(self.constraints, self.joints, JointConstraints, 'constraints'),
        )
        if self.uses_pid:
            for joint, g in self.gains.items():
                reason = check_gains(g.u_clamp_max, g.u_clamp_min, g.antiwindup())
                if reason:
                    raise ConfigError(f'gains.{joint}: {reason}')

    # --- what the interfaces imply (JTC's has_*_interface_ flags and use_closed_loop_pid_adapter_)
    @property
    def dof(self):
        """Number of joints."""
        return len(self.joints)

    def has_command(self, interface):
        """Whether ``interface`` is one of the command interfaces."""
        return interface in self.command_interfaces

    def has_state(self, interface):
        """Whether ``interface`` is one of the state interfaces."""
        return interface in self.state_interfaces

    @property
    def uses_pid(self):
        """JTC's ``use_closed_loop_pid_adapter_``: ``[effort]``, or ``[velocity]`` closed loop."""
        ci = self.command_interfaces
        return (ci == ('velocity',) and not self.open_loop_control) or ci == ('effort',)

    @property
    def effective_cmd_timeout(self):
        """``cmd_timeout`` as JTC applies it: 0 unless it is > 0 and > ``goal_time``."""
        t = float(self.cmd_timeout)
        return t if t > 0.0 and t > self.goal_time else 0.0

    @property
    def update_period_ns(self):
        """JTC's ``update_period_``: ``uint32(1e9 / update_rate)`` ns (truncated)."""
        return int(1.0e9 / float(self.update_rate))

    @classmethod
    def from_parameters(cls, params):
        """A config from ROS-style parameter names, e.g. ``{'gains.joint_1.p': 100.0, ...}``.

        ``constraints.goal_time`` and ``constraints.stopped_velocity_tolerance`` map to
        ``goal_time`` and ``stopped_velocity_tolerance``; ``gains.<joint>.<name>`` and
        ``constraints.<joint>.{trajectory,goal}`` to the per-joint entries. Unknown names raise
        :class:`ConfigError`.
        """
        top = {f.name for f in fields(cls)} - {'gains', 'constraints'}
        kwargs, gains, constraints = {}, {}, {}
        gain_names = {f.name for f in fields(Gains)}
        limit_names = {f.name for f in fields(JointConstraints)}
        for key, value in params.items():
            parts = key.split('.')
            if len(parts) == 1 and key in top:
                kwargs[key] = value
            elif parts[0] == 'constraints' and len(parts) == 2 and parts[1] in top:
                kwargs[parts[1]] = value
            elif len(parts) == 3 and parts[0] == 'gains' and parts[2] in gain_names:
                gains.setdefault(parts[1], {})[parts[2]] = value
            elif len(parts) == 3 and parts[0] == 'constraints' and parts[2] in limit_names:
                constraints.setdefault(parts[1], {})[parts[2]] = value
            else:
                raise ConfigError(f'unknown or unported JTC parameter {key!r}')
        kwargs['gains'] = {j: Gains(**g) for j, g in gains.items()}
        kwargs['constraints'] = {j: JointConstraints(**c) for j, c in constraints.items()}
        return cls(**kwargs)


def _check_list(values, what, allowed):
    if not values:
        raise ConfigError(f"'{what}' parameter is empty.")
    if len(set(values)) != len(values):
        raise ConfigError(f'{what} must be unique, got {list(values)}')
    if allowed is not None:
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ConfigError(f'{what} must be a subset of {list(allowed)}, got {bad}')


def _check_command_combination(ci):
    """``command_interface_type_combinations`` of validate_jtc_parameters.hpp."""
    if 'velocity' in ci and len(ci) > 1 and 'position' not in ci:
        raise ConfigError(
            "'velocity' command interface can be used either alone or 'position' "
            'command interface has to be present'
        )
    if 'acceleration' in ci and 'velocity' not in ci and 'position' not in ci:
        raise ConfigError(
            "'acceleration' command interface can only be used if 'velocity' and "
            "'position' command interfaces are present"
        )
    if 'effort' in ci and not (len(ci) == 1 or (len(ci) == 2 and 'position' in ci)):
        raise ConfigError(
            "'effort' command interface has to be used alone or with a 'position' interface"
        )


def _check_state_combination(si):
    """``state_interface_type_combinations`` of validate_jtc_parameters.hpp."""
    if 'velocity' in si and 'position' not in si:
        raise ConfigError(
            "'velocity' state interface cannot be used if 'position' interface is missing."
        )
    if 'acceleration' in si and ('position' not in si or 'velocity' not in si):
        raise ConfigError(
            "'acceleration' state interface cannot be used if 'position' and 'velocity' "
            'interfaces are not present.'
        )


def _check_configure(ci, si):
    """The interface checks of ``on_configure`` (combinations of command and state)."""
    pos_vel = 'position' in si and 'velocity' in si
    if ci == ('velocity',) and not pos_vel:
        raise ConfigError(
            "'velocity' command interface can only be used alone if 'velocity' and "
            "'position' state interfaces are present"
        )
    effort_set = len(ci) == 1 or (len(ci) == 2 and 'position' in ci)
    if 'effort' in ci and effort_set and not pos_vel:
        raise ConfigError(
            "'effort' command interface can only be used alone or with 'position' command "
            "interface if 'velocity' and 'position' state interfaces are present"
        )


def _per_joint(values, joints, kind, what):
    values = dict(values or {})
    unknown = [j for j in values if j not in joints]
    if unknown:
        raise ConfigError(f'{what} for unknown joint(s) {unknown}; joints are {list(joints)}')
    out = {}
    for j in joints:
        v = values.get(j, kind())
        if isinstance(v, Mapping):
            v = kind(**v)
        if not isinstance(v, kind):
            raise ConfigError(f'{what}.{j} must be a {kind.__name__} or a mapping, got {v!r}')
        if kind is Gains and v.antiwindup_strategy not in ANTIWINDUP_STRATEGIES:
            raise ConfigError(
                f'gains.{j}.antiwindup_strategy must be one of {ANTIWINDUP_STRATEGIES}, '
                f'got {v.antiwindup_strategy!r}'
            )
        out[j] = v
    return out
