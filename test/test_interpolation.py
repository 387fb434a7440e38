"""Splines, quintic playback, knot grids (pt1300_dynamics.core) and stream rates (control)."""

import numpy as np
import pytest

from pt1300_dynamics.control.stream import StreamDifferentiator
from pt1300_dynamics.core import interpolation as interp
from pt1300_dynamics.core.interpolation import (
    fill_rates,
    sample_quintic,
    spline_derivatives,
)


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
    rng = np.random.default_rng(n)
    h = rng.uniform(1e-4, 0.05, n - 1) * rng.choice([1.0, 100.0], n - 1)  # uneven steps
    rhs = rng.normal(size=(n - 2, 3))
    m = n - 2
    a = np.diag(2.0 * (h[:-1] + h[1:])) + np.diag(h[1:-1], 1) + np.diag(h[1:-1], -1)
    np.testing.assert_allclose(
        interp._solve_spline_system(h, rhs),
        np.linalg.solve(a, rhs),
        rtol=1e-12,
        atol=1e-12 * np.abs(rhs).max() / h.min(),
    )
    assert a.shape == (m, m)


def test_fill_rates_positions_only_is_the_spline_and_keeps_given_arrays():
    t = np.array([0.0, 0.2, 0.3, 0.7, 1.0])
    q = np.tile(np.cos(t)[:, None], (1, 4))
    qd, qdd = fill_rates(t, q)
    want_qd, want_qdd = spline_derivatives(t, q)
    np.testing.assert_array_equal(qd, want_qd)
    np.testing.assert_array_equal(qdd, want_qdd)
    given = -np.sin(t)[:, None] * np.ones(4)
    qd, qdd = fill_rates(t, q, given)
    assert qd is given
    np.testing.assert_array_equal(qdd, spline_derivatives(t, given)[0])
    qd, qdd = fill_rates(t[:1], q[:1])
    np.testing.assert_array_equal(np.concatenate([qd, qdd]), 0.0)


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


# --- resampling -------------------------------------------------------------------------------
def test_uniform_times_rule():
    grid = interp.uniform_times(0.2, 1.0, 0.3)
    np.testing.assert_allclose(grid, [0.2, 0.5, 0.8, 1.0])
    assert grid[-1] == 1.0
    grid = interp.uniform_times(0.0, 1.0, 0.1)  # 1.0 / 0.1 is not exactly 10 in floats
    assert len(grid) == 11 and grid[-1] == 1.0
    np.testing.assert_allclose(np.diff(grid), 0.1, rtol=1e-9)
    np.testing.assert_array_equal(interp.uniform_times(0.3, 0.3, 0.1), [0.3])
    for period in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match='period'):
            interp.uniform_times(0.0, 1.0, period)
    with pytest.raises(ValueError, match='max_points'):
        interp.uniform_times(0.0, 1.0, 0.001, max_points=1000)  # needs 1001
    assert len(interp.uniform_times(0.0, 1.0, 0.001, max_points=1001)) == 1001
    with pytest.raises(ValueError, match='max_points'):
        interp.uniform_times(0.0, 1.0, 1e-320)


def test_knot_grid_keeps_every_knot_in_equal_steps_no_longer_than_the_period():
    t = np.array([0.0, 0.1, 0.17, 0.171, 0.5])
    grid = interp.knot_grid(t, 0.02)
    assert set(t) <= set(grid)
    steps = np.diff(grid)
    assert np.all(steps <= 0.02 * (1 + 1e-9)) and np.all(steps > 0)
    for a, b in zip(t[:-1], t[1:]):  # equal steps within each segment
        inside = steps[(grid[:-1] >= a) & (grid[:-1] < b)]
        np.testing.assert_allclose(inside, inside[0], rtol=1e-12)
        assert len(inside) == max(1, int(np.ceil((b - a) / 0.02 - 1e-9)))
    np.testing.assert_allclose(
        interp.knot_grid(np.array([0.0, 1.0]), 0.25), [0, 0.25, 0.5, 0.75, 1.0], atol=1e-15
    )
    with pytest.raises(ValueError, match='max_points'):
        interp.knot_grid(np.array([0.0, 1.0]), 0.001, max_points=1000)
    with pytest.raises(ValueError, match='period'):
        interp.knot_grid(t, 0.0)


def test_resample_keeps_the_trajectory_it_samples():
    t = np.linspace(0.0, 0.8, 9)  # knots every 0.1 s, on the 20 ms grid
    rng = np.random.default_rng(5)
    q, qd, qdd = (rng.normal(size=(9, 4)) for _ in range(3))
    out = interp.resample_uniform(t, q, qd, qdd, 0.02)
    np.testing.assert_allclose(out.t[::5], t, atol=1e-15)
    for got, want in zip(out[1:], (q, qd, qdd)):
        np.testing.assert_allclose(got[::5], want, atol=1e-9)
    for k in (1, 7, 13, 22, 38):  # between knots: the node's playback, sample by sample
        for got, want in zip(out[1:], sample_quintic(t, q, qd, qdd, float(out.t[k]))):
            np.testing.assert_allclose(got[k], want, atol=1e-12)
    with pytest.raises(ValueError, match=r'shape \(9, 4\)'):
        interp.resample_uniform(t, q[:, :3], qd, qdd, 0.02)
    with pytest.raises(ValueError, match='strictly increasing'):
        interp.resample_uniform(t[::-1], q, qd, qdd, 0.02)


# --- the goal: JTC's linear effort within 0.1 % of the peak at the default period -------------
def _goal_trajectories():
    import pt1300_dynamics as pt
    from pt1300_dynamics.design import engineering

    robot = pt.load_robot().with_payload(mass=300)
    paper = pt.plan_linear_move(robot, [1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0, dt=0.05)
    pick = np.asarray(engineering.STANDARD_CYCLE['pick'])
    up = pick + [0.0, 0.0, engineering.STANDARD_CYCLE['lift']]
    over = up + engineering.STANDARD_CYCLE['across']
    swing_time = engineering.fastest_duration(robot, up, over).duration

    def planner(start, goal, duration, dt=0.1):  # positions only, as MoveIt sends
        at = np.append(np.arange(0.0, duration - 1e-9, dt), duration)
        return at, pt.linear_move_at(robot, start, goal, duration, at).q, None, None

    return robot, {
        'paper': (paper.t, paper.q, paper.qd, paper.qdd),
        'paper at 0.1 s': planner([1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0),
        'swing at 0.1 s': planner(up, over, swing_time),
        # spacings no multiple of the period: the grid must keep the points
        'paper at 0.07 s': planner([1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0, 0.07),
        'paper at 0.13 s': planner([1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0, 0.13),
    }


def _jtc_error(robot, trajectory, period, at_rest=True, lead=0.0, drive=False):
    """What JTC makes of the feedforward: ``lead`` is the node's effort lead (Settings)."""
    from pt1300_dynamics.control.feedforward import feedforward_trajectory, jtc_effort_error

    ff = feedforward_trajectory(
        robot,
        *trajectory,
        period=period,
        at_rest=at_rest,
        drive=drive,
        effort_lead=lead,
        effort_tolerance=2.5e-4 if (period and drive) else None,
        min_step=0.000125,
    )
    p = ff.points
    return jtc_effort_error(robot, p.t, p.q, p.qd, p.qdd, ff.effort, lead=-lead, drive=drive)


@pytest.mark.parametrize('at_rest', [True, False])  # the node's completion, and the natural one
def test_default_period_keeps_jtc_effort_within_a_thousandth_of_the_peak(at_rest):
    from pt1300_dynamics.control.feedforward import RESAMPLE_PERIOD

    robot, trajectories = _goal_trajectories()
    for name, trajectory in trajectories.items():
        err = _jtc_error(robot, trajectory, RESAMPLE_PERIOD, at_rest)
        assert np.all(err.relative <= 1e-3), (name, err.relative)
        assert np.max(err.peak) > 1000.0  # a loaded move, not a trivial one


@pytest.mark.parametrize('lead', [-0.001, 0.001])  # [effort] and [position, effort] at 1 kHz
def test_the_nodes_effort_with_the_drive_train_stays_within_a_thousandth(lead):
    """The drive train's friction turns by twice the Coulomb level where a joint reverses (the
    swing's main arm): the refined grid keeps what JTC applies within 0.1 % there too."""
    from pt1300_dynamics.control.feedforward import RESAMPLE_PERIOD

    robot, trajectories = _goal_trajectories()
    for name, trajectory in trajectories.items():
        err = _jtc_error(robot, trajectory, RESAMPLE_PERIOD, True, lead=lead, drive=True)
        assert np.all(err.relative <= 1e-3), (name, err.relative)


def test_planner_points_as_sent_leave_jtc_effort_off_by_more_than_a_percent():
    robot, trajectories = _goal_trajectories()
    for name in ('paper at 0.1 s', 'swing at 0.1 s'):
        err = _jtc_error(robot, trajectories[name], period=0.0)  # no resampling
        assert np.max(err.relative) > 1e-2, (name, err.relative)


def test_clamped_spline_is_exact_on_a_cubic_with_its_end_slopes():
    t = np.sort(np.random.default_rng(3).uniform(0.0, 2.0, 9))
    c = np.array([[0.3, -1.0], [1.2, 0.4], [-0.7, 2.0], [0.25, -0.5]])  # y = sum c_k t^k
    y = np.stack([np.polyval(c[::-1, j], t) for j in range(2)], axis=1)
    dc = c[1:] * np.arange(1, 4)[:, None]
    dy_true = np.stack([np.polyval(dc[::-1, j], t) for j in range(2)], axis=1)
    ddc = dc[1:] * np.arange(1, 3)[:, None]
    ddy_true = np.stack([np.polyval(ddc[::-1, j], t) for j in range(2)], axis=1)
    dy, ddy = spline_derivatives(t, y, end_slopes=(dy_true[0], dy_true[-1]))
    np.testing.assert_allclose(dy, dy_true, atol=1e-10)
    np.testing.assert_allclose(ddy, ddy_true, atol=1e-9)


@pytest.mark.parametrize('n', [2, 3, 7, 40])
def test_the_rest_to_rest_spline_keeps_every_point_and_starts_and_ends_at_rest(n):
    t = np.sort(np.random.default_rng(n).uniform(0.0, 0.1 * n, n))
    t -= t[0]
    q = np.outer(0.5 - 0.5 * np.cos(np.pi * t / t[-1]), [1.0, -0.5, 0.25, 2.0])
    k = interp.rest_to_rest_spline(t, q)
    assert len(k.t) == n + 2 and np.all(np.diff(k.t) > 0)
    kept = np.isin(k.t, t)
    np.testing.assert_array_equal(k.t[kept], t)
    np.testing.assert_array_equal(k.q[kept], q)  # every given point, bit for bit
    for v in (k.qd, k.qdd):  # at rest at both ends, exactly
        np.testing.assert_array_equal(v[[0, -1]], 0.0)
    # a C2 cubic spline: the cubic of each segment from its end positions and curvatures has
    # the knots' slopes, and the slopes agree from both sides of every knot
    h = np.diff(k.t)[:, None]
    dq, M = np.diff(k.q, axis=0), k.qdd
    left = dq / h - h * (2 * M[:-1] + M[1:]) / 6.0  # slope at a segment's start
    right = dq / h + h * (M[:-1] + 2 * M[1:]) / 6.0  # slope at its end
    scale = np.max(np.abs(k.qd)) + 1e-12
    np.testing.assert_allclose(left, k.qd[:-1], atol=1e-12 * scale)
    np.testing.assert_allclose(right, k.qd[1:], atol=1e-12 * scale)
    # the quintic through the knots is that spline: its jerk is constant within a segment
    mid = 0.5 * (k.t[:-1] + k.t[1:])
    for lo, hi in ((0.25, 0.75),):
        a = k.t[:-1] + lo * np.diff(k.t)
        b = k.t[:-1] + hi * np.diff(k.t)
        acc_a = sample_quintic(k.t, k.q, k.qd, k.qdd, a)[2]
        acc_b = sample_quintic(k.t, k.q, k.qd, k.qdd, b)[2]
        acc_m = sample_quintic(k.t, k.q, k.qd, k.qdd, mid)[2]
        np.testing.assert_allclose(acc_m, 0.5 * (acc_a + acc_b), atol=1e-9 * np.abs(M).max())


def test_the_rest_to_rest_spline_of_a_motion_from_rest_to_rest_converges_to_it():
    def smoothstep(x):  # at rest at both ends in velocity and acceleration
        return 10 * x**3 - 15 * x**4 + 6 * x**5

    amplitude = np.array([1.0, 2.0, -1.0, 0.5])
    at = np.linspace(0.0, 1.0, 1001)
    errors = []
    for n in (11, 21, 41):
        t = np.linspace(0.0, 1.0, n)
        k = interp.rest_to_rest_spline(t, np.outer(smoothstep(t), amplitude))
        pos = sample_quintic(k.t, k.q, k.qd, k.qdd, at)[0]
        errors.append(np.max(np.abs(pos - np.outer(smoothstep(at), amplitude))))
    assert errors[0] < 2e-3 and errors[1] < errors[0] / 4 and errors[2] < errors[1] / 4


def test_a_two_point_rest_to_rest_spline_is_a_smooth_step():
    k = interp.rest_to_rest_spline(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]))
    at = np.linspace(0.0, 1.0, 201)
    pos, vel, _ = sample_quintic(k.t, k.q, k.qd, k.qdd, at)
    assert np.all(np.diff(pos[:, 0]) >= -1e-15) and np.all(vel >= -1e-12)
    np.testing.assert_allclose(pos[[0, -1], 0], [0.0, 1.0], atol=1e-15)
