"""The pt1300 command: each subcommand, from Python and as the installed console script."""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main

ROBOT = pt.load_robot()


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_fk_json(capsys):
    code, out, _ = run(capsys, 'fk', '0.1', '1.2', '-0.5', '0.3', '--json')
    assert code == 0
    np.testing.assert_allclose(
        json.loads(out)['pose'], pt.forward_kinematics(ROBOT, [0.1, 1.2, -0.5, 0.3])
    )


def test_ik_success_and_failure(capsys):
    code, out, _ = run(capsys, 'ik', '1.8', '0', '0.8', '--json')
    assert code == 0
    q = json.loads(out)['q']
    np.testing.assert_allclose(pt.forward_kinematics(ROBOT, q)[:3], [1.8, 0, 0.8], atol=1e-9)
    code, out, _ = run(capsys, 'ik', '6', '0', '0.8')
    assert code == 1 and 'out of reach' in out


def test_torque_table_and_json(capsys):
    q = ['0.0', '1.3', '-0.8', '0.0']
    code, out, _ = run(
        capsys, 'torque', '--q', *q, '--qd', '0', '0.5', '0.2', '0', '--payload', '150', '--json'
    )
    assert code == 0
    expect = pt.inverse_dynamics(
        ROBOT, [0, 1.3, -0.8, 0], [0, 0.5, 0.2, 0], np.zeros(4), payload_mass=150
    )
    np.testing.assert_allclose(json.loads(out)['total'], expect.total)
    code, out, _ = run(capsys, 'torque', '--q', *q, '--model', 'paper')
    assert code == 0 and 'joint_2' in out and 'gravity' in out


def test_move_writes_csv_and_plot(capsys, tmp_path):
    csv_path, png = tmp_path / 'move.csv', tmp_path / 'move.png'
    code, out, _ = run(
        capsys,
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
        '--payload',
        '300',
        '--dt',
        '0.005',
        '--csv',
        str(csv_path),
        '--plot',
        str(png),
    )
    assert code == 0 and 'peak |tau|' in out
    with open(csv_path) as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    assert data.shape[0] == 201 and 'tau_gravity_joint_3' in header
    t = data[:, header.index('t')]
    tau2 = data[:, header.index('tau_joint_2')]
    move = pt.plan_linear_move(ROBOT, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, dt=0.005)
    np.testing.assert_allclose(t, move.t)
    np.testing.assert_allclose(
        tau2, pt.inverse_dynamics(ROBOT, move.q, move.qd, move.qdd).total[:, 1]
    )
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b'\x89PNG'


def test_move_infeasible_and_bad_config(capsys, tmp_path):
    code, _, err = run(
        capsys,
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
        '0.05',
    )
    assert code == 1 and 'over the limit' in err
    code, _, err = run(capsys, 'fk', '0', '1', '0', '0', '--config', str(tmp_path / 'x.yaml'))
    assert code == 2 and 'not found' in err


def test_validate_subcommand_passes_its_options(tmp_path):
    code = main(['validate', '--states', '20', '--out', str(tmp_path)])
    assert code == 0
    text = (tmp_path / 'VALIDATION.md').read_text()
    assert 'MuJoCo' in text and 'Pinocchio' in text and (tmp_path / 'validation_fig7.png').exists()


def test_urdf_to_stdout_and_to_a_file(capsys, tmp_path):
    from pt1300_dynamics.core.urdf import robot_urdf

    code, out, _ = run(capsys, 'urdf', '--model', 'paper')
    assert code == 0 and out == robot_urdf(ROBOT.with_model('paper'))
    path = tmp_path / 'pt1300.urdf'
    code, out, _ = run(capsys, 'urdf', '--out', str(path))
    assert code == 0 and out == ''
    assert path.read_text(encoding='utf-8') == robot_urdf(ROBOT)
    code, _, err = run(capsys, 'urdf', '--config', str(tmp_path / 'missing.yaml'))
    assert code == 2 and 'not found' in err


def test_console_script_installed():
    exe = shutil.which('pt1300', path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail('console script pt1300 not installed next to the test interpreter')
    out = subprocess.run(
        [exe, 'ik', '1.8', '0', '1.5', '--deg'], capture_output=True, text=True, check=True
    )
    assert 'elbow_up' in out.stdout
