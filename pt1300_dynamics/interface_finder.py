"""Where a source checkout finds the ROS interfaces colcon generated (pt1300_dynamics.msg/.srv).

rosidl generates the Python of ``msg_defs/`` into the *installed* copy of this package (the
root package is ament_cmake: the library is installed into the same directory). A checkout
used in place (``make test``, ``python -m pt1300_dynamics.cli``) has no ``msg/`` or ``srv/`` of
its own; this finder resolves exactly those two subpackages and their typesupport extensions
from another ``pt1300_dynamics`` directory on ``sys.path``. Every other module comes from the
checkout alone, so a module deleted from the source cannot be imported from an installed copy.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from pathlib import Path

__all__ = ['install_interface_finder', 'GENERATED']

GENERATED = ('msg', 'srv')
_TYPESUPPORT = 'pt1300_dynamics_s__'  # the rosidl extension modules' prefix


class _InterfaceFinder(importlib.abc.MetaPathFinder):
    def __init__(self, package_dir):
        self._own = Path(package_dir).resolve()

    def find_spec(self, fullname, path, target=None):
        pkg, _, name = fullname.partition('.')
        if pkg != 'pt1300_dynamics' or not (name in GENERATED or name.startswith(_TYPESUPPORT)):
            return None
        for entry in sys.path:
            base = Path(entry or '.') / 'pt1300_dynamics'
            if not base.is_dir() or base.resolve() == self._own:
                continue
            spec = importlib.machinery.PathFinder.find_spec(fullname, [str(base)])
            if spec is not None:
                return spec
        return None


def install_interface_finder(package_dir):
    """Resolve the generated interfaces of a checkout at ``package_dir`` (idempotent)."""
    if (Path(package_dir) / 'msg').is_dir():
        return  # an installed copy: its own generated interfaces
    if not any(isinstance(f, _InterfaceFinder) for f in sys.meta_path):
        sys.meta_path.append(_InterfaceFinder(package_dir))
