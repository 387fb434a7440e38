"""How the node's process runs: executor, signals, garbage collector, C heap, Fast DDS, writes.

None of it changes an answer, and the server (control/server.py) knows none of it. Each
workaround states in one line what it buys, measured as a ratio in one run; ``make
bench-workarounds`` (bench/workarounds.py) measures each with and without it, turned off by
name in ``PT1300_WORKAROUNDS_OFF`` (:data:`WORKAROUNDS`), and writes docs/WORKAROUNDS.md.
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
import time

from pt1300_dynamics.core import model

__all__ = [
    'WORKAROUNDS',
    'WORKAROUNDS_OFF',
    'active',
    'EXECUTORS',
    'FASTDDS_ENV',
    'GcPauses',
    'Stop',
    'fix_mmap_threshold',
    'LARGE_MESSAGE',
    'release_free_memory',
    'spin',
    'take_queued',
    'publish_serialized',
    'trajectory_writer',
    'WRITER_SUFFIX',
    'use_fastdds_profile',
]

# The workarounds by name, each of which PT1300_WORKAROUNDS_OFF=name,... turns off for a
# measurement of what it buys (bench/workarounds.py, docs/WORKAROUNDS.md: off / on, the median
# of 5 alternating runs); not a setting for users.
WORKAROUNDS = (
    'gil_free_write',  # publish_serialized: 2.1x less stall while a max_points answer is written
    'own_participant',  # trajectory_writer: 1.0-1.5x less stall in three runs: undecided here
    'mmap_threshold',  # fix_mmap_threshold: 2.5x less RSS growth after max_points answers
    'malloc_trim',  # release_free_memory: 6.1x less RSS growth after max_points answers
    'take_queued',  # take_queued: no setpoint dropped while max_points answers compute, not 3000
    'fastdds_profile',  # use_fastdds_profile: 8.5x less RSS growth after max_points answers
)


def _workarounds_off(value):
    names = frozenset(n.strip() for n in value.split(',') if n.strip())
    unknown = sorted(names - set(WORKAROUNDS))
    if unknown:
        raise ValueError(
            f'PT1300_WORKAROUNDS_OFF: unknown {", ".join(unknown)} '
            f'(known: {", ".join(WORKAROUNDS)})'
        )
    if names:
        print(f'PT1300_WORKAROUNDS_OFF: without {", ".join(sorted(names))}', file=sys.stderr)
    return names


WORKAROUNDS_OFF = _workarounds_off(os.environ.get('PT1300_WORKAROUNDS_OFF', ''))


def active(name):
    """Whether workaround ``name`` (of :data:`WORKAROUNDS`) is on: not in PT1300_WORKAROUNDS_OFF."""
    return name not in WORKAROUNDS_OFF


EXECUTORS = ('events', 'single_threaded')
# Blocks at least this large are mapped on their own and returned to the OS when freed, by
# whichever thread frees them: a max_points trajectory's buffers (3.6 MB in, 8.4 MB out).
MMAP_THRESHOLD = 1 << 20
# Any of these set: the user configures Fast DDS, and the node's profile is not used.
FASTDDS_ENV = (
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    'FASTDDS_DEFAULT_PROFILES_FILE',
    'RMW_FASTRTPS_USE_QOS_FROM_XML',
)


class GcPauses:
    """Pauses of Python's cyclic garbage collector, per generation (``gc.callbacks``).

    The diagnostics report them: a long pause holds up every callback.
    """

    def __init__(self):
        self.count = [0, 0, 0]
        self.max_s = [0.0, 0.0, 0.0]
        self._start = 0.0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase, info):
        if phase == 'start':
            self._start = time.perf_counter()
            return
        gen = info['generation']
        self.count[gen] += 1
        self.max_s[gen] = max(self.max_s[gen], time.perf_counter() - self._start)

    def reset(self):
        self.count = [0, 0, 0]
        self.max_s = [0.0, 0.0, 0.0]

    def close(self):
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)


# A trajectory message at least this large (bytes) leaves the heap fragmented once answered
LARGE_MESSAGE = 1 << 20


def release_free_memory():
    """Give the heap's free pages back to the OS (glibc ``malloc_trim(0)``); True if any were.

    A ``max_points`` answer frees thousands of blocks below the mmap threshold, spread over the
    heap; glibc returns only the top of a heap by itself, and the holes stay resident. The
    node calls this once the worker has answered a :data:`LARGE_MESSAGE` (under 1 ms here).
    No-op without glibc.
    """
    if not active('malloc_trim'):
        return False
    try:
        return bool(ctypes.CDLL(None).malloc_trim(0))
    except (OSError, AttributeError):
        return False


def fix_mmap_threshold(nbytes=MMAP_THRESHOLD):
    """Fix glibc's mmap threshold at ``nbytes`` (``mallopt(M_MMAP_THRESHOLD)``); True if set.

    glibc otherwise raises the threshold to the size of each mapped block freed (up to 32 MB),
    after which a large trajectory's buffers come from the heap and keep it at its high-water
    mark. Call before the allocations it should govern (``main`` does, before ``rclpy.init``).
    No-op without glibc.
    """
    if not active('mmap_threshold'):
        return False
    try:
        return bool(ctypes.CDLL(None).mallopt(-3, int(nbytes)))  # -3: M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False


class Stop:
    """SIGINT/SIGTERM as a flag the spin loop checks, so shutdown runs the node's own last step.

    rclpy's handlers would shut the context down at once, before the node could publish its
    hold torque; ``main`` initialises rclpy without them and installs these instead.
    """

    def __init__(self):
        self.event = threading.Event()
        self.signal = None

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, frame):
        self.signal = signum
        self.event.set()

    def __bool__(self):
        return self.event.is_set()


def spin(node, executor_name, stop=None, poll=0.05):
    """Drive ``node`` until the context shuts down or ``stop`` is set.

    ``events`` (default): rclpy's EventsExecutor in a spin_once loop (its ``spin()`` hangs in
    this rclpy); ``single_threaded``: the wait-set executor. ``poll`` (s) bounds how late a
    signal is seen.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    if executor_name == 'events':
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor(context=node.context)
    else:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not stop:
            executor.spin_once(timeout_sec=poll)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def take_queued(subscription, limit):
    """The messages waiting in ``subscription``'s queue (at most ``limit``), taken now.

    As rclpy's own ``wait_for_message`` takes them (raw subscriptions: bytes); the executor then
    finds the queue empty. The node answers a backlog in one pass with them.
    """
    out = []
    if not active('take_queued'):
        return out
    with subscription.handle:
        while len(out) < limit:
            got = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if got is None:
                break
            out.append(got[0])
    return out


def publish_serialized(publisher, data):
    """Publish serialized bytes without holding the GIL while Fast DDS writes them.

    rclpy's ``publish`` keeps the GIL for the whole write (13-25 ms for a max_points answer),
    and the executor answers no setpoint meanwhile. ``rcl_publish_serialized_message`` called
    through ctypes, as rclpy calls it but with the GIL released, lets it run; the publisher's
    handle is held for the call. Without librcl, or if rcl refuses, rclpy's ``publish`` is used
    (it raises rclpy's error). True if rcl wrote the bytes.
    """
    if _RCL and isinstance(data, bytes):
        rcl, message_type = _RCL
        message = message_type(
            ctypes.cast(ctypes.c_char_p(data), ctypes.c_void_p), len(data), len(data)
        )
        with publisher.handle:
            ret = rcl.rcl_publish_serialized_message(
                ctypes.c_void_p(publisher.handle.pointer), ctypes.byref(message), None
            )
        if ret == 0:
            return True
        rcl.rcutils_reset_error()
    publisher.publish(data)
    return False


def _load_rcl():
    """Librcl's ``rcl_publish_serialized_message`` and ``rcl_serialized_message_t``, or ()."""

    class Allocator(ctypes.Structure):  # rcutils_allocator_t
        _fields_ = [
            ('allocate', ctypes.c_void_p),
            ('deallocate', ctypes.c_void_p),
            ('reallocate', ctypes.c_void_p),
            ('zero_allocate', ctypes.c_void_p),
            ('state', ctypes.c_void_p),
        ]

    class SerializedMessage(ctypes.Structure):  # rcutils_uint8_array_t
        _fields_ = [
            ('buffer', ctypes.c_void_p),
            ('buffer_length', ctypes.c_size_t),
            ('buffer_capacity', ctypes.c_size_t),
            ('allocator', Allocator),
        ]

    try:
        import rclpy.impl.implementation_singleton  # noqa: F401  (loads librcl)

        rcl = ctypes.CDLL('librcl.so')
        rcl.rcl_publish_serialized_message.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(SerializedMessage),
            ctypes.c_void_p,
        ]
        rcl.rcl_publish_serialized_message.restype = ctypes.c_int32
        rcl.rcutils_reset_error.argtypes, rcl.rcutils_reset_error.restype = [], None
    except (ImportError, OSError, AttributeError):
        return ()
    return rcl, SerializedMessage


_RCL = _load_rcl() if active('gil_free_write') else ()


class _OwnNode:
    """Publishers of the node itself (``trajectory_participant`` false)."""

    def __init__(self, node):
        self.create_publisher = node.create_publisher

    def close(self):
        pass


WRITER_SUFFIX = '_trajectory_writer'  # the trajectory participant's node: <node name><this>


class _WriterParticipant:
    """A DDS participant of the node's own for its large answers, in the node's enclave.

    Fast DDS makes a participant's other writers wait while one writes a large sample to a
    reader in another process. A second rclpy context in the node's domain and SROS2 enclave,
    with one node ``<name>_trajectory_writer`` in the node's namespace (no parameters, no
    rosout); topics are resolved by the node (its remappings apply) and created here.
    """

    def __init__(self, node, enclave):
        import rclpy
        from rclpy.context import Context

        self._main = node
        self.context = Context()
        args = ['--ros-args', '--enclave', enclave] if enclave else []
        rclpy.init(args=args, context=self.context, domain_id=node.context.get_domain_id())
        try:
            self.node = rclpy.create_node(
                node.get_name() + WRITER_SUFFIX,
                namespace=node.get_namespace(),
                context=self.context,
                use_global_arguments=False,
                start_parameter_services=False,
                enable_rosout=False,
            )
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise

    def create_publisher(self, msg_type, topic, qos_profile):
        """A publisher on ``topic`` as the main node resolves it (remapped, namespaced)."""
        return self.node.create_publisher(
            msg_type, self._main.resolve_topic_name(topic), qos_profile
        )

    def close(self):
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def enclave_of(args):
    """The SROS2 enclave given in ROS arguments (``--enclave X`` / ``-e X``), else ''."""
    args = list(args or ())
    ros = False
    for i, a in enumerate(args):
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a in ('--enclave', '-e') and i + 1 < len(args):
            return args[i + 1]
    return ''


def trajectory_writer(node, own_participant, args=None):
    """Where the node creates its trajectory publisher: a participant of its own, or itself.

    The own participant runs in the node's enclave (from ``args``, the process's ROS arguments).
    """
    if not own_participant or not active('own_participant'):
        return _OwnNode(node)
    return _WriterParticipant(node, enclave_of(sys.argv if args is None else args))


def use_fastdds_profile(environ):
    """Point rmw_fastrtps at the packaged ``config/fastdds_node.xml`` in ``environ``.

    ``main`` calls it before ``rclpy.init``: the node runs on the profile unless something else
    configures Fast DDS (another ``RMW_IMPLEMENTATION``, or any of :data:`FASTDDS_ENV` set),
    which is left alone, or ``PT1300_FASTDDS_PROFILE=0`` opts out. The profile frees large
    samples when they leave the DDS histories (without it a node that answered max_points
    trajectories keeps ~15 MB more) and shortens the participant lease (see the file). Returns
    the profile path, or None.
    """
    if (
        not active('fastdds_profile')
        or environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp'
        or any(name in environ for name in FASTDDS_ENV)
        or environ.get('PT1300_FASTDDS_PROFILE', '1').strip().lower() in ('0', 'false', 'no', 'off')
    ):
        return None
    try:
        path = str(model.packaged_config('fastdds_node.xml'))
    except FileNotFoundError:
        return None
    environ.update(
        FASTRTPS_DEFAULT_PROFILES_FILE=path,
        FASTDDS_DEFAULT_PROFILES_FILE=path,
        RMW_FASTRTPS_USE_QOS_FROM_XML='1',
    )
    return path
