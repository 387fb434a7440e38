"""The compiled Kane dynamics: constants derived once from a robot, and their evaluator.

Pinocchio's Model/Data split, made explicit. A :class:`~pt1300_dynamics.core.model.Robot` is the
description only (frozen, read from YAML). :func:`compile_dynamics` derives from it a
:class:`CompiledDynamics`: the per-body constants, the lumped body sums of eq (6) (``make_lump``)
and their exact expansion into monomials of the kinematic features (``polarize``). None of it
depends on the payload *mass*, which enters linearly at evaluation, so robots made by
``with_payload(mass=...)`` share one compilation. :func:`compiled` returns it from a bounded cache
keyed by the robot (then by the description's content), not from a field of the robot.

The public functions are in :mod:`pt1300_dynamics.core.dynamics`; the literal body-by-body eq (6)
they are checked against in :mod:`pt1300_dynamics.core.kane_reference`.

In turret-frame components a body COM is ``p_k = C_k f(q)``, so ``v_k = L_k H(q)`` with
``L_k = [S C_k, C_k]`` (``S = e_z x``) and ``H`` built from ``f`` and its derivatives; the body
sums are linear in per-body constants and summed once. Every term is a polynomial of degree <= 2
in ``f`` (times qdd, or qd qd), expanded exactly into the few nonzero monomials and evaluated in
one gather-multiply-matmul (:func:`evaluate_terms`).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from .model import ORIENTATIONS, Robot

__all__ = [
    'CompiledDynamics',
    'compile_dynamics',
    'compiled',
    'cached',
    'description_key',
    'lumps',
    'terms',
    'evaluate_terms',
    'evaluate_points',
    'monomial_features',
    'monomial_derivatives',
]

S_Z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # e_z x (turret frame)
_EZ = np.array([0.0, 0.0, 1.0])
GROUP = {name: i for i, name in enumerate(ORIENTATIONS)}  # main_arm, forearm, level, tool


# --------------------------------------------------------------------------------------------
# Kinematic features: f = [1, c2, s2, c3, s3, c4, s4]
def trig_features(q: np.ndarray) -> tuple[np.ndarray, ...]:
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


def velocity_features(f: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``f_vv = sum_j d2f/dq_j2 qd_j^2`` (each feature depends on one joint only)."""
    w2 = qd[..., 1:] ** 2
    return -f * np.concatenate(
        [
            np.zeros(f.shape[:-1] + (1,)),
            w2[..., [0]],
            w2[..., [0]],
            w2[..., [1]],
            w2[..., [1]],
            w2[..., [2]],
            w2[..., [2]],
        ],
        -1,
    )


def h_matrix(f: np.ndarray, df: np.ndarray) -> np.ndarray:
    """``H`` (..., 14, 4): partial velocities are ``v_k = L_k H`` with ``L_k = [S C_k, C_k]``."""
    H = np.zeros(f.shape[:-1] + (14, 4))
    H[..., :7, 0] = f  # j = 1: e_z x p, the waist turns the whole turret frame
    H[..., 7:, :] = df  # j = 2..4: d p / d q_j
    return H


def rot_terms(c: np.ndarray, s: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def group_rotations(c: np.ndarray, s: np.ndarray) -> np.ndarray:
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
class Lump(NamedTuple):
    A: np.ndarray  # (14, 14)  sum m L^T L
    B: np.ndarray  # (14, 21)  sum m L^T N,   N = [C, 2 S C, S S C]
    bg: np.ndarray  # (14,)     g sum m L^T e_z
    inertia: np.ndarray  # (4, 3, 3) summed body-frame inertia per orientation group


class _Poly(NamedTuple):
    """Eq (6) as polynomials: ``tau = K_M (phi x qdd) + K_V (phi x psi) + K_G phi``.

    ``phi`` are the 28 monomials ``f_i f_j`` (i <= j) of degree <= 2 in the features and ``psi``
    the 10 products ``qd_b qd_c`` (b <= c). Every term of eq (6) is such a polynomial: partial
    velocities are linear in f, the rotational ones too, and the gyroscopic triple products of
    degree 3 vanish identically (e . (e x I e) = 0).
    """

    KM: np.ndarray  # (N_PHI * 4, 4)      inertial: (phi x qdd) -> tau
    KV: np.ndarray  # (N_PHI * N_PSI, 4)  velocity: (phi x psi) -> tau
    KG: np.ndarray  # (28, 4)       gravity:  phi -> tau
    MM: np.ndarray  # (28, 16)      mass matrix: phi -> M (row-major 4 x 4)


class Terms(NamedTuple):
    """The nonzero monomials of a :class:`_Poly`, factored for a few gathers and multiplies.

    With ``f`` (7) and ``w = [1, qd, qdd]`` (9), the products ``F = f[fi] f[fj]`` and
    ``W = w[wk] w[wl]`` are formed once each; term ``t`` is ``F[ta_t] W[tb_t]`` and
    ``[inertial, velocity, gravity] = KT @ terms`` (12 rows).
    """

    fpair: tuple  # (fi, fj) int arrays
    wpair: tuple  # (wk, wl) int arrays
    term: tuple  # (ta, tb) int arrays, one entry per nonzero monomial
    KT: np.ndarray  # (12, nterms)
    MM: np.ndarray  # (28, 16) mass matrix from the monomials
    KG: np.ndarray  # (28, 4) gravity from the monomials
    point: object = None  # one state in Python floats -> the 12 numbers (_point_factory)
    momentum: object = None  # one state (q, qd) -> [M qd, dT/dq, g] (_momentum_factory)


class CompiledDynamics(NamedTuple):
    """A robot's derived dynamics constants (see the module docstring).

    Built by :func:`compile_dynamics`; ``poly_by_mass`` memoizes the coefficients per payload
    mass (:func:`terms`).
    """

    names: tuple
    mass: np.ndarray  # (B,)
    C: np.ndarray  # (B, 3, 7)
    group: np.ndarray  # (B,) int
    inertia: np.ndarray  # (B, 3, 3)
    bodies: Lump  # the body set, plus the payload's own (unscaled) inertia
    payload_unit: Lump  # the payload's translational terms per kg
    poly_bodies: _Poly
    poly_payload_unit: _Poly
    structure: tuple  # (index, rows): the monomials nonzero for any payload mass
    point_factory: object  # KT -> its one-state evaluator (_point_factory)
    momentum_factory: object  # (MM, KG) sets -> their one-state evaluator (_momentum_factory)
    poly_by_mass: dict  # payload mass -> Terms, a small bounded cache


def make_lump(
    mass: np.ndarray, C: np.ndarray, group: np.ndarray, inertia: np.ndarray, gravity: float
) -> Lump:
    L = np.concatenate([S_Z @ C, C], axis=-1)  # (B, 3, 14)
    N = np.concatenate([C, 2.0 * (S_Z @ C), S_Z @ S_Z @ C], axis=-1)  # (B, 3, 21)
    A = np.einsum('b,bia,bic->ac', mass, L, L)
    Bm = np.einsum('b,bia,bic->ac', mass, L, N)
    bg = gravity * np.einsum('b,bia,i->a', mass, L, _EZ)
    inert = np.zeros((4, 3, 3))
    np.add.at(inert, group, inertia)
    return Lump(A, Bm, bg, inert)


# Monomials phi_k = f_i f_j (i <= j) and speed products psi_k = qd_b qd_c (b <= c).
_PHI_I, _PHI_J = np.triu_indices(7)
_PSI_I, _PSI_J = np.triu_indices(4)


def polarize(lump: Lump) -> _Poly:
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
    f = np.column_stack([np.ones(len(pts)), np.array(pts)])  # (28, 7)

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
    probe_qd = np.concatenate(
        [
            np.zeros((4, 4)),
            eye[_PSI_I] + eye[_PSI_J] * (_PSI_I != _PSI_J)[:, None],
            np.zeros((1, 4)),
        ]
    )
    probe_qdd = np.concatenate([eye, np.zeros((11, 4))])
    shape = (len(probe_qd), n, 4)
    inertial, velocity, gravity = eval_lumped(
        np.broadcast_to(f, (len(probe_qd),) + f.shape).reshape(-1, 7),
        np.broadcast_to(probe_qd[:, None], shape).reshape(-1, 4),
        np.broadcast_to(probe_qdd[:, None], shape).reshape(-1, 4),
        lump,
    )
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
    MM = np.swapaxes(KM, 1, 2).reshape(28, 16)  # M[i, a] = tau_i for qdd = e_a
    return _Poly(KM.reshape(28 * 4, 4), KV.reshape(28 * 10, 4), KG, MM)


def compile_dynamics(robot: Robot) -> CompiledDynamics:
    """Derive the compiled dynamics of ``robot`` (~20 ms): see :class:`CompiledDynamics`.

    Nothing here depends on the payload *mass* (it enters linearly at evaluation): robots made by
    ``with_payload(mass=...)`` can share one compilation (:func:`compiled` does).
    """
    bodies = robot.bodies
    pay = robot.payload
    mass = np.array([b.mass for b in bodies])
    C = np.array([b.com_coefficients() for b in bodies]).reshape(len(bodies), 3, 7)
    group = np.array([GROUP[b.orientation] for b in bodies], dtype=int)
    inertia = np.array([b.inertia for b in bodies]).reshape(len(bodies), 3, 3)
    pC = pay.com_coefficients()[None]
    pg = np.array([GROUP[pay.orientation]])
    # the payload's inertia does not scale with a payload_mass override: keep it with the
    # bodies, and only its translational terms per kg apart
    lump_b = make_lump(
        np.append(mass, 0.0),
        np.concatenate([C, pC]),
        np.append(group, pg),
        np.concatenate([inertia, pay.inertia[None]]),
        robot.gravity,
    )
    lump_p = make_lump(np.ones(1), pC, pg, np.zeros((1, 3, 3)), robot.gravity)
    poly_b, poly_p = polarize(lump_b), polarize(lump_p)
    structure = _structure(poly_b, poly_p)
    rows = structure[1]
    pattern = ((stacked_poly(poly_b)[rows] != 0.0) | (stacked_poly(poly_p)[rows] != 0.0)).T
    return CompiledDynamics(
        tuple(b.name for b in bodies) + (pay.name,),
        np.append(mass, pay.mass),
        np.concatenate([C, pC]),
        np.append(group, pg),
        np.concatenate([inertia, pay.inertia[None]]),
        lump_b,
        lump_p,
        poly_b,
        poly_p,
        structure,
        _point_factory(structure[0], pattern),
        _momentum_factory(
            _nonzero(poly_b.MM, poly_p.MM).reshape(N_PHI, 4, 4), _nonzero(poly_b.KG, poly_p.KG)
        ),
        {},
    )


# Compilations by robot (weakly: they go with it), and by the content that determines them, so
# that every with_payload(mass=...) copy and every reload of the same file shares one.
_BY_ROBOT = weakref.WeakKeyDictionary()
_BY_CONTENT = {}
_MAX_CONTENT = 32


def description_key(robot: Robot) -> tuple:
    """What a compilation depends on: gravity, the bodies, the payload's shape (not its mass)."""

    def body(b, with_mass=True):
        return (
            b.name,
            b.orientation,
            b.point.tobytes(),
            b.main_arm,
            b.forearm,
            b.com.tobytes(),
            b.inertia.tobytes(),
        ) + ((b.mass,) if with_mass else ())

    return (robot.gravity, tuple(body(b) for b in robot.bodies), body(robot.payload, False))


def cached(robot: Robot, kind: str, build: Callable[[Robot], Any]) -> Any:
    """``build(robot)`` once per robot description and ``kind`` (bounded; see above)."""
    per_robot = _BY_ROBOT.get(robot)
    if per_robot is None:
        per_robot = _BY_ROBOT[robot] = {}
    out = per_robot.get(kind)
    if out is None:
        key = (kind, description_key(robot))
        out = _BY_CONTENT.get(key)
        if out is None:
            if len(_BY_CONTENT) >= _MAX_CONTENT:
                _BY_CONTENT.pop(next(iter(_BY_CONTENT)))
            out = _BY_CONTENT[key] = build(robot)
        per_robot[kind] = out
    return out


def compiled(robot: Robot) -> CompiledDynamics:
    """The robot's :class:`CompiledDynamics`, compiled on first use (see :func:`cached`)."""
    return cached(robot, 'dynamics', compile_dynamics)


def lumps(comp: CompiledDynamics, m: float) -> Lump:
    """The lumped sums with a payload of ``m`` kg."""
    b, p = comp.bodies, comp.payload_unit
    return Lump(b.A + m * p.A, b.B + m * p.B, b.bg + m * p.bg, b.inertia)


# The rows of stacked_poly: one block per part of eq (7), each monomial phi (N_PHI) times the
# inertial w products (qdd, N_QDD), the velocity ones (qd qd, N_PSI) or 1 (gravity).
N_PHI = len(_PHI_I)  # 28 monomials f_i f_j, i <= j
N_PSI = len(_PSI_I)  # 10 speed products qd_b qd_c, b <= c
N_QDD = 4
INERTIAL_ROWS = slice(0, N_PHI * N_QDD)
VELOCITY_ROWS = slice(INERTIAL_ROWS.stop, INERTIAL_ROWS.stop + N_PHI * N_PSI)
GRAVITY_ROWS = slice(VELOCITY_ROWS.stop, VELOCITY_ROWS.stop + N_PHI)
# its columns: the torques of the 4 joints per part
INERTIAL, VELOCITY, GRAVITY = slice(0, 4), slice(4, 8), slice(8, 12)
# w = [1, qd (4), qdd (4)]: where each kind starts
W_ONE, W_QD, W_QDD = 0, 1, 5


def stacked_poly(poly: _Poly) -> np.ndarray:
    """All coefficients of a _Poly as rows (term) x 12 columns [inertial, velocity, gravity]."""
    K = np.zeros((GRAVITY_ROWS.stop, 12))
    K[INERTIAL_ROWS, INERTIAL] = poly.KM
    K[VELOCITY_ROWS, VELOCITY] = poly.KV
    K[GRAVITY_ROWS, GRAVITY] = poly.KG
    return K


# Rows of stacked_poly as (f pair, w pair)
TERM_F = np.column_stack(
    [
        np.concatenate([np.repeat(_PHI_I, N_QDD), np.repeat(_PHI_I, N_PSI), _PHI_I]),
        np.concatenate([np.repeat(_PHI_J, N_QDD), np.repeat(_PHI_J, N_PSI), _PHI_J]),
    ]
)
TERM_W = np.column_stack(
    [
        np.concatenate(
            [
                np.tile(W_QDD + np.arange(N_QDD), N_PHI),
                np.tile(W_QD + _PSI_I, N_PHI),
                np.full(N_PHI, W_ONE),
            ]
        ),
        np.concatenate(
            [np.full(N_PHI * N_QDD, W_ONE), np.tile(W_QD + _PSI_J, N_PHI), np.full(N_PHI, W_ONE)]
        ),
    ]
)


def _nonzero(*coefficients):
    """Where any of the coefficient arrays is nonzero beyond polarization's round-off."""
    out = np.zeros(coefficients[0].shape, dtype=bool)
    for K in coefficients:
        scale = max(float(np.max(np.abs(K))), 1e-300)
        out |= np.abs(K) > 1e-12 * scale
    return out


def _structure(poly_b, poly_p):
    """Keep the monomials that are nonzero for the bodies or the payload.

    Polarization leaves round-off of ~1e-16 relative where a coefficient is exactly zero.
    """
    Kb, Kp = stacked_poly(poly_b), stacked_poly(poly_p)
    scale = np.maximum(np.max(np.abs(Kb), axis=0), np.max(np.abs(Kp), axis=0))
    tol = 1e-12 * np.maximum(scale, 1e-300)
    rows = np.flatnonzero(np.any((np.abs(Kb) > tol) | (np.abs(Kp) > tol), axis=1))
    fpairs, ta = np.unique(TERM_F[rows], axis=0, return_inverse=True)
    wpairs, tb = np.unique(TERM_W[rows], axis=0, return_inverse=True)
    return (tuple(fpairs.T), tuple(wpairs.T), (ta.ravel(), tb.ravel())), rows


def terms(comp: CompiledDynamics, m: float) -> Terms:
    """The monomial coefficients (:class:`Terms`) with a payload of ``m`` kg, memoized."""
    out = comp.poly_by_mass.get(m)
    if out is None:
        b, p = comp.poly_bodies, comp.poly_payload_unit
        (fpair, wpair, term), rows = comp.structure
        KT = np.ascontiguousarray((stacked_poly(b) + m * stacked_poly(p))[rows].T)
        MM, KG = b.MM + m * p.MM, b.KG + m * p.KG
        out = Terms(
            fpair,
            wpair,
            term,
            KT,
            MM,
            KG,
            comp.point_factory(KT),
            comp.momentum_factory((MM, KG)),
        )
        if len(comp.poly_by_mass) >= 64:  # a node may see many payload changes: stay bounded
            comp.poly_by_mass.pop(next(iter(comp.poly_by_mass)))
        comp.poly_by_mass[m] = out
    return out


# Points per block of the compiled evaluation. Its temporaries are ~100 rows x points: in
# blocks of 2048 they stay in cache (~1.6 MB) and are reused by the allocator, instead of
# ~40 MB of fresh pages for 50 000 points (2-3x slower, page faults, and a heap high-water
# mark that stays; bench/core_speed.py).
BLOCK = 2048


def evaluate_terms(terms: Terms, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """``[inertial, velocity, gravity]`` (..., 12), in blocks of :data:`BLOCK` points."""
    n = q.size // 4
    q, qd, qdd, shape = q.reshape(n, 4), qd.reshape(n, 4), qdd.reshape(n, 4), q.shape[:-1]
    if n <= BLOCK:
        return _evaluate_block(terms, q, qd, qdd).reshape(shape + (12,))
    out = np.empty((n, 12))
    for i in range(0, n, BLOCK):
        j = i + BLOCK
        out[i:j] = _evaluate_block(terms, q[i:j], qd[i:j], qdd[i:j])
    return out.reshape(shape + (12,))


# Up to this many points the one-state evaluator (terms.point) runs per point: for a few
# points numpy's per-call overhead costs more than the arithmetic (a node answers one setpoint
# at a time). Measured (make bench): 1 point 18 us against 45 us through _evaluate_block's
# numpy, 4 points 46 against 72, 8 points 98 against 72.
POINTWISE = 4


def _evaluate_block(terms, q, qd, qdd):
    """(n, 12) for (n, 4) inputs; feature-major so that gathers copy rows."""
    if len(q) <= POINTWISE:
        rows = evaluate_points(terms, q.tolist(), qd.tolist(), qdd.tolist())
        if rows is not None:
            return np.array(rows)
    return (terms.KT @ term_products(terms, q, qd, qdd)).T


def evaluate_points(
    terms: Terms, q: Sequence, qd: Sequence, qdd: Sequence
) -> list[list[float]] | None:
    """``[inertial, velocity, gravity]`` of each state (rows of 4 floats), by ``terms.point``.

    A list of 12-float lists; None where the one-state function cannot answer (no function,
    or a position math.cos refuses, inf: the numpy path gives NaN there).
    """
    point = terms.point
    if point is None:
        return None
    try:
        return [point(*s) for s in zip(q, qd, qdd)]
    except ValueError:
        return None


def _point_factory(index, pattern):
    """``make(KT) -> point``: one state's 12 numbers of :func:`_evaluate_block`, in Python.

    ``point(q, qd, qdd)`` (lists of 4 floats) returns ``[inertial, velocity, gravity]`` as a
    list of 12 floats: the products of :func:`term_products` in the same order (the same numbers
    bit for bit; ``math`` and numpy's cos/sin agree), each torque the sum of its few nonzero
    coefficients times them, left to right (a matmul may sum in another order: the torques
    agree to rounding). ``index`` is the monomials' ``(fpair, wpair, term)``, ``pattern`` the
    (12, n_terms) entries of KT that may be nonzero for some payload mass; the others are not
    evaluated. The source is generated here once per compilation from integer indices only
    (the coefficients are bound by ``make``, per payload mass, in microseconds): the
    straight-line function costs ~6 us where the numpy path costs ~45 us for one point.
    """
    (fi, fj), (wk, wl), (ta, tb) = index
    f_name = ['1.0', 'c2', 's2', 'c3', 's3', 'c4', 's4']
    w_name = ['1.0', 'v1', 'v2', 'v3', 'v4', 'a1', 'a2', 'a3', 'a4']

    def product(x, y):  # x * 1.0 is x, bit for bit: what the numpy path computes
        return x if y == '1.0' else (y if x == '1.0' else f'{x} * {y}')

    body = [
        '_, q2, q3, q4 = q',
        'v1, v2, v3, v4 = qd',
        'a1, a2, a3, a4 = qdd',
        'c2, s2, c3, s3, c4, s4 = cos(q2), sin(q2), cos(q3), sin(q3), cos(q4), sin(q4)',
    ]
    body += [
        f'F{n} = {product(f_name[i], f_name[j])}'
        for n, (i, j) in enumerate(zip(fi.tolist(), fj.tolist()))
    ]
    body += [
        f'W{n} = {product(w_name[k], w_name[m])}'
        for n, (k, m) in enumerate(zip(wk.tolist(), wl.tolist()))
    ]
    body += [
        f'T{n} = {product(f"F{a}", f"W{b}")}'
        for n, (a, b) in enumerate(zip(ta.tolist(), tb.tolist()))
    ]
    sums, n_k = [], 0
    for row in pattern:
        cols = np.flatnonzero(row).tolist()
        sums.append(' + '.join(f'k{n_k + i} * T{c}' for i, c in enumerate(cols)) or '0.0')
        n_k += len(cols)
    coefficients = ', '.join(f'k{i}' for i in range(n_k))
    source = '\n'.join(
        [
            'def make(k):',
            f'    {coefficients}{"," if n_k == 1 else ""} = k',
            '    def point(q, qd, qdd):',
        ]
        + [f'        {line}' for line in body]
        + ['        return [' + ', '.join(sums) + ']', '    return point']
    )
    namespace = {'cos': math.cos, 'sin': math.sin}
    exec(compile(source, '<pt1300_dynamics.core.compiled._point_factory>', 'exec'), namespace)
    make = namespace['make']
    pattern = np.asarray(pattern, dtype=bool)

    def point_of(KT):
        return make(KT[pattern].tolist())

    return point_of


def _momentum_factory(mm_pattern, kg_pattern):
    """``momentum_of(*sets) -> momentum``: one state's ``[M qd, dT/dq, g]`` in Python floats.

    ``sets`` are ``(MM, KG)`` coefficient pairs (e.g. a payload mass's, and the payload's per
    kg); ``momentum(q, qd)`` (sequences of 4 floats) returns 12 floats per set: the generalized
    momentum ``M(q) qd``, the kinetic energy's gradient ``dT/dq = 1/2 qd^T (dM/dq) qd`` (its
    first entry is 0.0: nothing depends on q1) and the gravity torques ``g(q)``. ``M`` is the
    monomial sum ``phi(q) MM`` of :func:`~pt1300_dynamics.core.dynamics.mass_matrix`;
    ``dM/dq`` differentiates each monomial analytically (as :func:`monomial_derivatives`) with
    the same coefficients. The sets share the trigonometry and the monomials.
    ``mm_pattern`` (28, 4, 4) and ``kg_pattern`` (28, 4) mark the coefficients that may be
    nonzero for some payload mass; the others are left out of the generated code. The upper
    triangle of ``M`` is evaluated and mirrored (the two triangles' coefficients, equal to
    rounding, are averaged). The source is generated once per compilation and number of sets,
    like :func:`_point_factory`.
    """
    mm_pattern = np.asarray(mm_pattern, dtype=bool)
    kg_pattern = np.asarray(kg_pattern, dtype=bool)
    upper = [(i, j) for i in range(4) for j in range(i, 4)]
    used_mm = {(i, j): np.flatnonzero(mm_pattern[:, i, j] | mm_pattern[:, j, i]) for i, j in upper}
    used_kg = [np.flatnonzero(kg_pattern[:, i]) for i in range(4)]
    monomials = sorted(set(np.concatenate(list(used_mm.values()) + used_kg).tolist()))
    f_name = ['1.0', 'c2', 's2', 'c3', 's3', 'c4', 's4']
    f_joint = [None, 2, 2, 3, 3, 4, 4]  # the joint each feature depends on
    f_deriv = [None, '-s2', 'c2', '-s3', 'c3', '-s4', 'c4']  # d f / d q of that joint
    v = ['v1', 'v2', 'v3', 'v4']

    def times(x, y):  # x, y: expressions or '1.0'
        return x if y == '1.0' else (y if x == '1.0' else f'{x} * {y}')

    def total(parts):
        return ' + '.join(parts).replace('+ -', '- ') if parts else None

    shared = [
        '_, q2, q3, q4 = q',
        'v1, v2, v3, v4 = qd',
        'c2, s2, c3, s3, c4, s4 = cos(q2), sin(q2), cos(q3), sin(q3), cos(q4), sin(q4)',
    ]
    phi, dphi = {}, {}  # monomial -> its name; (monomial, joint) -> its derivative's name
    for m in monomials:
        i, j = int(_PHI_I[m]), int(_PHI_J[m])
        phi[m] = times(f_name[i], f_name[j])
        if phi[m] not in f_name:
            shared.append(f'P{m} = {phi[m]}')
            phi[m] = f'P{m}'
        for a in (2, 3, 4):
            if i == j and f_joint[i] == a:  # d f^2 = 2 f df
                expr = f'2.0 * {f_name[i]} * {f_deriv[i]}'
            else:
                parts = [times(f_deriv[i], f_name[j])] if f_joint[i] == a else []
                parts += [times(f_name[i], f_deriv[j])] if f_joint[j] == a else []
                expr = total(parts)
            if expr is not None:
                shared.append(f'D{m}_{a} = {expr}')
                dphi[m, a] = f'D{m}_{a}'

    def one_set(s, n_k):
        """Lines and the 12 results of coefficient set ``s`` (names k{n_k}, ...)."""
        lines, mass, dmass = [], {}, {}
        for i, j in upper:
            ks = [(f'k{n_k + n}', m) for n, m in enumerate(used_mm[i, j].tolist())]
            n_k += len(ks)
            expr = total([times(k, phi[m]) for k, m in ks])
            if expr is not None:
                lines.append(f'M{s}_{i}{j} = {expr}')
                mass[i, j] = mass[j, i] = f'M{s}_{i}{j}'
            for a in (2, 3, 4):
                expr = total([f'{k} * {dphi[m, a]}' for k, m in ks if (m, a) in dphi])
                if expr is not None:
                    lines.append(f'dM{s}_{i}{j}_{a} = {expr}')
                    dmass[i, j, a] = f'dM{s}_{i}{j}_{a}'
        gravity = []
        for i in range(4):
            ks = [(f'k{n_k + n}', m) for n, m in enumerate(used_kg[i].tolist())]
            n_k += len(ks)
            gravity.append(total([times(k, phi[m]) for k, m in ks]) or '0.0')
        momentum = [
            total([f'{mass[i, j]} * {v[j]}' for j in range(4) if (i, j) in mass]) or '0.0'
            for i in range(4)
        ]
        gradient = ['0.0']
        for a in (2, 3, 4):
            diag = [f'{dmass[i, i, a]} * w{i}{i}' for i in range(4) if (i, i, a) in dmass]
            off = [f'{dmass[i, j, a]} * w{i}{j}' for i, j in upper if i < j and (i, j, a) in dmass]
            gradient.append(total(([f'0.5 * ({total(diag)})'] if diag else []) + off) or '0.0')
        return lines, momentum + gradient + gravity, n_k

    def coefficients(MM, KG):
        MM = np.asarray(MM, dtype=float).reshape(N_PHI, 4, 4)
        sym = 0.5 * (MM + np.swapaxes(MM, 1, 2))
        k = [float(sym[m, i, j]) for i, j in upper for m in used_mm[i, j]]
        return k + [float(KG[m, i]) for i in range(4) for m in used_kg[i]]

    makers = {}

    def maker(n_sets):
        if n_sets not in makers:
            body, results, n_k = list(shared), [], 0
            for s in range(n_sets):
                lines, res, n_k = one_set(s, n_k)
                body += lines
                results += res
            used = ', '.join(results)
            body += [f'w{i}{j} = {v[i]} * {v[j]}' for i, j in upper if f'w{i}{j}' in used]
            source = '\n'.join(
                [
                    'def make(k):',
                    f'    {", ".join(f"k{i}" for i in range(n_k))}{"," if n_k == 1 else ""} = k',
                    '    def momentum(q, qd):',
                ]
                + [f'        {line}' for line in body]
                + ['        return [' + ', '.join(results) + ']', '    return momentum']
            )
            namespace = {'cos': math.cos, 'sin': math.sin}
            name = '<pt1300_dynamics.core.compiled._momentum_factory>'
            exec(compile(source, name, 'exec'), namespace)
            makers[n_sets] = namespace['make']
        return makers[n_sets]

    def momentum_of(*sets):
        return maker(len(sets))([k for MM, KG in sets for k in coefficients(MM, KG)])

    return momentum_of


def term_products(terms: Terms, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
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


def monomial_features(q: np.ndarray) -> np.ndarray:
    """The 28 monomials ``phi_m = f_i f_j`` (i <= j) of the features, (..., 28)."""
    f = _cos_sin(q)
    return f[..., _PHI_I] * f[..., _PHI_J]


def monomial_derivatives(q: np.ndarray) -> np.ndarray:
    """``d phi_m / d q_k`` (..., 28, 4) of :func:`monomial_features`, analytically.

    ``d(f_i f_j) = df_i f_j + f_i df_j`` with ``d cos q = -sin q dq``, ``d sin q = cos q dq``.
    """
    f = _cos_sin(q)
    df = _derivatives(f)[0]  # (..., 7, 4)
    return df[..., _PHI_I, :] * f[..., _PHI_J, None] + f[..., _PHI_I, None] * df[..., _PHI_J, :]


def eval_lumped(
    f: np.ndarray, qd: np.ndarray, qdd: np.ndarray, lump: Lump
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inertial, velocity and gravity torques from the lumped sums; a polynomial in ``f``."""
    df, c, s = _derivatives(f)
    H = h_matrix(f, df)
    HT = np.swapaxes(H, -1, -2)
    fd = np.einsum('...ij,...j->...i', df, qd)
    w1 = qd[..., :1]
    z = np.concatenate([velocity_features(f, qd), w1 * fd, w1 * w1 * f], -1)
    M_r, vel_r = _rotational(c, s, qd, lump.inertia)
    M = HT @ lump.A @ H + M_r
    inertial = np.einsum('...ij,...j->...i', M, qdd)
    velocity = np.einsum('...ai,...i->...a', HT, z @ lump.B.T) + vel_r
    gravity = np.einsum('...ai,i->...a', HT, lump.bg)
    return inertial, velocity, gravity


def _rotational(c, s, qd, Ig):
    """Rotational part of eq (6) per orientation group: mass matrix and velocity torques."""
    Wb, alpha = rot_terms(c, s, qd)
    IW = np.einsum('gij,...gjb->...gib', Ig, Wb)
    M = np.einsum('...gia,...gib->...ab', Wb, IW)
    omega = np.einsum('...gia,...a->...gi', Wb, qd)
    h = np.einsum('gij,...gj->...gi', Ig, alpha) + np.cross(
        omega, np.einsum('gij,...gj->...gi', Ig, omega)
    )
    return M, np.einsum('...gia,...gi->...a', Wb, h)
