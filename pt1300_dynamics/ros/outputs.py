"""The node's publishers, and what the dispatcher publishes through (ros/dispatch.Outputs).

:class:`NodeOutputs` creates every output topic of the node (names from the parameters) and
the playback timer, and turns the dispatcher's answers into messages: the streaming ones as
bytes built from templates (:class:`~pt1300_dynamics.ros.convert.StateMessages`), the rest as
message objects (:mod:`~pt1300_dynamics.ros.convert`).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

import pt1300_dynamics as pt
from pt1300_dynamics.ros import convert, runtime

__all__ = ['NodeOutputs', 'qos']


def qos(depth=10):
    """Reliable, keep-last ``depth``: every topic of the node."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


class NodeOutputs:
    """Publishers of ``node`` and the :class:`~pt1300_dynamics.ros.dispatch.Outputs` over them.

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
        self._messages = convert.StateMessages(
            names, [names.index(n) for n in p['effort_command_joints']]
        )
        # The state answers as deep as the input: after a long block the node answers the
        # queued setpoints in a burst, and a reliable keep-last writer overwrites what a reader
        # has not acknowledged yet.
        deep = qos(p['input_depth'])
        make = node.create_publisher
        # The large answers from a participant of their own (runtime.WriterParticipant).
        self._writer = runtime.WriterParticipant(node) if p['trajectory_participant'] else None
        self.publishers = {
            'state': make(convert.JointState, p['joint_states_topic'], deep),
            'pose': make(convert.PoseStamped, p['pose_topic'], deep),
            'effort': make(convert.EffortComponents, p['effort_components_topic'], deep),
            'trajectory': (self._writer.create_publisher if self._writer else make)(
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

    # ------------------------------------------------------------------ ros/dispatch.Outputs
    def publish_states(self, sec, nanosec, frame_id, q, qd, effort):
        """State, effort split and pose of m answers (m stamps, m rows of 4), as bytes."""
        pub = self.publishers
        states, splits, poses = self._messages.answers(
            sec,
            nanosec,
            frame_id,
            self.pose_frame_id,
            q,
            qd,
            effort,
            pt.forward_kinematics(self._robot(), q),
        )
        # The torque a controller waits for first; the pose (FK, geometry only) after it.
        for state, split, pose in zip(states, splits, poses):
            pub['state'].publish(state)
            pub['effort'].publish(split)
            pub['pose'].publish(pose)
        self.messages_out(3 * len(states))

    def publish_trajectory(self, names, inp, answer):
        # from the worker thread: bytes are written without the GIL (runtime.publish_serialized)
        runtime.publish_serialized(
            self.publishers['trajectory'], convert.feedforward_trajectory(names, inp, answer)
        )

    def playback_started(self):
        self._playback_timer.reset()

    def refused(self, line):
        self._node.get_logger().warning(line)

    def failed(self, text):
        self._node.get_logger().error(text)

    def now_ns(self):
        return self._node.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ the node's own
    def effort_command(self, tau):
        """The total torque (4,) on the effort-command topic, if there is one."""
        command = self.publishers.get('effort_command')
        if command is not None:
            command.publish(self._messages.effort_command(tau))
            self.messages_out(1)

    def playback_stopped(self):
        self._playback_timer.cancel()

    def diagnostics(self, report, name, hardware_id):
        self.publishers['diagnostics'].publish(
            convert.diagnostics(report, name, hardware_id, self._node.get_clock().now().to_msg())
        )

    def close(self):
        """Destroy the trajectory's own participant (after the worker stopped publishing)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
