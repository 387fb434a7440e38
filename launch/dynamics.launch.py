"""Start dynamics_node, optionally robot_state_publisher with the URDF and RViz.

    ros2 launch pt1300_dynamics dynamics.launch.py [params_file:=/path/to.yaml]
        [namespace:=cell_a] [use_sim_time:=false] [log_level:=info]
        [description:=false] [model:=full|paper] [joint_states_topic:=joint_states]
        [rviz:=false] [fastdds_profile:=true]

- ``description:=true``: robot_state_publisher with ``share/pt1300_dynamics/urdf/`` (the URDF
  generated from config/pt1300.yaml; ``model`` picks the body set), fed by the cell's joint
  states (``joint_states_topic``, relative to the namespace), publishing TF.
- ``rviz:=true``: RViz with ``share/pt1300_dynamics/rviz/pt1300.rviz`` (robot model and the
  feedforward pose); implies nothing else, so use it with ``description:=true``.
- ``fastdds_profile`` (default true): the node runs on ``config/fastdds_node.xml`` (large
  samples freed after use; a 3 s participant lease: docs/NODE.md says what each saves) unless
  RMW_IMPLEMENTATION is not Fast DDS or a Fast DDS profile is configured already
  (``pt1300_dynamics.ros.process.use_fastdds_profile``), and RViz, which reads the node's pose,
  gets it too (a crashed reader stays matched, and dearer to publish to, for the lease it
  announced); false: neither (``PT1300_FASTDDS_PROFILE=0`` for the node).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = 'pt1300_dynamics'
ARGUMENTS = {
    'params_file': (
        'config/pt1300_node.yaml',
        'Parameters of dynamics_node (YAML); relative paths are in share/pt1300_dynamics',
    ),
    'namespace': ('', 'Namespace of every node and its topics (e.g. cell_a)'),
    'use_sim_time': ('false', 'Use /clock (true|false)'),
    'log_level': ('info', 'Log level of every node (debug|info|warn|error)'),
    'description': ('false', 'Start robot_state_publisher with the URDF (true|false)'),
    'model': ('full', 'Body set of the URDF: full | paper'),
    'joint_states_topic': (
        'joint_states',
        "The cell's joint states, robot_state_publisher's input",
    ),
    'rviz': ('false', 'Start RViz with the packaged config (true|false)'),
    'fastdds_profile': (
        'true',
        'Run dynamics_node and RViz on config/fastdds_node.xml (true|false)',
    ),
}


def _share(*parts):
    return os.path.join(get_package_share_directory(PACKAGE), *parts)


def _truthy(text):
    return text.strip().lower() in ('true', '1', 'yes', 'on')


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    params = arg['params_file']
    if not os.path.isabs(params):
        params = _share(params)
    sim_time = {'use_sim_time': _truthy(arg['use_sim_time'])}
    ros_args = ['--log-level', arg['log_level']]
    env = {'PT1300_FASTDDS_PROFILE': '0'}
    if _truthy(arg['fastdds_profile']):  # RViz's environment, as the node decides its own
        from pt1300_dynamics.ros.process import FASTDDS_ENV, use_fastdds_profile

        full = dict(os.environ)
        env = {name: full[name] for name in FASTDDS_ENV} if use_fastdds_profile(full) else {}
    nodes = [
        Node(
            package=PACKAGE,
            executable='dynamics_node',
            name='dynamics_node',
            namespace=arg['namespace'],
            parameters=[params, sim_time],
            ros_arguments=ros_args,
            additional_env=env,
            output='screen',
            emulate_tty=True,
        )
    ]
    if _truthy(arg['description']):
        urdf = 'pt1300.urdf' if arg['model'] == 'full' else f'pt1300_{arg["model"]}.urdf'
        with open(_share('urdf', urdf), encoding='utf-8') as fh:
            description = fh.read()
        nodes.append(
            Node(
                package='robot_state_publisher',
                executable='robot_state_publisher',
                namespace=arg['namespace'],
                parameters=[{'robot_description': description}, sim_time],
                remappings=[('joint_states', arg['joint_states_topic'])],
                ros_arguments=ros_args,
                output='screen',
            )
        )
    nodes.append(
        Node(
            package='rviz2',
            executable='rviz2',
            namespace=arg['namespace'],
            arguments=['-d', _share('rviz', 'pt1300.rviz')],
            parameters=[sim_time],
            ros_arguments=ros_args,
            additional_env=env,
            condition=IfCondition(arg['rviz']),
            output='screen',
        )
    )
    return nodes


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(name, default_value=default, description=text)
            for name, (default, text) in ARGUMENTS.items()
        ]
        + [OpaqueFunction(function=_nodes)]
    )
