"""How the node's process runs: garbage collector, C heap, thread switching, executor, Fast DDS.

None of it changes an answer; each measured reason is in docs/NODE.md ("Latency", "Memory").
"""

from __future__ import annotations

import ctypes
import gc
import time

from pt1300_dynamics.core import model

__all__ = [
    'EXECUTORS',
    'SWITCH_INTERVAL',
    'TRIM_POINTS',
    'MMAP_THRESHOLD',
    'FASTDDS_ENV',
    'GcPauses',
    'fix_mmap_threshold',
    'settle_heap',
    'trim_heap',
    'spin',
    'take_queued',
    'publish_serialized',
    'use_fastdds_profile',
]

EXECUTORS = ('events', 'single_threaded')
# Python switches threads every 5 ms by default: while the worker runs Python code, a message
# would wait up to that long for the GIL. 0.5 ms bounds it (main() sets it).
SWITCH_INTERVAL = 5e-4
TRIM_POINTS = 10_000  # trim the heap after trajectories at least this long (~1 MB of arrays)
# Blocks at least this large are mapped on their own and unmapped when freed (glibc's mmap
# threshold, fixed by fix_mmap_threshold): a 50 000-point trajectory's buffers (3.6 MB in,
# 1.6 MB arrays, 8.4 MB out) go back to the OS whichever thread frees them, and when.
MMAP_THRESHOLD = 1 << 20
# Set, any of these means the user configures Fast DDS: the node's profile is then not used.
FASTDDS_ENV = (
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    'FASTDDS_DEFAULT_PROFILES_FILE',
    'RMW_FASTRTPS_USE_QOS_FROM_XML',
)


class GcPauses:
    """Pauses of Python's cyclic garbage collector, per generation (``gc.callbacks``).

    A full (generation-2) collection walks every tracked object of the process: ~7-10 ms for
    the ~40 000 objects rclpy, numpy and the core leave after start-up, long enough to overflow
    the subscription queue of a 1 kHz stream. The node therefore freezes the start-up heap
    (:func:`settle_heap`); these counters show in the diagnostics that the pauses stay short.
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


def settle_heap():
    """Collect once and freeze what start-up left, so later collections skip it.

    After ``gc.freeze`` the generation-2 collections (triggered by the message objects every
    callback allocates) only walk objects created since: a few hundred, tens of microseconds,
    instead of ~40 000 and 7-10 ms. The collector stays enabled, so reference cycles created
    later are still freed.
    """
    gc.collect()
    gc.freeze()


def fix_mmap_threshold(nbytes=MMAP_THRESHOLD):
    """Fix glibc's mmap threshold at ``nbytes`` (``mallopt(M_MMAP_THRESHOLD)``): True if set.

    By default glibc raises the threshold to the size of every mapped block freed (up to
    32 MB), so the next trajectory's buffers of that size come from the heap, and a buffer
    freed after the node's :func:`trim_heap` (Fast DDS frees a published sample once its
    readers acknowledge it, on its own thread) keeps the heap at its high-water mark: the
    +8.7 MB RSS of some ``make reliability`` runs, one 8.4 MB answer. A fixed threshold also
    stops that adjustment. Call it before the allocations it should govern (``main`` does,
    before ``rclpy.init``). No-op without glibc.
    """
    try:
        return bool(_LIBC[0].mallopt(_M_MMAP_THRESHOLD, int(nbytes)))
    except (IndexError, OSError, AttributeError):
        return False


_M_MMAP_THRESHOLD = -3  # malloc.h


def trim_heap():
    """Give the C heap's free memory back to the OS (glibc ``malloc_trim``); ~2 ms.

    The arrays of a large trajectory (1.6 MB each for 50 000 points) come from the heap once
    glibc has raised its mmap threshold (it does on every large free), and the heap stays at
    its high-water mark: the node trims once a long trajectory's arrays are free, on the
    worker thread (ctypes releases the GIL). No-op without glibc.
    """
    try:
        _LIBC[0].malloc_trim(0)
    except (IndexError, OSError, AttributeError):
        return


def _load_libc():
    import ctypes

    try:
        return [ctypes.CDLL(None)]
    except OSError:
        return []


_LIBC = _load_libc()


def spin(node, executor_name):
    """Drive ``node`` until shutdown.

    ``events`` (default): rclpy's EventsExecutor, driven by a spin_once loop because its
    ``spin()`` hangs in this rclpy (ROS2_ON_PYPI.md); it halves the per-message overhead of the
    wait-set executor (bench/node_latency.py). ``single_threaded``: the classic executor.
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
        while rclpy.ok(context=node.context):
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def take_queued(subscription, limit):
    """The messages waiting in ``subscription``'s queue (at most ``limit``), taken now.

    As rclpy's own ``wait_for_message`` takes (raw subscriptions: bytes); the executor then
    finds the queue empty and calls nothing for the events of these messages.
    """
    out = []
    with subscription.handle:
        while len(out) < limit:
            got = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if got is None:
                break
            out.append(got[0])
    return out


class WriterParticipant:
    """A DDS participant of the node's own, for the answers too large to share one.

    Fast DDS makes the other writers of a participant wait while one of them writes a large
    sample: the 8.4 MB answer of a 50 000-point trajectory to a subscriber in another process
    stopped the node's setpoint answers of a 1 kHz stream for 94-179 ms in 6 runs of 7 on this
    VM, with the write itself off the GIL (:func:`publish_serialized`); written from a
    participant of its own, the longest wait was 13-23 ms in 7 of 7 (docs/NODE.md, "Issue 11
    ... Fifth session"). The participant is a second rclpy :class:`~rclpy.context.Context` in
    the node's domain, with one node, ``<name>_trajectory_writer`` in the node's namespace,
    without ROS arguments, parameter services or rosout: topics are resolved by the main node
    (its remappings and namespace apply) and created here under the resolved name. The Fast
    DDS profile of the process (``use_fastdds_profile``) applies to it as to the node's.
    """

    SUFFIX = '_trajectory_writer'

    def __init__(self, node):
        import rclpy
        from rclpy.context import Context

        self._main = node
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=node.context.get_domain_id())
        try:
            self.node = rclpy.create_node(
                node.get_name() + self.SUFFIX,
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


def publish_serialized(publisher, data):
    """Publish serialized bytes on ``publisher`` without holding the GIL while Fast DDS writes.

    rclpy's ``publish`` keeps the GIL for the whole write: 13-25 ms for an 8.4 MB answer of
    50 000 points here, ~100 ms for the first one (Fast DDS allocating for the large sample),
    ~200 ms under load, and the executor thread answers no setpoint meanwhile (the 200-deep
    queue of a 1 kHz stream overflowed, docs/NODE.md "Issue 11"). ``rcl_publish_serialized_message``
    called through ctypes, as rclpy calls it but with the GIL released, lets the executor run
    while the worker thread publishes. The handle is held (rclpy's context manager) so the
    publisher cannot be destroyed during the call; ``data`` stays referenced (bytes are
    immutable). Without librcl (not expected with rclpy), or if rcl refuses, rclpy's own
    ``publish`` is used, which raises rclpy's error. Returns True if rcl wrote the bytes,
    False if rclpy's ``publish`` was called.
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


_RCL = _load_rcl()


def use_fastdds_profile(environ):
    """Point rmw_fastrtps at the packaged ``config/fastdds_node.xml`` in ``environ``.

    Opt-in (the launch file's ``fastdds_profile:=true``, the benchmarks): the node itself never
    edits its environment. Returns the profile path, or None where something else is already
    configured (another ``RMW_IMPLEMENTATION``, or any of :data:`FASTDDS_ENV` set), which is
    left alone. The environment must be the node process's before ``rclpy.init`` (the
    participant reads the profile when it is created). The profile frees large samples when
    they leave the DDS histories (see the file and docs/NODE.md).
    """
    if environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp' or any(
        name in environ for name in FASTDDS_ENV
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
