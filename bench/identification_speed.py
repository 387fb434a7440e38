"""Identification speed: the regressor against the inverse dynamics, and identify.

Prints, measured in the same run (medians of interleaved repeats; machines here are shared):
  * the regressor's batch cost per point over ``inverse_dynamics``'s on the same states, the goal
    being <= 3x. Two anchors: the packaged robot (its diagonal inertias and in-plane COMs leave
    only 37 monomials in the compiled inverse dynamics) and an identified-like robot (full inertia
    matrices and COM offsets, as every identified YAML has: more monomials). Also the floor no
    regressor can beat: writing Y's bytes once into fresh memory (``np.empty`` + ``fill``), in
    the same ratios, and the regressor writing into one reused ``out=`` buffer (no fresh pages
    to fault in), its ratios too. Pinocchio's ``computeJointTorqueRegressor`` looped over the
    spanning tree is printed for reference;
  * ``identify`` of 60 s at 200 Hz (12 000 samples, rates given), the goal being <= 10 s, and
    with the rates filtered from positions.

Run: ``make bench-ident`` (or ``.venv/bin/python bench/identification_speed.py``).
"""

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf
from pt1300_dynamics.ident import regressor as reg


def median_times(fns, repeat):
    """Interleaved repeats: ``fns`` each timed once per round, medians returned."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def identified_like(robot, directory):
    """The packaged YAML with full inertia matrices and 3-D COM offsets (seeded)."""
    rng = np.random.default_rng(0)
    raw = yaml.safe_load(Path(robot.source).read_text(encoding='utf-8'))
    for body in robot.bodies:
        entry = raw['bodies'][body.name]
        entry['com'] = [float(c + rng.uniform(-0.02, 0.02)) for c in body.com]
        turn, _ = np.linalg.qr(np.eye(3) + np.cross(np.eye(3), rng.normal(scale=0.05, size=3)))
        inertia = turn @ body.inertia @ turn.T
        entry['inertia'] = [[float(x) for x in row] for row in 0.5 * (inertia + inertia.T)]
    path = Path(directory) / 'identified_like.yaml'
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding='utf-8')
    return pt.load_robot(path)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--points', type=int, default=20000)
    p.add_argument('--repeat', type=int, default=7)
    args = p.parse_args()
    robot = pt.load_robot()
    print(f'{platform.processor() or platform.machine()}, numpy {np.__version__}')
    rng = np.random.default_rng(1)
    n = args.points
    q, qd, qdd = idf._random_states(robot, n, rng)
    with tempfile.TemporaryDirectory() as tmp:
        other = identified_like(robot, tmp)
        for r in (robot, other):  # compile outside the timing
            pt.inverse_dynamics(r, q[:2], qd[:2], qdd[:2])
            reg.regressor(r, q[:2], qd[:2], qdd[:2])
        p_count = len(reg.parameter_names(robot))
        out = reg.regressor(robot, q, qd, qdd)  # the reused buffer, its pages faulted in once
        t_id, t_other, t_reg, t_write, t_out = median_times(
            [
                lambda: pt.inverse_dynamics(robot, q, qd, qdd),
                lambda: pt.inverse_dynamics(other, q, qd, qdd),
                lambda: reg.regressor(robot, q, qd, qdd),
                lambda: np.empty((n, 4, p_count)).fill(0.0),
                lambda: reg.regressor(robot, q, qd, qdd, out=out),
            ],
            args.repeat,
        )
    print(f'\nbatch of {n} states, Y is (n, 4, {p_count}) ({4 * p_count * 8} bytes per point)')
    print(f'  inverse_dynamics, packaged robot     {1e6 * t_id / n:8.3f} us/point')
    print(f'  inverse_dynamics, identified-like    {1e6 * t_other / n:8.3f} us/point')
    print(f'  regressor                            {1e6 * t_reg / n:8.3f} us/point')
    print(
        f'  ratio regressor / inverse_dynamics:  {t_reg / t_id:.2f} (packaged), '
        f'{t_reg / t_other:.2f} (identified-like); goal <= 3'
    )
    print(
        f"  floor: writing Y's bytes once into fresh memory (np.empty + fill) "
        f'{1e6 * t_write / n:.3f} us/point = {t_write / t_id:.2f} (packaged), '
        f'{t_write / t_other:.2f} (identified-like)'
    )
    print(
        f'  regressor into a reused out= buffer  {1e6 * t_out / n:8.3f} us/point = '
        f'{t_out / t_id:.2f} (packaged), {t_out / t_other:.2f} (identified-like)'
    )
    try:
        import pinocchio as pin

        from pt1300_dynamics.core.linkage import joint_positions
        from pt1300_dynamics.validation import pinocchio_model

        tree = pinocchio_model.build_model(robot)
        data = tree.model.createData()
        m = 500
        qa, va, aa = joint_positions(tree.linkage, q[:m], qd[:m], qdd[:m])
        G = tree.linkage.G

        def pin_loop():
            for k in range(m):
                G.T @ pin.computeJointTorqueRegressor(tree.model, data, qa[k], va[k], aa[k])

        (t_pin,) = median_times([pin_loop], args.repeat)
        print(
            f'  Pinocchio computeJointTorqueRegressor + G^T, Python loop: '
            f'{1e6 * t_pin / m:.2f} us/point (regressor {t_pin / m / (t_reg / n):.1f}x faster)'
        )
    except ImportError:
        print('  (Pinocchio not installed: no reference regressor)')

    # identify 60 s at 200 Hz
    exc = ex.design_excitation(robot, period=10.0, harmonics=5, dt=0.005, maxiter=15)
    t = np.arange(6 * len(exc.t)) * 0.005
    q, qd, qdd = ex.fourier_series(exc.coefficients, exc.period, t)
    tau = drive_torques(robot, q, qd, qdd, payload_mass=0.0).total
    tau = tau + 0.015 * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)
    t0 = time.perf_counter()
    idf.identify(robot, idf.Measurement(t, q, qd, qdd, tau, ''))
    t_ident = time.perf_counter() - t0
    t0 = time.perf_counter()
    idf.identify(robot, idf.filtered_rates(t, q, tau))
    t_filtered = time.perf_counter() - t0
    print(
        f'\nidentify, {len(t)} samples ({t[-1] + 0.005:g} s at 200 Hz): {t_ident:.2f} s '
        f'(rates given), {t_filtered:.2f} s (rates filtered from positions); goal <= 10 s'
    )


if __name__ == '__main__':
    main()
