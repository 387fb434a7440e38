"""The monitoring proof, full: external torque, collisions and payload on the simulated cell.

The cell is the lockstep one (pt1300_dynamics/sim/lockstep.py): the MuJoCo truth robot (the
packaged YAML perturbed by 10-40 %, stiction included) behind the JTC port (``[effort]``, PID of
the 5 Hz rule plus the node's feedforward), the node's server and its monitor in one loop on sim
time. Measured efforts carry Gaussian noise of ``--noise`` (default 2 %) of each joint's peak
torque over the standard cycle. Every run has its own noise seed; no seed is used twice.

1. Identification as a cell integrator does it: a designed excitation (faded in and out) played
   through the node with the nominal feedforward, recorded into a rosbag2, ``identify`` from
   the bag. The node runs on that identified YAML from then on.
2. Calibration: three collision-free cycles (300, 150, 0 kg) recorded with the node's
   monitor/payload, ``pt1300 monitor-calibrate --margin 1.5``.
3. False alarms: 30 standard cycles with picks (0-300 kg, announced) and places; the payload
   estimate 0.5 s into each loaded leg against the mass the plant carries.
4. Pushes at tool0 for 50 ms, random directions (uniform on the sphere), random payloads:
   200 N to 2 kN, in motion (during the legs) and at rest (held at the pick and place poses);
   detection within 50 ms and its latency, the joints named, what the drop check took.
5. Unannounced drops, at rest and in motion; constant pushes of 500-1500 N for 1 s (in the
   swing and at rest) against ``J^T F``, both averaged from 0.25 s into the push to its end; at
   rest also the largest joint error against the static friction the monitor allows.
6. The figure of docs/MONITORING.md: residuals and bands over a cycle with a 500 N push.

Prints markdown tables; ``--out DIR`` (default out/monitoring) gets the bags, the YAMLs, the
report and the figure (``--figure`` writes it to docs/ as well). ``--quick``: fewer trials.
Run: ``make bench-monitor`` (~5 min on a 2-core machine), or
``.venv/bin/python bench/monitoring.py``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.cli import main as pt1300
from pt1300_dynamics.control.monitor import MonitorSettings, default_bands
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.ident import bag
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf
from pt1300_dynamics.sim.lockstep import Leg, LockstepCell, run_cycle, standard_cycle
from pt1300_dynamics.sim.truth import truth_robot

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = pt.load_robot()
PAYLOAD_TOPIC = '/monitor/payload'
MAGNITUDES = (200.0, 500.0, 1000.0, 2000.0)
WINDOW = 0.05  # s: a push counts as detected within this
SPACING = 0.3  # s between pushes in one run: the residual decays in ~50 ms
PUSH = 0.05  # s, each push
CONSTANT = 1.0  # s, each constant push
SETTLED = 0.25  # s into a constant push (25 observer time constants): its estimate from then on


class Seeds:
    """Noise seeds handed out once each: no two runs share one."""

    def __init__(self, base):
        self.next = base
        self.used = []

    def __call__(self):
        self.next += 1
        self.used.append(self.next)
        return self.next


def direction(rng):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def cell_of(truth, model, q0, noise, seed, settings=None, mass=0.0):
    cell = LockstepCell(
        truth,
        model,
        payload_mass=mass,
        initial_positions=q0,
        monitor=settings or MonitorSettings(*default_bands(model)),
        torque_noise=noise,
        noise_seed=seed,
    )
    cell.run(0.2)
    cell.monitor.reset()
    return cell


def schedule_of(cell, start=0.0):
    rows = [(t, e.assumed_mass) for t, e in zip(cell.log['t'], cell.log['estimate']) if e]
    rows = [r for r in rows if r[0] >= start] or rows[-1:]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def write_recording(cell, path, start):
    a = cell.arrays()
    k = int(np.searchsorted(a['t'], start - 1e-12))
    t_pay, m_pay = schedule_of(cell, start)
    bag.write_joint_states(
        path,
        '/joint_states',
        a['t'][k:],
        NOMINAL.joint_names,
        a['q'][k:],
        a['qd'][k:],
        a['effort'][k:],
        payload=(PAYLOAD_TOPIC, t_pay, m_pay),
    )


# ------------------------------------------------------------------------------ 1. identify
def identify_on_cell(truth, noise, seeds, out, quick):
    t0 = time.perf_counter()
    exc = ex.design_excitation(NOMINAL, period=10.0, harmonics=5, dt=0.005, maxiter=15)
    played = ex.faded_excitation(NOMINAL, exc, periods=1 if quick else 2)  # fades of a period
    leg = Leg(played.t, played.q, played.qd, played.qdd)
    cell = cell_of(truth, NOMINAL, played.start, noise, seeds())
    start = cell.time
    end = cell.send(leg)
    cell.run_until(end + 0.2)
    a = cell.arrays()
    k = int(np.searchsorted(a['t'], start - 1e-12))
    path = out / 'excitation_bag'
    bag.write_joint_states(
        path, '/joint_states', a['t'][k:], NOMINAL.joint_names, a['q'][k:], a['qd'][k:],
        a['effort'][k:],
    )  # fmt: skip
    meas = bag.read_measurement_bag(path, NOMINAL.joint_names)
    res = idf.identify(NOMINAL, meas)
    yaml_path = out / 'identified.yaml'
    robot = idf.write_identified_yaml(yaml_path, res.config)
    return (
        robot,
        yaml_path,
        {
            'samples': len(meas.t),
            'seconds': float(meas.t[-1] - meas.t[0]),
            'condition': float(res.condition),
            'relative_residual': res.relative_residual.tolist(),
            'wall_s': time.perf_counter() - t0,
        },
    )


def model_error(truth, model, loaded, empty):
    """Largest |tau_model - tau_truth| along the cycle, per joint (drive torques)."""
    err = []
    for leg, m in ((loaded, 300.0), (empty, 0.0)):
        a = drive_torques(model, leg.q, leg.qd, leg.qdd, m).total
        b = drive_torques(truth, leg.q, leg.qd, leg.qdd, m).total
        err.append(np.max(np.abs(a - b), axis=0))
    return np.max(err, axis=0)


# ------------------------------------------------------------------------------ 2. calibrate
def calibrate(truth, model, yaml_path, loaded, empty, q0, noise, seeds, out):
    cell = cell_of(truth, model, q0, noise, seeds())
    start = cell.time
    for mass in (300.0, 150.0, 0.0):
        run_cycle(cell, loaded, empty, mass)
    write_recording(cell, out / 'good_run_bag', start)
    params = out / 'params.yaml'
    status = pt1300(
        ['monitor-calibrate', '--config', str(yaml_path), '--bag', str(out / 'good_run_bag')]
        + ['--margin', '1.5', '--out', str(params), '--plot', str(out / 'calibration.png')]
    )
    assert status == 0
    values = yaml.safe_load(params.read_text())['dynamics_node']['ros__parameters']
    return values, params


def settings_of(values):
    return MonitorSettings(
        tuple(values['monitor_band_constant']), tuple(values['monitor_band_factor'])
    )


# ------------------------------------------------------------------------------ 3. cycles
def false_alarm_cycles(truth, model, settings, loaded, empty, q0, noise, seeds, n, rng):
    cell = cell_of(truth, model, q0, noise, seeds(), settings)
    masses = rng.uniform(0.0, 300.0, n)
    masses[:3] = (0.0, 300.0, 150.0)
    events = [run_cycle(cell, loaded, empty, float(m)) for m in masses]
    a = cell.arrays()
    t = a['t']
    onsets = np.flatnonzero(a['collision'][1:] & ~a['collision'][:-1]) + 1
    inconsistent = ~a['consistent'].astype(bool)
    mismatch_onsets = np.flatnonzero(inconsistent[1:] & ~inconsistent[:-1]) + 1
    payload = []
    for m, ev in zip(masses, events):
        start = ev['loaded'][0]
        k = int(np.searchsorted(t, start + 0.5))
        est = next(e for e in a['estimate'][k:] if e is not None)
        # first time the estimate is within 5 kg for good (to the end of the loaded leg)
        k0, k1 = np.searchsorted(t, start), np.searchsorted(t, ev['loaded'][1])
        ok = [
            (t[i], abs(e.mass - m) <= 5.0)
            for i, e in zip(range(k0, k1), a['estimate'][k0:k1])
            if e is not None
        ]
        bad = [ti for ti, good in ok if not good]
        within = (bad[-1] - start + 0.02) if bad else 0.0
        payload.append((float(m), float(est.mass), float(est.std_error), est.moving, within))
    ratio = np.max(np.abs(a['residual']) / np.asarray(a['threshold']), axis=0)
    return {
        'cycles': n,
        'seconds': float(t[-1] - t[0]),
        'collisions': len(onsets),
        'collision_times': t[onsets].round(3).tolist(),
        'payload_mismatches': len(mismatch_onsets),
        'mismatch_times': t[mismatch_onsets].round(3).tolist(),
        'max_residual_over_band': ratio.round(3).tolist(),
        'payload': payload,
    }, cell


# ------------------------------------------------------------------------------ 4. pushes
def evaluate(a, pushes):
    """Per push: detected (within WINDOW), latency, joints named, loss taken, J^T F / band."""
    t = a['t']
    out = []
    for start, force, magnitude, state in pushes:
        k0 = int(np.searchsorted(t, start, side='right'))
        k1 = int(np.searchsorted(t, start + WINDOW, side='right'))
        hit = np.flatnonzero(a['collision'][k0:k1])
        k_on = min(k0 + 5, len(t) - 1)
        ext = np.abs(a['external'][k_on])
        band = np.asarray(a['threshold'][k0])
        latency = None if not len(hit) else float(t[k0 + hit[0]] - start)
        named = set()
        if len(hit):
            k = k0 + int(hit[0])
            named = set().union(*a['joints'][k : k + 10])
        must = {j for j in range(4) if ext[j] > 1.5 * band[j]}
        may = {j for j in range(4) if ext[j] > 0.5 * band[j]}
        out.append(
            {
                'magnitude': magnitude,
                'state': state,
                'latency': latency,
                'named_ok': (must <= named <= may) if latency is not None else None,
                'loss': float(np.max(a['loss'][k0:k1])) if k1 > k0 else 0.0,
                'visible': float(np.max(ext / band)),
                'force': list(np.round(force, 1)),
                'mass': float(a['mass'][k0]),
            }
        )
    return out


def pushes_in_motion(truth, model, settings, loaded, empty, q0, noise, seeds, trials, rng):
    """``trials``: magnitude -> count; pushes spaced through the legs of successive cycles."""
    queue = [m for m, k in trials.items() for _ in range(k)]
    rng.shuffle(queue)
    cell = cell_of(truth, model, q0, noise, seeds(), settings)
    pushes = []

    def on_leg(cell, name, start, end):
        t = start + 0.05
        while queue and t + PUSH + 0.1 <= end:
            magnitude = queue.pop()
            force = magnitude * direction(rng)
            pushes.append((cell.push(force, PUSH, start=t), force, magnitude, 'motion'))
            t += SPACING

    while queue:
        run_cycle(cell, loaded, empty, float(rng.uniform(0.0, 300.0)), on_leg=on_leg)
    a = cell.arrays()
    return evaluate(a, pushes), false_outside(a, pushes)


def pushes_at_rest(truth, model, settings, q0, q_place, noise, seeds, trials, rng):
    """Held still at the pick pose (with a payload) and at the place pose (empty)."""
    queue = [m for m, k in trials.items() for _ in range(k)]
    rng.shuffle(queue)
    results, false = [], 0
    for q, share in ((q0, 0.5), (q_place, 1.0)):
        cell = cell_of(truth, model, q, noise, seeds(), settings)
        if q is q0:
            cell.pick(float(rng.uniform(50.0, 300.0)))
        cell.run(0.3)
        pushes = []
        count = int(round(share * len(queue))) if share < 1.0 else len(queue)
        for _ in range(count):
            magnitude = queue.pop()
            force = magnitude * direction(rng)
            pushes.append((cell.push(force, PUSH), force, magnitude, 'rest'))
            cell.run(SPACING)
        a = cell.arrays()
        results += evaluate(a, pushes)
        false += false_outside(a, pushes)
    return results, false


def false_outside(a, pushes):
    t = a['t']
    pushed = np.zeros(len(t), dtype=bool)
    for start, _, _, _ in pushes:
        pushed |= (t > start) & (t <= start + PUSH + 0.2)
    c = a['collision'] & ~pushed
    return int(np.count_nonzero(c[1:] & ~c[:-1]) + (1 if len(c) and c[0] else 0))


def table(results):
    rows = [
        '| force | state | trials | detected <= 50 ms | latency median / max [ms] | '
        'joints named right | taken for a payload loss |',
        '|---|---|---|---|---|---|---|',
    ]
    for state in ('motion', 'rest'):
        for m in MAGNITUDES:
            sel = [r for r in results if r['magnitude'] == m and r['state'] == state]
            if not sel:
                continue
            lat = [r['latency'] for r in sel if r['latency'] is not None]
            named = [r['named_ok'] for r in sel if r['named_ok'] is not None]
            lost = sum(1 for r in sel if r['latency'] is None and r['loss'] > 0.0)
            lat_s = f'{1e3 * np.median(lat):.0f} / {1e3 * np.max(lat):.0f}' if lat else '-'
            rate = 100 * len(lat) / len(sel)
            rows.append(
                f'| {m:.0f} N | {state} | {len(sel)} | {len(lat)} ({rate:.0f} %)'
                f' | {lat_s} | {sum(named)}/{len(named)} | {lost} |'
            )
    return '\n'.join(rows)


# ------------------------------------------------------------------------------ 5. drops, constant
def drops(truth, model, settings, loaded, q0, noise, seeds, n, rng):
    out = []
    for k in range(n):
        cell = cell_of(truth, model, q0, noise, seeds(), settings)
        mass = float(rng.uniform(100.0, 300.0))
        cell.pick(mass)
        in_motion = k % 2 == 1
        if in_motion:
            cell.run(0.3)
            end = cell.send(loaded)
            start = end - loaded.t[-1]
            cell.run_until(start + float(rng.uniform(0.3, 1.5)))
        else:
            cell.run(float(rng.uniform(0.3, 0.6)))
        drop = cell.time
        cell.set_truth_payload(0.0)
        cell.run(0.5)
        a = cell.arrays()
        t = a['t']
        after = t > drop
        flagged = t[after & ~a['consistent'].astype(bool)]
        out.append(
            {
                'mass': mass,
                'state': 'motion' if in_motion else 'rest',
                'collision': bool(a['collision'][after].any()),
                'flagged_after_ms': None if not len(flagged) else 1e3 * (flagged[0] - drop),
                'consistent_again_ms': next(
                    (1e3 * (x - drop) for x, c in zip(t, a['consistent']) if x > drop + 0.1 and c),
                    None,
                ),
            }
        )
    return out


def constant_pushes(truth, model, settings, loaded, q0, noise, seeds, n, rng):
    out = []
    for k in range(n):
        cell = cell_of(truth, model, q0, noise, seeds(), settings)
        cell.pick(float(rng.uniform(0.0, 300.0)))
        force = float(rng.uniform(500.0, 1500.0)) * direction(rng)
        in_motion = k % 2 == 0
        cell.run(0.3)
        if in_motion:
            end = cell.send(loaded)
            begin = end - loaded.t[-1] + 0.45  # the swing
            push = cell.push(force, CONSTANT, start=begin)
            cell.run_until(push + CONSTANT)
        else:
            push = cell.push(force, CONSTANT)
            cell.run(CONSTANT)
        a = cell.arrays()
        t = a['t']
        settled = (t > push + SETTLED) & (t <= push + CONSTANT)
        r, ext = a['residual'][settled], a['external'][settled]
        err = np.linalg.norm(np.mean(r - ext, axis=0)) / np.linalg.norm(np.mean(ext, axis=0))
        static = settings.breakaway * np.asarray(model.drive.coulomb)
        out.append(
            {
                'state': 'motion' if in_motion else 'rest',
                'force': float(np.linalg.norm(force)),
                'error_percent': 100.0 * float(err),
                'static_friction_share': float(np.max(np.abs(np.mean(r - ext, axis=0)) / static)),
                'jtf': np.mean(ext, axis=0).round(1).tolist(),
                'estimate': np.mean(r, axis=0).round(1).tolist(),
            }
        )
    return out


# ------------------------------------------------------------------------------ 6. figure
def figure(truth, model, settings, loaded, empty, q0, noise, seeds, path):
    from pt1300_dynamics.io.plots import pyplot, save_figure

    cell = cell_of(truth, model, q0, noise, seeds(), settings)
    pushes = []

    def on_leg(cell, name, start, end):
        if name == 'loaded':
            pushes.append(cell.push([350.0, 250.0, -250.0], PUSH, start=start + 1.0))

    start = cell.time
    run_cycle(cell, loaded, empty, 300.0, on_leg=on_leg)
    a = cell.arrays()
    k = int(np.searchsorted(a['t'], start))
    t = a['t'][k:]
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for j, ax in enumerate(axes):
        band = a['threshold'][k:, j]
        ax.fill_between(t, -band, band, color='0.85', lw=0, label='band (calibrated)')
        ax.plot(t, a['external'][k:, j], lw=0.9, color='k', label='J^T F (truth)')
        ax.plot(t, a['residual'][k:, j], lw=0.7, color='C3', label='residual (observer)')
        hit = a['collision'][k:]
        if hit.any():
            ax.plot(t[hit], a['residual'][k:, j][hit], '.', ms=3, color='C0', label='collision')
        ax.set_ylabel(f'{NOMINAL.joint_names[j]} [N m]')
        ax.axvline(pushes[0], color='C0', lw=0.5, ls=':')
    axes[0].legend(loc='upper right', fontsize=7, ncol=2)
    axes[-1].set_xlabel('sim time [s]')
    save_figure(
        fig,
        path,
        'standard cycle, 300 kg, identified model, 2 % torque noise: a 500 N push at tool0 '
        'for 50 ms during the swing',
    )


# ------------------------------------------------------------------------------ main
def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='fewer trials (~5 min)')
    ap.add_argument('--noise', type=float, default=0.02, help='of each joint peak (default 2 %)')
    ap.add_argument('--truth-seed', type=int, default=11)
    ap.add_argument('--out', default=str(ROOT / 'out' / 'monitoring'))
    ap.add_argument('--figure', action='store_true', help='also write docs/monitoring_push.png')
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.truth_seed + 1000)
    seeds = Seeds(10_000)
    quick = args.quick
    t_start = time.perf_counter()
    truth = truth_robot(NOMINAL, seed=args.truth_seed)
    print(f'truth robot: {truth.source} (masses, inertias, friction 10-40 % off the YAML)')

    # the noise rule: a fraction of each joint's peak over the standard cycle (truth, 300 kg)
    loaded_n, empty_n, _ = standard_cycle(truth, 300.0)
    peak = np.maximum(
        np.max(np.abs(drive_torques(truth, loaded_n.q, loaded_n.qd, loaded_n.qdd, 300.0).total), 0),
        np.max(np.abs(drive_torques(truth, empty_n.q, empty_n.qd, empty_n.qdd, 0.0).total), 0),
    )
    noise = args.noise * peak
    print(f'torque noise: {100 * args.noise:g} % of the peak {peak.round()} = {noise.round(1)} N m')

    model, yaml_path, ident = identify_on_cell(truth, noise, seeds, out, quick)
    loaded, empty, q0 = standard_cycle(model, 300.0)
    q_place = empty.q[0]
    err = model_error(truth, model, loaded, empty)
    nominal_err = model_error(truth, NOMINAL, loaded, empty)
    print(
        f'identified from {ident["samples"]} samples ({ident["seconds"]:.0f} s) recorded on '
        f'the cell: condition {ident["condition"]:.3g}; |tau_model - tau_truth| along the cycle '
        f'<= {err.round(1)} N m (nominal YAML: {nominal_err.round()})'
    )
    values, params = calibrate(truth, model, yaml_path, loaded, empty, q0, noise, seeds, out)
    settings = settings_of(values)
    print(
        f'calibrated bands: {values["monitor_band_constant"]} N m + '
        f'{values["monitor_band_factor"]} |tau| ({params})'
    )

    n_cycles = 6 if quick else 30
    fa, _ = false_alarm_cycles(
        truth, model, settings, loaded, empty, q0, noise, seeds, n_cycles, rng
    )
    print(
        f'\n## {fa["cycles"]} standard cycles ({fa["seconds"]:.0f} s), picks and places '
        f'announced\n\ncollisions: {fa["collisions"]} {fa["collision_times"]}; payload '
        f'mismatches: {fa["payload_mismatches"]} {fa["mismatch_times"]}; largest |r| / band '
        f'per joint {fa["max_residual_over_band"]}'
    )
    pay = fa['payload']
    worst = max(abs(p[1] - p[0]) for p in pay)
    slowest = max(p[4] for p in pay)
    print(
        f'payload 0.5 s into the loaded leg: worst |error| {worst:.2f} kg over {len(pay)} picks '
        f'(0-300 kg); within 5 kg for good from {1e3 * slowest:.0f} ms into the motion at the '
        'latest'
    )

    per = 10 if quick else 40
    trials = {m: per for m in MAGNITUDES}
    trials[500.0] = 25 if quick else 100
    motion, false_m = pushes_in_motion(
        truth, model, settings, loaded, empty, q0, noise, seeds, trials, rng
    )
    rest, false_r = pushes_at_rest(
        truth, model, settings, q0, q_place, noise, seeds, {m: per for m in MAGNITUDES}, rng
    )
    results = motion + rest
    print(f'\n## pushes at tool0, 50 ms, random directions\n\n{table(results)}')
    print(f'\ncollisions outside the pushes in these runs: {false_m + false_r}')
    two = [r for r in motion if r['magnitude'] == 2000.0]
    late = [r for r in two if r['latency'] is None or r['latency'] > 0.010]
    print(
        f'2 kN in motion: {len(two) - len(late)}/{len(two)} within 10 ms'
        + (f'; the others: {late}' if late else '')
    )

    dr = drops(truth, model, settings, loaded, q0, noise, seeds, 4 if quick else 10, rng)
    print(
        '\n## unannounced drops\n\n| state | mass [kg] | collision | mismatch after [ms] | '
        'stays flagged to 0.5 s |'
    )
    print('|---|---|---|---|---|')
    for d in dr:
        after = '-' if d['flagged_after_ms'] is None else f'{d["flagged_after_ms"]:.0f}'
        again = d['consistent_again_ms']
        stays = 'yes' if again is None else f'no: consistent again after {again:.0f} ms'
        print(f'| {d["state"]} | {d["mass"]:.0f} | {d["collision"]} | {after} | {stays} |')
    cp = constant_pushes(truth, model, settings, loaded, q0, noise, seeds, 4 if quick else 10, rng)
    print(
        '\n## constant pushes, settled estimate against J^T F\n\n'
        '| state | |F| [N] | error [%] | largest joint error / static friction |'
    )
    print('|---|---|---|---|')
    for c in cp:
        print(
            f'| {c["state"]} | {c["force"]:.0f} | {c["error_percent"]:.1f} | '
            f'{c["static_friction_share"]:.2f} |'
        )
    fig_path = out / 'monitoring_push.png'
    figure(truth, model, settings, loaded, empty, q0, noise, seeds, fig_path)
    if args.figure:
        figure(
            truth,
            model,
            settings,
            loaded,
            empty,
            q0,
            noise,
            seeds,
            ROOT / 'docs' / 'monitoring_push.png',
        )
    report = {
        'noise_fraction': args.noise,
        'noise': noise.tolist(),
        'identification': ident,
        'model_error': err.tolist(),
        'bands': values,
        'false_alarms': fa,
        'pushes': results,
        'drops': dr,
        'constant': cp,
        'seeds': seeds.used,
        'wall_s': time.perf_counter() - t_start,
    }
    (out / 'report.json').write_text(json.dumps(report, indent=1, default=float))
    print(f'\nwrote {out}/report.json and {fig_path} in {report["wall_s"] / 60:.1f} min')


if __name__ == '__main__':
    main()
