"""FeedforwardEngine.setpoints (ros/engine.py): m rows at once = m setpoint calls in a row.

No ROS. Two fresh engines get the same stream, one as batches, one row by row; the answers
(positions, rates, every torque part), the stream's state after it, which playback each
replaced, and which older message may still start its playback afterwards are the same. A batch
with any non-finite torque is refused whole and leaves the engine as it was: the next setpoint
is answered as by an engine that never saw the batch.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pt1300_dynamics.ros.validate import InputError
from setpoint_fixtures import Q_HOME, ROBOT, assert_effort_close, near_home, settings

import pt1300_dynamics as pt
from pt1300_dynamics.core.interpolation import JointPoints
from pt1300_dynamics.ros import engine

SETTINGS = settings()


def _engine():
    return engine.FeedforwardEngine(SETTINGS)


def _points(q, qd=None, qdd=None, tfs=None):
    m = len(q)
    return JointPoints(np.zeros(m) if tfs is None else np.asarray(tfs, float), q, qd, qdd)


def _rows(points, sl):
    return JointPoints(*(None if v is None else v[sl] for v in points))


def _stream_times(rng, m, start=100.0):
    """1 kHz with jitter, a gap longer than max_gap, a time going back, a repeated time."""
    dt = 1e-3 * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, m))
    t = start + np.cumsum(dt)
    if m > 12:
        t[6:] += 0.5  # a gap: the estimate restarts
        t[10:] -= 0.3  # back in time: restarts again
        t[12] = t[11]  # the same time twice: restarts
    return t


def _by_rows(eng, points, t):
    """Each row through ``setpoint`` (its own arrive): answers stacked, replaced playbacks."""
    out, replaced = [], []
    for i in range(len(t)):
        seq, s = eng.arrive()
        answer, rep = eng.setpoint(seq, s, _rows(points, slice(i, i + 1)), t[i])
        out.append(answer)
        replaced.append(rep)
    return _joined(out, np.stack), replaced


def _by_batches(eng, points, t, cuts):
    """The rows in batches split at ``cuts`` (one arrive per batch, as the dispatcher does)."""
    out, replaced = [], []
    for lo, hi in zip([0, *cuts], [*cuts, len(t)]):
        seq, s = eng.arrive(hi - lo)
        answer, rep = eng.setpoints(seq, s, _rows(points, slice(lo, hi)), t[lo:hi])
        out.append(answer)
        replaced.append(rep)
    return _joined(out, np.concatenate), replaced


def _joined(answers, join):
    """One Setpoint of (m, 4) arrays from many (``join``: stack rows, or concatenate batches)."""

    def field(get):
        return join([get(a) for a in answers])

    return engine.Setpoint(
        field(lambda a: a.q),
        field(lambda a: a.qd),
        field(lambda a: a.qdd),
        pt.Effort(*(field(lambda a, f=f: getattr(a.effort, f)) for f in pt.Effort._fields)),
    )


def _assert_same_answers(a, b):
    """Positions and rates bit for bit; torques to the core's rounding (other batch sizes)."""
    for name in ('q', 'qd', 'qdd'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert_effort_close(a.effort, b.effort)


def _assert_same_stream(a, b):
    (ta, qa), (tb, qb) = a.stream.state(), b.stream.state()
    assert ta == tb and len(qa) == len(qb)
    for x, y in zip(qa, qb):
        np.testing.assert_array_equal(x, y)


RATES = ['positions', 'velocities', 'accelerations', 'both']


def _stream(rng, m, rates):
    q = near_home(rng, m, spread=0.02)
    qd = rng.normal(0.0, 0.5, (m, 4)) if rates in ('velocities', 'both') else None
    qdd = rng.normal(0.0, 2.0, (m, 4)) if rates in ('accelerations', 'both') else None
    return _points(q, qd, qdd), _stream_times(rng, m)


@pytest.mark.parametrize('rates', RATES)
@pytest.mark.parametrize(
    'cuts',
    [[], [1], [5, 6, 13], list(range(1, 20))],
    ids=['one_batch', 'first_alone', 'mixed', 'all_alone'],
)
def test_batches_answer_as_row_by_row(rates, cuts):
    rng = np.random.default_rng([len(cuts), len(rates)])
    points, t = _stream(rng, 20, rates)
    rows, batches = _engine(), _engine()
    want, _ = _by_rows(rows, points, t)
    got, _ = _by_batches(batches, points, t, cuts)
    _assert_same_answers(got, want)
    _assert_same_stream(batches, rows)
    if rates != 'both':  # the estimate is used and is not zero
        assert np.abs(got.qd if points.qd is None else got.qdd).max() > 0.0
    one = _engine()  # one batch: the core's numbers for these rows, bit for bit
    seq, s = one.arrive(len(t))
    answer, _ = one.setpoints(seq, s, points, t)
    want = pt.inverse_dynamics(ROBOT, answer.q, answer.qd, answer.qdd)
    for f in pt.Effort._fields:
        np.testing.assert_array_equal(getattr(answer.effort, f), getattr(want, f), err_msg=f)
    # the next positions-only setpoint continues the same stream in both
    nxt = _points(Q_HOME[None]), t[-1:] + 1e-3
    _assert_same_answers(_by_batches(batches, *nxt, [])[0], _by_rows(rows, *nxt)[0])


def test_a_batch_takes_effect_as_its_rows_do():
    """Playback: the batch stops it once; an older trajectory cannot start, a newer one can."""
    rng = np.random.default_rng(1)
    points, t = _stream(rng, 8, 'both')
    line = _points(Q_HOME + np.linspace(0.0, 0.2, 5)[:, None], tfs=0.1 * np.arange(5))
    results = []
    for run in (_by_rows, lambda e, p, tt: _by_batches(e, p, tt, [3])):
        eng = _engine()
        seq0, s0 = eng.arrive()
        playing = engine.trajectory(s0, line)
        assert eng.start_playback(seq0, playing, 'playing', 0)[0]
        seq_older, s_older = eng.arrive()  # arrives before the setpoints, computed after
        older = engine.trajectory(s_older, line)
        _, replaced = run(eng, points, t)
        assert [r is not None for r in replaced][:1] == [True]
        assert all(r is None for r in replaced[1:])
        assert replaced[0].header == 'playing' and eng.playback is None
        assert eng.start_playback(seq_older, older, 'older', 0) == (False, None)
        seq_newer, s_newer = eng.arrive()
        started, rep = eng.start_playback(seq_newer, engine.trajectory(s_newer, line), 'new', 0)
        assert started and rep is None and eng.playback.header == 'new'
        results.append(eng)
    _assert_same_stream(*results)


def test_a_trajectory_that_arrived_inside_a_batch_span_cannot_start():
    """arrive(m) numbers the batch's last row: any message before it is older."""
    eng = _engine()
    line = _points(Q_HOME + np.linspace(0.0, 0.2, 5)[:, None], tfs=0.1 * np.arange(5))
    seq_traj, s = eng.arrive()
    answer = engine.trajectory(s, line)
    seq, s = eng.arrive(4)
    assert seq == seq_traj + 4
    points, t = _stream(np.random.default_rng(2), 4, 'positions')
    eng.setpoints(seq, s, points, t)
    assert eng.start_playback(seq_traj, answer, 'h', 0) == (False, None)
    assert eng.start_playback(seq, answer, 'h', 0) == (False, None)  # not newer either
    assert eng.start_playback(eng.arrive()[0], answer, 'h', 0)[0]


def _overflowing(rng, rates, row):
    """3 setpoints of history, then 10 whose row ``row`` has a non-finite torque.

    Rates given: huge ones in that row. Positions only (or accelerations only): the row comes
    1e-300 s after the one before it, so the stream's estimated velocity overflows the torque.
    Returns ``(history points, history times, batch points, batch times)``.
    """
    points, _ = _stream(rng, 13, rates)
    q, qd, qdd = (None if v is None else v.copy() for v in points[1:])
    t = 1e-3 * (np.arange(13) - (3 + row - 1))  # the row before the bad one at t = 0
    if qd is not None:
        qd[3 + row] = 1e200
    elif qdd is not None and rates == 'both':
        qdd[3 + row] = 1e308
    else:
        t[3 + row] = 1e-300
    points = JointPoints(points.t, q, qd, qdd)
    return _rows(points, slice(0, 3)), t[:3], _rows(points, slice(3, 13)), t[3:]


@pytest.mark.parametrize('rates', RATES)
@pytest.mark.parametrize('row', [0, 4, 9])
def test_a_non_finite_torque_refuses_the_batch_and_changes_nothing(rates, row):
    rng = np.random.default_rng([row, len(rates)])
    history, t_history, batch, t = _overflowing(rng, rates, row)
    line = _points(Q_HOME + np.linspace(0.0, 0.2, 5)[:, None], tfs=0.1 * np.arange(5))
    fresh, eng = _engine(), _engine()
    for e in (fresh, eng):  # the same history: a trajectory playing, then a few setpoints
        seq, s = e.arrive()
        assert e.start_playback(seq, engine.trajectory(s, line), 'playing', 0)[0]
        _by_batches(e, history, t_history, [])
        seq, s = e.arrive()
        assert e.start_playback(seq, engine.trajectory(s, line), 'playing', 0)[0]
        _by_batches(e, _rows(history, slice(2, 3)), t_history[2:], [])
    older_seq, s = eng.arrive()  # a trajectory that arrived before the batch
    older = engine.trajectory(s, line)
    seq, s = eng.arrive(10)
    with pytest.raises(InputError) as err:
        eng.setpoints(seq, s, batch, t)
    assert err.value.kind == 'not_finite'
    _assert_same_stream(eng, fresh)
    assert eng.playback is None and fresh.playback is None
    # nothing took effect: the older trajectory may still start
    probe = copy.deepcopy(eng)
    started, replaced = probe.start_playback(older_seq, older, 'older', 0)
    assert started and replaced is None
    # the next setpoint (positions only) is answered as by an engine that never saw the batch
    nxt = _points(near_home(rng, 1, 0.01)), t[:1] + 1e-4
    _assert_same_answers(_by_batches(eng, *nxt, [])[0], _by_batches(fresh, *nxt, [])[0])
    _assert_same_stream(eng, fresh)
    # ... and a refused batch leaves a playback playing
    seq, s = eng.arrive()
    assert eng.start_playback(seq, older, 'older', 0)[0]
    seq, s = eng.arrive(3)
    huge = _points(np.repeat(Q_HOME[None], 3, axis=0), np.full((3, 4), 1e200), np.zeros((3, 4)))
    with pytest.raises(InputError):
        eng.setpoints(seq, s, huge, t[:3])
    assert eng.playback.header == 'older'


def test_setpoint_is_setpoints_with_one_row():
    rng = np.random.default_rng(4)
    for rates in RATES:
        points, t = _stream(rng, 5, rates)
        one, many = _engine(), _engine()
        for i in range(5):
            row = _rows(points, slice(i, i + 1))
            seq, s = one.arrive()
            a, _ = one.setpoint(seq, s, row, t[i])
            seq, s = many.arrive()
            b, _ = many.setpoints(seq, s, row, t[i : i + 1])
            assert np.shape(a.q) == np.shape(a.qd) == np.shape(a.effort.total) == (4,)
            assert np.shape(b.q) == np.shape(b.effort.total) == (1, 4)
            assert all(type(v) is float for v in b.effort.total[0] + list(b.q[0]))  # rows
            np.testing.assert_array_equal(a.qd, b.qd[0])
            for f in pt.Effort._fields:  # the same one-row computation: bit for bit
                np.testing.assert_array_equal(getattr(a.effort, f), getattr(b.effort, f)[0])
