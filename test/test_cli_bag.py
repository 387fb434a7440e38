"""pt1300 identify --bag and pt1300 replay --bag, end to end through files."""

import json

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf

pytest.importorskip('scipy')
pytest.importorskip('cvxpy')
pytest.importorskip('rosbags')
from pt1300_dynamics.ident import bag  # noqa: E402

ROBOT = pt.load_robot()
NAMES = list(ROBOT.joint_names)
FS = 200.0
NOISE = 0.01  # of each joint's peak torque


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """16 s of a 3-harmonic series on the nominal robot holding 50 kg, as a recorder writes it
    (jittered stamps, lost messages, encoder counts), as a bag and as a CSV of the same samples."""
    rng = np.random.default_rng(21)
    lim = ROBOT.limits
    q0 = 0.5 * (lim.position_lower + lim.position_upper)
    q0[2] = q0[1] + 0.5 * (lim.elbow_lower + lim.elbow_upper)
    coefficients = (q0, 0.25 * rng.normal(size=(4, 3)), 0.25 * rng.normal(size=(4, 3)))
    n = int(16 * FS)
    ns = np.round((1.0 + np.arange(n) / FS + rng.uniform(-2e-4, 2e-4, n)) * 1e9).astype(np.int64)
    keep = rng.random(n) > 0.01
    t = bag.stamp_seconds(ns // 1_000_000_000, ns % 1_000_000_000)[keep]
    q, qd, qdd = ex.fourier_series(coefficients, 8.0, t)
    tau = drive_torques(ROBOT, q, qd, qdd, payload_mass=50.0).total
    tau += NOISE * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)
    counts = 2.0**20 * ROBOT.drive.gear_ratio / (2.0 * np.pi)
    q = np.round(q * counts) / counts
    root = tmp_path_factory.mktemp('cli_bag')
    bag.write_joint_states(root / 'bag', '/arm/joint_states', t, NAMES, q, qd, tau)
    idf.write_measurement_csv(root / 'measured.csv', NAMES, t, q, tau)
    return root, tau


def test_identify_from_a_bag_writes_the_csv_fit(recorded, capsys):
    root, _ = recorded
    args = ['--payload', '50', '--json']
    code = main(
        ['identify', '--bag', str(root / 'bag'), '--topic', '/arm/joint_states']
        + args
        + ['--out', str(root / 'from_bag.yaml'), '--plot', str(root / 'fit.png')]
    )
    from_bag = json.loads(capsys.readouterr().out)
    assert code == 0 and (root / 'fit.png').stat().st_size > 0
    code = main(['identify', str(root / 'measured.csv')] + args + ['--out', str(root / 'a.yaml')])
    from_csv = json.loads(capsys.readouterr().out)
    assert code == 0
    np.testing.assert_allclose(from_bag['wls'], from_csv['wls'], rtol=1e-9, atol=0.0)
    np.testing.assert_allclose(from_bag['consistent'], from_csv['consistent'], rtol=1e-9, atol=0)
    a = yaml.safe_load((root / 'from_bag.yaml').read_text())
    b = yaml.safe_load((root / 'a.yaml').read_text())
    a.pop('identified'), b.pop('identified')  # names the source file
    assert a == b


def test_replay_of_a_bag_reports_the_residual_per_joint(recorded, capsys, tmp_path):
    root, tau = recorded
    plot = tmp_path / 'replay.png'
    argv = ['replay', '--bag', str(root / 'bag'), '--topic', '/arm/joint_states', '--json']
    assert main(argv + ['--payload', '50', '--plot', str(plot)]) == 0
    right = json.loads(capsys.readouterr().out)
    assert right['joints'] == NAMES and plot.stat().st_size > 0
    # the model that made the torques leaves their noise: 1 % of each joint's peak
    noise = 100.0 * NOISE * np.max(np.abs(tau), axis=0) / np.array(right['peak'])
    np.testing.assert_allclose(right['rms_percent_of_peak'], noise, rtol=0.05)
    assert main(argv) == 0  # without the 50 kg it was holding
    wrong = json.loads(capsys.readouterr().out)
    assert np.all(np.array(wrong['rms'])[1:3] > 3.0 * np.array(right['rms'])[1:3])
    assert main(argv[:-1] + ['--payload', '50']) == 0
    text = capsys.readouterr().out
    assert 'residual RMS [N m]' in text and all(n in text for n in NAMES)


def test_identify_and_replay_refuse_what_they_cannot_read(recorded, tmp_path, capsys):
    root, _ = recorded
    out = ['--out', str(tmp_path / 'x.yaml')]
    assert main(['identify', str(root / 'measured.csv'), '--bag', str(root / 'bag')] + out) == 2
    assert 'one of them' in capsys.readouterr().err
    assert main(['identify'] + out) == 2
    assert main(['replay', '--bag', str(tmp_path / 'none')]) == 2
    assert 'not a rosbag2 directory' in capsys.readouterr().err
    assert main(['replay', '--bag', str(root / 'bag')]) == 2  # its topic is /arm/joint_states
    assert 'no topic /joint_states; the bag has /arm/joint_states' in capsys.readouterr().err


def test_calibration_leaves_out_what_comes_before_the_first_payload_estimate(tmp_path, capsys):
    """A recording that starts just before a pick: the robot takes 300 kg 5 ms in, the node's
    first monitor/payload (the announcement) is stamped 10 ms in. Before it the payload in
    force is not known, so those samples, and the change's window after, are not learned."""
    q = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0]).q
    t = 1.0 + np.arange(2000) * 1e-3
    mass = np.where(t >= 1.005, 300.0, 0.0)
    tau = np.stack([pt.gravity_torque(ROBOT, q, payload_mass=m) for m in mass])
    qs, rest = np.tile(q, (len(t), 1)), np.zeros((len(t), 4))
    directory = tmp_path / 'bag'
    bag.write_joint_states(
        directory, '/joint_states', t, NAMES, qs, rest, tau,
        payload=('/monitor/payload', np.array([1.010]), np.array([300.0])),
    )  # fmt: skip
    out = tmp_path / 'bands.yaml'
    argv = ['monitor-calibrate', '--bag', str(directory), '--payload-topic', '/monitor/payload']
    assert main([*argv, '--out', str(out), '--json']) == 0
    got = json.loads(capsys.readouterr().out)
    assert got['excluded'] == int(np.count_nonzero(t <= 1.010 + 0.25))
    assert max(got['peak_residual']) < 1e-6  # at rest with the right mass: no residual left
