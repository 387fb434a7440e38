"""``dynamics_node``: PT1300 feedforward torques and TCP pose over ROS 2 (Jazzy).

Thin callbacks: message -> :mod:`pt1300_dynamics` core call -> message. The numpy side of input
checking, spline derivatives and playback sampling is in :mod:`pt1300_dynamics.ros.trajectory`.

Topics (names are parameters; relative, so ``__ns`` remapping works)::

    in   joint_trajectory              trajectory_msgs/JointTrajectory
    in   cartesian_trajectory          trajectory_msgs/MultiDOFJointTrajectory (the TCP)
    out  feedforward/joint_states      sensor_msgs/JointState (position, velocity, effort)
    out  feedforward/pose              geometry_msgs/PoseStamped (FK of the TCP)
    out  feedforward/effort_components pt1300_dynamics/msg/EffortComponents (eq (7) split)
    out  feedforward/trajectory        trajectory_msgs/JointTrajectory (effort in every point)
    out  diagnostics                   diagnostic_msgs/DiagnosticArray (~1 Hz)

A one-point message is a setpoint of a stream and is answered at once on the three
``feedforward/*`` state topics with the input's stamp. A multi-point message is answered with
the whole feedforward trajectory, then played back on the state topics at ``publish_rate`` from
its ``header.stamp`` (zero: now); a newer message replaces the running playback.

Multi-point messages are computed on a worker thread (:mod:`pt1300_dynamics.ros.worker`), one at
a time in arrival order, so that a ``max_points`` trajectory does not hold up the setpoint
stream; a trajectory's playback starts only if no newer message has taken effect meanwhile
(latest-wins in arrival order). At most ``max_points`` points wait behind the running one; older
waiting trajectories are superseded (refused, counted, with a reason).

QoS: reliable (a dropped setpoint or trajectory is a silent fault); joint_trajectory keep-last
``input_depth``, the rest keep-last 10. Best-effort publishers will not match: say so in the
publisher's QoS.
"""
from __future__ import annotations

import gc
import os
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

import pt1300_dynamics as pt
from pt1300_dynamics import model
from pt1300_dynamics.ros import cdr, convert, parameters, services
from pt1300_dynamics.ros.diagnostics import Accounting, Thresholds
from pt1300_dynamics.ros.trajectory import (
    InputError,
    StreamDifferentiator,
    check_positions,
    fill_derivatives,
    parse_cartesian_trajectory,
    parse_joint_trajectory,
    parse_joint_trajectory_cdr,
    sample_quintic,
)
from pt1300_dynamics.ros.worker import Failed, TrajectoryWorker

__all__ = ['DynamicsNode', 'main', 'EXECUTORS']

NODE_NAME = 'dynamics_node'
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE)
# joint_trajectory: keep-last ``input_depth`` (default 200). With trajectories on the worker
# thread the executor's longest block is publishing a max_points answer (~7 ms with the GIL
# held), but the node also slows down for seconds: after a subscriber is SIGKILLed, DDS keeps
# its reader matched until its lease expires and every publish costs more; the stream backs
# up by ~100 setpoints at 1 kHz (docs/RELIABILITY.md). At depth 50 and 100, 19-20 setpoints
# of 5000 were lost in the next seconds; at 200 none. After a 10 kHz burst a full queue
# drains at the node's spare rate: 200 / 2.5-3.5 kHz = 55-80 ms. Bounded and latest-wins
# beyond 200. A queued message holds its bytes: 200 setpoints ~40 kB, a queued max_points
# trajectory ~3.6 MB. The single_threaded executor answers barely 1 kHz here: a backlog never
# drains, so with it use 10.
INPUT_DEPTH = 200
# Python switches threads every 5 ms by default: while the worker runs Python code, a message
# would wait up to that long for the GIL. 0.5 ms bounds it (main() sets it).
SWITCH_INTERVAL = 5e-4


def _input_qos(depth):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)
EXECUTORS = ('events', 'single_threaded')
_LOG_PERIOD = 1.0  # s between two log lines of the same rejection kind

def _is_zero(stamp):
    return stamp.sec == 0 and stamp.nanosec == 0


class _CdrMessage:
    """A parsed serialized JointTrajectory where the node reads a message: ``header``, ``cdr``.

    The header is a real ``std_msgs/Header`` (the streaming outputs and playback carry it over);
    ``cdr`` is the :class:`~pt1300_dynamics.ros.cdr.JointTrajectoryCdr` (None when refused
    before the points were read).
    """

    __slots__ = ('header', 'cdr')

    def __init__(self, sec, nanosec, frame_id, traj):
        self.header = Header(stamp=TimeMsg(sec=sec, nanosec=nanosec), frame_id=frame_id)
        self.cdr = traj


def _too_many(count, max_points):
    raise InputError('too_many_points', f'trajectory has {count} points, max_points is '
                                        f'{max_points}')


def _cdr_input(data, names, max_points, traj=None):
    """``(msg, parse)`` for serialized JointTrajectory bytes, as :func:`_checked_points` takes.

    Refused as the message path refuses: a header-level fault first, then too many points.
    ``traj``: the bytes already parsed.
    """
    if traj is None:
        try:
            traj = cdr.parse_joint_trajectory(data, max_points)
        except cdr.TooManyPointsError as exc:
            (sec, nsec, frame_id), count = exc.header, exc.count
            return (_CdrMessage(sec, nsec, frame_id, None),
                    lambda: _too_many(count, max_points))
        except cdr.CdrError as exc:
            raise InputError('malformed', str(exc)) from None
    return (_CdrMessage(traj.stamp_sec, traj.stamp_nanosec, traj.frame_id, traj),
            lambda: parse_joint_trajectory_cdr(traj, names, max_points))


def _checked_points(prepare, robot):
    """The checks every input message passes; returns ``(msg, points)``.

    ``prepare() -> (msg, parse)``, ``parse() -> points``; refused (InputError) for a negative
    stamp, by ``parse``, or outside the joint limits.
    """
    msg, parse = prepare()
    if msg.header.stamp.sec < 0:
        raise InputError('time', f'header.stamp is negative: {msg.header.stamp.sec} s')
    points = parse()
    check_positions(robot, points.q)
    return msg, points


class _Playback:
    """The trajectory being played back: knots in node joint order, start time (ns), robot.

    The robot (with its payload) is the one the feedforward trajectory was computed with: a
    payload_mass change applies from the next message on, never half-way through a trajectory.
    """

    def __init__(self, header, points, start_ns, robot):
        self.header = header
        self.points = points
        self.start_ns = start_ns
        self.robot = robot


class _Answer:
    """A computed multi-point answer: input header, points with rates, robot, the message."""

    __slots__ = ('msg', 'points', 'robot', 'out', 'seconds')

    def __init__(self, msg, points, robot, out, seconds=0.0):
        self.msg, self.points, self.robot, self.out, self.seconds = \
            msg, points, robot, out, seconds


class _GcPauses:
    """Pauses of Python's cyclic garbage collector, per generation (``gc.callbacks``).

    A full (generation-2) collection walks every tracked object of the process: ~7-10 ms for
    the ~40 000 objects rclpy, numpy and the core leave after start-up, long enough to overflow
    the subscription queue of a 1 kHz stream. :func:`main` therefore freezes the start-up heap
    (``gc.freeze``); these counters show in the diagnostics that the pauses stay short.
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


class DynamicsNode(Node):
    """Feedforward torques (Kane closed chain) and FK pose for trajectories and setpoints."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p, robot = self._declare_parameters()
        self._names = list(p['joint_names'])
        self._robot = robot.with_payload(mass=p['payload_mass'])
        self._payload_max = p['payload_mass_max']
        self._frame_id = p['frame_id']
        self._max_points = p['max_points']
        self._max_plan_samples = p['max_plan_samples']
        self._branch = p['ik_branch']
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        topics = {k: p[k] for k in parameters.TOPICS}
        # The streaming answers as deep as the input: after a long block the node answers the
        # queued setpoints in a burst, and a reliable keep-last writer overwrites what a reader
        # has not acknowledged yet (keep-last 10 lost ~20 answers per max_points trajectory).
        state_qos = _input_qos(p['input_depth'])
        self._pub_state = self.create_publisher(
            convert.JointState, topics['joint_states_topic'], state_qos)
        self._pub_pose = self.create_publisher(convert.PoseStamped, topics['pose_topic'],
                                               state_qos)
        self._pub_effort = self.create_publisher(
            convert.EffortComponents, topics['effort_components_topic'], state_qos)
        self._pub_traj = self.create_publisher(JointTrajectory, topics['trajectory_topic'], QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics['diagnostics_topic'], QOS)
        # raw=True: the callback gets the serialized bytes, parsed with numpy (ros/cdr.py)
        # instead of one Python object per point (a 100 000-point message: ~40 ms, not ~1 s).
        self.create_subscription(JointTrajectory, topics['joint_trajectory_topic'],
                                 self._on_joint_trajectory, _input_qos(p['input_depth']),
                                 raw=True)
        self.create_subscription(MultiDOFJointTrajectory, topics['cartesian_trajectory_topic'],
                                 self._on_cartesian_trajectory, QOS)
        # name -> callback(request, response), what each ~/<name> service runs
        self.service_callbacks = services.register(self, self._service_context())

        self._stream = StreamDifferentiator()
        self._out = convert.StateMessages(self._names)
        self._gc = _GcPauses()
        self._warm_up()
        self._playback = None
        self._playback_timer = self.create_timer(1.0 / p['publish_rate'], self._on_playback_tick)
        self._playback_timer.cancel()  # runs only while a trajectory plays
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._seq = 0            # arrival number of the latest input message
        self._effective_seq = 0  # arrival number of the latest one that took effect
        self._worker = self._wake_timer = None
        if p['trajectory_worker']:
            self._worker = self._start_worker(p['executor'])

        self.accounting = Accounting(Thresholds(p['diagnostics_rejection_error'],
                                                p['diagnostics_compute_warn_ms'],
                                                p['diagnostics_compute_error_ms']),
                                     log_period=_LOG_PERIOD)

        self.get_logger().info(
            f'loaded {self._robot.source} (model {self._robot.model}, '
            f'payload {self._robot.payload_mass:g} kg, joints {",".join(self._names)}); '
            f'in: {topics["joint_trajectory_topic"]}, {topics["cartesian_trajectory_topic"]}; '
            f'out: {topics["joint_states_topic"]}, {topics["pose_topic"]}, '
            f'{topics["effort_components_topic"]}, {topics["trajectory_topic"]}; '
            f'playback {p["publish_rate"]:g} Hz, frame {self._frame_id}, '
            f'executor {p["executor"]}')
        # The first report at once: its first-use costs (~15 ms: message type support, the
        # first publish on the topic) land in start-up instead of a 1 kHz stream.
        self._publish_diagnostics()

    def _start_worker(self, executor):
        """The worker thread for multi-point trajectories, and how it wakes the executor.

        The EventsExecutor has no guard conditions; a timer reset is its thread-safe wake-up
        (the reset callback enqueues the timer check). The wait-set executor wakes on a guard
        condition.
        """
        if executor == 'events':
            self._wake_timer = self.create_timer(0.0, self._on_trajectories_done)
            self._wake_timer.cancel()
            wake = self._wake_timer.reset
        else:
            wake = self.create_guard_condition(self._on_trajectories_done).trigger
        return TrajectoryWorker(self._compute_trajectory, wake, max_waiting=self._max_points,
                                refusals=(InputError,), name='pt1300-trajectories')

    def _warm_up(self):
        """Run the per-message core calls once, so the first message is not the slow one.

        The core compiles the robot's dynamics on first use (~20-30 ms): without this the first
        setpoint after start-up (or after a restart) would be answered that much later. The
        same for numpy's median (~15 ms on its first call, in the first diagnostics).
        """
        np.median(np.ones(3))
        lim = self._robot.limits
        q = 0.5 * (lim.position_lower + lim.position_upper)
        zeros = np.zeros(4)
        pt.inverse_dynamics(self._robot, q, zeros, zeros)
        pt.inverse_dynamics(self._robot, np.stack([q, q]), np.zeros((2, 4)), np.zeros((2, 4)))
        pt.forward_kinematics(self._robot, q)
        pt.check_joint_limits(self._robot, q)

    # ---------------------------------------------------------------------------- parameters
    def _declare_parameters(self):
        """Declare the table's parameters (ros/parameters.py); return their start-up values.

        ``payload_mass`` and ``joint_names`` default to the robot YAML's, so the robot is
        loaded between the two passes. A value the table refuses stops start-up.
        """
        def declare(p, default=None, high=None):
            value = self.declare_parameter(
                p.name, p.default if default is None else default,
                parameters.descriptor(p, high=high)).value
            reason = parameters.check(p.name, value, high=high)
            if reason:
                raise ValueError(f'parameter {reason}')
            return value

        out = {p.name: declare(p) for p in parameters.TABLE if p.default is not None}
        robot = pt.load_robot(out['robot_config'] or None, model=out['model'])
        out['payload_mass'] = declare(parameters.by_name('payload_mass'),
                                      float(robot.payload_mass), high=out['payload_mass_max'])
        out['joint_names'] = declare(parameters.by_name('joint_names'),
                                     list(robot.joint_names))
        return out, robot

    def _on_set_parameters(self, params):
        """Validate a set (table rules); refused whole with the first reason."""
        for param in params:
            high = self._payload_max if param.name == 'payload_mass' else None
            reason = parameters.check(param.name, param.value, high=high)
            if reason:
                self.get_logger().warning(f'refused {param.name} = {param.value!r}: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params):
        """Apply a set that was accepted (rclpy's post-set callback)."""
        for param in params:
            if param.name == 'payload_mass':
                self._robot = self._robot.with_payload(mass=param.value)
                self.get_logger().info(f'payload_mass = {param.value:g} kg')
            elif param.name == 'frame_id':
                self._frame_id = param.value
            elif param.name == 'max_points':
                self._max_points = param.value
                if self._worker is not None:
                    self._worker.max_waiting = param.value
            elif param.name == 'ik_branch':
                self._branch = param.value

    # ---------------------------------------------------------------------------- inputs
    # Each input callback reads what it needs now (names, max_points, branch, the robot with
    # its payload) and hands _handle a ``prepare`` closure and the message's point count.
    def _on_joint_trajectory(self, msg):
        if isinstance(msg, bytes):
            self._on_joint_trajectory_cdr(msg)
            return
        names, max_points = self._names, self._max_points
        self._handle(lambda: (msg, lambda: parse_joint_trajectory(msg, names, max_points)),
                     len(msg.points))

    def _on_joint_trajectory_cdr(self, data):
        """A serialized JointTrajectory: the checks and answers of the message path, on arrays.

        Parsed here up to its point count (a setpoint whole); a longer one is parsed where it is
        computed (on the worker thread).
        """
        names, max_points = self._names, self._max_points
        try:
            small = cdr.parse_joint_trajectory(data, max_points=1)
        except cdr.TooManyPointsError as exc:
            count = exc.count if exc.count <= max_points else 1  # too many: refused here
            self._handle(lambda: _cdr_input(data, names, max_points), count)
            return
        except cdr.CdrError as exc:
            self.accounting.message_in()
            self._reject('malformed', str(exc))
            return
        self._handle(lambda: _cdr_input(data, names, max_points, small), len(small))

    def _on_cartesian_trajectory(self, msg):
        robot, max_points, branch = self._robot, self._max_points, self._branch
        self._handle(lambda: (msg, lambda: parse_cartesian_trajectory(robot, msg, max_points,
                                                                      branch)),
                     len(msg.points))

    def _handle(self, prepare, count):
        """Answer an input message: a setpoint here, a multi-point one on the worker."""
        start = time.perf_counter()
        self.accounting.message_in()
        self._seq += 1
        robot = self._robot  # the payload in force when the message arrived
        if count >= 2 and self._worker is not None:
            for _ in self._worker.submit(self._seq, count, (prepare, robot)):
                self._reject('superseded', 'a newer trajectory arrived while this one waited '
                                           'for the worker (at most max_points points wait)')
            return
        try:
            msg, points = _checked_points(prepare, robot)
            if len(points.t) == 1:
                self._answer_setpoint(msg, points, robot)
            else:
                answer = self._trajectory_answer(msg, points, robot)
                self._pub_traj.publish(answer.out)
                self._trajectory_published(self._seq, answer)
                if len(points.t) >= _TRIM_POINTS:
                    del answer, points
                    self._trim_soon()
        except InputError as exc:
            self._reject(exc.kind, str(exc))
            return
        self.accounting.computed(time.perf_counter() - start)

    def _answer_setpoint(self, msg, points, robot):
        q, qd, qdd = points.q[0], points.qd, points.qdd
        if qd is None or qdd is None:
            stamp = msg.header.stamp
            t = (self.get_clock().now().nanoseconds * 1e-9 if _is_zero(stamp)
                 else stamp.sec + stamp.nanosec * 1e-9) + float(points.t[0])
            qd_s, qdd_s = self._stream.estimate(t, q)
            qd = qd_s if qd is None else qd[0]
            qdd = qdd_s if qdd is None else qdd[0]
        else:
            t = None
            qd, qdd = qd[0], qdd[0]
        effort = services.checked_torques(robot, q, qd, qdd)  # a refusal here leaves all as it was
        if t is not None:
            self._stream.update(t, q)
        self._stop_playback()
        self._effective_seq = self._seq
        self._publish_state(msg.header, q, qd, effort)

    def _publish_state(self, header, q, qd, effort):
        # The torque a controller waits for goes out first; the pose (FK) after it (geometry
        # only: the same for every payload).
        out, stamp, frame = self._out, header.stamp, header.frame_id
        self._pub_state.publish(out.joint_state(stamp, frame, q, qd, effort.total))
        self._pub_effort.publish(out.effort_components(stamp, frame, effort))
        pose = pt.forward_kinematics(self._robot, q)
        self._pub_pose.publish(out.pose_stamped(stamp, self._frame_id, pose))
        self.accounting.messages_out(3)

    def _trajectory_answer(self, msg, points, robot):
        """The feedforward trajectory of checked ``points``.

        Any thread: reads no node state that changes while serving.
        """
        points = fill_derivatives(points)
        effort = services.checked_torques(robot, points.q, points.qd, points.qdd)
        if isinstance(msg, _CdrMessage):  # bytes in, bytes out: publish sends them as they are
            h, traj = msg.header, msg.cdr
            out = cdr.build_joint_trajectory(
                h.stamp.sec, h.stamp.nanosec, h.frame_id, self._names, traj.tfs_sec,
                traj.tfs_nanosec, points.q, points.qd, points.qdd, effort.total)
            msg = _CdrMessage(h.stamp.sec, h.stamp.nanosec, h.frame_id, None)  # drop the bytes
        else:
            out = convert.joint_trajectory(
                msg.header, self._names, points.t, points.q, points.qd, points.qdd,
                effort.total,
                reuse_points=msg.points if isinstance(msg, JointTrajectory) else None)
        return _Answer(msg, points, robot, out)

    def _compute_trajectory(self, job):
        """Worker thread: check, compute and publish one multi-point message."""
        prepare, robot = job
        start = time.perf_counter()
        msg, points = _checked_points(prepare, robot)
        answer = self._trajectory_answer(msg, points, robot)
        self._pub_traj.publish(answer.out)
        answer.out = None
        answer.seconds = time.perf_counter() - start
        return answer

    def _on_trajectories_done(self):
        """Executor thread: count the worker's results, start the latest one's playback."""
        if self._wake_timer is not None:
            self._wake_timer.cancel()  # before collecting: a result after this wakes us again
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
                self._trajectory_published(result.seq, result.value)
                self.accounting.computed(result.value.seconds)
                large = large or len(result.value.points.t) >= _TRIM_POINTS
        if large:  # its temporaries (and its arrays, unless it plays back) are free now
            del results, result
            self._trim_soon()

    def _trajectory_published(self, seq, answer):
        """Count a published answer; play it back unless a newer message took effect."""
        self.accounting.messages_out(1)
        if seq <= self._effective_seq:
            return
        self._effective_seq = seq
        self._stream.reset()
        stamp = answer.msg.header.stamp
        start_ns = (self.get_clock().now().nanoseconds if _is_zero(stamp)
                    else Time.from_msg(stamp).nanoseconds)
        self._set_playback(_Playback(answer.msg.header, answer.points, start_ns, answer.robot))
        self._playback_timer.reset()

    def _set_playback(self, play):
        """Replace the playback; after a long one, give the freed heap back (on the worker)."""
        old, self._playback = self._playback, play
        if old is not None and len(old.points.t) >= _TRIM_POINTS:
            del old
            self._trim_soon()

    def _trim_soon(self):
        """``malloc_trim`` on the worker thread (the executor's time is the stream's), or here."""
        if self._worker is not None:
            self._worker.call_soon(_trim_heap)
        else:
            _trim_heap()

    def _finish_trajectories(self, timeout=30.0):
        """Wait for the worker, then collect its results here; False on timeout.

        For callers without an executor, e.g. tests driving the callbacks.
        """
        if self._worker is None:
            return True
        idle = self._worker.wait_idle(timeout)
        self._on_trajectories_done()
        return idle and self._worker.wait_idle(timeout)  # and the housekeeping it queued

    def _stop_playback(self):
        if self._playback is not None:
            self._set_playback(None)
            self._playback_timer.cancel()

    def _on_playback_tick(self):
        play = self._playback
        if play is None:
            self._playback_timer.cancel()
            return
        now_ns = self.get_clock().now().nanoseconds
        elapsed = (now_ns - play.start_ns) * 1e-9
        if elapsed < 0.0:
            return  # the trajectory starts later
        t = play.points.t
        if elapsed >= t[-1]:
            elapsed = float(t[-1])
            self._stop_playback()  # the last sample is published once, then playback stops
        q, qd, qdd = sample_quintic(t, play.points.q, play.points.qd, play.points.qdd, elapsed)
        effort = pt.inverse_dynamics(play.robot, q, qd, qdd)
        header = Header(frame_id=play.header.frame_id)
        header.stamp = Time(nanoseconds=play.start_ns + int(round(elapsed * 1e9))).to_msg()
        self._publish_state(header, q, qd, effort)

    # ---------------------------------------------------------------------------- rejections
    def _reject(self, kind, reason):
        line = self.accounting.refused(kind, reason)
        if line is not None:
            self.get_logger().warning(line)

    def _publish_diagnostics(self):
        report = self.accounting.report(
            payload_mass=f'{self._robot.payload_mass:g}', model=self._robot.model,
            trajectories_waiting=self._worker.waiting if self._worker else 0,
            gc_collections='/'.join(map(str, self._gc.count)),
            gc_pause_ms_max='/'.join(f'{1e3 * t:.3f}' for t in self._gc.max_s))
        status = DiagnosticStatus(
            level=bytes([report.level]), name=f'{self.get_fully_qualified_name()}: feedforward',
            message=report.message, hardware_id=f'{self._robot.name} ({self._robot.source})',
            values=[KeyValue(key=k, value=str(v)) for k, v in report.values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(msg)

    # ---------------------------------------------------------------------------- services
    def _service_context(self):
        return services.ServiceContext(
            names=self._names, payload_max=self._payload_max,
            max_plan_samples=self._max_plan_samples, robot=lambda: self._robot,
            branch=lambda: self._branch, frame_id=lambda: self._frame_id,
            stamp=lambda: self.get_clock().now().to_msg(), apply_payload=self._apply_payload)

    def _apply_payload(self, payload):
        """The whole payload from the next message on; the payload_mass parameter follows."""
        self._robot = self._robot.with_payload(*payload)
        self.get_logger().info(f'payload {payload.mass:g} kg, COM {payload.com.tolist()} m, '
                               f'inertia {payload.inertia.tolist()} kg m^2')
        if self.get_parameter('payload_mass').value != payload.mass:
            self.set_parameters([Parameter('payload_mass', value=float(payload.mass))])

    def destroy_node(self):
        self._gc.close()
        if self._worker is not None:
            self._worker.close()
        return super().destroy_node()


def _settle_heap():
    """Collect once and freeze what start-up left, so later collections skip it.

    After ``gc.freeze`` the generation-2 collections (triggered by the message objects every
    callback allocates) only walk objects created since: a few hundred, tens of microseconds,
    instead of ~40 000 and 7-10 ms (bench/node_latency.py, docs/NODE.md). The collector stays
    enabled, so reference cycles created later are still freed.
    """
    gc.collect()
    gc.freeze()


def _trim_heap():
    """Give the C heap's free memory back to the OS (glibc ``malloc_trim``); ~2 ms.

    The arrays of a large trajectory (1.6 MB each for 50 000 points) come from the heap once
    glibc has raised its mmap threshold (it does on every large free), and the heap stays at
    its high-water mark. So the node trims once a long trajectory's arrays are free: after its
    answer is collected (temporaries; the arrays too unless it plays back) and when its
    playback is replaced or stopped, on the worker thread (ctypes releases the GIL). Measured
    after one 100 000-point trajectory before the worker: +110 MB without a trim, +40 MB
    with one. A fixed low mmap threshold (``mallopt``) faults fresh pages for every large
    temporary (~30 % slower): not used. No-op without glibc.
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
_TRIM_POINTS = 10_000  # trim after trajectories at least this long (~1 MB of arrays and more)


def _spin(node, executor_name):
    """Drive ``node`` until shutdown.

    ``events`` (default): rclpy's EventsExecutor, driven by a spin_once loop because its
    ``spin()`` hangs in this rclpy (ROS2_ON_PYPI.md); it halves the per-message overhead of the
    wait-set executor (bench/node_latency.py). ``single_threaded``: the classic executor.
    """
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


# Set, any of these means the user configures Fast DDS: the node's profile is then not used.
FASTDDS_ENV = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
               'RMW_FASTRTPS_USE_QOS_FROM_XML')


def use_fastdds_profile(environ):
    """Point rmw_fastrtps at the packaged ``config/fastdds_node.xml`` in ``environ``.

    Opt-in (the launch file's ``fastdds_profile:=true``, the benchmarks): the node itself never
    edits its environment. Returns the profile path, or None where something else is already
    configured (another ``RMW_IMPLEMENTATION``, or any of :data:`FASTDDS_ENV` set), which is
    left alone. The environment must be the node process's before ``rclpy.init`` (the
    participant reads the profile when it is created). The profile frees large samples when
    they leave the DDS histories (see the file and docs/NODE.md).
    """
    if environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp' or \
            any(name in environ for name in FASTDDS_ENV):
        return None
    try:
        path = str(model.packaged_config('fastdds_node.xml'))
    except FileNotFoundError:
        return None
    environ.update(FASTRTPS_DEFAULT_PROFILES_FILE=path, FASTDDS_DEFAULT_PROFILES_FILE=path,
                   RMW_FASTRTPS_USE_QOS_FROM_XML='1')
    return path


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = DynamicsNode()
        profile = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
        if profile:
            node.get_logger().info(f'Fast DDS profile {profile}')
        if node.get_parameter('gc_freeze').value:
            _settle_heap()
        node._gc.reset()  # count what happens while serving, not the start-up collection
        sys.setswitchinterval(SWITCH_INTERVAL)
        _spin(node, node.get_parameter('executor').value)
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
