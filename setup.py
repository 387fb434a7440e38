"""ROS-free packaging of the library and the ``pt1300`` CLI (``pip install .``).

The ROS 2 package (interfaces, node, executables in ``lib/pt1300_dynamics``, URDF, launch) is
built by colcon from ``CMakeLists.txt`` and ``package.xml``; this file is not used there.
"""

from setuptools import find_packages, setup

setup(
    name='pt1300_dynamics',
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    # config/pt1300.yaml is found in <prefix>/share/pt1300_dynamics/config (model.py)
    data_files=[('share/pt1300_dynamics/config', ['config/pt1300.yaml'])],
    install_requires=['numpy', 'pyyaml'],
    extras_require={'plot': ['matplotlib']},
    zip_safe=True,
    maintainer='pt1300_dynamics developers',
    maintainer_email='dev@pt1300.invalid',
    description='PT1300 palletizing robot kinematics and Kane closed-chain inverse dynamics',
    license='Apache-2.0',
    entry_points={'console_scripts': ['pt1300 = pt1300_dynamics.cli:main']},
)
