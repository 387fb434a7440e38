"""Constraint loads against the MuJoCo prototype, an independent engine.

MuJoCo's ``mj_inverse`` with soft loop constraints does not return the multipliers of a rigid
loop, so :func:`~pt1300_dynamics.validation.mujoco_model.constraint_loads` assembles the rigid
answer from MuJoCo's own pieces: its tree inverse dynamics with the equalities disabled, the
``connect`` equalities' Jacobian ``efc_J``, the multipliers from the passive joints
(minimum norm: the out-of-plane rows MuJoCo's Jacobian cannot see stay zero, the assumption the
library states), and the hinge reactions from ``cfrc_int`` after ``mj_rnePostConstraint`` with
the connect forces applied as ``xfrc_applied``. Kinematics, Jacobians, tree dynamics and the
backward force pass are MuJoCo's; only the choice of which joints are motor-driven is shared.
"""

import numpy as np
import pytest
from validation_fixtures import CASE_IDS, CASES, TOL, load_robots

import pt1300_dynamics as pt
from pt1300_dynamics.core.loads import motor_hinges
from pt1300_dynamics.validation import mujoco_model
from pt1300_dynamics.validation.compare import perturbed_robot, random_states

LOAD_TOL = 1e-6  # the goal, relative to the state's largest load
OFFSET_PAYLOAD = pt.make_payload(
    250.0, [0.15, -0.1, -0.3], [[12.0, 1.0, -0.5], [1.0, 15.0, 0.8], [-0.5, 0.8, 20.0]]
)


@pytest.fixture(scope='module')
def robots():
    return load_robots()


def _motor_joints(robot):
    """MuJoCo joint names (``<body>_<type>``) of the motor hinges (``'<parent>-<body>'``)."""
    kinds = ('waist', 'pitch', 'pitch', 'yaw')
    return [h.split('-')[1] + '_' + k for h, k in zip(motor_hinges(robot), kinds)]


def _compare(robot, q, qd, qdd, payload_mass=None):
    """Largest per-state relative error of hinge forces, hinge moments and pin forces."""
    mj = mujoco_model.constraint_loads(robot, q, qd, qdd, _motor_joints(robot), payload_mass)
    jl = pt.joint_loads(robot, q, qd, qdd, payload_mass=payload_mass)
    tree = [
        jl.names.index(
            next(
                n for n in jl.names if n.split('-')[1] == b and jl.kinds[jl.names.index(n)] != 'pin'
            )
        )
        for b in mj.body_names
    ]
    f_scale = np.abs(jl.force).max(axis=(-1, -2))
    m_scale = np.abs(jl.moment).max(axis=(-1, -2))
    err_f = np.abs(mj.force - jl.force[:, tree]).max(axis=(-1, -2)) / f_scale
    err_m = np.abs(mj.moment - jl.moment[:, tree]).max(axis=(-1, -2)) / m_scale
    connects = [k for k, n in enumerate(mj.equality_names) if n.startswith('loop')]
    pins = [i for i, k in enumerate(jl.kinds) if k == 'pin']
    err_p = np.abs(mj.multiplier[:, connects] - jl.force[:, pins]).max(axis=(-1, -2)) / f_scale
    return err_f.max(), err_m.max(), err_p.max()


@pytest.mark.parametrize(('model', 'payload'), CASES, ids=CASE_IDS)
def test_hinge_and_pin_forces_match_mujoco(robots, model, payload):
    robot = robots[model]
    q, qd, qdd = random_states(robot, 40, seed=31)
    assert max(_compare(robot, q, qd, qdd, payload)) <= LOAD_TOL


def test_full_payload_loads_and_torques_match_mujoco_with_that_payload_body(robots):
    robot = robots['full'].with_payload(*OFFSET_PAYLOAD)
    q, qd, qdd = random_states(robot, 40, seed=32)
    assert max(_compare(robot, q, qd, qdd)) <= LOAD_TOL
    tau = mujoco_model.inverse_dynamics(robot, q, qd, qdd)
    ref = pt.inverse_dynamics(robot, q, qd, qdd).total
    err = np.max(np.abs(tau - ref), axis=-1) / np.max(np.abs(ref), axis=-1)
    assert np.max(err) <= TOL
    # and the offset and inertia matter: the point-mass Kane model is far from it
    point = pt.inverse_dynamics(robots['full'], q, qd, qdd, payload_mass=OFFSET_PAYLOAD.mass)
    assert np.max(np.max(np.abs(tau - point.total), axis=-1) / np.max(np.abs(ref), axis=-1)) > 1e-3


def test_mujoco_loads_of_a_perturbed_linkage_disagree(tmp_path, robots):
    robot = robots['full']
    bent = perturbed_robot(tmp_path, 'forearm', 1.05)
    q, qd, qdd = random_states(robot, 10, seed=33)
    mj = mujoco_model.constraint_loads(bent, q, qd, qdd, _motor_joints(bent))
    jl = pt.joint_loads(robot, q, qd, qdd)
    pins = [i for i, k in enumerate(jl.kinds) if k == 'pin']
    connects = [k for k, n in enumerate(mj.equality_names) if n.startswith('loop')]
    err = np.abs(mj.multiplier[:, connects] - jl.force[:, pins]).max() / np.abs(jl.force).max()
    assert err > 100 * LOAD_TOL  # a 5 kg change stands far above the tolerance
