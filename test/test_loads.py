"""Constraint loads of the closed chain: statics, free bodies, Kane, rods, payload."""

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core.loads import hinge_names, motor_hinges
from pt1300_dynamics.design import engineering, load_spectra
from pt1300_dynamics.validation.compare import random_states

ROBOTS = {m: pt.load_robot(model=m) for m in ('full', 'paper')}
OFFSET_PAYLOAD = pt.make_payload(
    250.0, [0.15, -0.1, -0.3], [[12.0, 1.0, -0.5], [1.0, 15.0, 0.8], [-0.5, 0.8, 20.0]]
)


def _rest(robot, n, seed):
    q, _, _ = random_states(robot, n, seed)
    return q, np.zeros_like(q), np.zeros_like(q)


def _body_masses(robot, payload_mass=None):
    return np.array([b.mass for b in robot.all_bodies(payload_mass)])


@pytest.mark.parametrize('model', ['full', 'paper'])
@pytest.mark.parametrize('payload', [None, 0.0])
def test_foundation_at_rest_carries_the_weight_and_its_moment(model, payload):
    robot = ROBOTS[model]
    q, qd, qdd = _rest(robot, 50, seed=1)
    w = pt.base_wrench(robot, q, qd, qdd, payload_mass=payload)
    m = _body_masses(robot, payload)
    weight = np.array([0.0, 0.0, -robot.gravity])
    com = pt.body_com_positions(robot, q)  # Kane's own body positions
    moment = np.einsum('b,...bi->...i', m, np.cross(com, weight))
    np.testing.assert_allclose(
        w.force,
        np.broadcast_to(m.sum() * weight, w.force.shape),
        rtol=0,
        atol=1e-9 * m.sum() * robot.gravity,
    )
    np.testing.assert_allclose(w.moment, moment, rtol=0, atol=1e-9 * np.abs(moment).max())


@pytest.mark.parametrize(
    'robot',
    [ROBOTS['full'], ROBOTS['paper'], ROBOTS['full'].with_payload(*OFFSET_PAYLOAD)],
    ids=['full', 'paper', 'full-offset-payload'],
)
def test_foundation_yaw_moment_is_minus_tau1_and_motors_equal_kane(robot):
    q, qd, qdd = random_states(robot, 200, seed=2)
    tau = pt.inverse_dynamics(robot, q, qd, qdd).total
    jl = pt.joint_loads(robot, q, qd, qdd)
    w = pt.base_wrench(robot, q, qd, qdd)
    scale = np.abs(tau).max()
    assert np.max(np.abs(w.moment[..., 2] + tau[..., 0])) <= 1e-9 * scale
    # Newton-Euler on the hinge tree with the pins solved, against Kane's method
    assert np.max(np.abs(jl.motor_torque - tau)) <= 1e-9 * scale
    # the root hinge is the slewing bearing: what the foundation exerts on the turret
    np.testing.assert_allclose(jl.force[..., 0, :], -w.force, atol=1e-9 * scale)
    np.testing.assert_allclose(jl.moment[..., 0, :], -w.moment, atol=1e-9 * scale)


def test_motor_hinges_carry_the_kane_torques_and_passive_hinges_none():
    robot = ROBOTS['full']  # no joint couplings: every passive hinge turns freely
    q, qd, qdd = random_states(robot, 100, seed=3)
    tau = pt.inverse_dynamics(robot, q, qd, qdd).total
    jl = pt.joint_loads(robot, q, qd, qdd)
    motors = [jl.names.index(h) for h in motor_hinges(robot)]
    assert motor_hinges(robot)[2] == 'turret-drive_crank'  # q3 is driven through the crank
    np.testing.assert_allclose(jl.torque[..., motors], tau, atol=1e-9 * np.abs(tau).max())
    passive = [i for i, k in enumerate(jl.kinds) if k != 'weld' and i not in motors]
    assert np.max(np.abs(jl.torque[..., passive])) <= 1e-9 * np.abs(tau).max()


@pytest.mark.parametrize('model', ['full', 'paper'])
def test_every_body_is_in_equilibrium_at_rest_newtons_third_law_at_every_pin(model):
    # Each hinge acts on its two bodies with opposite signs: the free body diagrams of all
    # bodies balance their weight, about their own (Kane) centre of mass.
    robot = ROBOTS[model]
    q, qd, qdd = _rest(robot, 20, seed=4)
    jl = pt.joint_loads(robot, q, qd, qdd)
    com = pt.body_com_positions(robot, q)
    bodies = {b.name: (k, b) for k, b in enumerate(robot.all_bodies())}
    g = np.array([0.0, 0.0, -robot.gravity])
    tree = [i for i, k in enumerate(jl.kinds) if k != 'pin']
    for i in tree:  # every body hangs on exactly one tree hinge, named '<parent>-<body>'
        name = jl.names[i].split('-')[1]
        f_sum = np.zeros(q.shape[:-1] + (3,))
        m_sum = np.zeros_like(f_sum)
        if name in bodies:
            c, mass = com[..., bodies[name][0], :], bodies[name][1].mass
        else:  # a massless carrier of the paper set
            c, mass = jl.point[..., i, :], 0.0
        for h, hinge in enumerate(jl.names):
            a, b = hinge.split('-')
            sign = 1.0 if b == name else -1.0 if a == name else 0.0
            if sign:
                f = sign * jl.force[..., h, :]
                f_sum += f
                m_sum += sign * jl.moment[..., h, :] + np.cross(jl.point[..., h, :] - c, f)
        scale = _body_masses(robot).sum() * robot.gravity
        assert np.max(np.abs(f_sum + mass * g)) <= 1e-9 * scale, name
        assert np.max(np.abs(m_sum)) <= 1e-9 * scale, name


def test_rod_end_forces_differ_by_the_rods_own_weight_at_rest():
    robot = ROBOTS['full']
    q, qd, qdd = _rest(robot, 30, seed=5)
    jl = pt.joint_loads(robot, q, qd, qdd)
    mass = {b.name: b.mass for b in robot.bodies}
    assert set(jl.rod_names) == {'drive_link', 'lower_levelling_rod', 'upper_levelling_rod'}
    for r, rod in enumerate(jl.rod_names):
        tree_end = jl.names.index(
            next(n for n in jl.names[: len(jl.names) - len(jl.loop_names)] if n.endswith('-' + rod))
        )
        pin = next(k for k, n in enumerate(jl.names) if rod in n.split('-') and k != tree_end)
        e = jl.point[..., pin, :] - jl.point[..., tree_end, :]
        e /= np.linalg.norm(e, axis=-1, keepdims=True)
        want = mass[rod] * robot.gravity * e[..., 2]
        diff = jl.rod_axial[..., r, 1] - jl.rod_axial[..., r, 0]
        np.testing.assert_allclose(diff, want, atol=1e-9 * np.abs(jl.rod_axial).max())


def test_drive_loop_transmission_angle_is_the_folded_elbow_angle():
    robot = ROBOTS['full']
    q, qd, qdd = _rest(robot, 50, seed=6)
    jl = pt.joint_loads(robot, q, qd, qdd)
    k = jl.loop_names.index('drive_link-forearm')
    np.testing.assert_allclose(
        jl.transmission_angle[..., k], np.arcsin(np.abs(np.sin(q[:, 2] - q[:, 1]))), atol=1e-12
    )


def test_pins_carry_no_out_of_plane_force_and_no_moment():
    robot = ROBOTS['full']
    q, qd, qdd = random_states(robot, 50, seed=7)
    jl = pt.joint_loads(robot, q, qd, qdd)
    pins = [i for i, k in enumerate(jl.kinds) if k == 'pin']
    assert len(pins) == len(jl.loop_names) == 3
    scale = np.abs(jl.force).max()
    assert np.max(np.abs(jl.axial[..., pins])) <= 1e-12 * scale
    assert np.max(np.abs(jl.moment[..., pins, :])) == 0.0


def test_pin_force_grows_without_bound_as_the_drive_parallelogram_closes():
    robot = ROBOTS['full']
    lim = robot.limits
    q2 = 1.2
    elbow = np.linspace(-0.5 * np.pi, -np.pi + 1e-3, 40)  # toward a folded elbow
    q = np.stack(
        [np.zeros_like(elbow), np.full_like(elbow, q2), q2 + elbow, np.zeros_like(elbow)], -1
    )
    z = np.zeros_like(q)
    jl = pt.joint_loads(robot, q, z, z)
    k = jl.names.index('drive_link-forearm')
    force = jl.radial[:, k]
    mu = jl.transmission_angle[:, jl.loop_names.index('drive_link-forearm')]
    assert mu[-1] < 2e-3 and force[-1] > 50.0 * force[0]
    # the lever of the pin force about the elbow shrinks as sin(mu): force * sin(mu) is bounded
    assert np.max(force * np.sin(mu)) < 2.0 * np.max(force[:5] * np.sin(mu[:5]))
    assert lim.elbow_lower > elbow[-1]  # the limit keeps the robot away from it


def test_joint_loads_broadcast_and_shape_errors():
    robot = ROBOTS['full']
    q, qd, qdd = random_states(robot, 6, seed=8)
    whole = pt.joint_loads(robot, q.reshape(2, 3, 4), qd.reshape(2, 3, 4), qdd.reshape(2, 3, 4))
    row = pt.joint_loads(robot, q[4], qd[4], qdd[4])
    n = len(hinge_names(robot))
    assert whole.force.shape == (2, 3, n, 3) and row.force.shape == (n, 3)
    np.testing.assert_allclose(whole.force[1, 1], row.force, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(whole.rod_axial[1, 1], row.rod_axial, rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match=r'shape \(\.\.\., 4\), got \(3,\)'):
        pt.joint_loads(robot, q[0, :3], qd[0], qdd[0])


def test_slewing_bearing_loads_at_rest():
    robot = ROBOTS['full']
    q, qd, qdd = _rest(robot, 10, seed=9)
    w = pt.base_wrench(robot, q, qd, qdd)
    b = pt.slewing_bearing_loads(w)
    np.testing.assert_allclose(b.axial, _body_masses(robot).sum() * robot.gravity, rtol=1e-12)
    np.testing.assert_allclose(b.tilting, np.hypot(w.moment[:, 0], w.moment[:, 1]))
    assert np.max(np.abs(b.radial)) <= 1e-9 * b.axial.max()
    assert np.max(np.abs(b.yaw)) <= 1e-9 * b.tilting.max()


# ----------------------------------------------------------------------------- full payload
def test_make_payload_validates_with_the_field_named():
    with pytest.raises(ValueError, match='payload mass must be finite and >= 0 kg, got -1'):
        pt.make_payload(-1)
    with pytest.raises(ValueError, match=r'Expected payload com of shape \(3,\), got \(2,\)'):
        pt.make_payload(1.0, [0.0, 0.0])
    with pytest.raises(ValueError, match='triangle inequality'):
        pt.make_payload(1.0, inertia=[1.0, 1.0, 3.0])
    with pytest.raises(ValueError, match='positive semi-definite'):
        pt.make_payload(1.0, inertia=[-1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match='finite'):
        pt.make_payload(1.0, [0.0, 0.0, np.nan])
    p = pt.payload_from_moments(5.0, [0, 0, -0.1], 2.0, 0.1, 0.2, 3.0, 0.3, 4.0)
    np.testing.assert_array_equal(p.inertia, p.inertia.T)
    assert p.inertia[0, 2] == 0.2 and p.inertia[1, 2] == 0.3


def test_vertical_com_offset_costs_nothing_when_the_tool_only_translates():
    # The levelling linkage keeps the flange level and the standard cycle holds the yaw: the
    # payload translates with the TCP, so a COM below the TCP moves exactly as the TCP does.
    robot = ROBOTS['full']
    low = robot.with_payload(com=[0.0, 0.0, -0.5])
    for traj, _ in load_spectra.cycle_legs(robot, samples=50)[:3]:
        a = pt.inverse_dynamics(robot, traj.q, traj.qd, traj.qdd).total
        b = pt.inverse_dynamics(low, traj.q, traj.qd, traj.qdd).total
        np.testing.assert_allclose(b, a, atol=1e-9 * np.abs(a).max())


def test_horizontal_com_offset_is_carried_by_the_levelling_rods_not_motors_2_3():
    # The flange translates (kept level): the offset's moment m g d reaches the turret through
    # the levelling rods, so the pitch motors do not feel it at rest but the rods do.
    robot = ROBOTS['full']
    q, qd, qdd = _rest(robot, 20, seed=10)
    d = 0.4
    off = robot.with_payload(com=[d, 0.0, 0.0])
    np.testing.assert_allclose(
        pt.inverse_dynamics(off, q, qd, qdd).total,
        pt.inverse_dynamics(robot, q, qd, qdd).total,
        atol=1e-8,
    )
    a, b = pt.joint_loads(robot, q, qd, qdd), pt.joint_loads(off, q, qd, qdd)
    # moment of the extra rod forces about the wrist = the offset's weight moment
    wrist = a.names.index('forearm-wrist_housing')
    pin = a.names.index('upper_levelling_rod-wrist_housing')
    lever = a.point[:, pin] - a.point[:, wrist]
    e_t = np.stack([-np.sin(q[:, 0]), np.cos(q[:, 0]), np.zeros(len(q))], -1)
    extra = np.einsum('ni,ni->n', np.cross(lever, b.force[:, pin] - a.force[:, pin]), e_t)
    arm = d * np.cos(q[:, 3])  # radial part of the offset (tool yaw q1 + q4 - q1)
    # weight m g at arm along e_r: moment about e_t is +m g arm (e_r x -e_z = +e_t)
    np.testing.assert_allclose(
        extra, -robot.payload_mass * robot.gravity * arm, rtol=1e-9, atol=1e-9
    )


def test_max_payload_with_a_com_offset_binds_exactly():
    robot = ROBOTS['full']
    q, qd, qdd = random_states(robot, 1, seed=11)
    q, qd, qdd = q[0], qd[0], qdd[0]
    shape = pt.make_payload(0.0, [0.4, 0.1, -0.2], [5.0, 5.0, 8.0])
    res = engineering.max_payload(robot, q, qd, qdd, payload=shape)
    point = engineering.max_payload(robot, q, qd, qdd)
    assert res.feasible and res.mass != point.mass
    shaped = robot.with_payload(com=shape.com, inertia=shape.inertia)
    tau = pt.inverse_dynamics(shaped, q, qd, qdd, payload_mass=res.mass).total
    margin = robot.limits.effort - np.abs(tau)
    assert abs(margin[res.joint]) <= 1e-9 * robot.limits.effort[res.joint]
    over = pt.inverse_dynamics(shaped, q, qd, qdd, payload_mass=1.01 * res.mass).total
    assert np.abs(over[res.joint]) > robot.limits.effort[res.joint]


def test_fastest_move_with_a_full_payload_touches_a_limit():
    robot = ROBOTS['full']
    start, goal = [1.8, -1.0, 1.0], [1.8, 1.0, 1.0]  # a swing: the waist binds
    point = engineering.fastest_duration(robot, start, goal, payload_mass=OFFSET_PAYLOAD.mass)
    off = engineering.fastest_duration(robot, start, goal, payload=OFFSET_PAYLOAD)
    assert abs(off.check_margin) <= 1e-6
    shorter = pt.linear_move_at(
        robot,
        start,
        goal,
        0.99 * off.duration,
        np.linspace(0, 0.99 * off.duration, 2001),
        check_limits=False,
    )
    heavy = robot.with_payload(*OFFSET_PAYLOAD)
    tau = pt.inverse_dynamics(heavy, shorter.q, shorter.qd, shorter.qdd).total
    over_torque = np.any(np.abs(tau) > robot.limits.effort)
    over_speed = np.any(np.abs(shorter.qd) > robot.limits.velocity)
    assert over_torque or over_speed
    assert off.duration > point.duration  # the offset adds waist inertia on the swing
