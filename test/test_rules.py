"""The node's one table of input rules (control/rules.py), ROS-free: plain objects and bytes.

Every rule is applied to a message object (the JTC port's view of it) and to the message's
wire bytes (io.cdr): both must give the same verdict, with the same kind and reason.
"""

import ast
import math
from pathlib import Path
from types import SimpleNamespace as Ns
from typing import NamedTuple

import numpy as np
import pytest
from setpoint_fixtures import NAMES, Q_HOME, settings

from pt1300_dynamics.control import rules
from pt1300_dynamics.control.jtc import trajectory_view
from pt1300_dynamics.control.rules import InputError
from pt1300_dynamics.io import cdr

REPO = Path(__file__).resolve().parents[1]
NOW = 1_700_000_000 * 10**9


def _dur(t):
    ns = int(round(t * 1e9))
    return Ns(sec=ns // 10**9, nanosec=ns % 10**9)


def _msg(names, rows, times, vel=None, acc=None, effort=None, stamp=(0, 0)):
    pts = [
        Ns(
            positions=list(r),
            velocities=[] if vel is None else list(vel[i]),
            accelerations=[] if acc is None else list(acc[i]),
            effort=[] if effort is None else list(effort[i]),
            time_from_start=_dur(times[i]),
        )
        for i, r in enumerate(rows)
    ]
    header = Ns(stamp=Ns(sec=stamp[0], nanosec=stamp[1]), frame_id='base')
    return Ns(header=header, joint_names=list(names), points=pts)


def _bytes(msg):
    """The message's wire bytes, built field by field (points of unequal widths walked)."""
    p = msg.points
    n = len(p)
    tfs = [pt.time_from_start for pt in p]
    widths = [{len(getattr(x, f)) for x in p} for f in cdr.FIELDS]
    if all(len(w) <= 1 for w in widths):
        arrays = [
            np.array([list(getattr(x, f)) for x in p], dtype=float).reshape(n, -1)
            if n
            else np.empty((0, 0))
            for f in cdr.FIELDS
        ]
        return cdr.build_joint_trajectory(
            msg.header.stamp.sec,
            msg.header.stamp.nanosec,
            msg.header.frame_id,
            msg.joint_names,
            [d.sec for d in tfs],
            [d.nanosec for d in tfs],
            *arrays,
        )
    pytest.skip('points of unequal widths: built by test_cdr')


class Refused(NamedTuple):
    kind: str
    reason: str


def both(msg, s=None, measured=None):
    """The verdict of the table on the message object and on its bytes: equal, returned."""
    s = settings(max_points=3) if s is None else s
    out = []
    for view in (trajectory_view(msg), cdr.parse_joint_trajectory(_bytes(msg))):
        try:
            out.append(rules.joint_trajectory(view, s, NOW, measured))
        except InputError as exc:
            out.append(Refused(exc.kind, str(exc)))
    a, b = out
    if isinstance(a, Refused) or isinstance(b, Refused):
        assert a == b
    else:
        for x, y in zip(a.points, b.points):
            if x is None:
                assert y is None
            else:
                np.testing.assert_array_equal(x, y)
    return a


Q = list(Q_HOME)


@pytest.mark.parametrize(
    'msg, kind',
    [
        (_msg(NAMES, [], []), 'empty'),
        (_msg(NAMES, [Q] * 4, [0, 1, 2, 3]), 'too_many_points'),
        (_msg(NAMES, [Q[:3]], [0]), 'array_length'),
        (_msg(NAMES, [Q], [0], vel=[[0.0]]), 'array_length'),
        (_msg(NAMES, [[math.nan] + Q[1:]], [0]), 'not_finite'),
        (_msg(NAMES, [Q, Q], [0.0, 0.0]), 'time'),
        (_msg(['joint_1', 'joint_1', 'joint_3', 'joint_4'], [Q], [0]), 'joint_names'),
        (_msg(['joint_1', 'joint_2', 'joint_3', 'wrist'], [Q], [0]), 'joint_names'),
        (_msg(NAMES[:3], [Q[:3]], [0]), 'joint_names'),
        (_msg([], [[]], [0]), 'joint_names'),
        (_msg(NAMES, [Q, Q], [0, 1], vel=[[0.0] * 4, [0.0, 0.0, 0.5, 0.0]]), 'not_at_rest'),
        (_msg(NAMES, [Q, Q], [0, 0.5], stamp=(1000, 0)), 'stale_stamp'),
        (_msg(NAMES, [Q], [0], acc=[[0.0] * 4]), 'array_length'),
        (_msg(NAMES, [[Q[0], Q[1], Q[1] + 3.0, Q[3]]], [0]), 'limits'),
    ],
)
def test_each_class_is_refused_alike_from_the_message_and_its_bytes(msg, kind):
    got = both(msg)
    assert isinstance(got, Refused) and got[0] == kind, got


def test_a_setpoint_is_not_held_to_what_only_the_controller_refuses():
    # a stream's stamps lie in the past by their latency, and its setpoints move
    for msg in (
        _msg(NAMES, [Q], [0], vel=[[0.0, 0.0, 0.5, 0.0]]),
        _msg(NAMES, [Q], [0.5], stamp=(1000, 0)),
        _msg(NAMES, [Q], [0], effort=[[0.0] * 4]),
    ):
        assert not isinstance(both(msg, settings(max_points=3, interfaces=('position',))), Refused)


def test_effort_is_refused_unless_the_controller_takes_effort():
    msg = _msg(NAMES, [Q, Q], [0, 1], effort=[[0.0] * 4] * 2)
    got = both(msg, settings(max_points=3, interfaces=('position',)))
    assert got[0] == 'effort_interface', got
    assert not isinstance(both(msg, settings(max_points=3)), Refused)


def test_the_joints_any_order_come_back_in_the_node_order():
    perm = ['joint_2', 'joint_1', 'joint_4', 'joint_3']
    row = [Q[1], Q[0], Q[3], Q[2]]
    inp = both(_msg(perm, [row], [0], vel=[[2.0, 1.0, 4.0, 3.0]], acc=[[0.2, 0.1, 0.4, 0.3]]))
    np.testing.assert_array_equal(inp.points.q, [Q])
    np.testing.assert_array_equal(inp.points.qd, [[1.0, 2.0, 3.0, 4.0]])
    np.testing.assert_array_equal(inp.points.qdd, [[0.1, 0.2, 0.3, 0.4]])


def test_a_partial_goal_needs_a_measured_state_and_takes_its_missing_joints():
    s = settings(max_points=3, allow_partial_joints_goal=True)
    msg = _msg(['joint_3', 'joint_2'], [[Q[2], Q[1]]], [0])
    assert both(msg, s)[0] == 'no_measured_state'
    measured = np.array(Q) + [0.1, 0.0, 0.0, 0.2]
    inp = both(msg, s, measured)
    np.testing.assert_array_equal(inp.points.q, [[measured[0], Q[1], Q[2], measured[3]]])


def test_rates_in_some_points_only_are_refused_by_the_node():
    msg = _msg(NAMES, [Q, Q], [0, 1], vel=[[0.0] * 4, []])
    msg.points[1].velocities = []
    got = both(msg, settings(max_points=3))
    assert got[0] == 'array_length' and 'every point' in got[1]


def _drawn_setpoint(rng):
    """A one-point message of any shape: names, counts, values and stamp each drawn."""
    names = list(NAMES)
    pick = rng.integers(8)
    if pick == 1:
        names = list(rng.permutation(names))
    elif pick == 2:
        names = names[: rng.integers(0, 4)]
    elif pick == 3:
        names[rng.integers(4)] = 'wrist'
    elif pick == 4:
        names[rng.integers(1, 4)] = names[0]
    w = len(names)

    def values(present=0.7):
        if rng.random() > present:
            return None
        n = w if rng.random() < 0.85 else int(rng.choice([0, w + 1, max(w - 1, 0)]))
        row = rng.normal(0.0, 0.3, n) + (np.array(Q)[:n] if n <= 4 else 0.0)
        if n and rng.random() < 0.1:
            row[rng.integers(n)] = rng.choice([math.nan, math.inf, -math.inf])
        return [list(row)]

    q = values(1.0) or [[]]
    stamp = (int(rng.choice([0, 1, 1000, -1])), int(rng.integers(0, 10**9)))
    return _msg(
        names, q, [float(rng.choice([0.0, 0.01, 2.5]))], values(), values(), values(), stamp
    )


@pytest.mark.parametrize(
    'jtc',
    [{}, {'allow_partial_joints_goal': True}, {'allow_integration_in_goal_trajectories': True}],
)
def test_the_setpoint_shortcut_accepts_exactly_the_plain_setpoints_the_table_accepts(jtc):
    from pt1300_dynamics.control.jtc import validate_trajectory

    s = settings(max_points=3, **jtc)
    table = rules.trajectory_rules(setpoint=True)
    rng = np.random.default_rng(7)
    plain = 0
    for _ in range(1500):
        msg = _drawn_setpoint(rng)
        for view in (trajectory_view(msg), cdr.parse_joint_trajectory(_bytes(msg))):
            shortcut = rules.plain_setpoint(view, s)
            accepted = validate_trajectory(view, s.controller, NOW, rules=table) is None
            assert accepted or not shortcut, msg  # never accepts what the table refuses
            if accepted and list(msg.joint_names) == list(NAMES) and view.counts[0][0] == 4:
                assert shortcut, msg  # and takes every plain one the table accepts
            plain += shortcut
    assert plain > 300  # of 3000 views: the draws reach the plain case often


def test_tool0_yaw_of_takes_tf_orientation_and_says_why_a_pose_is_tilted():
    yaw = 0.8
    assert math.isclose(rules.tool0_yaw_of(-math.sin(0.4), math.cos(0.4), 0.0, 0.0), yaw)
    with pytest.raises(InputError, match='z-up tool frame') as err:
        rules.tool0_yaw_of(0.0, 0.0, math.sin(0.4), math.cos(0.4))  # a z-up frame
    assert err.value.kind == 'unreachable'
    with pytest.raises(InputError, match='deg from straight down'):
        rules.tool0_yaw_of(-0.2, 0.97, 0.1, 0.0)
    with pytest.raises(InputError) as err:
        rules.tool0_yaw_of(0.0, 0.0, 0.0, 0.0)
    assert err.value.kind == 'not_finite'


def test_core_import_does_not_pull_rclpy():
    import subprocess
    import sys

    code = (
        'import sys, pt1300_dynamics, pt1300_dynamics.control.rules, '
        'pt1300_dynamics.control.server, pt1300_dynamics.control.accounting, '
        'pt1300_dynamics.io.cdr, pt1300_dynamics.ros.parameters; '
        'sys.exit("rclpy" in sys.modules)'
    )
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


def test_launch_file_parses_without_launch_installed():
    ast.parse((REPO / 'launch' / 'dynamics.launch.py').read_text())


def test_node_yaml_top_key_is_the_node_name():
    import yaml

    import pt1300_dynamics as pt

    data = yaml.safe_load((REPO / 'config' / 'pt1300_node.yaml').read_text())
    assert list(data) == ['dynamics_node']
    params = data['dynamics_node']['ros__parameters']
    assert params['publish_rate'] == 500.0
    assert tuple(params['joint_names']) == pt.load_robot().joint_names


def _tcp_point(x, t, v=None):
    tf = Ns(translation=Ns(x=x, y=0.0, z=0.8), rotation=Ns(x=0.0, y=1.0, z=0.0, w=0.0))
    vel = [] if v is None else [Ns(linear=Ns(x=v, y=0.0, z=0.0), angular=Ns(z=0.0))]
    return Ns(transforms=[tf], velocities=vel, accelerations=[], time_from_start=_dur(t))


def _tcp_msg(stamp, end_velocity=None):
    """tool0 along x in 0.1 s; with twists when ``end_velocity`` is given (the last point's)."""
    v = (None, None) if end_velocity is None else (0.0, end_velocity)
    points = [_tcp_point(1.8, 0.0, v[0]), _tcp_point(1.81, 0.1, v[1])]
    header = Ns(stamp=Ns(sec=stamp[0], nanosec=stamp[1]), frame_id='base')
    return Ns(header=header, joint_names=['tcp'], points=points)


def test_a_cartesian_trajectory_is_held_to_what_the_controller_refuses():
    s = settings(max_points=10)
    stale = (NOW // 10**9 - 10, 0)
    for msg, kind in (
        (_tcp_msg(stale), 'stale_stamp'),
        (_tcp_msg((0, 0), end_velocity=0.1), 'not_at_rest'),
    ):
        with pytest.raises(InputError) as err:
            rules.cartesian_trajectory(msg, s, NOW)
        assert err.value.kind == kind, err.value
    for msg in (_tcp_msg((0, 0)), _tcp_msg((0, 0), end_velocity=0.0), _tcp_msg((NOW // 10**9, 0))):
        rules.cartesian_trajectory(msg, s, NOW)
    moving = settings(max_points=10, allow_nonzero_velocity_at_trajectory_end=True)
    rules.cartesian_trajectory(_tcp_msg((0, 0), end_velocity=0.1), moving, NOW)
    one = _tcp_msg(stale, end_velocity=0.1)
    one.points = one.points[1:]  # a setpoint: answered on the state topics, not the controller's
    rules.cartesian_trajectory(one, s, NOW)
