"""Rates of a setpoint stream that carries positions only (numpy)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ['StreamDifferentiator']


class StreamDifferentiator:
    """Velocity and acceleration of a setpoint stream that carries positions only.

    The parabola through the last three setpoints (by their time), differentiated at the newest:
    a smooth estimate, not zero. Two setpoints give a backward difference; a gap longer than
    ``max_gap`` s or a time going backwards restarts the estimate.
    """

    def __init__(self, max_gap: float = 0.1) -> None:
        self.max_gap = max_gap
        self._t = []
        self._q = []

    def reset(self) -> None:
        self._t.clear()
        self._q.clear()

    def state(self) -> tuple[list, list]:
        """The window (to :meth:`restore` after a tentative run of updates)."""
        return list(self._t), list(self._q)

    def restore(self, state: tuple[list, list]) -> None:
        """Put back a window taken by :meth:`state`."""
        self._t, self._q = list(state[0]), list(state[1])

    def update(self, t: float, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Add the setpoint ``q`` at time ``t`` (s); return ``(qd, qdd)`` at ``t``."""
        ts, qs = self._window(t, q)
        self._t, self._q = ts, qs
        return self._estimate(ts, qs)

    def estimate(self, t: float, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``(qd, qdd)`` that :meth:`update` would return, without adding the setpoint.

        (The node's engine updates row by row and :meth:`restore` s the window when the run of
        setpoints is refused, so a refused setpoint leaves no trace in the stream.)
        """
        return self._estimate(*self._window(t, q))

    def _window(self, t, q):
        if self._t and not (0.0 < t - self._t[-1] <= self.max_gap):
            ts, qs = [], []
        else:
            ts, qs = self._t[-2:], self._q[-2:]
        return ts + [t], qs + [np.asarray(q, dtype=float)]

    @staticmethod
    def _estimate(ts, qs):
        if len(ts) == 1:
            return np.zeros(4), np.zeros(4)
        if len(ts) == 2:
            return (qs[1] - qs[0]) / (ts[1] - ts[0]), np.zeros(4)
        (t0, t1, t2), (q0, q1, q2) = ts, qs
        h1, h2 = t1 - t0, t2 - t1
        s1, s2 = (q1 - q0) / h1, (q2 - q1) / h2
        qdd = 2.0 * (s2 - s1) / (h1 + h2)
        return s2 + 0.5 * h2 * qdd, qdd
