"""The node's publishers and what the server publishes through (control/server.Outputs).

:class:`NodeOutputs` creates every output topic of the node (names from the parameters) and the
playback timer, and turns the server's answers into messages: the state answers as bytes
packed by :class:`StateMessages` (a setpoint stream answers every setpoint with three
messages), the feedforward trajectory as bytes of :func:`~pt1300_dynamics.io.cdr.
build_joint_trajectory` (a ``max_points`` answer is 8 MB), the rest as message objects.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from trajectory_msgs.msg import JointTrajectory

from pt1300_dynamics.core.kinematics import forward_kinematics
from pt1300_dynamics.io.cdr import ENCAPSULATION, build_joint_trajectory, string_bytes, with_stamp
from pt1300_dynamics.msg import EffortComponents
from pt1300_dynamics.ros import convert, process

__all__ = ['NodeOutputs', 'StateMessages', 'MessageWriter', 'qos']

HEAD = len(ENCAPSULATION)  # payload offsets count from the end of the encapsulation header
U32 = struct.Struct('<I')
NS = 1_000_000_000


def qos(depth=10):
    """Reliable, keep-last ``depth``: every topic of the node."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


class MessageWriter:
    """Serialized bytes of a message whose layout is fixed once its strings are: many at once.

    The message is a ``std_msgs/Header`` followed by ``parts``, each ``('strings', names)``
    (a ``string[]``), ``('doubles', name, n)`` (a ``float64[]`` of ``n`` values) or
    ``('fixed', name, n)`` (``n`` float64 fields in a row, e.g. a Pose). The template (frame_id,
    strings, counts) is built once with one ``struct`` format for the whole message;
    :meth:`pack_rows` packs each message with one call and returns one ``bytes`` per message,
    what ``publisher.publish`` sends as is.
    """

    def __init__(self, frame_id, parts):
        buf = bytearray(ENCAPSULATION) + bytes(8) + string_bytes(frame_id)

        def align(n):
            buf.extend(bytes(-(len(buf) - HEAD) % n))

        offsets = {}
        for part in parts:
            if part[0] == 'strings':
                align(4)
                buf += U32.pack(len(part[1]))
                for text in part[1]:
                    align(4)
                    buf += string_bytes(text)
            elif part[0] == 'doubles':
                _, name, n = part
                align(4)
                buf += U32.pack(n)
                if n:
                    align(8)
                offsets[name] = (len(buf), n)
                buf += bytes(8 * n)
            elif part[0] == 'fixed':
                _, name, n = part
                align(8)
                offsets[name] = (len(buf), n)
                buf += bytes(8 * n)
            else:
                raise ValueError(f'unknown message part {part[0]!r}')
        self.frame_id = frame_id
        self.size = len(buf)
        # One struct for the whole message: the template's bytes between the stamp and the
        # values as 's' items, so a message is one pack(chunk, sec, nanosec, chunk, values...).
        cuts = sorted((o, n, name) for name, (o, n) in offsets.items() if n)
        fmt, self._chunks, self._names = ['<4siI'], [bytes(buf[:HEAD])], []
        pos = HEAD + 8
        for offset, n, name in cuts:
            fmt.append(f'{offset - pos}s{n}d')
            self._chunks.append(bytes(buf[pos:offset]))
            self._names.append(name)
            pos = offset + 8 * n
        fmt.append(f'{len(buf) - pos}s')
        self._tail = bytes(buf[pos:])
        self._pack = struct.Struct(''.join(fmt)).pack

    @property
    def names(self):
        """The value parts in the order :meth:`pack_rows` takes their columns."""
        return tuple(self._names)

    def pack_rows(self, sec, nanosec, columns):
        """One message per row, as a list of bytes.

        ``sec``, ``nanosec``: the m stamps, lists of ints; ``columns``: per part of
        :attr:`names`, its m rows (lists of n floats).
        """
        head, chunks, tail, pack = self._chunks[0], self._chunks[1:], self._tail, self._pack
        out = []
        for i in range(len(sec)):
            args = [head, sec[i], nanosec[i]]
            for chunk, column in zip(chunks, columns):
                args.append(chunk)
                args += column[i]
            args.append(tail)
            out.append(pack(*args))
        return out


_STATE_FIELDS = ('position', 'velocity', 'effort')
_EFFORT_FIELDS = ('total', 'inertial', 'coriolis', 'gravity', 'rotor_inertia', 'friction')


class StateMessages:
    """The state answers as serialized bytes, many at once (:class:`MessageWriter`).

    The layouts depend on the frame_id and the joint names only, so one writer per frame_id
    and kind (the last few) packs each message with one ``struct`` call.
    """

    KEEP = 8  # writers kept per kind (frame_ids seen lately)

    def __init__(self, names):
        self._names = list(names)
        self._writers = {}

    def _writer(self, kind, frame_id):
        key = (kind, frame_id)
        w = self._writers.get(key)
        if w is None:
            if len(self._writers) >= 3 * self.KEEP:
                self._writers.clear()
            n = len(self._names)
            parts = {
                'state': [('strings', self._names)] + [('doubles', f, n) for f in _STATE_FIELDS],
                'effort': [('strings', self._names)] + [('doubles', f, n) for f in _EFFORT_FIELDS],
                'pose': [('fixed', 'pose', 7)],
            }[kind]
            w = self._writers[key] = MessageWriter(frame_id, parts)
        return w

    def answers(self, sec, nanosec, frame_id, pose_frame_id, q, qd, torques, x):
        """The state, effort split and pose messages of m answers: three lists of bytes.

        ``sensor_msgs/JointState`` (position, velocity, effort = the total torque),
        ``EffortComponents`` (a :class:`~pt1300_dynamics.core.drive.JointTorques`) and
        ``geometry_msgs/PoseStamped`` of ``tool0`` in ``pose_frame_id`` (``x``: ``[x, y, z,
        yaw]``; the orientation ``Rz(yaw) Ry(pi)``, as TF has it). ``sec``, ``nanosec``: m ints
        each; the rest m rows of 4 floats.
        """
        tool0 = [
            [a, b, c, -math.sin(0.5 * yaw), math.cos(0.5 * yaw), 0.0, 0.0] for a, b, c, yaw in x
        ]
        return (
            self._writer('state', frame_id).pack_rows(sec, nanosec, [q, qd, torques.total]),
            self._writer('effort', frame_id).pack_rows(sec, nanosec, list(torques)),
            self._writer('pose', pose_frame_id).pack_rows(sec, nanosec, [tool0]),
        )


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
        self._messages = StateMessages(names) if process.active('state_bytes') else None
        self._names = names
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
        """State, effort split and pose of the server's answers, as bytes."""
        pub = self.publishers
        sec = [s // NS for s in answer.stamps]
        nanosec = [s % NS for s in answer.stamps]
        x = forward_kinematics(self._robot(), answer.q).tolist()
        if self._messages is None:
            states, splits, poses = self._objects(sec, nanosec, answer, x)
        else:
            states, splits, poses = self._messages.answers(
                sec,
                nanosec,
                answer.frame_id,
                self.pose_frame_id,
                answer.q,
                answer.qd,
                answer.torques,
                x,
            )
        # The torque a controller waits for first; the pose (FK, geometry only) after it.
        for state, split, pose in zip(states, splits, poses):
            pub['state'].publish(state)
            pub['effort'].publish(split)
            pub['pose'].publish(pose)
        self.messages_out(3 * len(states))

    def _objects(self, sec, nanosec, answer, x):
        """The state answers as rclpy message objects (state_bytes off, to measure it)."""
        states, splits, poses = [], [], []
        for i, (a, b, c, yaw) in enumerate(x):
            head = Header(frame_id=answer.frame_id)
            head.stamp.sec, head.stamp.nanosec = sec[i], nanosec[i]
            states.append(
                JointState(
                    header=head,
                    name=self._names,
                    position=answer.q[i],
                    velocity=answer.qd[i],
                    effort=answer.torques.total[i],
                )
            )
            parts = {f: part[i] for f, part in zip(_EFFORT_FIELDS, answer.torques)}
            splits.append(EffortComponents(header=head, name=self._names, **parts))
            pose = PoseStamped(header=Header(stamp=head.stamp, frame_id=self.pose_frame_id))
            p, o = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z = a, b, c
            o.x, o.y = -math.sin(0.5 * yaw), math.cos(0.5 * yaw)
            o.z = o.w = 0.0
            poses.append(pose)
        return states, splits, poses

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
