"""The robot description (URDF) of a body set, generated from the robot YAML.

The URDF is the hinge tree of :func:`~pt1300_dynamics.core.linkage.build_single_motor_linkage`: one
link per YAML body (its mass, COM and inertia), massless level carriers where the linkage needs
them, ``base_link`` at the root, a massless ``flange`` and a fixed ``tool0`` at the TCP. Every
tree joint turns by ``+-`` one motor angle, so the four actuated joints take the YAML's
``joints.names`` and every passive joint is a ``<mimic>`` of one of them (multiplier ``+-1``,
offset 0: at zero joint angles every frame is the turret frame). The loops need no joints of
their own (URDF has none): the mimics already hold every link where the closed chain puts it, so
``robot_state_publisher`` moves every link right and Pinocchio's mimic parser (which projects the
mimic joints with ``G^T``) reproduces the closed-chain inverse dynamics.

Frames (ROS-Industrial style):

- ``base_link``: the base frame (z up, on the waist axis at the height reference of ``d0``).
- one link per YAML body and carrier: the body frame of docs/MODEL.md (pitching bodies
  ``x = u(q)``, ``y = e_t``; level bodies ``x = e_r``; tool bodies yawed by q4), so ``<inertial>``
  is the YAML's ``com`` and ``inertia`` as written. Pitch joints turn about ``-y`` (``0 -1 0``),
  the waist and the wrist about ``z``.
- ``flange``: on the yaw axis ``d4`` above the TCP, ``x`` out of the flange (down),
  ``z = e_r`` turned by the yaw: the tool frame times ``Ry(pi/2)``.
- ``tool0``: at the TCP of :func:`~pt1300_dynamics.core.kinematics.forward_kinematics`, ``z`` out of
  the flange (down): rotation ``Rz(q1 + q4) @ Ry(pi)``, i.e. ``x = -e_r(yaw)``, ``y = e_t(yaw)``,
  ``z = -e_z``; ``flange -> tool0`` is ``rpy = 0 pi/2 0`` as in ROS-I.

Joint names: actuated ``joints.names`` (q3 the absolute forearm angle, as the node reads and
publishes); a mimic of motor joint ``J`` on child link ``L`` is ``J_mimic_L``; fixed joints are
``parent-child``. urdfdom visits a link's child joints in name order and Pinocchio needs a
mimicked joint parsed before its mimics: prefixing a mimic with its master's name puts it after
the master's own subtree when the master hangs on the same link; :func:`robot_urdf` checks the
order for any YAML and refuses one it cannot serve.

Limits: actuated joints carry ``joints.position_lower/upper``, ``velocity`` and ``effort``; a
mimic joint (robot_state_publisher ignores its limits, urdfdom requires a ``<limit>`` on a
revolute joint) carries its master's range times the multiplier and its master's velocity and
effort.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .kinematics import inverse_kinematics
from .linkage import build_single_motor_linkage
from .model import Robot

__all__ = [
    'robot_urdf',
    'urdf_tree',
    'ros2_control_element',
    'FLANGE_ROTATION',
    'TOOL0_ROTATION',
    'MOCK_HARDWARE',
    'START_POSE',
]

#: Rotation of the ``flange`` link in the tool frame (``Rz(q1 + q4)``): ``Ry(pi/2)``, x down.
FLANGE_ROTATION = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: Rotation of ``tool0`` in the tool frame: ``Ry(pi)``, z down (out of the flange).
TOOL0_ROTATION = np.diag([-1.0, 1.0, -1.0])
#: ros2_control's mock hardware: commands copied to states, no dynamics (a placeholder).
MOCK_HARDWARE = 'mock_components/GenericSystem'
#: The paper's start pose ``[x, y, z, yaw]`` (m, rad): the mock hardware's initial positions.
START_POSE = (1.8, 0.0, 0.8, 0.0)
_AXIS = {'waist': (0.0, 0.0, 1.0), 'yaw': (0.0, 0.0, 1.0), 'pitch': (0.0, -1.0, 0.0)}


def urdf_tree(robot: Robot) -> list:
    """The joints of the robot description, in the order a URDF parser visits them.

    Parameters
    ----------
    robot : Robot

    Returns
    -------
    list of dict
        One per URDF joint: ``name``, ``type`` (``revolute`` or ``fixed``), ``parent`` and
        ``child`` link names, ``xyz`` (m, in the parent link frame), ``rotation`` (3, 3) of the
        child link frame in the parent's, ``axis`` (3,) in the child frame, ``motor`` (index
        0..3 of the motor the joint follows, ``None`` if fixed), ``multiplier`` (+-1),
        ``mimic`` (name of the joint it follows, ``None`` for actuated and fixed joints), and
        for bodies ``body`` (the YAML :class:`~pt1300_dynamics.core.model.Body`, else ``None``).

    Raises
    ------
    ValueError
        A mimic joint would be parsed before the joint it follows (name order), or a motor has
        no joint of its own.
    """
    link = build_single_motor_linkage(robot)
    if -1 in link.actuated:
        raise ValueError(
            f'expected a joint per motor, got none for {robot.joint_names[link.actuated.index(-1)]}'
        )
    row = dict(zip(link.joints, link.G))
    actuated = {link.joints[k]: j for j, k in enumerate(link.actuated)}
    rotation = [np.eye(3)] * len(link.nodes)
    rotation[[n.name for n in link.nodes].index('flange')] = FLANGE_ROTATION
    joints = []
    for i, n in enumerate(link.nodes):
        parent = 'base_link' if n.parent < 0 else link.nodes[n.parent].name
        Rp = np.eye(3) if n.parent < 0 else rotation[n.parent]
        entry = dict(
            parent=parent,
            child=n.name,
            xyz=Rp.T @ n.offset,
            rotation=Rp.T @ rotation[i],
            body=n.body,
            mimic=None,
            motor=None,
            multiplier=1.0,
            axis=np.zeros(3),
        )
        if n.joint == 'weld':
            entry.update(name=f'{parent}-{n.name}', type='fixed')
        else:
            j = int(np.flatnonzero(row[i])[0])
            master = robot.joint_names[j]
            entry.update(
                type='revolute',
                motor=j,
                multiplier=float(row[i][j]),
                axis=rotation[i].T @ np.array(_AXIS[n.joint]),
            )
            if actuated.get(i) == j:
                entry.update(name=master)
            else:
                entry.update(name=f'{master}_mimic_{n.name}', mimic=master)
        joints.append(entry)
    joints.append(
        dict(
            name='flange-tool0',
            type='fixed',
            parent='flange',
            child='tool0',
            xyz=FLANGE_ROTATION.T @ np.array([0.0, 0.0, -robot.geometry.d4]),
            rotation=FLANGE_ROTATION.T @ TOOL0_ROTATION,
            body=None,
            mimic=None,
            motor=None,
            multiplier=1.0,
            axis=np.zeros(3),
        )
    )
    order = _parse_order(joints)
    seen = set()
    for e in order:
        if e['mimic'] is not None and e['mimic'] not in seen:
            raise ValueError(
                f'joint {e["name"]!r} mimics {e["mimic"]!r}, which a URDF parser '
                'visits after it (child joints are visited in name order): expected '
                'the mimicked joint first; rename the joints in joints.names'
            )
        seen.add(e['name'])
    return order


def _parse_order(joints):
    """Depth first from ``base_link``, each link's child joints in name order (urdfdom's)."""
    out = []

    def visit(link_name):
        for e in sorted((e for e in joints if e['parent'] == link_name), key=lambda e: e['name']):
            out.append(e)
            visit(e['child'])

    visit('base_link')
    return out


def _num(x):
    """Shortest round-trip text of a float, no negative zero."""
    return repr(float(x) + 0.0)


def _nums(values):
    return ' '.join(_num(v) for v in values)


def _rpy(R):
    """URDF roll-pitch-yaw (``R = Rz(y) Ry(p) Rx(r)``) of a rotation matrix, rad."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # pitch = +-pi/2: roll and yaw share one axis
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _origin(parent, xyz, R):
    ET.SubElement(parent, 'origin', xyz=_nums(xyz), rpy=_nums(_rpy(R)))


def ros2_control_element(
    robot: Robot,
    hardware_plugin: str = MOCK_HARDWARE,
    initial_positions: Sequence[float] | None = None,
) -> ET.Element:
    """The URDF's ``<ros2_control>`` block: the joints as JTC with ``[effort]`` needs them.

    Per joint a command interface ``effort`` bounded by the joint's effort limit, state
    interfaces ``position`` (with its initial value), ``velocity`` and ``effort`` (the measured
    joint torque, which joint_state_broadcaster publishes for identification and monitoring).

    Parameters
    ----------
    robot : Robot
    hardware_plugin : str
        The hardware interface plugin (default the mock hardware; on a cell, the robot's).
    initial_positions : sequence of 4 floats, optional
        rad; default the IK of :data:`START_POSE`.
    """
    if initial_positions is None:
        ik = inverse_kinematics(robot, START_POSE)
        if not ik.success:
            raise ValueError(f'the start pose {START_POSE} is out of reach: {ik.reason}')
        initial_positions = ik.q
    q0 = [float(x) for x in initial_positions]
    if len(q0) != len(robot.joint_names):
        raise ValueError(f'expected {len(robot.joint_names)} initial positions, got {len(q0)}')
    lim = robot.limits
    block = ET.Element('ros2_control', name=robot.name, type='system')
    hardware = ET.SubElement(block, 'hardware')
    ET.SubElement(hardware, 'plugin').text = hardware_plugin
    for j, name in enumerate(robot.joint_names):
        joint = ET.SubElement(block, 'joint', name=name)
        command = ET.SubElement(joint, 'command_interface', name='effort')
        ET.SubElement(command, 'param', name='min').text = _num(-lim.effort[j])
        ET.SubElement(command, 'param', name='max').text = _num(lim.effort[j])
        position = ET.SubElement(joint, 'state_interface', name='position')
        ET.SubElement(position, 'param', name='initial_value').text = _num(q0[j])
        ET.SubElement(joint, 'state_interface', name='velocity')
        ET.SubElement(joint, 'state_interface', name='effort')
    return block


def robot_urdf(
    robot: Robot,
    ros2_control: bool = False,
    hardware_plugin: str = MOCK_HARDWARE,
) -> str:
    """URDF text of ``robot``'s body set (the payload is not in it).

    Parameters
    ----------
    robot : Robot
        Its ``model`` picks the body set.
    ros2_control : bool
        Append the ``<ros2_control>`` block (:func:`ros2_control_element`).
    hardware_plugin : str
        Its hardware plugin.

    Returns
    -------
    str
        A URDF document; see the module docstring for frames, joint names, mimics and limits.
        ``tool0`` is at ``forward_kinematics(robot, q)[:3]`` with rotation
        ``Rz(q1 + q4) @ TOOL0_ROTATION``.

    Raises
    ------
    ValueError
        As :func:`urdf_tree`.
    """
    lim = robot.limits
    root = ET.Element('robot', name=robot.name.lower())
    links = {'base_link': None}
    order = urdf_tree(robot)
    for e in order:
        links[e['child']] = e['body']
    for name, body in links.items():
        el = ET.SubElement(root, 'link', name=name)
        if body is not None:
            inertial = ET.SubElement(el, 'inertial')
            _origin(inertial, body.com, np.eye(3))
            ET.SubElement(inertial, 'mass', value=_num(body.mass))
            I = body.inertia  # noqa: E741 (the inertia tensor's usual name)
            ET.SubElement(
                inertial,
                'inertia',
                ixx=_num(I[0, 0]),
                ixy=_num(I[0, 1]),
                ixz=_num(I[0, 2]),
                iyy=_num(I[1, 1]),
                iyz=_num(I[1, 2]),
                izz=_num(I[2, 2]),
            )
    for e in order:
        el = ET.SubElement(root, 'joint', name=e['name'], type=e['type'])
        ET.SubElement(el, 'parent', link=e['parent'])
        ET.SubElement(el, 'child', link=e['child'])
        _origin(el, e['xyz'], e['rotation'])
        if e['type'] == 'fixed':
            continue
        j, m = e['motor'], e['multiplier']
        ET.SubElement(el, 'axis', xyz=_nums(e['axis']))
        lo, hi = sorted((m * lim.position_lower[j], m * lim.position_upper[j]))
        ET.SubElement(
            el,
            'limit',
            lower=_num(lo),
            upper=_num(hi),
            velocity=_num(lim.velocity[j]),
            effort=_num(lim.effort[j]),
        )
        if e['mimic'] is not None:
            ET.SubElement(el, 'mimic', joint=e['mimic'], multiplier=_num(m), offset='0.0')
    if ros2_control:
        root.append(ros2_control_element(robot, hardware_plugin))
    ET.indent(root, '  ')
    # No "--" in the comment: XML forbids it there (so no command-line options).
    head = (
        f'<?xml version="1.0"?>\n<!-- {robot.name} robot description, body set '
        f'"{robot.model}", generated from {Path(robot.source).name} by `pt1300 urdf`: do not '
        'edit. Payload not included (a run-time parameter).'
        + (f' ros2_control hardware: {hardware_plugin}.' if ros2_control else '')
        + ' -->\n'
    )
    return head + ET.tostring(root, encoding='unicode') + '\n'
