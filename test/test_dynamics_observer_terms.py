"""The terms a momentum observer needs (dM/dq, C, C^T qd, M qd), checked by identities.

Each is compared with something computed another way: central differences of ``mass_matrix``,
Kane's velocity torques (``inverse_dynamics``), and the kinetic energy summed body by body
(``energy``), which uses neither the mass matrix nor its monomials.
"""

import math

import numpy as np
import pytest

import pt1300_dynamics as pt

FULL = pt.load_robot(model='full')
PAPER = pt.load_robot(model='paper')
# a payload with a COM offset and its own inertia couples the waist and the wrist to the arm
OFFSET = FULL.with_payload(
    mass=250.0,
    com=[0.25, -0.15, 0.3],
    inertia=[[6.0, 0.5, -0.3], [0.5, 8.0, 0.2], [-0.3, 0.2, 9.0]],
)
CASES = [
    pytest.param(FULL, None, id='full'),
    pytest.param(PAPER, None, id='paper'),
    pytest.param(OFFSET, None, id='full-offset-payload'),
    pytest.param(OFFSET, 120.0, id='full-offset-payload-mass-override'),
    pytest.param(PAPER, 0.0, id='paper-no-payload'),
]
EYE = np.eye(4)


def states(seed, n=100):
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.5, 2.4, n),
            rng.uniform(-1.5, 0.8, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    return q, rng.normal(scale=1.5, size=(n, 4))


def rel_err(a, b):
    """max |a - b| over the largest |b| of each state (joint quantities share one scale)."""
    a, b = np.asarray(a), np.asarray(b)
    axes = tuple(range(1, b.ndim))
    scale = np.maximum(np.max(np.abs(b), axis=axes, keepdims=True), 1.0)
    return float(np.max(np.abs(a - b) / scale))


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_mass_matrix_derivative_is_the_central_difference_of_mass_matrix(robot, mass):
    q, _ = states(1)
    h = 1e-5
    fd = np.stack(
        [
            (pt.mass_matrix(robot, q + h * e, mass) - pt.mass_matrix(robot, q - h * e, mass))
            / (2 * h)
            for e in EYE
        ],
        -1,
    )
    dM = pt.mass_matrix_derivative(robot, q, mass)
    assert dM.shape == (len(q), 4, 4, 4)
    assert rel_err(dM, fd) < 1e-8  # central difference: h^2 |M'''| / 6 ~ 1e-11 relative
    assert np.all(dM[..., 0] == 0.0)  # nothing depends on the waist angle
    assert np.array_equal(dM, np.swapaxes(dM, -2, -3))  # dM/dq_k is symmetric


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_christoffel_coriolis_times_qd_is_kane_velocity_torque(robot, mass):
    q, qd = states(2)
    C = pt.coriolis_matrix(robot, q, qd, mass)
    kane = pt.inverse_dynamics(robot, q, qd, np.zeros_like(q), mass).coriolis
    assert rel_err(np.einsum('...ij,...j->...i', C, qd), kane) < 1e-12


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_mdot_minus_twice_coriolis_is_skew_symmetric(robot, mass):
    """x^T (Mdot - 2C) x = 0 for every x; Mdot as a central difference of M along qd."""
    q, qd = states(3)
    h = 1e-5
    Mdot = (pt.mass_matrix(robot, q + h * qd, mass) - pt.mass_matrix(robot, q - h * qd, mass)) / (
        2 * h
    )
    S = Mdot - 2.0 * pt.coriolis_matrix(robot, q, qd, mass)
    scale = np.maximum(np.max(np.abs(Mdot), axis=(-1, -2)), 1.0)
    assert np.max(np.max(np.abs(S + np.swapaxes(S, -1, -2)), axis=(-1, -2)) / scale) < 1e-7


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_kane_coriolis_plus_kinetic_gradient_is_mdot_qd(robot, mass):
    """C qd + C^T qd = Mdot qd, with C qd from Kane and Mdot from differences of M alone."""
    q, qd = states(4)
    h = 1e-5
    Mdot = (pt.mass_matrix(robot, q + h * qd, mass) - pt.mass_matrix(robot, q - h * qd, mass)) / (
        2 * h
    )
    kane = pt.inverse_dynamics(robot, q, qd, np.zeros_like(q), mass).coriolis
    grad = pt.kinetic_energy_gradient(robot, q, qd, mass)
    assert rel_err(kane + grad, np.einsum('...ij,...j->...i', Mdot, qd)) < 1e-8
    C = pt.coriolis_matrix(robot, q, qd, mass)
    assert rel_err(np.einsum('...ji,...j->...i', C, qd), grad) < 1e-12


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_kinetic_gradient_is_dT_dq_of_the_body_by_body_energy(robot, mass):
    q, qd = states(5)
    h = 1e-5
    fd = np.stack(
        [
            (
                pt.energy(robot, q + h * e, qd, mass).kinetic
                - pt.energy(robot, q - h * e, qd, mass).kinetic
            )
            / (2 * h)
            for e in EYE
        ],
        -1,
    )
    assert rel_err(pt.kinetic_energy_gradient(robot, q, qd, mass), fd) < 1e-8


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_momentum_is_dT_dqd_of_the_body_by_body_energy(robot, mass):
    q, qd = states(6)
    # T is quadratic in qd: a unit central difference is exact
    dT_dqd = np.stack(
        [
            (pt.energy(robot, q, qd + e, mass).kinetic - pt.energy(robot, q, qd - e, mass).kinetic)
            / 2.0
            for e in EYE
        ],
        -1,
    )
    terms = pt.momentum_terms(robot, q, qd, mass)
    assert rel_err(terms.momentum, dT_dqd) < 1e-12
    assert rel_err(terms.gravity, pt.inverse_dynamics(robot, q, 0 * qd, 0 * qd, mass).total) < 1e-12


@pytest.mark.parametrize(('robot', 'mass'), CASES)
def test_rows_and_evaluator_agree_with_the_arrays_and_are_affine_in_mass(robot, mass):
    q, qd = states(7, n=40)
    arrays = pt.momentum_terms(robot, q, qd, mass)
    rows = pt.momentum_terms_rows(robot, q.tolist(), qd.tolist(), mass)
    for a, b in zip(arrays, rows):
        assert rel_err(np.array(b), a) < 1e-14
    m = robot.payload_mass if mass is None else mass
    e0, e1 = pt.momentum_evaluator(robot, 0.0), pt.momentum_evaluator(robot, 1.0)
    em = pt.momentum_evaluator(robot, mass)
    for a, b in zip(q.tolist(), qd.tolist()):
        v0, v1, vm = np.array(e0(a, b)), np.array(e1(a, b)), np.array(em(a, b))
        assert rel_err(v0 + m * (v1 - v0), vm) < 1e-10


def test_rows_of_non_finite_positions_are_nan_where_they_depend_on_them():
    q = [[0.0, math.inf, 0.3, 0.0], [0.0, math.nan, 0.3, 0.0]]
    qd = [[0.1, 0.2, 0.3, 0.4]] * 2
    rows = pt.momentum_terms_rows(FULL, q, qd)
    assert all(math.isnan(x) for field in rows for x in field[0])  # math.cos(inf) refuses
    # NaN propagates through everything that depends on q2 (the array path: through all)
    assert all(math.isnan(x) for x in rows.momentum[1][1:3] + rows.gravity[1][1:2])
    with pytest.raises(ValueError, match='as many rows'):
        pt.momentum_terms_rows(FULL, q, qd[:1])
    with pytest.raises(ValueError, match='rows of 4'):
        pt.momentum_terms_rows(FULL, [[0.0, 1.0, 0.0]], [[0.0, 0.0, 0.0]])


def test_observer_terms_broadcast_over_leading_axes():
    q, qd = states(8, n=6)
    q3, qd3 = q.reshape(2, 3, 4), qd.reshape(2, 3, 4)
    assert pt.mass_matrix_derivative(FULL, q3).shape == (2, 3, 4, 4, 4)
    assert pt.coriolis_matrix(FULL, q3, qd3).shape == (2, 3, 4, 4)
    one_q = pt.kinetic_energy_gradient(FULL, q[0], qd3)  # one position, many speeds
    assert one_q.shape == (2, 3, 4)
    np.testing.assert_allclose(
        one_q.reshape(6, 4), pt.kinetic_energy_gradient(FULL, np.broadcast_to(q[0], q.shape), qd)
    )
    terms = pt.momentum_terms(FULL, q3, qd3)
    assert all(t.shape == (2, 3, 4) for t in terms)
    with pytest.raises(ValueError, match='shape'):
        pt.kinetic_energy_gradient(FULL, q[:, :3], qd)
