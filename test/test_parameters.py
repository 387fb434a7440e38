"""The node's parameter table (ros/parameters.py): one validator, descriptors with constraints,
the packaged node YAML."""

import math
from pathlib import Path

import pytest

from pt1300_dynamics.ros import parameters


@pytest.mark.parametrize(
    'name, value',
    [
        ('payload_mass', 0.0),
        ('payload_mass', 300.0),
        ('publish_rate', 500.0),
        ('max_points', 1),
        ('ik_branch', 'elbow_down'),
        ('model', 'paper'),
        ('joint_names', ['a', 'b', 'c', 'd']),
        ('trajectory_worker', False),
        ('frame_id', 'x'),
        ('include_drive', False),
        ('controller_command_interfaces', ['effort']),
        ('controller_command_interfaces', ['position', 'effort']),
        ('controller_command_interfaces', ['position', 'velocity', 'acceleration']),
        ('controller_period', 1e-5),
        ('controller_period', 0.004),
        ('allow_partial_joints_goal', True),
        ('allow_nonzero_velocity_at_trajectory_end', True),
        ('start_lead', 0.0),
        ('start_lead', 60.0),
        ('measured_joint_states_topic', '/cell/joint_states'),
    ],
)
def test_allowed_values_pass(name, value):
    assert parameters.check(name, value) == ''


@pytest.mark.parametrize(
    'name, value, words',
    [
        ('payload_mass', -1.0, 'finite number in [0'),
        ('payload_mass', math.nan, 'finite'),
        ('payload_mass', math.inf, 'finite'),
        ('publish_rate', 0.5, '[1, 10000]'),
        ('max_points', 0, 'integer in [1,'),
        ('ik_branch', 'elbow_sideways', 'one of elbow_up'),
        ('model', 'half', 'one of full, paper'),
        ('joint_names', ['a', 'a', 'b', 'c'], 'distinct'),
        ('joint_names', ['a', 'b', 'c'], 'distinct'),
        ('max_points', 1.5, 'must be a int'),
        ('trajectory_worker', 1, 'must be a bool'),
        ('publish_rate', True, 'must be a float'),
        ('include_drive', 'yes', 'must be a bool'),
        ('controller_command_interfaces', [], 'expected distinct names of position'),
        ('controller_command_interfaces', ['effort', 'effort'], 'expected distinct names'),
        ('controller_command_interfaces', ['torque'], 'position, velocity, acceleration, effort'),
        ('controller_period', 0.0, 'finite number in [1e-05, 1]'),
        ('controller_period', math.inf, 'finite'),
        ('start_lead', -0.01, 'finite number in [0, 60]'),
        ('start_lead', math.nan, 'finite'),
        ('allow_partial_joints_goal', 0, 'must be a bool'),
    ],
)
def test_refused_values_say_why(name, value, words):
    assert words in parameters.check(name, value)


def test_payload_bound_comes_from_payload_mass_max():
    assert parameters.check('payload_mass', 600.0, high=500.0).endswith('got 600.0')
    assert parameters.check('payload_mass', 400.0, high=500.0) == ''


def test_every_parameter_has_a_description_and_typed_default():
    names = [p.name for p in parameters.TABLE]
    assert len(names) == len(set(names))
    for p in parameters.TABLE:
        assert p.description and p.type in (bool, int, float, str, list, tuple)
        if p.default is not None:
            assert parameters.check(p.name, p.default) == '', p.name
    assert parameters.by_name('diagnostics_topic').default == '/diagnostics'


def test_the_controller_parameters_default_as_a_jtc_does():
    """The consuming controller as JTC's defaults have it, and the node's own defaults."""
    defaults = {p.name: p.default for p in parameters.TABLE}
    assert defaults['controller_command_interfaces'] == ['effort']
    assert defaults['allow_partial_joints_goal'] is False
    assert defaults['allow_nonzero_velocity_at_trajectory_end'] is False
    assert defaults['include_drive'] is True and defaults['start_lead'] == 0.1
    assert defaults['measured_joint_states_topic'] == '/joint_states'  # joint_state_broadcaster


def test_settable_parameters_are_the_server_and_monitor_settings_and_the_payload():
    """What may change at run time: payload, frame, monitoring on/off, and the server's and
    the monitor's settings that follow them."""
    from pt1300_dynamics.control.monitor import MonitorSettings
    from pt1300_dynamics.control.server import Settings

    settable = {p.name for p in parameters.TABLE if not p.read_only}
    assert settable == set(parameters.ENGINE_SETTINGS) | set(parameters.MONITOR_SETTINGS) | {
        'payload_mass',
        'frame_id',
        'monitor',
    }
    assert set(parameters.ENGINE_SETTINGS.values()) <= set(Settings._fields)
    assert set(parameters.MONITOR_SETTINGS.values()) <= set(MonitorSettings._fields)
    for name in (
        'controller_command_interfaces',
        'controller_period',
        'measured_joint_states_topic',
    ):
        assert parameters.by_name(name).read_only, name


def test_the_packaged_node_yaml_sets_allowed_values_and_the_defaults():
    import yaml

    text = (Path(__file__).resolve().parents[1] / 'config' / 'pt1300_node.yaml').read_text()
    values = yaml.safe_load(text)['dynamics_node']['ros__parameters']
    for name, value in values.items():
        p = parameters.by_name(name)
        assert parameters.check(name, value) == '', name
        if p.default is not None:
            assert value == p.default, f'{name}: {value!r} in the YAML, {p.default!r} by default'


def test_descriptors_carry_ranges_and_read_only():
    pytest.importorskip('rcl_interfaces', reason='rcl_interfaces is not importable')
    from rcl_interfaces.msg import ParameterType

    d = parameters.descriptor(parameters.by_name('payload_mass'), high=5000.0)
    assert not d.read_only and d.type == ParameterType.PARAMETER_DOUBLE
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (
        0.0,
        5000.0,
    )
    d = parameters.descriptor(parameters.by_name('max_points'))
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 10_000_000)
    d = parameters.descriptor(parameters.by_name('model'))
    assert d.read_only and d.additional_constraints == 'one of: full, paper'
    d = parameters.descriptor(parameters.by_name('controller_command_interfaces'))
    assert d.read_only and d.type == ParameterType.PARAMETER_STRING_ARRAY
    assert 'effort' in d.description and 'controller_period' in d.description
    d = parameters.descriptor(parameters.by_name('controller_period'))
    assert d.read_only and d.type == ParameterType.PARAMETER_DOUBLE
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (1e-5, 1.0)
    d = parameters.descriptor(parameters.by_name('start_lead'))
    assert not d.read_only
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 60.0)
    for name in ('include_drive', 'allow_partial_joints_goal'):
        d = parameters.descriptor(parameters.by_name(name))
        assert d.type == ParameterType.PARAMETER_BOOL and d.description
    assert not parameters.descriptor(parameters.by_name('include_drive')).read_only
    assert parameters.descriptor(parameters.by_name('allow_partial_joints_goal')).read_only
