"""What the monitoring tests share: a model identified from the truth robot, fast.

Import from test modules (``from monitoring_fixtures import ...``).
"""

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf

NOISE = 0.015  # of each joint's peak torque: the measured efforts' noise


def excitation_samples(robot, truth, seed, fs=200.0, period=10.0, harmonics=5):
    """One period of a seeded Fourier excitation inside the limits, its noisy truth torques.

    Random coefficients scaled into every limit with 5 % margin (no optimization: the
    condition number is worse than a designed excitation's, the fit good enough here; the
    bench identifies from a designed one played on the cell).
    """
    rng = np.random.default_rng(seed)
    q0 = pt.inverse_kinematics(robot, [1.8, 0.0, 1.2, 0.0]).q
    a, b = (rng.normal(size=(4, harmonics)) / np.arange(1, harmonics + 1) for _ in range(2))
    t = np.arange(int(period * fs)) / fs
    scale = 2.0
    while True:
        q, qd, qdd = ex.fourier_series((q0, scale * a, scale * b), period, t)
        if ex.excitation_margins(robot, q, qd, qdd).min() >= 0.05:
            break
        scale *= 0.9
    from pt1300_dynamics.validation import mujoco_model

    d = truth.drive
    tau = (
        mujoco_model.inverse_dynamics(truth, q, qd, qdd, payload_mass=0.0)
        + d.gear_ratio**2 * d.rotor_inertia * qdd
        + d.viscous * qd
        + d.coulomb * np.tanh(qd / d.friction_band)
    )
    tau += NOISE * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)
    return idf.Measurement(t, q, qd, qdd, tau, '')


def identified_model(nominal, truth, path, seed=5):
    """The model identified from ``truth`` (one excitation period), written to ``path``."""
    result = idf.identify(nominal, excitation_samples(nominal, truth, seed=seed))
    return idf.write_identified_yaml(path, result.config)


def cycle_noise(truth, loaded, empty, fraction=NOISE):
    """``fraction`` of each joint's peak torque over the cycle (truth, 300 kg loaded), N*m."""
    from pt1300_dynamics.core.drive import drive_torques

    peak = np.maximum(
        np.max(np.abs(drive_torques(truth, loaded.q, loaded.qd, loaded.qdd, 300.0).total), 0),
        np.max(np.abs(drive_torques(truth, empty.q, empty.qd, empty.qdd, 0.0).total), 0),
    )
    return fraction * peak
