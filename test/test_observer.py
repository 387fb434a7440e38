"""Momentum observer, collision detection and payload estimation on a simulation of the model.

The simulation is the core's own closed-chain model with the drive (rotor inertia, viscous and
smooth Coulomb friction) integrated by RK4 at 1 kHz, with the Kane velocity torques C qd and a
solve with M + N^2 J_m: the observer uses neither (it integrates C^T qd = dT/dq and never
inverts M). The arm tracks a multi-sine with feedforward + PD; the torque is held over each
step (a sampled drive: the observers here are told so, ``held_torque='starting'``, but one test
runs the default trapezoid rule on it). External forces act at the TCP as J^T F. Measurement noise
is added to the torques the observer reads, not to the dynamics.
"""

import math
import time

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.control.observer import (
    CollisionDetector,
    MomentumObserver,
    PayloadEstimator,
)
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.core.model import build_robot

FULL = pt.load_robot(model='full')
PAPER = pt.load_robot(model='paper')
DT = 1e-3
K = 100.0  # the observer's default gain, 1/s
QC = np.array([0.0, 1.45, -0.55, 0.0])
AMP = np.array([0.5, 0.25, 0.3, 1.0])
FREQ = 2 * np.pi * np.array([0.4, 0.6, 0.5, 0.7])
EFFORT = FULL.limits.effort
BAND = FULL.drive.coulomb  # the bands' constant part: the drive's Coulomb friction
FACTOR = 0.1


def desired(t, phase=0.0):
    a = FREQ * np.asarray(t)[..., None] + phase
    return QC + AMP * np.sin(a), AMP * FREQ * np.cos(a), -AMP * FREQ**2 * np.sin(a)


def held_observer(robot=FULL, **kwargs):
    """The observer as the simulated drive needs it: each torque held from its stamp on."""
    return MomentumObserver(robot, held_torque='starting', **kwargs)


def simulate(truth, duration, nominal=None, mass=None, force=None, batch=1, stamps=None):
    """The truth robot with its drive, tracking ``desired`` (or holding QC with ``rest``).

    ``force(t, q)`` gives the TCP wrench [Fx, Fy, Fz, Mz] per trial (batch, 4) or None;
    ``mass(t)`` the truth payload (kg), or a constant. The feedforward uses ``nominal``.
    ``stamps``: the sample times (default every ms up to ``duration``); the controller runs
    at each and its torque is held to the next.
    """
    nominal = truth if nominal is None else nominal
    drive = truth.drive
    Jr = np.diag(drive.gear_ratio**2 * drive.rotor_inertia)
    t_ = np.arange(int(round(duration / DT)) + 1) * DT if stamps is None else np.asarray(stamps)
    n = len(t_) - 1
    mass_at = mass if callable(mass) else (lambda t: mass)
    qs, qds, qdds = desired(t_)
    ff = np.array(
        [drive_torques(nominal, qs[k], qds[k], qdds[k], mass_at(t)).total for k, t in enumerate(t_)]
    )
    M0 = np.diag(pt.mass_matrix(nominal, QC)) + np.diag(Jr)
    Kp, Kd = M0 * 20.0**2, M0 * 2 * 0.7 * 20.0

    def external(t, q):
        F = None if force is None else force(t, q)
        if F is None:
            return np.zeros_like(q)
        return np.einsum('...ji,...j->...i', pt.jacobian(truth, q), F)

    def accel(t, q, qd, tau, m):
        M = pt.mass_matrix(truth, q, m) + Jr
        bias = pt.inverse_dynamics(truth, q, qd, np.zeros_like(q), m).total
        friction = drive.viscous * qd + drive.coulomb * np.tanh(qd / drive.friction_band)
        rhs = tau + external(t, q) - bias - friction
        return np.linalg.solve(M, rhs[..., None])[..., 0]

    q, qd = np.tile(qs[0], (batch, 1)), np.tile(qds[0], (batch, 1))
    out = {k: np.empty((n + 1, batch, 4)) for k in ('q', 'qd', 'qdd', 'tau', 'ext')}
    for k in range(n + 1):
        t, m = t_[k], mass_at(t_[k])
        tau = ff[k] + Kp * (qs[k] - q) + Kd * (qds[k] - qd)
        k1 = accel(t, q, qd, tau, m)
        out['q'][k], out['qd'][k], out['qdd'][k], out['tau'][k] = q, qd, k1, tau
        out['ext'][k] = external(t, q)
        if k == n:
            break
        h = t_[k + 1] - t
        # the force switches at samples, as the torque: every stage takes the step's start
        k2 = accel(t, q + h / 2 * qd, qd + h / 2 * k1, tau, m)
        k3 = accel(t, q + h / 2 * (qd + h / 2 * k1), qd + h / 2 * k2, tau, m)
        k4 = accel(t, q + h * (qd + h / 2 * k2), qd + h * k3, tau, m)
        q = q + h * qd + h * h / 6 * (k1 + k2 + k3)
        qd = qd + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    out['t'] = t_
    out['cmd'] = np.broadcast_to(ff[:, None], out['tau'].shape)
    return out


def noisy(sim, level, seed):
    """The measured torques: the applied ones plus white noise of ``level`` x the effort limit."""
    rng = np.random.default_rng(seed)
    return sim['tau'] + level * EFFORT * rng.standard_normal(sim['tau'].shape)


def run(sim, trial=0, observer=None, detector=None, estimator=None, tau=None, announce=None):
    """Feed one trial to the monitors; residuals (n, 4), flags (n, 4), estimates per sample."""
    observer = held_observer() if observer is None else observer
    tau = sim['tau'] if tau is None else tau
    residual, flags, estimates = [], [], []
    for k, t in enumerate(sim['t']):
        r = observer.update(t, sim['q'][k, trial], sim['qd'][k, trial], tau[k, trial])
        residual.append(r)
        if announce is not None and t >= announce[0]:
            # the simulated mass changes at this sample (held from it on): announced with it
            observer.set_payload_mass(announce[1])
            if estimator is not None:
                estimator.set_assumed_mass(announce[1])
            announce = None
        if detector is not None:
            state = detector.check(r, sim['cmd'][k, trial])
            flags.append([j in state.joints for j in range(4)])
        if estimator is not None:
            estimator.add(observer.increment)
            estimates.append(estimator.estimate())
    return np.array(residual), np.array(flags, dtype=bool), estimates


def first_order_lag(signal, t, gain=K):
    """The reference response of dr/dt = K (u - r) to ``signal`` held over each step."""
    out = np.zeros_like(signal)
    for k in range(1, len(t)):
        a = math.exp(-gain * (t[k] - t[k - 1]))
        out[k] = a * out[k - 1] + (1.0 - a) * signal[k - 1]
    return out


@pytest.fixture(scope='module')
def free_run():
    """1.5 s of the standard multi-sine with 300 kg, no push."""
    return simulate(FULL, 1.5, mass=300.0)


# --------------------------------------------------------------------------------------------
# Residual: zero without push, first-order convergence to J^T F with one
def test_residual_stays_near_zero_without_push(free_run):
    residual, _, _ = run(free_run)
    peak = np.max(np.abs(free_run['tau'][:, 0]), axis=0)
    err = np.max(np.abs(residual), axis=0)
    print(f'\nresidual without push: max |r| = {err.round(3)} N*m, peak torque {peak.round()}')
    assert np.all(err < 1e-4 * peak.max())  # RK4's and the trapezoid's on the state terms
    # the default reads the held torque as a sampled one: off by half of each step's change
    residual, _, _ = run(free_run, observer=MomentumObserver(FULL))
    half_step = 0.5 * np.max(np.abs(np.diff(free_run['tau'][:, 0], axis=0)), axis=0)
    err = np.max(np.abs(residual), axis=0)
    print(
        f'trapezoid on the held torque: max |r| = {err.round(2)}, half a step {half_step.round(2)}'
    )
    assert np.all(err < 1.1 * half_step + 1e-4 * peak)


def constant_push(t, q, start=0.3, F=(900.0, -600.0, 1200.0, 0.0)):
    return None if t < start else np.array([F])


def test_a_torque_reported_for_the_period_ending_at_its_stamp_gives_the_same_residual(free_run):
    """sim.plant's convention: the effort at t_k is what was held over [t_{k-1}, t_k]."""
    starting, _, _ = run(free_run)
    reported = np.concatenate([free_run['tau'][:1], free_run['tau'][:-1]])
    ending, _, _ = run(
        free_run, observer=MomentumObserver(FULL, held_torque='ending'), tau=reported
    )
    assert np.array_equal(starting, ending)
    with pytest.raises(ValueError, match='held_torque'):
        MomentumObserver(FULL, held_torque='before')


@pytest.mark.parametrize('robot', [FULL, PAPER], ids=['full', 'paper'])
def test_residual_converges_to_the_external_torque_with_time_constant_one_over_k(robot):
    sim = simulate(robot, 0.6, mass=300.0, force=constant_push)
    residual, _, _ = run(sim, observer=held_observer(robot))
    ext = sim['ext'][:, 0]
    reference = first_order_lag(ext, sim['t'])
    scale = np.max(np.abs(ext), axis=0)
    lag_err = np.max(np.abs(residual - reference), axis=0)
    print(f'\n{robot.model}: |r - lag(J^T F)| <= {lag_err.round(2)} N*m of J^T F {scale.round()}')
    assert np.all(lag_err <= 0.01 * scale + 20.0)
    # one time constant after the onset: 1 - 1/e of the step on the joints it loads most
    k_on = int(round(0.3 / DT))
    j = int(np.argmax(scale))
    frac = residual[k_on + int(round(1 / (K * DT))), j] / ext[k_on + 10, j]
    assert abs(frac - (1 - math.exp(-1))) < 0.02
    # settled (5 time constants on): within 5 % of J^T F (in motion J^T F drifts, and the lag
    # trails it by dtau/dt / K), and the unloaded wrist stays at zero
    settled = slice(k_on + 50, None)
    loaded = scale > 1.0
    rel = np.max(np.abs(residual[settled] - ext[settled]), axis=0)[loaded] / scale[loaded]
    print(
        f'settled: |r - J^T F| / max |J^T F| <= {rel.round(4)} on joints {np.flatnonzero(loaded)}'
    )
    assert np.all(rel < 0.05)
    assert np.all(np.abs(residual[:, ~loaded]) < 20.0)


def test_residual_estimates_minus_the_friction_when_friction_is_left_out(free_run):
    """Sign convention: tau_ext is what the measured torque does not explain; the friction."""
    residual, _, _ = run(free_run, observer=held_observer(friction=False))
    d = FULL.drive
    qd = free_run['qd'][:, 0]
    friction = d.viscous * qd + d.coulomb * np.tanh(qd / d.friction_band)
    reference = first_order_lag(-friction, free_run['t'])
    # the smooth sign reverses within ms at reversals: compare where the lag has caught up
    moving = np.all(np.abs(qd) > 0.1, axis=1)
    moving[:100] = False
    err = np.max(np.abs(residual - reference)[moving], axis=0)
    print(f'\nfriction left out: |r + lag(friction)| <= {err.round(2)}')
    assert np.all(err < 0.05 * d.coulomb + 15.0)


# --------------------------------------------------------------------------------------------
# Collision detection
def pushes_2kN(t, q):
    """Four trials: 2 kN for 50 ms at 0.25 s, radial, tangential, down, and radial + up."""
    F = np.zeros((4, 4))
    if 0.25 <= t < 0.30:
        c, s = np.cos(q[:, 0]), np.sin(q[:, 0])
        F[0, :2] = 2000.0 * np.column_stack([c, s])[0]
        F[1, :2] = 2000.0 * np.column_stack([-s, c])[1]
        F[2, 2] = -2000.0
        F[3, :3] = 2000.0 / math.sqrt(2.0) * np.array([c[3], s[3], 1.0])
    return F


@pytest.fixture(scope='module')
def push_runs():
    return simulate(FULL, 0.45, mass=300.0, force=pushes_2kN, batch=4)


def test_2kN_push_is_flagged_within_a_few_ms_naming_the_loaded_joints(push_runs):
    sim = push_runs
    tau = noisy(sim, 0.01, seed=3)
    k_on = int(round(0.25 / DT))
    for trial in range(4):
        detector = CollisionDetector(BAND, FACTOR)
        _, flags, _ = run(sim, trial, detector=detector, tau=tau)
        assert not flags[:k_on].any(), f'trial {trial}: false alarm before the push'
        hit = np.flatnonzero(flags[k_on:].any(axis=1))
        latency = hit[0] * DT * 1e3
        ext = np.abs(sim['ext'][k_on + 5, trial])
        band = BAND + FACTOR * np.abs(sim['cmd'][k_on, trial])
        named = set(np.flatnonzero(flags[k_on : k_on + 50].any(axis=0)).tolist())
        print(
            f'\n2 kN trial {trial}: flagged after {latency:.0f} ms, joints {sorted(named)}, '
            f'J^T F / band = {(ext / band).round(2)}'
        )
        assert latency <= 3.0
        assert {j for j in range(4) if ext[j] > 1.5 * band[j]} <= named
        assert named <= {j for j in range(4) if ext[j] > 0.5 * band[j]}
    # the tangential push loads the waist only, the vertical one the arm only
    assert np.all(np.abs(sim['ext'][k_on + 5, 1, 1:]) < 1e-6)
    assert np.all(np.abs(sim['ext'][k_on + 5, 2, [0, 3]]) < 1e-6)


def flag_times(residual, cmd, factor):
    detector = CollisionDetector(BAND, factor)
    return np.array([detector.check(r, c).collision for r, c in zip(residual, cmd)])


def test_500N_pushes_in_motion_are_detected_within_50ms():
    """Random directions and onsets; tabulated for two proportional band factors."""
    rng = np.random.default_rng(11)
    n = 20
    start = rng.uniform(0.15, 0.5, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    F = np.zeros((n, 4))
    F[:, :3] = 500.0 * direction

    def force(t, q):
        return F * ((start <= t) & (t < start + 0.05))[:, None]

    sim = simulate(FULL, 0.6, mass=300.0, force=force, batch=n)
    tau = noisy(sim, 0.01, seed=12)
    table = {}
    for trial in range(n):
        residual, _, _ = run(sim, trial, tau=tau)
        k_on = int(math.ceil(start[trial] / DT - 1e-9))
        push = slice(k_on, k_on + 50)
        cmd = sim['cmd'][:, trial]
        for factor in (0.05, 0.1):
            flags = flag_times(residual, cmd, factor)
            assert not flags[:k_on].any(), f'trial {trial}: false alarm'
            band = BAND + factor * np.abs(cmd[push])
            visible = np.max(np.abs(sim['ext'][push, trial]) / band) > 1.2
            hit = np.flatnonzero(flags[push])
            latency = hit[0] * DT * 1e3 if len(hit) else None
            table.setdefault(factor, []).append((visible, latency))
            if visible:
                assert latency is not None, f'trial {trial}: J^T F over 1.2 x band, not flagged'
    print()
    for factor, rows in table.items():
        found = [lat for _, lat in rows if lat is not None]
        print(
            f'500 N, {n} random directions in motion, band = Coulomb + {factor} |tau_cmd|: '
            f'detected {len(found)}/{n} ({sum(v for v, _ in rows)} with J^T F > 1.2 band), '
            f'latency median {np.median(found):.0f} ms, max {np.max(found):.0f} ms'
        )
    assert sum(lat is not None for _, lat in table[0.05]) >= 0.95 * n


def test_no_false_alarm_without_push_and_the_margin_is_printed(free_run):
    worst = {0.05: np.zeros(4), 0.1: np.zeros(4)}
    cmd = free_run['cmd'][:, 0]
    for seed in range(3):
        residual, _, _ = run(free_run, tau=noisy(free_run, 0.01, seed=20 + seed))
        for factor in worst:
            assert not flag_times(residual, cmd, factor).any()
            ratio = np.max(np.abs(residual) / (BAND + factor * np.abs(cmd)), axis=0)
            worst[factor] = np.maximum(worst[factor], ratio)
    for factor, ratio in worst.items():
        print(
            f'\nno push, 1 % torque noise, band = Coulomb + {factor} |tau_cmd|: '
            f'max |r| / band per joint = {ratio.round(2)} (alarm at 1)'
        )
    assert np.all(worst[0.1] < 0.75)


def test_hysteresis_holds_the_flag_until_the_residual_is_well_inside_the_band():
    detector = CollisionDetector(100.0, 0.0, release=0.8)
    seq = [50.0, 101.0, 95.0, 85.0, 79.0, 90.0, 101.0]
    flagged = [detector.check([x, 0, 0, 0]).collision for x in seq]
    assert flagged == [False, True, True, True, False, False, True]
    plain = CollisionDetector(100.0, 0.0, release=1.0)
    assert [plain.check([x, 0, 0, 0]).collision for x in seq] == [
        False,
        True,
        False,
        False,
        False,
        False,
        True,
    ]
    state = CollisionDetector([10.0, 20.0, 30.0, 5.0], 0.5).check(
        [-16.0, 20.0, -31.0, 1.0], [10.0, -1.0, 0.0, 0.0]
    )
    assert state.collision and state.joints == (0, 2)
    assert state.threshold == (15.0, 20.5, 30.0, 5.0)
    detector.set_bands(constant=200.0)  # at run time: the flag follows the new band
    assert not detector.check([150.0, 0, 0, 0]).collision
    with pytest.raises(ValueError, match='factor'):
        detector.set_bands(factor=[0.1, 0.1, -0.1, 0.1])


# --------------------------------------------------------------------------------------------
# Model error: a 10 % heavier arm shows up as -10 % of the rigid-body torque
def scaled_robot(scale):
    with open(pt.default_config_path(), encoding='utf-8') as f:
        raw = yaml.safe_load(f)
    for body in raw['bodies'].values():
        body['mass'] = scale * float(body['mass'])
        body['inertia'] = (scale * np.asarray(body['inertia'], dtype=float)).tolist()
    return build_robot(raw, model='full', source='scaled copy')


def test_a_ten_percent_mass_error_shows_as_minus_ten_percent_of_the_rigid_torque():
    """The drives deliver 1.1 x what the model expects: the excess reads as an external torque
    opposing the motion, r = -0.1 tau_rigid (lagged), which the bands must cover."""
    truth = scaled_robot(1.1)
    sim = simulate(truth, 0.8, nominal=FULL, mass=330.0)
    residual, _, _ = run(sim)  # the observer on the nominal model, 300 kg
    q, qd, qdd = sim['q'][:, 0], sim['qd'][:, 0], sim['qdd'][:, 0]
    rigid = pt.inverse_dynamics(FULL, q, qd, qdd, payload_mass=300.0).total
    reference = first_order_lag(-0.1 * rigid, sim['t'])
    scale = np.max(np.abs(0.1 * rigid), axis=0)
    err = np.max(np.abs(residual - reference)[100:], axis=0)
    print(
        f'\n10 % mass error: residual up to {np.max(np.abs(residual), axis=0).round()} N*m, '
        f'|r + lag(0.1 tau_rigid)| <= {err.round(1)}'
    )
    assert np.all(err < 0.03 * scale + 15.0)
    # a band must cover it: the proportional part at 0.1 does not everywhere, 0.15 does
    cmd = np.abs(sim['cmd'][:, 0])
    assert np.any(np.abs(residual) > BAND + 0.0 * cmd)
    assert np.all(np.abs(residual) < BAND + 0.15 * cmd)


# --------------------------------------------------------------------------------------------
# Payload
@pytest.mark.parametrize('mass', [0.0, 120.0, 300.0])
def test_payload_estimate_recovers_the_mass_in_motion(mass):
    sim = simulate(FULL, 0.9, mass=mass)
    tau = noisy(sim, 0.01, seed=30)
    estimator = PayloadEstimator(FULL, assumed_mass=mass)
    run(sim, observer=held_observer(payload_mass=mass), estimator=estimator, tau=tau)
    est = estimator.estimate()
    print(
        f'\ntrue {mass:.0f} kg: estimate {est.mass:.2f} +- {est.std_error:.2f} kg '
        f'({est.equations} equations)'
    )
    assert est.moving and est.consistent
    assert abs(est.mass - mass) < 3.0
    assert abs(est.mass - mass) < 4.0 * est.std_error + 0.5
    wrong = PayloadEstimator(FULL, assumed_mass=mass + 60.0)
    run(sim, observer=held_observer(payload_mass=mass), estimator=wrong, tau=tau)
    assert not wrong.estimate().consistent


def test_announced_pick_keeps_the_residual_and_an_unannounced_drop_is_a_mismatch():
    pick, drop = 0.2, 0.75

    def mass(t):
        return 300.0 if pick <= t < drop else 0.0

    sim = simulate(FULL, 1.2, mass=mass)
    tau = noisy(sim, 0.01, seed=40)
    estimator = PayloadEstimator(FULL, assumed_mass=0.0)
    observer = held_observer(payload_mass=0.0)
    residual, _, estimates = run(
        sim, observer=observer, estimator=estimator, tau=tau, announce=(pick, 300.0)
    )
    t = sim['t']
    before = t < drop
    band = BAND + FACTOR * np.abs(sim['cmd'][:, 0])
    assert np.all(np.abs(residual[before]) < 0.5 * band[before])  # the announced pick: no jump
    after_pick = [e for e, tk in zip(estimates, t) if pick + 0.45 <= tk < drop]
    assert all(e.consistent and abs(e.mass - 300.0) < 5.0 for e in after_pick)
    off = [tk for e, tk in zip(estimates, t) if pick <= tk < drop and not abs(e.mass - 300) < 5]
    print(f'\nannounced pick of 300 kg: within 5 kg from {(off[-1] - pick) * 1e3:.0f} ms on')
    flagged = [tk for e, tk in zip(estimates, t) if tk >= drop and not e.consistent]
    assert flagged, 'the drop was never flagged'
    print(
        f'\nunannounced drop of 300 kg: payload mismatch after {(flagged[0] - drop) * 1e3:.0f} ms'
    )
    assert flagged[0] - drop < 0.1
    final = estimates[-1]
    assert abs(final.mass) < 5.0 and not final.consistent
    # the drop is a persistent step of J^T m g e_z in the residual
    assert np.max(np.abs(residual[t >= drop + 0.1]), axis=0)[1] > 1000.0


def test_payload_at_rest_is_a_bound_from_static_friction_containing_the_truth():
    """At rest the drives hold the load together with an unknown static friction."""
    q = QC
    g0 = pt.gravity_torque(FULL, q, payload_mass=0.0)
    g1 = pt.gravity_torque(FULL, q, payload_mass=1.0) - g0
    rng = np.random.default_rng(50)
    mass = 200.0
    for stiction in ([0.0] * 4, [60.0, -140.0, 120.0, 0.0], [-90.0, 145.0, -148.0, 15.0]):
        estimator = PayloadEstimator(FULL, assumed_mass=mass)
        observer = held_observer(payload_mass=mass)
        for k in range(500):
            tau = g0 + mass * g1 - np.array(stiction) + 0.002 * EFFORT * rng.standard_normal(4)
            observer.update(k * DT, q, np.zeros(4), tau)
            estimator.add(observer.increment)
        est = estimator.estimate()
        fs = FULL.drive.coulomb
        # the tightest joint's bound, by hand: m = (tau - g0 +- Fs) / g1
        width = 2.0 * min(fs[j] / abs(g1[j]) for j in (1, 2))
        print(
            f'\nat rest, stiction {stiction}: [{est.lower:.1f}, {est.upper:.1f}] kg '
            f'(width {est.upper - est.lower:.1f}, by hand <= {width:.1f})'
        )
        assert not est.moving and math.isnan(est.std_error)
        assert est.lower - 1.0 <= mass <= est.upper + 1.0
        assert est.upper - est.lower <= width + 1.0
        assert est.consistent


def test_payload_estimator_without_data_and_after_an_announcement():
    estimator = PayloadEstimator(FULL, assumed_mass=100.0)
    est = estimator.estimate()
    assert math.isnan(est.mass) and est.consistent and est.equations == 0
    assert est.lower == -math.inf and est.upper == math.inf
    estimator.set_assumed_mass(250.0)
    assert estimator.estimate().assumed_mass == 250.0
    with pytest.raises(ValueError, match='assumed mass'):
        estimator.set_assumed_mass(-1.0)
    with pytest.raises(ValueError, match='segment'):
        PayloadEstimator(FULL, window=0.01, segment=0.02)


# --------------------------------------------------------------------------------------------
# Measurement handling
def test_irregular_stamps_give_the_lag_of_the_external_torque():
    """Stamps 0.3 to 3 ms apart, the torque held between them: still the lag of J^T F."""
    rng = np.random.default_rng(60)
    stamps = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3e-3, 3e-3, 400))])
    sim = simulate(
        FULL, 0.0, mass=300.0, force=lambda t, q: constant_push(t, q, start=0.2), stamps=stamps
    )
    residual, _, _ = run(sim)
    ext = sim['ext'][:, 0]
    reference = first_order_lag(ext, stamps)
    scale = np.max(np.abs(ext), axis=0)
    err = np.max(np.abs(residual - reference), axis=0)
    print(
        f'\nirregular stamps (dt {np.diff(stamps).min() * 1e3:.2f}-'
        f'{np.diff(stamps).max() * 1e3:.2f} ms): |r - lag(J^T F)| <= {err.round(2)} N*m'
    )
    assert np.all(err < 1e-3 * scale.max())


def test_first_sample_duplicates_gaps_and_time_going_back():
    observer = MomentumObserver(FULL)
    q, qd, tau = QC, [0.1, 0.2, -0.1, 0.3], [500.0, 9000.0, 5000.0, 10.0]
    assert np.all(observer.update(1.0, q, qd, tau) == 0.0)
    assert observer.increment is None
    r1 = observer.update(1.001, q, qd, tau)
    assert observer.increment is not None and np.any(r1 != 0.0)
    assert np.array_equal(observer.update(1.001, q, qd, tau), r1)  # a duplicate: ignored
    assert observer.increment is None
    assert np.all(observer.update(1.2, q, qd, tau) == 0.0)  # a gap over max_gap: restart
    assert np.all(observer.update(0.5, q, qd, tau) == 0.0)  # time went back: restart
    samples = observer.samples
    with pytest.raises(ValueError, match='non-finite'):
        observer.update(0.501, q, [0.0, math.nan, 0.0, 0.0], tau)
    with pytest.raises(ValueError, match='4 values'):
        observer.update(0.501, q, qd, tau[:3])
    assert observer.samples == samples  # a refused measurement changes nothing
    observer.reset()
    assert observer.samples == 0 and np.all(observer.residual == 0.0)


def test_configuration_is_validated():
    with pytest.raises(ValueError, match='gain'):
        MomentumObserver(FULL, gain=0.0)
    with pytest.raises(ValueError, match='gain'):
        MomentumObserver(FULL, gain=[100.0, 100.0])
    with pytest.raises(ValueError, match='payload_mass'):
        MomentumObserver(FULL, payload_mass=-3.0)
    with pytest.raises(ValueError, match='release'):
        CollisionDetector(100.0, release=0.0)
    with pytest.raises(ValueError, match='constant'):
        CollisionDetector(-1.0)
    no_drive = build_robot(
        {k: v for k, v in yaml.safe_load(open(pt.default_config_path())).items() if k != 'drive'},
        model='full',
        source='no drive',
    )
    with pytest.raises(ValueError, match='drive'):
        MomentumObserver(no_drive, friction=True)
    observer = MomentumObserver(no_drive)  # rigid body only
    assert not observer.friction and not observer.rotor_inertia


def test_cost_per_update_is_printed(free_run):
    """Observer + payload segment + collision check per measurement; printed, not asserted."""
    observer = MomentumObserver(FULL)
    estimator = PayloadEstimator(FULL)
    detector = CollisionDetector(BAND, FACTOR)
    rows = [
        (t, q.tolist(), qd.tolist(), tau.tolist(), cmd.tolist())
        for t, q, qd, tau, cmd in zip(
            free_run['t'],
            free_run['q'][:, 0],
            free_run['qd'][:, 0],
            free_run['tau'][:, 0],
            free_run['cmd'][:, 0],
        )
    ]
    best = {}
    for _ in range(3):
        observer.reset()
        estimator.reset()
        t0 = time.perf_counter()
        for t, q, qd, tau, _ in rows:
            observer.update(t, q, qd, tau)
        t1 = time.perf_counter()
        observer.reset()
        for t, q, qd, tau, cmd in rows:
            r = observer.update(t, q, qd, tau)
            estimator.add(observer.increment)
            detector.check(r, cmd)
        t2 = time.perf_counter()
        for key, value in (('observer', t1 - t0), ('all', t2 - t1)):
            best[key] = min(best.get(key, math.inf), value / len(rows) * 1e6)
    evaluate = pt.momentum_evaluator(FULL, 0.0, per_kg=True)
    q, qd = rows[10][1], rows[10][2]
    t0 = time.perf_counter()
    for _ in range(2000):
        evaluate(q, qd)
    model = (time.perf_counter() - t0) / 2000 * 1e6
    ref_rows = [rows[10][1]], [rows[10][2]], [[0.0] * 4]
    t0 = time.perf_counter()
    for _ in range(2000):
        pt.inverse_dynamics_rows(FULL, *ref_rows)
    ref = (time.perf_counter() - t0) / 2000 * 1e6
    print(
        f'\ncost per /joint_states message: observer {best["observer"]:.1f} us, with payload '
        f'segment and collision check {best["all"]:.1f} us (model evaluation {model:.1f} us; '
        f'inverse_dynamics_rows of one state {ref:.1f} us on the same machine)'
    )
