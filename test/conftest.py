"""Fixtures shared by test modules.

``ros_workspace`` (the colcon build of this repo into a temporary workspace, ~25 s) is registered
here so that pytest builds it once per session: a module-level import of a fixture makes a
separate fixture per module, and each ROS test module paid the build again.
"""
from ros_fixtures import ros_workspace  # noqa: F401
