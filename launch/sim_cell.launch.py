"""Start the simulated cell and dynamics_node on its sim time, the node feeding the controller.

    ros2 launch pt1300_dynamics sim_cell.launch.py [namespace:=cell_a] [log_level:=info]
        [truth_config:=/path/to/truth.yaml] [robot_config:=/path/to/robot.yaml]
        [payload_mass:=300.0] [controllers_file:=config/controllers.yaml]
        [params_file:=config/pt1300_node.yaml] [real_time_factor:=1.0]
        [torque_noise:=0.0] [noise_seed:=0]

- ``sim_cell`` (docs/SIM_CELL.md): the robot of ``truth_config`` behind the trajectory
  controller of ``controllers_file`` (its ``joint_trajectory_controller`` entry: name, gains,
  JTC parameters; the controller manager's ``update_rate``), publishing ``/clock``.
- ``dynamics_node`` with ``params_file``, on the cell's ``/clock`` (``use_sim_time``), its
  ``feedforward/trajectory`` remapped onto ``<controller>/joint_trajectory``, its
  ``controller_period`` and ``controller_command_interfaces`` those of ``controllers_file``, its
  measured state the cell's ``joint_states``. Send it a trajectory on ``joint_trajectory``.

Relative paths are in share/pt1300_dynamics. The cell is a test and demo stand-in for
ros2_control, JTC and the robot; on a real cell start ros2_control with ``controllers_file``
and the URDF of ``pt1300 urdf --ros2-control`` instead, and dynamics_node with the same
remapping.
"""

import os

PACKAGE = 'pt1300_dynamics'
ARGUMENTS = {
    'namespace': ('', 'Namespace of both nodes and their topics (e.g. cell_a)'),
    'log_level': ('info', 'Log level of both nodes (debug|info|warn|error)'),
    'truth_config': ('', 'Robot YAML of the simulated robot; empty: the packaged one'),
    'robot_config': ('', "Robot YAML of dynamics_node's model; empty: the packaged one"),
    'payload_mass': ('300.0', 'Payload at the start, kg, in the cell and in the node'),
    'controllers_file': (
        'config/controllers.yaml',
        'controller_manager parameters: the trajectory controller the cell runs',
    ),
    'params_file': ('config/pt1300_node.yaml', 'Parameters of dynamics_node (YAML)'),
    'real_time_factor': ('1.0', "The cell's pace: sim time per wall time, at most (<= 1)"),
    'torque_noise': ('0.0', 'Noise on the measured effort, N*m (standard deviation)'),
    'noise_seed': ('0', 'Seed of the effort noise'),
}


def _share(*parts):
    from ament_index_python.packages import get_package_share_directory

    return os.path.join(get_package_share_directory(PACKAGE), *parts)


def _path(text, share=_share):
    return text if not text or os.path.isabs(text) else share(text)


def configuration(arg, share=_share):
    """What each node gets for the argument values ``arg`` (name -> string), as dicts.

    ``{'sim_cell': {'parameters': [...]}, 'dynamics_node': {'parameters': [...],
    'remappings': [...]}}``, the parameters as launch_ros takes them (files and dicts).
    """
    import yaml

    from pt1300_dynamics.sim.cell import controller_parameters

    with open(_path(arg['controllers_file'], share), encoding='utf-8') as fh:
        name, rate, controller = controller_parameters(yaml.safe_load(fh))
    payload = float(arg['payload_mass'])
    cell = dict(controller)
    cell.update(
        controller_name=name,
        update_rate=rate,
        truth_config=_path(arg['truth_config'], share),
        payload_mass=payload,
        real_time_factor=float(arg['real_time_factor']),
        torque_noise=[float(arg['torque_noise'])],
        noise_seed=int(arg['noise_seed']),
        use_sim_time=True,
    )
    node = {
        'use_sim_time': True,
        'robot_config': _path(arg['robot_config'], share),
        'payload_mass': payload,
        'controller_period': 1.0 / rate,
        'controller_command_interfaces': list(controller.get('command_interfaces', ['effort'])),
        'measured_joint_states_topic': 'joint_states',
    }
    return {
        'sim_cell': {'parameters': [cell]},
        'dynamics_node': {
            'parameters': [_path(arg['params_file'], share), node],
            'remappings': [('feedforward/trajectory', f'{name}/joint_trajectory')],
        },
    }


def _nodes(context):
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    conf = configuration(arg)
    ros_args = ['--log-level', arg['log_level']]
    return [
        Node(
            package=PACKAGE,
            executable=executable,
            name=executable,
            namespace=arg['namespace'],
            ros_arguments=ros_args,
            output='screen',
            emulate_tty=True,
            **conf[executable],
        )
        for executable in ('sim_cell', 'dynamics_node')
    ]


def generate_launch_description():
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchDescription

    return LaunchDescription(
        [
            DeclareLaunchArgument(name, default_value=default, description=text)
            for name, (default, text) in ARGUMENTS.items()
        ]
        + [OpaqueFunction(function=_nodes)]
    )
