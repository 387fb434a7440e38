"""Kane inverse dynamics checked by identities: energy, Lagrange, virtual work, statics by hand."""

import math

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core import compiled as cmp
from pt1300_dynamics.core.compiled import BLOCK, POINTWISE

FULL = pt.load_robot(model='full')
PAPER = pt.load_robot(model='paper')
ROBOTS = [pytest.param(FULL, id='full'), pytest.param(PAPER, id='paper')]
GRAV = FULL.gravity


def states(seed, n=200):
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.5, 2.4, n),
            rng.uniform(-1.5, 0.8, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    return q, rng.normal(scale=1.5, size=(n, 4)), rng.normal(scale=4.0, size=(n, 4))


def rel_close(a, b, rtol=1e-6):
    """Per state: max |a - b| <= rtol * max |b| (joint torques share one scale per state)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.max(np.abs(b), axis=-1, keepdims=True), 1.0)
    err = np.max(np.abs(a - b) / scale)
    assert err <= rtol, f'max relative difference {err:.3g} > {rtol:g}'


def total_energy(robot, q, qd):
    e = pt.energy(robot, q, qd)
    return e.kinetic + e.potential


@pytest.mark.parametrize('robot', ROBOTS)
def test_components_sum_to_total(robot):
    eff = pt.inverse_dynamics(robot, *states(10))
    np.testing.assert_array_equal(eff.total, eff.inertial + eff.coriolis + eff.gravity)


@pytest.mark.parametrize('robot', ROBOTS)
@pytest.mark.parametrize('method', ['compiled', 'lumped'])
def test_fast_paths_equal_body_by_body_eq6(robot, method):
    q, qd, qdd = states(11)
    for mass in (None, 0.0, 123.0):
        a = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=mass, method=method)
        b = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=mass, method='bodies')
        for x, y in zip(a, b):
            rel_close(x, y, 1e-11)


def test_long_batches_are_evaluated_in_blocks_with_the_same_numbers():
    """Past one block (compiled.BLOCK points) the compiled path works block by block: every
    point as in the lumped path, the (..., 4) shape kept, block edges included."""
    block = BLOCK
    n = 2 * block + 3
    q, qd, qdd = states(12, n)
    a = pt.inverse_dynamics(FULL, q, qd, qdd)
    b = pt.inverse_dynamics(FULL, q, qd, qdd, method='lumped')
    for x, y in zip(a, b):
        rel_close(x, y, 1e-11)
    edge = slice(block - 2, block + 2)
    np.testing.assert_allclose(
        a.total[edge], pt.inverse_dynamics(FULL, q[edge], qd[edge], qdd[edge]).total, rtol=1e-13
    )
    shaped = pt.inverse_dynamics(
        FULL, q.reshape(n, 1, 4), qd.reshape(n, 1, 4), qdd.reshape(n, 1, 4)
    )
    assert shaped.total.shape == (n, 1, 4)
    np.testing.assert_array_equal(shaped.total[:, 0], a.total)


@pytest.mark.parametrize('robot', ROBOTS)
def test_one_state_evaluator_sums_the_batch_monomials_to_rounding(robot):
    """Up to compiled.POINTWISE states are evaluated one by one in Python (the function
    compiled._point_factory generates, the node's setpoint path). Its 12 numbers are the
    numpy batch's monomials times their coefficients, summed exactly (math.fsum), to within
    the rounding of a left-to-right sum; the batch's matmul is held to the same bound."""
    from pt1300_dynamics.core import compiled, dynamics

    terms = dynamics._terms(robot, None)
    q, qd, qdd = states(13, 300)
    q[0] = [0.0, np.pi / 2, -np.pi / 2, np.pi]  # exact angles too
    products = compiled.term_products(terms, q, qd, qdd)  # (n_terms, n)
    KT = terms.KT
    exact = np.array(
        [
            [math.fsum(k * p for k, p in zip(row, col)) for row in KT.tolist()]
            for col in products.T.tolist()
        ]
    )
    bound = 8 * np.finfo(float).eps * (np.abs(KT) @ np.abs(products)).T
    one = np.array([terms.point(*(a[i].tolist() for a in (q, qd, qdd))) for i in range(len(q))])
    assert np.all(np.abs(one - exact) <= bound)
    batch = (KT @ products).T
    assert np.all(np.abs(batch - exact) <= bound)
    assert np.abs(one - exact).max() > 0.0 or np.abs(batch - exact).max() > 0.0  # not vacuous


@pytest.mark.parametrize('robot', ROBOTS)
@pytest.mark.parametrize('m', [0, 1, POINTWISE, POINTWISE + 1, 300])  # both sides of it
def test_rows_are_inverse_dynamics_bit_for_bit(robot, m):
    """inverse_dynamics_rows (Python floats in and out, the node's setpoints) gives the numbers
    inverse_dynamics gives for the same rows, with the payload as configured or overridden."""
    q, qd, qdd = states(14, m)
    for mass in (None, 0.0, 123.4):
        rows = pt.inverse_dynamics_rows(
            robot, q.tolist(), qd.tolist(), [tuple(r) for r in qdd], payload_mass=mass
        )
        if m == 0:
            assert rows == pt.Effort([], [], [], [])
            continue
        want = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=mass)
        for f in pt.Effort._fields:
            got = getattr(rows, f)
            assert type(got) is list and all(type(r) is list and len(r) == 4 for r in got)
            np.testing.assert_array_equal(got, getattr(want, f), err_msg=f)


def test_rows_of_non_finite_states_are_those_of_the_array_path():
    """A NaN/inf position (math.cos(inf) raises) or rates too large to square: the same
    non-finite numbers as inverse_dynamics, never an exception."""
    q = np.array([[0.1, 1.0, 0.2, 0.3], [0.1, np.inf, 0.2, 0.3], [0.1, 1.0, np.nan, 0.3]])
    qd = np.array([[1e200] * 4, [0.0] * 4, [0.0] * 4])
    qdd = np.zeros((3, 4))
    for i in range(3):
        with np.errstate(over='ignore', invalid='ignore'):
            rows = pt.inverse_dynamics_rows(
                FULL, q[i : i + 1].tolist(), qd[i : i + 1].tolist(), qdd[i : i + 1].tolist()
            )
            want = pt.inverse_dynamics(FULL, q[i], qd[i], qdd[i]).total
        assert not np.all(np.isfinite(rows.total[0]))
        np.testing.assert_array_equal(np.isfinite(rows.total[0]), np.isfinite(want))
    with pytest.raises(ValueError, match='as many rows'):
        pt.inverse_dynamics_rows(FULL, [[0.0] * 4], [], [])
    with pytest.raises(ValueError, match='shape'):
        pt.inverse_dynamics_rows(FULL, [[0.0] * 3], [[0.0] * 3], [[0.0] * 3])


def test_payload_with_offset_and_inertia_all_paths_agree():
    robot = FULL.with_payload(
        mass=250.0,
        com=[0.12, -0.05, -0.3],
        inertia=[[9.0, 0.4, 0.2], [0.4, 7.0, -0.3], [0.2, -0.3, 5.0]],
    )
    q, qd, qdd = states(22)
    ref = pt.inverse_dynamics(robot, q, qd, qdd, method='bodies')
    for method in ('compiled', 'lumped'):
        rel_close(pt.inverse_dynamics(robot, q, qd, qdd, method=method).total, ref.total, 1e-11)
    h = 1e-5
    dE = (
        total_energy(robot, q + h * qd + 0.5 * h * h * qdd, qd + h * qdd)
        - total_energy(robot, q - h * qd + 0.5 * h * h * qdd, qd - h * qdd)
    ) / (2 * h)
    power = np.sum(ref.total * qd, axis=-1)
    assert np.max(np.abs(dE - power) / np.maximum(np.sum(np.abs(ref.total * qd), -1), 1)) < 1e-6


@pytest.mark.parametrize('robot', ROBOTS)
def test_gravity_is_dynamics_at_rest(robot):
    q, _, _ = states(12)
    zero = np.zeros_like(q)
    eff = pt.inverse_dynamics(robot, q, zero, zero)
    np.testing.assert_array_equal(eff.inertial, 0.0)
    np.testing.assert_array_equal(eff.coriolis, 0.0)
    rel_close(eff.total, pt.gravity_torque(robot, q), 1e-12)
    rel_close(eff.gravity, pt.inverse_dynamics(robot, *states(12)).gravity, 1e-12)


@pytest.mark.parametrize('robot', ROBOTS)
def test_mass_matrix_is_the_inertial_part_and_symmetric(robot):
    q, qd, qdd = states(13)
    M = pt.mass_matrix(robot, q)
    np.testing.assert_allclose(M, np.swapaxes(M, -1, -2), atol=1e-10)
    rel_close(
        np.einsum('nij,nj->ni', M, qdd), pt.inverse_dynamics(robot, q, qd, qdd).inertial, 1e-12
    )
    # positive semi-definite; definite for the full set (every joint carries inertia)
    eig = np.linalg.eigvalsh(M)
    assert np.all(eig > -1e-9)
    if robot is FULL:
        assert np.all(eig > 1e-3)


@pytest.mark.parametrize('robot', ROBOTS)
def test_power_balance_tau_qd_equals_dE_dt(robot):
    q, qd, qdd = states(14)
    h = 1e-5
    # along q(t) = q + t qd + t^2/2 qdd
    dE = (
        total_energy(robot, q + h * qd + 0.5 * h * h * qdd, qd + h * qdd)
        - total_energy(robot, q - h * qd + 0.5 * h * h * qdd, qd - h * qdd)
    ) / (2 * h)
    power = np.sum(pt.inverse_dynamics(robot, q, qd, qdd).total * qd, axis=-1)
    scale = np.sum(np.abs(pt.inverse_dynamics(robot, q, qd, qdd).total * qd), axis=-1)
    assert np.max(np.abs(dE - power) / np.maximum(scale, 1.0)) < 1e-6


@pytest.mark.parametrize('robot', ROBOTS)
def test_lagrange_equations_from_energy_reproduce_kane(robot):
    """d/dt dT/dqd - dT/dq + dV/dq = tau, every derivative taken from energy() alone."""
    q, qd, qdd = states(15, n=60)
    eye = np.eye(4)

    def momentum(q, qd):  # dT/dqd; T is quadratic in qd, so a unit central step is exact
        return np.stack(
            [
                (pt.energy(robot, q, qd + e).kinetic - pt.energy(robot, q, qd - e).kinetic) / 2.0
                for e in eye
            ],
            -1,
        )

    h = 1e-5
    dp_dt = (
        momentum(q + h * qd + 0.5 * h * h * qdd, qd + h * qdd)
        - momentum(q - h * qd + 0.5 * h * h * qdd, qd - h * qdd)
    ) / (2 * h)
    dL_dq = np.stack(
        [
            (
                (
                    pt.energy(robot, q + h * e, qd).kinetic
                    - pt.energy(robot, q + h * e, qd).potential
                )
                - (
                    pt.energy(robot, q - h * e, qd).kinetic
                    - pt.energy(robot, q - h * e, qd).potential
                )
            )
            / (2 * h)
            for e in eye
        ],
        -1,
    )
    rel_close(dp_dt - dL_dq, pt.inverse_dynamics(robot, q, qd, qdd).total, 1e-6)


@pytest.mark.parametrize('robot', ROBOTS)
def test_payload_virtual_work(robot):
    """tau(m + dm) - tau(m) = dm J^T (a_tip + g e_z) for the point payload at the TCP."""
    q, qd, qdd = states(16)
    dm = 37.5
    m = robot.payload_mass
    diff = (
        pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=m + dm).total
        - pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=m).total
    )
    J = pt.jacobian(robot, q)[:, :3, :]
    a_tip = np.einsum('nij,nj->ni', J, qdd) + np.einsum(
        'nij,nj->ni', pt.jacobian_dot(robot, q, qd)[:, :3, :], qd
    )
    expect = dm * np.einsum('nji,nj->ni', J, a_tip + np.array([0.0, 0.0, GRAV]))
    rel_close(diff, expect, 1e-9)


def test_payload_body_sits_at_the_tcp():
    q, _, _ = states(17, n=20)
    com = pt.body_com_positions(FULL, q)
    np.testing.assert_allclose(com[:, -1, :], pt.forward_kinematics(FULL, q)[:, :3], atol=1e-12)


@pytest.mark.parametrize('robot', ROBOTS)
def test_partial_velocities_are_derivatives_of_body_positions(robot):
    q, qd, _ = states(18, n=30)
    pv = pt.partial_velocities(robot, q)
    h = 1e-6
    fd = (pt.body_com_positions(robot, q + h * qd) - pt.body_com_positions(robot, q - h * qd)) / (
        2 * h
    )
    np.testing.assert_allclose(np.einsum('nbia,na->nbi', pv.linear, qd), fd, atol=1e-8)
    assert pv.names[-1] == 'payload' and len(pv.names) == len(robot.bodies) + 1


def test_static_torques_by_hand_paper_set():
    """Arm and forearm horizontal: tau = g * sum(mass * horizontal lever), reference masses."""
    g, l1, l2, rc = GRAV, 1.28, 1.35, 0.40
    pay = 300.0
    # main arm, forearm, drive link, end effector, payload (crank: no q2 lever)
    tau2 = g * (120 * 0.45 * l1 + 100 * l1 + 25 * 0.5 * l1 + 80 * l1 + pay * l1)
    # forearm, crank (0.5 r_c behind the shoulder), drive link (r_c behind), end effector, payload
    tau3 = g * (100 * 0.35 - 40 * 0.5 * rc - 25 * rc + 80 * l2 + pay * l2)
    np.testing.assert_allclose(
        pt.gravity_torque(PAPER, np.zeros(4)), [0, tau2, tau3, 0], rtol=1e-12, atol=1e-9
    )


def test_static_torques_by_hand_full_set():
    g, l1, l2, rc = GRAV, 1.28, 1.35, 0.40
    pay = 300.0
    tau2 = g * (
        120 * 0.45 * l1
        + 100 * l1
        + 25 * 0.5 * l1
        + 12 * 0.5 * l1  # arm, fore, link, rod
        + 20 * l1
        + 12 * l1
        + 60 * l1
        + 80 * l1
        + pay * l1
    )  # plate, rod, wrist, flange
    tau3 = g * (100 * 0.35 - 40 * 0.5 * rc - 25 * rc + 12 * 0.5 * l2 + 60 * l2 + 80 * l2 + pay * l2)
    np.testing.assert_allclose(
        pt.gravity_torque(FULL, np.zeros(4)), [0, tau2, tau3, 0], rtol=1e-12, atol=1e-9
    )


def test_waist_spin_by_hand_single_point_mass():
    """A lone payload spinning about the waist: tau1 = m rho^2 q1'', centripetal on q2/q3."""
    robot = FULL.with_payload(mass=50.0)
    q = np.array([0.2, 1.0, -0.3, 0.0])
    rho = np.hypot(*pt.forward_kinematics(robot, q)[:2])
    zero = np.zeros(4)
    base = pt.inverse_dynamics(robot.with_payload(mass=0.0), q, [0, 0, 0, 0], [1.0, 0, 0, 0])
    eff = pt.inverse_dynamics(robot, q, zero, [1.0, 0, 0, 0])
    assert eff.total[0] - base.total[0] == pytest.approx(50.0 * rho**2, rel=1e-12)
    # spinning at w: the mass needs centripetal force m w^2 rho inward, tau2 = -J_rho^T m w^2 rho
    w = 0.8
    spin = pt.inverse_dynamics(robot, q, [w, 0, 0, 0], zero).coriolis
    spin0 = pt.inverse_dynamics(robot.with_payload(mass=0.0), q, [w, 0, 0, 0], zero).coriolis
    drho = np.array([-1.28 * np.sin(q[1]), -1.35 * np.sin(q[2])])
    np.testing.assert_allclose((spin - spin0)[1:3], -50.0 * w**2 * rho * drho, rtol=1e-12)


@pytest.mark.parametrize('robot', ROBOTS)
def test_velocity_torques_are_quadratic_in_speed(robot):
    q, qd, _ = states(19)
    v1 = pt.inverse_dynamics(robot, q, qd, 0.0 * qd).coriolis
    v3 = pt.inverse_dynamics(robot, q, 3.0 * qd, 0.0 * qd).coriolis
    rel_close(v3, 9.0 * v1, 1e-12)


def test_forward_dynamics_inverts_inverse_dynamics():
    q, qd, qdd = states(20)
    tau = pt.inverse_dynamics(FULL, q, qd, qdd).total
    np.testing.assert_allclose(pt.forward_dynamics(FULL, q, qd, tau), qdd, atol=1e-8)


def test_forward_dynamics_paper_set_names_the_joint_without_inertia():
    with pytest.raises(ValueError, match='joint_4 carries no inertia'):
        pt.forward_dynamics(PAPER, np.zeros(4) + 0.5, np.zeros(4), np.zeros(4))


def test_broadcasting_and_shape_errors():
    q, qd, qdd = states(21, n=6)
    eff = pt.inverse_dynamics(FULL, q.reshape(2, 3, 4), qd[0], np.zeros(4))
    assert eff.total.shape == (2, 3, 4)
    single = pt.inverse_dynamics(FULL, q[4], qd[0], np.zeros(4))
    np.testing.assert_allclose(single.total, eff.total[1, 1], rtol=1e-12)
    with pytest.raises(ValueError, match=r'`qd` to have shape \(\.\.\., 4\), got \(3,\)'):
        pt.inverse_dynamics(FULL, q, [0, 0, 0], qdd)
    with pytest.raises(ValueError, match='broadcast'):
        pt.inverse_dynamics(FULL, q, qd[:2], qdd)


def test_payload_mass_override_is_validated():
    with pytest.raises(ValueError, match='payload_mass'):
        pt.inverse_dynamics(FULL, np.zeros(4), np.zeros(4), np.zeros(4), payload_mass=-1.0)
    with pytest.raises(ValueError, match='payload_mass'):
        pt.gravity_torque(FULL, np.zeros(4), payload_mass=float('nan'))


def test_dynamic_part_scales_as_one_over_T_squared_on_a_fixed_path():
    """Same path, twice the time: inertial + velocity torques / 4, gravity unchanged."""
    a = pt.plan_linear_move(FULL, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, dt=0.01)
    b = pt.plan_linear_move(FULL, [1.8, 0, 0.8], [1.8, 0, 1.5], 2.0, dt=0.02)
    ea = pt.inverse_dynamics(FULL, a.q, a.qd, a.qdd)
    eb = pt.inverse_dynamics(FULL, b.q, b.qd, b.qdd)
    np.testing.assert_allclose(b.q, a.q, atol=1e-12)
    rel_close(eb.inertial + eb.coriolis, (ea.inertial + ea.coriolis) / 4.0, 1e-9)
    rel_close(eb.gravity, ea.gravity, 1e-12)


def test_payload_mass_change_reuses_the_compilation_and_stays_exact():
    q, qd, qdd = states(23, n=20)
    base = FULL.with_payload(mass=300.0)
    pt.inverse_dynamics(base, q, qd, qdd)
    light = base.with_payload(mass=75.0)
    compiled = cmp.compiled
    assert compiled(light) is compiled(base)  # same bodies: no recompilation
    moved = base.with_payload(com=[0.1, 0.0, -0.2])
    assert compiled(moved) is not compiled(base)  # payload geometry changed: its own sums
    for robot in (light, moved):
        ref = pt.inverse_dynamics(robot, q, qd, qdd, method='bodies')
        rel_close(pt.inverse_dynamics(robot, q, qd, qdd).total, ref.total, 1e-11)
