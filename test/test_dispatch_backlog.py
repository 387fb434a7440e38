"""Dispatcher.raw (ros/dispatch.py): a pass of messages is answered as one message per pass.

No ROS: the outputs are a plain object that records what the node would publish, with a fixed
clock. Two dispatchers get the same messages, one as passes of many, one a message per pass;
both must publish the same answers in the same order (each setpoint once, with its own stamp
and frame_id; positions and rates bit for bit, torques to the core's rounding), refuse the same
messages with the same log lines and counts, and leave the same playback. That the passes were
computed in batches is checked too (a publish of more than one row), else the test would not
test them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pt1300_dynamics.ros.dispatch import Dispatcher
from setpoint_fixtures import (
    LIM,
    NAMES,
    Q_HOME,
    ROBOT,
    assert_effort_close,
    elbow_violation,
    near_home,
    setpoint_bytes,
    settings,
    trajectory_bytes,
)

import pt1300_dynamics as pt
from pt1300_dynamics.control.accounting import Accounting
from pt1300_dynamics.control.worker import TrajectoryWorker
from pt1300_dynamics.ros import cdr, engine

NOW_NS = 1_700_000_000_123_456_789
PERMUTED = ('joint_4', 'joint_2', 'joint_1', 'joint_3')


class Outputs:
    """Records every call the dispatcher makes, the answers one row per entry."""

    def __init__(self):
        self.states = []  # (sec, nanosec, frame_id, q, qd, Effort of (4,)) per row
        self.publishes = []  # rows per publish_states call
        self.trajectories = []  # (header, points) of each feedforward trajectory
        self.started = 0
        self.lines = []
        self.failures = []

    def publish_states(self, sec, nanosec, frame_id, q, qd, effort):
        m = len(sec)
        assert len(nanosec) == m and np.shape(q) == np.shape(qd) == (m, 4)
        assert all(np.shape(e) == (m, 4) for e in effort)
        self.publishes.append(m)
        for i in range(m):
            self.states.append(
                (
                    int(sec[i]),
                    int(nanosec[i]),
                    frame_id,
                    np.array(q[i]),
                    np.array(qd[i]),
                    pt.Effort(*(np.array(e[i]) for e in effort)),
                )
            )

    def publish_trajectory(self, names, inp, answer):
        self.trajectories.append((inp.header, answer.points))

    def playback_started(self):
        self.started += 1

    def refused(self, line):
        self.lines.append(line)

    def failed(self, text):
        self.failures.append(text)

    def now_ns(self):
        return NOW_NS


def _dispatcher(worker=False):
    eng = engine.FeedforwardEngine(settings())
    # every refusal logged (no rate limit), so the lines say which message was refused how
    d = Dispatcher(eng, Accounting(log_period=0.0, clock=lambda: 0.0), Outputs())
    if worker:
        d.worker = TrajectoryWorker(d.compute_trajectory, lambda: None, max_waiting=100)
    return d


def _settle(d):
    if d.worker is not None:
        assert d.worker.wait_idle(30.0)
        d.collect(d.worker.results())


def _feed(d, passes):
    for messages in passes:
        d.raw(list(messages))
        _settle(d)


def _one_by_one(passes):
    """The reference: a message per pass, each through the whole check (nothing learned)."""
    d = _dispatcher()
    d.reader.learn = lambda parsed: None
    _feed(d, [[m] for p in passes for m in p])
    return d


def _assert_same(a, b):
    """Both dispatchers published, refused and counted the same, in the same order."""
    oa, ob = a.outputs, b.outputs
    assert [s[:3] for s in oa.states] == [s[:3] for s in ob.states]
    for i, (x, y) in enumerate(zip(oa.states, ob.states)):
        np.testing.assert_array_equal(x[3], y[3], err_msg=f'q of answer {i}')
        np.testing.assert_array_equal(x[4], y[4], err_msg=f'qd of answer {i}')
        assert_effort_close(x[5], y[5], f'answer {i}')
    assert oa.lines == ob.lines
    assert len(oa.trajectories) == len(ob.trajectories) and oa.started == ob.started
    assert oa.failures == ob.failures == []
    aa, ab = a.accounting, b.accounting
    assert (aa.received, aa.published, aa.rejected, aa.rejected_by_kind, aa.last_rejection) == (
        ab.received,
        ab.published,
        ab.rejected,
        ab.rejected_by_kind,
        ab.last_rejection,
    )
    pa, pb = a.engine.playback, b.engine.playback
    assert (pa is None) == (pb is None)
    if pa is not None:
        assert pa.header == pb.header and pa.start_ns == pb.start_ns
    (ta, qa), (tb, qb) = a.engine.stream.state(), b.engine.stream.state()
    assert ta == tb and all(np.array_equal(x, y) for x, y in zip(qa, qb))


def _check_answers(d, sent):
    """Every (stamp, frame_id) of ``sent`` answered exactly once, in order; the core's numbers."""
    got = [s[:3] for s in d.outputs.states]
    assert got == [s[:3] for s in sent]
    for row, state in zip(sent, d.outputs.states):
        q, qd, qdd = row[3:]
        np.testing.assert_array_equal(state[3], q)
        if qd is not None:
            np.testing.assert_array_equal(state[4], qd)
        if qd is not None and qdd is not None:
            assert_effort_close(state[5], pt.inverse_dynamics(ROBOT, q, qd, qdd))


class Stream:
    """Setpoints of several layouts, each message with a stamp of its own (or zero)."""

    # as many as the reader keeps (SetpointReader.KEEP): more would be read one by one
    LAYOUTS = {
        'plain': {},
        'rated': {'rates': 'both'},
        'velocities': {'names': PERMUTED, 'rates': 'qd'},
        'frame': {'frame_id': 'tool0'},
    }

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.t = 10_000.0
        self.sent = []  # (sec, nanosec, frame_id, q, qd, qdd) of each valid setpoint

    def message(self, layout='plain', zero_stamp=False, q=None, qd=None, qdd=None, sec=None, **kw):
        spec = self.LAYOUTS[layout]
        self.t += 1e-3
        stamp = (0, 0) if zero_stamp else divmod(int(round(self.t * 1e9)), 10**9)
        sec, nanosec = (stamp[0] if sec is None else sec), stamp[1]
        q = near_home(self.rng, 1, 0.02)[0] if q is None else np.asarray(q, float)
        if spec.get('rates'):
            qd = self.rng.normal(0.0, 0.5, 4) if qd is None else qd
        if spec.get('rates') == 'both':
            qdd = self.rng.normal(0.0, 2.0, 4) if qdd is None else qdd
        frame_id = spec.get('frame_id', 'base')
        data = setpoint_bytes(
            q,
            qd,
            qdd,
            names=spec.get('names', NAMES),
            frame_id=frame_id,
            sec=sec,
            nanosec=nanosec,
            **kw,
        )
        return data, (sec, nanosec, frame_id, q, qd, qdd)

    def good(self, layout='plain', **kw):
        data, row = self.message(layout, **kw)
        self.sent.append(row)
        return data


def _primed(stream):
    """One message of every layout, so that the passes after it know them all."""
    return [stream.good(layout) for layout in Stream.LAYOUTS]


@pytest.mark.parametrize('seed', range(4))
def test_a_pass_answers_every_setpoint_once_in_order_as_one_by_one(seed):
    stream = Stream(seed)
    rng = stream.rng
    first = _primed(stream)
    names = list(Stream.LAYOUTS)
    passes = [first]
    for size in (1, 2, 7, 40, 3, 120):  # layouts mixed at random, a few zero stamps
        passes.append(
            [
                stream.good(names[int(k)], zero_stamp=bool(rng.random() < 0.05))
                for k in rng.integers(0, len(names), size)
            ]
        )
    runs = [stream.good('plain') for _ in range(30)] + [stream.good('rated') for _ in range(30)]
    passes.append(runs)
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    _check_answers(by_pass, stream.sent)
    _assert_same(by_pass, _one_by_one(passes))
    assert max(by_pass.outputs.publishes) >= 30  # the runs were computed together
    assert by_pass.pass_max == 120
    assert by_pass.accounting.received == len(stream.sent)


def _bad_messages(stream):
    """Each refused for one reason (the one-by-one path words it); kind per message."""
    q = Q_HOME
    beyond = q.copy()
    beyond[0] = LIM.position_upper[0] + 0.1
    empty = np.empty((1, 0))
    return [
        (stream.message(sec=-1)[0], 'time'),
        (stream.message(tfs=(-1, 0))[0], 'time'),
        (stream.message(q=[q[0], math.nan, q[2], q[3]])[0], 'not_finite'),
        (stream.message('rated', qd=[math.inf, 0, 0, 0])[0], 'not_finite'),
        (stream.message(q=beyond)[0], 'limits'),
        (stream.message(q=elbow_violation())[0], 'limits'),
        (stream.message('rated', qd=np.full(4, 1e200))[0], 'not_finite'),  # torque overflows
        (setpoint_bytes(q, names=('joint_1', 'joint_2', 'joint_3', 'elbow')), 'joint_names'),
        (setpoint_bytes(q, names=('joint_1', 'joint_1', 'joint_3', 'joint_4')), 'joint_names'),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [0], [0], q[None, :3], empty, empty, empty
            ),
            'array_length',
        ),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [0], [0], q[None], np.zeros((1, 3)), empty, empty
            ),
            'array_length',
        ),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [], [], np.empty((0, 4)), *(np.empty((0, 0)),) * 3
            ),
            'empty',
        ),
        (trajectory_bytes(n=41), 'too_many_points'),
        (setpoint_bytes(q)[:30], 'malformed'),
        (setpoint_bytes(q)[:-1], 'malformed'),
    ]


@pytest.mark.parametrize('seed', range(3))
def test_refusals_in_a_pass_are_counted_and_worded_as_one_by_one(seed):
    stream = Stream(seed)
    rng = stream.rng
    passes = [_primed(stream)]
    messages, kinds = [], []
    for _ in range(3):
        for data, kind in _bad_messages(stream):
            messages.append(data)
            kinds.append(kind)
    order = rng.permutation(len(messages))
    mixed = []
    for i in order:  # good setpoints of every layout between the bad ones
        for _ in range(int(rng.integers(0, 4))):
            mixed.append(stream.good(list(Stream.LAYOUTS)[int(rng.integers(0, 4))]))
        mixed.append(messages[i])
    passes.append(mixed)
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    one = _one_by_one(passes)
    _assert_same(by_pass, one)
    _check_answers(by_pass, stream.sent)
    refused = by_pass.accounting.rejected_by_kind
    assert refused == {k: kinds.count(k) for k in set(kinds)}
    assert len(by_pass.outputs.lines) == len(kinds)
    assert [line.split(')')[0] for line in by_pass.outputs.lines] == [
        f'rejected message ({kinds[i]}' for i in order
    ]
    assert max(by_pass.outputs.publishes) > 1


@pytest.mark.parametrize('row', ['first', 'middle', 'last'])
def test_a_non_finite_torque_refuses_only_its_row(row):
    stream = Stream(5)
    passes = [_primed(stream)]
    batch = [stream.good('rated') for _ in range(9)]
    bad, _ = stream.message('rated', qd=np.full(4, 1e200), qdd=np.zeros(4))
    at = {'first': 0, 'middle': 4, 'last': 9}[row]
    passes.append(batch[:at] + [bad] + batch[at:])
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    _assert_same(by_pass, _one_by_one(passes))
    _check_answers(by_pass, stream.sent)
    assert by_pass.accounting.rejected_by_kind == {'not_finite': 1}
    assert 'torque is not finite' in by_pass.accounting.last_rejection


@pytest.mark.parametrize('row', ['first', 'middle', 'last'])
def test_a_non_finite_torque_in_a_pass_of_estimated_rates_keeps_the_stream(row):
    """Velocities given, accelerations from the stream: the refused row leaves no trace in it."""
    stream = Stream(6)
    passes = [_primed(stream)]
    batch = [stream.good('velocities') for _ in range(7)]
    bad, _ = stream.message('velocities', qd=np.full(4, 1e200))
    at = {'first': 0, 'middle': 3, 'last': 7}[row]
    passes.append(batch[:at] + [bad] + batch[at:])
    by_pass = _dispatcher()
    with np.errstate(over='raise', invalid='raise'):  # silenced where the torque is refused
        _feed(by_pass, passes)
    _assert_same(by_pass, _one_by_one(passes))
    _check_answers(by_pass, stream.sent)
    assert by_pass.accounting.rejected_by_kind == {'not_finite': 1}


def test_a_message_not_marked_little_endian_cdr_is_refused_in_a_pass():
    """The same bytes but the encapsulation header: one by one it is malformed, so in a pass."""
    stream = Stream(12)
    passes = [_primed(stream)]
    good, _ = stream.message('plain')
    flagged = [b'\x00\x00' + good[2:], b'\x00\x03' + good[2:], b'\x01\x01' + good[2:]]
    passes.append([stream.good('plain'), *flagged, stream.good('plain')])
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    one = _one_by_one(passes)
    assert one.accounting.rejected_by_kind == {'malformed': 3}
    _assert_same(by_pass, one)
    _check_answers(by_pass, stream.sent)


def _trajectory_passes(stream, where):
    primed = _primed(stream)
    traj = trajectory_bytes(sec=2, nanosec=5)
    before = [stream.good() for _ in range(5)]
    after = [stream.good('rated') for _ in range(5)] if where == 'middle' else []
    return [primed, before + [traj] + after]


@pytest.mark.parametrize('where', ['middle', 'last'])
def test_a_trajectory_in_a_pass_plays_only_if_nothing_after_it_took_effect(where):
    """Without a worker it starts in arrival order and the setpoints after it stop it."""
    stream = Stream(7)
    passes = _trajectory_passes(stream, where)
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    _assert_same(by_pass, _one_by_one(passes))
    _check_answers(by_pass, stream.sent)
    assert len(by_pass.outputs.trajectories) == 1
    playback = by_pass.engine.playback
    if where == 'last':
        assert playback is not None and (playback.header.sec, playback.header.nanosec) == (2, 5)
        assert by_pass.outputs.started == 1
    else:
        assert playback is None


@pytest.mark.parametrize('where', ['middle', 'last'])
def test_with_a_worker_a_trajectory_in_a_pass_starts_only_if_it_is_the_latest(where):
    stream = Stream(8)
    passes = _trajectory_passes(stream, where)
    by_pass = _dispatcher(worker=True)
    try:
        _feed(by_pass, passes)
    finally:
        by_pass.worker.close()
    _check_answers(by_pass, stream.sent)
    assert len(by_pass.outputs.trajectories) == 1
    if where == 'last':
        assert by_pass.outputs.started == 1 and by_pass.engine.playback is not None
    else:  # computed, published, but a setpoint after it took effect first
        assert by_pass.outputs.started == 0 and by_pass.engine.playback is None


def test_pass_max_is_the_largest_pass():
    stream = Stream(9)
    d = _dispatcher()
    assert d.pass_max == 0
    for size, want in ((3, 3), (1, 3), (17, 17), (5, 17)):
        d.raw([stream.good() for _ in range(size)])
        assert d.pass_max == want
    d.pass_max = 0  # what the node's diagnostics do each period
    d.raw([stream.good(), b'garbage'])
    assert d.pass_max == 2


def test_zero_stamps_are_answered_at_the_clock_and_kept_zero():
    stream = Stream(10)
    passes = [_primed(stream), [stream.good(zero_stamp=True) for _ in range(3)]]
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    _assert_same(by_pass, _one_by_one(passes))
    assert [s[:2] for s in by_pass.outputs.states[-3:]] == [(0, 0)] * 3
    t, _ = by_pass.engine.stream.state()
    assert t[-1] == NOW_NS * 1e-9  # the stream's time: now + time_from_start


@pytest.mark.parametrize('tail', ['trajectory', 'nothing'])
@pytest.mark.parametrize('where', ['first', 'middle'])
def test_a_newer_layout_whose_rows_all_fail_does_not_hide_the_older_ones(where, tail):
    """Two layouts learned; every row of the newest in a pass is refused (a negative stamp).

    The rows of the older layout must still be answered, each once, and a trajectory after
    them computed as a trajectory (not taken for one of them); nothing may raise (in the node
    an exception here would end the process).
    """
    stream = Stream(11)
    passes = [[stream.good('plain'), stream.good('frame')]]  # 'frame' learned last: newest
    older = [stream.good('plain') for _ in range(4)]
    bad, _ = stream.message('frame', sec=-1)
    at = {'first': 0, 'middle': 2}[where]
    passes.append(
        older[:at]
        + [bad]
        + older[at:]
        + ([trajectory_bytes(sec=3)] if tail == 'trajectory' else [])
    )
    by_pass = _dispatcher()
    _feed(by_pass, passes)
    _check_answers(by_pass, stream.sent)
    _assert_same(by_pass, _one_by_one(passes))
    assert len(by_pass.outputs.trajectories) == (tail == 'trajectory')
    assert by_pass.accounting.rejected_by_kind == {'time': 1}
