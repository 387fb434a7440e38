"""The monitoring proof, shortened, on the simulated cell without ROS (sim/lockstep.py).

The truth robot is the packaged YAML perturbed by 10-40 % (sim/truth.py, MuJoCo with stiction);
the node runs on a model identified from it (simulated excitation samples, 1.5 % noise), drives
it through a JTC (``[effort]``, PID of the 5 Hz rule plus the node's feedforward), and reads
measured efforts with noise of 1.5 % of each joint's peak torque over the standard cycle. The
bands come from ``pt1300 monitor-calibrate`` on a recording of one collision-free cycle (its own
noise seed); the runs that judge them use other seeds. Expectations: ``J^T [F, M_z]`` of the
pushes (the core's Jacobian at the measured state), the payload the plant carries. The full
proof (30 cycles, trials by the hundred, the detection table) is bench/monitoring.py.
"""

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main as pt1300
from pt1300_dynamics.control.monitor import MonitorSettings, default_bands, fit_bands
from pt1300_dynamics.ident import bag
from pt1300_dynamics.sim.lockstep import LockstepCell, run_cycle, standard_cycle
from pt1300_dynamics.sim.truth import truth_robot

pytest.importorskip('cvxpy')
pytest.importorskip('mujoco')
from monitoring_fixtures import cycle_noise, identified_model  # noqa: E402

NOMINAL = pt.load_robot()
TRUTH_SEED = 11
CALIBRATION_SEED, JUDGE_SEED, DROP_SEED = 1001, 2001, 2002
PAYLOAD_TOPIC = '/monitor/payload'


@pytest.fixture(scope='module')
def truth():
    return truth_robot(NOMINAL, seed=TRUTH_SEED)


@pytest.fixture(scope='module')
def model(truth, tmp_path_factory):
    """The identified model, as the node loads it (a YAML)."""
    path = tmp_path_factory.mktemp('monitoring') / 'identified.yaml'
    return identified_model(NOMINAL, truth, path), path


@pytest.fixture(scope='module')
def cycle(model, truth):
    """The standard cycle timed for 300 kg on the model; the torque noise of the rule."""
    robot, _ = model
    loaded, empty, q0 = standard_cycle(robot, 300.0)
    return loaded, empty, q0, cycle_noise(truth, loaded, empty)


def cell_of(model, truth, cycle, settings, seed):
    robot, _ = model
    _, _, q0, noise = cycle
    cell = LockstepCell(
        truth,
        robot,
        initial_positions=q0,
        monitor=settings,
        torque_noise=noise,
        noise_seed=seed,
    )
    cell.run(0.2)  # the loops take up the hold
    cell.monitor.reset()
    return cell


def schedule_of(cell):
    """The payload announced over time, as the node publishes it on monitor/payload."""
    rows = [(t, e.assumed_mass) for t, e in zip(cell.log['t'], cell.log['estimate']) if e]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


@pytest.fixture(scope='module')
def calibrated(model, truth, cycle, tmp_path_factory):
    """One collision-free cycle with a 300 kg pick, recorded, and the bands learned from it."""
    robot, path = model
    loaded, empty, _, _ = cycle
    cell = cell_of(model, truth, cycle, MonitorSettings(*default_bands(robot)), CALIBRATION_SEED)
    start = cell.time  # the monitor's first measurement: the recording starts there
    run_cycle(cell, loaded, empty, 300.0)
    a = {k: v[cell.log['t'].index(start) :] for k, v in cell.arrays().items()}
    tmp = tmp_path_factory.mktemp('calibration')
    t_pay, m_pay = schedule_of(cell)
    bag.write_joint_states(
        tmp / 'good_run',
        '/joint_states',
        a['t'],
        robot.joint_names,
        a['q'],
        a['qd'],
        a['effort'],
        payload=(PAYLOAD_TOPIC, t_pay, m_pay),
    )
    out = tmp / 'params.yaml'
    status = pt1300(
        ['monitor-calibrate', '--config', str(path), '--bag', str(tmp / 'good_run')]
        + ['--margin', '1.5', '--out', str(out)]
    )
    assert status == 0
    params = yaml.safe_load(out.read_text())['dynamics_node']['ros__parameters']
    changes = t_pay[1:][np.diff(m_pay) != 0.0]
    return params, a, changes, tmp, path


def test_calibration_from_the_bag_equals_the_bands_of_the_cells_own_residuals(calibrated):
    params, a, changes, _, _ = calibrated
    keep = np.ones(len(a['t']), dtype=bool)
    for t in changes:  # left out around each announced change (monitor-calibrate's default)
        keep &= np.abs(a['t'] - t) > 0.25
    assert len(changes) == 2 and 0 < np.count_nonzero(~keep) < 1100
    fit = fit_bands(a['residual'][keep], a['commanded'][keep], margin=1.5)
    np.testing.assert_allclose(params['monitor_band_constant'], fit.constant, atol=2e-3)
    np.testing.assert_allclose(params['monitor_band_factor'], fit.factor, atol=1e-4)
    assert params['monitor_effort_timing'] == 'ending' and params['monitor_gain'] == 100.0
    print(
        f'\nbands learned (margin 1.5): {params["monitor_band_constant"]} N m + '
        f'{params["monitor_band_factor"]} |tau|; peak residual {fit.peak.round(1)}'
    )


def settings_of(params):
    return MonitorSettings(
        tuple(params['monitor_band_constant']), tuple(params['monitor_band_factor'])
    )


def direction(rng):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


@pytest.fixture(scope='module')
def judged(model, truth, cycle, calibrated):
    """A 150 kg cycle (another seed): the first 0.6 s of motion undisturbed, then pushes.

    Loaded leg: 2 kN (tangential and a little up) at 0.8 s, 500 N at 1.15 and 1.5 s; empty leg:
    500 N every 0.3 s; the 500 N directions random.
    """
    params = calibrated[0]
    loaded, empty, _, _ = cycle
    rng = np.random.default_rng(JUDGE_SEED)
    pushes = []
    plan = {
        'loaded': ((0.8, 2000.0), (1.15, 500.0), (1.5, 500.0)),
        'empty': tuple((dt, 500.0) for dt in (0.1, 0.4, 0.7, 1.0, 1.3)),
    }

    def on_leg(cell, name, start, end):
        for dt, f in plan[name]:
            if f == 2000.0:
                force = f * np.array([0.0, 1.0, 0.3]) / np.hypot(1.0, 0.3)
            else:
                force = f * direction(rng)
            pushes.append((cell.push(force, 0.05, start=start + dt), 0.05, force, f))

    cell = cell_of(model, truth, cycle, settings_of(params), JUDGE_SEED)
    events = run_cycle(cell, loaded, empty, 150.0, dwell=0.2, on_leg=on_leg)
    return cell.arrays(), events, pushes


def first_flag(a, start, window):
    t = a['t']
    k0, k1 = np.searchsorted(t, start, side='right'), np.searchsorted(t, start + window)
    hit = np.flatnonzero(a['collision'][k0:k1])
    return None if not len(hit) else k0 + int(hit[0])


def test_a_2kN_push_is_flagged_within_10ms_naming_the_loaded_joints(judged):
    a, _, pushes = judged
    (start, duration, force, _) = next(p for p in pushes if p[3] == 2000.0)
    k = first_flag(a, start, 0.05)
    assert k is not None, '2 kN push not flagged'
    latency = a['t'][k] - start
    named = set().union(*a['joints'][k : k + 10])
    k_on = np.searchsorted(a['t'], start, side='right')
    ext = np.abs(a['external'][k_on + 5])
    band = a['threshold'][k_on]
    print(
        f'\n2 kN at {start:.3f} s: flagged after {latency * 1e3:.0f} ms, joints {sorted(named)}, '
        f'J^T F / band {(ext / band).round(2)}'
    )
    assert latency <= 0.010
    assert {j for j in range(4) if ext[j] > 1.5 * band[j]} <= named
    assert named <= {j for j in range(4) if ext[j] > 0.5 * band[j]}


def test_500N_pushes_in_motion_are_detected_within_50ms(judged):
    a, _, pushes = judged
    found = []
    for start, _, _, f in pushes:
        if f != 500.0:
            continue
        k = first_flag(a, start, 0.05)
        found.append(None if k is None else a['t'][k] - start)
    hits = [x for x in found if x is not None]
    print(
        f'\n500 N, {len(found)} random directions in motion: {len(hits)} detected, latency '
        f'{np.round(np.array(hits) * 1e3).astype(int).tolist()} ms'
    )
    assert len(hits) >= len(found) - 1  # >= 95 % is the bench's (hundreds of trials)


def test_no_false_alarm_outside_the_pushes_and_the_payload_within_5kg_after_05s(judged):
    a, events, pushes = judged
    t = a['t']
    pushed = np.zeros(len(t), dtype=bool)
    for start, duration, _, _ in pushes:
        pushed |= (t > start) & (t <= start + duration + 0.15)  # the residual's decay
    false = a['collision'] & ~pushed
    assert not false.any(), f'false alarm at {t[false][:5]} s'
    assert a['consistent'][t < events['loaded'][0] + 0.75].all()  # before the first push
    k = np.searchsorted(t, events['loaded'][0] + 0.5)
    est = next(e for e in a['estimate'][k:] if e is not None)
    print(f'\n150 kg picked: {est.mass:.2f} +- {est.std_error:.2f} kg 0.5 s into the motion')
    assert est.moving and abs(est.mass - 150.0) <= 5.0


@pytest.fixture(scope='module')
def dropped(model, truth, cycle, calibrated):
    """300 kg picked; a constant 1 kN push during the swing; then the bag drops, unannounced."""
    params = calibrated[0]
    loaded, _, _, _ = cycle
    cell = cell_of(model, truth, cycle, settings_of(params), DROP_SEED)
    cell.pick(300.0)
    cell.run(0.3)
    end = cell.send(loaded)
    start = end - loaded.t[-1]
    force = np.array([300.0, -600.0, -700.0])  # ~1 kN
    push = cell.push(force, 0.5, start=start + 0.45)
    cell.run_until(start + 1.2)
    drop = cell.time
    cell.set_truth_payload(0.0)
    cell.run_until(end + 0.3)
    return cell.arrays(), push, force, drop


def test_the_estimate_of_a_constant_push_settles_within_5_percent_of_j_transpose_f(dropped):
    a, push, _, _ = dropped
    t = a['t']
    settled = (t > push + 0.25) & (t <= push + 0.5)  # 25 time constants on, to its end
    r, ext = a['residual'][settled], a['external'][settled]
    err = np.linalg.norm(np.mean(r - ext, axis=0)) / np.linalg.norm(np.mean(ext, axis=0))
    print(
        f'\nconstant ~1 kN push in motion: mean J^T F {np.mean(ext, 0).round()} N m, mean '
        f'estimate {np.mean(r, 0).round()}, error {100 * err:.1f} % of |J^T F|'
    )
    assert err <= 0.05


def test_an_unannounced_drop_is_a_payload_mismatch_not_a_collision(dropped):
    a, push, _, drop = dropped
    t = a['t']
    after = t > drop
    assert not a['collision'][after].any(), 'the drop was taken for a collision'
    flagged = t[after & ~a['consistent'].astype(bool)]
    assert len(flagged), 'the drop was never flagged'
    print(
        f'\nunannounced drop of 300 kg: payload mismatch after {(flagged[0] - drop) * 1e3:.0f} ms'
    )
    assert flagged[0] - drop <= 0.05
    assert not a['consistent'][t > drop + 0.1].any()  # and it stays so until announced


def test_replay_shows_the_good_run_inside_the_bands_it_taught(calibrated, capsys):
    _, _, _, tmp, path = calibrated
    args = ['replay', '--config', str(path), '--bag', str(tmp / 'good_run')]
    args += ['--payload-topic', PAYLOAD_TOPIC, '--params', str(tmp / 'params.yaml'), '--json']
    capsys.readouterr()
    assert pt1300(args + ['--plot', str(tmp / 'replay.png')]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report['collisions'] == 0
    # the samples around the pick and the place were left out of the fit, not of the replay
    assert max(report['external_torque_over_band_max']) < 1.0
    assert (tmp / 'replay.png').stat().st_size > 10_000
