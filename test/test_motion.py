"""Modified trapezoidal law and straight-line moves."""

import math

import numpy as np
import pytest

import pt1300_dynamics as pt

ROBOT = pt.load_robot()


def test_mt_constants():
    assert pt.CA == pytest.approx(8 * math.pi / (math.pi + 2))
    assert pt.CA == pytest.approx(4.888, abs=5e-4)
    tau = np.linspace(0, 1, 200001)
    law = pt.modified_trapezoid(tau)
    assert np.max(law.a) == pytest.approx(pt.CA, rel=1e-12)
    assert np.min(law.a) == pytest.approx(-pt.CA, rel=1e-12)
    assert np.max(law.v) == pytest.approx(pt.CV, rel=1e-12)
    assert np.argmax(law.v) == 100000  # at tau = 1/2


def test_mt_boundary_values():
    law = pt.modified_trapezoid(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(law.s, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(law.v[[0, 2]], 0.0, atol=1e-15)
    np.testing.assert_allclose(law.a, 0.0, atol=1e-12)


def test_mt_segments_b_c_d():
    # quarter-sine ramps on [0, 1/8], constant on [1/8, 3/8], ramp down to 0 at 1/2
    law = pt.modified_trapezoid(np.array([1 / 16, 1 / 8, 0.25, 3 / 8, 7 / 16]))
    np.testing.assert_allclose(
        law.a, pt.CA * np.array([np.sin(np.pi / 4), 1, 1, 1, np.cos(np.pi / 4)]), rtol=1e-12
    )


def test_mt_continuity_and_derivatives():
    tau = np.linspace(0, 1, 80001)
    law = pt.modified_trapezoid(tau)
    d = tau[1] - tau[0]
    # every curve is the derivative of the one before (central differences)
    for f, df in ((law.s, law.v), (law.v, law.a), (law.a, law.j)):
        np.testing.assert_allclose(
            np.gradient(f, d)[1:-1], df[1:-1], atol=2e-3 * np.max(np.abs(df))
        )
    # continuity at the breakpoints: no jumps in s, v, a
    for k in (0.125, 0.375, 0.5, 0.625, 0.875):
        left, right = pt.modified_trapezoid(k - 1e-12), pt.modified_trapezoid(k + 1e-12)
        for x, y in zip(left[:3], right[:3]):
            assert abs(x - y) < 1e-9


def test_mt_clips_outside_unit_interval():
    law = pt.modified_trapezoid([-0.5, 1.5])
    np.testing.assert_allclose(law.s, [0.0, 1.0])


def test_linear_move_samples_and_line():
    traj = pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, dt=0.003)
    assert traj.t[0] == 0.0 and traj.t[-1] == 1.0
    assert np.max(np.diff(traj.t)) <= 0.003 + 1e-12
    fk = pt.forward_kinematics(ROBOT, traj.q)
    np.testing.assert_allclose(fk, traj.pose, atol=1e-9)
    np.testing.assert_allclose(fk[:, 0], 1.8, atol=1e-9)
    np.testing.assert_allclose(fk[[0, -1], 2], [0.8, 1.5], atol=1e-9)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0.0, atol=1e-12)


def test_linear_move_rates_are_analytic_derivatives():
    traj = pt.plan_linear_move(ROBOT, [1.6, 0.4, 0.9, 0.2], [1.2, -1.0, 1.4, -0.5], 1.5, dt=1e-4)
    dt = traj.t[1] - traj.t[0]
    np.testing.assert_allclose(np.gradient(traj.q, dt, axis=0)[1:-1], traj.qd[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(traj.qd, dt, axis=0)[2:-2], traj.qdd[2:-2], atol=2e-3)


def test_linear_move_unreachable_raises_with_sample():
    with pytest.raises(pt.PlanningError, match='sample .* out of reach'):
        pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [4.5, 0, 0.8], 1.0, check_limits=False)
    with pytest.raises(pt.PlanningError, match='joint_2 .* outside'):
        pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [4.5, 0, 0.8], 1.0)


def test_linear_move_too_fast_raises_speed_limit():
    with pytest.raises(pt.PlanningError, match='speed .* over the limit'):
        pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [1.8, 0, 1.5], 0.1)


def test_linear_move_keeps_the_wrist_continuous_and_within_limits():
    # yaw from 0 to 3 turns: every sample's IK is fine alone (yaw is an angle), but a continuous
    # wrist would have to turn past +-2 pi
    with pytest.raises(pt.PlanningError, match='joint_4 .* continuous'):
        pt.plan_linear_move(ROBOT, [1.8, 0, 0.8, 0.0], [1.8, 0, 0.9, 6 * np.pi], 5.0)
    traj = pt.plan_linear_move(ROBOT, [1.8, 0, 0.8, 0.0], [1.8, 0, 0.9, 1.5 * np.pi], 3.0)
    assert np.max(np.abs(np.diff(traj.q[:, 3]))) < 0.01
    np.testing.assert_allclose(traj.q[-1, 3], 1.5 * np.pi, atol=1e-9)


def test_linear_move_bad_arguments():
    with pytest.raises(ValueError, match='duration'):
        pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [1.8, 0, 1.5], 0.0)
    with pytest.raises(ValueError, match=r'shape \(3,\) or \(4,\), got \(2,\)'):
        pt.plan_linear_move(ROBOT, [1.8, 0], [1.8, 0, 1.5], 1.0)
