"""The feedforward server behind the node, ROS-free: inputs answered, played back and held.

The node turns messages into checked inputs (:mod:`pt1300_dynamics.control.rules`), hands them
to a :class:`FeedforwardServer` and publishes what it gives back through an :class:`Outputs`
(the node's publishers, or plain objects in tests). The rules the server keeps:

- **Settings in force** (:class:`Settings`) are taken when a message arrives: a message is
  answered with one robot, and a payload or parameter change applies from the next one on.
- **Latest wins, in arrival order.** Every message gets a sequence number; an answered setpoint
  or a trajectory whose playback starts *takes effect*. A trajectory computed while newer
  messages arrived starts only if none of them took effect; a refused message changes nothing.
- **Setpoints** (one-point messages): answered at once with the torque each joint must deliver
  (:func:`~pt1300_dynamics.core.drive.joint_torque_rows`: rigid body, and rotor inertia and
  friction with ``drive``); rates as given or estimated from the stream.
- **Trajectories**: rates completed at rest (positions only), resampled for the controller
  (:func:`~pt1300_dynamics.control.feedforward.feedforward_trajectory`), effort in every point
  when the controller has an effort interface (shifted by one controller period to the state
  the controller commands with it: :attr:`Settings.effort_lead`), answered with an
  explicit start (a zero stamp: receipt + ``start_lead``), re-stamped when the answer is too
  late for it. The node plays the trajectory back from the same start, blending to the first
  point from the measured state at receipt, as JTC does (or from its last command, without a
  recent measurement).
- **Holds**: a playback with no successor ends on the hold torque of its final position
  (gravity + payload, nothing inertial), also when it ends in motion; a payload change sends
  the controller a one-point hold with the new hold torque, at once while nothing plays, at the
  playback's end while one plays; at shutdown the node publishes the hold torque of the last
  commanded position.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from ..core.drive import JointTorques, joint_torque_rows
from ..core.interpolation import JointPoints, sample_quintic
from ..core.kinematics import as_rows
from ..core.model import Robot
from ..io import cdr
from . import rules
from .accounting import Accounting
from .feedforward import feedforward_trajectory
from .jtc import JtcConfig, jtc_sample
from .rules import Input, InputError, checked_torque_rows
from .stream import StreamDifferentiator
from .worker import Failed, TrajectoryWorker

__all__ = [
    'Settings',
    'Outputs',
    'StateAnswer',
    'TrajectoryAnswer',
    'Playback',
    'FeedforwardServer',
    'compute_trajectory',
    'hold_torques',
]

NS = 1_000_000_000
# The published effort's largest distance from the chord a controller interpolates, of each
# joint's peak, checked at the middle of every step (control/feedforward.py): the effort JTC
# then applies stays within 0.1 % of the torque (test_server.py, docs/FEEDFORWARD.md).
EFFORT_TOLERANCE = 2.5e-4
# A measured state older than this at a trajectory's receipt is not the controller's state.
_MEASURED_FRESH_NS = 200_000_000


class Settings(NamedTuple):
    """What a message is answered with, as it was when the message arrived."""

    robot: object  # Robot, with the payload in force
    names: tuple  # joint names in the node's order
    max_points: int
    branch: str  # IK branch for Cartesian input
    resample_period: float  # s; 0 keeps the input's points
    drive: bool  # torques include the drive train (rotor inertia, friction)
    controller: JtcConfig  # the consuming controller: what it accepts and commands
    controller_period: float  # s, one update of the controller
    start_lead: float  # s from receipt to the start of a trajectory with a zero stamp

    @property
    def effort(self) -> bool:
        """The controller takes effort (its command interfaces have ``effort``)."""
        return 'effort' in self.controller.command_interfaces

    @property
    def effort_lead(self) -> float:
        """Seconds by which the published effort leads the point it is written in.

        What JTC commands with the effort it samples (control/jtc): with ``[effort]`` the
        effort of ``t + period`` at ``t`` (with the PID on the error at ``t``), so the point of
        ``t`` carries the torque of ``t - period``; with ``[position, effort]`` the position of
        ``t + period`` with the effort of ``t``, so it carries the torque of ``t + period``.
        Either way the effort applied is the torque of the state the controller commands.
        """
        interfaces = self.controller.command_interfaces
        if not self.effort:
            return 0.0
        return self.controller_period if 'position' in interfaces else -self.controller_period


class StateAnswer(NamedTuple):
    """Answers on the state topics: m stamps (ns), m rows of 4 floats each, the split torques."""

    stamps: list
    frame_id: str
    q: list
    qd: list
    torques: JointTorques  # of rows


class TrajectoryAnswer(NamedTuple):
    """A multi-point answer.

    ``knots``: the input points with every rate (playback samples between them); ``points``:
    what is published (the knots, or resampled); ``torques`` at ``points``; ``effort``: the
    effort field published, (n, 4) or None when the controller takes none; ``stamp_ns``: the
    start written in the answer's header; ``before``: the node's last command at receipt,
    ``(t (s, relative to the start), q, qd, qdd)`` or None, from which playback blends.
    """

    stamp_ns: int
    frame_id: str
    knots: JointPoints
    points: JointPoints
    torques: JointTorques
    effort: np.ndarray | None
    robot: object
    drive: bool
    before: tuple | None
    tfs: tuple | None  # the input's time_from_start (sec, nanosec) when not resampled

    @property
    def resampled(self) -> bool:
        return self.points is not self.knots


class Playback(NamedTuple):
    """The trajectory being played, as much of its answer as the playback reads, and its start.

    Not the published points, torques and effort: a ``max_points`` answer's torques alone are
    10 MB, held for the whole of its playback.
    """

    knots: JointPoints
    before: tuple | None
    frame_id: str
    robot: object
    drive: bool
    start_ns: int

    @classmethod
    def of(cls, answer: TrajectoryAnswer) -> Playback:
        """The playback of a published answer, from the start written in it."""
        return cls(
            answer.knots, answer.before, answer.frame_id, answer.robot, answer.drive,
            answer.stamp_ns,
        )  # fmt: skip


class Outputs(Protocol):
    """What the server needs from its node."""

    def publish_states(self, answer: StateAnswer) -> None:
        """State, effort split and pose of every answer in ``answer``, in order."""

    def build_trajectory(self, names: Sequence[str], answer: TrajectoryAnswer) -> object:
        """The message (bytes or object) of a trajectory answer (any thread)."""

    def publish_trajectory(self, message: object, stamp_ns: int) -> None:
        """Publish a built trajectory with ``header.stamp`` set to ``stamp_ns`` (any thread)."""

    def effort_command(self, tau: Sequence[float]) -> None:
        """The total torque (4 floats) on the effort-command topic, if the node has one."""

    def playback_started(self) -> None:
        """A playback began: sample it (the node's timer)."""

    def playback_stopped(self) -> None:
        """Nothing plays: stop sampling."""

    def refused(self, line: str) -> None:
        """A refusal's log line (already rate-limited)."""

    def log(self, line: str) -> None:
        """A line for the node's log (info)."""

    def failed(self, text: str) -> None:
        """A computation failed unexpectedly (a bug): log ``text``."""

    def now_ns(self) -> int:
        """The node's clock, ns."""


def hold_torques(robot: Robot, q: npt.ArrayLike, drive: bool = True) -> JointTorques:
    """The torque that holds the arm at rest at ``q``: gravity with the payload, as rows.

    What a controller should be left with when motion ends (at rest, friction and rotor inertia
    contribute nothing).
    """
    zero = [[0.0] * 4 for _ in q]
    return joint_torque_rows(robot, as_rows(q), zero, zero, drive=drive)


def _delivery_s(nbytes):
    """Time to hand ``nbytes`` to a reader on this host, s (a bound of what was measured)."""
    return 0.002 + 5e-9 * nbytes


def compute_trajectory(
    settings: Settings, inp: Input, receipt_ns: int, before: tuple | None = None
) -> TrajectoryAnswer:
    """The answer to a checked multi-point input (pure: any thread, no server state).

    ``inp``: an :class:`~pt1300_dynamics.control.rules.Input` (points in the node's order,
    rates None where the message has none); ``receipt_ns``: when it arrived (node clock);
    ``before``: the node's last command ``(t_ns, q, qd, qdd)`` or None. Raises
    :class:`~pt1300_dynamics.control.rules.InputError` (``too_many_points`` when the resampled
    trajectory would exceed ``max_points``; ``not_finite`` for torques).
    """
    h = inp.header
    stamp_ns = receipt_ns + int(round(settings.start_lead * NS)) if h.is_zero() else h.ns
    t, q, qd, qdd = inp.points
    period = settings.resample_period
    try:
        with np.errstate(over='ignore', invalid='ignore'):
            ff = feedforward_trajectory(
                settings.robot,
                t,
                q,
                qd,
                qdd,
                period=period,
                max_points=settings.max_points,
                drive=settings.drive,
                at_rest=True,
                effort_lead=settings.effort_lead,
                effort_tolerance=EFFORT_TOLERANCE if period else None,
                min_step=settings.controller_period / 8,
            )
    except ValueError as exc:  # the grid would be larger than max_points
        raise InputError('too_many_points', f'resampled every {period:g} s: {exc}') from None
    checked_torque_rows(ff.torques.total)
    checked_torque_rows(ff.effort)
    knots = ff.knots
    points = ff.points if ff.resampled else knots
    effort = ff.effort if settings.effort else None
    if before is not None:
        before = ((before[0] - stamp_ns) / NS, *before[1:])
    return TrajectoryAnswer(
        stamp_ns,
        h.frame_id,
        knots,
        points,
        ff.torques,
        effort,
        settings.robot,
        settings.drive,
        before,
        inp.tfs if len(points.t) == len(inp.points.t) else None,  # the input's own points
    )


class FeedforwardServer:
    """The node's state and input handling (see the module docstring).

    Parameters
    ----------
    settings : Settings
        The initial settings; :meth:`configure` changes them from the next message on.
    accounting : Accounting
    outputs : Outputs
    worker : TrajectoryWorker, optional
        Multi-point messages are computed there (``compute`` = :meth:`compute`); without one,
        in the caller's thread. Set after construction (the worker needs :meth:`compute`).
    """

    def __init__(
        self,
        settings: Settings,
        accounting: Accounting,
        outputs: Outputs,
        worker: TrajectoryWorker | None = None,
    ) -> None:
        self._settings = settings
        self.accounting = accounting
        self.outputs = outputs
        self.worker = worker
        self._seq = 0  # arrival number of the latest input message
        self._effective = 0  # arrival number of the latest one that took effect
        self.stream = StreamDifferentiator()
        self.playback = None
        self._payload_changed = False
        self.last_command = None  # (t_ns, q, qd, qdd) of the last state commanded (floats)
        self.measured_state = None  # (t_ns, q, qd) of the latest measured state (node order)
        self.pass_max = 0  # most messages answered in one pass since the last reset
        self.restamped = 0  # trajectory answers re-stamped because they were late

    # ------------------------------------------------------------------------- settings
    @property
    def settings(self) -> Settings:
        return self._settings

    @property
    def robot(self) -> Robot:
        """The robot with the payload in force (what the next message is answered with)."""
        return self._settings.robot

    def configure(self, **changes: object) -> None:
        """Change settings (fields of :class:`Settings`) from the next message on."""
        self._settings = self._settings._replace(**changes)

    def set_payload(
        self,
        mass: float | None = None,
        com: npt.ArrayLike | None = None,
        inertia: npt.ArrayLike | None = None,
    ) -> list | None:
        """The payload from the next message on; a holding controller gets the new hold torque.

        A running playback keeps its own payload (the controller already holds its torques)
        and ends on the new payload's hold, sent to the controller as a one-point hold. While
        nothing plays and something was commanded, that hold is sent at once, at the last
        commanded position, so a JTC holding the last point of a trajectory takes the new
        load. Returns that hold's torques, or None when it is sent later or not at all.
        """
        self.configure(robot=self._settings.robot.with_payload(mass, com, inertia))
        if self.playback is not None:
            self._payload_changed = True
            return None
        if self.last_command is None:
            return None
        return self.hold(self.last_command[1], send_trajectory=True)

    # ------------------------------------------------------------------------- input
    def arrive(self, count: int = 1) -> tuple[int, Settings]:
        """``count`` messages arrived (counted): the last one's number and the settings."""
        self._seq += count
        self.accounting.message_in(count)
        return self._seq, self._settings

    def reject(self, kind: str, reason: str) -> None:
        """Count a refusal of an arrived message; log it (rate-limited per kind)."""
        line = self.accounting.refused(kind, reason)
        if line is not None:
            self.outputs.refused(line)

    def setpoints(self, inputs: Sequence[Input], arrival: tuple[int, Settings]) -> int:
        """Answer checked one-point inputs in one pass, in arrival order; how many answered.

        ``inputs``: :class:`~pt1300_dynamics.control.rules.Input` s of one point each, checked
        with the settings of ``arrival`` = ``(seq, settings)`` of the last one, as
        :meth:`arrive` returned it. A non-finite torque refuses that input alone; the stream's
        rate estimate keeps only the answered ones.
        """
        start = time.perf_counter()
        seq, settings = arrival
        answered = self._answer_setpoints(inputs, settings)
        if answered is None:  # a torque not finite: one by one, each with its own verdict
            answered = 0
            for inp in inputs:
                got = self._answer_setpoints([inp], settings)
                if got is None:
                    self.reject('not_finite', self._not_finite)
                else:
                    answered += got
        if answered:
            self.stop_playback()
            self._effective = seq
            self.accounting.computed(time.perf_counter() - start, answered)
        return answered

    _not_finite = 'point 0: the torque is not finite (velocities or accelerations too large)'

    def _answer_setpoints(self, inputs, settings):
        """Publish the answers to ``inputs``; None (nothing published) if a torque is not finite."""
        now = None
        q, qd, qdd, stamps, t_abs = [], [], [], [], []
        for inp in inputs:
            h, p = inp.header, inp.points
            if h.is_zero():
                if now is None:
                    now = self.outputs.now_ns()
                base = now
            else:
                base = h.ns
            stamps.append(h.ns)
            t_abs.append(base * 1e-9 + float(p.t[0]))
            q.append(p.q[0].tolist())
            qd.append(None if p.qd is None else p.qd[0].tolist())
            qdd.append(None if p.qdd is None else p.qdd[0].tolist())
        saved = self.stream.state()
        for i, (ti, qi) in enumerate(zip(t_abs, q)):
            if qd[i] is None or qdd[i] is None:
                v, a = self.stream.update(ti, np.asarray(qi))
                qd[i] = v.tolist() if qd[i] is None else qd[i]
                qdd[i] = a.tolist() if qdd[i] is None else qdd[i]
        with np.errstate(over='ignore', invalid='ignore'):
            torques = joint_torque_rows(settings.robot, q, qd, qdd, drive=settings.drive)
        try:
            checked_torque_rows(torques.total)
        except InputError:
            self.stream.restore(saved)
            return None
        self.last_command = (stamps[-1] or now or 0, q[-1], qd[-1], qdd[-1])
        frames = [inp.header.frame_id for inp in inputs]
        lo = 0
        while lo < len(frames):  # one answer per run of the same frame_id: each keeps its own
            hi = lo + 1
            while hi < len(frames) and frames[hi] == frames[lo]:
                hi += 1
            part = torques if hi - lo == len(frames) else JointTorques(*(p[lo:hi] for p in torques))
            self.outputs.publish_states(
                StateAnswer(stamps[lo:hi], frames[lo], q[lo:hi], qd[lo:hi], part)
            )
            lo = hi
        return len(inputs)

    def raw(self, messages: Sequence[bytes]) -> None:
        """One pass of serialized ``JointTrajectory`` messages (bytes), in arrival order.

        A setpoint is parsed and checked here; the setpoints of the pass are answered in one
        computation (each with its own stamp, as if they had come one by one), a multi-point
        message goes to the worker, where it is parsed and checked.
        """
        self.pass_max = max(self.pass_max, len(messages))
        now = None  # the clock at receipt, read once if needed: a setpoint's rules do not
        run, arrival = [], None
        for data in messages:
            arrived = self.arrive()
            try:  # a setpoint is parsed whole; a longer message only up to its point count
                traj = cdr.parse_joint_trajectory(data, max_points=1)
            except cdr.TooManyPointsError as exc:
                if run:
                    self.setpoints(run, arrival)
                    run = []
                now = self.outputs.now_ns() if now is None else now
                self.trajectory(self.check_bytes, data, exc.count, arrived, now)
                continue
            except cdr.CdrError as exc:
                self.reject('malformed', str(exc))
                continue
            if len(traj.counts) != 1 and now is None:  # no points: the whole table reads it
                now = self.outputs.now_ns()
            try:
                inp = rules.joint_trajectory(traj, arrived[1], now, self.measured)
            except InputError as exc:
                self.reject(exc.kind, str(exc))
                continue
            run.append(inp)
            arrival = arrived
        if run:
            self.setpoints(run, arrival)

    def check_bytes(self, data: bytes, settings: Settings, now_ns: int) -> Input:
        """The table on a multi-point message's bytes (where it is computed: the worker)."""
        try:
            traj = cdr.parse_joint_trajectory(data, settings.max_points)
        except cdr.TooManyPointsError as exc:
            raise InputError(
                'too_many_points',
                f'trajectory has {exc.count} points, max_points is {settings.max_points}',
            ) from None
        except cdr.CdrError as exc:
            raise InputError('malformed', str(exc)) from None
        return rules.joint_trajectory(traj, settings, now_ns, self.measured)

    @property
    def measured(self) -> np.ndarray | None:
        """The latest measured positions (node order), or None: what partial goals take."""
        return None if self.measured_state is None else self.measured_state[1]

    def measure(self, t_ns: int, q: npt.ArrayLike, qd: npt.ArrayLike | None = None) -> None:
        """The cell's measured state (``/joint_states``), in the node's joint order."""
        q = np.asarray(q, dtype=float)
        qd = np.zeros_like(q) if qd is None else np.asarray(qd, dtype=float)
        self.measured_state = (int(t_ns), q, qd)

    def _before(self, receipt_ns):
        """The state a trajectory blends from: JTC's, the measured one, else the last command."""
        m = self.measured_state
        if m is not None and receipt_ns - m[0] <= _MEASURED_FRESH_NS:
            # JTC blends from the state it reads at its first update after receipt
            return (receipt_ns, m[1].tolist(), m[2].tolist(), [0.0] * len(m[1]))
        if self.last_command is None:
            return None
        # JTC blends from its last command as it is at receipt, not from when it was commanded
        return (receipt_ns, *self.last_command[1:])

    def trajectory(
        self,
        check: Callable,
        source: object,
        count: int,
        arrival: tuple[int, Settings],
        receipt_ns: int,
    ) -> None:
        """A multi-point message: checked and computed on the worker (or now, without one).

        ``check(source, settings, receipt_ns) -> Input`` is the table for its kind of message
        (:mod:`~pt1300_dynamics.control.rules`, run where the message is computed: a
        ``max_points`` message takes milliseconds to check); ``count`` its point count (what
        it costs to wait).
        """
        start = time.perf_counter()
        seq, settings = arrival
        job = (check, source, settings, receipt_ns, self._before(receipt_ns))
        if self.worker is not None:
            for _ in self.worker.submit(seq, count, job):
                self.reject(
                    'superseded',
                    'a newer trajectory arrived while this one waited for the worker (at most '
                    'max_points points wait)',
                )
            return
        try:
            result = self.compute(job)
        except InputError as exc:
            self.reject(exc.kind, str(exc))
            return
        self.started(seq, result)
        self.accounting.computed(time.perf_counter() - start)

    def compute(self, job: tuple) -> tuple[TrajectoryAnswer, bool, float]:
        """Check, compute and publish one trajectory answer (any thread: the worker's)."""
        check, source, settings, receipt_ns, before = job
        start = time.perf_counter()
        inp = check(source, settings, receipt_ns)
        answer = compute_trajectory(settings, inp, receipt_ns, before)
        message = self.outputs.build_trajectory(settings.names, answer)
        now = self.outputs.now_ns()
        nbytes = len(message) if isinstance(message, (bytes, bytearray)) else 0
        earliest = now + int(round((settings.controller_period + _delivery_s(nbytes)) * NS))
        late = inp.header.is_zero() and answer.stamp_ns < earliest
        if late:  # the controller would start it late: start both later, and say so
            answer = answer._replace(stamp_ns=earliest)
        self.outputs.publish_trajectory(message, answer.stamp_ns)
        return answer, late, time.perf_counter() - start

    def collect(self, results: Iterable) -> None:
        """The worker's results (executor thread): counted, the latest one's playback started."""
        for result in results:
            if isinstance(result, Failed):
                self.outputs.failed(
                    'trajectory computation failed (a bug: please report it); nothing '
                    f'published:\n{result.traceback}'
                )
                self.reject('internal', result.traceback.strip().splitlines()[-1])
            elif result.error is not None:
                self.reject(result.error.kind, str(result.error))
            else:
                self.started(result.seq, result.value)
                self.accounting.computed(result.value[2])

    def started(self, seq: int, computed: tuple) -> None:
        """A published answer: counted, played back unless a newer message took effect."""
        answer, late, _ = computed
        self.accounting.messages_out(1)
        if late:
            self.restamped += 1
            self.outputs.log(
                f'trajectory answer re-stamped to start {answer.stamp_ns / NS:.6f} s: it was '
                'ready too late for its start (receipt + start_lead); raise start_lead'
            )
        if seq <= self._effective:
            return
        self._effective = seq
        self.stream.reset()
        self.playback = Playback.of(answer)
        self._payload_changed = False  # the answer carries the payload in force
        self.outputs.playback_started()

    def stop_playback(self) -> Playback | None:
        """End the playback (a setpoint took over); returns it (or None)."""
        replaced, self.playback = self.playback, None
        self._payload_changed = False  # the setpoint's answer carries the payload in force
        return replaced

    # ------------------------------------------------------------------------- playback
    def playback_tick(self, now_ns: int | None = None) -> list | None:
        """Publish the playback sample due now; at the end, the hold torque of its position.

        Before the first point the sample blends from the last command at receipt to the first
        point, as JTC does. Returns the total torque published, or None.
        """
        play = self.playback
        if play is None:
            self.outputs.playback_stopped()
            return None
        now_ns = self.outputs.now_ns() if now_ns is None else now_ns
        elapsed = (now_ns - play.start_ns) / NS
        k = play.knots
        if elapsed < k.t[0]:
            if play.before is None or elapsed < play.before[0]:
                return None  # not started yet, and no state to blend from
            blend = jtc_sample(
                k.t[:1], k.q[:1], k.qd[:1], k.qdd[:1], None, elapsed, (*play.before, None)
            )
            q, qd, qdd = blend.q[0], blend.qd[0], blend.qdd[0]
        elif elapsed >= k.t[-1]:
            self.playback = None
            self.outputs.playback_stopped()
            stamp = play.start_ns + int(round(float(k.t[-1]) * NS))
            if self._payload_changed:  # the payload changed while it played: the new hold
                self._payload_changed = False
                s = self._settings
                return self._hold_at(
                    k.q[-1].tolist(), stamp, play.frame_id, s.robot, s.drive, send_trajectory=True
                )
            return self._hold_at(k.q[-1].tolist(), stamp, play.frame_id, play.robot, play.drive)
        else:
            q, qd, qdd = sample_quintic(k.t, k.q, k.qd, k.qdd, elapsed)
        stamp = play.start_ns + int(round(elapsed * NS))
        q, qd, qdd = (v.tolist() for v in (q, qd, qdd))
        with np.errstate(over='ignore', invalid='ignore'):
            torques = joint_torque_rows(play.robot, [q], [qd], [qdd], drive=play.drive)
        self.last_command = (stamp, q, qd, qdd)
        self.outputs.publish_states(StateAnswer([stamp], play.frame_id, [q], [qd], torques))
        self.outputs.effort_command(torques.total[0])
        return torques.total[0]

    # ------------------------------------------------------------------------- holds
    def _hold_at(self, q, stamp_ns, frame_id, robot, drive, send_trajectory=False):
        zero = [0.0] * 4
        torques = hold_torques(robot, [q], drive)
        self.last_command = (stamp_ns, list(q), zero, zero)
        self.outputs.publish_states(StateAnswer([stamp_ns], frame_id, [list(q)], [zero], torques))
        self.outputs.effort_command(torques.total[0])
        if send_trajectory:
            settings = self._settings
            hold = self._hold_answer(q, frame_id, torques, settings)
            self.outputs.publish_trajectory(
                self.outputs.build_trajectory(settings.names, hold), hold.stamp_ns
            )
        return torques.total[0]

    def _hold_answer(self, q, frame_id, torques, settings):
        """A one-point trajectory at rest at ``q`` carrying the hold torque, starting on receipt.

        A zero stamp: the controller starts it at its first update after receipt. A stamp of
        its own would end where it starts, and a JTC refuses a trajectory that ends before it
        arrives.
        """
        t = np.zeros(1)
        qa, zero = np.array([q], dtype=float), np.zeros((1, 4))
        pts = JointPoints(t, qa, zero, zero)
        total = np.array(torques.total)
        jt = JointTorques(*(np.array(part) for part in torques))
        effort = total if settings.effort else None
        return TrajectoryAnswer(
            0, frame_id, pts, pts, jt, effort, settings.robot, settings.drive, None, None
        )

    def hold(
        self,
        q: npt.ArrayLike | None = None,
        send_trajectory: bool = False,
        supersede: bool = False,
    ) -> list | None:
        """Publish the hold torque at ``q`` (default: the last commanded position); its total.

        With ``send_trajectory`` the controller also gets it as a one-point trajectory. With
        ``supersede`` the hold takes effect as a message would: the playback stops and a
        trajectory that arrived before it does not start when its computation ends. Nothing
        is published (None returned) when nothing was commanded and ``q`` is None.
        """
        if supersede:
            self.stop_playback()
            self._effective = self._seq
        if q is None:
            if self.last_command is None:
                return None
            q = self.last_command[1]
        s = self._settings
        return self._hold_at(
            list(q), self.outputs.now_ns(), '', s.robot, s.drive, send_trajectory=send_trajectory
        )
