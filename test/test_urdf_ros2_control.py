"""The URDF's ``<ros2_control>`` block (``pt1300 urdf --ros2-control``) serves controllers.yaml.

Read back as ros2_control's URDF parser reads it (hardware/component_parser.cpp): one
``ros2_control`` element of type ``system`` with a ``hardware/plugin``, one ``joint`` per
actuated joint with its ``command_interface`` and ``state_interface`` names and ``param``s.
"""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.core.urdf import MOCK_HARDWARE, START_POSE, robot_urdf

ROOT = Path(__file__).resolve().parents[1]
ROBOT = pt.load_robot()


def block(text):
    root = ET.fromstring(text.split('\n', 2)[2])  # past the XML declaration and the comment
    found = root.findall('ros2_control')
    return root, found


def test_the_block_names_the_four_joints_with_command_effort_and_state_position_velocity():
    root, found = block(robot_urdf(ROBOT, ros2_control=True))
    assert len(found) == 1
    rc = found[0]
    assert rc.get('type') == 'system' and rc.get('name')
    assert rc.find('hardware/plugin').text == MOCK_HARDWARE
    joints = rc.findall('joint')
    assert [j.get('name') for j in joints] == list(ROBOT.joint_names)
    actuated = {j.get('name'): j for j in root.findall('joint') if j.find('mimic') is None}
    q0 = pt.inverse_kinematics(ROBOT, START_POSE).q
    for k, j in enumerate(joints):
        urdf_joint = actuated[j.get('name')]  # an actuated joint of the tree, not a mimic
        assert urdf_joint.get('type') == 'revolute'
        (command,) = j.findall('command_interface')
        assert command.get('name') == 'effort'
        params = {p.get('name'): float(p.text) for p in command.findall('param')}
        limit = float(urdf_joint.find('limit').get('effort'))
        assert params == {'min': -limit, 'max': limit} and limit == ROBOT.limits.effort[k]
        states = [s.get('name') for s in j.findall('state_interface')]
        assert states == ['position', 'velocity', 'effort']
        initial = j.find("state_interface[@name='position']/param[@name='initial_value']")
        assert float(initial.text) == float(q0[k])
    ok, _ = pt.check_joint_limits(ROBOT, q0)
    assert ok


def test_controllers_yaml_asks_only_for_interfaces_the_block_exports():
    _, (rc,) = block(robot_urdf(ROBOT, ros2_control=True))
    exported = {
        j.get('name'): (
            {c.get('name') for c in j.findall('command_interface')},
            {s.get('name') for s in j.findall('state_interface')},
        )
        for j in rc.findall('joint')
    }
    jtc = yaml.safe_load((ROOT / 'config' / 'controllers.yaml').read_text())['arm_controller']
    params = jtc['ros__parameters']
    for joint in params['joints']:
        command, state = exported[joint]
        assert set(params['command_interfaces']) <= command
        assert set(params['state_interfaces']) <= state
        assert 'effort' in state  # joint_state_broadcaster publishes the measured effort


def test_pt1300_urdf_option_writes_the_block_and_leaves_the_default_without_it(tmp_path):
    out = tmp_path / 'pt1300.urdf'
    cmd = [
        sys.executable,
        '-m',
        'pt1300_dynamics.cli',
        'urdf',
        '--ros2-control',
        '--hardware-plugin',
        'acme_robot/Hardware',
        '--out',
        str(out),
    ]
    subprocess.run(cmd, check=True, cwd=ROOT)
    text = out.read_text()
    assert text == robot_urdf(ROBOT, ros2_control=True, hardware_plugin='acme_robot/Hardware')
    _, (rc,) = block(text)
    assert rc.find('hardware/plugin').text == 'acme_robot/Hardware'
    plain = robot_urdf(ROBOT)
    assert block(plain)[1] == [] and '<ros2_control' not in plain
    # the block is appended: everything else is the plain URDF's
    np.testing.assert_equal(
        [e.tag for e in block(text)[0] if e.tag != 'ros2_control'],
        [e.tag for e in block(plain)[0]],
    )
