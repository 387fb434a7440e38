"""``dynamics_node``: PT1300 feedforward torques and TCP pose over ROS 2 (Jazzy).

Wiring only. Every input goes to the ROS-free :class:`~pt1300_dynamics.ros.dispatch.Dispatcher`
(checked by :mod:`~pt1300_dynamics.ros.validate`, answered by the
:class:`~pt1300_dynamics.ros.engine.FeedforwardEngine`), whose answers come back here to be
published as built by :mod:`~pt1300_dynamics.ros.convert` / :mod:`~pt1300_dynamics.ros.cdr`.
Parameters come from the table of :mod:`~pt1300_dynamics.ros.parameters`, services from
:mod:`~pt1300_dynamics.ros.services`, diagnostics from :mod:`~pt1300_dynamics.ros.diagnostics`,
process tuning from :mod:`~pt1300_dynamics.ros.runtime`.

Topics (names are parameters; relative, so ``__ns`` remapping works)::

    in   joint_trajectory              trajectory_msgs/JointTrajectory (read as raw CDR)
    in   cartesian_trajectory          trajectory_msgs/MultiDOFJointTrajectory (the TCP)
    out  feedforward/joint_states      sensor_msgs/JointState (position, velocity, effort)
    out  feedforward/pose              geometry_msgs/PoseStamped (FK of the TCP)
    out  feedforward/effort_components pt1300_dynamics/msg/EffortComponents (eq (7) split)
    out  feedforward/trajectory        trajectory_msgs/JointTrajectory, JTC-ready (effort in
                                       every point, resampled every resample_period)
    out  (effort_command_topic)        std_msgs/Float64MultiArray during playback, optional
    out  /diagnostics                  diagnostic_msgs/DiagnosticArray

A one-point message is a setpoint, answered at once on the state topics with the input's
stamp. A multi-point message is answered with the feedforward trajectory (on a worker thread,
:mod:`~pt1300_dynamics.ros.worker`), then played back on the state topics at ``publish_rate``
from its ``header.stamp`` (zero: now). QoS: reliable; joint_trajectory and the state outputs
keep-last ``input_depth``, the rest keep-last 10 (docs/NODE.md says why).
"""

from __future__ import annotations

import os
import sys
import traceback

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

import pt1300_dynamics as pt
from pt1300_dynamics.ros import convert, engine, parameters, runtime, services, validate
from pt1300_dynamics.ros.diagnostics import Accounting, Thresholds
from pt1300_dynamics.ros.dispatch import Dispatcher
from pt1300_dynamics.ros.outputs import NodeOutputs, qos
from pt1300_dynamics.ros.runtime import EXECUTORS, FASTDDS_ENV, use_fastdds_profile
from pt1300_dynamics.ros.validate import InputError
from pt1300_dynamics.ros.worker import TrajectoryWorker

__all__ = ['DynamicsNode', 'main', 'EXECUTORS', 'FASTDDS_ENV', 'INPUT_DEPTH', 'use_fastdds_profile']

NODE_NAME = 'dynamics_node'
INPUT_DEPTH = parameters.by_name('input_depth').default
_LOG_PERIOD = 1.0  # s between two log lines of the same refusal kind


class DynamicsNode(Node):
    """Feedforward torques (Kane closed chain) and FK pose for trajectories and setpoints.

    Public seams (what tests and in-process callers use): :attr:`engine`, :attr:`dispatcher`,
    :attr:`accounting`, :attr:`outputs` (its ``publishers``), :attr:`service_callbacks`,
    :meth:`on_joint_trajectory`, :meth:`on_cartesian_trajectory`, :meth:`playback_tick`,
    :meth:`finish_trajectories`, :meth:`publish_diagnostics`.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p, robot = parameters.declare(self, pt.load_robot)
        names = tuple(p['joint_names'])
        self.engine = engine.FeedforwardEngine(
            engine.Settings(
                robot.with_payload(mass=p['payload_mass']),
                names,
                p['max_points'],
                p['ik_branch'],
                p['resample_period'],
            )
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
        self._gc = runtime.GcPauses()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.outputs = NodeOutputs(
            self, p, lambda: self.engine.robot, self.playback_tick, self.accounting.messages_out
        )
        # raw=True: the bytes, parsed with numpy (ros/cdr.py), not one Python object per point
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
        # name -> callback(request, response), what each ~/<name> service runs
        self.service_callbacks = services.register(
            self,
            services.ServiceContext(
                names=list(names),
                payload_max=self._payload_max,
                max_plan_samples=p['max_plan_samples'],
                robot=lambda: self.engine.robot,
                branch=lambda: self.engine.settings.branch,
                frame_id=lambda: self.outputs.pose_frame_id,
                stamp=lambda: self.get_clock().now().to_msg(),
                apply_payload=self._apply_payload,
            ),
        )
        self.create_timer(p['diagnostics_period'], self.publish_diagnostics)
        self.dispatcher = Dispatcher(self.engine, self.accounting, self.outputs)
        self._worker = self._wake = None
        if p['trajectory_worker']:
            self._worker = self.dispatcher.worker = self._start_worker(p['executor'])
        self.dispatcher.warm_up()
        self.get_logger().info(convert.startup_summary(robot, p))
        # The first report at once: its first-use costs land in start-up, not in a stream.
        self.publish_diagnostics()

    def _start_worker(self, executor):
        """The worker for multi-point messages; it wakes the executor when a result is ready.

        The EventsExecutor has no guard conditions: a timer reset is its thread-safe wake-up.
        The wait-set executor wakes on a guard condition.
        """
        if executor == 'events':
            self._wake = self.create_timer(0.0, self._on_trajectories_done)
            self._wake.cancel()
            wake = self._wake.reset
        else:
            wake = self.create_guard_condition(self._on_trajectories_done).trigger
        return TrajectoryWorker(
            self.dispatcher.compute_trajectory,
            wake,
            max_waiting=self.engine.settings.max_points,
            refusals=(InputError,),
            name='pt1300-trajectories',
        )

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
                self.engine.set_payload(mass=param.value)
                self.get_logger().info(f'payload_mass = {param.value:g} kg')
            elif param.name == 'frame_id':
                self.outputs.pose_frame_id = param.value
            elif param.name in parameters.ENGINE_SETTINGS:
                self.engine.configure(**{parameters.ENGINE_SETTINGS[param.name]: param.value})
            if param.name == 'max_points' and self._worker is not None:
                self._worker.max_waiting = param.value

    def _apply_payload(self, payload):
        """``~/set_payload``: the whole payload from the next message on; payload_mass follows."""
        self.engine.set_payload(*payload)
        self.get_logger().info(
            f'payload {payload.mass:g} kg, COM {payload.com.tolist()} m, '
            f'inertia {payload.inertia.tolist()} kg m^2'
        )
        if self.get_parameter('payload_mass').value != payload.mass:
            self.set_parameters([Parameter('payload_mass', value=float(payload.mass))])

    # ---------------------------------------------------------------------------- inputs
    def on_joint_trajectory(self, msg):
        """``joint_trajectory``: raw CDR bytes (the subscription) or a message object.

        Bytes: this message and whatever else waits in the subscription's queue are answered
        in one pass (ros/dispatch.py, "Backlog").
        """
        if isinstance(msg, bytes):
            self._guarded(
                self.dispatcher.raw, [msg] + runtime.take_queued(self._joint_sub, self._input_depth)
            )
        else:
            self._guarded(self.dispatcher.message, validate.joint_trajectory, msg, len(msg.points))

    def on_cartesian_trajectory(self, msg):
        self._guarded(self.dispatcher.message, validate.cartesian_trajectory, msg, len(msg.points))

    def _guarded(self, answer, *args):
        """A bug in answering a message is logged and counted; the node keeps serving."""
        try:
            answer(*args)
        except Exception as exc:  # raised out of a callback, it would end the process
            self.get_logger().error(
                'answering a message failed (a bug: please report it):\n' + traceback.format_exc()
            )
            self.dispatcher.reject('internal', f'{type(exc).__name__}: {exc}')

    def _on_trajectories_done(self):
        """Executor thread: collect the worker's results."""
        if self._wake is not None:
            self._wake.cancel()  # before collecting: a result after this wakes us again
        self.dispatcher.collect(self._worker.results())

    def finish_trajectories(self, timeout=30.0):
        """Wait for the worker, then collect its results here; False on timeout.

        For callers without an executor (tests driving the callbacks).
        """
        if self._worker is None:
            return True
        idle = self._worker.wait_idle(timeout)
        self._on_trajectories_done()
        return idle and self._worker.wait_idle(timeout)  # and the housekeeping it queued

    def playback_tick(self):
        """The playback timer: publish the sample due now (state topics, effort command)."""
        sample = self.dispatcher.playback(self.outputs.now_ns())
        if sample is None:
            if self.engine.playback is None:
                self.outputs.playback_stopped()
            return
        self.outputs.effort_command(sample.effort.total)
        if sample.finished is not None:
            self.outputs.playback_stopped()

    # ---------------------------------------------------------------------------- diagnostics
    def publish_diagnostics(self):
        robot = self.engine.robot
        report = self.accounting.report(
            payload_mass=f'{robot.payload_mass:g}',
            model=robot.model,
            trajectories_waiting=self._worker.waiting if self._worker else 0,
            messages_per_pass_max=self.dispatcher.pass_max,
            gc_collections='/'.join(map(str, self._gc.count)),
            gc_pause_ms_max='/'.join(f'{1e3 * t:.3f}' for t in self._gc.max_s),
        )
        self.dispatcher.pass_max = 0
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


def main(args=None):
    runtime.fix_mmap_threshold()
    rclpy.init(args=args)
    node = None
    try:
        node = DynamicsNode()
        profile = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
        if profile:
            node.get_logger().info(f'Fast DDS profile {profile}')
        if node.get_parameter('gc_freeze').value:
            runtime.settle_heap()
        node._gc.reset()  # count what happens while serving, not the start-up collection
        sys.setswitchinterval(runtime.SWITCH_INTERVAL)
        runtime.spin(node, node.get_parameter('executor').value)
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
