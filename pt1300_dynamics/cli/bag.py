"""``pt1300 record`` and ``pt1300 replay``: a live topic into a rosbag2; a model against a bag.

``record`` runs :func:`pt1300_dynamics.ros.record.record` (rclpy, imported inside the
subcommand: the rest of ``pt1300`` runs without ROS); ``replay`` is ROS-free
(:mod:`pt1300_dynamics.ident.replay`, the bag read by rosbags).
"""

from __future__ import annotations

import json
import signal
import sys
import threading

from .common import robot_of
from .ident import add_measurement_args, measurement_of


def cmd_record(args):
    try:
        from ..ros.record import record
    except ImportError as exc:
        print(f'pt1300 record needs rclpy (a ROS 2 Jazzy): {exc}', file=sys.stderr)
        return 2
    if threading.current_thread() is threading.main_thread():
        # a `kill` closes the bag as Ctrl-C does: an MCAP without its footer is not readable
        def interrupt(signum, frame):
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, interrupt)
    try:
        rec = record(
            args.topic,
            args.out,
            duration=args.duration,
            storage=args.storage,
            wait=args.wait,
            use_sim_time=args.use_sim_time,
        )
    except TimeoutError as exc:
        print(f'pt1300 record: {exc}', file=sys.stderr)
        return 1
    except (ImportError, FileExistsError) as exc:
        print(f'pt1300 record: error: {exc}', file=sys.stderr)
        return 2
    report = {
        'out': str(rec.path),
        'topic': rec.topic,
        'type': rec.msgtype,
        'messages': rec.count,
        'storage': rec.storage,
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f'recorded {rec.count} messages of {rec.topic} ({rec.msgtype}) -> {rec.path}')
    return 0


def cmd_replay(args):
    from ..ident.replay import plot_replay, replay

    robot = robot_of(args)
    meas = measurement_of(args, robot)
    res = replay(robot, meas, payload_mass=args.payload)
    if args.plot:
        plot_replay(args.plot, res, robot.joint_names)
    if args.json:
        print(
            json.dumps(
                {
                    'joints': list(robot.joint_names),
                    'samples': len(meas.t),
                    'rms': res.rms.tolist(),
                    'peak': res.peak.tolist(),
                    'rms_percent_of_peak': res.rms_percent.tolist(),
                    'filter': meas.filtered,
                }
            )
        )
        return 0
    print(
        f'{len(meas.t)} samples over {meas.t[-1] - meas.t[0]:.3g} s; model {robot.source}'
        + (f', payload {args.payload:g} kg' if args.payload else '')
    )
    print(f'{"joint":<10}{"residual RMS [N m]":>20}{"peak |tau| [N m]":>20}{"RMS / peak [%]":>18}')
    for j, name in enumerate(robot.joint_names):
        print(f'{name:<10}{res.rms[j]:20.4g}{res.peak[j]:20.4g}{res.rms_percent[j]:18.3f}')
    return 0


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    rec = sub.add_parser(
        'record',
        parents=[common],
        help='record a live topic into a rosbag2 directory, as ros2 bag record does (rclpy)',
    )
    rec.add_argument('--topic', default='/joint_states', help='default /joint_states')
    rec.add_argument('--out', required=True, metavar='DIR', help='the new bag directory')
    rec.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='stop after S seconds (wall clock; default: until Ctrl-C)',
    )
    rec.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    rec.add_argument(
        '--wait', type=float, default=10.0, help='s to wait for a publisher (default 10)'
    )
    rec.add_argument(
        '--use-sim-time', action='store_true', help="the bag's receive times from /clock"
    )
    rec.set_defaults(func=cmd_record)

    rp = sub.add_parser(
        'replay',
        parents=[common],
        help="a model's torques at a recording's states against its efforts: per-joint "
        'residual RMS and a plot',
    )
    add_measurement_args(rp)
    rp.add_argument('--payload', type=float, default=0.0, help='mass held during the recording, kg')
    rp.add_argument('--plot', default=None, help='PNG: measured vs predicted torques, residual')
    rp.set_defaults(func=cmd_replay)
