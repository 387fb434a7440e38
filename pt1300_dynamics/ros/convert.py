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
from std_msgs.msg import Float64MultiArray, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pt1300_dynamics.core.kinematics import as_rows
from pt1300_dynamics.msg import EffortComponents
from pt1300_dynamics.ros import cdr

__all__ = [
    'f64',
    'pose_msg',
    'pose_stamped',
    'joint_state',
    'effort_components',
    'joint_trajectory',
    'duration_from_sec',
    'split_seconds',
    'feedforward_trajectory',
    'diagnostics',
    'startup_summary',
    'StateMessages',
]


def f64(values):
    """A float64[] message field from an array-like."""
    return array.array('d', np.ascontiguousarray(values, dtype=float).tobytes())


def pose_msg(x):
    """``geometry_msgs/Pose`` from ``[x, y, z, yaw]`` (the yaw as a rotation about z)."""
    p = Pose()
    p.position.x, p.position.y, p.position.z = float(x[0]), float(x[1]), float(x[2])
    half = 0.5 * float(x[3])
    p.orientation.z, p.orientation.w = math.sin(half), math.cos(half)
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


def effort_components(header, names, effort, index=None):
    """``EffortComponents`` from a core ``Effort`` (optionally one row ``index`` of it)."""
    msg = EffortComponents()
    msg.header = header
    msg.name = names
    parts = effort if index is None else [e[index] for e in effort]
    msg.total, msg.inertial, msg.coriolis, msg.gravity = (f64(p) for p in parts)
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


def feedforward_trajectory(names, inp, answer):
    """The feedforward ``JointTrajectory`` of an engine answer to checked input ``inp``.

    Bytes in, bytes out (published as they are, ``time_from_start`` bit for bit when not
    resampled); a message in, a message out (its points reused when not resampled).
    """
    h, p, tau = inp.header, answer.points, answer.effort.total
    if inp.msg is None and inp.tfs is not None:
        sec, nsec = split_seconds(p.t) if answer.resampled else inp.tfs
        return cdr.build_joint_trajectory(
            h.sec, h.nanosec, h.frame_id, names, sec, nsec, p.q, p.qd, p.qdd, tau
        )
    header = Header(frame_id=h.frame_id)
    header.stamp.sec, header.stamp.nanosec = h.sec, h.nanosec
    reuse = (
        inp.msg.points if isinstance(inp.msg, JointTrajectory) and not answer.resampled else None
    )
    return joint_trajectory(header, names, p.t, p.q, p.qd, p.qdd, tau, reuse_points=reuse)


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


class StateMessages:
    """The streaming outputs as serialized bytes, many at once (:class:`cdr.MessageWriter`).

    A 1 kHz stream answers every setpoint with three messages: building and converting message
    objects cost ~3x the publish itself (docs/NODE.md). The layouts depend on the frame_id and
    the joint names only, so one writer per frame_id and kind (the last few) packs each message
    with one ``struct`` call (:meth:`answers`; the parts in the order the writers list them).
    """

    KEEP = 8  # writers kept per kind (frame_ids seen lately)

    def __init__(self, names, command_index=None):
        self._names = list(names)
        self._writers = {}
        self._command = Float64MultiArray()
        self._command_index = None if command_index is None else np.asarray(command_index)

    def _writer(self, kind, frame_id):
        key = (kind, frame_id)
        w = self._writers.get(key)
        if w is None:
            if len(self._writers) >= 3 * self.KEEP:
                self._writers.clear()
            parts = {
                'state': [('strings', self._names)]
                + [('doubles', f, len(self._names)) for f in _STATE_FIELDS],
                'effort': [('strings', self._names)]
                + [('doubles', f, len(self._names)) for f in _EFFORT_FIELDS],
                'pose': [('fixed', 'pose', 7)],
            }[kind]
            w = self._writers[key] = cdr.MessageWriter(frame_id, parts)
        return w

    def answers(self, sec, nanosec, frame_id, pose_frame_id, q, qd, effort, x):
        """The state, effort split and pose messages of m answers: three lists of bytes.

        ``sensor_msgs/JointState`` (position, velocity, effort = the total torque),
        ``EffortComponents`` (an ``Effort``) and ``geometry_msgs/PoseStamped`` (``x``: ``[x, y,
        z, yaw]``, the yaw about z, in ``pose_frame_id``). ``sec``, ``nanosec``: m ints each;
        ``q``, ``qd``, ``x`` and the effort's fields: m rows of 4 floats (or (m, 4) arrays,
        converted once). The yaw's quaternion is computed in Python: a pass usually answers one
        or a few setpoints, where numpy's per-call overhead would cost more.
        """
        sec, nanosec, q, qd, x = (as_rows(v) for v in (sec, nanosec, q, qd, x))
        tau, inertial, coriolis, gravity = (as_rows(e) for e in effort)
        pose = [[a, b, c, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)] for a, b, c, yaw in x]
        return (
            self._writer('state', frame_id).pack_rows(sec, nanosec, [q, qd, tau]),
            self._writer('effort', frame_id).pack_rows(
                sec, nanosec, [tau, inertial, coriolis, gravity]
            ),
            self._writer('pose', pose_frame_id).pack_rows(sec, nanosec, [pose]),
        )

    def effort_command(self, tau):
        """``std_msgs/Float64MultiArray`` of the total torque in the controller's joint order."""
        msg = self._command
        msg.data = f64(tau[self._command_index])
        return msg


_STATE_FIELDS = ('position', 'velocity', 'effort')
_EFFORT_FIELDS = ('total', 'inertial', 'coriolis', 'gravity')
