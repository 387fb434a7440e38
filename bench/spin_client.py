"""Helpers shared by the ROS benchmarks: client spinning, stopping node processes, the machine.

The benchmark clients drive their executor with ``spin_once`` loops (the PyPI rclpy's
``spin`` and ``spin_until_future_complete`` hang or slow down with the EventsExecutor).
"""

import os
import platform
import signal
import struct
import subprocess
import time
from pathlib import Path

_STAMP = struct.Struct('<iI')  # header.stamp, after the 4-byte CDR encapsulation header


def cpu_ticks():
    """(steal, total) of the machine's CPU ticks so far (/proc/stat; (0, 0) elsewhere).

    Steal is the time the hypervisor ran something else while this VM wanted a CPU: on a
    shared VM the one number that says how much of a latency tail is the machine's.
    """
    try:
        with open('/proc/stat') as stat:
            fields = [int(v) for v in stat.readline().split()[1:9]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields)


def steal_pct(before, after):
    """Per cent of the CPU time between two :func:`cpu_ticks` that the hypervisor took."""
    total = after[1] - before[1]
    return 100.0 * (after[0] - before[0]) / total if total > 0 else None


def rss_mb(pid='self'):
    """Resident set size of process ``pid``, MB (/proc/<pid>/status); nan if unknown."""
    try:
        with open(f'/proc/{pid}/status') as status:
            for line in status:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


def machine():
    """One line: host, CPUs and their model, kernel, Python, rclpy, the rmw."""
    cpu = 'unknown CPU'
    try:
        with open('/proc/cpuinfo') as info:
            for line in info:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        rclpy_v = version('ros-jazzy-rclpy')
    except PackageNotFoundError:
        rclpy_v = '?'
    return (
        f'{platform.node()}: {os.cpu_count()} CPUs ({cpu}), {platform.system()} '
        f'{platform.release()}, Python {platform.python_version()}, rclpy wheel {rclpy_v}, '
        f'{os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")}'
    )


def _stat():
    """(cpu line's ticks: user nice system idle iowait irq softirq steal, procs_running)."""
    ticks, running = [0] * 8, 0
    try:
        with open('/proc/stat') as stat:
            for line in stat:
                if line.startswith('cpu '):
                    ticks = [int(v) for v in line.split()[1:9]]
                elif line.startswith('procs_running'):
                    running = int(line.split()[1])
    except (OSError, ValueError):
        pass
    return ticks, running


class MachineLoad:
    """The machine's load once a second while something is measured: steal, busy CPUs, others.

    Call it between sends (``now``: time.monotonic()); it samples /proc/stat (CPU ticks and the
    threads runnable at that instant), the CPU time of ``pids`` (the processes of the
    measurement) and that of every process, at most once per ``period``. :meth:`seconds`
    gives, per interval: the hypervisor's share of the CPU time (steal, %, from the ticks),
    the CPUs busy (the CPU time of every process) and how many of them other processes kept
    busy (that of every process but ``pids``). Busy is each process's own, scheduler-measured
    figure, not /proc/stat's busy ticks: those are sampled at the timer tick, which a 1 kHz
    stream's wake-ups can alias with, and on some kernels they read up to 0.7 CPUs more or
    less than the processes used.
    """

    def __init__(self, pids=(), period=1.0):
        self.pids = list(pids)
        self.period = period
        self.samples = []  # (time.time_ns(), ticks, procs_running, [cpu s of each pid], all s)
        self._next = 0.0
        self.loadavg = [_loadavg()]

    def __call__(self, now=None):
        now = time.monotonic() if now is None else now
        if now >= self._next:
            self.sample()
            self._next = now + self.period

    def sample(self):
        ticks, running = _stat()
        cpu = []
        for pid in self.pids:
            try:
                cpu.append(cpu_seconds(pid))
            except (OSError, IndexError, ValueError):
                cpu.append(float('nan'))
        self.samples.append((time.time_ns(), ticks, running, cpu, all_cpu_seconds()))

    def close(self):
        """A last sample and the load average at the end."""
        self.sample()
        self.loadavg.append(_loadavg())
        return self

    def seconds(self):
        """Per interval: (start ns, end ns, steal %, busy CPUs, CPUs busy with other processes,
        runnable threads)."""
        out = []
        for (t0, a, _, c0, all0), (t1, b, r1, c1, all1) in zip(self.samples, self.samples[1:]):
            d = [y - x for x, y in zip(a, b)]
            total = sum(d)
            if total <= 0 or t1 <= t0:
                continue
            span = (t1 - t0) * 1e-9
            # a process that exited inside the interval takes its time with it: at least ours
            ours = sum(y - x for x, y in zip(c0, c1)) / span
            busy = max(ours, (all1 - all0) / span)
            others = busy - ours
            out.append((t0, t1, 100.0 * d[7] / total, busy, others, r1))
        return out

    def summary(self, t0_ns=None, t1_ns=None):
        """Mean steal %, max steal % of a second, mean busy CPUs, mean CPUs of other processes,
        mean runnable threads over the intervals inside [t0_ns, t1_ns]; None if there are none."""
        rows = [
            r
            for r in self.seconds()
            if (t0_ns is None or r[0] >= t0_ns) and (t1_ns is None or r[1] <= t1_ns)
        ]
        if not rows:
            return None
        col = list(zip(*rows))
        mean = [sum(c) / len(c) for c in col]
        return dict(
            steal=mean[2],
            steal_max=max(col[2]),
            busy=mean[3],
            others=mean[4],
            runnable=mean[5],
            seconds=len(rows),
        )


def _loadavg():
    try:
        with open('/proc/loadavg') as f:
            return float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return float('nan')


def all_cpu_seconds():
    """User + system CPU seconds so far of every process alive (:func:`cpu_seconds` of each)."""
    total = 0.0
    for entry in os.scandir('/proc'):
        if entry.name.isdigit():
            try:
                total += cpu_seconds(entry.name)
            except (OSError, IndexError, ValueError):  # exited meanwhile
                continue
    return total


def cpu_seconds(pid='self'):
    """User + system CPU seconds of process ``pid`` so far (/proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


REPO = Path(__file__).resolve().parents[1]


def node_command(params_file, *ros_args):
    """dynamics_node as ``ros2 run pt1300_dynamics dynamics_node`` starts it: the installed
    executable (through the ament index), ``--params-file`` and ``ros_args``."""
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix('pt1300_dynamics'), 'lib', 'pt1300_dynamics', 'dynamics_node')
    return [str(exe), '--ros-args', '--params-file', str(params_file), *ros_args]


def source_first(env):
    """``env`` with this checkout first on PYTHONPATH: the processes started with it run its
    code (the installed copy then gives only the generated msg/srv)."""
    path = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p and p != str(REPO)]
    return dict(env, PYTHONPATH=os.pathsep.join([str(REPO), *path]))


def stop_process(proc):
    """Stop a node process with SIGINT (a clean exit frees its Fast DDS segments), then harder."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait(5)


class SpinOnceClient:
    """Mixin for a bench client with ``executor``, ``node`` and ``pub`` attributes."""

    def spin_for(self, seconds):
        """Serve callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def answer_subscriptions(self):
        """The subscriptions whose publishers :meth:`wait_matched` waits for."""
        return list(self.node.subscriptions)[:2]

    def wait_matched(self, timeout=20.0, poll=0.05):
        """Spin until the node subscribes to ``pub`` and publishes the answer topics."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pub.get_subscription_count() > 0 and all(
                s.get_publisher_count() > 0 for s in self.answer_subscriptions()
            ):
                return True
            self.executor.spin_once(timeout_sec=poll)
        return False


class ArrivalRecorder:
    """Answers kept in their DDS reader and timed by their arrival there, taken in batches.

    A Python subscriber dispatched per message adds its own wake-up to every latency it
    measures (~0.2 ms median and ~2 ms p99 of a bare echo on a 2-core VM) and competes with the
    node for the CPU. This one lives on a node that is in no executor: the
    answers wait in the reader (keep-last ``depth``), and :meth:`take` reads what arrived with
    Fast DDS's reception timestamp, set by its receive thread when the sample reached this
    process: what a controller reading its subscription in its own loop gets.
    """

    DEPTH = 5000  # answers kept between two takes: 50 ms at 10 kHz is ~500
    PERIOD = 0.05  # s between two takes of a stream (:meth:`take_due`)

    def __init__(self, context, msg_type, topic, qos, name):
        import rclpy

        self.node = rclpy.create_node(name, context=context)
        self.subscription = self.node.create_subscription(msg_type, topic, _ignore, qos, raw=True)
        self._type = msg_type
        self._next = 0.0

    def take_due(self, now, on_answer):
        """:meth:`take` if :attr:`PERIOD` has passed since the last one (``now``: monotonic)."""
        if now >= self._next:
            self.take(on_answer)
            self._next = now + self.PERIOD

    def take(self, on_answer):
        """Call ``on_answer(received_ns, data)`` for every answer arrived since the last call."""
        handle, msg_type = self.subscription.handle, self._type
        with handle:
            while True:
                taken = handle.take_message(msg_type, True)
                if taken is None:
                    return
                received = taken[1]['received_timestamp']
                if received <= 0:
                    raise RuntimeError(
                        'this rmw gives no reception timestamps: '
                        'ArrivalRecorder cannot time the answers'
                    )
                on_answer(received, taken[0])

    def destroy(self):
        self.node.destroy_node()


def _ignore(_data):
    """The recorder's subscription callback: never called (its node is in no executor)."""


class RawSetpoints:
    """One-point JointTrajectory setpoints as bytes: a template with stamp and values patched.

    A benchmark client on a 2-core machine that builds and serialises a message object per
    setpoint measures itself as much as the node; this costs a few struct calls.
    """

    def __init__(self, names):
        from rclpy.serialization import serialize_message
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        from pt1300_dynamics.io import cdr

        msg = JointTrajectory(joint_names=list(names))
        msg.points = [
            JointTrajectoryPoint(
                positions=[0.0] * len(names),
                velocities=[0.0] * len(names),
                accelerations=[0.0] * len(names),
            )
        ]
        self._buf = bytearray(serialize_message(msg))
        parsed = cdr.parse_joint_trajectory(bytes(self._buf))
        values = struct.Struct(f'<{len(names)}d')
        # data offsets: the payload's, after the 4-byte encapsulation header
        self._fields = [(4 + int(parsed.starts[0, k]), values) for k in range(3)]

    def message(self, stamp_ns, q, qd, qdd):
        """The serialized setpoint stamped ``stamp_ns`` (ns since the epoch)."""
        buf = self._buf
        _STAMP.pack_into(buf, 4, *divmod(stamp_ns, 1_000_000_000))
        for (start, values), v in zip(self._fields, (q, qd, qdd)):
            values.pack_into(buf, start, *v)
        return bytes(buf)


def stamp_key(data):
    """The header stamp (ns) of a serialized message with a std_msgs/Header first."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec
