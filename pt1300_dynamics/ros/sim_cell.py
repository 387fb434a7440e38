"""``sim_cell``: a simulated robot cell over ROS 2, the stand-in for ros2_control + JTC + the robot.

A test and demo stand-in, not a driver: the robot is MuJoCo (the truth robot of
:mod:`pt1300_dynamics.sim.plant`, built from ``truth_config``), the controller the port of
jazzy's joint_trajectory_controller (:mod:`pt1300_dynamics.control.jtc`) with
``command_interfaces: [effort]``, following JTC's law as its source has it, both stepped in
lockstep in this process (:class:`~pt1300_dynamics.sim.cell.SimCell`). On a real cell use
ros2_control, its JTC and the robot: ``config/controllers.yaml`` and ``pt1300 urdf
--ros2-control`` are what that needs. docs/SIM_CELL.md.

Topics and services (relative names resolve in the node's namespace)::

    out  /clock                              rosgraph_msgs/Clock, the cell's sim time
    out  joint_states                        sensor_msgs/JointState (position, velocity, effort)
    out  <controller_name>/controller_state  pt1300_dynamics/msg/ControllerState
    out  /diagnostics                        diagnostic_msgs/DiagnosticArray
    in   <controller_name>/joint_trajectory  trajectory_msgs/JointTrajectory, JTC's rules
    srv  ~/apply_wrench                      pt1300_dynamics/srv/ApplyWrench

Time is the cell's: each control period is ``1 / update_rate`` of sim time whatever the wall
clock does; ``real_time_factor`` paces it (best effort, never faster). Trajectories, parameter
sets and service calls are served by an executor on a thread of their own, as ros2_control's
topic callbacks are, and reach the controller at its next update.
"""

from __future__ import annotations

import math
import struct
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pt1300_dynamics.control.jtc import ConfigError, Gains, JtcConfig, trajectory_view
from pt1300_dynamics.core.kinematics import inverse_kinematics
from pt1300_dynamics.core.model import load_robot
from pt1300_dynamics.io.cdr import ENCAPSULATION, MessageWriter
from pt1300_dynamics.ros import process
from pt1300_dynamics.sim.cell import BANDWIDTH, DAMPING, NS, SimCell, rule_gains
from pt1300_dynamics.sim.plant import START_POSE, TIMESTEP, Plant

__all__ = ['NODE_NAME', 'SimCellNode', 'ControllerStateWriter', 'Pacer', 'main']

NODE_NAME = 'sim_cell'
PAYLOAD_MAX = 5000.0  # kg, the largest payload_mass accepted
_GAIN_FIELDS = {  # gains.<joint>.<name>: the Gains fields a JTC reads, with their ROS type
    'p': float,
    'i': float,
    'd': float,
    'i_clamp': float,
    'i_clamp_max': float,
    'i_clamp_min': float,
    'ff_velocity_scale': float,
    'u_clamp_max': float,
    'u_clamp_min': float,
    'antiwindup_strategy': str,
    'tracking_time_constant': float,
    'error_deadband': float,
}
# JTC's top-level parameters this port follows (JtcConfig's fields), and their defaults
_JTC_FLAGS = (
    'allow_partial_joints_goal',
    'allow_nonzero_velocity_at_trajectory_end',
    'allow_integration_in_goal_trajectories',
    'open_loop_control',
    'interpolate_from_desired_state',
    'set_last_command_interface_value_as_state_on_activation',
)


def _time_msg(ns):
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // NS), nanosec=int(ns % NS))


def _qos(depth):
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


class Pacer:
    """Sleeps so that sim time runs at most ``factor`` times the wall clock.

    Best effort: when the loop falls behind by more than ``slack`` s of wall time, the reference
    moves to now (it does not catch up by running faster than asked). ``achieved()``: sim
    seconds per wall second since the last :meth:`reset`.
    """

    def __init__(self, factor, slack=0.002, clock=time.monotonic, sleep=time.sleep):
        self._clock, self._sleep, self.slack = clock, sleep, slack
        self.reset(factor, 0.0)

    def reset(self, factor, sim_time):
        self.factor = float(factor)
        self._wall0 = self._start_wall = self._clock()
        self._sim0 = self._start_sim = float(sim_time)

    def wait(self, sim_time):
        """Called after each period with the sim time reached."""
        target = self._wall0 + (sim_time - self._sim0) / self.factor
        now = self._clock()
        if now < target:
            self._sleep(target - now)
        elif now - target > self.slack:
            self._wall0, self._sim0 = now, sim_time

    def achieved(self, sim_time):
        wall = self._clock() - self._start_wall
        return (sim_time - self._start_sim) / wall if wall > 0.0 else 0.0


class ControllerStateWriter:
    """``ControllerState`` messages as CDR bytes, from a template with the layout fixed.

    The layout depends on the joint names only: a message of ``n`` joints is serialized once
    with marker values, the offsets of every value found there, and each message is that
    template with the values packed in (a message object costs ~1 ms of Python per update).
    """

    FIELDS = (
        ('reference', 'positions'),
        ('reference', 'velocities'),
        ('reference', 'accelerations'),
        ('reference', 'effort'),
        ('feedback', 'positions'),
        ('feedback', 'velocities'),
        ('error', 'positions'),
        ('error', 'velocities'),
        ('output', 'effort'),
    )

    def __init__(self, msg_type, joint_names):
        from rclpy.serialization import serialize_message

        n = len(joint_names)
        msg = msg_type(joint_names=list(joint_names))
        for k, (part, field) in enumerate(self.FIELDS):
            setattr(
                getattr(msg, part), field, [1.0e6 * (k + 1) + j + 0.123456789 for j in range(n)]
            )
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0x1A2B3C4D, 0x2B3C4D5E
        msg.trajectory_start.sec, msg.trajectory_start.nanosec = 0x3C4D5E6F, 0x4D5E6F70
        msg.holding = False
        data = serialize_message(msg)
        msg.holding = True
        diff = [i for i, (a, b) in enumerate(zip(data, serialize_message(msg))) if a != b]
        if len(diff) != 1:
            raise RuntimeError('ControllerState: no single byte holds `holding`')
        self._holding = diff[0]
        self._template = bytes(data)
        self._n = n
        self._arrays = struct.Struct(f'<{n}d')
        self._time = struct.Struct('<iI')

        def find(packed):
            at = data.find(packed)
            if at < 0 or data.find(packed, at + 1) >= 0:
                raise RuntimeError('ControllerState: a marker is not unique in the template')
            return at

        self._array_at = [
            find(self._arrays.pack(*[1.0e6 * (k + 1) + j + 0.123456789 for j in range(n)]))
            for k in range(len(self.FIELDS))
        ]
        self._stamp_at = find(self._time.pack(0x1A2B3C4D, 0x2B3C4D5E))
        self._start_at = find(self._time.pack(0x3C4D5E6F, 0x4D5E6F70))

    def pack(self, stamp_ns, arrays, start_ns, holding):
        """The bytes of one message: ``arrays`` in :attr:`FIELDS` order, (n,) each."""
        buf = bytearray(self._template)
        self._time.pack_into(buf, self._stamp_at, stamp_ns // NS, stamp_ns % NS)
        self._time.pack_into(buf, self._start_at, start_ns // NS, start_ns % NS)
        for at, values in zip(self._array_at, arrays):
            self._arrays.pack_into(buf, at, *values.tolist())
        buf[self._holding] = 1 if holding else 0
        return bytes(buf)


class SimCellNode(Node):
    """The cell's node: parameters, publishers, the trajectory topic, ``~/apply_wrench``.

    :attr:`cell` (the ROS-free :class:`~pt1300_dynamics.sim.cell.SimCell`) is stepped by
    :meth:`run` (the caller's thread); everything else is served by an executor on its own
    thread (:meth:`start_executor`).
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        p = self._declare()
        self._p = p
        robot = load_robot(p['truth_config'] or None, model=p['model'])
        noise = list(p['torque_noise'])
        if len(noise) not in (1, 4):
            raise ValueError(f'torque_noise: 1 or 4 values (N*m), got {noise}')
        plant = Plant(
            robot,
            p['initial_positions'],
            payload_mass=p['payload_mass'],
            period=1.0 / p['update_rate'],
            timestep=p['physics_timestep'],
            torque_noise=noise if len(noise) == 4 else noise[0],
            noise_seed=p['noise_seed'],
        )
        try:
            config = JtcConfig.from_parameters(self._jtc_parameters(p))
            self.cell = SimCell(plant, config)
        except ConfigError as exc:
            raise ValueError(f'controller parameters: {exc}') from None
        name = p['controller_name']
        self.names = self.cell.joint_names
        self._publish_every = self._every(p['update_rate'], p['rate'], 'rate')
        state_rate = p['state_publish_rate']
        self._state_every = (
            0
            if state_rate == 0
            else self._every(p['update_rate'], state_rate, 'state_publish_rate')
        )
        self._diagnostics_ns = int(round(p['diagnostics_period'] * NS))
        self.publishers_ = {
            'clock': self.create_publisher(Clock, '/clock', _qos(10)),
            'joint_states': self.create_publisher(JointState, p['joint_states_topic'], _qos(100)),
            'diagnostics': self.create_publisher(DiagnosticArray, '/diagnostics', _qos(10)),
        }
        from pt1300_dynamics.msg import ControllerState
        from pt1300_dynamics.srv import ApplyWrench

        self._state_writer = ControllerStateWriter(ControllerState, list(config.joints))
        self.publishers_['controller_state'] = self.create_publisher(
            ControllerState, f'{name}/controller_state', _qos(10)
        )
        self.create_subscription(
            JointTrajectory, f'{name}/joint_trajectory', self.on_trajectory, _qos(10)
        )
        self.create_service(ApplyWrench, '~/apply_wrench', self.on_apply_wrench)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # /clock and joint_states as CDR bytes: packing them costs a tenth of rclpy's conversion
        self._clock_bytes = struct.Struct('<4siI')
        self._joint_writer = MessageWriter(
            '',
            [('strings', list(self.names))]
            + [('doubles', field, len(self.names)) for field in ('position', 'velocity', 'effort')],
        )
        self.pacer = Pacer(p['real_time_factor'])
        self._executor = None
        self._thread = None
        self._stop = threading.Event()
        self._next_diagnostics = 0
        log = self.get_logger()
        gains = ', '.join(f'{j}: p {g.p:g} d {g.d:g}' for j, g in config.gains.items())
        log.info(
            f'sim_cell: truth robot {robot.source} (payload {plant.payload.mass:g} kg), '
            f'{name} (JTC port, command_interfaces [effort]) at {p["update_rate"]} Hz; {gains}; '
            f'joint states at {p["rate"]:g} Hz of sim time, real_time_factor '
            f'{p["real_time_factor"]:g}'
        )

    # ---------------------------------------------------------------------------- parameters
    @staticmethod
    def _every(update_rate, rate, what):
        n = update_rate / rate
        if rate <= 0 or abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(
                f'{what} {rate:g} Hz must divide update_rate {update_rate} Hz (a whole number of '
                'control periods)'
            )
        return int(round(n))

    def _declare(self):
        """Every parameter, declared with its default; returns {name: value}."""
        nominal = load_robot()
        out = {}

        def one(name, default, text, read_only=True, low=None, high=None):
            d = ParameterDescriptor(name=name, description=text, read_only=read_only)
            if isinstance(default, float) and low is not None:
                d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high)]
            elif isinstance(default, int) and not isinstance(default, bool) and low is not None:
                d.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
            out[name] = self.declare_parameter(name, default, d).value
            return out[name]

        one('truth_config', '', 'Robot YAML of the simulated robot; empty: the packaged one')
        one('model', 'full', 'Body set of the truth robot (the plant needs inertia everywhere)')
        truth = load_robot(out['truth_config'] or None, model=out['model'])
        ik = inverse_kinematics(truth, START_POSE)
        start = [float(x) for x in ik.q]
        one(
            'initial_positions',
            start,
            "Joint positions it starts at rest in, rad (the paper's start pose by default)",
        )
        one(
            'payload_mass',
            float(truth.payload_mass),
            "Payload at tool0, kg (its COM and inertia the YAML's); settable at run time: "
            'pick and place',
            read_only=False,
            low=0.0,
            high=PAYLOAD_MAX,
        )
        one('controller_name', 'arm_controller', "The trajectory controller's name (its topics)")
        one(
            'update_rate',
            1000,
            "controller_manager's update_rate, Hz: the control period",
            low=1,
            high=100_000,
        )
        one(
            'rate',
            1000.0,
            'Rate of /clock and joint_states, Hz of sim time (divides update_rate)',
            low=1e-3,
            high=1e5,
        )
        one(
            'state_publish_rate',
            100.0,
            'Rate of <controller_name>/controller_state, Hz of sim '
            'time (JTC publishes at every update; 0: off)',
            low=0.0,
            high=1e5,
        )
        one(
            'real_time_factor',
            1.0,
            'Sim time per wall time, at most (best effort: slower when '
            'the machine is), settable at run time',
            read_only=False,
            low=1e-3,
            high=1.0,
        )
        one(
            'torque_noise',
            [0.0],
            'Standard deviation of the noise on the measured effort, '
            'N*m: one value, or one per joint',
        )
        one('noise_seed', 0, 'Seed of the effort noise', low=0, high=2**31 - 1)
        one(
            'physics_timestep',
            TIMESTEP,
            'MuJoCo step, s (divides the control period)',
            low=1e-5,
            high=0.01,
        )
        one(
            'diagnostics_period',
            1.0,
            'Period of /diagnostics, s of sim time',
            low=0.01,
            high=3600.0,
        )
        one(
            'joint_states_topic',
            'joint_states',
            "The robot's joint states (joint_state_broadcaster publishes joint_states)",
        )
        one(
            'gain_bandwidth',
            BANDWIDTH,
            'Hz: default gains p = w^2 m, d = 2 zeta w m on the '
            'nominal diagonal inertia with the rotors',
            low=1e-3,
            high=1e3,
        )
        one('gain_damping', DAMPING, 'zeta of the default gains', low=0.0, high=100.0)
        # JTC's own, with its names and defaults
        one('joints', list(truth.joint_names), "The controller's joints (JTC's joints)")
        one('command_interfaces', ['effort'], 'JTC command_interfaces: the cell takes [effort]')
        one('state_interfaces', ['position', 'velocity'], 'JTC state_interfaces')
        defaults = JtcConfig(
            joints=('j',), command_interfaces=('effort',), state_interfaces=('position', 'velocity')
        )
        for flag in _JTC_FLAGS:
            one(flag, bool(getattr(defaults, flag)), f'JTC {flag}')
        one('interpolation_method', defaults.interpolation_method, 'JTC interpolation_method')
        one('cmd_timeout', float(defaults.cmd_timeout), 'JTC cmd_timeout, s')
        one('constraints.goal_time', float(defaults.goal_time), 'JTC constraints.goal_time, s')
        one(
            'constraints.stopped_velocity_tolerance',
            float(defaults.stopped_velocity_tolerance),
            'JTC constraints.stopped_velocity_tolerance, rad/s',
        )
        rule = rule_gains(nominal, bandwidth=out['gain_bandwidth'], damping=out['gain_damping'])
        blank = Gains()
        for joint in out['joints']:
            g = rule.get(joint, blank)
            for field, kind in _GAIN_FIELDS.items():
                one(f'gains.{joint}.{field}', kind(getattr(g, field)), f'JTC gains.{joint}.{field}')
            for field in ('trajectory', 'goal'):
                one(f'constraints.{joint}.{field}', 0.0, f'JTC constraints.{joint}.{field}, rad')
        return out

    @staticmethod
    def _jtc_parameters(p):
        keys = [
            'joints',
            'command_interfaces',
            'state_interfaces',
            *_JTC_FLAGS,
            'interpolation_method',
            'cmd_timeout',
            'update_rate',
        ]
        out = {k: p[k] for k in keys}
        out['constraints.goal_time'] = p['constraints.goal_time']
        out['constraints.stopped_velocity_tolerance'] = p['constraints.stopped_velocity_tolerance']
        for joint in p['joints']:
            for field in _GAIN_FIELDS:
                out[f'gains.{joint}.{field}'] = p[f'gains.{joint}.{field}']
            for field in ('trajectory', 'goal'):
                out[f'constraints.{joint}.{field}'] = p[f'constraints.{joint}.{field}']
        out['joints'] = tuple(out['joints'])
        out['command_interfaces'] = tuple(out['command_interfaces'])
        out['state_interfaces'] = tuple(out['state_interfaces'])
        return out

    def _on_set_parameters(self, params):
        for param in params:
            value = param.value
            if param.name == 'payload_mass' and not (
                isinstance(value, float) and math.isfinite(value) and 0.0 <= value <= PAYLOAD_MAX
            ):
                return SetParametersResult(
                    successful=False, reason=f'payload_mass must be in [0, {PAYLOAD_MAX:g}] kg'
                )
            if param.name == 'real_time_factor' and not (
                isinstance(value, float) and 0.0 < value <= 1.0
            ):
                return SetParametersResult(
                    successful=False, reason='real_time_factor must be in (0, 1]'
                )
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params):
        for param in params:
            if param.name == 'payload_mass':
                self.cell.set_payload(param.value)
                self.get_logger().info(f'payload_mass = {param.value:g} kg')
            elif param.name == 'real_time_factor':
                self.pacer.reset(param.value, self.cell.time_ns / NS)

    # ---------------------------------------------------------------------------- inputs
    def on_trajectory(self, msg):
        """``<controller_name>/joint_trajectory``: JTC's topic callback."""
        refusal, late = self.cell.receive(trajectory_view(msg))
        log = self.get_logger()
        if refusal is not None:
            log.error(str(refusal))  # as JTC logs its refusals: RCLCPP_ERROR, the reason
        if late:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            log.warning(
                f'trajectory stamped {stamp:.6f} s arrived at {self.cell.time_ns / NS:.6f} s, '
                f'after its stamp ({self.cell.counters.late} late so far)'
            )

    def on_apply_wrench(self, request, response):
        """``~/apply_wrench``: a push at tool0 in base axes from the next period on."""
        f, m = request.wrench.force, request.wrench.torque
        force, torque = [f.x, f.y, f.z], [m.x, m.y, m.z]
        duration = request.duration
        if not all(math.isfinite(x) for x in force + torque):
            response.success, response.message = False, 'the wrench must be finite'
            return response
        if not (math.isfinite(duration) and duration > 0.0):
            response.success = False
            response.message = f'duration must be > 0 s, got {duration!r}'
            return response
        start = self.cell.apply_wrench(force, torque, duration)
        response.success = True
        response.message = (
            f'push of {force} N, {torque} N*m at tool0 for {duration:g} s from {start / NS:.6f} s'
        )
        response.start = _time_msg(start)
        self.get_logger().info(response.message)
        return response

    # ---------------------------------------------------------------------------- outputs
    def publish_state(self):
        """``/clock`` then ``joint_states`` at the cell's time."""
        t = self.cell.time_ns
        s = self.cell.state
        sec, nanosec = t // NS, t % NS
        self.publishers_['clock'].publish(self._clock_bytes.pack(ENCAPSULATION, sec, nanosec))
        (data,) = self._joint_writer.pack_rows(
            [sec], [nanosec], [[s.position.tolist()], [s.velocity.tolist()], [s.effort.tolist()]]
        )
        self.publishers_['joint_states'].publish(data)

    def publish_controller_state(self):
        """``<controller_name>/controller_state`` of the latest update."""
        snap = self.cell.snapshot()
        r = snap.reference
        arrays = (
            r.positions,
            r.velocities,
            r.accelerations,
            r.effort,
            snap.feedback.positions,
            snap.feedback.velocities,
            snap.error.positions,
            snap.error.velocities,
            snap.output,
        )
        self.publishers_['controller_state'].publish(
            self._state_writer.pack(snap.time_ns, arrays, snap.trajectory_start_ns, snap.holding)
        )

    def diagnostics(self, level=None):
        """The cell's counters on ``/diagnostics`` (stamped with sim time)."""
        cell, n = self.cell, self.cell.counters
        sim = cell.time_ns / NS
        achieved = self.pacer.achieved(sim)
        values = {
            'sim_time': f'{sim:.6f}',
            'real_time_factor': f'{self.pacer.factor:g}',
            'real_time_factor_achieved': f'{achieved:.3f}',
            'payload_mass': f'{cell.plant.payload.mass:g}',
            'updates': n.updates,
            'trajectories_received': n.received,
            'trajectories_accepted': n.accepted,
            'trajectories_refused': n.refused,
            'trajectories_late': n.late,
            'updates_saturated': n.saturated,
            'updates_not_finite': n.not_finite,
            'pushes': n.pushes,
        }
        warn = n.refused or n.late or n.saturated or n.not_finite
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
            name=f'{self.get_fully_qualified_name()}: simulated cell',
            message='refusals, late trajectories or saturated efforts (see values)'
            if warn
            else 'ok',
            hardware_id=str(cell.plant.robot.source),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = _time_msg(cell.time_ns)
        self.publishers_['diagnostics'].publish(msg)

    # ---------------------------------------------------------------------------- running
    def start_executor(self):
        """Serve subscriptions, services and parameters on a thread of their own."""
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)

        def spin():
            while not self._stop.is_set() and rclpy.ok(context=self.context):
                try:
                    self._executor.spin_once(timeout_sec=0.05)
                except (ExternalShutdownException, rclpy.executors.ShutdownException):
                    break

        self._thread = threading.Thread(target=spin, name='sim_cell-executor', daemon=True)
        self._thread.start()

    def stop_executor(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._executor is not None:
            self._executor.remove_node(self)
            self._executor.shutdown()

    def run(self, stop, periods=None):
        """Step the cell until ``stop`` (or ``periods`` updates); the caller's thread."""
        cell = self.cell
        self.pacer.reset(self.pacer.factor, cell.time_ns / NS)
        self.publish_state()
        self.diagnostics()
        self._next_diagnostics = cell.time_ns + self._diagnostics_ns
        k = 0
        while not stop and rclpy.ok(context=self.context):
            cell.step()
            k += 1
            if k % self._publish_every == 0:
                self.publish_state()
            if self._state_every and k % self._state_every == 0:
                self.publish_controller_state()
            if cell.time_ns >= self._next_diagnostics:
                self.diagnostics()
                self._next_diagnostics += self._diagnostics_ns
            self.pacer.wait(cell.time_ns / NS)
            if periods is not None and k >= periods:
                break


def main(args=None):
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = process.Stop().install()
    node = None
    try:
        node = SimCellNode()
        sys.setswitchinterval(5e-4)  # its callbacks get the GIL within 0.5 ms of the physics loop
        node.start_executor()
        node.run(stop)
        node.get_logger().info(
            f'stopping at {node.cell.time_ns / NS:.3f} s of sim time: {node.cell.counters}'
        )
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, FileNotFoundError) as exc:
        print(f'{NODE_NAME}: cannot start: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.stop_executor()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
