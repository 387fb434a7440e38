"""The simulated cell's plant: a MuJoCo truth robot that behaves as the drive model says it should.

Every expectation comes from the core, never from the plant: the drive model's torques at the
measured states (:func:`pt1300_dynamics.core.drive.drive_torques`), the gravity torque with a
payload (:func:`pt1300_dynamics.gravity_torque`), the Jacobian's ``J^T F``
(:func:`pt1300_dynamics.jacobian`), the truth robot's Coulomb levels. The truth robot is the
packaged YAML perturbed by 10-40 % (:func:`pt1300_dynamics.sim.truth.perturbed_config`); where a
static torque must be read off exactly its Coulomb friction is set to zero (stiction makes any
torque inside ``gravity +- F_c`` a holding torque).
"""

import time

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.core.model import build_robot
from pt1300_dynamics.sim.plant import PERIOD, START_POSE, Plant
from pt1300_dynamics.sim.truth import perturbed_config, truth_robot

NOMINAL = pt.load_robot()
SEED = 11
MOVE = ([1.8, -0.5, 0.8, -0.6], [1.5, 0.9, 1.4, 0.8], 1.2)  # start, goal, s: every joint moves
OFFSET_PAYLOAD = pt.make_payload(
    250.0, [0.1, -0.05, -0.3], [[12.0, 1.0, -0.5], [1.0, 15.0, 0.8], [-0.5, 0.8, 20.0]]
)


@pytest.fixture(scope='module')
def truth():
    return truth_robot(NOMINAL, seed=SEED)


@pytest.fixture(scope='module')
def frictionless(truth):
    """The truth robot without Coulomb friction: a static torque is then one number."""
    raw = perturbed_config(NOMINAL, seed=SEED)
    raw['drive']['coulomb'] = [0.0] * 4
    return build_robot(raw, model=None, source='truth robot without Coulomb friction')


def pd_gains(robot, q, bandwidth):
    """``Kp = w^2 m_jj``, ``Kd = 2 w m_jj`` on the nominal diagonal inertia with the rotors."""
    d = robot.drive
    m = np.diag(pt.mass_matrix(robot, q)) + d.gear_ratio**2 * d.rotor_inertia
    return bandwidth**2 * m, 2.0 * bandwidth * m


def hold(plant, q_ref, tau_ff, seconds, bandwidth=2 * np.pi * 10):
    """PD about ``q_ref`` plus a constant feedforward for ``seconds``; the last state."""
    kp, kd = pd_gains(NOMINAL, q_ref, bandwidth)
    s = plant.state()
    for _ in range(round(seconds / plant.period)):
        s = plant.step(tau_ff + kp * (q_ref - s.position) - kd * s.velocity)
    return s


@pytest.fixture(scope='module')
def tracked_move(truth):
    """The plant under PD + nominal feedforward along MOVE, payload set at run time; per period."""
    nominal = NOMINAL.with_payload(*OFFSET_PAYLOAD)
    traj = pt.plan_linear_move(nominal, MOVE[0], MOVE[1], MOVE[2], dt=PERIOD)
    plant = Plant(truth, traj.q[0], payload_mass=0.0)
    plant.set_payload(*OFFSET_PAYLOAD)  # pick: the move carries it
    hold(plant, traj.q[0], pt.gravity_torque(nominal, traj.q[0]), 0.2)
    ff = drive_torques(nominal, traj.q, traj.qd, traj.qdd).total
    kp, kd = pd_gains(NOMINAL, traj.q[0], 2 * np.pi * 5)
    n = len(traj.t)
    t, q, qd, effort = (
        np.empty(n + 1),
        np.empty((n + 1, 4)),
        np.empty((n + 1, 4)),
        np.empty((n + 1, 4)),
    )
    loop = np.empty(n + 1)
    s = plant.state()
    t[0], q[0], qd[0], effort[0], loop[0] = *s, plant.loop_error()
    wall = 0.0
    for k in range(n):
        tau = ff[k] + kp * (traj.q[k] - s.position) + kd * (traj.qd[k] - s.velocity)
        start = time.perf_counter()
        s = plant.step(tau)
        wall += time.perf_counter() - start
        t[k + 1], q[k + 1], qd[k + 1], effort[k + 1] = s
        loop[k + 1] = plant.loop_error()
    return dict(plant=plant, traj=traj, t=t, q=q, qd=qd, effort=effort, loop=loop, wall=wall)


def test_measured_effort_equals_the_truth_drive_model_in_motion(tracked_move):
    # effort[k+1] acted over (t_k, t_k+1]: compare it with the drive model at the period's middle,
    # the acceleration the period's mean (finite difference of the measured velocities).
    m = tracked_move
    dt = np.diff(m['t'])
    q_mid = 0.5 * (m['q'][1:] + m['q'][:-1])
    qd_mid = 0.5 * (m['qd'][1:] + m['qd'][:-1])
    qdd = np.diff(m['qd'], axis=0) / dt[:, None]
    model = drive_torques(m['plant'].robot, q_mid, qd_mid, qdd).total
    band = m['plant'].robot.drive.friction_band
    moving = np.all(np.abs(qd_mid) > 10.0 * band, axis=1)  # tanh(10) = sign to 4e-9
    assert moving.sum() > 400
    err = np.abs(m['effort'][1:] - model)[moving]
    peak = np.max(np.abs(m['effort'][1:]), axis=0)
    print(f'effort - drive model: max {err.max(axis=0)} N*m, {err.max(axis=0) / peak} of peak')
    assert np.all(err.max(axis=0) <= 1e-3 * peak)


def test_the_same_comparison_fails_against_the_nominal_model(tracked_move):
    # The identity above has teeth: the packaged YAML is not the robot that was simulated.
    m = tracked_move
    q_mid = 0.5 * (m['q'][1:] + m['q'][:-1])
    qd_mid = 0.5 * (m['qd'][1:] + m['qd'][:-1])
    qdd = np.diff(m['qd'], axis=0) / np.diff(m['t'])[:, None]
    nominal = NOMINAL.with_payload(*OFFSET_PAYLOAD)
    model = drive_torques(nominal, q_mid, qd_mid, qdd).total
    peak = np.max(np.abs(m['effort'][1:]), axis=0)
    assert np.max(np.abs(m['effort'][1:] - model)[:, :3] / peak[:3]) > 0.02


def test_loop_closure_error_stays_below_a_micrometre_over_a_move(tracked_move):
    print(f'largest loop-closure gap over the move: {tracked_move["loop"].max():.2e} m')
    assert tracked_move['loop'].max() < 1e-6


def test_lockstep_move_reaches_its_goal_and_reports_its_speed(tracked_move):
    m = tracked_move
    n = len(m['traj'].t)
    sim = m['t'][-1] - m['t'][0]
    print(f'{n} periods of {PERIOD * 1e3} ms: {sim:.3f} s simulated in {m["wall"]:.3f} s of wall')
    print(f'time, real-time factor {sim / m["wall"]:.1f}')
    assert sim == pytest.approx(n * PERIOD, abs=1e-12)
    tcp = pt.forward_kinematics(m['plant'].robot, m['q'][-1])
    assert np.max(np.abs(tcp[:3] - MOVE[1][:3])) < 5e-3  # m, under 5 Hz PD with the wrong model


def test_plant_starts_at_rest_at_the_paper_start_pose_with_the_loops_loaded(truth):
    plant = Plant(truth)
    s0 = plant.state()
    assert s0.time == 0.0
    np.testing.assert_allclose(pt.forward_kinematics(truth, s0.position), START_POSE, atol=1e-9)
    np.testing.assert_array_equal(s0.velocity, 0.0)
    for _ in range(200):
        s = plant.advance()
    assert np.max(np.abs(s.position - s0.position)) < 1e-9
    assert np.max(np.abs(s.velocity)) < 1e-8
    assert plant.loop_error() < 1e-7


def test_stiction_holds_below_the_breakaway_torque_and_slides_above_it(truth):
    plant0 = Plant(truth)
    q0 = plant0.state().position
    g = pt.gravity_torque(truth, q0)
    fc = truth.drive.coulomb
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    moved = {}
    for frac in (0.9, 1.2):
        plant = Plant(truth, q0)
        for _ in range(500):
            s = plant.step(g + frac * sign * fc)
        moved[frac] = s.position - q0
    print(f'0.9 F_c: moved {moved[0.9]} rad; 1.2 F_c: {moved[1.2]} rad in 0.5 s')
    assert np.max(np.abs(moved[0.9])) < 1e-7
    assert np.all(sign * moved[1.2] > 1e-4)


def test_payload_change_changes_the_holding_torque_by_the_gravity_torque_of_the_payload(
    frictionless,
):
    plant = Plant(frictionless, payload_mass=0.0)
    q0 = plant.state().position
    ff = plant.command
    empty = hold(plant, q0, ff, 0.6)
    plant.set_payload(*OFFSET_PAYLOAD)
    loaded = hold(plant, q0, ff, 0.6)
    expected = pt.gravity_torque(plant.robot, loaded.position, payload_mass=OFFSET_PAYLOAD.mass)
    expected -= pt.gravity_torque(plant.robot, empty.position, payload_mass=0.0)
    change = loaded.effort - empty.effort
    print(f'holding torque change {change} N*m, gravity torque of the payload {expected} N*m')
    print(f'difference {change - expected} N*m')
    assert np.max(np.abs(change - expected)) < 1e-4 * np.max(np.abs(expected))
    plant.set_payload(0.0)  # place: back to the empty arm's torque
    placed = hold(plant, q0, ff, 0.6)
    np.testing.assert_allclose(placed.effort, empty.effort, atol=1e-4 * np.max(np.abs(expected)))


def test_torque_step_after_a_payload_change_accelerates_as_the_core_mass_matrix_says(
    frictionless,
):
    # The payload's mass, COM and inertia set at run time, the rotors' N^2 J_m: extra torque
    # dtau for t changes the velocity by t M^-1 (dtau - B v). A twin plant without dtau cancels
    # the rest; five periods, so that the soft loops' sub-millisecond lag does not count.
    d = frictionless.drive
    plants = [Plant(frictionless, payload_mass=0.0) for _ in range(2)]
    for plant in plants:
        plant.set_payload(*OFFSET_PAYLOAD)
        q0 = plant.state().position
        hold(plant, q0, pt.gravity_torque(plant.robot, q0), 0.3)
    q = plants[0].state().position
    dtau = np.array([300.0, 500.0, -400.0, 50.0])
    pushed = plants[0].step(plants[0].command + dtau, duration=5 * PERIOD).velocity
    free = plants[1].step(plants[1].command, duration=5 * PERIOD).velocity
    M = pt.mass_matrix(plants[0].robot, q) + np.diag(d.gear_ratio**2 * d.rotor_inertia)
    viscous = d.viscous * (pushed - free) / 2.0  # at the mean velocity of a constant acceleration
    expected = 5 * PERIOD * np.linalg.solve(M, dtau - viscous)
    print(f'velocity change {pushed - free} rad/s, t M^-1 (dtau - B v) {expected} rad/s')
    np.testing.assert_allclose(pushed - free, expected, rtol=2e-4)


def test_constant_push_at_tool0_changes_the_holding_torque_by_minus_j_transpose_f(frictionless):
    # The payload's COM is off tool0, so a push handed to MuJoCo at the COM without the moment
    # shift would show. J rows 0-2 map qd to the TCP's velocity (force), row 3 to the yaw rate
    # (moment about z); moments about x and y go into the levelling linkage, not the motors.
    plant = Plant(frictionless, payload_mass=OFFSET_PAYLOAD.mass)
    plant.set_payload(*OFFSET_PAYLOAD)
    q0 = plant.state().position
    ff = pt.gravity_torque(plant.robot, q0)
    before = hold(plant, q0, ff, 0.3)
    force, moment = np.array([400.0, -300.0, -800.0]), np.array([60.0, -90.0, 120.0])
    start = plant.apply_wrench(force, moment, duration=1.0)
    assert start == pytest.approx(before.time)
    pushed = hold(plant, q0, ff, 0.6)
    J = pt.jacobian(plant.robot, pushed.position)
    external = J[:3].T @ force + J[3] * moment[2]
    expected = (
        pt.gravity_torque(plant.robot, pushed.position)
        - pt.gravity_torque(plant.robot, before.position)
        - external
    )
    change = pushed.effort - before.effort
    print(f'holding torque change {change} N*m, -J^T F {-external} N*m')
    print(f'difference from -J^T F plus the gravity change {change - expected} N*m')
    assert np.max(np.abs(change - expected)) < 1e-4 * np.max(np.abs(external))


def test_push_acts_from_the_reported_sim_time_for_its_duration(frictionless):
    # Substep by substep, under a constant holding torque: the push's acceleration shows exactly
    # on the substeps [start, start + duration), rounded up to the 0.25 ms grid.
    plant = Plant(frictionless)
    h = plant.timestep
    plant.advance(0.01)
    start = plant.apply_wrench([0.0, 0.0, -2000.0], [0.0, 0.0, 0.0], 0.05, start=0.0203)
    assert start == pytest.approx(0.0205)
    t, qdd = [], []
    v = plant.state().velocity
    while plant.time < 0.09:
        t.append(plant.time)
        s = plant.advance(h)
        qdd.append(np.max(np.abs(s.velocity - v)) / h)
        v = s.velocity
    t, qdd = np.array(t), np.array(qdd)
    pushed = qdd > 0.1  # rad/s^2: the push gives ~1, the drift after it ~0.01
    print(f'pushed from {t[pushed][0]} s to {t[pushed][-1] + h} s; qdd {qdd[pushed].min()} ..')
    assert t[pushed][0] == pytest.approx(start)
    assert t[pushed][-1] + h == pytest.approx(start + 0.05)
    assert np.all(pushed[(t >= start - h / 2) & (t < start + 0.05 - h / 2)])


def test_effort_command_is_clamped_to_the_joint_limits_as_the_drive_does(truth):
    plant, clamped = Plant(truth), Plant(truth)
    limit = truth.limits.effort
    tau = np.array([2.0, -3.0, 1.5, -10.0]) * limit
    for _ in range(20):
        s = plant.step(tau)
        c = clamped.step(np.sign(tau) * limit)
    np.testing.assert_array_equal(s.effort, np.sign(tau) * limit)
    np.testing.assert_array_equal(s.position, c.position)


def test_torque_noise_is_seeded_has_its_standard_deviation_and_leaves_the_physics_alone(truth):
    sigma = np.array([5.0, 10.0, 10.0, 1.0])
    runs = [Plant(truth, torque_noise=sigma, noise_seed=seed) for seed in (3, 3, 4)]
    quiet = Plant(truth)
    effort = np.empty((3, 2000, 4))
    for k in range(2000):
        for i, plant in enumerate(runs):
            effort[i, k] = plant.advance().effort
        s = quiet.advance()
    np.testing.assert_array_equal(effort[0], effort[1])
    assert not np.allclose(effort[0], effort[2])
    noise = effort[0] - quiet.command
    np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.1)
    np.testing.assert_array_equal(runs[0].state().position, s.position)


def test_perturbed_config_changes_every_parameter_by_10_to_40_percent_reproducibly():
    raw = perturbed_config(NOMINAL, seed=5)
    assert raw == perturbed_config(NOMINAL.raw_config(), seed=5)
    assert raw != perturbed_config(NOMINAL, seed=6)
    robot = build_robot(raw, model=None, source='perturbed')
    for nominal, body in zip(NOMINAL.bodies, robot.bodies, strict=True):
        assert 0.1 - 1e-12 <= abs(body.mass / nominal.mass - 1.0) <= 0.4 + 1e-12
        trace = np.trace(body.inertia) / np.trace(nominal.inertia)
        assert 0.6 - 1e-12 <= trace <= 1.4 + 1e-12
        assert np.all(np.linalg.eigvalsh(body.inertia) > 0.0)
    for key in ('viscous', 'coulomb', 'rotor_inertia'):
        ratio = np.abs(getattr(robot.drive, key) / getattr(NOMINAL.drive, key) - 1.0)
        assert np.all((ratio >= 0.1 - 1e-12) & (ratio <= 0.4 + 1e-12))
    assert robot.geometry == NOMINAL.geometry
    np.testing.assert_array_equal(robot.drive.gear_ratio, NOMINAL.drive.gear_ratio)
    assert robot.payload_mass == NOMINAL.payload_mass
