"""``pt1300``: the core as a command line tool (fk, ik, torque, move, validate).

Every subcommand calls the same library functions as the ROS node and services. SI units and
radians unless ``--deg`` is given. Exit status: 0 success, 1 infeasible request (IK failure, move
out of limits), 2 bad arguments or configuration.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import analysis
from .dynamics import inverse_dynamics
from .kinematics import BRANCHES, forward_kinematics, inverse_kinematics
from .model import ConfigError, load_robot
from .motion import PlanningError

__all__ = ['main', 'build_parser']


def _robot(args):
    robot = load_robot(args.config, model=args.model)
    return robot


def _angles_in(values, deg):
    v = np.asarray(values, dtype=float)
    return np.radians(v) if deg else v


def _fmt(values, deg=False):
    v = np.degrees(values) if deg else np.asarray(values)
    return '[' + ', '.join(f'{x:.6f}' for x in v) + ']'


def _emit(args, payload, text):
    print(json.dumps(payload) if args.json else text)


def cmd_fk(args):
    robot = _robot(args)
    q = _angles_in(args.q, args.deg)
    pose = forward_kinematics(robot, q)
    yaw = np.degrees(pose[3]) if args.deg else pose[3]
    _emit(args, {'pose': pose.tolist()},
          f'x y z = {_fmt(pose[:3])} m, yaw = {yaw:.6f} {"deg" if args.deg else "rad"}')
    return 0


def cmd_ik(args):
    robot = _robot(args)
    pose = np.array(list(args.pose) + [0.0] * (4 - len(args.pose)), dtype=float)
    if args.deg:
        pose[3] = np.radians(pose[3])
    res = inverse_kinematics(robot, pose, branch=args.branch)
    if not res.success:
        _emit(args, {'success': False, 'reason': res.reason}, f'IK failed: {res.reason}')
        return 1
    _emit(args, {'success': True, 'q': res.q.tolist()},
          f'q = {_fmt(res.q, args.deg)} {"deg" if args.deg else "rad"} ({args.branch})')
    return 0


def cmd_torque(args):
    robot = _robot(args)
    q = _angles_in(args.q, args.deg)
    qd = _angles_in(args.qd, args.deg)
    qdd = _angles_in(args.qdd, args.deg)
    eff = inverse_dynamics(robot, q, qd, qdd, payload_mass=args.payload)
    if args.json:
        print(json.dumps({k: v.tolist() for k, v in eff._asdict().items()}))
        return 0
    print(f'{"joint":<10}{"total":>14}{"inertial":>14}{"velocity":>14}{"gravity":>14}   [N m]')
    for j, name in enumerate(robot.joint_names):
        print(f'{name:<10}' + ''.join(f'{getattr(eff, k)[j]:14.3f}'
                                      for k in ('total', 'inertial', 'velocity', 'gravity')))
    return 0


def format_summary(robot, move):
    """The per-axis table printed by ``pt1300 move``."""
    s = move.summary
    lines = [f'{"joint":<10}{"peak |tau|":>12}{"at t":>9}{"RMS tau":>12}{"peak speed":>12}'
             f'{"peak power":>12}{"limit use":>11}',
             f'{"":<10}{"[N m]":>12}{"[s]":>9}{"[N m]":>12}{"[rad/s]":>12}{"[kW]":>12}{"[%]":>11}']
    for j, name in enumerate(robot.joint_names):
        use = 100.0 * s.peak_torque[j] / robot.limits.effort[j]
        lines.append(f'{name:<10}{s.peak_torque[j]:12.1f}{s.peak_time[j]:9.3f}'
                     f'{s.rms_torque[j]:12.1f}{s.peak_speed[j]:12.4f}'
                     f'{s.peak_power[j] / 1000.0:12.3f}{use:11.1f}')
    return '\n'.join(lines)


def cmd_move(args):
    robot = _robot(args)
    move = analysis.plan_move(robot, args.start, args.goal, args.duration, dt=args.dt,
                              payload_mass=args.payload, branch=args.branch)
    if args.json:
        print(json.dumps({k: v.tolist() for k, v in move.summary._asdict().items()}))
    else:
        n = len(move.trajectory.t)
        print(f'{robot.name} {robot.model} body set, payload {move.payload_mass:g} kg, '
              f'{np.round(args.start, 4).tolist()} -> {np.round(args.goal, 4).tolist()} m in '
              f'{args.duration:g} s (modified trapezoid, {n} samples)')
        print(format_summary(robot, move))
    if args.csv:
        analysis.write_move_csv(args.csv, move, robot.joint_names)
    if args.plot:
        analysis.plot_move(args.plot, move, title=f'{robot.name} ({robot.model}), payload '
                           f'{move.payload_mass:g} kg, T = {args.duration:g} s')
    return 0


def cmd_validate(args):
    from .validation import report
    return report.main(args.validate_args)


def build_parser():
    """The argparse parser of ``pt1300``."""
    p = argparse.ArgumentParser(prog='pt1300', description=__doc__.splitlines()[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--config', default=None, help='robot YAML (default: packaged PT1300)')
    common.add_argument('--model', choices=('full', 'paper'), default=None,
                        help='body set (default: the config file\'s)')
    common.add_argument('--json', action='store_true', help='machine-readable output')
    sub = p.add_subparsers(dest='command', required=True)

    fk = sub.add_parser('fk', parents=[common], help='TCP pose from joint positions (eq 4)')
    fk.add_argument('q', type=float, nargs=4, metavar='Q')
    fk.add_argument('--deg', action='store_true', help='angles in degrees')
    fk.set_defaults(func=cmd_fk)

    ik = sub.add_parser('ik', parents=[common], help='joint positions from a TCP pose (eq 5)')
    ik.add_argument('pose', type=float, nargs='+', metavar='X', help='x y z [yaw] (m, rad)')
    ik.add_argument('--branch', choices=BRANCHES, default='elbow_up')
    ik.add_argument('--deg', action='store_true', help='yaw in and angles out in degrees')
    ik.set_defaults(func=cmd_ik)

    tq = sub.add_parser('torque', parents=[common], help='Kane torques for one state (eq 6-7)')
    tq.add_argument('--q', type=float, nargs=4, required=True)
    tq.add_argument('--qd', type=float, nargs=4, default=[0.0] * 4)
    tq.add_argument('--qdd', type=float, nargs=4, default=[0.0] * 4)
    tq.add_argument('--payload', type=float, default=None, help='payload mass, kg')
    tq.add_argument('--deg', action='store_true', help='q, qd, qdd in degrees (per s, per s^2)')
    tq.set_defaults(func=cmd_torque)

    mv = sub.add_parser('move', parents=[common],
                        help='modified-trapezoid line move with its feedforward (paper sec. 3)')
    mv.add_argument('--start', type=float, nargs='+', required=True, help='x y z [yaw]')
    mv.add_argument('--goal', type=float, nargs='+', required=True, help='x y z [yaw]')
    mv.add_argument('--duration', type=float, required=True, help='s')
    mv.add_argument('--payload', type=float, default=None, help='payload mass, kg')
    mv.add_argument('--dt', type=float, default=0.001, help='sample period, s')
    mv.add_argument('--branch', choices=BRANCHES, default='elbow_up')
    mv.add_argument('--csv', default=None, help='write the samples to this CSV file')
    mv.add_argument('--plot', default=None, help='write a Fig-7-style PNG')
    mv.set_defaults(func=cmd_move)

    va = sub.add_parser('validate', help='compare Kane with MuJoCo, Pinocchio and sympy '
                        '(arguments after it go to the validation report)', add_help=False)
    va.add_argument('validate_args', nargs=argparse.REMAINDER)
    va.set_defaults(func=cmd_validate)
    return p


def main(argv=None):
    """Run ``pt1300``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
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


if __name__ == '__main__':
    sys.exit(main())
