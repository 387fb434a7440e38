"""JTC's ``validate_trajectory_msg`` as an ordered table of rules, extensible by the node.

A trajectory is read through a *view*: any object with ``stamp_sec``, ``stamp_nanosec``,
``joint_names`` (list of str), ``counts`` ((n, 4) ints: how many positions, velocities,
accelerations, effort values each point has), ``tfs_sec``, ``tfs_nanosec`` ((n,) ints:
``time_from_start``) and ``field(k)`` (the values of field k: an (n, width) array when every
point has the same count, else a list of (count,) arrays). ``io.cdr.JointTrajectoryCdr`` is such
a view; :func:`trajectory_view` makes one of a ``trajectory_msgs/JointTrajectory`` message (or
any object shaped like one). Every rule reads only these, so a message and its bytes get the
same verdict.

:data:`JTC_RULES` are JTC's refusals in its order. Consecutive per-point rules form one pass
over the points, as JTC's loop: the first point with a fault decides, and within a point the
rules' order. :data:`EXTRA_RULES` are messages JTC accepts but then executes badly; the node
appends them and its own (finite values, limits, ...) as further :class:`Rule` rows.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = [
    'KINDS',
    'FLOAT32_EPSILON',
    'RefusalError',
    'Rule',
    'TrajectoryView',
    'trajectory_view',
    'tfs_ns',
    'stamp_ns',
    'JTC_RULES',
    'UNDEFINED_RULES',
    'EXTRA_RULES',
    'validate_trajectory',
]

# Refusal kinds; 'joint_names', 'empty', 'array_length' and 'time' mean what they mean in the
# node's own checks (control.rules.KINDS).
KINDS = (
    'joint_names',
    'empty',
    'not_at_rest',
    'time',
    'stale_stamp',
    'array_length',
    'effort_interface',
)
FLOAT32_EPSILON = float(np.finfo(np.float32).eps)  # std::numeric_limits<float>::epsilon()
_NS = 1_000_000_000


class RefusalError(ValueError):
    """A trajectory refused as a whole: ``kind`` (:data:`KINDS` or the node's), the reason.

    ``point``: index of the faulty point, if one; ``jtc``: whether a JTC refuses it too.
    """

    def __init__(self, kind, reason, point=None, jtc=True):
        super().__init__(reason)
        self.kind = kind
        self.point = point
        self.jtc = jtc


class Rule(NamedTuple):
    """One row of the table.

    ``check(traj, config, now_ns)`` returns None (passes) or the reason; a ``per_point`` rule
    returns None or ``(i, reason)`` for the first point it refuses. ``config`` is a
    :class:`~.config.JtcConfig`; a node rule may ignore it and close over its own settings.
    """

    kind: str
    description: str
    check: Callable
    per_point: bool = False
    jtc: bool = True


# ------------------------------------------------------------------------------------- views
class TrajectoryView:
    """The view of a message object (:func:`trajectory_view`); see the module docstring."""

    __slots__ = (
        'stamp_sec',
        'stamp_nanosec',
        'frame_id',
        'joint_names',
        'counts',
        'tfs_sec',
        'tfs_nanosec',
        '_points',
        '_fields',
    )

    def __init__(
        self,
        stamp_sec,
        stamp_nanosec,
        joint_names,
        counts,
        tfs_sec,
        tfs_nanosec,
        points,
        frame_id='',
    ):
        self.stamp_sec = stamp_sec
        self.stamp_nanosec = stamp_nanosec
        self.frame_id = frame_id
        self.joint_names = joint_names
        self.counts = counts
        self.tfs_sec = tfs_sec
        self.tfs_nanosec = tfs_nanosec
        self._points = points
        self._fields = {}

    def __len__(self):
        return len(self.counts)

    def field(self, k):
        """Values of field ``k`` (0..3 or its name), as ``JointTrajectoryCdr.field``."""
        if isinstance(k, str):
            k = _FIELD_NAMES.index(k)
        got = self._fields.get(k)
        if got is None:
            got = self._fields[k] = self._read(k)
        return got

    def _read(self, k):
        n = len(self.counts)
        attr = _FIELD_NAMES[k]
        widths = set(self.counts[:, k].tolist())
        if widths == {0} or n == 0:
            return np.empty((n, 0))
        seqs = [getattr(p, attr) for p in self._points]
        if len(widths) == 1:
            (width,) = widths
            try:  # messages hold array.array('d'): one buffer copy, not a float per element
                return np.frombuffer(b''.join(seqs), dtype=float).reshape(n, width).copy()
            except (TypeError, ValueError):
                return np.array([list(s) for s in seqs], dtype=float).reshape(n, width)
        return [np.array(list(s), dtype=float) for s in seqs]


_FIELD_NAMES = ('positions', 'velocities', 'accelerations', 'effort')


def trajectory_view(msg):
    """The view of a ``trajectory_msgs/JointTrajectory`` message or any object shaped like it.

    Reads ``header.stamp.sec/nanosec``, ``joint_names`` and, per point, the lengths of
    ``positions``, ``velocities``, ``accelerations``, ``effort`` and ``time_from_start``; the
    values are read when a rule or the controller asks for them (:meth:`TrajectoryView.field`).
    """
    points = list(msg.points)
    n = len(points)
    counts = np.array(
        [
            (len(p.positions), len(p.velocities), len(p.accelerations), len(p.effort))
            for p in points
        ],
        dtype=np.int64,
    ).reshape(n, 4)
    tfs_sec = np.fromiter((p.time_from_start.sec for p in points), np.int64, n)
    tfs_nsec = np.fromiter((p.time_from_start.nanosec for p in points), np.int64, n)
    stamp = msg.header.stamp
    return TrajectoryView(
        int(stamp.sec),
        int(stamp.nanosec),
        list(msg.joint_names),
        counts,
        tfs_sec,
        tfs_nsec,
        points,
        str(getattr(msg.header, 'frame_id', '')),
    )


def tfs_ns(traj):
    """``time_from_start`` of every point as int64 ns (``rclcpp::Duration``)."""
    return np.asarray(traj.tfs_sec, dtype=np.int64) * _NS + np.asarray(
        traj.tfs_nanosec, dtype=np.int64
    )


def stamp_ns(traj):
    """``header.stamp`` as int ns."""
    return int(traj.stamp_sec) * _NS + int(traj.stamp_nanosec)


def _counts(traj):
    return np.asarray(traj.counts, dtype=np.int64).reshape(len(traj.counts), 4)


def _last_row(traj, k):
    got = traj.field(k)
    return np.asarray(got[-1], dtype=float).reshape(-1)


# ---------------------------------------------------------------------------------- JTC rules
def _partial(traj, config, now_ns):
    if not config.allow_partial_joints_goal and len(traj.joint_names) != config.dof:
        return (
            "Joints on incoming trajectory don't match the controller joints "
            f'({len(traj.joint_names)} names, the controller has {config.dof}; '
            'allow_partial_joints_goal is false).'
        )
    return None


def _no_names(traj, config, now_ns):
    return 'Empty joint names on incoming trajectory.' if len(traj.joint_names) == 0 else None


def _no_points(traj, config, now_ns):
    return 'Empty trajectory received.' if len(traj.counts) == 0 else None


def _unknown(traj, config, now_ns):
    for name in traj.joint_names:
        if name not in config.joints:
            return (
                f"Incoming joint {name} doesn't match the controller's joints "
                f'{list(config.joints)}.'
            )
    return None


def _not_at_rest(traj, config, now_ns):
    if config.allow_nonzero_velocity_at_trajectory_end or len(traj.counts) == 0:
        return None
    if _counts(traj)[-1, 1] == 0:
        return None
    v = _last_row(traj, 1)
    moving = np.flatnonzero(np.abs(v) > FLOAT32_EPSILON)  # NaN passes, as in JTC
    if moving.size == 0:
        return None
    i = int(moving[0])
    names = traj.joint_names
    if i >= len(names):  # JTC's joint_names.at(i) throws std::out_of_range here
        return (
            f'Velocity {i} of the last trajectory point is not zero ({v[i]:.15f}) and there is '
            f'no joint name {i} ({len(names)} names; JTC throws here)'
        )
    return f'Velocity of last trajectory point of joint {names[i]} is not zero: {v[i]:.15f}'


def _negative_stamp(traj, config, now_ns):
    if int(traj.stamp_sec) < 0:
        return (
            f'header.stamp.sec is negative ({int(traj.stamp_sec)}): rclcpp::Time throws '
            '"cannot store a negative time point"'
        )
    return None


def _stale(traj, config, now_ns):
    start = stamp_ns(traj)
    if start == 0 or len(traj.counts) == 0:  # 0: "start now", at the first update after receipt
        return None
    end = start + int(tfs_ns(traj)[-1])
    if end < int(now_ns):
        return (
            f'Received trajectory with non-zero start time ({start / 1e9:.9f}) that ends in '
            f'the past ({end / 1e9:.9f} < now {int(now_ns) / 1e9:.9f})'
        )
    return None


def _first(bad):
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def _increasing(traj, config, now_ns):
    t = tfs_ns(traj)
    i = _first(np.r_[False, t[1:] <= t[:-1]])
    if i is None:
        return None
    return i, (
        f'Time between points {i - 1} and {i} is not strictly increasing, it is '
        f'{t[i - 1] / 1e9:.9f} and {t[i] / 1e9:.9f} respectively'
    )


def _mismatch(i, k, got, width):
    return i, (
        f'Mismatch between joint_names size ({width}) and {_FIELD_NAMES[k]} ({got}) at point #{i}.'
    )


def _lengths(traj, config, now_ns):
    c = _counts(traj)
    w = len(traj.joint_names)
    if config.allow_integration_in_goal_trajectories:
        nothing = c[:, :3].sum(axis=1) == 0
        bad = [(c[:, k] != 0) & (c[:, k] != w) for k in range(3)]
    else:
        nothing = np.zeros(len(c), dtype=bool)
        bad = [c[:, 0] != w] + [(c[:, k] != 0) & (c[:, k] != w) for k in (1, 2)]
    i = _first(nothing | bad[0] | bad[1] | bad[2])
    if i is None:
        return None
    if nothing[i]:
        return i, 'The given trajectory has no position, velocity, or acceleration points.'
    k = next(k for k in range(3) if bad[k][i])
    return _mismatch(i, k, int(c[i, k]), w)


def _effort_interface(traj, config, now_ns):
    if config.has_command('effort'):
        return None
    i = _first(_counts(traj)[:, 3] != 0)
    if i is None:
        return None
    return i, (
        'Trajectories with effort fields are only supported for controllers using the '
        f"'effort' command interface (point {i} has effort; command_interfaces are "
        f'{list(config.command_interfaces)}).'
    )


JTC_RULES = (
    Rule('joint_names', 'names every joint, unless allow_partial_joints_goal', _partial),
    Rule('joint_names', 'has joint names', _no_names),
    Rule('empty', 'has points', _no_points),
    Rule('joint_names', "names only the controller's joints", _unknown),
    Rule(
        'not_at_rest',
        'last point velocities within float32 epsilon of 0, unless '
        'allow_nonzero_velocity_at_trajectory_end',
        _not_at_rest,
    ),
    Rule('time', 'header.stamp is a time rclcpp can hold (sec >= 0)', _negative_stamp),
    Rule('stale_stamp', 'a non-zero header.stamp does not end in the past', _stale),
    Rule('time', 'time_from_start strictly increasing', _increasing, per_point=True),
    Rule(
        'array_length',
        'positions one per name; velocities and accelerations one per name or empty '
        '(allow_integration_in_goal_trajectories: any of the three, each full or empty)',
        _lengths,
        per_point=True,
    ),
    Rule(
        'effort_interface',
        'effort only with an effort command interface',
        _effort_interface,
        per_point=True,
    ),
)


# ------------------------------------------------------------------------ beyond JTC's rules
def _duplicates(traj, config, now_ns):
    names = list(traj.joint_names)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        return f'duplicate joint name(s) {dup} (JTC accepts them and drives a joint from garbage)'
    return None


def _effort_length(traj, config, now_ns):
    c = _counts(traj)
    w = len(traj.joint_names)
    i = _first((c[:, 3] != 0) & (c[:, 3] != w))
    if i is None:
        return None
    return i, (
        f'point {i}: effort has {int(c[i, 3])} values for {w} joint names (JTC does not check '
        'and reads past the end)'
    )


def _accelerations_need_velocities(traj, config, now_ns):
    c = _counts(traj)
    i = _first((c[:, 2] != 0) & (c[:, 1] == 0) & (c[:, 0] != 0))
    if i is None:
        return None
    return i, (
        f'point {i}: accelerations without velocities (JTC accepts them and then commands '
        'positions, velocities and accelerations 0 on such segments)'
    )


UNDEFINED_RULES = (
    Rule('joint_names', 'no duplicate joint names', _duplicates, jtc=False),
    Rule(
        'array_length',
        'effort one per name or empty',
        _effort_length,
        per_point=True,
        jtc=False,
    ),
)
EXTRA_RULES = UNDEFINED_RULES + (
    Rule(
        'array_length',
        'accelerations only with velocities',
        _accelerations_need_velocities,
        per_point=True,
        jtc=False,
    ),
)


def validate_trajectory(traj, config, now_ns, rules=JTC_RULES):
    """The first refusal of ``rules`` for ``traj``, or None if every rule passes.

    Parameters
    ----------
    traj : trajectory view
        A ``io.cdr.JointTrajectoryCdr`` or :func:`trajectory_view` of a message.
    config : JtcConfig
        The consuming controller's parameters.
    now_ns : int
        The controller's clock at receipt, ns (``get_node()->now()``), for the stale-stamp rule.
    rules : sequence of Rule
        Default :data:`JTC_RULES`; the node passes ``JTC_RULES + EXTRA_RULES + its own``.

    Returns
    -------
    RefusalError or None
        The refusal (an exception instance: ``raise`` it, or read ``kind`` and ``str()``).
    """
    rules = tuple(rules)
    i = 0
    while i < len(rules):
        rule = rules[i]
        if not rule.per_point:
            reason = rule.check(traj, config, now_ns)
            if reason is not None:
                return RefusalError(rule.kind, reason, None, rule.jtc)
            i += 1
            continue
        j = i
        while j < len(rules) and rules[j].per_point:
            j += 1
        best = None  # one pass over the points: the earliest point, then the rule's order
        for order, r in enumerate(rules[i:j]):
            got = r.check(traj, config, now_ns)
            if got is not None and (best is None or got[0] < best[0][0]):
                best = (got, r, order)
        if best is not None:
            (point, reason), r, _ = best
            return RefusalError(r.kind, reason, point, r.jtc)
        i = j
    return None
