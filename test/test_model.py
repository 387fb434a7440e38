"""Robot YAML: loading, body sets, and refusals that name the field."""

import copy

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.core.model import default_config_path

RAW = yaml.safe_load(default_config_path().read_text())


def write(tmp_path, data):
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def edited(**changes):
    data = copy.deepcopy(RAW)
    for dotted, value in changes.items():
        node = data
        keys = dotted.split('__')
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return data


def test_reference_geometry_and_sets():
    robot = pt.load_robot()
    g = robot.geometry
    assert (g.l0, g.l1, g.l2, g.l3, g.d0, g.d3, g.d4) == (0.30, 1.28, 1.35, 0.26, 0.80, 0.247, 0.0)
    assert robot.model == 'full' and robot.payload_mass == 300.0
    assert [b.name for b in robot.with_model('paper').bodies] == [
        'main_arm',
        'forearm',
        'drive_crank',
        'drive_link',
        'end_effector',
    ]
    assert robot.joint_names == ('joint_1', 'joint_2', 'joint_3', 'joint_4')
    np.testing.assert_allclose(np.degrees(robot.limits.position_lower[1:3]), [30.0, -90.0])


def test_expressions_use_geometry_symbols():
    robot = pt.load_robot()
    arm = next(b for b in robot.bodies if b.name == 'main_arm')
    assert arm.com[0] == pytest.approx(0.45 * 1.28)


def test_expressions_cannot_run_code(tmp_path):
    data = edited(bodies__main_arm__mass='__import__("os").getcwd()')
    with pytest.raises(pt.ConfigError, match='bodies.main_arm.mass'):
        pt.load_robot(write(tmp_path, data))


def test_added_body_needs_no_code(tmp_path):
    data = edited()
    data['bodies']['cable_drum'] = {
        'mass': 15.0,
        'orientation': 'main_arm',
        'origin': {'point': ['l0', 'd0']},
        'com': ['0.3*l1', 0, 0],
        'inertia': [0.1, 0.5, 0.5],
    }
    data['body_sets']['full'].append('cable_drum')
    robot = pt.load_robot(write(tmp_path, data))
    base = pt.load_robot()
    diff = pt.gravity_torque(robot, np.zeros(4)) - pt.gravity_torque(base, np.zeros(4))
    np.testing.assert_allclose(diff, [0.0, 15.0 * robot.gravity * 0.3 * 1.28, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    'changes, field',
    [
        ({'bodies__forearm__mass': -5.0}, 'bodies.forearm.mass'),
        ({'bodies__forearm__inertia': [1.0, -2.0, 3.0]}, 'bodies.forearm.inertia'),
        ({'bodies__forearm__inertia': [1.0, 1.0, 5.0]}, 'triangle inequality'),
        ({'bodies__forearm__orientation': 'sideways'}, 'bodies.forearm.orientation'),
        ({'geometry__l1': 0.0}, 'geometry.l1'),
        ({'geometry__l2': 'l1 +'}, 'geometry.l2'),
        ({'joints__velocity': [1, 2, 3]}, 'joints.velocity'),
        ({'payload__mass': -1}, 'payload.mass'),
        ({'model': 'nope'}, 'unknown body set'),
        ({'drive__gear_ratio': [0, 250, 250, 100]}, 'drive.gear_ratio'),
        ({'drive__viscous': [50, -1, 80, 10]}, 'drive.viscous'),
        ({'drive__friction_band': 0.0}, 'drive.friction_band'),
        ({'geometry__l1': 0.3, 'geometry__l2': 0.3}, 'joints.home_pose.*out of reach'),
        (
            {'joints__position_upper': ['pi', '40*deg', '45*deg', '2*pi']},
            'joints.home_pose.*joint_2',
        ),
    ],
)
def test_invalid_configs_name_the_field(tmp_path, changes, field):
    with pytest.raises(pt.ConfigError, match=field):
        pt.load_robot(write(tmp_path, edited(**changes)))


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FileNotFoundError, match='robot config not found'):
        pt.load_robot(tmp_path / 'absent.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('geometry: [unclosed\n')
    with pytest.raises(pt.ConfigError, match='not valid YAML'):
        pt.load_robot(bad)
    unsafe = tmp_path / 'unsafe.yaml'
    unsafe.write_text('!!python/object/apply:os.system ["true"]\n')
    with pytest.raises(pt.ConfigError, match='not valid YAML'):
        pt.load_robot(unsafe)


def test_with_model_keeps_the_payload():
    robot = pt.load_robot().with_payload(mass=120.0, com=[0.1, 0.0, -0.2])
    paper = robot.with_model('paper')
    assert paper.model == 'paper' and paper.payload_mass == 120.0
    np.testing.assert_array_equal(paper.payload.com, [0.1, 0.0, -0.2])


def test_robot_is_not_modified_by_with_payload():
    robot = pt.load_robot()
    other = robot.with_payload(mass=120.0)
    assert robot.payload_mass == 300.0 and other.payload_mass == 120.0
    with pytest.raises(ValueError, match='payload mass'):
        robot.with_payload(mass=-3.0)
