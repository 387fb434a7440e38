"""``pt1300 record`` and ``pt1300 replay``: a live topic into a rosbag2; a model against a bag.

``replay`` shows both what the model predicts against the recorded efforts and what the node's
monitoring makes of the recording: the observer's external torque over time with its bands.

``record`` runs :func:`pt1300_dynamics.ros.record.record` (rclpy, imported inside the
subcommand: the rest of ``pt1300`` runs without ROS); ``replay`` is ROS-free
(:mod:`pt1300_dynamics.ident.replay`, the bag read by rosbags).
"""

from __future__ import annotations

import json
import signal
import sys
import threading

import numpy as np
import yaml

from .common import robot_of
from .ident import add_measurement_args, measurement_of
from .monitor import add_monitor_args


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


def _monitored(args, robot, meas):
    """The node's monitoring over the recording (velocities as recorded, else filtered)."""
    from ..ident.replay import monitor_replay
    from .monitor import monitor_settings_of

    params = None
    if args.params:
        with open(args.params, encoding='utf-8') as fh:
            params = yaml.safe_load(fh)
    settings = monitor_settings_of(args, robot, params)
    payload = args.payload
    t, q, qd, tau = meas.t, meas.q, meas.qd, meas.tau
    if args.bag is not None:
        from ..ident import bag

        states = bag.read_joint_states(args.bag, args.topic, robot.joint_names)
        if states.qd is not None:
            t, q, qd, tau = states
        if args.payload_topic:
            payload = bag.read_payload_schedule(args.bag, args.payload_topic)
    return monitor_replay(robot, t, q, qd, tau, settings, payload)


def cmd_replay(args):
    from ..ident.replay import plot_replay, replay

    robot = robot_of(args)
    meas = measurement_of(args, robot)
    res = replay(robot, meas, payload_mass=args.payload)
    mon = _monitored(args, robot, meas)
    peak_r = np.max(np.abs(mon.residual), axis=0)
    ratio = np.max(np.abs(mon.residual) / np.maximum(mon.threshold, 1e-300), axis=0)
    if args.plot:
        plot_replay(args.plot, res, robot.joint_names, monitor=mon)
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
                    'external_torque_peak': peak_r.tolist(),
                    'external_torque_over_band_max': ratio.tolist(),
                    'collisions': mon.collisions,
                    'payload_mismatch_samples': int(np.count_nonzero(~mon.consistent)),
                }
            )
        )
        return 0
    print(
        f'{len(meas.t)} samples over {meas.t[-1] - meas.t[0]:.3g} s; model {robot.source}'
        + (f', payload {args.payload:g} kg' if args.payload else '')
    )
    print(
        f'{"joint":<10}{"residual RMS [N m]":>20}{"peak |tau| [N m]":>20}{"RMS / peak [%]":>18}'
        f'{"peak |tau_ext| [N m]":>22}{"max |tau_ext|/band":>20}'
    )
    for j, name in enumerate(robot.joint_names):
        print(
            f'{name:<10}{res.rms[j]:20.4g}{res.peak[j]:20.4g}{res.rms_percent[j]:18.3f}'
            f'{peak_r[j]:22.4g}{ratio[j]:20.3f}'
        )
    print(
        f'monitoring (observer K = {mon.settings.gain:g}/s): {mon.collisions} collision(s), '
        f'{np.count_nonzero(~mon.consistent)} samples with a payload mismatch'
    )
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
    rp.add_argument(
        '--payload-topic',
        default=None,
        help="with --bag: the node's monitor/payload recorded, the payload over time",
    )
    rp.add_argument(
        '--params',
        default=None,
        metavar='YAML',
        help='node parameters with the monitoring bands (pt1300 monitor-calibrate --out)',
    )
    add_monitor_args(rp)
    rp.add_argument(
        '--plot',
        default=None,
        help='PNG: measured vs predicted torques and residual; the external torque and its band',
    )
    rp.set_defaults(func=cmd_replay)
