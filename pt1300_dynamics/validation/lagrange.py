"""A symbolic Lagrangian of a body set (sympy), compiled to numpy with ``lambdify``.

An independent derivation of the equations of motion the core gets from Kane's method, eq (6): from
the bodies' data alone (YAML via :class:`~pt1300_dynamics.core.model.Body`), each body's rotation
``R_k(q)`` and COM position ``p_k(q)`` are written symbolically in the base frame, then

    T = sum_k 1/2 m_k |dp_k/dt|^2 + 1/2 w_k . I_k w_k,   [w_k]x = R_k^T dR_k/dt (body axes)
    V = sum_k m_k g z_k

and Lagrange's equations ``d/dt dT/dqd - dT/dq + dV/dq = tau`` give

    M(q) = d2T/dqd2,   C(q, qd) qd = (d/dq (dT/dqd)) qd - dT/dq,   G(q) = dV/dq.

The payload mass is a symbol, so one compiled model serves every ``payload_mass``. Nothing here
uses the core's lumped coefficients, partial velocities or the validation spanning tree.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
import sympy as sp

from ..core.kinematics import as_joint_array

__all__ = ['LagrangeModel', 'build_lagrange', 'inverse_dynamics']


class LagrangeModel(NamedTuple):
    """Compiled ``M(q)``, ``C(q, qd) qd`` and ``G(q)`` of one body set.

    Each function takes ``q`` (and ``qd``) of shape (..., 4) and the payload mass (kg) and returns
    (..., 4, 4) or (..., 4) arrays in N*m (kg*m^2 for ``M``).
    """

    mass_matrix: object
    velocity_torque: object
    gravity_torque: object
    payload_mass: float
    model: str


def _rotation(orientation, q):
    """Body -> base rotation (sympy) for the YAML orientation groups."""
    q1, q2, q3, q4 = q

    def rz(a):
        return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])

    def pitch(a):  # x = u(a) = (cos a, 0, sin a), y = e_t, z = w(a) = (-sin a, 0, cos a)
        return sp.Matrix([[sp.cos(a), 0, -sp.sin(a)], [0, 1, 0], [sp.sin(a), 0, sp.cos(a)]])

    turret = rz(q1)
    if orientation == 'main_arm':
        return turret * pitch(q2)
    if orientation == 'forearm':
        return turret * pitch(q3)
    if orientation == 'level':
        return turret
    if orientation == 'tool':
        return turret * rz(q4)
    raise ValueError(f'unknown orientation {orientation!r}')


def _exact(x):
    """YAML floats as sympy Floats (exact binary values), so nothing is rounded twice."""
    return sp.Float(float(x), 17)


def build_lagrange(robot):
    """Derive and compile the Lagrangian of ``robot``'s body set plus payload (cached).

    Returns
    -------
    LagrangeModel
    """
    cached = _CACHE.get(robot)
    if cached is not None:
        return cached
    q = sp.symbols('q1:5', real=True)
    qd = sp.symbols('qd1:5', real=True)
    m_pay = sp.Symbol('m_payload', nonnegative=True)
    t = sp.Symbol('t', real=True)
    # Time-dependent stand-ins, so that dR/dt follows by the chain rule.
    qt = [sp.Function(f'Q{i}')(t) for i in range(1, 5)]
    to_t = dict(zip(q, qt))
    from_t = {sp.Derivative(qt[i], t): qd[i] for i in range(4)}
    from_t_q = dict(zip(qt, q))

    T = sp.Integer(0)
    V = sp.Integer(0)
    g = _exact(robot.gravity)
    for body in robot.all_bodies():
        mass = m_pay if body.name == robot.payload.name else _exact(body.mass)
        R = _rotation(body.orientation, q)
        r_c, z_c = (_exact(v) for v in body.point)
        a, b = _exact(body.main_arm), _exact(body.forearm)
        origin_turret = sp.Matrix(
            [
                r_c + a * sp.cos(q[1]) + b * sp.cos(q[2]),
                0,
                z_c + a * sp.sin(q[1]) + b * sp.sin(q[2]),
            ]
        )
        origin = _rotation('level', q) * origin_turret
        p = origin + R * sp.Matrix([_exact(c) for c in body.com])
        v = p.jacobian(sp.Matrix(q)) * sp.Matrix(qd)
        Rt = R.subs(to_t)
        Omega = (Rt.T * Rt.diff(t)).subs(from_t).subs(from_t_q)  # skew, body axes
        w = sp.Matrix([Omega[2, 1], Omega[0, 2], Omega[1, 0]])
        inertia = sp.Matrix(3, 3, [_exact(x) for x in np.asarray(body.inertia).ravel()])
        T += sp.Rational(1, 2) * mass * (v.T * v)[0] + sp.Rational(1, 2) * (w.T * inertia * w)[0]
        V += mass * g * p[2]

    qv, qdv = sp.Matrix(q), sp.Matrix(qd)
    dT_dqd = sp.Matrix([T]).jacobian(qdv).T
    M = dT_dqd.jacobian(qdv)
    Cqd = dT_dqd.jacobian(qv) * qdv - sp.Matrix([T]).jacobian(qv).T
    Gq = sp.Matrix([V]).jacobian(qv).T
    args_q = (q, m_pay)  # lists, not Matrix: entries mix scalars and arrays
    M_f = sp.lambdify(args_q, M.tolist(), 'numpy', cse=True)
    C_f = sp.lambdify((q, qd, m_pay), Cqd.tolist(), 'numpy', cse=True)
    G_f = sp.lambdify(args_q, Gq.tolist(), 'numpy', cse=True)

    def mass_matrix(q_, payload_mass):
        q_ = as_joint_array(q_)
        return _stack(M_f(tuple(np.moveaxis(q_, -1, 0)), payload_mass), q_.shape[:-1], (4, 4))

    def velocity_torque(q_, qd_, payload_mass):
        q_, qd_ = np.broadcast_arrays(as_joint_array(q_), as_joint_array(qd_, 'qd'))
        out = C_f(tuple(np.moveaxis(q_, -1, 0)), tuple(np.moveaxis(qd_, -1, 0)), payload_mass)
        return _stack(out, q_.shape[:-1], (4, 1))[..., 0]

    def gravity_torque(q_, payload_mass):
        q_ = as_joint_array(q_)
        return _stack(G_f(tuple(np.moveaxis(q_, -1, 0)), payload_mass), q_.shape[:-1], (4, 1))[
            ..., 0
        ]

    model = LagrangeModel(
        mass_matrix, velocity_torque, gravity_torque, robot.payload_mass, robot.model
    )
    _CACHE[robot] = model
    return model


_CACHE = weakref.WeakKeyDictionary()


def _stack(nested, shape, dims):
    """A lambdified matrix (nested lists of scalars or arrays) as an array (*shape, *dims)."""
    rows = [[np.broadcast_to(np.asarray(x, dtype=float), shape) for x in row] for row in nested]
    out = np.array(rows)  # (*dims, *shape)
    return np.moveaxis(out.reshape(dims + shape), (0, 1), (-2, -1))


def inverse_dynamics(robot, q, qd, qdd, payload_mass=None):
    """``tau = M(q) qdd + C(q, qd) qd + G(q)`` from the Lagrangian (N*m), shape (..., 4)."""
    lag = build_lagrange(robot)
    m = robot.payload_mass if payload_mass is None else float(payload_mass)
    q, qd, qdd = np.broadcast_arrays(
        as_joint_array(q), as_joint_array(qd, 'qd'), as_joint_array(qdd, 'qdd')
    )
    M = lag.mass_matrix(q, m)
    return (
        np.einsum('...ij,...j->...i', M, qdd)
        + lag.velocity_torque(q, qd, m)
        + lag.gravity_torque(q, m)
    )
