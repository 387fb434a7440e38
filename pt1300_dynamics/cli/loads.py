"""``pt1300 loads`` and ``pt1300 load-diagram``: constraint loads, spectra, the load diagram."""

from __future__ import annotations

import json

import numpy as np

from .common import (
    add_move_args,
    add_payload_args,
    angles_in,
    full_payload,
    move_trajectory,
    robot_of,
)


def _print_state_loads(robot, jl, bearing):
    print(
        f'{"hinge (load on B from A)":<38}{"Fx":>10}{"Fy":>10}{"Fz":>10}{"radial":>10}'
        f'{"axial":>10}{"torque":>10}{"bending":>10}'
    )
    print(f'{"":<38}' + f'{"[N]":>10}' * 5 + f'{"[N m]":>10}' * 2)
    for i, name in enumerate(jl.names):
        f = jl.force[i]
        print(
            f'{name:<38}{f[0]:10.1f}{f[1]:10.1f}{f[2]:10.1f}{jl.radial[i]:10.1f}'
            f'{jl.axial[i]:10.1f}{jl.torque[i]:10.1f}{jl.bending[i]:10.1f}'
        )
    for r, rod in enumerate(jl.rod_names):
        print(
            f'rod {rod}: axial force {jl.rod_axial[r, 0]:.1f} N (tree end), '
            f'{jl.rod_axial[r, 1]:.1f} N (pin end), tension > 0'
        )
    for k, loop in enumerate(jl.loop_names):
        print(f'loop {loop}: transmission angle {np.degrees(jl.transmission_angle[k]):.2f} deg')
    print(
        f'slewing bearing: axial {bearing.axial:.1f} N, radial {bearing.radial:.1f} N, '
        f'tilting {bearing.tilting:.1f} N m, yaw {bearing.yaw:.1f} N m'
    )


def cmd_loads(args):
    from ..core.loads import base_wrench, joint_loads, slewing_bearing_loads
    from ..design import load_spectra

    robot, mass = full_payload(args, robot_of(args))
    if args.q is not None:
        q, qd, qdd = (angles_in(v, args.deg) for v in (args.q, args.qd, args.qdd))
        jl = joint_loads(robot, q, qd, qdd, payload_mass=mass)
        wrench = base_wrench(robot, q, qd, qdd, payload_mass=mass)
        bearing = slewing_bearing_loads(wrench)
        if args.json:
            out = {
                k: (list(v) if isinstance(v, tuple) else np.asarray(v).tolist())
                for k, v in jl._asdict().items()
            }
            out['foundation'] = {k: np.asarray(v).tolist() for k, v in wrench._asdict().items()}
            out['slewing_bearing'] = {k: float(v) for k, v in bearing._asdict().items()}
            print(json.dumps(out))
        else:
            _print_state_loads(robot, jl, bearing)
        return 0
    if args.cycle:
        if mass is not None:
            robot = robot.with_payload(mass=mass)
        spec = load_spectra.cycle_load_spectrum(robot)
        what = 'standard cycle'
    else:
        t, q, qd, qdd = move_trajectory(args, robot)
        spec = load_spectra.load_spectrum(robot, t, q, qd, qdd, payload_mass=mass)
        what = f'{len(t)} samples over {t[-1] - t[0]:g} s'
    if args.json:
        print(
            json.dumps(
                {
                    'channels': list(spec.channels),
                    'units': list(spec.units),
                    **{
                        k: getattr(spec, k).tolist()
                        for k in ('peak', 'peak_time', 'rms', 'minimum', 'maximum')
                    },
                }
            )
        )
    else:
        shown = robot.payload_mass if mass is None else mass
        print(f'load spectrum, {robot.model} body set, payload {shown:g} kg, {what}')
        print(
            f'{"channel":<58}{"peak |x|":>11}{"at t [s]":>9}{"RMS":>11}{"min":>11}{"max":>11}  unit'
        )
        for k, name in enumerate(spec.channels):
            print(
                f'{name:<58}{spec.peak[k]:11.1f}{spec.peak_time[k]:9.3f}{spec.rms[k]:11.1f}'
                f'{spec.minimum[k]:11.1f}{spec.maximum[k]:11.1f}  {spec.units[k]}'
            )
    if args.csv:
        load_spectra.write_spectrum_csv(args.csv, spec)
    if args.plot:
        load_spectra.plot_spectrum(args.plot, spec, title=f'{robot.name} loads, {what}')
    return 0


def cmd_load_diagram(args):
    from ..design import load_spectra

    robot, mass = full_payload(args, robot_of(args))
    if mass is not None:
        robot = robot.with_payload(mass=mass)
    d = load_spectra.load_diagram(
        robot,
        offsets=np.linspace(0.0, args.max_offset, 9),
        inertias=np.linspace(0.0, args.max_inertia, 9),
        swing_yaw=np.radians(args.swing_yaw),
    )
    names = robot.joint_names
    if args.json:
        print(
            json.dumps(
                {
                    k: (
                        np.asarray(v).tolist()
                        if k != 'reference'
                        else {'mass': v.mass, 'com': v.com.tolist(), 'inertia': v.inertia.tolist()}
                    )
                    for k, v in d._asdict().items()
                }
            )
        )
    else:
        print(
            f'load diagram: standard cycle timed for {d.reference.mass:g} kg '
            f'({sum(d.durations):.3f} s, swing yaw {args.swing_yaw:g} deg), torque limits'
        )
        print(
            f'{"COM offset [mm]":>16}{"along axis [kg]":>17}{"binds":>9}'
            f'{"across axis [kg]":>18}{"binds":>9}'
        )
        for k, off in enumerate(d.offset):
            print(
                f'{off * 1000:16.0f}{d.along[k]:17.1f}{names[d.binding_along[k]]:>9}'
                f'{d.across[k]:18.1f}{names[d.binding_across[k]]:>9}'
            )
        print(f'{"Izz [kg m^2]":>16}{"mass [kg]":>17}{"binds":>9}')
        for k, J in enumerate(d.inertia):
            print(f'{J:16.1f}{d.by_inertia[k]:17.1f}{names[d.binding_inertia[k]]:>9}')
    if args.csv:
        load_spectra.write_load_diagram_csv(args.csv, robot, d)
    if args.plot:
        load_spectra.plot_load_diagram(args.plot, robot, d)
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    ld = sub.add_parser(
        'loads',
        parents=[common],
        help='pin, rod and foundation loads: at a '
        'state, or peak/RMS along a move, a recorded trajectory or the cycle',
    )
    add_move_args(ld, False)
    add_payload_args(ld)
    ld.add_argument('--q', type=float, nargs=4, default=None, help='one state (with --qd/--qdd)')
    ld.add_argument('--qd', type=float, nargs=4, default=[0.0] * 4)
    ld.add_argument('--qdd', type=float, nargs=4, default=[0.0] * 4)
    ld.add_argument('--deg', action='store_true', help='q, qd, qdd in degrees')
    ld.add_argument('--duration', type=float, default=None, help='s')
    ld.add_argument('--dt', type=float, default=0.001)
    ld.add_argument('--trajectory', default=None, help='CSV with t, q_<joint> (pt1300 move --csv)')
    ld.add_argument('--cycle', action='store_true', help='along the standard cycle')
    ld.add_argument('--csv', default=None, help='spectrum table (one row per channel)')
    ld.add_argument('--plot', default=None, help='loads against time (PNG)')
    ld.set_defaults(func=cmd_loads)

    dg = sub.add_parser(
        'load-diagram',
        parents=[common],
        help='allowed payload against COM '
        'offset and inertia along the standard cycle (datasheet load diagram)',
    )
    dg.add_argument(
        '--payload', type=float, default=None, help='rated payload the cycle is timed for, kg'
    )
    add_payload_args(dg)
    dg.add_argument(
        '--swing-yaw',
        type=float,
        default=0.0,
        help='tool rotation during the swing, deg (0: the standard cycle)',
    )
    dg.add_argument('--max-offset', type=float, default=0.8, help='m')
    dg.add_argument('--max-inertia', type=float, default=400.0, help='kg m^2 (Izz)')
    dg.add_argument('--csv', default=None)
    dg.add_argument('--plot', default=None)
    dg.set_defaults(func=cmd_load_diagram)
