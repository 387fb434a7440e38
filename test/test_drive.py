"""The torque each joint must deliver (core.drive): rigid body plus drive train, three ways."""

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques, joint_torque_rows, joint_torques

ROBOT = pt.load_robot()


def states(n, seed):
    rng = np.random.default_rng(seed)
    lim = ROBOT.limits
    q = rng.uniform(lim.position_lower, lim.position_upper, (n, 4))
    return q, rng.uniform(-1.5, 1.5, (n, 4)), rng.uniform(-8.0, 8.0, (n, 4))


def test_joint_torques_are_the_drive_trains_total_split_by_cause():
    q, qd, qdd = states(200, 1)
    jt = joint_torques(ROBOT, q, qd, qdd, payload_mass=300.0)
    dt = drive_torques(ROBOT, q, qd, qdd, payload_mass=300.0)
    scale = np.max(np.abs(dt.total))
    np.testing.assert_allclose(jt.total, dt.total, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(jt.inertial + jt.rotor_inertia, dt.inertial, atol=1e-12 * scale)
    np.testing.assert_allclose(jt.friction, dt.friction, atol=1e-12 * scale)
    np.testing.assert_array_equal(jt.gravity, dt.gravity)
    parts = jt.inertial + jt.coriolis + jt.gravity + jt.rotor_inertia + jt.friction
    np.testing.assert_allclose(jt.total, parts, atol=1e-12 * scale)
    # by hand for one joint: N^2 J_m qdd and b qd + F_c tanh(qd / band)
    d = ROBOT.drive
    j, k = 2, 7
    assert jt.rotor_inertia[k, j] == pytest.approx(
        d.gear_ratio[j] ** 2 * d.rotor_inertia[j] * qdd[k, j], rel=1e-15
    )
    assert jt.friction[k, j] == pytest.approx(
        d.viscous[j] * qd[k, j] + d.coulomb[j] * np.tanh(qd[k, j] / d.friction_band), rel=1e-14
    )


def test_without_the_drive_the_joint_torque_is_the_rigid_body():
    q, qd, qdd = states(20, 2)
    jt = joint_torques(ROBOT, q, qd, qdd, drive=False)
    np.testing.assert_array_equal(jt.total, pt.inverse_dynamics(ROBOT, q, qd, qdd).total)
    np.testing.assert_array_equal(jt.rotor_inertia, 0.0)
    np.testing.assert_array_equal(jt.friction, 0.0)


@pytest.mark.parametrize('m', [1, 3, 9])
@pytest.mark.parametrize('drive', [True, False])
def test_rows_equal_the_arrays(m, drive):
    q, qd, qdd = states(m, 3 + m)
    rows = joint_torque_rows(ROBOT, q.tolist(), qd.tolist(), qdd.tolist(), 120.0, drive=drive)
    arrays = joint_torques(ROBOT, q, qd, qdd, 120.0, drive=drive)
    for got, want in zip(rows, arrays):
        assert isinstance(got, list) and len(got) == m
        np.testing.assert_allclose(np.array(got), want, rtol=0, atol=1e-12 * np.abs(want).max())
