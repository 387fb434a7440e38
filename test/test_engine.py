"""The node's feedforward engine (ros/engine.py), no rclpy: answers, order, payload, playback."""

import numpy as np
import pytest
from pt1300_dynamics.ros.validate import InputError

import pt1300_dynamics as pt
from pt1300_dynamics.core.interpolation import JointPoints, fill_rates, knot_grid, sample_quintic
from pt1300_dynamics.ros import engine

ROBOT = pt.load_robot().with_payload(mass=300.0)
Q = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0]).q


def _engine(period=0.004, max_points=1000):
    return engine.FeedforwardEngine(
        engine.Settings(ROBOT, ROBOT.joint_names, max_points, 'elbow_up', period)
    )


def _row(x):
    return None if x is None else np.asarray(x, float)[None]


def _one(q, qd=None, qdd=None):
    return JointPoints(np.zeros(1), _row(q), _row(qd), _row(qdd))


def _line(n=6, dt=0.1, reach=0.2):
    t = dt * np.arange(n)
    q = Q + np.linspace(0.0, 1.0, n)[:, None] * np.array([reach, 0.1, 0.1, 0.3])
    return JointPoints(t, q, None, None)


def test_setpoint_with_rates_is_the_core_and_stops_the_playback():
    eng = _engine()
    seq, settings = eng.arrive()
    eng.start_playback(seq, engine.trajectory(settings, _line()), 'h', 0)
    seq, settings = eng.arrive()
    qd, qdd = np.array([0.1, 0.2, -0.1, 0.3]), np.array([1.0, -1.0, 2.0, 0.5])
    answer, replaced = eng.setpoint(seq, settings, _one(Q, qd, qdd), t=5.0)
    np.testing.assert_allclose(
        answer.effort.total, pt.inverse_dynamics(ROBOT, Q, qd, qdd).total, rtol=1e-14
    )
    assert replaced is not None and eng.playback is None


def test_setpoints_without_rates_take_them_from_the_stream_and_a_refusal_changes_nothing():
    eng = _engine()
    rate = np.array([0.2, -0.1, 0.05, 0.4])
    for k in range(4):  # a straight line in joint space at 1 kHz
        t = 10.0 + 1e-3 * k
        seq, settings = eng.arrive()
        answer, _ = eng.setpoint(seq, settings, _one(Q + rate * (t - 10.0)), t)
    np.testing.assert_allclose(answer.qd, rate, rtol=1e-6)
    np.testing.assert_allclose(
        answer.effort.total,
        pt.inverse_dynamics(ROBOT, Q + rate * 3e-3, answer.qd, answer.qdd).total,
        rtol=1e-12,
    )
    seq, settings = eng.arrive()
    with pytest.raises(InputError) as err:  # a refused setpoint leaves the stream as it was
        eng.setpoint(seq, settings, _one(Q + rate * 4e-3 + 1e150), t=10.004)
    assert err.value.kind == 'not_finite'
    np.testing.assert_allclose(eng.stream.estimate(10.004, Q + rate * 4e-3)[0], rate, rtol=1e-6)
    seq, settings = eng.arrive()  # ... and a running playback too
    eng.start_playback(seq, engine.trajectory(settings, _line()), 'h', 0)
    seq, settings = eng.arrive()
    with pytest.raises(InputError):
        eng.setpoint(seq, settings, _one(Q, np.full(4, 1e200), np.full(4, 1e200)), t=10.005)
    assert eng.playback is not None


def test_latest_wins_in_arrival_order():
    eng = _engine()
    seq_traj, settings = eng.arrive()
    answer = engine.trajectory(settings, _line())
    seq_set, s2 = eng.arrive()
    eng.setpoint(seq_set, s2, _one(Q, np.zeros(4), np.zeros(4)), 0.0)
    assert eng.start_playback(seq_traj, answer, 'older', 0) == (False, None)
    assert eng.playback is None
    seq_new, s3 = eng.arrive()
    started, replaced = eng.start_playback(seq_new, engine.trajectory(s3, _line()), 'new', 0)
    assert started and replaced is None and eng.playback.header == 'new'
    seq_refused, _ = eng.arrive()  # a refused message takes no effect
    seq_last, s5 = eng.arrive()
    assert eng.start_playback(seq_last, engine.trajectory(s5, _line()), 'last', 0)[0]


def test_payload_is_the_one_in_force_at_arrival_and_playback_keeps_its_own():
    eng = _engine(period=0.0)
    seq, settings = eng.arrive()
    eng.set_payload(mass=50.0)
    answer = engine.trajectory(settings, _line())
    t, q, qd, qdd = answer.knots
    np.testing.assert_allclose(
        answer.effort.total, pt.inverse_dynamics(ROBOT, q, qd, qdd).total, rtol=1e-12
    )
    eng.start_playback(seq, answer, 'h', 0)
    eng.set_payload(mass=900.0)
    sample = eng.sample(int(0.25e9))
    want = pt.inverse_dynamics(ROBOT, *sample_quintic(t, q, qd, qdd, 0.25))
    np.testing.assert_allclose(sample.effort.total, want.total, rtol=1e-12)
    assert eng.robot.payload_mass == 900.0
    com, inertia = [0.1, 0.0, -0.2], [[5.0, 0.0, 0.0], [0.0, 6.0, 0.0], [0.0, 0.0, 7.0]]
    eng.set_payload(120.0, com, inertia)
    _, settings = eng.arrive()
    np.testing.assert_array_equal(settings.robot.payload.com, com)


def test_trajectory_is_resampled_keeping_its_points_with_kane_at_every_point():
    eng = _engine(period=0.004)
    _, settings = eng.arrive()
    line = _line(n=4, dt=0.1)
    answer = engine.trajectory(settings, line)
    assert answer.resampled
    np.testing.assert_array_equal(answer.points.t, knot_grid(line.t, 0.004))
    qd, qdd = fill_rates(*line)
    np.testing.assert_allclose(answer.points.q[::25], line.q, atol=1e-12)
    np.testing.assert_allclose(answer.points.qd[::25], qd, atol=1e-9)
    p = answer.points
    np.testing.assert_allclose(
        answer.effort.total, pt.inverse_dynamics(ROBOT, p.q, p.qd, p.qdd).total, rtol=1e-12
    )
    eng.configure(resample_period=0.0)
    _, settings = eng.arrive()
    plain = engine.trajectory(settings, line)
    assert not plain.resampled and plain.points is plain.knots


def test_trajectory_refusals_name_their_kind():
    eng = _engine(period=1e-4, max_points=1000)  # 0.5 s at 0.1 ms: 5001 points
    _, settings = eng.arrive()
    with pytest.raises(InputError) as err:
        engine.trajectory(settings, _line())
    assert err.value.kind == 'too_many_points' and 'max_points' in str(err.value)
    huge = _line()._replace(qd=np.full((6, 4), 1e200), qdd=np.full((6, 4), 1e200))
    with pytest.raises(InputError) as err:
        engine.trajectory(settings._replace(resample_period=0.0), huge)
    assert err.value.kind == 'not_finite'


def test_playback_starts_at_its_time_ends_with_its_last_point_once():
    eng = _engine(period=0.0)
    seq, settings = eng.arrive()
    line = _line()
    answer = engine.trajectory(settings, line)
    start = 1_000_000_000
    eng.start_playback(seq, answer, 'h', start)
    assert eng.sample(start - 1) is None and eng.playback is not None  # not started yet
    mid = eng.sample(start + 120_000_000)
    assert mid.stamp_ns == start + 120_000_000 and mid.finished is None
    np.testing.assert_allclose(mid.q, sample_quintic(*answer.knots, 0.12)[0], atol=1e-15)
    last = eng.sample(start + 10_000_000_000)
    assert last.stamp_ns == start + 500_000_000 and last.finished is not None
    np.testing.assert_allclose(last.q, line.q[-1], atol=1e-12)
    assert eng.playback is None and eng.sample(start + 20_000_000_000) is None
