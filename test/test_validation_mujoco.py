import xml.etree.ElementTree as ET

import numpy as np
import pytest
from validation_fixtures import CASE_IDS, CASES, TOL, load_robots

import pt1300_dynamics as pt
from pt1300_dynamics.validation import mujoco_model
from pt1300_dynamics.validation.compare import (
    PAPER_MOVE,
    perturbed_robot,
    random_states,
    relative_error,
)


@pytest.fixture(scope='module')
def robots():
    return load_robots()


SIM_DT = 1e-4  # s


@pytest.mark.parametrize(('model', 'payload'), CASES, ids=CASE_IDS)
def test_mujoco_projected_inverse_matches_kane(robots, model, payload):
    robot = robots[model]
    q, qd, qdd = random_states(robot, 300, seed=21)
    tau = mujoco_model.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload)
    ref = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload).total
    assert np.max(relative_error(tau, ref)) <= TOL


@pytest.mark.parametrize(('model', 'payload'), CASES, ids=CASE_IDS)
def test_mujoco_full_mass_matrix_projected_matches_kane(robots, model, payload):
    robot = robots[model]
    q, _, _ = random_states(robot, 10, seed=22)
    for qi in q:
        M = mujoco_model.mass_matrix(robot, qi, payload_mass=payload)
        ref = pt.mass_matrix(robot, qi, payload_mass=payload)
        assert np.max(np.abs(M - ref)) <= TOL * np.max(np.abs(ref))


def test_mujoco_qfrc_inverse_read_directly_on_the_loops_is_wrong(robots):
    # The brief's warning: without G^T the passive joints' share of the load is lost.
    robot = robots['full']
    q, qd, qdd = random_states(robot, 100, seed=23)
    ref = pt.inverse_dynamics(robot, q, qd, qdd).total
    direct = mujoco_model.direct_inverse_dynamics(robot, q, qd, qdd)
    assert np.median(relative_error(direct, ref)) > 0.1


@pytest.mark.parametrize('model', ['full', 'paper'])
def test_mujoco_disagrees_with_kane_of_unperturbed_yaml(tmp_path, robots, model):
    robot = robots[model]
    bent = perturbed_robot(tmp_path, 'drive_crank', 1.05, model=model)
    q, qd, qdd = random_states(robot, 50, seed=24)
    ref = pt.inverse_dynamics(robot, q, qd, qdd).total
    tau = mujoco_model.inverse_dynamics(bent, q, qd, qdd)
    assert np.max(relative_error(tau, ref)) > 1e-3
    assert np.max(relative_error(tau, pt.inverse_dynamics(bent, q, qd, qdd).total)) <= TOL


@pytest.mark.parametrize('model', ['full', 'paper'])
def test_mjcf_is_generated_from_the_yaml_bodies(robots, model):
    robot = robots[model]
    proto = mujoco_model.build_model(robot)
    m = proto.model
    for body in robot.all_bodies():
        b = m.body(body.name)
        mass = float(m.body_mass[b.id])
        extra = mujoco_model.EPS_INERTIA if body.name in proto.regularized else 0.0
        assert mass == pytest.approx(body.mass, abs=2 * extra)
        if body.mass > 0.0:
            np.testing.assert_allclose(m.body_ipos[b.id], body.com, atol=1e-15)
            # principal moments of the MuJoCo body against the YAML tensor's
            np.testing.assert_allclose(
                np.sort(m.body_inertia[b.id]), np.linalg.eigvalsh(body.inertia) + extra, atol=1e-12
            )
    root = ET.fromstring(proto.xml)
    connects = root.findall('./equality/connect')
    assert len(connects) == {'full': 3, 'paper': 1}[model]
    assert all(c.get('site1') and c.get('site2') for c in connects)
    assert root.find('./option/flag').get('contact') == 'disable'


def test_mjcf_refuses_loop_solref_below_two_steps(robots):
    with pytest.raises(ValueError, match='2 \\* timestep'):
        mujoco_model.mjcf(robots['full'], timestep=1e-3, solref=(1e-3, 1.0))


@pytest.fixture(scope='module')
def paper_move(robots):
    robot = robots['full']
    traj = pt.plan_linear_move(
        robot, PAPER_MOVE['start'], PAPER_MOVE['goal'], PAPER_MOVE['duration'], dt=SIM_DT
    )
    return robot, traj


def test_forward_sim_replays_the_kane_feedforward(paper_move):
    robot, traj = paper_move
    sim = mujoco_model.simulate_move(robot, traj, payload_mass=PAPER_MOVE['payload_mass'])
    assert sim.torque_error <= 1e-3
    assert sim.tracking_error <= 1e-4
    assert np.max(sim.loop_error) < 1e-6  # m: the soft loops stay closed


def test_forward_sim_exposes_a_wrong_feedforward(tmp_path, paper_move):
    # Feedforward from a model with 3 % too light a main arm: the PD must make up the
    # difference, and the applied torque leaves the 1e-3 band.
    robot, traj = paper_move
    light = perturbed_robot(tmp_path, 'main_arm', 0.97)
    ff = pt.inverse_dynamics(
        light, traj.q, traj.qd, traj.qdd, payload_mass=PAPER_MOVE['payload_mass']
    ).total
    sim = mujoco_model.simulate_move(
        robot, traj, payload_mass=PAPER_MOVE['payload_mass'], tau_ff=ff
    )
    assert sim.torque_error > 1e-3
