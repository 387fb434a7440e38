"""The node's input path, ROS-free: every message checked, answered by the engine, handed out.

:class:`Dispatcher` is what the node's callbacks call. It knows the input rules (which check
a message gets, setpoint now or trajectory on the worker, arrival order, what is counted) and
nothing of rclpy: the node gives it an :class:`Outputs` (publishing, the playback timer, the
log, the clock), so the whole path runs in tests with plain objects.

**Backlog.** Serialized ``joint_trajectory`` messages come in *passes* (:meth:`Dispatcher.raw`):
the message the executor delivered plus whatever else waited in the subscription's queue. The
setpoints among them that are laid out like an accepted one
(:class:`~pt1300_dynamics.ros.validate.SetpointReader`) are checked and answered in one
computation (:meth:`~pt1300_dynamics.ros.engine.FeedforwardEngine.setpoints`), the others one
by one, all in arrival order. The setpoints stay Python numbers from the bytes read to the
bytes published (rows of floats: :func:`pt1300_dynamics.inverse_dynamics_rows`), because a pass
usually holds one: it costs ~0.17 ms in process here (~0.32 ms through numpy), each further
setpoint ~50 us without subscribers, up to ~200 us with a reliable reader on each output
(docs/NODE.md, "Backlog"). So a backlog drains at several times the one-by-one rate, and the
time to recover from a burst no longer depends on how much faster than the stream the node is
(docs/RELIABILITY.md). Every setpoint is still answered, with its own stamp.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.core.interpolation import JointPoints
from pt1300_dynamics.ros import cdr, engine, runtime, validate
from pt1300_dynamics.ros.validate import InputError
from pt1300_dynamics.ros.worker import Failed

__all__ = ['Outputs', 'Dispatcher']


class Outputs(Protocol):
    """What the dispatcher needs from its node."""

    def publish_states(self, sec, nanosec, frame_id, q, qd, effort):
        """State, effort split and pose of m answers, in order.

        m stamps; ``q``, ``qd`` and the effort's fields m rows of 4 floats (or (m, 4) arrays).
        """

    def publish_trajectory(self, names, inp, answer):
        """The feedforward trajectory of a multi-point answer (any thread)."""

    def playback_started(self):
        """A playback began: sample it (the node's timer)."""

    def refused(self, line):
        """A refusal's log line (already rate-limited)."""

    def failed(self, text):
        """A computation failed unexpectedly (a bug): log ``text``."""

    def now_ns(self):
        """The node's clock (ns): stamp 0 means now."""


class Dispatcher:
    """Checks every input message and answers it through the engine (see the module doc).

    Parameters
    ----------
    engine : FeedforwardEngine
    accounting : pt1300_dynamics.ros.diagnostics.Accounting
    outputs : Outputs
    worker : TrajectoryWorker, optional
        Multi-point messages are computed there (``compute`` = :meth:`compute_trajectory`);
        without one, in the caller's thread. Set after construction (the worker needs
        :meth:`compute_trajectory`).
    """

    def __init__(self, engine, accounting, outputs, worker=None):
        self.engine = engine
        self.accounting = accounting
        self.outputs = outputs
        self.worker = worker
        self.reader = validate.SetpointReader()
        self.pass_max = 0  # most messages answered in one pass since the last reset

    def warm_up(self):
        """Run the per-message core calls once, so the first message is not the slow one."""
        np.median(np.ones(3))
        settings = self.engine.settings
        lim = settings.robot.limits
        q = 0.5 * (lim.position_lower + lim.position_upper)
        validate.checked_torque_rows(settings.robot, [q.tolist()], [[0.0] * 4], [[0.0] * 4])
        engine.trajectory(
            settings, JointPoints(np.array([0.0, 0.01]), np.stack([q, q]), None, None)
        )
        pt.forward_kinematics(settings.robot, q)
        pt.check_joint_limits(settings.robot, q)

    # ------------------------------------------------------------------------------ messages
    def message(self, check, msg, count):
        """Answer ``msg`` with the settings in force at arrival: a setpoint now, else the worker.

        ``check(msg, settings) -> Input`` (ros/validate.py); ``count`` its point count. True if
        answered now.
        """
        start = time.perf_counter()
        self.accounting.message_in()
        seq, settings = self.engine.arrive()
        if count >= 2 and self.worker is not None:
            for _ in self.worker.submit(seq, count, (check, msg, settings)):
                self.reject(
                    'superseded',
                    'a newer trajectory arrived while this one waited '
                    'for the worker (at most max_points points wait)',
                )
            return False
        try:
            inp = check(msg, settings)
            if len(inp.points.t) == 1:
                self._setpoint(seq, settings, inp)
            else:
                self.started(seq, self.compute_trajectory((check, msg, settings), inp))
        except InputError as exc:
            self.reject(exc.kind, str(exc))
            return False
        self.accounting.computed(time.perf_counter() - start)
        return True

    def _setpoint(self, seq, settings, inp):
        h = inp.header
        t = (self.outputs.now_ns() * 1e-9 if h.is_zero() else h.sec + h.nanosec * 1e-9) + float(
            inp.points.t[0]
        )
        answer, replaced = self.engine.setpoints(seq, settings, inp.points, [t])
        self.ended(replaced)
        self.outputs.publish_states(
            [h.sec], [h.nanosec], h.frame_id, answer.q, answer.qd, answer.effort
        )

    def raw(self, messages):
        """One pass: serialized JointTrajectory messages (bytes), answered in arrival order."""
        start = time.perf_counter()
        self.pass_max = max(self.pass_max, len(messages))
        batches = self.reader.read(messages, self.engine.settings)
        if len(batches) == 1 and len(batches[0].rows) == len(messages):  # a stream's pass
            self._setpoints(batches[0], None, messages, start)
            return
        owner = [-1] * len(messages)
        for k, batch in enumerate(batches):
            for r in batch.rows:
                owner[r] = k
        i = 0
        while i < len(messages):  # runs of consecutive messages of one batch, or of none
            k = owner[i]
            j = i + 1
            while j < len(messages) and owner[j] == k:
                j += 1
            if k < 0:
                for data in messages[i:j]:
                    self._one_raw(data)
            else:
                rows = batches[k].rows
                self._setpoints(
                    batches[k], [n for n, r in enumerate(rows) if i <= r < j], messages, start
                )
            i = j

    def _one_raw(self, data):
        try:  # parsed here up to its point count (a setpoint whole); longer ones on the worker
            small = cdr.parse_joint_trajectory(data, max_points=1)
        except cdr.TooManyPointsError as exc:
            count = exc.count if exc.count <= self.engine.settings.max_points else 1
            self.message(validate.joint_trajectory_bytes, data, count)
            return
        except cdr.CdrError as exc:
            self.accounting.message_in()
            self.reject('malformed', str(exc))
            return
        if (
            self.message(
                lambda d, s: validate.joint_trajectory_bytes(d, s, small), data, len(small)
            )
            and len(small) == 1
        ):
            self.reader.learn(small)

    def _setpoints(self, batch, pick, messages, start):
        """Checked setpoints (validate.Setpoints: rows of floats), those at ``pick`` (all: None).

        Answered in one go, as rows all the way to the bytes published (no arrays: one or a few
        setpoints per pass are the usual case, docs/NODE.md "Backlog").
        """
        rows, sec, nsec, points = batch.rows, batch.sec, batch.nanosec, batch.points
        if pick is not None and len(pick) < len(rows):
            rows, sec, nsec = ([v[n] for n in pick] for v in (rows, sec, nsec))
            points = JointPoints(*(None if v is None else [v[n] for n in pick] for v in points))
        now = None
        t = []
        for s, n, tfs in zip(sec, nsec, points.t):
            if s == 0 and n == 0:  # the reader passed no negative stamp
                if now is None:
                    now = self.outputs.now_ns() * 1e-9
                t.append(now + tfs)
            else:
                t.append(s + n * 1e-9 + tfs)
        seq, settings = self.engine.arrive(len(rows))
        try:
            answer, replaced = self.engine.setpoints(seq, settings, points, t)
        except InputError:  # a torque not finite: one by one, each with its own verdict
            for r in rows:
                self._one_raw(messages[r])
            return
        self.accounting.message_in(len(rows))
        self.ended(replaced)
        self.outputs.publish_states(sec, nsec, batch.frame_id, answer.q, answer.qd, answer.effort)
        self.accounting.computed(time.perf_counter() - start, len(rows))

    def reject(self, kind, reason):
        line = self.accounting.refused(kind, reason)
        if line is not None:
            self.outputs.refused(line)

    # ------------------------------------------------------------------------------ trajectories
    def compute_trajectory(self, job, inp=None):
        """Check (unless ``inp`` is given), compute and publish one multi-point message.

        Any thread (the worker's): reads only the job's settings.
        """
        check, msg, settings = job
        start = time.perf_counter()
        inp = check(msg, settings) if inp is None else inp
        answer = engine.trajectory(settings, inp.points)
        self.outputs.publish_trajectory(settings.names, inp, answer)
        return inp.header, answer, time.perf_counter() - start

    def collect(self, results):
        """The worker's results (executor thread): counted, the latest one's playback started."""
        large = False
        for result in results:
            if isinstance(result, Failed):
                self.outputs.failed(
                    f'trajectory computation failed (a bug: please report it); '
                    f'nothing published:\n{result.traceback}'
                )
                self.reject('internal', result.traceback.strip().splitlines()[-1])
            elif result.error is not None:
                self.reject(result.error.kind, str(result.error))
            else:
                self.started(result.seq, result.value, trim=False)
                self.accounting.computed(result.value[2])
                large = large or len(result.value[1].knots.t) >= runtime.TRIM_POINTS
        if large:  # its temporaries (and its arrays, unless it plays back) are free now
            del results, result
            self.trim_soon()

    def started(self, seq, computed, trim=True):
        """A published answer: counted, and played back unless a newer message took effect."""
        header, answer, _ = computed
        self.accounting.messages_out(1)
        start_ns = (
            self.outputs.now_ns()
            if header.is_zero()
            else header.sec * 1_000_000_000 + header.nanosec
        )
        started, replaced = self.engine.start_playback(seq, answer, header, start_ns)
        if started:
            self.outputs.playback_started()
        self.ended(replaced)
        if trim and len(answer.knots.t) >= runtime.TRIM_POINTS:
            del computed, answer
            self.trim_soon()

    def ended(self, playback):
        """A playback replaced or finished: after a long one, give the freed heap back."""
        if playback is not None and len(playback.knots.t) >= runtime.TRIM_POINTS:
            del playback
            self.trim_soon()

    def trim_soon(self):
        """``malloc_trim`` on the worker thread (the executor's time is the stream's), or here."""
        if self.worker is not None:
            self.worker.call_soon(runtime.trim_heap)
        else:
            runtime.trim_heap()

    def playback(self, now_ns):
        """The playback sample due at ``now_ns``, published; None if nothing was due."""
        sample = self.engine.sample(now_ns)
        if sample is None:
            return None
        sec, nanosec = divmod(sample.stamp_ns, 1_000_000_000)
        self.outputs.publish_states(
            [sec],
            [nanosec],
            sample.header.frame_id,
            sample.q[None],
            sample.qd[None],
            _one_row(sample.effort),
        )
        if sample.finished is not None:
            self.ended(sample.finished)
        return sample


def _one_row(effort):
    """An ``Effort`` of (4,) arrays as one of (1, 4) (what ``publish_states`` takes)."""
    return type(effort)(*(e[None] for e in effort))
