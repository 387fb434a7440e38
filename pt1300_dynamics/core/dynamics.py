"""Closed-chain inverse dynamics of the PT1300 by Kane's method, paper eq (6)-(7).

Generalized speeds are the actuated joint rates ``u = qd = [q1', q2', q3', q4']``. The
parallelograms (forearm drive, levelling linkage) make every body's motion an explicit function
of ``q`` (paper section 2.1: theta_3' = theta_2 - theta_2', theta_4' = theta_3 = theta_2' -
theta_2), so each body has partial velocities ``v_kj = d v_k / d u_j`` and partial angular
velocities ``w_kj = d omega_k / d u_j`` without any cut joint or constraint force. Kane's equations

    tau_j = sum_k  m_k v_kj . (a_k - g)  +  w_kj . (I_k alpha_k + omega_k x I_k omega_k)      (6)

give the joint torques, split as eq (7) into inertial (M qdd), coriolis (centrifugal + Coriolis)
and gravity parts.

This module is the public API. The constants derived from a robot (lumped body sums and their
expansion into monomials) and their evaluator are :mod:`pt1300_dynamics.core.compiled` (the
model/data split: the frozen robot holds no cache); the literal body-by-body eq (6) is
:mod:`pt1300_dynamics.core.kane_reference`. The default ``method='compiled'`` evaluates the
monomials in one gather-multiply-matmul; ``method='lumped'`` and the body-by-body
``method='bodies'`` are kept, and the tests hold all three equal.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from . import compiled as _cmp
from . import kane_reference as _ref
from .kinematics import as_joint_array, broadcast_joint_arrays
from .model import Robot

__all__ = [
    'Effort',
    'Energy',
    'MomentumTerms',
    'PartialVelocities',
    'inverse_dynamics',
    'inverse_dynamics_rows',
    'mass_matrix',
    'mass_matrix_derivative',
    'kinetic_energy_gradient',
    'coriolis_matrix',
    'momentum_terms',
    'momentum_evaluator',
    'momentum_terms_rows',
    'gravity_torque',
    'energy',
    'forward_dynamics',
    'partial_velocities',
    'body_com_positions',
]


class Effort(NamedTuple):
    """Joint torques (N*m), each (..., 4): ``total = inertial + coriolis + gravity`` (eq 7).

    ``coriolis`` is the velocity product part (centrifugal + Coriolis, quadratic in qd).
    """

    total: np.ndarray
    inertial: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray


class Energy(NamedTuple):
    """Kinetic and potential (gravity, zero at z = 0) energy in J, each of shape (...)."""

    kinetic: np.ndarray
    potential: np.ndarray


class MomentumTerms(NamedTuple):
    """What a momentum balance ``dp/dt = tau + dT/dq - g`` needs, each (..., 4).

    ``momentum = M(q) qd`` (N*m*s), ``kinetic_gradient = dT/dq = C(q, qd)^T qd`` (N*m, with
    the Christoffel ``C`` of :func:`coriolis_matrix`), ``gravity = g(q)`` (N*m).
    """

    momentum: np.ndarray
    kinetic_gradient: np.ndarray
    gravity: np.ndarray


class PartialVelocities(NamedTuple):
    """Per-body Kane partials in the base frame.

    ``linear[..., k, :, j]`` is the partial velocity of body k's COM for generalized speed j,
    ``angular[..., k, :, j]`` its partial angular velocity; ``names[k]`` names the body.
    """

    names: tuple
    linear: np.ndarray
    angular: np.ndarray


def _terms(robot, payload_mass):
    return _cmp.terms(_cmp.compiled(robot), _payload(robot, payload_mass))


def _payload(robot, payload_mass):
    return robot.payload_mass if payload_mass is None else _check_mass(payload_mass)


def _check_mass(m):
    m = float(m)
    if not np.isfinite(m) or m < 0.0:
        raise ValueError(f'payload_mass must be finite and >= 0 kg, got {m!r}')
    return m


# --------------------------------------------------------------------------------------------
def inverse_dynamics(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
    method: str = 'compiled',
) -> Effort:
    """Joint torques of the closed chain by Kane's method, eq (6)-(7).

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (..., 4)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
    payload_mass : float, optional
        Overrides the configured payload mass (kg); COM offset and inertia stay as configured.
    method : {'compiled', 'lumped', 'bodies'}
        ``bodies`` evaluates eq (6) body by body; ``lumped`` uses the same body sums formed once
        at load time; ``compiled`` (default, fastest) the lumped sums expanded once into
        monomials of the kinematic features. All three give the same numbers.

    Returns
    -------
    Effort
        ``total, inertial, coriolis, gravity``, N*m, each (..., 4). No limit checks.
    """
    q, qd, qdd = broadcast_joint_arrays(q, qd, qdd)
    if method == 'compiled':
        parts = _cmp.evaluate_terms(_terms(robot, payload_mass), q, qd, qdd)
        inertial, velocity, gravity = parts[..., 0:4], parts[..., 4:8], parts[..., 8:12]
        return Effort(inertial + velocity + gravity, inertial, velocity, gravity)
    if method == 'bodies':
        inertial, velocity, gravity = _ref.inverse_dynamics(
            _cmp.compiled(robot), _payload(robot, payload_mass), robot.gravity, q, qd, qdd
        )
        return Effort(inertial + velocity + gravity, inertial, velocity, gravity)
    if method != 'lumped':
        raise ValueError(f"unknown method {method!r}; expected 'compiled', 'lumped' or 'bodies'")
    f = _cmp.trig_features(q)[0]
    inertial, velocity, gravity = _cmp.eval_lumped(
        f, qd, qdd, _cmp.lumps(_cmp.compiled(robot), _payload(robot, payload_mass))
    )
    return Effort(inertial + velocity + gravity, inertial, velocity, gravity)


def inverse_dynamics_rows(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> Effort:
    """:func:`inverse_dynamics` of m states given as rows of Python floats, returned as rows.

    For callers that answer one or a few states at a time and hold them as Python numbers
    (the node's setpoints, packed into messages): no array is built for up to
    :data:`~pt1300_dynamics.core.compiled.POINTWISE` finite states, each evaluated by the compiled
    model's one-state function: ~15 us for one state, where :func:`inverse_dynamics` costs
    ~30 us (``make bench``).
    The numbers are those :func:`inverse_dynamics` gives for the same m rows, bit for bit.

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : sequences of m rows of 4 floats (rad, rad/s, rad/s^2)
    payload_mass : float, optional

    Returns
    -------
    Effort
        Each field a list of m lists of 4 floats (N*m). No limit checks.
    """
    m = len(q)
    if not len(qd) == len(qdd) == m:
        raise ValueError(
            f'Expected as many rows of `q`, `qd`, `qdd`, got {m}, {len(qd)}, {len(qdd)}'
        )
    if m <= _cmp.POINTWISE and all(len(r) == 4 for r in itertools.chain(q, qd, qdd)):
        parts = _cmp.evaluate_points(_terms(robot, payload_mass), q, qd, qdd)
        if parts is not None:
            total, inertial, velocity, gravity = [], [], [], []
            for v in parts:
                i, c, g = v[0:4], v[4:8], v[8:12]
                total.append([a + b + d for a, b, d in zip(i, c, g)])
                inertial.append(i)
                velocity.append(c)
                gravity.append(g)
            return Effort(total, inertial, velocity, gravity)
    return Effort(*(e.tolist() for e in inverse_dynamics(robot, q, qd, qdd, payload_mass)))


def mass_matrix(robot: Robot, q: npt.ArrayLike, payload_mass: float | None = None) -> np.ndarray:
    """Generalized inertia matrix ``M(q)`` (kg*m^2), shape (..., 4, 4).

    ``M qdd`` is the inertial part of :func:`inverse_dynamics`.
    """
    q = as_joint_array(q)
    return (_cmp.monomial_features(q) @ _terms(robot, payload_mass).MM).reshape(
        q.shape[:-1] + (4, 4)
    )


def mass_matrix_derivative(
    robot: Robot, q: npt.ArrayLike, payload_mass: float | None = None
) -> np.ndarray:
    """Partial derivatives of the mass matrix, ``dM[..., i, j, k] = dM_ij / dq_k`` (kg*m^2/rad).

    Exact: :func:`mass_matrix` is a sum of monomials of cosines and sines of q2, q3, q4 with
    constant coefficients, and each monomial is differentiated analytically. Shape
    (..., 4, 4, 4); ``dM[..., 0]`` is zero (nothing depends on the waist angle q1).
    """
    q = as_joint_array(q)
    MM = _terms(robot, payload_mass).MM.reshape(_cmp.N_PHI, 4, 4)
    return np.einsum('...mk,mij->...ijk', _cmp.monomial_derivatives(q), MM)


def kinetic_energy_gradient(
    robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike, payload_mass: float | None = None
) -> np.ndarray:
    """``dT/dq``, the kinetic energy's gradient at constant ``qd`` (N*m), shape (..., 4).

    ``(dT/dq)_k = 1/2 qd^T (dM/dq_k) qd``; it equals ``C(q, qd)^T qd`` with the Christoffel
    :func:`coriolis_matrix` and ``Mdot qd - C qd``: the term a momentum observer integrates
    (``dp/dt = tau + C^T qd - g`` for ``p = M qd``), which needs no acceleration.
    """
    q, qd = broadcast_joint_arrays(q, qd)
    MM = _terms(robot, payload_mass).MM.reshape(_cmp.N_PHI, 4, 4)
    quad = 0.5 * np.einsum('mij,...i,...j->...m', MM, qd, qd)  # 1/2 qd^T M_m qd per monomial
    return np.einsum('...mk,...m->...k', _cmp.monomial_derivatives(q), quad)


def coriolis_matrix(
    robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike, payload_mass: float | None = None
) -> np.ndarray:
    """The Coriolis matrix ``C(q, qd)`` from the Christoffel symbols (N*m*s/rad), (..., 4, 4).

    ``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k``: ``C qd`` is the
    ``coriolis`` part of :func:`inverse_dynamics` and ``Mdot - 2 C`` is skew-symmetric, the
    factorization the momentum observer and passivity-based laws rely on.
    """
    q, qd = broadcast_joint_arrays(q, qd)
    dM = mass_matrix_derivative(robot, q, payload_mass)
    gamma = 0.5 * (dM + np.swapaxes(dM, -1, -2) - np.moveaxis(dM, -1, -3))
    return np.einsum('...ijk,...k->...ij', gamma, qd)


def momentum_terms(
    robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike, payload_mass: float | None = None
) -> MomentumTerms:
    """``M(q) qd``, ``dT/dq`` and ``g(q)`` of each state (see :class:`MomentumTerms`)."""
    q, qd = broadcast_joint_arrays(q, qd)
    M = mass_matrix(robot, q, payload_mass)
    return MomentumTerms(
        np.einsum('...ij,...j->...i', M, qd),
        kinetic_energy_gradient(robot, q, qd, payload_mass),
        gravity_torque(robot, q, payload_mass),
    )


def momentum_evaluator(
    robot: Robot, payload_mass: float | None = None, per_kg: bool = False
) -> Callable[[Sequence[float], Sequence[float]], list[float]]:
    """The one-state function behind :func:`momentum_terms_rows`, bound once.

    For a caller that evaluates one state per message at a high rate (a momentum observer on
    ``/joint_states`` at 1 kHz) and should not look the compiled model up each time.

    Parameters
    ----------
    robot : Robot
    payload_mass : float, optional
        The payload mass bound into the function (kg); default the robot's.
    per_kg : bool
        Also return what each kg of payload adds (the derivative in the payload mass: the
        torques are affine in it, so ``terms(m') = terms(m) + (m' - m) per_kg``).

    Returns
    -------
    callable
        ``evaluate(q, qd) -> list`` of 12 floats ``[M qd (4), dT/dq (4), g (4)]``, followed by
        the 12 per-kg ones with ``per_kg``, for ``q``, ``qd`` sequences of 4 floats (rad,
        rad/s): a straight-line function of Python floats generated from the compiled monomials
        (~7 us, ~10 us with ``per_kg``; numpy is not called). It raises ValueError for an
        infinite position (``math.cos``) and returns NaN for a NaN.
    """
    terms = _terms(robot, payload_mass)
    if not per_kg:
        return terms.momentum
    comp = _cmp.compiled(robot)
    unit = comp.poly_payload_unit
    return comp.momentum_factory((terms.MM, terms.KG), (unit.MM, unit.KG))


def momentum_terms_rows(
    robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike, payload_mass: float | None = None
) -> MomentumTerms:
    """:func:`momentum_terms` of m states given as rows of Python floats, returned as rows.

    No array is built: each state is evaluated by :func:`momentum_evaluator`'s function. The
    numbers agree with :func:`momentum_terms` to rounding (~1e-15 relative).

    Parameters
    ----------
    robot : Robot
    q, qd : sequences of m rows of 4 floats (rad, rad/s)
    payload_mass : float, optional

    Returns
    -------
    MomentumTerms
        Each field a list of m lists of 4 floats; NaN where a position is infinite.
    """
    if len(qd) != len(q):
        raise ValueError(f'Expected as many rows of `q` and `qd`, got {len(q)}, {len(qd)}')
    if not all(len(r) == 4 for r in itertools.chain(q, qd)):
        raise ValueError('Expected rows of 4 joint values in `q` and `qd`')
    evaluate = momentum_evaluator(robot, payload_mass)
    momentum, gradient, gravity = [], [], []
    for a, b in zip(q, qd):
        try:
            v = evaluate(a, b)
        except ValueError:  # math.cos(inf); the array path gives NaN there
            v = [math.nan] * 12
        momentum.append(v[0:4])
        gradient.append(v[4:8])
        gravity.append(v[8:12])
    return MomentumTerms(momentum, gradient, gravity)


def gravity_torque(robot: Robot, q: npt.ArrayLike, payload_mass: float | None = None) -> np.ndarray:
    """Gravity torques (N*m), shape (..., 4); equivalent to ``inverse_dynamics(q, 0, 0).total``."""
    q = as_joint_array(q)
    return _cmp.monomial_features(q) @ _terms(robot, payload_mass).KG


def forward_dynamics(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    tau: npt.ArrayLike,
    payload_mass: float | None = None,
) -> np.ndarray:
    """Joint accelerations from torques: ``qdd = M^-1 (tau - coriolis - gravity)``.

    Raises
    ------
    ValueError
        When a joint has no inertia in the body set (e.g. joint 4 in the ``paper`` set, which
        ignores the wrist), so that its acceleration is undetermined.
    """
    q, qd, tau = broadcast_joint_arrays(q, qd, tau, names=('q', 'qd', 'tau'))
    M = mass_matrix(robot, q, payload_mass)
    bias = inverse_dynamics(robot, q, qd, np.zeros_like(q), payload_mass).total
    diag = np.diagonal(M, axis1=-2, axis2=-1)
    dead = np.all(diag.reshape(-1, 4) <= 1e-12 * max(1.0, float(np.max(np.abs(M)))), axis=0)
    if np.any(dead):
        names = ', '.join(n for n, d in zip(robot.joint_names, dead) if d)
        raise ValueError(
            f'mass matrix is singular: {names} carries no inertia in body set '
            f'{robot.model!r}, its acceleration is undetermined'
        )
    return np.linalg.solve(M, (tau - bias)[..., None])[..., 0]


def partial_velocities(
    robot: Robot, q: npt.ArrayLike, payload_mass: float | None = None
) -> PartialVelocities:
    """Kane's partial velocities and partial angular velocities of every body, base frame.

    The last body is the payload. See :class:`PartialVelocities`.
    """
    q = as_joint_array(q)
    comp = _cmp.compiled(robot)
    _, _, _, v, W, _, _ = _ref.body_terms(comp, _payload(robot, payload_mass), q, np.zeros_like(q))
    return PartialVelocities(comp.names, _ref.to_base(q, v), _ref.to_base(q, W))


def body_com_positions(robot: Robot, q: npt.ArrayLike) -> np.ndarray:
    """COM of every body (the payload last) in the base frame, shape (..., B, 3), m."""
    q = as_joint_array(q)
    comp = _cmp.compiled(robot)
    f, _, _, _ = _cmp.trig_features(q)
    p = np.einsum('bix,...x->...bi', comp.C, f)[..., None]
    return _ref.to_base(q, p)[..., 0]


def energy(
    robot: Robot, q: npt.ArrayLike, qd: npt.ArrayLike, payload_mass: float | None = None
) -> Energy:
    """Kinetic and potential energy, summed body by body from COM and angular velocities.

    ``T = sum 1/2 m |v|^2 + 1/2 omega . I omega``, ``V = sum m g z_com`` (J). Computed without the
    mass matrix, so that it can check :func:`inverse_dynamics` (power balance, Lagrange).
    """
    q, qd = broadcast_joint_arrays(q, qd)
    comp = _cmp.compiled(robot)
    mass, f, _, v, W, _, I_t = _ref.body_terms(comp, _payload(robot, payload_mass), q, qd)
    vel = np.einsum('...bia,...a->...bi', v, qd)
    omega = np.einsum('...bia,...a->...bi', W, qd)
    kinetic = 0.5 * (
        np.einsum('b,...bi,...bi->...', mass, vel, vel)
        + np.einsum('...bi,...bij,...bj->...', omega, I_t, omega)
    )
    z = np.einsum('bx,...x->...b', comp.C[:, 2, :], f)
    potential = robot.gravity * np.einsum('b,...b->...', mass, z)
    return Energy(kinetic, potential)
