"""What a controller consumes or does, ROS-free (numpy).

JTC-ready feedforward, stream rates, and monitoring (momentum observer: external torque,
collision, payload).
"""
