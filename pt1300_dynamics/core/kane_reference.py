"""Eq (6) as written, body by body: the reference the compiled sums are checked against.

Kane's equations ``tau_j = sum_k m_k v_kj . (a_k - g) + w_kj . (I_k alpha_k + omega_k x I_k
omega_k)`` with every body's partial velocities formed explicitly (see docs/MODEL.md). Used by
``inverse_dynamics(..., method='bodies')``, :func:`~pt1300_dynamics.energy` and the partial
velocities; it reads the per-body constants of a
:class:`~pt1300_dynamics.core.compiled.CompiledDynamics`, never the lumped sums.
"""

from __future__ import annotations

import numpy as np

from .compiled import (
    S_Z,
    CompiledDynamics,
    group_rotations,
    h_matrix,
    rot_terms,
    trig_features,
    velocity_features,
)

__all__ = ['body_terms', 'inverse_dynamics', 'to_base']


def body_terms(
    comp: CompiledDynamics, payload_mass: float, q: np.ndarray, qd: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Per-body Kane kinematics of a :class:`~pt1300_dynamics.core.compiled.CompiledDynamics`.

    Returns ``mass`` (B,) with the payload's last, the features ``f`` and ``df``, partial
    velocities ``v`` and partial angular velocities ``W`` (turret components, (..., B, 3, 4)),
    the velocity part of the angular accelerations ``alpha_v`` and the inertias ``I_t`` in
    turret axes.
    """
    mass = comp.mass.copy()
    mass[-1] = payload_mass
    f, df, c, s = trig_features(q)
    H = h_matrix(f, df)
    L = np.concatenate([S_Z @ comp.C, comp.C], axis=-1)  # (B, 3, 14)
    v = np.einsum('bix,...xa->...bia', L, H)  # turret components
    Wb, alpha_b = rot_terms(c, s, qd)
    R = group_rotations(c, s)
    Rk = R[..., comp.group, :, :]  # (..., B, 3, 3)
    W = (R @ Wb)[..., comp.group, :, :]  # turret components
    alpha_v = np.einsum('...bij,...bj->...bi', Rk, alpha_b[..., comp.group, :])
    I_t = Rk @ comp.inertia @ np.swapaxes(Rk, -1, -2)
    return mass, f, df, v, W, alpha_v, I_t


def inverse_dynamics(
    comp: CompiledDynamics,
    payload_mass: float,
    gravity: float,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq (6) body by body: ``(inertial, velocity, gravity)`` torques (N*m), each (..., 4)."""
    mass, f, df, v, W, alpha_v, I_t = body_terms(comp, payload_mass, q, qd)
    fd = np.einsum('...ij,...j->...i', df, qd)
    p = np.einsum('bix,...x->...bi', comp.C, f)
    pd = np.einsum('bix,...x->...bi', comp.C, fd)
    w1 = qd[..., None, :1]
    # a = v qdd + C f_vv + 2 q1' e_z x p' + q1'^2 e_z x (e_z x p)
    a_v = (
        np.einsum('bix,...x->...bi', comp.C, velocity_features(f, qd))
        + 2.0 * w1 * (pd @ S_Z.T)
        + w1 * w1 * (p @ (S_Z @ S_Z).T)
    )
    a_q = np.einsum('...bia,...a->...bi', v, qdd)
    omega = np.einsum('...bia,...a->...bi', W, qd)
    alpha_q = np.einsum('...bia,...a->...bi', W, qdd)
    g_vec = np.array([0.0, 0.0, -gravity])

    def generalized(lin, ang):  # sum_k m v_kj . lin_k + w_kj . ang_k
        return np.einsum('b,...bia,...bi->...a', mass, v, lin) + np.einsum(
            '...bia,...bi->...a', W, ang
        )

    Iw = np.einsum('...bij,...bj->...bi', I_t, omega)
    inertial = generalized(a_q, np.einsum('...bij,...bj->...bi', I_t, alpha_q))
    velocity = generalized(
        a_v, np.einsum('...bij,...bj->...bi', I_t, alpha_v) + np.cross(omega, Iw)
    )
    weight = generalized(np.broadcast_to(-g_vec, a_v.shape), np.zeros_like(omega))
    return inertial, velocity, weight


def to_base(q: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate turret-frame components (..., B, 3, n) to the base frame."""
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    Rz = np.zeros(q.shape[:-1] + (1, 3, 3))
    Rz[..., 0, 0, 0], Rz[..., 0, 0, 1] = c1, -s1
    Rz[..., 0, 1, 0], Rz[..., 0, 1, 1] = s1, c1
    Rz[..., 0, 2, 2] = 1.0
    return Rz @ vec
