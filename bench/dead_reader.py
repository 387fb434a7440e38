"""What a SIGKILLed subscriber costs a publisher until DDS drops it: bare rclpy, no node.

    make bench-dead-reader   (or: python bench/dead_reader.py)

This process publishes a serialized ``sensor_msgs/JointState`` (the size of the node's answer)
at 1 kHz on a reliable keep-last 200 topic, as dynamics_node publishes its answers; a second
process subscribes, and is SIGKILLed. Per second this prints the median cost of one
``publish`` and the process's CPU, as ratios to the same numbers with the reader alive,
measured just before the kill in the same run (the anchor: these machines are shared).

Two readers, one after the other: one on Fast DDS's default participant lease (20 s) and one
started with the node's profile (``config/fastdds_node.xml``: 3 s, and why). What it shows with
Fast DDS 2.14 (rmw_fastrtps_cpp, Jazzy): from a few seconds after the kill until the dead
reader's lease ends, each publish to it costs 8-10x (perf: the
shared-memory transport reopens the dead process's port, unlink/open/mmap, on every send),
whatever the history depth; with a UDP-only participant the cost stays flat. Environment as
the other benchmarks: the ROS underlay, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` by default
and a domain of its own.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from domain_ids import pick_domain_id
from spin_client import cpu_seconds

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEPTH = 200  # the node's input_depth, and so the depth of its state outputs
RATE = 1000.0


def _qos():
    from pt1300_dynamics.ros.outputs import qos  # the QoS of every topic of the node

    return qos(DEPTH)


def run_reader(topic):
    """Child process: subscribes to ``topic`` until it is killed."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('dead_reader_subscriber')
    node.create_subscription(JointState, topic, lambda msg: None, _qos())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, Exception):
        pass


def publish_for(pub, data, seconds):
    """Publish ``data`` at :data:`RATE` for ``seconds``: (median publish s, CPU fraction)."""
    costs = []
    cpu0 = cpu_seconds()
    start = time.monotonic()
    next_send = start
    while time.monotonic() - start < seconds:
        t = time.perf_counter()
        pub.publish(data)
        costs.append(time.perf_counter() - t)
        next_send += 1.0 / RATE
        delay = next_send - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return statistics.median(costs), (cpu_seconds() - cpu0) / seconds


def one_reader(node, label, env, seconds):
    """Start a reader, publish with it alive, SIGKILL it, publish on: the rows of one reader."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    topic = f'dead_reader_{label}'
    pub = node.create_publisher(JointState, topic, _qos())
    names = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
    data = serialize_message(
        JointState(name=names, position=[0.1] * 4, velocity=[0.2] * 4, effort=[0.3] * 4)
    )
    reader = subprocess.Popen([sys.executable, __file__, '--reader', topic], env=env)
    try:
        end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.05)
        if pub.get_subscription_count() < 1:
            raise RuntimeError(f'{label}: the reader was not discovered')
        publish_for(pub, data, 1.0)  # warm-up
        alive = publish_for(pub, data, 2.0)
        reader.send_signal(signal.SIGKILL)
        reader.wait(5)
        rows = []
        for second in range(int(seconds)):
            cost, cpu = publish_for(pub, data, 1.0)
            rows.append((second, cost, cpu, pub.get_subscription_count()))
        gone_at = next((second + 1 for second, *_, matched in rows if matched == 0), None)
        return alive, rows, gone_at
    finally:
        if reader.poll() is None:
            reader.kill()
            reader.wait()
        node.destroy_publisher(pub)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument(
        '--seconds',
        type=float,
        default=24.0,
        help='publishing after each kill (default 24: past the 20 s default lease)',
    )
    ap.add_argument('--reader', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.reader:
        return run_reader(args.reader)
    from pt1300_dynamics.ros.process import use_fastdds_profile

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    import rclpy

    rclpy.init()
    node = rclpy.create_node('dead_reader_publisher')
    profiled = dict(os.environ)
    if use_fastdds_profile(profiled) is None:
        raise SystemExit(
            'Fast DDS is configured otherwise here: the profile case would not be the node profile'
        )
    try:
        for label, env in (('default_lease', dict(os.environ)), ('node_profile', profiled)):
            alive, rows, gone_at = one_reader(node, label, env, args.seconds)
            gone = f'after {gone_at} s' if gone_at else 'not within the run'
            print(
                f'\n### reader on the {label.replace("_", " ")}: publish median with it alive '
                f'{alive[0] * 1e6:.0f} us, process CPU {alive[1] * 100:.0f} %; unmatched '
                f'{gone}\n'
            )
            print('| s after the kill | publish median / alive | CPU / alive | still matched |')
            print('|---|---|---|---|')
            for second, cost, cpu, matched in rows:
                print(
                    f'| {second}-{second + 1} | {cost / alive[0]:.2f}x | '
                    f'{cpu / max(alive[1], 1e-9):.2f}x | {"yes" if matched else "no"} |'
                )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
