"""ROS 2 glue of the dynamics node (docs/NODE.md, "Design").

ROS-free, importable without rclpy: :mod:`.engine` (answers, order, payload, playback),
:mod:`.validate` (every input check), :mod:`.parameters` (the parameter table),
:mod:`.diagnostics` (accounting and levels), :mod:`.cdr` (raw JointTrajectory bytes),
:mod:`.worker` (the trajectory thread), :mod:`.runtime` (process tuning). Needing the ROS message
packages: :mod:`.convert` (messages) and :mod:`.services`.
"""
