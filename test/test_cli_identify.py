"""pt1300 excite and pt1300 identify, end to end through files."""

import csv
import json

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main
from pt1300_dynamics.core.drive import drive_torques

pytest.importorskip('scipy')
pytest.importorskip('cvxpy')
ROBOT = pt.load_robot()


def test_excite_then_identify_round_trip(tmp_path, capsys):
    traj = tmp_path / 'excite.csv'
    code = main(
        [
            'excite',
            '--period',
            '8',
            '--harmonics',
            '3',
            '--periods',
            '4',
            '--maxiter',
            '5',
            '--out',
            str(traj),
            '--json',
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert min(report['margins'].values()) >= 0.05  # the default margin
    with open(traj, newline='') as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    assert header[:2] == ['t', 'q_joint_1'] and len(data) == report['samples'] == 6400
    q, qd, qdd = data[:, 1:5], data[:, 5:9], data[:, 9:13]
    # "measure" the nominal robot holding 50 kg: the identified file must reproduce it
    tau = drive_torques(ROBOT, q, qd, qdd, payload_mass=50.0).total
    measured = tmp_path / 'measured.csv'
    with open(measured, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header + [f'tau_{n}' for n in ROBOT.joint_names])
        w.writerows(np.column_stack([data, tau]).tolist())
    out, plot = tmp_path / 'identified.yaml', tmp_path / 'fit.png'
    code = main(
        ['identify', str(measured), '--payload', '50', '--out', str(out), '--plot', str(plot)]
    )
    text = capsys.readouterr().out
    assert code == 0 and 'condition number' in text and plot.stat().st_size > 0
    ident = pt.load_robot(out)
    pred = drive_torques(ident, q, qd, qdd, payload_mass=50.0).total
    err = np.sqrt(np.mean((pred - tau) ** 2, axis=0)) / np.max(np.abs(tau), axis=0)
    assert np.all(err < 1e-3), err


def test_excite_warns_when_it_returns_its_start(tmp_path, capsys):
    code = main(
        [
            'excite',
            '--period',
            '8',
            '--harmonics',
            '3',
            '--periods',
            '1',
            '--maxiter',
            '0',
            '--out',
            str(tmp_path / 'excite.csv'),
            '--json',
        ]
    )
    out, err = capsys.readouterr()
    assert code == 0 and 'warning: no design better than the start' in err
    assert json.loads(out)['improved'] is False


def test_identify_reports_a_missing_file_and_bad_columns(tmp_path, capsys):
    assert main(['identify', str(tmp_path / 'nope.csv'), '--out', str(tmp_path / 'x.yaml')]) == 2
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,q_joint_1\n0,0\n1,0\n')
    assert main(['identify', str(bad), '--out', str(tmp_path / 'x.yaml')]) == 2
    assert 'missing q_joint_2' in capsys.readouterr().err
