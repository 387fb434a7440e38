"""``pt1300 size``, ``max-payload``, ``fastest``, ``cycle``, ``simulate``: design answers."""

from __future__ import annotations

import json

import numpy as np

from ..core.motion import plan_linear_move
from ..design import engineering
from .common import (
    add_move_args,
    add_payload_args,
    angles_in,
    full_payload,
    move_trajectory,
    robot_of,
)


def cmd_size(args):
    robot = robot_of(args)
    t, q, qd, qdd = move_trajectory(args, robot)
    s = engineering.motor_sizing(robot, t, q, qd, qdd, payload_mass=args.payload)
    if args.json:
        print(
            json.dumps(
                {
                    k: np.asarray(getattr(s, k)).tolist()
                    for k in s._fields
                    if k not in ('t', 'torque_motor', 'speed_motor')
                }
            )
        )
    else:
        pay = robot.payload_mass if args.payload is None else args.payload
        print(
            f'motor sizing, {robot.model} body set, payload {pay:g} kg, drive train included '
            f'({len(t)} samples over {t[-1] - t[0]:g} s)'
        )
        rows = [
            ('peak |tau| joint [N m]', s.peak_torque_joint, '.1f'),
            ('RMS tau joint [N m]', s.rms_torque_joint, '.1f'),
            ('peak |tau| motor [N m]', s.peak_torque_motor, '.2f'),
            ('RMS tau motor [N m]', s.rms_torque_motor, '.2f'),
            ('peak speed joint [rad/s]', s.peak_speed_joint, '.3f'),
            ('peak speed motor [rpm]', s.peak_speed_motor * 30 / np.pi, '.0f'),
            ('peak power [kW]', s.peak_power / 1000, '.3f'),
            ('energy/cycle motoring [kJ]', s.energy_motoring / 1000, '.3f'),
            ('energy/cycle net [kJ]', s.energy_net / 1000, '.3f'),
            ('margin joint torque [%]', 100 * s.margin_joint_torque, '.1f'),
            ('margin motor peak [%]', 100 * s.margin_motor_peak, '.1f'),
            ('margin motor rated/RMS [%]', 100 * s.margin_motor_rated, '.1f'),
            ('margin motor speed [%]', 100 * s.margin_motor_speed, '.1f'),
            ('margin joint speed [%]', 100 * s.margin_joint_speed, '.1f'),
        ]
        print(f'{"":<28}' + ''.join(f'{n:>11}' for n in robot.joint_names))
        for label, vals, fmt in rows:
            print(f'{label:<28}' + ''.join(f'{v:>11{fmt}}' for v in vals))
    if args.csv:
        engineering.write_sizing_csv(args.csv, robot, s)
    if args.plot:
        engineering.plot_sizing(args.plot, robot, s, title=f'{robot.name} motor operating points')
    return (
        0
        if np.all(np.array([s.margin_joint_torque, s.margin_motor_peak, s.margin_motor_speed]) >= 0)
        else 1
    )


def cmd_max_payload(args):
    robot, _ = full_payload(args, robot_of(args))  # COM and inertia held, the mass is solved
    if args.start or args.goal:
        if not (args.start and args.goal and args.duration):
            raise ValueError('along a move: give --start, --goal and --duration')
        traj = plan_linear_move(robot, args.start, args.goal, args.duration, dt=args.dt)
        res = engineering.max_payload_along(robot, traj, drive=args.drive)
        where = f'along the move, at t = {traj.t[res.sample]:.3f} s'
    else:
        if args.q is None:
            raise ValueError('give --q Q1 Q2 Q3 Q4 (static) or a move (--start/--goal/--duration)')
        res = engineering.max_payload(robot, angles_in(args.q, args.deg), drive=args.drive)
        where = 'at rest'
    if args.json:
        print(json.dumps(res._asdict()))
    elif not res.feasible:
        print(
            f'infeasible even without payload: {robot.joint_names[res.joint]} over its limit '
            f'{where}'
        )
    else:
        print(
            f'max payload {res.mass:.1f} kg {where}; binding joint {robot.joint_names[res.joint]}'
            f' ({robot.limits.effort[res.joint]:g} N m)'
        )
    return 0 if res.feasible else 1


def cmd_fastest(args):
    robot, mass = full_payload(args, robot_of(args))
    res = engineering.fastest_duration(
        robot, args.start, args.goal, payload_mass=mass, drive=args.drive, branch=args.branch
    )
    if args.json:
        print(json.dumps(res._asdict()))
    else:
        print(
            f'fastest feasible duration {res.duration:.4f} s: {robot.joint_names[res.joint]} '
            f'reaches its {res.limit} limit (smallest margin at that T: '
            f'{100 * res.check_margin:.2g} %)'
        )
    return 0


def cmd_cycle(args):
    robot = robot_of(args)
    res = engineering.cycle_time(
        robot, payload_mass=args.payload, dwell=args.dwell, drive=args.drive
    )
    if args.json:
        print(
            json.dumps(
                {
                    'total': res.total,
                    'cycles_per_hour': res.cycles_per_hour,
                    'segments': [list(map(list, s[:2])) + list(s[2:]) for s in res.segments],
                }
            )
        )
        return 0
    for a, b, mass, dur in res.segments:
        print(
            f'{np.round(a, 3).tolist()} -> {np.round(b, 3).tolist()} m, payload {mass:g} kg: '
            f'{dur:.3f} s'
        )
    print(
        f'cycle {res.total:.3f} s (dwell {args.dwell:g} s at pick and place): '
        f'{res.cycles_per_hour:.0f} cycles per hour'
    )
    return 0


def cmd_simulate(args):
    robot = robot_of(args)
    kw = dict(kp=args.kp, kd=args.kd, q0_offset=args.offset, dt=args.dt, payload_mass=args.payload)
    with_ff = engineering.simulate_tracking(
        robot, args.start, args.goal, args.duration, feedforward=True, **kw
    )
    without = engineering.simulate_tracking(
        robot, args.start, args.goal, args.duration, feedforward=False, **kw
    )
    for label, sim in (('PD + feedforward', with_ff), ('PD only', without)):
        err = np.max(np.abs(sim.error[len(sim.t) // 10 :]), axis=0)
        print(
            f'{label:<18} max |error| after the first 10 %: '
            + ', '.join(f'{np.degrees(e):.4f}' for e in err)
            + ' deg'
        )
    if args.plot:
        engineering.plot_tracking(
            args.plot,
            robot,
            with_ff,
            without,
            title='tracking error with and without the Kane feedforward',
        )
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    sz = sub.add_parser(
        'size',
        parents=[common],
        help='motor sizing report of a move or a recorded trajectory (drive train included)',
    )
    add_move_args(sz, False)
    sz.add_argument('--duration', type=float, default=None, help='s')
    sz.add_argument('--dt', type=float, default=0.001)
    sz.add_argument('--trajectory', default=None, help='CSV with t, q_<joint> (pt1300 move --csv)')
    sz.add_argument('--csv', default=None)
    sz.add_argument('--plot', default=None, help='operating points over the motor envelope')
    sz.set_defaults(func=cmd_size)

    mp = sub.add_parser(
        'max-payload',
        parents=[common],
        help='largest payload within the torque limits, at rest or along a move',
    )
    mp.add_argument('--q', type=float, nargs=4, default=None)
    mp.add_argument('--deg', action='store_true')
    mp.add_argument('--start', type=float, nargs='+', default=None)
    mp.add_argument('--goal', type=float, nargs='+', default=None)
    mp.add_argument('--duration', type=float, default=None)
    mp.add_argument('--dt', type=float, default=0.001)
    mp.add_argument('--drive', action='store_true', help='include rotor inertia and friction')
    add_payload_args(mp)
    mp.set_defaults(func=cmd_max_payload)

    fa = sub.add_parser(
        'fastest',
        parents=[common],
        help='shortest feasible modified-trapezoid duration of a line move',
    )
    add_move_args(fa, True)
    fa.add_argument('--drive', action='store_true', help='include rotor inertia and friction')
    add_payload_args(fa)
    fa.set_defaults(func=cmd_fastest)

    cy = sub.add_parser(
        'cycle',
        parents=[common],
        help='standard 400/2000/400 mm palletizing '
        'cycle at the fastest feasible speed: cycles per hour',
    )
    cy.add_argument('--payload', type=float, default=None)
    cy.add_argument('--dwell', type=float, default=0.0, help='gripper time at pick and place, s')
    cy.add_argument('--drive', action='store_true')
    cy.set_defaults(func=cmd_cycle)

    si = sub.add_parser(
        'simulate',
        parents=[common],
        help='PD tracking with and without the Kane feedforward (forward dynamics, RK4)',
    )
    add_move_args(si, True)
    si.add_argument('--duration', type=float, required=True)
    si.add_argument('--kp', type=float, nargs=4, default=[4e5, 4e5, 4e5, 4e4])
    si.add_argument('--kd', type=float, nargs=4, default=[2.4e4, 2.4e4, 2.4e4, 2.4e3])
    si.add_argument(
        '--offset',
        type=float,
        nargs=4,
        default=[0.0, 0.01, -0.01, 0.0],
        help='start perturbation, rad',
    )
    si.add_argument('--dt', type=float, default=1e-3)
    si.add_argument('--plot', default=None)
    si.set_defaults(func=cmd_simulate)
