"""A client of the simulated cell and of dynamics_node: send, set, record, on the cell's sim time.

What the closed-loop bench and the cell's tests do over ROS, in one place: publish a trajectory
to the node (``joint_trajectory``) or straight to the controller
(``<controller>/joint_trajectory``), set a node's parameters, call ``~/apply_wrench``, and
record what comes back (``joint_states``, the controller's topic, anything else listened to),
each message with its header stamp. An executor serves the client on a thread of its own, so
recording goes on while the caller waits.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pt1300_dynamics.ros.send import joint_trajectory_message

__all__ = [
    'States',
    'CellClient',
    'Executable',
    'executable_path',
    'launched_cell',
    'stamp_of',
    'trajectory',
]

NS = 1_000_000_000


def _qos(depth):
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def stamp_of(msg: Any) -> int:
    """A message's ``header.stamp`` in ns."""
    s = msg.header.stamp
    return int(s.sec) * NS + int(s.nanosec)


def trajectory(
    names: Sequence[str],
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    qdd: npt.ArrayLike | None = None,
    stamp_ns: int = 0,
    effort: npt.ArrayLike | None = None,
) -> JointTrajectory:
    """A ``JointTrajectory`` stamped ``stamp_ns`` (0: start at receipt).

    :func:`~pt1300_dynamics.ros.send.joint_trajectory_message` of the points, with ``effort``
    (n, j) if given.
    """
    msg = joint_trajectory_message(names, t, q, qd, qdd)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), NS)
    if effort is not None:
        effort = np.asarray(effort, dtype=float)
        for p, e in zip(msg.points, effort):
            p.effort = e.tolist()
    return msg


class States(NamedTuple):
    """Recorded joint states: ``t`` (n,) s, ``q``, ``qd``, ``effort`` (n, 4), robot joint order."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray


class CellClient:
    """An rclpy node in its own context, spun on its own thread.

    Parameters
    ----------
    name : str
        Node name.
    controller : str
        The cell's controller name (its topics ``/<controller>/...``).
    node_input : str
        dynamics_node's trajectory input topic.
    joint_states : str
        The cell's joint states topic.
    domain_id : int, optional
        Default: ROS_DOMAIN_ID.
    """

    def __init__(
        self,
        name: str = 'pt1300_cell_client',
        controller: str = 'arm_controller',
        node_input: str = '/joint_trajectory',
        joint_states: str = '/joint_states',
        domain_id: int | None = None,
    ) -> None:
        self.context = Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(context=self.context, **kwargs)
        self.node = rclpy.create_node(name, context=self.context)
        self.controller = controller
        self._lock = threading.Lock()
        self._states = []
        self.inbox = {}
        self.node.create_subscription(JointState, joint_states, self._on_state, _qos(1000))
        self._clock_ns = -NS
        latest = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self.node.create_subscription(Clock, '/clock', self._on_clock, latest)
        self.controller_topic = f'/{controller}/joint_trajectory'
        self.sent_to_controller = self.listen(JointTrajectory, self.controller_topic)
        self.publishers = {
            'node': self.node.create_publisher(JointTrajectory, node_input, _qos(10)),
            'controller': self.node.create_publisher(
                JointTrajectory, self.controller_topic, _qos(10)
            ),
        }
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f'{name}-executor', daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and rclpy.ok(context=self.context):
            try:
                self._executor.spin_once(timeout_sec=0.02)
            except Exception:  # shut down under us
                if self._stop.is_set():
                    break
                raise

    def _on_clock(self, msg):
        self._clock_ns = int(msg.clock.sec) * NS + int(msg.clock.nanosec)

    def _on_state(self, msg):
        self._states.append(
            (stamp_of(msg), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
        )

    # ---------------------------------------------------------------------------- reading
    def listen(self, msg_type: type, topic: str, depth: int = 100) -> list:
        """Every message on ``topic`` from now on, appended to the list returned."""
        box = self.inbox.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append, _qos(depth))
        return box

    def sim_time(self) -> float:
        """The stamp of the latest joint state recorded, s (-1 before the first).

        What :meth:`wait_sim` waits on: once it reached ``t``, every state up to ``t`` is in
        :meth:`states`. It trails the cell when the recording falls behind; :meth:`sim_now`
        does not.
        """
        states = self._states
        return states[-1][0] / NS if states else -1.0

    def sim_now(self) -> float:
        """The latest ``/clock``, s (-1 before the first): what to stamp a trajectory from."""
        return max(self._clock_ns / NS, self.sim_time())

    def states(self, t0: float = -np.inf, t1: float = np.inf) -> States:
        """The joint states recorded with stamps in ``[t0, t1]`` s."""
        rows = [s for s in list(self._states) if t0 <= s[0] / NS <= t1]
        if not rows:
            return States(*(np.empty((0,) if k == 0 else (0, 4)) for k in range(4)))
        t = np.array([r[0] for r in rows]) / NS
        return States(t, *(np.array([r[k] for r in rows], dtype=float) for k in (1, 2, 3)))

    def forget_states(self) -> None:
        """Drop the recorded joint states (a long run keeps only what it needs)."""
        self._states = []

    # ---------------------------------------------------------------------------- waiting
    @staticmethod
    def wait_for(predicate: Callable[[], bool], timeout: float = 30.0, poll: float = 0.005):
        """Until ``predicate()`` (polled; the executor thread receives meanwhile); its value."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(poll)
        return predicate()

    def wait_sim(self, t: float, timeout: float = 120.0) -> bool:
        """Until the cell's sim time reaches ``t`` s."""
        return self.wait_for(lambda: self.sim_time() >= t, timeout)

    def wait_matched(self, *keys: str, timeout: float = 30.0) -> bool:
        """Until each publisher of ``keys`` ('node', 'controller') has a subscriber."""
        return self.wait_for(
            lambda: all(self.publishers[k].get_subscription_count() > 0 for k in keys), timeout
        )

    # ---------------------------------------------------------------------------- acting
    def send(self, key: str, msg: JointTrajectory) -> None:
        """Publish ``msg`` to the node (``'node'``) or the controller (``'controller'``)."""
        self.publishers[key].publish(msg)

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 10.0) -> Any:
        """A service's response (one resend if none came within ``timeout``)."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'{name}: no service')
            for _ in range(2):
                future = client.call_async(request)
                if self.wait_for(future.done, timeout):
                    return future.result()
                client.remove_pending_request(future)
            raise TimeoutError(f'{name}: no answer')
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node: str, **values: Any) -> list:
        """Set parameters of ``node`` (its fully qualified name); the results, each checked."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        results = self.call(SetParameters, f'{node}/set_parameters', request).results
        for (key, value), r in zip(values.items(), results):
            if not r.successful:
                raise ValueError(f'{node}: {key} = {value!r} refused: {r.reason}')
        return list(results)

    @contextmanager
    def slowed(
        self, factor: float, restore: float, cell: str = '/sim_cell', settle: float = 0.2
    ) -> Iterator[None]:
        """The cell at ``real_time_factor = factor`` inside the block, ``restore`` after it.

        What a test or a bench does while it tells the cell and the node something that, in a
        cell, happens at one instant (a pick and its announcement, a trajectory and its start):
        their wall-time latencies then cost ``factor`` as much sim time, so a loaded machine
        does not move the run's timeline. The block starts once the recording has caught up
        with the slowed cell (``settle`` s of wall time), so :meth:`sim_now` is the cell's time.
        """
        self.set_parameters(cell, real_time_factor=float(factor))
        time.sleep(settle)
        try:
            yield
        finally:
            self.set_parameters(cell, real_time_factor=float(restore))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._executor.remove_node(self.node)
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def executable_path(name: str, env: dict | None = None) -> Path:
    """``<prefix>/lib/pt1300_dynamics/<name>`` through the ament index, as ``ros2 run`` finds it."""
    code = (
        'from ament_index_python.packages import get_package_prefix; '
        'print(get_package_prefix("pt1300_dynamics"))'
    )
    import sys

    prefix = subprocess.run(
        [sys.executable, '-c', code], env=env, check=True, capture_output=True, text=True
    ).stdout.strip()
    exe = Path(prefix) / 'lib' / 'pt1300_dynamics' / name
    if not os.access(exe, os.X_OK):
        raise FileNotFoundError(f'no executable {exe} (build the workspace and source it)')
    return exe


class RosProcess:
    """An executable in its own process, its output in ``log_path``.

    :meth:`stop` ends it with SIGINT (its own shutdown runs) and returns its log.
    """

    def __init__(
        self, args: Sequence[str], log_path: str | os.PathLike, env: dict | None = None
    ) -> None:
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'w')  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(
            list(args), env=env, stdout=self._log, stderr=subprocess.STDOUT
        )

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def stop(self, timeout: float = 15.0) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait(5)
        self._log.close()
        return self.log_path.read_text()


class Executable(RosProcess):
    """``ros2 run pt1300_dynamics <name> --ros-args --params-file F [-r from:=to ...]``.

    ``parameters``: the node's parameters, written to a parameter file for its name; ``remaps``:
    ``(from, to)`` pairs.
    """

    def __init__(
        self,
        name: str,
        parameters: dict,
        log_path: str | os.PathLike,
        remaps: Sequence[tuple[str, str]] = (),
        env: dict | None = None,
        node_name: str | None = None,
    ) -> None:
        import yaml

        self.parameters = dict(parameters)
        fd, self.params_path = tempfile.mkstemp(prefix=f'{name}_', suffix='.yaml')
        with os.fdopen(fd, 'w') as fh:
            yaml.safe_dump({node_name or name: {'ros__parameters': dict(parameters)}}, fh)
        args = [str(executable_path(name, env)), '--ros-args', '--params-file', self.params_path]
        for a, b in remaps:
            args += ['-r', f'{a}:={b}']
        super().__init__(args, log_path, env)

    def stop(self, timeout: float = 15.0) -> str:
        log = super().stop(timeout)
        os.unlink(self.params_path)
        return log


def launched_cell(
    share: str | os.PathLike,
    arguments: dict,
    log_dir: str | os.PathLike,
    env: dict | None = None,
    cell: dict | None = None,
    node: dict | None = None,
) -> list[Executable]:
    """``sim_cell`` and ``dynamics_node`` as ``launch/sim_cell.launch.py`` starts them, started.

    ``launch`` is not on PyPI: the launch file's own ``configuration`` gives each node's
    parameters and remappings for the launch ``arguments`` (name -> value, over the file's
    defaults; relative paths in ``share``, the package's share directory or the source tree).
    ``cell`` and ``node``: parameters over those (the node's ``params_file`` read first, then
    what the launch file sets, as launch_ros applies them in order). Logs go to
    ``log_dir``/cell.log and node.log.
    """
    import importlib.util

    import yaml

    share = Path(share)
    spec = importlib.util.spec_from_file_location(
        'pt1300_sim_cell_launch', share / 'launch' / 'sim_cell.launch.py'
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # launch and launch_ros are imported only when launching
    args = {name: default for name, (default, _) in module.ARGUMENTS.items()}
    args.update({name: str(value) for name, value in arguments.items()})
    conf = module.configuration(args, share=lambda *p: str(share.joinpath(*p)))
    cell_params = dict(conf['sim_cell']['parameters'][0])
    cell_params.update(cell or {})
    node_file, node_over = conf['dynamics_node']['parameters']
    node_params = yaml.safe_load(Path(node_file).read_text())['dynamics_node']['ros__parameters']
    node_params.update(node_over)
    node_params.update(node or {})
    log_dir = Path(log_dir)
    return [
        Executable('sim_cell', cell_params, log_dir / 'cell.log', env=env),
        Executable(
            'dynamics_node',
            node_params,
            log_dir / 'node.log',
            remaps=conf['dynamics_node']['remappings'],
            env=env,
        ),
    ]
