"""What the paper's Fig 7 timing does and does not pin down.

``python -m pt1300_dynamics.validation.paper_timing`` prints the numbers docs/MODEL.md and the
README quote: the peak times of tau2 and tau3 on the paper's move for the straight Cartesian
line (the paper's assumed path) and for the modified trapezoid applied to the joints, and the
ratio of the two peak times against the move duration T.
"""

from __future__ import annotations

import argparse
from typing import NamedTuple

import numpy as np

from ..core.dynamics import inverse_dynamics
from ..core.model import load_robot
from ..core.motion import linear_move_at, plan_joint_move
from ..design.analysis import summarize_move
from .compare import PAPER_MOVE

__all__ = ['PeakTimes', 'peak_times', 'main']


class PeakTimes(NamedTuple):
    """Peak |tau2| and |tau3| (N*m), when they occur (s) and ``ratio = t3 / t2``."""

    duration: float
    peak_torque: np.ndarray  # (2,) tau2, tau3
    peak_time: np.ndarray  # (2,)
    ratio: float


def peak_times(robot, duration=PAPER_MOVE['duration'], path='line', samples=1000):
    """Peaks of tau2 and tau3 on the paper's move, ``path`` ``'line'`` or ``'joint'``.

    Limits are not checked (short T may exceed them: the point is the timing of the law).
    """
    start, goal, T = PAPER_MOVE['start'], PAPER_MOVE['goal'], float(duration)
    if path == 'line':
        traj = linear_move_at(
            robot, start, goal, T, np.linspace(0.0, T, samples + 1), check_limits=False
        )
    elif path == 'joint':
        traj = plan_joint_move(robot, start, goal, T, dt=T / samples)
    else:
        raise ValueError(f"path must be 'line' or 'joint', got {path!r}")
    tau = inverse_dynamics(
        robot, traj.q, traj.qd, traj.qdd, payload_mass=PAPER_MOVE['payload_mass']
    ).total
    s = summarize_move(traj.t, traj.qd, tau)
    return PeakTimes(
        T, s.peak_torque[1:3], s.peak_time[1:3], float(s.peak_time[2] / s.peak_time[1])
    )


def main(argv=None):
    """Print the peak-time table for both body sets."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--durations', type=float, nargs='+', default=[0.6, 0.8, 1.0, 1.2, 1.5])
    args = p.parse_args(argv)
    base = load_robot()
    for model in ('full', 'paper'):
        robot = base.with_model(model)
        for path in ('line', 'joint'):
            r = peak_times(robot, path=path)
            print(
                f'{model:<6}{path:<6}T = 1 s: tau2 {r.peak_torque[0]:.0f} N m at '
                f'{r.peak_time[0]:.3f} s, tau3 {r.peak_torque[1]:.0f} N m at '
                f'{r.peak_time[1]:.3f} s, ratio {r.ratio:.2f}'
            )
        ratios = ', '.join(f'T = {T:g} s: {peak_times(robot, T).ratio:.2f}' for T in args.durations)
        print(f'{model:<6}line  peak-time ratio t3/t2 against T: {ratios}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
