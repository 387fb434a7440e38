"""A MuJoCo virtual prototype generated from the robot YAML, loops closed by equality constraints.

The MJCF is written from :func:`~pt1300_dynamics.core.linkage.build_linkage`: one MuJoCo body
per YAML body (same mass, COM, inertia; frames as the YAML header defines them), a hinge wherever
the linkage has one, and an ``<equality><connect>`` between two sites for every loop closure
(the forearm-drive parallelogram and, in the ``full`` set, both levelling parallelograms).
Contacts are off and there are no geoms: only the rigid-body dynamics is compared.

Inverse dynamics on a loop. ``mj_inverse`` returns the generalized forces of *all* tree joints,
passive ones included, plus the constraint forces its soft-constraint model derives from the
accelerations. The torques the four motors of the closed chain must supply are the virtual-work
projection on the admissible motions ``qd_all = G qd``:

    tau = G^T qfrc_inverse,

in which the loop-closure forces drop out (``J_loop G = 0``). Reading ``qfrc_inverse`` at the
motor joints directly ignores the loads the passive joints pass round the loops; see
:func:`direct_inverse_dynamics`.

MuJoCo refuses moving bodies whose mass or principal inertia is below ``mjMINVAL`` (1e-15): a
massless carrier (the ``paper`` set's turret and wrist) or a point mass on its own hinge (the
``paper`` end effector's carrier, a point payload on the yaw joint). Those bodies get
``EPS_INERTIA`` = 1e-12 (kg, kg*m^2) added; the change in torque is of that order (far below the
1e-9 goals). The ``full`` set with its payload welded to the gripper needs none.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import mujoco
import numpy as np

from ..core.drive import require_drive
from ..core.kinematics import as_joint_array
from ..core.linkage import build_linkage, joint_positions, motor_joints

__all__ = [
    'EPS_INERTIA',
    'TOOL_SITE',
    'MujocoPrototype',
    'ForwardSim',
    'mjcf',
    'build_model',
    'loop_sites',
    'inverse_dynamics',
    'direct_inverse_dynamics',
    'mass_matrix',
    'simulate_move',
    'ConstraintLoads',
    'constraint_loads',
]

EPS_INERTIA = 1e-12
TOOL_SITE = 'tool0'  # the TCP, as the URDF names it
_MJMINVAL = 1e-15


class MujocoPrototype(NamedTuple):
    """A compiled prototype: the MuJoCo model, its linkage and the map to ``q_all`` order.

    ``qpos[qpos_index] = q_all`` and ``qvel[dof_index] = qd_all``; ``regularized`` names the bodies
    that received ``EPS_INERTIA``.
    """

    model: object
    linkage: object
    qpos_index: np.ndarray
    dof_index: np.ndarray
    regularized: tuple
    xml: str


def _f(x):
    return repr(float(x))


def _vec(v):
    return ' '.join(_f(x) for x in v)


def mjcf(
    robot,
    payload_mass=None,
    timestep=1e-4,
    solref=None,
    solimp=(0.9999, 0.9999, 0.001),
    integrator='Euler',
    drive=False,
):
    """MJCF text of the prototype.

    Every model has a site ``tool0`` (:data:`TOOL_SITE`) at the TCP: the payload body's origin.

    Parameters
    ----------
    robot : Robot
    payload_mass : float, optional
        Overrides the payload mass (kg).
    timestep : float
        Simulation step, s.
    solref : (float, float), optional
        Loop-closure ``(timeconst, dampratio)``; default ``(2 timestep, 1)``, the stiffest MuJoCo
        integrates stably.
    solimp : tuple
        Loop-closure impedance; 0.9999 is the stiffest MuJoCo allows (its mjMAXIMP).
    integrator : {'Euler', 'implicitfast', 'implicit', 'RK4'}
        MuJoCo's integrator.
    drive : bool
        Write the robot's drive train on the motor joints (:func:`motor_joints`, nearest the
        base): ``armature`` = ``N^2 J_m`` (the rotor inertia seen at the joint), ``damping`` =
        viscous friction and ``frictionloss`` = Coulomb friction, MuJoCo's dry-friction
        constraint (it holds a joint at rest below the breakaway torque), as stiff as the loops
        (``solreffriction``/``solimpfriction`` = ``solref``/``solimp``).

    Returns
    -------
    xml : str
    regularized : tuple of str
        Bodies given ``EPS_INERTIA`` (see the module docstring).
    """
    link = build_linkage(robot, payload_mass)
    solref = (2.0 * timestep, 1.0) if solref is None else solref
    if solref[0] < 2.0 * timestep:
        raise ValueError(
            f'solref timeconst {solref[0]} s is below 2 * timestep = '
            f'{2.0 * timestep} s: MuJoCo would not resolve the loop constraints'
        )
    children = {i: [] for i in range(len(link.nodes))}
    for i, n in enumerate(link.nodes):
        if n.parent >= 0:
            children[n.parent].append(i)
    sites = {i: [] for i in range(len(link.nodes))}
    equality = []
    for k, c in enumerate(link.closures):
        na, nb = link.nodes[c.a].name, link.nodes[c.b].name
        sites[c.a].append((f'loop{k}_{na}', c.point_a))
        sites[c.b].append((f'loop{k}_{nb}', c.point_b))
        equality.append(
            f'<connect name="loop{k}_{na}_{nb}" site1="loop{k}_{na}" '
            f'site2="loop{k}_{nb}" solref="{_vec(solref)}" solimp="{_vec(solimp)}"/>'
        )
    names = link.joint_names()
    for k, j, c in link.couplings:
        equality.append(
            f'<joint name="couple_{names[k]}" joint1="{names[k]}" '
            f'joint2="{names[link.actuated[j]]}" polycoef="0 {_f(c)} 0 0 0" '
            f'solref="{_vec(solref)}" solimp="{_vec(solimp)}"/>'
        )
    regularized = []
    joint_extra = {}
    if drive:
        d = require_drive(robot)
        for j, k in enumerate(motor_joints(link)):
            if k < 0:
                raise ValueError(f'motor {j + 1} drives no joint of the linkage: no drive train')
            joint_extra[link.joints[k]] = (
                f' armature="{_f(d.gear_ratio[j] ** 2 * d.rotor_inertia[j])}"'
                f' damping="{_f(d.viscous[j])}" frictionloss="{_f(d.coulomb[j])}"'
                f' solreffriction="{_vec(solref)}" solimpfriction="{_vec(solimp)}"'
            )

    def body_xml(i, indent):
        n = link.nodes[i]
        pad = ' ' * indent
        lines = [f'{pad}<body name="{n.name}" pos="{_vec(n.offset)}">']
        if n.joint != 'weld':
            axis = '0 -1 0' if n.joint == 'pitch' else '0 0 1'
            lines.append(
                f'{pad}  <joint name="{n.name}_{n.joint}" type="hinge" axis="{axis}"'
                f'{joint_extra.get(i, "")}/>'
            )
        mass = 0.0 if n.body is None else float(n.body.mass)
        com = np.zeros(3) if n.body is None else np.asarray(n.body.com, dtype=float)
        inertia = np.zeros((3, 3)) if n.body is None else np.asarray(n.body.inertia, dtype=float)
        if n.joint != 'weld':
            eig = np.linalg.eigvalsh(inertia)
            if mass < 1e3 * _MJMINVAL or eig[0] < 1e3 * _MJMINVAL:
                regularized.append(n.name)
                mass += EPS_INERTIA if mass < 1e3 * _MJMINVAL else 0.0
                inertia = inertia + EPS_INERTIA * np.eye(3)
        if mass > 0.0 or np.any(inertia != 0.0):
            full = [
                inertia[0, 0],
                inertia[1, 1],
                inertia[2, 2],
                inertia[0, 1],
                inertia[0, 2],
                inertia[1, 2],
            ]
            lines.append(
                f'{pad}  <inertial pos="{_vec(com)}" mass="{_f(mass)}" '
                + (
                    f'fullinertia="{_vec(full)}"/>'
                    if np.any(inertia != 0.0)
                    else 'diaginertia="0 0 0"/>'
                )
            )
        for name, p in sites[i]:
            lines.append(f'{pad}  <site name="{name}" pos="{_vec(p)}" size="0.02"/>')
        if n.name == robot.payload.name:  # the payload's frame is the tool frame
            lines.append(f'{pad}  <site name="{TOOL_SITE}" pos="0 0 0" size="0.02"/>')
        for k in children[i]:
            lines.extend(body_xml(k, indent + 2))
        lines.append(f'{pad}</body>')
        return lines

    body = '\n'.join(body_xml(0, 4))
    eq = '\n'.join('    ' + e for e in equality)
    xml = f"""<mujoco model="{robot.name}_{robot.model}">
  <!-- Generated by pt1300_dynamics.validation.mujoco_model from {robot.source}; do not edit. -->
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="0 0 {_f(-robot.gravity)}">
    <flag contact="disable"/>
  </option>
  <worldbody>
{body}
  </worldbody>
  <equality>
{eq}
  </equality>
</mujoco>
"""
    return xml, tuple(regularized)


def loop_sites(model, link):
    """MuJoCo site ids ``(a, b)`` of each loop closure of ``link``: coincident when it is closed."""
    return [
        (
            model.site(f'loop{k}_{link.nodes[c.a].name}').id,
            model.site(f'loop{k}_{link.nodes[c.b].name}').id,
        )
        for k, c in enumerate(link.closures)
    ]


_CACHE = weakref.WeakKeyDictionary()


def build_model(robot, payload_mass=None, timestep=1e-4, **kwargs):
    """Compile the prototype (cached per robot and arguments).

    Returns
    -------
    MujocoPrototype
    """
    key = (
        None if payload_mass is None else float(payload_mass),
        float(timestep),
        tuple(sorted(kwargs.items())),
    )
    per_robot = _CACHE.setdefault(robot, {})
    if key not in per_robot:
        xml, regularized = mjcf(robot, payload_mass, timestep, **kwargs)
        model = mujoco.MjModel.from_xml_string(xml)
        link = build_linkage(robot, payload_mass)
        names = link.joint_names()
        qpos = np.array([model.joint(nm).qposadr[0] for nm in names])
        dof = np.array([model.joint(nm).dofadr[0] for nm in names])
        if model.nv != len(names):
            raise RuntimeError(f'MuJoCo model has nv = {model.nv}, expected {len(names)}')
        per_robot[key] = MujocoPrototype(model, link, qpos, dof, regularized, xml)
    return per_robot[key]


def _rows(q, qd, qdd):
    q, qd, qdd = np.broadcast_arrays(
        as_joint_array(q), as_joint_array(qd, 'qd'), as_joint_array(qdd, 'qdd')
    )
    return q.shape[:-1], q.reshape(-1, 4), qd.reshape(-1, 4), qdd.reshape(-1, 4)


def _qfrc_inverse(proto, q, qd, qdd):
    """``qfrc_inverse`` in ``q_all`` order for rows of core states (n, 4) -> (n, n_joints)."""
    m = proto.model
    d = mujoco.MjData(m)
    q_all, qd_all, qdd_all = joint_positions(proto.linkage, q, qd, qdd)
    out = np.empty_like(q_all)
    for k in range(len(q_all)):
        d.qpos[proto.qpos_index] = q_all[k]
        d.qvel[proto.dof_index] = qd_all[k]
        d.qacc[proto.dof_index] = qdd_all[k]
        mujoco.mj_inverse(m, d)
        out[k] = d.qfrc_inverse[proto.dof_index]
    return out


def inverse_dynamics(robot, q, qd, qdd, payload_mass=None):
    """Closed-chain motor torques ``tau = G^T qfrc_inverse`` (N*m), shape (..., 4).

    The passive joints' positions, velocities and accelerations are ``G q``, ``G qd``,
    ``G qdd``: the loop-closure kinematics, exact (no finite differences).
    """
    proto = build_model(robot, payload_mass)
    shape, q, qd, qdd = _rows(q, qd, qdd)
    return (_qfrc_inverse(proto, q, qd, qdd) @ proto.linkage.G).reshape(shape + (4,))


def direct_inverse_dynamics(robot, q, qd, qdd, payload_mass=None):
    """``qfrc_inverse`` read at the four motor joints, without the projection (N*m), (..., 4).

    What a reader of MuJoCo's inverse dynamics gets on a closed chain without ``G``: it leaves out
    the torques the passive joints would need, which the loops in fact route to the motors.
    Joints without a motor joint (``actuated == -1``) read 0.
    """
    proto = build_model(robot, payload_mass)
    shape, q, qd, qdd = _rows(q, qd, qdd)
    full = _qfrc_inverse(proto, q, qd, qdd)
    act = np.array(proto.linkage.actuated)
    out = np.where(act >= 0, full[:, np.maximum(act, 0)], 0.0)
    return out.reshape(shape + (4,))


def mass_matrix(robot, q, payload_mass=None):
    """Reduced mass matrix ``G^T M_all G`` from ``mj_fullM`` (kg*m^2), (4, 4) for ``q`` (4,)."""
    proto = build_model(robot, payload_mass)
    m = proto.model
    d = mujoco.MjData(m)
    d.qpos[proto.qpos_index] = joint_positions(proto.linkage, as_joint_array(q))
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)  # MuJoCo 4: mj_fullM(m, d, dst), the sparse qM is now d.M
    idx = proto.dof_index
    return proto.linkage.G.T @ M[np.ix_(idx, idx)] @ proto.linkage.G


class ForwardSim(NamedTuple):
    """A forward simulation of the prototype along a planned move (rows = time steps).

    ``q`` is the motor joints' measured position (rad), ``tau_ff`` the Kane feedforward,
    ``tau_applied`` feedforward plus PD (N*m), ``loop_error`` the largest loop-closure gap (m).
    """

    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray
    tau_ff: np.ndarray
    tau_applied: np.ndarray
    loop_error: np.ndarray

    @property
    def tracking_error(self):
        """Largest ``|q - q_ref|`` over joints and time, rad."""
        return float(np.max(np.abs(self.q - self.q_ref)))

    @property
    def torque_error(self):
        """Largest per-sample ``|tau_applied - tau_ff|_inf / |tau_ff|_inf``."""
        num = np.max(np.abs(self.tau_applied - self.tau_ff), axis=-1)
        return float(np.max(num / np.max(np.abs(self.tau_ff), axis=-1)))


def simulate_move(
    robot,
    trajectory,
    payload_mass=None,
    bandwidth=150.0,
    damping_ratio=1.0,
    tau_ff=None,
    settle=0.05,
    solimp=(0.9999, 0.9999, 0.001),
):
    """Drive the prototype along ``trajectory`` with the Kane feedforward plus a stiff PD.

    The motors act on the motor joints of the linkage (``qfrc_applied``); every other joint moves
    only as the loop constraints make it. Integration is MuJoCo's Euler scheme with the
    trajectory's (uniform) sample spacing as the time step.

    Parameters
    ----------
    trajectory : Trajectory
        Reference, e.g. from :func:`pt1300_dynamics.plan_linear_move`; uniform ``t``.
    bandwidth : float
        PD natural frequency, rad/s: ``Kp = w^2 M_jj``, ``Kd = 2 zeta w M_jj`` with ``M`` the Kane
        mass matrix at the start.
    tau_ff : ndarray (n, 4), optional
        Feedforward; default the Kane inverse dynamics of the reference.
    settle : float
        Seconds held at the start pose (same controller) before ``t = 0``, so that the soft loops
        take up the static load as a real linkage would before the move starts.
    solimp : tuple
        Loop-closure impedance, see :func:`mjcf`.

    Returns
    -------
    ForwardSim
    """
    from ..core.dynamics import inverse_dynamics as kane
    from ..core.dynamics import mass_matrix as kane_mass

    t = np.asarray(trajectory.t, dtype=float)
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12):
        raise ValueError('trajectory samples must be uniform in time')
    proto = build_model(robot, payload_mass, timestep=dt, solimp=tuple(solimp))
    link = proto.linkage
    if min(link.actuated) < 0:
        raise ValueError('every motor needs a joint in the linkage to be simulated')
    m = proto.model
    d = mujoco.MjData(m)
    q_ref, qd_ref = trajectory.q, trajectory.qd
    ff = (
        kane(robot, q_ref, qd_ref, trajectory.qdd, payload_mass).total
        if tau_ff is None
        else np.asarray(tau_ff, dtype=float)
    )
    Mjj = np.diagonal(kane_mass(robot, q_ref[0], payload_mass)).copy()
    kp, kd = bandwidth**2 * Mjj, 2.0 * damping_ratio * bandwidth * Mjj
    motor = proto.dof_index[np.array(link.actuated)]
    motor_q = proto.qpos_index[np.array(link.actuated)]
    d.qpos[proto.qpos_index] = joint_positions(link, q_ref[0])
    d.qvel[proto.dof_index] = joint_positions(link, qd_ref[0])
    mujoco.mj_forward(m, d)
    site_pairs = loop_sites(m, link)
    n = len(t)
    n_settle = int(round(settle / dt))
    q_meas = np.empty((n, 4))
    applied = np.empty((n, 4))
    gap = np.empty(n)
    for k in range(-n_settle, n):
        i = max(k, 0)
        q_now = d.qpos[motor_q]
        tau = ff[i] + kp * (q_ref[i] - q_now) + kd * (qd_ref[i] - d.qvel[motor])
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[motor] = tau
        if k < 0:
            mujoco.mj_step(m, d)
            continue
        q_meas[k] = q_now
        applied[k] = tau
        gap[k] = max(
            (np.linalg.norm(d.site_xpos[a] - d.site_xpos[b]) for a, b in site_pairs), default=0.0
        )
        if k < n - 1:
            mujoco.mj_step(m, d)
    return ForwardSim(t, q_meas, q_ref, ff, applied, gap)


class ConstraintLoads(NamedTuple):
    """Constraint forces of the prototype, MuJoCo's own computation (base axes, SI units).

    ``body_names`` are the MuJoCo bodies (the linkage nodes); ``force``/``moment`` (n, B, 3) the
    wrench each body's parent exerts on it (``cfrc_int``), the moment about the body origin (its
    hinge point). ``equality_names`` are the ``connect`` and joint-coupling equalities;
    ``multiplier`` (n, E, 3) the force on ``site1``'s body at the connect point (a coupling's
    torque in component 0, zeros after).
    """

    body_names: tuple
    force: np.ndarray
    moment: np.ndarray
    equality_names: tuple
    multiplier: np.ndarray


def constraint_loads(robot, q, qd, qdd, motors, payload_mass=None):
    """Hinge reactions and loop-closure forces from MuJoCo, for rows of states (n, 4).

    ``mj_inverse`` with soft constraints does not return the physical multipliers of a rigid
    loop, so MuJoCo's pieces are assembled as the rigid closed chain needs them:

    1. tree inverse dynamics with the equalities disabled: ``qfrc_inverse`` of the cut loops;
    2. the equalities' constraint Jacobian ``efc_J`` (dense) at the same state;
    3. the multipliers from the passive joints, which carry no torque:
       ``efc_J[:, passive]^T lambda = qfrc_inverse[passive]``; the minimum-norm solution leaves
       the rows MuJoCo's Jacobian cannot see (forces along the parallel hinge axes) at zero;
    4. the connect forces applied as ``xfrc_applied`` on both bodies, then
       ``mj_rnePostConstraint`` for ``cfrc_int`` (about the subtree COM, moved to the hinge).

    Parameters
    ----------
    motors : sequence of str
        Names of the MuJoCo joints driven by motors (the rest are passive).
    """
    proto = build_model(robot, payload_mass)
    m = mujoco.MjModel.from_xml_string(proto.xml)  # own copy: options are changed below
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    d = mujoco.MjData(m)
    link = proto.linkage
    q = np.atleast_2d(as_joint_array(q))
    q, qd, qdd = np.broadcast_arrays(q, as_joint_array(qd, 'qd'), as_joint_array(qdd, 'qdd'))
    q_all, qd_all, qdd_all = joint_positions(link, q, qd, qdd)
    motor_dof = {int(m.joint(name).dofadr[0]) for name in motors}
    passive = np.array([k for k in range(m.nv) if k not in motor_dof])
    eq_names = tuple(m.equality(k).name for k in range(m.neq))
    is_connect = [m.eq_type[k] == mujoco.mjtEq.mjEQ_CONNECT for k in range(m.neq)]
    site1 = [int(m.eq_obj1id[k]) for k in range(m.neq)]
    site2 = [int(m.eq_obj2id[k]) for k in range(m.neq)]
    n, nb = len(q_all), m.nbody - 1
    force, moment = np.zeros((n, nb, 3)), np.zeros((n, nb, 3))
    mult = np.zeros((n, m.neq, 3))
    equality_bit = int(mujoco.mjtDisableBit.mjDSBL_EQUALITY)
    for i in range(n):
        d.qpos[proto.qpos_index] = q_all[i]
        d.qvel[proto.dof_index] = qd_all[i]
        d.qacc[proto.dof_index] = qdd_all[i]
        m.opt.disableflags &= ~equality_bit
        mujoco.mj_fwdPosition(m, d)
        J = d.efc_J[: d.nefc * m.nv].reshape(d.nefc, m.nv).copy()
        rows = [
            np.flatnonzero(
                (d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                & (d.efc_id[: d.nefc] == k)
            )
            for k in range(m.neq)
        ]
        m.opt.disableflags |= equality_bit
        mujoco.mj_inverse(m, d)
        tree = d.qfrc_inverse.copy()
        order = np.concatenate(rows)
        lam = np.linalg.lstsq(J[order][:, passive].T, tree[passive], rcond=None)[0]
        d.xfrc_applied[:] = 0.0
        start = 0
        for k in range(m.neq):
            size = len(rows[k])
            mult[i, k, :size] = lam[start : start + size]
            start += size
            if is_connect[k]:
                f = mult[i, k]
                for site, sign in ((site1[k], 1.0), (site2[k], -1.0)):
                    body = m.site_bodyid[site]
                    d.xfrc_applied[body, :3] += sign * f
                    d.xfrc_applied[body, 3:] += np.cross(
                        d.site_xpos[site] - d.xipos[body], sign * f
                    )
        mujoco.mj_rnePostConstraint(m, d)
        for b in range(1, m.nbody):
            ref = d.subtree_com[m.body_rootid[b]]
            torque, f = d.cfrc_int[b, :3], d.cfrc_int[b, 3:]
            force[i, b - 1] = f
            moment[i, b - 1] = torque + np.cross(ref - d.xpos[b], f)
    m.opt.disableflags &= ~equality_bit
    names = tuple(m.body(b).name for b in range(1, m.nbody))
    return ConstraintLoads(names, force, moment, eq_names, mult)
