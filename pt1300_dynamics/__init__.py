"""PT1300 palletizing robot: kinematics and closed-chain inverse dynamics by Kane's method.

The core is numpy (and pyyaml) only; the ROS 2 node lives in :mod:`pt1300_dynamics.node`.

>>> import pt1300_dynamics as pt
>>> robot = pt.load_robot()
>>> ik = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0])
>>> effort = pt.inverse_dynamics(robot, ik.q, [0, 0, 0, 0], [0, 0, 0, 0])
"""
from .dynamics import (
    Effort,
    Energy,
    PartialVelocities,
    body_com_positions,
    energy,
    forward_dynamics,
    gravity_torque,
    inverse_dynamics,
    mass_matrix,
    partial_velocities,
)
from .kinematics import (
    BRANCHES,
    IKResult,
    check_joint_limits,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    jacobian_dot,
    joint_acceleration,
    joint_velocity,
)
from .loads import (
    BearingLoads,
    JointLoads,
    Wrench,
    base_wrench,
    joint_loads,
    slewing_bearing_loads,
)
from .model import (
    Body,
    ConfigError,
    Drive,
    Geometry,
    JointLimits,
    Payload,
    Robot,
    default_config_path,
    load_robot,
    make_payload,
    payload_from_moments,
)
from .motion import (
    CA,
    CJ,
    CV,
    MotionLaw,
    PlanningError,
    Trajectory,
    linear_move_at,
    modified_trapezoid,
    plan_joint_path,
    plan_linear_move,
    sample_times,
)

__version__ = '0.1.0'

__all__ = [
    'BRANCHES', 'CA', 'CJ', 'CV', 'Body', 'ConfigError', 'Drive', 'Effort', 'Energy', 'Geometry',
    'IKResult', 'JointLimits', 'MotionLaw', 'PartialVelocities', 'PlanningError', 'Robot',
    'Trajectory', 'body_com_positions', 'check_joint_limits', 'default_config_path', 'energy',
    'forward_dynamics', 'forward_kinematics', 'gravity_torque', 'inverse_dynamics',
    'inverse_kinematics', 'jacobian', 'jacobian_dot', 'joint_acceleration', 'joint_velocity',
    'linear_move_at',
    'load_robot', 'mass_matrix', 'modified_trapezoid', 'partial_velocities', 'plan_joint_path',
    'plan_linear_move', 'sample_times',
    # issue 13: constraint loads and the full payload
    'BearingLoads', 'JointLoads', 'Payload', 'Wrench', 'base_wrench', 'joint_loads',
    'make_payload', 'payload_from_moments', 'slewing_bearing_loads',
]
