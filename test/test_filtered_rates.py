"""Rates from positions as recorded: jittered stamps, dropped samples, gaps, encoder counts."""

import numpy as np
import pytest

from pt1300_dynamics.ident import identification as idf

pytest.importorskip('scipy')

FS = 200.0
W = 2.0 * np.pi * np.array([0.1, 0.23, 0.37, 0.5])  # rad/s per joint: an excitation's band


def sines(t):
    """Positions, velocities and accelerations of one sine per joint."""
    t = np.asarray(t)[:, None]
    return np.sin(W * t + 1.0), W * np.cos(W * t + 1.0), -(W**2) * np.sin(W * t + 1.0)


def test_a_uniform_record_filters_as_filtfilt_and_central_differences_do():
    from scipy.signal import butter, filtfilt

    t = np.arange(0.0, 20.0, 1.0 / FS)
    q = sines(t)[0] + 1e-6 * np.random.default_rng(0).normal(size=(len(t), 4))
    got = idf.filtered_rates(t, q, np.zeros_like(q), cutoff=5.0, trim=0.25)
    b, a = butter(idf.FILTER_ORDER, 5.0 / (0.5 * FS))
    qf = filtfilt(b, a, q, axis=0, padlen=int(FS))
    qd = np.gradient(qf, 1.0 / FS, axis=0)
    qdd = np.gradient(qd, 1.0 / FS, axis=0)
    keep = slice(50, len(t) - 50)  # 0.25 s at both ends
    np.testing.assert_array_equal(got.t, t[keep])
    np.testing.assert_allclose(got.q, qf[keep], rtol=0, atol=1e-11)
    np.testing.assert_allclose(got.qd, qd[keep], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.qdd, qdd[keep], rtol=0, atol=1e-7)


def record(jitter, seed=1, duration=20.0):
    """Stamps at FS with +-``jitter`` s, 1 % of the samples dropped and 3 runs of 2-6 in a row."""
    rng = np.random.default_rng(seed)
    n = int(duration * FS)
    t = np.arange(n) / FS + rng.uniform(-jitter, jitter, n)
    keep = rng.random(n) > 0.01
    for start in rng.choice(np.arange(100, n - 100), 3, replace=False):
        keep[start : start + rng.integers(2, 7)] = False
    return t[keep]


def test_jittered_stamps_with_dropped_samples_differentiate_as_a_uniform_record():
    clean = np.arange(0.0, 20.0, 1.0 / FS)
    t = record(2e-4)
    counts = 2.0**20 * 250.0 / (2.0 * np.pi)  # encoder counts per joint radian
    for stamps, quantize in ((clean, False), (t, True)):
        q = sines(stamps)[0]
        q = np.round(q * counts) / counts if quantize else q
        got = idf.filtered_rates(stamps, q, np.zeros_like(q))
        assert got.filtered.endswith('1 segment')
        _, qd, qdd = sines(got.t)
        # the filter's own error (its edges, its gain at 0.5 Hz), alike for both records
        assert np.max(np.abs(got.qd - qd) / W) < 2e-3
        assert np.max(np.abs(got.qdd - qdd) / W**2) < 1.5e-2
        middle = (got.t > 1.0) & (got.t < 19.0)
        assert np.max(np.abs(got.qd - qd)[middle] / W) < 1e-4
        assert np.max(np.abs(got.qdd - qdd)[middle] / W**2) < 1e-3
    # stamps are the record's own, each torque sample kept at its own stamp
    tau = np.arange(len(t))[:, None] * np.ones(4)
    got = idf.filtered_rates(t, sines(t)[0], tau)
    np.testing.assert_array_equal(got.tau[:, 0], np.searchsorted(t, got.t))


def test_a_run_of_more_than_max_missing_samples_splits_the_record():
    n = int(10.0 * FS)
    base = np.arange(n) / FS + np.random.default_rng(2).uniform(-4e-4, 4e-4, n)
    for missing, segments in ((idf.MAX_MISSING, 1), (idf.MAX_MISSING + 1, 2)):
        t = np.delete(base, np.arange(1000, 1000 + missing))
        got, h = idf.record_segments(t)
        assert len(got) == segments, (missing, got)
        assert abs(h - 1.0 / FS) < 1e-5
        q = sines(t)[0]
        meas = idf.filtered_rates(t, q, np.zeros_like(q))
        assert meas.filtered.endswith('2 segments' if segments == 2 else '1 segment')
        # a split trims 0.25 s on both sides of the gap; a bridged run keeps its neighbours
        near = np.abs(meas.t - base[1000]) < 0.2
        assert near.any() == (segments == 1)
        _, qd, qdd = sines(meas.t)
        assert np.max(np.abs(meas.qd - qd) / W) < 2e-3
        assert np.max(np.abs(meas.qdd - qdd) / W**2) < 1.5e-2


def test_segments_too_short_are_left_out_and_named():
    t = np.concatenate([np.arange(0.0, 5.0, 1.0 / FS), 6.0 + np.arange(0.0, 0.3, 1.0 / FS)])
    q = sines(t)[0]
    meas = idf.filtered_rates(t, q, np.zeros_like(q))
    assert meas.filtered.endswith('1 segment (1 more too short, left out)')
    assert meas.t[-1] < 5.0
    with pytest.raises(ValueError, match='too few to trim'):
        idf.filtered_rates(t[-60:], q[-60:], q[-60:])


def test_stamps_that_do_not_increase_are_refused_naming_them():
    t = np.arange(0.0, 2.0, 1.0 / FS)
    t[7] = t[6]
    q = sines(t)[0]
    with pytest.raises(ValueError, match='samples 6 and 7'):
        idf.filtered_rates(t, q, q)
