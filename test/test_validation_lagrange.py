import numpy as np
import pytest
from validation_fixtures import TOL, load_robots

import pt1300_dynamics as pt
from pt1300_dynamics.validation import lagrange
from pt1300_dynamics.validation.compare import perturbed_robot, random_states, relative_error


@pytest.fixture(scope='module')
def robots():
    return load_robots()


LAGRANGE_CASES = [('paper', None), ('paper', 0.0), ('full', None), ('full', 0.0)]


@pytest.mark.parametrize(
    ('model', 'payload'),
    LAGRANGE_CASES,
    ids=['paper-payload', 'paper-empty', 'full-payload', 'full-empty'],
)
def test_lagrange_matches_kane(robots, model, payload):
    robot = robots[model]
    q, qd, qdd = random_states(robot, 500, seed=31)
    tau = lagrange.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload)
    ref = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload).total
    assert np.max(relative_error(tau, ref)) <= TOL


@pytest.mark.parametrize('payload', [None, 0.0, 120.0])
def test_lagrange_terms_match_kane_split(robots, payload):
    # M(q), C(q, qd) qd and G(q) separately against eq (7)'s inertial, velocity, gravity parts.
    robot = robots['paper']
    lag = lagrange.build_lagrange(robot)
    m = robot.payload_mass if payload is None else payload
    q, qd, qdd = random_states(robot, 200, seed=32)
    eff = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload)
    scale = np.max(np.abs(eff.total), axis=-1)
    M = lag.mass_matrix(q, m)
    np.testing.assert_allclose(
        M, pt.mass_matrix(robot, q, payload_mass=payload), rtol=0, atol=TOL * np.max(np.abs(M))
    )
    for got, want in (
        (lag.velocity_torque(q, qd, m), eff.coriolis),
        (lag.gravity_torque(q, m), eff.gravity),
    ):
        assert np.max(np.max(np.abs(got - want), axis=-1) / scale) <= TOL


def test_lagrange_mass_matrix_is_symmetric_positive_definite_with_payload_inertia(robots):
    robot = robots['paper'].with_payload(inertia=[5.0, 5.0, 8.0])
    q, _, _ = random_states(robot, 50, seed=33)
    M = lagrange.build_lagrange(robot).mass_matrix(q, robot.payload_mass)
    np.testing.assert_allclose(M, np.swapaxes(M, -1, -2), rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)
    np.testing.assert_allclose(M, pt.mass_matrix(robot, q), rtol=0, atol=TOL * np.max(M))


def test_lagrange_disagrees_with_kane_of_unperturbed_yaml(tmp_path, robots):
    robot = robots['paper']
    bent = perturbed_robot(tmp_path, 'end_effector', 1.05, model='paper')
    q, qd, qdd = random_states(robot, 50, seed=34)
    ref = pt.inverse_dynamics(robot, q, qd, qdd).total
    tau = lagrange.inverse_dynamics(bent, q, qd, qdd)
    assert np.max(relative_error(tau, ref)) > 1e-3
    assert np.max(relative_error(tau, pt.inverse_dynamics(bent, q, qd, qdd).total)) <= TOL
