"""Send a joint trajectory to a controller's trajectory topic (``pt1300 excite --send``).

One ``trajectory_msgs/JointTrajectory`` with positions, velocities and accelerations per point
(effort left empty: no feedforward) and a zero ``header.stamp`` (a joint_trajectory_controller
starts it on receipt), published once on a reliable, volatile topic after a subscriber matched,
and acknowledged before the publisher goes away.
"""

from __future__ import annotations

import array
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ['joint_trajectory_message', 'send_trajectory']


def joint_trajectory_message(
    names: Sequence[str],
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    qdd: npt.ArrayLike | None = None,
) -> Any:
    """A ``JointTrajectory`` of ``t`` (n,) s from start and ``q``, ``qd``, ``qdd`` (n, j).

    ``qd`` / ``qdd`` None leave that field empty in every point; ``header.stamp`` is zero.
    """
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    t = np.asarray(t, dtype=float)
    width = len(names)
    fields = {}
    for key, value in (('positions', q), ('velocities', qd), ('accelerations', qdd)):
        if value is None:
            continue
        a = np.ascontiguousarray(value, dtype=float)
        if a.shape != (len(t), width):
            raise ValueError(f'{key} must have shape ({len(t)}, {width}), got {a.shape}')
        # one array.array per field, sliced per point: a C-level copy per point
        fields[key] = array.array('d', a.tobytes())
    msg = JointTrajectory()
    msg.joint_names = list(names)
    ns = np.round(t * 1e9).astype(np.int64)  # time_from_start to the nanosecond
    points = []
    for i in range(len(t)):
        p = JointTrajectoryPoint()
        for key, buf in fields.items():
            setattr(p, key, buf[width * i : width * (i + 1)])
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(int(ns[i]), 1_000_000_000)
        points.append(p)
    msg.points = points
    return msg


def send_trajectory(
    topic: str,
    msg: Any,
    wait: float = 10.0,
    node_name: str = 'pt1300_send',
    subscribers: int = 1,
    settle: float = 0.5,
) -> int:
    """Publish ``msg`` once on ``topic`` to its subscribers; returns how many matched.

    Discovery reports a topic's subscribers one by one (a process's endpoints can come seconds
    after another's), and the topic is volatile (a controller's QoS): a message published at
    the first match never reaches a subscriber matched later, say the controller when a
    monitor of its topic was discovered first. So the sender waits for ``subscribers`` matches
    (``ros2 topic pub --once -w N``), then until no new one has matched for ``settle``
    seconds, all within ``wait``; it publishes and waits for every one to acknowledge.

    Parameters
    ----------
    topic : str
        E.g. ``/arm_controller/joint_trajectory``.
    msg : trajectory_msgs.msg.JointTrajectory
    wait : float
        Seconds to wait for the subscribers, and then for the acknowledgements.
    node_name : str
    subscribers : int
        Matches to wait for: the controller and every known listener of its topic.
    settle : float
        Seconds without a new match before publishing (more subscribers than ``subscribers``
        reach it if they are discovered in time).

    Raises
    ------
    TimeoutError
        Fewer than ``subscribers`` within ``wait`` seconds, or not acknowledged.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    context = Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node(node_name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    try:
        pub = node.create_publisher(JointTrajectory, topic, qos)
        end = time.monotonic() + wait
        count, since = pub.get_subscription_count(), time.monotonic()
        while count < subscribers or time.monotonic() - since < settle:
            if time.monotonic() > end:
                if count >= subscribers:
                    break
                raise TimeoutError(
                    f'{count} of {subscribers} subscribers on {topic} within {wait:g} s'
                )
            executor.spin_once(timeout_sec=0.02)
            if pub.get_subscription_count() != count:
                count, since = pub.get_subscription_count(), time.monotonic()
        pub.publish(msg)
        if not pub.wait_for_all_acked(Duration(seconds=wait)):
            raise TimeoutError(f'the trajectory on {topic} was not acknowledged within {wait:g} s')
        return pub.get_subscription_count()
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
