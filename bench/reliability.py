"""dynamics_node under load and faults, against the echo in the same run: docs/RELIABILITY.md.

    make reliability       (~7 min; loopback only)

dynamics_node runs in its own process as ``ros2 run`` starts it (the installed executable,
``--params-file``, every other setting its default); so does the echo (bench/echo_node.py: the
node's three answers per setpoint and a trajectory answer of the node's size, from a bare rclpy
node that computes nothing). This process is the controller side: it streams one-point
setpoints on ``joint_trajectory`` and times each answer on ``feedforward/joint_states`` by its
arrival in its reader (Fast DDS's reception timestamp; the answers are taken from the reader
every 50 ms, not dispatched one by one). A planner process sends the multi-point trajectories
while the stream runs and receives their answers (raw).

Phases:

1. **Load**, against the node, then the same against the echo: 60 s at 1 kHz with trajectories
   of 10, 1000 and ``max_points`` points at 1/4, 1/2 and 3/4 of it (the planner has built its
   messages and is matched before the stream begins); 5 s at 10 kHz; 2 s at 1 kHz (recovery).
   The echo answers each trajectory with a message of the size of the node's answer to it.
2. **Faults**, on a new node: a subscriber SIGKILLed while the stream runs; ``payload_mass``
   changed every 50 ms while streaming (each answer must use exactly one payload, and the new
   one once the set is answered); the node SIGKILLed mid-trajectory and restarted.
3. ``make bench-node`` (bench/node_latency.py): the median against the echo, and the node with
   the drive train against the node without it.

Each goal compares the node with the echo measured in this run; the machine's load (the
hypervisor's steal, the CPUs busy, those busy with other processes) is measured once a second
and reported per phase. A goal is called undecided where the machine was too loaded to decide
it (see :data:`NOISY_OTHERS`).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import gc
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import echo_node
import numpy as np
from domain_ids import pick_domain_id
from spin_client import (
    ArrivalRecorder,
    MachineLoad,
    RawSetpoints,
    SpinOnceClient,
    cpu_seconds,
    machine,
    node_command,
    rss_mb,
    source_first,
    stamp_key,
    stop_process,
)

REPO = Path(__file__).resolve().parents[1]
NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
# node - echo (or node / echo) limits of the goals; rss_mb is the node's own growth
GOALS = dict(p99_ms=0.5, cpu_ratio=1.2, recovery_ms=50.0, rss_mb=5.0, stall_ms=10.0, median_ms=0.3)
GOAL_DRIVE_MS = 0.05  # bench-node: node with the drive train - node without, median
LOW_STEAL = 1.0  # %: the seconds whose p99 decides the p99 goal
MIN_LOW_STEAL_S = 10  # seconds below LOW_STEAL each stream needs for that goal to be decided
# Other processes keeping this many CPUs busy on average make a latency goal undecided here.
NOISY_OTHERS = 0.5
RECOVERY_RUN = 20  # answers in a row within the threshold: the backlog is drained
TRAJECTORY_LEAD_NS = 100_000_000  # a trajectory's stamp: its send time + this (a future start)


def _qos(depth=None):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    if depth is None:
        depth = int(os.environ['RELIABILITY_DEPTH'])  # the node's input_depth, set by main()
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def trajectory_bytes(q, n):
    """:func:`_trajectory_msg` serialized (with the numpy codec: 50 000 points in milliseconds)."""
    from pt1300_dynamics.io import cdr

    t = np.arange(n) * 1e-3
    s = 0.5 - 0.5 * np.cos(np.pi * t / max(t[-1], 1e-3))
    rows = np.asarray(q) + s[:, None] * np.array([0.2, 0.1, 0.05, 0.3])
    sec, nanosec = np.divmod(np.arange(n, dtype=np.int64) * 1_000_000, 1_000_000_000)
    none = np.empty((n, 0))
    return cdr.build_joint_trajectory(0, 0, '', NAMES, sec, nanosec, rows, none, none, none)


def _trajectory_msg(q, n, stamp_sec=0):
    """A positions-only JointTrajectory of ``n`` points 1 ms apart from ``q``, ending at rest."""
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


# ------------------------------------------------------------------------------ child processes
def run_sender(plan):
    """Child process: publish the multi-point trajectories at the planned times (s from t0).

    The planner's side: it sends the trajectories and receives their answers (raw), while the
    controller process streams setpoints; so a max_points answer (8 MB) lands here, not in the
    stream's measuring loop. Builds and serializes its messages, waits for the node, prints
    ``ready`` and reads t0 (a ``time.time()``) from stdin: its start-up is over before the
    measured stream begins. Each trajectory is stamped at its send with a start just ahead
    (a stamp that ends in the past is refused); its answer carries the stamp. At the end,
    prints per trajectory ``answer <points> <send ns> <receive ns or -1> <answer points>
    <4 field widths>``.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from trajectory_msgs.msg import JointTrajectory

    import pt1300_dynamics as pt
    from pt1300_dynamics.io import cdr

    rclpy.init()
    node = rclpy.create_node('reliability_trajectories')
    pub = node.create_publisher(JointTrajectory, 'joint_trajectory', _qos())
    answers = {}  # stamp ns -> (receive ns, bytes)

    def on_answer(data):
        answers.setdefault(stamp_key(data), (time.time_ns(), data))

    node.create_subscription(JointTrajectory, 'feedforward/trajectory', on_answer, _qos(), raw=True)
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q
    # Serialized now: publishing bytes costs this process only the copy into DDS, not the
    # serialization of 50 000 points inside the measured window.
    items = []
    for part in plan.split(','):
        at, n = part.split(':')
        items.append((float(at), int(n), trajectory_bytes(q, int(n))))
    end = time.monotonic() + 20.0
    while (
        pub.get_subscription_count() == 0 or node.count_publishers('feedforward/trajectory') == 0
    ) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    print('ready', flush=True)
    t0 = float(sys.stdin.readline())
    sent = []
    for at, n, data in items:
        while time.time() < t0 + at:
            executor.spin_once(timeout_sec=max(0.0, min(0.05, t0 + at - time.time())))
        now = time.time_ns()
        stamp = now + TRAJECTORY_LEAD_NS
        pub.publish(cdr.with_stamp(data, *divmod(stamp, 1_000_000_000)))
        sent.append((n, now, stamp))
    end = time.monotonic() + 10.0
    while len(answers) < len(sent) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    for n, ns, stamp in sent:
        got, data = answers.get(stamp, (-1, None))
        shape = [0] * 5
        if data is not None:
            parsed = cdr.parse_joint_trajectory(data)
            shape = [len(parsed)] + [w if w is not None else -1 for w in parsed.widths]
        print(f'answer {n} {ns} {got} ' + ' '.join(map(str, shape)), flush=True)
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


# ------------------------------------------------------------------------------ the client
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
        # stamp ns -> (arrival ns, the JointState bytes). Raw both ways, so that this process
        # measures the node and not its own message objects: the stamp is read with struct,
        # the effort when needed.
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
        self.late = 0  # times the stream fell behind its own schedule by more than 50 ms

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
                    self.late += 1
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

    def wait_gone(self, timeout=20.0):
        """Until nothing subscribes to ``joint_trajectory`` (a stopped process left the graph)."""
        end = time.monotonic() + timeout
        while self.pub.get_subscription_count() > 0 and time.monotonic() < end:
            self.spin_for(0.05)

    def close(self):
        import rclpy

        self.executor.shutdown()
        self.recorder.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


def latencies(client, sent):
    """Latency ms of every setpoint of ``sent`` (nan where it was never answered), in order."""
    answers = client.answers
    return np.array([(answers[s][0] - s) * 1e-6 if s in answers else np.nan for s in sent])


def _ms(x, p):
    x = np.asarray(x, float)
    x = x[~np.isnan(x)]
    return float(np.percentile(x, p)) if len(x) else float('nan')


def _start_node(params, env, extra=()):
    return subprocess.Popen(node_command(params, '--log-level', 'warn', *extra), env=env)


# ------------------------------------------------------------------------------ load phase
def _schedule(args):
    """(send time s, points) of the trajectories: at 1/4, 1/2, 3/4 of the stream."""
    return [(args.seconds * f, n) for f, n in ((0.25, 10), (0.5, 1000), (0.75, args.max_points))]


def start_sender(schedule, env):
    """The trajectory sender of ``schedule`` [(s from t0, points)], started and ready (messages
    built, node matched); :func:`go` gives it t0."""
    plan = ','.join(f'{at}:{n}' for at, n in schedule)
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


def go(client, sender):
    """Start ``sender``'s schedule 0.2 s from now, once its discovery settled; t0 (time.time())."""
    client.spin_for(1.0)
    t0 = time.time() + 0.2
    sender.stdin.write(f'{t0!r}\n')
    sender.stdin.flush()
    client.spin_for(max(0.0, t0 - time.time()))
    return t0


def sender_answers(sender, sent, lat):
    """The sender's trajectories once it is done: round trip, answer size, and the stream's
    largest latency (stall), p99 and drops from each send to 10 ms after its answer arrived.

    ``sent``: the stream's send stamps (ns), ``lat``: their latencies (ms, nan: dropped).
    """
    sent = np.asarray(sent, np.int64)
    out = []
    for line in sender.stdout.read().splitlines():
        if line.startswith('answer '):
            n, sent_ns, got_ns, *shape = map(int, line.split()[1:])
            end_ns = (got_ns if got_ns >= 0 else sent_ns + 5_000_000_000) + 10_000_000
            window = (sent >= sent_ns) & (sent <= end_ns)
            out.append(
                dict(
                    points=n,
                    round_trip_ms=(got_ns - sent_ns) * 1e-6 if got_ns >= 0 else None,
                    answer=(shape[0], tuple(shape[1:])) if got_ns >= 0 else None,
                    stall_ms=_ms(lat[window], 100),
                    window_p99_ms=_ms(lat[window], 99),
                    window_dropped=int(np.isnan(lat[window]).sum()),
                    window=window,
                )
            )
    sender.wait(30)
    return out


def load_phase(client, proc, q, args, env):
    """The 1 kHz stream with trajectories, the 10 kHz burst and the 2 s after it, on ``proc``.

    Returns the figures (see the keys) and, under ``raw``, what the recovery is computed from.
    """
    schedule = _schedule(args)
    sender = start_sender(schedule, env)
    t0 = go(client, sender)
    pid = proc.pid
    load = MachineLoad([pid, os.getpid(), sender.pid])
    track = []  # (time.time_ns(), RSS MB, CPU s) of the process once a second
    next_track = [0.0]

    def every(now):
        load(now)
        if now >= next_track[0]:
            track.append((time.time_ns(), rss_mb(pid), cpu_seconds(pid)))
            next_track[0] = now + 1.0

    late0 = client.late
    sent = client.stream(q, 1000.0, args.seconds, every=every)
    every(float('inf'))
    load.close()
    client.spin_for(0.5)  # the answers still on their way to the last setpoints sent
    lat = latencies(client, sent)
    answered = ~np.isnan(lat)
    sent_a = np.array(sent, np.int64)
    t_rel = sent_a * 1e-9 - t0
    out = dict(
        sent=len(sent),
        answered=int(answered.sum()),
        dropped=int((~answered).sum()),
        lost_at=[round(float(t), 3) for t in t_rel[~answered][:5]],
        median=_ms(lat, 50),
        p99=_ms(lat, 99),
        max=_ms(lat, 100),
        late=client.late - late0,
        load=load.summary(),
        loadavg=load.loadavg,
    )
    # p99 of the seconds with almost no steal: what the process does, not what the hypervisor did
    secs = load.seconds()
    edges = np.array([s[0] for s in secs], np.int64)
    ends = np.array([s[1] for s in secs], np.int64)
    steal = np.array([s[2] for s in secs])
    k = np.searchsorted(edges, sent_a, side='right') - 1
    inside = (k >= 0) & (sent_a < ends[np.clip(k, 0, len(ends) - 1)]) if len(secs) else k < -1
    low = inside.copy()
    low[inside] = steal[k[inside]] < LOW_STEAL
    out['low_steal_s'] = int((steal < LOW_STEAL).sum())
    out['low_steal_p99'] = _ms(lat[low], 99)
    # the stream before the first trajectory: CPU per setpoint and RSS of the stream alone
    track = np.array(track)
    rel = track[:, 0] * 1e-9 - t0
    quiet = track[(rel >= 1.0) & (rel <= schedule[0][0] - 0.5)]
    if len(quiet) >= 2:
        n = int(np.sum(answered & (sent_a >= quiet[0, 0]) & (sent_a < quiet[-1, 0])))
        out['cpu_us'] = 1e6 * (quiet[-1, 2] - quiet[0, 2]) / max(n, 1)
        out['rss_steady'] = quiet[-1, 1] - quiet[0, 1]
    else:
        out['cpu_us'] = out['rss_steady'] = None
    out['cpu_us_all'] = 1e6 * (track[-1, 2] - track[0, 2]) / max(int(answered.sum()), 1)
    out['cpu_pct'] = (
        100.0 * (track[-1, 2] - track[0, 2]) / max((track[-1, 0] - track[0, 0]) * 1e-9, 1e-9)
    )
    out['rss0'], out['rss1'], out['rss_peak'] = track[0, 1], track[-1, 1], float(track[:, 1].max())
    tail = track[rel >= schedule[-1][0] + 5.0]
    out['rss_tail'] = tail[-1, 1] - tail[0, 1] if len(tail) > 1 else None
    # the trajectories: round trip, answer size, and the stream's largest stall meanwhile
    out['trajectories'] = sender_answers(sender, sent, lat)
    for t in out['trajectories']:
        del t['window']
    # without the 2 s after each trajectory: what the stream is on its own
    calm = np.ones(len(sent), bool)
    for at, _ in schedule:
        calm &= ~((t_rel > at - 0.1) & (t_rel < at + 2.0))
    out['calm_p99'] = _ms(lat[calm], 99)
    out['calm_median'] = _ms(lat[calm], 50)
    out.update(burst_phase(client, q, args, pid))
    out['rss_after_burst'] = rss_mb(pid)
    return out


def burst_phase(client, q, args, pid):
    """The 10 kHz burst, then 2 s at 1 kHz: what was answered, and what the recovery needs."""
    cpu0, wall0 = cpu_seconds(pid), time.monotonic()
    load = MachineLoad([pid, os.getpid()])
    burst = client.stream(q, 10000.0, args.burst_seconds, every=load)
    cpu_pct = 100.0 * (cpu_seconds(pid) - cpu0) / (time.monotonic() - wall0)
    burst_end = time.time_ns()
    after = client.stream(q, 1000.0, 2.0, every=load)
    load.close()
    client.spin_for(0.5)
    lat_b, lat_a = latencies(client, burst), latencies(client, after)
    return dict(
        burst=dict(
            sent=len(burst),
            answered=int((~np.isnan(lat_b)).sum()),
            dropped=int(np.isnan(lat_b).sum()),
            rate=len(burst) / args.burst_seconds,
            median=_ms(lat_b, 50),
            p99=_ms(lat_b, 99),
            max=_ms(lat_b, 100),
            cpu_pct=cpu_pct,
        ),
        after=dict(
            sent=len(after),
            dropped=int(np.isnan(lat_a).sum()),
            median=_ms(lat_a, 50),
            p99=_ms(lat_a, 99),
            max=_ms(lat_a, 100),
        ),
        burst_load=load.summary(),
        raw=dict(after=after, after_lat=lat_a.tolist(), burst_end=burst_end),
    )


def recovery_ms(raw, within_ms, run=RECOVERY_RUN):
    """ms from the burst's end to the send of the first of ``run`` answers in a row, each within
    ``within_ms``; None if that never happened in the 2 s after the burst."""
    ok = np.nan_to_num(np.array(raw['after_lat']), nan=np.inf) <= within_ms
    for i in range(len(ok) - run + 1):
        if ok[i : i + run].all():
            return (raw['after'][i] - raw['burst_end']) * 1e-6
    return None


# ------------------------------------------------------------------------------ faults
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
    lat_b, lat_a = latencies(client, before), latencies(client, after)
    lat_f = latencies(client, [s for s in after if s - kill_ns < 500_000_000])
    return dict(
        before_dropped=int(np.isnan(lat_b).sum()),
        before_p99=_ms(lat_b, 99),
        after_sent=len(after),
        after_dropped=int(np.isnan(lat_a).sum()),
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


def payload_fault(client, q, robot, drive):
    from pt1300_dynamics.core.drive import joint_torques

    masses = [300.0, 50.0, 800.0, 0.0, 1200.0]
    qd, qdd = (0.1,) * 4, (0.5,) * 4
    want = {
        m: np.array(joint_torques(robot, q, qd, qdd, payload_mass=m, drive=drive).total)
        for m in masses
    }
    changes = []  # (time the set was sent, time its response arrived, mass)
    state = {'next': time.monotonic() + 0.05, 'i': 0, 'future': None}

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
    client.pub.publish(_trajectory_msg(q, 5000))  # stamp zero: 5 s of playback from now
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


# ------------------------------------------------------------------------------ bench-node
def bench_node(args, env):
    """bench/node_latency.py in a process of its own: its JSON, or None if it failed."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'bench_node.json'
        cmd = [
            sys.executable,
            str(REPO / 'bench' / 'node_latency.py'),
            '--params-file',
            str(args.params_file),
            '--rounds',
            str(args.bench_node_rounds),
            '--json',
            str(path),
        ]
        done = subprocess.run(cmd, env=env)
        if done.returncode != 0 or not path.exists():
            return None
        return json.loads(path.read_text())


# ------------------------------------------------------------------------------ report
def _verdict(ok, noisy=''):
    if ok is None:
        return '**undecided**' + (f' ({noisy})' if noisy else '')
    if noisy:
        return f'{"met" if ok else "not met"}, **undecided**: {noisy}'
    return 'met' if ok else '**not met**'


def _noise(*phases, echo=None):
    """Why a comparison of ``phases`` [(name, load phase dict)] is not to be decided, or ''.

    The machine decided it where other processes kept :data:`NOISY_OTHERS` CPUs busy, the
    client fell behind, or ``echo`` (the echo's phase), computing nothing, dropped setpoints.
    """
    why = []
    others = max(((ph.get('load') or {}).get('others', 0.0), name) for name, ph in phases)
    if others[0] >= NOISY_OTHERS:
        why.append(f'other processes kept {others[0]:.2f} CPUs busy (the {others[1]})')
    late = sum(ph.get('late', 0) for _, ph in phases)
    if late:
        why.append(f'the client fell behind {late}x')
    if echo is not None and echo.get('dropped'):
        why.append(
            f'the echo dropped {100.0 * echo["dropped"] / echo["sent"]:.0f} % of its setpoints'
        )
    return ', '.join(why)


def _f(x, fmt='.3f', unit=' ms'):
    return 'n/a' if x is None or (isinstance(x, float) and np.isnan(x)) else f'{x:{fmt}}{unit}'


def _largest(phase):
    """The trajectory record of the largest trajectory of a load phase."""
    return max(phase['trajectories'], key=lambda t: t['points']) if phase['trajectories'] else {}


def goals(r, args):
    """[(goal, node, echo, verdict)] rows of the goals table."""
    nd, ec = r['node'], r['echo']
    noise = _noise(("node's stream", nd), ("echo's stream", ec), echo=ec)
    rows = []
    lost = nd['dropped']
    rows.append(
        (
            f'nothing lost at 1 kHz ({args.seconds:g} s, with trajectories)',
            f'{lost} of {nd["sent"]} setpoints dropped'
            + (f' (sent at {", ".join(f"{x:g}" for x in nd["lost_at"])} s)' if lost else '')
            + f'; alive: {r["alive"]}',
            f'{ec["dropped"]} of {ec["sent"]} dropped',
            _verdict(lost == 0 and r['alive'], noise),
        )
    )
    d_low = nd['low_steal_p99'] - ec['low_steal_p99']
    if min(nd['low_steal_s'], ec['low_steal_s']) >= MIN_LOW_STEAL_S:
        verdict = _verdict(d_low <= GOALS['p99_ms'], noise)
    else:
        verdict = _verdict(None, f'fewer than {MIN_LOW_STEAL_S} s with < {LOW_STEAL:g} % steal')
    rows.append(
        (
            f'p99 <= echo + {GOALS["p99_ms"]:g} ms, seconds with < {LOW_STEAL:g} % steal (decides)',
            f'{_f(nd["low_steal_p99"])} ({nd["low_steal_s"]} s); {d_low:+.3f} ms',
            f'{_f(ec["low_steal_p99"])} ({ec["low_steal_s"]} s)',
            verdict,
        )
    )
    d_all = nd['p99'] - ec['p99']
    rows.append(
        (
            f'p99 <= echo + {GOALS["p99_ms"]:g} ms, whole stream',
            f'{_f(nd["p99"])} (median {_f(nd["median"])}, max {_f(nd["max"], ".1f")}); '
            f'{d_all:+.3f} ms',
            f'{_f(ec["p99"])} (median {_f(ec["median"])}, max {_f(ec["max"], ".1f")})',
            ('met' if d_all <= GOALS['p99_ms'] else 'not met') + ' (reported, not deciding)',
        )
    )
    if nd['cpu_us'] and ec['cpu_us']:
        ratio = nd['cpu_us'] / ec['cpu_us']
        rows.append(
            (
                f"CPU time per answered setpoint <= {GOALS['cpu_ratio']:g}x the echo's (the "
                'stream before the first trajectory)',
                f'{nd["cpu_us"]:.0f} us ({ratio:.2f}x); whole stream {nd["cpu_us_all"]:.0f} us',
                f'{ec["cpu_us"]:.0f} us; whole stream {ec["cpu_us_all"]:.0f} us',
                _verdict(ratio <= GOALS['cpu_ratio'], noise),
            )
        )
    threshold = max(2.0, nd['calm_p99'], ec['calm_p99'])
    rec_n = recovery_ms(nd['raw'], threshold)
    rec_e = recovery_ms(ec['raw'], threshold)
    ok = None if rec_n is None or rec_e is None else rec_n <= rec_e + GOALS['recovery_ms']
    if rec_n is None and rec_e is not None:
        ok = False
    rows.append(
        (
            f'recovery after the {args.burst_seconds:g} s 10 kHz burst <= echo + '
            f'{GOALS["recovery_ms"]:g} ms ({RECOVERY_RUN} answers in a row within '
            f'{threshold:.2f} ms)',
            f'{_f(rec_n, ".1f")}; burst: {nd["burst"]["answered"]} of {nd["burst"]["sent"]} '
            'answered',
            f'{_f(rec_e, ".1f")}; burst: {ec["burst"]["answered"]} of {ec["burst"]["sent"]} '
            'answered',
            _verdict(
                ok,
                _noise(
                    ("node's burst", {'load': nd['burst_load']}),
                    ("echo's burst", {'load': ec['burst_load']}),
                    echo=ec,
                ),
            ),
        )
    )
    growth = nd['rss1'] - nd['rss0']
    rows.append(
        (
            f'RSS growth <= {GOALS["rss_mb"]:g} MB over the {args.seconds:g} s stream (default '
            'settings)',
            f'{nd["rss0"]:.1f} -> {nd["rss1"]:.1f} MB ({growth:+.1f} MB, peak '
            f'{nd["rss_peak"]:.1f}; stream alone {_f(nd["rss_steady"], "+.1f", " MB")}, from 5 s '
            f'after the largest trajectory {_f(nd["rss_tail"], "+.1f", " MB")})',
            f'{ec["rss1"] - ec["rss0"]:+.1f} MB',
            _verdict(growth <= GOALS['rss_mb'], noise),
        )
    )
    tn, te = _largest(nd), _largest(ec)
    if tn and te:
        d = tn['stall_ms'] - te['stall_ms']
        rows.append(
            (
                f'largest stall while a {tn["points"]}-point trajectory is answered <= echo + '
                f'{GOALS["stall_ms"]:g} ms',
                f'{_f(tn["stall_ms"], ".1f")} ({d:+.1f} ms); answered in '
                f'{_f(tn["round_trip_ms"], ".0f")}',
                f'{_f(te["stall_ms"], ".1f")}; answered in {_f(te["round_trip_ms"], ".0f")}',
                _verdict(d <= GOALS['stall_ms'], noise),
            )
        )
    bn = r.get('bench_node')
    if bn:
        for goal, diffs, med, ok in bn['verdicts']:
            rows.append(
                (
                    f'`make bench-node`: {goal}',
                    f'{med:+.3f} ms (rounds: ' + ', '.join(f'{x:+.3f}' for x in diffs) + ')',
                    '',
                    _verdict(ok, bn['noise']),
                )
            )
    return rows


def _phase_rows(name, ph):
    b, a = ph['burst'], ph['after']
    return [
        f'| {name}, 1 kHz, with trajectories | {ph["sent"]} | {ph["answered"]} | {ph["dropped"]} '
        f'| {ph["median"]:.3f} | {ph["p99"]:.3f} | {ph["max"]:.2f} | {ph["cpu_pct"]:.0f} % |',
        f'| {name}, same without the 2 s after each trajectory | | | | '
        f'{ph["calm_median"]:.3f} | {ph["calm_p99"]:.3f} | | |',
        f'| {name}, 10 kHz burst | {b["sent"]} | {b["answered"]} | {b["dropped"]} | '
        f'{b["median"]:.3f} | {b["p99"]:.3f} | {b["max"]:.2f} | {b["cpu_pct"]:.0f} % |',
        f'| {name}, 1 kHz after the burst | {a["sent"]} | {a["sent"] - a["dropped"]} | '
        f'{a["dropped"]} | {a["median"]:.3f} | {a["p99"]:.3f} | {a["max"]:.2f} | |',
    ]


def report(r, args, elapsed):
    nd, ec = r['node'], r['echo']
    sub, pay, rst = r['subscriber'], r['payload'], r['restart']
    lines = [
        '# dynamics_node reliability, against the echo in the same run',
        '',
        f'Generated by `make reliability` (bench/reliability.py) on {r["date"]}, in '
        f'{elapsed:.0f} s. Machine: {r["machine"]}.'
        + (
            f' /joint_states at 1 kHz from a process of its own for the first '
            f'{args.joint_states:g} s of each load phase, monitored by the node '
            '(docs/MONITORING.md).'
            if args.joint_states
            else ''
        ),
        '',
        f'The node as `ros2 run` starts it (`{args.params_file}`, every other setting its '
        'default: EventsExecutor, its Fast DDS profile, input depth '
        f"{args.depth}); the echo: bench/echo_node.py (the node's three answers per setpoint "
        'and trajectory answers of its size, from a bare rclpy node that computes nothing), on '
        "the node's Fast DDS profile and depth. Loopback only. The stream's latency is the "
        "setpoint's send to its answer's arrival in the client's reader; a setpoint never "
        'answered is dropped. The machine is shared: its load is measured once a second (steal: '
        "the hypervisor's share of the CPU time; busy: CPUs busy; others: CPUs busy with "
        f'processes other than the ones measured). A goal is undecided where the machine decided '
        f'it: other processes kept {NOISY_OTHERS:g} CPUs or more busy, the client fell behind, or '
        'the echo, computing nothing, dropped setpoints.',
        '',
        '## Goals',
        '',
        '| goal | node | echo | verdict |',
        '|---|---|---|---|',
    ]
    lines += [f'| {g} | {n} | {e} | {v} |' for g, n, e, v in goals(r, args)]
    lines += [
        '',
        '## Load per phase',
        '',
        '| phase | steal | steal, worst second | CPUs busy | CPUs busy with others | runnable '
        'threads | load average |',
        '|---|---|---|---|---|---|---|',
    ]
    for name, ld, avg in (
        ("node's stream", nd['load'], nd['loadavg']),
        ("node's burst", nd['burst_load'], None),
        ("echo's stream", ec['load'], ec['loadavg']),
        ("echo's burst", ec['burst_load'], None),
    ):
        if ld:
            lines.append(
                f'| {name} | {ld["steal"]:.1f} % | {ld["steal_max"]:.0f} % | {ld["busy"]:.2f} | '
                f'{ld["others"]:.2f} | {ld["runnable"]:.1f} | '
                + (' -> '.join(f'{v:.2f}' for v in avg) if avg else '')
                + ' |'
            )
    lines += [
        '',
        '## Streams',
        '',
        '| phase | sent | answered | dropped | median ms | p99 ms | max ms | CPU |',
        '|---|---|---|---|---|---|---|---|',
        *_phase_rows('node', nd),
        *_phase_rows('echo', ec),
        '',
        'Trajectories sent during the 1 kHz stream (send -> answer received by the planner; '
        "the stream's largest latency and its p99 from the send to 10 ms after the answer):",
        '',
        '| points | node: answered in | answer (points, widths) | stall | p99 | echo: answered in '
        '| stall | p99 |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for tn, te in zip(nd['trajectories'], ec['trajectories']):
        lines.append(
            f'| {tn["points"]} | {_f(tn["round_trip_ms"], ".1f")} | '
            + (f'{tn["answer"][0]}, {list(tn["answer"][1])}' if tn['answer'] else 'NOT ANSWERED')
            + f' | {_f(tn["stall_ms"], ".1f")} | {_f(tn["window_p99_ms"], ".2f")} | '
            f'{_f(te["round_trip_ms"], ".1f")} | {_f(te["stall_ms"], ".1f")} | '
            f'{_f(te["window_p99_ms"], ".2f")} |'
        )
    listener = 'a 3 s lease' if r['profile'] else 'Fast DDS defaults: a 20 s lease'
    lines += [
        '',
        '## Faults (the node)',
        '',
        f'* **Subscriber SIGKILLed** while the stream runs: before {sub["before_dropped"]} '
        f'dropped (p99 {sub["before_p99"]:.3f} ms); after the kill {sub["after_dropped"]} of '
        f'{sub["after_sent"]} dropped, p99 {sub["after_p99"]:.3f} ms, max '
        f'{sub["after_max"]:.2f} ms (first 500 ms: max {sub["first_500ms_max"]:.2f} ms); the '
        f"listener, on the node's Fast DDS settings ({listener}), unmatched "
        + (
            f'{sub["unmatched_s"]:.1f} s after the kill'
            if sub['unmatched_s'] is not None
            else 'not within 30 s'
        )
        + f'; {sub["shm_cleaned"]} stale shared-memory entries removed.',
        f'* **payload_mass set every 50 ms while streaming at 1 kHz** ({pay["sets"]} sets of '
        f'the {PAYLOAD_SETS} the 5 s allow, {pay["answered"]} answers, {pay["dropped"]} '
        f'dropped): answers whose torque matches no single payload {pay["not_one_payload"]}; '
        'answers to setpoints sent after a set was acknowledged that still used the old '
        f'payload {pay["stale_after_set"]} ({_verdict(_payload_met(pay))}'
        + (
            ''
            if pay['sets'] >= PAYLOAD_SETS // 2
            else ': a set request went unanswered, so the next one was never sent'
        )
        + ').',
        '* **Node SIGKILLed mid-trajectory and restarted**: first answer '
        + (f'{rst["first_answer_ms"]:.0f} ms' if rst['first_answer_ms'] is not None else 'NEVER')
        + ' after the new process started (Python start-up, imports, robot load and warm-up, '
        f'discovery); {rst["shm_cleaned"]} shared-memory entries of the killed process removed '
        f'at once, {r["shm_cleaned_at_end"]} stale entries of this run at the end.',
        '* Bad robot configs are refused at start-up with the field named and a non-zero exit: '
        'test/test_faults_node.py (in `make test`).',
    ]
    bn = r.get('bench_node')
    if bn:
        lines += ['', '## `make bench-node`', '', '```', bn['text'], '```']
    elif r.get('bench_node_skipped'):
        lines += ['', '`make bench-node`: not run (--no-bench-node).']
    else:
        lines += ['', '`make bench-node`: FAILED (see its output).']
    return '\n'.join(lines) + '\n'


# ------------------------------------------------------------------------------ main
@contextlib.contextmanager
def joint_states_source(args, env):
    """/joint_states at 1 kHz from a process of its own for ``args.joint_states`` s (0: none)."""
    if not args.joint_states:
        yield
        return
    proc = subprocess.Popen(
        [sys.executable, str(REPO / 'bench' / 'monitor_cost.py'), '--publisher']
        + [str(args.joint_states), env['ROS_DOMAIN_ID']],
        env=env,
        stdout=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        stop_process(proc)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--burst-seconds', type=float, default=5.0)
    ap.add_argument(
        '--max-points',
        type=int,
        default=None,
        help='largest trajectory sent (default: max_points of the params file)',
    )
    ap.add_argument('--bench-node-rounds', type=int, default=3)
    ap.add_argument('--no-bench-node', action='store_true', help='skip make bench-node')
    ap.add_argument('--out', default=str(REPO / 'docs' / 'RELIABILITY.md'))
    ap.add_argument('--json', metavar='PATH', help='also write the figures as JSON')
    ap.add_argument(
        '--joint-states',
        type=float,
        default=0.0,
        metavar='S',
        help="also publish /joint_states at 1 kHz for the first S s of the node's and the "
        "echo's load phase (bench/monitor_cost.py), which the node monitors",
    )
    ap.add_argument('--sender', help=argparse.SUPPRESS)
    ap.add_argument('--listener', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sender:
        return run_sender(args.sender)
    if args.listener:
        return run_listener()
    import yaml

    from pt1300_dynamics.ros import parameters, process

    params = yaml.safe_load(Path(args.params_file).read_text())
    node_params = params['dynamics_node']['ros__parameters']
    if args.max_points is None:
        args.max_points = int(
            node_params.get('max_points', parameters.by_name('max_points').default)
        )
    args.depth = int(node_params.get('input_depth', parameters.by_name('input_depth').default))
    drive = bool(node_params.get('include_drive', parameters.by_name('include_drive').default))
    env = source_first(dict(os.environ, RELIABILITY_DEPTH=str(args.depth)))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    os.environ.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
        RELIABILITY_DEPTH=str(args.depth),
    )
    # The node applies its Fast DDS profile itself; the echo, the planner and the listener run
    # on the same settings.
    peer_env = dict(env)
    profile = process.use_fastdds_profile(peer_env)
    import pt1300_dynamics as pt

    robot = pt.load_robot().with_payload(mass=node_params.get('payload_mass', 300.0))
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    started = time.monotonic()
    shm_at_start = _shm()
    client = Client()
    gc.collect()
    gc.freeze()  # start-up objects are never walked again by this process's collector
    results = {
        'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
        'machine': machine(),
        'profile': profile,
    }
    node = None
    try:
        print('node: 1 kHz stream with trajectories, 10 kHz burst ...', flush=True)
        node = _start_node(args.params_file, env)
        if not client.wait_matched(timeout=30.0, poll=0.02):
            raise RuntimeError('dynamics_node not discovered')
        client.spin_for(1.0)
        with joint_states_source(args, peer_env):
            results['node'] = load_phase(client, node, q, args, peer_env)
        results['alive'] = node.poll() is None
        stop_process(node)
        client.wait_gone()
        print('echo: the same stream, trajectories and burst ...', flush=True)
        answers = {t['points']: t['answer'] for t in results['node']['trajectories'] if t['answer']}
        echo = subprocess.Popen(echo_node.command('events', args.depth, answers), env=peer_env)
        try:
            if not client.wait_matched(timeout=30.0, poll=0.02):
                raise RuntimeError('echo not discovered')
            client.spin_for(1.0)
            with joint_states_source(args, peer_env):
                results['echo'] = load_phase(client, echo, q, args, peer_env)
        finally:
            stop_process(echo)
        client.wait_gone()
        print('faults: subscriber killed, payload_mass changes, node killed ...', flush=True)
        node = _start_node(args.params_file, env)
        if not client.wait_matched(timeout=30.0, poll=0.02):
            raise RuntimeError('dynamics_node not discovered')
        client.spin_for(1.0)
        results['subscriber'] = subscriber_fault(client, q, peer_env)
        results['payload'] = payload_fault(client, q, robot, drive)
        results['alive'] = results['alive'] and node.poll() is None
        node, results['restart'] = restart_phase(client, node, q, args.params_file, env)
    finally:
        if node is not None:
            stop_process(node)
        client.close()
        # The killed processes' port segments predate the per-fault snapshots: clean them here.
        results['shm_cleaned_at_end'] = _clean_shm(shm_at_start)
    if args.no_bench_node:
        results['bench_node_skipped'] = True
    else:
        print('make bench-node ...', flush=True)
        results['bench_node'] = bench_node(args, dict(os.environ))
    text = report(results, args, time.monotonic() - started)
    Path(args.out).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps(results, default=str))
    print(text)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
