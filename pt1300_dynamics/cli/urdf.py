"""``pt1300 urdf``: the robot description generated from the config."""

from __future__ import annotations

import sys

from .common import robot_of


def cmd_urdf(args):
    from ..core.urdf import robot_urdf

    text = robot_urdf(
        robot_of(args), ros2_control=args.ros2_control, hardware_plugin=args.hardware_plugin
    )
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    ur = sub.add_parser(
        'urdf',
        help='robot description (URDF, mimic joints for the closed '
        'chain, payload not included) generated from the config',
    )
    ur.add_argument('--config', default=None, help='robot YAML (default: packaged PT1300)')
    ur.add_argument(
        '--model',
        choices=('full', 'paper'),
        default=None,
        help="body set (default: the config file's)",
    )
    ur.add_argument('--out', default=None, help='write to this file (default: stdout)')
    ur.add_argument(
        '--ros2-control',
        action='store_true',
        help='append the <ros2_control> block: per joint command interface effort, state '
        'interfaces position, velocity, effort (what config/controllers.yaml needs)',
    )
    ur.add_argument(
        '--hardware-plugin',
        default='mock_components/GenericSystem',
        metavar='PLUGIN',
        help='with --ros2-control: the hardware plugin (default %(default)s; on a cell the '
        "robot's)",
    )
    ur.set_defaults(func=cmd_urdf)
