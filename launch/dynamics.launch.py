"""Start dynamics_node with the packaged parameters (for ROS hosts; launch is not on PyPI).

ros2 launch pt1300_dynamics dynamics.launch.py [params_file:=/path/to.yaml] [namespace:=/x]
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('pt1300_dynamics'), 'config',
                                  'pt1300_node.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameters of dynamics_node (YAML)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of the node and its topics'),
        Node(package='pt1300_dynamics', executable='dynamics_node', name='dynamics_node',
             namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file')], output='screen', emulate_tty=True),
    ])
