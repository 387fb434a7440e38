"""The JTC port (pt1300_dynamics.control.jtc) against JTC's own tests and independent references.

Cases named "mirrors <Suite>.<test>" port the checks of ros2_controllers'
joint_trajectory_controller/test/test_trajectory_controller.cpp (TrajectoryControllerTest*) and
test_trajectory.cpp (TestTrajectory). The control law is checked against hand computations of
JTC's update (Hermite polynomials written out here, the core's quintic, the PID written out).
Messages are plain objects (types.SimpleNamespace); their CDR bytes are written here after the
layout documented in pt1300_dynamics/ros/cdr.py, so no test needs rclpy.
"""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from pt1300_dynamics.control import jtc
from pt1300_dynamics.control.jtc import (
    EXTRA_RULES,
    JTC_RULES,
    ConfigError,
    Gains,
    JointConstraints,
    JointTrajectoryController,
    JtcConfig,
    Pid,
    Point,
    fill_partial_goal,
    jtc_sample,
    trajectory_view,
    validate_trajectory,
)
from pt1300_dynamics.control.jtc.pid import AntiWindup
from pt1300_dynamics.control.jtc.trajectory import LocalTrajectory, Trajectory
from pt1300_dynamics.core.interpolation import sample_quintic
from pt1300_dynamics.io import cdr

J3 = ['joint1', 'joint2', 'joint3']
J4 = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
MS = 1_000_000
S = 1_000_000_000
# JTC's test parameterisations: (command interfaces, state interfaces)
INTERFACE_SETS = [
    (['position'], ['position']),
    (['position'], ['position', 'velocity']),
    (['position'], ['position', 'velocity', 'acceleration']),
    (['position', 'velocity'], ['position']),
    (['position', 'velocity'], ['position', 'velocity']),
    (['position', 'velocity', 'acceleration'], ['position', 'velocity', 'acceleration']),
    (['velocity'], ['position', 'velocity']),
    (['effort'], ['position', 'velocity']),
    (['effort'], ['position', 'velocity', 'acceleration']),
    (['position', 'effort'], ['position', 'velocity']),
]


# --- building messages ------------------------------------------------------------------------
def _duration(ns):
    return SimpleNamespace(sec=int(ns // S), nanosec=int(ns % S))


def _point(positions=(), velocities=(), accelerations=(), effort=(), tfs_ns=0):
    return SimpleNamespace(
        positions=list(positions),
        velocities=list(velocities),
        accelerations=list(accelerations),
        effort=list(effort),
        time_from_start=_duration(tfs_ns),
    )


def _msg(names, points, stamp_ns=0):
    return SimpleNamespace(
        header=SimpleNamespace(stamp=_duration(stamp_ns), frame_id=''),
        joint_names=list(names),
        points=points,
    )


def _cdr_bytes(msg):
    """Serialized JointTrajectory (XCDR1 little endian, the layout of ros/cdr.py), any widths."""
    out = bytearray()

    def align(n):
        out.extend(b'\x00' * (-len(out) % n))

    def u32(v):
        align(4)
        out.extend(struct.pack('<I', v))

    def string(s):
        raw = s.encode() + b'\x00'
        u32(len(raw))
        out.extend(raw)

    out.extend(struct.pack('<iI', msg.header.stamp.sec, msg.header.stamp.nanosec))
    string(msg.header.frame_id)
    u32(len(msg.joint_names))
    for name in msg.joint_names:
        string(name)
    u32(len(msg.points))
    for p in msg.points:
        for attr in cdr.FIELDS:
            seq = [float(x) for x in getattr(p, attr)]
            u32(len(seq))
            if seq:
                align(8)
                out.extend(struct.pack(f'<{len(seq)}d', *seq))
        align(4)
        out.extend(struct.pack('<iI', p.time_from_start.sec, p.time_from_start.nanosec))
    return cdr.ENCAPSULATION + bytes(out)


def _both_views(msg):
    return trajectory_view(msg), cdr.parse_joint_trajectory(_cdr_bytes(msg))


def _config(ci=('effort',), si=('position', 'velocity'), joints=J3, **kw):
    return JtcConfig(joints, list(ci), list(si), **kw)


def _verdict(msg, config, now_ns=0, rules=JTC_RULES):
    got = [validate_trajectory(v, config, now_ns, rules) for v in _both_views(msg)]
    a, b = got
    assert (a is None) == (b is None)
    if a is not None:  # the message and its bytes: the same refusal, word for word
        assert (a.kind, str(a), a.point, a.jtc) == (b.kind, str(b), b.point, b.jtc)
    return a


def _good(n_names=3, **overrides):
    """JTC's invalid_message fixture: one point at 0.25 s with positions and velocities."""
    fields = dict(
        positions=[1.0, 2.0, 3.0][:n_names],
        velocities=[-1.0, -2.0, -3.0][:n_names],
        tfs_ns=250 * MS,
    )
    fields.update(overrides)
    return fields


# --- configuration ----------------------------------------------------------------------------
def test_config_defaults_are_jtcs_parameter_defaults():
    cfg = _config()
    assert cfg.allow_partial_joints_goal is False
    assert cfg.allow_nonzero_velocity_at_trajectory_end is False
    assert cfg.allow_integration_in_goal_trajectories is False
    assert cfg.interpolation_method == 'splines'
    assert cfg.open_loop_control is False and cfg.interpolate_from_desired_state is False
    assert cfg.set_last_command_interface_value_as_state_on_activation is True
    assert cfg.cmd_timeout == 0.0 and cfg.goal_time == 0.0
    assert cfg.stopped_velocity_tolerance == 0.01
    g = cfg.gains['joint1']
    assert (g.p, g.i, g.d, g.ff_velocity_scale) == (0.0, 0.0, 0.0, 0.0)
    assert g.i_clamp == math.inf and g.antiwindup_strategy == 'legacy'
    assert g.error_deadband == 0.0
    assert cfg.constraints['joint2'] == JointConstraints(0.0, 0.0)


@pytest.mark.parametrize(
    'ci, si',
    [
        # mirrors TrajectoryControllerTest.incorrect_initialization_using_interface_parameters
        ([], ['position']),
        (['bad_name'], ['position']),
        (['effort', 'velocity'], ['position', 'velocity']),
        (['effort', 'acceleration'], ['position', 'velocity']),
        (['effort', 'velocity', 'acceleration'], ['position', 'velocity']),
        (['velocity', 'acceleration'], ['position', 'velocity']),
        (['acceleration'], ['position', 'velocity']),
        (['position'], []),
        (['position'], ['effort']),
        (['position'], ['bad_name']),
        (['position'], ['velocity']),
        (['position'], ['velocity', 'acceleration']),
        (['position'], ['acceleration']),
        (['velocity'], ['position']),
        (['velocity'], ['velocity']),
        (['effort'], ['position']),
        (['effort'], ['velocity']),
        (['effort', 'position'], ['position']),
        (['effort', 'position'], ['velocity']),
        (['position', 'position'], ['position']),  # generate_parameter_library: unique
    ],
)
def test_config_refuses_the_interface_sets_jtc_refuses(ci, si):
    with pytest.raises(ConfigError):
        _config(ci, si)


@pytest.mark.parametrize('ci, si', INTERFACE_SETS)
def test_config_accepts_the_interface_sets_jtc_tests_run(ci, si):
    cfg = _config(ci, si)
    assert cfg.uses_pid == (ci in (['effort'], ['velocity']))


def test_config_refuses_empty_or_duplicate_joints_and_unknown_methods():
    for joints in ([], ['a', 'a']):
        with pytest.raises(ConfigError):
            _config(joints=joints)
    with pytest.raises(ConfigError, match='interpolation_method'):
        _config(interpolation_method='cubic')
    with pytest.raises(ConfigError, match='goal_time'):
        _config(goal_time=-1.0)
    with pytest.raises(ConfigError, match='update_rate'):
        _config(update_rate=0)


def test_cmd_timeout_applies_only_above_goal_time():
    # mirrors TrajectoryControllerTestParameterized.accept_correct_cmd_timeout
    assert _config(cmd_timeout=3.0, goal_time=2.0).effective_cmd_timeout == 3.0
    # mirrors TrajectoryControllerTestParameterized.decline_false_cmd_timeout
    assert _config(cmd_timeout=1.0, goal_time=2.0).effective_cmd_timeout == 0.0
    assert _config(cmd_timeout=0.0).effective_cmd_timeout == 0.0


def test_config_refuses_gains_control_toolbox_refuses_only_where_the_pid_runs():
    bad = [
        Gains(u_clamp_max=1.0, u_clamp_min=1.0),
        Gains(i_clamp_min=0.5),
        Gains(i_clamp_max=-0.5),
        Gains(antiwindup_strategy='back_calculation', tracking_time_constant=-1.0),
    ]
    for g in bad:
        with pytest.raises(ConfigError, match='gains.joint2'):
            _config(gains={'joint2': g})
        _config(['position'], ['position'], gains={'joint2': g})  # gains unused: configures
    with pytest.raises(ConfigError, match='antiwindup_strategy'):
        _config(gains={'joint1': Gains(antiwindup_strategy='clamp')})
    with pytest.raises(ConfigError, match='unknown joint'):
        _config(gains={'nope': Gains()})


def test_i_clamp_is_the_fallback_of_i_clamp_max_and_min():
    aw = Gains(i_clamp=2.0).antiwindup()
    assert (aw.i_min, aw.i_max) == (-2.0, 2.0)
    aw = Gains(i_clamp=2.0, i_clamp_max=3.0, i_clamp_min=-1.0).antiwindup()
    assert (aw.i_min, aw.i_max) == (-1.0, 3.0)


def test_config_from_parameters_reads_ros_names():
    cfg = JtcConfig.from_parameters(
        {
            'joints': J3,
            'command_interfaces': ['effort'],
            'state_interfaces': ['position', 'velocity'],
            'gains.joint1.p': 100.0,
            'gains.joint1.ff_velocity_scale': 1.0,
            'constraints.joint2.goal': 0.1,
            'constraints.goal_time': 0.5,
            'cmd_timeout': 1.0,
        }
    )
    assert cfg.gains['joint1'].p == 100.0 and cfg.gains['joint1'].ff_velocity_scale == 1.0
    assert cfg.gains['joint3'] == Gains()
    assert cfg.constraints['joint2'].goal == 0.1 and cfg.goal_time == 0.5
    with pytest.raises(ConfigError, match='speed_scaling'):
        JtcConfig.from_parameters({'joints': J3, 'speed_scaling.initial_scaling_factor': 0.5})


def test_update_period_is_truncated_to_integer_nanoseconds():
    assert _config(update_rate=1000).update_period_ns == 1_000_000
    assert _config(update_rate=300).update_period_ns == 3_333_333
    assert _config().update_period_ns == 10_000_000  # controller_manager's default 100 Hz


# --- rules: JTC's own invalid-message tests ----------------------------------------------------
@pytest.mark.parametrize('ci, si', INTERFACE_SETS)
def test_invalid_messages_are_refused_as_jtc_refuses_them(ci, si):
    # mirrors TrajectoryControllerTestParameterized.invalid_message (its fixture sets
    # allow_nonzero_velocity_at_trajectory_end: the good message ends moving)
    cfg = _config(ci, si, allow_nonzero_velocity_at_trajectory_end=True)
    now = 5 * S
    good = _msg(J3, [_point(**_good())])
    assert _verdict(good, cfg, now) is None
    cases = {
        'bad name': (_msg(['bad_name'], [_point(**_good())]), 'joint_names'),
        'empty': (_msg(J3, []), 'empty'),
        'no positions': (_msg(J3, [_point(**_good(positions=[]))]), 'array_length'),
        'too few positions': (_msg(J3, [_point(**_good(positions=[1.0, 2.0]))]), 'array_length'),
        'too many positions': (_msg(J3, [_point(**_good(positions=[1, 2, 3, 4]))]), 'array_length'),
        'too few velocities': (_msg(J3, [_point(**_good(velocities=[1, 2]))]), 'array_length'),
        'too few accelerations': (
            _msg(J3, [_point(**_good(accelerations=[1.0, 2.0]))]),
            'array_length',
        ),
        'not increasing': (_msg(J3, [_point(**_good()), _point(**_good())]), 'time'),
        'ends in the past': (_msg(J3, [_point(**_good())], stamp_ns=1), 'stale_stamp'),
    }
    for name, (msg, kind) in cases.items():
        got = _verdict(msg, cfg, now)
        assert got is not None and got.kind == kind, name
    effort = _msg(J3, [_point(**_good(effort=[1.0, 2.0, 3.0]))])
    got = _verdict(effort, cfg, now)
    if 'effort' in ci:
        assert got is None
    else:
        assert got.kind == 'effort_interface'
    future = _msg(J3, [_point(**_good(tfs_ns=10 * S))], stamp_ns=now)
    assert _verdict(future, cfg, now) is None


def test_nonzero_end_velocity_is_refused_by_default():
    # mirrors TrajectoryControllerTestParameterized.
    #   expect_invalid_when_message_with_nonzero_end_velocity_and_when_param_false
    cfg = _config()
    empty = _msg(J3, [])
    assert _verdict(empty, cfg).kind == 'empty'  # no throw on an empty message
    moving = _msg(J3, [_point(**_good())])
    got = _verdict(moving, cfg)
    assert got.kind == 'not_at_rest' and 'joint1' in str(got)


def test_end_at_rest_means_within_float32_epsilon():
    eps = float(np.finfo(np.float32).eps)
    cfg = _config()
    for v, ok in ((eps, True), (-eps, True), (1.01 * eps, False), (math.nan, True)):
        msg = _msg(J3, [_point(**_good(velocities=[0.0, v, 0.0]))])
        got = _verdict(msg, cfg)
        assert (got is None) == ok, v
    moving_earlier = _msg(J3, [_point(**_good()), _point(**_good(velocities=[0.0] * 3, tfs_ns=S))])
    assert _verdict(moving_earlier, cfg) is None  # only the last point must be at rest


def test_missing_positions_are_accepted_with_integration():
    # mirrors TrajectoryControllerTestParameterized.missing_positions_message_accepted
    cfg = _config(
        allow_integration_in_goal_trajectories=True, allow_nonzero_velocity_at_trajectory_end=True
    )
    good = dict(_good(), accelerations=[1.0, 2.0, 3.0])
    assert _verdict(_msg(J3, [_point(**good)]), cfg) is None
    ok = [dict(good, positions=[]), dict(good, positions=[], velocities=[])]
    for fields in ok:
        assert _verdict(_msg(J3, [_point(**fields)]), cfg) is None
    bad = [
        dict(good, positions=[], velocities=[], accelerations=[]),
        dict(good, positions=[1.0, 2.0]),
        dict(good, positions=[1.0, 2.0, 3.0, 4.0]),
        dict(good, velocities=[1.0]),
        dict(good, accelerations=[2.0]),
    ]
    for fields in bad:
        assert _verdict(_msg(J3, [_point(**fields)]), cfg).kind == 'array_length'


def test_partial_joint_list_is_refused_unless_allowed():
    # mirrors TrajectoryControllerTestParameterized.test_partial_joint_list_not_allowed
    msg = _msg(['joint2', 'joint1'], [_point([2.0, 1.0], [0.0, 0.0], tfs_ns=250 * MS)])
    got = _verdict(msg, _config())
    assert got.kind == 'joint_names' and "don't match the controller joints" in str(got)
    # mirrors TrajectoryControllerTestParameterized.test_partial_joint_list (accepted)
    assert _verdict(msg, _config(allow_partial_joints_goal=True)) is None


# --- rules: each refusal, and JTC's order ------------------------------------------------------
def test_every_jtc_rule_has_a_kind_the_node_counts():
    assert {r.kind for r in JTC_RULES + EXTRA_RULES} <= set(jtc.KINDS)
    assert all(r.jtc for r in JTC_RULES) and not any(r.jtc for r in EXTRA_RULES)
    assert [r.kind for r in JTC_RULES] == [
        'joint_names',
        'joint_names',
        'empty',
        'joint_names',
        'not_at_rest',
        'time',
        'stale_stamp',
        'time',
        'array_length',
        'effort_interface',
    ]


def test_empty_joint_names_refusal_depends_on_partial_goals():
    msg = _msg([], [_point(tfs_ns=S)])
    assert "don't match" in str(_verdict(msg, _config()))  # the partial check comes first
    got = _verdict(msg, _config(allow_partial_joints_goal=True))
    assert got.kind == 'joint_names' and 'Empty joint names' in str(got)


def test_stale_stamp_is_strictly_before_now_and_never_for_a_zero_stamp():
    cfg = _config()
    now = 100 * S
    at_rest = dict(positions=[0.0] * 3, tfs_ns=2 * S)
    ends_now = _msg(J3, [_point(**at_rest)], stamp_ns=now - 2 * S)
    assert _verdict(ends_now, cfg, now) is None
    ends_before = _msg(J3, [_point(**at_rest)], stamp_ns=now - 2 * S - 1)
    assert _verdict(ends_before, cfg, now).kind == 'stale_stamp'
    assert _verdict(_msg(J3, [_point(**at_rest)]), cfg, 10**18) is None


def test_negative_stamp_is_refused_where_rclcpp_time_throws():
    msg = _msg(J3, [_point([0.0] * 3, tfs_ns=S)])
    msg.header.stamp.sec = -1
    got = _verdict(msg, _config())
    assert got.kind == 'time' and 'negative' in str(got)


def test_rules_refuse_the_first_faulty_point_then_in_jtcs_order_within_it():
    cfg = _config(allow_nonzero_velocity_at_trajectory_end=True)
    p = dict(positions=[0.0] * 3)
    msg = _msg(
        J3, [_point(**p, tfs_ns=S), _point(positions=[0.0], tfs_ns=2 * S), _point(**p, tfs_ns=S)]
    )
    got = _verdict(msg, cfg)
    assert (got.kind, got.point) == ('array_length', 1)  # before point 2's time fault
    msg = _msg(J3, [_point(**p, tfs_ns=S), _point(positions=[0.0], tfs_ns=S)])
    got = _verdict(msg, cfg)
    assert (got.kind, got.point) == ('time', 1)  # within a point, the time check first
    msg = _msg(J3, [_point(**p, tfs_ns=S), _point(**p, effort=[1.0] * 3, tfs_ns=0)])
    got = _verdict(msg, _config(['position'], ['position']))
    assert (got.kind, got.point) == ('time', 1)
    # the end-velocity check comes before any per-point length check
    msg = _msg(J3, [_point(positions=[0.0], velocities=[1.0, 0.0, 0.0], tfs_ns=S)])
    assert _verdict(msg, _config()).kind == 'not_at_rest'


def test_velocities_longer_than_the_names_refused_where_jtc_throws():
    msg = _msg(J3, [_point([0.0] * 3, [0.0, 0.0, 0.0, 1.0], tfs_ns=S)])
    got = _verdict(msg, _config())
    assert got.kind == 'not_at_rest' and 'throws' in str(got)


def test_extra_rules_refuse_what_jtc_accepts_but_executes_badly():
    cfg = _config(['position', 'effort'], ['position', 'velocity'])
    rules = JTC_RULES + EXTRA_RULES
    dup = _msg(['joint1', 'joint1', 'joint2'], [_point([0.0] * 3, tfs_ns=S)])
    assert _verdict(dup, cfg) is None
    got = _verdict(dup, cfg, rules=rules)
    assert got.kind == 'joint_names' and not got.jtc
    short_effort = _msg(J3, [_point([0.0] * 3, effort=[1.0], tfs_ns=S)])
    assert _verdict(short_effort, cfg) is None
    assert _verdict(short_effort, cfg, rules=rules).kind == 'array_length'
    acc_only = _msg(J3, [_point([0.0] * 3, accelerations=[0.0] * 3, tfs_ns=S)])
    assert _verdict(acc_only, cfg) is None
    got = _verdict(acc_only, cfg, rules=rules)
    assert (got.kind, got.point) == ('array_length', 0)


def test_a_node_rule_appended_to_the_table_runs_after_jtcs():
    def finite(traj, config, now_ns):
        q = traj.field(0)
        return None if np.all(np.isfinite(q)) else 'positions have NaN or inf'

    rules = JTC_RULES + (jtc.Rule('not_finite', 'finite positions', finite, jtc=False),)
    cfg = _config()
    nan = _msg(J3, [_point([0.0, math.nan, 0.0], tfs_ns=S)])
    assert _verdict(nan, cfg) is None  # JTC executes NaN
    assert _verdict(nan, cfg, rules=rules).kind == 'not_finite'
    assert _verdict(_msg(J3, []), cfg, rules=rules).kind == 'empty'


def test_cdr_bytes_and_message_objects_get_identical_verdicts():
    rng = np.random.default_rng(7)
    configs = [
        _config(),
        _config(['position'], ['position'], allow_partial_joints_goal=True),
        _config(
            allow_integration_in_goal_trajectories=True,
            allow_nonzero_velocity_at_trajectory_end=True,
        ),
    ]
    kinds = set()
    for _trial in range(300):
        names = list(rng.permutation(J3 + ['bad'])[: rng.integers(0, 5)])
        n = int(rng.integers(0, 5))
        points = []
        t = 0
        for _ in range(n):
            t += int(rng.choice([-S, 0, 10 * MS, S]))
            width = [int(rng.choice([0, len(names), len(names), 1])) for _ in range(4)]
            values = [rng.choice([0.0, 1e-9, 0.5, math.nan], size=w).tolist() for w in width]
            points.append(_point(*values, tfs_ns=max(t, 0)))
        stamp = int(rng.choice([0, 1, 50 * S]))
        msg = _msg(names, points, stamp_ns=stamp)
        for cfg in configs:
            got = _verdict(msg, cfg, now_ns=10 * S, rules=JTC_RULES + EXTRA_RULES)
            kinds.add(None if got is None else got.kind)
    assert kinds >= set(jtc.KINDS) | {None}


# --- partial goals and joint order --------------------------------------------------------------
def test_partial_goal_fills_missing_joints_with_positions_and_zero_rates():
    # mirrors TrajectoryControllerTestParameterized.test_partial_joint_list and
    # ...test_trajectory_replace
    msg = _msg(
        ['joint2', 'joint1'],
        [
            _point([2.0, 1.0], [0.5, 0.25], [0.1, 0.2], [4.0, 5.0], 250 * MS),
            _point([2.5, 1.5], tfs_ns=S),
        ],
    )
    for view in _both_views(msg):
        local = fill_partial_goal(view, J3, [7.0, 8.0, 9.0])
        np.testing.assert_array_equal(local.positions, [[1.0, 2.0, 9.0], [1.5, 2.5, 9.0]])
        np.testing.assert_array_equal(local.velocities, [[0.25, 0.5, 0.0], [0.0, 0.0, 0.0]])
        np.testing.assert_array_equal(local.accelerations[0], [0.2, 0.1, 0.0])
        np.testing.assert_array_equal(local.effort[0], [5.0, 4.0, 0.0])
        # the second point had only positions: its other fields stay empty
        np.testing.assert_array_equal(local.has, [[True] * 4, [True, False, False, False]])
        np.testing.assert_array_equal(local.tfs_ns, [250 * MS, S])


def test_jumbled_joint_order_is_sorted_to_the_local_order():
    # mirrors TrajectoryControllerTestParameterized.test_jumbled_joint_order
    jumble = [1, 2, 0]
    positions, effort = [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]
    msg = _msg(
        [J3[j] for j in jumble],
        [
            _point(
                [positions[j] for j in jumble], effort=[effort[j] for j in jumble], tfs_ns=250 * MS
            )
        ],
    )
    local = fill_partial_goal(trajectory_view(msg), J3, [0.0] * 3)
    np.testing.assert_array_equal(local.positions[0], positions)
    np.testing.assert_array_equal(local.effort[0], effort)


def test_partial_goal_refuses_what_jtc_cannot_fill():
    msg = _msg(['joint2'], [_point([2.0], tfs_ns=S)])
    with pytest.raises(ValueError, match='fill'):
        fill_partial_goal(trajectory_view(msg), J3, [math.nan, 0.0, 0.0])
    local = fill_partial_goal(
        trajectory_view(_msg(['joint2'], [_point(velocities=[1.0], tfs_ns=S)])), J3, [math.nan] * 3
    )
    assert not local.has[0, 0]  # no positions in the point: nothing to fill
    with pytest.raises(ValueError, match='duplicate'):
        fill_partial_goal(
            trajectory_view(_msg(['joint2', 'joint2'], [_point([1.0, 2.0], tfs_ns=S)])),
            J3,
            [0.0] * 3,
        )


# --- sampling: moved from test_interpolation.py ------------------------------------------------
def _knots(seed, n=5):
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.3, n - 1)])
    return (np.round(t, 9), *(rng.normal(size=(n, 4)) for _ in range(4)))


@pytest.mark.parametrize('fields', ['q', 'q_qd', 'q_qd_qdd'])
def test_jtc_sample_passes_through_its_points(fields):
    t, q, qd, qdd, effort = _knots(1)
    qd = qd if 'qd' in fields else None
    qdd = qdd if 'qdd' in fields else None
    got = jtc_sample(t, q, qd, qdd, effort, t)
    np.testing.assert_allclose(got.q, q, atol=1e-12)
    np.testing.assert_allclose(got.effort, effort, atol=1e-12)
    if qd is not None:
        np.testing.assert_allclose(got.qd, qd, atol=1e-11)
    if qdd is not None:
        np.testing.assert_allclose(got.qdd, qdd, atol=1e-9)


def test_jtc_sample_reproduces_polynomials_of_its_degree():
    """Quintic with accelerations, cubic with velocities only: exact on such polynomials."""
    rng = np.random.default_rng(2)
    t = np.array([0.0, 0.15, 0.2, 0.45, 0.5])
    at = np.round(rng.uniform(0.0, 0.5, 50), 9)  # on JTC's nanosecond clock
    for degree, with_acc in ((5, True), (3, False)):
        c = rng.normal(size=(degree + 1, 4))
        poly = [np.polynomial.polynomial.polyval(x, c).T for x in (t, at)]
        dc = np.polynomial.polynomial.polyder(c)
        vel = [np.polynomial.polynomial.polyval(x, dc).T for x in (t, at)]
        ddc = np.polynomial.polynomial.polyder(c, 2)
        acc = [np.polynomial.polynomial.polyval(x, ddc).T for x in (t, at)]
        got = jtc_sample(t, poly[0], vel[0], acc[0] if with_acc else None, None, at)
        np.testing.assert_allclose(got.q, poly[1], atol=1e-10)
        np.testing.assert_allclose(got.qd, vel[1], atol=1e-9)
        np.testing.assert_allclose(got.qdd, acc[1], atol=1e-7)
        np.testing.assert_array_equal(got.effort, 0.0)  # no effort in the points


def test_jtc_sample_effort_and_positions_only_are_linear_between_points():
    t, q, qd, qdd, effort = _knots(3)
    s = np.linspace(0.0, 1.0, 8)[:-1]
    at = np.round(t[1] + s * (t[2] - t[1]), 9)
    s = (at - t[1]) / (t[2] - t[1])
    got = jtc_sample(t, q, None, None, effort, at)
    np.testing.assert_allclose(
        got.effort, effort[1] + s[:, None] * (effort[2] - effort[1]), atol=1e-12
    )
    np.testing.assert_allclose(got.q, q[1] + s[:, None] * (q[2] - q[1]), atol=1e-12)
    np.testing.assert_allclose(got.qd, np.tile((q[2] - q[1]) / (t[2] - t[1]), (7, 1)), rtol=1e-12)
    np.testing.assert_array_equal(got.qdd, 0.0)
    # the quintic's effort is the same straight line: effort does not follow q's spline
    np.testing.assert_allclose(jtc_sample(t, q, qd, qdd, effort, at).effort, got.effort, atol=1e-12)


def test_jtc_sample_holds_the_last_point_and_starts_from_the_controller_state():
    t, q, qd, qdd, effort = _knots(4)
    t = t + 0.5
    after = jtc_sample(t, q, qd, None, effort, [t[-1], t[-1] + 1.0])
    np.testing.assert_array_equal(after.q, [q[-1]] * 2)
    np.testing.assert_array_equal(after.qdd, 0.0)  # not in the points: zero
    q0 = np.array([0.1, 1.2, -0.5, 0.0])
    mid = 0.5 * t[0]
    got = jtc_sample(t, q, qd, qdd, effort, [0.0, mid], before=(0.0, q0, None, None, None))
    np.testing.assert_allclose(got.q[0], q0)
    np.testing.assert_allclose(got.effort[1], 0.5 * effort[0])  # from zero effort
    # the segment from rest: the quintic with zero rates at the start
    ref = sample_quintic(
        np.array([0.0, t[0]]),
        np.stack([q0, q[0]]),
        np.stack([np.zeros(4), qd[0]]),
        np.stack([np.zeros(4), qdd[0]]),
        mid,
    )
    np.testing.assert_allclose(got.q[1], ref[0], atol=1e-12)
    with pytest.raises(ValueError, match='before the first point'):
        jtc_sample(t, q, qd, qdd, effort, [0.0])
    with pytest.raises(ValueError, match='no sample'):
        jtc_sample(t, q, qd, qdd, effort, [0.0], before=(0.1, q0, None, None, None))


def _hermite_inverse(d):
    """Power coefficients of the degree ``2d - 1`` polynomial on s in [0, 1] from derivatives.

    Returns ``A^-1`` where ``A`` maps coefficients ``c_k`` to the derivatives 0 .. d-1 at
    ``s = 0`` (rows 0 .. d-1) and at ``s = 1`` (rows d .. 2d-1).
    """
    k = np.arange(2 * d)
    a = np.zeros((2 * d, 2 * d))
    for r in range(d):
        falling = np.array([math.perm(int(j), r) for j in k], dtype=float)  # k! / (k - r)!
        a[r, r] = falling[r]
        a[d + r] = falling
    return np.linalg.inv(a)


def _hermite(ends, i, h, s):
    """Position, velocity, acceleration of the Hermite segments ``i`` at normalised ``s``."""
    d = len(ends)
    # derivative r in normalised time is h^r times the derivative in time
    cond = [x[i] * h**r for r, x in enumerate(ends)] + [x[i + 1] * h**r for r, x in enumerate(ends)]
    coef = np.einsum('kj,jmc->kmc', _hermite_inverse(d), np.stack(cond))  # (2d, m, 4)
    k = np.arange(2 * d)[:, None, None]
    power = s[None] ** k  # (2d, m, 1)
    pos = np.sum(coef * power, axis=0)
    vel = np.sum(k[1:] * coef[1:] * power[:-1], axis=0)
    acc = np.sum(k[2:] * (k[2:] - 1) * coef[2:] * power[:-2], axis=0)  # 0 for a line
    return pos, vel / h, acc / (h * h)


@pytest.mark.parametrize('fields', ['q', 'q_qd', 'q_qd_qdd'])
def test_jtc_sample_equals_hermite_segments_solved_from_their_end_conditions(fields):
    """The port's closed-form coefficients against the Hermite system solved numerically."""
    t, q, qd, qdd, effort = _knots(5, n=7)
    rates = {'q': [], 'q_qd': [qd], 'q_qd_qdd': [qd, qdd]}[fields]
    at = np.round(np.linspace(t[0], t[-1], 301)[:-1], 9)
    got = jtc_sample(t, q, *(rates + [None] * (2 - len(rates))), effort, at)
    i = np.clip(np.searchsorted(t, at, side='right') - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = (at - t[i])[:, None] / h
    pos, vel, acc = _hermite([q] + rates, i, h, s)
    np.testing.assert_allclose(got.q, pos, atol=1e-11)
    np.testing.assert_allclose(got.qd, vel, atol=1e-9)
    np.testing.assert_allclose(got.qdd, acc, atol=1e-7)


# --- sampling: JTC's trajectory tests -----------------------------------------------------------
def _local(tfs_s, positions=None, velocities=None, accelerations=None, effort=None, stamp_ns=0):
    """A one-joint LocalTrajectory; a field given as a list with None entries: absent there."""
    n = len(tfs_s)
    fields, has = [], np.zeros((n, 4), dtype=bool)
    for k, x in enumerate((positions, velocities, accelerations, effort)):
        col = np.zeros((n, 1))
        for i in range(n):
            if x is not None and x[i] is not None:
                col[i, 0] = x[i]
                has[i, k] = True
        fields.append(col)
    tfs = np.array([round(s * S) for s in tfs_s], dtype=np.int64)
    return LocalTrajectory(stamp_ns, tfs, *fields, has)


def _one(sampled):
    return [float(x[0, 0]) for x in sampled[:4]]


def test_positions_only_sample_linearly_from_the_state_before():
    # mirrors TestTrajectory.sample_trajectory_positions
    now = 7 * S
    traj = Trajectory(_local([1.0, 2.0, 3.0], positions=[1.0, 2.0, 3.0]))
    traj.set_point_before(now, Point(np.array([0.0])))
    got = traj.sample(now)
    assert (got.start[0], got.end[0]) == (0, 0)
    assert _one(got)[:3] == pytest.approx([0.0, 1.0, 0.0])
    assert not traj.sample(now - S // 2).valid[0]
    checks = [
        (0.5, 0, 0, 0.5),
        (1.0, 0, 1, 1.0),
        (1.5, 0, 1, 1.5),
        (2.5, 1, 2, 2.5),
        (3.0, 2, 3, 3.0),
        (3.125, 2, 3, 3.0),
        (30.0, 2, 3, 3.0),
    ]
    for dt, start, end, pos in checks:
        got = traj.sample(now + round(dt * S))
        assert (int(got.start[0]), int(got.end[0])) == (start, end), dt
        assert float(got.positions[0, 0]) == pytest.approx(pos, abs=1e-12)


def test_velocities_without_end_accelerations_sample_a_cubic():
    # mirrors TestTrajectory.interpolation_pos_vel: x^3 - 2x, the end's acceleration ignored
    traj = Trajectory(_local([1.0, 3.0], [0.0, 4.0], [-2.0, 10.0], [None, 0.0]), start_ns=0)
    traj.set_point_before(0, Point(np.array([0.0])))
    start = traj.sample(1 * S)
    assert _one(start)[:3] == pytest.approx([0.0, -2.0, 0.0], abs=1e-12)
    mid = traj.sample(S + round(math.sqrt(2.0) * S))
    assert _one(mid)[:3] == pytest.approx([0.0, 4.0, 6.0 * math.sqrt(2.0)], abs=1e-8)
    # just before the end (at the end JTC's sample is the last point itself)
    end = traj.sample(3 * S - 1)
    assert _one(end)[:3] == pytest.approx([4.0, 10.0, 12.0], abs=1e-7)


def test_velocities_and_accelerations_sample_a_quintic():
    # mirrors TestTrajectory.interpolation_pos_vel_accel: x(x-1)(x-2)(x-3)(x-4)
    traj = Trajectory(_local([1.0, 3.0], [0.0, 0.0], [24.0, 4.0], [-100.0, 0.0]), start_ns=0)
    traj.set_point_before(0, Point(np.array([0.0])))
    assert _one(traj.sample(S))[:3] == pytest.approx([0.0, 24.0, -100.0], abs=1e-9)
    assert _one(traj.sample(2 * S))[:3] == pytest.approx([0.0, -6.0, 10.0], abs=1e-9)
    assert _one(traj.sample(3 * S))[:3] == pytest.approx([0.0, 4.0, 0.0], abs=1e-9)


def test_velocities_only_integrate_positions_from_the_state_before():
    # mirrors TestTrajectory.sample_trajectory_velocity_with_interpolation_strange_without_vel
    now = 3 * S
    traj = Trajectory(_local([1.0, 2.0, 3.0], velocities=[1.0, 2.0, 1.0]))
    traj.set_point_before(now, Point(np.array([0.0])))
    assert _one(traj.sample(now))[:3] == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    half = 0.0 + (0.0 + (1.0 / 2 - 0.0) / 2) * 0.5
    assert _one(traj.sample(now + S // 2))[:3] == pytest.approx([half, 0.5, 1.0], abs=1e-12)
    assert _one(traj.sample(now + S))[:3] == pytest.approx([0.5, 1.0, 1.0], abs=1e-12)


def test_a_state_without_rates_starts_at_the_trajectorys_degree():
    # mirrors TestTrajectory.fill_point_before_with_same_degree_as_traj
    now = 3 * S
    traj = Trajectory(_local([1.0, 2.0], [1.0, 2.0], [0.0, 0.0], [0.0, 0.0]))
    traj.set_point_before(now, Point(np.array([0.0])))
    assert _one(traj.sample(now))[:3] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    # the quintic from (0, 0, 0) to (1, 0, 0) over 1 s at its middle (a cubic: velocity 1.5)
    mid = _one(traj.sample(now + S // 2))
    assert mid[:3] == pytest.approx([0.5, 1.875, 0.0], abs=1e-12)


def test_no_interpolation_forwards_the_segments_end_point():
    # mirrors TestTrajectory.skip_interpolation (empty rates read as 0 here)
    now = 3 * S
    traj = Trajectory(_local([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]), interpolation_method='none')
    traj.set_point_before(now, Point(np.array([0.0])))
    for dt, pos in (
        (0.0, 0.0),
        (0.5, 0.0),
        (1.0, 2.0),
        (1.5, 2.0),
        (2.5, 3.0),
        (3.0, 3.0),
        (3.125, 3.0),
    ):
        got = traj.sample(now + round(dt * S))
        assert float(got.positions[0, 0]) == pos, dt
        assert float(got.velocities[0, 0]) == 0.0


def test_accelerations_without_velocities_sample_positions_zero_as_jtc_does():
    traj = Trajectory(_local([1.0, 2.0], [1.0, 2.0], None, [0.5, 0.5], [1.0, 3.0]), start_ns=0)
    traj.set_point_before(0, Point(np.array([0.7]), np.array([0.0])))
    for at in (S // 2, S + S // 2):
        pos, vel, acc, eff = _one(traj.sample(at))
        assert (pos, vel, acc) == (0.0, 0.0, 0.0)
    assert _one(traj.sample(S + S // 2))[3] == pytest.approx(2.0)  # effort still interpolated
    assert _one(traj.sample(2 * S))[0] == 2.0  # the last point itself


def test_mixed_fields_choose_each_segments_degree_by_both_ends():
    traj = Trajectory(_local([1.0, 2.0, 3.0], [1.0, 2.0, 4.0], [0.0, None, 0.0]), start_ns=0)
    traj.set_point_before(0, Point(np.array([1.0])))
    mid = _one(traj.sample(S + S // 2))  # point 0 has a velocity, point 1 none: linear
    assert mid[:3] == pytest.approx([1.5, 1.0, 0.0])


def test_a_zero_stamp_starts_at_the_first_sample_and_a_stamp_at_itself():
    local = _local([0.5, 1.0], [1.0, 2.0])
    traj = Trajectory(local)
    traj.set_point_before(4 * S, Point(np.array([0.0])))
    traj.sample(4 * S + 3 * MS)
    assert traj.start_ns == 4 * S + 3 * MS
    traj = Trajectory(local._replace(stamp_ns=9 * S))
    traj.set_point_before(4 * S, Point(np.array([0.0])))
    got = traj.sample([4 * S, 9 * S + S // 2])
    assert traj.start_ns == 9 * S
    assert float(got.positions[1, 0]) == 1.0


# --- PID -----------------------------------------------------------------------------------------
def test_pid_legacy_integrates_forward_and_clamps_the_integral():
    pid = Pid(2.0, 10.0, 0.5, antiwindup=AntiWindup('legacy', -0.3, 0.3))
    cmd = pid.compute_command(0.1, -1.0, 0.01)
    assert cmd == pytest.approx(2.0 * 0.1 + 10.0 * 0.01 * 0.1 + 0.5 * -1.0)
    total = 10.0 * 0.01 * 0.1
    for _ in range(100):
        cmd = pid.compute_command(0.1, 0.0, 0.01)
        total = min(total + 10.0 * 0.01 * 0.1, 0.3)
    assert pid.i_term == pytest.approx(0.3) and cmd == pytest.approx(0.2 + total)
    assert pid.compute_command(5.0, 0.0, 0.0) == cmd  # dt 0: the last command, nothing updated
    with pytest.raises(ValueError):
        pid.compute_command(0.1, 0.0, -0.01)
    assert math.isnan(pid.compute_command(math.nan, 0.0, 0.01))
    pid.reset()
    assert pid.i_term == 0.0


def test_pid_output_clamp_bounds_the_pid_term_and_back_calculation_unwinds():
    aw = AntiWindup('back_calculation')
    pid = Pid(1.0, 4.0, 0.0, u_max=1.0, u_min=-1.0, antiwindup=aw)
    assert pid.antiwindup.tracking_time_constant == pytest.approx(1.0 / 4.0)  # p / i
    assert pid.compute_command(3.0, 0.0, 0.01) == 1.0
    # i_term += dt * (i e + (u - u_unsat) / tc) = 0.01 * (12 + (1 - 3) * 4)
    assert pid.i_term == pytest.approx(0.01 * (12.0 - 8.0))
    assert Pid(1.0, 4.0, 9.0, antiwindup=aw).antiwindup.tracking_time_constant == 1.5
    ci = Pid(1.0, 4.0, 0.0, u_max=1.0, u_min=-1.0, antiwindup=AntiWindup('conditional_integration'))
    ci.compute_command(3.0, 0.0, 0.01)
    assert ci.i_term == 0.0  # saturated and the error pushes further: no integration
    ci.compute_command(0.1, 0.0, 0.01)
    assert ci.i_term == pytest.approx(0.004)
    with pytest.raises(ValueError):
        Pid(1.0, 0.0, 0.0, u_max=0.0, u_min=0.0)


def test_pid_error_deadband_stops_integration():
    pid = Pid(0.0, 1.0, 0.0, antiwindup=AntiWindup('none', error_deadband=0.05))
    pid.compute_command(0.04, 0.0, 1.0)
    assert pid.i_term == 0.0
    pid.compute_command(0.06, 0.0, 1.0)
    assert pid.i_term == pytest.approx(0.06)


# --- the control law ----------------------------------------------------------------------------
def _cubic(p0, v0, p1, v1, h, tau):
    """Cubic Hermite by its basis functions: position, velocity, acceleration at tau in [0, h]."""
    s = tau / h
    h00, h10, h01, h11 = (
        2 * s**3 - 3 * s**2 + 1,
        s**3 - 2 * s**2 + s,
        -2 * s**3 + 3 * s**2,
        s**3 - s**2,
    )
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    pos = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    vel = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h
    acc = (a00 * p0 + a10 * h * v0 + a01 * p1 + a11 * h * v1) / h**2
    return pos, vel, acc


def _active(cfg, q0=None, qd0=None, now=0):
    c = JointTrajectoryController(cfg)
    q0 = np.zeros(cfg.dof) if q0 is None else np.asarray(q0, float)
    qd0 = np.zeros(cfg.dof) if qd0 is None else np.asarray(qd0, float)
    c.on_activate(now, q0, qd0)
    c.update(now + MS, MS, q0, qd0)  # the hold taken up
    return c


def test_effort_law_on_one_joint_equals_a_hand_computation():
    """ff * v(t + dt) + effort(t + dt) + PID(e(t), e_dot(t)) on a cubic, updating every 1 ms."""
    g = Gains(p=400.0, i=30.0, d=25.0, ff_velocity_scale=0.7)
    cfg = JtcConfig(['j'], ['effort'], ['position', 'velocity'], gains={'j': g}, update_rate=1000)
    c = _active(cfg)
    tp, qp, vp, ep = [0.1, 0.3], [0.5, 0.8], [1.0, 0.0], [2.0, -1.0]
    msg = _msg(
        ['j'], [_point([qp[k]], [vp[k]], effort=[ep[k]], tfs_ns=round(tp[k] * S)) for k in range(2)]
    )
    assert c.receive(trajectory_view(msg), 2 * MS) is None

    def measured(t):
        return 0.3 * math.sin(7.0 * t), 2.1 * math.cos(7.0 * t)

    start = 3 * MS  # the first update after receipt: zero stamp
    q_b, qd_b = measured(start / S)
    e_b = c.command.effort[0]  # the effort command before: JTC's "effort state"

    def desired(t_ns):
        tau = (t_ns - start) / S
        if tau < tp[0]:  # from the state at the first update to the first point
            pos, vel, _ = _cubic(q_b, qd_b, qp[0], vp[0], tp[0], tau)
            return pos, vel, e_b + tau / tp[0] * (ep[0] - e_b)
        if tau >= tp[1]:
            return qp[1], vp[1], ep[1]
        pos, vel, _ = _cubic(qp[0], vp[0], qp[1], vp[1], tp[1] - tp[0], tau - tp[0])
        return pos, vel, ep[0] + (tau - tp[0]) / (tp[1] - tp[0]) * (ep[1] - ep[0])

    i_term = 0.0
    for k in range(400):
        t = start + k * MS
        q, qd = measured(t / S)
        got = c.update(t, MS, [q], [qd]).effort[0]
        pos, vel, _ = desired(t)
        _, v_next, e_next = desired(t + MS)
        err, err_dot = pos - q, vel - qd
        i_term += 30.0 * 1e-3 * err
        want = 0.7 * v_next + e_next + 400.0 * err + i_term + 25.0 * err_dot
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12), k


def test_effort_law_on_four_joints_uses_each_joints_gains():
    gains = {
        j: Gains(p=100.0 * (k + 1), d=3.0 * k, ff_velocity_scale=0.5 * k) for k, j in enumerate(J4)
    }
    cfg = JtcConfig(J4, ['effort'], ['position', 'velocity'], gains=gains, update_rate=500)
    dt = cfg.update_period_ns
    q0 = np.array([0.1, -0.2, 0.3, 0.0])
    c = _active(cfg, q0)
    rng = np.random.default_rng(3)
    t = np.array([0.2, 0.4, 0.6])
    q, qd, qdd, eff = (rng.normal(size=(3, 4)) for _ in range(4))
    qd[-1] = 0.0
    msg = _msg(
        J4, [_point(q[i], qd[i], qdd[i], eff[i], round(t[i] * S)) for i in range(3)], stamp_ns=S
    )
    assert c.receive(trajectory_view(msg), 10 * MS) is None
    first = 12 * MS
    e_b = c.command.effort.copy()
    tt = np.r_[(first - S) / S, t]  # the stamp is the start; the state before at the first update
    qq = np.vstack([q0, q])
    vv = np.vstack([np.full(4, 0.02), qd])  # the velocity measured at the first update
    aa = np.vstack([np.zeros(4), qdd])  # no acceleration state: zeros of the quintic's degree
    ee = np.vstack([e_b, eff])
    p = np.array([gains[j].p for j in J4])
    d = np.array([gains[j].d for j in J4])
    ff = np.array([gains[j].ff_velocity_scale for j in J4])
    for k in range(450):
        now = first + k * dt
        meas_q = q0 + 0.01 * k / 450
        meas_qd = np.full(4, 0.02)
        got = c.update(now, dt, meas_q, meas_qd).effort
        tau, tau_next = (now - S) / S, (now + dt - S) / S
        pos, vel, _ = sample_quintic(tt, qq, vv, aa, np.array([tau, tau_next]))
        e_next = np.array([np.interp(tau_next, tt, ee[:, j]) for j in range(4)])
        want = ff * vel[1] + e_next + p * (pos[0] - meas_q) + d * (vel[0] - meas_qd)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_activation_holds_the_measured_position_with_effort_zero_plus_pid():
    # mirrors TrajectoryControllerTestParameterized.hold_on_startup
    cfg = _config(gains={j: Gains(p=50.0, d=2.0) for j in J3}, update_rate=1000)
    c = JointTrajectoryController(cfg)
    q0 = np.array([1.1, 2.1, 3.1])
    c.on_activate(0, q0, np.zeros(3))
    sag = q0 - 0.01
    got = c.update(MS, MS, sag, np.full(3, -0.1)).effort
    np.testing.assert_allclose(got, 50.0 * 0.01 + 2.0 * 0.1)
    np.testing.assert_array_equal(c.desired.positions, q0)
    for cmd, si in ((['position'], ['position']), (['position', 'velocity'], ['position'])):
        c = JointTrajectoryController(_config(cmd, si))
        c.on_activate(0, q0)
        got = c.update(MS, MS, q0 + 1.0)
        np.testing.assert_array_equal(got.positions, q0)
        if got.velocities is not None:
            np.testing.assert_array_equal(got.velocities, 0.0)


def test_activation_holds_a_finite_position_command_instead_of_the_state():
    q0, cmd = np.array([1.1, 2.1, 3.1]), np.array([1.0, 2.0, 3.0])
    c = JointTrajectoryController(_config(['position'], ['position']))
    c.on_activate(0, q0, command=Point(cmd))
    np.testing.assert_array_equal(c.update(MS, MS, q0).positions, cmd)
    cfg = _config(
        ['position'], ['position'], set_last_command_interface_value_as_state_on_activation=False
    )
    c = JointTrajectoryController(cfg)
    c.on_activate(0, q0, command=Point(cmd))
    np.testing.assert_array_equal(c.update(MS, MS, q0).positions, q0)
    c = JointTrajectoryController(_config(['position'], ['position']))
    c.on_activate(0, q0, command=Point(np.array([1.0, math.nan, 3.0])))  # not all finite
    np.testing.assert_array_equal(c.update(MS, MS, q0).positions, q0)


def _run(c, t0, t1, q, qd=None, dt=MS):
    out = None
    for t in range(t0, t1 + 1, dt):
        out = c.update(t, dt, q, qd)
    return out


def test_after_the_last_point_jtc_commands_that_point_effort_included_for_ever():
    # mirrors TrajectoryControllerTestParameterized.no_timeout (cmd_timeout 0)
    cfg = _config(gains={j: Gains(p=10.0) for j in J3}, update_rate=1000)
    c = _active(cfg)
    end = [0.3, 0.2, 0.1]
    msg = _msg(
        J3,
        [
            _point([0.1] * 3, tfs_ns=100 * MS),
            _point(end, [0.0] * 3, effort=[5.0, 6.0, 7.0], tfs_ns=200 * MS),
        ],
    )
    assert c.receive(trajectory_view(msg), 2 * MS) is None
    q = np.array([0.29, 0.2, 0.1])
    _run(c, 3 * MS, 400 * MS, q, np.zeros(3))
    got = c.update(1000 * S, 1000 * S - 400 * MS, q, np.zeros(3))  # much later
    np.testing.assert_allclose(got.effort, np.array([5.0, 6.0, 7.0]) + 10.0 * (np.array(end) - q))
    assert not c.holding
    np.testing.assert_array_equal(c.desired.positions, end)


def test_cmd_timeout_holds_the_measured_position_with_effort_zero():
    # mirrors TrajectoryControllerTestParameterized.timeout
    cfg = _config(gains={j: Gains(p=10.0) for j in J3}, update_rate=1000, cmd_timeout=0.1)
    c = _active(cfg)
    msg = _msg(J3, [_point([0.3] * 3, [0.0] * 3, effort=[5.0] * 3, tfs_ns=100 * MS)])
    c.receive(trajectory_view(msg), 2 * MS)
    q = np.array([0.25, 0.3, 0.35])
    _run(c, 3 * MS, 200 * MS, q, np.zeros(3))
    assert not c.holding  # 100 ms after the last point: not yet
    got = _run(c, 201 * MS, 205 * MS, q, np.zeros(3))
    assert c.holding
    np.testing.assert_array_equal(c.desired.positions, q)  # the measured position is held
    np.testing.assert_allclose(got.effort, 0.0)  # effort 0 + PID of a zero error
    got = c.update(206 * MS, MS, q - 0.01, np.zeros(3)).effort
    np.testing.assert_allclose(got, 10.0 * 0.01)
    for cmd, si in ((['position'], ['position']), (['position', 'velocity'], ['position'])):
        c = _active(_config(cmd, si, update_rate=1000, cmd_timeout=0.1))
        c.receive(trajectory_view(_msg(J3, [_point([0.3] * 3, tfs_ns=100 * MS)])), 2 * MS)
        got = _run(c, 3 * MS, 400 * MS, np.zeros(3))
        # a position controller's hold: the measured position (the test robot never moved)
        np.testing.assert_array_equal(got.positions, 0.0)


def test_a_new_trajectory_blends_from_the_measured_state_and_the_last_effort_command():
    cfg = _config(gains={j: Gains(p=20.0) for j in J3}, update_rate=1000)
    c = _active(cfg)
    first = _msg(J3, [_point([1.0] * 3, [0.0] * 3, effort=[3.0] * 3, tfs_ns=S)])
    c.receive(trajectory_view(first), 2 * MS)
    q, qd = np.array([0.2, 0.3, 0.4]), np.array([0.5, 0.6, 0.7])
    _run(c, 3 * MS, 300 * MS, q, qd)
    last_effort = c.command.effort.copy()
    second = _msg(J3, [_point([-1.0] * 3, [0.0] * 3, effort=[1.0] * 3, tfs_ns=500 * MS)])
    assert c.receive(trajectory_view(second), 300 * MS + 500_000) is None
    t_first = 301 * MS
    c.update(t_first, MS, q, qd)
    # the point before the new trajectory: measured q and qd, the last effort command
    ref = jtc_sample(
        [0.5],
        [[-1.0] * 3],
        [[0.0] * 3],
        None,
        [[1.0] * 3],
        [0.0, 0.001],
        before=(0.0, q, qd, None, last_effort),
    )
    np.testing.assert_allclose(c.desired.positions, ref.q[0], atol=1e-12)
    np.testing.assert_allclose(c.command_next.positions, ref.q[1], atol=1e-12)
    np.testing.assert_allclose(c.command_next.effort, ref.effort[1], atol=1e-12)
    np.testing.assert_allclose(c.desired.velocities, qd, atol=1e-12)


def test_interpolate_from_desired_state_blends_from_the_last_command():
    # mirrors TrajectoryControllerTestParameterized.
    #   test_no_jump_when_state_tracking_error_not_updated
    cfg = _config(['position'], ['position'], interpolate_from_desired_state=True, update_rate=100)
    c = _active(cfg)
    c.receive(trajectory_view(_msg(J3, [_point([3.3, 4.4, 5.5], tfs_ns=S)])), 20 * MS)
    got = _run(c, 30 * MS, 1200 * MS, np.zeros(3), dt=10 * MS)
    np.testing.assert_allclose(got.positions, [3.3, 4.4, 5.5])
    offset = np.array([3.0, 4.4, 5.5])  # the state lags the command
    c.receive(trajectory_view(_msg(J3, [_point([6.6, 8.8, 11.0], tfs_ns=S)])), 1205 * MS)
    got = c.update(1210 * MS, 10 * MS, offset)
    # from the last command (3.3), not the state (3.0): a step of one period's worth
    assert 3.3 < got.positions[0] < 3.3 + 0.1
    c = _active(_config(['position'], ['position'], update_rate=100))
    c.receive(trajectory_view(_msg(J3, [_point([3.3, 4.4, 5.5], tfs_ns=S)])), 20 * MS)
    _run(c, 30 * MS, 1200 * MS, np.zeros(3), dt=10 * MS)
    c.receive(trajectory_view(_msg(J3, [_point([6.6, 8.8, 11.0], tfs_ns=S)])), 1205 * MS)
    got = c.update(1210 * MS, 10 * MS, offset)
    # mirrors ...test_jump_when_state_tracking_error_updated: from the state, a jump back
    assert 3.0 < got.positions[0] < 3.3


def test_a_zero_stamp_starts_at_the_first_update_after_receipt():
    cfg = _config(['position'], ['position'], update_rate=1000)
    c = _active(cfg)
    c.receive(
        trajectory_view(_msg(J3, [_point([0.0] * 3, tfs_ns=0), _point([1.0] * 3, tfs_ns=S)])),
        2 * MS + 1,
    )
    c.update(7 * MS, 5 * MS, np.zeros(3))  # a late first update: the trajectory starts here
    assert c.trajectory.start_ns == 7 * MS
    _run(c, 8 * MS, 507 * MS, np.zeros(3))
    np.testing.assert_allclose(c.desired.positions, 0.5, atol=1e-12)


def test_a_future_stamp_starts_at_the_stamp_blending_from_the_first_update():
    cfg = _config(['position'], ['position'], update_rate=1000)
    c = _active(cfg)
    stamp = 500 * MS
    msg = _msg(J3, [_point([1.0] * 3, tfs_ns=0), _point([2.0] * 3, tfs_ns=S)], stamp_ns=stamp)
    c.receive(trajectory_view(msg), 2 * MS)
    c.update(3 * MS, MS, np.zeros(3))
    assert c.trajectory.start_ns == stamp
    # linear from the state at the first update (3 ms, 0) to the first point at the stamp
    np.testing.assert_allclose(c.command_next.positions, 1.0 * 1.0 / 497.0, rtol=1e-12)
    _run(c, 4 * MS, stamp, np.zeros(3))
    np.testing.assert_allclose(c.desired.positions, 1.0)


def test_a_stale_trajectory_is_refused_and_the_running_one_continues():
    # mirrors TrajectoryControllerTestParameterized.test_ignore_old_trajectory
    cfg = _config(['position'], ['position'], update_rate=1000)
    c = _active(cfg)
    c.receive(
        trajectory_view(
            _msg(J3, [_point([2.0, 3.0, 4.0], tfs_ns=500 * MS), _point([4.0, 5.0, 6.0], tfs_ns=S)])
        ),
        2 * MS,
    )
    _run(c, 3 * MS, 503 * MS, np.zeros(3))
    old = _msg(J3, [_point([-1.0, -2.0, -3.0], tfs_ns=500 * MS)], stamp_ns=2 * MS)
    assert c.receive(trajectory_view(old), 600 * MS).kind == 'stale_stamp'
    got = _run(c, 504 * MS, 1100 * MS, np.zeros(3))
    np.testing.assert_allclose(got.positions, [4.0, 5.0, 6.0])


def test_the_last_trajectory_received_between_updates_wins():
    c = _active(_config(['position'], ['position']))
    c.receive(trajectory_view(_msg(J3, [_point([1.0] * 3, tfs_ns=0)])), 2 * MS)
    c.receive(trajectory_view(_msg(J3, [_point([2.0] * 3, tfs_ns=0)])), 3 * MS)
    np.testing.assert_array_equal(c.update(10 * MS, 10 * MS, np.zeros(3)).positions, 2.0)


def test_a_trajectory_received_while_inactive_is_dropped():
    c = JointTrajectoryController(_config(['position'], ['position']))
    assert c.receive(trajectory_view(_msg(J3, [_point([1.0] * 3, tfs_ns=0)])), 0) is None
    c.on_activate(0, np.zeros(3))
    np.testing.assert_array_equal(c.update(MS, MS, np.zeros(3)).positions, 0.0)
    with pytest.raises(RuntimeError):
        JointTrajectoryController(_config()).update(0, MS, np.zeros(3), np.zeros(3))


def test_partial_goal_in_the_controller_fills_from_command_or_measured_state():
    # mirrors TrajectoryControllerTestParameterized.test_partial_joint_list
    partial = _msg(['joint2', 'joint1'], [_point([2.0, 1.0], tfs_ns=250 * MS)])
    q = np.array([1.1, 2.1, 3.1])
    c = _active(_config(['position'], ['position'], allow_partial_joints_goal=True), q)
    c.receive(trajectory_view(partial), 2 * MS)
    got = _run(c, 3 * MS, 300 * MS, q + 0.5)  # the measured state is not the command
    np.testing.assert_allclose(got.positions, [1.0, 2.0, 3.1])  # joint 3: its position command
    cfg = _config(allow_partial_joints_goal=True, gains={j: Gains(p=10.0) for j in J3})
    c = _active(cfg, q)
    c.receive(trajectory_view(partial), 2 * MS)
    got = _run(c, 3 * MS, 300 * MS, q + 0.5, np.zeros(3))
    np.testing.assert_allclose(c.desired.positions[2], 3.1 + 0.5)  # the measured position
    assert got.effort[2] == pytest.approx(0.0)  # no effort, no error for the missing joint


def test_position_effort_commands_effort_at_t_and_position_at_t_plus_period():
    cfg = _config(['position', 'effort'], ['position', 'velocity'], update_rate=1000)
    c = _active(cfg)
    msg = _msg(J3, [_point([1.0] * 3, effort=[10.0] * 3, tfs_ns=S)])
    c.receive(trajectory_view(msg), 2 * MS)
    got = _run(c, 3 * MS, 503 * MS, np.zeros(3), np.zeros(3))
    ref = jtc_sample(
        [1.0],
        [[1.0] * 3],
        None,
        None,
        [[10.0] * 3],
        [0.5, 0.501],
        before=(0.0, np.zeros(3), np.zeros(3), None, np.zeros(3)),
    )
    np.testing.assert_allclose(got.positions, ref.q[1], atol=1e-12)
    np.testing.assert_allclose(got.effort, ref.effort[0], atol=1e-12)


def test_position_velocity_and_velocity_commands():
    msg = _msg(J3, [_point([1.0] * 3, [0.0] * 3, tfs_ns=S)])
    ref = jtc_sample(
        [1.0],
        [[1.0] * 3],
        [[0.0] * 3],
        None,
        None,
        [0.5, 0.501],
        before=(0.0, np.zeros(3), np.zeros(3), None, None),
    )
    c = _active(_config(['position', 'velocity'], ['position', 'velocity'], update_rate=1000))
    c.receive(trajectory_view(msg), 2 * MS)
    got = _run(c, 3 * MS, 503 * MS, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(got.positions, ref.q[1], atol=1e-12)
    np.testing.assert_allclose(got.velocities, ref.qd[1], atol=1e-12)
    assert got.effort is None and got.accelerations is None
    gains = {j: Gains(p=2.0, ff_velocity_scale=1.0) for j in J3}
    c = _active(_config(['velocity'], ['position', 'velocity'], update_rate=1000, gains=gains))
    c.receive(trajectory_view(msg), 2 * MS)
    got = _run(c, 3 * MS, 503 * MS, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(got.velocities, ref.qd[1] + 2.0 * ref.q[0], atol=1e-12)
    assert got.positions is None
    c = _active(_config(['velocity'], ['position', 'velocity'], update_rate=1000))
    c.receive(trajectory_view(msg), 2 * MS)
    got = _run(c, 3 * MS, 503 * MS, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(got.velocities, 0.0)  # default gains: no feedforward, no PID


def test_state_tolerance_violated_while_moving_holds():
    # mirrors TrajectoryControllerTestParameterized.test_state_tolerances_fail
    limits = {j: JointConstraints(trajectory=1e-4) for j in J3}
    cfg = _config(['position'], ['position'], constraints=limits, update_rate=1000)
    c = _active(cfg)
    c.receive(
        trajectory_view(
            _msg(
                J3,
                [
                    _point([3.3, 4.4, 5.5], tfs_ns=100 * MS),
                    _point([7.7, 8.8, 9.9], tfs_ns=200 * MS),
                ],
            )
        ),
        2 * MS,
    )
    before = c.update(3 * MS, MS, np.zeros(3)).positions  # desired at t is the state
    assert not c.holding
    got = c.update(4 * MS, MS, np.zeros(3))  # the desired state moved on, the robot did not
    assert c.holding
    np.testing.assert_array_equal(got.positions, before)  # nothing written this update
    got = c.update(5 * MS, MS, np.zeros(3))  # holding the measured position now
    np.testing.assert_array_equal(got.positions, 0.0)


def test_goal_tolerance_not_met_after_goal_time_holds():
    # mirrors TrajectoryControllerTestParameterized.test_goal_tolerances_fail
    limits = {j: JointConstraints(goal=0.1) for j in J3}
    cfg = _config(['position'], ['position'], constraints=limits, goal_time=1e-6, update_rate=1000)
    c = _active(cfg)
    c.receive(trajectory_view(_msg(J3, [_point([3.3, 4.4, 5.5], tfs_ns=100 * MS)])), 2 * MS)
    got = _run(c, 3 * MS, 400 * MS, np.zeros(3))
    assert c.holding
    np.testing.assert_array_equal(got.positions, 0.0)  # the measured position
    got = _run(c, 401 * MS, 500 * MS, np.array([-3.3, 0.0, 0.0]))
    np.testing.assert_array_equal(got.positions, 0.0)  # still the old hold point


def test_deactivation_writes_zero_rates_and_effort():
    c = _active(_config(['position', 'effort'], ['position', 'velocity']))
    out = c.on_deactivate()
    np.testing.assert_array_equal(out.effort, 0.0)
    np.testing.assert_array_equal(out.positions, c.command.positions)
    assert not c.active
