"""The benchmarks' own parts, checked: answer timing on real rclpy, the echo, the load, the
recovery, and the switches that turn the node's process workarounds off.

make reliability and make bench-node time each answer by its arrival in the client's reader
(Fast DDS's reception timestamp) rather than by a Python callback per message: the latency
goals depend on that timestamp being the arrival, on this machine's clock, of each message.
The echo must answer with the node's sizes, and a workaround switched off must be off.
"""

import sys
import time
from pathlib import Path

from ros_fixtures import DOMAIN_ID, requires_ros

pytestmark = requires_ros
REPO = Path(__file__).resolve().parents[1]

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))


def test_arrival_recorder_times_each_answer_by_its_arrival():
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from spin_client import ArrivalRecorder, stamp_key

    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE
    )
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    try:
        node = rclpy.create_node('arrival_sender', context=context)
        pub = node.create_publisher(JointState, 'arrival_check', qos)
        recorder = ArrivalRecorder(context, JointState, 'arrival_check', qos, 'arrival_reader')
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.01)
        sent = []
        for k in range(20):
            msg = JointState()
            ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            pub.publish(msg)
            sent.append(ns)
            time.sleep(0.02 if k == 9 else 0.001)  # a gap: arrivals follow the sends
        time.sleep(0.2)
        taken_at = time.time_ns()
        got = {}
        recorder.take(lambda received, data: got.setdefault(stamp_key(data), received))
        assert sorted(got) == sent  # each answer once, none lost (depth 100), keyed by stamp
        arrival = [got[s] for s in sent]
        assert all(s <= a <= taken_at for s, a in zip(sent, arrival))  # not the take's time
        assert arrival[10] - arrival[9] >= 15_000_000  # the 20 ms gap is in the arrivals
        more = []
        recorder.take(lambda received, data: more.append(received))
        assert more == []  # taken once
        recorder.destroy()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_echo_reads_a_trajectorys_point_count_as_the_codec_does():
    import numpy as np
    from echo_node import point_count

    from pt1300_dynamics.io import cdr

    for n in (1, 2, 5, 1000):
        for frame_id in ('', 'a', 'abc', 'base_link'):
            for names in (['j1'], ['joint_1', 'j2', 'joint_three']):
                k = len(names)
                data = cdr.build_joint_trajectory(
                    1, 2, frame_id, names, np.zeros(n, int), np.zeros(n, int),
                    np.zeros((n, k)), np.zeros((n, 0)), np.zeros((n, k)), np.zeros((n, 0)),
                )  # fmt: skip
                assert point_count(data) == n == len(cdr.parse_joint_trajectory(data))


def test_the_echos_trajectory_answer_has_the_size_it_is_given():
    from echo_node import answer_template

    from pt1300_dynamics.io import cdr

    parsed = cdr.parse_joint_trajectory(answer_template(7, (4, 4, 0, 4), ['a', 'b', 'c', 'd']))
    assert len(parsed) == 7 and tuple(parsed.widths) == (4, 4, 0, 4)
    assert not parsed.field('positions').any() and not parsed.field('effort').any()


def test_machine_load_is_steal_from_the_ticks_and_busy_from_the_processes():
    from spin_client import MachineLoad

    load = MachineLoad()
    # user nice system idle iowait irq softirq steal; one second apart
    # ..., [cpu s of the measured processes], cpu s of every process
    load.samples = [
        (0, [0, 0, 0, 0, 0, 0, 0, 0], 1, [2.0, 1.0], 10.0),
        (1_000_000_000, [50, 0, 10, 30, 0, 0, 0, 10], 3, [2.5, 1.25], 11.0),
    ]
    (row,) = load.seconds()
    assert row[2] == 10.0  # steal %
    # busy: every process's CPU time (not the ticks); others: all but the measured ones'
    assert abs(row[3] - 1.0) < 1e-12 and abs(row[4] - 0.25) < 1e-12
    assert row[5] == 3
    summary = load.summary()
    assert summary['steal'] == summary['steal_max'] == 10.0 and summary['seconds'] == 1


def test_recovery_starts_at_the_first_of_the_answers_in_a_row_within_the_threshold():
    import math

    from reliability import recovery_ms

    after = [1_000_000 * (i + 1) for i in range(40)]  # sent 1, 2, ... ms after the burst
    lat = [50.0 - i for i in range(10)] + [1.0] * 5 + [math.nan] + [1.0] * 24
    raw = dict(after=after, after_lat=lat, burst_end=0)
    assert recovery_ms(raw, 2.0, run=20) == 17.0  # the dropped one at 16 ms breaks a run
    assert recovery_ms(raw, 100.0, run=10) == 1.0  # the backlog's answers within this one
    assert recovery_ms(raw, 0.5, run=20) is None


def test_the_other_processes_are_the_cpu_time_of_every_process_but_ours():
    import os
    import subprocess
    import sys
    import time

    from spin_client import MachineLoad

    spin = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    try:
        load = MachineLoad([os.getpid()])
        load.sample()
        time.sleep(1.0)
        load.sample()
    finally:
        spin.kill()
        spin.wait()
    (row,) = load.seconds()
    assert 0.5 < row[4] < 1.3  # the spinning process, one CPU (less what the machine took)


def _active(names):
    import os
    import subprocess

    env = dict(os.environ, PT1300_WORKAROUNDS_OFF=names)
    code = (
        'from pt1300_dynamics.ros import process; '
        'print(",".join(n for n in process.WORKAROUNDS if not process.active(n)))'
    )
    return subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, cwd=REPO
    )


def test_workarounds_are_turned_off_by_name_and_an_unknown_name_is_refused():
    out = _active(' gil_free_write, mmap_threshold')
    assert out.returncode == 0 and out.stdout.split() == ['gil_free_write,mmap_threshold']
    assert _active('').stdout.split() == []
    bad = _active('gil_free_write,no_such_thing')
    assert bad.returncode != 0 and 'no_such_thing' in bad.stderr
