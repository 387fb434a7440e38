"""The simulated cell without ROS: the cell, the node's server and its monitor in lockstep.

One process, one clock (the plant's sim time): every control period the measured joint state
goes to the :class:`~pt1300_dynamics.control.monitor.Monitor` (as ``/joint_states`` reaches the
node), then the :class:`~pt1300_dynamics.sim.cell.SimCell` updates its JTC
(``[effort]``: PID on position and velocity plus the point's effort, clamped to the limits) and
steps the :class:`~pt1300_dynamics.sim.plant.Plant` one period. Trajectories go through the
node's own :class:`~pt1300_dynamics.control.server.FeedforwardServer` (its resampling, effort
lead, explicit starts and payload holds), serialized as the node publishes them and parsed as
the controller receives them. What ROS adds (transport, executors, sim time over ``/clock``)
is left out: the monitoring proof runs here first, fast and seeded, and then through ROS on
``sim_cell``, which is the same cell.

The PID gains are the cell's rule (:func:`~pt1300_dynamics.sim.cell.rule_gains`, 5 Hz on the
nominal diagonal inertia with the rotors, critically damped), fixed before anything is
measured, as ``config/controllers.yaml`` has them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..control.accounting import Accounting
from ..control.jtc import JtcConfig
from ..control.monitor import Monitor, MonitorSettings
from ..control.server import FeedforwardServer, Settings
from ..core.kinematics import jacobian
from ..core.model import Robot, load_robot
from ..core.motion import linear_move_at
from ..design.engineering import STANDARD_CYCLE, cycle_time
from ..io import cdr
from .cell import SimCell, rule_gains
from .plant import PERIOD, Plant

__all__ = [
    'NS',
    'Leg',
    'jtc_config',
    'standard_cycle',
    'LockstepCell',
    'run_cycle',
]

NS = 1_000_000_000


def jtc_config(robot: Robot | None = None, period: float = PERIOD) -> JtcConfig:
    """A JTC with ``[effort]`` and the cell's gain rule on ``robot`` (default: the nominal)."""
    robot = load_robot() if robot is None else robot
    return JtcConfig(
        tuple(robot.joint_names),
        ('effort',),
        ('position', 'velocity'),
        gains=rule_gains(robot),
        update_rate=max(1, round(1.0 / period)),
    )


class Leg(NamedTuple):
    """A trajectory as the cell sends it: ``t`` (n,) from 0, ``q``, ``qd``, ``qdd`` (n, 4)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def _joined(moves, samples):
    t_all, parts, offset = [], [], 0.0
    for robot, start, goal, duration in moves:
        t = np.linspace(0.0, duration, samples + 1)
        traj = linear_move_at(robot, start, goal, duration, t)
        cut = 1 if parts else 0  # the legs meet at rest: one point each
        t_all.append(offset + t[cut:])
        parts.append((traj.q[cut:], traj.qd[cut:], traj.qdd[cut:]))
        offset += duration
    return Leg(np.concatenate(t_all), *(np.concatenate(p) for p in zip(*parts)))


def standard_cycle(
    model: Robot,
    payload_mass: float,
    slowdown: float = 1.0,
    samples: int = 40,
    pick: Sequence[float] = STANDARD_CYCLE['pick'],
) -> tuple[Leg, Leg, np.ndarray]:
    """The standard palletizing cycle as two trajectories: loaded (lift, swing, lower), empty back.

    Each leg a modified-trapezoid line at its fastest feasible duration with the drive train on
    ``model`` (:func:`~pt1300_dynamics.design.engineering.cycle_time`, ``drive=True``) times
    ``slowdown``, ``samples + 1`` points per leg. Returns the two and the pick pose's joints.
    """
    ct = cycle_time(model, payload_mass, pick=pick, drive=True)
    moves = []
    for a, b, _, duration in ct.segments:
        moves.append((model, np.append(a, 0.0), np.append(b, 0.0), slowdown * duration))
    loaded, empty = _joined(moves[:3], samples), _joined(moves[3:], samples)
    return loaded, empty, loaded.q[0].copy()


class _Outputs:
    """The server's outputs in the cell: the trajectory goes to the controller, bytes parsed."""

    def __init__(self, cell):
        self._cell = cell
        self.refusals = []

    def publish_states(self, answer):
        pass

    def build_trajectory(self, names, answer):
        p = answer.points
        ns = np.round(np.asarray(p.t, dtype=float) * 1e9).astype(np.int64)
        effort = np.empty((len(p.t), 0)) if answer.effort is None else answer.effort
        stamp = answer.stamp_ns
        return cdr.build_joint_trajectory(
            stamp // NS, stamp % NS, answer.frame_id, names, ns // NS, ns % NS, p.q, p.qd, p.qdd,
            effort,
        )  # fmt: skip

    def publish_trajectory(self, message, stamp_ns):
        data = cdr.with_stamp(message, stamp_ns // NS, stamp_ns % NS)
        refusal, _ = self._cell.sim.receive(cdr.parse_joint_trajectory(data))
        if refusal is not None:
            raise RuntimeError(f'the controller refused the node: {refusal}')
        self._cell.trajectories.append(stamp_ns)

    def effort_command(self, tau):
        pass

    def playback_started(self):
        pass

    def playback_stopped(self):
        pass

    def refused(self, line):
        self.refusals.append(line)

    def log(self, line):
        pass

    def failed(self, text):
        raise RuntimeError(text)

    def now_ns(self):
        return self._cell.now_ns


class LockstepCell:
    """Plant, JTC, server and monitor stepped together (module docstring).

    Parameters
    ----------
    truth : Robot
        The robot the plant simulates.
    model : Robot
        The node's model (e.g. identified): feedforward and monitoring.
    payload_mass : float
        The payload at the start, truth and announcement alike (kg).
    initial_positions : array_like (4,), optional
        The plant's start at rest; default :data:`~pt1300_dynamics.sim.plant.START_POSE`.
    monitor : MonitorSettings, optional
        Monitor the measured states (:attr:`monitor`); None: no monitor.
    torque_noise : float or (4,)
        Standard deviation of the measured effort's noise, N*m.
    noise_seed : int, optional
    config : JtcConfig, optional
        The controller; default :func:`jtc_config` (the gain rule on the nominal robot).
    on_state : callable, optional
        ``on_state(cell, joint_state, update)`` after each measurement (``update`` the
        monitor's :class:`~pt1300_dynamics.control.monitor.MonitorUpdate`, or None).

    Attributes
    ----------
    log : dict of lists
        Per period: ``t``, ``q``, ``qd``, ``effort`` (measured), ``mass`` (the truth payload),
        ``external`` (the truth's ``J^T [F, M_z]`` of the pushes at the measured state), and
        with a monitor ``residual``, ``threshold``, ``collision``, ``joints``, ``loss``,
        ``estimate`` (:class:`~pt1300_dynamics.control.observer.PayloadEstimate` when
        published, else None), ``consistent``.
    """

    def __init__(
        self,
        truth: Robot,
        model: Robot,
        *,
        payload_mass: float = 0.0,
        initial_positions: npt.ArrayLike | None = None,
        monitor: MonitorSettings | None = None,
        torque_noise: float | Sequence[float] = 0.0,
        noise_seed: int | None = None,
        config: JtcConfig | None = None,
        on_state: Callable | None = None,
    ) -> None:
        self.plant = Plant(
            truth,
            initial_positions,
            payload_mass=payload_mass,
            torque_noise=torque_noise,
            noise_seed=noise_seed,
        )
        self.period_ns = int(round(self.plant.period * NS))
        q0 = self.plant.state().position
        config = jtc_config(period=self.plant.period) if config is None else config
        self.sim = SimCell(self.plant, config)
        robot = model.with_payload(mass=payload_mass)
        settings = Settings(
            robot,
            tuple(model.joint_names),
            100_000,
            'elbow_up',
            0.004,
            True,
            config,
            self.plant.period,
            0.1,
        )
        self.trajectories = []  # stamps of what the controller got
        self.outputs = _Outputs(self)
        self.server = FeedforwardServer(settings, Accounting(), self.outputs)
        self.monitor = None if monitor is None else Monitor(robot, monitor)
        self.on_state = on_state
        self.now_ns = 0
        self._pushes = []  # (first_ns, stop_ns, force, torque)
        self._end_ns = 0
        self._announced = None
        self.log = {
            k: []
            for k in (
                't q qd effort mass external residual threshold commanded collision joints '
                'loss estimate consistent'
            ).split()
        }
        self.server.hold(q0, send_trajectory=True)  # the node's hold torque, as at start-up

    # ------------------------------------------------------------------------------ the cell
    @property
    def controller(self) -> object:
        """The cell's JTC (:class:`~pt1300_dynamics.control.jtc.JointTrajectoryController`)."""
        return self.sim.controller

    @property
    def time(self) -> float:
        """Sim time, s."""
        return self.now_ns / NS

    def send(self, leg: Leg) -> float:
        """Send ``leg`` to the node (zero stamp: it starts ``start_lead`` on); its end time, s."""
        names = self.server.settings.names
        ns = np.round(leg.t * 1e9).astype(np.int64)
        data = cdr.build_joint_trajectory(
            0, 0, '', names, ns // NS, ns % NS, leg.q, leg.qd, leg.qdd, np.empty((len(ns), 0))
        )
        before = len(self.trajectories)
        self.server.raw([data])
        if len(self.trajectories) == before:
            raise RuntimeError(f'the node refused the trajectory: {self.outputs.refusals[-1:]}')
        start = self.trajectories[-1]
        self._end_ns = start + int(ns[-1])
        return self._end_ns / NS

    def announce(self, mass: float) -> None:
        """The cell announces a payload mass to the node (``payload_mass``).

        The server takes it at once (the controller gets the new hold torque); the monitor
        with the measurement of now, which the next step takes: its next interval is the
        plant's next period, the one a payload set now acts in.
        """
        self.server.set_payload(mass=mass)
        self._announced = mass

    def set_truth_payload(self, mass: float) -> None:
        """The payload the robot really carries changes (pick, place, drop)."""
        self.plant.set_payload(mass)

    def pick(self, mass: float) -> None:
        """A pick (or a place with 0 kg), announced in the same period."""
        self.set_truth_payload(mass)
        self.announce(mass)

    def push(
        self,
        force: npt.ArrayLike,
        duration: float,
        start: float | None = None,
        torque: npt.ArrayLike = (0.0, 0.0, 0.0),
    ) -> float:
        """A wrench at ``tool0`` (N, N*m, base axes) for ``duration`` s; its start, s."""
        begin = self.plant.apply_wrench(force, torque, duration, start)
        first = int(round(begin * NS))
        count = max(1, round(duration / self.plant.timestep))
        stop = first + int(round(count * self.plant.timestep * NS))
        self._pushes.append(
            (first, stop, np.asarray(force, dtype=float), np.asarray(torque, dtype=float))
        )
        return begin

    def _external(self, q):
        """``J^T [F, M_z]`` of the pushes acting over the period ending now, (4,)."""
        active = [p for p in self._pushes if p[0] < self.now_ns <= p[1]]
        if not active:
            return np.zeros(4)
        w = np.zeros(4)
        for _, _, f, m in active:
            w[:3] += f
            w[3] += m[2]
        return jacobian(self.plant.robot, q).T @ w

    def step(self) -> None:
        """One control period: measure, monitor, control, simulate."""
        s = self.sim.state
        q, qd, effort = s.position.tolist(), s.velocity.tolist(), s.effort.tolist()
        update = None
        log = self.log
        log['t'].append(s.time)
        log['q'].append(q)
        log['qd'].append(qd)
        log['effort'].append(effort)
        log['mass'].append(self.plant.payload.mass)
        log['external'].append(self._external(s.position))
        if self.monitor is not None:
            update = self.monitor.update(s.time, q, qd, effort)
            st = update.state
            log['residual'].append(st.residual)
            log['threshold'].append(st.threshold)
            log['commanded'].append(st.commanded)
            log['collision'].append(st.collision)
            log['joints'].append(st.joints)
            log['loss'].append(st.payload_loss)
            log['estimate'].append(self.monitor.estimate() if update.publish else None)
            log['consistent'].append(self.monitor.consistent())
            if self._announced is not None:
                self.monitor.set_payload_mass(self._announced)
        self._announced = None
        if self.on_state is not None:
            self.on_state(self, s, update)
        if self.server.playback is not None and self.now_ns >= self._end_ns:
            self.server.playback_tick(self.now_ns)  # ends it: payload holds work again
        self.sim.step()
        self.now_ns = self.sim.time_ns

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of sim time."""
        self.run_until(self.time + seconds)

    def run_until(self, t: float) -> None:
        """Step until sim time ``t`` (s)."""
        end = int(round(t * NS))
        while self.now_ns < end:
            self.step()

    def arrays(self) -> dict:
        """:attr:`log` as numpy arrays where it is numeric."""
        out = {}
        for k, v in self.log.items():
            if k in ('joints', 'estimate') or not v:
                out[k] = list(v)
            else:
                out[k] = np.asarray(v, dtype=float if k != 'collision' else bool)
        return out


def run_cycle(
    cell: LockstepCell,
    loaded: Leg,
    empty: Leg,
    mass: float,
    dwell: float = 0.3,
    at_pick: Callable | None = None,
    on_leg: Callable | None = None,
) -> dict:
    """One cycle from rest at the pick pose: pick ``mass``, loaded leg, place, empty leg.

    ``at_pick(cell)`` runs in place of the announced pick when given (e.g. an unannounced one);
    ``on_leg(cell, name, start, end)`` right after each leg is sent (``'loaded'``, ``'empty'``,
    its sim times), e.g. to schedule pushes. Returns the sim times of the events (s):
    ``pick``, ``loaded`` (start, end), ``place``, ``empty`` (start, end), ``end``.
    """
    events = {'pick': cell.time}
    if at_pick is None:
        cell.pick(mass)
    else:
        at_pick(cell)
    cell.run(dwell)
    for name, leg in (('loaded', loaded), ('empty', empty)):
        end = cell.send(leg)
        events[name] = (end - float(leg.t[-1]), end)
        if on_leg is not None:
            on_leg(cell, name, *events[name])
        cell.run_until(end + dwell)
        if name == 'loaded':
            events['place'] = cell.time
            cell.pick(0.0)
            cell.run(dwell)
    events['end'] = cell.time
    return events
