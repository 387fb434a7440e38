"""SetpointReader (ros/validate.py): what it returns is what the one-by-one checks accept.

No ROS. Messages are built with cdr.build_joint_trajectory. For every row the reader returns,
``joint_trajectory_bytes`` (the one-by-one path, which words the refusals) accepts the message
with the same values, bit for bit, in the node's joint order; every row that fails a check, or
is laid out like no learned message, is left out, and the others of the same list are still
returned, whatever the mix of layouts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pt1300_dynamics.ros.validate import InputError
from setpoint_fixtures import (
    LIM,
    Q_HOME,
    elbow_violation,
    near_home,
    setpoint_bytes,
    settings,
    trajectory_bytes,
)

from pt1300_dynamics.ros import cdr, validate

SETTINGS = settings()
PERMUTED = ('joint_3', 'joint_1', 'joint_4', 'joint_2')
ZERO = np.zeros(4)


def _reader(*messages):
    reader = validate.SetpointReader()
    for data in messages:
        validate.joint_trajectory_bytes(data, SETTINGS)  # learned only once accepted
        reader.learn(cdr.parse_joint_trajectory(data))
    return reader


def _returned(batches):
    """Row -> (stamp, frame_id, t, q, qd, qdd) of every row the reader returned."""
    out = {}
    for b in batches:
        p = b.points
        for j, r in enumerate(b.rows):
            assert r not in out, f'row {r} returned twice'
            out[r] = (
                int(b.sec[j]),
                int(b.nanosec[j]),
                b.frame_id,
                float(p.t[j]),
                p.q[j],
                None if p.qd is None else p.qd[j],
                None if p.qdd is None else p.qdd[j],
            )
    return out


def _one_by_one(data):
    """The one-by-one verdict: (kind, None) or (None, the same tuple as :func:`_returned`)."""
    try:
        inp = validate.joint_trajectory_bytes(data, SETTINGS)
    except InputError as exc:
        return exc.kind, None
    p, h = inp.points, inp.header
    if len(p.t) != 1:
        return None, 'a trajectory'
    return None, (
        h.sec,
        h.nanosec,
        h.frame_id,
        float(p.t[0]),
        p.q[0],
        None if p.qd is None else p.qd[0],
        None if p.qdd is None else p.qdd[0],
    )


def _assert_same(got, want, what):
    assert got[:4] == want[:4], what
    for a, b in zip(got[4:], want[4:]):
        assert (a is None) == (b is None), what
        if a is not None:  # bit for bit (rows of Python floats are doubles)
            assert np.asarray(a, dtype=float).tobytes() == b.tobytes(), what


def _check(reader, messages, refused=(), unread=()):
    """Every row returned equals its one-by-one answer; exactly the others are left out."""
    got = _returned(reader.read(messages, SETTINGS))
    for i, data in enumerate(messages):
        kind, want = _one_by_one(data)
        if i in refused:
            assert kind == refused[i] and i not in got, (i, kind)
        elif i in unread:
            assert i not in got, i
        else:
            assert kind is None and i in got, (i, kind)
            _assert_same(got[i], want, i)
    return got


def _faults():
    """One message per check, each failing only that check (index -> the kind refused)."""
    q = Q_HOME
    nan, inf = math.nan, math.inf
    out_of_range = q.copy()
    out_of_range[0] = LIM.position_upper[0] + 1e-9
    below = q.copy()
    below[3] = LIM.position_lower[3] - 1e-9
    return [
        (setpoint_bytes(q, sec=-1), 'time'),
        (setpoint_bytes(q, sec=-(2**31), nanosec=5), 'time'),
        (setpoint_bytes(q, tfs=(-1, 999_999_999)), 'time'),
        (setpoint_bytes(q, tfs=(-(2**31), 0)), 'time'),
        (setpoint_bytes([q[0], nan, q[2], q[3]]), 'not_finite'),
        (setpoint_bytes([q[0], q[1], -inf, q[3]]), 'not_finite'),
        (setpoint_bytes(q, [0.0, 0.0, 0.0, inf], np.zeros(4)), 'not_finite'),
        (setpoint_bytes(q, np.zeros(4), [nan, 0.0, 0.0, 0.0]), 'not_finite'),
        (setpoint_bytes(out_of_range), 'limits'),
        (setpoint_bytes(below), 'limits'),
        (setpoint_bytes(elbow_violation()), 'limits'),
    ]


def test_rows_failing_any_check_are_left_out_and_the_others_returned():
    rng = np.random.default_rng(7)
    faults = _faults()
    layouts = [{}, {'qd': True}, {'qd': True, 'qdd': True}]
    for lay in layouts:

        def msg(q, qd=ZERO, qdd=ZERO, lay=lay, **kw):
            return setpoint_bytes(
                q, qd if lay.get('qd') else None, qdd if lay.get('qdd') else None, **kw
            )

        reader = _reader(msg(Q_HOME, sec=3))
        messages, refused = [], {}
        for q in near_home(rng, 12):
            messages.append(
                msg(
                    q,
                    sec=int(rng.integers(0, 2**31)),
                    nanosec=int(rng.integers(0, 2**32)),
                    tfs=(int(rng.integers(0, 3)), int(rng.integers(0, 2**32))),
                )
            )
        # the faults, each rewritten in this layout where it has the fields
        for data, kind in faults:
            p = cdr.parse_joint_trajectory(data)
            q, qd, qdd = (p.field(k)[0] if p.widths[k] else np.zeros(4) for k in range(3))
            if (p.widths[1] and not lay.get('qd')) or (p.widths[2] and not lay.get('qdd')):
                continue
            at = int(rng.integers(0, len(messages) + 1))
            messages.insert(
                at,
                msg(
                    q,
                    qd,
                    qdd,
                    sec=p.stamp_sec,
                    nanosec=p.stamp_nanosec,
                    tfs=(int(p.tfs_sec[0]), int(p.tfs_nanosec[0])),
                ),
            )
            refused = {i + (i >= at): k for i, k in refused.items()}
            refused[at] = kind
        got = _check(reader, messages, refused)
        assert len(got) == 12, lay


def test_limit_values_themselves_are_inside():
    """The limits are inclusive in both paths: a row exactly at a limit is returned."""
    reader = _reader(setpoint_bytes(Q_HOME))
    at_upper = Q_HOME.copy()
    at_upper[[0, 3]] = LIM.position_upper[[0, 3]]
    at_lower = Q_HOME.copy()
    at_lower[[0, 3]] = LIM.position_lower[[0, 3]]
    _check(reader, [setpoint_bytes(at_upper), setpoint_bytes(at_lower)])


def test_permuted_names_are_returned_in_the_node_order():
    rng = np.random.default_rng(11)
    q, qd, qdd = near_home(rng, 1)[0], rng.normal(size=4), rng.normal(size=4)
    learned = setpoint_bytes(Q_HOME, qd, qdd, names=PERMUTED)
    reader = _reader(learned)
    messages = [setpoint_bytes(q, qd, qdd, names=PERMUTED, sec=9, nanosec=8, tfs=(0, 7))]
    got = _check(reader, messages)
    _, _, _, _, q_got, qd_got, qdd_got = got[0]
    np.testing.assert_array_equal(q_got, q)  # node order, as given to setpoint_bytes
    np.testing.assert_array_equal(qd_got, qd)
    np.testing.assert_array_equal(qdd_got, qdd)
    raw = cdr.parse_joint_trajectory(messages[0]).field(0)[0]
    assert not np.array_equal(raw, q)  # the message itself holds them in its own order


def test_unknown_layouts_are_left_to_the_one_by_one_path():
    reader = _reader(setpoint_bytes(Q_HOME, frame_id='base'))
    q = Q_HOME + 0.01
    messages = [
        setpoint_bytes(q, frame_id='base'),
        setpoint_bytes(q, frame_id='basf'),  # another frame_id, the same length
        setpoint_bytes(q, names=PERMUTED),  # another name order
        setpoint_bytes(q, np.zeros(4)),  # another count (velocities)
        setpoint_bytes(q, effort=np.ones(4)),  # effort given
        setpoint_bytes(q) + bytes(8),  # longer
        trajectory_bytes(),  # several points
        setpoint_bytes(q, frame_id='base'),
    ]
    _check(reader, messages, unread={1, 2, 3, 4, 5, 6})
    assert validate.SetpointReader().read(messages, SETTINGS) == []  # nothing learned


def test_every_learned_layout_is_read_in_one_list():
    rng = np.random.default_rng(5)
    kinds = [
        dict(frame_id='a'),
        dict(frame_id='bb', names=PERMUTED),
        dict(frame_id='ccc', qd=True),
        dict(frame_id='dddd', qd=True, qdd=True),
    ]

    def msg(kind, q, **kw):
        rates = {k: rng.normal(size=4) for k in ('qd', 'qdd') if kind.get(k)}
        opts = {k: v for k, v in kind.items() if k in ('frame_id', 'names')}
        return setpoint_bytes(q, rates.get('qd'), rates.get('qdd'), **opts, **kw)

    reader = _reader(*(msg(k, Q_HOME) for k in kinds))
    order = rng.integers(0, len(kinds), 40)
    messages = [msg(kinds[k], q, sec=i) for i, (k, q) in enumerate(zip(order, near_home(rng, 40)))]
    got = _check(reader, messages)
    assert {got[i][2] for i in got} == {'a', 'bb', 'ccc', 'dddd'}


@pytest.mark.parametrize('fault', ['time', 'limits', 'not_finite'])
@pytest.mark.parametrize('where', ['first', 'middle', 'last'])
def test_an_older_layout_is_read_when_every_row_of_a_newer_one_fails(fault, where):
    """Two learned layouts; every row of the newer one fails a check: the older one's rows.

    The reader tries its newest layout first; the rows of the next one must still be found
    and returned under their own indices.
    """
    old, new = dict(frame_id='old'), dict(frame_id='new')
    reader = _reader(setpoint_bytes(Q_HOME, **old), setpoint_bytes(Q_HOME, **new))
    bad = {
        'time': dict(sec=-1),
        'limits': dict(q=elbow_violation()),
        'not_finite': dict(q=[math.nan] * 4),
    }[fault]
    q_bad = bad.pop('q', Q_HOME)
    rng = np.random.default_rng(3)
    good = [setpoint_bytes(q, **old, sec=10 + i) for i, q in enumerate(near_home(rng, 4))]
    failing = setpoint_bytes(q_bad, **new, **bad)
    at = {'first': 0, 'middle': 2, 'last': 4}[where]
    messages = good[:at] + [failing] + good[at:] + [trajectory_bytes()]
    _check(reader, messages, refused={at: fault}, unread={len(messages) - 1})
