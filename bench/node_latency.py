"""dynamics_node's setpoint latency against the echo, and with the drive train against without.

    make bench-node        (or: . build/ws/install/setup.sh; python bench/node_latency.py)

This process publishes one-point JointTrajectory setpoints on ``joint_trajectory`` at --rate
and times their answers on ``feedforward/joint_states``; the process under test runs on its
own: dynamics_node with ``include_drive:=true`` (the default), the echo (bench/echo_node.py:
the same three answers per setpoint from a bare rclpy node that computes nothing), and
dynamics_node with ``include_drive:=false``, in turn, --rounds times (each round in the
opposite order of the last), so that a drift of the machine's load falls on all three alike.
Same message types, QoS (reliable; keep-last 10, the ``joint_trajectory`` subscription and the
state answers ``INPUT_DEPTH`` of the executor), domain and client. The client sends
pre-serialized setpoints (spin_client.RawSetpoints) and leaves the answers in its reader,
taking them every 50 ms (spin_client.ArrivalRecorder): the round trip is (arrival - stamp),
the stamp the send time and the arrival Fast DDS's reception timestamp in this process.

Goals, each decided on the median over the rounds of a difference measured within a round:
dynamics_node's median at most +0.3 ms over the echo's, and the node with the drive train at
most +0.05 ms over the node without it.

Before each stream, 2000-point trajectories: their round trip to ``feedforward/trajectory``
(the echo answers with a message of the node's size, zeros), and the node's own compute time
(callback entry -> published) from its diagnostics.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import time

import echo_node
import numpy as np
from domain_ids import pick_domain_id
from spin_client import (
    ArrivalRecorder,
    MachineLoad,
    RawSetpoints,
    SpinOnceClient,
    machine,
    node_command,
    source_first,
    stamp_key,
    stop_process,
)

QOS_DEPTH = 10
# joint_trajectory depth of the node and the echo, per executor (the node's input_depth): the
# events executor drains a 200-deep backlog; single_threaded answers barely 1 kHz on a 2-core
# VM, so a backlog would never drain and a shallow queue is the right choice for it.
INPUT_DEPTH = {'events': 200, 'single_threaded': 10}
GOAL_ECHO_MS = 0.3  # node median - echo median
GOAL_DRIVE_MS = 0.05  # node (include_drive) median - node (no drive) median
# Other processes keeping this many CPUs busy on average in a run make the goals undecided.
NOISY_OTHERS = 0.5
NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']


def _qos(depth=QOS_DEPTH):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


class Bench(SpinOnceClient):
    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        rclpy.init()
        self.node = rclpy.create_node('bench_client')
        self.pub = self.node.create_publisher(JointTrajectory, 'joint_trajectory', _qos())
        self.received = {}
        self.traj_received = {}  # stamp ns -> (arrival ns, point count, field widths)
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
        self._setpoints = RawSetpoints(NAMES)
        self.node.create_subscription(
            JointTrajectory, 'feedforward/trajectory', self._on_traj, _qos()
        )
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self.diag.append, _qos())
        self.executor = EventsExecutor(context=self.node.context)
        self.executor.add_node(self.node)

    def answer_subscriptions(self):
        return [self.recorder.subscription, *list(self.node.subscriptions)[:1]]

    def _on_state(self, received_ns, data):
        self.received.setdefault(stamp_key(data), received_ns)

    def _on_traj(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        p = msg.points[0] if msg.points else None
        widths = [len(getattr(p, f)) if p else 0 for f in echo_node.FIELDS]
        self.traj_received.setdefault(stamp, (time.time_ns(), len(msg.points), widths))

    def stream(self, q, rate, seconds, load, warmup=1.0):
        """Setpoints at ``rate`` for warmup + seconds: latencies (s), drops, client late."""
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
            if now - t0 >= warmup:
                load(now)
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
        load.close()
        self.spin_for(0.5)
        self.recorder.take(self._on_state)
        lat = np.array([(self.received[s] - s) * 1e-9 for s in sent if s in self.received])
        return lat, len(sent) - len(lat), late

    def trajectories(self, q, n_points, reps, with_rates=True):
        """Send ``reps`` trajectories of ``n_points``: round trips (s), the answer's shape.

        Each is stamped to end 0.5 s after it is sent (a stamp that ends in the past is
        refused), so that its playback is short; the answer carries the stamp.
        """
        from pt1300_dynamics.io import cdr

        out, shape = [], None
        data = trajectory_bytes(q, n_points, with_rates)
        duration_ns = (n_points - 1) * 1_000_000
        for _ in range(reps):
            sent = time.time_ns()
            stamp = sent - duration_ns + 500_000_000
            self.traj_received.pop(stamp, None)
            self.pub.publish(cdr.with_stamp(data, *divmod(stamp, 1_000_000_000)))
            end = time.monotonic() + 5.0
            while stamp not in self.traj_received and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.005)
            if stamp in self.traj_received:
                got, points, widths = self.traj_received[stamp]
                out.append((got - sent) * 1e-9)
                shape = (points, widths)
            self.spin_for(0.1)
        return np.array(out), shape

    def compute_times(self):
        """(median of the periods' median, max) compute ms of the node's diagnostics since the
        last call (the periods with trajectories computed)."""
        self.spin_for(1.3)
        values = [{kv.key: kv.value for kv in d.status[0].values} for d in self.diag]
        self.diag.clear()
        med = [float(v['compute_ms_median']) for v in values if v.get('compute_ms_median')]
        top = [float(v['compute_ms_max']) for v in values if v.get('compute_ms_max')]
        return dict(
            compute_ms_median=f'{statistics.median(med):.2f}' if med else '?',
            compute_ms_max=f'{max(top):.2f}' if top else '?',
        )

    def diagnostics(self):
        """The node's latest diagnostics values (key -> str); empty if none arrived."""
        self.diag.clear()
        self.spin_for(1.3)
        return {kv.key: kv.value for kv in self.diag[-1].status[0].values} if self.diag else {}

    def close(self):
        import rclpy

        self.recorder.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


def trajectory_bytes(q, n_points, with_rates=True, dt=1e-3):
    """A serialized rest-to-rest JointTrajectory from ``q`` (stamp zero), points ``dt`` apart."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    t = np.arange(n_points) * dt
    w = np.pi / max(t[-1], dt)
    d = np.array([0.2, 0.1, 0.05, 0.3])
    s, sd, sdd = 0.5 - 0.5 * np.cos(w * t), 0.5 * w * np.sin(w * t), 0.5 * w * w * np.cos(w * t)
    sd[-1] = 0.0  # at rest at the end, as a controller requires
    rows = (np.asarray(q) + s[:, None] * d).tolist()
    msg = JointTrajectory(joint_names=NAMES)
    pts = []
    for i, row in enumerate(rows):
        p = JointTrajectoryPoint(positions=row)
        if with_rates:
            p.velocities, p.accelerations = (sd[i] * d).tolist(), (sdd[i] * d).tolist()
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(i * round(dt * 1e9), 10**9)
        pts.append(p)
    msg.points = pts
    return serialize_message(msg)


def _start(kind, executor, params_file, envs, answers):
    if kind == 'echo':
        return subprocess.Popen(
            echo_node.command(executor, INPUT_DEPTH[executor], answers), env=envs['echo']
        )
    cmd = node_command(
        params_file,
        '-p',
        f'executor:={executor}',
        '-p',
        f'input_depth:={INPUT_DEPTH[executor]}',
        '-p',
        f'include_drive:={"false" if kind == "node, no drive" else "true"}',
        '--log-level',
        'warn',
    )
    return subprocess.Popen(cmd, env=envs['node'])


def _ms(x, p):
    return 1e3 * float(np.percentile(x, p)) if len(x) else float('nan')


def measure(args, env):
    """Every run of every round: a list of dicts (see the keys below)."""
    import pt1300_dynamics as pt

    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q
    bench = Bench()
    gc.collect()
    gc.freeze()
    order = ['node', 'echo', 'node, no drive']
    runs = []
    answers = {}  # the node's answer sizes, for the echo
    try:
        for executor in args.executors.split(','):
            for rnd in range(args.rounds):
                # the first round starts with the node: the echo answers with its sizes
                for kind in order if rnd % 2 == 0 else order[::-1]:
                    runs.append(_run(bench, kind, executor, rnd, q, args, env, answers))
    finally:
        bench.close()
    return runs


def _run(bench, kind, executor, rnd, q, args, env, answers):
    label = f'{kind} ({executor})'
    print(f'round {rnd + 1}: {label} ...', flush=True)
    proc = _start(kind, executor, args.params_file, env, answers)
    try:
        if not bench.wait_matched():
            raise RuntimeError(f'{label} not discovered')
        bench.spin_for(0.5)
        bench.diag.clear()
        rt_full, shape = bench.trajectories(q, args.points, 5)
        rt_pos, shape_pos = bench.trajectories(q, args.points, 3, with_rates=False)
        if kind == 'node' and shape is not None:
            answers[args.points] = shape
        inside = bench.compute_times() if kind != 'echo' else {}
        load = MachineLoad([proc.pid, os.getpid()])
        lat, drops, late = bench.stream(q, args.rate, args.seconds, load)
        diag = bench.diagnostics() if kind != 'echo' else {}
    finally:
        stop_process(proc)
    return dict(
        kind=kind,
        executor=executor,
        round=rnd,
        n=len(lat),
        median=_ms(lat, 50),
        p99=_ms(lat, 99),
        max=_ms(lat, 100),
        drops=drops,
        late=late,
        load=load.summary(),
        loadavg=load.loadavg,
        traj_full_ms=1e3 * statistics.median(rt_full) if len(rt_full) else None,
        traj_pos_ms=1e3 * statistics.median(rt_pos) if len(rt_pos) else None,
        answer=shape,
        compute_ms=inside.get('compute_ms_median'),
        compute_max_ms=inside.get('compute_ms_max'),
        gc=diag.get('gc_collections'),
        gc_pause_ms=diag.get('gc_pause_ms_max'),
    )


def differences(runs, a, b, executor='events'):
    """Per round, median of ``a`` minus median of ``b`` (ms), for the rounds that have both."""
    out = []
    for rnd in sorted({r['round'] for r in runs}):
        pick = {r['kind']: r for r in runs if r['round'] == rnd and r['executor'] == executor}
        if a in pick and b in pick:
            out.append(pick[a]['median'] - pick[b]['median'])
    return out


def verdicts(runs, executor='events'):
    """[(goal text, the round differences ms, their median, met?)] of the two goals."""
    out = []
    for a, b, goal in (
        ('node', 'echo', GOAL_ECHO_MS),
        ('node', 'node, no drive', GOAL_DRIVE_MS),
    ):
        d = differences(runs, a, b, executor)
        med = statistics.median(d) if d else float('nan')
        out.append((f'{a} - {b} median <= +{goal:.2f} ms', d, med, bool(d) and med <= goal))
    return out


def noise(runs, executor='events'):
    """Why the goals of ``executor``'s runs are not to be decided here, or ''."""
    mine = [r for r in runs if r['executor'] == executor]
    why = []
    others = max([(r['load'] or {}).get('others', 0.0) for r in mine] or [0.0])
    if others >= NOISY_OTHERS:
        why.append(f'other processes kept up to {others:.2f} CPUs busy')
    late = sum(r['late'] for r in mine)
    if late:
        why.append(f'the client fell behind {late}x')
    drops = sum(r['drops'] for r in mine if r['kind'] == 'echo')
    if drops:
        why.append(f'the echo dropped {drops} setpoints')
    return ', '.join(why)


def report(runs, args, elapsed):
    lines = [
        f'one-point round trip at {args.rate:g} Hz for {args.seconds:g} s per run, '
        f'{args.rounds} rounds (client: EventsExecutor; reliable; {elapsed:.0f} s in all)',
        f'machine: {machine()}',
        '',
        f'{"run":28s} {"n":>6s} {"median ms":>9s} {"p99 ms":>7s} {"max ms":>7s} {"drops":>5s} '
        f'{"steal %":>7s} {"busy":>5s} {"others":>6s} {"traj ms":>8s} {"answer":>12s}',
    ]
    for r in runs:
        ld = r['load'] or {}
        ans = f'{r["answer"][0]}x{r["answer"][1]}'.replace(' ', '') if r['answer'] else '-'
        lines.append(
            f'{r["round"] + 1}: {r["kind"] + " (" + r["executor"] + ")":25s} {r["n"]:6d} '
            f'{r["median"]:9.3f} {r["p99"]:7.3f} {r["max"]:7.2f} {r["drops"]:5d} '
            f'{ld.get("steal", float("nan")):7.1f} {ld.get("busy", float("nan")):5.2f} '
            f'{ld.get("others", float("nan")):6.2f} '
            + (f'{r["traj_full_ms"]:8.1f}' if r['traj_full_ms'] is not None else '       -')
            + f' {ans:>12s}'
            + (f'  client late {r["late"]}x' if r['late'] else '')
        )
    lines += [
        '',
        '(busy: CPUs busy on average, of which "others" with processes other than this client '
        "and the one measured; steal: the hypervisor's share; traj: 2000-point round trip with "
        'rates, median of 5; answer: its points x field widths)',
        '',
    ]
    for executor in args.executors.split(','):
        why = noise(runs, executor)
        for goal, d, med, ok in verdicts(runs, executor):
            lines.append(
                f'{executor}: {goal}: {med:+.3f} ms (rounds: '
                + ', '.join(f'{x:+.3f}' for x in d)
                + f') -- {"met" if ok else "NOT MET"}'
                + (' -- UNDECIDED, the machine was too loaded' if why else '')
            )
        if why:
            lines.append(f'  ({why})')
    for r in runs:
        if r['kind'] != 'echo' and r['round'] == 0:
            lines.append(
                f'{r["kind"]} ({r["executor"]}): compute per trajectory (callback -> published) '
                f'median {r["compute_ms"]} ms, max {r["compute_max_ms"]} ms; GC collections '
                f'after the stream {r["gc"]}, max pause {r["gc_pause_ms"]} ms (gen 0/1/2)'
            )
    return '\n'.join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--executors', default='events', help='comma-separated: events,single_threaded')
    ap.add_argument('--points', type=int, default=2000)
    ap.add_argument('--json', metavar='PATH', help='also write the runs as JSON')
    args = ap.parse_args()

    started = time.monotonic()
    env = source_first(dict(os.environ))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    os.environ.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
    )
    # The echo on the node's Fast DDS settings: the node applies its profile itself.
    from pt1300_dynamics.ros import process

    echo_env = dict(env)
    process.use_fastdds_profile(echo_env)
    runs = measure(args, {'node': env, 'echo': echo_env})
    text = report(runs, args, time.monotonic() - started)
    print('\n' + text)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(
                dict(
                    runs=runs,
                    verdicts=[list(v) for v in verdicts(runs)],
                    noise=noise(runs),
                    text=text,
                ),
                f,
                default=str,
            )
    return 0


if __name__ == '__main__':
    sys.exit(main())
