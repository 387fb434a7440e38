"""ROS-free packaging of the library and the ``pt1300`` CLI (``pip install .``).

The ROS 2 package (interfaces, node, executables in ``lib/pt1300_dynamics``, URDF, launch) is
built by colcon from ``CMakeLists.txt`` and ``package.xml``; this file is not used there.
"""

import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import find_packages, setup

# package.xml is the one source of the version (colcon, rosdep and bloom read it there)
VERSION = ET.parse(Path(__file__).with_name('package.xml')).getroot().findtext('version').strip()

setup(
    name='pt1300_dynamics',
    version=VERSION,
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    # config/pt1300.yaml is found in <prefix>/share/pt1300_dynamics/config (model.py)
    data_files=[
        ('share/pt1300_dynamics', ['package.xml']),
        ('share/pt1300_dynamics/config', ['config/pt1300.yaml', 'config/fastdds_node.xml']),
    ],
    install_requires=['numpy', 'pyyaml'],
    extras_require={'plot': ['matplotlib']},
    zip_safe=True,
    maintainer='pt1300_dynamics developers',
    maintainer_email='dev@pt1300.invalid',
    description='PT1300 palletizing robot kinematics and Kane closed-chain inverse dynamics',
    license='Apache-2.0',
    entry_points={'console_scripts': ['pt1300 = pt1300_dynamics.cli:main']},
)
