"""``pt1300 urdf``: the robot description generated from the config."""

from __future__ import annotations

import sys

from .common import robot_of


def cmd_urdf(args):
    from ..core.urdf import robot_urdf

    text = robot_urdf(robot_of(args))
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
    ur.set_defaults(func=cmd_urdf)
