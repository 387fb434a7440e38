"""``dynamics_node``: PT1300 feedforward torques and TCP pose over ROS 2 (Jazzy).

Wiring only: every input is checked by :mod:`~pt1300_dynamics.ros.validate`, answered by the
ROS-free :class:`~pt1300_dynamics.ros.engine.FeedforwardEngine` (setpoints, trajectories,
playback, arrival order, the payload in force) and turned into messages by
:mod:`~pt1300_dynamics.ros.convert` / :mod:`~pt1300_dynamics.ros.cdr`. Parameters come from
the table of :mod:`~pt1300_dynamics.ros.parameters`, services from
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
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

import pt1300_dynamics as pt
from pt1300_dynamics.interpolation import JointPoints
from pt1300_dynamics.ros import cdr, convert, engine, parameters, runtime, services, validate
from pt1300_dynamics.ros.diagnostics import Accounting, Thresholds
from pt1300_dynamics.ros.runtime import EXECUTORS, FASTDDS_ENV, use_fastdds_profile
from pt1300_dynamics.ros.validate import InputError
from pt1300_dynamics.ros.worker import Failed, TrajectoryWorker

__all__ = ['DynamicsNode', 'main', 'EXECUTORS', 'FASTDDS_ENV', 'INPUT_DEPTH',
           'use_fastdds_profile']

NODE_NAME = 'dynamics_node'
INPUT_DEPTH = parameters.by_name('input_depth').default
_LOG_PERIOD = 1.0  # s between two log lines of the same refusal kind


def _qos(depth=10):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


class DynamicsNode(Node):
    """Feedforward torques (Kane closed chain) and FK pose for trajectories and setpoints.

    Public seams (what tests and in-process callers use): :attr:`engine`, :attr:`accounting`,
    :attr:`outputs`, :attr:`service_callbacks`, :meth:`on_joint_trajectory`,
    :meth:`on_cartesian_trajectory`, :meth:`playback_tick`, :meth:`finish_trajectories`,
    :meth:`publish_diagnostics`.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p, robot = parameters.declare(self, pt.load_robot)
        names = tuple(p['joint_names'])
        self.engine = engine.FeedforwardEngine(engine.Settings(
            robot.with_payload(mass=p['payload_mass']), names, p['max_points'], p['ik_branch'],
            p['resample_period']))
        self._payload_max = p['payload_mass_max']
        self._frame_id = p['frame_id']
        self.accounting = Accounting(Thresholds(p['diagnostics_rejection_error'],
                                                p['diagnostics_compute_warn_ms'],
                                                p['diagnostics_compute_error_ms']),
                                     log_period=_LOG_PERIOD)
        self._gc = runtime.GcPauses()
        self._out = convert.StateMessages(
            names, [names.index(n) for n in p['effort_command_joints']])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # The state answers as deep as the input: after a long block the node answers the
        # queued setpoints in a burst, and a reliable keep-last writer overwrites what a reader
        # has not acknowledged yet.
        deep = _qos(p['input_depth'])
        self.outputs = {
            'state': self.create_publisher(convert.JointState, p['joint_states_topic'], deep),
            'pose': self.create_publisher(convert.PoseStamped, p['pose_topic'], deep),
            'effort': self.create_publisher(convert.EffortComponents,
                                            p['effort_components_topic'], deep),
            'trajectory': self.create_publisher(JointTrajectory, p['trajectory_topic'], _qos()),
            'diagnostics': self.create_publisher(DiagnosticArray, p['diagnostics_topic'],
                                                 _qos()),
        }
        if p['effort_command_topic']:
            self.outputs['effort_command'] = self.create_publisher(
                Float64MultiArray, p['effort_command_topic'], deep)
        # raw=True: the bytes, parsed with numpy (ros/cdr.py), not one Python object per point
        self.create_subscription(JointTrajectory, p['joint_trajectory_topic'],
                                 self.on_joint_trajectory, deep, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, p['cartesian_trajectory_topic'],
                                 self.on_cartesian_trajectory, _qos())
        # name -> callback(request, response), what each ~/<name> service runs
        self.service_callbacks = services.register(self, services.ServiceContext(
            names=list(names), payload_max=self._payload_max,
            max_plan_samples=p['max_plan_samples'], robot=lambda: self.engine.robot,
            branch=lambda: self.engine.settings.branch, frame_id=lambda: self._frame_id,
            stamp=lambda: self.get_clock().now().to_msg(), apply_payload=self._apply_payload))

        self._playback_timer = self.create_timer(1.0 / p['publish_rate'], self.playback_tick)
        self._playback_timer.cancel()  # runs only while a trajectory plays
        self.create_timer(p['diagnostics_period'], self.publish_diagnostics)
        self._worker = self._wake = None
        if p['trajectory_worker']:
            self._worker = self._start_worker(p['executor'])
        self._warm_up()
        self.get_logger().info(
            f'loaded {robot.source} (model {robot.model}, payload {p["payload_mass"]:g} kg, '
            f'joints {",".join(names)}); in: {p["joint_trajectory_topic"]}, '
            f'{p["cartesian_trajectory_topic"]}; out: {p["joint_states_topic"]}, '
            f'{p["pose_topic"]}, {p["effort_components_topic"]}, {p["trajectory_topic"]} '
            f'(resampled every {p["resample_period"]:g} s)'
            + (f', {p["effort_command_topic"]}' if p['effort_command_topic'] else '')
            + f'; playback {p["publish_rate"]:g} Hz, frame {self._frame_id}, '
            f'executor {p["executor"]}')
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
        return TrajectoryWorker(self._compute_trajectory, wake,
                                max_waiting=self.engine.settings.max_points,
                                refusals=(InputError,), name='pt1300-trajectories')

    def _warm_up(self):
        """Run the per-message core calls once, so the first message is not the slow one."""
        np.median(np.ones(3))
        settings = self.engine.settings
        lim = settings.robot.limits
        q = 0.5 * (lim.position_lower + lim.position_upper)
        validate.checked_torques(settings.robot, q, np.zeros(4), np.zeros(4))
        engine.trajectory(settings, JointPoints(np.array([0.0, 0.01]), np.stack([q, q]),
                                                None, None))
        pt.forward_kinematics(settings.robot, q)
        pt.check_joint_limits(settings.robot, q)

    # ---------------------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        """Validate a set by the table's rules; refused whole with the first reason."""
        for param in params:
            high = self._payload_max if param.name == 'payload_mass' else None
            reason = parameters.check(param.name, param.value, high=high)
            if reason:
                self.get_logger().warning(f'refused {param.name} = {param.value!r}: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params):
        """Apply an accepted set, from the next message on."""
        for param in params:
            if param.name == 'payload_mass':
                self.engine.set_payload(mass=param.value)
                self.get_logger().info(f'payload_mass = {param.value:g} kg')
            elif param.name == 'frame_id':
                self._frame_id = param.value
            elif param.name == 'max_points':
                self.engine.configure(max_points=param.value)
                if self._worker is not None:
                    self._worker.max_waiting = param.value
            elif param.name == 'ik_branch':
                self.engine.configure(branch=param.value)
            elif param.name == 'resample_period':
                self.engine.configure(resample_period=param.value)

    def _apply_payload(self, payload):
        """``~/set_payload``: the whole payload from the next message on; payload_mass follows."""
        self.engine.set_payload(*payload)
        self.get_logger().info(f'payload {payload.mass:g} kg, COM {payload.com.tolist()} m, '
                               f'inertia {payload.inertia.tolist()} kg m^2')
        if self.get_parameter('payload_mass').value != payload.mass:
            self.set_parameters([Parameter('payload_mass', value=float(payload.mass))])

    # ---------------------------------------------------------------------------- inputs
    def on_joint_trajectory(self, msg):
        """``joint_trajectory``: raw CDR bytes (the subscription) or a message object."""
        if not isinstance(msg, bytes):
            self._handle(validate.joint_trajectory, msg, len(msg.points))
            return
        try:  # parsed here up to its point count (a setpoint whole); longer ones on the worker
            small = cdr.parse_joint_trajectory(msg, max_points=1)
        except cdr.TooManyPointsError as exc:
            count = exc.count if exc.count <= self.engine.settings.max_points else 1
            self._handle(validate.joint_trajectory_bytes, msg, count)
            return
        except cdr.CdrError as exc:
            self.accounting.message_in()
            self._reject('malformed', str(exc))
            return
        self._handle(lambda data, s: validate.joint_trajectory_bytes(data, s, small), msg,
                     len(small))

    def on_cartesian_trajectory(self, msg):
        self._handle(validate.cartesian_trajectory, msg, len(msg.points))

    def _handle(self, check, msg, count):
        """Answer ``msg`` with the settings in force at arrival: a setpoint now, else the worker.

        ``check(msg, settings) -> Input`` (ros/validate.py).
        """
        start = time.perf_counter()
        self.accounting.message_in()
        seq, settings = self.engine.arrive()
        if count >= 2 and self._worker is not None:
            for _ in self._worker.submit(seq, count, (check, msg, settings)):
                self._reject('superseded', 'a newer trajectory arrived while this one waited '
                                           'for the worker (at most max_points points wait)')
            return
        try:
            inp = check(msg, settings)
            if len(inp.points.t) == 1:
                self._answer_setpoint(seq, settings, inp)
            else:
                answer = self._compute_trajectory((check, msg, settings), inp)
                self._started(seq, answer)
        except InputError as exc:
            self._reject(exc.kind, str(exc))
            return
        self.accounting.computed(time.perf_counter() - start)

    def _answer_setpoint(self, seq, settings, inp):
        h = inp.header
        t = (self.get_clock().now().nanoseconds * 1e-9 if h.is_zero()
             else h.sec + h.nanosec * 1e-9) + float(inp.points.t[0])
        answer, replaced = self.engine.setpoint(seq, settings, inp.points, t)
        self._ended(replaced)
        self._publish_state(h.sec, h.nanosec, h.frame_id, answer.q, answer.qd, answer.effort)

    def _publish_state(self, sec, nanosec, frame_id, q, qd, effort):
        # The torque a controller waits for first; the pose (FK, geometry only) after it.
        out, pub = self._out, self.outputs
        pub['state'].publish(out.joint_state(sec, nanosec, frame_id, q, qd, effort.total))
        pub['effort'].publish(out.effort_components(sec, nanosec, frame_id, effort))
        pose = pt.forward_kinematics(self.engine.robot, q)
        pub['pose'].publish(out.pose_stamped(sec, nanosec, self._frame_id, pose))
        self.accounting.messages_out(3)

    def _compute_trajectory(self, job, inp=None):
        """Check (unless ``inp`` is given), compute and publish one multi-point message.

        Any thread (the worker's): reads only the job's settings.
        """
        check, msg, settings = job
        start = time.perf_counter()
        inp = check(msg, settings) if inp is None else inp
        answer = engine.trajectory(settings, inp.points)
        self.outputs['trajectory'].publish(
            convert.feedforward_trajectory(settings.names, inp, answer))
        return inp.header, answer, time.perf_counter() - start

    def _on_trajectories_done(self):
        """Executor thread: count the worker's results, start the latest one's playback."""
        if self._wake is not None:
            self._wake.cancel()  # before collecting: a result after this wakes us again
        results = self._worker.results()
        large = False
        for result in results:
            if isinstance(result, Failed):
                self.get_logger().error(f'trajectory computation failed (a bug: please report '
                                        f'it); nothing published:\n{result.traceback}')
                self._reject('internal', result.traceback.strip().splitlines()[-1])
            elif result.error is not None:
                self._reject(result.error.kind, str(result.error))
            else:
                self._started(result.seq, result.value, trim=False)
                self.accounting.computed(result.value[2])
                large = large or len(result.value[1].knots.t) >= runtime.TRIM_POINTS
        if large:  # its temporaries (and its arrays, unless it plays back) are free now
            del results, result
            self._trim_soon()

    def _started(self, seq, computed, trim=True):
        """A published answer: counted, and played back unless a newer message took effect."""
        header, answer, _ = computed
        self.accounting.messages_out(1)
        start_ns = (self.get_clock().now().nanoseconds if header.is_zero()
                    else header.sec * 1_000_000_000 + header.nanosec)
        started, replaced = self.engine.start_playback(seq, answer, header, start_ns)
        if started:
            self._playback_timer.reset()
        self._ended(replaced)
        if trim and len(answer.knots.t) >= runtime.TRIM_POINTS:
            del computed, answer
            self._trim_soon()

    def _ended(self, playback):
        """A playback replaced or finished: after a long one, give the freed heap back."""
        if playback is not None and len(playback.knots.t) >= runtime.TRIM_POINTS:
            del playback
            self._trim_soon()

    def _trim_soon(self):
        """``malloc_trim`` on the worker thread (the executor's time is the stream's), or here."""
        if self._worker is not None:
            self._worker.call_soon(runtime.trim_heap)
        else:
            runtime.trim_heap()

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
        sample = self.engine.sample(self.get_clock().now().nanoseconds)
        if sample is None:
            if self.engine.playback is None:
                self._playback_timer.cancel()
            return
        stamp = Time(nanoseconds=sample.stamp_ns).to_msg()
        self._publish_state(stamp.sec, stamp.nanosec, sample.header.frame_id, sample.q,
                            sample.qd, sample.effort)
        command = self.outputs.get('effort_command')
        if command is not None:
            command.publish(self._out.effort_command(sample.effort.total))
            self.accounting.messages_out(1)
        if sample.finished is not None:
            self._playback_timer.cancel()
            self._ended(sample.finished)

    # ---------------------------------------------------------------------------- diagnostics
    def _reject(self, kind, reason):
        line = self.accounting.refused(kind, reason)
        if line is not None:
            self.get_logger().warning(line)

    def publish_diagnostics(self):
        robot = self.engine.robot
        report = self.accounting.report(
            payload_mass=f'{robot.payload_mass:g}', model=robot.model,
            trajectories_waiting=self._worker.waiting if self._worker else 0,
            gc_collections='/'.join(map(str, self._gc.count)),
            gc_pause_ms_max='/'.join(f'{1e3 * t:.3f}' for t in self._gc.max_s))
        self.outputs['diagnostics'].publish(convert.diagnostics(
            report, f'{self.get_fully_qualified_name()}: feedforward',
            f'{robot.name} ({robot.source})', self.get_clock().now().to_msg()))

    def destroy_node(self):
        self._gc.close()
        if self._worker is not None:
            self._worker.close()
        return super().destroy_node()


def main(args=None):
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
