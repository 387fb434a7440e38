"""control_toolbox's ``Pid`` as joint_trajectory_controller builds and calls it, one joint.

Follows ``control_toolbox/src/pid.cpp`` and ``include/control_toolbox/pid.hpp`` (read, not
copied) at the commit named in :mod:`pt1300_dynamics.control.jtc`. JTC builds one PID per joint
from ``gains.<joint>.*`` (``update_pids``) and calls ``compute_command(error, error_dot, period)``
with the position error, the velocity error and the update's period in seconds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ['ANTIWINDUP_STRATEGIES', 'AntiWindup', 'Pid']

ANTIWINDUP_STRATEGIES = ('back_calculation', 'conditional_integration', 'legacy', 'none')
_EPS = 2.220446049250313e-16  # std::numeric_limits<double>::epsilon(), control_toolbox::is_zero


def _is_zero(value, tolerance=_EPS):
    return abs(value) <= tolerance


class AntiWindup(NamedTuple):
    """``control_toolbox::AntiWindupStrategy`` as JTC fills it from its gains.

    ``legacy_antiwindup`` stays False in JTC (it never sets it), so ``legacy`` integrates freely
    and clamps the integral term only where it enters the command and after the step.
    """

    type: str = 'legacy'
    i_min: float = -math.inf
    i_max: float = math.inf
    tracking_time_constant: float = 0.0
    error_deadband: float = 0.0  # JTC's parameter default (the struct's own default is eps)
    legacy_antiwindup: bool = False


def check_gains(u_max, u_min, antiwindup):
    """The reason control_toolbox refuses these gains, or None.

    ``u_min >= u_max`` makes the ``Pid`` constructor throw (JTC's configure fails); the others
    make ``set_gains`` refuse the gains, leaving a PID whose first ``compute_command`` throws.
    """
    if not u_min < u_max:  # also NaN
        return f'u_clamp_min ({u_min}) must be less than u_clamp_max ({u_max})'
    if antiwindup.type not in ANTIWINDUP_STRATEGIES:
        return (
            f'antiwindup_strategy must be one of {ANTIWINDUP_STRATEGIES}, got {antiwindup.type!r}'
        )
    tc = antiwindup.tracking_time_constant
    if antiwindup.type == 'back_calculation' and (tc < 0.0 or not math.isfinite(tc)):
        return 'back_calculation needs a finite tracking_time_constant >= 0'
    if antiwindup.i_min > 0.0:
        return f'the integral clamp minimum must be <= 0, got {antiwindup.i_min}'
    if antiwindup.i_max < 0.0:
        return f'the integral clamp maximum must be >= 0, got {antiwindup.i_max}'
    return None


class Pid:
    """One joint's PID: ``compute_command(error, error_dot, dt)`` as control_toolbox computes it.

    ``p * e + i_term + d * e_dot``, the integral term per ``antiwindup.type``:

    * ``legacy`` (JTC's default): ``i_term += i * dt * e``, the command uses ``i_term`` clamped
      to ``[i_min, i_max]``, and ``i_term`` is clamped after the step;
    * ``none``: ``i_term += i * dt * e`` after the command, then clamped;
    * ``back_calculation``: ``i_term += dt * (i * e + (u - u_unsat) / tracking_time_constant)``
      after the command (default constant sqrt(d / i), or p / i when d = 0), then clamped;
    * ``conditional_integration``: integrates after the command unless the output saturates and
      the error pushes it further, then clamped.

    No integration while ``|e| <= error_deadband``. The output is clamped to ``[u_min, u_max]``
    when either is finite (the PID term only: JTC adds its feedforward outside). ``dt == 0``
    returns the previous command unchanged; ``dt < 0`` raises ValueError; a non-finite error
    gives NaN.

    Parameters
    ----------
    p, i, d : float
        Gains (N*m/rad, N*m/(rad*s), N*m*s/rad for an effort joint).
    u_max, u_min : float
        Output clamp.
    antiwindup : AntiWindup, optional
        Default ``legacy`` with no integral clamp.
    """

    def __init__(self, p, i, d, u_max=math.inf, u_min=-math.inf, antiwindup=None):
        antiwindup = AntiWindup() if antiwindup is None else antiwindup
        reason = check_gains(u_max, u_min, antiwindup)
        if reason:
            raise ValueError(f'PID: {reason}')
        self.p, self.i, self.d = float(p), float(i), float(d)
        self.u_max, self.u_min = float(u_max), float(u_min)
        tc = antiwindup.tracking_time_constant
        if antiwindup.type == 'back_calculation' and _is_zero(tc) and not _is_zero(self.i):
            tc = math.sqrt(self.d / self.i) if not _is_zero(self.d) else self.p / self.i
            antiwindup = antiwindup._replace(tracking_time_constant=tc)
        self.antiwindup = antiwindup
        self.reset()

    def reset(self):
        """Zero the integral term and the last command (JTC calls it on activation)."""
        self.i_term = 0.0
        self.command = 0.0

    def compute_command(self, error, error_dot, dt):
        """The PID output for ``error`` (desired - measured), ``error_dot`` and ``dt`` (s)."""
        if _is_zero(dt):
            return self.command
        if dt < 0.0:
            raise ValueError('Pid is called with negative dt')
        if not (math.isfinite(error) and math.isfinite(error_dot)):
            self.command = math.nan
            return self.command
        aw = self.antiwindup
        p_term = self.p * error
        d_term = self.d * error_dot
        integrate = not _is_zero(error, aw.error_deadband)
        if integrate and aw.type == 'legacy':
            if aw.legacy_antiwindup:
                self.i_term = min(max(self.i_term + self.i * dt * error, aw.i_min), aw.i_max)
            else:
                self.i_term += self.i * dt * error
        if aw.type == 'legacy' and not aw.legacy_antiwindup:
            unsat = p_term + min(max(self.i_term, aw.i_min), aw.i_max) + d_term
        else:
            unsat = p_term + self.i_term + d_term
        if math.isfinite(self.u_min) or math.isfinite(self.u_max):
            command = min(max(unsat, self.u_min), self.u_max)
        else:
            command = unsat
        if integrate:
            if aw.type == 'back_calculation' and not _is_zero(self.i):
                self.i_term += dt * (
                    self.i * error + 1.0 / aw.tracking_time_constant * (command - unsat)
                )
            elif aw.type == 'conditional_integration':
                if not (not _is_zero(unsat - command) and error * unsat > 0):
                    self.i_term += dt * self.i * error
            elif aw.type == 'none':
                self.i_term += dt * self.i * error
        self.i_term = min(max(self.i_term, aw.i_min), aw.i_max)
        self.command = command
        return command
