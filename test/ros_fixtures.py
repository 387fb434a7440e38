"""ROS 2 fixtures for the node tests: a colcon workspace, the node as its own process, a client.

Import from test modules (``from ros_fixtures import ...``); kept out of conftest.py on purpose.

* :func:`ros_workspace` (session): what a ROS user does, once: this repository under ``src/`` of a
  fresh workspace, a plain ``colcon build`` there (no ``--base-paths``: colcon must find every
  package on its own), then ``install/setup.sh`` sourced on top of the underlay in the
  environment (``AMENT_PREFIX_PATH``: a sourced ROS installation, or this repo's venv, which
  ``make test`` puts there as /opt/ros/jazzy would be).
* :func:`NodeProcess`: starts ``<prefix>/lib/pt1300_dynamics/dynamics_node`` resolved through the
  ament index (``ament_index_python.get_package_prefix``), as ``ros2 run`` does, and stops it
  with SIGINT (a killed process leaves Fast DDS segments in /dev/shm).
* :class:`Client`: an rclpy node in this process, in its own context, spun by spin_once loops
  (spin_until_future_complete slows down call after call in the PyPI rclpy 7.1.6).

Isolation: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a per-session ROS_DOMAIN_ID from a range
reserved for tests, 200-229 unless PT1300_TEST_DOMAIN_IDS=a-b says otherwise (within 0-232, the
ids Fast DDS's ports allow on Linux), never the caller's ROS_DOMAIN_ID: on a cell PC that is the
live cell's domain. The run's id starts from its pid and skips ids in use on this host
(bench/domain_ids.py, shared with the benchmarks).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYTHON = Path(sys.executable)
# The PyPI wheels' export files name a non-existent /opt/python include dir; this CMake file
# drops such dirs from imported targets (a no-op on a ROS host). See the file.
CMAKE_FIX = REPO / 'cmake' / 'drop_missing_include_dirs.cmake'


def _run_domain_id():
    """This run's domain id, from the reserved range of bench/domain_ids.py."""
    bench = str(REPO / 'bench')
    if bench not in sys.path:
        sys.path.insert(0, bench)
    from domain_ids import pick_domain_id

    return pick_domain_id()


DOMAIN_ID = _run_domain_id()


def ros_missing():
    """Why the ROS tests cannot run here ('' when they can)."""
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return 'rclpy is not importable (source a ROS 2 Jazzy installation, or make test)'
    if not os.environ.get('AMENT_PREFIX_PATH'):
        return 'no ROS underlay: AMENT_PREFIX_PATH is not set (source one, or make test)'
    if shutil.which('colcon') is None:
        return 'colcon is not on PATH'
    return ''


def ros_available():
    return not ros_missing()


requires_ros = pytest.mark.skipif(not ros_available(), reason=ros_missing() or 'ROS available')


def _sourced_env(install, base_env):
    """The environment after ``. install/setup.sh`` on top of ``base_env``'s underlay."""
    out = subprocess.run(
        ['bash', '-c', f'. "{install}/setup.sh" && env -0'],
        env=base_env,
        check=True,
        capture_output=True,
    ).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


def _import_built_interfaces(env, prefix):
    """Make the freshly built ``pt1300_dynamics.msg``/``.srv`` importable in this process.

    This process imported ``pt1300_dynamics`` from the source tree before the build; the
    generated interface modules live in the installed copy, whose site-packages joins
    ``sys.path`` (pt1300_dynamics/interface_finder.py takes msg/ and srv/ from there, nothing
    else). The loader read LD_LIBRARY_PATH at start-up, so the generated extension's libraries
    are preloaded by path (RTLD_GLOBAL); rosidl_typesupport_c finds the typesupport libraries
    by searching LD_LIBRARY_PATH at run time, which os.environ does update.
    """
    for key in ('AMENT_PREFIX_PATH', 'LD_LIBRARY_PATH'):
        os.environ[key] = env.get(key, '')
    site = str(sorted(Path(prefix, 'lib').glob('python3*/site-packages'))[0])
    if site not in sys.path:
        sys.path.append(site)
    libs = sorted(Path(prefix, 'lib').glob('libpt1300_dynamics__*.so'))
    pending = list(libs)
    for _ in range(len(libs)):  # load in dependency order by retrying
        failed = []
        for lib in pending:
            try:
                ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            except OSError:
                failed.append(lib)
        pending = failed
        if not pending:
            break
    import pt1300_dynamics.msg  # noqa: F401
    import pt1300_dynamics.srv  # noqa: F401


def colcon_build(ws, env=None):
    """``colcon build`` in workspace ``ws`` as a user types it; returns the CompletedProcess.

    The only arguments are the CMake ones the PyPI wheels need (the include-dir fix and this
    interpreter for rosidl's Python generator); on a ROS host both are harmless.
    """
    env = dict(os.environ if env is None else env)
    env.setdefault('CMAKE_PREFIX_PATH', env.get('AMENT_PREFIX_PATH', ''))
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    cmd = [
        shutil.which('colcon'),
        'build',
        '--cmake-args',
        f'-DCMAKE_PROJECT_INCLUDE={CMAKE_FIX}',
        f'-DPython3_EXECUTABLE={PYTHON}',
    ]
    return subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True)


def make_workspace(root):
    """A fresh workspace with this repository at ``src/pt1300_dynamics`` (a symlink)."""
    (root / 'src').mkdir(parents=True)
    (root / 'src' / 'pt1300_dynamics').symlink_to(REPO, target_is_directory=True)
    return root


@pytest.fixture(scope='session')
def ros_workspace(tmp_path_factory):
    """Build the repo with a plain colcon build in a temp workspace; the run-time environment."""
    missing = ros_missing()
    if missing:
        pytest.skip(missing)
    ws = make_workspace(tmp_path_factory.mktemp('colcon_ws'))
    proc = colcon_build(ws)
    if proc.returncode != 0:
        raise RuntimeError(f'colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}')
    run_env = _sourced_env(ws / 'install', dict(os.environ))
    run_env.update(
        ROS_DOMAIN_ID=str(DOMAIN_ID),
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        PYTHONUNBUFFERED='1',
        RCUTILS_LOGGING_BUFFERED_STREAM='0',
    )
    run_env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)  # let the node set its own libs
    prefix = ws / 'install' / 'pt1300_dynamics'
    _import_built_interfaces(run_env, prefix)
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return {'env': run_env, 'root': ws, 'prefix': prefix, 'build_log': proc.stdout}


def node_executable(env):
    """``<prefix>/lib/pt1300_dynamics/dynamics_node`` through the ament index, as ros2 run."""
    from pt1300_dynamics.ros.cell_client import executable_path

    return executable_path('dynamics_node', env)


def NodeProcess(env, params_file=None, params=(), log_path=None, ros_args=()):  # noqa: N802
    """``dynamics_node`` in its own process (a ``RosProcess``: ``stop()`` returns the log)."""
    from pt1300_dynamics.ros.cell_client import RosProcess

    args = [str(node_executable(env)), '--ros-args', *ros_args]
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for key, value in params:
        args += ['-p', f'{key}:={value}']
    return RosProcess(args, log_path, env)


class Client:
    """A test-side rclpy node with helpers that spin while waiting."""

    def __init__(self, name='pt1300_test_client'):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.inbox = {}

    def listen(self, msg_type, topic, qos=10):
        """Collect every message on ``topic`` into ``self.inbox[topic]``."""
        box = self.inbox.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def matched(self, *publishers):
        """True once each of ``publishers`` has a subscriber and every listened topic a publisher.

        Wait for it before sending: a reliable volatile writer drops what it wrote before it
        matched, and the node answers a short trajectory within a fraction of a second.
        """
        return all(p.get_subscription_count() > 0 for p in publishers) and all(
            s.get_publisher_count() > 0 for s in self.node.subscriptions
        )

    def spin_until(self, predicate, timeout=10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def publish_until(self, pub, msg, predicate, timeout=20.0, period=2.0):
        """Publish ``msg`` on ``pub``, again every ``period`` s, until ``predicate()``.

        For answers that come from another DDS participant than the one :meth:`matched` saw
        match ``pub`` (the node's trajectory writer, process.trajectory_writer): this reader
        can see that writer before the writer has matched this reader, and a reliable volatile
        writer drops what it wrote before that. The node answers each message it receives.
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            pub.publish(msg)
            if self.spin_until(predicate, min(period, max(0.0, end - time.monotonic()))):
                return True
        return predicate()

    def call(self, client, request, timeout=10.0, resend=True):
        """The response to ``request``, sent again once if none came within ``timeout``.

        ``service_is_ready`` says the client has matched the service, not that the service has
        matched the client's response reader: a server that answers before that drops the
        response (rmw_fastrtps waits 100 ms for the match, ros2/rmw_fastrtps#390 and #467),
        which a loaded machine hits right after a node starts. The node's services are pure
        functions of their request, so one resend is safe; ``resend=False`` for others.
        """
        assert self.spin_until(client.service_is_ready, timeout), f'{client.srv_name} not ready'
        for _ in range(2 if resend else 1):
            future = client.call_async(request)
            if self.spin_until(future.done, timeout):
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f'{client.srv_name}: no answer')

    def close(self):
        import rclpy

        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class InProcessNode:
    """``DynamicsNode`` constructed in this process (own context) with its publishes captured.

    For tests that drive the callbacks and service handlers directly (fuzzing, faults): no
    executor, no discovery. Every publish goes through the real publisher (so a message that
    cannot be serialised fails the test; the worker's bytes through rcl, as
    ``process.publish_serialized`` writes them) and a deserialised copy (of the bytes, where
    the node publishes bytes) lands in ``outbox[key]``
    (``state``, ``pose``, ``effort``, ``trajectory``, ``diagnostics``, ``monitor/collision``,
    ``monitor/payload``, ``monitor/external_effort``); the node refills its
    streaming messages in place, so references would not do.

    The node computes multi-point messages on its worker thread; with ``settle`` (default) each
    call of an input callback here waits for the worker and collects its results, as the
    executor would, so a test sees the answer (or refusal) right after the call.
    """

    def __init__(self, params=None, name='pt1300_in_process', settle=True):
        import rclpy
        from rclpy.context import Context
        from rclpy.parameter import Parameter
        from rclpy.serialization import deserialize_message, serialize_message

        from pt1300_dynamics.ros.node import DynamicsNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        try:
            self.node = DynamicsNode(context=self.context, parameter_overrides=overrides)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        publishers = dict(self.node.outputs.publishers)
        publishers.update({f'monitor/{k}': p for k, p in self.node.monitor.publishers.items()})
        self.outbox = {key: [] for key in publishers}
        records = {}  # publisher -> record(msg)
        for key, pub in publishers.items():
            box, publish, msg_type = self.outbox[key], pub.publish, pub.msg_type

            def record(msg, box=box, msg_type=msg_type):
                data = msg if isinstance(msg, bytes) else serialize_message(msg)
                box.append(deserialize_message(data, msg_type))

            def capture(msg, publish=publish, record=record):
                publish(msg)  # bytes (what the node serialised itself) or a message object
                record(msg)

            pub.publish = capture
            records[pub] = record
        # Bytes the worker writes without the GIL go past pub.publish: record them there too.
        self._records = records
        _RECORDS.update(records)
        _record_publish_serialized()
        if settle:
            for attr in ('on_joint_trajectory', 'on_cartesian_trajectory'):
                setattr(self.node, attr, self._settled(getattr(self.node, attr)))

    def _settled(self, callback):
        def call(msg):
            callback(msg)
            assert self.node.finish_trajectories(timeout=60.0), 'trajectory worker stuck'

        return call

    def clear(self):
        for box in self.outbox.values():
            box.clear()

    def published(self):
        """Number of messages captured so far, all topics but diagnostics."""
        return sum(len(v) for k, v in self.outbox.items() if k != 'diagnostics')

    def close(self):
        import rclpy

        for pub in self._records:
            _RECORDS.pop(pub, None)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


_RECORDS = {}  # publisher of a live InProcessNode -> its record(msg)


def _record_publish_serialized():
    """Wrap process.publish_serialized once: what rcl writes for a recorded publisher is recorded.

    (When it falls back to ``publisher.publish``, the capture there records it.)
    """
    from pt1300_dynamics.ros import process

    if getattr(process.publish_serialized, 'records', None) is _RECORDS:
        return

    def publish_serialized(publisher, data, publish=process.publish_serialized):
        written = publish(publisher, data)
        record = _RECORDS.get(publisher)
        if written and record is not None:
            record(data)
        return written

    publish_serialized.records = _RECORDS
    process.publish_serialized = publish_serialized


def shm_entries():
    """Names in /dev/shm now (Fast DDS keeps its shared-memory segments and locks there)."""
    try:
        return set(os.listdir('/dev/shm'))
    except FileNotFoundError:
        return set()


def _open_by_someone(path):
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if any(os.readlink(fd) == path for fd in (proc / 'fd').iterdir()):
                return True
            if path in (proc / 'maps').read_text():
                return True
        except OSError:
            continue
    return False


def clean_shm(before):
    """Remove Fast DDS entries created since ``before`` that no live process still uses.

    A SIGKILLed node cannot unlink its segments; call this after a test that kills one.
    Returns the names removed.
    """
    removed = []
    for name in sorted(shm_entries() - before):
        path = f'/dev/shm/{name}'
        if 'fastrtps' in name and not _open_by_someone(path):
            try:
                os.unlink(path)
                removed.append(name)
            except OSError:
                pass
    return removed
