"""The physics, numpy (and pyyaml) only: the robot YAML, kinematics, Kane dynamics, loads.

Nothing here imports another layer of the package; :mod:`pt1300_dynamics` re-exports the
public functions.
"""
