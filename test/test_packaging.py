"""Packaging as a ROS user gets it: no shadows of removed modules, one version.

The root package is ament_cmake: colcon installs rosidl's generated ``pt1300_dynamics.msg``
and ``.srv`` and the library into one Python package directory. A module deleted from the
source must not stay importable, neither from an earlier install nor, in a source checkout,
from the installed copy (pt1300_dynamics/interface_finder.py takes only msg/ and srv/ there).
"""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from ros_fixtures import REPO, colcon_build, requires_ros

import pt1300_dynamics as pt

pytestmark = requires_ros


def _installed_package(ros_workspace):
    site = sorted(Path(ros_workspace['prefix'], 'lib').glob('python3*/site-packages'))[0]
    return site, site / 'pt1300_dynamics'


def test_a_module_deleted_from_the_source_leaves_the_install_at_the_next_build(ros_workspace):
    _, installed = _installed_package(ros_workspace)
    stale = installed / 'core' / 'deleted_module.py'  # what an earlier build of it left
    stale.write_text('VALUE = 1\n')
    proc = colcon_build(ros_workspace['root'])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert not stale.exists()
    assert (installed / 'msg' / '__init__.py').is_file()  # the generated interfaces stay
    assert (installed / 'core' / 'dynamics.py').is_file()


def test_a_source_checkout_takes_only_the_generated_interfaces_from_an_install(ros_workspace):
    site, installed = _installed_package(ros_workspace)
    extra = installed / 'only_in_the_install.py'
    extra.write_text('VALUE = 1\n')
    code = (
        'import sys; sys.path.append(sys.argv[1]); import pt1300_dynamics, pt1300_dynamics.msg\n'
        'assert pt1300_dynamics.__path__ == [sys.argv[2]], pt1300_dynamics.__path__\n'
        'assert pt1300_dynamics.msg.__file__.startswith(sys.argv[1]), pt1300_dynamics.msg\n'
        'from pt1300_dynamics.msg import EffortComponents\n'
        'try:\n'
        '    import pt1300_dynamics.only_in_the_install\n'
        'except ModuleNotFoundError:\n'
        '    print("not found")\n'
    )
    try:
        out = subprocess.run(
            [sys.executable, '-c', code, str(site), str(REPO / 'pt1300_dynamics')],
            env=ros_workspace['env'] | {'PYTHONPATH': str(REPO)},
            capture_output=True,
            text=True,
            cwd=str(REPO),
        )
    finally:
        extra.unlink()
    assert out.returncode == 0 and out.stdout.strip() == 'not found', out.stdout + out.stderr


def test_package_xml_is_the_one_source_of_the_version(ros_workspace):
    version = ET.parse(REPO / 'package.xml').getroot().findtext('version')
    assert pt.__version__ == version
    setup = subprocess.run(
        [sys.executable, 'setup.py', '--version'], cwd=REPO, capture_output=True, text=True
    )
    assert setup.stdout.strip().splitlines()[-1] == version, setup.stderr
    installed = Path(ros_workspace['prefix'], 'share', 'pt1300_dynamics', 'package.xml')
    assert ET.parse(installed).getroot().findtext('version') == version
    code = 'import pt1300_dynamics as p; print(p.__version__); print(p.__file__)'
    got = subprocess.run(  # the installed copy, as a sourced workspace imports it
        [sys.executable, '-c', code],
        env=ros_workspace['env'],
        capture_output=True,
        text=True,
        cwd='/',
    )
    assert got.returncode == 0, got.stderr
    got_version, got_file = got.stdout.split()
    assert got_version == version and got_file.startswith(str(ros_workspace['root']))
