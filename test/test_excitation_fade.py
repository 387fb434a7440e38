"""An excitation played on a robot at rest: faded in and out, from rest to rest, in the limits."""

import re

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.ident import excitation as ex

pytest.importorskip('scipy')
ROBOT = pt.load_robot()
PERIOD = 8.0
DT = 0.005


@pytest.fixture(scope='module')
def excitation():
    return ex.design_excitation(ROBOT, period=PERIOD, harmonics=3, dt=DT, maxiter=1)


@pytest.fixture(scope='module')
def faded(excitation):
    return ex.faded_excitation(ROBOT, excitation, periods=2, fade=PERIOD)


def test_the_faded_excitation_starts_and_ends_at_rest_at_its_offset(faded, excitation):
    q0 = excitation.coefficients[0]
    np.testing.assert_array_equal(faded.start, q0)
    for k in (0, -1):
        np.testing.assert_allclose(faded.q[k], q0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(faded.qd[k], 0.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(faded.qdd[k], 0.0, rtol=0, atol=1e-12)
    assert faded.t[0] == 0.0 and faded.t[-1] == pytest.approx(2 * PERIOD + 2 * PERIOD, abs=1e-12)
    assert np.all(np.diff(faded.t) > 0.0) and np.max(np.diff(faded.t)) <= DT + 1e-12


def test_the_faded_excitation_stays_inside_every_limit(faded):
    m = ex.excitation_margins(ROBOT, faded.q, faded.qd, faded.qdd)
    assert np.min(m) >= 0.0
    assert min(faded.margins.values()) == pytest.approx(np.min(m))


def test_the_middle_periods_are_the_excitation_itself(faded, excitation):
    middle = (faded.t >= faded.fade) & (faded.t <= faded.fade + 2 * PERIOD)
    want = ex.fourier_series(excitation.coefficients, PERIOD, faded.t[middle] - faded.fade)
    for got, ref in zip((faded.q, faded.qd, faded.qdd), want):
        np.testing.assert_allclose(got[middle], ref, rtol=0, atol=1e-12)
    # each period starts at the excitation's phase 0
    k = np.flatnonzero(np.isclose(faded.t, faded.fade + PERIOD, rtol=0, atol=1e-9))
    np.testing.assert_allclose(faded.q[k[0]], excitation.q[0], rtol=0, atol=1e-12)


def test_the_rates_are_the_derivatives_of_the_positions(faded):
    # central differences of q and qd (an independent check of the product rule), joins included
    t, q, qd, qdd = faded.t[:-1], faded.q[:-1], faded.qd[:-1], faded.qdd[:-1]
    scale_v, scale_a = np.max(np.abs(qd)), np.max(np.abs(qdd))
    assert np.max(np.abs(np.gradient(q, t, axis=0) - qd)[1:-1]) < 1e-4 * scale_v
    assert np.max(np.abs(np.gradient(qd, t, axis=0) - qdd)[1:-1]) < 1e-3 * scale_a


def test_a_fade_too_short_is_refused_with_one_that_keeps_the_limits(excitation):
    with pytest.raises(ValueError, match=r'a fade of 1 s leaves the \w+ limit by') as err:
        ex.faded_excitation(ROBOT, excitation, periods=1, fade=1.0)
    longer = float(re.search(r'; ([\d.]+) s keeps every limit', str(err.value)).group(1))
    got = ex.faded_excitation(ROBOT, excitation, periods=1, fade=longer)
    assert min(got.margins.values()) >= 0.0
    with pytest.raises(ValueError, match='whole periods >= 1'):
        ex.faded_excitation(ROBOT, excitation, periods=0)
