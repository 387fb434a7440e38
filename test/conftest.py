"""Fixtures and collection rules shared by test modules.

``ros_workspace`` (the colcon build of this repo into a temporary workspace) is registered
here so that pytest builds it once per session: a module-level import of a fixture makes a
separate fixture per module, and each ROS test module paid the build again.

Modules that need this repository's venv-only tools (the reference engines, hypothesis) are
skipped with a reason where a tool is missing, e.g. under ``colcon test`` on a ROS host that
has none of them; ``make test`` installs them all.
"""

import importlib.util

import pytest
from ros_fixtures import ros_workspace  # noqa: F401

VENV_ONLY = {
    'test_validation_mujoco.py': ('mujoco',),
    'test_validation_mujoco_loads.py': ('mujoco',),
    'test_sim_plant.py': ('mujoco',),
    'test_sim_cell.py': ('mujoco',),
    'test_sim_cell_ros.py': ('mujoco',),
    'test_validation_pinocchio.py': ('pinocchio',),
    'test_validation_lagrange.py': ('sympy',),
    'test_urdf.py': ('pinocchio',),
    'test_regressor.py': ('pinocchio',),
    'test_identification.py': ('mujoco', 'pinocchio', 'scipy', 'cvxpy', 'clarabel'),
    'test_cli_identify.py': ('scipy', 'cvxpy', 'clarabel'),
    'test_filtered_rates.py': ('scipy',),
    'test_bag.py': ('rosbags',),
    'test_excitation_fade.py': ('scipy',),
    'test_cdr.py': ('hypothesis',),
    'test_fuzz_node.py': ('hypothesis',),
}


class _MissingTools(pytest.File):
    reason = ''

    def collect(self):
        pytest.skip(self.reason)


def pytest_pycollect_makemodule(module_path, parent):
    missing = [
        m for m in VENV_ONLY.get(module_path.name, ()) if importlib.util.find_spec(m) is None
    ]
    if missing:
        item = _MissingTools.from_parent(parent, path=module_path)
        item.reason = f'needs {", ".join(missing)} (venv-only; make test installs it)'
        return item
    return None
