import numpy as np
import pytest
from validation_fixtures import CASE_IDS, CASES, TOL, load_robots

import pt1300_dynamics as pt
from pt1300_dynamics.core import linkage
from pt1300_dynamics.validation import pinocchio_model
from pt1300_dynamics.validation.compare import perturbed_robot, random_states, relative_error


@pytest.fixture(scope='module')
def robots():
    return load_robots()


@pytest.mark.parametrize(('model', 'payload'), CASES, ids=CASE_IDS)
def test_pinocchio_rnea_projected_matches_kane(robots, model, payload):
    robot = robots[model]
    q, qd, qdd = random_states(robot, 300, seed=11)
    tau = pinocchio_model.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload)
    ref = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload).total
    assert np.max(relative_error(tau, ref)) <= TOL


@pytest.mark.parametrize(('model', 'payload'), CASES, ids=CASE_IDS)
def test_pinocchio_crba_projected_matches_kane_mass_matrix(robots, model, payload):
    robot = robots[model]
    q, _, _ = random_states(robot, 20, seed=12)
    for qi in q:
        M = pinocchio_model.mass_matrix(robot, qi, payload_mass=payload)
        ref = pt.mass_matrix(robot, qi, payload_mass=payload)
        assert np.max(np.abs(M - ref)) <= TOL * np.max(np.abs(ref))


def test_pinocchio_accepts_batch_shapes(robots):
    robot = robots['full']
    q, qd, qdd = random_states(robot, 6, seed=13)
    flat = pinocchio_model.inverse_dynamics(robot, q, qd, qdd)
    batch = pinocchio_model.inverse_dynamics(
        robot, q.reshape(2, 3, 4), qd.reshape(2, 3, 4), qdd.reshape(2, 3, 4)
    )
    single = pinocchio_model.inverse_dynamics(robot, q[4], qd[4], qdd[4])
    assert batch.shape == (2, 3, 4) and single.shape == (4,)
    np.testing.assert_array_equal(batch.reshape(6, 4), flat)
    np.testing.assert_array_equal(single, flat[4])


@pytest.mark.parametrize('model', ['full', 'paper'])
def test_pinocchio_disagrees_with_kane_of_unperturbed_yaml(tmp_path, robots, model):
    # The comparison has teeth: 2 % more forearm mass in a copy of the YAML must show.
    robot = robots[model]
    bent = perturbed_robot(tmp_path, 'forearm', 1.02, model=model)
    q, qd, qdd = random_states(robot, 50, seed=14)
    ref = pt.inverse_dynamics(robot, q, qd, qdd).total
    tau = pinocchio_model.inverse_dynamics(bent, q, qd, qdd)
    assert np.max(relative_error(tau, ref)) > 1e-3
    assert np.max(relative_error(tau, pt.inverse_dynamics(bent, q, qd, qdd).total)) <= TOL


@pytest.mark.parametrize('model', ['full', 'paper'])
def test_linkage_tree_reproduces_core_kinematics(robots, model):
    # Through the tree with q_all = G q, every COM lands where the core puts it and every loop
    # closure point is shared by its two bodies.
    robot = robots[model]
    link = linkage.build_linkage(robot)
    q, _, _ = random_states(robot, 10, seed=15)
    names = [b.name for b in robot.all_bodies()]
    for qi in q:
        R, org, _, _ = linkage.tree_frames(link, link.G @ qi)
        core = pt.body_com_positions(robot, qi)
        for i, n in enumerate(link.nodes):
            if n.body is not None:
                com = org[i] + R[i] @ n.body.com
                np.testing.assert_allclose(com, core[names.index(n.name)], rtol=0, atol=1e-12)
        for c in link.closures:
            gap = (org[c.a] + R[c.a] @ c.point_a) - (org[c.b] + R[c.b] @ c.point_b)
            assert np.max(np.abs(gap)) < 1e-12


def test_linkage_has_the_physical_loops(robots):
    # Issue text: forearm-drive parallelogram in both sets, plus two levelling parallelograms in
    # the full set; the paper set keeps its end effector level by assumption (one coupling).
    full = linkage.build_linkage(robots['full'])
    paper = linkage.build_linkage(robots['paper'])
    pairs = {frozenset((full.nodes[c.a].name, full.nodes[c.b].name)) for c in full.closures}
    assert pairs == {
        frozenset(('drive_link', 'forearm')),
        frozenset(('lower_levelling_rod', 'levelling_plate')),
        frozenset(('upper_levelling_rod', 'wrist_housing')),
    }
    assert full.couplings == ()
    assert len(paper.closures) == 1 and len(paper.couplings) == 1
    parent = {n.name: full.nodes[n.parent].name for n in full.nodes if n.parent >= 0}
    assert parent['forearm'] == 'main_arm' and parent['drive_link'] == 'drive_crank'
    assert parent['payload'] == 'flange_gripper'


def test_linkage_joint_map_is_the_loop_closure_kinematics(robots):
    # Every passive angle is a difference of absolute group angles (q2, q3, level 0, yaw q4).
    link = linkage.build_linkage(robots['full'])
    rows = dict(zip(link.joint_names(), link.G))
    np.testing.assert_array_equal(rows['forearm_pitch'], [0, -1, 1, 0])  # D-H theta3
    np.testing.assert_array_equal(rows['drive_link_pitch'], [0, 1, -1, 0])
    np.testing.assert_array_equal(rows['wrist_housing_pitch'], [0, 0, -1, 0])
    np.testing.assert_array_equal(rows['levelling_plate_pitch'], [0, -1, 0, 0])
