"""``pt1300 fk`` and ``pt1300 ik``: the TCP pose of joint positions and back (eq 4-5)."""

from __future__ import annotations

import numpy as np

from ..core.kinematics import BRANCHES, forward_kinematics, inverse_kinematics
from .common import angles_in, emit, fmt, robot_of


def cmd_fk(args):
    robot = robot_of(args)
    q = angles_in(args.q, args.deg)
    pose = forward_kinematics(robot, q)
    yaw = np.degrees(pose[3]) if args.deg else pose[3]
    emit(
        args,
        {'pose': pose.tolist()},
        f'x y z = {fmt(pose[:3])} m, yaw = {yaw:.6f} {"deg" if args.deg else "rad"}',
    )
    return 0


def cmd_ik(args):
    robot = robot_of(args)
    pose = np.array(list(args.pose) + [0.0] * (4 - len(args.pose)), dtype=float)
    if args.deg:
        pose[3] = np.radians(pose[3])
    res = inverse_kinematics(robot, pose, branch=args.branch)
    if not res.success:
        emit(args, {'success': False, 'reason': res.reason}, f'IK failed: {res.reason}')
        return 1
    emit(
        args,
        {'success': True, 'q': res.q.tolist()},
        f'q = {fmt(res.q, args.deg)} {"deg" if args.deg else "rad"} ({args.branch})',
    )
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    fk = sub.add_parser('fk', parents=[common], help='TCP pose from joint positions (eq 4)')
    fk.add_argument('q', type=float, nargs=4, metavar='Q')
    fk.add_argument('--deg', action='store_true', help='angles in degrees')
    fk.set_defaults(func=cmd_fk)

    ik = sub.add_parser('ik', parents=[common], help='joint positions from a TCP pose (eq 5)')
    ik.add_argument('pose', type=float, nargs='+', metavar='X', help='x y z [yaw] (m, rad)')
    ik.add_argument('--branch', choices=BRANCHES, default='elbow_up')
    ik.add_argument('--deg', action='store_true', help='yaw in and angles out in degrees')
    ik.set_defaults(func=cmd_ik)
