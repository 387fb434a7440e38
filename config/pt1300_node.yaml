# Parameters of dynamics_node (pt1300_dynamics/ros/node.py); start it with
#   ros2 run pt1300_dynamics dynamics_node --ros-args --params-file config/pt1300_node.yaml
# The top key must match the node name (or be /**), else ROS silently ignores the file.
dynamics_node:
  ros__parameters:
    robot_config: ''            # empty: the packaged config/pt1300.yaml
    model: full                 # full | paper
    payload_mass: 300.0         # kg; settable at run time (0 .. payload_mass_max)
    payload_mass_max: 5000.0    # kg
    joint_names: [joint_1, joint_2, joint_3, joint_4]
    frame_id: base_link
    publish_rate: 500.0         # Hz, playback of multi-point trajectories
    max_points: 50000           # ~1.5-2 us/point on the worker thread; waiting ones bounded too
    max_plan_samples: 100000    # largest plan_move answer (duration / sample_period + 1)
    ik_branch: elbow_up         # elbow_up | elbow_down
    executor: events            # events | single_threaded (see bench/node_latency.py)
    diagnostics_period: 1.0     # s
    input_depth: 200            # keep-last of joint_trajectory; 10 with single_threaded (docs/NODE.md)
    trajectory_worker: true     # multi-point messages on a worker thread (docs/NODE.md)
    trajectory_participant: true  # feedforward/trajectory from a DDS participant of its own (docs/NODE.md)
    include_drive: true         # torques with the drive train: rotor inertia and friction
    # The controller that consumes feedforward/trajectory (a joint_trajectory_controller):
    controller_command_interfaces: [effort]   # as its command_interfaces
    controller_period: 0.001    # s, 1 / the controller manager's update_rate
    allow_partial_joints_goal: false                 # as the controller's parameter
    allow_nonzero_velocity_at_trajectory_end: false  # as the controller's parameter
    start_lead: 0.1             # s from receipt to the explicit start of a zero-stamp trajectory
    joint_trajectory_topic: joint_trajectory
    cartesian_trajectory_topic: cartesian_trajectory
    joint_states_topic: feedforward/joint_states
    pose_topic: feedforward/pose
    effort_components_topic: feedforward/effort_components
    trajectory_topic: feedforward/trajectory
    measured_joint_states_topic: /joint_states
    diagnostics_topic: /diagnostics  # absolute: the diagnostic aggregator listens there
