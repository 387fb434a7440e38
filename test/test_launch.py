"""launch/dynamics.launch.py: the arguments a ROS user expects, and (where launch is
importable, i.e. on a ROS host) the nodes each argument set starts.

PyPI has no ``launch``/``launch_ros``: here only the static checks run.
"""

import ast
import importlib.util
from pathlib import Path

import pytest
from ros_fixtures import requires_ros

LAUNCH = Path(__file__).resolve().parents[1] / 'launch' / 'dynamics.launch.py'
REQUIRED = (
    'params_file',
    'namespace',
    'use_sim_time',
    'log_level',
    'description',
    'rviz',
    'fastdds_profile',
)


def _arguments():
    tree = ast.parse(LAUNCH.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'ARGUMENTS':
            return ast.literal_eval(node.value)
    raise AssertionError('no ARGUMENTS table in the launch file')


def test_launch_file_declares_and_documents_every_argument():
    args = _arguments()
    for name in REQUIRED:
        assert name in args, f'missing launch argument {name}'
    doc = ast.get_docstring(ast.parse(LAUNCH.read_text()))
    for name, (_default, text) in args.items():
        assert f'{name}:=' in doc and text, f'{name} not in the usage line'
    assert args['params_file'][0] == 'config/pt1300_node.yaml'
    assert args['fastdds_profile'][0] == 'true'  # the node's own default (process.py)
    assert '[fastdds_profile:=true]' in doc
    assert (LAUNCH.parents[1] / args['params_file'][0]).is_file()
    for rel in (
        'urdf/pt1300.urdf',
        'urdf/pt1300_paper.urdf',
        'rviz/pt1300.rviz',
        'config/fastdds_node.xml',
    ):
        assert (LAUNCH.parents[1] / rel).is_file(), rel


ARG_SETS = [
    {},
    {'namespace': 'cell_a', 'use_sim_time': 'true', 'log_level': 'debug'},
    {'description': 'true', 'model': 'paper', 'joint_states_topic': '/joint_states'},
    {'description': 'true', 'rviz': 'true', 'fastdds_profile': 'true'},
    {'fastdds_profile': 'false'},
]


@requires_ros
@pytest.mark.parametrize('overrides', ARG_SETS, ids=lambda d: ','.join(d) or 'defaults')
def test_launch_description_builds(ros_workspace, overrides):
    pytest.importorskip('launch', reason='launch is not on PyPI: runs on a ROS host')
    pytest.importorskip('launch_ros', reason='launch_ros is not on PyPI: runs on a ROS host')
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchContext

    spec = importlib.util.spec_from_file_location('dynamics_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    context = LaunchContext()
    declared = [e for e in description.entities if isinstance(e, DeclareLaunchArgument)]
    for arg in declared:
        context.launch_configurations[arg.name] = overrides.get(
            arg.name, arg.default_value[0].perform(context)
        )
    (opaque,) = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    nodes = opaque.execute(context)
    packages = [n.node_package for n in nodes]
    assert packages[0] == 'pt1300_dynamics'
    assert ('robot_state_publisher' in packages) == (overrides.get('description') == 'true')
    assert 'rviz2' in packages  # its condition decides at run time
