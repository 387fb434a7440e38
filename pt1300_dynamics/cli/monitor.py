"""``pt1300 monitor-calibrate``: the node's collision bands learned from a collision-free recording.

As industrial robots learn their collision thresholds: the recording (a rosbag2 of
``/joint_states``, with the node's ``monitor/payload`` for the payload announced over time, or
one ``--payload``) is replayed through the node's monitoring on the model the node runs with
(:func:`pt1300_dynamics.ident.replay.monitor_replay`), and the bands ``constant + factor
|tau|`` that cover ``--margin`` times every residual of the run with the smallest mean band
(:func:`pt1300_dynamics.control.monitor.fit_bands`) are written as node parameters. ROS-free.
"""

from __future__ import annotations

import json

import numpy as np
import yaml

from .common import robot_of

__all__ = ['register', 'cmd_monitor_calibrate', 'monitor_settings_of']

DEFAULT_PAYLOAD_TOPIC = '/monitor/payload'


def monitor_settings_of(args, robot, params=None):
    """The MonitorSettings of the options (``--gain``, ``--effort-timing``) and a params file."""
    from ..control.monitor import MonitorSettings, default_bands

    constant, factor = default_bands(robot)
    values = {}
    if params:
        for node in params.values():
            values.update((node or {}).get('ros__parameters', {}))
    return MonitorSettings(
        tuple(float(x) for x in values.get('monitor_band_constant', constant)),
        tuple(float(x) for x in values.get('monitor_band_factor', factor)),
        gain=float(args.gain if args.gain is not None else values.get('monitor_gain', 100.0)),
        effort_timing=args.effort_timing or values.get('monitor_effort_timing', 'ending'),
    )


def recording_of(args, robot):
    """``(JointStates, payload)`` of ``--bag``: the samples with velocities, the payload."""
    from ..ident import bag

    states = bag.read_joint_states(args.bag, args.topic, robot.joint_names)
    if states.qd is None:
        raise ValueError(
            f'{args.bag}: {args.topic} has no velocities; the monitoring takes the velocities '
            'the drives report, as the node does'
        )
    if args.payload is not None:
        return states, float(args.payload)
    topic = args.payload_topic or DEFAULT_PAYLOAD_TOPIC
    try:
        return states, bag.read_payload_schedule(args.bag, topic)
    except ValueError as exc:
        if args.payload_topic:
            raise
        raise ValueError(
            f'{exc}; give the payload carried: --payload KG, or --payload-topic with the '
            "node's monitor/payload recorded"
        ) from None


def cmd_monitor_calibrate(args):
    from ..control.monitor import fit_bands
    from ..ident.replay import monitor_replay

    robot = robot_of(args)
    states, payload = recording_of(args, robot)
    settings = monitor_settings_of(args, robot)
    run = monitor_replay(robot, states.t, states.q, states.qd, states.tau, settings, payload)
    # The announcement and the pick (or place) it announces are not one instant: the samples
    # around each change carry a mass that is not the robot's, so they are left out of the fit.
    # Before the first estimate recorded the payload in force is not known (the replay assumes
    # the first one), and the first may itself announce a change: both are left out too.
    keep = np.ones(len(run.t), dtype=bool)
    t_pay = np.asarray(getattr(payload, 't', np.empty(0)), dtype=float)
    if len(t_pay) and t_pay[0] > run.t[0]:
        keep &= run.t > t_pay[0] + args.exclude_around_payload
    for t_change in t_pay[1:]:
        keep &= np.abs(run.t - t_change) > args.exclude_around_payload
    fit = fit_bands(
        run.residual[keep],
        run.commanded[keep],
        margin=args.margin,
        min_constant=args.min_constant,
        max_factor=args.max_factor,
    )
    span = float(states.t[-1] - states.t[0])
    params = {
        'monitor_band_constant': [round(float(x), 3) for x in fit.constant],
        'monitor_band_factor': [round(float(x), 4) for x in fit.factor],
        'monitor_gain': float(settings.gain),
        'monitor_effort_timing': settings.effort_timing,
    }
    header = (
        f'# Collision bands learned by pt1300 monitor-calibrate from {args.bag} ({len(states.t)}\n'
        f'# samples over {span:.3g} s of {args.topic}, model {robot.source}): each band,\n'
        f'# constant + factor |tau|, covers {args.margin:g} x every residual of that run. Valid\n'
        '# for that model, gain and effort timing; the recording must be collision-free.\n'
    )
    with open(args.out, 'w', encoding='utf-8') as fh:
        fh.write(header)
        yaml.safe_dump({args.node: {'ros__parameters': params}}, fh, sort_keys=False)
    if args.plot:
        _plot(args.plot, run, fit, robot.joint_names)
    if args.json:
        print(
            json.dumps(
                {
                    'out': args.out,
                    'samples': len(states.t),
                    'margin': args.margin,
                    'constant': fit.constant.tolist(),
                    'factor': fit.factor.tolist(),
                    'peak_residual': fit.peak.tolist(),
                    'excluded': int(np.count_nonzero(~keep)),
                    'parameters': params,
                }
            )
        )
        return 0
    print(
        f'{len(states.t)} samples over {span:.3g} s, model {robot.source}; margin {args.margin:g}'
        + (f'; {np.count_nonzero(~keep)} samples within {args.exclude_around_payload:g} s of a '
           'payload change left out' if not keep.all() else '')
    )  # fmt: skip
    mean_band = fit.constant + fit.factor * np.mean(np.abs(run.commanded[keep]), axis=0)
    print(
        f'{"joint":<10}{"peak |r| [N m]":>16}{"constant [N m]":>16}{"factor":>9}'
        f'{"mean band [N m]":>17}'
    )
    for j, name in enumerate(robot.joint_names):
        print(
            f'{name:<10}{fit.peak[j]:16.1f}{fit.constant[j]:16.1f}{fit.factor[j]:9.3f}'
            f'{mean_band[j]:17.1f}'
        )
    print(f'wrote {args.out} (node {args.node})')
    return 0


def _plot(path, run, fit, names):
    from ..io.plots import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(len(names), 1, figsize=(10, 9), sharex=True)
    band = fit.constant + fit.factor * np.abs(run.commanded)
    for j, ax in enumerate(axes):
        ax.fill_between(run.t, -band[:, j], band[:, j], color='0.85', lw=0, label='band learned')
        ax.plot(run.t, run.residual[:, j], lw=0.7, color='C3', label='residual')
        ax.set_ylabel(f'{names[j]} [N m]')
        ax.legend(loc='upper right', fontsize=7)
    axes[-1].set_xlabel('t [s]')
    save_figure(fig, path, f'monitor-calibrate: residuals and bands (margin {fit.margin:g})')


def add_monitor_args(sp):
    """``--gain`` and ``--effort-timing`` as the node's parameters."""
    sp.add_argument(
        '--gain', type=float, default=None, help='observer gain K, 1/s (monitor_gain; default 100)'
    )
    sp.add_argument(
        '--effort-timing',
        choices=('ending', 'starting', 'sampled'),
        default=None,
        help='monitor_effort_timing (default ending)',
    )


def register(sub, common):
    """Add the subcommands of this module to ``sub`` (``common``: the shared options)."""
    cal = sub.add_parser(
        'monitor-calibrate',
        parents=[common],
        help="learn the node's collision bands from a collision-free recording (rosbag2); "
        'writes them as node parameters',
    )
    cal.add_argument('--bag', required=True, metavar='DIR', help='rosbag2 directory')
    cal.add_argument('--topic', default='/joint_states', help='default /joint_states')
    cal.add_argument(
        '--payload',
        type=float,
        default=None,
        help='payload carried throughout, kg (else from --payload-topic)',
    )
    cal.add_argument(
        '--payload-topic',
        default=None,
        help="the node's monitor/payload in the bag: the payload announced over time "
        f'(default {DEFAULT_PAYLOAD_TOPIC})',
    )
    cal.add_argument(
        '--margin',
        type=float,
        default=1.5,
        help='every residual of the run stays within 1/margin of its band (default 1.5)',
    )
    cal.add_argument(
        '--min-constant',
        type=float,
        nargs='+',
        default=[0.0],
        metavar='N_M',
        help='smallest constant part, N m (1 or 4 values; default 0)',
    )
    cal.add_argument(
        '--max-factor', type=float, default=0.5, help='largest proportional part (default 0.5)'
    )
    cal.add_argument(
        '--exclude-around-payload',
        type=float,
        default=0.25,
        metavar='S',
        help='leave out the samples within S s of each announced payload change (the pick or '
        'place and its announcement are not one instant), and those before the first payload '
        'estimate recorded and S s after it (default 0.25)',
    )
    add_monitor_args(cal)
    cal.add_argument('--node', default='dynamics_node', help='node name in the parameter file')
    cal.add_argument('--plot', default=None, help='PNG: the residuals and the bands learned')
    cal.add_argument('--out', required=True, help='the parameter file (YAML) to write')
    cal.set_defaults(func=cmd_monitor_calibrate)
