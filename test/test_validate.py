"""The node's input checks (pt1300_dynamics.ros.validate): no ROS needed."""

import ast
import math
from pathlib import Path
from types import SimpleNamespace as Ns

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core import interpolation
from pt1300_dynamics.ros.validate import (
    InputError,
    joint_order,
    parse_joint_trajectory,
    yaw_from_quaternion,
)

NAMES = ('joint_1', 'joint_2', 'joint_3', 'joint_4')
REPO = Path(__file__).resolve().parents[1]


def _dur(t):
    ns = int(round(t * 1e9))
    return Ns(sec=ns // 10**9, nanosec=ns % 10**9)


def _msg(names, rows, times, vel=None, acc=None):
    pts = [
        Ns(
            positions=list(r),
            velocities=[] if vel is None else list(vel[i]),
            accelerations=[] if acc is None else list(acc[i]),
            time_from_start=_dur(times[i]),
        )
        for i, r in enumerate(rows)
    ]
    return Ns(joint_names=list(names), points=pts)


def test_joint_order_any_order():
    idx = joint_order(['joint_3', 'joint_1', 'joint_4', 'joint_2'], NAMES)
    np.testing.assert_array_equal(np.array([30, 10, 40, 20])[idx], [10, 20, 30, 40])


@pytest.mark.parametrize(
    'names, match',
    [
        (['joint_1', 'joint_1', 'joint_3', 'joint_4'], 'duplicate'),
        (['joint_1', 'joint_2', 'joint_3', 'wrist'], 'unknown'),
        (['joint_1', 'joint_2', 'joint_3'], 'missing'),
    ],
)
def test_joint_order_refuses(names, match):
    with pytest.raises(InputError, match=match) as err:
        joint_order(names, NAMES)
    assert err.value.kind == 'joint_names'


def test_fill_rates_keeps_given_values():
    t = np.linspace(0.0, 1.0, 5)
    q = np.tile(t[:, None] ** 2, (1, 4))
    qd = np.tile(2 * t[:, None], (1, 4))
    qd_out, qdd_out = interpolation.fill_rates(t, q, qd, None)
    np.testing.assert_array_equal(qd_out, qd)
    np.testing.assert_allclose(qdd_out, 2.0, atol=1e-12)  # spline of a line


def test_parse_refuses_each_class():
    q = [0.0, 1.0, -0.5, 0.0]
    cases = [
        (_msg(NAMES, [], []), 'empty'),
        (_msg(NAMES, [q] * 3, [0, 1, 2]), 'too_many_points'),
        (_msg(NAMES, [q[:3]], [0]), 'array_length'),
        (_msg(NAMES, [q], [0], vel=[[0.0]]), 'array_length'),
        (_msg(NAMES, [[math.nan] + q[1:]], [0]), 'not_finite'),
        (_msg(NAMES, [q, q], [0.0, 0.0]), 'time'),
    ]
    for msg, kind in cases:
        with pytest.raises(InputError) as err:
            parse_joint_trajectory(msg, NAMES, max_points=2)
        assert err.value.kind == kind, (kind, str(err.value))


def test_parse_reorders_joints():
    msg = _msg(['joint_2', 'joint_1', 'joint_3', 'joint_4'], [[1.0, 0.1, -0.5, 0.2]], [0])
    pts = parse_joint_trajectory(msg, NAMES, max_points=10)
    np.testing.assert_array_equal(pts.q, [[0.1, 1.0, -0.5, 0.2]])
    assert pts.qd is None and pts.qdd is None


def test_yaw_from_quaternion():
    assert math.isclose(yaw_from_quaternion(0, 0, math.sin(0.4), math.cos(0.4)), 0.8)
    with pytest.raises(InputError, match='tilts'):
        yaw_from_quaternion(0.2, 0, 0, 0.98)


def test_core_import_does_not_pull_rclpy():
    import subprocess
    import sys

    code = (
        'import sys, pt1300_dynamics, pt1300_dynamics.ros.validate, '
        'pt1300_dynamics.ros.engine, pt1300_dynamics.ros.diagnostics, '
        'pt1300_dynamics.ros.parameters; '
        'sys.exit("rclpy" in sys.modules)'
    )
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


def test_launch_file_parses_without_launch_installed():
    ast.parse((REPO / 'launch' / 'dynamics.launch.py').read_text())


def test_node_yaml_top_key_is_the_node_name():
    import yaml

    data = yaml.safe_load((REPO / 'config' / 'pt1300_node.yaml').read_text())
    assert list(data) == ['dynamics_node']
    params = data['dynamics_node']['ros__parameters']
    assert params['publish_rate'] == 500.0
    assert tuple(params['joint_names']) == pt.load_robot().joint_names
