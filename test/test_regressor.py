"""The torque regressor: tau = Y pi for every parameter, against the Kane core and Pinocchio."""

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.ident import regressor as reg

FULL = pt.load_robot(model='full')
PAPER = pt.load_robot(model='paper')


def states(seed, n=300):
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


def rel_err(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize('robot', [FULL, PAPER], ids=['full', 'paper'])
@pytest.mark.parametrize('payload', [None, 0.0, 123.0])
def test_regressor_times_parameters_is_the_kane_torque(robot, payload):
    q, qd, qdd = states(1)
    Y = reg.regressor(robot, q, qd, qdd, drive=False)
    tau = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload).total
    pi = reg.standard_parameters(robot, payload_mass=payload, drive=False)
    assert rel_err(Y @ pi, tau) <= 1e-12


def test_regressor_with_drive_columns_is_drive_torques():
    robot = FULL.with_payload(
        mass=250.0,
        com=[0.12, -0.05, -0.3],
        inertia=[[9.0, 0.4, 0.2], [0.4, 7.0, -0.3], [0.2, -0.3, 5.0]],
    )
    q, qd, qdd = states(2)
    qd[:5] = 1e-3 * qd[:5]  # inside the friction band, where tanh is not yet +-1
    Y = reg.regressor(robot, q, qd, qdd)
    pi = reg.standard_parameters(robot)
    assert Y.shape == (300, 4, len(reg.parameter_names(robot))) and Y.flags.c_contiguous
    assert rel_err(Y @ pi, drive_torques(robot, q, qd, qdd).total) <= 1e-12


def test_body_parameters_round_trip():
    inertia = np.array([[9.0, 0.4, 0.2], [0.4, 7.0, -0.3], [0.2, -0.3, 5.0]])
    pi = reg.body_parameters(12.0, [0.1, -0.2, 0.3], inertia)
    m, com, back = reg.body_from_parameters(pi)
    assert m == 12.0
    np.testing.assert_allclose(com, [0.1, -0.2, 0.3], rtol=1e-15)
    np.testing.assert_allclose(back, inertia, rtol=0, atol=1e-14)


def test_regressor_broadcasts_batch_shapes_and_names_bad_shapes():
    q, qd, qdd = states(3, 6)
    flat = reg.regressor(FULL, q, qd, qdd)
    shaped = reg.regressor(FULL, q.reshape(2, 3, 4), qd.reshape(2, 3, 4), qdd.reshape(2, 3, 4))
    assert shaped.shape == (2, 3, 4, flat.shape[-1])
    np.testing.assert_array_equal(shaped.reshape(flat.shape), flat)
    np.testing.assert_allclose(
        reg.regressor(FULL, q[0], qd[0], qdd[0]),
        flat[0],
        rtol=1e-13,
        atol=1e-13 * np.max(np.abs(flat[0])),
    )
    with pytest.raises(ValueError, match=r'Expected `qd` to have shape \(\.\.\., 4\), got \(3,\)'):
        reg.regressor(FULL, q[0], [0.0, 0.0, 0.0], qdd[0])


def test_regressor_past_one_block_and_chunk_keeps_every_point():
    n = reg._CHUNK + 5
    q, qd, qdd = states(4, n)
    Y = reg.regressor(FULL, q, qd, qdd)
    for at in (reg._BLOCK, reg._CHUNK):
        edge = slice(at - 2, at + 2)
        np.testing.assert_allclose(
            Y[edge],
            reg.regressor(FULL, q[edge], qd[edge], qdd[edge]),
            rtol=1e-13,
            atol=1e-13 * np.max(np.abs(Y[edge])),
        )


@pytest.mark.parametrize('robot', [FULL, PAPER], ids=['full', 'paper'])
@pytest.mark.parametrize('drive', [True, False])
def test_regressor_out_is_written_fully_and_returned(robot, drive):
    q, qd, qdd = states(5, reg._BLOCK + 3)
    Y = reg.regressor(robot, q, qd, qdd, drive=drive)
    out = np.full(Y.shape, np.nan)
    assert reg.regressor(robot, q, qd, qdd, drive=drive, out=out) is out
    np.testing.assert_array_equal(out, Y)
    one = np.full(Y.shape[1:], np.nan)
    assert reg.regressor(robot, q[0], qd[0], qdd[0], drive=drive, out=one) is one
    np.testing.assert_array_equal(one, reg.regressor(robot, q[0], qd[0], qdd[0], drive=drive))


def test_regressor_refuses_an_out_it_cannot_fill():
    q, qd, qdd = states(6, 3)
    p = len(reg.parameter_names(FULL))
    frozen = np.empty((3, 4, p))
    frozen.flags.writeable = False
    for bad, got in [
        (np.empty((3, 4, p - 12)), rf'float64 array of shape \(3, 4, {p - 12}\)'),
        (np.empty((3, 4, p), dtype=np.float32), 'float32 array'),
        (np.empty((p, 4, 3)).T, 'C-contiguous False'),
        (frozen, 'writeable False'),
        (np.empty((3, 4, p)).tolist(), 'list'),
    ]:
        with pytest.raises(
            ValueError,
            match=r'Expected `out` to be a writeable C-contiguous '
            rf'float64 array of shape \(3, 4, {p}\), got .*{got}',
        ):
            reg.regressor(FULL, q, qd, qdd, out=bad)


def _pinocchio_map(tree):
    """Matrix from our standard parameters (bodies + payload) to Pinocchio's per joint ones.

    Every body frame sits at a pure translation ``o`` in its joint's frame (all frames coincide
    with the turret frame at q = 0): m' = m, h' = h + m o,
    I' = I + m (|o|^2 1 - o o^T) + 2 (o . h) 1 - o h^T - h o^T.
    """
    link = tree.linkage
    names = [b.name for b in FULL.all_bodies()]
    T = np.zeros((10 * (tree.model.njoints - 1), 10 * len(names)))
    joint_of, offset = {}, {}
    for i, n in enumerate(link.nodes):
        if n.joint != 'weld':
            joint_of[i], offset[i] = tree.model.getJointId(f'{n.name}_{n.joint}'), np.zeros(3)
        else:
            joint_of[i], offset[i] = joint_of[n.parent], offset[n.parent] + n.offset
        if n.body is None:
            continue
        k = names.index(n.name)
        for e in range(10):
            unit = np.eye(10)[e]
            m, h, o = unit[0], unit[1:4], offset[i]
            origin = np.zeros((3, 3))
            for c, (a, b) in enumerate(reg.INERTIA_ENTRIES):
                origin[a, b] = origin[b, a] = unit[4 + c]
            moved = (
                origin
                + m * (o @ o * np.eye(3) - np.outer(o, o))
                + 2.0 * (o @ h) * np.eye(3)
                - np.outer(o, h)
                - np.outer(h, o)
            )
            col = np.concatenate([[m], h + m * o, [moved[a, b] for a, b in reg.INERTIA_ENTRIES]])
            j = joint_of[i] - 1
            T[10 * j : 10 * j + 10, 10 * k + e] = col
    return T


def test_regressor_equals_pinocchio_joint_torque_regressor_projected_by_G():
    pin = pytest.importorskip('pinocchio')
    from pt1300_dynamics.core.linkage import joint_positions
    from pt1300_dynamics.validation import pinocchio_model

    tree = pinocchio_model.build_model(FULL)
    T = _pinocchio_map(tree)
    data = tree.model.createData()
    q, qd, qdd = states(5, 20)
    Y = reg.regressor(FULL, q, qd, qdd, drive=False)
    q_all, qd_all, qdd_all = joint_positions(tree.linkage, q, qd, qdd)
    for k in range(len(q)):
        Yp = pin.computeJointTorqueRegressor(tree.model, data, q_all[k], qd_all[k], qdd_all[k])
        ref = tree.linkage.G.T @ Yp @ T
        assert np.max(np.abs(Y[k] - ref)) <= 1e-9 * np.max(np.abs(ref))
    # the map is what Pinocchio holds: its inertias' parameters are T pi
    pi_pin = np.concatenate(
        [tree.model.inertias[j].toDynamicParameters() for j in range(1, tree.model.njoints)]
    )
    np.testing.assert_allclose(
        T @ reg.standard_parameters(FULL, drive=False), pi_pin, rtol=1e-12, atol=1e-9
    )
