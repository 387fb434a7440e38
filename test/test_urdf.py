"""The robot description: the URDF with mimic joints is the closed-chain robot.

Proofs by other tools' reading of the file: Pinocchio's URDF parser with mimic joints (nq = 4,
tool0, rnea) and a robot_state_publisher-style walk of the XML (every link frame).
"""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.core import linkage
from pt1300_dynamics.core.urdf import FLANGE_ROTATION, TOOL0_ROTATION, robot_urdf
from pt1300_dynamics.validation.compare import perturbed_robot, random_states, relative_error

ROOT = Path(__file__).resolve().parents[1]
FILES = {'full': ROOT / 'urdf' / 'pt1300.urdf', 'paper': ROOT / 'urdf' / 'pt1300_paper.urdf'}
MODELS = list(FILES)


@pytest.fixture(scope='module')
def robots():
    base = pt.load_robot()
    return {m: base.with_model(m) for m in MODELS}


def pin_model(path, robot):
    """Pinocchio's reading of a URDF, mimic joints on, gravity the YAML's (its default is 9.81)."""
    model = pin.buildModelFromUrdf(str(path), mimic=True)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -robot.gravity]), np.zeros(3))
    return model


def pin_rnea(model, q, qd, qdd):
    data = model.createData()
    return np.array([pin.rnea(model, data, *x).copy() for x in zip(q, qd, qdd)])


@pytest.mark.parametrize('model', MODELS)
def test_committed_urdf_is_generated_from_the_yaml(robots, model):
    assert FILES[model].read_text(encoding='utf-8') == robot_urdf(robots[model]), (
        f'{FILES[model].relative_to(ROOT)} is stale: run `pt1300 urdf --model {model} '
        f'--out {FILES[model].relative_to(ROOT)}`'
    )


@pytest.mark.parametrize('model', MODELS)
def test_pinocchio_mimic_parse_has_the_four_motor_joints(robots, model):
    robot = robots[model]
    m = pin_model(FILES[model], robot)
    assert (m.nq, m.nv) == (4, 4)
    with_dof = [name for name, j in zip(m.names, m.joints) if j.idx_q >= 0 and j.nq > 0]
    assert with_dof == list(robot.joint_names)
    assert [m.joints[m.getJointId(n)].idx_q for n in robot.joint_names] == [0, 1, 2, 3]
    # every passive hinge of the tree is in the model, as a mimic
    n_hinges = len(linkage.build_single_motor_linkage(robot).joints)
    assert m.njoints - 1 == n_hinges


@pytest.mark.parametrize('model', MODELS)
def test_tool0_is_forward_kinematics(robots, model):
    robot = robots[model]
    m = pin_model(FILES[model], robot)
    data, frame = m.createData(), m.getFrameId('tool0')
    q, _, _ = random_states(robot, 1000, seed=31)
    fk = pt.forward_kinematics(robot, q)
    pos, rot = [], []
    for qi in q:
        pin.framesForwardKinematics(m, data, qi)
        pos.append(data.oMf[frame].translation.copy())
        rot.append(data.oMf[frame].rotation.copy())
    assert np.max(np.abs(np.array(pos) - fk[:, :3])) <= 1e-12
    assert np.max(np.abs(np.array(rot) - linkage._rot_z(fk[:, 3]) @ TOOL0_ROTATION)) <= 1e-12
    # the node's pose is this frame, as TF has it: tool0_quaternion of the FK yaw
    quat = np.array([pin.Quaternion(R).coeffs() for R in rot])  # (x, y, z, w)
    want = pt.tool0_quaternion(fk[:, 3])
    assert np.max(np.abs(np.abs(np.sum(quat * want, axis=1)) - 1.0)) <= 1e-12
    yaw, tilt = pt.tool0_yaw(quat)
    assert np.max(np.abs(np.angle(np.exp(1j * (yaw - fk[:, 3]))))) <= 1e-12
    assert np.max(tilt) <= 1e-6


@pytest.mark.parametrize('model', MODELS)
def test_pinocchio_rnea_of_the_urdf_is_kane_without_payload(robots, model):
    # Pinocchio projects the mimic joints with G^T: equality proves the URDF carries the whole
    # closed chain (every body, every loop), not only its open spanning tree.
    robot = robots[model]
    q, qd, qdd = random_states(robot, 1000, seed=32)
    tau = pin_rnea(pin_model(FILES[model], robot), q, qd, qdd)
    ref = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=0).total
    assert np.max(relative_error(tau, ref)) <= 1e-9


@pytest.mark.parametrize('model', MODELS)
def test_urdf_of_a_heavier_forearm_disagrees(tmp_path, robots, model):
    # The comparison has teeth: 2 % more forearm mass in a copy of the YAML must show.
    robot = robots[model]
    bent = perturbed_robot(tmp_path, 'forearm', 1.02, model=model)
    path = tmp_path / 'bent.urdf'
    path.write_text(robot_urdf(bent), encoding='utf-8')
    q, qd, qdd = random_states(robot, 50, seed=33)
    tau = pin_rnea(pin_model(path, bent), q, qd, qdd)
    assert (
        np.max(relative_error(tau, pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=0).total))
        > 1e-3
    )
    assert (
        np.max(relative_error(tau, pt.inverse_dynamics(bent, q, qd, qdd, payload_mass=0).total))
        <= 1e-9
    )


# --------------------------------------------------------------------------------------------
# robot_state_publisher's view: joint values from /joint_states (the four motors), mimics applied,
# link frames composed down the tree. Written from the URDF spec, not from the generator.
def _rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _axis_angle(axis, angle):
    k = np.asarray(axis) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def link_frames(root, positions):
    """World (R, p) of every link for actuated joint positions {name: rad}."""
    joints = {j.get('name'): j for j in root.iter('joint')}

    def value(j):
        mimic = j.find('mimic')
        if mimic is None:
            return positions[j.get('name')]
        return float(mimic.get('multiplier', 1)) * value(joints[mimic.get('joint')]) + float(
            mimic.get('offset', 0)
        )

    frames = {'base_link': (np.eye(3), np.zeros(3))}
    pending = list(joints.values())
    while pending:
        j = next(j for j in pending if j.find('parent').get('link') in frames)
        pending.remove(j)
        Rp, pp = frames[j.find('parent').get('link')]
        o = j.find('origin')
        R = Rp @ _rpy_matrix(*map(float, o.get('rpy').split()))
        p = pp + Rp @ np.array(o.get('xyz').split(), dtype=float)
        if j.get('type') == 'revolute':
            R = R @ _axis_angle(np.array(j.find('axis').get('xyz').split(), dtype=float), value(j))
        frames[j.find('child').get('link')] = (R, p)
    return frames


@pytest.mark.parametrize('model', MODELS)
def test_every_link_frame_is_the_core_body_frame(robots, model):
    # What proves RViz moves every link right: each link where the core puts its body, for the
    # motor angles alone; flange and tool0 in the documented ROS-I orientations.
    robot = robots[model]
    root = ET.parse(FILES[model]).getroot()
    link = linkage.build_single_motor_linkage(robot)
    q, _, _ = random_states(robot, 100, seed=34)
    R_core, p_core = linkage.node_frames(link, q)
    fk = pt.forward_kinematics(robot, q)
    worst = 0.0
    for s, qs in enumerate(q):
        frames = link_frames(root, dict(zip(robot.joint_names, qs)))
        assert set(frames) == {n.name for n in link.nodes} | {'base_link', 'tool0'}
        for i, n in enumerate(link.nodes):
            R, p = frames[n.name]
            want = R_core[s, i] @ (FLANGE_ROTATION if n.name == 'flange' else np.eye(3))
            worst = max(worst, np.max(np.abs(R - want)), np.max(np.abs(p - p_core[s, i])))
        R, p = frames['tool0']
        worst = max(
            worst,
            np.max(np.abs(p - fk[s, :3])),
            np.max(np.abs(R - linkage._rot_z(fk[s, 3]) @ TOOL0_ROTATION)),
        )
    assert worst <= 1e-12


@pytest.mark.parametrize('model', MODELS)
def test_every_body_is_a_link_with_its_mass_com_and_inertia(robots, model):
    robot = robots[model]
    root = ET.parse(FILES[model]).getroot()
    inertial = {lk.get('name'): lk.find('inertial') for lk in root.iter('link')}
    for body in robot.bodies:
        el = inertial[body.name]
        assert float(el.find('mass').get('value')) == body.mass
        assert np.array_equal(np.array(el.find('origin').get('xyz').split(), dtype=float), body.com)
        assert el.find('origin').get('rpy').split() == ['0.0'] * 3  # body axes
        i = {k: float(v) for k, v in el.find('inertia').attrib.items()}
        assert np.array_equal(
            [
                [i['ixx'], i['ixy'], i['ixz']],
                [i['ixy'], i['iyy'], i['iyz']],
                [i['ixz'], i['iyz'], i['izz']],
            ],
            body.inertia,
        )
    # nothing else has mass: no payload, carriers and frames massless
    massive = {name for name, el in inertial.items() if el is not None}
    assert massive == {b.name for b in robot.bodies}
    assert robot.payload.name not in inertial


@pytest.mark.parametrize('model', MODELS)
def test_passive_joints_mimic_one_motor_joint(robots, model):
    robot = robots[model]
    root = ET.parse(FILES[model]).getroot()
    lim = robot.limits
    revolute = [j for j in root.iter('joint') if j.get('type') == 'revolute']
    actuated = [j for j in revolute if j.find('mimic') is None]
    assert [j.get('name') for j in actuated] == list(robot.joint_names)
    for k, j in enumerate(actuated):
        got = {a: float(v) for a, v in j.find('limit').attrib.items()}
        assert got == dict(
            lower=lim.position_lower[k],
            upper=lim.position_upper[k],
            velocity=lim.velocity[k],
            effort=lim.effort[k],
        )
    for j in revolute:
        mimic = j.find('mimic')
        if mimic is not None:
            assert mimic.get('joint') in robot.joint_names
            assert abs(float(mimic.get('multiplier'))) == 1.0


def test_joint_names_a_parser_would_visit_too_late_are_refused(tmp_path):
    # urdfdom visits child joints by name: with these names the drive crank's mimic of 'elbow'
    # ('elbow_mimic_drive_crank') sorts before 'shoulder', under which 'elbow' itself hangs.
    raw = yaml.safe_load(Path(pt.default_config_path()).read_text(encoding='utf-8'))
    raw['joints']['names'] = ['waist', 'shoulder', 'elbow', 'wrist']
    path = tmp_path / 'renamed.yaml'
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding='utf-8')
    with pytest.raises(ValueError, match="'elbow_mimic_drive_crank' mimics 'elbow'"):
        robot_urdf(pt.load_robot(path))
