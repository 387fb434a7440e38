"""The loop, measured: what the feedforward is worth to a robot that is not its model, over ROS.

    make demo-cell   (or: . build/ws/install/setup.sh; python bench/closed_loop.py --out out/cell)

Everything runs through ROS on the simulated cell's sim time (sim_cell: MuJoCo truth robot
behind the JTC port with command_interfaces [effort]; docs/SIM_CELL.md), seeded:

1. the truth robot: the packaged YAML with masses, COMs, inertias and drive friction 10-40 %
   off (:func:`pt1300_dynamics.sim.truth.perturbed_config`, ``--seed``);
2. identification: the excitation of ``pt1300 excite`` (faded from rest to rest, no payload)
   sent to the cell's controller as ``excite --send`` sends it, ``/joint_states`` recorded as
   ``pt1300 record`` records it (rosbag2), identified by ``pt1300 identify --bag``;
3. the paper's move (``[1.8, 0, 0.8] -> [1.8, 0, 1.5]`` m in 1 s, 300 kg) and the standard
   palletizing cycle (design.engineering.STANDARD_CYCLE: pick, lift, across, lower, place, and
   back empty; each leg at 1.3 times its fastest feasible duration for the nominal model with
   the drive train, so that a robot 40 % off stays within the effort limits), with the gains of
   the rule fixed before anything is measured, four ways:

   - ``none``: the planned trajectory straight to the controller, no effort fields (PID alone);
   - ``nominal``, ``identified``, ``truth``: the planned trajectory to dynamics_node started
     with that robot YAML, whose feedforward trajectory is remapped onto the controller.

   Every trajectory carries an explicit start (``header.stamp``; the node answers with the
   same), so that every variant runs the same timeline; at a pick or place the cell slows down
   while the bench tells the cell and the node (``ANNOUNCE_RTF``).

Tracking error: measured (``/joint_states``) against planned joint positions, and the distance
of the measured TCP from the planned one: over the paper's move from its start to 0.5 s after
its end, over the cycle from the pick to 0.5 s after the last leg (the legs 0.3 s apart, at pick and
place too). Writes ``<out>/closed_loop.json`` (with the late arrivals and
the announce delays of each run), the table ``<out>/closed_loop.md``, the joint states of each
run (``<variant>_states.npz``) and the plot (``--plot``, default ``<out>/closed_loop.png``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.design.engineering import cycle_time
from pt1300_dynamics.sim.plant import START_POSE
from pt1300_dynamics.sim.tracking import Move, reference, tracking_error
from pt1300_dynamics.sim.truth import perturbed_config

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

PAPER_MOVE = ((1.8, 0.0, 0.8, 0.0), (1.8, 0.0, 1.5, 0.0), 1.0)  # start, goal, s
PAYLOAD = 300.0  # kg
CYCLE_STRETCH = 1.3  # each leg at 1.3 x its fastest nominal duration (effort headroom)
LEAD = 0.1  # s: a trajectory starts at least this long after it is sent (sim now)
GAP = 0.3  # s at rest between two legs of the cycle
SETTLE = 0.5  # s counted after a move's end
DWELL = 0.3  # s at pick and place
# The cell runs at this real-time factor while the bench sends a trajectory (until the controller
# has it) or announces a pick or place to the cell and the node (two parameter calls): a
# gripper's signal reaches both in the same cycle, and the bench's and the node's latency (up to
# 0.43 s of sim time at 0.15 of real time on 2 busy cores) would otherwise move the timeline or
# leave the controller on the old payload's torque.
ANNOUNCE_RTF = 0.01
DT = 0.01  # s between the planned points sent
VARIANTS = ('none', 'nominal', 'identified', 'truth')
NOISE = (30.0, 60.0, 60.0, 6.0)  # N*m: the measured effort's noise, ~0.5-1 % of the peaks
CELL = '/sim_cell'
NODE = '/dynamics_node'


# ------------------------------------------------------------------------------------ moves
def start_ns(msg):
    """A ControllerState's trajectory start, ns."""
    return msg.trajectory_start.sec * 10**9 + msg.trajectory_start.nanosec


def planned_points(robot, move, dt=DT):
    """The points sent for ``move``: every ``dt`` and its end, positions and rates (planner's)."""
    n = max(1, int(np.ceil(move.duration / dt - 1e-9)))
    t = np.linspace(0.0, move.duration, n + 1)
    q, qd, qdd = move.sample(robot, t)
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0
    return t, q, qd, qdd


def cycle_legs(robot, stretch=CYCLE_STRETCH):
    """The standard cycle's six legs: ``(start, goal, payload kg, duration s)``."""
    ct = cycle_time(robot, payload_mass=PAYLOAD, drive=True)
    return [(np.r_[a, 0.0], np.r_[b, 0.0], m, stretch * d) for a, b, m, d in ct.segments]


class CellRun:
    """One cell (and, unless ``variant == 'none'``, one dynamics_node) and a client on them."""

    def __init__(
        self,
        out,
        tag,
        truth_path,
        robot_path,
        variant,
        payload,
        noise,
        seed,
        rtf,
        env,
        extra_cell=None,
    ):
        from pt1300_dynamics.ros.cell_client import CellClient, Executable

        self.variant = variant
        cell_params = {
            'truth_config': str(truth_path),
            'payload_mass': float(payload),
            'torque_noise': [float(x) for x in noise],
            'noise_seed': int(seed),
            'real_time_factor': float(rtf),
            'state_publish_rate': 250.0,  # the bench waits on it at 1 % pace
        }
        cell_params.update(extra_cell or {})
        self.procs = [Executable('sim_cell', cell_params, out / f'{tag}_cell.log', env=env)]
        if variant != 'none':
            node_params = {
                'robot_config': str(robot_path),
                'payload_mass': float(payload),
                'use_sim_time': True,
                'controller_period': 0.001,
            }
            self.procs.append(
                Executable(
                    'dynamics_node',
                    node_params,
                    out / f'{tag}_node.log',
                    remaps=[('feedforward/trajectory', '/arm_controller/joint_trajectory')],
                    env=env,
                )
            )
        self.client = CellClient(f'closed_loop_{tag}')
        from pt1300_dynamics.msg import ControllerState

        self.controller_state = self.client.listen(
            ControllerState, '/arm_controller/controller_state'
        )
        keys = ('controller',) if variant == 'none' else ('controller', 'node')
        if not self.client.wait_matched(*keys, timeout=60.0):
            raise RuntimeError(f'{tag}: not matched:\n' + '\n'.join(p.log() for p in self.procs))
        if not self.client.wait_for(lambda: self.client.sim_time() > 0.0, 60.0):
            raise RuntimeError(f'{tag}: no joint states:\n{self.procs[0].log()}')
        self.moves = []
        self.announce_delays = []
        self.rtf = float(rtf)

    @property
    def names(self):
        return ['joint_1', 'joint_2', 'joint_3', 'joint_4']

    def started(self, stamp_ns, timeout=30.0):
        """Until the cell's controller samples a trajectory stamped ``stamp_ns``."""
        return self.client.wait_for(
            lambda: any(start_ns(m) == stamp_ns for m in self.controller_state[-50:]),
            timeout,
        )

    def send(self, robot, move, at=None):
        """Send ``move`` (planned with ``robot``) to start at sim time ``at`` (s).

        An explicit ``header.stamp`` either way: straight to the controller (``none``) or to the
        node, which answers with the same start. The cell slows to :data:`ANNOUNCE_RTF` until
        its controller has the trajectory, so that neither the bench's nor the node's latency
        moves the timeline: every variant runs the same. ``at`` defaults to now +
        :data:`LEAD`, and is never earlier than that. Returns the start (set on ``move``).
        """
        from pt1300_dynamics.ros.cell_client import trajectory

        t, q, qd, qdd = planned_points(robot, move)
        c = self.client
        key = 'controller' if self.variant == 'none' else 'node'
        with c.slowed(ANNOUNCE_RTF, self.rtf, cell=CELL):
            for _attempt in range(3):
                start = max(c.sim_now() + LEAD, 0.0 if at is None else at)
                stamp = int(round(start * 1e9))
                c.send(key, trajectory(self.names, t, q, qd, qdd, stamp_ns=stamp))
                if self.started(stamp, timeout=60.0):
                    move.t0 = stamp / 1e9
                    self.moves.append(move)
                    return move.t0
        raise RuntimeError('the controller never started the trajectory:\n' + self.logs())

    def wait_end(self, move, after=0.0):
        """Until the cell's clock passes ``after`` s beyond the end of ``move``."""
        t = move.t0 + move.duration + after
        if not self.client.wait_for(lambda: self.client.sim_now() >= t, timeout=600.0):
            raise RuntimeError('sim time stalled:\n' + self.logs())

    def set_payload(self, mass):
        """Pick or place: the cell's payload, then the node's (which sends the new hold).

        The cell slows to :data:`ANNOUNCE_RTF` meanwhile; the sim time from the cell's change to
        the controller taking the node's hold is kept in :attr:`announce_delays`.
        """
        c = self.client
        with c.slowed(ANNOUNCE_RTF, self.rtf, cell=CELL):
            prior = start_ns(self.controller_state[-1]) if self.controller_state else 0
            c.set_parameters(CELL, payload_mass=float(mass))
            changed = c.sim_now()
            if self.variant != 'none':
                c.set_parameters(NODE, payload_mass=float(mass))
                taken = c.wait_for(
                    lambda: any(start_ns(m) > prior for m in self.controller_state[-5:]), 60.0
                )
                if taken:
                    start = max(start_ns(m) for m in self.controller_state[-5:])
                    self.announce_delays.append(start / 1e9 - changed)

    def logs(self):
        return '\n'.join(p.log()[-3000:] for p in self.procs)

    def close(self):
        self.client.close()
        return [p.stop() for p in self.procs]


def measure(robot, run, moves, t0, t1):
    run.client.wait_sim(t1)  # every state up to t1 recorded
    s = run.client.states(t0, t1)
    return tracking_error(robot, s.t, s.q, reference(robot, run.moves, s.t))


def paper_move(run, robot, q_start):
    """Settle at the start with the variant's hold, then the paper's move; its window."""
    hold = Move(q_start, q_start, 0.5, kind='joints')
    run.send(robot, hold)
    run.wait_end(hold)
    start, goal, duration = PAPER_MOVE
    move = Move(start, goal, duration)
    run.send(robot, move, at=hold.t0 + hold.duration + 0.5)
    run.wait_end(move, after=SETTLE)
    return move.t0, move.t0 + duration + SETTLE


def cycle(run, robot, q_from):
    """Place what is held, go to the pick, then the six legs with pick and place; its window.

    The legs follow each other GAP s apart, DWELL s after the pick and the place (the payload
    changes at the dwell's start); the window runs from the pick to SETTLE s after the last
    leg, the same length in every variant.
    """
    legs = cycle_legs(robot)
    run.set_payload(0.0)
    q_pick = pt.inverse_kinematics(robot, legs[0][0]).q
    approach = Move(q_from, q_pick, 1.5, kind='joints')
    run.send(robot, approach)
    run.wait_end(approach, after=0.5)
    end = approach.t0 + approach.duration + 0.5
    first = None
    for k, (a, b, mass, duration) in enumerate(legs):
        gap = GAP
        if k in (0, 3):  # pick before the loaded legs, place before the empty ones
            run.set_payload(mass)
            first = end if first is None else first
            gap = DWELL
        move = Move(a, b, duration)
        run.send(robot, move, at=end + gap)
        run.wait_end(move)
        end = move.t0 + move.duration
    run.wait_end(move, after=SETTLE)
    return first, end + SETTLE


# --------------------------------------------------------------------------------- the run
def identify(out, truth_path, noise, seed, rtf, env, periods):
    """Excite (no payload), record /joint_states into a bag, identify from it: the YAML."""
    from pt1300_dynamics.cli import main as pt1300
    from pt1300_dynamics.ident import excitation
    from pt1300_dynamics.ros.record import record
    from pt1300_dynamics.ros.send import joint_trajectory_message, send_trajectory

    nominal = pt.load_robot()
    exc = excitation.design_excitation(nominal, payload_mass=0.0, seed=seed)
    played = excitation.faded_excitation(nominal, exc, periods=periods, payload_mass=0.0)
    run = CellRun(out, 'ident', truth_path, None, 'none', 0.0, noise, seed, rtf, env)
    try:
        q0 = run.client.states().q[-1]
        to_start = Move(q0, played.start, 3.0, kind='joints')
        run.send(nominal, to_start)
        run.wait_end(to_start, after=0.5)
        bag = out / 'excitation_bag'
        ready, stop = threading.Event(), threading.Event()
        result = {}
        recorder = threading.Thread(
            target=lambda: result.update(
                rec=record('/joint_states', bag, stop=stop, ready=ready, use_sim_time=True)
            )
        )
        recorder.start()
        ready.wait(30.0)
        begin = run.client.sim_time()
        msg = joint_trajectory_message(
            nominal.joint_names, played.t, played.q, played.qd, played.qdd
        )
        # what excite --send -w 2 does: the controller and the client listening on its topic
        send_trajectory('/arm_controller/joint_trajectory', msg, subscribers=2)
        run.client.wait_sim(begin + float(played.t[-1]) + 1.0, timeout=3600.0)
        stop.set()
        recorder.join(60.0)
    finally:
        run.close()
    identified = out / 'identified.yaml'
    code = pt1300(['identify', '--bag', str(bag), '--payload', '0', '--out', str(identified)])
    if code != 0:
        raise RuntimeError('pt1300 identify failed')
    return identified, result['rec'].count, float(played.t[-1])


def measure_all(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    nominal = pt.load_robot()
    truth_path = out / 'truth.yaml'
    truth_path.write_text(yaml.safe_dump(perturbed_config(nominal, seed=args.seed)))
    truth = pt.load_robot(truth_path)
    noise = list(args.noise if args.noise is not None else NOISE)
    report = {'seed': args.seed, 'torque_noise': noise, 'cycle_stretch': CYCLE_STRETCH}
    configs = {'none': None, 'nominal': pt.default_config_path(), 'truth': truth_path}
    if not args.skip_identification:
        t0 = time.monotonic()
        identified, count, span = identify(
            out, truth_path, noise, args.seed, args.rtf, env, args.periods
        )
        configs['identified'] = identified
        report['identification'] = {
            'samples': count,
            'duration': span,
            'wall': time.monotonic() - t0,
        }
    variants = [v for v in VARIANTS if v in configs and v in args.variants]
    q_start = pt.inverse_kinematics(nominal, START_POSE).q
    results, extras = {}, {}
    for variant in variants:
        t0 = time.monotonic()
        run = CellRun(
            out,
            variant,
            truth_path,
            configs[variant],
            variant,
            PAYLOAD,
            noise,
            args.seed,
            args.rtf,
            env,
        )
        try:
            w_move = paper_move(run, nominal, q_start)
            e_move = measure(nominal, run, None, *w_move)
            entry = {'paper_move': e_move}
            if not args.skip_cycle:
                q_now = run.client.states().q[-1]
                w_cycle = cycle(run, nominal, q_now)
                entry['cycle'] = measure(nominal, run, None, *w_cycle)
            sim = run.client.sim_time()
            s = run.client.states()
            np.savez_compressed(
                out / f'{variant}_states.npz',
                t=s.t,
                q=s.q,
                qd=s.qd,
                effort=s.effort,
                moves=np.array(
                    [(m.t0, m.duration, m.kind == 'line', *m.start, *m.goal) for m in run.moves]
                ),
            )
        finally:
            logs = run.close()
        wall = time.monotonic() - t0
        results[variant] = entry
        extras[variant] = {
            'late_trajectories': logs[0].count('late so far'),
            'announce_delays_ms': [round(1e3 * d, 2) for d in run.announce_delays],
            'sim_time': sim,
            'wall': wall,
        }
        print(
            f'{variant}: {sim:.1f} s of sim time in {wall:.1f} s; paper move TCP max '
            f'{1e3 * e_move.tcp_max:.3f} mm',
            flush=True,
        )
    report['results'] = {
        v: {k: summary(e) for k, e in entry.items()} for v, entry in results.items()
    }
    report['runs'] = extras
    report['truth_vs_nominal'] = truth_difference(nominal, truth)
    (out / 'closed_loop.json').write_text(json.dumps(report, indent=2))
    table = markdown_table(report['results'])
    late = {v: e['late_trajectories'] for v, e in extras.items() if e['late_trajectories']}
    if late:
        table += (
            f'\nWARNING: trajectories arrived after their start in {late}: JTC started them '
            'part-way, so those rows are not the loop alone (the machine was busier than LEAD '
            'allows for).\n'
        )
    (out / 'closed_loop.md').write_text(table)
    print(table)
    plot(args.plot or out / 'closed_loop.png', results)
    return report


def truth_difference(nominal, truth):
    """How far the truth robot is from the YAML: relative change of every mass, per body."""
    return {
        b.name: round(float(t.mass / b.mass - 1.0), 3) for b, t in zip(nominal.bodies, truth.bodies)
    }


def summary(e):
    return {
        'tcp_max_mm': 1e3 * e.tcp_max,
        'tcp_rms_mm': 1e3 * e.tcp_rms,
        'joint_max_mrad': (1e3 * e.joint_max).tolist(),
        'joint_rms_mrad': (1e3 * e.joint_rms).tolist(),
    }


def markdown_table(results):
    lines = []
    for what, title in (('paper_move', "Paper's move, 300 kg"), ('cycle', 'Standard cycle')):
        rows = [(v, r[what]) for v, r in results.items() if what in r]
        if not rows:
            continue
        lines += [
            f'{title}:',
            '',
            '| feedforward | TCP max [mm] | TCP RMS [mm] | joint max [mrad] (j1..j4) '
            '| joint RMS [mrad] (j1..j4) |',
            '|---|---:|---:|---|---|',
        ]
        for v, s in rows:
            jm = ' '.join(f'{x:.3g}' for x in s['joint_max_mrad'])
            jr = ' '.join(f'{x:.3g}' for x in s['joint_rms_mrad'])
            lines.append(f'| {v} | {s["tcp_max_mm"]:.3g} | {s["tcp_rms_mm"]:.3g} | {jm} | {jr} |')
        lines.append('')
        if all(k in results for k in ('none', 'truth')):
            none, tru = results['none'][what], results['truth'][what]
            lines.append(
                f'truth vs none: max TCP error / {none["tcp_max_mm"] / tru["tcp_max_mm"]:.1f}'
            )
        if all(k in results for k in ('nominal', 'identified', 'truth')):
            nom = results['nominal'][what]['tcp_max_mm']
            idn = results['identified'][what]['tcp_max_mm']
            tru = results['truth'][what]['tcp_max_mm']
            gap = nom - tru
            share = (nom - idn) / gap if gap != 0 else float('nan')
            lines.append(
                f'identified removes {100 * share:.0f} % of the nominal-truth gap in max TCP error'
            )
        lines.append('')
    return '\n'.join(lines)


def plot(path, results):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    whats = [w for w in ('paper_move', 'cycle') if any(w in r for r in results.values())]
    fig, axes = plt.subplots(len(whats), 1, figsize=(9, 3.2 * len(whats)), squeeze=False)
    for ax, what in zip(axes[:, 0], whats):
        for variant, entry in results.items():
            if what in entry:
                e = entry[what]
                ax.semilogy(e.t - e.t[0], 1e3 * np.maximum(e.tcp, 1e-6), label=variant, lw=1)
        ax.set_title("Paper's move, 300 kg" if what == 'paper_move' else 'Standard cycle')
        ax.set_xlabel('s from the start')
        ax.set_ylabel('TCP error [mm]')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(title='feedforward')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    from domain_ids import pick_domain_id

    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default='out/cell')
    ap.add_argument('--plot', default=None)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument(
        '--noise',
        type=float,
        nargs='+',
        default=None,
        help=f'torque noise N*m, one or one per joint (default {list(NOISE)})',
    )
    ap.add_argument('--periods', type=int, default=4, help='excitation periods (10 s each)')
    ap.add_argument('--rtf', type=float, default=1.0, help="the cell's real_time_factor")
    ap.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument('--skip-identification', action='store_true')
    ap.add_argument('--skip-cycle', action='store_true')
    args = ap.parse_args(argv)
    os.environ['ROS_DOMAIN_ID'] = str(pick_domain_id())
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    measure_all(args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
