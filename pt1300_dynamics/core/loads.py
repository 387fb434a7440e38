"""Constraint forces of the closed chain: foundation wrench, hinge, pin and rod loads.

Kane's method (:mod:`pt1300_dynamics.core.dynamics`) never solves for a constraint force. The loads
a mechanical designer needs come from Newton-Euler on the hinge tree of
:func:`~pt1300_dynamics.core.linkage.build_linkage` with the loops cut at their closure pins:

1. Tree kinematics from the exact joint map: ``qd_all = G qd``, ``qdd_all = G qdd``.
2. Every body's inertial wrench ``(m (a_c - g), I alpha + omega x I omega)``.
3. The pin force ``lambda`` of every closure from the passive joints, which carry no torque:
   ``(J_c^T lambda)_passive = tau_tree,passive`` (``J_c`` the closures' point Jacobian, ``tau_tree``
   the tree inverse dynamics with the loops cut).
4. Back-substitution: the wrench a parent exerts on a subtree equals the subtree's inertial
   wrench minus the pin forces acting on it.

Statically indeterminate part. Every hinge axis of a loop is parallel to ``e_t``, so a loop's pin
force along ``e_t`` and its moments about in-plane axes do no work on any tree motion (their rows
of ``J_c`` vanish identically): statics cannot split the out-of-plane loads of a spatial
parallelogram between its two branches. The assumption used: **closure pins carry in-plane force
only** (a pin with axial float and no moment); the spanning tree carries every out-of-plane load.
The in-plane system is square (two unknowns per loop, one equation per passive joint) and
regular away from the parallelograms' dead points.

Conventions. Base axes, SI units. A hinge named ``'A-B'`` reports the force and moment body A
exerts on body B (on B's subtree, for a tree hinge), the moment about the hinge point. The first
hinge, ``'world-<turret>'``, is the slewing bearing: the foundation's wrench on the turret.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .kinematics import broadcast_joint_arrays
from .linkage import build_linkage, motor_joints, node_frames
from .model import Robot

__all__ = [
    'Wrench',
    'BearingLoads',
    'JointLoads',
    'base_wrench',
    'slewing_bearing_loads',
    'joint_loads',
    'hinge_names',
    'motor_hinges',
]

_LOCAL_AXIS = {
    'pitch': np.array([0.0, -1.0, 0.0]),
    'waist': np.array([0.0, 0.0, 1.0]),
    'yaw': np.array([0.0, 0.0, 1.0]),
    'weld': np.zeros(3),
}


class Wrench(NamedTuple):
    """A force (N) and a moment (N*m), each (..., 3), base axes."""

    force: np.ndarray
    moment: np.ndarray


class BearingLoads(NamedTuple):
    """Slewing-bearing loads from a foundation wrench, each (...).

    ``axial`` (N) is the downward push on the bearing (``-F_z``, the weight at rest), ``radial``
    (N) the horizontal force, ``tilting`` (N*m) the horizontal moment about the base origin and
    ``yaw`` (N*m) the moment about the vertical (``-tau_1``).
    """

    axial: np.ndarray
    radial: np.ndarray
    tilting: np.ndarray
    yaw: np.ndarray


class JointLoads(NamedTuple):
    """Every hinge, pin and rod load of the closed chain at a state (base axes, SI units).

    Hinges are the tree joints (parent-child, welds included) then the loop-closing pins; ``n``
    hinges, ``r`` two-pin rods, ``k`` loops.

    Attributes
    ----------
    names : tuple of str, (n,)
        ``'A-B'``: the load is what body A exerts on body B.
    kinds : tuple of str, (n,)
        ``waist``, ``pitch``, ``yaw``, ``weld`` (tree joints) or ``pin`` (loop closure).
    point : ndarray, (..., n, 3)
        Hinge point, m.
    axis : ndarray, (..., n, 3)
        Unit hinge axis (zero for a weld). A pin's axis is its loop's pitch axis.
    force, moment : ndarray, (..., n, 3)
        Force (N) and moment about ``point`` (N*m) on B from A. A pin carries no moment and no
        force along its axis (the assumption that resolves the loops' indeterminacy).
    axial : ndarray, (..., n)
        ``force . axis``, N.
    radial : ndarray, (..., n)
        Force perpendicular to the axis (the pin's in-plane force), N.
    torque : ndarray, (..., n)
        ``moment . axis``, N*m: the motor torque at a driven hinge, zero at a passive one.
    bending : ndarray, (..., n)
        Moment perpendicular to the axis, N*m (carried by the bearing pair of the hinge).
    rod_names : tuple of str, (r,)
        Two-pin links with passive hinges at both ends (drive link, levelling rods).
    rod_axial : ndarray, (..., r, 2)
        Axial force in each rod at its tree end and at its pin end (tension > 0), N. They differ
        by the rod's own weight and inertia along its axis.
    loop_names : tuple of str, (k,)
        The pin closing each parallelogram (a hinge name).
    transmission_angle : ndarray, (..., k)
        Angle between the two links meeting at each closing pin, folded into [0, pi/2] rad: the
        pin loads grow as ``1 / sin`` of it.
    motor_torque : ndarray, (..., 4)
        ``G^T tau_tree``: the motor torques, equal to the Kane inverse dynamics, N*m.
    """

    names: tuple
    kinds: tuple
    point: np.ndarray
    axis: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    axial: np.ndarray
    radial: np.ndarray
    torque: np.ndarray
    bending: np.ndarray
    rod_names: tuple
    rod_axial: np.ndarray
    loop_names: tuple
    transmission_angle: np.ndarray
    motor_torque: np.ndarray


class _Tree(NamedTuple):
    """Constants of one linkage for the load computation."""

    link: object
    names: tuple  # per node: its hinge name 'parent-child'
    joint_of: np.ndarray  # (N,) index into q_all, -1 for a weld
    axis: np.ndarray  # (N, 3) local joint axis, zero for a weld
    mass: np.ndarray  # (N,) with the configured payload mass
    com: np.ndarray  # (N, 3) body frame
    inertia: np.ndarray  # (N, 3, 3) body frame, about the COM
    payload: int  # node index of the payload
    subtree: np.ndarray  # (N, N) bool: subtree[i, j] = j in the subtree of i
    passive: np.ndarray  # indices into q_all of the joints without a motor
    rods: tuple  # ((node, closure, end sign), ...)


_CACHE = weakref.WeakKeyDictionary()


def _tree(robot):
    tree = _CACHE.get(robot)
    if tree is None:
        link = build_linkage(robot)
        nodes = link.nodes
        n = len(nodes)
        names = tuple(
            ('world' if nd.parent < 0 else nodes[nd.parent].name) + '-' + nd.name for nd in nodes
        )
        joint_of = np.full(n, -1)
        for k, i in enumerate(link.joints):
            joint_of[i] = k
        subtree = np.zeros((n, n), dtype=bool)
        for j in range(n):
            i = j
            while i >= 0:
                subtree[i, j] = True
                i = nodes[i].parent
        pay = [i for i, nd in enumerate(nodes) if nd.body is robot.payload]
        act = set(motor_joints(link))
        passive = np.array([k for k in range(len(link.joints)) if k not in act], dtype=int)
        rods = []
        for i, nd in enumerate(nodes):
            pins = [
                (c, 1.0 if cl.a == i else -1.0)
                for c, cl in enumerate(link.closures)
                if i in (cl.a, cl.b)
            ]
            children = [k for k, other in enumerate(nodes) if other.parent == i]
            if nd.joint == 'pitch' and joint_of[i] not in act and len(pins) == 1 and not children:
                rods.append((i, pins[0][0], pins[0][1]))
        tree = _Tree(
            link,
            names,
            joint_of,
            np.array([_LOCAL_AXIS[nd.joint] for nd in nodes]),
            np.array([0.0 if nd.body is None else nd.body.mass for nd in nodes]),
            np.array([np.zeros(3) if nd.body is None else nd.body.com for nd in nodes]),
            np.array([np.zeros((3, 3)) if nd.body is None else nd.body.inertia for nd in nodes]),
            pay[0] if pay else -1,
            subtree,
            passive,
            tuple(rods),
        )
        _CACHE[robot] = tree
    return tree


def motor_hinges(robot: Robot) -> tuple[str, ...]:
    """Names (as in :func:`hinge_names`) of the hinges driven by motors 1..4 (``''`` if none)."""
    tree = _tree(robot)
    return tuple(tree.names[tree.link.joints[k]] if k >= 0 else '' for k in motor_joints(tree.link))


def hinge_names(robot: Robot) -> tuple[str, ...]:
    """Names of the hinges :func:`joint_loads` reports, in its order (tree joints, then pins)."""
    tree = _tree(robot)
    return tree.names + tuple(_pin_name(tree.link, c) for c in tree.link.closures)


def _pin_name(link, closure):
    return f'{link.nodes[closure.b].name}-{link.nodes[closure.a].name}'


def _masses(robot, tree, payload_mass):
    mass = tree.mass
    if payload_mass is not None and tree.payload >= 0:
        mass = mass.copy()
        mass[tree.payload] = robot.all_bodies(payload_mass)[-1].mass  # validates it
    return mass


def _inertial(robot, tree, q, qd, qdd, payload_mass):
    """Node frames and every body's inertial wrench about the base origin (gravity included).

    Returns ``R`` (..., N, 3, 3), origins ``o`` (..., N, 3), world joint axes ``s`` (..., N, 3),
    and the wrench ``F`` (..., N, 3), ``M`` (..., N, 3) the body needs: ``F = m (a_c - g)``,
    ``M = c x F + I alpha + omega x I omega``.
    """
    link = tree.link
    G = link.G
    qd_all, qdd_all = qd @ G.T, qdd @ G.T
    R, o = node_frames(link, q)
    s = np.einsum('...nij,nj->...ni', R, tree.axis)
    shape = q.shape[:-1]
    n = len(link.nodes)
    omega = np.zeros(shape + (n, 3))
    alpha = np.zeros(shape + (n, 3))
    acc = np.zeros(shape + (n, 3))  # origin acceleration
    zero = np.zeros(shape + (3,))
    for i, nd in enumerate(link.nodes):
        p = nd.parent
        w_p, a_p, acc_p, o_p = (
            (zero, zero, zero, zero)
            if p < 0
            else (omega[..., p, :], alpha[..., p, :], acc[..., p, :], o[..., p, :])
        )
        r = o[..., i, :] - o_p
        acc[..., i, :] = acc_p + np.cross(a_p, r) + np.cross(w_p, np.cross(w_p, r))
        k = tree.joint_of[i]
        if k >= 0:
            si = s[..., i, :]
            omega[..., i, :] = w_p + si * qd_all[..., k, None]
            alpha[..., i, :] = (
                a_p + si * qdd_all[..., k, None] + np.cross(w_p, si * qd_all[..., k, None])
            )
        else:
            omega[..., i, :], alpha[..., i, :] = w_p, a_p
    rc = np.einsum('...nij,nj->...ni', R, tree.com)
    a_c = acc + np.cross(alpha, rc) + np.cross(omega, np.cross(omega, rc))
    mass = _masses(robot, tree, payload_mass)
    F = mass[:, None] * (a_c + np.array([0.0, 0.0, robot.gravity]))
    I_w = R @ tree.inertia @ np.swapaxes(R, -1, -2)
    Iw = np.einsum('...ij,...j->...i', I_w, omega)
    M = np.cross(o + rc, F) + np.einsum('...ij,...j->...i', I_w, alpha) + np.cross(omega, Iw)
    return R, o, s, F, M


def base_wrench(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> Wrench:
    """What the robot exerts on its foundation, at the base frame origin, in base axes.

    The negated sum of every body's inertial wrench ``(m (a_c - g), I alpha + omega x I omega)``
    (loop forces are internal and cancel). At rest ``force = (0, 0, -m_total g)``; the moment's
    z-component is ``-tau_1``.

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (..., 4)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
    payload_mass : float, optional
        Overrides the payload mass (kg), as in :func:`~pt1300_dynamics.inverse_dynamics`.

    Returns
    -------
    Wrench
        ``force`` (N) and ``moment`` (N*m), each (..., 3).
    """
    q, qd, qdd = broadcast_joint_arrays(q, qd, qdd)
    _, _, _, F, M = _inertial(robot, _tree(robot), q, qd, qdd, payload_mass)
    return Wrench(-F.sum(axis=-2), -M.sum(axis=-2))


def slewing_bearing_loads(wrench: Wrench) -> BearingLoads:
    """Axial force, radial force, tilting moment and yaw torque of a foundation :class:`Wrench`.

    See :class:`BearingLoads`; moments are about the base origin on the waist axis.
    """
    f, m = np.asarray(wrench.force), np.asarray(wrench.moment)
    return BearingLoads(
        -f[..., 2], np.hypot(f[..., 0], f[..., 1]), np.hypot(m[..., 0], m[..., 1]), m[..., 2]
    )


def joint_loads(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> JointLoads:
    """Every hinge reaction, pin force, rod force and transmission angle of the closed chain.

    Newton-Euler back-substitution on the hinge tree with the loop-closure pin forces solved
    from the passive joints (see the module docstring for the method and the assumption that
    resolves the out-of-plane indeterminacy).

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (..., 4)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
    payload_mass : float, optional
        Overrides the payload mass (kg); COM offset and inertia stay as configured.

    Returns
    -------
    JointLoads

    Raises
    ------
    ValueError
        Bad shapes, or a linkage whose passive joints do not determine its in-plane pin forces.
    """
    q, qd, qdd = broadcast_joint_arrays(q, qd, qdd)
    tree = _tree(robot)
    link = tree.link
    R, o, s, F, M = _inertial(robot, tree, q, qd, qdd, payload_mass)
    shape = q.shape[:-1]
    nodes = link.nodes
    nj = len(link.joints)
    # subtree sums about the base origin, loops cut
    Fs = np.einsum('ij,...jk->...ik', tree.subtree.astype(float), F)
    Ms = np.einsum('ij,...jk->...ik', tree.subtree.astype(float), M)
    jnode = np.array(link.joints)
    tau_tree = np.einsum(
        '...ik,...ik->...i',
        s[..., jnode, :],
        Ms[..., jnode, :] - np.cross(o[..., jnode, :], Fs[..., jnode, :]),
    )
    # closure pins: world point and in-plane basis (e_r, e_z) of the turret frame
    cl = link.closures
    e_r = R[..., 0, :, 0]
    e_z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), e_r.shape)
    basis = np.stack([e_r, e_z], -2)  # (..., 2, 3)
    P = (
        np.stack(
            [o[..., c.a, :] + np.einsum('...ij,j->...i', R[..., c.a, :, :], c.point_a) for c in cl],
            -2,
        )
        if cl
        else np.zeros(shape + (0, 3))
    )
    # J_c^T columns: generalized force of a unit in-plane force on a at P (and its opposite on b)
    sign = np.array(
        [tree.subtree[jnode, c.a].astype(float) - tree.subtree[jnode, c.b] for c in cl]
    ).reshape(len(cl), nj)  # (k, nj)
    lever = P[..., :, None, :] - o[..., None, jnode, :]  # (..., k, nj, 3)
    # J_c^T: generalized force at joint j of a unit force e_c on a at P_k, -e_c on b
    cross = np.cross(lever[..., :, :, None, :], basis[..., None, None, :, :])  # (..., k, nj, 2, 3)
    D = np.einsum('...jx,...kjcx,kj->...jkc', s[..., jnode, :], cross, sign)
    JT = D.reshape(shape + (nj, 2 * len(cl)))  # (..., nj, 2k)
    unknowns = [JT]
    for k, j, c in link.couplings:  # an ideal joint coupling: a torque pair, see linkage
        col = np.zeros(nj)
        col[k], col[link.actuated[j]] = 1.0, -c
        unknowns.append(np.broadcast_to(col[:, None], shape + (nj, 1)))
    A = np.concatenate(unknowns, -1)[..., tree.passive, :]
    if A.shape[-1] != A.shape[-2]:
        raise ValueError(
            f'the linkage has {A.shape[-2]} passive joints for {A.shape[-1]} '
            'in-plane pin force components: the pin forces are not determined'
        )
    lam = np.linalg.solve(A, tau_tree[..., tree.passive, None])[..., 0]
    pin = np.einsum(
        '...kc,...cx->...kx', lam[..., : 2 * len(cl)].reshape(shape + (len(cl), 2)), basis
    )  # on a, from b
    # back-substitution: subtract the pin forces acting on each subtree
    for k, c in enumerate(cl):
        w = tree.subtree[:, c.a].astype(float) - tree.subtree[:, c.b]
        Fs = Fs - w[:, None] * pin[..., k, None, :]
        Ms = Ms - w[:, None] * np.cross(P[..., k, :], pin[..., k, :])[..., None, :]
    force = np.concatenate([Fs, pin], -2)
    moment = np.concatenate([Ms - np.cross(o, Fs), np.zeros_like(pin)], -2)
    pin_axis = s[..., [c.a if nodes[c.a].joint == 'pitch' else c.b for c in cl], :]
    axis = np.concatenate([s, pin_axis], -2)
    point = np.concatenate([o, P], -2)
    axial = np.einsum('...ix,...ix->...i', force, axis)
    torque = np.einsum('...ix,...ix->...i', moment, axis)
    radial = np.linalg.norm(force - axial[..., None] * axis, axis=-1)
    bending = np.linalg.norm(moment - torque[..., None] * axis, axis=-1)
    # rods: tension at the tree end (force from the parent) and at the pin end
    rod_axial = np.zeros(shape + (len(tree.rods), 2))
    for r, (i, k, sgn) in enumerate(tree.rods):
        e = P[..., k, :] - o[..., i, :]
        e = e / np.linalg.norm(e, axis=-1, keepdims=True)
        rod_axial[..., r, 0] = -np.einsum('...x,...x->...', Fs[..., i, :], e)
        rod_axial[..., r, 1] = sgn * np.einsum('...x,...x->...', pin[..., k, :], e)
    # transmission angle: between the two links' arms (own pivot -> closing pin)
    angles = []
    for k, c in enumerate(cl):
        arm_a = P[..., k, :] - o[..., c.a, :]
        arm_b = P[..., k, :] - o[..., c.b, :]
        sin = np.linalg.norm(np.cross(arm_a, arm_b), axis=-1)
        cos = np.abs(np.einsum('...x,...x->...', arm_a, arm_b))
        angles.append(np.arctan2(sin, cos))
    trans = np.stack(angles, -1) if angles else np.zeros(shape + (0,))
    motor = tau_tree @ link.G
    return JointLoads(
        hinge_names(robot),
        tuple(nd.joint for nd in nodes) + ('pin',) * len(cl),
        point,
        axis,
        force,
        moment,
        axial,
        radial,
        torque,
        bending,
        tuple(nodes[i].name for i, _, _ in tree.rods),
        rod_axial,
        tuple(_pin_name(link, c) for c in cl),
        trans,
        motor,
    )
