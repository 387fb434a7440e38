"""Core interpolation (pt1300_dynamics.interpolation): splines, quintic playback, stream rates."""
import numpy as np
import pytest

from pt1300_dynamics import interpolation as interp
from pt1300_dynamics.interpolation import (
    StreamDifferentiator,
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
    np.testing.assert_allclose(interp._solve_spline_system(h, rhs), np.linalg.solve(a, rhs),
                               rtol=1e-12, atol=1e-12 * np.abs(rhs).max() / h.min())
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
