"""The node's parameter table (ros/parameters.py): one validator, descriptors with constraints."""

import math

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
