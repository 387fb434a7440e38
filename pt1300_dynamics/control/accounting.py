"""The node's accounting: messages in and out, refusals by kind, compute times, the report level.

ROS-free (the node turns a :class:`Report` into a ``diagnostic_msgs/DiagnosticStatus``), so the
rules are testable without rclpy. Levels follow diagnostic_updater's meaning:

- ``ERROR``: at least ``rejection_error`` of the period's input messages were refused, or the
  period's median compute time per accepted message exceeded ``compute_error_ms``;
- ``WARN``: any message was refused in the period, or that median exceeded ``compute_warn_ms``
  (default 1 ms: the budget of a 1 kHz setpoint stream);
- ``OK`` otherwise (also for a period without messages).

The median is per period, so one long trajectory (0.1 s for 50 000 points) does not flag a
period of setpoints; its time shows in ``compute_ms_max``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ['OK', 'WARN', 'ERROR', 'Accounting', 'Report', 'Thresholds']

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2


class Thresholds(NamedTuple):
    """When a period's report is WARN or ERROR (see the module docstring)."""

    rejection_error: float = 0.5
    compute_warn_ms: float = 1.0
    compute_error_ms: float = 10.0


class Report(NamedTuple):
    """One period: ``level`` (OK/WARN/ERROR), a one-line ``message``, key-value ``values``."""

    level: int
    message: str
    values: dict


class Accounting:
    """Counters of one node; the input callbacks and the worker's results feed it.

    Parameters
    ----------
    thresholds : Thresholds, optional
    log_period : float
        Seconds between two log lines of the same refusal kind (:meth:`refused`).
    clock : callable
        Monotonic seconds (injectable for tests).
    """

    def __init__(
        self,
        thresholds: Thresholds | None = None,
        log_period: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.thresholds = Thresholds() if thresholds is None else thresholds
        self.log_period = log_period
        self._clock = clock
        self.received = 0  # input messages
        self.published = 0  # output messages
        self.rejected = 0  # input messages refused
        self.rejected_by_kind = {}
        self.last_rejection = ''  # 'kind: reason'
        self._period_in = self._period_rejected = 0
        self._period_times = []
        self._all_times = []  # s per accepted message, the last 1000
        self._last_log = {}
        self._suppressed = {}

    def message_in(self, n: int = 1) -> None:
        self.received += n
        self._period_in += n

    def messages_out(self, n: int = 1) -> None:
        self.published += n

    def computed(self, seconds: float, n: int = 1) -> None:
        """``n`` accepted messages each took ``seconds`` from arrival to their answer."""
        self._period_times.extend([seconds] * n)
        self._all_times.extend([seconds] * n)
        if len(self._all_times) > 2000:
            del self._all_times[:1000]

    def refused(self, kind: str, reason: str) -> str | None:
        """Count a refusal; return the warning to log now, or None (rate-limited per kind)."""
        self.rejected += 1
        self._period_rejected += 1
        self.rejected_by_kind[kind] = self.rejected_by_kind.get(kind, 0) + 1
        self.last_rejection = f'{kind}: {reason}'
        now = self._clock()
        if now - self._last_log.get(kind, -math.inf) < self.log_period:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return None
        self._last_log[kind] = now
        extra = self._suppressed.pop(kind, 0)
        more = f' ({extra} more {kind} rejections not logged)' if extra else ''
        return f'rejected message ({kind}): {reason}; nothing published{more}'

    def report(self, **extra: object) -> Report:
        """The period's :class:`Report` (totals, plus ``extra`` values); starts a new period."""
        th = self.thresholds
        n_in, n_bad = self._period_in, self._period_rejected
        period = np.array(self._period_times)
        median_ms = 1e3 * float(np.median(period)) if period.size else 0.0
        rate = n_bad / n_in if n_in else 0.0
        problems = []
        level = OK
        if n_bad:
            level = ERROR if rate >= th.rejection_error else WARN
            problems.append(f'rejected {n_bad} of {n_in}: {self.last_rejection}')
        if median_ms > th.compute_warn_ms:
            level = max(level, ERROR if median_ms > th.compute_error_ms else WARN)
            problems.append(f'median compute {median_ms:.3g} ms per message')
        times = np.array(self._all_times[-1000:])
        values = {
            'messages_in': self.received,
            'messages_out': self.published,
            'rejected': self.rejected,
            'last_rejection': self.last_rejection,
            'period_messages_in': n_in,
            'period_rejected': n_bad,
            'compute_ms_median': f'{1e3 * np.median(times):.4f}' if times.size else '',
            'compute_ms_max': f'{1e3 * times.max():.4f}' if times.size else '',
        }
        values.update(extra)
        values.update({f'rejected_{k}': v for k, v in sorted(self.rejected_by_kind.items())})
        self._period_in = self._period_rejected = 0
        self._period_times = []
        return Report(level, '; '.join(problems) or 'ok', values)
