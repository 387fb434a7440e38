"""The node's monitoring logic, ROS-free: observer, bands, a drop told from a collision, rates.

Advisory monitoring, not a safety function: protective stops (ISO 10218, ISO 13849) stay with
the robot controller and the cell's safety system.

:class:`Monitor` takes one measured joint state at a time (a ``/joint_states`` message: stamp,
positions, velocities, the joint torques the drives deliver) and keeps

- a :class:`~.observer.MomentumObserver` on the model in use (its drive model: friction, rotor
  inertia), whose residual ``r`` is the estimated external joint torque;
- bands per joint, ``constant + factor |tau_cmd|`` (:class:`~.observer.CollisionDetector`),
  where ``tau_cmd`` is the torque the motion needs by the model: the measured torque low-passed
  by the observer's own lag, plus ``r`` (``M qdd + C qd + g + tau_f = tau_m + tau_ext``). A push
  does not widen its own band (the drives' reaction to it and ``r`` cancel), and the band
  follows the motion's torque with the lag the model's error shows in ``r``;
- a :class:`~.observer.PayloadEstimator` (least squares over a sliding window in motion, a
  bound at rest).

**A drop is not a collision.** A payload lost without an announcement leaves the residual
``r = delta * s``, ``delta`` the kg lost and ``s`` the per-kg torque of the payload along the
motion as measured, lagged as ``r`` is (``s = lag(impulse_per_kg / dt)``; at rest the payload's
per-kg gravity torque). The payload's shape (COM, inertia) is configured, not identified, so
``s`` is exact up to the kinematics. When ``r`` leaves a band, the loss that explains it best
is fitted, ``delta = s.W r / s.W s`` (``W = 1 / band^2``), clipped to what can have been lost,
``[0, assumed mass]``; if ``r - delta s`` is inside every band, a loss explains the excursion.
A bag is lost at once and whole, and ``r`` then heads for the loss at the observer's rate: the
excursion is a drop when the loss it heads for (two fits :data:`DROP_LOOKBACK` apart) is at
least :data:`DROP_SHARE` of the payload, judged once it is that old, and a collision otherwise.
A drop is a payload mismatch (reported at once, held for a payload window, and then by the
window fit, which by then has only data after the event), not a collision. The hold matters in
motion: where the tool accelerates down at about ``g`` the per-kg torque passes through zero
and a lost payload leaves no residual for a moment.

The price: a push whose joint torques look like a lighter payload, heading for half of it or
more, is reported as a payload mismatch. At rest that is an upward force at ``tool0`` between
half the payload's weight and its weight (the per-kg torque is the gravity torque
``J^T (0, 0, g, 0)``: an upward force ``F`` is exactly a loss of ``F / g`` kg, on every joint);
in motion, a force along ``-(a_tool0 - g)`` of ``m |a - g| / 2`` to ``m |a - g|``. A push with
any other component above the band, or a smaller one, is a collision, flagged
:data:`DROP_LOOKBACK` later than one no loss explains; so is the loss of less than half the
payload. Without a payload (``assumed_mass = 0``) nothing can be lost and every excursion is a
collision. Turn the check off (``drop_check``) where upward pushes at the tool matter more than
drops.

Rates: :meth:`Monitor.update` says when to publish, every ``1 / rate`` s of measurement time
and at once when the collision flag or the payload's consistency changes or a payload mass was
announced; ``onset`` marks the
measurement a collision starts at (a reaction, e.g. a hold, acts there once).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..core.model import Robot
from .observer import CollisionDetector, MomentumObserver, PayloadEstimate, PayloadEstimator

__all__ = [
    'EFFORT_TIMINGS',
    'REACTIONS',
    'MonitorSettings',
    'MonitorState',
    'MonitorUpdate',
    'Monitor',
    'default_bands',
    'fit_bands',
    'BandFit',
]

# How the measured torque relates to its stamp (MomentumObserver's held_torque)
EFFORT_TIMINGS = {'sampled': None, 'ending': 'ending', 'starting': 'starting'}
REACTIONS = ('none', 'hold')
# A drop is told from a push by the loss it heads for (Monitor._judge): at least this share of
# the assumed payload, judged once the excursion is this old (s)
DROP_SHARE = 0.5
DROP_LOOKBACK = 0.004


class MonitorSettings(NamedTuple):
    """What a :class:`Monitor` is configured with (node parameters ``monitor_*``).

    ``band_constant`` (N*m) and ``band_factor`` (dimensionless): 4 values each, the band of
    joint j is ``band_constant[j] + band_factor[j] |tau_cmd_j|``. ``gain``: the observer's K
    (1/s). ``release``: the detector's hysteresis. ``effort_timing``: a key of
    :data:`EFFORT_TIMINGS`. ``payload_window``, ``payload_segment`` (s) and
    ``payload_tolerance`` (kg): the payload fit and its consistency check. ``drop_check``: tell
    a payload loss from a collision (module docstring). ``rate``: Hz of measurement time between
    two periodic publications. ``reaction``: one of :data:`REACTIONS`. ``breakaway``: the
    static friction the payload bound at rest allows, in multiples of the drive's Coulomb
    friction (a drive's breakaway torque exceeds its sliding friction, and the Coulomb level
    of a model is an estimate).
    """

    band_constant: tuple
    band_factor: tuple
    gain: float = 100.0
    release: float = 0.8
    effort_timing: str = 'ending'
    payload_window: float = 0.4
    payload_segment: float = 0.02
    payload_tolerance: float = 20.0
    drop_check: bool = True
    rate: float = 50.0
    reaction: str = 'none'
    breakaway: float = 1.5


def default_bands(robot: Robot) -> tuple[tuple, tuple]:
    """Bands for a robot whose model is not calibrated: ``(constant, factor)``.

    Twice the drive's Coulomb friction (stiction may hold up to it either way, and the model's
    friction is a guess until identified) and 15 % of the commanded torque (a model whose
    masses are 10 % off leaves ~10 % of the rigid-body torque in the residual). Without a
    ``drive:`` section, 2 % of the joints' effort limits. ``pt1300 monitor-calibrate`` learns
    tighter ones from a good run.
    """
    if robot.drive is not None:
        constant = 2.0 * np.asarray(robot.drive.coulomb, dtype=float)
    else:
        constant = 0.02 * np.asarray(robot.limits.effort, dtype=float)
    return tuple(float(x) for x in constant), (0.15,) * 4


class MonitorState(NamedTuple):
    """The verdict of one measurement (joint values as tuples of 4 floats, N*m).

    ``residual``: the estimated external joint torque; ``threshold``: the bands;
    ``commanded``: the torque the bands scale with (the motion's, by the model); ``collision``
    and ``joints`` (indices over their band, on a collision); ``payload_loss``: kg of payload
    the residual is attributed to when it left a band and was judged a drop (0 otherwise; an
    excursion a loss explains is judged neither way until it is :data:`DROP_LOOKBACK` old).
    """

    stamp: float
    residual: tuple
    threshold: tuple
    commanded: tuple
    collision: bool
    joints: tuple
    payload_loss: float


class MonitorUpdate(NamedTuple):
    """What one measurement asks of the publisher.

    ``publish``: publish the state and the payload estimate now (the rate is due, something
    changed, or a payload mass was announced since the last measurement: a recording of the
    estimates then says from which measurement on each mass was in force);
    ``collision_changed``, ``payload_changed``: the flag or the consistency changed
    with this measurement; ``onset``: a collision starts here.
    """

    state: MonitorState
    publish: bool
    collision_changed: bool
    payload_changed: bool
    onset: bool


class Monitor:
    """Observer, bands, payload fit and the drop check on one robot (module docstring).

    Parameters
    ----------
    robot : Robot
        The model in use, with the payload the cell announced (its mass is the assumed one).
    settings : MonitorSettings

    Attributes
    ----------
    observer : MomentumObserver
    detector : CollisionDetector
        The bands (:meth:`update` applies its ``check`` rule inline, for speed).
    payload : PayloadEstimator
    collisions : int
        Collision onsets since construction.
    payload_events : int
        Changes from a consistent to an inconsistent payload since construction.
    last_collision : MonitorState or None
        The state at the last collision onset.
    """

    def __init__(self, robot: Robot, settings: MonitorSettings) -> None:
        self.collisions = 0
        self.payload_events = 0
        self.last_collision = None
        self._build(robot, settings)

    # ------------------------------------------------------------------------------ set-up
    def _build(self, robot, settings):
        if settings.effort_timing not in EFFORT_TIMINGS:
            raise ValueError(
                f'effort_timing must be one of {", ".join(EFFORT_TIMINGS)}, '
                f'got {settings.effort_timing!r}'
            )
        if settings.reaction not in REACTIONS:
            raise ValueError(
                f'reaction must be one of {", ".join(REACTIONS)}, got {settings.reaction!r}'
            )
        if not (math.isfinite(settings.rate) and settings.rate > 0.0):
            raise ValueError(f'rate must be > 0 Hz, got {settings.rate!r}')
        self.robot = robot
        self.settings = settings
        self.observer = MomentumObserver(
            robot,
            gain=settings.gain,
            payload_mass=robot.payload_mass,
            held_torque=EFFORT_TIMINGS[settings.effort_timing],
        )
        self.detector = CollisionDetector(
            settings.band_constant, settings.band_factor, settings.release
        )
        self.payload = PayloadEstimator(
            robot,
            assumed_mass=robot.payload_mass,
            window=settings.payload_window,
            segment=settings.payload_segment,
            threshold=settings.payload_tolerance,
            static_friction=None
            if robot.drive is None
            else settings.breakaway * np.asarray(robot.drive.coulomb, dtype=float),
        )
        self._bands()
        self.reset()

    def _bands(self):
        d = self.detector
        self._constant, self._factor, self._release = d.constant, d.factor, d.release

    def reset(self) -> None:
        """Forget every measurement (observer, payload window, flags); counters are kept."""
        self.observer.reset()
        self.payload.reset()
        self.detector.reset()
        self._flagged = [False] * 4
        self._tau_lag = [0.0] * 4
        self._signature = [0.0] * 4
        self._segments_seen = -1
        self._window_consistent = True
        self._next = -math.inf
        self._collision = False
        self._consistent = True
        self._loss = 0.0
        self._suspected = 0.0  # kg the residual said were lost, within the last window
        self._suspect_until = -math.inf
        self._announced = False
        self._history = deque(maxlen=64)  # (stamp, r, s) of the last measurements
        self._excursion = None  # (stamp it left the bands at, verdict: None, 'loss', 'collision')
        self.state = None

    def configure(self, **changes: object) -> None:
        """Change settings (fields of :class:`MonitorSettings`).

        Bands, release, rate, reaction, drop check and payload tolerance apply from the next
        measurement on, the state kept; the gain, the effort timing and the payload window
        rebuild the observer and the estimator (the residual restarts from 0).
        """
        new = self.settings._replace(**changes)
        rebuild = ('gain', 'effort_timing', 'payload_window', 'payload_segment', 'breakaway')
        if any(getattr(new, k) != getattr(self.settings, k) for k in rebuild):
            self._build(self.robot, new)
            return
        CollisionDetector(new.band_constant, new.band_factor, new.release)  # validates
        if new.reaction not in REACTIONS:
            raise ValueError(
                f'reaction must be one of {", ".join(REACTIONS)}, got {new.reaction!r}'
            )
        if not (math.isfinite(new.rate) and new.rate > 0.0):
            raise ValueError(f'rate must be > 0 Hz, got {new.rate!r}')
        self.detector.set_bands(new.band_constant, new.band_factor)
        self.detector.release = float(new.release)
        self.payload.threshold = float(new.payload_tolerance)
        self._segments_seen = -1  # the consistency again, with the new tolerance
        self.settings = new
        self._bands()

    def set_payload_mass(self, mass: float) -> None:
        """The cell announced a pick or place: carry and assume ``mass`` kg from now on.

        The new mass applies from the last measurement on: an announcement made before the
        robot takes (or after it leaves) the load shows as a lighter payload than announced
        until it does, a payload mismatch. An announced loss the residual already shows (a
        drop the cell reports after the fact: :attr:`MonitorState.payload_loss` > 0) is taken
        out of the residual, up to the kg announced: that part of it has a known cause now.
        """
        mass = float(mass)
        state = self.state
        drop = self.observer.payload_mass - mass
        if state is not None and state.payload_loss > 0.0 and drop > 0.0:
            part = min(state.payload_loss, drop)
            self.observer.correct([part * x for x in self._signature])
        self.observer.set_payload_mass(mass)
        self.payload.set_assumed_mass(mass)
        self.robot = self.robot.with_payload(mass=float(mass))
        self._announced = True  # published with the next measurement: a record of the change
        self._suspected, self._suspect_until = 0.0, -math.inf
        self._segments_seen = -1  # the consistency again, with the new mass

    def set_robot(self, robot: Robot) -> None:
        """Another model or payload shape: a payload mass change only is kept cheap."""
        old, new = self.robot.payload_spec, robot.payload_spec
        same_shape = self.robot.with_payload(mass=new.mass) is robot or (
            robot.model == self.robot.model
            and robot.source == self.robot.source
            and np.array_equal(old.com, new.com)
            and np.array_equal(old.inertia, new.inertia)
            and robot.bodies == self.robot.bodies
            and robot.drive == self.robot.drive
        )
        if same_shape:
            if new.mass != self.observer.payload_mass:
                self.set_payload_mass(new.mass)
            self.robot = robot
            return
        self._build(robot, self.settings)

    # ------------------------------------------------------------------------------ per message
    def update(
        self,
        t: float,
        q: Sequence[float],
        qd: Sequence[float],
        tau_measured: Sequence[float],
    ) -> MonitorUpdate:
        """Take one measurement (stamp s, rad, rad/s, joint-side N*m); what to publish.

        Raises ValueError (nothing changed) for a measurement that is not 4 finite values each.
        A repeated stamp leaves the state as it was and asks for nothing.
        """
        observer = self.observer
        before = observer.samples
        r = observer.update_rows(t, q, qd, tau_measured)
        if observer.samples == before:  # a repeated stamp
            return MonitorUpdate(self.state, False, False, False, False)
        tau = tau_measured
        inc = observer.increment
        lag, sig = self._tau_lag, self._signature
        if inc is None:  # a first sample, or a restart after a gap: the lags start over
            lag[:] = [float(x) for x in tau]
            sig[:] = [0.0] * 4
            self._history.clear()
        else:
            decay, i1, dt = observer.decay, inc.impulse_per_kg, inc.dt
            for j in range(4):
                d = decay[j]
                lag[j] = d * lag[j] + (1.0 - d) * tau[j]
                sig[j] = d * sig[j] + (1.0 - d) * i1[j] / dt
            self.payload.add(inc)
        stamp = float(t)
        if self.settings.drop_check:  # what _judge looks back on
            self._history.append((stamp, r, tuple(sig)))
        # the bands, with the hysteresis of CollisionDetector.check
        c, f, flagged, release = self._constant, self._factor, self._flagged, self._release
        cmd, band, joints = [], [], []
        for j in range(4):
            x = lag[j] + r[j]
            b = c[j] + f[j] * abs(x)
            cmd.append(x)
            band.append(b)
            hit = abs(r[j]) > (release * b if flagged[j] else b)
            flagged[j] = hit
            if hit:
                joints.append(j)
        collision, loss = bool(joints), 0.0
        if not collision:
            self._excursion = None
        elif self.settings.drop_check:
            collision, loss = self._judge(stamp, r, band)
        state = MonitorState(
            stamp, tuple(r), tuple(band), tuple(cmd), collision,
            tuple(joints) if collision else (), loss,
        )  # fmt: skip
        self.state = state
        est = self.payload
        if loss > 0.0:  # a mismatch for a window at least: the fit then has only data after it
            self._suspect_until = state.stamp + self.settings.payload_window
            self._suspected = max(loss, self._suspected)
        elif state.stamp >= self._suspect_until:
            self._suspected = 0.0
        if est.segments_closed != self._segments_seen or loss != self._loss:
            self._segments_seen = est.segments_closed
            self._loss = loss
            self._window_consistent = est.estimate().consistent
        consistent = self._suspected == 0.0 and self._window_consistent
        collision_changed = collision != self._collision
        payload_changed = consistent != self._consistent
        onset = collision and not self._collision
        if onset:
            self.collisions += 1
            self.last_collision = state
        if payload_changed and not consistent:
            self.payload_events += 1
        self._collision, self._consistent = collision, consistent
        t = state.stamp
        due = t >= self._next - 1e-9  # stamps are ns: a rounding of the sum is not late
        publish = collision_changed or payload_changed or due or self._announced
        self._announced = False
        if due:
            period = 1.0 / self.settings.rate
            self._next += period
            if self._next <= t:  # the stamps jumped ahead: from this one on
                self._next = t + period
        return MonitorUpdate(state, publish, collision_changed, payload_changed, onset)

    def _judge(self, t, r, band):
        """``(collision, loss)`` for a measurement outside the bands, with the drop check on.

        An excursion no loss explains is a collision. One a loss explains is a drop if it heads
        for at least :data:`DROP_SHARE` of the payload: a bag is lost at once and whole, and
        ``r`` then approaches the loss at the observer's rate ``K``, so two fits ``d0``, ``d1``
        ``h`` s apart say where it heads, ``(d1 - d0 exp(-K h)) / (1 - exp(-K h))``. That is
        judged once the excursion is :data:`DROP_LOOKBACK` old (neither is reported until then)
        and kept for the excursion; a push that looks like a small loss is a collision. While
        a loss is held (:attr:`_suspected`), an excursion it explains is that loss.
        """
        start, verdict = self._excursion or (t, None)
        loss = 0.0 if verdict == 'collision' else self._explained_loss(r, band)
        if loss == 0.0:
            verdict = 'collision'
        elif verdict is None and self._suspected > 0.0:
            verdict = 'loss'
        elif verdict is None and t - start >= DROP_LOOKBACK:
            heads = self._heading_loss(t - DROP_LOOKBACK, band)
            verdict = 'loss' if heads >= DROP_SHARE * self.observer.payload_mass else 'collision'
        self._excursion = (start, verdict)
        if verdict == 'loss':
            return False, loss
        return verdict == 'collision', 0.0

    def _heading_loss(self, before, band):
        """The loss (kg) the residual approaches, from fits now and at ``before`` or earlier."""
        history = self._history
        t1, r1, s1 = history[-1]
        old = history[0]
        for entry in reversed(history):
            if entry[0] <= before:
                old = entry
                break
        t0, r0, s0 = old
        if t1 <= t0:
            return 0.0
        e = math.exp(-self.settings.gain * (t1 - t0))
        d0 = self._fit_loss(r0, s0, band)
        d1 = self._fit_loss(r1, s1, band)
        return (d1 - d0 * e) / (1.0 - e)

    @staticmethod
    def _fit_loss(r, s, band):
        """``s.W r / s.W s`` (kg), ``W = 1 / band^2``; 0 without a signature."""
        ss = sr = 0.0
        for j in range(4):
            w = 1.0 / (band[j] * band[j]) if band[j] > 0.0 else 0.0
            ss += w * s[j] * s[j]
            sr += w * s[j] * r[j]
        return sr / ss if ss > 0.0 else 0.0

    def _explained_loss(self, r, band):
        """The payload (kg) whose loss explains ``r`` within every band; 0 if none does."""
        m = self.observer.payload_mass
        if m <= 0.0:
            return 0.0
        s = self._signature
        delta = min(max(self._fit_loss(r, s, band), 0.0), m)
        if delta == 0.0:
            return 0.0
        for j in range(4):
            if abs(r[j] - delta * s[j]) > band[j]:
                return 0.0
        return delta

    # ------------------------------------------------------------------------------ reports
    @property
    def collision(self) -> bool:
        """The collision flag of the last measurement."""
        return self._collision

    def estimate(self) -> PayloadEstimate:
        """The payload window's :class:`~.observer.PayloadEstimate`."""
        return self.payload.estimate()

    def consistent(self) -> bool:
        """The payload agrees with the announcement.

        The window's fit or bound does, and the residual is not explained by a lost payload.
        """
        return self._suspected == 0.0 and self.payload.estimate().consistent

    def report(self) -> tuple[int, str, dict]:
        """``(level, message, values)`` for diagnostics.

        Level 2 on collision, 1 on a payload mismatch, 0 otherwise (diagnostic_msgs levels).
        """
        est = self.payload.estimate()
        state = self.state
        names = self.robot.joint_names
        level, problems = 0, []
        if self._collision:
            level = 2
            joints = ', '.join(names[j] for j in state.joints)
            problems.append(f'collision: {joints} over the band')
        if not self.consistent():
            level = max(level, 1)
            if self._suspected > 0.0:
                problems.append(
                    f'payload mismatch: the residual says {self._suspected:.0f} kg of the '
                    f'{est.assumed_mass:g} kg announced are missing'
                )
            else:
                problems.append(
                    f'payload mismatch: estimate {est.mass:.1f} kg '
                    f'[{est.lower:.1f}, {est.upper:.1f}], {est.assumed_mass:g} kg announced'
                )
        values = {
            'monitor_collisions': self.collisions,
            'monitor_payload_mismatches': self.payload_events,
            'monitor_payload_mass': f'{est.mass:.2f}',
            'monitor_payload_assumed': f'{est.assumed_mass:g}',
            'monitor_payload_moving': str(est.moving).lower(),
        }
        if state is not None:
            values['monitor_residual'] = ' '.join(f'{x:.1f}' for x in state.residual)
            values['monitor_threshold'] = ' '.join(f'{x:.1f}' for x in state.threshold)
        if self.last_collision is not None:
            c = self.last_collision
            values['monitor_last_collision'] = f'{c.stamp:.4f} s: ' + ', '.join(
                names[j] for j in c.joints
            )
        return level, '; '.join(problems) or 'ok', values


# --------------------------------------------------------------------------------------------
class BandFit(NamedTuple):
    """Bands learned from residuals: ``constant`` (N*m), ``factor``, per joint (4,) arrays.

    ``peak``: the largest ``|r|`` seen per joint; ``ratio``: the largest ``|r| / band`` over
    the data (``1 / margin`` when the fit is bound by the data).
    """

    constant: np.ndarray
    factor: np.ndarray
    margin: float
    peak: np.ndarray
    ratio: np.ndarray


def fit_bands(
    residual: np.ndarray,
    commanded: np.ndarray,
    margin: float = 1.5,
    min_constant: float | Sequence[float] = 0.0,
    max_factor: float = 0.5,
    steps: int = 501,
) -> BandFit:
    """Per joint the band ``c + f |tau_cmd|`` that covers ``margin |r|`` at every sample.

    Of all ``(c, f)`` with ``c + f |cmd_t| >= margin |r_t|`` for every sample ``t``, ``c >=
    min_constant`` and ``0 <= f <= max_factor``, the one with the smallest mean band over the
    data (a 2-variable linear program, solved on a grid of ``steps`` factors: for each ``f`` the
    smallest ``c`` is ``max_t (margin |r_t| - f |cmd_t|)``).

    Parameters
    ----------
    residual, commanded : array_like, shape (n, 4)
        The observer's residual and the bands' commanded torque over a collision-free run
        (N*m): :attr:`MonitorState.residual` and :attr:`MonitorState.commanded`.
    margin : float
        >= 1: how far every residual of the run stays inside its band.
    """
    r = np.abs(np.asarray(residual, dtype=float))
    c = np.abs(np.asarray(commanded, dtype=float))
    if r.ndim != 2 or r.shape[1] != 4 or r.shape != c.shape or len(r) == 0:
        raise ValueError(
            f'expected residual and commanded of shape (n, 4), got {r.shape}, {c.shape}'
        )
    if not margin >= 1.0:
        raise ValueError(f'margin must be >= 1, got {margin!r}')
    floor = np.broadcast_to(np.asarray(min_constant, dtype=float), (4,))
    factors = np.linspace(0.0, max_factor, steps)
    constant, factor = np.empty(4), np.empty(4)
    for j in range(4):
        need = margin * r[:, j]
        # smallest constant per factor (max over samples), then the mean band
        cs = np.full(steps, -np.inf)
        for start in range(0, len(need), 4096):  # in blocks: steps x n floats at once is large
            block = slice(start, start + 4096)
            cs = np.maximum(cs, np.max(need[block] - factors[:, None] * c[block, j], axis=1))
        cs = np.maximum(cs, floor[j])
        mean = cs + factors * np.mean(c[:, j])
        k = int(np.argmin(mean))
        constant[j], factor[j] = cs[k], factors[k]
    band = constant + factor * c
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.max(np.where(band > 0.0, r / band, 0.0), axis=0)
    return BandFit(constant, factor, float(margin), r.max(axis=0), ratio)
