"""The monitoring proof through ROS: sim_cell and dynamics_node, calibrated and judged over DDS.

The same cell as bench/monitoring.py (MuJoCo truth robot 10-40 % off behind the JTC port), now
as ``sim_cell`` with ``dynamics_node`` on its ``/clock``, both started as the launch file starts
them. Measured efforts carry ``--noise`` of each joint's peak torque (default 2 %).

0. The model, identified through ROS as bench/closed_loop.py does it (unless ``--model``): the
   cell alone (PID, no payload), ``pt1300 excite``'s excitation (``--periods`` of 10 s, faded
   from and to rest) sent as ``excite --send -w 2`` sends it, ``/joint_states`` recorded as
   ``pt1300 record`` records it, ``pt1300 identify --bag``. The node runs on that YAML.

1. A collision-free recording through ROS, on a cell and node of its own (noise seed
   ``--seed`` + 1): two standard cycles (300 and 150 kg) with the picks announced before the
   bag is taken and the places after it is released (``payload_mass`` of the node and of the
   cell, set over their parameter services), ``/joint_states`` and the node's
   ``monitor/payload`` recorded into a rosbag2; ``pt1300 monitor-calibrate`` on it. The judged
   run's node starts with its bands (what ``--params-file bands.yaml`` gives it).
2. False alarms: ``--clean-cycles`` standard cycles (default 30) with picks (0-300 kg,
   announced) and places and no push: every ``monitor/collision`` onset and payload mismatch
   is a false alarm; the payload estimate 0.5 s into each loaded leg.
3. Judged on further cycles: 500 N and 2 kN pushes in random directions through
   ``~/apply_wrench`` during the legs, ``monitor/collision`` against each push's start (sim
   time), false alarms outside the pushes, the payload estimate 0.5 s into each loaded leg; an
   unannounced drop at the end.
4. ``--constant-pushes`` pushes of 500-1500 N for ``--push-seconds`` (default 12 of 1 s,
   alternately from the start of a loaded leg's swing and at rest at the pick pose, the arm
   brought back by the empty leg in between): ``monitor/external_effort`` against the truth's
   ``J^T F`` at the measured states, both averaged from 0.25 s into the push (25 observer time
   constants) to its end (in motion: or to the swing's end). At rest, the error per joint
   against the static friction the monitor allows (1.5 times the model's Coulomb friction):
   what the drives' stiction can take of a push without a measured torque changing.

Run (ROS underlay and the built workspace sourced): ``make bench-monitor-ros``, or
``.venv/bin/python bench/monitoring_ros.py [--model identified.yaml] [--cycles 3]``; the short
run of the constant pushes alone: ``--cycles 0 --clean-cycles 0``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from domain_ids import pick_domain_id

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main as pt1300
from pt1300_dynamics.control.monitor import MonitorSettings
from pt1300_dynamics.design.engineering import cycle_time
from pt1300_dynamics.ident import bag
from pt1300_dynamics.sim.lockstep import standard_cycle
from pt1300_dynamics.sim.truth import perturbed_config

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = pt.load_robot()
NAMES = list(NOMINAL.joint_names)
NS = 1_000_000_000
PAYLOAD_TOPIC = '/monitor/payload'
RTF = 1.0  # the cell's pace (the launch file's default)
# The cell's pace while it and the node are told what happens at one instant in a cell (a pick
# and its announcement, a trajectory and its start, a drop): the calls' wall time then costs
# this share of it in sim time, and a loaded machine does not put a mismatch into the recording
TELL_RTF = 0.01
SETTLED = 0.25  # s into a constant push (25 observer time constants): its estimate from then on


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def onsets_of(times, gap=0.05):
    """The first of each run of flagged stamps (s): a flag more than ``gap`` after the last."""
    return [t for k, t in enumerate(times) if k == 0 or t - times[k - 1] > gap]


class Session:
    """sim_cell + dynamics_node + a client, as the launch file starts them."""

    def __init__(self, truth_path, model_path, q0, noise, seed, out, node=None):
        from pt1300_dynamics.msg import CollisionState, PayloadEstimate
        from sensor_msgs.msg import JointState

        from pt1300_dynamics.ros.cell_client import CellClient, launched_cell

        self.procs = launched_cell(
            ROOT,
            {'truth_config': truth_path, 'robot_config': model_path},
            out,
            env=dict(os.environ),
            cell={
                'torque_noise': list(map(float, noise)),
                'noise_seed': int(seed),
                'initial_positions': list(map(float, q0)),
                'payload_mass': 0.0,
            },
            node={'payload_mass': 0.0, **(node or {})},
        )
        self.client = c = CellClient('pt1300_monitoring_bench')
        self.collision = c.listen(CollisionState, '/monitor/collision', depth=5000)
        self.payload = c.listen(PayloadEstimate, '/monitor/payload', depth=5000)
        self.external = c.listen(JointState, '/monitor/external_effort', depth=5000)
        if not c.wait_matched('controller', 'node', timeout=120.0):
            raise RuntimeError('the cell or the node did not come up:\n' + self.log())
        c.wait_for(lambda: c.sim_time() > 0.2, 120.0)

    def log(self):
        return '\n'.join(p.log()[-3000:] for p in self.procs)

    def close(self):
        self.client.close()
        return [p.stop() for p in self.procs]

    # ------------------------------------------------------------------------------ acting
    def wait(self, t):
        if not self.client.wait_sim(t, timeout=600.0):
            raise RuntimeError(f'sim time {t} never reached:\n' + self.log())

    def send(self, leg):
        """The leg to the node; its start and end, s of sim time."""
        from pt1300_dynamics.ros.cell_client import stamp_of, trajectory

        c = self.client
        with c.slowed(TELL_RTF, RTF):
            for _ in range(3):
                seen = len(c.sent_to_controller)
                c.send('node', trajectory(NAMES, leg.t, leg.q, leg.qd, leg.qdd))
                if c.wait_for(
                    lambda seen=seen: any(len(m.points) > 1 for m in c.sent_to_controller[seen:]),
                    20,
                ):
                    answer = next(m for m in c.sent_to_controller[seen:] if len(m.points) > 1)
                    start = stamp_of(answer) / NS
                    return start, start + float(leg.t[-1])
        raise RuntimeError('the node never answered:\n' + self.log())

    def pick(self, mass):
        with self.client.slowed(TELL_RTF, RTF):
            self.client.set_parameters('/dynamics_node', payload_mass=float(mass))
            self.client.set_parameters('/sim_cell', payload_mass=float(mass))

    def place(self):
        with self.client.slowed(TELL_RTF, RTF):
            self.client.set_parameters('/sim_cell', payload_mass=0.0)
            self.client.set_parameters('/dynamics_node', payload_mass=0.0)

    def push(self, force, duration=0.05):
        from geometry_msgs.msg import Wrench
        from pt1300_dynamics.srv import ApplyWrench

        req = ApplyWrench.Request(duration=float(duration))
        req.wrench = Wrench()
        req.wrench.force.x, req.wrench.force.y, req.wrench.force.z = map(float, force)
        res = self.client.call(ApplyWrench, '/sim_cell/apply_wrench', req)
        if not res.success:
            raise RuntimeError(res.message)
        return res.start.sec + res.start.nanosec * 1e-9

    def cycle(self, loaded, empty, mass, dwell=0.3, pushes=None):
        """One cycle; ``pushes(leg, start, end)`` yields ``(t, force)`` to push at."""
        done, events = [], {'pick': self.client.sim_time()}
        self.pick(mass)
        self.wait(self.client.sim_time() + dwell)
        for name, leg in (('loaded', loaded), ('empty', empty)):
            start, end = self.send(leg)
            events[name] = (start, end)
            for t, force in pushes(name, start, end) if pushes else ():
                self.wait(t)
                done.append((self.push(force), force))
            self.wait(end + dwell)
            if name == 'loaded':
                events['place'] = self.client.sim_time()
                self.place()
                self.wait(self.client.sim_time() + dwell)
        return events, done


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        '--model', default=None, help='robot YAML for the node (default: identified through ROS)'
    )
    ap.add_argument(
        '--periods', type=int, default=8, help='excitation periods of 10 s to identify from'
    )
    ap.add_argument('--noise', type=float, default=0.02)
    ap.add_argument('--cycles', type=int, default=3, help='cycles with pushes (default 3)')
    ap.add_argument(
        '--clean-cycles', type=int, default=30, help='cycles without pushes (default 30)'
    )
    ap.add_argument(
        '--constant-pushes', type=int, default=12, help='pushes against J^T F (default 12)'
    )
    ap.add_argument('--push-seconds', type=float, default=1.0, help='of each constant push')
    ap.add_argument(
        '--seed',
        type=int,
        default=4001,
        help="the cell's noise and the trials' draws (the identification's: this - 1)",
    )
    ap.add_argument('--out', default=str(ROOT / 'out' / 'monitoring_ros'))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ['ROS_DOMAIN_ID'] = str(pick_domain_id())
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    t_wall = time.perf_counter()
    truth_path = out / 'truth.yaml'
    truth_path.write_text(yaml.safe_dump(perturbed_config(NOMINAL, seed=11)))
    truth = pt.load_robot(truth_path)
    sys.path.insert(0, str(ROOT / 'test'))
    from monitoring_fixtures import cycle_noise

    # the drives' noise: a share of the truth's peak torques along the nominal cycle
    noise = cycle_noise(truth, *standard_cycle(NOMINAL, 300.0)[:2], args.noise)
    if args.model:
        model_path = Path(args.model)
    else:
        from closed_loop import identify

        ident_dir = out / 'identification'
        if ident_dir.exists():
            shutil.rmtree(ident_dir)
        ident_dir.mkdir()
        t_id = time.perf_counter()
        model_path, count, span = identify(
            ident_dir, truth_path, noise, args.seed - 1, RTF, dict(os.environ), args.periods
        )
        print(
            f'identified through ROS from {count} recorded states ({span:.0f} s of '
            f'excitation) in {(time.perf_counter() - t_id) / 60:.1f} min: {model_path}'
        )
    model = pt.load_robot(model_path)
    loaded, empty, q0 = standard_cycle(model, 300.0)
    # the start and end of the loaded leg's swing (after the lift, before the lowering), s into
    # the leg: where a push is "in motion"
    swing = np.cumsum([seg[3] for seg in cycle_time(model, 300.0, drive=True).segments[:2]])
    # 1. a collision-free recording through ROS, on a cell and node of its own (own noise seed)
    calibration = out / 'calibration'
    calibration.mkdir(exist_ok=True)
    s = Session(truth_path, model_path, q0, noise, seed=args.seed + 1, out=calibration)
    try:
        c = s.client
        c.forget_states()
        t0 = c.sim_time()
        for mass in (300.0, 150.0):
            s.cycle(loaded, empty, mass)
        st = c.states(t0)
        pay = [(stamp(m), m.assumed_mass) for m in list(s.payload) if stamp(m) >= t0]
    finally:
        s.close()
    bag_dir = out / 'good_run_bag'
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    bag.write_joint_states(
        bag_dir,
        '/joint_states',
        st.t,
        NAMES,
        st.q,
        st.qd,
        st.effort,
        payload=(PAYLOAD_TOPIC, [p[0] for p in pay], [p[1] for p in pay]),
    )
    # the calibration, its bands the judged node's parameters (as --params-file bands.yaml)
    params = out / 'params.yaml'
    assert (
        pt1300(
            ['monitor-calibrate', '--config', str(model_path), '--bag', str(bag_dir)]
            + ['--margin', '1.5', '--out', str(params)]
        )
        == 0
    )
    values = yaml.safe_load(params.read_text())['dynamics_node']['ros__parameters']
    print(f'calibrated through ROS on {len(st.t)} samples: {values}')
    s = Session(truth_path, model_path, q0, noise, seed=args.seed, out=out, node=values)
    rng = np.random.default_rng(args.seed)
    try:
        c = s.client
        t_judge = c.sim_time()

        # 2. clean cycles: any collision or mismatch is a false alarm
        clean = []
        masses = rng.uniform(0.0, 300.0, args.clean_cycles)
        masses[:3] = (0.0, 300.0, 150.0)[: len(masses)]
        t_clean = c.sim_time()
        for mass in masses:
            clean.append((float(mass), s.cycle(loaded, empty, float(mass))[0]))
        t_pushed = c.sim_time()

        # 3. judged cycles with pushes, then a drop
        def pushes(name, start, end):
            t = start + 0.1
            while t + 0.15 <= end:
                magnitude = 2000.0 if rng.uniform() < 0.2 else 500.0
                d = rng.normal(size=3)
                yield t, magnitude * d / np.linalg.norm(d)
                t += 0.4

        done, cycles = [], []
        for _ in range(args.cycles):
            mass = float(rng.uniform(0.0, 300.0))
            events, d = s.cycle(loaded, empty, mass, pushes=pushes)
            done += d
            cycles.append((mass, events))
        s.pick(300.0)
        s.wait(c.sim_time() + 0.3)
        start, drop_end = s.send(loaded)
        s.wait(start + 1.0)
        with c.slowed(TELL_RTF, RTF):
            drop0 = c.sim_now()
            c.set_parameters('/sim_cell', payload_mass=0.0)
            drop1 = c.sim_now()
        s.wait(drop_end + 0.3)
        c.set_parameters('/dynamics_node', payload_mass=0.0)
        s.wait(c.sim_time() + 0.2)
        s.wait(s.send(empty)[1] + 0.3)  # back at the pick pose

        # 4. constant pushes: the external torque once settled
        constant = []
        for k in range(args.constant_pushes):
            mass = float(rng.uniform(0.0, 300.0))
            d = rng.normal(size=3)
            force = float(rng.uniform(500.0, 1500.0)) * d / np.linalg.norm(d)
            s.pick(mass)
            s.wait(c.sim_time() + 0.3)
            if k % 2 == 0:  # in the swing of a loaded leg, judged up to its end
                start, end = s.send(loaded)
                s.wait(start + swing[0])
                with c.slowed(TELL_RTF, RTF):  # the call's latency moves the push less
                    at = s.push(force, args.push_seconds)
                s.wait(max(end, at + args.push_seconds) + 0.3)
                until = min(at + args.push_seconds, start + swing[1])
            else:
                start = at = s.push(force, args.push_seconds)
                s.wait(at + args.push_seconds + 0.3)
                until = at + args.push_seconds
            constant.append(('motion' if k % 2 == 0 else 'rest', force, at, until, at - start))
            s.place()
            s.wait(c.sim_time() + 0.3)
            if k % 2 == 0:
                s.wait(s.send(empty)[1] + 0.3)  # back at the pick pose
    finally:
        logs = s.close()
    # ------------------------------------------------------------------------------ results
    col = [(stamp(m), m) for m in list(s.collision) if stamp(m) >= t_judge]
    pay = [(stamp(m), m) for m in list(s.payload)]
    clean_col = [t for t, m in col if t_clean <= t < t_pushed and m.collision]
    clean_col = onsets_of(clean_col)
    bad = [t_ for t_, m in pay if t_clean <= t_ < t_pushed and not m.consistent]
    bad = onsets_of(bad)
    print(
        f'\n{len(clean)} standard cycles without pushes ({t_pushed - t_clean:.0f} s of sim '
        f'time), picks and places: {len(clean_col)} collisions, {len(bad)} payload mismatches'
    )
    for t in clean_col + bad:
        print(f'  false alarm at {t:.3f} s of sim time')
    errors = []
    for mass, events in clean:
        a = events['loaded'][0] + 0.5
        est = next((m for t, m in pay if t >= a), None)
        if est is not None:
            errors.append(est.mass - mass)
    if errors:
        worst = max(errors, key=abs)
        print(
            f'payload estimate 0.5 s into the loaded leg, {len(errors)} picks of 0-300 kg: '
            f'error median {np.median(np.abs(errors)):.2f} kg, worst {worst:+.2f} kg'
        )
    rows = []
    for start, force in done:
        hits = [m for t, m in col if start <= t <= start + 0.05 and m.collision]
        latency = stamp(hits[0]) - start if hits else None
        rows.append((float(np.linalg.norm(force)), latency, hits[0].joints if hits else ()))
    print('\n| force | trials | detected <= 50 ms | latency median / max [ms] |')
    print('|---|---|---|---|')
    for m in (500.0, 2000.0):
        sel = [r for r in rows if abs(r[0] - m) < 1.0]
        lat = [r[1] for r in sel if r[1] is not None]
        if sel:
            lat_s = f'{1e3 * np.median(lat):.0f} / {1e3 * np.max(lat):.0f}' if lat else '-'
            print(
                f'| {m:.0f} N | {len(sel)} | {len(lat)} ({100 * len(lat) / len(sel):.0f} %) | '
                f'{lat_s} |'
            )
    pushed = [(t0_, t0_ + 0.25) for t0_, _ in done]
    false = [
        t
        for t, m in col
        if m.collision and t_pushed <= t < drop0 and not any(a <= t <= b for a, b in pushed)
    ]
    onsets = onsets_of(false)
    print(
        f'\ncollisions outside the pushes (their start to 0.25 s after it) over {args.cycles} '
        f'cycles with pushes: {len(onsets)}'
    )
    marks = [(t, f'push {np.linalg.norm(f):.0f} N') for t, f in done]
    for _, events in cycles:
        for name, at in events.items():
            marks += (
                [(at[0], f'{name} start'), (at[1], f'{name} end')]
                if isinstance(at, tuple)
                else [(at, name)]
            )
    for t in onsets:
        at, what = min(marks, key=lambda m: abs(m[0] - t))
        before = [(t - p, np.linalg.norm(f)) for p, f in done if p < t]
        last = (
            f'; the last push {1e3 * before[-1][0]:.0f} ms before it ({before[-1][1]:.0f} N)'
            if before
            else ''
        )
        joints = next((m.joints for tc, m in col if tc == t), ())
        print(
            f'  at {t:.3f} s of sim time ({", ".join(joints)}), {1e3 * (t - at):+.0f} ms from '
            f'the {what}{last}'
        )
    for mass, events in cycles:
        a = events['loaded'][0] + 0.5
        est = next((m for t, m in pay if t >= a), None)
        if est is not None:
            print(
                f'payload {mass:.1f} kg: {est.mass:.2f} kg 0.5 s into the loaded leg '
                '(pushed 0.1 s in and at 0.5 s)'
            )
    flagged = [t for t, m in pay if t >= drop0 and not m.consistent]
    drop_collisions = [t for t, m in col if drop0 <= t <= drop_end and m.collision]
    print(
        f'unannounced drop: mismatch {1e3 * (flagged[0] - drop1):.0f} ms after the set returned; '
        f'collisions after it: {len(drop_collisions)}'
        if flagged
        else 'unannounced drop: never flagged'
    )
    static = MonitorSettings._field_defaults['breakaway'] * np.asarray(model.drive.coulomb)
    print(
        '\n| constant push | state | judged [s into the leg] | J^T F [N m] | estimate [N m] | '
        'error | largest joint error / static friction | joints 1-3 slower than 0.02 rad/s |'
    )
    print('|---|---|---|---|---|---|---|---|')
    ext = [(stamp(m), np.asarray(m.effort, dtype=float)) for m in list(s.external)]
    for state, force, at, until, into in constant:
        window = (at + SETTLED, until)
        st = c.states(*window)
        slow = np.mean(np.abs(st.qd[:, :3]) < 0.02, axis=0)
        jtf = np.mean([pt.jacobian(truth, q).T @ np.r_[force, 0.0] for q in st.q], axis=0)
        est = np.mean([e for t, e in ext if window[0] < t <= window[1]], axis=0)
        err = np.linalg.norm(est - jtf) / np.linalg.norm(jtf)
        print(
            f'| {np.linalg.norm(force):.0f} N | {state} | '
            f'{"-" if state == "rest" else f"{into + SETTLED:.2f}-{into + until - at:.2f}"} | '
            f'{np.round(jtf).tolist()} | '
            f'{np.round(est).tolist()} | {100 * err:.1f} % | '
            f'{np.max(np.abs(est - jtf) / static):.2f} | '
            f'{" ".join(f"{100 * x:.0f} %" for x in slow)} |'
        )
    node_log = logs[1]
    print(f'\nnode log mentions the caveat: {"not a safety function" in node_log}')
    print(f'{(time.perf_counter() - t_wall) / 60:.1f} min')


if __name__ == '__main__':
    main()
