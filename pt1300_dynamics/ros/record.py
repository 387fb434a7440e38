"""Record a live topic into a rosbag2 directory, as ``ros2 bag record`` does (``pt1300 record``).

rclpy subscribes to the topic with the raw (serialized) callback, so each message is stored as
the CDR bytes that arrived, with the recorder's clock at arrival as the bag's time (the node's
clock: sim time with ``use_sim_time``) and the publishers' offered QoS profiles in the metadata;
the bag itself is written by :class:`pt1300_dynamics.ident.bag.BagWriter` (MCAP or sqlite3,
rosbags). The QoS requested adapts to the publishers as ``ros2 bag record``'s does: reliable
only if every publisher is, transient-local only if every publisher is.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any, NamedTuple

from ..ident.bag import BagWriter

__all__ = ['Recording', 'record', 'offered_qos']


class Recording(NamedTuple):
    """What :func:`record` wrote: the bag directory, the topic and its type, messages, storage."""

    path: Path
    topic: str
    msgtype: str
    count: int
    storage: str


def _message_class(msgtype):
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def offered_qos(infos: Sequence[Any]) -> list:
    """The publishers' QoS profiles (``rclpy`` endpoint infos) as ``rosbags`` profiles."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def span(duration):
        ns = int(duration.nanoseconds)
        return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    out = []
    for info in infos:
        p = info.qos_profile
        out.append(
            Qos(
                history=QosHistory(int(p.history)),
                depth=int(p.depth),
                reliability=QosReliability(int(p.reliability)),
                durability=QosDurability(int(p.durability)),
                deadline=span(p.deadline),
                lifespan=span(p.lifespan),
                liveliness=QosLiveliness(int(p.liveliness)),
                liveliness_lease_duration=span(p.liveliness_lease_duration),
                avoid_ros_namespace_conventions=bool(p.avoid_ros_namespace_conventions),
            )
        )
    return out


def _requested_qos(infos):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,  # a burst of a 1 kHz topic while the callback writes
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def record(
    topic: str,
    out: str | PathLike,
    duration: float | None = None,
    storage: str = 'mcap',
    wait: float | None = 10.0,
    use_sim_time: bool = False,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
    node_name: str = 'pt1300_record',
) -> Recording:
    """Record ``topic`` into the new bag directory ``out`` until ``duration`` or ``stop``.

    Parameters
    ----------
    topic : str
    out : str or Path
        A new directory (as ``ros2 bag record -o``).
    duration : float, optional
        Seconds of wall-clock time to record once subscribed; default until ``stop`` is set or
        Ctrl-C (``KeyboardInterrupt``), after which the bag is closed properly.
    storage : {'mcap', 'sqlite3'}
    wait : float or None
        Seconds to wait for a publisher of ``topic`` (its type comes from the graph); None waits
        as long as it takes.
    use_sim_time : bool
        Stamp the bag's receive times with ``/clock``; the messages' own header stamps are
        kept either way.
    stop : threading.Event, optional
        Set it to end the recording (from another thread).
    ready : threading.Event, optional
        Set once subscribed: messages published from then on are recorded.
    node_name : str

    Returns
    -------
    Recording

    Raises
    ------
    TimeoutError
        No publisher of ``topic`` within ``wait`` seconds.
    ValueError
        Publishers of several types, or a type that is not a ROS 2 Jazzy standard message.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    out = Path(out)
    if out.exists():
        raise FileExistsError(f'{out} exists: a bag is recorded into a new directory')
    stop = threading.Event() if stop is None else stop
    context = Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node(
        node_name,
        context=context,
        parameter_overrides=[Parameter('use_sim_time', value=bool(use_sim_time))],
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    writer = None
    try:
        end = None if wait is None else time.monotonic() + wait
        infos = node.get_publishers_info_by_topic(topic)
        while not infos:
            if stop.is_set():
                raise TimeoutError(f'stopped before a publisher of {topic} appeared')
            if end is not None and time.monotonic() > end:
                raise TimeoutError(f'no publisher of {topic} within {wait:g} s')
            executor.spin_once(timeout_sec=0.05)
            infos = node.get_publishers_info_by_topic(topic)
        types = sorted({i.topic_type for i in infos})
        if len(types) != 1:
            raise ValueError(f'{topic} has publishers of several types: {", ".join(types)}')
        msgtype = types[0]
        writer = BagWriter(out, storage)
        conn = writer.add_topic(topic, msgtype, offered_qos(infos))
        clock = node.get_clock()

        def store(data):
            writer.write(conn, clock.now().nanoseconds, data)

        node.create_subscription(
            _message_class(msgtype), topic, store, _requested_qos(infos), raw=True
        )
        if ready is not None:
            ready.set()
        finish = None if duration is None else time.monotonic() + duration
        try:
            while not stop.is_set() and (finish is None or time.monotonic() < finish):
                executor.spin_once(timeout_sec=0.02)
        except KeyboardInterrupt:
            pass
        return Recording(out, topic, msgtype, writer.count, storage)
    finally:
        if writer is not None:
            writer.close()
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
