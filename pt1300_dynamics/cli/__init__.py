"""``pt1300``: the core as a command line tool (fk, ik, torque, move, urdf, loads, validate).

Every subcommand calls the same library functions as the ROS node and services. SI units and
radians unless ``--deg`` is given. Exit status: 0 success, 1 infeasible request (IK failure, move
out of limits), 2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..core.model import ConfigError
from ..core.motion import PlanningError
from .validate import report_argv

__all__ = ['main', 'build_parser']

# The subcommand groups, one module each with its register(sub, common), in the order of
# `pt1300 --help`: a new subcommand is a module here and its line in this list.
GROUPS = (
    'kinematics',  # fk, ik
    'dynamics',  # torque, move
    'design',  # size, max-payload, fastest, cycle, simulate
    'urdf',
    'loads',  # loads, load-diagram
    'ident',  # excite, identify
    'bag',  # record, replay
    'monitor',  # monitor-calibrate
    'validate',
)


def build_parser():
    """The argparse parser of ``pt1300``."""
    p = argparse.ArgumentParser(prog='pt1300', description=__doc__.splitlines()[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--config', default=None, help='robot YAML (default: packaged PT1300)')
    common.add_argument(
        '--model',
        choices=('full', 'paper'),
        default=None,
        help="body set (default: the config file's)",
    )
    common.add_argument('--json', action='store_true', help='machine-readable output')
    sub = p.add_subparsers(dest='command', required=True)
    for group in GROUPS:
        importlib.import_module(f'.{group}', __name__).register(sub, common)
    return p


def main(argv=None):
    """Run ``pt1300``; returns the exit status."""
    parser = build_parser()
    rest = report_argv(argv)
    args = parser.parse_args(['validate'] if rest is not None else argv)
    if rest is not None:
        args.validate_args = rest
    if args.command == 'ik' and len(args.pose) not in (3, 4):
        parser.error(f'ik takes x y z [yaw], got {len(args.pose)} numbers')
    try:
        return args.func(args)
    except PlanningError as exc:
        print(f'pt1300 {args.command}: move not feasible: {exc}', file=sys.stderr)
        return 1
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f'pt1300 {args.command}: error: {exc}', file=sys.stderr)
        return 2
