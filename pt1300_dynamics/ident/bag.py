"""rosbag2 in and out: joint states as ``ros2 bag record /joint_states`` writes them, without ROS.

Reads and writes rosbag2 directories (``metadata.yaml`` plus one MCAP or sqlite3 file) with the
``rosbags`` library (pure Python, Apache-2.0; imported inside the functions, with a clear error
when it is missing), messages serialized as CDR with the ROS 2 Jazzy type definitions of its
typestore, so ``ros2 bag info`` and ``ros2 bag play`` read what is written here and what they
record is read here:

* :func:`read_joint_states` - ``sensor_msgs/msg/JointState`` samples at their ``header.stamp``
  (not the bag's receive time), joints matched by name;
* :func:`write_joint_states` - the same samples into a new bag;
* :func:`read_measurement_bag` - the :class:`~pt1300_dynamics.ident.identification.Measurement`
  :func:`~pt1300_dynamics.ident.identification.read_measurement_csv` returns for the same
  samples (rates from the positions by the same filter);
* :class:`BagWriter` - raw CDR messages into a bag, one topic at a time (the recorder's);
* :func:`read_payload_schedule` - the payload mass announced to the node over time, from its
  ``monitor/payload`` (``pt1300_dynamics/msg/PayloadEstimate``, registered from
  :data:`PAYLOAD_ESTIMATE_MSG`), what ``pt1300 monitor-calibrate`` replays a recording with.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .identification import Measurement

__all__ = [
    'JOINT_STATE',
    'STORAGES',
    'BAG_VERSION',
    'JointStates',
    'BagWriter',
    'typestore',
    'default_qos',
    'stamp_seconds',
    'seconds_stamp',
    'read_joint_states',
    'write_joint_states',
    'read_measurement_bag',
    'PAYLOAD_ESTIMATE',
    'PAYLOAD_ESTIMATE_MSG',
    'PayloadSchedule',
    'read_payload_schedule',
    'write_payload_schedule',
]

JOINT_STATE = 'sensor_msgs/msg/JointState'
PAYLOAD_ESTIMATE = 'pt1300_dynamics/msg/PayloadEstimate'
# msg_defs/msg/PayloadEstimate.msg without its comments (a test holds the two equal)
PAYLOAD_ESTIMATE_MSG = """std_msgs/Header header
float64 mass
float64 std_error
float64 assumed_mass
bool consistent
"""
STORAGES = ('mcap', 'sqlite3')
BAG_VERSION = 9  # the metadata version Jazzy's rosbag2 writes (QoS profiles as a YAML list)


def _rosbags():
    try:
        import rosbags.rosbag2 as rosbag2
        import rosbags.typesys as typesys
    except ImportError as exc:
        raise ImportError(
            'reading and writing rosbag2 needs the rosbags package (requirements/ident.txt): '
            'pip install -c requirements/constraints.txt rosbags'
        ) from exc
    return rosbag2, typesys


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """The ``rosbags`` typestore of ROS 2 Jazzy's standard message definitions.

    With the node's ``pt1300_dynamics/msg/PayloadEstimate`` added (:data:`PAYLOAD_ESTIMATE_MSG`).
    """
    _, typesys = _rosbags()
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    store.register(typesys.get_types_from_msg(PAYLOAD_ESTIMATE_MSG, PAYLOAD_ESTIMATE))
    return store


def default_qos() -> Any:
    """The profile ``ros2 bag record`` notes for a default publisher: reliable, volatile.

    History and depth are not part of what a publisher offers on the graph (``UNKNOWN``, 0) and
    the durations are the "infinite" ones rmw reports.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    forever = QosTime(sec=9223372036, nsec=854775807)
    return Qos(
        history=QosHistory.UNKNOWN,
        depth=0,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.VOLATILE,
        deadline=forever,
        lifespan=forever,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=forever,
        avoid_ros_namespace_conventions=False,
    )


def stamp_seconds(sec: npt.ArrayLike, nanosec: npt.ArrayLike) -> np.ndarray:
    """A ``builtin_interfaces/Time`` as seconds: ``sec + nanosec * 1e-9`` (float64).

    Exact to the nanosecond below 2^22 s (48 days: sim time, a clock from boot); an epoch stamp
    (~1.8e9 s) is held to ~0.24 us, far below any recorder's jitter, and :func:`seconds_stamp`
    of such a float gives a stamp that reads back as the same float.
    """
    return np.asarray(sec, dtype=float) + np.asarray(nanosec, dtype=float) * 1e-9


def seconds_stamp(t: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Seconds as ``(sec, nanosec)`` integer arrays, ``nanosec`` in [0, 1e9), rounded to 1 ns."""
    t = np.asarray(t, dtype=float)
    sec = np.floor(t)
    nanosec = np.round((t - sec) * 1e9).astype(np.int64)  # t - floor(t) is exact in float64
    carry = nanosec >= 1_000_000_000
    return sec.astype(np.int64) + carry, np.where(carry, nanosec - 1_000_000_000, nanosec)


class JointStates(NamedTuple):
    """Joint-state samples from a bag, sorted by ``header.stamp``.

    ``t`` (n,) s (:func:`stamp_seconds` of the stamps); ``q`` (n, j) rad; ``qd`` (n, j) rad/s or
    None when the messages carry no velocity; ``tau`` (n, j) N*m (the messages' ``effort``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    tau: np.ndarray


class BagWriter:
    """A new rosbag2 directory, written message by message (a context manager).

    Parameters
    ----------
    bag_dir : str or Path
        Must not exist: rosbag2 writes a directory per recording.
    storage : {'mcap', 'sqlite3'}
        ``mcap`` is what Jazzy's ``ros2 bag record`` writes by default.
    """

    def __init__(self, bag_dir: str | PathLike, storage: str = 'mcap') -> None:
        rosbag2, _ = _rosbags()
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {", ".join(STORAGES)}, got {storage!r}')
        self.path = Path(bag_dir)
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists: a bag is written into a new directory')
        plugin = {'mcap': rosbag2.StoragePlugin.MCAP, 'sqlite3': rosbag2.StoragePlugin.SQLITE3}
        self._writer = rosbag2.Writer(
            self.path, version=BAG_VERSION, storage_plugin=plugin[storage]
        )
        self._writer.open()
        self.count = 0

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence | None = None) -> Any:
        """Register ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``).

        The message definition and its type hash (RIHS01) come from :func:`typestore`, as a
        Jazzy recorder stores them; ``offered_qos`` (a list of ``rosbags.interfaces.Qos``) are
        the publishers' profiles, default :func:`default_qos`. Returns the connection to pass to
        :meth:`write`.
        """
        store = typestore()
        if msgtype not in store.types:
            raise ValueError(
                f"{msgtype} is neither a ROS 2 Jazzy standard message type nor the node's"
            )
        qos = [default_qos()] if offered_qos is None else list(offered_qos)
        return self._writer.add_connection(
            topic, msgtype, typestore=store, offered_qos_profiles=qos
        )

    def write(self, connection: Any, receive_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message (CDR with its encapsulation header).

        ``receive_ns`` (int, ns) is the bag's own time of it, what ``ros2 bag record`` takes
        from its clock when the message arrives.
        """
        self._writer.write(connection, int(receive_ns), bytes(data))
        self.count += 1

    def close(self) -> None:
        """Write the index and ``metadata.yaml``."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> bool:
        self.close()
        return False


def write_joint_states(
    bag_dir: str | PathLike,
    topic: str,
    t: npt.ArrayLike,
    names: Sequence[str],
    q: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    tau: npt.ArrayLike | None = None,
    storage: str = 'mcap',
    received: npt.ArrayLike | None = None,
    payload: tuple | None = None,
) -> Path:
    """Write joint-state samples into a new bag, one ``sensor_msgs/msg/JointState`` per sample.

    Parameters
    ----------
    bag_dir : str or Path
        A new directory.
    topic : str
        E.g. ``/joint_states``.
    t : array_like (n,)
        Each message's ``header.stamp``, s (to the nearest ns, :func:`seconds_stamp`).
    names : sequence of str
        Joint names, in the columns' order.
    q, qd, tau : array_like (n, len(names))
        Positions (rad), velocities (rad/s) and efforts (N*m); ``qd`` or ``tau`` None leaves
        that field empty, as ``sensor_msgs/msg/JointState`` allows.
    storage : {'mcap', 'sqlite3'}
    received : array_like (n,), optional
        The bag's receive time of each message, s; default the stamps.
    payload : (topic, t, mass), optional
        Also the node's ``monitor/payload`` on ``topic``: the mass announced from each stamp
        ``t`` on (:func:`write_payload_schedule`).

    Returns
    -------
    Path
        ``bag_dir``.
    """
    store = typestore()
    js = store.types[JOINT_STATE]
    header, stamp = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    t = np.asarray(t, dtype=float)
    n, names = len(t), [str(x) for x in names]
    arrays = {}
    for key, value in (('q', q), ('qd', qd), ('tau', tau)):
        if value is None:
            continue
        a = np.asarray(value, dtype=np.float64)
        if a.shape != (n, len(names)):
            raise ValueError(f'{key} must have shape ({n}, {len(names)}), got {a.shape}')
        arrays[key] = np.ascontiguousarray(a)
    empty = np.zeros(0, dtype=np.float64)
    sec, nsec = seconds_stamp(t)
    rec_sec, rec_nsec = (sec, nsec) if received is None else seconds_stamp(received)
    rec_ns = rec_sec * 1_000_000_000 + rec_nsec
    if n and rec_ns.min() < 0:
        raise ValueError("a bag's own times are nanoseconds since the epoch, >= 0: shift them")
    with BagWriter(bag_dir, storage) as writer:
        conn = writer.add_topic(topic, JOINT_STATE)
        for k in range(n):
            msg = js(
                header=header(stamp=stamp(sec=int(sec[k]), nanosec=int(nsec[k])), frame_id=''),
                name=names,
                position=arrays['q'][k],
                velocity=arrays['qd'][k] if 'qd' in arrays else empty,
                effort=arrays['tau'][k] if 'tau' in arrays else empty,
            )
            writer.write(conn, rec_ns[k], store.serialize_cdr(msg, JOINT_STATE))
        if payload is not None:
            write_payload_schedule(writer, *payload)
    return Path(bag_dir)


def _messages(bag_dir, topic, msgtype=JOINT_STATE):
    """``(index, message)`` of ``topic``'s messages in the bag's order."""
    rosbag2, _ = _rosbags()
    path = Path(bag_dir)
    if not (path / 'metadata.yaml').is_file():
        raise FileNotFoundError(f'{path}: not a rosbag2 directory (no metadata.yaml)')
    store = typestore()
    with rosbag2.Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            topics = sorted({c.topic for c in reader.connections})
            raise ValueError(f'{path}: no topic {topic}; the bag has {", ".join(topics) or "none"}')
        wrong = [c.msgtype for c in conns if c.msgtype != msgtype]
        if wrong:
            raise ValueError(f'{path}: topic {topic} is {wrong[0]}, expected {msgtype}')
        for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
            yield k, store.deserialize_cdr(raw, conn.msgtype)


def read_joint_states(
    bag_dir: str | PathLike,
    topic: str = '/joint_states',
    joint_names: Sequence[str] | None = None,
) -> JointStates:
    """Joint states from a bag at their ``header.stamp``, joints matched by name.

    Parameters
    ----------
    bag_dir : str or Path
        A rosbag2 directory (MCAP or sqlite3).
    topic : str
        A ``sensor_msgs/msg/JointState`` topic.
    joint_names : sequence of str, optional
        The columns, by name; a message may carry more joints, in any order. Default: the first
        message's names.

    Returns
    -------
    JointStates
        ``(t, q, qd or None, tau)``, sorted by stamp.

    Raises
    ------
    ValueError
        Naming the first bad message (its index in the bag and its stamp): a joint missing,
        a name twice, ``position`` or a non-empty ``velocity``/``effort`` not one value per
        name, no ``effort``, velocity in some messages only, a value that is not finite; or
        two messages with the same stamp (a publisher that leaves ``header.stamp`` zero).
    """
    path = Path(bag_dir)
    stamps, q, qd, tau = [], [], [], []
    names = idx = has_velocity = None

    def where(k, msg):
        s = msg.header.stamp
        return f'{path}: {topic} message {k} (header.stamp {s.sec}.{s.nanosec:09d} s)'

    for k, msg in _messages(path, topic):
        if msg.name != names:  # the first message, or another set or order of joints
            names = list(msg.name)
            joint_names = names if joint_names is None else joint_names
            missing = [j for j in joint_names if j not in names]
            if missing:
                raise ValueError(f'{where(k, msg)}: no joint {", ".join(missing)} in {names}')
            if len(set(names)) != len(names):
                raise ValueError(f'{where(k, msg)}: a joint named twice in {names}')
            idx = np.array([names.index(j) for j in joint_names])
        n = len(names)
        sizes = (len(msg.position), len(msg.velocity), len(msg.effort))
        if sizes != (n, n, n):
            for field, size in zip(('position', 'velocity', 'effort'), sizes):
                if size != n and (field == 'position' or size != 0):
                    raise ValueError(
                        f'{where(k, msg)}: {field} has {size} values for {n} joint names'
                    )
            if sizes[2] == 0:
                raise ValueError(f'{where(k, msg)}: no effort (the joint torques to identify)')
        velocity = sizes[1] != 0
        if has_velocity is None:
            has_velocity = velocity
        elif velocity != has_velocity:
            state = 'given' if velocity else 'empty'
            raise ValueError(f'{where(k, msg)}: velocity {state}, unlike the messages before')
        if not (np.isfinite(msg.position).all() and np.isfinite(msg.effort).all()) or (
            velocity and not np.isfinite(msg.velocity).all()
        ):
            raise ValueError(f'{where(k, msg)}: a value that is not finite')
        stamps.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
        q.append(msg.position[idx])
        tau.append(msg.effort[idx])
        if velocity:
            qd.append(msg.velocity[idx])
    if len(stamps) < 2:
        raise ValueError(f'{path}: {topic} has {len(stamps)} messages, need at least 2')
    q, tau = np.array(q), np.array(tau)
    qd = np.array(qd) if has_velocity else None
    st = np.array(stamps, dtype=np.int64)
    ns = st[:, 0] * 1_000_000_000 + st[:, 1]
    order = np.argsort(ns, kind='stable')
    same = np.flatnonzero(np.diff(ns[order]) == 0)
    if len(same):
        a, b = sorted(order[same[0] : same[0] + 2])
        raise ValueError(
            f'{path}: {topic} messages {a} and {b} have the same header.stamp '
            f'{st[a, 0]}.{st[a, 1]:09d} s (does the publisher stamp its messages?)'
        )
    t = stamp_seconds(st[order, 0], st[order, 1])
    return JointStates(t, q[order], None if qd is None else qd[order], tau[order])


def read_measurement_bag(
    bag_dir: str | PathLike,
    joint_names: Sequence[str],
    topic: str = '/joint_states',
    cutoff: float | None = None,
    max_missing: int | None = None,
) -> Measurement:
    """The measured samples of a bag, as :func:`~.identification.read_measurement_csv` reads them.

    Positions and efforts at each message's ``header.stamp``; the rates always come from the
    positions by :func:`~.identification.filtered_rates` (a JointState has no acceleration, and
    a drive's velocity estimate has its own lag), so a CSV of the same ``t, q, tau`` samples
    gives the same :class:`~.identification.Measurement`.

    Parameters
    ----------
    bag_dir : str or Path
    joint_names : sequence of str
        The robot's joints, in the robot YAML's order.
    topic : str
    cutoff : float, optional
        Low-pass cutoff, Hz; default :func:`~.identification.filtered_rates`'.
    max_missing : int, optional
        Longest run of missing messages bridged; default :func:`~.identification.filtered_rates`'.

    Returns
    -------
    Measurement
    """
    from .identification import filtered_rates

    states = read_joint_states(bag_dir, topic, joint_names)
    options = {'cutoff': cutoff, 'max_missing': max_missing}
    return filtered_rates(
        states.t, states.q, states.tau, **{k: v for k, v in options.items() if v is not None}
    )


class PayloadSchedule(NamedTuple):
    """The payload mass in force from each time on: ``t`` (n,) s, increasing; ``mass`` (n,) kg."""

    t: np.ndarray
    mass: np.ndarray

    def at(self, t: float, default: float = 0.0) -> float:
        """The mass in force at ``t`` (``default`` before the first entry)."""
        k = int(np.searchsorted(self.t, t, side='right')) - 1
        return default if k < 0 else float(self.mass[k])


def read_payload_schedule(
    bag_dir: str | PathLike, topic: str = '/monitor/payload'
) -> PayloadSchedule:
    """The announced payload mass over time, from the node's ``monitor/payload`` in a bag.

    The node publishes it with the first measurement after each announcement (and at
    ``monitor_rate``), stamped with that measurement: the mass of an estimate was in force for
    the measurement it is stamped with. Only the changes are kept.

    Raises
    ------
    ValueError
        No such topic, another type, or no message.
    """
    t, mass = [], []
    for _, msg in _messages(Path(bag_dir), topic, PAYLOAD_ESTIMATE):
        s = msg.header.stamp
        t.append(s.sec + s.nanosec * 1e-9)
        mass.append(float(msg.assumed_mass))
    if not t:
        raise ValueError(f'{bag_dir}: {topic} has no message')
    t, mass = np.array(t), np.array(mass)
    order = np.argsort(t, kind='stable')
    t, mass = t[order], mass[order]
    keep = np.concatenate([[True], np.diff(mass) != 0.0])
    return PayloadSchedule(t[keep], mass[keep])


def write_payload_schedule(
    writer: BagWriter, topic: str, t: npt.ArrayLike, mass: npt.ArrayLike
) -> None:
    """``PayloadEstimate`` messages stamped ``t`` with ``assumed_mass`` = ``mass`` into a bag.

    The other fields are NaN / true: a schedule, as :func:`read_payload_schedule` reads it.
    """
    store = typestore()
    pe = store.types[PAYLOAD_ESTIMATE]
    header, stamp = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    conn = writer.add_topic(topic, PAYLOAD_ESTIMATE)
    sec, nsec = seconds_stamp(t)
    for k, m in enumerate(np.asarray(mass, dtype=float)):
        msg = pe(
            header=header(stamp=stamp(sec=int(sec[k]), nanosec=int(nsec[k])), frame_id=''),
            mass=float('nan'),
            std_error=float('nan'),
            assumed_mass=float(m),
            consistent=True,
        )
        ns = int(sec[k]) * 1_000_000_000 + int(nsec[k])
        writer.write(conn, ns, store.serialize_cdr(msg, PAYLOAD_ESTIMATE))
