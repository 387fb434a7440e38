"""The benchmarks' answer timing (bench/spin_client.ArrivalRecorder), checked on real rclpy.

make reliability and make bench-node time each answer by its arrival in the client's reader
(Fast DDS's reception timestamp) rather than by a Python callback per message: the latency
goals depend on that timestamp being the arrival, on this machine's clock, of each message.
"""

import sys
import time
from pathlib import Path

from ros_fixtures import DOMAIN_ID, requires_ros

pytestmark = requires_ros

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
