# The simulated cell's trajectory controller after one update, with the fields of
# control_msgs/JointTrajectoryControllerState that a joint_trajectory_controller with
# command_interfaces [effort] fills, plus when its trajectory started.
std_msgs/Header header                         # stamp: the update's time (sim time)
string[] joint_names                           # the controller's joints, in its order
trajectory_msgs/JointTrajectoryPoint reference # desired at the stamp: positions, velocities,
                                               # accelerations, effort
trajectory_msgs/JointTrajectoryPoint feedback  # measured positions and velocities
trajectory_msgs/JointTrajectoryPoint error     # reference - feedback (positions, velocities)
trajectory_msgs/JointTrajectoryPoint output    # effort commanded (before the effort limits)
builtin_interfaces/Time trajectory_start       # start of the trajectory sampled (0: none yet)
bool holding                                   # the controller's own hold (effort 0 + PID)
