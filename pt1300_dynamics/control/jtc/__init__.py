"""A ROS-free port of ros2_controllers' joint_trajectory_controller (JTC), numpy only.

Follows ros2_controllers jazzy at ed360c97d6e9e74cb884e3e39a949d987cd15c11
(joint_trajectory_controller 4.42.1) and its PID from control_toolbox jazzy at
05de3c67f1acfda6547db3f5e0f9d4b7b263a382 (control_toolbox 4.11.0), written from reading their
source, not copied:

* :mod:`.config` -- :class:`JtcConfig`: the parameters that change what JTC accepts or
  commands, with JTC's names and defaults, refused as JTC's configure refuses them;
* :mod:`.rules` -- ``validate_trajectory_msg`` as an ordered table of rules
  (:data:`JTC_RULES`, :func:`validate_trajectory`) on a view of a message or of its CDR bytes;
* :mod:`.trajectory` -- ``fill_partial_goal`` / ``sort_to_local_joint_order`` and
  ``Trajectory::sample`` (:class:`Trajectory`, :func:`jtc_sample`), in integer nanoseconds;
* :mod:`.pid` -- control_toolbox's ``Pid`` as JTC builds and calls it;
* :mod:`.controller` -- :class:`JointTrajectoryController`: activation, replacement, update
  and holds, for every command interface set JTC accepts.

Not ported: the action server (goals, feedback, cancel, preemption, per-goal tolerances;
:meth:`JointTrajectoryController.hold` is what a cancel does), speed scaling (the scaling factor
is 1), angle wrap-around of continuous joints, ``command_joints`` (fewer command than state
joints), ``constraints.decelerate_on_cancel``, the ``~/controller_state`` topic and the
``~/query_state`` service, dynamic parameter updates. Where JTC's behaviour is undefined (a
message it accepts but reads past the end of, a NaN position command to fill a partial goal
with) the port refuses or says what it does instead.
"""

from .config import ConfigError, Gains, JointConstraints, JtcConfig
from .controller import JointTrajectoryController
from .pid import AntiWindup, Pid
from .rules import (
    EXTRA_RULES,
    JTC_RULES,
    KINDS,
    UNDEFINED_RULES,
    RefusalError,
    Rule,
    TrajectoryView,
    trajectory_view,
    validate_trajectory,
)
from .trajectory import (
    JtcSample,
    LocalTrajectory,
    MessageArrays,
    Point,
    Sampled,
    Trajectory,
    fill_partial_goal,
    jtc_sample,
    message_arrays,
)

__all__ = [
    'ConfigError',
    'Gains',
    'JointConstraints',
    'JtcConfig',
    'JointTrajectoryController',
    'AntiWindup',
    'Pid',
    'EXTRA_RULES',
    'JTC_RULES',
    'KINDS',
    'UNDEFINED_RULES',
    'RefusalError',
    'Rule',
    'TrajectoryView',
    'trajectory_view',
    'validate_trajectory',
    'JtcSample',
    'LocalTrajectory',
    'MessageArrays',
    'Point',
    'Sampled',
    'Trajectory',
    'fill_partial_goal',
    'jtc_sample',
    'message_arrays',
]
