"""Truth robots: the robot YAML with its dynamic parameters changed, as a real cell differs from it.

A controller or an identification is only tested when the robot it meets is not the model it was
given. :func:`perturbed_config` turns a robot description into such a robot (seeded): every
body of the active set gets its mass, COM and principal moments scaled by ``1 +- u`` with ``u``
uniform in ``[low, high]`` (sign random), its principal axes turned by a few degrees, and the
drive's viscous and Coulomb friction and rotor inertia scaled alike. The geometry, the gear
ratios, the limits and the payload (which a cell announces) are kept.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.model import Robot, build_robot

__all__ = ['perturbed_config', 'truth_robot']

COM_SPREAD = 0.03  # m: a COM coordinate that is zero in the YAML becomes uniform in +-this
AXIS_TURN = 0.08  # rad: scale of the random rotation of the principal axes (~5 degrees)
TRIANGLE_MARGIN = 1.02  # principal moments keep a + b >= margin * c (a rigid body's, not flat)


def _robot_and_raw(config):
    if isinstance(config, Robot):
        return config, config.raw_config()
    if isinstance(config, Mapping):
        robot = build_robot(config, model=None, source='<mapping>')
        return robot, robot.raw_config()
    raise TypeError(f'expected a Robot or a parsed robot YAML mapping, got {type(config).__name__}')


def perturbed_config(config, seed, low=0.1, high=0.4):
    """The robot YAML with masses, COMs, inertias and drive friction perturbed by ``low..high``.

    Parameters
    ----------
    config : Robot or Mapping
        The nominal robot, or its parsed YAML (its own ``model`` body set is perturbed).
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same robot.
    low, high : float
        Relative change of every parameter, ``|factor - 1|`` uniform in ``[low, high]``.

    Returns
    -------
    dict
        A parsed robot YAML (dump it with ``yaml.safe_dump`` or build it with
        :func:`~pt1300_dynamics.core.model.build_robot`). Per body of the active set: ``mass``
        times a factor; ``com`` per coordinate times a factor, a zero coordinate uniform in
        ``+-COM_SPREAD``; ``inertia`` a full 3x3 matrix, the principal moments times factors
        (redrawn until they satisfy the triangle inequality with ``TRIANGLE_MARGIN``) in axes
        turned by a random rotation of scale ``AXIS_TURN``. ``drive``: ``viscous``, ``coulomb``,
        ``rotor_inertia`` per joint times factors. ``model`` is set to the perturbed body set.
        The payload is the YAML's (a :meth:`~pt1300_dynamics.core.model.Robot.with_payload`
        of ``config`` is not carried over).
    """
    if not 0.0 <= low <= high < 1.0:
        raise ValueError(f'expected 0 <= low <= high < 1, got low={low}, high={high}')
    robot, raw = _robot_and_raw(config)
    rng = np.random.default_rng(seed)

    def factor(n=None):
        return 1.0 + rng.choice([-1.0, 1.0], n) * rng.uniform(low, high, n)

    for body in robot.bodies:
        entry = raw['bodies'][body.name]
        entry['mass'] = float(body.mass * factor())
        entry['com'] = [
            float(c * factor()) if abs(c) > 1e-9 else float(rng.uniform(-COM_SPREAD, COM_SPREAD))
            for c in body.com
        ]
        while True:
            moments = np.diag(body.inertia) * factor(3)
            a, b, c = np.sort(moments)
            if a + b >= TRIANGLE_MARGIN * c:
                break
        skew = np.cross(np.eye(3), rng.normal(scale=AXIS_TURN, size=3))
        turn, _ = np.linalg.qr(np.eye(3) + skew)
        inertia = turn @ np.diag(moments) @ turn.T
        entry['inertia'] = [[float(x) for x in row] for row in 0.5 * (inertia + inertia.T)]
    if robot.drive is not None:
        for key in ('viscous', 'coulomb', 'rotor_inertia'):
            raw['drive'][key] = [float(x) for x in getattr(robot.drive, key) * factor(4)]
    raw['model'] = robot.model  # the perturbed body set is the file's default
    return raw


def truth_robot(config, seed, low=0.1, high=0.4):
    """:func:`perturbed_config` built into a :class:`~pt1300_dynamics.core.model.Robot`.

    Same body set as ``config``; ``source`` names the nominal source and the seed.
    """
    robot, _ = _robot_and_raw(config)
    raw = perturbed_config(robot, seed, low, high)
    return build_robot(raw, model=robot.model, source=f'{robot.source} perturbed, seed {seed}')
