"""``pt1300``: the core as a command line tool (fk, ik, torque, move, urdf, loads, validate).

Every subcommand calls the same library functions as the ROS node and services. SI units and
radians unless ``--deg`` is given. Exit status: 0 success, 1 infeasible request (IK failure, move
out of limits), 2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys

import numpy as np

from ..core.drive import drive_torques
from ..core.dynamics import inverse_dynamics
from ..core.kinematics import BRANCHES, forward_kinematics, inverse_kinematics
from ..core.model import ConfigError, load_robot, make_payload, payload_from_moments
from ..core.motion import PlanningError, plan_linear_move
from ..design import analysis, engineering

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
    _emit(
        args,
        {'pose': pose.tolist()},
        f'x y z = {_fmt(pose[:3])} m, yaw = {yaw:.6f} {"deg" if args.deg else "rad"}',
    )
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
    _emit(
        args,
        {'success': True, 'q': res.q.tolist()},
        f'q = {_fmt(res.q, args.deg)} {"deg" if args.deg else "rad"} ({args.branch})',
    )
    return 0


def cmd_torque(args):
    robot = _robot(args)
    q = _angles_in(args.q, args.deg)
    qd = _angles_in(args.qd, args.deg)
    qdd = _angles_in(args.qdd, args.deg)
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
    robot = _robot(args)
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


def _move_trajectory(args, robot):
    if args.trajectory:
        from ..design.engineering import read_trajectory_csv

        return read_trajectory_csv(args.trajectory, robot.joint_names)
    if not (args.start and args.goal and args.duration):
        raise ValueError('give --start, --goal and --duration, or --trajectory FILE.csv')
    traj = plan_linear_move(
        robot, args.start, args.goal, args.duration, dt=args.dt, branch=args.branch
    )
    return traj.t, traj.q, traj.qd, traj.qdd


def cmd_size(args):
    robot = _robot(args)
    t, q, qd, qdd = _move_trajectory(args, robot)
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
    robot, _ = _full_payload(args, _robot(args))  # COM and inertia held, the mass is solved
    if args.start or args.goal:
        if not (args.start and args.goal and args.duration):
            raise ValueError('along a move: give --start, --goal and --duration')
        traj = plan_linear_move(robot, args.start, args.goal, args.duration, dt=args.dt)
        res = engineering.max_payload_along(robot, traj, drive=args.drive)
        where = f'along the move, at t = {traj.t[res.sample]:.3f} s'
    else:
        if args.q is None:
            raise ValueError('give --q Q1 Q2 Q3 Q4 (static) or a move (--start/--goal/--duration)')
        res = engineering.max_payload(robot, _angles_in(args.q, args.deg), drive=args.drive)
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
    robot, mass = _full_payload(args, _robot(args))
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
    robot = _robot(args)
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
    robot = _robot(args)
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


def cmd_urdf(args):
    from ..core.urdf import robot_urdf

    text = robot_urdf(_robot(args))
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


def _full_payload(args, robot):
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

    robot, mass = _full_payload(args, _robot(args))
    if args.q is not None:
        q, qd, qdd = (_angles_in(v, args.deg) for v in (args.q, args.qd, args.qdd))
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
        t, q, qd, qdd = _move_trajectory(args, robot)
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

    robot, mass = _full_payload(args, _robot(args))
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


def cmd_validate(args):
    from ..validation import report

    return report.main(args.validate_args)


def _validate_argv(argv):
    """Arguments after ``pt1300 validate``, for the report's own parser (else None).

    argparse's REMAINDER does not pass options such as ``--states`` through a subparser.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['validate']:
        return argv[1:]
    return None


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

    def move_args(sp, required):
        sp.add_argument('--start', type=float, nargs='+', required=required, help='x y z [yaw]')
        sp.add_argument('--goal', type=float, nargs='+', required=required, help='x y z [yaw]')
        sp.add_argument('--payload', type=float, default=None, help='payload mass, kg')
        sp.add_argument('--branch', choices=BRANCHES, default='elbow_up')

    sz = sub.add_parser(
        'size',
        parents=[common],
        help='motor sizing report of a move or a recorded trajectory (drive train included)',
    )
    move_args(sz, False)
    sz.add_argument('--duration', type=float, default=None, help='s')
    sz.add_argument('--dt', type=float, default=0.001)
    sz.add_argument('--trajectory', default=None, help='CSV with t, q_<joint> (pt1300 move --csv)')
    sz.add_argument('--csv', default=None)
    sz.add_argument('--plot', default=None, help='operating points over the motor envelope')
    sz.set_defaults(func=cmd_size)

    def payload_args(sp):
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
    payload_args(mp)
    mp.set_defaults(func=cmd_max_payload)

    fa = sub.add_parser(
        'fastest',
        parents=[common],
        help='shortest feasible modified-trapezoid duration of a line move',
    )
    move_args(fa, True)
    fa.add_argument('--drive', action='store_true', help='include rotor inertia and friction')
    payload_args(fa)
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
    move_args(si, True)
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
    ld = sub.add_parser(
        'loads',
        parents=[common],
        help='pin, rod and foundation loads: at a '
        'state, or peak/RMS along a move, a recorded trajectory or the cycle',
    )
    move_args(ld, False)
    payload_args(ld)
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
    payload_args(dg)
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

    va = sub.add_parser(
        'validate',
        help='compare Kane with MuJoCo, Pinocchio and sympy '
        '(arguments after it go to the validation report)',
        add_help=False,
    )
    va.add_argument('validate_args', nargs=argparse.REMAINDER)
    va.set_defaults(func=cmd_validate)
    return p


def main(argv=None):
    """Run ``pt1300``; returns the exit status."""
    parser = build_parser()
    rest = _validate_argv(argv)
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


if __name__ == '__main__':
    sys.exit(main())
