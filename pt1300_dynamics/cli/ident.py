"""``pt1300 excite`` and ``pt1300 identify``: the excitation to run, the fit of its record.

``excite --send`` publishes through :mod:`pt1300_dynamics.ros.send` (rclpy, imported inside the
subcommand); ``identify --bag`` reads a rosbag2 through :mod:`pt1300_dynamics.ident.bag`.
"""

from __future__ import annotations

import csv
import json
import sys

import numpy as np

from .common import robot_of as _robot


def cmd_excite(args):
    from ..ident import excitation

    if not (args.out or args.send):
        raise ValueError('give --out FILE.csv, --send TOPIC, or both')
    robot = _robot(args)
    exc = excitation.design_excitation(
        robot,
        period=args.period,
        harmonics=args.harmonics,
        dt=args.dt,
        payload_mass=args.payload,
        max_acceleration=args.max_acceleration,
        margin=args.margin,
        seed=args.seed,
        maxiter=args.maxiter,
        restarts=args.restarts,
    )
    fade = args.fade if args.fade is not None or not args.send else exc.period
    if fade is None:
        t = np.arange(args.periods * len(exc.t)) * args.dt
        q, qd, qdd = excitation.fourier_series(exc.coefficients, exc.period, t)
        margins, start = exc.margins, None
    else:  # from rest to rest
        played = excitation.faded_excitation(
            robot,
            exc,
            periods=args.periods,
            fade=fade,
            dt=args.dt,
            payload_mass=args.payload,
            max_acceleration=args.max_acceleration,
        )
        t, q, qd, qdd = played.t, played.q, played.qd, played.qdd
        margins, start = played.margins, played.start
    if args.out:
        with open(args.out, 'w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(['t'] + [f'{k}_{n}' for k in ('q', 'qd', 'qdd') for n in robot.joint_names])
            w.writerows(np.column_stack([t, q, qd, qdd]).tolist())
    if args.send:
        try:
            from ..ros.send import joint_trajectory_message, send_trajectory
        except ImportError as exc_:
            print(f'pt1300 excite --send needs rclpy (a ROS 2 Jazzy): {exc_}', file=sys.stderr)
            return 2
        msg = joint_trajectory_message(robot.joint_names, t, q, qd, qdd)
        try:
            send_trajectory(args.send, msg, wait=args.wait, subscribers=args.subscribers)
        except TimeoutError as err:
            print(f'pt1300 excite: {err}', file=sys.stderr)
            return 1
    if not exc.improved:
        print(f'warning: {exc.message}', file=sys.stderr)
    report = {
        'condition': exc.condition,
        'margins': margins,
        'samples': len(t),
        'improved': exc.improved,
        'message': exc.message,
    }
    if start is not None:
        report.update(fade=fade, duration=float(t[-1]), start=start.tolist())
    if args.send:
        report['sent'] = args.send
    if args.json:
        print(json.dumps(report))
        return 0
    what = f'{args.harmonics} harmonics, period {exc.period:g} s x {args.periods}'
    if start is not None:
        what += f', faded in and out over {fade:g} s ({t[-1]:g} s from rest to rest)'
    where = ' and '.join(x for x in (args.out, args.send and f'sent to {args.send}') if x)
    print(f'excitation: {what}, {len(t)} samples at {1.0 / args.dt:g} Hz -> {where}')
    if start is not None:
        print(f'starts and ends at rest at q = {np.array2string(start, precision=6)} rad')
    print(f'condition number of the base regressor (unit columns): {exc.condition:.4g}')
    print(
        'smallest margin to the limits: '
        + ', '.join(f'{k} {100 * v:.1f} %' for k, v in margins.items())
    )
    return 0


def measurement_of(args, robot):
    """The measurement of ``MEASURED.csv`` or ``--bag DIR [--topic T]`` (one of them)."""
    if (args.measured is None) == (args.bag is None):
        raise ValueError('give a measured CSV or --bag DIR, one of them')
    if args.bag is not None:
        from ..ident import bag

        return bag.read_measurement_bag(args.bag, robot.joint_names, args.topic, args.cutoff)
    from ..ident import identification

    return identification.read_measurement_csv(args.measured, robot.joint_names, args.cutoff)


def add_measurement_args(sp, positional=True):
    """``[MEASURED.csv]``, ``--bag``, ``--topic`` and ``--cutoff``."""
    if positional:
        sp.add_argument(
            'measured',
            nargs='?',
            default=None,
            help='CSV: t, q_<joint>..., [qd_..., qdd_...,] tau_<joint>... (or --bag)',
        )
    else:
        sp.set_defaults(measured=None)
    sp.add_argument(
        '--bag',
        default=None,
        metavar='DIR',
        help='rosbag2 directory (MCAP or sqlite3) of sensor_msgs/JointState, by header.stamp',
    )
    sp.add_argument('--topic', default='/joint_states', help='with --bag (default /joint_states)')
    sp.add_argument(
        '--cutoff',
        type=float,
        default=None,
        help='low-pass cutoff (Hz) when rates come from positions (default 5)',
    )


def cmd_identify(args):
    from ..ident import identification

    robot = _robot(args)
    meas = measurement_of(args, robot)
    res = identification.identify(
        robot, meas, payload_mass=args.payload, friction=not args.no_friction
    )
    identification.write_identified_yaml(args.out, res.config)
    if args.plot:
        identification.plot_identification(args.plot, res)
    if args.json:
        print(
            json.dumps(
                {
                    'condition': res.condition,
                    'sigma': res.sigma.tolist(),
                    'relative_residual': res.relative_residual.tolist(),
                    'base_parameters': res.base.describe(),
                    'wls': res.base_wls.tolist(),
                    'std_error': res.std_error.tolist(),
                    'consistent': res.base_consistent.tolist(),
                    'out': args.out,
                }
            )
        )
    else:
        print(res.report())
        print(f'wrote {args.out}')
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    ex = sub.add_parser(
        'excite',
        parents=[common],
        help='design a periodic Fourier-series '
        'excitation for identification (minimum condition number, in limits)',
    )
    ex.add_argument('--period', type=float, default=10.0, help='s (default 10)')
    ex.add_argument('--harmonics', type=int, default=5, help='per joint (default 5)')
    ex.add_argument('--periods', type=int, default=6, help='periods written (default 6)')
    ex.add_argument('--dt', type=float, default=0.005, help='sample period, s (default 5 ms)')
    ex.add_argument(
        '--payload',
        type=float,
        default=0.0,
        help='mass held during the measurement, kg (torque limit; default 0)',
    )
    ex.add_argument(
        '--max-acceleration',
        type=float,
        default=6.0,
        help='rad/s^2, every joint (the YAML has none; default 6, the paper move)',
    )
    ex.add_argument('--margin', type=float, default=0.05, help='relative margin to every limit')
    ex.add_argument('--seed', type=int, default=0)
    ex.add_argument('--maxiter', type=int, default=30, help='SLSQP iterations per start')
    ex.add_argument('--restarts', type=int, default=1, help='random starts, best kept')
    ex.add_argument('--out', default=None, help='CSV: t, q_<joint>, qd_<joint>, qdd_<joint>')
    ex.add_argument(
        '--fade',
        type=float,
        default=None,
        metavar='S',
        help='fade in from rest and out to rest over S seconds each (default with --send: '
        'one period; without: no fade)',
    )
    ex.add_argument(
        '--send',
        default=None,
        metavar='TOPIC',
        help="publish it as one trajectory_msgs/JointTrajectory to a controller's topic, e.g. "
        '/arm_controller/joint_trajectory (rclpy)',
    )
    ex.add_argument(
        '--wait', type=float, default=10.0, help='s to wait for the controller (default 10)'
    )
    ex.add_argument(
        '-w',
        '--wait-matching-subscriptions',
        dest='subscribers',
        type=int,
        default=1,
        metavar='N',
        help='with --send: publish once N subscribers matched (the controller and any listener '
        'of its topic; default 1), as ros2 topic pub --once -w N',
    )
    ex.set_defaults(func=cmd_excite)

    idn = sub.add_parser(
        'identify',
        parents=[common],
        help='identify masses, inertias and friction from measured torques; writes a robot YAML',
    )
    add_measurement_args(idn)
    idn.add_argument(
        '--payload',
        type=float,
        default=0.0,
        help='mass held during the measurement, kg (default 0)',
    )
    idn.add_argument(
        '--no-friction', action='store_true', help='fit without friction (for comparison)'
    )
    idn.add_argument('--plot', default=None, help='PNG: measured vs predicted torques')
    idn.add_argument('--out', required=True, help='identified robot YAML')
    idn.set_defaults(func=cmd_identify)
