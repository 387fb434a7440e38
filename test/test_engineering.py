"""Drive train, motor sizing, max payload, fastest move, cycle time, tracking simulation."""

import json

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.design import engineering as eng

ROBOT = pt.load_robot()
DRIVE = ROBOT.drive
START, GOAL = [1.8, 0.0, 0.8], [1.8, 0.0, 1.5]


def states(seed, n=100):
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(0.6, 2.3, n),
            rng.uniform(-1.4, 0.6, n),
            rng.uniform(-3, 3, n),
        ]
    )
    return q, rng.normal(size=(n, 4)), rng.normal(scale=3.0, size=(n, 4))


def test_drive_is_off_by_default_rigid_results_unchanged():
    q, qd, qdd = states(1)
    eff = drive_torques(ROBOT, q, qd, qdd)
    rigid = pt.inverse_dynamics(ROBOT, q, qd, qdd)
    np.testing.assert_array_equal(eff.rigid.total, rigid.total)
    np.testing.assert_allclose(
        eff.inertial - rigid.inertial, DRIVE.gear_ratio**2 * DRIVE.rotor_inertia * qdd, rtol=1e-12
    )


def test_motor_side_is_joint_side_over_ratio_plus_rotor_terms():
    q, qd, qdd = states(2)
    eff = drive_torques(ROBOT, q, qd, qdd)
    N = DRIVE.gear_ratio
    expect = (eff.rigid.total + eff.friction) / N + DRIVE.rotor_inertia * N * qdd
    np.testing.assert_allclose(eff.motor, expect, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(eff.motor_speed, N * qd)


def test_power_in_equals_power_out_plus_friction_loss():
    """tau_m w_m = d/dt (E_arm + E_rotors) + friction loss, and the loss is never negative."""
    q, qd, qdd = states(3)
    eff = drive_torques(ROBOT, q, qd, qdd)
    power_in = np.sum(eff.motor * eff.motor_speed, axis=-1)

    def stored(q, qd):
        e = pt.energy(ROBOT, q, qd)
        rotor = 0.5 * np.sum(DRIVE.rotor_inertia * (DRIVE.gear_ratio * qd) ** 2, axis=-1)
        return e.kinetic + e.potential + rotor

    h = 1e-5
    dE = (
        stored(q + h * qd + 0.5 * h * h * qdd, qd + h * qdd)
        - stored(q - h * qd + 0.5 * h * h * qdd, qd - h * qdd)
    ) / (2 * h)
    loss = np.sum(eff.friction * qd, axis=-1)
    assert np.all(loss >= 0.0)
    scale = np.sum(np.abs(eff.motor * eff.motor_speed), axis=-1)
    assert np.max(np.abs(power_in - dE - loss) / scale) < 1e-6


def test_friction_is_continuous_through_zero_speed():
    q = np.tile([0.0, 1.2, -0.4, 0.0], (3, 1))
    qd = np.array([[-1e-9] * 4, [0.0] * 4, [1e-9] * 4])
    f = drive_torques(ROBOT, q, qd, np.zeros_like(q)).friction
    assert np.max(np.abs(f)) < 1e-4


def test_motor_sizing_figures_from_the_torques():
    traj = pt.plan_linear_move(ROBOT, START, GOAL, 1.0, dt=0.002)
    s = eng.motor_sizing(ROBOT, traj.t, traj.q, traj.qd, traj.qdd)
    eff = drive_torques(ROBOT, traj.q, traj.qd, traj.qdd)
    np.testing.assert_allclose(s.peak_torque_motor, np.max(np.abs(eff.motor), axis=0))
    np.testing.assert_allclose(
        s.margin_motor_peak, 1 - s.peak_torque_motor / DRIVE.motor_peak_torque
    )
    # a constant torque has RMS equal to itself: check the integrator on a flat signal
    flat = eng.motor_sizing(
        ROBOT,
        traj.t,
        traj.q[:1].repeat(len(traj.t), 0),
        np.zeros_like(traj.q),
        np.zeros_like(traj.q),
    )
    np.testing.assert_allclose(flat.rms_torque_joint, flat.peak_torque_joint, rtol=1e-12)
    # motoring energy >= net energy, and net = change of stored energy + friction loss
    assert np.all(s.energy_motoring >= s.energy_net - 1e-9)


def test_max_payload_binds_exactly_and_one_percent_more_violates():
    q = np.array([0.0, 1.3, -0.8, 0.0])
    res = eng.max_payload(ROBOT, q)
    assert res.feasible and np.isfinite(res.mass)
    tau = pt.gravity_torque(ROBOT, q, payload_mass=res.mass)
    assert abs(tau[res.joint]) == pytest.approx(ROBOT.limits.effort[res.joint], rel=1e-12)
    assert np.all(np.abs(tau) <= ROBOT.limits.effort * (1 + 1e-12))
    over = pt.gravity_torque(ROBOT, q, payload_mass=1.01 * res.mass)
    assert np.any(np.abs(over) > ROBOT.limits.effort)


def test_max_payload_along_a_move():
    traj = pt.plan_linear_move(ROBOT, START, GOAL, 1.0, dt=0.002)
    res = eng.max_payload_along(ROBOT, traj)
    tau = pt.inverse_dynamics(ROBOT, traj.q, traj.qd, traj.qdd, payload_mass=res.mass).total
    assert np.max(np.abs(tau) / ROBOT.limits.effort) == pytest.approx(1.0, rel=1e-12)
    tau = pt.inverse_dynamics(ROBOT, traj.q, traj.qd, traj.qdd, payload_mass=1.01 * res.mass).total
    assert np.max(np.abs(tau) / ROBOT.limits.effort) > 1.0
    static = eng.max_payload(ROBOT, traj.q[0])
    assert res.mass < static.mass  # accelerating costs payload


@pytest.mark.parametrize('drive', [False, True])
@pytest.mark.parametrize('payload', [0.0, 300.0])
def test_fastest_duration_touches_a_limit_and_shorter_violates(drive, payload):
    res = eng.fastest_duration(ROBOT, START, GOAL, payload_mass=payload, drive=drive)
    samples = np.linspace(0.0, 1.0, 2001)

    def worst(T):
        traj = pt.linear_move_at(ROBOT, START, GOAL, T, samples * T, check_limits=False)
        tau = (
            drive_torques(ROBOT, traj.q, traj.qd, traj.qdd, payload).total
            if drive
            else pt.inverse_dynamics(ROBOT, traj.q, traj.qd, traj.qdd, payload).total
        )
        use = np.max(np.abs(tau) / ROBOT.limits.effort)
        speed = np.max(np.abs(traj.qd) / ROBOT.limits.velocity)
        if drive:
            speed = max(speed, np.max(np.abs(traj.qd * DRIVE.gear_ratio) / DRIVE.motor_max_speed))
        return max(use, speed)

    assert worst(res.duration) == pytest.approx(1.0, abs=1e-9)
    assert worst(0.99 * res.duration) > 1.0
    assert res.check_margin >= -1e-9


def test_fastest_duration_infeasible_path_raises():
    with pytest.raises(pt.PlanningError, match='leaves the joint limits: joint_2'):
        eng.fastest_duration(ROBOT, START, [3.0, 0.0, 0.8])
    with pytest.raises(pt.PlanningError, match='out of reach'):
        eng.fastest_duration(ROBOT, START, [4.5, 0.0, 0.8])


def test_cycle_is_the_sum_of_its_fastest_segments():
    res = eng.cycle_time(ROBOT, payload_mass=300.0, dwell=0.25)
    assert len(res.segments) == 6
    a, b, mass, dur = res.segments[1]
    assert mass == 300.0
    assert dur == pytest.approx(eng.fastest_duration(ROBOT, a, b, payload_mass=300.0).duration)
    assert res.total == pytest.approx(sum(s[3] for s in res.segments) + 0.5)
    assert res.cycles_per_hour == pytest.approx(3600.0 / res.total)
    assert eng.cycle_time(ROBOT, payload_mass=0.0).cycles_per_hour > res.cycles_per_hour


def test_simulation_with_exact_feedforward_tracks_to_integration_error():
    kw = dict(kp=4e5, kd=2.4e4, dt=2e-3)
    exact = eng.simulate_tracking(ROBOT, START, GOAL, 1.0, **kw)
    assert np.max(np.abs(exact.error)) < 1e-6
    pd_only = eng.simulate_tracking(ROBOT, START, GOAL, 1.0, feedforward=False, **kw)
    assert np.max(np.abs(pd_only.error)) > 1e-3  # PD alone sags under gravity and inertia
    halved = eng.simulate_tracking(ROBOT, START, GOAL, 1.0, **dict(kw, dt=1e-3))
    assert (
        np.max(np.abs(halved.error)) < np.max(np.abs(exact.error))
        or np.max(np.abs(exact.error)) < 1e-9
    )


def test_simulation_from_a_perturbed_start_converges():
    sim = eng.simulate_tracking(
        ROBOT, START, GOAL, 1.0, kp=4e5, kd=2.4e4, q0_offset=[0.0, 0.01, -0.01, 0.0], dt=2e-3
    )
    assert np.max(np.abs(sim.error[0])) == pytest.approx(0.01)
    assert np.max(np.abs(sim.error[-1])) < 1e-4


def test_robot_without_drive_section_says_so(tmp_path):
    import yaml

    raw = yaml.safe_load(pt.default_config_path().read_text())
    raw.pop('drive')
    path = tmp_path / 'nodrive.yaml'
    path.write_text(yaml.safe_dump(raw))
    robot = pt.load_robot(path)
    with pytest.raises(ValueError, match='no `drive:` section'):
        drive_torques(robot, np.zeros(4), np.zeros(4), np.zeros(4))


def test_recorded_trajectory_csv_round_trip(tmp_path, capsys):
    path = tmp_path / 'move.csv'
    assert (
        main(
            [
                'move',
                '--start',
                '1.8',
                '0',
                '0.8',
                '--goal',
                '1.8',
                '0',
                '1.5',
                '--duration',
                '1.0',
                '--dt',
                '0.002',
                '--csv',
                str(path),
            ]
        )
        == 0
    )
    t, q, qd, qdd = eng.read_trajectory_csv(path, ROBOT.joint_names)
    traj = pt.plan_linear_move(ROBOT, START, GOAL, 1.0, dt=0.002)
    np.testing.assert_allclose(q, traj.q)
    np.testing.assert_allclose(qdd, traj.qdd)
    # positions only: rates from the spline agree with the analytic ones inside the move
    import csv

    rows = list(csv.reader(open(path)))
    keep = [i for i, h in enumerate(rows[0]) if h == 't' or h.startswith('q_')]
    short = tmp_path / 'positions.csv'
    with open(short, 'w', newline='') as fh:
        csv.writer(fh).writerows([[r[i] for i in keep] for r in rows])
    _, _, qd_s, _ = eng.read_trajectory_csv(short, ROBOT.joint_names)
    np.testing.assert_allclose(qd_s[5:-5], traj.qd[5:-5], atol=1e-4)


def test_cli_engineering_subcommands(capsys, tmp_path):
    move = ['--start', '1.8', '0', '0.8', '--goal', '1.8', '0', '1.5']
    assert (
        main(
            [
                'size',
                *move,
                '--duration',
                '1.0',
                '--dt',
                '0.005',
                '--csv',
                str(tmp_path / 's.csv'),
                '--plot',
                str(tmp_path / 's.png'),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert 'margin motor peak' in out and (tmp_path / 's.png').stat().st_size > 10_000
    assert main(['max-payload', '--q', '0', '1.3', '-0.8', '0', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['mass'] == pytest.approx(
        eng.max_payload(ROBOT, [0, 1.3, -0.8, 0]).mass
    )
    assert main(['max-payload', *move, '--duration', '1.0']) == 0
    assert 'along the move' in capsys.readouterr().out
    assert main(['fastest', *move, '--payload', '300', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['duration'] == pytest.approx(
        eng.fastest_duration(ROBOT, START, GOAL, payload_mass=300).duration
    )
    assert main(['cycle', '--payload', '300']) == 0
    assert 'cycles per hour' in capsys.readouterr().out
    assert (
        main(
            [
                'simulate',
                *move,
                '--duration',
                '1.0',
                '--dt',
                '0.004',
                '--plot',
                str(tmp_path / 'sim.png'),
            ]
        )
        == 0
    )
    assert 'PD only' in capsys.readouterr().out
    assert main(['size']) == 2
    assert (
        main(
            [
                'torque',
                '--q',
                '0',
                '1.3',
                '-0.8',
                '0',
                '--qd',
                '0',
                '0.5',
                '0',
                '0',
                '--drive',
                '--json',
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    expect = drive_torques(ROBOT, [0, 1.3, -0.8, 0], [0, 0.5, 0, 0], np.zeros(4))
    np.testing.assert_allclose(out['motor'], expect.motor)
