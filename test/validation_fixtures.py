"""Shared set-up of the engine-comparison tests."""

import pt1300_dynamics as pt

# (body set, payload_mass): the configured 300 kg payload and none
CASES = [('full', None), ('full', 0.0), ('paper', None), ('paper', 0.0)]
CASE_IDS = [f'{m}-{"payload" if p is None else "empty"}' for m, p in CASES]
TOL = 1e-9  # the goal, relative (per-state infinity norm)


def load_robots():
    """The packaged robot with each body set, keyed by set name."""
    base = pt.load_robot()
    return {'full': base.with_model('full'), 'paper': base.with_model('paper')}
