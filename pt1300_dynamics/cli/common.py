"""What the ``pt1300`` subcommands share: the robot of the options, angle units, output, payloads.

Each subcommand group (``cli/kinematics.py``, ``cli/design.py``, ...) registers its parsers with
``register(sub, common)`` and calls these.
"""

from __future__ import annotations

import json

import numpy as np

from ..core.kinematics import BRANCHES
from ..core.model import load_robot, make_payload, payload_from_moments
from ..core.motion import plan_linear_move

__all__ = [
    'add_move_args',
    'add_payload_args',
    'angles_in',
    'emit',
    'fmt',
    'full_payload',
    'move_trajectory',
    'robot_of',
]


def robot_of(args):
    """The robot of ``--config`` and ``--model``."""
    robot = load_robot(args.config, model=args.model)
    return robot


def angles_in(values, deg):
    """``values`` as a float array in radians (converted from degrees when ``deg``)."""
    v = np.asarray(values, dtype=float)
    return np.radians(v) if deg else v


def fmt(values, deg=False):
    """``[a, b, ...]`` with six decimals (in degrees when ``deg``)."""
    v = np.degrees(values) if deg else np.asarray(values)
    return '[' + ', '.join(f'{x:.6f}' for x in v) + ']'


def emit(args, payload, text):
    """Print ``payload`` as JSON under ``--json``, else ``text``."""
    print(json.dumps(payload) if args.json else text)


def move_trajectory(args, robot):
    """``(t, q, qd, qdd)`` of ``--trajectory FILE.csv`` or of ``--start/--goal/--duration``."""
    if args.trajectory:
        from ..design.engineering import read_trajectory_csv

        return read_trajectory_csv(args.trajectory, robot.joint_names)
    if not (args.start and args.goal and args.duration):
        raise ValueError('give --start, --goal and --duration, or --trajectory FILE.csv')
    traj = plan_linear_move(
        robot, args.start, args.goal, args.duration, dt=args.dt, branch=args.branch
    )
    return traj.t, traj.q, traj.qd, traj.qdd


def full_payload(args, robot):
    """``robot`` with the payload of ``--payload``/``--payload-com``/``--payload-inertia``.

    Returns the robot and the ``payload_mass`` override to pass on (None once applied whole).
    """
    com = getattr(args, 'payload_com', None)
    inertia = getattr(args, 'payload_inertia', None)
    if com is None and inertia is None:
        return robot, getattr(args, 'payload', None)
    if inertia is not None and len(inertia) not in (3, 6):
        raise ValueError(
            f'--payload-inertia takes Ixx Iyy Izz [Ixy Ixz Iyz], got {len(inertia)} numbers'
        )
    spec = robot.payload_spec
    given = getattr(args, 'payload', None)
    mass = spec.mass if given is None else given
    if inertia is not None and len(inertia) == 6:
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        pay = payload_from_moments(
            mass, spec.com if com is None else com, ixx, ixy, ixz, iyy, iyz, izz
        )
    else:
        pay = make_payload(
            mass, spec.com if com is None else com, spec.inertia if inertia is None else inertia
        )
    return robot.with_payload(*pay), None


def add_move_args(sp, required):
    """``--start``, ``--goal``, ``--payload`` and ``--branch`` of a line move."""
    sp.add_argument('--start', type=float, nargs='+', required=required, help='x y z [yaw]')
    sp.add_argument('--goal', type=float, nargs='+', required=required, help='x y z [yaw]')
    sp.add_argument('--payload', type=float, default=None, help='payload mass, kg')
    sp.add_argument('--branch', choices=BRANCHES, default='elbow_up')


def add_payload_args(sp):
    """``--payload-com`` and ``--payload-inertia``: a full payload (see :func:`full_payload`)."""
    sp.add_argument(
        '--payload-com',
        type=float,
        nargs=3,
        default=None,
        metavar='C',
        help='payload COM in the tool frame, m (full payload)',
    )
    sp.add_argument(
        '--payload-inertia',
        type=float,
        nargs='+',
        default=None,
        metavar='I',
        help='payload inertia about its COM, tool axes: Ixx Iyy Izz [Ixy Ixz Iyz], kg m^2',
    )
