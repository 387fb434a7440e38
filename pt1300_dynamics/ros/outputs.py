"""The node's publishers and what the server publishes through (control/server.Outputs).

:class:`NodeOutputs` creates every output topic of the node (names from the parameters) and the
playback timer, and turns the server's answers into messages: the feedforward trajectory as
bytes of :func:`~pt1300_dynamics.io.cdr.build_joint_trajectory` (a ``max_points`` answer is
8 MB; rclpy takes seconds to build one of 100 000 points), the state answers as bytes of
:class:`~pt1300_dynamics.io.cdr.MessageWriter` (one ``struct`` call each; 1.48 times less node
CPU per setpoint than three message objects), the rest as message objects.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from pt1300_dynamics.core.kinematics import forward_kinematics
from pt1300_dynamics.io.cdr import MessageWriter, build_joint_trajectory, with_stamp
from pt1300_dynamics.msg import EffortComponents
from pt1300_dynamics.ros import convert, process

__all__ = ['NodeOutputs', 'qos']

NS = 1_000_000_000


def qos(depth=10):
    """Reliable, keep-last ``depth``: every topic of the node."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


_STATE_FIELDS = ('position', 'velocity', 'effort')
_EFFORT_FIELDS = ('total', 'inertial', 'coriolis', 'gravity', 'rotor_inertia', 'friction')
_WRITERS_KEPT = 24  # answer layouts (kind, frame_id) kept


class NodeOutputs:
    """Publishers of ``node`` and the :class:`~pt1300_dynamics.control.server.Outputs` over them.

    Parameters
    ----------
    node : rclpy.node.Node
    p : dict
        The node's parameters (topic names, ``input_depth``, ``publish_rate``, ``frame_id``,
        ``effort_command_topic``, ``effort_command_joints``, ``joint_names``).
    robot : callable
        The robot in force (its FK gives the pose of a state answer).
    on_playback_tick : callable
        The playback timer's callback; the timer runs only while a trajectory plays.

    Attributes
    ----------
    publishers : dict
        ``state``, ``pose``, ``effort``, ``trajectory``, ``diagnostics`` and, with
        ``effort_command_topic`` set, ``effort_command``: the rclpy publishers.
    pose_frame_id : str
        The pose's frame (the ``frame_id`` parameter, applied from the next answer on).
    messages_out : callable
        Called with the number of messages published (the accounting), settable.
    """

    def __init__(self, node, p, robot, on_playback_tick, messages_out=lambda n: None):
        names = list(p['joint_names'])
        self._robot = robot
        self._node = node
        self.pose_frame_id = p['frame_id']
        self.messages_out = messages_out
        self._names = names
        self._writers = {}  # (kind, frame_id) -> MessageWriter of the state answers
        self._command = Float64MultiArray()
        self._command_index = [names.index(n) for n in p['effort_command_joints']]
        # The state answers as deep as the input: after a long block the node answers the
        # queued setpoints in a burst, and a reliable keep-last writer overwrites what a reader
        # has not acknowledged yet.
        deep = qos(p['input_depth'])
        make = node.create_publisher
        self._writer = process.trajectory_writer(node, p['trajectory_participant'])
        self.publishers = {
            'state': make(JointState, p['joint_states_topic'], deep),
            'pose': make(PoseStamped, p['pose_topic'], deep),
            'effort': make(EffortComponents, p['effort_components_topic'], deep),
            'trajectory': self._writer.create_publisher(
                JointTrajectory, p['trajectory_topic'], qos()
            ),
            'diagnostics': make(DiagnosticArray, p['diagnostics_topic'], qos()),
        }
        if p['effort_command_topic']:
            self.publishers['effort_command'] = make(
                Float64MultiArray, p['effort_command_topic'], deep
            )
        self._playback_timer = node.create_timer(1.0 / p['publish_rate'], on_playback_tick)
        self._playback_timer.cancel()

    # ------------------------------------------------------------------ control/server.Outputs
    def publish_states(self, answer):
        """State, effort split and pose of the server's answers."""
        pub = self.publishers
        sec = [s // NS for s in answer.stamps]
        nanosec = [s % NS for s in answer.stamps]
        x = forward_kinematics(self._robot(), answer.q).tolist()
        states, splits, poses = self.state_messages(sec, nanosec, answer, x)
        # The torque a controller waits for first; the pose (FK, geometry only) after it.
        for state, split, pose in zip(states, splits, poses):
            pub['state'].publish(state)
            pub['effort'].publish(split)
            pub['pose'].publish(pose)
        self.messages_out(3 * len(states))

    def state_messages(self, sec, nanosec, answer, x):
        """The state, effort split and pose messages of the answers: three lists of bytes.

        ``sensor_msgs/JointState`` (position, velocity, effort = the total torque),
        ``EffortComponents`` (the torque's parts) and ``geometry_msgs/PoseStamped`` of
        ``tool0`` (``x``: ``[x, y, z, yaw]`` rows; the orientation ``Rz(yaw) Ry(pi)``, as TF
        has it), serialized (:class:`~pt1300_dynamics.io.cdr.MessageWriter`): what
        ``publish`` sends as is, without building and converting a message object per answer.
        """
        torques = answer.torques
        tool0 = [
            [a, b, c, -math.sin(0.5 * yaw), math.cos(0.5 * yaw), 0.0, 0.0] for a, b, c, yaw in x
        ]
        return (
            self._answer_writer('state', answer.frame_id).pack_rows(
                sec, nanosec, [answer.q, answer.qd, torques.total]
            ),
            self._answer_writer('effort', answer.frame_id).pack_rows(sec, nanosec, list(torques)),
            self._answer_writer('pose', self.pose_frame_id).pack_rows(sec, nanosec, [tool0]),
        )

    def _answer_writer(self, kind, frame_id):
        """The writer of ``kind`` answers in ``frame_id``: their layout is fixed by the two."""
        key = (kind, frame_id)
        writer = self._writers.get(key)
        if writer is None:
            if len(self._writers) >= _WRITERS_KEPT:  # a stream of ever new frame_ids
                self._writers.clear()
            n = len(self._names)
            fields = {'state': _STATE_FIELDS, 'effort': _EFFORT_FIELDS}.get(kind)
            if fields is None:
                parts = [('fixed', 'pose', 7)]
            else:
                parts = [('strings', self._names)] + [('doubles', f, n) for f in fields]
            writer = self._writers[key] = MessageWriter(frame_id, parts)
        return writer

    def build_trajectory(self, names, answer):
        """The feedforward ``JointTrajectory`` bytes of a trajectory answer (any thread)."""
        p = answer.points
        if answer.tfs is not None:  # the input's points: their time_from_start bit for bit
            sec, nsec = answer.tfs
        else:
            sec, nsec = convert.split_seconds(p.t)
        stamp = answer.stamp_ns
        effort = np.empty((len(p.t), 0)) if answer.effort is None else answer.effort
        return build_joint_trajectory(
            stamp // NS, stamp % NS, answer.frame_id, names, sec, nsec, p.q, p.qd, p.qdd, effort
        )

    def publish_trajectory(self, message, stamp_ns):
        # from the worker thread: bytes are written without the GIL (process.publish_serialized)
        process.publish_serialized(
            self.publishers['trajectory'], with_stamp(message, stamp_ns // NS, stamp_ns % NS)
        )

    def effort_command(self, tau):
        """The total torque (4 floats) on the effort-command topic, if there is one."""
        command = self.publishers.get('effort_command')
        if command is not None:
            msg = self._command
            msg.data = convert.f64([tau[i] for i in self._command_index])
            command.publish(msg)
            self.messages_out(1)

    def playback_started(self):
        self._playback_timer.reset()

    def playback_stopped(self):
        self._playback_timer.cancel()

    def refused(self, line):
        self._node.get_logger().warning(line)

    def log(self, line):
        self._node.get_logger().info(line)

    def failed(self, text):
        self._node.get_logger().error(text)

    def now_ns(self):
        return self._node.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ the node's own
    def diagnostics(self, report, name, hardware_id):
        self.publishers['diagnostics'].publish(
            convert.diagnostics(report, name, hardware_id, self._node.get_clock().now().to_msg())
        )

    def wait_for_acks(self, timeout):
        """Until every reader acknowledged the state and effort-command answers; True if so."""
        ok = True
        for key in ('state', 'effort', 'effort_command'):
            pub = self.publishers.get(key)
            if pub is not None:
                ok = pub.wait_for_all_acked(Duration(seconds=timeout)) and ok
        return ok

    def close(self):
        """Destroy the trajectory's own participant (after the worker stopped publishing)."""
        self._writer.close()
