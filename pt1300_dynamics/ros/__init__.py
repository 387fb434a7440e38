"""ROS 2 glue of the dynamics node.

:mod:`.trajectory` is numpy only (validation, spline derivatives, playback sampling) and imports
without ROS; :mod:`.convert` builds messages and needs the ROS message packages.
"""
