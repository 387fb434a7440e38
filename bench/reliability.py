"""dynamics_node under load and faults: measured, then written to docs/RELIABILITY.md.

    make reliability       (~2.5 min; loopback only)

The node runs in its own process, as ``make run`` starts it (``--params-file``, default config);
this process is the controller side: it streams one-point setpoints on ``joint_trajectory`` and
listens on ``feedforward/joint_states`` (a setpoint is answered when a JointState with its stamp
arrives; its latency ends when the answer reaches this process's reader, Fast DDS's reception
timestamp: the answers are taken from the reader every 50 ms, not dispatched one by
one). A planner process sends the multi-point trajectories while the stream runs.

Phases (one run): 60 s at 1 kHz with trajectories of 10, 1000 and ``max_points`` points at 1/4,
1/2 and 3/4 of it (15, 30, 45 s; the planner process is started, has built its messages and is
matched before the stream begins); 5 s at 10 kHz; 2 s at 1 kHz (recovery); then the long
faults: a subscriber that is SIGKILLed while the stream runs, ``payload_mass`` changed every
50 ms while streaming (each answer must use exactly one payload, and the new one once the set
is answered), and the node SIGKILLed mid-trajectory and restarted (time to the first answer).

QoS as the node's input: reliable, keep-last ``input_depth`` of the params file (default 200;
bounded: at most that many setpoints wait per reader; when the node falls behind further, the
oldest are overwritten, i.e. latest-wins, and counted here as drops). The trajectories'
feedforward answers (8 MB for max_points) go to the planner process that sent them, read raw
(only the stamp is decoded); the controller process only streams and measures.
"""

from __future__ import annotations

import argparse
import datetime
import gc
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from domain_ids import pick_domain_id
from spin_client import (
    ArrivalRecorder,
    RawSetpoints,
    SpinOnceClient,
    cpu_seconds,
    cpu_ticks,
    stamp_key,
    steal_pct,
    stop_process,
)

REPO = Path(__file__).resolve().parents[1]
NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
GOALS = {'p99_ms': 2.0, 'recovery_ms': 100.0, 'rss_mb': 5.0}
# Earlier runs (same VM), for comparison in the report.
BEFORE = (
    'Before the answers were timed by their arrival and the trajectory answer written '
    'from a participant of its own (commit c06b6fd, 2026-12-17, the client timing each '
    'answer in a Python callback): p99 4.9-26 ms (the echo anchor 2.3-28 ms), a '
    '180-210 ms stall at the 50 000-point answer, recovery <= 100 ms in 4 of 7 runs '
    '(docs/NODE.md, "Issue 11"). '
    'Before one-pass answering (commit 92b0f3b, 2026-12-16, this VM on a day it ran '
    '3-4x slower than on 2026-12-13, client sending and reading message objects): '
    '9896 of 60000 setpoints lost, median 75.6 ms, p99 204 ms, the 10 kHz burst never '
    'recovered from (node CPU 92 %). '
    'Before the raw CDR path and input depth 200 (commit e2bb227, 2026-12-13T04:30, same '
    'VM, max_points 100 000, keep-last 10): 1785 of 58478 setpoints lost, p99 1.396 ms, '
    'max 1190.8 ms, burst recovery 2.1 ms, RSS +86.1 MB, the 100 000-point trajectory '
    'answered in 3279 ms. Before the trajectory worker thread (commit 1f4c1f0, '
    '2026-12-13T05:15, trajectories computed in the executor thread, keep-last 200, '
    "rmw_fastrtps' default memory policy): 0 lost, p99 2.100 ms (the 50 000-point "
    'trajectory alone made ~240 setpoints late), max 115.5 ms, burst recovery 106 ms '
    '(a 200-deep queue to drain), RSS +20.9 MB.'
)


def _qos(depth=None):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    if depth is None:
        depth = int(os.environ['RELIABILITY_DEPTH'])  # the node's input_depth, set by main()
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def _trajectory_msg(q, n, stamp_sec):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec = stamp_sec
    t = np.arange(n) * 1e-3
    s = 0.5 - 0.5 * np.cos(np.pi * t / max(t[-1], 1e-3))
    rows = (q + s[:, None] * np.array([0.2, 0.1, 0.05, 0.3])).tolist()
    pts = []
    for i, row in enumerate(rows):
        p = JointTrajectoryPoint(positions=row)
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        pts.append(p)
    msg.points = pts
    return msg


# ------------------------------------------------------------------------------ helpers
def run_sender(plan):
    """Child process: publish the multi-point trajectories at the planned times (s from t0).

    The planner's side: it sends the trajectories and receives their feedforward answers (raw;
    only the stamp is read), while the controller process streams setpoints; so the 8 MB answer
    of a max_points trajectory lands here, not in the stream's measuring loop. Builds its
    messages and waits for the node first, then prints ``ready`` and reads t0 (a
    ``time.time()``) from stdin: its start-up (imports, 10^5 message objects, discovery) is
    over before the measured stream begins. Prints ``answer <stamp sec> <send ns> <receive ns>``
    per trajectory at the end.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory

    import pt1300_dynamics as pt

    rclpy.init()
    node = rclpy.create_node('reliability_trajectories')
    pub = node.create_publisher(JointTrajectory, 'joint_trajectory', _qos())
    answers = {}  # stamp sec -> receive ns

    def on_answer(data):
        # Raw bytes: header.stamp.sec is the first int32 after the 4-byte CDR header.
        answers.setdefault(int.from_bytes(data[4:8], 'little', signed=True), time.time_ns())

    node.create_subscription(JointTrajectory, 'feedforward/trajectory', on_answer, _qos(), raw=True)
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q
    items = []
    base = int(time.time()) + 1000  # stamps ahead: a stamp that ends in the past is refused
    for part in plan.split(','):
        at, n, sec = part.split(':')
        # Serialized now: publishing bytes costs this process only the copy into DDS, so
        # that its CPU (~0.1 s to serialize 50 000 points) does not land in the measured window
        # of a 2-core machine; the node receives the same bytes either way.
        items.append((float(at), serialize_message(_trajectory_msg(q, int(n), base + int(sec)))))
    end = time.monotonic() + 20.0
    while (
        pub.get_subscription_count() == 0 or node.count_publishers('feedforward/trajectory') == 0
    ) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    print('ready', flush=True)
    t0 = float(sys.stdin.readline())
    sent = {}
    for at, msg in items:
        while time.time() < t0 + at:
            executor.spin_once(timeout_sec=max(0.0, min(0.05, t0 + at - time.time())))
        sent[int.from_bytes(msg[4:8], 'little', signed=True)] = time.time_ns()
        pub.publish(msg)
    end = time.monotonic() + 10.0
    while len(answers) < len(sent) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    for sec, ns in sent.items():
        print(f'answer {sec - base} {ns} {answers.get(sec, -1)}', flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def run_listener():
    """Child process: a second subscriber of the node's outputs (killed by the fault test)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('reliability_listener')
    count = [0]
    node.create_subscription(
        JointState, 'feedforward/joint_states', lambda m: count.__setitem__(0, count[0] + 1), _qos()
    )
    node.create_subscription(PoseStamped, 'feedforward/pose', lambda m: None, _qos())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, Exception):
        pass


def _rss_mb(pid):
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def _shm():
    try:
        return set(os.listdir('/dev/shm'))
    except FileNotFoundError:
        return set()


def _clean_shm(before):
    """Unlink Fast DDS entries created since ``before`` that no process has open (after a kill)."""
    live = set()
    for proc in Path('/proc').iterdir():
        if proc.name.isdigit():
            try:
                live.update(os.readlink(fd) for fd in (proc / 'fd').iterdir())
                live.update(
                    line.split()[-1]
                    for line in (proc / 'maps').read_text().splitlines()
                    if '/dev/shm/' in line
                )
            except OSError:
                continue
    removed = 0
    for name in _shm() - before:
        path = f'/dev/shm/{name}'
        if 'fastrtps' in name and path not in live:
            try:
                os.unlink(path)
                removed += 1
            except OSError:
                pass
    return removed


class Client(SpinOnceClient):
    """The controller side: setpoint stream out, answers in, parameter calls.

    Latency is the setpoint's send stamp (taken just before its publish) to its answer's
    arrival in this process's reader (:class:`spin_client.ArrivalRecorder`): the node and DDS,
    not this process's Python dispatch of 10^3-10^4 answers a second.
    """

    def __init__(self):
        import rclpy
        from rcl_interfaces.srv import SetParameters
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        rclpy.init()
        self.node = rclpy.create_node('reliability_client')
        self.pub = self.node.create_publisher(JointTrajectory, 'joint_trajectory', _qos())
        # stamp ns -> (arrival ns, the JointState bytes). Raw both ways, so that this process,
        # which sends 1-10 kHz and receives as much on a 2-core machine, measures the node and
        # not its own message objects: the stamp is read with struct, the effort when needed.
        self.answers = {}
        self._state_type = JointState
        self.recorder = ArrivalRecorder(
            self.node.context,
            JointState,
            'feedforward/joint_states',
            _qos(ArrivalRecorder.DEPTH),
            'reliability_answers',
        )
        self.set_cli = self.node.create_client(SetParameters, '/dynamics_node/set_parameters')
        self.executor = EventsExecutor(context=self.node.context)
        self.executor.add_node(self.node)
        self._setpoints = RawSetpoints(NAMES)

    def answer_subscriptions(self):
        return [self.recorder.subscription]

    def _on_state(self, received_ns, data):
        key = stamp_key(data)
        if key not in self.answers:
            self.answers[key] = (received_ns, data)

    def take(self):
        """Take the answers arrived so far into :attr:`answers`."""
        self.recorder.take(self._on_state)

    def spin_for(self, seconds):
        super().spin_for(seconds)
        self.take()

    def effort(self, key):
        """The effort of the answer to the setpoint stamped ``key``."""
        from rclpy.serialization import deserialize_message

        return np.array(deserialize_message(self.answers[key][1], self._state_type).effort)

    def send(self, q, qd, qdd):
        stamp = time.time_ns()
        self.pub.publish(self._setpoints.message(stamp, q, qd, qdd))
        return stamp

    def stream(self, q, rate, seconds, qd=(0.1,) * 4, qdd=(0.5,) * 4, every=None):
        """Setpoints at ``rate`` for ``seconds``; ``every(now)`` is called between sends.

        The collector is off meanwhile: a full collection of this process (its answers grow by
        10^5 objects a minute) would pause the measuring side for 10-25 ms; the loop makes no
        reference cycles.
        """
        gc.disable()
        try:
            return self._stream(q, rate, seconds, qd, qdd, every)
        finally:
            gc.enable()

    def _stream(self, q, rate, seconds, qd, qdd, every):
        period = 1.0 / rate
        sent = []
        t0 = time.monotonic()
        next_send = t0
        q, qd, qdd = list(q), list(qd), list(qdd)
        while True:
            now = time.monotonic()
            if now - t0 >= seconds:
                break
            self.recorder.take_due(now, self._on_state)
            if now >= next_send:
                sent.append(self.send(q, qd, qdd))
                next_send += period
                if now - next_send > 0.05:  # this process fell behind: do not burst to catch up
                    next_send = now + period
            if every is not None:
                every(now)
            self.executor.spin_once(timeout_sec=max(0.0, next_send - time.monotonic()))
        return sent

    def set_payload(self, mass):
        """Send a payload_mass set request; returns the future."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        p = Parameter(
            name='payload_mass',
            value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(mass)),
        )
        return self.set_cli.call_async(SetParameters.Request(parameters=[p]))

    def first_answer(self, q, timeout, period=0.005):
        """Send setpoints every ``period`` until one is answered; return its receive time (ns)."""
        end = time.monotonic() + timeout
        sent = set()
        while time.monotonic() < end:
            sent.add(self.send(list(q), [0.0] * 4, [0.0] * 4))
            t_next = time.monotonic() + period
            while time.monotonic() < t_next:
                self.executor.spin_once(timeout_sec=0.001)
                self.take()
                hit = sent & self.answers.keys()
                if hit:
                    return min(self.answers[k][0] for k in hit)
        return None

    def close(self):
        import rclpy

        self.executor.shutdown()
        self.recorder.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


def _latency(client, sent):
    """(latencies ms of the answered setpoints of ``sent``, number not answered)."""
    lat, answered = _latency_all(client, sent)
    return lat[answered], len(sent) - int(answered.sum())


def _latency_all(client, sent):
    """(latency ms or nan, answered?) of every setpoint of ``sent``, in order."""
    answers = client.answers
    lat = np.array([(answers[s][0] - s) * 1e-6 if s in answers else np.nan for s in sent])
    return lat, ~np.isnan(lat)


def _ms(x, p):
    return float(np.percentile(x, p)) if len(x) else float('nan')


def _start_node(params, env, extra=()):
    cmd = [
        sys.executable,
        '-m',
        'pt1300_dynamics.ros.node',
        '--ros-args',
        '--params-file',
        str(params),
        '--log-level',
        'warn',
        *extra,
    ]
    return subprocess.Popen(cmd, env=env)


# ------------------------------------------------------------------------------ phases
def _schedule(args):
    """(send time s, points, stamp sec) of the trajectories: at 1/4, 1/2, 3/4 of the stream."""
    return [
        (args.seconds * f, n, sec)
        for f, n, sec in ((0.25, 10, 11), (0.5, 1000, 12), (0.75, args.max_points, 13))
    ]


def start_sender(args, env):
    """The trajectory sender, started and ready (messages built, node matched)."""
    plan = ','.join(f'{at}:{n}:{sec}' for at, n, sec in _schedule(args))
    sender = subprocess.Popen(
        [sys.executable, __file__, '--sender', plan],
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    line = sender.stdout.readline()
    if line.strip() != 'ready':
        raise RuntimeError(f'trajectory sender did not start: {line!r}')
    return sender


def load_phase(client, node_proc, q, args, env):
    out = {}
    schedule = _schedule(args)
    sender = start_sender(args, env)
    client.spin_for(1.0)  # let the discovery of the sender settle
    t0 = time.time() + 0.2
    sender.stdin.write(f'{t0!r}\n')
    sender.stdin.flush()
    client.spin_for(max(0.0, t0 - time.time()))
    pid = node_proc.pid
    rss0, cpu = _rss_mb(pid), _CpuShare(pid)
    rss_t = []  # (s since t0, MB) once a second: a leak grows steadily, a high-water mark once

    next_sample = [0.0]

    seconds = _StealSeconds()

    def sample(now):
        seconds(now)
        if now >= next_sample[0]:
            rss_t.append((time.time() - t0, _rss_mb(pid)))
            next_sample[0] = now + 1.0

    ticks0 = cpu_ticks()
    sent = client.stream(q, 1000.0, args.seconds, every=sample)
    rss1, cpu_pct = _rss_mb(pid), cpu.pct()
    steal = steal_pct(ticks0, cpu_ticks())
    client.spin_for(0.5)  # the answers still on their way to the last setpoints sent
    out['raw_stream'] = sent
    lat, drops = _latency(client, sent)
    lost_at = [round(s * 1e-9 - t0, 3) for s in sent if s not in client.answers]
    rss_t = np.array(rss_t)
    first, last = schedule[0][0], schedule[-1][0]
    steady = rss_t[(rss_t[:, 0] >= 1.0) & (rss_t[:, 0] < first - 0.5)]
    tail = rss_t[rss_t[:, 0] >= last + 5.0]
    out['stream'] = dict(
        sent=len(sent),
        answered=len(lat),
        dropped=drops,
        median=_ms(lat, 50),
        p99=_ms(lat, 99),
        max=_ms(lat, 100),
        rss0=rss0,
        rss1=rss1,
        rss_steady=(steady[-1, 1] - steady[0, 1]) if len(steady) > 1 else None,
        rss_tail=(tail[-1, 1] - tail[0, 1]) if len(tail) > 1 else None,
        rss_peak=float(rss_t[:, 1].max()),
        cpu=cpu_pct,
        lost_at=lost_at,
        steal=steal,
        by_steal=seconds.split(client, sent),
    )
    # The same stream without the 1 s around each trajectory (what a trajectory costs the stream).
    t_sent = np.array(sent) * 1e-9 - t0
    quiet = np.ones(len(sent), bool)
    for at, _, _ in schedule:
        quiet &= ~((t_sent > at - 0.1) & (t_sent < at + 2.0))
    lat_q, drops_q = _latency(client, [s for s, ok in zip(sent, quiet) if ok])
    out['stream_quiet'] = dict(
        sent=int(quiet.sum()),
        dropped=drops_q,
        median=_ms(lat_q, 50),
        p99=_ms(lat_q, 99),
        max=_ms(lat_q, 100),
    )
    answers = {}
    for line in sender.stdout.read().splitlines():
        if line.startswith('answer '):
            sec, sent_ns, got_ns = map(int, line.split()[1:])
            answers[sec] = (got_ns - sent_ns) * 1e-6 if got_ns >= 0 else None
    sender.wait(30)
    out['trajectories'] = {n: answers.get(sec) for _, n, sec in schedule}
    out['raw_t0'] = t0
    out.update(burst_phase(client, q, args, pid, normal_ms=out['stream_quiet']['p99']))
    out['after']['rss'] = _rss_mb(pid)
    return out


def burst_phase(client, q, args, pid, normal_ms=None):
    """The 10 kHz burst, then 2 s at 1 kHz: what was answered, and the recovery times.

    Recovery: from the end of the burst to the first setpoint after which every answer of the
    next 100 is within the 1 kHz p99 goal (``recovery_ms``) and within ``normal_ms``, the p99
    this process had at 1 kHz before the burst (``recovery_own_ms``): the first is the goal,
    the second the time to drain the backlog where the machine's normal latency exceeds it.
    """
    cpu = _CpuShare(pid)
    burst = client.stream(q, 10000.0, args.burst_seconds)
    cpu_pct = cpu.pct()
    burst_end = time.time_ns()
    after = client.stream(q, 1000.0, 2.0)
    client.spin_for(0.5)
    lat_b, drops_b = _latency(client, burst)
    out = {
        'burst': dict(
            sent=len(burst),
            answered=len(lat_b),
            dropped=drops_b,
            rate=len(burst) / args.burst_seconds,
            median=_ms(lat_b, 50),
            p99=_ms(lat_b, 99),
            max=_ms(lat_b, 100),
            cpu=cpu_pct,
        )
    }
    lat_a, drops_a = _latency(client, after)
    out['raw_burst'], out['raw_after'], out['raw_burst_end'] = burst, after, burst_end
    out['after'] = dict(
        sent=len(after),
        dropped=drops_a,
        median=_ms(lat_a, 50),
        p99=_ms(lat_a, 99),
        max=_ms(lat_a, 100),
        recovery_ms=_recovery(client, after, burst_end, GOALS['p99_ms']),
        recovery_own_ms=_recovery(client, after, burst_end, max(GOALS['p99_ms'], normal_ms or 0.0)),
        normal_ms=normal_ms,
    )
    return out


class _CpuShare:
    """Per cent of one core process ``pid`` used from construction to :meth:`pct`."""

    def __init__(self, pid):
        self.pid, self.cpu0, self.wall0 = pid, cpu_seconds(pid), time.monotonic()

    def pct(self):
        return 100.0 * (cpu_seconds(self.pid) - self.cpu0) / (time.monotonic() - self.wall0)


STEAL_CLASSES = ((0.0, 1.0), (1.0, 5.0), (5.0, 101.0))  # per cent of the machine's CPU time


class _StealSeconds:
    """The machine's CPU steal in each second of a stream, and the stream's p99 by it.

    Called between sends (``stream(..., every=...)``): samples /proc/stat once a second. A
    shared VM's hypervisor takes its share in bursts, and for those milliseconds a thread
    "running" on a stolen vCPU does not run, whatever it is; so the p99 of the seconds with
    almost no steal says what the node does, that of the others what the machine did to it.
    """

    def __init__(self):
        self.samples = []  # (time.time_ns(), cpu_ticks())
        self._next = 0.0

    def __call__(self, now):
        if now >= self._next:
            self.samples.append((time.time_ns(), cpu_ticks()))
            self._next = now + 1.0

    def split(self, client, sent):
        """[(lo %, hi %, seconds, setpoints, p99 ms)] per class of :data:`STEAL_CLASSES`."""
        if len(self.samples) < 2:
            return []
        edges = np.array([t for t, _ in self.samples], np.int64)
        steal = np.array(
            [steal_pct(a, b) or 0.0 for (_, a), (_, b) in zip(self.samples, self.samples[1:])]
        )
        sent = np.asarray(sent, np.int64)
        second = np.searchsorted(edges, sent, side='right') - 1
        inside = (second >= 0) & (second < len(steal))
        lat, answered = _latency_all(client, sent)
        out = []
        for lo, hi in STEAL_CLASSES:
            secs = (steal >= lo) & (steal < hi)
            pick = inside & answered
            pick[pick] = secs[second[pick]]
            out.append((lo, hi, int(secs.sum()), int(pick.sum()), _ms(lat[pick], 99)))
        return out


def _steal_text(split):
    """'p99 by the second's CPU steal: < 1 %: X ms (n s), ...' of :meth:`_StealSeconds.split`."""
    parts = [
        f'{"< 1" if lo == 0 else (f">= {lo:g}" if hi > 100 else f"{lo:g}-{hi:g}")} %: '
        + (f'{p99:.3f} ms' if n else '-')
        + f' ({secs} s)'
        for lo, hi, secs, n, p99 in split
    ]
    return "p99 by the second's steal: " + ', '.join(parts) if parts else ''


def _recovery(client, after, burst_end, within_ms):
    """ms from ``burst_end`` to the first of 100 consecutive answers within ``within_ms``."""
    ok = np.array(
        [s in client.answers and (client.answers[s][0] - s) * 1e-6 <= within_ms for s in after]
    )
    for i in range(len(after) - 100):
        if ok[i : i + 100].all():
            return (after[i] - burst_end) * 1e-6
    return None


def anchor_phase(client, q, args, env):
    """The same client, stream and burst against a bare rclpy echo node: the machine's floor.

    bench/node_latency.py's echo (JointTrajectory in, its header and positions out as a
    JointState; EventsExecutor, keep-last 200 in) does no work at all, so what it misses of a
    goal here, no node can meet on this machine today.
    """
    echo = subprocess.Popen(
        [sys.executable, str(REPO / 'bench' / 'node_latency.py'), '--echo', 'events'], env=env
    )
    try:
        if not client.wait_matched(timeout=30.0, poll=0.02):
            raise RuntimeError('echo node not discovered')
        client.spin_for(1.0)
        ticks0, cpu, seconds = cpu_ticks(), _CpuShare(echo.pid), _StealSeconds()
        sent = client.stream(q, 1000.0, args.anchor_seconds, every=seconds)
        steal, cpu_pct = steal_pct(ticks0, cpu_ticks()), cpu.pct()
        client.spin_for(0.5)
        lat, drops = _latency(client, sent)
        out = {
            'stream': dict(
                sent=len(sent),
                dropped=drops,
                median=_ms(lat, 50),
                p99=_ms(lat, 99),
                max=_ms(lat, 100),
                steal=steal,
                cpu=cpu_pct,
                by_steal=seconds.split(client, sent),
            )
        }
        out.update(burst_phase(client, q, args, pid=echo.pid, normal_ms=out['stream']['p99']))
    finally:
        stop_process(echo)
    return out


def subscriber_fault(client, q, env):
    listener = subprocess.Popen([sys.executable, __file__, '--listener'], env=env)
    shm = _shm()
    end = time.monotonic() + 20.0
    while client.node.count_subscribers('feedforward/joint_states') < 2 and time.monotonic() < end:
        client.spin_for(0.05)
    before = client.stream(q, 1000.0, 2.0)
    listener.send_signal(signal.SIGKILL)
    listener.wait(5)
    kill_ns = time.time_ns()
    killed = time.monotonic()
    seen = {'next': killed, 'gone_s': None}  # when the graph stops listing the dead listener

    def every(now):
        if seen['gone_s'] is None and now >= seen['next']:
            seen['next'] = now + 0.05
            if client.node.count_subscribers('feedforward/joint_states') < 2:
                seen['gone_s'] = now - killed

    after = client.stream(q, 1000.0, 3.0, every=every)
    client.spin_for(0.5)
    while seen['gone_s'] is None and time.monotonic() - killed < 30.0:
        client.spin_for(0.05)
        every(time.monotonic())
    lat_b, drops_b = _latency(client, before)
    lat_a, drops_a = _latency(client, after)
    first_s = [s for s in after if s - kill_ns < 500_000_000]
    lat_f, drops_f = _latency(client, first_s)
    return dict(
        before_dropped=drops_b,
        before_p99=_ms(lat_b, 99),
        after_sent=len(after),
        after_dropped=drops_a,
        after_p99=_ms(lat_a, 99),
        after_max=_ms(lat_a, 100),
        first_500ms_max=_ms(lat_f, 100),
        unmatched_s=seen['gone_s'],
        shm_cleaned=_clean_shm(shm),
    )


PAYLOAD_SETS = 100  # one set every 50 ms for the phase's 5 s, each sent once the last is answered


def _payload_met(pay):
    """Every set took effect for what was sent after its answer, none mixed, none lost, and the
    sets kept coming (at least half of :data:`PAYLOAD_SETS`: an unanswered one stops them)."""
    return (
        pay['not_one_payload'] == 0
        and pay['stale_after_set'] == 0
        and pay['dropped'] == 0
        and pay['sets'] >= PAYLOAD_SETS // 2
    )


def payload_fault(client, q, robot):
    import pt1300_dynamics as pt

    masses = [300.0, 50.0, 800.0, 0.0, 1200.0]
    qd, qdd = (0.1,) * 4, (0.5,) * 4
    want = {
        m: np.array(pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=m).total) for m in masses
    }
    changes = []  # (time the set was sent, time its response arrived, mass)
    state = {'next': time.monotonic() + 0.05, 'i': 0, 'future': None, 'sent': 0}

    def every(now):
        fut = state['future']
        if fut is not None and fut.done():
            changes[-1][1] = time.time_ns()
            state['future'] = None
        if fut is None and now >= state['next']:
            state['i'] += 1
            m = masses[state['i'] % len(masses)]
            changes.append([time.time_ns(), None, m])
            state['future'] = client.set_payload(m)
            state['next'] = now + 0.05

    sent = client.stream(q, 1000.0, 5.0, qd=qd, qdd=qdd, every=every)
    client.spin_for(0.5)
    mixed = wrong_after_set = answered = 0
    for s in sent:
        if s not in client.answers:
            continue
        answered += 1
        effort = client.effort(s)
        match = [m for m in masses if np.allclose(effort, want[m], rtol=0, atol=1e-6)]
        if len(match) != 1:
            mixed += 1
            continue
        # The last set whose response arrived before this setpoint was sent must be in force.
        done = [c for c in changes if c[1] is not None and c[1] < s]
        if done and match[0] != done[-1][2]:
            later = [c for c in changes if c[0] < s and (c[1] is None or c[1] >= s)]
            if not later:
                wrong_after_set += 1
    return dict(
        sets=len(changes),
        answered=answered,
        dropped=len(sent) - answered,
        not_one_payload=mixed,
        stale_after_set=wrong_after_set,
    )


def restart_phase(client, node_proc, q, params, env):
    """SIGKILL the node while it plays a trajectory, restart it, time the first answer."""
    client.pub.publish(_trajectory_msg(q, 5000, 0))  # stamp zero: 5 s of playback from now
    client.spin_for(1.0)
    shm = _shm()
    node_proc.send_signal(signal.SIGKILL)
    node_proc.wait(5)
    cleaned = _clean_shm(shm)
    t_start = time.time_ns()
    proc = _start_node(params, env)
    first = client.first_answer(q, timeout=60.0)
    return proc, dict(
        first_answer_ms=(first - t_start) * 1e-6 if first else None, shm_cleaned=cleaned
    )


def _pct(value):
    return 'unknown' if value is None else f'{value:.0f} %'


def _dump(path, r, client):
    def answered(sent):
        return np.array([client.answers.get(s, (-1,))[0] for s in sent], np.int64)

    np.savez(
        path,
        t0=r['raw_t0'],
        burst_end=r['raw_burst_end'],
        **{f'{k}_sent': np.array(r[f'raw_{k}'], np.int64) for k in ('stream', 'burst', 'after')},
        **{f'{k}_answered': answered(r[f'raw_{k}']) for k in ('stream', 'burst', 'after')},
    )


# ------------------------------------------------------------------------------ report
def _machine():
    cpu = 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    from importlib.metadata import version

    try:
        rclpy_v = version('ros-jazzy-rclpy')
    except Exception:
        rclpy_v = '?'
    return (
        f'{platform.node()}: {os.cpu_count()} CPUs ({cpu}), {platform.system()} '
        f'{platform.release()}, Python {platform.python_version()}, rclpy wheel {rclpy_v}, '
        f'{os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)")}'
    )


def _mb(x):
    return 'n/a' if x is None else f'{x:+.1f} MB'


def _verdict(ok):
    return 'met' if ok else '**not met**'


def report(r, args, elapsed):
    s, sq, b, a = r['stream'], r['stream_quiet'], r['burst'], r['after']
    sub, pay, rst = r['subscriber'], r['payload'], r['restart']
    an, an_b, an_a = r['anchor']['stream'], r['anchor']['burst'], r['anchor']['after']

    def recovery(after, key='recovery_ms'):
        return 'never' if after[key] is None else f'{after[key]:.1f} ms'

    def own(after):  # the recovery to the run's own normal latency, where that exceeds the goal
        if after['normal_ms'] is None or after['normal_ms'] <= GOALS['p99_ms']:
            return ''
        return (
            f'; back within its own 1 kHz p99 ({after["normal_ms"]:.1f} ms) after '
            f'{recovery(after, "recovery_own_ms")}'
        )

    growth = s['rss1'] - s['rss0']
    traj = r['trajectories']
    lines = [
        '# dynamics_node reliability: load, bursts, faults',
        '',
        f'Produced by `make reliability` (bench/reliability.py) on {r["date"]}, in '
        f'{elapsed:.0f} s. Machine: {r["machine"]}. Loopback only '
        '(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), node as `make run` starts it '
        f'(`{args.params_file}`, EventsExecutor, gc_freeze; Fast DDS profile '
        f'`config/fastdds_node.xml`: {"yes, the default" if args.fastdds_profile else "no"}), '
        'client in a second process, trajectories from a third.'
        + (
            f' /joint_states at 1 kHz from a fourth for the first {args.joint_states:g} s, '
            'monitored by the node (docs/MONITORING.md).'
            if args.joint_states
            else ''
        ),
        '',
        f"**QoS**: reliable everywhere; the node's input `joint_trajectory` keep-last "
        f'{args.depth} (its state outputs as deep, the others keep-last 10). Reliable, because a '
        f'lost trajectory or setpoint would be a silent fault; keep-last {args.depth}, because '
        'the queue must be bounded yet hold the setpoints that arrive while the node is held '
        'up: multi-point trajectories are computed and published on its worker thread (the '
        "answer's write with the GIL released, rclpy's publish held it for up to ~200 ms, and "
        "from a DDS participant of its own, the node's held its other writers up for ~100-160 "
        'ms), '
        'so the executor is held up for a few ms at most by the worker, but '
        'after a subscriber is SIGKILLed DDS keeps its reader matched until the lease it '
        "announced expires (Fast DDS: 20 s; 3 s with the node's profile) and every publish to "
        'it costs several times more (bench/dead_reader.py), so the node falls up to the depth '
        'behind for that long (see the faults below); beyond the depth the '
        'oldest are overwritten (latest-wins). Nothing queues without '
        'bound (waiting trajectories: at most max_points points, older ones superseded); what '
        'is overwritten is counted below as dropped (sent, never answered). The node reads '
        '`joint_trajectory` as raw CDR bytes, answers whatever waits in its queue in one pass '
        '(the setpoints laid out alike checked and computed as rows of floats: '
        'pt1300_dynamics/ros/dispatch.py) and publishes every output as bytes '
        "(pt1300_dynamics/ros/cdr.py). The stream's process sends pre-serialized setpoints "
        "and times each answer by its arrival in its reader (Fast DDS's reception "
        'timestamp), taking them from the reader every 50 ms: a Python callback per answer '
        'added ~2 ms to the p99 of even the bare echo here (its dispatch, not the node). The '
        'trajectories come from a planner process (also pre-serialized) that receives their '
        'answers, raw.',
        '',
        '## Goals of issue 5',
        '',
        '| goal | measured | |',
        '|---|---|---|',
        f'| nothing lost or crashed at 1 kHz ({args.seconds:g} s, with trajectories) | '
        f'{s["dropped"]} of {s["sent"]} setpoints dropped'
        + (f' (sent at {", ".join(f"{x:g}" for x in s["lost_at"][:5])} s)' if s['lost_at'] else '')
        + f'; {sq["dropped"]} outside the 2 s after each trajectory; node alive: {r["alive"]} | '
        f'{_verdict(s["dropped"] == 0 and r["alive"])} |',
        f'| p99 latency at 1 kHz <= {GOALS["p99_ms"]:g} ms | {s["p99"]:.3f} ms (median '
        f'{s["median"]:.3f}, max {s["max"]:.2f}); without the 2 s after each trajectory '
        f'{sq["p99"]:.3f} ms; the echo anchor {an["p99"]:.3f} ms. CPU steal (the '
        f"hypervisor's share of this VM's CPU time) {_pct(s.get('steal'))} during the "
        f"node's stream, {_pct(an.get('steal'))} during the echo's; process CPU: node "
        f'{s["cpu"]:.0f} %, echo {an["cpu"]:.0f} %. Node {_steal_text(s["by_steal"])}; '
        f'echo {_steal_text(an["by_steal"])} | '
        f'{_verdict(s["p99"] <= GOALS["p99_ms"])} |',
        f'| 10 kHz bursts degrade gracefully (bounded, latest-wins, counted) | '
        f'{b["sent"]} sent ({b["rate"]:.0f}/s achieved), {b["answered"]} answered, '
        f'{b["dropped"]} dropped (keep-last {args.depth}); node CPU {b["cpu"]:.0f} % | '
        f'{_verdict(r["alive"])} |',
        f'| answering normally <= {GOALS["recovery_ms"]:g} ms after the burst | '
        f'{recovery(a)}{own(a)} (then 2 s at 1 kHz: p99 {a["p99"]:.3f} ms, {a["dropped"]} '
        f'dropped); the echo anchor {recovery(an_a)}{own(an_a)} | '
        f'{_verdict(a["recovery_ms"] is not None and a["recovery_ms"] <= GOALS["recovery_ms"])} |',
        f'| RSS growth <= {GOALS["rss_mb"]:g} MB over {args.seconds:g} s | '
        f'{s["rss0"]:.1f} -> {s["rss1"]:.1f} MB ({growth:+.1f} MB, peak {s["rss_peak"]:.1f}), '
        f'after the burst {a["rss"]:.1f} MB. Stream only (before the first trajectory): '
        f'{_mb(s["rss_steady"])}; from 5 s after the {args.max_points}-point one to the end: '
        f'{_mb(s["rss_tail"])} | {_verdict(growth <= GOALS["rss_mb"])} |',
        '',
        BEFORE,
        '',
        '## Anchor: a bare rclpy echo node, the same client, this run',
        '',
        'The echo of bench/node_latency.py (JointTrajectory in, its header and positions out '
        'as a JointState; EventsExecutor, keep-last 200) computes nothing: what it misses, no '
        "node meets on this machine today. Measured after the node's phases.",
        '',
        '| phase | sent | answered | dropped | median ms | p99 ms | max ms | echo CPU | recovery |',
        '|---|---|---|---|---|---|---|---|---|',
        f'| echo, 1 kHz, {args.anchor_seconds:g} s | {an["sent"]} | {an["sent"] - an["dropped"]} '
        f'| {an["dropped"]} | {an["median"]:.3f} | {an["p99"]:.3f} | {an["max"]:.2f} | '
        f'{an["cpu"]:.0f} % | |',
        f'| echo, 10 kHz burst, {args.burst_seconds:g} s | {an_b["sent"]} | {an_b["answered"]} '
        f'| {an_b["dropped"]} | {an_b["median"]:.3f} | {an_b["p99"]:.3f} | {an_b["max"]:.2f} | '
        f'{an_b["cpu"]:.0f} % | |',
        f'| echo, 1 kHz after the burst, 2 s | {an_a["sent"]} | '
        f'{an_a["sent"] - an_a["dropped"]} | {an_a["dropped"]} | {an_a["median"]:.3f} | '
        f'{an_a["p99"]:.3f} | {an_a["max"]:.2f} | | {recovery(an_a)}{own(an_a)} |',
        '',
        '## Load',
        '',
        '| phase | sent | answered | dropped | median ms | p99 ms | max ms | node CPU |',
        '|---|---|---|---|---|---|---|---|',
        f'| 1 kHz, {args.seconds:g} s | {s["sent"]} | {s["answered"]} | {s["dropped"]} | '
        f'{s["median"]:.3f} | {s["p99"]:.3f} | {s["max"]:.2f} | {s["cpu"]:.0f} % |',
        f'| same, without 2 s after each trajectory | {sq["sent"]} | '
        f'{sq["sent"] - sq["dropped"]} | {sq["dropped"]} | {sq["median"]:.3f} | '
        f'{sq["p99"]:.3f} | {sq["max"]:.2f} | |',
        f'| 10 kHz burst, {args.burst_seconds:g} s | {b["sent"]} | {b["answered"]} | '
        f'{b["dropped"]} | {b["median"]:.3f} | {b["p99"]:.3f} | {b["max"]:.2f} | '
        f'{b["cpu"]:.0f} % |',
        f'| 1 kHz after the burst, 2 s | {a["sent"]} | {a["sent"] - a["dropped"]} | '
        f'{a["dropped"]} | {a["median"]:.3f} | {a["p99"]:.3f} | {a["max"]:.2f} | |',
        '',
        'Multi-point trajectories sent during the 1 kHz stream (send -> feedforward/trajectory '
        'received, in the planner process): '
        + ', '.join(
            f'{n} points ' + (f'{v:.1f} ms' if v is not None else 'NOT ANSWERED')
            for n, v in traj.items()
        )
        + '.',
        '',
        '## Faults',
        '',
        f'* **Subscriber SIGKILLed** while the stream runs: before {sub["before_dropped"]} '
        f'dropped (p99 {sub["before_p99"]:.3f} ms); after the kill {sub["after_dropped"]} of '
        f'{sub["after_sent"]} dropped, p99 {sub["after_p99"]:.3f} ms, max '
        f'{sub["after_max"]:.2f} ms (first 500 ms: max {sub["first_500ms_max"]:.2f} ms); '
        'the listener, started with the environment of the node ('
        + (
            'its Fast DDS profile: a 3 s lease'
            if args.fastdds_profile
            else 'Fast DDS defaults: a 20 s lease'
        )
        + '), unmatched '
        + (
            f'{sub["unmatched_s"]:.1f} s after the kill'
            if sub['unmatched_s'] is not None
            else 'not within 30 s'
        )
        + f'; {sub["shm_cleaned"]} stale shared-memory entries '
        'removed.',
        '* **payload_mass set every 50 ms while streaming at 1 kHz**, from when the killed '
        f'listener is unmatched ({pay["sets"]} sets of '
        f'the {PAYLOAD_SETS} the 5 s allow, {pay["answered"]} answers, {pay["dropped"]} '
        f'dropped): answers whose torque matches no single payload {pay["not_one_payload"]}; '
        f'answers to setpoints sent after a set was acknowledged that still used the old '
        f'payload {pay["stale_after_set"]} ({_verdict(_payload_met(pay))}'
        + (
            ''
            if pay['sets'] >= PAYLOAD_SETS // 2
            else ': a set request went unanswered, so the next one was never sent'
        )
        + ').',
        '* **Node SIGKILLed mid-trajectory and restarted**: first answer '
        + (f'{rst["first_answer_ms"]:.0f} ms' if rst['first_answer_ms'] is not None else 'NEVER')
        + ' after the new process started (Python start-up, imports, robot '
        f'load and warm-up, discovery); {rst["shm_cleaned"]} shared-memory entries of the '
        f'killed process removed at once, {r["shm_cleaned_at_end"]} stale entries of this run '
        'at the end.',
        '* Bad robot configs (missing, malformed, negative mass, non-positive-definite inertia, '
        'unreachable geometry, `!!python/object`) are refused at start-up with the field named '
        'and a non-zero exit: test/test_faults_node.py (in `make test`).',
        '',
    ]
    return '\n'.join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--burst-seconds', type=float, default=5.0)
    ap.add_argument(
        '--anchor-seconds',
        type=float,
        default=10.0,
        help='1 kHz stream against the echo anchor before its burst',
    )
    ap.add_argument(
        '--max-points',
        type=int,
        default=None,
        help='largest trajectory sent (default: max_points of the params file)',
    )
    ap.add_argument(
        '--fastdds-profile',
        action=argparse.BooleanOptionalAction,
        default=True,
        help='run the node and the other processes on config/fastdds_node.xml, the '
        "node's default (--no-fastdds-profile: Fast DDS's defaults, PT1300_FASTDDS_PROFILE=0)",
    )
    ap.add_argument('--out', default=str(REPO / 'docs' / 'RELIABILITY.md'))
    ap.add_argument(
        '--dump',
        metavar='NPZ',
        help='also save every setpoint of the load phase: sent and answered '
        'times, ns (to look at where the latency goes)',
    )
    ap.add_argument(
        '--joint-states',
        type=float,
        default=0.0,
        metavar='S',
        help='also publish /joint_states at 1 kHz for the first S s (bench/monitor_cost.py), '
        'which the node monitors: the table with the monitoring running',
    )
    ap.add_argument('--sender', help=argparse.SUPPRESS)
    ap.add_argument('--listener', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sender:
        return run_sender(args.sender)
    if args.listener:
        return run_listener()
    import yaml

    from pt1300_dynamics.ros.node import INPUT_DEPTH

    params = yaml.safe_load(Path(args.params_file).read_text())
    node_params = params['dynamics_node']['ros__parameters']
    if args.max_points is None:
        args.max_points = int(node_params.get('max_points', 50000))
    args.depth = int(node_params.get('input_depth', INPUT_DEPTH))
    env = dict(os.environ, RELIABILITY_DEPTH=str(args.depth))
    if args.fastdds_profile:
        from pt1300_dynamics.ros.process import use_fastdds_profile

        if use_fastdds_profile(env) is None:
            raise SystemExit(
                '--fastdds-profile: Fast DDS is configured otherwise here '
                '(RMW_IMPLEMENTATION or a FASTRTPS/FASTDDS profile variable)'
            )
    else:
        env['PT1300_FASTDDS_PROFILE'] = '0'
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    os.environ.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
        RELIABILITY_DEPTH=str(args.depth),
    )
    import pt1300_dynamics as pt

    robot = pt.load_robot().with_payload(mass=node_params.get('payload_mass', 300.0))
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    started = time.monotonic()
    shm_at_start = _shm()
    node = _start_node(args.params_file, env)
    joint_states = None
    if args.joint_states:
        joint_states = subprocess.Popen(
            [sys.executable, str(REPO / 'bench' / 'monitor_cost.py'), '--publisher']
            + [str(args.joint_states), env['ROS_DOMAIN_ID']],
            env=env,
            stdout=subprocess.DEVNULL,
        )
    client = Client()
    gc.collect()
    gc.freeze()  # the same heap policy as dynamics_node: start-up objects are never walked again
    results = {
        'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
        'machine': _machine(),
    }
    try:
        if not client.wait_matched(timeout=30.0, poll=0.02):
            raise RuntimeError('dynamics_node not discovered')
        client.spin_for(1.0)
        print('load: 1 kHz stream with trajectories, 10 kHz burst ...', flush=True)
        results.update(load_phase(client, node, q, args, env))
        results['alive'] = node.poll() is None
        print('fault: subscriber killed ...', flush=True)
        results['subscriber'] = subscriber_fault(client, q, env)
        print('fault: payload_mass changes while streaming ...', flush=True)
        results['payload'] = payload_fault(client, q, robot)
        results['alive'] = results['alive'] and node.poll() is None
        print('fault: node killed mid-trajectory, restarted ...', flush=True)
        node, results['restart'] = restart_phase(client, node, q, args.params_file, env)
        stop_process(node)
        end = time.monotonic() + 20.0  # the node gone from the graph before the anchor joins
        while client.pub.get_subscription_count() > 0 and time.monotonic() < end:
            client.spin_for(0.05)
        print('anchor: the same stream and burst against a bare rclpy echo node ...', flush=True)
        results['anchor'] = anchor_phase(client, q, args, env)
    finally:
        client.close()
        stop_process(node)
        if joint_states is not None:
            stop_process(joint_states)
        # The killed processes' port segments predate the per-fault snapshots: clean them here.
        results['shm_cleaned_at_end'] = _clean_shm(shm_at_start)
    if args.dump:
        _dump(args.dump, results, client)
    text = report(results, args, time.monotonic() - started)
    Path(args.out).write_text(text)
    print(text)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
