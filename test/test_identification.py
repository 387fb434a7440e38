"""Identification proof: a robot the model never saw, measured by the MuJoCo prototype.

The "true" robot is the packaged YAML with every body's mass, COM and principal moments changed
by 10-40 % (and its principal axes turned by a few degrees), and friction and rotor inertia
changed alike (seeded: :func:`pt1300_dynamics.sim.truth.perturbed_config`). Its torques come
from MuJoCo (tau = G^T qfrc_inverse, loops closed by equality constraints) plus the drive train
(N^2 J_m qdd, viscous, smooth-sign Coulomb) and
Gaussian noise of 1.5 % of each joint's peak. The identified model must predict *other* motions.
"""

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.design.engineering import STANDARD_CYCLE, motor_sizing
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf
from pt1300_dynamics.ident import regressor as reg
from pt1300_dynamics.sim.truth import perturbed_config

pytest.importorskip('scipy')
pytest.importorskip('cvxpy')
mujoco_model = pytest.importorskip('pt1300_dynamics.validation.mujoco_model')

NOMINAL = pt.load_robot()
FS = 200.0  # Hz, the measurement
PERIODS = 6  # of the 10 s excitation: 60 s
NOISE = 0.015  # of each joint's peak torque


def measured(robot, q, qd, qdd, payload_mass):
    """Joint torques of ``robot`` from MuJoCo plus its drive train (no noise)."""
    d = robot.drive
    rigid = mujoco_model.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload_mass)
    return (
        rigid
        + d.gear_ratio**2 * d.rotor_inertia * qdd
        + d.viscous * qd
        + d.coulomb * np.tanh(qd / d.friction_band)
    )


def rms_percent_of_peak(predicted, reference):
    err = np.sqrt(np.mean((predicted - reference) ** 2, axis=0))
    return 100.0 * err / np.max(np.abs(reference), axis=0)


def palletizing_cycle(robot):
    """Lift, swing across (turning the gripper), lower: the standard cycle's loaded half."""
    p0 = np.array(STANDARD_CYCLE['pick'])
    up = p0 + [0.0, 0.0, STANDARD_CYCLE['lift']]
    over = up + np.array(STANDARD_CYCLE['across'])
    legs = [
        (p0, up, 0.0, 0.0, 0.8),
        (up, over, 0.0, 1.2, 1.6),
        (over, over - [0, 0, 0.4], 1.2, 1.2, 0.8),
    ]
    parts = [
        pt.plan_linear_move(robot, np.append(a, ya), np.append(b, yb), T, dt=1.0 / FS)
        for a, b, ya, yb, T in legs
    ]
    return tuple(
        np.concatenate([getattr(p, k)[(1 if i else 0) :] for i, p in enumerate(parts)])
        for k in ('q', 'qd', 'qdd')
    )


def held_out(robot):
    move = pt.plan_linear_move(robot, [1.8, 0.0, 0.8], [1.8, 0.0, 1.5], 1.0, dt=1.0 / FS)
    return {
        'paper_move': (move.q, move.qd, move.qdd),
        'palletizing_cycle': palletizing_cycle(robot),
    }


@pytest.fixture(scope='module')
def true_robot(tmp_path_factory):
    path = tmp_path_factory.mktemp('ident') / 'true.yaml'
    path.write_text(
        yaml.safe_dump(perturbed_config(NOMINAL, seed=7), sort_keys=False), encoding='utf-8'
    )
    return pt.load_robot(path)


@pytest.fixture(scope='module')
def excitation():
    # what `pt1300 excite --period 10 --harmonics 5` designs (its defaults are these)
    return ex.design_excitation(NOMINAL, period=10.0, harmonics=5, dt=1.0 / FS)


@pytest.fixture(scope='module')
def samples(true_robot, excitation):
    """60 s of the excitation on the true robot: t, q, qd, qdd, noisy tau."""
    t = np.arange(PERIODS * len(excitation.t)) / FS
    q, qd, qdd = ex.fourier_series(excitation.coefficients, excitation.period, t)
    tau = measured(true_robot, q, qd, qdd, 0.0)
    rng = np.random.default_rng(3)
    return t, q, qd, qdd, tau + NOISE * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)


@pytest.fixture(scope='module')
def identified(samples):
    t, q, qd, qdd, tau = samples
    return idf.identify(NOMINAL, idf.Measurement(t, q, qd, qdd, tau, ''))


@pytest.fixture(scope='module')
def identified_from_positions(samples, tmp_path_factory):
    t, q, _, _, tau = samples
    path = tmp_path_factory.mktemp('ident') / 'positions_only.csv'
    encoder = 1e-6 * np.random.default_rng(4).normal(size=q.shape)  # rad, joint side
    idf.write_measurement_csv(path, NOMINAL.joint_names, t, q + encoder, tau)
    meas = idf.read_measurement_csv(path, NOMINAL.joint_names)
    assert 'filtfilt' in meas.filtered
    return idf.identify(NOMINAL, meas)


def check_prediction(robot, true_robot, payload_mass, limit=1.0):
    """Held-out RMS error per joint in % of that joint's peak; joints at rest (q1, q4 on the
    paper's vertical move: torque < 1 % of the largest) are held to 1 % of the largest peak."""
    worst = {}
    for name, (q, qd, qdd) in held_out(NOMINAL).items():
        ref = measured(true_robot, q, qd, qdd, payload_mass)
        pred = drive_torques(robot, q, qd, qdd, payload_mass=payload_mass).total
        peak = np.max(np.abs(ref), axis=0)
        err = np.sqrt(np.mean((pred - ref) ** 2, axis=0))
        moving = np.ptp(q, axis=0) > 1e-6
        per_joint = np.where(moving, err / peak, err / np.max(peak)) * 100.0
        worst[name] = per_joint
    return worst


@pytest.mark.parametrize('payload_mass', [0.0, 300.0])
def test_identified_model_predicts_held_out_motion_within_1_percent(
    identified, true_robot, payload_mass
):
    ident = check_prediction(identified.robot, true_robot, payload_mass)
    nominal = check_prediction(NOMINAL, true_robot, payload_mass)
    for name in ident:
        assert np.all(ident[name] <= 1.0), (name, ident[name])
    # the nominal model is visibly wrong on the same motions
    assert max(np.max(v) for v in nominal.values()) > 3.0, nominal


def check_friction(result, true_robot):
    """Each friction coefficient is identified to 10 % (one standard error) and its estimate is
    within 4 standard errors of the truth: a claim about the data, not about one noise draw
    (joints 1-2's viscous standard errors are 4-5.5 %, so 10 % of error would be ~2 of them)."""
    names = [result.base.names[result.base.columns[k]] for k in result.base.independent]
    for kind in ('viscous', 'coulomb'):
        got, want = getattr(result.robot.drive, kind), getattr(true_robot.drive, kind)
        sigma = np.array(
            [result.std_error[names.index(f'drive.{kind}.{n}')] for n in NOMINAL.joint_names]
        )
        assert np.all(sigma <= 0.10 * want), (kind, sigma / want)
        assert np.all(np.abs(got - want) <= 4.0 * sigma), (kind, (got - want) / sigma)


def test_identified_friction_within_4_standard_errors(identified, true_robot):
    check_friction(identified, true_robot)


def test_model_without_friction_visibly_fails(samples, true_robot):
    t, q, qd, qdd, tau = samples
    res = idf.identify(NOMINAL, idf.Measurement(t, q, qd, qdd, tau, ''), friction=False)
    assert np.all(res.robot.drive.viscous == 0.0) and np.all(res.robot.drive.coulomb == 0.0)
    worst = check_prediction(res.robot, true_robot, 0.0)
    assert max(np.max(v) for v in worst.values()) > 3.0, worst


def test_positions_only_data_identifies_through_the_filter(identified_from_positions, true_robot):
    for payload_mass in (0.0, 300.0):
        worst = check_prediction(identified_from_positions.robot, true_robot, payload_mass)
        for name, per_joint in worst.items():
            assert np.all(per_joint <= 1.0), (name, payload_mass, per_joint)
    check_friction(identified_from_positions, true_robot)


def test_identified_parameters_are_physically_consistent(identified):
    nb = len(NOMINAL.bodies)
    J = idf._parameters_to_pseudo(identified.standard[: 10 * nb].reshape(nb, 10))
    assert np.all(np.linalg.eigvalsh(J)[:, 0] > 0.0)
    assert np.all(identified.standard[10 * (nb + 1) :] >= 0.0)
    # the consistent fit keeps the data's fit: residuals near the noise level (1.5 % of peak)
    assert np.all(identified.relative_residual < 0.1)
    assert identified.condition < 1e3
    assert np.all(identified.std_error > 0.0)


def test_written_config_is_read_by_everything_downstream(identified, tmp_path):
    path = tmp_path / 'identified.yaml'
    robot = idf.write_identified_yaml(path, identified.config)
    assert robot.payload_mass == NOMINAL.payload_mass  # the payload stays separate
    q, qd, qdd = held_out(NOMINAL)['palletizing_cycle']
    for m in (None, 0.0, 250.0):
        np.testing.assert_allclose(
            pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=m).total,
            pt.inverse_dynamics(identified.robot, q, qd, qdd, payload_mass=m).total,
            rtol=1e-9,
            atol=1e-9,
        )
    # payload_mass= adds a point mass at the TCP to the identified arm, as on the nominal one
    add = pt.gravity_torque(robot, q[:50], payload_mass=100.0) - pt.gravity_torque(
        robot, q[:50], payload_mass=0.0
    )
    np.testing.assert_allclose(
        add,
        pt.gravity_torque(NOMINAL, q[:50], payload_mass=100.0)
        - pt.gravity_torque(NOMINAL, q[:50], payload_mass=0.0),
        rtol=1e-9,
        atol=1e-9,
    )
    assert np.all(np.linalg.eigvalsh(pt.mass_matrix(robot, q[::50])) > 0.0)
    e = pt.energy(robot, q[:5], qd[:5])
    assert np.all(e.kinetic >= 0.0)
    sizing = motor_sizing(robot, np.arange(len(q)) / FS, q, qd, qdd)
    assert np.all(np.isfinite(sizing.rms_torque_motor))
    np.testing.assert_allclose(robot.drive.viscous, identified.robot.drive.viscous)
    # ... and the URDF generated from it carries the identified dynamics (Pinocchio's rnea)
    import pinocchio as pin

    from pt1300_dynamics.core.urdf import robot_urdf

    urdf = tmp_path / 'identified.urdf'
    urdf.write_text(robot_urdf(robot))
    model = pin.buildModelFromUrdf(str(urdf), mimic=True)
    model.gravity.linear[:] = [0.0, 0.0, -robot.gravity]
    data = model.createData()
    for k in range(0, len(q), 997):
        want = pt.inverse_dynamics(robot, q[k], qd[k], qdd[k], payload_mass=0.0).total
        np.testing.assert_allclose(
            pin.rnea(model, data, q[k], qd[k], qdd[k]),
            want,
            rtol=1e-9,
            atol=1e-9 * np.abs(want).max(),
        )


def test_base_regressor_reproduces_the_dependent_columns_on_new_states():
    base = idf.base_parameters(NOMINAL)
    assert base.rank == 34
    rng = np.random.default_rng(42)
    q, qd, qdd = idf._random_states(NOMINAL, 50, rng)
    Y = reg.regressor(NOMINAL, q, qd, qdd)[..., base.columns].reshape(-1, len(base.columns))
    Yi, Yd = Y[:, base.independent], Y[:, base.dependent]
    # each to 1e-9 of its own size (column norms span seven decades: masses to rotor inertias)
    residual = np.linalg.norm(Yi @ base.beta - Yd, axis=0)
    assert np.all(residual <= 1e-9 * np.linalg.norm(Yd, axis=0)), residual
    # and tau = Y_base pi_base for the robot's own parameters
    pi = reg.standard_parameters(NOMINAL)[base.columns]
    np.testing.assert_allclose(
        Yi @ (base.matrix() @ pi), Y @ pi, rtol=1e-9, atol=1e-9 * np.max(np.abs(Y @ pi))
    )


@pytest.mark.parametrize('columns', ['identified', 'all'])
def test_base_parameters_are_the_geometry_s_not_the_random_states(columns):
    """Other random states give the same regrouping: no coefficient is rounding."""
    cols = None if columns == 'identified' else np.arange(len(reg.parameter_names(NOMINAL)))
    first, *others = (idf.base_parameters(NOMINAL, cols, seed=seed) for seed in (0, 1, 2))
    for other in others:
        assert other.describe() == first.describe()
        np.testing.assert_allclose(other.beta, first.beta, rtol=1e-9, atol=0.0)


def test_payload_and_flange_mass_are_one_base_parameter():
    """What cannot be identified: a payload of unknown mass is the flange's mass."""
    cols = np.arange(len(reg.parameter_names(NOMINAL, drive=True)))
    base = idf.base_parameters(NOMINAL, cols)
    names = [base.names[c] for c in base.columns]
    dep = [names[k] for k in base.dependent]
    assert 'payload.m' in dep
    lines = base.describe()
    assert any('flange_gripper.m' in line and 'payload.m' in line for line in lines)


def test_filtered_rates_differentiate_a_sine():
    t = np.arange(0.0, 20.0, 1.0 / FS)
    w = 2.0 * np.pi * 0.3
    q = np.sin(w * t)[:, None] * np.ones(4)
    meas = idf.filtered_rates(t, q, np.zeros_like(q), cutoff=5.0)
    tk = meas.t
    np.testing.assert_allclose(meas.qd[:, 0], w * np.cos(w * tk), atol=2e-3 * w)
    np.testing.assert_allclose(meas.qdd[:, 0], -w * w * np.sin(w * tk), atol=5e-3 * w * w)


def test_reader_names_the_missing_columns(tmp_path):
    path = tmp_path / 'bad.csv'
    path.write_text(
        't,q_joint_1,q_joint_2,q_joint_3,q_joint_4,tau_joint_1\n0,0,0,0,0,0\n1,0,0,0,0,0\n'
    )
    with pytest.raises(ValueError, match='missing tau_joint_2, tau_joint_3, tau_joint_4'):
        idf.read_measurement_csv(path, NOMINAL.joint_names)


def test_excitation_stays_inside_every_limit(excitation):
    # on every returned sample, with the margin asked for (5 %), recomputed from the samples
    m = ex.excitation_margins(NOMINAL, excitation.q, excitation.qd, excitation.qdd)
    assert np.min(m) >= 0.05
    assert min(excitation.margins.values()) >= 0.05
    assert excitation.improved, excitation.message
    q, qd, qdd = ex.fourier_series(
        excitation.coefficients, excitation.period, excitation.t + excitation.period
    )
    np.testing.assert_allclose(q, excitation.q, atol=1e-9)  # periodic, rates included
    np.testing.assert_allclose(qd, excitation.qd, atol=1e-9)
    np.testing.assert_allclose(
        np.gradient(excitation.q, excitation.t, axis=0)[2:-2], excitation.qd[2:-2], atol=1e-3
    )


@pytest.fixture(scope='module')
def recorded(true_robot, excitation, tmp_path_factory):
    """The same 60 s as a recorder writes it: each sample at its own jittered stamp, messages
    dropped, a long gap, positions from an encoder; the torques' noise as in ``samples``."""
    n = PERIODS * len(excitation.t)
    rng = np.random.default_rng(5)
    t = np.arange(n) / FS + rng.uniform(-2e-4, 2e-4, n)  # +-0.2 ms jitter at 200 Hz
    q, qd, qdd = ex.fourier_series(excitation.coefficients, excitation.period, t)
    tau = measured(true_robot, q, qd, qdd, 0.0)
    tau += NOISE * np.max(np.abs(tau), axis=0) * np.random.default_rng(3).normal(size=tau.shape)
    keep = rng.random(n) > 0.01  # 1 % of the messages lost one by one ...
    for start in rng.choice(n, 5, replace=False):  # ... and five runs of 2-8 in a row
        keep[start : start + rng.integers(2, 9)] = False
    keep[int(30.0 * FS) : int(30.5 * FS)] = False  # 0.5 s without a message: two segments
    counts = 2.0**20 * NOMINAL.drive.gear_ratio / (2.0 * np.pi)  # per rad, joint side
    q = np.round(q * counts) / counts
    path = tmp_path_factory.mktemp('ident') / 'recorded.csv'
    idf.write_measurement_csv(path, NOMINAL.joint_names, t[keep], q[keep], tau[keep])
    return path


@pytest.fixture(scope='module')
def identified_from_record(recorded):
    meas = idf.read_measurement_csv(recorded, NOMINAL.joint_names)
    assert '2 segments' in meas.filtered
    return idf.identify(NOMINAL, meas)


def test_jittered_gappy_quantized_record_identifies_as_well_as_the_clean_one(
    identified_from_record, identified_from_positions, true_robot
):
    for payload_mass in (0.0, 300.0):
        got = check_prediction(identified_from_record.robot, true_robot, payload_mass)
        clean = check_prediction(identified_from_positions.robot, true_robot, payload_mass)
        for name, per_joint in got.items():
            assert np.all(per_joint <= 1.0), (name, payload_mass, per_joint)
            # the same noise on 97 % of the samples: within a tenth of a point of the clean fit
            assert np.all(per_joint <= clean[name] + 0.1), (name, payload_mass, per_joint)
    check_friction(identified_from_record, true_robot)


def test_excitation_without_iterations_says_it_returns_its_start():
    exc = ex.design_excitation(NOMINAL, period=8.0, harmonics=3, maxiter=0)
    assert not exc.improved and 'no design better than the start' in exc.message
    assert min(exc.margins.values()) >= 0.05


def test_excitation_margins_hold_on_a_grid_finer_than_the_optimization_one():
    """The optimization checks 120 samples a period; the design is brought inside on its own."""
    exc = ex.design_excitation(NOMINAL, period=8.0, harmonics=3, dt=0.001, margin=0.1, maxiter=5)
    m = ex.excitation_margins(NOMINAL, exc.q, exc.qd, exc.qdd)
    assert len(exc.t) == 8000 and np.min(m) >= 0.1
    assert min(exc.margins.values()) >= 0.1
