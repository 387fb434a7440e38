"""Core speed: our Kane inverse dynamics against Pinocchio's rnea, timed in the same run.

Prints per-point times and the ratios of its goals:
  * batch (1000 states, full body set, with the eq (7) components) >= 3x faster per point than
    Pinocchio's ``rnea`` looped from Python over the same states on a comparable 4-DOF serial arm;
  * one state <= 25 us (absolute, so also printed as a ratio to one Pinocchio call); and one
    state given and returned as Python floats (``inverse_dynamics_rows``, what the node's
    setpoints use), also as a ratio to one Pinocchio call.
Machines here are shared: each figure is the median of several repeats, and the anchor is
measured in the same process, interleaved, so that load affects both alike.

Run: ``make bench`` (or ``.venv/bin/python bench/core_speed.py [--repeat N]``).
"""

import argparse
import platform
import statistics
import time

import numpy as np

import pt1300_dynamics as pt


def comparable_serial_arm(robot):
    """A Pinocchio 4-DOF serial arm with the PT1300's axes, lengths and masses (no loops)."""
    import pinocchio as pin

    g = robot.geometry
    model = pin.Model()
    axes = [
        ('RZ', pin.JointModelRZ(), np.zeros(3)),
        ('RY', pin.JointModelRY(), [g.l0, 0, g.d0]),
        ('RY', pin.JointModelRY(), [g.l1, 0, 0]),
        ('RZ', pin.JointModelRZ(), [g.l2, 0, 0]),
    ]
    masses = [700.0, 120.0 + 40.0 + 25.0, 100.0, 80.0 + robot.payload_mass]
    parent = 0
    for i, ((_, joint, offset), m) in enumerate(zip(axes, masses)):
        placement = pin.SE3(np.eye(3), np.asarray(offset, dtype=float))
        parent = model.addJoint(parent, joint, placement, f'joint_{i + 1}')
        inertia = pin.Inertia(m, np.array([0.4, 0.0, 0.0]), np.diag([2.0, 15.0, 15.0]))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    return model, model.createData()


def median_time(fn, number, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=7)
    parser.add_argument('--states', type=int, default=1000)
    args = parser.parse_args()

    import pinocchio as pin

    robot = pt.load_robot()
    rng = np.random.default_rng(0)
    n = args.states
    q = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.6, 2.4, n),
            rng.uniform(-1.5, 0.7, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    qd = rng.normal(size=(n, 4))
    qdd = rng.normal(size=(n, 4))
    model, data = comparable_serial_arm(robot)

    def ours_batch():
        pt.inverse_dynamics(robot, q, qd, qdd)

    def ours_single():
        pt.inverse_dynamics(robot, q[0], qd[0], qdd[0])

    q0, qd0, qdd0 = q[:1].tolist(), qd[:1].tolist(), qdd[:1].tolist()

    def ours_rows():  # one state as Python floats, in and out (the node's setpoint path)
        pt.inverse_dynamics_rows(robot, q0, qd0, qdd0)

    def pin_loop():
        for i in range(n):
            pin.rnea(model, data, q[i], qd[i], qdd[i])

    def pin_single():
        pin.rnea(model, data, q[0], qd[0], qdd[0])

    for fn in (ours_batch, ours_single, ours_rows, pin_loop, pin_single):  # warm the caches
        fn()
    results = {name: [] for name in ('batch', 'single', 'rows', 'pin_loop', 'pin_single')}
    for _ in range(3):  # interleave ours and the anchor so that load hits both
        results['batch'].append(median_time(ours_batch, 20, args.repeat) / n)
        results['pin_loop'].append(median_time(pin_loop, 2, args.repeat) / n)
        results['single'].append(median_time(ours_single, 2000, args.repeat))
        results['rows'].append(median_time(ours_rows, 2000, args.repeat))
        results['pin_single'].append(median_time(pin_single, 2000, args.repeat))
    t = {k: statistics.median(v) for k, v in results.items()}

    print(
        f'pt1300_dynamics core speed  ({time.strftime("%Y-%m-%d %H:%M")}, '
        f'{platform.machine()}, python {platform.python_version()}, numpy {np.__version__}, '
        f'pinocchio {pin.__version__})'
    )
    print(
        f'  our batch inverse dynamics, {n} states, full set + components: '
        f'{t["batch"] * 1e6:8.3f} us/point'
    )
    print(
        f'  Pinocchio rnea looped from Python, same states (anchor):       '
        f'{t["pin_loop"] * 1e6:8.3f} us/point'
    )
    print(
        f'  our single state:                                              '
        f'{t["single"] * 1e6:8.3f} us'
    )
    print(
        f'  our single state as rows of floats (inverse_dynamics_rows):    '
        f'{t["rows"] * 1e6:8.3f} us'
    )
    print(
        f'  Pinocchio rnea, single call:                                   '
        f'{t["pin_single"] * 1e6:8.3f} us'
    )
    ratio = t['pin_loop'] / t['batch']
    print(
        f'  ratio batch speed-up over the Pinocchio loop: {ratio:6.2f}x   (goal >= 3x: '
        f'{"met" if ratio >= 3.0 else "NOT met"})'
    )
    print(
        f'  single state / one rnea call: {t["single"] / t["pin_single"]:6.2f}   '
        f'single state {t["single"] * 1e6:.1f} us (goal <= 25 us: '
        f'{"met" if t["single"] <= 25e-6 else "NOT met"})'
    )
    print(f'  single state as rows / one rnea call: {t["rows"] / t["pin_single"]:6.2f}')


if __name__ == '__main__':
    main()
