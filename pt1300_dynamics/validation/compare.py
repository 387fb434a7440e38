"""Shared pieces of the engine comparisons: seeded states, the error measure, perturbed models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from ..core.model import load_robot

__all__ = ['random_states', 'relative_error', 'perturbed_robot', 'PAPER_MOVE']

# The paper's section 3 example: a straight lift in mm [1800, 0, 800] -> [1800, 0, 1500],
# modified trapezoid, 300 kg payload. T = 1 s is the time axis of its Fig 7.
PAPER_MOVE = dict(start=[1.8, 0.0, 0.8], goal=[1.8, 0.0, 1.5], duration=1.0, payload_mass=300.0)


def random_states(robot, n, seed, qdd_max=20.0):
    """``n`` seeded states ``(q, qd, qdd)``, each (n, 4), inside the robot's limits.

    ``q`` is uniform in the joint limits with the elbow angle ``q3 - q2`` inside its own limits
    (rejection), ``qd`` uniform within the velocity limits, ``qdd`` uniform in +-``qdd_max``
    rad/s^2 (the paper's move peaks near 6 rad/s^2).
    """
    rng = np.random.default_rng(seed)
    lim = robot.limits
    q = np.empty((0, 4))
    while len(q) < n:
        cand = rng.uniform(lim.position_lower, lim.position_upper, (2 * n, 4))
        elbow = cand[:, 2] - cand[:, 1]
        q = np.vstack([q, cand[(elbow >= lim.elbow_lower) & (elbow <= lim.elbow_upper)]])
    qd = rng.uniform(-lim.velocity, lim.velocity, (n, 4))
    qdd = rng.uniform(-qdd_max, qdd_max, (n, 4))
    return q[:n], qd, qdd


def relative_error(tau, ref):
    """Per-state ``|tau - ref|_inf / |ref|_inf``, shape (...).

    Per-joint ratios are meaningless where a joint torque is near zero (tau4 is exactly 0 in
    most states, tau1 whenever the waist is at rest), so each state is normalised by its largest
    reference torque.
    """
    tau, ref = np.asarray(tau), np.asarray(ref)
    return np.max(np.abs(tau - ref), axis=-1) / np.max(np.abs(ref), axis=-1)


def perturbed_robot(directory, body, factor, model=None, source=None):
    """A copy of the robot YAML with one body's mass scaled by ``factor``, loaded.

    Used to show the comparisons have teeth: engines built from the perturbed file must disagree
    with the Kane torques of the original.
    """
    source = Path(load_robot().source if source is None else source)
    raw = yaml.safe_load(source.read_text(encoding='utf-8'))
    entry = raw['bodies'][body]
    entry['mass'] = f'({entry["mass"]}) * {float(factor)!r}'
    path = Path(directory) / f'perturbed_{body}.yaml'
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding='utf-8')
    return load_robot(path, model=model)
