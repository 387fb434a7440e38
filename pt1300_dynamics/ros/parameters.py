"""The node's parameters as one declarative table, as JTC's generated parameter YAML reads.

Each :class:`Param` gives name, default, description, read-only flag and the allowed values
(a numeric range or a set of choices). From the table come the ROS descriptors (so ``ros2 param
describe`` shows the constraints, and rclpy itself refuses out-of-range values) and one
validator, :func:`check`, used at start-up and by the node's on-set callback. ROS-free except
:func:`descriptor`, which imports rcl_interfaces when called.
"""

from __future__ import annotations

import array
import math
from typing import NamedTuple

from pt1300_dynamics.control.monitor import EFFORT_TIMINGS, REACTIONS, default_bands

__all__ = [
    'Param',
    'TABLE',
    'TOPICS',
    'ENGINE_SETTINGS',
    'MONITOR_SETTINGS',
    'by_name',
    'check',
    'refusal',
    'descriptor',
    'declare',
]


class Param(NamedTuple):
    """One node parameter.

    ``default`` None means "from the robot YAML" (given at declaration); its type then is
    ``kind``. ``low``/``high`` bound numbers (inclusive); ``choices`` lists the allowed strings.
    A ``tuple`` type is a ``double[]`` of 4 values, one per joint, each within ``low``/``high``.
    """

    name: str
    default: object
    description: str
    read_only: bool = True
    low: float = None
    high: float = None
    choices: tuple = ()
    kind: type = None

    @property
    def type(self):
        return self.kind or type(self.default)


TOPICS = {
    'joint_trajectory_topic': 'joint_trajectory',
    'cartesian_trajectory_topic': 'cartesian_trajectory',
    'joint_states_topic': 'feedforward/joint_states',
    'pose_topic': 'feedforward/pose',
    'effort_components_topic': 'feedforward/effort_components',
    'trajectory_topic': 'feedforward/trajectory',
    # the cell's measured state (joint_state_broadcaster publishes it there)
    'measured_joint_states_topic': '/joint_states',
    # absolute, as diagnostic_updater publishes: the aggregator listens there
    'diagnostics_topic': '/diagnostics',
    'monitor_external_effort_topic': 'monitor/external_effort',
    'monitor_collision_topic': 'monitor/collision',
    'monitor_payload_topic': 'monitor/payload',
}

# Run-time settable parameters that are a field of the monitor's MonitorSettings
# (control/monitor.py).
MONITOR_SETTINGS = {
    'monitor_rate': 'rate',
    'monitor_gain': 'gain',
    'monitor_band_constant': 'band_constant',
    'monitor_band_factor': 'band_factor',
    'monitor_release': 'release',
    'monitor_effort_timing': 'effort_timing',
    'monitor_payload_window': 'payload_window',
    'monitor_payload_tolerance': 'payload_tolerance',
    'monitor_drop_check': 'drop_check',
    'collision_reaction': 'reaction',
}

# Run-time settable parameters that are a field of the server's Settings (control/server.py).
ENGINE_SETTINGS = {
    'max_points': 'max_points',
    'ik_branch': 'branch',
    'resample_period': 'resample_period',
    'include_drive': 'drive',
    'start_lead': 'start_lead',
}

# The consuming controller's command interfaces as joint_trajectory_controller spells them.
COMMAND_INTERFACES = ('position', 'velocity', 'acceleration', 'effort')

TABLE = (
    Param(
        'robot_config',
        '',
        'Robot YAML (geometry, bodies, limits); empty: the packaged '
        'config/pt1300.yaml. The only file a parameter or message can name',
    ),
    Param('model', 'full', 'Body set of the robot YAML', choices=('full', 'paper')),
    Param('payload_mass_max', 5000.0, 'Largest payload_mass accepted, kg', low=0.0, high=1e5),
    Param(
        'payload_mass',
        None,
        'Payload at the TCP, kg (default: the robot YAML); settable at '
        'run time, applies whole from the next message; at most payload_mass_max',
        read_only=False,
        low=0.0,
        high=1e5,
        kind=float,
    ),
    Param(
        'joint_names',
        None,
        'Joint names in messages: waist, main arm, forearm, wrist (default: the robot YAML)',
        kind=list,
    ),
    Param(
        'frame_id',
        'base_link',
        'frame_id of feedforward/pose (the robot base frame)',
        read_only=False,
    ),
    Param(
        'publish_rate',
        500.0,
        'Playback rate of a multi-point trajectory on the state topics, Hz',
        low=1.0,
        high=10000.0,
    ),
    Param(
        'max_points',
        50000,
        'Largest trajectory accepted, points; longer ones are refused whole',
        read_only=False,
        low=1,
        high=10_000_000,
    ),
    Param(
        'max_plan_samples',
        100000,
        'Largest plan_move answer, samples (duration / '
        'sample_period + 1); larger requests are refused before anything is allocated',
        low=2,
        high=10_000_000,
    ),
    Param(
        'ik_branch',
        'elbow_up',
        'IK branch for cartesian_trajectory and the services',
        read_only=False,
        choices=('elbow_up', 'elbow_down'),
    ),
    Param(
        'executor',
        'events',
        'rclpy executor driving the node: EventsExecutor in a '
        'spin_once loop, or the wait-set SingleThreadedExecutor',
        choices=('events', 'single_threaded'),
    ),
    Param(
        'input_depth',
        200,
        'Keep-last depth of the joint_trajectory subscription '
        '(reliable): setpoints that may wait while the node is held up or slowed down; '
        'beyond it the oldest are overwritten',
        low=1,
        high=10_000,
    ),
    Param(
        'trajectory_worker',
        True,
        'Compute multi-point trajectories on a worker thread, so '
        'that a long one does not hold up the setpoint stream; false: in the executor '
        'thread',
    ),
    Param(
        'trajectory_participant',
        True,
        'Publish the feedforward trajectory from a DDS '
        'participant of its own (a second rclpy context; node <name>_trajectory_writer, '
        'the topic resolved by this node): Fast DDS makes the other writers of a participant '
        'wait while it writes a large answer (a 50 000-point one held the setpoint answers up '
        'for 94-179 ms here, docs/NODE.md); false: from this node',
    ),
    Param('diagnostics_period', 1.0, 'Period of the diagnostics message, s', low=0.01, high=60.0),
    Param(
        'diagnostics_rejection_error',
        0.5,
        "Fraction of a period's input messages refused "
        'from which diagnostics report ERROR (any refusal: WARN)',
        low=0.0,
        high=1.0,
    ),
    Param(
        'diagnostics_compute_warn_ms',
        1.0,
        'Median compute time per accepted message in a '
        'period above which diagnostics report WARN, ms',
        low=0.0,
        high=1e6,
    ),
    Param(
        'diagnostics_compute_error_ms',
        10.0,
        'Median compute time per accepted message in '
        'a period above which diagnostics report ERROR, ms',
        low=0.0,
        high=1e6,
    ),
    Param(
        'resample_period',
        0.004,
        'Largest step of the published feedforward trajectory, s: each segment between input '
        'points is split into equal steps no longer than this (the input points kept), '
        'halved where friction turns, with the torque at every point, so that the effort a JTC '
        'interpolates linearly stays within 0.1 % of the peak torque (docs/FEEDFORWARD.md); '
        '0 publishes the knots only: the input points (and the two knots of the rest-to-rest '
        'spline of positions-only input)',
        read_only=False,
        low=0.0,
        high=1.0,
    ),
    Param(
        'include_drive',
        True,
        'Torques include the drive train of the robot YAML (rotor inertia N^2 J_m qdd, viscous '
        'and Coulomb friction): the torque the joint must deliver. False for drives that '
        'compensate their own friction and inertia (then: the rigid-body Kane torque)',
        read_only=False,
    ),
    Param(
        'controller_command_interfaces',
        ['effort'],
        'Command interfaces of the controller that consumes feedforward/trajectory, as '
        "joint_trajectory_controller's command_interfaces: effort fields are written only "
        'when it has effort; with [position, effort] the effort leads by controller_period',
        kind=list,
    ),
    Param(
        'controller_period',
        0.001,
        "The consuming controller's update period, s (1 / the controller manager's update_rate)",
        low=1e-5,
        high=1.0,
    ),
    Param(
        'allow_partial_joints_goal',
        False,
        "As the controller's parameter: a trajectory may name a subset of the joints; the "
        'others are taken from the latest state on measured_joint_states_topic',
    ),
    Param(
        'allow_nonzero_velocity_at_trajectory_end',
        False,
        "As the controller's parameter: a trajectory whose last point has a velocity is "
        'accepted (false: refused, as the controller refuses it)',
    ),
    Param(
        'start_lead',
        0.1,
        'A trajectory with a zero header.stamp is answered with the explicit start receipt + '
        'start_lead, s: the controller and the node start it at the same instant. An answer '
        'ready later than one controller period plus delivery before it is re-stamped '
        '(counted in diagnostics: trajectories_restamped)',
        read_only=False,
        low=0.0,
        high=60.0,
    ),
    Param(
        'effort_command_topic',
        '',
        'std_msgs/Float64MultiArray of the playback torques at '
        'publish_rate, for an effort controller (e.g. /effort_controller/commands); empty: '
        "off. Feedforward only: the cell's feedback loop stays the controller's",
    ),
    Param(
        'effort_command_joints',
        None,
        'Joint order of effort_command_topic (the effort '
        "controller's joints; default: joint_names)",
        kind=list,
    ),
    Param(
        'monitor',
        True,
        'Monitor the measured state of measured_joint_states_topic (advisory, not a safety '
        'function): external torque, collision and payload check on monitor/* and '
        '/diagnostics; needs position, velocity and effort in each message',
        read_only=False,
    ),
    Param(
        'monitor_rate',
        50.0,
        'Rate of monitor/external_effort, monitor/collision and monitor/payload, Hz of the '
        "measurements' time; also at once when the collision flag or the payload's consistency "
        'changes',
        read_only=False,
        low=0.1,
        high=10000.0,
    ),
    Param(
        'monitor_gain',
        100.0,
        'Momentum observer gain K, 1/s: the residual follows the external torque with time '
        'constant 1/K (restarts the observer when changed)',
        read_only=False,
        low=0.1,
        high=10000.0,
    ),
    Param(
        'monitor_band_constant',
        None,
        'Collision band per joint, constant part, N*m (friction uncertainty, torque noise); '
        'default twice the drive Coulomb friction of the robot YAML; '
        'pt1300 monitor-calibrate learns it from a collision-free recording',
        read_only=False,
        low=0.0,
        high=1e6,
        kind=tuple,
    ),
    Param(
        'monitor_band_factor',
        (0.15, 0.15, 0.15, 0.15),
        'Collision band per joint, part proportional to the torque the motion needs (the '
        "model's relative error), dimensionless",
        read_only=False,
        low=0.0,
        high=10.0,
    ),
    Param(
        'monitor_release',
        0.8,
        'A joint flagged stays flagged until its residual is below release times its band',
        read_only=False,
        low=0.01,
        high=1.0,
    ),
    Param(
        'monitor_effort_timing',
        'ending',
        'What the effort of a measurement is: the torque held over the period ending at its '
        'stamp (ending: drives that report the last cycle, the simulated cell), held from it '
        '(starting), or a sample of a continuous signal (sampled)',
        read_only=False,
        choices=tuple(EFFORT_TIMINGS),
    ),
    Param(
        'monitor_payload_window',
        0.4,
        'Sliding window of the payload fit, s',
        read_only=False,
        low=0.02,
        high=60.0,
    ),
    Param(
        'monitor_payload_tolerance',
        20.0,
        'Payload mismatch (diagnostics WARN, consistent false) when payload_mass is further '
        'than this from what the measurements allow, kg',
        read_only=False,
        low=0.0,
        high=1e5,
    ),
    Param(
        'monitor_drop_check',
        True,
        'A residual that the loss of half the payload or more explains (within every band) '
        'is a payload mismatch, not a collision; the price: an upward push at tool0 of half '
        'the payload weight up to all of it is taken for a lighter payload '
        '(docs/MONITORING.md)',
        read_only=False,
    ),
    Param(
        'collision_reaction',
        'none',
        'On a collision: none (report only), or hold (the controller gets a one-point hold at '
        'the measured position, playback stops)',
        read_only=False,
        choices=REACTIONS,
    ),
) + tuple(
    Param(name, default, f'Topic name ({default} by default)') for name, default in TOPICS.items()
)

_BY_NAME = {p.name: p for p in TABLE}


def by_name(name):
    return _BY_NAME[name]


def check(name, value, high=None):
    """Why ``value`` is not allowed for parameter ``name`` ('' if it is).

    ``high`` overrides the table's upper bound (e.g. payload_mass <= payload_mass_max).
    """
    p = _BY_NAME.get(name)
    if p is None:
        return ''
    high = p.high if high is None else high
    if p.type is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if (
            not math.isfinite(value)
            or (p.low is not None and value < p.low)
            or (high is not None and value > high)
        ):
            return f'{name} must be a finite number in [{p.low:g}, {high:g}], got {value!r}'
    elif p.type is int and isinstance(value, int) and not isinstance(value, bool):
        if (p.low is not None and value < p.low) or (high is not None and value > high):
            return f'{name} must be an integer in [{p.low}, {high}], got {value!r}'
    elif p.type is tuple:
        values = list(value) if isinstance(value, (list, tuple, array.array)) else [value]
        if len(values) != 4 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in values
        ):
            return f'{name} must be 4 finite numbers (one per joint), got {values!r}'
        if (p.low is not None and min(values) < p.low) or (
            p.high is not None and max(values) > p.high
        ):
            return f'{name} must be 4 numbers in [{p.low:g}, {p.high:g}], got {values!r}'
    elif p.type is list and isinstance(value, (list, tuple)):
        if name == 'joint_names' and (
            len(value) != 4
            or len(set(value)) != 4
            or not all(isinstance(v, str) and v for v in value)
        ):
            return f'joint_names: expected 4 distinct non-empty names, got {list(value)!r}'
        if name == 'effort_command_joints' and (
            not 1 <= len(value) <= 4
            or len(set(value)) != len(value)
            or not all(isinstance(v, str) and v for v in value)
        ):
            return (
                f'effort_command_joints: expected 1 to 4 distinct joint names, got {list(value)!r}'
            )
        if name == 'controller_command_interfaces' and (
            not value
            or len(set(value)) != len(value)
            or not all(v in COMMAND_INTERFACES for v in value)
        ):
            return (
                f'controller_command_interfaces: expected distinct names of '
                f'{", ".join(COMMAND_INTERFACES)}, got {list(value)!r}'
            )
    elif not isinstance(value, p.type) or (p.type is not bool and isinstance(value, bool)):
        return f'{name} must be a {p.type.__name__}, got {value!r}'
    if p.choices and value not in p.choices:
        return f'{name} must be one of {", ".join(p.choices)}, got {value!r}'
    return ''


def refusal(params, payload_max):
    """The first refused parameter of a set (rclpy ``Parameter`` s) and why; None if none is.

    The on-set callback's rule: a set is taken whole or not at all; ``payload_mass`` is bounded
    by the node's ``payload_mass_max``.
    """
    for param in params:
        high = payload_max if param.name == 'payload_mass' else None
        reason = check(param.name, param.value, high=high)
        if reason:
            return param, reason
    return None


def descriptor(p, high=None):
    """The ``rcl_interfaces/ParameterDescriptor`` of table entry ``p``."""
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        ParameterType,
    )

    types = {
        bool: ParameterType.PARAMETER_BOOL,
        int: ParameterType.PARAMETER_INTEGER,
        float: ParameterType.PARAMETER_DOUBLE,
        str: ParameterType.PARAMETER_STRING,
        list: ParameterType.PARAMETER_STRING_ARRAY,
        tuple: ParameterType.PARAMETER_DOUBLE_ARRAY,
    }
    d = ParameterDescriptor(
        name=p.name, type=types[p.type], description=p.description, read_only=p.read_only
    )
    high = p.high if high is None else high
    if p.type is float and p.low is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(high))]
    elif p.type is int and p.low is not None:
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(high), step=1)]
    if p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    elif p.type is tuple:
        d.additional_constraints = f'4 values (one per joint), each in [{p.low:g}, {high:g}]'
    return d


def declare(node, load_robot):
    """Declare every table parameter on ``node``; return ``(values, robot)``.

    Defaults from the robot YAML (payload_mass, joint_names, effort_command_joints) need the
    robot, ``load_robot(path_or_None, model)``: called between the two passes. A value the
    table refuses raises ValueError naming the parameter (start-up stops).
    """

    def one(p, default=None, high=None):
        value = node.declare_parameter(
            p.name, p.default if default is None else default, descriptor(p, high=high)
        ).value
        reason = check(p.name, value, high=high)
        if reason:
            raise ValueError(f'parameter {reason}')
        return value

    out = {p.name: one(p) for p in TABLE if p.default is not None}
    robot = load_robot(out['robot_config'] or None, model=out['model'])
    out['payload_mass'] = one(
        _BY_NAME['payload_mass'], float(robot.payload_mass), high=out['payload_mass_max']
    )
    out['joint_names'] = one(_BY_NAME['joint_names'], list(robot.joint_names))
    out['effort_command_joints'] = one(_BY_NAME['effort_command_joints'], list(out['joint_names']))
    constant, _ = default_bands(robot)
    out['monitor_band_constant'] = one(_BY_NAME['monitor_band_constant'], list(constant))
    unknown = [n for n in out['effort_command_joints'] if n not in out['joint_names']]
    if unknown:
        raise ValueError(
            f'parameter effort_command_joints: unknown joint(s) {unknown}; the '
            f'joints are {list(out["joint_names"])}'
        )
    return out, robot
