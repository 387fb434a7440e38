"""The echo: dynamics_node's answers, published by a bare rclpy node that computes nothing.

    python bench/echo_node.py [--executor events] [--depth 200] [--answers JSON]

The benches measure dynamics_node against this node in the same run, so that what the machine
and rclpy cost is in both and the difference is the node's work. Its topics, message types and
QoS are the node's (reliable; ``joint_trajectory`` and the three state answers keep-last
``--depth``, the trajectory answer keep-last 10), and so is its executor, driven as the node
drives it (``spin_once`` in a loop); it has none of the node's process tuning (no GC freeze, no
switch interval, no backlog taken in one pass, no writes without the GIL, no second DDS
participant): a node written as the rclpy demos write one.

- A one-point JointTrajectory (a setpoint) is answered with the three messages the node
  publishes per setpoint, as rclpy message objects, each array as long as the node's: a
  ``sensor_msgs/JointState`` (the setpoint's header, joint names, positions, velocities and a
  zero effort) on ``feedforward/joint_states``, a ``pt1300_dynamics/msg/EffortComponents`` (six
  zero arrays) on ``feedforward/effort_components`` and a ``geometry_msgs/PoseStamped`` (zero
  pose, ``--frame-id``) on ``feedforward/pose``.
- A multi-point JointTrajectory is answered on ``feedforward/trajectory`` with a
  JointTrajectory of the size of the node's answer to it (``--answers``: input point count ->
  answer point count and the four field widths, as measured from the node in the same run;
  otherwise as many points as the input with every field), zeros with the input's stamp,
  frame_id and joint names, built when it starts (it computes nothing on arrival) and
  published from the executor thread.

The subscription reads the bytes (``raw=True``) and a setpoint is deserialized with rclpy's
``deserialize_message``, what a typed subscription runs: a typed subscription would also turn
a 50 000-point trajectory into 50 000 Python objects (seconds) before the echo could see that
it is not a setpoint, and the figure compared is the write of the answer, not that.
"""

from __future__ import annotations

import argparse
import array
import json
import struct
import sys

import numpy as np

QOS_DEPTH = 10
FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
_U32 = struct.Struct('<I')


def _qos(depth):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def point_count(data):
    """The number of points of a serialized JointTrajectory (its header and names skipped)."""
    pos = 4 + 8  # encapsulation, stamp
    pos += 4 + _U32.unpack_from(data, pos)[0]  # frame_id
    pos += -(pos - 4) % 4
    (names,) = _U32.unpack_from(data, pos)
    pos += 4
    for _ in range(names):
        pos += -(pos - 4) % 4
        pos += 4 + _U32.unpack_from(data, pos)[0]
    pos += -(pos - 4) % 4
    return _U32.unpack_from(data, pos)[0]


def answer_template(points, widths, names):
    """A zero JointTrajectory answer of ``points`` points and field ``widths``, as bytes."""
    from pt1300_dynamics.io import cdr

    zero = np.zeros(points, np.int64)
    fields = [np.zeros((points, w)) for w in widths]
    return cdr.build_joint_trajectory(0, 0, '', names, zero, zero, *fields)


def parse_answers(text):
    """``--answers`` JSON ``{"<input points>": [<answer points>, [4 widths]]}`` -> dict."""
    return {int(k): (int(v[0]), tuple(int(w) for w in v[1])) for k, v in json.loads(text).items()}


def run(executor_name='events', depth=200, answers=None, frame_id='base_link', names=None):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from pt1300_dynamics.msg import EffortComponents
    from rclpy.executors import ExternalShutdownException
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.io import cdr
    from pt1300_dynamics.ros import process

    names = list(names or ['joint_1', 'joint_2', 'joint_3', 'joint_4'])
    rclpy.init()
    node = rclpy.create_node('echo_node')
    deep = _qos(depth)
    pub_state = node.create_publisher(JointState, 'feedforward/joint_states', deep)
    pub_effort = node.create_publisher(EffortComponents, 'feedforward/effort_components', deep)
    pub_pose = node.create_publisher(PoseStamped, 'feedforward/pose', deep)
    pub_traj = node.create_publisher(JointTrajectory, 'feedforward/trajectory', _qos(QOS_DEPTH))
    templates = {n: answer_template(m, w, names) for n, (m, w) in (answers or {}).items()}

    def on_message(data):
        n = point_count(data)
        if n != 1:
            answer = templates.get(n)
            if answer is None:
                answer = templates[n] = answer_template(n, (len(names),) * 4, names)
            sec, nanosec = struct.unpack_from('<iI', data, 4)
            pub_traj.publish(cdr.with_stamp(answer, sec, nanosec))
            return
        msg = deserialize_message(data, JointTrajectory)
        point, k = msg.points[0], len(msg.joint_names)
        zero = array.array('d', bytes(8 * k))
        pub_state.publish(
            JointState(
                header=msg.header,
                name=msg.joint_names,
                position=point.positions,
                velocity=point.velocities if len(point.velocities) == k else zero,
                effort=zero,
            )
        )
        pub_effort.publish(
            EffortComponents(
                header=msg.header,
                name=msg.joint_names,
                total=zero,
                inertial=zero,
                coriolis=zero,
                gravity=zero,
                rotor_inertia=zero,
                friction=zero,
            )
        )
        pub_pose.publish(PoseStamped(header=Header(stamp=msg.header.stamp, frame_id=frame_id)))

    node.create_subscription(JointTrajectory, 'joint_trajectory', on_message, deep, raw=True)
    try:
        process.spin(node, executor_name)  # the node's own loop
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def command(executor='events', depth=200, answers=None):
    """The command line that starts the echo (for ``subprocess.Popen``)."""
    from pathlib import Path

    cmd = [sys.executable, str(Path(__file__).resolve()), '--executor', executor]
    cmd += ['--depth', str(depth)]
    if answers:
        cmd += ['--answers', json.dumps({str(n): [m, list(w)] for n, (m, w) in answers.items()})]
    return cmd


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--executor', default='events', choices=('events', 'single_threaded'))
    ap.add_argument('--depth', type=int, default=200, help='keep-last of the input and answers')
    ap.add_argument('--answers', default='{}', help='trajectory answer sizes (JSON, see above)')
    ap.add_argument('--frame-id', default='base_link')
    args = ap.parse_args()
    return run(args.executor, args.depth, parse_answers(args.answers), args.frame_id)


if __name__ == '__main__':
    sys.exit(main())
