"""Numpy side of the node (pt1300_dynamics.ros.trajectory): no ROS needed."""
import ast
import math
from pathlib import Path
from types import SimpleNamespace as Ns

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.ros.trajectory import (
    InputError,
    StreamDifferentiator,
    fill_derivatives,
    joint_order,
    parse_joint_trajectory,
    sample_quintic,
    spline_derivatives,
    yaw_from_quaternion,
)

NAMES = ('joint_1', 'joint_2', 'joint_3', 'joint_4')
REPO = Path(__file__).resolve().parents[1]


def _dur(t):
    ns = int(round(t * 1e9))
    return Ns(sec=ns // 10**9, nanosec=ns % 10**9)


def _msg(names, rows, times, vel=None, acc=None):
    pts = [Ns(positions=list(r), velocities=[] if vel is None else list(vel[i]),
              accelerations=[] if acc is None else list(acc[i]), time_from_start=_dur(times[i]))
           for i, r in enumerate(rows)]
    return Ns(joint_names=list(names), points=pts)


def test_joint_order_any_order():
    idx = joint_order(['joint_3', 'joint_1', 'joint_4', 'joint_2'], NAMES)
    np.testing.assert_array_equal(np.array([30, 10, 40, 20])[idx], [10, 20, 30, 40])


@pytest.mark.parametrize('names, match', [
    (['joint_1', 'joint_1', 'joint_3', 'joint_4'], 'duplicate'),
    (['joint_1', 'joint_2', 'joint_3', 'wrist'], 'unknown'),
    (['joint_1', 'joint_2', 'joint_3'], 'missing'),
])
def test_joint_order_refuses(names, match):
    with pytest.raises(InputError, match=match) as err:
        joint_order(names, NAMES)
    assert err.value.kind == 'joint_names'


def test_spline_exact_on_a_line_and_smooth_on_a_sine():
    t = np.array([0.0, 0.1, 0.25, 0.4, 0.7])
    y = np.stack([2.0 * t + 1.0, -t], axis=1)
    dy, ddy = spline_derivatives(t, y)
    np.testing.assert_allclose(dy, [[2.0, -1.0]] * 5, atol=1e-12)
    np.testing.assert_allclose(ddy, 0.0, atol=1e-12)
    t = np.linspace(0.0, np.pi, 200)
    dy, ddy = spline_derivatives(t, np.sin(t)[:, None])
    np.testing.assert_allclose(dy[5:-5, 0], np.cos(t[5:-5]), atol=1e-4)
    np.testing.assert_allclose(ddy[20:-20, 0], -np.sin(t[20:-20]), atol=1e-3)


@pytest.mark.parametrize('n', [3, 4, 5, 6, 7, 8, 9, 16, 17, 33, 100, 513])
def test_spline_system_solve_equals_a_dense_solve(n):
    """The cyclic reduction equals numpy's dense solve of the same tridiagonal system."""
    from pt1300_dynamics.ros.trajectory import _solve_spline_system
    rng = np.random.default_rng(n)
    h = rng.uniform(1e-4, 0.05, n - 1) * rng.choice([1.0, 100.0], n - 1)  # uneven steps
    rhs = rng.normal(size=(n - 2, 3))
    m = n - 2
    a = np.diag(2.0 * (h[:-1] + h[1:])) + np.diag(h[1:-1], 1) + np.diag(h[1:-1], -1)
    np.testing.assert_allclose(_solve_spline_system(h, rhs), np.linalg.solve(a, rhs),
                               rtol=1e-12, atol=1e-12 * np.abs(rhs).max() / h.min())
    assert a.shape == (m, m)


def test_fill_derivatives_keeps_given_values():
    t = np.linspace(0.0, 1.0, 5)
    q = np.tile(t[:, None] ** 2, (1, 4))
    qd = np.tile(2 * t[:, None], (1, 4))
    filled = fill_derivatives((t, q, qd, None))
    np.testing.assert_array_equal(filled.qd, qd)
    np.testing.assert_allclose(filled.qdd, 2.0, atol=1e-12)  # spline of a line


def test_quintic_matches_knots_and_is_continuous():
    rng = np.random.default_rng(0)
    t = np.array([0.0, 0.3, 0.5, 1.0])
    q, qd, qdd = (rng.normal(size=(4, 4)) for _ in range(3))
    for i, ti in enumerate(t):
        for got, want in zip(sample_quintic(t, q, qd, qdd, ti), (q[i], qd[i], qdd[i])):
            np.testing.assert_allclose(got, want, atol=1e-12)
    eps = 1e-7
    for ti in t[1:-1]:
        left, right = sample_quintic(t, q, qd, qdd, ti - eps), sample_quintic(t, q, qd, qdd, ti)
        np.testing.assert_allclose(left[0], right[0], atol=1e-5)
        # velocity is the derivative of position
        a = sample_quintic(t, q, qd, qdd, ti + 0.01)
        b = sample_quintic(t, q, qd, qdd, ti + 0.01 + eps)
        np.testing.assert_allclose((b[0] - a[0]) / eps, a[1], atol=1e-5)


def test_stream_differentiator_exact_on_parabola():
    diff = StreamDifferentiator()
    a, v0 = np.array([1.0, -2.0, 0.5, 0.0]), np.array([0.3, 0.1, 0.0, 1.0])
    for t in (0.0, 0.001, 0.0025):
        qd, qdd = diff.update(t, v0 * t + 0.5 * a * t * t)
    np.testing.assert_allclose(qd, v0 + a * 0.0025, atol=1e-9)
    np.testing.assert_allclose(qdd, a, atol=1e-6)
    qd, qdd = diff.update(1.0, np.zeros(4))  # a gap restarts the estimate
    np.testing.assert_array_equal(qd, 0.0)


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
    code = ('import sys, pt1300_dynamics, pt1300_dynamics.ros.trajectory; '
            'sys.exit("rclpy" in sys.modules)')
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
