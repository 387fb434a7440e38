"""The feedforward server (control/server.py), ROS-free: what the node publishes and when.

The outputs are a plain object recording every call, with a clock the test moves; messages are
the bytes a ROS publisher sends (io.cdr.build_joint_trajectory, which test_cdr.py proves equal
to ``serialize_message``). What the server publishes on ``feedforward/trajectory`` is checked
with the JTC port's rules (control/jtc), as the consuming controller would.
"""

from __future__ import annotations

import numpy as np
import pytest
from setpoint_fixtures import (
    NAMES,
    Q_HOME,
    ROBOT,
    assert_torques_close,
    controller,
    near_home,
    setpoint_bytes,
    settings,
)

import pt1300_dynamics as pt
from pt1300_dynamics.control.accounting import Accounting
from pt1300_dynamics.control.feedforward import jtc_effort_error
from pt1300_dynamics.control.jtc import validate_trajectory
from pt1300_dynamics.control.server import FeedforwardServer, hold_torques
from pt1300_dynamics.control.worker import TrajectoryWorker
from pt1300_dynamics.core.drive import drive_torques, joint_torques
from pt1300_dynamics.core.interpolation import sample_quintic
from pt1300_dynamics.io import cdr

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


class Outputs:
    """Records every call the server makes; ``now`` is the clock (ns), moved by the test."""

    def __init__(self, now=T0):
        self.now = now
        self.states = []  # (stamp_ns, frame_id, q, qd, JointTorques of (4,)) per answer
        self.publishes = []  # answers per publish_states call
        self.trajectories = []  # (stamp_ns, bytes) as published
        self.commands = []  # effort-command totals
        self.lines, self.logs, self.failures = [], [], []
        self.timer = False
        self.build_delay = 0  # ns the clock advances while a trajectory is built

    def publish_states(self, answer):
        self.publishes.append(len(answer.stamps))
        for i, stamp in enumerate(answer.stamps):
            parts = type(answer.torques)(*(np.array(p[i]) for p in answer.torques))
            self.states.append(
                (stamp, answer.frame_id, np.array(answer.q[i]), np.array(answer.qd[i]), parts)
            )

    def build_trajectory(self, names, answer):
        p = answer.points
        if answer.tfs is not None:
            sec, nsec = answer.tfs
        else:
            t = np.round(p.t * 1e9).astype(np.int64)
            sec, nsec = t // NS, t % NS
        effort = np.empty((len(p.t), 0)) if answer.effort is None else answer.effort
        self.now += self.build_delay
        return cdr.build_joint_trajectory(
            0, 0, answer.frame_id, names, sec, nsec, p.q, p.qd, p.qdd, effort
        )

    def publish_trajectory(self, message, stamp_ns):
        self.trajectories.append((stamp_ns, cdr.with_stamp(message, stamp_ns // NS, stamp_ns % NS)))

    def effort_command(self, tau):
        self.commands.append(np.array(tau))

    def playback_started(self):
        self.timer = True

    def playback_stopped(self):
        self.timer = False

    def refused(self, line):
        self.lines.append(line)

    def log(self, line):
        self.logs.append(line)

    def failed(self, text):
        self.failures.append(text)

    def now_ns(self):
        return self.now


def server(worker=False, **kw):
    kw.setdefault('max_points', 50_000)
    s = FeedforwardServer(settings(**kw), Accounting(log_period=0.0, clock=lambda: 0.0), Outputs())
    if worker:
        s.worker = TrajectoryWorker(s.compute, lambda: None, max_waiting=100)
    return s


def settle(s):
    if s.worker is not None:
        assert s.worker.wait_idle(30.0)
        s.collect(s.worker.results())


def play_to_end(s, step=0.002):
    """Tick the playback until it ends; returns the published torques per tick."""
    out = []
    while s.playback is not None:
        s.outputs.now += int(step * NS)
        tau = s.playback_tick()
        if tau is not None:
            out.append(tau)
    return out


def published(s, k=-1):
    """The k-th published feedforward trajectory, parsed: (stamp_ns, JointTrajectoryCdr)."""
    stamp, data = s.outputs.trajectories[k]
    return stamp, cdr.parse_joint_trajectory(data)


def planner_bytes(dt, n=9, sec=0, nanosec=0, names=NAMES, rates=False):
    """A planner's trajectory: positions only (or with rates), points ``dt`` apart."""
    t = dt * np.arange(n)
    shape = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
    q = Q_HOME + shape[:, None] * np.array([0.3, 0.1, 0.15, 0.4])
    ns = np.round(t * 1e9).astype(np.int64)
    empty = np.empty((n, 0))
    order = [list(NAMES).index(m) for m in names]
    qd = qdd = empty
    if rates:
        w = np.pi / t[-1]
        qd = (0.5 * w * np.sin(np.pi * t / t[-1]))[:, None] * np.array([0.3, 0.1, 0.15, 0.4])
        qdd = (0.5 * w * w * np.cos(np.pi * t / t[-1]))[:, None] * np.array([0.3, 0.1, 0.15, 0.4])
        qd, qdd = qd[:, order], qdd[:, order]
    return cdr.build_joint_trajectory(
        sec, nanosec, 'base', list(names), ns // NS, ns % NS, q[:, order], qd, qdd, empty
    )


# ------------------------------------------------------------------------------ setpoints
@pytest.mark.parametrize('drive', [True, False])
def test_a_setpoint_is_answered_with_the_torque_the_joint_must_deliver(drive):
    s = server(drive=drive)
    q, qd, qdd = Q_HOME, np.array([0.1, -0.3, 0.4, 0.2]), np.array([1.0, 2.0, -3.0, 0.5])
    s.raw([setpoint_bytes(q, qd, qdd)])
    ((stamp, frame, got_q, got_qd, torques),) = s.outputs.states
    assert (stamp, frame) == (NS, 'base')
    np.testing.assert_array_equal(got_q, q)
    want = joint_torques(ROBOT, q, qd, qdd, drive=drive)
    np.testing.assert_allclose(torques.total, want.total, rtol=0, atol=1e-9)
    if drive:  # the drive train is in: rotor inertia and friction, by the core's drive model
        np.testing.assert_allclose(torques.total, drive_torques(ROBOT, q, qd, qdd).total, atol=1e-9)
        assert np.all(np.abs(torques.friction) > 0) and np.all(np.abs(torques.rotor_inertia) > 0)
    else:
        np.testing.assert_allclose(
            torques.total, pt.inverse_dynamics(ROBOT, q, qd, qdd).total, atol=1e-9
        )


def test_a_pass_answers_as_one_message_per_pass():
    rng = np.random.default_rng(4)
    msgs = []
    for k in range(30):
        q = near_home(rng, 1, 0.02)[0]
        kind = k % 5
        if kind == 0:
            msgs.append(setpoint_bytes(q, sec=2, nanosec=k))
        elif kind == 1:
            msgs.append(
                setpoint_bytes(q, rng.normal(0, 0.3, 4), rng.normal(0, 2, 4), sec=0, nanosec=0)
            )
        elif kind == 2:
            msgs.append(
                setpoint_bytes(
                    q, names=('joint_4', 'joint_2', 'joint_1', 'joint_3'), sec=2, nanosec=k
                )
            )
        elif kind == 3:
            msgs.append(setpoint_bytes(q + [0, 0, 9.0, 0], sec=2, nanosec=k))  # out of limits
        else:
            msgs.append(b'\x00\x01\x00\x00garbage')
    one, many = server(), server()
    for m in msgs:
        one.raw([m])
    many.raw(msgs)
    a, b = one.outputs, many.outputs
    assert max(b.publishes) > 1  # it was answered in one computation
    assert [x[:2] for x in a.states] == [x[:2] for x in b.states]
    for x, y in zip(a.states, b.states):
        np.testing.assert_array_equal(x[2], y[2])
        np.testing.assert_array_equal(x[3], y[3])
        assert_torques_close(x[4], y[4])
    assert a.lines == b.lines and len(a.lines) == 12
    assert one.accounting.rejected_by_kind == many.accounting.rejected_by_kind
    assert one.accounting.received == many.accounting.received == 30


def test_a_non_finite_torque_refuses_only_its_setpoint():
    s = server()
    good = setpoint_bytes(Q_HOME, np.zeros(4), np.zeros(4))
    huge = setpoint_bytes(Q_HOME, np.full(4, 1e200), np.zeros(4))
    s.raw([good, huge, good])
    assert len(s.outputs.states) == 2
    assert s.accounting.rejected_by_kind == {'not_finite': 1}
    assert 'not finite' in s.outputs.lines[0]


def test_zero_stamps_are_answered_at_the_clock_and_kept_zero():
    s = server()
    s.raw([setpoint_bytes(Q_HOME, sec=0, nanosec=0)])
    assert s.outputs.states[0][0] == 0
    assert s.last_command[0] == T0  # the node's own clock says when it was commanded


# ------------------------------------------------------------------------------ trajectories
INTERFACES = [
    ('effort',),
    ('position', 'effort'),
    ('position',),
    ('velocity',),
    ('position', 'velocity'),
]


@pytest.mark.parametrize('interfaces', INTERFACES)
@pytest.mark.parametrize('dt', [0.07, 0.1, 0.13])
def test_a_positions_only_answer_is_accepted_by_a_default_jtc(interfaces, dt):
    s = server(interfaces=interfaces, resample_period=0.004)
    s.raw([planner_bytes(dt)])
    stamp, traj = published(s)
    jtc = controller(interfaces)
    assert validate_trajectory(traj, jtc, stamp) is None
    has_effort = 'effort' in interfaces
    assert (traj.widths[3] == 4) == has_effort and (traj.widths[3] == 0) != has_effort
    # starts and ends at rest: velocity and acceleration exactly 0 at both ends
    for k in (1, 2):
        values = traj.field(k)
        np.testing.assert_array_equal(values[[0, -1]], 0.0)
    if has_effort:  # the effort JTC applies with each state is that state's torque (to 0.1 %)
        t = traj.tfs_sec + traj.tfs_nanosec * 1e-9
        fields = [traj.field(k) for k in range(4)]
        err = jtc_effort_error(ROBOT, t, *fields, lead=-s.settings.effort_lead, drive=True)
        assert np.all(err.relative <= 1e-3), err.relative


@pytest.mark.parametrize('interfaces', [('effort',), ('position', 'effort')])
def test_the_last_effort_of_a_positions_only_answer_is_the_hold_torque(interfaces):
    s = server(resample_period=0.004, interfaces=interfaces)
    s.raw([planner_bytes(0.1)])
    _, traj = published(s)
    last_q = traj.field(0)[-1]
    np.testing.assert_allclose(
        traj.field(3)[-1], hold_torques(ROBOT, [last_q.tolist()]).total[0], rtol=0, atol=1e-9
    )


@pytest.mark.parametrize('interfaces, sign', [(('position', 'effort'), 1), (('effort',), -1)])
def test_the_effort_is_the_torque_of_the_state_the_controller_commands_with_it(interfaces, sign):
    # [position, effort]: JTC sends the position of t + period with the effort of t;
    # [effort]: the effort of t + period with the PID on the error at t (control/jtc)
    period = 0.004
    s = server(interfaces=interfaces, resample_period=0.002, controller_period=period)
    s.raw([planner_bytes(0.1, rates=True)])
    ans = s.playback.answer
    _, traj = published(s)
    t = ans.points.t
    at = np.clip(t + sign * period, t[0], t[-1])
    at[-1] = t[-1]  # the last point's own: what JTC keeps commanding after the end
    q, qd, qdd = sample_quintic(ans.knots.t, ans.knots.q, ans.knots.qd, ans.knots.qdd, at)
    want = joint_torques(ROBOT, q, qd, qdd).total
    np.testing.assert_allclose(traj.field(3), want, rtol=0, atol=1e-9)
    assert np.max(np.abs(traj.field(3) - ans.torques.total)) > 1.0  # not the point's own
    # what JTC then commands as effort at t is the torque of the state at t (its PID error)
    jtc_t = np.linspace(0.05, 0.75, 50)
    sampled = np.interp(jtc_t + (period if sign < 0 else 0.0), t, traj.field(3)[:, 1])
    q, qd, qdd = sample_quintic(
        ans.knots.t, ans.knots.q, ans.knots.qd, ans.knots.qdd, jtc_t + (0.0 if sign < 0 else period)
    )
    ideal = joint_torques(ROBOT, q, qd, qdd).total[:, 1]
    assert np.max(np.abs(sampled - ideal)) < 1e-3 * np.max(np.abs(ideal))


def test_an_input_the_controller_would_refuse_is_refused_with_its_reason():
    s = server()
    moving = planner_bytes(0.1, rates=True)
    traj = cdr.parse_joint_trajectory(moving)
    v = traj.field(1).copy()
    v[-1] = 0.2  # ends in motion
    tfs = (traj.tfs_sec, traj.tfs_nanosec)
    bad = cdr.build_joint_trajectory(
        0, 0, 'base', NAMES, *tfs, traj.field(0), v, traj.field(2), np.empty((9, 0))
    )
    s.raw([bad])
    assert s.accounting.rejected_by_kind == {'not_at_rest': 1}
    assert 'Velocity of last trajectory point' in s.outputs.lines[0]
    allowed = server(allow_nonzero_velocity_at_trajectory_end=True)
    allowed.raw([bad])
    assert allowed.accounting.rejected == 0 and len(allowed.outputs.trajectories) == 1


def test_a_stamp_that_ends_in_the_past_is_refused():
    s = server()
    past = (T0 - 5 * NS) // NS
    s.raw([planner_bytes(0.1, sec=past)])
    assert s.accounting.rejected_by_kind == {'stale_stamp': 1}


def test_a_zero_stamp_is_answered_with_an_explicit_start_both_play_from():
    s = server(start_lead=0.05)
    s.raw([planner_bytes(0.1)])
    stamp, traj = published(s)
    assert stamp == T0 + int(0.05 * NS) == traj.stamp_sec * NS + traj.stamp_nanosec
    assert s.playback.start_ns == stamp and s.restamped == 0


def test_a_late_answer_is_restamped_counted_and_logged():
    s = server(start_lead=0.01)
    s.outputs.build_delay = int(0.02 * NS)  # the answer is ready 20 ms after receipt
    s.raw([planner_bytes(0.1)])
    stamp, _ = published(s)
    assert stamp >= s.outputs.now + int(0.001 * NS)  # one controller period at least ahead
    assert s.playback.start_ns == stamp
    assert s.restamped == 1 and 're-stamped' in s.outputs.logs[0]


# ------------------------------------------------------------------------------ playback, holds
def test_playback_blends_from_the_last_command_and_ends_on_the_hold_torque():
    s = server(start_lead=0.02)
    q0 = Q_HOME + [0.0, 0.01, -0.01, 0.0]
    s.raw([setpoint_bytes(q0, np.zeros(4), np.zeros(4), sec=0, nanosec=0)])
    s.raw([planner_bytes(0.1)])
    start = s.playback.start_ns
    first = s.outputs.now + int(0.002 * NS)
    s.outputs.now = first - int(0.002 * NS)
    s.playback_tick()  # before the start: blending from the last command to the first point
    blend_q = s.outputs.states[-1][2]
    assert s.outputs.now < start
    assert np.all(np.abs(blend_q - q0) < np.abs(Q_HOME - q0) + 1e-12)
    play_to_end(s)
    end_q = s.outputs.states[-1][2]
    np.testing.assert_allclose(end_q, cdr.parse_joint_trajectory(planner_bytes(0.1)).field(0)[-1])
    hold = hold_torques(ROBOT, [end_q.tolist()]).total[0]
    np.testing.assert_allclose(s.outputs.commands[-1], hold, rtol=0, atol=1e-9)
    assert s.outputs.timer is False


def test_a_playback_ending_in_motion_ends_on_the_hold_torque_of_its_last_position():
    s = server(allow_nonzero_velocity_at_trajectory_end=True)
    traj = cdr.parse_joint_trajectory(planner_bytes(0.1, rates=True))
    v = traj.field(1).copy()
    v[-1] = 0.3
    data = cdr.build_joint_trajectory(
        0,
        0,
        'base',
        NAMES,
        traj.tfs_sec,
        traj.tfs_nanosec,
        traj.field(0),
        v,
        traj.field(2),
        np.empty((9, 0)),
    )
    s.raw([data])
    taus = play_to_end(s)
    last = traj.field(0)[-1]
    hold = hold_torques(ROBOT, [last.tolist()]).total[0]
    np.testing.assert_allclose(taus[-1], hold, rtol=0, atol=1e-9)
    inertial_end = joint_torques(ROBOT, last, v[-1], traj.field(2)[-1]).total
    assert np.max(np.abs(inertial_end - hold)) > 1.0  # what the old end left in force


def test_a_replacing_trajectory_takes_over_without_a_hold():
    s = server()
    s.raw([planner_bytes(0.1)])
    for _ in range(100):
        s.outputs.now += int(0.002 * NS)
        s.playback_tick()
    n = len(s.outputs.commands)
    s.raw([planner_bytes(0.13)])
    assert len(s.outputs.commands) == n  # nothing published between the two
    s.outputs.now += int(0.002 * NS)
    s.playback_tick()
    assert s.playback is not None


def test_a_payload_change_while_holding_sends_the_new_hold_torque():
    s = server()
    s.raw([setpoint_bytes(Q_HOME, np.zeros(4), np.zeros(4))])
    assert s.outputs.trajectories == []
    s.set_payload(mass=0.0)
    stamp, traj = published(s)
    assert len(traj) == 1 and validate_trajectory(traj, controller(), stamp) is None
    np.testing.assert_array_equal(traj.field(0)[0], Q_HOME)
    want = hold_torques(ROBOT.with_payload(mass=0.0), [Q_HOME.tolist()]).total[0]
    np.testing.assert_allclose(traj.field(3)[0], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.outputs.commands[-1], want, rtol=0, atol=1e-9)
    before = hold_torques(ROBOT, [Q_HOME.tolist()]).total[0]
    assert np.max(np.abs(np.subtract(want, before))) > 100.0  # 300 kg less on the arm


def test_a_payload_change_during_playback_sends_nothing_and_the_playback_keeps_its_own():
    s = server()
    s.raw([planner_bytes(0.1)])
    n = len(s.outputs.trajectories)
    s.set_payload(mass=0.0)
    assert len(s.outputs.trajectories) == n
    assert s.playback.answer.robot.payload_mass == ROBOT.payload_mass


def test_hold_at_shutdown_is_the_gravity_torque_of_the_last_command():
    s = server()
    s.raw([planner_bytes(0.1)])
    for _ in range(120):
        s.outputs.now += int(0.002 * NS)
        s.playback_tick()
    q_last = s.last_command[1]
    s.stop_playback()
    tau = s.hold()
    np.testing.assert_allclose(tau, hold_torques(ROBOT, [q_last]).total[0], rtol=0, atol=1e-9)
    assert np.allclose(
        tau, pt.gravity_torque(ROBOT, np.array(q_last)), rtol=0, atol=1e-9
    )  # nothing else at rest


# ------------------------------------------------------------------------------ partial goals
def test_a_partial_goal_takes_the_missing_joints_from_the_measured_state():
    s = server(allow_partial_joints_goal=True)
    partial = setpoint_bytes(Q_HOME[[1, 2]], names=('joint_2', 'joint_3'))
    s.raw([partial])
    assert s.accounting.rejected_by_kind == {'no_measured_state': 1}
    measured = Q_HOME + [0.2, 0.0, 0.0, -0.3]
    s.measure(s.outputs.now, measured)
    s.raw([partial])
    q = s.outputs.states[-1][2]
    np.testing.assert_array_equal(q, [measured[0], Q_HOME[1], Q_HOME[2], measured[3]])
    strict = server()
    strict.raw([partial])
    assert strict.accounting.rejected_by_kind == {'joint_names': 1}


# ------------------------------------------------------------------------------ order
@pytest.mark.parametrize('worker', [False, True])
def test_a_trajectory_plays_only_if_nothing_after_it_took_effect(worker):
    s = server(worker=worker)
    s.raw([planner_bytes(0.1), setpoint_bytes(Q_HOME)])
    settle(s)
    assert s.playback is None and len(s.outputs.trajectories) == 1
    s.raw([setpoint_bytes(Q_HOME), planner_bytes(0.1)])
    settle(s)
    assert s.playback is not None


def test_a_refused_message_changes_nothing():
    s = server()
    s.raw([planner_bytes(0.1)])
    playing = s.playback
    s.raw([setpoint_bytes(Q_HOME + [0, 0, 9.0, 0])])
    assert s.playback is playing and s.accounting.rejected == 1


def test_playback_blends_from_the_measured_state_at_receipt_as_jtc_does():
    from pt1300_dynamics.control.jtc import jtc_sample

    s = server(start_lead=0.05)
    measured, qd_m = Q_HOME + [0.01, -0.02, 0.01, 0.05], np.array([0.0, 0.01, 0.0, 0.0])
    s.measure(s.outputs.now, measured, qd_m)
    receipt = s.outputs.now
    s.raw([planner_bytes(0.1)])
    play = s.playback
    k = play.answer.knots
    s.outputs.now = receipt + int(0.02 * NS)  # inside the blend, before the start
    s.playback_tick()
    got = s.outputs.states[-1][2]
    before = ((receipt - play.start_ns) / NS, measured, qd_m, np.zeros(4), None)
    want = jtc_sample(
        k.t[:1], k.q[:1], k.qd[:1], k.qdd[:1], None, (s.outputs.now - play.start_ns) / NS, before
    )
    np.testing.assert_allclose(got, want.q[0], atol=1e-9)
    assert np.max(np.abs(got - measured)) > 1e-4  # moving towards the first point


def _cartesian_msg(dt=0.1, n=9):
    from types import SimpleNamespace as Ns

    t = dt * np.arange(n)
    x = pt.forward_kinematics(ROBOT, Q_HOME) + np.outer(
        0.5 - 0.5 * np.cos(np.pi * t / t[-1]), [0.0, 0.1, 0.2, 0.3]
    )
    pts = []
    for ti, xi in zip(t, x):
        r = pt.tool0_quaternion(xi[3])
        tf = Ns(
            translation=Ns(x=xi[0], y=xi[1], z=xi[2]), rotation=Ns(x=r[0], y=r[1], z=r[2], w=r[3])
        )
        ns = int(round(ti * 1e9))
        pts.append(
            Ns(
                transforms=[tf],
                velocities=[],
                accelerations=[],
                time_from_start=Ns(sec=ns // NS, nanosec=ns % NS),
            )
        )
    return Ns(
        header=Ns(stamp=Ns(sec=0, nanosec=0), frame_id='base'), joint_names=['tcp'], points=pts
    )


def _full_rate_bytes(names=NAMES):
    move = pt.plan_linear_move(ROBOT, [1.8, 0.0, 0.8], [1.8, 0.0, 1.1], 0.5, dt=0.001)
    ns = np.round(move.t * 1e9).astype(np.int64)
    order = [list(NAMES).index(m) for m in names]
    return cdr.build_joint_trajectory(
        0,
        0,
        'base',
        list(names),
        ns // NS,
        ns % NS,
        move.q[:, order],
        move.qd[:, order],
        move.qdd[:, order],
        np.empty((len(ns), 0)),
    )


INPUTS = [
    'positions 0.1 s',
    'full rate',
    'cartesian',
    'joints out of order',
    'partial goal',
    'payload hold',
]


@pytest.mark.parametrize('interfaces', INTERFACES)
@pytest.mark.parametrize('kind', INPUTS)
def test_everything_sent_to_the_controller_passes_its_rules(interfaces, kind):
    from pt1300_dynamics.control import rules

    s = server(interfaces=interfaces, resample_period=0.004, allow_partial_joints_goal=True)
    perm = ('joint_3', 'joint_1', 'joint_4', 'joint_2')
    if kind == 'positions 0.1 s':
        s.raw([planner_bytes(0.1)])
    elif kind == 'full rate':
        s.raw([_full_rate_bytes()])
    elif kind == 'cartesian':
        arrival = s.arrive()
        s.trajectory(
            lambda m, st, now: rules.cartesian_trajectory(m, st),
            _cartesian_msg(),
            9,
            arrival,
            s.outputs.now,
        )
    elif kind == 'joints out of order':
        s.raw([planner_bytes(0.13, names=perm)])
    elif kind == 'partial goal':
        s.measure(s.outputs.now, Q_HOME)
        full = cdr.parse_joint_trajectory(planner_bytes(0.07))
        cols = [1, 2]
        ns = full.tfs_sec * NS + full.tfs_nanosec
        e = np.empty((len(ns), 0))
        s.raw(
            [
                cdr.build_joint_trajectory(
                    0,
                    0,
                    'base',
                    ['joint_2', 'joint_3'],
                    ns // NS,
                    ns % NS,
                    full.field(0)[:, cols],
                    e,
                    e,
                    e,
                )
            ]
        )
    else:
        s.raw([setpoint_bytes(Q_HOME, np.zeros(4), np.zeros(4))])
        s.set_payload(mass=120.0)
    assert s.accounting.rejected == 0, s.outputs.lines
    stamp, traj = published(s)
    assert traj.joint_names == list(NAMES)  # the answer names every joint, in the node's order
    assert validate_trajectory(traj, controller(interfaces), stamp) is None
    assert (traj.widths[3] == 4) == ('effort' in interfaces)
