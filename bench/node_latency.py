"""dynamics_node latency against a bare rclpy echo node, one run, per executor.

    make bench-node        (or: . build/ws/install/setup.sh; python bench/node_latency.py)

Process layout, the same for both: this process publishes one-point JointTrajectory setpoints on
``joint_trajectory`` at --rate and listens on ``feedforward/joint_states``; the node under test
(dynamics_node, or the echo node that copies the header and positions into a JointState) runs in
its own process. Same message types, QoS (reliable; keep-last 10, the ``joint_trajectory``
subscription ``INPUT_DEPTH`` of the executor), domain and client; the client sends the setpoints
as pre-serialized bytes (spin_client.RawSetpoints) and leaves the answers in its reader, taking
them raw every 50 ms (spin_client.ArrivalRecorder), so that it loads the machine less than what
it measures. The node reads ``joint_trajectory`` as raw CDR (ros/cdr.py) and answers whatever
waits in one pass; the echo, the bare rclpy anchor, as messages. The round trip is (arrival
time - header.stamp), the stamp being the send time and the arrival Fast DDS's reception
timestamp in the client's reader (not the client's Python dispatch); ``added`` is the
node's median/p99 minus the echo's, measured in this run (ratios, not absolute goals, are what
carries between machines).

Then the time from receiving a 2000-point trajectory to publishing its feedforward: the node's
own diagnostics (callback entry -> publish returned), and the round trip against the echo of
the same message.

Garbage collection: the node freezes its start-up heap (``gc_freeze``, default true); the echo
and this client do the same, so the anchor differs from the node by the node's work only. The
extra ``node (events, no gc_freeze)`` row measures the node with the collector as Python leaves
it; the node's diagnostics give its GC pause maxima per generation.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import subprocess
import sys
import time

import numpy as np
from domain_ids import pick_domain_id
from spin_client import (
    ArrivalRecorder,
    RawSetpoints,
    SpinOnceClient,
    cpu_ticks,
    stamp_key,
    steal_pct,
    stop_process,
)

QOS_DEPTH = 10
# joint_trajectory depth of the node and the echo, per executor (the node's input_depth): the
# events executor drains a 200-deep backlog at ~3.5 kHz net; single_threaded answers barely
# 1 kHz here, so a backlog would never drain and a shallow queue is the right choice for it.
INPUT_DEPTH = {'events': 200, 'single_threaded': 10}


def _qos(depth=QOS_DEPTH):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def _make_executor(name, context):
    if name == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


# ------------------------------------------------------------------------------ echo node
def run_echo(executor_name):
    """The anchor: JointTrajectory in -> JointState (header + positions) / JointTrajectory out."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init()
    node = rclpy.create_node('echo_node')
    pub_state = node.create_publisher(JointState, 'feedforward/joint_states', _qos())
    pub_traj = node.create_publisher(JointTrajectory, 'feedforward/trajectory', _qos())

    def on_msg(msg):
        if len(msg.points) == 1:
            out = JointState()
            out.header = msg.header
            out.name = msg.joint_names
            out.position = msg.points[0].positions
            pub_state.publish(out)
        else:
            pub_traj.publish(msg)

    node.create_subscription(
        JointTrajectory, 'joint_trajectory', on_msg, _qos(INPUT_DEPTH[executor_name])
    )
    executor = _make_executor(executor_name, node.context)
    executor.add_node(node)
    gc.collect()
    gc.freeze()  # the same heap policy as dynamics_node
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# ------------------------------------------------------------------------------ client
class Bench(SpinOnceClient):
    def __init__(self, client_executor):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        rclpy.init()
        self.node = rclpy.create_node('bench_client')
        self.pub = self.node.create_publisher(JointTrajectory, 'joint_trajectory', _qos())
        self.received = {}
        self.traj_received = {}
        self.diag = []
        # Timed by their arrival in this process's reader, taken in batches (raw, as the
        # setpoints it sends): this process measures, it should not be the load.
        self.recorder = ArrivalRecorder(
            self.node.context,
            JointState,
            'feedforward/joint_states',
            _qos(ArrivalRecorder.DEPTH),
            'bench_answers',
        )
        self._setpoints = RawSetpoints(['joint_1', 'joint_2', 'joint_3', 'joint_4'])
        self.node.create_subscription(
            JointTrajectory, 'feedforward/trajectory', self._on_traj, _qos()
        )
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self.diag.append, _qos())
        self.executor = _make_executor(client_executor, self.node.context)
        self.executor.add_node(self.node)

    @staticmethod
    def _key(stamp):
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def answer_subscriptions(self):
        return [self.recorder.subscription, *list(self.node.subscriptions)[:1]]

    def _on_state(self, received_ns, data):
        self.received.setdefault(stamp_key(data), received_ns)

    def _on_traj(self, msg):
        self.traj_received.setdefault(self._key(msg.header.stamp), time.time_ns())

    def stream(self, q, rate, seconds, warmup=1.0):
        """Publish setpoints at ``rate`` for warmup + seconds; return latencies (s) and drops."""
        self.recorder.take(self._on_state)
        self.received.clear()
        period = 1.0 / rate
        sent = []
        t0 = time.monotonic()
        next_send = t0
        end = t0 + warmup + seconds
        late = 0
        while True:
            now = time.monotonic()
            if now >= end:
                break
            self.recorder.take_due(now, self._on_state)
            if now >= next_send:
                stamp = time.time_ns()
                self.pub.publish(self._setpoints.message(stamp, q, (0.1,) * 4, (0.5,) * 4))
                if now - t0 >= warmup:
                    sent.append(stamp)
                next_send += period
                if now - next_send > 10 * period:  # the client itself fell behind
                    late += 1
                    next_send = now + period
            self.executor.spin_once(timeout_sec=max(0.0, next_send - time.monotonic()))
        self.spin_for(0.5)
        self.recorder.take(self._on_state)
        lat = np.array([(self.received[s] - s) * 1e-9 for s in sent if s in self.received])
        return lat, len(sent) - len(lat), late

    def trajectories(self, q, n_points, reps, with_rates=True):
        """Send ``reps`` trajectories of ``n_points``; return round trips (s)."""
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        out = []
        t = np.arange(n_points) * 1e-3
        s = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
        rows = (q + s[:, None] * np.array([0.2, 0.1, 0.05, 0.3])).tolist()
        ahead = time.time_ns() + 1_000_000_000 * 1000  # a start the bench never reaches
        for k in range(reps):
            msg = JointTrajectory()
            stamp = ahead + 1000 * k  # unique: the answer keeps it
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.joint_names = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
            pts = []
            for i, row in enumerate(rows):
                p = JointTrajectoryPoint(positions=row)
                if with_rates:  # at rest at the end, as a JTC requires
                    last = i == len(rows) - 1
                    p.velocities = [0.0 if last else 0.1] * 4
                    p.accelerations = [0.5] * 4
                p.time_from_start.sec, p.time_from_start.nanosec = 0, i * 1_000_000
                pts.append(p)
            msg.points = pts
            self.traj_received.pop(stamp, None)
            sent = time.time_ns()
            self.pub.publish(msg)
            end = time.monotonic() + 5.0
            while stamp not in self.traj_received and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.005)
            if stamp in self.traj_received:
                out.append((self.traj_received[stamp] - sent) * 1e-9)
            self.spin_for(0.1)
        return np.array(out)

    def diagnostics(self):
        """The node's latest diagnostics values (key -> str); empty if none arrived."""
        self.diag.clear()
        self.spin_for(1.3)
        return {kv.key: kv.value for kv in self.diag[-1].status[0].values} if self.diag else {}

    def compute_ms(self):
        """Latest (median, max) compute time from the node's diagnostics, ms."""
        values = self.diagnostics()
        if not values:
            return float('nan'), float('nan')
        return float(values['compute_ms_median']), float(values['compute_ms_max'])

    def close(self):
        import rclpy

        self.recorder.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


def _start(kind, executor, params_file, env, gc_freeze=True):
    if kind == 'echo':
        cmd = [sys.executable, os.path.abspath(__file__), '--echo', executor]
    else:
        cmd = [
            sys.executable,
            '-m',
            'pt1300_dynamics.ros.node',
            '--ros-args',
            '--params-file',
            params_file,
            '-p',
            f'executor:={executor}',
            '-p',
            f'gc_freeze:={str(gc_freeze).lower()}',
            '-p',
            f'input_depth:={INPUT_DEPTH[executor]}',
            '--log-level',
            'warn',
        ]
    return subprocess.Popen(cmd, env=env)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--executors', default='events,single_threaded')
    ap.add_argument('--points', type=int, default=2000)
    ap.add_argument(
        '--no-gc-row',
        action='store_true',
        help='skip the node (events, no gc_freeze) comparison row',
    )
    ap.add_argument('--echo', metavar='EXECUTOR', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        return run_echo(args.echo)

    env = dict(os.environ)
    from pt1300_dynamics.ros.process import use_fastdds_profile

    use_fastdds_profile(env)  # the node's default Fast DDS profile, for the echo too
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    os.environ.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
    )
    import pt1300_dynamics as pt

    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q
    bench = Bench('events')
    gc.collect()
    gc.freeze()
    runs = [
        (kind, executor, True)
        for executor in args.executors.split(',')
        for kind in ('echo', 'node')
    ]
    if not args.no_gc_row:
        runs.append(('node', 'events', False))
    rows = {}
    traj = {}
    diag = {}
    try:
        for kind, executor, freeze in runs:
            label = f'{kind} ({executor}{"" if freeze else ", no gc_freeze"})'
            proc = _start(kind, executor, args.params_file, env, gc_freeze=freeze)
            try:
                if not bench.wait_matched():
                    raise RuntimeError(f'{label} not discovered')
                bench.spin_for(0.5)
                rt_full = bench.trajectories(q, args.points, 5)
                rt_pos = bench.trajectories(q, args.points, 3, with_rates=False)
                inside = bench.compute_ms() if kind == 'node' else (float('nan'),) * 2
                traj[label] = (kind, rt_full, rt_pos, inside)
                ticks0 = cpu_ticks()
                lat, drops, late = bench.stream(q, args.rate, args.seconds)
                rows[label] = (
                    kind,
                    executor,
                    freeze,
                    lat,
                    drops,
                    late,
                    steal_pct(ticks0, cpu_ticks()),
                )
                if kind == 'node':
                    diag[label] = bench.diagnostics()
            finally:
                stop_process(proc)
    finally:
        bench.close()

    def ms(x, p):
        return 1e3 * float(np.percentile(x, p)) if len(x) else float('nan')

    print(
        f'\none-point round trip at {args.rate:g} Hz for {args.seconds:g} s '
        f'(client: EventsExecutor; reliable, keep-last {QOS_DEPTH}; stalls: > 5 ms; steal: '
        "the hypervisor's share of the CPU time during the stream)"
    )
    print(
        f'{"process":34s} {"n":>6s} {"median ms":>10s} {"p99 ms":>8s} {"max ms":>8s} '
        f'{"drops":>6s} {"stalls":>6s} {"steal":>6s}'
    )
    for label, (*_, lat, drops, late, steal) in rows.items():
        print(
            f'{label:34s} {len(lat):6d} {ms(lat, 50):10.3f} '
            f'{ms(lat, 99):8.3f} {ms(lat, 100):8.3f} {drops:6d} {int(np.sum(lat > 5e-3)):6d} '
            + ('     ?' if steal is None else f'{steal:5.0f}%')
            + (f'  client late {late}x' if late else '')
        )
    print('\nadded latency of dynamics_node over the echo with the same executor')
    for label, (kind, executor, _, lat, drops, _, _) in rows.items():
        echo = rows.get(f'echo ({executor})')
        if kind != 'node' or echo is None:
            continue
        e = echo[3]
        print(
            f'  {label:34s} median {ms(lat, 50) - ms(e, 50):+.3f} ms '
            f'(x{ms(lat, 50) / ms(e, 50):.2f} the echo), p99 {ms(lat, 99) - ms(e, 99):+.3f} ms, '
            f'drops {drops} (goal <= +0.300 ms median, 0 drops)'
        )
    print('\nnode diagnostics after the stream: compute per message, GC pauses (gen 0/1/2)')
    for label, values in diag.items():
        print(
            f'  {label:34s} compute median {values.get("compute_ms_median", "?")} ms, '
            f'max {values.get("compute_ms_max", "?")} ms; gc collections '
            f'{values.get("gc_collections", "?")}, max pause '
            f'{values.get("gc_pause_ms_max", "?")} ms'
        )
    print(f'\n{args.points}-point trajectory -> feedforward/trajectory (median of reps)')
    for label, (kind, full, pos, inside) in traj.items():
        line = (
            f'  {label:34s} round trip: with rates '
            f'{1e3 * statistics.median(full):7.2f} ms, positions only '
            f'{1e3 * statistics.median(pos):7.2f} ms'
        )
        if kind == 'node':
            line += (
                f'; in the node (callback -> published): median {inside[0]:.2f} ms, '
                f'max {inside[1]:.2f} ms (goal <= 20 ms)'
            )
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
