"""The simulated cell, ROS-free: a MuJoCo truth robot a controller drives in lockstep.

- :mod:`.plant`: :class:`~.plant.Plant`, the physical robot: the closed chain of the validation
  prototype (:mod:`pt1300_dynamics.validation.mujoco_model`) with the drive train a real robot
  has (rotor inertia, viscous friction, Coulomb friction as stiction), a payload at ``tool0``
  that can change at run time, external pushes, and joint states as an encoder and the
  actuators report them;
- :mod:`.truth`: truth robots that differ from the YAML a controller is given
  (:func:`~.truth.perturbed_config`);
- :mod:`.cell`: :class:`~.cell.SimCell`, the plant behind the JTC port
  (:mod:`pt1300_dynamics.control.jtc`) in lockstep, and the default gains' rule
  (:func:`~.cell.rule_gains`); ``ros/sim_cell.py`` serves it over ROS;
- :mod:`.tracking`: the tracking error of a recorded run against its planned moves.

It is a test and demo stand-in for a robot behind ros2_control, not a model of any real cell.
MuJoCo is needed by :mod:`.plant` only, imported there, so importing this package costs nothing.
"""
