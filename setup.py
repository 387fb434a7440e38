"""Packaging for pt1300_dynamics: a plain Python package and an ament_python ROS 2 package."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'pt1300_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['numpy', 'pyyaml'],
    extras_require={'plot': ['matplotlib']},
    zip_safe=True,
    maintainer='pt1300_dynamics developers',
    maintainer_email='dev@pt1300.invalid',
    description='PT1300 palletizing robot kinematics and Kane closed-chain inverse dynamics',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pt1300 = pt1300_dynamics.cli:main',
            'dynamics_node = pt1300_dynamics.node:main',
        ],
    },
)
