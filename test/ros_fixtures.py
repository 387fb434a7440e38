"""ROS 2 fixtures for the node tests: a colcon workspace, the node as its own process, a client.

Import from test modules (``from ros_fixtures import ...``); kept out of conftest.py on purpose.

* :func:`ros_workspace` (session): ``colcon build`` of this repo (pt1300_dynamics and
  msg_defs/pt1300_msgs) into a temp workspace, once; the environment a ROS user gets from
  ``install/setup.sh`` on top of the venv underlay.
* :class:`NodeProcess`: starts ``<prefix>/lib/pt1300_dynamics/dynamics_node`` resolved through the
  ament index (``ament_index_python.get_package_prefix``), as ``ros2 run`` does, and stops it
  with SIGINT (a killed process leaves Fast DDS segments in /dev/shm).
* :class:`Client`: an rclpy node in this process, in its own context, spun by spin_once loops
  (spin_until_future_complete degrades in this rclpy, see ROS2_ON_PYPI.md).

Isolation: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a per-session ROS_DOMAIN_ID.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
CMAKE_FIX = REPO / 'cmake' / 'drop_missing_include_dirs.cmake'
# Per-session domain (Fast DDS accepts 0..232; stay low to keep ports in range).
DOMAIN_ID = 1 + os.getpid() % 100


def ros_available():
    try:
        import colcon_core  # noqa: F401
        import rclpy  # noqa: F401
    except ImportError:
        return False
    return True


requires_ros = pytest.mark.skipif(not ros_available(), reason='rclpy/colcon not installed')


def _sourced_env(install, base_env):
    """The environment after ``. install/setup.sh`` with the venv as underlay."""
    out = subprocess.run(['bash', '-c', f'. "{install}/setup.sh" && env -0'], env=base_env,
                         check=True, capture_output=True).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


def _import_built_interfaces(env):
    """Make the freshly built pt1300_msgs importable in this (already running) process.

    The loader read LD_LIBRARY_PATH at start-up, so the generated extension's libraries are
    preloaded by path (RTLD_GLOBAL); rosidl_typesupport_c finds the typesupport libraries by
    searching LD_LIBRARY_PATH at run time, which os.environ does update.
    """
    for key in ('AMENT_PREFIX_PATH', 'LD_LIBRARY_PATH'):
        os.environ[key] = env.get(key, '')
    for entry in reversed(env.get('PYTHONPATH', '').split(os.pathsep)):
        if entry and entry not in sys.path:
            sys.path.insert(0, entry)
    libs = sorted(Path(env['PT1300_MSGS_PREFIX'], 'lib').glob('libpt1300_msgs__*.so'))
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
    import pt1300_msgs.msg  # noqa: F401


@pytest.fixture(scope='session')
def ros_workspace(tmp_path_factory):
    """Build the repo with colcon into a temp workspace; return the run-time environment."""
    if not ros_available():
        pytest.skip('rclpy/colcon not installed (make setup installs them)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    env = dict(os.environ, PATH=f'{VENV / "bin"}{os.pathsep}{os.environ.get("PATH", "")}',
               AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               PYTHONDONTWRITEBYTECODE='1')
    cmd = [str(VENV / 'bin' / 'colcon'), '--log-base', str(ws / 'log'), 'build',
           '--base-paths', str(REPO), str(REPO / 'msg_defs'),
           '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install'),
           '--cmake-args', f'-DCMAKE_PROJECT_INCLUDE={CMAKE_FIX}',
           f'-DPython3_EXECUTABLE={VENV / "bin" / "python"}', '-DBUILD_TESTING=OFF']
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f'colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}')
    run_env = _sourced_env(ws / 'install', dict(os.environ, AMENT_PREFIX_PATH=str(VENV)))
    run_env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   PT1300_MSGS_PREFIX=str(ws / 'install' / 'pt1300_msgs'),
                   PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    run_env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)  # let the node set its own libs
    _import_built_interfaces(run_env)
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return {'env': run_env, 'root': ws, 'build_log': proc.stdout}


def node_executable(env):
    """``<prefix>/lib/pt1300_dynamics/dynamics_node`` through the ament index, as ros2 run."""
    code = ('from ament_index_python.packages import get_package_prefix; '
            'print(get_package_prefix("pt1300_dynamics"))')
    prefix = subprocess.run([str(VENV / 'bin' / 'python'), '-c', code], env=env, check=True,
                            capture_output=True, text=True).stdout.strip()
    exe = Path(prefix) / 'lib' / 'pt1300_dynamics' / 'dynamics_node'
    if not os.access(exe, os.X_OK):
        raise FileNotFoundError(f'no executable {exe}')
    return exe


class NodeProcess:
    """``dynamics_node`` in its own process; ``stop()`` ends it with SIGINT and returns the log."""

    def __init__(self, env, params_file=None, params=(), log_path=None, ros_args=()):
        args = [str(node_executable(env)), '--ros-args', *ros_args]
        if params_file is not None:
            args += ['--params-file', str(params_file)]
        for key, value in params:
            args += ['-p', f'{key}:={value}']
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'w')  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(args, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def log(self):
        self._log.flush()
        return self.log_path.read_text()

    def stop(self, timeout=10.0):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait(5)
        self._log.close()
        return self.log_path.read_text()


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

    def call(self, client, request, timeout=10.0):
        assert self.spin_until(client.service_is_ready, timeout), f'{client.srv_name} not ready'
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout), f'{client.srv_name}: no answer'
        return future.result()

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
    cannot be serialised fails the test) and a deserialised copy lands in ``outbox[key]``
    (``state``, ``pose``, ``effort``, ``trajectory``, ``diagnostics``); the node refills its
    streaming messages in place, so references would not do.

    The node computes multi-point messages on its worker thread; with ``settle`` (default) each
    call of an input callback here waits for the worker and collects its results, as the
    executor would, so a test sees the answer (or refusal) right after the call.
    """

    PUBLISHERS = {'state': '_pub_state', 'pose': '_pub_pose', 'effort': '_pub_effort',
                  'trajectory': '_pub_traj', 'diagnostics': '_pub_diag'}

    def __init__(self, params=None, name='pt1300_in_process', settle=True):
        import rclpy
        from rclpy.context import Context
        from rclpy.parameter import Parameter
        from rclpy.serialization import deserialize_message, serialize_message

        from pt1300_dynamics.node import DynamicsNode
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        try:
            self.node = DynamicsNode(context=self.context, parameter_overrides=overrides)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        self.outbox = {key: [] for key in self.PUBLISHERS}
        for key, attr in self.PUBLISHERS.items():
            pub = getattr(self.node, attr)
            box, publish, msg_type = self.outbox[key], pub.publish, pub.msg_type

            def capture(msg, box=box, publish=publish, msg_type=msg_type):
                publish(msg)
                box.append(deserialize_message(serialize_message(msg), msg_type))
            pub.publish = capture
        if settle:
            for attr in ('_on_joint_trajectory', '_on_cartesian_trajectory'):
                setattr(self.node, attr, self._settled(getattr(self.node, attr)))

    def _settled(self, callback):
        def call(msg):
            callback(msg)
            assert self.node._finish_trajectories(timeout=60.0), 'trajectory worker stuck'
        return call

    def clear(self):
        for box in self.outbox.values():
            box.clear()

    def published(self):
        """Number of messages captured so far, all topics but diagnostics."""
        return sum(len(v) for k, v in self.outbox.items() if k != 'diagnostics')

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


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
