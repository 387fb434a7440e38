"""``make demo-ros``: the paper's move sent to dynamics_node over ROS, torques from the reply.

Starts the node as its own process, publishes the straight line [1.8, 0, 0.8] -> [1.8, 0, 1.5] m
in 1.0 s (modified trapezoid, 300 kg) as a MultiDOFJointTrajectory of the TCP with twists and
accelerations, and records what comes back: the feedforward trajectory and the 500 Hz playback
of EffortComponents. Saves ``out/demo_ros_torques.png`` (Fig-7 style, from the playback) and
``out/demo_ros_feedforward.csv`` (the feedforward trajectory). Runs from the source tree, in a
domain id of the range reserved for tests and benchmarks (bench/domain_ids.py), never the
caller's ``ROS_DOMAIN_ID``: on a cell PC that is the live cell's.
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.core.kinematics import tool0_quaternion
from pt1300_dynamics.design import analysis

REPO = Path(__file__).resolve().parents[2]

START, GOAL, DURATION, PAYLOAD, DT = [1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0, 300.0, 0.002


def _cartesian_move(stamp):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    t = pt.sample_times(DURATION, DT)
    law = pt.modified_trapezoid(t / DURATION)
    delta = np.append(np.subtract(GOAL, START), 0.0)
    x = np.append(START, 0.0) + law.s[:, None] * delta
    xd, xdd = (law.v / DURATION)[:, None] * delta, (law.a / DURATION**2)[:, None] * delta
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = ['tcp']
    for i, ti in enumerate(t):
        p = MultiDOFJointTrajectoryPoint()
        tf, v, a = Transform(), Twist(), Twist()
        tf.translation.x, tf.translation.y, tf.translation.z = x[i, :3]
        r = tf.rotation  # tool0 as TF has it: z down
        r.x, r.y, r.z, r.w = (float(v) for v in tool0_quaternion(x[i, 3]))
        v.linear.x, v.linear.y, v.linear.z, v.angular.z = xd[i]
        a.linear.x, a.linear.y, a.linear.z, a.angular.z = xdd[i]
        p.transforms, p.velocities, p.accelerations = [tf], [v], [a]
        ns = int(round(ti * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(ns, 1_000_000_000)
        msg.points.append(p)
    return msg


def _domain_id():
    """A domain id of the reserved range (bench/domain_ids.py), free on this host."""
    bench = REPO / 'bench'
    if not (bench / 'domain_ids.py').is_file():
        raise SystemExit('demo-ros runs from the source tree (bench/domain_ids.py not found)')
    if str(bench) not in sys.path:
        sys.path.insert(0, str(bench))
    from domain_ids import pick_domain_id

    return pick_domain_id()


def main(argv=None):
    ap = argparse.ArgumentParser(description='the paper move over ROS')
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--out', default='out')
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['ROS_DOMAIN_ID'] = str(_domain_id())
    import rclpy
    import rclpy.duration
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

    from pt1300_dynamics.msg import EffortComponents

    node_proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'pt1300_dynamics.ros.node',
            '--ros-args',
            '--params-file',
            args.params_file,
            '-p',
            f'payload_mass:={PAYLOAD}',
        ]
    )
    rclpy.init()
    node = rclpy.create_node('pt1300_demo_client')
    got = {'traj': [], 'effort': [], 'state': []}
    node.create_subscription(JointTrajectory, 'feedforward/trajectory', got['traj'].append, 10)
    node.create_subscription(
        EffortComponents, 'feedforward/effort_components', got['effort'].append, 100
    )
    node.create_subscription(JointState, 'feedforward/joint_states', got['state'].append, 100)
    pub = node.create_publisher(MultiDOFJointTrajectory, 'cartesian_trajectory', 10)

    def spin(seconds, until=lambda: False):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            rclpy.spin_once(node, timeout_sec=0.01)

    try:
        spin(
            20.0,
            lambda: (
                pub.get_subscription_count() > 0
                and all(s.get_publisher_count() > 0 for s in node.subscriptions)
            ),
        )
        start = node.get_clock().now() + rclpy.duration.Duration(seconds=0.5)
        pub.publish(_cartesian_move(start.to_msg()))
        spin(DURATION + 2.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        node_proc.wait(10)
    if not got['traj']:
        print('demo-ros: no feedforward trajectory came back', file=sys.stderr)
        return 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ff = got['traj'][-1]
    with open(out / 'demo_ros_feedforward.csv', 'w', newline='') as fh:
        w = csv.writer(fh)
        names = list(ff.joint_names)
        w.writerow(['t'] + [f'{k}_{n}' for k in ('q', 'qd', 'qdd', 'tau') for n in names])
        for p in ff.points:
            w.writerow(
                [
                    p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                    *p.positions,
                    *p.velocities,
                    *p.accelerations,
                    *p.effort,
                ]
            )

    # The playback stream, matched by stamp: JointState (q, qd) + EffortComponents (eq 7 split).
    t0 = start.nanoseconds
    states = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for m in got['state']}
    rows = sorted(
        (k, m)
        for m in got['effort']
        if (k := m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) in states
    )
    t = np.array([(k - t0) * 1e-9 for k, _ in rows])
    q = np.array([states[k].position for k, _ in rows])
    qd = np.array([states[k].velocity for k, _ in rows])
    eff = pt.Effort(
        *(
            np.array([getattr(m, part) for _, m in rows])
            for part in pt.Effort._fields  # total: with the drive train, as the node publishes
        )
    )
    robot = pt.load_robot()
    traj = pt.Trajectory(t, q, qd, np.full_like(q, np.nan), pt.forward_kinematics(robot, q))
    move = analysis.Move(traj, eff, analysis.summarize_move(t, qd, eff.total), PAYLOAD)
    analysis.plot_move(
        out / 'demo_ros_torques.png',
        move,
        title=f'PT1300 over ROS: {len(t)} playback samples, payload {PAYLOAD:g} kg',
    )
    s = move.summary
    print(
        f'demo-ros: {len(ff.points)}-point feedforward trajectory, {len(t)} playback samples; '
        f'peak |tau2| {s.peak_torque[1]:.0f} N m at {s.peak_time[1]:.3f} s, peak |tau3| '
        f'{s.peak_torque[2]:.0f} N m at {s.peak_time[2]:.3f} s'
    )
    print(f'demo-ros: wrote {out / "demo_ros_torques.png"} and {out / "demo_ros_feedforward.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
