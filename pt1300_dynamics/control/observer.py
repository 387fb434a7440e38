"""Monitoring from the measured joint state: external torque, collision, payload mass.

Advisory monitoring, not a safety function: stopping on contact as a protective measure
(ISO 10218, ISO 13849) stays with the robot controller and the cell's safety system.

Three pieces, numpy only, fed one measurement at a time (a ``/joint_states`` message):

- :class:`MomentumObserver`, the generalized-momentum observer (De Luca et al.) on the closed
  chain. With ``p = M_tot(q) qd``, ``M_tot = M + diag(N^2 J_m)`` (the drive's reflected rotor
  inertia), the residual

      r = K [ p(t) - p(0) - integral_0^t (tau_m - tau_f + C^T(q, qd) qd - g(q) + r) ds ]

  obeys ``dr/dt = K (tau_ext - r)``: a first-order lag (time constant 1/K) of the external
  joint torque ``tau_ext`` in ``M_tot qdd + C qd + g + tau_f = tau_m + tau_ext``, with no
  acceleration and no inverse of M. ``C^T qd = dT/dq`` (Christoffel C,
  :func:`~pt1300_dynamics.core.dynamics.kinetic_energy_gradient`), ``M qd`` and ``g`` come
  from the core's one-state evaluator
  (:func:`~pt1300_dynamics.core.dynamics.momentum_evaluator`).
- :class:`CollisionDetector`: per joint a band ``constant + factor |commanded torque|``;
  collision when a residual leaves its band.
- :class:`PayloadEstimator`: the payload mass by least squares on the same momentum balance,
  integrated over short segments of a sliding window (torques are affine in the payload mass),
  so it needs no acceleration either; at rest a bound from the static friction.

Usage, per measurement (``t`` its stamp in s, joint-side torques)::

    observer = MomentumObserver(robot)
    payload = PayloadEstimator(robot)
    detector = CollisionDetector(constant=robot.drive.coulomb, factor=0.1)
    r = observer.update(t, q, qd, tau_measured)
    payload.add(observer.increment)
    state = detector.check(r, tau_commanded)
    estimate = payload.estimate()  # at the publishing rate

After an announced pick or place call ``observer.set_payload_mass(m)`` and
``payload.set_assumed_mass(m)``.

Discrete time. Between two measurements the balance gives the mean external torque over the
interval, ``u = (Delta p - integral(tau_m - tau_f + C^T qd - g) dt) / dt`` (momentum
difference exact, the integral by the trapezoid rule, or with the measured torque held over
the interval: ``held_torque``), and the residual is the first-order lag solved exactly for
a constant input over the interval, ``r <- e^(-K dt) r + (1 - e^(-K dt)) u``. That is the
continuous observer as dt -> 0, and it stays stable for any dt, so irregular stamps are
handled by the stamps themselves.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..core.dynamics import momentum_evaluator
from ..core.model import Robot

__all__ = [
    'CollisionDetector',
    'CollisionState',
    'MomentumIncrement',
    'MomentumObserver',
    'PayloadEstimate',
    'PayloadEstimator',
]


_TANH = math.tanh


def _joint_values(value, name, positive=False):
    """4 finite floats from a scalar or a sequence of 4; ValueError naming ``name``."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (4,)) if np.ndim(value) == 0 else value
    arr = np.asarray(arr, dtype=float)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f'`{name}` must be a finite scalar or 4 finite values, got {value!r}')
    if positive and np.any(arr <= 0.0):
        raise ValueError(f'`{name}` must be > 0, got {value!r}')
    if np.any(arr < 0.0):
        raise ValueError(f'`{name}` must be >= 0, got {value!r}')
    return [float(x) for x in arr]


def _four(values, name):
    """Four numbers as a new list, from a list, tuple or array of joint values."""
    if isinstance(values, np.ndarray):
        out = values.tolist()
    elif isinstance(values, (list, tuple)):
        out = list(values)
    else:
        out = [float(x) for x in values]
    if len(out) != 4:
        raise ValueError(f'Expected 4 values of `{name}`, got {len(out)}')
    return out


class MomentumIncrement(NamedTuple):
    """The momentum balance over one measurement interval ``[t - dt, t]``, per joint.

    ``impulse + m * impulse_per_kg`` is the external joint impulse ``integral tau_ext dt``
    (N*m*s) the model infers with a payload of ``m`` kg: ``impulse`` without payload,
    ``impulse_per_kg`` what each kg adds, the integrated torque one kg of payload needs
    (``Delta p_1 - integral (dT/dq - g)_1 dt`` of the per-kg parts). ``friction_impulse`` is
    the modelled friction's integral (0 with friction off); ``qd_start``, ``qd`` the joint
    speeds at the interval's ends (rad/s). Each field but ``t``, ``dt`` is a list of 4 floats.
    """

    t: float
    dt: float
    impulse: list
    impulse_per_kg: list
    friction_impulse: list
    qd_start: list
    qd: list


class MomentumObserver:
    """Generalized-momentum observer of the external joint torque (see the module docstring).

    Parameters
    ----------
    robot : Robot
    gain : float or sequence of 4 floats
        ``K`` (1/s) per joint, > 0: the residual follows the external torque with time
        constant ``1/K`` (default 100/s: 10 ms). Larger is faster and passes more noise.
    payload_mass : float, optional
        The payload the model carries (kg); default the robot's. Change it with
        :meth:`set_payload_mass` when a pick or place is announced.
    friction : bool, optional
        Subtract the drive's viscous + smooth Coulomb friction from the measured torque (for
        torques from motor currents). Default: when the robot has a ``drive:`` section.
    rotor_inertia : bool, optional
        Add the reflected rotor inertia ``N^2 J_m`` to the momentum (the motor-side torque,
        times N, still accelerates the rotor). Default: when the robot has a ``drive:``
        section. Turn both off for joint-side torque sensors.
    held_torque : {None, 'ending', 'starting'}
        How the measured torque is integrated between two measurements. None (default): a
        sample of a continuous signal, by the trapezoid rule. ``'ending'``: each measurement is
        the torque held over the period that ends at its stamp (what
        :class:`pt1300_dynamics.sim.plant.Plant` reports, and drives that report the last
        cycle's torque); ``'starting'``: held from its stamp to the next (a command applied
        and held). On a torque held per period the trapezoid rule misreads every step by half
        of it: a residual error of ``dt/2 |d tau/dt|`` along a smooth motion, and a kick of
        half a step at a jump.
    max_gap : float
        A measurement more than ``max_gap`` s after the previous one restarts the observer
        (residual 0): the trapezoid integral over a long gap would be unreliable.

    Notes
    -----
    What it cannot see: a wrench at the tool enters as ``J^T [F, M_z]``, so moments about
    horizontal axes (carried by the levelling linkage and the structure, not by a motor) leave
    no residual, nor does a force along a direction ``J^T`` maps to zero at a singularity
    (``det J = rho l1 l2 sin(q3 - q2)``). A payload change not announced is an external force
    to it (``m g`` at the tool, at rest): :class:`PayloadEstimator` tells the two apart only
    over its window.

    Cost: ~30 us per :meth:`update` on the project's 2-core VM, where ``inverse_dynamics_rows``
    of one state costs ~19 us (best of 7 runs, loaded): one straight-line evaluation in Python
    floats of ``M qd``, ``dT/dq``, ``g`` with no payload and per kg of payload, so that the
    payload mass can change and be estimated without another evaluation. A payload whose COM
    is off the tool axis couples the wrist in and roughly doubles the evaluation.
    """

    def __init__(
        self,
        robot: Robot,
        gain: float | Sequence[float] = 100.0,
        payload_mass: float | None = None,
        friction: bool | None = None,
        rotor_inertia: bool | None = None,
        held_torque: str | None = None,
        max_gap: float = 0.05,
    ) -> None:
        drive = robot.drive
        friction = drive is not None if friction is None else bool(friction)
        rotor_inertia = drive is not None if rotor_inertia is None else bool(rotor_inertia)
        if (friction or rotor_inertia) and drive is None:
            raise ValueError(
                f'{robot.source}: no `drive:` section, friction and rotor inertia are not modelled'
            )
        self.robot = robot
        self.gain = _joint_values(gain, 'gain', positive=True)
        self.friction = friction
        self.rotor_inertia = rotor_inertia
        if not max_gap > 0.0:
            raise ValueError(f'`max_gap` must be > 0 s, got {max_gap!r}')
        self.max_gap = float(max_gap)
        weights = {None: (0.5, 0.5), 'ending': (1.0, 0.0), 'starting': (0.0, 1.0)}
        if held_torque not in weights:
            raise ValueError(
                f"`held_torque` must be None, 'ending' or 'starting', got {held_torque!r}"
            )
        self.held_torque = held_torque
        self._torque_weights = weights[held_torque]  # of the stamp's and the previous torque
        zero = [0.0] * 4
        self._viscous = drive.viscous.tolist() if friction else zero
        self._coulomb = drive.coulomb.tolist() if friction else zero
        self._band = float(drive.friction_band) if friction else 1.0
        self._rotor = (
            (drive.gear_ratio**2 * drive.rotor_inertia).tolist() if rotor_inertia else zero
        )
        self._evaluate = momentum_evaluator(robot, 0.0, per_kg=True)
        self.payload_mass = robot.payload_mass
        if payload_mass is not None:
            self.set_payload_mass(payload_mass)
        self.reset()

    # ----------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every measurement: the next :meth:`update` is a first sample (residual 0)."""
        self._prev = None  # (t, p0, p1, b0, b1, friction, qd, tau) of the previous sample
        self._r = [0.0] * 4
        self._dt = None
        self._decay = None
        self.increment = None
        self.samples = 0

    def set_payload_mass(self, mass: float) -> None:
        """Carry ``mass`` kg from the last measurement on (an announced pick or place).

        The momentum and the integrand are kept per kg, so the next interval is evaluated with
        the new mass at both of its ends: the step of ``p = M qd`` a new mass makes is not read
        as an impulse. A real pick takes time; while it happens the residual shows the
        difference between the mass and the announcement.
        """
        mass = float(mass)
        if not math.isfinite(mass) or mass < 0.0:
            raise ValueError(f'payload_mass must be finite and >= 0 kg, got {mass!r}')
        self.payload_mass = mass

    def correct(self, amount: Sequence[float]) -> None:
        """Take ``amount`` (N*m, 4 values) out of the residual: a part of it with a known cause.

        The residual is the state of a linear first-order lag, the sum of what each interval
        put in: a contribution whose cause is known (a payload change the cell announces after
        the fact, whose effect the residual already shows) is taken out and the rest goes on
        as before.
        """
        amount = _four(amount, 'amount')
        self._r = [r - a for r, a in zip(self._r, amount)]

    @property
    def residual(self) -> np.ndarray:
        """The last residual, the estimated external joint torque (N*m), shape (4,)."""
        return np.array(self._r)

    def update(
        self, t: float, q: Sequence[float], qd: Sequence[float], tau_measured: Sequence[float]
    ) -> np.ndarray:
        """Take one measurement; return the residual (estimated external torque, N*m), (4,).

        :meth:`update_rows` without numpy: the same, the residual as a list of 4 floats.
        """
        return np.array(self.update_rows(t, q, qd, tau_measured))

    @property
    def decay(self) -> list | None:
        """``exp(-K dt)`` per joint of the last interval (None before one): the lag's factor."""
        return self._decay if self.increment is not None else None

    def update_rows(
        self, t: float, q: Sequence[float], qd: Sequence[float], tau_measured: Sequence[float]
    ) -> list:
        """Take one measurement; return the residual (estimated external torque, N*m), 4 floats.

        Parameters
        ----------
        t : float
            The measurement's stamp (s). A repeated stamp is ignored (the residual is
            returned unchanged); an earlier one, or one more than ``max_gap`` after the
            previous, restarts the observer at this sample (residual 0).
        q, qd, tau_measured : sequences of 4 floats
            Joint positions (rad), speeds (rad/s) and the joint-side torques the drives
            deliver (N*m: motor torque times the gear ratio).

        Returns
        -------
        list
            ``r`` (N*m), 4 floats (a new list); zero on a first sample. :attr:`increment`
            holds the interval's :class:`MomentumIncrement` (None on a first sample).

        Raises
        ------
        ValueError
            On a non-finite or mis-sized input; the observer's state is unchanged.
        """
        t = float(t)
        q = _four(q, 'q')
        qd = _four(qd, 'qd')
        tau = _four(tau_measured, 'tau_measured')
        prev = self._prev
        if prev is not None and t == prev[0]:
            self.increment = None
            return list(self._r)
        v = self._evaluate(q, qd)  # [M qd, dT/dq, g] without payload, then per kg
        rotor, visc, coul, band, tanh = self._rotor, self._viscous, self._coulomb, self._band, _TANH
        restart = prev is None or not 0.0 < t - prev[0] <= self.max_gap
        if not restart:
            t_, p0_, p1_, b0_, b1_, fr_, qd_, tau_ = prev
            w_now, w_prev = self._torque_weights
            dt = t - t_
            half = 0.5 * dt
            if dt != self._dt:  # stamps at a steady rate reuse the decay
                self._dt = dt
                self._decay = [math.exp(-k * dt) for k in self.gain]
            m, r, decay = self.payload_mass, self._r, self._decay
            i0, i1, fi, out = [], [], [], []
        p0, p1, b0, b1, fr = [], [], [], [], []
        check = t
        for j in range(4):
            w = qd[j]
            f = visc[j] * w + coul[j] * tanh(w / band)
            a0 = v[j] + rotor[j] * w
            a1 = v[12 + j]
            c0 = v[4 + j] - v[8 + j] - f  # the integrand but the measured torque
            c1 = v[16 + j] - v[20 + j]
            check += a0 + c0 + tau[j]  # NaN or inf anywhere in q, qd, tau ends up here
            p0.append(a0)
            p1.append(a1)
            b0.append(c0)
            b1.append(c1)
            fr.append(f)
            if not restart:
                torque = dt * (w_now * tau[j] + w_prev * tau_[j])
                e0 = a0 - p0_[j] - half * (c0 + b0_[j]) - torque
                e1 = a1 - p1_[j] - half * (c1 + b1_[j])
                i0.append(e0)
                i1.append(e1)
                fi.append(half * (f + fr_[j]))
                d = decay[j]
                out.append(d * r[j] + (1.0 - d) * (e0 + m * e1) / dt)
        if not math.isfinite(check):
            raise ValueError('non-finite measurement (t, q, qd or tau_measured)')
        self._prev = (t, p0, p1, b0, b1, fr, qd, tau)
        self.samples += 1
        if restart:
            self._r = [0.0] * 4
            self.increment = None
            return [0.0] * 4
        self._r = out
        self.increment = MomentumIncrement(t, dt, i0, i1, fi, qd_, qd)
        return list(out)


# --------------------------------------------------------------------------------------------
class CollisionState(NamedTuple):
    """One collision check: ``collision`` if any joint is over its band.

    ``joints`` are the indices (0..3) of the joints flagged, ``residual`` and ``threshold``
    (N*m, tuples of 4 floats) what was compared.
    """

    collision: bool
    joints: tuple
    residual: tuple
    threshold: tuple


class CollisionDetector:
    """Collision when an observer residual leaves its band, per joint.

    The band of joint j is ``constant_j + factor_j |tau_cmd_j|``: the constant covers what the
    model cannot know at any speed (friction's uncertainty, torque noise), the part
    proportional to the commanded torque the model's relative error (a 10 % mass error makes a
    residual of ~10 % of the rigid-body torque; see the tests). Both can be changed at run time
    (:meth:`set_bands`).

    Parameters
    ----------
    constant : float or sequence of 4 floats
        N*m, >= 0 (e.g. the drive's Coulomb friction, or bands learned from a good run).
    factor : float or sequence of 4 floats
        Dimensionless, >= 0.
    release : float
        A joint once flagged stays flagged until its residual is back below ``release`` times
        its band (0 < release <= 1; 1 disables the hysteresis). A constant push or a decaying
        residual that sits at the band would otherwise toggle the flag with the torque noise at
        every sample; the hysteresis costs no detection latency (the onset is immediate: the
        observer is already a low-pass filter, a debounce would only add delay).
    """

    def __init__(
        self,
        constant: float | Sequence[float],
        factor: float | Sequence[float] = 0.1,
        release: float = 0.8,
    ) -> None:
        self.set_bands(constant, factor)
        if not 0.0 < release <= 1.0:
            raise ValueError(f'`release` must be in (0, 1], got {release!r}')
        self.release = float(release)
        self.reset()

    def set_bands(
        self,
        constant: float | Sequence[float] | None = None,
        factor: float | Sequence[float] | None = None,
    ) -> None:
        """Change the bands' constant (N*m) and/or factor (each a scalar or 4 values, >= 0)."""
        if constant is not None:
            self.constant = _joint_values(constant, 'constant')
        if factor is not None:
            self.factor = _joint_values(factor, 'factor')

    def reset(self) -> None:
        """Clear the flags."""
        self._flagged = [False] * 4

    def check(
        self, residual: Sequence[float], commanded_torque: Sequence[float] | None = None
    ) -> CollisionState:
        """Compare ``residual`` (N*m, 4) with the bands at ``commanded_torque`` (N*m, 4).

        ``commanded_torque`` is the torque the controller asks for (e.g. the feedforward the
        node computed); None leaves the proportional part out.
        """
        r = _four(residual, 'residual')
        cmd = None if commanded_torque is None else _four(commanded_torque, 'commanded_torque')
        c, f, flagged, release = self.constant, self.factor, self._flagged, self.release
        band, joints = [], []
        for j in range(4):
            b = c[j] if cmd is None else c[j] + f[j] * abs(cmd[j])
            band.append(b)
            hit = abs(r[j]) > (release * b if flagged[j] else b)
            flagged[j] = hit
            if hit:
                joints.append(j)
        return CollisionState(bool(joints), tuple(joints), tuple(r), tuple(band))


# --------------------------------------------------------------------------------------------
class PayloadEstimate(NamedTuple):
    """The payload mass the measurements support (kg).

    In motion (``moving``): ``mass`` the weighted least-squares fit, ``std_error`` its standard
    error, ``[lower, upper] = mass -+ confidence * std_error``. At rest the static friction may
    hold any torque within +-its bound, so the data only bound the mass: ``[lower, upper]`` is
    the interval every joint's balance over the window allows, ``mass`` its midpoint,
    ``std_error`` NaN (and ``lower > upper`` when no mass explains the data within the friction
    bound: an external force, or a static friction above the bound). With no data
    yet ``mass`` is NaN and the interval unbounded. ``consistent``: ``assumed_mass`` lies within
    ``[lower - threshold, upper + threshold]``. ``equations``: the segment equations used.
    """

    mass: float
    std_error: float
    lower: float
    upper: float
    moving: bool
    assumed_mass: float
    consistent: bool
    equations: int


class PayloadEstimator:
    """Least-squares payload mass from the momentum balance over a sliding window.

    The torques are affine in the payload mass ``m`` (COM offset and inertia as configured;
    the project's ``max_payload`` uses the same property). Over any interval, with no external
    force, ``impulse + m impulse_per_kg = 0`` per joint (:class:`MomentumIncrement`): the
    momentum balance integrated, so no acceleration is needed, and every interval's torque
    noise enters once. The increments are summed into segments of ``segment`` s (over which
    the trapezoid's error on a held torque telescopes to half a step); each segment gives one
    equation per joint, and the fit uses the segments of the last ``window`` s.

    A joint whose speed is within ``rest_speed`` of zero (or reverses) during a segment has a
    friction the model does not know (static friction, anywhere in +-``static_friction``):
    its equation bounds the mass instead of fitting it. With at least ``min_equations`` exact
    equations the estimate is the fit (``moving``); otherwise the bound: per joint the window's
    rest equations summed (the torque noise averages out over the window, the friction bound
    adds up), and the joints' intervals intersected, leaving out a joint the payload hardly
    loads (an interval over 100 times the tightest one's: the waist at rest).

    Parameters
    ----------
    robot : Robot
    assumed_mass : float, optional
        The mass the cell believes is carried (kg); default the robot's payload mass.
    window, segment : float
        Sliding window and segment length (s).
    threshold : float
        Mismatch tolerance (kg) of the consistency check.
    static_friction : float or sequence of 4, optional
        Bound of the static friction per joint (N*m); default the drive's Coulomb friction
        (0 without a drive: torques from joint-side sensors have none).
    rest_speed : float, optional
        rad/s; default 3 x the drive's friction band (where the smooth-sign Coulomb model is
        within 1 % of its full value), 0.03 rad/s without a drive.
    weights : sequence of 4, optional
        Weights of the joints' equations; default ``1 / effort_limit^2`` (torque noise and
        model error scale with a joint's torque range).
    confidence : float
        The multiple of the standard error that spans ``[lower, upper]`` in motion.
    min_equations : int
        Exact equations needed for a fit.
    """

    def __init__(
        self,
        robot: Robot,
        assumed_mass: float | None = None,
        *,
        window: float = 0.4,
        segment: float = 0.02,
        threshold: float = 20.0,
        static_friction: float | Sequence[float] | None = None,
        rest_speed: float | None = None,
        weights: Sequence[float] | None = None,
        confidence: float = 3.0,
        min_equations: int = 4,
    ) -> None:
        drive = robot.drive
        if static_friction is None:
            static_friction = drive.coulomb if drive is not None else 0.0
        if rest_speed is None:
            rest_speed = 3.0 * drive.friction_band if drive is not None else 0.03
        if weights is None:
            weights = 1.0 / robot.limits.effort**2
        self.static_friction = _joint_values(static_friction, 'static_friction')
        self.weights = _joint_values(weights, 'weights')
        if not (0.0 < segment <= window):
            raise ValueError(f'need 0 < segment <= window, got {segment!r}, {window!r}')
        self.window, self.segment = float(window), float(segment)
        self.threshold = float(threshold)
        self.rest_speed = float(rest_speed)
        self.confidence = float(confidence)
        self.min_equations = int(min_equations)
        self.assumed_mass = robot.payload_mass if assumed_mass is None else float(assumed_mass)
        self.reset()

    def reset(self) -> None:
        """Forget every segment."""
        self._segments = deque()  # per closed segment, the sums of _summed
        self._open()
        self._fit = None
        self.segments_closed = 0  # since the reset: the estimate changes only when this does

    def set_assumed_mass(self, mass: float) -> None:
        """A pick or place was announced: compare with ``mass`` and start a new window.

        The segments before the announcement carried another mass; keeping them would report
        a mismatch for a window's length after every announced change.
        """
        mass = float(mass)
        if not math.isfinite(mass) or mass < 0.0:
            raise ValueError(f'assumed mass must be finite and >= 0 kg, got {mass!r}')
        self.assumed_mass = mass
        self.reset()

    def _open(self):
        self._acc = [[0.0] * 4, [0.0] * 4, [0.0] * 4, [0.0] * 4, [False] * 4]
        self._acc_time = 0.0

    def add(self, increment: MomentumIncrement | None) -> None:
        """Take one :class:`MomentumIncrement` (``MomentumObserver.increment``); None is skipped."""
        if increment is None:
            return
        i0, i1, fr = increment.impulse, increment.impulse_per_kg, increment.friction_impulse
        s, e = increment.qd_start, increment.qd
        a0, a1, af, at, rest = self._acc
        dt, v = increment.dt, self.rest_speed
        for j in range(4):
            a0[j] += i0[j]
            a1[j] += i1[j]
            if abs(s[j]) < v or abs(e[j]) < v or (s[j] > 0.0) != (e[j] > 0.0):
                af[j] += fr[j]
                at[j] += dt
                rest[j] = True
        self._acc_time += dt
        if self._acc_time >= self.segment:
            self._segments.append(self._summed(increment.t, a0, a1, af, at, rest))
            self._open()
            while self._segments and self._segments[0][0] <= increment.t - self.window:
                self._segments.popleft()
            self._fit = None
            self.segments_closed += 1

    def estimate(self) -> PayloadEstimate:
        """The :class:`PayloadEstimate` of the segments in the window (cached per segment)."""
        if self._fit is None:
            self._fit = self._solve()
        mass, se, lower, upper, moving, n = self._fit
        consistent = lower - self.threshold <= self.assumed_mass <= upper + self.threshold
        return PayloadEstimate(mass, se, lower, upper, moving, self.assumed_mass, consistent, n)

    def _summed(self, t_end, i0, i1, af, at, rest):
        """One closed segment as the sums the fit takes (its equations are never needed again).

        Exact equations: their count and ``sum w a a``, ``sum w a b``, ``sum w b b`` (``b = i0``,
        ``a = i1``); rest equations, per joint: ``c = i0 - friction``, ``h = F_s T``, ``a``.
        """
        w, fs = self.weights, self.static_friction
        n = 0
        saa = sab = sbb = 0.0
        c, h, a, n_rest = [0.0] * 4, [0.0] * 4, [0.0] * 4, 0
        for j in range(4):
            if not rest[j] or fs[j] == 0.0:
                n += 1
                saa += w[j] * i1[j] * i1[j]
                sab += w[j] * i1[j] * i0[j]
                sbb += w[j] * i0[j] * i0[j]
            else:
                # -m i1 in [c - fs T, c + fs T], c = i0 with the friction at rest unknown
                c[j], h[j], a[j] = i0[j] - af[j], fs[j] * at[j], i1[j]
                n_rest += 1
        return t_end, n, saa, sab, sbb, c, h, a, n_rest

    def _solve(self):
        # per joint, the window's rest equations summed: one bound each (the noise averages
        # out over the window, the friction bound adds up)
        c_sum, h_sum, a_sum, n_rest = [0.0] * 4, [0.0] * 4, [0.0] * 4, 0
        n = 0
        saa = sab = sbb = 0.0
        for _, n_s, saa_s, sab_s, sbb_s, c, h, a, rest_s in self._segments:
            n += n_s
            saa += saa_s
            sab += sab_s
            sbb += sbb_s
            n_rest += rest_s
            for j in range(4):
                c_sum[j] += c[j]
                h_sum[j] += h[j]
                a_sum[j] += a[j]
        if n >= self.min_equations and saa > 0.0:
            mass = -sab / saa
            ss = max(sbb - sab * sab / saa, 0.0)  # sum w (b + mass a)^2 at the optimum
            se = math.sqrt(ss / max(n - 1, 1) / saa)
            k = self.confidence * se
            return mass, se, mass - k, mass + k, True, n
        lower, upper = -math.inf, math.inf
        # A joint the payload hardly loads (the waist at rest) bounds the mass only to within
        # +-h/|a|, kilotonnes: it says nothing, but a static friction just above its bound
        # would put that vast interval anywhere. Joints whose interval is over 100 times the
        # tightest one's are left out.
        widths = [h_sum[j] / abs(a_sum[j]) if h_sum[j] > 0.0 and a_sum[j] != 0.0 else math.inf
                  for j in range(4)]  # fmt: skip
        tightest = min(widths)
        for j in range(4):
            if widths[j] <= 100.0 * tightest < math.inf:
                c, h, a = c_sum[j], h_sum[j], a_sum[j]
                lo, hi = sorted(((-c - h) / a, (-c + h) / a))
                lower, upper = max(lower, lo), min(upper, hi)
        if lower == -math.inf and upper == math.inf:
            return math.nan, math.nan, lower, upper, False, 0
        return 0.5 * (lower + upper), math.nan, lower, upper, False, n_rest
