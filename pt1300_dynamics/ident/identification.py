"""Identification of the robot's dynamics from measured joint torques.

The pipeline, as practitioners run it (Gautier & Khalil; Swevers et al. 1997 for the excitation):

1. :func:`base_parameters` - the identifiable combinations of the standard parameters of
   :mod:`pt1300_dynamics.ident.regressor`, by QR with column pivoting of the regressor stacked on
   random states (the structure depends on the geometry only, not on the data).
2. :func:`read_measurement_csv` / :func:`filtered_rates` - the measured samples; missing rates come
   from a zero-phase Butterworth low-pass (``filtfilt``) of the positions and central differences,
   on a uniform resampling of each run of samples, evaluated back at the samples' own stamps.
3. :func:`identify` - weighted least squares of the base parameters (per-joint noise from an
   ordinary least-squares pass), then the physically consistent standard parameters closest to it
   in the estimate's own metric, each body's pseudo-inertia positive definite by a log-Cholesky
   parameterization (Rucker & Wensing 2022), friction and rotor inertia >= 0.
4. :func:`identified_config` / :func:`write_identified_yaml` - a robot YAML with the same structure
   (bodies in their frames, ``drive:`` friction and rotor inertia), read by :func:`load_robot`.

scipy is needed here only (imported inside the functions): the core stays numpy + pyyaml.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Sequence
from os import PathLike
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import yaml

from ..core.model import Robot, load_robot
from ..io.tables import read_joint_csv
from . import regressor as reg

__all__ = [
    'BaseParameters',
    'base_parameters',
    'Measurement',
    'read_measurement_csv',
    'write_measurement_csv',
    'filtered_rates',
    'record_segments',
    'Identification',
    'identify',
    'identified_config',
    'write_identified_yaml',
    'plot_identification',
    'FILTER_ORDER',
    'MAX_MISSING',
]

# zero-phase low-pass for rates from positions: Butterworth of this order, run forward and back
FILTER_ORDER = 4
# rates from positions: runs of up to this many missing samples are bridged, longer gaps split
MAX_MISSING = 10
# |R_ii| / |R_00| below this: a dependent column (measured: dependent ones ~3e-15, independent
# ones >= 1e-2); a regrouping coefficient below it, with unit-norm columns, is rounding too
_RANK_TOL = 1e-9
_ZERO_COLUMN = 1e-12  # column norm relative to the largest: the parameter has no effect at all
_NOISE_FLOOR = 1e-4  # smallest per-joint noise estimate, relative to the RMS torque


class BaseParameters(NamedTuple):
    """The identifiable combinations of standard parameters.

    ``pi_base = pi[independent] + beta @ pi[dependent]`` for the columns ``columns`` of the
    regressor (indices into :func:`~pt1300_dynamics.ident.regressor.parameter_names`);
    ``unidentifiable`` are columns that are identically zero (no torque at all).
    ``Y[..., columns][..., independent_pos]`` is the base regressor.
    """

    names: tuple  # standard names of all columns considered
    columns: np.ndarray  # (c,) indices into the full regressor
    independent: np.ndarray  # (r,) positions within `columns`
    dependent: np.ndarray  # (c - r,) positions within `columns`
    beta: np.ndarray  # (r, c - r)
    unidentifiable: tuple

    @property
    def rank(self) -> int:
        return len(self.independent)

    def matrix(self) -> np.ndarray:
        """``K`` (r, c) with ``pi_base = K @ pi[columns]``."""
        K = np.zeros((self.rank, len(self.columns)))
        K[np.arange(self.rank), self.independent] = 1.0
        K[:, self.dependent] = self.beta
        return K

    def describe(self, digits: int = 6) -> list[str]:
        """One line per base parameter: ``name = standard + c * standard + ...``."""
        lines = []
        for i, k in enumerate(self.independent):
            terms = [self.names[self.columns[k]]]
            for c, d in zip(self.beta[i], self.dependent):
                if c != 0.0:  # base_parameters zeroes what is rounding
                    sign = '+' if c > 0 else '-'
                    mag = f'{abs(c):.{digits}g}'
                    mag = '' if mag == '1' else mag + ' '
                    terms.append(f'{sign} {mag}{self.names[self.columns[d]]}')
            lines.append(' '.join(terms))
        return lines


def _random_states(robot, n, rng):
    lim = robot.limits
    q = rng.uniform(lim.position_lower, lim.position_upper, (n, 4))
    qd = rng.uniform(-lim.velocity, lim.velocity, (n, 4))
    qdd = rng.normal(scale=5.0, size=(n, 4))
    return q, qd, qdd


def base_parameters(
    robot: Robot, columns: npt.ArrayLike | None = None, samples: int = 400, seed: int = 0
) -> BaseParameters:
    """Base parameters of ``robot``'s regressor columns (default: all but the payload's).

    Gautier's numerical method: the regressor stacked on random states, columns scaled to unit
    norm, QR *without* pivoting in a preferred order: inertias, first moments, masses, then the
    drive. A column is dependent when its ``|R_ii|`` vanishes (it is a combination of the
    columns before it), so a base parameter is named by an inertia where one can carry it (as in
    Khalil's ``ZZ_1R``): distal masses regroup onto proximal inertias and first moments, a
    rotor's ``N^2 J_m`` onto the link inertia it cannot be told apart from.

    Parameters
    ----------
    robot : Robot
    columns : array_like of int, optional
        Indices into :func:`~pt1300_dynamics.ident.regressor.parameter_names` (with the drive
        columns).
    samples : int
        Random states stacked (rows ``4 samples``); far more than the rank needs.
    seed : int

    Returns
    -------
    BaseParameters
    """
    names = reg.parameter_names(robot)
    if columns is None:
        columns = unknown_columns(robot)
    columns = np.asarray(columns, dtype=int)
    rng = np.random.default_rng(seed)
    W = reg.regressor(robot, *_random_states(robot, samples, rng))[..., columns]
    W = W.reshape(-1, len(columns))
    norms = np.linalg.norm(W, axis=0)
    live = norms > _ZERO_COLUMN * np.max(norms)
    dead = tuple(names[c] for c in columns[~live])
    kind = np.array([_preference(names[c]) for c in columns])
    order = np.array([k for k in np.lexsort((np.arange(len(columns)), kind)) if live[k]])
    R = np.linalg.qr(W[:, order] / norms[order], mode='r')
    diag = np.abs(np.diag(R))
    keep = diag > _RANK_TOL * np.max(diag)
    independent = np.sort(order[keep])
    dependent = np.concatenate([np.sort(order[~keep]), np.flatnonzero(~live)])
    # solved with unit-norm columns: the raw norms span seven decades (masses to rotor inertias),
    # and a raw solve leaves rounding of up to 4e-8 in coefficients that are zero
    unit_i = norms[independent]
    unit_d = np.where(live[dependent], norms[dependent], 1.0)
    beta = np.linalg.lstsq(W[:, independent] / unit_i, W[:, dependent] / unit_d, rcond=None)[0]
    beta[np.abs(beta) < _RANK_TOL] = 0.0  # rounding is ~1e-12 here, a real coefficient >= 0.1
    beta *= unit_d / unit_i[:, None]
    return BaseParameters(names, columns, independent, dependent, beta, dead)


def _preference(name):
    """Order of preference as a base parameter's name: inertia, first moment, mass, drive."""
    part = name.rsplit('.', 1)[-1] if not name.startswith('drive.') else 'drive'
    return {'m': 2, 'mx': 1, 'my': 1, 'mz': 1, 'drive': 3}.get(part, 0)


def unknown_columns(robot: Robot, friction: bool = True) -> np.ndarray:
    """The regressor columns identified: every body but the payload, and the drive's."""
    n_rigid = reg.N_BODY * len(robot.bodies)
    n_pay = reg.N_BODY
    drive = np.arange(12) if friction else np.arange(8, 12)
    return np.concatenate([np.arange(n_rigid), n_rigid + n_pay + drive])


# --------------------------------------------------------------------------------------------
class Measurement(NamedTuple):
    """Measured samples (rows = time), SI units, joint side.

    ``t`` (n,) s; ``q``, ``qd``, ``qdd`` (n, 4) in rad, rad/s, rad/s^2; ``tau`` (n, 4) N*m.
    ``filtered`` names the filter that gave the rates, or is empty when the file had them.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    filtered: str


def write_measurement_csv(
    path: str | PathLike,
    joint_names: Sequence[str],
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    tau: npt.ArrayLike,
    qd: npt.ArrayLike | None = None,
    qdd: npt.ArrayLike | None = None,
) -> None:
    """Write ``t, q_<joint>..., [qd_<joint>..., qdd_<joint>...,] tau_<joint>...``."""
    cols = [np.asarray(t, dtype=float)[:, None], np.asarray(q, dtype=float)]
    header = ['t'] + [f'q_{n}' for n in joint_names]
    if qd is not None and qdd is not None:
        cols += [np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float)]
        header += [f'qd_{n}' for n in joint_names] + [f'qdd_{n}' for n in joint_names]
    cols.append(np.asarray(tau, dtype=float))
    header += [f'tau_{n}' for n in joint_names]
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(np.concatenate(cols, axis=1).tolist())


def read_measurement_csv(
    path: str | PathLike,
    joint_names: Sequence[str],
    cutoff: float | None = None,
    max_missing: int | None = None,
) -> Measurement:
    """Read measured samples; missing rates come from :func:`filtered_rates`.

    Parameters
    ----------
    path : str or Path
        CSV with header ``t, q_<joint>..., [qd_<joint>..., qdd_<joint>...,] tau_<joint>...``,
        joint names from the robot YAML. ``t`` is each sample's own time stamp: jitter and
        dropped samples are fine when the rates are derived (see :func:`filtered_rates`).
    joint_names : sequence of str
    cutoff : float, optional
        Low-pass cutoff (Hz) when rates are derived; default :func:`filtered_rates`'.
    max_missing : int, optional
        Longest run of missing samples bridged when rates are derived; default
        :func:`filtered_rates`'.

    Returns
    -------
    Measurement
    """
    t, columns = read_joint_csv(path, joint_names, required=('q', 'tau'))
    q, tau = columns('q'), columns('tau')
    qd, qdd = columns('qd'), columns('qdd')
    if qd is not None and qdd is not None:
        return Measurement(t, q, qd, qdd, tau, '')
    options = {'cutoff': cutoff, 'max_missing': max_missing}
    return filtered_rates(t, q, tau, **{k: v for k, v in options.items() if v is not None})


def record_segments(t: npt.ArrayLike, max_missing: int = MAX_MISSING) -> tuple[list, float]:
    """Split sample times into the runs that :func:`filtered_rates` filters separately.

    A spacing counts as a break when it exceeds ``(max_missing + 1.5) h``, ``h`` the median
    spacing of the whole record: up to ``max_missing`` consecutive missing samples are bridged,
    one more starts a new segment. The line lies half a spacing from both whole numbers of
    spacings, so a jitter of less than ``h / 2`` never moves a gap across it.

    Parameters
    ----------
    t : array_like (n,)
        Strictly increasing sample times, s.
    max_missing : int

    Returns
    -------
    segments : list of slice
        Index ranges into ``t``, in order, covering every sample.
    h : float
        The median spacing, s.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f'need at least 2 sample times, got shape {t.shape}')
    dt = np.diff(t)
    if not np.all(np.isfinite(t)) or not np.all(dt > 0.0):
        k = int(np.argmax(~(dt > 0.0))) if np.all(np.isfinite(t)) else -1
        where = f' (samples {k} and {k + 1}: {t[k]!r}, {t[k + 1]!r} s)' if k >= 0 else ''
        raise ValueError(f'sample times must be finite and strictly increasing{where}')
    if int(max_missing) != max_missing or max_missing < 0:
        raise ValueError(f'max_missing must be a whole number >= 0, got {max_missing}')
    h = float(np.median(dt))
    breaks = np.flatnonzero(dt > (max_missing + 1.5) * h) + 1
    edges = np.concatenate([[0], breaks, [len(t)]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])], h


def filtered_rates(
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    tau: npt.ArrayLike,
    cutoff: float = 5.0,
    trim: float = 0.25,
    max_missing: int = MAX_MISSING,
) -> Measurement:
    """Rates from positions sampled at their own stamps: zero-phase low-pass, then differences.

    Samples as recorded: jittered stamps, a few dropped samples, and longer gaps. The record is
    split into segments where more than ``max_missing`` consecutive samples are missing
    (:func:`record_segments`); each segment separately:

    1. its positions, interpolated by a cubic spline through the samples (not-a-knot), are
       resampled on a uniform grid from its first to its last stamp with a step as close to the
       record's median spacing as a whole number of steps allows (a uniform record's grid *is*
       its stamps);
    2. on the grid, a Butterworth low-pass of order :data:`FILTER_ORDER` at ``cutoff`` Hz runs
       forward and backward (``scipy.signal.filtfilt``, odd extension over 1 s: no phase lag,
       the magnitude squared), and ``qd`` and ``qdd`` are second-order central differences of
       the filtered positions (``numpy.gradient``);
    3. filtered ``q``, ``qd`` and ``qdd`` are evaluated back at the original stamps by cubic
       splines through the grid values, so each state pairs with the torque measured at the
       same instant; ``trim`` seconds at both ends of the segment are dropped (the filter's
       edge transients; a sample within half a spacing of the line is kept).

    The torques are *not* filtered nor resampled: their noise is white and least squares
    averages it, while a low-pass or an interpolation would smear the Coulomb steps at velocity
    reversals that the model, ``tanh(qd / band)`` of the (accurate) filtered rate, keeps sharp.
    The cutoff must lie above the motion's content (an excitation's highest harmonic) and below
    the encoder noise. Segments too short to keep 10 samples after trimming are left out.

    Parameters
    ----------
    t : array_like (n,)
        Sample stamps, s, strictly increasing.
    q : array_like (n, 4)
        Joint positions, rad.
    tau : array_like (n, 4)
        Joint torques, N*m.
    cutoff : float
        Low-pass cutoff, Hz; below the Nyquist frequency of the median spacing.
    trim : float
        Seconds dropped at both ends of every segment.
    max_missing : int
        Longest run of missing samples bridged inside a segment.

    Returns
    -------
    Measurement
        At the kept original stamps.
    """
    from scipy.interpolate import CubicSpline
    from scipy.signal import butter, filtfilt

    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    tau = np.asarray(tau, dtype=float)
    segments, h = record_segments(t, max_missing)
    fs = 1.0 / h
    if not 0.0 < cutoff < 0.5 * fs:
        raise ValueError(
            f'cutoff must be in (0, {0.5 * fs:g}) Hz (Nyquist at {fs:g} Hz sampling), got {cutoff}'
        )
    keep, parts = [], []
    for seg in segments:
        ts = t[seg]
        span = ts[-1] - ts[0] if len(ts) > 1 else 0.0
        kept = np.flatnonzero((ts - ts[0] >= trim - 0.5 * h) & (ts[-1] - ts >= trim - 0.5 * h))
        if len(kept) < 10:
            continue
        steps = max(int(round(span / h)), 1)
        grid = ts[0] + span * (np.arange(steps + 1) / steps)
        grid[-1] = ts[-1]
        step = span / steps
        qg = CubicSpline(ts, q[seg], axis=0)(grid)
        b, a = butter(FILTER_ORDER, cutoff * 2.0 * step)
        # odd extension over 1 s (the default 15 samples leave edge transients of ~1 / cutoff)
        qf = filtfilt(b, a, qg, axis=0, padlen=min(steps, int(round(1.0 / step))))
        qd = np.gradient(qf, step, axis=0)
        qdd = np.gradient(qd, step, axis=0)
        at = ts[kept]
        parts.append([CubicSpline(grid, x, axis=0)(at) for x in (qf, qd, qdd)])
        keep.append(np.arange(seg.start, seg.stop)[kept])
    if not parts:
        raise ValueError(
            f'{len(t)} samples are too few to trim {trim} s at both ends of every segment '
            f'({len(segments)} after splitting at gaps of more than {max_missing} samples)'
        )
    keep = np.concatenate(keep)
    qf, qd, qdd = (np.concatenate([p[k] for p in parts]) for k in range(3))
    short = len(segments) - len(parts)
    name = (
        f'Butterworth order {FILTER_ORDER}, {cutoff:g} Hz, zero-phase (filtfilt) on a cubic '
        f'resampling at {fs:.6g} Hz; central differences; {len(parts)} segment'
        + ('s' if len(parts) > 1 else '')
        + (f' ({short} more too short, left out)' if short else '')
    )
    return Measurement(t[keep], qf, qd, qdd, tau[keep], name)


# --------------------------------------------------------------------------------------------
class Identification(NamedTuple):
    """The result of :func:`identify`.

    Attributes
    ----------
    robot : Robot
        The identified robot (payload as configured, default mass ``payload_mass`` of the input).
    config : dict
        Its YAML (:func:`identified_config`).
    base : BaseParameters
    base_wls : ndarray (r,)
        Weighted least-squares base parameters.
    std_error : ndarray (r,)
        Their standard errors (same units).
    base_consistent : ndarray (r,)
        Base parameters of the physically consistent solution (= ``K pi_consistent``).
    standard : ndarray (p,)
        Physically consistent standard parameters, all regressor columns (payload as measured).
    sigma : ndarray (4,)
        Per-joint torque noise estimates (N*m, OLS residuals).
    relative_residual : ndarray (4,)
        ``|tau - tau_hat| / |tau|`` per joint of the consistent model on the data.
    condition : float
        Condition number of the weighted base regressor with unit-norm columns.
    tau_predicted : ndarray (n, 4)
    measurement : Measurement
    solver_status : str
        The consistent fit's solver and status (``optimal`` or ``optimal_inaccurate``).
    """

    robot: object
    config: dict
    base: BaseParameters
    base_wls: np.ndarray
    std_error: np.ndarray
    base_consistent: np.ndarray
    standard: np.ndarray
    sigma: np.ndarray
    relative_residual: np.ndarray
    condition: float
    tau_predicted: np.ndarray
    measurement: Measurement
    solver_status: str

    def report(self) -> str:
        """A plain-text report: condition, per-joint residuals and noise, base parameters."""
        names = self.robot.joint_names
        lines = [
            f'{len(self.measurement.t)} samples over '
            f'{self.measurement.t[-1] - self.measurement.t[0]:.3g} s'
            + (f'; rates from {self.measurement.filtered}' if self.measurement.filtered else ''),
            f'base parameters: {self.base.rank} of {len(self.base.columns)} standard; '
            f'condition number (weighted, unit columns) {self.condition:.4g}',
            f'physically consistent fit: {self.solver_status}',
            f'{"joint":<10}{"noise sigma [N m]":>20}{"rel. residual [%]":>20}',
        ]
        for j, n in enumerate(names):
            lines.append(f'{n:<10}{self.sigma[j]:20.4g}{100 * self.relative_residual[j]:20.4f}')
        lines.append(
            f'{"base parameter":<64}{"WLS":>14}{"std err":>12}{"[%]":>8}{"consistent":>14}'
        )
        for text, x, s, c in zip(
            self.base.describe(4), self.base_wls, self.std_error, self.base_consistent
        ):
            rel = 100 * s / abs(x) if x != 0 else np.inf
            lines.append(f'{text[:63]:<64}{x:14.6g}{s:12.3g}{rel:8.2f}{c:14.6g}')
        return '\n'.join(lines)


def _body_count(robot):
    return len(robot.bodies)


def _pseudo_to_parameters(J):
    """Standard parameters (..., 10) from pseudo-inertias (..., 4, 4).

    ``J = [[Sigma, h], [h^T, m]]`` with ``Sigma`` the second moment of mass about the origin;
    ``I = tr(Sigma) 1 - Sigma``.
    """
    S = J[..., :3, :3]
    inertia = np.trace(S, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - S
    entries = [inertia[..., i, j] for i, j in reg.INERTIA_ENTRIES]
    return np.concatenate([J[..., 3:, 3], J[..., :3, 3]] + [e[..., None] for e in entries], -1)


def _parameters_to_pseudo(pi):
    m, h = pi[..., 0], pi[..., 1:4]
    inertia = np.empty(pi.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(reg.INERTIA_ENTRIES):
        inertia[..., i, j] = inertia[..., j, i] = pi[..., 4 + k]
    S = 0.5 * np.trace(inertia, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - inertia
    J = np.zeros(pi.shape[:-1] + (4, 4))
    J[..., :3, :3] = S
    J[..., :3, 3] = J[..., 3, :3] = h
    J[..., 3, 3] = m
    return J


def identify(
    robot: Robot,
    measurement: Measurement,
    payload_mass: float = 0.0,
    friction: bool = True,
    prior_weight: float = 1e-4,
    seed: int = 0,
) -> Identification:
    """Identify ``robot``'s dynamics from a measurement.

    Parameters
    ----------
    robot : Robot
        The nominal robot: its geometry fixes the regressor; its masses, inertias and drive
        friction are the prior that picks the split of the base parameters into bodies (the data
        cannot) and is otherwise outweighed by the data.
    measurement : Measurement
        From :func:`read_measurement_csv` or :func:`filtered_rates`; torques joint side (N*m).
    payload_mass : float
        Mass (kg) held during the measurement, the robot's payload shape (point mass at the TCP by
        default): its torques are known and subtracted.
    friction : bool
        Identify viscous and Coulomb friction (default). ``False`` fits a model without friction
        (rigid bodies and rotors only; zero friction in the written config), for comparison.
    prior_weight : float
        Weight of the prior ``sum ((pi - pi_nominal) / scale)^2`` against the data's
        ``sum (residual / sigma)^2``.
    seed : int
        For the random states of :func:`base_parameters`.

    Returns
    -------
    Identification
    """
    meas = measurement
    n = len(meas.t)
    names = reg.parameter_names(robot)
    cols = unknown_columns(robot, friction)
    base = base_parameters(robot, cols, seed=seed)
    Y = reg.regressor(robot, meas.q, meas.qd, meas.qdd)
    nominal = reg.standard_parameters(robot, payload_mass=payload_mass)
    if not friction:  # a model without friction: none is subtracted either
        nominal[10 * (len(robot.bodies) + 1) :][:8] = 0.0
    known = np.setdiff1d(np.arange(len(names)), cols)
    rhs = meas.tau - Y[..., known] @ nominal[known]
    Yb = Y[..., cols][..., base.independent]  # (n, 4, r)
    r = base.rank
    if 4 * n < 2 * r:
        raise ValueError(f'{n} samples cannot identify {r} base parameters (need >= {r // 2})')
    # 1. ordinary least squares, per-joint noise (Gautier: sigma_j^2 = |e_j|^2 / (n - r))
    A = Yb.reshape(-1, r)
    x_ols = np.linalg.lstsq(A, rhs.reshape(-1), rcond=None)[0]
    e = rhs - Yb @ x_ols
    sigma = np.sqrt(np.sum(e**2, axis=0) / max(n - r, 1))
    # noise-free data (a simulation) would weigh the prior out of double precision: floor it
    sigma = np.maximum(sigma, _NOISE_FLOOR * np.sqrt(np.mean(rhs**2, axis=0)))
    # 2. weighted least squares
    Aw = (Yb / sigma[:, None]).reshape(-1, r)
    bw = (rhs / sigma).reshape(-1)
    Q, R = np.linalg.qr(Aw)
    x_wls = np.linalg.solve(R, Q.T @ bw)
    cov = np.linalg.inv(R.T @ R)
    std = np.sqrt(np.diag(cov))
    norms = np.linalg.norm(Aw, axis=0)
    condition = float(np.linalg.cond(Aw / norms))
    # 3. physically consistent standard parameters nearest x_wls in the data's metric
    K = base.matrix()
    nb = _body_count(robot)
    pi_c, status = _consistent_fit(
        R @ K, R @ x_wls, nominal[cols], _prior_scale(nominal[cols], nb), prior_weight, nb
    )
    standard = nominal.copy()
    standard[cols] = pi_c
    tau_hat = Y @ standard
    rel = np.linalg.norm(meas.tau - tau_hat, axis=0) / np.linalg.norm(meas.tau, axis=0)
    config = identified_config(
        robot,
        standard,
        note=f'{n} samples, {r} base parameters, condition '
        f'{condition:.4g}, payload {payload_mass:g} kg',
    )
    ident_robot = _robot_from_config(config, robot)
    return Identification(
        ident_robot,
        config,
        base,
        x_wls,
        std,
        K @ pi_c,
        standard,
        sigma,
        rel,
        condition,
        tau_hat,
        meas,
        status,
    )


def _consistent_fit(A, b, pi0, scale, prior_weight, nb):
    """The physically consistent parameters nearest the data: a convex semidefinite program.

    ``argmin |A pi - b|^2 + w |(pi - pi0) / scale|^2`` with every body's pseudo-inertia
    ``J(pi) >= eps 1`` and the drive parameters >= 0 (Wensing et al. 2017), solved by cvxpy's
    default interior-point solver Clarabel.
    """
    import cvxpy as cp

    z = cp.Variable(len(pi0))  # pi = scale * z: O(1) unknowns
    x = cp.multiply(scale, z)
    basis = _parameters_to_pseudo(np.eye(10))  # J is linear in pi: J = sum pi_e B_e
    J0 = _parameters_to_pseudo(pi0[: 10 * nb].reshape(nb, 10))
    constraints = [z[10 * nb :] >= 0.0]
    for k in range(nb):
        J = sum(x[10 * k + e] * basis[e] for e in range(10))
        eps = 1e-6 * max(np.trace(J0[k]), 1.0)
        constraints.append(0.5 * (J + J.T) >> eps * np.eye(4))
    # |A pi - b|^2 is chi-square like (O(n) at the optimum); the prior is in units of scale
    objective = cp.sum_squares((A * scale) @ z - b) + prior_weight * cp.sum_squares(z - pi0 / scale)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    with warnings.catch_warnings():  # 'optimal_inaccurate' is reported in the result instead
        warnings.simplefilter('ignore', UserWarning)
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-6, tol_gap_rel=1e-6)
    if x.value is None or problem.status not in ('optimal', 'optimal_inaccurate'):
        raise RuntimeError(f'physically consistent fit failed: solver status {problem.status}')
    pi = np.asarray(x.value, dtype=float)
    # the drive's >= 0 holds to the solver's tolerance only, and load_robot checks it exactly
    pi[10 * nb :] = np.maximum(pi[10 * nb :], 0.0)
    return pi, f'Clarabel: {problem.status}'


def _prior_scale(pi0, nb):
    """Per-parameter scale of the prior: a body's mass, mass x 0.5 m, its largest moment."""
    scale = np.empty_like(pi0)
    for k in range(nb):
        p = pi0[10 * k : 10 * k + 10]
        m = max(p[0], 1.0)
        moment = max(np.max(np.abs(p[4:])), 0.01 * m)
        scale[10 * k : 10 * k + 10] = [m, 0.5 * m, 0.5 * m, 0.5 * m] + [moment] * 6
    rest = pi0[10 * nb :]
    scale[10 * nb :] = np.where(rest > 0.0, rest, 1.0)
    return scale


def identified_config(robot: Robot, standard: npt.ArrayLike, note: str = '') -> dict:
    """The robot YAML (a dict) with the identified bodies and drive.

    Bodies of the active set get the mass, COM and full inertia about the COM of ``standard``
    (:func:`~pt1300_dynamics.ident.regressor.parameter_names` order) in their own frames; ``drive:``
    gets ``viscous``, ``coulomb`` and ``rotor_inertia``. The payload, the
    geometry, limits and every other entry are kept.
    """
    raw = robot.raw_config()
    nb = _body_count(robot)
    for k, body in enumerate(robot.bodies):
        m, com, inertia = reg.body_from_parameters(standard[10 * k : 10 * k + 10])
        inertia = 0.5 * (inertia + inertia.T)
        entry = raw['bodies'][body.name]
        entry['mass'] = float(m)
        entry['com'] = [float(x) for x in com]
        entry['inertia'] = [[float(x) for x in row] for row in inertia]
    drive = standard[10 * (nb + 1) :]
    raw['drive'] = dict(raw['drive'])
    raw['drive']['viscous'] = [float(x) for x in drive[:4]]
    raw['drive']['coulomb'] = [float(x) for x in drive[4:8]]
    raw['drive']['rotor_inertia'] = [float(x) for x in drive[8:12]]
    raw['model'] = robot.model
    raw['identified'] = {'from': str(robot.source), 'body_set': robot.model, 'note': note}
    return raw


def _robot_from_config(config, robot):
    from ..core.model import build_robot

    return build_robot(config, model=robot.model, source=f'identified from {robot.source}')


def write_identified_yaml(path: str | PathLike, config: dict) -> Robot:
    """Write an identified config; :func:`load_robot` reads it back unchanged."""
    header = (
        '# PT1300 dynamics IDENTIFIED from measured torques (pt1300 identify): bodies and\n'
        '# drive friction below are estimates; geometry, limits and payload as the source.\n'
    )
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(header)
        yaml.safe_dump(config, fh, sort_keys=False, default_flow_style=None, width=100)
    return load_robot(path, model=config.get('model'))


def plot_identification(
    path: str | PathLike, result: Identification, title: str | None = None
) -> None:
    """Measured vs predicted joint torques, one panel per joint, and the residual."""
    from ..io.plots import pyplot, save_figure

    plt = pyplot()
    meas = result.measurement
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(meas.t, meas.tau[:, j], lw=0.8, label='measured')
        ax.plot(meas.t, result.tau_predicted[:, j], lw=0.8, label='identified model')
        ax.plot(meas.t, meas.tau[:, j] - result.tau_predicted[:, j], lw=0.6, label='residual')
        ax.set_ylabel(f'{result.robot.joint_names[j]} [N m]')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(title or 'identification: measured vs predicted joint torques')
    save_figure(fig, path)
