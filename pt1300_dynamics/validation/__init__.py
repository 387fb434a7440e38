"""Independent checks of the Kane core: MuJoCo, Pinocchio and a sympy Lagrangian.

Each engine is built from the same robot YAML as the core and is compared with
:func:`pt1300_dynamics.inverse_dynamics` in the tests and in ``make validate``:

- :mod:`pt1300_dynamics.core.linkage` (core) turns the YAML bodies into the physical spanning tree
  (hinges at the body origins, loops found from the bodies' common points) and the constant map
  ``G = dq_all/dq``;
- :mod:`.mujoco_model` writes that tree as MJCF with the loops closed by ``<equality><connect>``;
- :mod:`.pinocchio_model` builds the same tree in Pinocchio, loops cut;
- :mod:`.lagrange` derives the Lagrangian of a body set symbolically with sympy;
- :mod:`.report` runs all three and writes ``docs/VALIDATION.md``.

The engines (``mujoco``, ``pin``, ``sympy``) are imported by the modules that need them only, so
importing this package costs nothing.
"""
