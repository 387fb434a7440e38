"""What each of dynamics_node's process workarounds buys: on against off, in one run.

    make bench-workarounds     (~30 min; --only a,b to measure some; writes docs/WORKAROUNDS.md)

Each workaround of pt1300_dynamics/ros/process.py is turned off by name for a measurement
(``PT1300_WORKAROUNDS_OFF``, read once by the node's process; not a setting for users) and
measured on the figure it targets, in a scenario of its own: 5 runs with it and 5 without,
alternating (on/off, then off/on, ...), each run a new node process started as ``ros2 run``
starts it with the default parameters. The ratio is the median of the runs without over the
median of the runs with it (every figure here is better when smaller); a workaround is kept
where the ratio is at least :data:`KEEP_RATIO`.

Scenarios (this process streams one-point setpoints and times each answer by its arrival in
its reader, as bench/reliability.py does; a planner process sends the trajectories):

- ``trajectory``: 1 kHz for 10 s, a ``max_points`` trajectory at 1.5, 4.5 and 7.5 s. Figures:
  the stream's largest latency from a trajectory's send to 10 ms after its answer arrived (the
  largest of the three: ``stall``), and the p99 of the setpoints sent in those windows
  (``compute_p99``: while a trajectory computes and is written).
- ``rss``: 200 Hz, four ``max_points`` trajectories 2.5 s apart from 1 s: the node's RSS 2 s
  after the last answer arrived, minus its RSS before the first (``rss``, MB; growths below
  :data:`RSS_FLOOR_MB` count as that, the resolution of the measurement).

The machine's load (steal, CPUs busy, of them with other processes) is measured once a second
in every run and reported per workaround; a verdict from runs where other processes kept
``NOISY_OTHERS`` CPUs busy, the client fell behind or setpoints were dropped (outside a burst)
is marked not decided.
"""

from __future__ import annotations

import argparse
import datetime
import gc
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import reliability
from domain_ids import pick_domain_id
from spin_client import (
    MachineLoad,
    machine,
    node_command,
    rss_mb,
    source_first,
    stop_process,
)

REPO = Path(__file__).resolve().parents[1]
KEEP_RATIO = 1.3
RUNS = 5  # per side
RSS_FLOOR_MB = 0.5
NOISY_OTHERS = reliability.NOISY_OTHERS

# name (PT1300_WORKAROUNDS_OFF, or an environment variable=value for the one the executable
# sets), what it is, scenario, figure, the figure's words; every figure is better when smaller.
WORKAROUNDS = (
    (
        'gil_free_write',
        'the trajectory answer written without the GIL (process.publish_serialized)',
        'trajectory',
        'stall',
        "the stream's largest stall while a max_points answer is written, ms",
    ),
    (
        'own_participant',
        'the trajectory answer from a DDS participant of its own (process.trajectory_writer)',
        'trajectory',
        'stall',
        "the stream's largest stall while a max_points answer is written, ms",
    ),
    (
        'mmap_threshold',
        'the fixed glibc mmap threshold (process.fix_mmap_threshold)',
        'rss',
        'rss',
        'RSS growth after four max_points trajectories, MB',
    ),
    (
        'malloc_trim',
        "the heap's free pages given back after a large answer (process.release_free_memory)",
        'rss',
        'rss',
        'RSS growth after four max_points trajectories, MB',
    ),
    (
        'take_queued',
        'the queued backlog answered in one pass (process.take_queued)',
        'trajectory',
        'dropped',
        'setpoints dropped (of 10 000) while three max_points answers compute and are written',
    ),
    (
        'OPENBLAS_NUM_THREADS=2',
        'BLAS on one thread (scripts/dynamics_node; off: two threads)',
        'trajectory',
        'stall',
        "the stream's largest stall while a max_points answer is computed and written, ms",
    ),
    (
        'fastdds_profile',
        'the Fast DDS profile config/fastdds_node.xml (process.use_fastdds_profile)',
        'rss',
        'rss',
        'RSS growth after four max_points trajectories, MB',
    ),
)


def _env_for(name, on, env):
    """The node's environment with workaround ``name`` on or off."""
    env = dict(env)
    env.pop('PT1300_WORKAROUNDS_OFF', None)
    if not on:
        if '=' in name:  # an environment variable the executable sets, given another value
            key, value = name.split('=', 1)
            env[key] = value
        else:
            env['PT1300_WORKAROUNDS_OFF'] = name
    return env


# ------------------------------------------------------------------------------ scenarios
def _stream_with_trajectories(client, proc, q, schedule, seconds, peer_env):
    """A 1 kHz stream for ``seconds`` while a sender sends ``schedule``: latencies, answers."""
    sender = reliability.start_sender(schedule, peer_env)
    reliability.go(client, sender)
    load = MachineLoad([proc.pid, os.getpid(), sender.pid])
    sent = client.stream(q, 1000.0, seconds, every=load)
    load.close()
    client.spin_for(0.5)
    lat = reliability.latencies(client, sent)
    return lat, reliability.sender_answers(sender, sent, lat), load


def scenario_trajectory(client, proc, q, args, peer_env):
    schedule = [(1.5, args.max_points), (4.5, args.max_points), (7.5, args.max_points)]
    lat, traj, load = _stream_with_trajectories(client, proc, q, schedule, 10.0, peer_env)
    window = np.zeros(len(lat), bool)
    for t in traj:
        window |= t['window']
    times = [t['round_trip_ms'] for t in traj if t['round_trip_ms'] is not None]
    return dict(
        stall=max(t['stall_ms'] for t in traj),
        compute_p99=reliability._ms(lat[window], 99),
        answer=statistics.median(times) if times else float('nan'),
        dropped=int(np.isnan(lat).sum()),
        load=load.summary(),
    )


def scenario_rss(client, proc, q, args, peer_env):
    schedule = [(1.0 + 2.5 * i, args.max_points) for i in range(4)]
    sender = reliability.start_sender(schedule, peer_env)
    t0 = reliability.go(client, sender)
    load = MachineLoad([proc.pid, os.getpid(), sender.pid])
    marks = {}

    def every(now):
        load(now)
        rel = time.time() - t0
        if 'before' not in marks and rel >= 0.5:
            marks['before'] = rss_mb(proc.pid)

    sent = client.stream(q, 200.0, schedule[-1][0] + 1.0, every=every)
    end = time.monotonic() + 15.0
    while sender.poll() is None and time.monotonic() < end:  # until every answer arrived
        sent += client.stream(q, 200.0, 0.25, every=every)
    sent += client.stream(q, 200.0, 2.0, every=every)
    marks['after'] = rss_mb(proc.pid)
    load.close()
    client.spin_for(0.5)
    lat = reliability.latencies(client, sent)
    reliability.sender_answers(sender, sent, lat)
    return dict(
        rss=max(marks['after'] - marks['before'], RSS_FLOOR_MB),
        rss_raw=marks['after'] - marks['before'],
        dropped=int(np.isnan(lat).sum()),
        load=load.summary(),
    )


SCENARIOS = dict(trajectory=scenario_trajectory, rss=scenario_rss)


def one_run(client, name, on, scenario, q, args, envs):
    env = _env_for(name, on, envs['node'])
    proc = subprocess.Popen(node_command(args.params_file, '--log-level', 'warn'), env=env)
    try:
        if not client.wait_matched(timeout=60.0, poll=0.02):
            raise RuntimeError(f'dynamics_node ({name} {"on" if on else "off"}) not discovered')
        client.spin_for(0.5)
        late0 = client.late
        out = SCENARIOS[scenario](client, proc, q, args, envs['peer'])
        out['late'] = client.late - late0
        out['alive'] = proc.poll() is None
    finally:
        stop_process(proc)
        client.wait_gone()
    return out


def measure(client, q, args, envs, picked):
    results = {}
    for name, what, scenario, figure, words in picked:
        runs = {True: [], False: []}
        started = time.monotonic()
        for i in range(args.runs):
            for on in (True, False) if i % 2 == 0 else (False, True):
                print(f'{name}: run {i + 1} {"on" if on else "off"} ...', flush=True)
                runs[on].append(one_run(client, name, on, scenario, q, args, envs))
        results[name] = dict(
            what=what,
            scenario=scenario,
            figure=figure,
            words=words,
            runs=runs,
            seconds=time.monotonic() - started,
        )
    return results


# ------------------------------------------------------------------------------ report
def _median(runs, key):
    values = [r[key] for r in runs if r.get(key) is not None and not np.isnan(r[key])]
    return statistics.median(values) if values else float('nan')


def _load_cell(runs):
    loads = [r['load'] for r in runs if r.get('load')]
    if not loads:
        return 'unknown'
    steal = statistics.median(ld['steal'] for ld in loads)
    steal_max = max(ld['steal_max'] for ld in loads)
    busy = statistics.median(ld['busy'] for ld in loads)
    others = statistics.median(ld['others'] for ld in loads)
    top = max(ld['others'] for ld in loads)
    return (
        f'steal {steal:.1f} % (worst second {steal_max:.0f} %), {busy:.2f} CPUs busy, '
        f'{others:.2f} with others (worst run {top:.2f})'
    )


def verdict_rows(results):
    rows = []
    for name, r in results.items():
        on, off = r['runs'][True], r['runs'][False]
        m_on, m_off = _median(on, r['figure']), _median(off, r['figure'])
        if m_on > 0:
            ratio = m_off / m_on
        else:  # nothing to improve on, or nothing at all with it and something without
            ratio = float('inf') if m_off > 0 else float('nan')
        noisy = any(
            (x.get('load') or {}).get('others', 0.0) >= NOISY_OTHERS
            or x.get('late')
            or (x.get('dropped') and r['figure'] != 'dropped')  # drops: that figure's own
            for x in on + off
        )
        verdict = 'keep' if ratio >= KEEP_RATIO else 'remove'
        rows.append(
            dict(
                name=name,
                what=r['what'],
                words=r['words'],
                on=m_on,
                off=m_off,
                ratio=ratio,
                verdict=verdict + (' (noisy run: not decided)' if noisy else ''),
                load=_load_cell(on + off),
                values_on=[x[r['figure']] for x in on],
                values_off=[x[r['figure']] for x in off],
                extra=_extra(r),
                dropped=sum(x.get('dropped', 0) for x in on + off),
                seconds=r['seconds'],
            )
        )
    return rows


def _extra(r):
    if r['figure'] == 'rss':
        raw = [f'{x["rss_raw"]:+.1f}' for x in r['runs'][True]]
        raw_off = [f'{x["rss_raw"]:+.1f}' for x in r['runs'][False]]
        return f'measured on {", ".join(raw)}; off {", ".join(raw_off)} MB'
    return ''


def report(rows, args, elapsed, date):
    lines = [
        '# What each process workaround of dynamics_node buys',
        '',
        f'Generated by `make bench-workarounds` (bench/workarounds.py) on {date}, in '
        f'{elapsed / 60:.0f} min. Machine: {machine()}.',
        '',
        f'Each workaround turned off by name (`PT1300_WORKAROUNDS_OFF`, read once by the '
        "node's process) and measured on the figure it targets in a scenario of its own "
        f'(bench/workarounds.py): {args.runs} runs with it, {args.runs} without, alternating, each '
        'a new node process with the default parameters. On, off: the medians of the runs; '
        f'ratio: off / on (every figure is better when smaller); keep where the ratio is at '
        f'least {KEEP_RATIO:g}. Load: the machine during the runs, medians over them (steal: '
        "the hypervisor's share of the CPU time; CPUs busy; of those, busy with processes other "
        'than the ones measured). A verdict is not decided (noisy) where, in any of its runs, '
        f'other processes kept {NOISY_OTHERS:g} CPUs or more busy, the client fell behind, or the '
        'node dropped a setpoint outside a burst: the machine, not the workaround, set the '
        'figure.',
        '',
        '| workaround | figure | on | off | ratio | verdict | load |',
        '|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        lines.append(
            f'| `{r["name"]}`: {r["what"]} | {r["words"]} | {r["on"]:.3g} | {r["off"]:.3g} | '
            f'{r["ratio"]:.2f} | {r["verdict"]} | {r["load"]} |'
        )
    lines += ['', '## Runs', '']
    for r in rows:
        lines.append(
            f'* `{r["name"]}` ({r["seconds"]:.0f} s): on '
            + ', '.join(f'{v:.3g}' for v in r['values_on'])
            + '; off '
            + ', '.join(f'{v:.3g}' for v in r['values_off'])
            + (f'; {r["extra"]}' if r['extra'] else '')
            + f'; setpoints dropped in all its runs: {r["dropped"]}.'
        )
    return '\n'.join(lines) + '\n'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--params-file', default='config/pt1300_node.yaml')
    ap.add_argument('--runs', type=int, default=RUNS, help='runs per side')
    ap.add_argument('--only', default='', help='comma-separated names (as in the table) to measure')
    ap.add_argument('--out', default=str(REPO / 'docs' / 'WORKAROUNDS.md'))
    args = ap.parse_args()
    import yaml

    from pt1300_dynamics.ros import parameters, process

    node_params = yaml.safe_load(Path(args.params_file).read_text())['dynamics_node'][
        'ros__parameters'
    ]
    args.max_points = int(node_params.get('max_points', parameters.by_name('max_points').default))
    depth = int(node_params.get('input_depth', parameters.by_name('input_depth').default))
    only = {n.strip() for n in args.only.split(',') if n.strip()}
    picked = [w for w in WORKAROUNDS if not only or w[0] in only]
    unknown = only - {w[0] for w in WORKAROUNDS}
    if unknown:
        raise SystemExit(f'--only: unknown {sorted(unknown)}')
    env = source_first(dict(os.environ, RELIABILITY_DEPTH=str(depth)))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(pick_domain_id())  # never the caller's: a live cell's
    os.environ.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
        RELIABILITY_DEPTH=str(depth),
    )
    env.pop('PT1300_WORKAROUNDS_OFF', None)
    peer_env = dict(env)  # the planner on the node's Fast DDS profile, whatever the node runs
    process.use_fastdds_profile(peer_env)
    import pt1300_dynamics as pt

    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q
    date = datetime.datetime.now().astimezone().isoformat(timespec='seconds')
    started = time.monotonic()
    client = reliability.Client()
    gc.collect()
    gc.freeze()
    try:
        results = measure(client, q, args, dict(node=env, peer=peer_env), picked)
    finally:
        client.close()
    rows = verdict_rows(results)
    text = report(rows, args, time.monotonic() - started, date)
    Path(args.out).write_text(text)
    print(text)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
