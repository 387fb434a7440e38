"""Pinocchio spanning-tree model of a body set, built programmatically from the robot YAML.

Pinocchio's MJCF parser keeps only the first ``<worldbody>`` child, so the model is assembled with
``addJoint``/``appendBodyToJoint`` from :func:`~pt1300_dynamics.core.linkage.build_linkage`
instead: one joint per tree hinge, welded bodies appended to their parent joint. The loops are cut
(Pinocchio's tree knows nothing of them); the closed-chain torques of the four motors are the
virtual-work projection

    tau = G^T rnea(q_all, qd_all, qdd_all),   q_all = G q, qd_all = G qd, qdd_all = G qdd,

exact because ``G = dq_all/dq`` spans the closures' null space: the cut joints' constraint forces
do no work on the admissible motions.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..core.kinematics import as_joint_array
from ..core.linkage import build_linkage, joint_positions

__all__ = [
    'PinocchioTree',
    'build_model',
    'inverse_dynamics',
    'tree_inverse_dynamics',
    'mass_matrix',
]


class PinocchioTree(NamedTuple):
    """A Pinocchio model of the tree and the linkage it came from (``q_all`` order = joints)."""

    model: object
    linkage: object


_CACHE = weakref.WeakKeyDictionary()


def build_model(robot, payload_mass=None):
    """Pinocchio model of ``robot``'s body set plus payload (cached per robot and payload mass).

    Returns
    -------
    PinocchioTree
        ``model.nq == model.nv == len(linkage.joints)``, joints in ``q_all`` order.
    """
    key = None if payload_mass is None else float(payload_mass)
    per_robot = _CACHE.setdefault(robot, {})
    if key not in per_robot:
        per_robot[key] = _build(build_linkage(robot, payload_mass))
    return per_robot[key]


def _build(link):
    model = pin.Model()
    model.name = 'pt1300_tree'
    model.gravity = pin.Motion(np.array([0.0, 0.0, -link.gravity]), np.zeros(3))
    support = {}  # node -> (joint id, placement of the node frame in that joint's frame)
    for i, n in enumerate(link.nodes):
        if n.parent < 0:
            parent_joint, parent_place = 0, pin.SE3.Identity()
        else:
            parent_joint, parent_place = support[n.parent]
        place = parent_place * pin.SE3(np.eye(3), n.offset)
        if n.joint == 'weld':
            support[i] = (parent_joint, place)
        else:
            jmodel = (
                pin.JointModelRevoluteUnaligned(np.array([0.0, -1.0, 0.0]))
                if n.joint == 'pitch'
                else pin.JointModelRZ()
            )
            jid = model.addJoint(parent_joint, jmodel, place, f'{n.name}_{n.joint}')
            support[i] = (jid, pin.SE3.Identity())
        if n.body is not None:
            jid, place = support[i]
            inertia = pin.Inertia(
                float(n.body.mass),
                np.asarray(n.body.com, dtype=float),
                np.asarray(n.body.inertia, dtype=float),
            )
            model.appendBodyToJoint(jid, inertia, place)
    if model.nv != len(link.joints):
        raise RuntimeError(f'Pinocchio tree has nv = {model.nv}, expected {len(link.joints)}')
    return PinocchioTree(model, link)


def tree_inverse_dynamics(tree, q_all, qd_all, qdd_all):
    """``rnea`` on the cut tree, rows of ``q_all`` etc. (..., n_joints) -> (..., n_joints)."""
    q_all, qd_all, qdd_all = np.broadcast_arrays(q_all, qd_all, qdd_all)
    data = tree.model.createData()
    flat = [np.ascontiguousarray(x.reshape(-1, x.shape[-1])) for x in (q_all, qd_all, qdd_all)]
    out = np.array([pin.rnea(tree.model, data, q, v, a).copy() for q, v, a in zip(*flat)])
    return out.reshape(q_all.shape)


def inverse_dynamics(robot, q, qd, qdd, payload_mass=None):
    """Closed-chain motor torques ``tau = G^T rnea(G q, G qd, G qdd)`` (N*m), shape (..., 4)."""
    q, qd, qdd = np.broadcast_arrays(
        as_joint_array(q), as_joint_array(qd, 'qd'), as_joint_array(qdd, 'qdd')
    )
    tree = build_model(robot, payload_mass)
    q_all, qd_all, qdd_all = joint_positions(tree.linkage, q, qd, qdd)
    return tree_inverse_dynamics(tree, q_all, qd_all, qdd_all) @ tree.linkage.G


def mass_matrix(robot, q, payload_mass=None):
    """Reduced mass matrix ``G^T crba(G q) G`` (kg*m^2), shape (4, 4) for one ``q`` (4,)."""
    tree = build_model(robot, payload_mass)
    data = tree.model.createData()
    M = pin.crba(tree.model, data, joint_positions(tree.linkage, as_joint_array(q)))
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    return tree.linkage.G.T @ M @ tree.linkage.G
