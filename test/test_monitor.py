"""The node's monitoring logic (control/monitor.py) on measurement streams made from the model.

At rest the drives hold the arm: the measured torque is the gravity torque of the payload the
robot really carries, minus what a push at ``tool0`` contributes (``J^T [F, M_z]``), so the
residual must settle on ``J^T F`` and a lost payload on ``delta`` times the per-kg gravity
torque. Expectations come from the core (``gravity_torque``, ``jacobian``), not the monitor.
"""

import math

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.control.monitor import (
    DROP_LOOKBACK,
    Monitor,
    MonitorSettings,
    default_bands,
    fit_bands,
)

ROBOT = pt.load_robot()
Q = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0]).q
DT = 1e-3
BANDS = MonitorSettings((200.0, 300.0, 300.0, 30.0), (0.05,) * 4)


def held(mass, force=(0.0, 0.0, 0.0)):
    """The torque that holds ``ROBOT`` at rest at Q with ``mass`` kg and a push ``force``."""
    ext = pt.jacobian(ROBOT, Q).T @ np.append(np.asarray(force, dtype=float), 0.0)
    return (pt.gravity_torque(ROBOT, Q, payload_mass=mass) - ext).tolist()


def feed(monitor, torques, t0=0.0):
    """Measurements at rest every ms with the given torques; the monitor's updates."""
    return [
        monitor.update(t0 + k * DT, Q.tolist(), [0.0] * 4, tau) for k, tau in enumerate(torques)
    ]


def at_rest(mass, settings=BANDS, assumed=None):
    robot = ROBOT.with_payload(mass=mass if assumed is None else assumed)
    monitor = Monitor(robot, settings)
    feed(monitor, [held(mass)] * 300)
    return monitor


def test_at_rest_with_the_announced_payload_nothing_is_flagged():
    monitor = at_rest(300.0)
    state = monitor.state
    assert not state.collision and state.payload_loss == 0.0
    assert np.max(np.abs(state.residual)) < 1e-6
    assert monitor.consistent() and monitor.collisions == 0


def test_a_constant_push_settles_on_j_transpose_f():
    monitor = at_rest(300.0)
    force = (600.0, -400.0, 300.0)
    ups = feed(monitor, [held(300.0, force)] * 100, t0=0.3)
    expected = pt.jacobian(ROBOT, Q).T @ np.append(force, 0.0)
    r = np.array(ups[-1].state.residual)
    # 100 ms = 10 time constants of K = 100/s: e^-10 of the step is left
    np.testing.assert_allclose(r, expected, atol=1e-4 * np.abs(expected).max())
    assert ups[-1].state.collision


def test_an_unannounced_drop_at_rest_is_a_payload_mismatch_not_a_collision():
    monitor = at_rest(300.0)
    ups = feed(monitor, [held(0.0)] * 200, t0=0.3)
    assert not any(u.state.collision for u in ups)
    per_kg = pt.gravity_torque(ROBOT, Q, payload_mass=1.0) - pt.gravity_torque(ROBOT, Q, 0.0)
    first = next(k for k, u in enumerate(ups) if u.state.payload_loss > 0.0)
    assert ups[first].payload_changed and ups[first].publish  # published at once
    assert not monitor.consistent()
    loss = ups[-1].state.payload_loss
    np.testing.assert_allclose(ups[-1].state.residual, loss * per_kg, rtol=1e-6, atol=1e-6)
    assert loss == pytest.approx(300.0, rel=1e-4)
    level, message, _ = monitor.report()
    assert level == 1 and 'payload mismatch' in message and monitor.payload_events == 1


def test_an_upward_push_at_rest_heading_for_half_the_payload_is_a_loss_the_price_of_the_check():
    """An upward force at tool0 is a lost mass on every joint: a drop loses the bag whole, so
    a push is taken for a loss only when it heads for half the payload's weight or more."""
    monitor = at_rest(300.0)
    ups = feed(monitor, [held(300.0, (0.0, 0.0, 2000.0))] * 100, t0=0.3)
    assert not any(u.state.collision for u in ups)
    assert ups[-1].state.payload_loss == pytest.approx(2000.0 / ROBOT.gravity, rel=1e-3)
    # a third of the payload's weight: a push, flagged once the excursion is DROP_LOOKBACK old
    monitor = at_rest(300.0)
    ups = feed(monitor, [held(300.0, (0.0, 0.0, 1000.0))] * 100, t0=0.3)
    assert all(u.state.payload_loss == 0.0 for u in ups) and ups[-1].state.collision
    out = next(k for k, u in enumerate(ups) if max(np.abs(u.state.residual)
                                                  / u.state.threshold) > 1.0)  # fmt: skip
    onset = next(k for k, u in enumerate(ups) if u.onset)
    assert round((onset - out) * DT, 9) == pytest.approx(DROP_LOOKBACK, abs=DT)
    assert monitor.consistent()
    # without the check, or without a payload to lose, it is a collision from the start
    for monitor in (
        at_rest(300.0, BANDS._replace(drop_check=False)),
        at_rest(0.0),
    ):
        ups = feed(monitor, [held(monitor.observer.payload_mass, (0, 0, 2000.0))] * 100, 0.3)
        assert ups[-1].state.collision and ups[-1].state.payload_loss == 0.0
        out = next(k for k, u in enumerate(ups) if max(np.abs(u.state.residual)
                                                      / u.state.threshold) > 1.0)  # fmt: skip
        assert ups[out].onset
    # above the payload's weight the loss cannot explain it
    monitor = at_rest(300.0)
    ups = feed(monitor, [held(300.0, (0.0, 0.0, 4000.0))] * 100, t0=0.3)
    assert ups[-1].state.collision


def test_a_partial_drop_is_a_collision_a_whole_one_a_mismatch_at_any_payload():
    for mass in (200.0, 300.0):
        for left, collision in ((0.7 * mass, True), (0.3 * mass, False), (0.0, False)):
            monitor = at_rest(mass)
            ups = feed(monitor, [held(left)] * 200, t0=0.3)
            assert ups[-1].state.collision is collision, (mass, left)
            assert any(u.state.collision for u in ups) is collision, (mass, left)
            if not collision:
                assert ups[-1].state.payload_loss == pytest.approx(mass - left, rel=1e-4)


def test_a_push_down_or_sideways_is_a_collision_naming_the_loaded_joints():
    for force, loaded in (((0.0, 0.0, -2000.0), {1, 2}), ((0.0, 2000.0, 0.0), {0})):
        monitor = at_rest(300.0)
        ups = feed(monitor, [held(300.0, force)] * 100, t0=0.3)
        onsets = [u for u in ups if u.onset]
        assert len(onsets) == 1 and onsets[0].publish and onsets[0].collision_changed
        named = set().union(*(u.state.joints for u in ups if u.state.collision))
        assert named == loaded
        level, message, values = monitor.report()
        assert level == 2 and 'collision' in message
        assert values['monitor_collisions'] == 1


def test_publishes_at_the_rate_of_measurement_time_and_at_once_on_a_change():
    monitor = Monitor(ROBOT.with_payload(mass=300.0), BANDS._replace(rate=50.0))
    ups = feed(monitor, [held(300.0)] * 200)
    published = [k for k, u in enumerate(ups) if u.publish]
    assert published == list(range(0, 200, 20))
    ups = feed(monitor, [held(300.0, (0.0, 2000.0, 0.0))] * 30, t0=0.2)
    onset = next(k for k, u in enumerate(ups) if u.onset)
    assert ups[onset].publish and not ups[onset - 1].publish
    # a repeated stamp asks for nothing and changes nothing
    again = monitor.update(0.2 + 29 * DT, Q.tolist(), [0.0] * 4, held(300.0))
    assert not again.publish and again.state == ups[-1].state


def test_bands_change_at_run_time_and_the_gain_restarts_the_observer():
    monitor = at_rest(300.0)
    ups = feed(monitor, [held(300.0, (0.0, 300.0, 0.0))] * 100, t0=0.3)
    assert ups[-1].state.collision  # ~700 N*m on the waist, band 200
    monitor.configure(band_constant=(1000.0, 300.0, 300.0, 30.0))
    ups = feed(monitor, [held(300.0, (0.0, 300.0, 0.0))] * 5, t0=0.4)
    assert not ups[-1].state.collision and ups[-1].state.threshold[0] == 1000.0
    monitor.configure(gain=50.0)
    assert monitor.observer.gain == [50.0] * 4 and monitor.state is None
    with pytest.raises(ValueError, match='reaction'):
        monitor.configure(reaction='stop')
    with pytest.raises(ValueError, match='constant'):
        monitor.configure(band_constant=(-1.0, 0.0, 0.0, 0.0))


def test_an_announced_payload_change_is_taken_without_a_residual():
    monitor = at_rest(0.0)
    monitor.set_payload_mass(250.0)
    ups = feed(monitor, [held(250.0)] * 100, t0=0.3)
    assert np.max(np.abs(ups[-1].state.residual)) < 1e-6
    assert monitor.consistent() and monitor.estimate().assumed_mass == 250.0


def test_default_bands_scale_with_the_drive_friction():
    constant, factor = default_bands(ROBOT)
    np.testing.assert_allclose(constant, 2.0 * ROBOT.drive.coulomb)
    assert factor == (0.15,) * 4


def test_fit_bands_covers_every_residual_by_the_margin_with_the_smallest_mean_band():
    rng = np.random.default_rng(0)
    cmd = rng.uniform(-8000.0, 8000.0, (4000, 4))
    residual = (40.0 + 0.03 * np.abs(cmd)) * rng.uniform(-1.0, 1.0, (4000, 4))
    fit = fit_bands(residual, cmd, margin=1.5)
    band = fit.constant + fit.factor * np.abs(cmd)
    assert np.all(1.5 * np.abs(residual) <= band + 1e-9)
    assert np.all(fit.ratio <= 1.0 / 1.5 + 1e-12)
    # the mean band of the optimum is no larger than that of any (c, f) on a finer grid
    for j in range(4):
        mean = np.mean(band[:, j])
        for f in np.linspace(0.0, 0.5, 97):
            c = np.max(1.5 * np.abs(residual[:, j]) - f * np.abs(cmd[:, j]))
            assert mean <= max(c, 0.0) + f * np.mean(np.abs(cmd[:, j])) + 1e-6 * mean
    assert np.all(np.abs(fit.factor - 1.5 * 0.03) < 0.02)
    floor = fit_bands(residual, cmd, margin=1.5, min_constant=500.0)
    assert np.all(floor.constant >= 500.0)
    with pytest.raises(ValueError, match='margin'):
        fit_bands(residual, cmd, margin=0.5)


def test_nonfinite_measurements_are_refused_and_change_nothing():
    monitor = at_rest(300.0)
    state = monitor.state
    with pytest.raises(ValueError, match='non-finite'):
        monitor.update(1.0, Q.tolist(), [math.nan, 0, 0, 0], held(300.0))
    assert monitor.state == state


def test_a_drop_announced_after_the_fact_leaves_no_residual_and_no_collision():
    monitor = at_rest(300.0)
    feed(monitor, [held(0.0)] * 30, t0=0.3)  # dropped: the residual rises, a loss explains it
    assert monitor.state.payload_loss > 0.0 and not monitor.consistent()
    monitor.set_payload_mass(0.0)  # the cell reports it
    ups = feed(monitor, [held(0.0)] * 100, t0=0.33)
    assert not any(u.state.collision for u in ups) and monitor.collisions == 0
    assert np.max(np.abs(ups[0].state.residual)) < 1.0  # the part the loss explained, gone
    assert monitor.consistent()
