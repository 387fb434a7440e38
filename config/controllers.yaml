# ros2_control controllers for the PT1300 on a real cell (controller_manager): a
# joint_trajectory_controller that takes the dynamics node's feedforward trajectory with
# command_interfaces [effort] (PID on the position/velocity error + the point's effort), and
# joint_state_broadcaster (/joint_states with the measured effort, for identification).
# The hardware must export, per joint, a command interface effort and state interfaces position,
# velocity and effort: `pt1300 urdf --ros2-control` writes that <ros2_control> block.
#
# Gains, the rule the simulated cell uses by default (docs/SIM_CELL.md): a PD per joint with
# both poles at -omega, omega = 2 pi 5 Hz (zeta = 1), on the nominal diagonal inertia with the
# rotors, m = M_jj + N^2 J_m, at the paper's start pose with the YAML's 300 kg payload:
#   p = omega^2 m, d = 2 zeta omega m, i = 0 (3 significant figures).
# Tune them on the robot; the dynamics node's effort makes the PID's work small.
controller_manager:
  ros__parameters:
    update_rate: 1000  # Hz; the dynamics node's controller_period is 1 / this

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    arm_controller:
      type: joint_trajectory_controller/JointTrajectoryController

arm_controller:
  ros__parameters:
    joints: [joint_1, joint_2, joint_3, joint_4]
    command_interfaces: [effort]
    state_interfaces: [position, velocity]
    allow_partial_joints_goal: false
    allow_nonzero_velocity_at_trajectory_end: false
    interpolation_method: splines
    gains:  # N*m/rad, N*m/(rad s), N*m s/rad
      joint_1: {p: 1890000.0, i: 0.0, d: 120000.0, ff_velocity_scale: 0.0}
      joint_2: {p: 1370000.0, i: 0.0, d: 87400.0, ff_velocity_scale: 0.0}
      joint_3: {p: 1210000.0, i: 0.0, d: 76900.0, ff_velocity_scale: 0.0}
      joint_4: {p: 27600.0, i: 0.0, d: 1760.0, ff_velocity_scale: 0.0}
    constraints:
      goal_time: 0.0
      stopped_velocity_tolerance: 0.01
