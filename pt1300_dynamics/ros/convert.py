"""numpy -> ROS message builders for the node (needs the ROS message packages, not rclpy).

Float arrays go into messages as ``array.array('d')``: the generated setters take that without
checking every element, which is most of the cost of a 2000-point trajectory.
"""

from __future__ import annotations

import array
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pt1300_dynamics.msg import EffortComponents

__all__ = [
    'f64',
    'pose_msg',
    'pose_stamped',
    'joint_state',
    'effort_components',
    'joint_trajectory',
    'duration_from_sec',
    'split_seconds',
    'diagnostics',
    'startup_summary',
    'startup_notes',
]


def f64(values):
    """A float64[] message field from an array-like."""
    return array.array('d', np.ascontiguousarray(values, dtype=float).tobytes())


def pose_msg(x):
    """``geometry_msgs/Pose`` of ``tool0`` from ``[x, y, z, yaw]``, as TF has it (z down)."""
    p = Pose()
    p.position.x, p.position.y, p.position.z = float(x[0]), float(x[1]), float(x[2])
    half = 0.5 * float(x[3])
    p.orientation.x, p.orientation.y = -math.sin(half), math.cos(half)
    p.orientation.z = p.orientation.w = 0.0
    return p


def pose_stamped(header, frame_id, x):
    msg = PoseStamped()
    msg.header.stamp = header.stamp
    msg.header.frame_id = frame_id
    msg.pose = pose_msg(x)
    return msg


def joint_state(header, names, q, qd, effort):
    msg = JointState()
    msg.header = header
    msg.name = names
    msg.position = f64(q)
    msg.velocity = f64(qd)
    msg.effort = f64(effort)
    return msg


def effort_components(header, names, torques):
    """``EffortComponents`` of one state's :class:`~pt1300_dynamics.core.drive.JointTorques`."""
    msg = EffortComponents()
    msg.header = header
    msg.name = names
    (
        msg.total,
        msg.inertial,
        msg.coriolis,
        msg.gravity,
        msg.rotor_inertia,
        msg.friction,
    ) = (f64(p) for p in torques)
    return msg


def duration_from_sec(t, out):
    """Write ``t`` seconds into the Duration ``out`` (ns resolution) and return it."""
    ns = int(round(t * 1e9))
    out.sec, out.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return out


def split_seconds(t):
    """Seconds (n,) as ``(sec, nanosec)`` int64 arrays, rounded to the nanosecond."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return ns // 1_000_000_000, ns % 1_000_000_000


def joint_trajectory(header, names, t, q, qd, qdd, tau, reuse_points=None):
    """A feedforward ``JointTrajectory`` with positions, velocities, accelerations and effort.

    ``reuse_points``: the input message's points, overwritten in place (their time_from_start
    kept): constructing 2000 point objects costs more than all the dynamics.
    """
    msg = JointTrajectory()
    msg.header = header
    msg.joint_names = names
    # One array.array per field, sliced per point: a slice is a C-level copy, cheaper than
    # building each point's arrays from numpy rows.
    width = len(names)
    q_b, qd_b, qdd_b, tau_b = (
        array.array('d', np.ascontiguousarray(a, dtype=float).tobytes()) for a in (q, qd, qdd, tau)
    )
    points = []
    for i in range(len(t)):
        p = JointTrajectoryPoint() if reuse_points is None else reuse_points[i]
        lo, hi = width * i, width * (i + 1)
        p.positions = q_b[lo:hi]
        p.velocities = qd_b[lo:hi]
        p.accelerations = qdd_b[lo:hi]
        p.effort = tau_b[lo:hi]
        if reuse_points is None:
            duration_from_sec(float(t[i]), p.time_from_start)
        points.append(p)
    msg.points = points
    return msg


def diagnostics(report, name, hardware_id, stamp):
    """``DiagnosticArray`` of one diagnostics ``Report`` (ros/diagnostics.py)."""
    status = DiagnosticStatus(
        level=bytes([report.level]),
        name=name,
        message=report.message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=str(v)) for k, v in report.values.items()],
    )
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg


def startup_summary(robot, p):
    """The node's start-up log line: robot, topics, rates (``p``: its parameter values)."""
    return (
        f'loaded {robot.source} (model {robot.model}, payload {p["payload_mass"]:g} kg, '
        f'joints {",".join(p["joint_names"])}); in: {p["joint_trajectory_topic"]}, '
        f'{p["cartesian_trajectory_topic"]}; out: {p["joint_states_topic"]}, '
        f'{p["pose_topic"]}, {p["effort_components_topic"]}, {p["trajectory_topic"]} '
        f'(resampled every {p["resample_period"]:g} s)'
        + (f', {p["effort_command_topic"]}' if p['effort_command_topic'] else '')
        + f'; playback {p["publish_rate"]:g} Hz, frame {p["frame_id"]}, '
        f'executor {p["executor"]}'
    )


def startup_notes(robot, p):
    """What the torques include and what the controller does with them: start-up log lines."""
    lines = []
    if not p['include_drive']:
        lines.append(
            'torques: rigid body only (include_drive false): rotor inertia and friction '
            'are left to the drives'
        )
    elif robot.drive is None:
        lines.append(f'torques: rigid body only: {robot.source} has no drive: section')
    elif robot.identified is not None:
        lines.append(
            f'torques include the drive train identified from '
            f'{robot.identified.get("from", "a recording")} (rotor inertia, friction)'
        )
    else:
        lines.append(
            f'torques include the drive train with the reference values of {robot.source} '
            '(assumed, not identified: pt1300 identify measures them)'
        )
    interfaces = list(p['controller_command_interfaces'])
    if 'effort' not in interfaces:
        lines.append(
            f'the controller has no effort interface ({interfaces}): '
            'feedforward/trajectory carries no effort, so the feedforward is not applied'
        )
    elif 'position' in interfaces:
        lines.append(
            f'controller {interfaces}: the effort in feedforward/trajectory leads its '
            f'point by controller_period ({p["controller_period"]:g} s), as JTC commands '
            'the position of the next cycle with it'
        )
    return lines
