"""The node's monitoring over ROS: measured joint states in, monitor/* and /diagnostics out.

Advisory monitoring, not a safety function: protective stops (ISO 10218, ISO 13849) stay with
the robot controller and the cell's safety system.

:class:`NodeMonitor` is the glue between the node and the ROS-free
:class:`~pt1300_dynamics.control.monitor.Monitor`: it takes each message of
``measured_joint_states_topic`` (joints matched by name; stamp, position, velocity, effort),
follows the payload and model in force of the node's server (``payload_mass``,
``~/set_payload``) and the ``monitor*`` parameters, and publishes what the monitor asks for:

    out  monitor/external_effort  sensor_msgs/JointState (effort = estimated external torque)
    out  monitor/collision        pt1300_dynamics/msg/CollisionState
    out  monitor/payload          pt1300_dynamics/msg/PayloadEstimate
    out  /diagnostics             the status "<node>: monitor", ERROR on collision, WARN on a
                                  payload mismatch

each stamped with the measurement's time, at ``monitor_rate`` and at once on a change. With
``collision_reaction: hold`` a collision onset stops the playback and sends the controller a
one-point hold at the measured position (``FeedforwardServer.hold``).
"""

from __future__ import annotations

import math
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from pt1300_dynamics.control.monitor import Monitor, MonitorSettings
from pt1300_dynamics.msg import CollisionState, PayloadEstimate
from pt1300_dynamics.ros import convert, parameters
from pt1300_dynamics.ros.outputs import qos

__all__ = ['NodeMonitor', 'settings_of', 'ADVISORY']

NS = 1_000_000_000
LOG_PERIOD = 1.0  # s between two log lines of the same kind
ADVISORY = (
    'advisory monitoring, not a safety function: protective stops (ISO 10218, ISO 13849) stay '
    "with the robot controller and the cell's safety system"
)


def settings_of(p):
    """The :class:`~pt1300_dynamics.control.monitor.MonitorSettings` of the node's parameters."""
    values = {field: p[name] for name, field in parameters.MONITOR_SETTINGS.items()}
    for key in ('band_constant', 'band_factor'):
        values[key] = tuple(float(x) for x in values[key])
    return MonitorSettings(**values)


class NodeMonitor:
    """The monitoring of one :class:`~pt1300_dynamics.ros.node.DynamicsNode` (module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
    p : dict
        The node's parameter values.
    server : FeedforwardServer
        Its model and payload in force (``robot``), the hold reaction (``hold``).
    diagnostics : Publisher
        The node's ``/diagnostics`` publisher.

    Attributes
    ----------
    monitor : Monitor
    publishers : dict
        ``external_effort``, ``collision``, ``payload``.
    skipped : int
        Messages of this robot's joints without velocity or effort (not monitored).
    cost_s : float
        CPU time spent in :meth:`on_state` (``time.thread_time``), for the diagnostics.
    """

    def __init__(self, node, p, server, diagnostics):
        self._node = node
        self._server = server
        self._diagnostics = diagnostics
        self.enabled = bool(p['monitor'])
        self._robot = server.robot
        self.monitor = Monitor(self._robot, settings_of(p))
        self._names = list(p['joint_names'])
        make = node.create_publisher
        self.publishers = {
            'external_effort': make(JointState, p['monitor_external_effort_topic'], qos()),
            'collision': make(CollisionState, p['monitor_collision_topic'], qos()),
            'payload': make(PayloadEstimate, p['monitor_payload_topic'], qos()),
        }
        self._index = None  # the measured message's names -> the node's joint order
        self._names_seen = None
        self.skipped = 0
        self.failures = 0
        self.measured = 0
        self.cost_s = 0.0
        self._collided = False  # a collision since the last periodic report
        self.holds = 0
        self._logged = {}  # kind -> (monotonic time of the last line, lines not logged since)
        node.create_timer(p['diagnostics_period'], self.publish_diagnostics)

    def startup_line(self):
        """The start-up log line: what is watched, the bands, the reaction, and the caveat."""
        s = self.monitor.settings
        if not self.enabled:
            return 'monitoring off (parameter monitor)'
        return (
            f'monitoring the measured state (K = {s.gain:g}/s, bands '
            f'{[round(x, 1) for x in s.band_constant]} N m + {list(s.band_factor)} |tau|, '
            f'collision_reaction {s.reaction}): {ADVISORY}'
        )

    # ------------------------------------------------------------------------------ input
    def on_state(self, msg):
        """One message of the measured state (a ``sensor_msgs/JointState``)."""
        if not self.enabled:
            return
        start = time.thread_time()
        try:
            self._on_state(msg)
        except Exception:  # raised out of a callback, it would end the node
            self.failures += 1
            if self.failures == 1:
                self._node.get_logger().error(
                    'monitoring a measured state failed (a bug: please report it):\n'
                    + traceback.format_exc()
                )
        finally:
            self.cost_s += time.thread_time() - start

    def _on_state(self, msg):
        names = msg.name
        if names != self._names_seen:
            try:
                self._index = [list(names).index(n) for n in self._names]
            except ValueError:
                self._index = None
            self._names_seen = list(names)
        idx = self._index
        if idx is None:
            return  # another robot's joints
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        n = len(names)
        if len(pos) != n or len(vel) != n or len(eff) != n:
            self.skipped += 1
            return
        robot = self._server.robot
        if robot is not self._robot:  # payload_mass, ~/set_payload
            self.monitor.set_robot(robot)
            self._robot = robot
        stamp = msg.header.stamp
        t = stamp.sec + stamp.nanosec * 1e-9
        if t == 0.0:  # an unstamped publisher: its arrival
            t = self._node.get_clock().now().nanoseconds / NS
        q = [pos[i] for i in idx]
        qd = [vel[i] for i in idx]
        tau = [eff[i] for i in idx]
        try:
            update = self.monitor.update(t, q, qd, tau)
        except ValueError:
            self.skipped += 1
            return
        self.measured += 1
        if update.publish:
            self.publish(stamp, q, qd)
        if update.onset:
            self._collided = True
            if self.monitor.settings.reaction == 'hold':
                self._server.hold(q, send_trajectory=True, supersede=True)
                self.holds += 1
            joints = ', '.join(self._names[j] for j in update.state.joints)
            self._log('collision', 'error', (
                f'collision at {t:.4f} s: {joints} over the band (residual '
                f'{[round(x) for x in update.state.residual]} N m); '
                + ('holding the measured position' if self.monitor.settings.reaction == 'hold'
                   else 'no reaction (collision_reaction none)')
            ))  # fmt: skip
        if update.payload_changed and not self.monitor.consistent():
            est = self.monitor.estimate()
            self._log('payload', 'warning', (
                f'payload mismatch at {t:.4f} s: {est.assumed_mass:g} kg announced, the '
                f'measurements say {est.mass:.1f} kg [{est.lower:.1f}, {est.upper:.1f}]'
                + (f', the residual a loss of {update.state.payload_loss:.0f} kg'
                   if update.state.payload_loss else '')
            ))  # fmt: skip
        if update.collision_changed or update.payload_changed:
            self.publish_diagnostics(periodic=False)

    def _log(self, kind, level, line):
        """A log line, at most one per kind and second (the others counted in the next one)."""
        now = time.monotonic()
        last, suppressed = self._logged.get(kind, (-math.inf, 0))
        if now - last < LOG_PERIOD:
            self._logged[kind] = (last, suppressed + 1)
            return
        if suppressed:
            line += f' ({suppressed} more not logged)'
        self._logged[kind] = (now, 0)
        logger = self._node.get_logger()
        if level == 'error':  # one call site per severity: rclpy keeps a call site's severity
            logger.error(line)
        else:
            logger.warning(line)

    # ------------------------------------------------------------------------------ output
    def publish(self, stamp, q, qd):
        """monitor/external_effort, monitor/collision and monitor/payload of the last state."""
        state = self.monitor.state
        pub = self.publishers
        js = JointState()
        js.header.stamp = stamp
        js.name = self._names
        js.position = convert.f64(q)
        js.velocity = convert.f64(qd)
        js.effort = convert.f64(state.residual)
        pub['external_effort'].publish(js)
        cs = CollisionState()
        cs.header.stamp = stamp
        cs.collision = state.collision
        cs.joints = [self._names[j] for j in state.joints]
        cs.residual = convert.f64(state.residual)
        cs.threshold = convert.f64(state.threshold)
        pub['collision'].publish(cs)
        est = self.monitor.estimate()
        pe = PayloadEstimate()
        pe.header.stamp = stamp
        pe.mass = float(est.mass)
        pe.std_error = float(est.std_error)
        pe.assumed_mass = float(est.assumed_mass)
        pe.consistent = self.monitor.consistent()
        pub['payload'].publish(pe)

    def publish_diagnostics(self, periodic=True):
        """The status ``<node>: monitor`` on /diagnostics (periodic, and at once on a change).

        Its own ``DiagnosticArray`` beside the node's feedforward status, from the first message
        of this robot's joints on: a node without a measured state has nothing to report.
        """
        if self.measured == 0 and self.skipped == 0:
            return
        if self.enabled:
            level, message, values = self.monitor.report()
            if self._collided and level < 2:
                level = 2
                last = values.get('monitor_last_collision', '')
                message = f'collision since the last report ({last})' + (
                    '' if message == 'ok' else f'; {message}'
                )
            values['monitor_messages'] = self.measured
            values['monitor_skipped'] = self.skipped
            values['monitor_holds'] = self.holds
            values['monitor_failures'] = self.failures
            if self.measured:
                values['monitor_cpu_us_per_message'] = f'{1e6 * self.cost_s / self.measured:.1f}'
            message = f'{message} ({ADVISORY.split(":")[0]})'
        else:
            level, message, values = 0, 'monitoring off (parameter monitor)', {}
        if periodic:
            self._collided = self.monitor.collision if self.enabled else False
        status = DiagnosticStatus(
            level=bytes([level]),
            name=f'{self._node.get_fully_qualified_name()}: monitor',
            message=message,
            hardware_id=f'{self._robot.name} ({self._robot.source})',
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    # ------------------------------------------------------------------------------ parameters
    def on_parameters(self, params):
        """Apply accepted ``monitor*`` parameters (the node's post-set callback)."""
        changes = {}
        for param in params:
            field = parameters.MONITOR_SETTINGS.get(param.name)
            if field is not None:
                value = param.value
                if field in ('band_constant', 'band_factor'):
                    value = tuple(float(x) for x in value)
                changes[field] = value
            elif param.name == 'monitor':
                if bool(param.value) and not self.enabled:
                    self.monitor.reset()  # the observer restarts on the next message
                self.enabled = bool(param.value)
        if changes:
            self.monitor.configure(**changes)
            self._node.get_logger().info(
                'monitor: ' + ', '.join(f'{k} = {v!r}' for k, v in changes.items())
            )
