"""Resampling cost per output point against inverse_dynamics per point, in the same run.

The feedforward trajectory is resampled (quintic Hermite, :func:`resample_uniform`) and its Kane
torque computed at every sample: this prints both per point and their ratio (median of repeats;
the machines are shared, so the ratio is the figure to read).

Run: ``.venv/bin/python bench/resample_cost.py [--repeat N]``.
"""

import argparse
import statistics
import time

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.control.feedforward import RESAMPLE_PERIOD
from pt1300_dynamics.core.interpolation import fill_rates, resample_uniform


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=15)
    parser.add_argument('--seconds', type=float, default=60.0, help='trajectory length, s')
    args = parser.parse_args()
    robot = pt.load_robot().with_payload(mass=300)
    duration = 1.0
    at = np.append(np.arange(0.0, duration - 1e-9, 0.1), duration)
    q1 = pt.linear_move_at(robot, [1.8, 0.0, 0.8], [1.8, 0.0, 1.5], duration, at).q
    reps = int(args.seconds / duration)
    t = np.concatenate([at[:-1] + k * duration for k in range(reps)] + [[reps * duration]])
    q = np.concatenate([q1[:-1]] * reps + [q1[-1:]])  # a long positions-only trajectory
    qd, qdd = fill_rates(t, q)
    out = resample_uniform(t, q, qd, qdd, RESAMPLE_PERIOD)
    n = len(out.t)
    resample = median_time(lambda: resample_uniform(t, q, qd, qdd, RESAMPLE_PERIOD), args.repeat)
    dynamics = median_time(lambda: pt.inverse_dynamics(robot, out.q, out.qd, out.qdd), args.repeat)
    print(f'{len(t)} points in, {n} out at {RESAMPLE_PERIOD * 1e3:g} ms')
    print(f'resample_uniform : {resample / n * 1e6:8.3f} us per point')
    print(f'inverse_dynamics : {dynamics / n * 1e6:8.3f} us per point')
    print(f'ratio resample / inverse_dynamics: {resample / dynamics:.2f}')


if __name__ == '__main__':
    main()
