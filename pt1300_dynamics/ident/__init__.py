"""Identifying the robot's dynamic parameters from measured torques: regressor, fit, excitation."""
