"""Helpers shared by the ROS benchmarks: client spinning, stopping node processes, CPU steal.

The benchmark clients drive their executor with ``spin_once`` loops (``spin`` and
``spin_until_future_complete`` misbehave in this rclpy, see shared/ROS2_ON_PYPI.md).
"""

import os
import signal
import struct
import subprocess
import time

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


def cpu_seconds(pid='self'):
    """User + system CPU seconds of process ``pid`` so far (/proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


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
    measures (measured on this 2-core VM: ~0.2 ms median and ~2 ms p99 for a bare echo) and
    competes with the node for the CPU. This one lives on a node that is in no executor: the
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
