"""``pt1300 excite`` and ``pt1300 identify``: the excitation to run, the fit of its record."""

from __future__ import annotations

import csv
import json

import numpy as np

from .common import robot_of as _robot


def cmd_excite(args):
    from ..ident import excitation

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
    t = np.arange(args.periods * len(exc.t)) * args.dt
    q, qd, qdd = excitation.fourier_series(exc.coefficients, exc.period, t)
    with open(args.out, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['t'] + [f'{k}_{n}' for k in ('q', 'qd', 'qdd') for n in robot.joint_names])
        w.writerows(np.column_stack([t, q, qd, qdd]).tolist())
    if args.json:
        print(json.dumps({'condition': exc.condition, 'margins': exc.margins, 'samples': len(t)}))
    else:
        print(
            f'excitation: {args.harmonics} harmonics, period {exc.period:g} s x {args.periods}, '
            f'{len(t)} samples at {1.0 / args.dt:g} Hz -> {args.out}'
        )
        print(f'condition number of the base regressor (unit columns): {exc.condition:.4g}')
        print(
            'smallest margin to the limits: '
            + ', '.join(f'{k} {100 * v:.1f} %' for k, v in exc.margins.items())
        )
    return 0


def cmd_identify(args):
    from ..ident import identification

    robot = _robot(args)
    meas = identification.read_measurement_csv(args.measured, robot.joint_names, cutoff=args.cutoff)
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
    ex.add_argument('--out', required=True, help='CSV: t, q_<joint>, qd_<joint>, qdd_<joint>')
    ex.set_defaults(func=cmd_excite)

    idn = sub.add_parser(
        'identify',
        parents=[common],
        help='identify masses, inertias and friction from measured torques; writes a robot YAML',
    )
    idn.add_argument('measured', help='CSV: t, q_<joint>..., [qd_..., qdd_...,] tau_<joint>...')
    idn.add_argument(
        '--payload',
        type=float,
        default=0.0,
        help='mass held during the measurement, kg (default 0)',
    )
    idn.add_argument(
        '--cutoff',
        type=float,
        default=None,
        help='low-pass cutoff (Hz) when rates come from positions (default 5)',
    )
    idn.add_argument(
        '--no-friction', action='store_true', help='fit without friction (for comparison)'
    )
    idn.add_argument('--plot', default=None, help='PNG: measured vs predicted torques')
    idn.add_argument('--out', required=True, help='identified robot YAML')
    idn.set_defaults(func=cmd_identify)
