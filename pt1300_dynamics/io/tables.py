"""CSV tables of joint columns: ``t`` and ``<prefix>_<joint>`` (SI units, rows = samples)."""

from __future__ import annotations

import csv

import numpy as np

__all__ = ['read_joint_csv']


def read_joint_csv(path, joint_names, required=('q',)):
    """Read a CSV whose header is ``t`` and ``<prefix>_<joint>`` columns (as written above).

    Returns ``(t, columns)``: ``t`` (n,) in s and ``columns(prefix)`` the (n, 4) array of
    ``<prefix>_<joint>`` in ``joint_names`` order, or None when any of them is missing.

    Raises
    ------
    ValueError
        Naming the file: fewer than 2 samples, a non-numeric value, no ``t`` column, a column of
        a ``required`` prefix missing (named), a value that is not finite, or times that do not
        increase.
    """
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 3:
        raise ValueError(f'{path}: need a header and at least 2 samples, got {len(rows)} rows')
    header = [h.strip() for h in rows[0]]
    try:
        data = np.array(rows[1:], dtype=float)
    except ValueError:
        raise ValueError(f'{path}: non-numeric value in the samples') from None

    def columns(prefix):
        names = [f'{prefix}_{n}' for n in joint_names]
        if not all(n in header for n in names):
            return None
        return data[:, [header.index(n) for n in names]]

    if 't' not in header:
        raise ValueError(f'{path}: expected a column t (s), got {", ".join(header)}')
    missing = [f'{p}_{n}' for p in required for n in joint_names if f'{p}_{n}' not in header]
    if missing:
        raise ValueError(
            f'{path}: expected columns t, '
            + ', '.join(f'{p}_<joint>...' for p in required)
            + f' for joints {", ".join(joint_names)}; missing {", ".join(missing)}'
        )
    t = data[:, header.index('t')]
    if not np.all(np.isfinite(data)) or not np.all(np.diff(t) > 0.0):
        raise ValueError(f'{path}: times must increase and values be finite')
    return t, columns
