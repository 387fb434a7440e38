"""``dynamics_node``: PT1300 feedforward torques and tool0 pose over ROS 2 (Jazzy).

Wiring only: every message goes through the input table (:mod:`pt1300_dynamics.control.rules`)
to the ROS-free :class:`~pt1300_dynamics.control.server.FeedforwardServer`, whose answers come
back through :class:`~pt1300_dynamics.ros.outputs.NodeOutputs`. Parameters come from the table
of :mod:`~pt1300_dynamics.ros.parameters`, services from :mod:`~pt1300_dynamics.ros.services`,
process tuning from :mod:`~pt1300_dynamics.ros.process`.

Topics (names are parameters; relative, so ``__ns`` remapping works)::

    in   joint_trajectory              trajectory_msgs/JointTrajectory (read as raw CDR)
    in   cartesian_trajectory          trajectory_msgs/MultiDOFJointTrajectory (tool0)
    in   /joint_states                 sensor_msgs/JointState, the cell's measured state
    out  feedforward/joint_states      sensor_msgs/JointState (position, velocity, effort)
    out  feedforward/pose              geometry_msgs/PoseStamped (tool0, as TF has it)
    out  feedforward/effort_components pt1300_dynamics/msg/EffortComponents (by cause)
    out  feedforward/trajectory        trajectory_msgs/JointTrajectory for the controller
    out  (effort_command_topic)        std_msgs/Float64MultiArray during playback, optional
    out  /diagnostics                  diagnostic_msgs/DiagnosticArray
    out  monitor/external_effort, monitor/collision, monitor/payload (ros/monitor.py)

A one-point message is a setpoint, answered at once on the state topics with the input's
stamp. A multi-point message is answered with the feedforward trajectory (on a worker thread),
then played back on the state topics at ``publish_rate`` from the answer's explicit start.
"""

from __future__ import annotations

import os
import sys
import traceback

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from pt1300_dynamics.control import rules
from pt1300_dynamics.control.accounting import Accounting, Thresholds
from pt1300_dynamics.control.jtc import ConfigError as ControllerConfigError
from pt1300_dynamics.control.jtc import JtcConfig
from pt1300_dynamics.control.rules import InputError
from pt1300_dynamics.control.server import FeedforwardServer, Settings, compute_trajectory
from pt1300_dynamics.control.worker import TrajectoryWorker
from pt1300_dynamics.core.interpolation import JointPoints
from pt1300_dynamics.core.model import load_robot
from pt1300_dynamics.io import cdr
from pt1300_dynamics.ros import convert, parameters, process, services
from pt1300_dynamics.ros.monitor import NodeMonitor
from pt1300_dynamics.ros.outputs import NodeOutputs, qos

__all__ = ['DynamicsNode', 'main', 'INPUT_DEPTH']

NODE_NAME = 'dynamics_node'
INPUT_DEPTH = parameters.by_name('input_depth').default
_LOG_PERIOD = 1.0  # s between two log lines of the same refusal kind
_SHUTDOWN_ACK_S = 0.15  # s the last hold torque may take to be acknowledged at shutdown


def controller_config(p):
    """The consuming controller (a JTC) as the node's parameters describe it."""
    return JtcConfig(
        joints=tuple(p['joint_names']),
        command_interfaces=tuple(p['controller_command_interfaces']),
        state_interfaces=('position', 'velocity'),
        allow_partial_joints_goal=p['allow_partial_joints_goal'],
        allow_nonzero_velocity_at_trajectory_end=p['allow_nonzero_velocity_at_trajectory_end'],
        update_rate=max(1, round(1.0 / p['controller_period'])),
    )


class DynamicsNode(Node):
    """Feedforward torques (Kane closed chain with the drive train) and tool0 pose.

    Public seams (what tests and in-process callers use): :attr:`server`, :attr:`accounting`,
    :attr:`outputs` (its ``publishers``), :attr:`service_callbacks`,
    :meth:`on_joint_trajectory`, :meth:`on_cartesian_trajectory`, :meth:`on_measured_state`,
    :meth:`playback_tick`, :meth:`finish_trajectories`, :meth:`publish_diagnostics`,
    :meth:`hold_on_shutdown`.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p, robot = parameters.declare(self, load_robot)
        names = tuple(p['joint_names'])
        try:
            controller = controller_config(p)
        except ControllerConfigError as exc:
            raise ValueError(f'parameter controller_command_interfaces: {exc}') from None
        settings = Settings(
            robot.with_payload(mass=p['payload_mass']),
            names,
            p['max_points'],
            p['ik_branch'],
            p['resample_period'],
            p['include_drive'],
            controller,
            p['controller_period'],
            p['start_lead'],
        )
        self._payload_max = p['payload_mass_max']
        self.accounting = Accounting(
            Thresholds(
                p['diagnostics_rejection_error'],
                p['diagnostics_compute_warn_ms'],
                p['diagnostics_compute_error_ms'],
            ),
            log_period=_LOG_PERIOD,
        )
        self._gc = process.GcPauses()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.outputs = NodeOutputs(
            self, p, lambda: self.server.robot, self.playback_tick, self.accounting.messages_out
        )
        self.server = FeedforwardServer(settings, self.accounting, self.outputs)
        self.monitor = NodeMonitor(self, p, self.server, self.outputs.publishers['diagnostics'])
        # raw=True: the bytes, parsed with numpy (io/cdr.py), not one Python object per point
        self._joint_sub = self.create_subscription(
            JointTrajectory,
            p['joint_trajectory_topic'],
            self.on_joint_trajectory,
            qos(p['input_depth']),
            raw=True,
        )
        self._input_depth = p['input_depth']
        self.create_subscription(
            MultiDOFJointTrajectory,
            p['cartesian_trajectory_topic'],
            self.on_cartesian_trajectory,
            qos(),
        )
        # As deep as the input: a measurement overwritten in the queue is a gap the observer
        # integrates over (at 1 kHz, keep-last 10 loses them whenever the node is 10 ms late).
        self.create_subscription(
            JointState,
            p['measured_joint_states_topic'],
            self.on_measured_state,
            qos(p['input_depth']),
        )
        # name -> callback(request, response), what each ~/<name> service runs
        self.service_callbacks = services.register(
            self,
            services.ServiceContext(
                names=list(names),
                payload_max=self._payload_max,
                max_plan_samples=p['max_plan_samples'],
                settings=lambda: self.server.settings,
                frame_id=lambda: self.outputs.pose_frame_id,
                stamp=lambda: self.get_clock().now().to_msg(),
                apply_payload=self._apply_payload,
            ),
        )
        self.create_timer(p['diagnostics_period'], self.publish_diagnostics)
        self._worker = self._wake = None
        self._trim_pending = False  # a large message came: its freed memory to give back
        if p['trajectory_worker']:
            self._worker = self.server.worker = self._start_worker(p['executor'])
        self._warm_up()
        log = self.get_logger()
        log.info(convert.startup_summary(robot, p))
        for line in convert.startup_notes(robot, p):
            log.info(line)
        log.info(self.monitor.startup_line())
        self.publish_diagnostics()  # the first report at once: its first-use costs in start-up

    def _start_worker(self, executor):
        """The worker for multi-point messages; it wakes the executor when a result is ready.

        The EventsExecutor has no guard conditions: a timer reset is its thread-safe wake-up.
        """
        if executor == 'events':
            self._wake = self.create_timer(0.0, self._on_trajectories_done)
            self._wake.cancel()
            wake = self._wake.reset
        else:
            wake = self.create_guard_condition(self._on_trajectories_done).trigger
        return TrajectoryWorker(
            self.server.compute,
            wake,
            max_waiting=self.server.settings.max_points,
            refusals=(InputError,),
            name='pt1300-trajectories',
        )

    def _warm_up(self):
        """Run each per-message path once, so that the first message is not the slow one."""
        s = self.server.settings
        lim = s.robot.limits
        q = 0.5 * (lim.position_lower + lim.position_upper)
        data = cdr.build_joint_trajectory(
            0, 0, '', s.names, [0], [0], [q], np.empty((1, 0)), np.empty((1, 0)), np.empty((1, 0))
        )
        rules.joint_trajectory(cdr.parse_joint_trajectory(data), s, 0)
        two = JointPoints(np.array([0.0, 0.01]), np.stack([q, q]), None, None)
        compute_trajectory(s, rules.Input(rules.Header(0, 0, ''), two), 0)

    # ---------------------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        """Validate a set by the table's rules; refused whole with the first reason."""
        refused = parameters.refusal(params, self._payload_max)
        if refused is None:
            return SetParametersResult(successful=True)
        param, reason = refused
        self.get_logger().warning(f'refused {param.name} = {param.value!r}: {reason}')
        return SetParametersResult(successful=False, reason=reason)

    def _on_parameters_set(self, params):
        """Apply an accepted set, from the next message on."""
        for param in params:
            if param.name == 'payload_mass':
                self.get_logger().info(f'payload_mass = {param.value:g} kg')
                if self.server.robot.payload_mass != param.value:
                    self.server.set_payload(mass=param.value)
            elif param.name == 'frame_id':
                self.outputs.pose_frame_id = param.value
            elif param.name in parameters.ENGINE_SETTINGS:
                self.server.configure(**{parameters.ENGINE_SETTINGS[param.name]: param.value})
            if param.name == 'max_points' and self._worker is not None:
                self._worker.max_waiting = param.value
        self.monitor.on_parameters(params)

    def _apply_payload(self, payload):
        """``~/set_payload``: the whole payload from the next message on; payload_mass follows."""
        self.server.set_payload(*payload)
        self.get_logger().info(
            f'payload {payload.mass:g} kg, COM {payload.com.tolist()} m, '
            f'inertia {payload.inertia.tolist()} kg m^2'
        )
        if self.get_parameter('payload_mass').value != payload.mass:
            self.set_parameters([Parameter('payload_mass', value=float(payload.mass))])

    # ---------------------------------------------------------------------------- inputs
    def on_joint_trajectory(self, msg):
        """``joint_trajectory``: raw CDR bytes (the subscription), or a message object.

        This message and whatever else waits in the subscription's queue are answered in one
        pass (:meth:`~pt1300_dynamics.control.server.FeedforwardServer.raw`).
        """
        self._guarded(self._joint_pass, msg)

    def _joint_pass(self, msg):
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        batch = [data] + process.take_queued(self._joint_sub, self._input_depth)
        self._trim_pending |= max(map(len, batch)) >= process.LARGE_MESSAGE
        self.server.raw(batch)
        if self._worker is None:
            self._release_free_memory()

    def on_cartesian_trajectory(self, msg):
        self._guarded(self._cartesian, msg)

    def _cartesian(self, msg):
        server = self.server
        arrived = server.arrive()
        if len(msg.points) >= 2:
            server.trajectory(
                _check_cartesian, msg, len(msg.points), arrived, self.outputs.now_ns()
            )
            return
        try:
            inp = rules.cartesian_trajectory(msg, arrived[1])
        except InputError as exc:
            server.reject(exc.kind, str(exc))
            return
        server.setpoints([inp], arrived)

    def on_measured_state(self, msg):
        """The measured state (``measured_joint_states_topic``): partial goals, blends, monitor."""
        self.monitor.on_state(msg)
        names = list(self.server.settings.names)
        try:
            idx = [list(msg.name).index(n) for n in names]
            q = np.asarray(msg.position, dtype=float)[idx]
            qd = np.asarray(msg.velocity, dtype=float)[idx] if len(msg.velocity) else None
        except (ValueError, IndexError):
            return  # a state of other joints (or without positions): not this robot's
        if np.all(np.isfinite(q)) and (qd is None or np.all(np.isfinite(qd))):
            self.server.measure(self.outputs.now_ns(), q, qd)

    def _guarded(self, answer, *args):
        """A bug in answering a message is logged and counted; the node keeps serving."""
        try:
            answer(*args)
        except Exception as exc:  # raised out of a callback, it would end the process
            self.get_logger().error(
                'answering a message failed (a bug: please report it):\n' + traceback.format_exc()
            )
            self.server.reject('internal', f'{type(exc).__name__}: {exc}')

    def _on_trajectories_done(self):
        """Executor thread: collect the worker's results."""
        if self._wake is not None:
            self._wake.cancel()  # before collecting: a result after this wakes us again
        self.server.collect(self._worker.results())
        self._release_free_memory()

    def _release_free_memory(self):
        """Once every large message is answered, the heap's free pages go back to the OS."""
        if self._trim_pending and (self._worker is None or not self._worker.busy):
            self._trim_pending = False
            process.release_free_memory()

    def finish_trajectories(self, timeout=30.0):
        """Wait for the worker, then collect its results here; False on timeout.

        For callers without an executor (tests driving the callbacks).
        """
        if self._worker is None:
            return True
        idle = self._worker.wait_idle(timeout)
        self._on_trajectories_done()
        return idle

    def playback_tick(self):
        """The playback timer: publish the sample due now (state topics, effort command)."""
        self.server.playback_tick()

    def hold_on_shutdown(self, timeout=_SHUTDOWN_ACK_S):
        """Publish the hold torque of the last commanded position and wait for its readers.

        Called before the context shuts down (SIGINT, SIGTERM): an effort controller keeps the
        last command it got, which must hold the arm against gravity, not push it. Returns
        whether every reader acknowledged it in time (True if nothing was commanded).
        """
        self.server.stop_playback()
        if self.server.hold() is None:
            return True
        return self.outputs.wait_for_acks(timeout)

    # ---------------------------------------------------------------------------- diagnostics
    def publish_diagnostics(self):
        server = self.server
        robot = server.robot
        report = self.accounting.report(
            payload_mass=f'{robot.payload_mass:g}',
            model=robot.model,
            include_drive=str(server.settings.drive).lower(),
            trajectories_waiting=self._worker.waiting if self._worker else 0,
            trajectories_restamped=server.restamped,
            messages_per_pass_max=server.pass_max,
            gc_collections='/'.join(map(str, self._gc.count)),
            gc_pause_ms_max='/'.join(f'{1e3 * t:.3f}' for t in self._gc.max_s),
        )
        server.pass_max = 0
        self.outputs.diagnostics(
            report,
            f'{self.get_fully_qualified_name()}: feedforward',
            f'{robot.name} ({robot.source})',
        )

    def destroy_node(self):
        self._gc.close()
        if self._worker is not None:
            self._worker.close()
        self.outputs.close()
        return super().destroy_node()


def _check_cartesian(msg, settings, now_ns):
    return rules.cartesian_trajectory(msg, settings, now_ns)


def main(args=None):
    process.fix_mmap_threshold()
    profile = process.use_fastdds_profile(os.environ)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = process.Stop().install()
    node = None
    try:
        node = DynamicsNode()
        if profile or os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
            node.get_logger().info(
                f'Fast DDS profile {os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]}'
            )
        node._gc.reset()  # count what happens while serving, not the start-up collection
        process.spin(node, node.get_parameter('executor').value, stop)
        if stop:
            acked = node.hold_on_shutdown()
            node.get_logger().info(
                'stopping: published the hold torque of the last commanded position'
                + ('' if acked else ' (not acknowledged by every reader in time)')
            )
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, FileNotFoundError) as exc:  # ConfigError is a ValueError
        print(f'{NODE_NAME}: cannot start: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
