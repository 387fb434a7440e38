"""``pt1300 torque`` and ``pt1300 move``: Kane torques of a state, a move with its feedforward."""

from __future__ import annotations

import json

import numpy as np

from ..core.drive import drive_torques
from ..core.dynamics import inverse_dynamics
from ..core.kinematics import BRANCHES
from ..design import analysis
from .common import angles_in, robot_of


def cmd_torque(args):
    robot = robot_of(args)
    q = angles_in(args.q, args.deg)
    qd = angles_in(args.qd, args.deg)
    qdd = angles_in(args.qdd, args.deg)
    if args.drive:
        eff = drive_torques(robot, q, qd, qdd, payload_mass=args.payload)
        cols = ('total', 'inertial', 'coriolis', 'gravity', 'friction', 'motor')
    else:
        eff = inverse_dynamics(robot, q, qd, qdd, payload_mass=args.payload)
        cols = ('total', 'inertial', 'coriolis', 'gravity')
    if args.json:
        print(json.dumps({k: np.asarray(getattr(eff, k)).tolist() for k in cols}))
        return 0
    print(f'{"joint":<10}' + ''.join(f'{c:>14}' for c in cols) + '   [N m]')
    for j, name in enumerate(robot.joint_names):
        print(f'{name:<10}' + ''.join(f'{getattr(eff, k)[j]:14.3f}' for k in cols))
    return 0


def format_summary(robot, move):
    """The per-axis table printed by ``pt1300 move``."""
    s = move.summary
    lines = [
        f'{"joint":<10}{"peak |tau|":>12}{"at t":>9}{"RMS tau":>12}{"peak speed":>12}'
        f'{"peak power":>12}{"limit use":>11}',
        f'{"":<10}{"[N m]":>12}{"[s]":>9}{"[N m]":>12}{"[rad/s]":>12}{"[kW]":>12}{"[%]":>11}',
    ]
    for j, name in enumerate(robot.joint_names):
        use = 100.0 * s.peak_torque[j] / robot.limits.effort[j]
        lines.append(
            f'{name:<10}{s.peak_torque[j]:12.1f}{s.peak_time[j]:9.3f}'
            f'{s.rms_torque[j]:12.1f}{s.peak_speed[j]:12.4f}'
            f'{s.peak_power[j] / 1000.0:12.3f}{use:11.1f}'
        )
    return '\n'.join(lines)


def cmd_move(args):
    robot = robot_of(args)
    move = analysis.plan_move(
        robot,
        args.start,
        args.goal,
        args.duration,
        dt=args.dt,
        payload_mass=args.payload,
        branch=args.branch,
    )
    if args.json:
        print(json.dumps({k: v.tolist() for k, v in move.summary._asdict().items()}))
    else:
        n = len(move.trajectory.t)
        print(
            f'{robot.name} {robot.model} body set, payload {move.payload_mass:g} kg, '
            f'{np.round(args.start, 4).tolist()} -> {np.round(args.goal, 4).tolist()} m in '
            f'{args.duration:g} s (modified trapezoid, {n} samples)'
        )
        print(format_summary(robot, move))
    if args.csv:
        analysis.write_move_csv(args.csv, move, robot.joint_names)
    if args.plot:
        analysis.plot_move(
            args.plot,
            move,
            title=f'{robot.name} ({robot.model}), payload '
            f'{move.payload_mass:g} kg, T = {args.duration:g} s',
        )
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    tq = sub.add_parser('torque', parents=[common], help='Kane torques for one state (eq 6-7)')
    tq.add_argument('--q', type=float, nargs=4, required=True)
    tq.add_argument('--qd', type=float, nargs=4, default=[0.0] * 4)
    tq.add_argument('--qdd', type=float, nargs=4, default=[0.0] * 4)
    tq.add_argument('--payload', type=float, default=None, help='payload mass, kg')
    tq.add_argument('--deg', action='store_true', help='q, qd, qdd in degrees (per s, per s^2)')
    tq.add_argument(
        '--drive',
        action='store_true',
        help='add the drive train: rotor inertia, friction, motor-side torque',
    )
    tq.set_defaults(func=cmd_torque)

    mv = sub.add_parser(
        'move',
        parents=[common],
        help='modified-trapezoid line move with its feedforward (paper sec. 3)',
    )
    mv.add_argument('--start', type=float, nargs='+', required=True, help='x y z [yaw]')
    mv.add_argument('--goal', type=float, nargs='+', required=True, help='x y z [yaw]')
    mv.add_argument('--duration', type=float, required=True, help='s')
    mv.add_argument('--payload', type=float, default=None, help='payload mass, kg')
    mv.add_argument('--dt', type=float, default=0.001, help='sample period, s')
    mv.add_argument('--branch', choices=BRANCHES, default='elbow_up')
    mv.add_argument('--csv', default=None, help='write the samples to this CSV file')
    mv.add_argument('--plot', default=None, help='write a Fig-7-style PNG')
    mv.set_defaults(func=cmd_move)
