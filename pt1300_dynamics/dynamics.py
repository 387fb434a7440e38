"""Closed-chain inverse dynamics of the PT1300 by Kane's method, paper eq (6)-(7).

Generalized speeds are the actuated joint rates ``u = qd = [q1', q2', q3', q4']``. The
parallelograms (forearm drive, levelling linkage) make every body's motion an explicit function
of ``q`` (paper section 2.1: theta_3' = theta_2 - theta_2', theta_4' = theta_3 = theta_2' -
theta_2), so each body has partial velocities ``v_kj = d v_k / d u_j`` and partial angular
velocities ``w_kj = d omega_k / d u_j`` without any cut joint or constraint force. Kane's equations

    tau_j = sum_k  m_k v_kj . (a_k - g)  +  w_kj . (I_k alpha_k + omega_k x I_k omega_k)      (6)

give the joint torques, split as eq (7) into inertial (M qdd), coriolis (centrifugal + Coriolis)
and gravity parts.

In turret-frame components a body COM is ``p_k = C_k f(q)`` (see :mod:`pt1300_dynamics.model`),
so ``v_k = L_k H(q)`` with ``L_k = [S C_k, C_k]`` (``S = e_z x``) and ``H`` built from ``f`` and its
derivatives. The body sums of eq (6) are then linear in per-body constants and are summed once, at
load time (``_lump``): the per-state cost does not grow with the number of bodies. Every term is
then a polynomial of degree <= 2 in ``f`` (times qdd, or qd qd), so the lumped sums are expanded
once more, exactly, into the few nonzero monomials (``_polarize``); the default
``method='compiled'`` evaluates those in one gather-multiply-matmul. ``method='lumped'`` and the
literal body-by-body sum ``method='bodies'`` are kept, and the tests hold all three equal.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .kinematics import as_joint_array
from .model import ORIENTATIONS

__all__ = [
    'Effort', 'Energy', 'PartialVelocities', 'inverse_dynamics', 'mass_matrix', 'gravity_torque',
    'energy', 'forward_dynamics', 'partial_velocities', 'body_com_positions',
]

_S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # e_z x (turret frame)
_EZ = np.array([0.0, 0.0, 1.0])
_GROUP = {name: i for i, name in enumerate(ORIENTATIONS)}  # main_arm, forearm, level, tool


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


class PartialVelocities(NamedTuple):
    """Per-body Kane partials in the base frame.

    ``linear[..., k, :, j]`` is the partial velocity of body k's COM for generalized speed j,
    ``angular[..., k, :, j]`` its partial angular velocity; ``names[k]`` names the body.
    """

    names: tuple
    linear: np.ndarray
    angular: np.ndarray


# --------------------------------------------------------------------------------------------
# Kinematic features: f = [1, c2, s2, c3, s3, c4, s4]
def _features(q):
    """``f(q)`` (..., 7) and the derived terms of :func:`_derivatives`."""
    f = _cos_sin(q)
    return (f,) + _derivatives(f)


def _derivatives(f):
    """``df[..., i, j] = d f_i / d q_j`` (f depends on q2, q3, q4 only), cosines and sines.

    Written in terms of ``f`` alone so that the dynamics below are polynomials in ``f``.
    """
    c = f[..., 1::2]
    s = f[..., 2::2]
    df = np.zeros(f.shape + (4,))
    for k in range(3):
        df[..., 1 + 2 * k, k + 1] = -s[..., k]
        df[..., 2 + 2 * k, k + 1] = c[..., k]
    return df, c, s


def _velocity_features(f, qd):
    """``f_vv = sum_j d2f/dq_j2 qd_j^2`` (each feature depends on one joint only)."""
    w2 = qd[..., 1:] ** 2
    return -f * np.concatenate([np.zeros(f.shape[:-1] + (1,)), w2[..., [0]], w2[..., [0]],
                                w2[..., [1]], w2[..., [1]], w2[..., [2]], w2[..., [2]]], -1)


def _h_matrix(f, df):
    """``H`` (..., 14, 4): partial velocities are ``v_k = L_k H`` with ``L_k = [S C_k, C_k]``."""
    H = np.zeros(f.shape[:-1] + (14, 4))
    H[..., :7, 0] = f          # j = 1: e_z x p, the waist turns the whole turret frame
    H[..., 7:, :] = df         # j = 2..4: d p / d q_j
    return H


def _rot_terms(c, s, qd):
    """Partial angular velocities and velocity-part angular accelerations per group, body axes.

    Returns ``Wb`` (..., 4 groups, 3, 4) and ``alpha_v`` (..., 4, 3) for the groups main_arm,
    forearm, level, tool.

    A pitching frame R(theta) has omega = q1' e_z - theta' e_t; in its own axes e_z = (s, 0, c),
    e_t = (0, 1, 0), and alpha picks up q1' theta' e_r = q1' theta' (c, 0, -s) from the turning
    turret frame. Level and tool frames turn about e_z only: no velocity-part alpha.
    """
    shape = c.shape[:-1]
    Wb = np.zeros(shape + (4, 3, 4))
    alpha = np.zeros(shape + (4, 3))
    for g, (jo, idx) in enumerate(((1, 0), (2, 1))):  # (joint column, feature index)
        Wb[..., g, 0, 0] = s[..., idx]
        Wb[..., g, 2, 0] = c[..., idx]
        Wb[..., g, 1, jo] = -1.0
        w = qd[..., 0] * qd[..., jo]
        alpha[..., g, 0] = w * c[..., idx]
        alpha[..., g, 2] = -w * s[..., idx]
    Wb[..., 2, 2, 0] = 1.0
    Wb[..., 3, 2, 0] = 1.0
    Wb[..., 3, 2, 3] = 1.0
    return Wb, alpha


def _group_rotations(c, s):
    """Body -> turret rotation of each group, (..., 4, 3, 3)."""
    shape = c.shape[:-1]
    R = np.zeros(shape + (4, 3, 3))
    for g, idx in ((0, 0), (1, 1)):  # pitch: x = u, y = e_t, z = w
        R[..., g, 0, 0] = c[..., idx]
        R[..., g, 0, 2] = -s[..., idx]
        R[..., g, 2, 0] = s[..., idx]
        R[..., g, 2, 2] = c[..., idx]
        R[..., g, 1, 1] = 1.0
    R[..., 2, :, :] = np.eye(3)
    R[..., 3, 0, 0] = c[..., 2]
    R[..., 3, 0, 1] = -s[..., 2]
    R[..., 3, 1, 0] = s[..., 2]
    R[..., 3, 1, 1] = c[..., 2]
    R[..., 3, 2, 2] = 1.0
    return R


# --------------------------------------------------------------------------------------------
class _Lump(NamedTuple):
    A: np.ndarray       # (14, 14)  sum m L^T L
    B: np.ndarray       # (14, 21)  sum m L^T N,   N = [C, 2 S C, S S C]
    bg: np.ndarray      # (14,)     g sum m L^T e_z
    inertia: np.ndarray  # (4, 3, 3) summed body-frame inertia per orientation group


class _Poly(NamedTuple):
    """Eq (6) as polynomials: ``tau = K_M (phi x qdd) + K_V (phi x psi) + K_G phi``.

    ``phi`` are the 28 monomials ``f_i f_j`` (i <= j) of degree <= 2 in the features and ``psi``
    the 10 products ``qd_b qd_c`` (b <= c). Every term of eq (6) is such a polynomial: partial
    velocities are linear in f, the rotational ones too, and the gyroscopic triple products of
    degree 3 vanish identically (e . (e x I e) = 0).
    """

    KM: np.ndarray   # (28 * 4, 4)   inertial: (phi x qdd) -> tau
    KV: np.ndarray   # (28 * 10, 4)  velocity: (phi x psi) -> tau
    KG: np.ndarray   # (28, 4)       gravity:  phi -> tau
    MM: np.ndarray   # (28, 16)      mass matrix: phi -> M (row-major 4 x 4)


class _Terms(NamedTuple):
    """The nonzero monomials of a :class:`_Poly`, factored for a few gathers and multiplies.

    With ``f`` (7) and ``w = [1, qd, qdd]`` (9), the products ``F = f[fi] f[fj]`` and
    ``W = w[wk] w[wl]`` are formed once each; term ``t`` is ``F[ta_t] W[tb_t]`` and
    ``[inertial, velocity, gravity] = KT @ terms`` (12 rows).
    """

    fpair: tuple         # (fi, fj) int arrays
    wpair: tuple         # (wk, wl) int arrays
    term: tuple          # (ta, tb) int arrays, one entry per nonzero monomial
    KT: np.ndarray       # (12, nterms)
    MM: np.ndarray       # (28, 16) mass matrix from the monomials
    KG: np.ndarray       # (28, 4) gravity from the monomials


class _Compiled(NamedTuple):
    names: tuple
    mass: np.ndarray     # (B,)
    C: np.ndarray        # (B, 3, 7)
    group: np.ndarray    # (B,) int
    inertia: np.ndarray  # (B, 3, 3)
    bodies: _Lump        # the body set, plus the payload's own (unscaled) inertia
    payload_unit: _Lump  # the payload's translational terms per kg
    poly_bodies: _Poly
    poly_payload_unit: _Poly
    structure: tuple     # (index, rows): the monomials nonzero for any payload mass
    poly_by_mass: dict   # payload mass -> _Terms, a small bounded cache


def _lump(mass, C, group, inertia, gravity):
    L = np.concatenate([_S @ C, C], axis=-1)                       # (B, 3, 14)
    N = np.concatenate([C, 2.0 * (_S @ C), _S @ _S @ C], axis=-1)  # (B, 3, 21)
    A = np.einsum('b,bia,bic->ac', mass, L, L)
    Bm = np.einsum('b,bia,bic->ac', mass, L, N)
    bg = gravity * np.einsum('b,bia,i->a', mass, L, _EZ)
    inert = np.zeros((4, 3, 3))
    np.add.at(inert, group, inertia)
    return _Lump(A, Bm, bg, inert)


# Monomials phi_k = f_i f_j (i <= j) and speed products psi_k = qd_b qd_c (b <= c).
_PHI_I, _PHI_J = np.triu_indices(7)
_PSI_I, _PSI_J = np.triu_indices(4)


def _polarize(lump):
    """Exact coefficients of the lumped eq (6) in the monomials, by polarization.

    The lumped terms are evaluated with the features ``f`` as free variables at the 28 points
    0, +-e_i, e_i + e_j (i < j) of the six trigonometric features, which determine a polynomial
    of degree <= 2 exactly; speeds and accelerations are probed at e_b and e_b + e_c likewise.
    """
    pts = [np.zeros(6)]
    for i in range(6):
        pts += [np.eye(6)[i], -np.eye(6)[i]]
    pair = {}
    for i in range(6):
        for j in range(i + 1, 6):
            pair[i, j] = len(pts)
            pts.append(np.eye(6)[i] + np.eye(6)[j])
    f = np.column_stack([np.ones(len(pts)), np.array(pts)])     # (28, 7)

    def by_point(values):  # values (28, ...) at the points -> (28 monomials, ...)
        out = np.zeros_like(values)
        p0 = values[0]
        for k, (i, j) in enumerate(zip(_PHI_I, _PHI_J)):
            if i == 0 and j == 0:
                out[k] = p0
            elif i == 0:
                out[k] = 0.5 * (values[2 * j - 1] - values[2 * j])
            elif i == j:
                out[k] = 0.5 * (values[2 * i - 1] + values[2 * i]) - p0
            else:
                out[k] = values[pair[i - 1, j - 1]] - values[2 * i - 1] - values[2 * j - 1] + p0
        return out

    T = by_point(np.eye(len(pts)))  # linear: one matrix for every probe

    def coeffs(values):
        return np.tensordot(T, values, 1)

    # All probes in one evaluation: qdd = e_a (4), qd = e_b + e_c (b <= c, 10), and rest (1).
    n, eye = len(pts), np.eye(4)
    probe_qd = np.concatenate([np.zeros((4, 4)), eye[_PSI_I] + eye[_PSI_J] * (_PSI_I != _PSI_J)
                               [:, None], np.zeros((1, 4))])
    probe_qdd = np.concatenate([eye, np.zeros((11, 4))])
    shape = (len(probe_qd), n, 4)
    inertial, velocity, gravity = _eval_lumped(
        np.broadcast_to(f, (len(probe_qd),) + f.shape).reshape(-1, 7),
        np.broadcast_to(probe_qd[:, None], shape).reshape(-1, 4),
        np.broadcast_to(probe_qdd[:, None], shape).reshape(-1, 4), lump)
    inertial, velocity = inertial.reshape(shape), velocity.reshape(shape)
    KM = np.zeros((28, 4, 4))
    for a in range(4):  # column a of M: the inertial torques for qdd = e_a
        KM[:, a, :] = coeffs(inertial[a])
    single = {b: velocity[4 + k] for k, (b, c) in enumerate(zip(_PSI_I, _PSI_J)) if b == c}
    KV = np.zeros((28, 10, 4))
    for k, (b, c) in enumerate(zip(_PSI_I, _PSI_J)):
        vel = velocity[4 + k]
        if b != c:
            vel = vel - single[b] - single[c]
        KV[:, k, :] = coeffs(vel)
    KG = coeffs(gravity.reshape(shape)[-1])
    MM = np.swapaxes(KM, 1, 2).reshape(28, 16)   # M[i, a] = tau_i for qdd = e_a
    return _Poly(KM.reshape(28 * 4, 4), KV.reshape(28 * 10, 4), KG, MM)


def _compiled(robot):
    """The robot's compiled sums, built on first use (~20 ms) and kept in ``robot.shared``.

    Nothing here depends on the payload *mass* (it enters linearly at evaluation), so robots
    made by ``with_payload(mass=...)`` share one compilation: a payload change costs nothing.
    """
    comp = robot.shared.get('dynamics')
    if comp is None:
        bodies = robot.bodies
        pay = robot.payload
        mass = np.array([b.mass for b in bodies])
        C = np.array([b.com_coefficients() for b in bodies]).reshape(len(bodies), 3, 7)
        group = np.array([_GROUP[b.orientation] for b in bodies], dtype=int)
        inertia = np.array([b.inertia for b in bodies]).reshape(len(bodies), 3, 3)
        pC = pay.com_coefficients()[None]
        pg = np.array([_GROUP[pay.orientation]])
        # the payload's inertia does not scale with a payload_mass override: keep it with the
        # bodies, and only its translational terms per kg apart
        lump_b = _lump(np.append(mass, 0.0), np.concatenate([C, pC]), np.append(group, pg),
                       np.concatenate([inertia, pay.inertia[None]]), robot.gravity)
        lump_p = _lump(np.ones(1), pC, pg, np.zeros((1, 3, 3)), robot.gravity)
        poly_b, poly_p = _polarize(lump_b), _polarize(lump_p)
        comp = _Compiled(
            tuple(b.name for b in bodies) + (pay.name,),
            np.append(mass, pay.mass), np.concatenate([C, pC]), np.append(group, pg),
            np.concatenate([inertia, pay.inertia[None]]), lump_b, lump_p,
            poly_b, poly_p, _structure(poly_b, poly_p), {})
        robot.shared['dynamics'] = comp
    return comp


def _payload(robot, payload_mass):
    return robot.payload_mass if payload_mass is None else _check_mass(payload_mass)


def _lumps(robot, payload_mass):
    comp = _compiled(robot)
    m = _payload(robot, payload_mass)
    b, p = comp.bodies, comp.payload_unit
    return _Lump(b.A + m * p.A, b.B + m * p.B, b.bg + m * p.bg, b.inertia)


def _stacked(poly):
    """All coefficients of a _Poly as rows (term) x 12 columns [inertial, velocity, gravity]."""
    K = np.zeros((112 + 280 + 28, 12))
    K[:112, 0:4] = poly.KM
    K[112:392, 4:8] = poly.KV
    K[392:, 8:12] = poly.KG
    return K


# Rows of _stacked as (f pair, w pair): w = [1 (0), qd (1..4), qdd (5..8)]
_TERM_F = np.column_stack([np.concatenate([np.repeat(_PHI_I, 4), np.repeat(_PHI_I, 10), _PHI_I]),
                           np.concatenate([np.repeat(_PHI_J, 4), np.repeat(_PHI_J, 10), _PHI_J])])
_TERM_W = np.column_stack([
    np.concatenate([np.tile(5 + np.arange(4), 28), np.tile(1 + _PSI_I, 28), np.zeros(28, int)]),
    np.concatenate([np.zeros(112, int), np.tile(1 + _PSI_J, 28), np.zeros(28, int)])])


def _structure(poly_b, poly_p):
    """Keep the monomials that are nonzero for the bodies or the payload.

    Polarization leaves round-off of ~1e-16 relative where a coefficient is exactly zero.
    """
    Kb, Kp = _stacked(poly_b), _stacked(poly_p)
    scale = np.maximum(np.max(np.abs(Kb), axis=0), np.max(np.abs(Kp), axis=0))
    tol = 1e-12 * np.maximum(scale, 1e-300)
    rows = np.flatnonzero(np.any((np.abs(Kb) > tol) | (np.abs(Kp) > tol), axis=1))
    fpairs, ta = np.unique(_TERM_F[rows], axis=0, return_inverse=True)
    wpairs, tb = np.unique(_TERM_W[rows], axis=0, return_inverse=True)
    return (tuple(fpairs.T), tuple(wpairs.T), (ta.ravel(), tb.ravel())), rows


def _poly(robot, payload_mass):
    comp = _compiled(robot)
    m = _payload(robot, payload_mass)
    terms = comp.poly_by_mass.get(m)
    if terms is None:
        b, p = comp.poly_bodies, comp.poly_payload_unit
        (fpair, wpair, term), rows = comp.structure
        KT = np.ascontiguousarray((_stacked(b) + m * _stacked(p))[rows].T)
        terms = _Terms(fpair, wpair, term, KT, b.MM + m * p.MM, b.KG + m * p.KG)
        if len(comp.poly_by_mass) >= 64:  # a node may see many payload changes: stay bounded
            comp.poly_by_mass.pop(next(iter(comp.poly_by_mass)))
        comp.poly_by_mass[m] = terms
    return terms


def _check_mass(m):
    m = float(m)
    if not np.isfinite(m) or m < 0.0:
        raise ValueError(f'payload_mass must be finite and >= 0 kg, got {m!r}')
    return m


def _broadcast(*arrays, names=('q', 'qd', 'qdd')):
    arrs = [as_joint_array(a, n) for a, n in zip(arrays, names)]
    if all(a.shape == arrs[0].shape for a in arrs):
        return arrs
    try:
        return np.broadcast_arrays(*arrs)
    except ValueError:
        raise ValueError(f'Expected `{"`, `".join(names[:len(arrs)])}` to broadcast together, '
                         'got shapes ' + ', '.join(str(a.shape) for a in arrs)) from None


# --------------------------------------------------------------------------------------------
def inverse_dynamics(robot, q, qd, qdd, payload_mass=None, method='compiled'):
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
    q, qd, qdd = _broadcast(q, qd, qdd)
    if method == 'compiled':
        parts = _evaluate_terms(_poly(robot, payload_mass), q, qd, qdd)
        inertial, velocity, gravity = parts[..., 0:4], parts[..., 4:8], parts[..., 8:12]
        return Effort(inertial + velocity + gravity, inertial, velocity, gravity)
    if method == 'bodies':
        return _inverse_dynamics_bodies(robot, q, qd, qdd, payload_mass)
    if method != 'lumped':
        raise ValueError(f"unknown method {method!r}; expected 'compiled', 'lumped' or 'bodies'")
    f = _features(q)[0]
    inertial, velocity, gravity = _eval_lumped(f, qd, qdd, _lumps(robot, payload_mass))
    return Effort(inertial + velocity + gravity, inertial, velocity, gravity)


# Points per block of the compiled evaluation. Its temporaries are ~100 rows x points: in
# blocks of 2048 they stay in cache (~1.6 MB) and are reused by the allocator, instead of
# ~40 MB of fresh pages for 50 000 points (2-3x slower, page faults, and a heap high-water
# mark that stays; bench/core_speed.py).
_BLOCK = 2048


def _evaluate_terms(terms, q, qd, qdd):
    """``[inertial, velocity, gravity]`` (..., 12), in blocks of :data:`_BLOCK` points."""
    n = q.size // 4
    q, qd, qdd, shape = q.reshape(n, 4), qd.reshape(n, 4), qdd.reshape(n, 4), q.shape[:-1]
    if n <= _BLOCK:
        return _evaluate_block(terms, q, qd, qdd).reshape(shape + (12,))
    out = np.empty((n, 12))
    for i in range(0, n, _BLOCK):
        j = i + _BLOCK
        out[i:j] = _evaluate_block(terms, q[i:j], qd[i:j], qdd[i:j])
    return out.reshape(shape + (12,))


def _evaluate_block(terms, q, qd, qdd):
    """(n, 12) for (n, 4) inputs; feature-major so that gathers copy rows."""
    return (terms.KT @ _products(terms, q, qd, qdd)).T


def _products(terms, q, qd, qdd):
    """The nonzero monomials of ``terms`` (n_terms, n) for (n, 4) inputs."""
    n = len(q)
    qT = q.T
    f = np.empty((7, n))
    f[0] = 1.0
    f[1::2] = np.cos(qT[1:])
    f[2::2] = np.sin(qT[1:])
    w = np.empty((9, n))
    w[0] = 1.0
    w[1:5] = qd.T
    w[5:] = qdd.T
    (fi, fj), (wk, wl), (ta, tb) = terms.fpair, terms.wpair, terms.term
    return (f[fi] * f[fj])[ta] * (w[wk] * w[wl])[tb]


_F_JOINT = np.array([0, 1, 1, 2, 2, 3, 3])
_F_GAIN = np.array([0.0, 1, 1, 1, 1, 1, 1])
_F_PHASE = np.array([0.0, 0, np.pi / 2, 0, np.pi / 2, 0, np.pi / 2])


def _cos_sin(q):
    """``f(q) = [1, c2, s2, c3, s3, c4, s4]`` in one ufunc call (sin x = cos(x - pi/2))."""
    return np.cos(q[..., _F_JOINT] * _F_GAIN - _F_PHASE)


def _monomials(q):
    f = _cos_sin(q)
    return f[..., _PHI_I] * f[..., _PHI_J]


def _eval_lumped(f, qd, qdd, lump):
    """Inertial, velocity and gravity torques from the lumped sums; a polynomial in ``f``."""
    df, c, s = _derivatives(f)
    H = _h_matrix(f, df)
    HT = np.swapaxes(H, -1, -2)
    fd = np.einsum('...ij,...j->...i', df, qd)
    w1 = qd[..., :1]
    z = np.concatenate([_velocity_features(f, qd), w1 * fd, w1 * w1 * f], -1)
    M_r, vel_r = _rotational(c, s, qd, lump.inertia)
    M = HT @ lump.A @ H + M_r
    inertial = np.einsum('...ij,...j->...i', M, qdd)
    velocity = np.einsum('...ai,...i->...a', HT, z @ lump.B.T) + vel_r
    gravity = np.einsum('...ai,i->...a', HT, lump.bg)
    return inertial, velocity, gravity


def _rotational(c, s, qd, Ig):
    """Rotational part of eq (6) per orientation group: mass matrix and velocity torques."""
    Wb, alpha = _rot_terms(c, s, qd)
    IW = np.einsum('gij,...gjb->...gib', Ig, Wb)
    M = np.einsum('...gia,...gib->...ab', Wb, IW)
    omega = np.einsum('...gia,...a->...gi', Wb, qd)
    h = np.einsum('gij,...gj->...gi', Ig, alpha) + np.cross(
        omega, np.einsum('gij,...gj->...gi', Ig, omega))
    return M, np.einsum('...gia,...gi->...a', Wb, h)


def mass_matrix(robot, q, payload_mass=None):
    """Generalized inertia matrix ``M(q)`` (kg*m^2), shape (..., 4, 4).

    ``M qdd`` is the inertial part of :func:`inverse_dynamics`.
    """
    q = as_joint_array(q)
    return (_monomials(q) @ _poly(robot, payload_mass).MM).reshape(q.shape[:-1] + (4, 4))


def gravity_torque(robot, q, payload_mass=None):
    """Gravity torques (N*m), shape (..., 4); equivalent to ``inverse_dynamics(q, 0, 0).total``."""
    q = as_joint_array(q)
    return _monomials(q) @ _poly(robot, payload_mass).KG


def forward_dynamics(robot, q, qd, tau, payload_mass=None):
    """Joint accelerations from torques: ``qdd = M^-1 (tau - coriolis - gravity)``.

    Raises
    ------
    ValueError
        When a joint has no inertia in the body set (e.g. joint 4 in the ``paper`` set, which
        ignores the wrist), so that its acceleration is undetermined.
    """
    q, qd, tau = _broadcast(q, qd, tau, names=('q', 'qd', 'tau'))
    M = mass_matrix(robot, q, payload_mass)
    bias = inverse_dynamics(robot, q, qd, np.zeros_like(q), payload_mass).total
    diag = np.diagonal(M, axis1=-2, axis2=-1)
    dead = np.all(diag.reshape(-1, 4) <= 1e-12 * max(1.0, float(np.max(np.abs(M)))), axis=0)
    if np.any(dead):
        names = ', '.join(n for n, d in zip(robot.joint_names, dead) if d)
        raise ValueError(f'mass matrix is singular: {names} carries no inertia in body set '
                         f'{robot.model!r}, its acceleration is undetermined')
    return np.linalg.solve(M, (tau - bias)[..., None])[..., 0]


# --------------------------------------------------------------------------------------------
# Body by body: eq (6) as written, and what the lumped sums are checked against.
def _body_terms(robot, q, qd, payload_mass):
    comp = _compiled(robot)
    mass = comp.mass.copy()
    mass[-1] = _payload(robot, payload_mass)
    f, df, c, s = _features(q)
    H = _h_matrix(f, df)
    L = np.concatenate([_S @ comp.C, comp.C], axis=-1)                 # (B, 3, 14)
    v = np.einsum('bix,...xa->...bia', L, H)                           # turret components
    Wb, alpha_b = _rot_terms(c, s, qd)
    R = _group_rotations(c, s)
    Rk = R[..., comp.group, :, :]                                       # (..., B, 3, 3)
    W = (R @ Wb)[..., comp.group, :, :]                                # turret components
    alpha_v = np.einsum('...bij,...bj->...bi', Rk, alpha_b[..., comp.group, :])
    I_t = Rk @ comp.inertia @ np.swapaxes(Rk, -1, -2)
    return comp, mass, f, df, v, W, alpha_v, I_t


def _inverse_dynamics_bodies(robot, q, qd, qdd, payload_mass):
    comp, mass, f, df, v, W, alpha_v, I_t = _body_terms(robot, q, qd, payload_mass)
    fd = np.einsum('...ij,...j->...i', df, qd)
    p = np.einsum('bix,...x->...bi', comp.C, f)
    pd = np.einsum('bix,...x->...bi', comp.C, fd)
    w1 = qd[..., None, :1]
    # a = v qdd + C f_vv + 2 q1' e_z x p' + q1'^2 e_z x (e_z x p)
    a_v = (np.einsum('bix,...x->...bi', comp.C, _velocity_features(f, qd))
           + 2.0 * w1 * (pd @ _S.T) + w1 * w1 * (p @ (_S @ _S).T))
    a_q = np.einsum('...bia,...a->...bi', v, qdd)
    omega = np.einsum('...bia,...a->...bi', W, qd)
    alpha_q = np.einsum('...bia,...a->...bi', W, qdd)
    g_vec = np.array([0.0, 0.0, -robot.gravity])

    def generalized(lin, ang):  # sum_k m v_kj . lin_k + w_kj . ang_k
        return (np.einsum('b,...bia,...bi->...a', mass, v, lin)
                + np.einsum('...bia,...bi->...a', W, ang))

    Iw = np.einsum('...bij,...bj->...bi', I_t, omega)
    inertial = generalized(a_q, np.einsum('...bij,...bj->...bi', I_t, alpha_q))
    velocity = generalized(a_v, np.einsum('...bij,...bj->...bi', I_t, alpha_v)
                           + np.cross(omega, Iw))
    gravity = generalized(np.broadcast_to(-g_vec, a_v.shape), np.zeros_like(omega))
    return Effort(inertial + velocity + gravity, inertial, velocity, gravity)


def _to_base(q, vec):
    """Rotate turret-frame components (..., B, 3, n) to the base frame."""
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    Rz = np.zeros(q.shape[:-1] + (1, 3, 3))
    Rz[..., 0, 0, 0], Rz[..., 0, 0, 1] = c1, -s1
    Rz[..., 0, 1, 0], Rz[..., 0, 1, 1] = s1, c1
    Rz[..., 0, 2, 2] = 1.0
    return Rz @ vec


def partial_velocities(robot, q, payload_mass=None):
    """Kane's partial velocities and partial angular velocities of every body, base frame.

    The last body is the payload. See :class:`PartialVelocities`.
    """
    q = as_joint_array(q)
    comp, _, _, _, v, W, _, _ = _body_terms(robot, q, np.zeros_like(q), payload_mass)
    return PartialVelocities(comp.names, _to_base(q, v), _to_base(q, W))


def body_com_positions(robot, q):
    """COM of every body (the payload last) in the base frame, shape (..., B, 3), m."""
    q = as_joint_array(q)
    comp = _compiled(robot)
    f, _, _, _ = _features(q)
    p = np.einsum('bix,...x->...bi', comp.C, f)[..., None]
    return _to_base(q, p)[..., 0]


def energy(robot, q, qd, payload_mass=None):
    """Kinetic and potential energy, summed body by body from COM and angular velocities.

    ``T = sum 1/2 m |v|^2 + 1/2 omega . I omega``, ``V = sum m g z_com`` (J). Computed without the
    mass matrix, so that it can check :func:`inverse_dynamics` (power balance, Lagrange).
    """
    q, qd = _broadcast(q, qd)
    comp, mass, f, _, v, W, _, I_t = _body_terms(robot, q, qd, payload_mass)
    vel = np.einsum('...bia,...a->...bi', v, qd)
    omega = np.einsum('...bia,...a->...bi', W, qd)
    kinetic = 0.5 * (np.einsum('b,...bi,...bi->...', mass, vel, vel)
                     + np.einsum('...bi,...bij,...bj->...', omega, I_t, omega))
    z = np.einsum('bx,...x->...b', comp.C[:, 2, :], f)
    potential = robot.gravity * np.einsum('b,...b->...', mass, z)
    return Energy(kinetic, potential)
