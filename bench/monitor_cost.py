"""What the node's monitoring costs per /joint_states message: measured three ways.

1. The ROS-free :class:`~pt1300_dynamics.control.monitor.Monitor` (observer, payload segment,
   bands, drop check) per message, best of 5 passes over a 1 kHz stream along the standard
   cycle (the model's own torques with 2 % noise);
2. the node's callback in process (``DynamicsNode.on_measured_state`` with a JointState
   object, its publications at ``monitor_rate`` included), ``time.thread_time`` per message,
   monitor on against monitor off (the partial-goal bookkeeping the node does anyway);
3. the node as its own process (as ``make run`` starts it) fed 1 kHz ``/joint_states`` from
   another process for ``--seconds``: the node's CPU time (/proc/<pid>/stat) per message with
   ``monitor`` true and false, ``--rounds`` pairs of runs alternating, each a new process; the
   median of the pairs' differences is what monitoring adds, deserialization and the
   executor's dispatch included (a process's baseline moves by up to 0.1 ms from one start to
   the next, so one pair does not decide it).

Goal: <= 0.1 ms of CPU per message. Run: ``make bench-monitor-cost`` (ROS underlay and the
built workspace), or ``.venv/bin/python bench/monitor_cost.py``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from domain_ids import pick_domain_id
from spin_client import cpu_seconds, stop_process

import pt1300_dynamics as pt
from pt1300_dynamics.control.monitor import Monitor, MonitorSettings, default_bands
from pt1300_dynamics.core.drive import drive_torques

REPO = Path(__file__).resolve().parents[1]
ROBOT = pt.load_robot()


def stream(seconds=None):
    """``(t, q, qd, tau)`` rows at 1 kHz along the standard cycle, the torque with 2 % noise.

    The model's own torques with the node's default payload (300 kg) on every leg, as a drive
    sampled at 1 kHz reports them with the node's default ``monitor_effort_timing`` (ending):
    each the mean over the millisecond that ends at its stamp (the torque at the interval's
    middle), so the residual stays inside the bands as on a good run (the drop check runs
    only when a band is left); the cycle repeated, stamps going on, for ``seconds``.
    """
    from pt1300_dynamics.design.engineering import cycle_time

    rows, t0 = [], 0.0
    rng = np.random.default_rng(0)
    legs = []
    for a, b, _, duration in cycle_time(ROBOT, 300.0, drive=True).segments:
        t = np.arange(0.0, duration, 1e-3)
        a, b = np.append(a, 0.0), np.append(b, 0.0)
        leg = pt.linear_move_at(ROBOT, a, b, duration, t)
        mid = pt.linear_move_at(ROBOT, a, b, duration, np.maximum(t - 0.5e-3, 0.0))
        tau = drive_torques(ROBOT, mid.q, mid.qd, mid.qdd, 300.0).total
        legs.append((t, leg, tau, duration))
    while True:
        for t, leg, tau, duration in legs:
            noisy = tau + 0.02 * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)
            rows += [
                (t0 + x, q.tolist(), qd.tolist(), f.tolist())
                for x, q, qd, f in zip(t, leg.q, leg.qd, noisy)
            ]
            t0 += duration
        if seconds is None or t0 >= seconds:
            return rows if seconds is None else rows[: int(seconds * 1000)]


def ros_free(rows):
    best = np.inf
    monitor = Monitor(ROBOT.with_payload(mass=300.0), MonitorSettings(*default_bands(ROBOT)))
    for _ in range(5):
        monitor.reset()
        start = time.thread_time()
        for t, q, qd, tau in rows:
            monitor.update(t, q, qd, tau)
        best = min(best, (time.thread_time() - start) / len(rows))
    return best


def joint_states(rows, names):
    from sensor_msgs.msg import JointState

    out = []
    for t, q, qd, tau in rows:
        msg = JointState()
        ns = int(round((1000.0 + t) * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
        msg.name = list(names)
        msg.position, msg.velocity, msg.effort = q, qd, tau
        out.append(msg)
    return out


def in_process(rows):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from pt1300_dynamics.ros.node import DynamicsNode

    msgs = joint_states(rows, ROBOT.joint_names)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=pick_domain_id())
    out = {}
    try:
        for on in (True, False):
            node = DynamicsNode(context=ctx, parameter_overrides=[Parameter('monitor', value=on)])
            best = np.inf
            for _ in range(3):
                node.monitor.monitor.reset()
                start = time.thread_time()
                for m in msgs:
                    node.on_measured_state(m)
                best = min(best, (time.thread_time() - start) / len(msgs))
            out[on] = best
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return out


def publisher(seconds, domain):
    """Child process: /joint_states at 1 kHz, pre-serialized, for ``seconds``."""
    import rclpy
    from rclpy.serialization import serialize_message

    rows = stream(seconds + 1.0)
    msgs = [serialize_message(m) for m in joint_states(rows, ROBOT.joint_names)]
    rclpy.init(domain_id=domain)
    node = rclpy.create_node('pt1300_joint_states_source')
    pub = node.create_publisher(
        __import__('sensor_msgs.msg', fromlist=['JointState']).JointState, '/joint_states', 10
    )
    time.sleep(2.0)  # discovery
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < seconds and k < len(msgs):
        pub.publish(msgs[k])
        k += 1
        due = start + k * 1e-3
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    print(k, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def node_process(seconds, monitor):
    domain = pick_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    node = subprocess.Popen(
        [sys.executable, '-m', 'pt1300_dynamics.ros.node', '--ros-args', '-p',
         f'monitor:={str(monitor).lower()}', '--log-level', 'warn'],
        env=env,
    )  # fmt: skip
    try:
        time.sleep(6.0)  # start-up and warm-up
        src = subprocess.Popen(
            [sys.executable, __file__, '--publisher', str(seconds), str(domain)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(2.0)  # its discovery
        cpu0 = cpu_seconds(node.pid)
        out, _ = src.communicate(timeout=seconds + 60)
        cpu1 = cpu_seconds(node.pid)
        sent = int(out.strip().splitlines()[-1])
    finally:
        stop_process(node)
    return (cpu1 - cpu0) / sent, sent


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=15.0)
    ap.add_argument('--rounds', type=int, default=5, help='on/off pairs of node processes')
    ap.add_argument('--publisher', nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publisher:
        publisher(float(args.publisher[0]), int(args.publisher[1]))
        return
    rows = stream()
    print(f'{len(rows)} messages along the standard cycle, 1 kHz')
    cost = ros_free(rows)
    print(f'1. Monitor.update (ROS-free): {1e6 * cost:.1f} us of CPU per message (best of 5)')
    try:
        inproc = in_process(rows)
    except ImportError as exc:
        print(f'2., 3.: no ROS here ({exc})')
        return
    print(
        f'2. on_measured_state in process: {1e6 * inproc[True]:.1f} us with monitor, '
        f'{1e6 * inproc[False]:.1f} us without: monitoring adds '
        f'{1e6 * (inproc[True] - inproc[False]):.1f} us (thread CPU, best of 3)'
    )
    runs = {True: [], False: []}
    for _ in range(args.rounds):
        for monitor in (True, False):
            runs[monitor].append(node_process(args.seconds, monitor)[0])
    on, off = np.median(runs[True]), np.median(runs[False])
    adds = np.median(np.subtract(runs[True], runs[False]))
    print(
        f'3. node process, /joint_states at 1 kHz for {args.seconds:g} s, {args.rounds} '
        f'alternating pairs: {1e6 * on:.1f} us of node CPU per message with monitor, '
        f'{1e6 * off:.1f} us without (medians; runs '
        f'{", ".join(f"{1e6 * x:.0f}" for x in runs[True])} and '
        f'{", ".join(f"{1e6 * x:.0f}" for x in runs[False])}): monitoring adds '
        f'{1e6 * adds:.1f} us, the median of the pairs (goal <= 100 us)'
    )


if __name__ == '__main__':
    main()
