"""The physical linkage behind a body set: a spanning tree of hinges plus loop closures.

The Kane core never needs a joint tree: every body's frame is an explicit function of ``q``
(``origin = point + main_arm u(q2) + forearm u(q3)``, orientation by group). A multibody engine
does. This module derives one from the same :class:`~pt1300_dynamics.core.model.Body` data, with no
parameter typed twice:

- **Hinges.** A body hangs on an already placed body (its *parent*) when its own origin is a point
  fixed in the parent's frame. That is the case for a pitching parent of group ``main_arm`` when
  the two origins share ``point`` and the ``forearm`` coefficient, for a ``forearm`` parent when
  they share ``point`` and ``main_arm``, and for a level parent when they share both coefficients.
  The joint is a weld (same group), a pitch hinge about ``-e_t`` (pitching/level pairs) or a yaw
  hinge about the vertical (a ``tool`` body on a level one). Welds are preferred, then the first
  placed body in body-set order, so that the main arm carries the forearm and the gripper the
  payload. When nothing fits (the ``paper`` set has no turret and no wrist housing) a massless
  carrier is inserted.
- **Joint map.** Every tree joint angle is a difference of group angles (``main_arm``: q2,
  ``forearm``: q3, ``level``: 0; yaw ``tool``: q4; the waist: q1), so ``q_all = G q`` with a
  constant ``G`` (n_joints x 4) read off the groups; ``qd_all = G qd``, ``qdd_all = G qdd`` exactly.
- **Loops.** Two bodies that are not welded together close a loop where they share a point for
  every ``q`` (e.g. the drive link's far end is the forearm's rear end). Such points are solved for
  from the core's body kinematics; the ones the tree does not already enforce and that add a new
  constraint become closures (one per parallelogram).

The result is checked on build: the tree plus closures (plus the couplings a body set without a
levelling linkage implies) must have exactly the core's degrees of freedom, and ``G`` must span
the constraints' null space.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from .kinematics import as_joint_array
from .model import Robot

__all__ = [
    'Node',
    'Closure',
    'Linkage',
    'build_linkage',
    'build_single_motor_linkage',
    'node_frames',
    'tree_frames',
    'joint_positions',
    'motor_joints',
]

_TOL = 1e-9  # m: two points coincide / a coefficient is zero
_PITCH = {'main_arm': 1, 'forearm': 2}  # group -> the joint whose angle pitches it
_UNIT = np.eye(4)


@dataclass(frozen=True, eq=False)
class Node:
    """One rigid body of the tree.

    Attributes
    ----------
    name : str
        The YAML body name, or ``carrier_<k>`` for a massless carrier.
    body : Body or None
        The YAML body (``None`` for a carrier); its frame is the node frame.
    group : str
        Orientation group (``main_arm``, ``forearm``, ``level``, ``tool``).
    point, main_arm, forearm :
        The node frame origin, as for :class:`~pt1300_dynamics.core.model.Body`.
    parent : int
        Index of the parent node, ``-1`` for the world.
    joint : {'waist', 'pitch', 'yaw', 'weld'}
        Joint to the parent: ``waist`` and ``yaw`` turn about the vertical, ``pitch`` about the
        frame's ``-y`` (``-e_t``, positive = the group angle grows), ``weld`` is rigid.
    offset : ndarray, shape (3,)
        Node frame origin in the parent frame (m). At the zero joint angles every frame is the
        turret frame, so no rotation is needed.
    """

    name: str
    body: object
    group: str
    point: np.ndarray
    main_arm: float
    forearm: float
    parent: int
    joint: str
    offset: np.ndarray


@dataclass(frozen=True, eq=False)
class Closure:
    """A loop-closing point shared by two nodes: ``point_a`` (node ``a`` frame) == ``point_b``."""

    a: int
    point_a: np.ndarray
    b: int
    point_b: np.ndarray


@dataclass(frozen=True, eq=False)
class Linkage:
    """Spanning tree, joint map and closures of one body set (payload included).

    Attributes
    ----------
    nodes : tuple of Node
        Depth first: parents come before children and every subtree is contiguous.
    joints : tuple of int
        Nodes that carry a joint, in the order of ``q_all``.
    G : ndarray, shape (n_joints, 4)
        ``q_all = G q`` (constant).
    actuated : tuple of int
        For each of q1..q4 the index into ``joints`` of the joint driven by that motor (the first
        joint whose row of ``G`` is that unit vector), or ``-1`` if no joint is.
    closures : tuple of Closure
    couplings : tuple of (int, int, float)
        ``(k, j, c)``: tree joint ``k`` is held at ``c`` times motor ``j``'s joint, where the body
        set prescribes an orientation without a linkage (see :func:`_couplings`).
    gravity : float
        m/s^2, along ``-z``.
    """

    nodes: tuple
    joints: tuple
    G: np.ndarray
    actuated: tuple
    closures: tuple
    couplings: tuple
    gravity: float

    def joint_names(self) -> tuple[str, ...]:
        """Names of the tree joints, ``<node>_<joint type>``, in ``q_all`` order."""
        return tuple(f'{self.nodes[i].name}_{self.nodes[i].joint}' for i in self.joints)


def _pitch_vec(group):
    return _UNIT[_PITCH[group]] if group in _PITCH else np.zeros(4)


def _yaw_vec(group):
    return _UNIT[3] if group == 'tool' else np.zeros(4)


def _attachment(child, parent):
    """``(joint, offset)`` if ``child``'s origin is fixed in ``parent``'s frame, else ``None``."""
    dP = np.asarray(child['point']) - np.asarray(parent['point'])
    da = child['main_arm'] - parent['main_arm']
    db = child['forearm'] - parent['forearm']
    zero = lambda x: abs(x) < _TOL  # noqa: E731
    pg, cg = parent['group'], child['group']
    if pg == 'main_arm' and zero(dP[0]) and zero(dP[1]) and zero(db):
        offset = np.array([da, 0.0, 0.0])
    elif pg == 'forearm' and zero(dP[0]) and zero(dP[1]) and zero(da):
        offset = np.array([db, 0.0, 0.0])
    elif pg == 'level' and zero(da) and zero(db):
        offset = np.array([dP[0], 0.0, dP[1]])
    elif pg == 'tool' and zero(da) and zero(db) and zero(dP[0]):
        offset = np.array([0.0, 0.0, dP[1]])  # on the yaw axis only
    else:
        return None
    if cg == pg:
        return 'weld', offset
    if cg == 'tool':
        return ('yaw', offset) if pg == 'level' else None
    if pg == 'tool':
        return None
    return 'pitch', offset


def _spec(name, body=None, group=None, point=None, main_arm=None, forearm=None):
    if body is not None:
        return dict(
            name=name,
            body=body,
            group=body.orientation,
            point=np.asarray(body.point, dtype=float),
            main_arm=float(body.main_arm),
            forearm=float(body.forearm),
        )
    return dict(
        name=name,
        body=None,
        group=group,
        point=np.asarray(point, dtype=float),
        main_arm=float(main_arm),
        forearm=float(forearm),
    )


def build_linkage(robot: Robot, payload_mass: float | None = None) -> Linkage:
    """Spanning tree, ``G`` and closures of ``robot``'s body set plus its payload.

    Parameters
    ----------
    robot : Robot
    payload_mass : float, optional
        Overrides the payload mass (kg), as in :func:`pt1300_dynamics.inverse_dynamics`.

    Returns
    -------
    Linkage

    Raises
    ------
    ValueError
        A body cannot be attached by a single hinge, or the tree and its closures do not move
        with the core's four degrees of freedom.
    """
    specs = [_spec(b.name, b) for b in robot.all_bodies(payload_mass)]
    return _build_tree(robot, specs, single_motor=False)


def build_single_motor_linkage(robot: Robot) -> Linkage:
    """The tree of the robot description: every joint follows one motor, no payload, a flange.

    As :func:`build_linkage` with three differences, all for a URDF whose passive joints are
    ``<mimic>`` joints (a mimic joint follows exactly one joint):

    - a body hangs only on a parent whose hinge angle is ``+-`` one of q1..q4 (each row of ``G``
      is a signed unit vector, or zero for a weld); where no placed body fits, massless level
      carriers are inserted (e.g. the forearm hangs on the levelling plate, the drive link on a
      carrier at the crank end);
    - the payload is left out (it is a run-time parameter);
    - a massless ``tool`` node ``flange`` is added last, on the yaw axis ``d4`` above the TCP, so
      that joint 4 exists in every body set (it welds to a tool body there, else it is the yaw
      joint on the level body at the wrist).

    Parameters
    ----------
    robot : Robot

    Returns
    -------
    Linkage
        ``closures``, ``couplings`` and the degree-of-freedom check as for :func:`build_linkage`.

    Raises
    ------
    ValueError
        As :func:`build_linkage`, or a hinge that follows no single motor cannot be avoided.
    """
    pay = robot.payload
    flange = _spec(
        'flange',
        group='tool',
        point=pay.point + np.array([0.0, robot.geometry.d4]),
        main_arm=pay.main_arm,
        forearm=pay.forearm,
    )
    link = _build_tree(
        robot, [_spec(b.name, b) for b in robot.bodies], single_motor=True, extra=[flange]
    )
    bad = [
        name
        for name, row in zip(link.joint_names(), link.G)
        if np.count_nonzero(row) != 1 or abs(np.sum(row)) != 1.0
    ]
    if bad:
        raise ValueError(
            f'joints {bad} do not follow a single motor (G rows must be +-1 times a unit vector)'
        )
    return link


def _hinge_row(joint, group, parent_group):
    """The row of ``G`` of a ``joint`` of a ``group`` body on a ``parent_group`` one."""
    if joint == 'waist':
        return _UNIT[0]
    if joint == 'weld':
        return np.zeros(4)
    vec = _pitch_vec if joint == 'pitch' else _yaw_vec
    return vec(group) - vec(parent_group)


def _build_tree(robot, specs, single_motor, extra=()):
    """Place ``specs`` (then ``extra``) on hinges, carriers where needed; see the builders."""
    nodes = []

    def add(spec, parent, joint, offset):
        nodes.append(
            Node(
                spec['name'],
                spec['body'],
                spec['group'],
                spec['point'],
                spec['main_arm'],
                spec['forearm'],
                parent,
                joint,
                np.asarray(offset, dtype=float),
            )
        )
        return len(nodes) - 1

    # The turret frame turns with q1 about the vertical through the base origin.
    root = [
        s
        for s in specs
        if s['group'] == 'level'
        and s['main_arm'] == 0.0
        and s['forearm'] == 0.0
        and np.allclose(s['point'], 0.0, atol=_TOL)
    ]
    pending = list(specs)
    if root:
        add(root[0], -1, 'waist', np.zeros(3))
        pending = [s for s in pending if s is not root[0]]
    else:
        add(
            _spec('carrier_turret', group='level', point=[0.0, 0.0], main_arm=0.0, forearm=0.0),
            -1,
            'waist',
            np.zeros(3),
        )

    def find(spec):
        hits = [(i, _attachment(spec, vars(n))) for i, n in enumerate(nodes)]
        hits = [
            (i, h)
            for i, h in hits
            if h is not None
            and (
                not single_motor
                or np.count_nonzero(_hinge_row(h[0], spec['group'], nodes[i].group)) < 2
            )
        ]
        welds = [(i, h) for i, h in hits if h[0] == 'weld']
        return (welds or hits or [None])[0]

    def carrier(spec):
        """A massless level carrier that ``spec`` can hang on, placed (recursively) if needed."""
        a, b = spec['main_arm'], spec['forearm']
        for n in nodes:  # a pitching node with the right coefficient holds a level carrier
            if (n.group == 'forearm' and abs(n.main_arm - a) < _TOL) or (
                n.group == 'main_arm' and abs(n.forearm - b) < _TOL
            ):
                return _spec(
                    f'carrier_{len(nodes)}', group='level', point=n.point, main_arm=a, forearm=b
                )
        pitch = ('forearm', a, 0.0) if abs(b) > _TOL else ('main_arm', 0.0, 0.0)
        return _spec(
            f'carrier_{len(nodes)}',
            group=pitch[0],
            point=spec['point'],
            main_arm=pitch[1],
            forearm=pitch[2],
        )

    for batch in (pending, list(extra)):
        guard = 0
        while batch:
            for k, spec in enumerate(batch):
                hit = find(spec)
                if hit is not None:
                    add(spec, hit[0], *hit[1])
                    del batch[k]
                    break
            else:
                spec = batch[0]
                extra_node = carrier(spec)
                while find(extra_node) is None:  # the carrier itself needs a carrier
                    extra_node = carrier(extra_node)
                    guard += 1
                    if guard > 8:
                        raise ValueError(
                            f'body {spec["name"]!r}: no chain of hinges reaches its origin'
                        )
                hit = find(extra_node)
                add(extra_node, hit[0], *hit[1])

    nodes = _depth_first(nodes)
    joints = tuple(i for i, n in enumerate(nodes) if n.joint != 'weld')
    G = np.array(
        [
            _hinge_row(
                nodes[i].joint,
                nodes[i].group,
                nodes[nodes[i].parent].group if nodes[i].parent >= 0 else None,
            )
            for i in joints
        ]
    )
    actuated = []
    for j in range(4):
        hit = [k for k in range(len(joints)) if np.array_equal(G[k], _UNIT[j])]
        actuated.append(hit[0] if hit else -1)
    closures = _find_closures(nodes, joints, G)
    link = Linkage(tuple(nodes), joints, G, tuple(actuated), tuple(closures), (), robot.gravity)
    return replace(link, couplings=_couplings(link))


def _depth_first(nodes):
    """Reorder so that every subtree is contiguous (Pinocchio's crba/aba assume it)."""
    order = []

    def visit(i):
        order.append(i)
        for k, n in enumerate(nodes):
            if n.parent == i:
                visit(k)

    visit(0)
    new = {old: k for k, old in enumerate(order)}
    return [replace(nodes[i], parent=new.get(nodes[i].parent, -1)) for i in order]


# --------------------------------------------------------------------------------------------
# Kinematics of the node frames: from the core's definition (groups) and through the tree.
def _rot_y_neg(theta):
    """Rotation by ``theta`` about ``-y``: x -> u(theta), z -> w(theta) (the pitch frames)."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1] = c, -s, 1.0
    R[..., 2, 0], R[..., 2, 2] = s, c
    return R


def _rot_z(theta):
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0] = c, -s, s
    R[..., 1, 1], R[..., 2, 2] = c, 1.0
    return R


def node_frames(link: Linkage, q: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Node frames from the core's body definition: rotation (..., N, 3, 3), origin (..., N, 3).

    Base frame: turned by q1 about z, pitching groups by q2/q3 about ``-e_t``, tool by q4 about z.
    """
    q = as_joint_array(q)
    Rz1 = _rot_z(q[..., 0])
    Rs, orgs = [], []
    for n in link.nodes:
        if n.group in _PITCH:
            R = _rot_y_neg(q[..., _PITCH[n.group]])
        elif n.group == 'tool':
            R = _rot_z(q[..., 3])
        else:
            R = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
        r = n.point[0] + n.main_arm * np.cos(q[..., 1]) + n.forearm * np.cos(q[..., 2])
        z = n.point[1] + n.main_arm * np.sin(q[..., 1]) + n.forearm * np.sin(q[..., 2])
        org = np.stack([r, np.zeros_like(r), z], -1)
        Rs.append(Rz1 @ R)
        orgs.append(np.einsum('...ij,...j->...i', Rz1, org))
    return np.stack(Rs, -3), np.stack(orgs, -2)


def tree_frames(
    link: Linkage, q_all: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Node frames through the tree for any joint angles ``q_all`` (n_joints,), loops ignored.

    Returns rotation (N, 3, 3), origin (N, 3), and for each joint its world axis and point.
    """
    q_all = np.asarray(q_all, dtype=float)
    angle = dict(zip(link.joints, q_all))
    Rs, orgs, axes, points = [], [], [], []
    for i, n in enumerate(link.nodes):
        Rp, org_p = (np.eye(3), np.zeros(3)) if n.parent < 0 else (Rs[n.parent], orgs[n.parent])
        org = org_p + Rp @ n.offset
        if n.joint == 'pitch':
            R = Rp @ _rot_y_neg(angle[i])
            axes.append(Rp @ np.array([0.0, -1.0, 0.0]))
            points.append(org)
        elif n.joint in ('waist', 'yaw'):
            R = Rp @ _rot_z(angle[i])
            axes.append(Rp @ np.array([0.0, 0.0, 1.0]))
            points.append(org)
        else:
            R = Rp
        Rs.append(R)
        orgs.append(org)
    return np.array(Rs), np.array(orgs), np.array(axes), np.array(points)


def joint_positions(
    link: Linkage, q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None
) -> np.ndarray | tuple[np.ndarray, ...]:
    """Tree joint positions, velocities, accelerations from the actuated ones: ``x_all = G x``.

    Exact, since every passive angle is linear in ``q``. Returns an array (..., n_joints), or a
    tuple of them when ``qd``/``qdd`` are given.
    """
    out = [
        as_joint_array(x, name) @ link.G.T
        for x, name in ((q, 'q'), (qd, 'qd'), (qdd, 'qdd'))
        if x is not None
    ]
    return out[0] if len(out) == 1 else tuple(out)


def motor_joints(link: Linkage) -> tuple[int, ...]:
    """Index into ``q_all`` of the joint each motor drives, nearest the base (motors sit there).

    Of the joints turned by one motor alone (``G`` row a unit vector) the one nearest the base;
    ``-1`` where no joint is. :attr:`Linkage.actuated` takes the first such joint in tree order,
    which for q3 of the ``full`` set is the upper levelling rod's hinge on the plate: the same
    torques on a rigid chain, not the same loads, nor the same place for a drive train.
    """

    def depth(i):
        return 0 if i < 0 else 1 + depth(link.nodes[i].parent)

    out = []
    for j in range(4):
        hits = [k for k in range(len(link.joints)) if np.array_equal(link.G[k], np.eye(4)[j])]
        out.append(min(hits, key=lambda k: depth(link.joints[k])) if hits else -1)
    return tuple(out)


def _ancestors(link, i):
    out = []
    while i >= 0:
        out.append(i)
        i = link.nodes[i].parent
    return out


def _point_jacobian(link, frames, node, local):
    """World Jacobian (3, n_joints) of a point fixed in ``node`` w.r.t. the tree joints."""
    R, org, axes, points = frames
    X = org[node] + R[node] @ local
    J = np.zeros((3, len(link.joints)))
    index = {j: k for k, j in enumerate(link.joints)}
    for i in _ancestors(link, node):
        if i in index:
            J[:, index[i]] = np.cross(axes[index[i]], X - points[index[i]])
    return J


def _find_closures(nodes, joints, G):
    """Shared points of non-adjacent nodes that constrain the tree (greedy, rank-increasing)."""
    link = Linkage(tuple(nodes), joints, G, (), (), (), 0.0)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-1.5, 1.5, (6, 4))
    R, org = node_frames(link, qs)
    frames = tree_frames(link, link.G @ qs[0])
    found, rows = [], np.zeros((0, len(joints)))
    in_plane = [i for i, n in enumerate(nodes) if n.group != 'tool']
    for ia, a in enumerate(in_plane):
        for b in in_plane[ia + 1 :]:
            if nodes[b].parent == a or nodes[a].parent == b:
                continue
            # O_a + R_a p_a = O_b + R_b p_b for all q, p = (x, 0, z): least squares in 4 unknowns
            A = np.concatenate([R[:, a][:, :, [0, 2]], -R[:, b][:, :, [0, 2]]], -1).reshape(-1, 4)
            rhs = (org[:, b] - org[:, a]).reshape(-1)
            sol, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
            if rank < 4 or np.max(np.abs(A @ sol - rhs)) > _TOL:
                continue
            sol = np.where(np.abs(sol) < 1e-12, 0.0, sol)  # lstsq round-off on exact zeros
            pa = np.array([sol[0], 0.0, sol[1]])
            pb = np.array([sol[2], 0.0, sol[3]])
            J = _point_jacobian(link, frames, a, pa) - _point_jacobian(link, frames, b, pb)
            stacked = np.vstack([rows, J])
            if np.linalg.matrix_rank(stacked, tol=1e-9) > np.linalg.matrix_rank(rows, tol=1e-9):
                rows = stacked
                found.append(Closure(a, pa, b, pb))
    return found


def constraint_jacobian(link: Linkage, q: npt.ArrayLike) -> np.ndarray:
    """Stacked closure Jacobians (3 per closure, n_joints) at the core's configuration ``q``."""
    frames = tree_frames(link, link.G @ as_joint_array(q))
    rows = [
        _point_jacobian(link, frames, c.a, c.point_a)
        - _point_jacobian(link, frames, c.b, c.point_b)
        for c in link.closures
    ]
    return np.vstack(rows) if rows else np.zeros((0, len(link.joints)))


def _couplings(link):
    """Joint-to-motor couplings for degrees of freedom no loop removes.

    The ``paper`` set keeps its end effector level without a levelling linkage: the core simply
    prescribes the orientation. Such a joint ``k`` (``G[k] = c e_j``) gets the ideal coupling
    ``q_all[k] = c q_all[actuated[j]]``, as the core assumes. Returns ``((k, j, c), ...)``.
    """
    q = np.array([0.3, 1.1, -0.4, 0.7])
    rows = constraint_jacobian(link, q)
    rank = np.linalg.matrix_rank(rows, tol=1e-9) if len(rows) else 0
    out = []
    for k in range(len(link.joints)):
        nz = np.flatnonzero(np.abs(link.G[k]) > 0.0)
        if len(nz) != 1 or link.actuated[nz[0]] in (-1, k):
            continue
        j = int(nz[0])
        row = np.zeros((1, len(link.joints)))
        row[0, k], row[0, link.actuated[j]] = 1.0, -link.G[k, j]
        stacked = np.vstack([rows, row])
        if np.linalg.matrix_rank(stacked, tol=1e-9) > rank:
            rows, rank = stacked, rank + 1
            out.append((k, j, float(link.G[k, j])))
    dof = len(link.joints) - rank
    want = np.linalg.matrix_rank(link.G)
    if dof != want or (len(rows) and np.max(np.abs(rows @ link.G)) > 1e-9):
        raise ValueError(
            f"the body set's hinge tree with {len(link.closures)} loop closure(s) "
            f'and {len(out)} coupling(s) has {dof} degrees of freedom, expected '
            f"{want} (the core's)"
        )
    return tuple(out)
