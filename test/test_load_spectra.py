"""Load spectra, the load diagram, the joint-space move and the CLI subcommands."""

import csv
import json

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics import cli
from pt1300_dynamics.core.motion import plan_joint_move
from pt1300_dynamics.design import engineering, load_spectra

ROBOT = pt.load_robot()


@pytest.fixture(scope='module')
def diagram():
    return load_spectra.load_diagram(ROBOT, offsets=[0.0, 0.3], inertias=[0.0, 150.0], directions=4)


def test_spectrum_of_a_held_pose_is_that_state():
    q = pt.inverse_kinematics(ROBOT, [2.0, 0.5, 1.0, 0.0]).q
    t = np.linspace(0.0, 2.0, 5)
    z = np.zeros((5, 4))
    spec = load_spectra.load_spectrum(ROBOT, t, np.tile(q, (5, 1)), z, z)
    names, _, values = load_spectra.load_channels(ROBOT, q[None], z[:1], z[:1])
    assert spec.channels == names
    np.testing.assert_allclose(spec.peak, np.abs(values[0]), rtol=1e-12)
    np.testing.assert_allclose(spec.rms, np.abs(values[0]), rtol=1e-12)
    np.testing.assert_array_equal(spec.minimum, spec.maximum)


def test_cycle_spectrum_foundation_yaw_torque_is_the_waist_torque():
    legs = load_spectra.cycle_legs(ROBOT, samples=80)
    spec = load_spectra.cycle_load_spectrum(ROBOT, samples=80)
    tau1 = np.concatenate(
        [pt.inverse_dynamics(r, tr.q, tr.qd, tr.qdd).total[:, 0] for tr, r in legs]
    )
    k = spec.channels.index('foundation yaw torque')
    np.testing.assert_allclose(spec.values[:, k], -tau1, atol=1e-9 * np.abs(tau1).max())
    # the legs are the cycle's fastest ones
    cyc = engineering.cycle_time(ROBOT)
    np.testing.assert_allclose([tr.t[-1] for tr, _ in legs], [s[3] for s in cyc.segments])


def test_load_diagram_rated_payload_at_zero_offset_and_vertical_offset_free(diagram):
    torque_bound = [
        engineering.fastest_duration(ROBOT, a, b).limit == 'torque'
        for a, b, m, _ in engineering.cycle_time(ROBOT).segments[:3]
    ]
    assert any(torque_bound)  # the cycle is timed to bind at the rated payload
    assert diagram.along[0] == pytest.approx(ROBOT.payload_mass, rel=1e-9)
    assert diagram.by_inertia[0] == pytest.approx(ROBOT.payload_mass, rel=1e-9)
    np.testing.assert_allclose(diagram.along, diagram.along[0], rtol=1e-9)
    assert diagram.across[1] < diagram.across[0]


def test_load_diagram_points_equal_the_direct_max_payload(diagram):
    legs = load_spectra.cycle_legs(ROBOT)[:3]

    def direct(payload):
        return min(engineering.max_payload_along(ROBOT, tr, payload=payload).mass for tr, _ in legs)

    d = diagram.offset[1]
    across = min(
        direct(pt.make_payload(0.0, [d * np.cos(b), d * np.sin(b), 0.0]))
        for b in 0.5 * np.pi * np.arange(4)
    )
    assert diagram.across[1] == pytest.approx(across, rel=1e-9)
    J = diagram.inertia[1]
    assert diagram.by_inertia[1] == pytest.approx(
        direct(pt.make_payload(0.0, inertia=[0.5 * J, 0.5 * J, J])), rel=1e-9
    )


def test_joint_space_move_ends_on_the_poses_and_leaves_the_line():
    start, goal = [1.8, 0.0, 0.8], [1.8, 0.0, 1.5]
    traj = plan_joint_move(ROBOT, start, goal, 1.0, dt=0.01)
    np.testing.assert_allclose(traj.pose[0, :3], start, atol=1e-9)
    np.testing.assert_allclose(traj.pose[-1, :3], goal, atol=1e-9)
    assert np.max(np.abs(traj.pose[:, 0] - 1.8)) > 1e-3
    # its rates are those of the positions it samples (central differences)
    fine = plan_joint_move(ROBOT, start, goal, 1.0, dt=1e-4)
    qd_fd = np.gradient(fine.q, fine.t, axis=0)
    np.testing.assert_allclose(qd_fd[1:-1], fine.qd[1:-1], atol=1e-6)


def run(capsys, *argv):
    code = cli.main(list(argv))
    return code, capsys.readouterr().out


def test_cli_loads_state_json_reports_the_weight_on_the_bearing(capsys):
    code, out = run(capsys, 'loads', '--q', '0', '1.3', '-0.8', '0', '--json')
    assert code == 0
    data = json.loads(out)
    weight = sum(b.mass for b in ROBOT.all_bodies()) * ROBOT.gravity
    assert data['slewing_bearing']['axial'] == pytest.approx(weight, rel=1e-12)
    assert len(data['names']) == len(data['force'])


def test_cli_loads_from_a_recorded_trajectory_and_diagram(capsys, tmp_path):
    move = tmp_path / 'move.csv'
    assert (
        cli.main(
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
                '1',
                '--dt',
                '0.01',
                '--csv',
                str(move),
            ]
        )
        == 0
    )
    capsys.readouterr()
    table, png = tmp_path / 'spec.csv', tmp_path / 'spec.png'
    code, out = run(
        capsys,
        'loads',
        '--trajectory',
        str(move),
        '--csv',
        str(table),
        '--plot',
        str(png),
        '--payload-com',
        '0.2',
        '0',
        '0',
        '--payload-inertia',
        '10',
        '10',
        '20',
    )
    assert code == 0 and 'drive_link axial force' in out and png.stat().st_size > 0
    rows = list(csv.reader(table.open()))
    assert rows[0][:3] == ['channel', 'unit', 'peak'] and len(rows) > 40
    for bad in (['1', '1', '5'], ['1', '1', '5', '0']):  # not a rigid body; 4 numbers
        assert cli.main(['loads', '--q', '0', '1.3', '-0.8', '0', '--payload-inertia', *bad]) == 2
    err = capsys.readouterr().err
    assert 'triangle inequality' in err and 'got 4 numbers' in err


def test_peak_time_ratio_depends_on_the_duration_gravity_does_not_scale():
    # Dynamic torques scale as 1/T^2 on a fixed path, gravity does not: the peaks move with T.
    from pt1300_dynamics.validation.paper_timing import peak_times

    fast, slow = peak_times(ROBOT, 0.8), peak_times(ROBOT, 1.2)
    resolution = 2.0 / 1000 / 0.114  # two samples of the ratio at 1000 per move
    assert abs(slow.ratio - fast.ratio) > 10 * resolution
    with pytest.raises(ValueError, match="path must be 'line' or 'joint'"):
        peak_times(ROBOT, path='circle')


def test_cli_max_payload_and_fastest_take_a_full_payload(capsys):
    swing = ['--start', '1.8', '-1', '1', '--goal', '1.8', '1', '1']
    _, point = run(capsys, 'max-payload', *swing, '--duration', '1.5', '--json')
    _, off = run(
        capsys,
        'max-payload',
        *swing,
        '--duration',
        '1.5',
        '--json',
        '--payload-com',
        '0.3',
        '0',
        '0',
    )
    assert json.loads(off)['mass'] < json.loads(point)['mass']  # more waist inertia
    _, fast = run(
        capsys, 'fastest', *swing, '--payload', '250', '--json', '--payload-com', '0.3', '0', '0'
    )
    want = engineering.fastest_duration(
        ROBOT, [1.8, -1, 1], [1.8, 1, 1], payload=pt.make_payload(250.0, [0.3, 0.0, 0.0])
    )
    assert json.loads(fast)['duration'] == pytest.approx(want.duration, rel=1e-12)
