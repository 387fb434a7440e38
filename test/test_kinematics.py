"""Kinematics: eq (4) FK, eq (5) IK round trips, limits, Jacobian and its derivative."""

import numpy as np
import pytest

import pt1300_dynamics as pt

ROBOT = pt.load_robot()
G = ROBOT.geometry


def random_joints(rng, n, robot=ROBOT):
    """Joint positions inside every limit, the elbow constraint included."""
    lim = robot.limits
    out = []
    while len(out) < n:
        q = rng.uniform(lim.position_lower, lim.position_upper)
        q[0] = rng.uniform(-3.0, 3.0)
        q[3] = rng.uniform(-3.0, 3.0)
        if lim.elbow_lower + 1e-3 < q[2] - q[1] < lim.elbow_upper - 1e-3:
            out.append(q)
    return np.array(out)


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_fk_matches_eq4_written_out():
    q = np.array([0.3, 1.1, -0.4, 0.7])
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    # eq (4) in D-H angles: theta2 = q2, theta3 = q3 - q2
    th2, th3 = q[1], q[2] - q[1]
    reach = G.l3 + G.l2 * np.cos(th2 + th3) + G.l1 * np.cos(th2) + G.l0
    expect = [
        c1 * reach,
        s1 * reach,
        -G.d3 - G.d4 + G.l2 * np.sin(th2 + th3) + G.l1 * np.sin(th2) + G.d0,
        q[0] + q[3],
    ]
    np.testing.assert_allclose(pt.forward_kinematics(ROBOT, q), expect, rtol=0, atol=1e-15)


def test_fk_broadcasts_and_rejects_bad_shapes():
    q = np.zeros((2, 3, 4))
    assert pt.forward_kinematics(ROBOT, q).shape == (2, 3, 4)
    with pytest.raises(ValueError, match=r'shape \(\.\.\., 4\), got \(3,\)'):
        pt.forward_kinematics(ROBOT, [0.0, 0.0, 0.0])


def test_fk_of_one_pose_is_the_batch_fk_bit_for_bit():
    """One pose goes a Python-float path (the node's setpoints): the same numbers as in a
    batch, whatever its shape; non-finite joints give NaN as numpy does, not an error."""
    rng = np.random.default_rng(7)
    q = rng.uniform(-4.0, 4.0, (500, 4))
    q[0] = [0.0, np.pi / 2, -np.pi / 2, np.pi]
    batch = pt.forward_kinematics(ROBOT, q)
    np.testing.assert_array_equal(np.array([pt.forward_kinematics(ROBOT, x) for x in q]), batch)
    assert pt.forward_kinematics(ROBOT, q[:1].reshape(1, 1, 4)).shape == (1, 1, 4)
    with np.errstate(invalid='ignore'):
        for bad in (np.inf, -np.inf, np.nan):
            x = pt.forward_kinematics(ROBOT, [bad, 1.0, 0.0, 0.0])
            assert x.shape == (4,) and np.isnan(x[0]) and np.isnan(x[1])


def test_ik_round_trip_elbow_up_recovers_joints():
    q = random_joints(np.random.default_rng(1), 500)
    pose = pt.forward_kinematics(ROBOT, q)
    res = pt.inverse_kinematics(ROBOT, pose)
    assert np.all(res.success), res.reason[~res.success][:3]
    np.testing.assert_allclose(pt.forward_kinematics(ROBOT, res.q), pose, atol=1e-9)
    # inside the limits the elbow-up branch is the one the robot is assembled in: q itself
    np.testing.assert_allclose(res.q[:, :3], q[:, :3], atol=1e-9)
    np.testing.assert_allclose(wrap(res.q[:, 3] - q[:, 3]), 0.0, atol=1e-9)
    assert np.all(res.q[:, 2] - res.q[:, 1] < 0.0)


def test_ik_round_trip_both_branches_without_limits():
    rng = np.random.default_rng(2)
    q = np.column_stack(
        [
            rng.uniform(-3, 3, 400),
            rng.uniform(-1, 2.5, 400),
            rng.uniform(-2, 1, 400),
            rng.uniform(-3, 3, 400),
        ]
    )
    q = q[np.abs(np.sin(q[:, 2] - q[:, 1])) > 0.05]
    pose = pt.forward_kinematics(ROBOT, q)
    pose = pose[np.hypot(pose[:, 0], pose[:, 1]) > 0.05]
    for branch, sign in (('elbow_up', -1.0), ('elbow_down', 1.0)):
        res = pt.inverse_kinematics(ROBOT, pose, branch=branch, check_limits=False)
        assert np.all(res.success), res.reason[~res.success][:3]
        fk = pt.forward_kinematics(ROBOT, res.q)
        np.testing.assert_allclose(fk[:, :3], pose[:, :3], atol=1e-9)
        np.testing.assert_allclose(wrap(fk[:, 3] - pose[:, 3]), 0.0, atol=1e-12)
        assert np.all(sign * np.sin(res.q[:, 2] - res.q[:, 1]) > 0.0)


def test_ik_g_is_the_shoulder_circle_constant():
    # eq (5) solves c cos q2 + d sin q2 = -g with g = l2^2 - l1^2 - a^2 - b^2 (derived in the doc)
    q = random_joints(np.random.default_rng(3), 50)
    pose = pt.forward_kinematics(ROBOT, q)
    a = np.hypot(pose[:, 0], pose[:, 1]) - G.l0 - G.l3
    b = pose[:, 2] - G.d0 + G.d3 + G.d4
    g = G.l2**2 - G.l1**2 - a**2 - b**2
    h = G.l1**2 - G.l2**2 - a**2 - b**2
    c, d, e, f = 2 * a * G.l1, 2 * b * G.l1, 2 * a * G.l2, 2 * b * G.l2
    np.testing.assert_allclose(c * np.cos(q[:, 1]) + d * np.sin(q[:, 1]), -g, atol=1e-12)
    np.testing.assert_allclose(e * np.cos(q[:, 2]) + f * np.sin(q[:, 2]), -h, atol=1e-12)


def test_ik_single_pose_returns_plain_bool_and_str():
    res = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0])
    assert res.success is True and res.reason == ''
    assert res.q.shape == (4,)


def test_ik_out_of_reach_fails_with_reason_and_no_nan_is_passed_as_success():
    res = pt.inverse_kinematics(ROBOT, [[4.0, 0.0, 0.8, 0.0], [1.8, 0.0, 0.8, 0.0]])
    assert list(res.success) == [False, True]
    assert 'out of reach' in res.reason[0]
    assert np.all(np.isnan(res.q[0])) and np.all(np.isfinite(res.q[1]))


def test_ik_out_of_limits_fails_with_the_joint_named():
    # reachable, but only with the main arm below 30 deg
    q = np.array([0.0, np.radians(10.0), np.radians(-60.0), 0.0])
    pose = pt.forward_kinematics(ROBOT, q)
    res = pt.inverse_kinematics(ROBOT, pose)
    assert not res.success and 'joint_2' in res.reason and 'outside' in res.reason
    assert pt.inverse_kinematics(ROBOT, pose, check_limits=False).success


def test_ik_elbow_limit_is_checked():
    q = np.array([0.0, np.radians(60.0), np.radians(55.0 - 0.0), 0.0])  # q3 > 45 deg and elbow
    ok, why = pt.check_joint_limits(ROBOT, q)
    assert not ok and 'joint_3' in why
    q = np.array([0.0, np.radians(40.0), np.radians(35.0), 0.0])  # elbow -5 deg > -10 deg
    ok, why = pt.check_joint_limits(ROBOT, q)
    assert not ok and 'elbow' in why


def test_ik_nan_pose_and_waist_axis_fail_with_reason():
    res = pt.inverse_kinematics(ROBOT, [[np.nan, 0, 1, 0], [0.0, 0.0, 1.0, 0.0]])
    assert not np.any(res.success)
    assert 'NaN' in res.reason[0] and 'waist axis' in res.reason[1]


def test_ik_huge_and_infinite_targets_fail_quietly_with_the_right_reason():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter('error')  # bad input is reported, not warned about
        res = pt.inverse_kinematics(ROBOT, [[1e200, 0, 1, 0], [np.inf, 0, 0, 0], [0, -1e155, 0, 0]])
    assert not np.any(res.success)
    assert 'out of reach' in res.reason[0] and 'NaN or inf' in res.reason[1]
    assert 'out of reach' in res.reason[2]


def test_ik_unknown_branch_raises():
    with pytest.raises(ValueError, match='branch'):
        pt.inverse_kinematics(ROBOT, [1.8, 0, 0.8, 0], branch='sideways')


def test_jacobian_matches_finite_differences():
    q = random_joints(np.random.default_rng(4), 20)
    h = 1e-6
    J = pt.jacobian(ROBOT, q)
    for j in range(4):
        dq = np.zeros(4)
        dq[j] = h
        fd = (pt.forward_kinematics(ROBOT, q + dq) - pt.forward_kinematics(ROBOT, q - dq)) / (2 * h)
        np.testing.assert_allclose(J[..., j], fd, atol=1e-8)


def test_jacobian_dot_matches_finite_differences():
    rng = np.random.default_rng(5)
    q = random_joints(rng, 20)
    qd = rng.normal(size=q.shape)
    h = 1e-6
    fd = (pt.jacobian(ROBOT, q + h * qd) - pt.jacobian(ROBOT, q - h * qd)) / (2 * h)
    np.testing.assert_allclose(pt.jacobian_dot(ROBOT, q, qd), fd, atol=1e-7)


def test_velocity_and_acceleration_maps_invert_the_forward_maps():
    rng = np.random.default_rng(6)
    q = random_joints(rng, 50)
    qd, qdd = rng.normal(size=q.shape), rng.normal(size=q.shape)
    J = pt.jacobian(ROBOT, q)
    xd = np.einsum('nij,nj->ni', J, qd)
    xdd = np.einsum('nij,nj->ni', J, qdd) + np.einsum(
        'nij,nj->ni', pt.jacobian_dot(ROBOT, q, qd), qd
    )
    qd2, sing = pt.joint_velocity(ROBOT, q, xd)
    assert not np.any(sing)
    np.testing.assert_allclose(qd2, qd, atol=1e-9)
    qdd2, sing = pt.joint_acceleration(ROBOT, q, qd, xdd)
    assert not np.any(sing)
    np.testing.assert_allclose(qdd2, qdd, atol=1e-8)


def test_singularities_are_reported():
    stretched = np.array([0.0, 0.5, 0.5, 0.0])  # elbow straight: sin(q3 - q2) = 0
    folded = np.array([0.0, 1.0, 1.0 - np.pi, 0.0])
    qd, sing = pt.joint_velocity(ROBOT, np.stack([stretched, folded]), np.ones((2, 4)))
    assert np.all(sing) and np.all(np.isnan(qd))
    # on the waist axis: rho = 0 (choose q3 so that the TCP radius vanishes)
    q2 = 1.2
    q3 = -np.arccos(-(G.l0 + G.l3 + G.l1 * np.cos(q2)) / G.l2)
    _, sing = pt.joint_velocity(ROBOT, [0.0, q2, q3, 0.0], np.ones(4))
    assert sing


def test_tool0_orientation_round_trips_and_a_z_up_frame_is_tilted_by_pi():
    yaw = np.random.default_rng(5).uniform(-np.pi, np.pi, 200)
    quat = pt.tool0_quaternion(yaw)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, rtol=1e-15)
    got, tilt = pt.tool0_yaw(quat)
    np.testing.assert_allclose(got, yaw, atol=1e-14)
    np.testing.assert_allclose(tilt, 0.0, atol=1e-7)
    got_neg, _ = pt.tool0_yaw(-3.0 * quat)  # the same rotation, any norm
    np.testing.assert_allclose(got_neg, yaw, atol=1e-14)
    half = 0.5 * yaw  # the z-up tool frame Rz(yaw): its z axis points the other way
    z_up = np.stack([0 * yaw, 0 * yaw, np.sin(half), np.cos(half)], axis=-1)
    np.testing.assert_allclose(pt.tool0_yaw(z_up)[1], np.pi, atol=1e-7)
    # tilt = the angle between the frame's z axis and straight down, for any rotation
    rng = np.random.default_rng(6)
    for u in rng.normal(size=(50, 4)):
        x, y, z, w = u / np.linalg.norm(u)
        z_axis = [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]
        want = np.arccos(np.clip(-z_axis[2], -1.0, 1.0))
        np.testing.assert_allclose(pt.tool0_yaw(u)[1], want, atol=1e-7)
