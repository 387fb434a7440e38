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
    MAX_POINTS,
    NAMES,
    Q_HOME,
    ROBOT,
    assert_torques_close,
    controller,
    elbow_violation,
    near_home,
    setpoint_bytes,
    settings,
    trajectory_bytes,
)

import pt1300_dynamics as pt
from pt1300_dynamics.control.accounting import Accounting
from pt1300_dynamics.control.feedforward import jtc_effort_error
from pt1300_dynamics.control.jtc import validate_trajectory
from pt1300_dynamics.control.server import FeedforwardServer, hold_torques
from pt1300_dynamics.control.worker import TrajectoryWorker
from pt1300_dynamics.core.drive import drive_torques, joint_torques
from pt1300_dynamics.core.interpolation import rest_to_rest_spline, sample_quintic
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
        self.answers = []  # the TrajectoryAnswer of each trajectory built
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
        self.answers.append(answer)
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


def test_each_setpoint_of_a_pass_keeps_its_own_frame_id():
    s = server()
    frames = ['base', 'tool0', 'tool0', 'base', 'world']
    s.raw([setpoint_bytes(Q_HOME, frame_id=f, sec=1 + k) for k, f in enumerate(frames)])
    assert [x[1] for x in s.outputs.states] == frames
    assert [x[0] for x in s.outputs.states] == [(1 + k) * NS for k in range(5)]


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
    ans = s.playback
    _, traj = published(s)
    t = traj.tfs_sec + 1e-9 * traj.tfs_nanosec
    at = np.clip(t + sign * period, t[0], t[-1])
    at[-1] = t[-1]  # the last point's own: what JTC keeps commanding after the end
    q, qd, qdd = sample_quintic(ans.knots.t, ans.knots.q, ans.knots.qd, ans.knots.qdd, at)
    want = joint_torques(ROBOT, q, qd, qdd).total
    np.testing.assert_allclose(traj.field(3), want, rtol=0, atol=1e-9)
    own = joint_torques(ROBOT, *(traj.field(k) for k in range(3))).total
    assert np.max(np.abs(traj.field(3) - own)) > 1.0  # not the point's own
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


def test_the_hold_sent_on_a_payload_change_is_accepted_whenever_it_arrives():
    s = server()
    s.raw([setpoint_bytes(Q_HOME, np.zeros(4), np.zeros(4))])
    s.set_payload(mass=0.0)
    stamp, traj = published(s)
    for delivery in (0.0, 0.002, 0.05, 1.0):  # s from publication to the controller's receipt
        now = s.outputs.now + int(delivery * NS)
        assert validate_trajectory(traj, controller(), now) is None, delivery
    assert stamp == 0  # started by the controller on receipt


def test_a_payload_change_during_playback_reaches_the_controller_at_its_end():
    s = server()
    s.raw([planner_bytes(0.1)])
    n = len(s.outputs.trajectories)
    assert s.set_payload(mass=0.0) is None
    assert len(s.outputs.trajectories) == n  # the controller plays what it has
    assert s.playback.robot.payload_mass == ROBOT.payload_mass
    while s.playback is not None:
        s.outputs.now += int(0.002 * NS)
        s.playback_tick()
    stamp, traj = published(s)
    assert len(s.outputs.trajectories) == n + 1 and len(traj) == 1
    assert validate_trajectory(traj, controller(), s.outputs.now) is None
    q_end = s.last_command[1]
    want = hold_torques(ROBOT.with_payload(mass=0.0), [q_end]).total[0]
    np.testing.assert_allclose(traj.field(0)[0], q_end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.field(3)[0], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.outputs.commands[-1], want, rtol=0, atol=1e-9)


def test_a_playback_without_a_payload_change_ends_without_a_hold_trajectory():
    s = server()
    s.raw([planner_bytes(0.1)])
    n = len(s.outputs.trajectories)
    s.set_payload(mass=0.0)
    s.raw([planner_bytes(0.1)])  # answered with the new payload: nothing left to send
    while s.playback is not None:
        s.outputs.now += int(0.002 * NS)
        s.playback_tick()
    assert len(s.outputs.trajectories) == n + 1
    want = hold_torques(ROBOT.with_payload(mass=0.0), [s.last_command[1]]).total[0]
    np.testing.assert_allclose(s.outputs.commands[-1], want, rtol=0, atol=1e-9)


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
    k = play.knots
    s.outputs.now = receipt + int(0.02 * NS)  # inside the blend, before the start
    s.playback_tick()
    got = s.outputs.states[-1][2]
    before = ((receipt - play.start_ns) / NS, measured, qd_m, np.zeros(4), None)
    want = jtc_sample(
        k.t[:1], k.q[:1], k.qd[:1], k.qdd[:1], None, (s.outputs.now - play.start_ns) / NS, before
    )
    np.testing.assert_allclose(got, want.q[0], atol=1e-9)
    assert np.max(np.abs(got - measured)) > 1e-4  # moving towards the first point


def test_a_blend_from_the_last_command_starts_at_receipt_as_jtc_does():
    """Commanded long before (a stamp of its own), the last command is where JTC is at receipt:
    the blend to the first point runs from receipt to the start, not from the command's stamp."""
    from pt1300_dynamics.control.jtc import jtc_sample

    s = server(start_lead=0.1)
    q0 = Q_HOME + [0.0, 0.02, -0.02, 0.05]
    s.raw([setpoint_bytes(q0, np.zeros(4), np.zeros(4), sec=1)])  # 1970: long before now
    receipt = s.outputs.now
    s.raw([planner_bytes(0.1)])
    play = s.playback
    k = play.knots
    s.outputs.now = receipt + 1_000_000  # 1 ms into a 100 ms blend
    s.playback_tick()
    got = s.outputs.states[-1][2]
    before = ((receipt - play.start_ns) / NS, q0, np.zeros(4), np.zeros(4), None)
    elapsed = (s.outputs.now - play.start_ns) / NS
    want = jtc_sample(k.t[:1], k.q[:1], k.qd[:1], k.qdd[:1], None, elapsed, before)
    np.testing.assert_allclose(got, want.q[0], atol=1e-9)
    assert np.max(np.abs(got - q0)) < 0.01 * np.max(np.abs(k.q[0] - q0))  # barely moved yet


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


# ------------------------------------------------------------------------------ passes
def _stream_message(rng, k, t, kind):
    """A good setpoint of one of several layouts, stamped ``t`` (s); its values, node order."""
    q = near_home(rng, 1, 0.02)[0]
    qd = rng.normal(0.0, 0.5, 4) if kind in ('rated', 'velocities') else None
    qdd = rng.normal(0.0, 2.0, 4) if kind == 'rated' else None
    names = ('joint_4', 'joint_2', 'joint_1', 'joint_3') if kind == 'velocities' else NAMES
    frame = 'tool0' if kind == 'frame' else 'base'
    ns = int(round(t * 1e9))
    data = setpoint_bytes(q, qd, qdd, names=names, frame_id=frame, sec=ns // NS, nanosec=ns % NS)
    return data, (ns, frame, q, qd, qdd)


def _bad_messages():
    """Setpoints each refused for one reason, and the kind."""
    q = Q_HOME
    beyond = q.copy()
    beyond[0] = ROBOT.limits.position_upper[0] + 0.1
    empty = np.empty((1, 0))
    return [
        (setpoint_bytes(q, sec=-1), 'time'),
        (setpoint_bytes([q[0], np.nan, q[2], q[3]]), 'not_finite'),
        (setpoint_bytes(q, [np.inf, 0, 0, 0], np.zeros(4)), 'not_finite'),
        (setpoint_bytes(beyond), 'limits'),
        (setpoint_bytes(elbow_violation()), 'limits'),
        (setpoint_bytes(q, np.full(4, 1e200), np.zeros(4)), 'not_finite'),  # torque overflows
        (setpoint_bytes(q, names=('joint_1', 'joint_2', 'joint_3', 'elbow')), 'joint_names'),
        (setpoint_bytes(q, names=('joint_1', 'joint_1', 'joint_3', 'joint_4')), 'joint_names'),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [0], [0], q[None, :3], empty, empty, empty
            ),
            'array_length',
        ),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [0], [0], q[None], np.zeros((1, 3)), empty, empty
            ),
            'array_length',
        ),
        (
            cdr.build_joint_trajectory(
                1, 0, 'base', list(NAMES), [], [], np.empty((0, 4)), *(np.empty((0, 0)),) * 3
            ),
            'empty',
        ),
        (trajectory_bytes(n=MAX_POINTS + 1), 'too_many_points'),
        (setpoint_bytes(q)[:30], 'malformed'),
        (setpoint_bytes(q)[:-1], 'malformed'),
        (b'\x00\x00' + setpoint_bytes(q)[2:], 'malformed'),  # not marked little-endian CDR
        (b'\x01\x01' + setpoint_bytes(q)[2:], 'malformed'),
    ]


def _assert_served_alike(a, b):
    """Two servers published, refused and counted the same, and hold the same state."""
    oa, ob = a.outputs, b.outputs
    assert [x[:2] for x in oa.states] == [x[:2] for x in ob.states]
    for x, y in zip(oa.states, ob.states):
        np.testing.assert_array_equal(x[2], y[2])
        np.testing.assert_array_equal(x[3], y[3])
        assert_torques_close(x[4], y[4])
    # the same refusals, worded alike; a torque found not finite is refused when its run of
    # setpoints is computed, after the refusals of the pass's later messages
    assert sorted(oa.lines) == sorted(ob.lines) and oa.failures == ob.failures == []
    assert len(oa.trajectories) == len(ob.trajectories)
    fields = ('received', 'published', 'rejected', 'rejected_by_kind')
    assert [getattr(a.accounting, f) for f in fields] == [getattr(b.accounting, f) for f in fields]
    (ta, qa), (tb, qb) = a.stream.state(), b.stream.state()
    assert ta == tb and all(np.array_equal(x, y) for x, y in zip(qa, qb))
    assert (a.playback is None) == (b.playback is None)
    assert (a.last_command is None) == (b.last_command is None)
    if a.last_command is not None:
        assert a.last_command[0] == b.last_command[0]
        np.testing.assert_array_equal(a.last_command[1], b.last_command[1])


def _check_answers(s, sent):
    """Every setpoint of ``sent`` answered once, in order, with the torque the joint must deliver.

    Rates not sent come from the stream: then the torque of the answer's own rates (what the
    published velocity says, and the acceleration through the inertial part's M(q)^-1).
    """
    got = s.outputs.states
    assert [x[:2] for x in got] == [x[:2] for x in sent]
    for (_, _, q, qd, qdd), (_, _, gq, gqd, torques) in zip(sent, got):
        np.testing.assert_array_equal(gq, q)
        if qd is not None:
            np.testing.assert_array_equal(gqd, qd)
        if qd is not None and qdd is not None:
            want = joint_torques(ROBOT, q, qd, qdd)
            for part in want._fields:
                np.testing.assert_allclose(getattr(torques, part), getattr(want, part), atol=1e-9)


@pytest.mark.parametrize('seed', range(3))
def test_passes_of_any_size_answer_and_refuse_as_one_message_per_pass(seed):
    rng = np.random.default_rng(seed)
    kinds = ('plain', 'rated', 'velocities', 'frame')
    bad = _bad_messages()
    t, sent, passes, refused = 10_000.0, [], [], []
    for size in (1, 2, 7, 40, 3, 120):
        messages = []
        for _ in range(size):
            if rng.random() < 0.15:
                data, kind = bad[int(rng.integers(0, len(bad)))]
                messages.append(data)
                refused.append(kind)
                continue
            t += 1e-3
            data, row = _stream_message(rng, len(sent), t, kinds[int(rng.integers(0, 4))])
            messages.append(data)
            sent.append(row)
        passes.append(messages)
    by_pass, one = server(max_points=MAX_POINTS), server(max_points=MAX_POINTS)
    for messages in passes:
        by_pass.raw(messages)
        for m in messages:
            one.raw([m])
    _check_answers(by_pass, sent)
    _assert_served_alike(by_pass, one)
    assert max(by_pass.outputs.publishes) > 1  # answered in one computation, else not tested
    assert by_pass.accounting.rejected_by_kind == {k: refused.count(k) for k in set(refused)}
    assert sorted(line.split(')')[0] for line in by_pass.outputs.lines) == sorted(
        f'rejected message ({k}' for k in refused
    )
    assert by_pass.pass_max == 120 and by_pass.accounting.received == len(sent) + len(refused)


@pytest.mark.parametrize('where', ['first', 'middle', 'last'])
@pytest.mark.parametrize('rates', ['given', 'estimated'])
def test_a_non_finite_torque_refuses_only_its_setpoint_and_leaves_no_trace(where, rates):
    """Accelerations estimated: the refused setpoint's position is not in the stream either."""
    rng = np.random.default_rng(5)
    t, sent, messages = 500.0, [], []
    for _ in range(9):
        t += 1e-3
        q, qd = near_home(rng, 1, 0.02)[0], rng.normal(0.0, 0.5, 4)
        qdd = rng.normal(0.0, 2.0, 4) if rates == 'given' else None
        ns = int(round(t * 1e9))
        messages.append(setpoint_bytes(q, qd, qdd, sec=ns // NS, nanosec=ns % NS))
        sent.append((ns, 'base', q, qd, qdd))
    ns = int(round((t + 1e-3) * 1e9))
    qdd = np.zeros(4) if rates == 'given' else None
    huge = setpoint_bytes(Q_HOME, np.full(4, 1e200), qdd, sec=ns // NS, nanosec=ns % NS)
    at = {'first': 0, 'middle': 4, 'last': 9}[where]
    messages.insert(at, huge)
    by_pass, one = server(), server()
    with np.errstate(over='raise', invalid='raise'):  # silenced where the torque is refused
        by_pass.raw(messages)
        for m in messages:
            one.raw([m])
    _check_answers(by_pass, sent)
    _assert_served_alike(by_pass, one)
    assert by_pass.accounting.rejected_by_kind == {'not_finite': 1}
    assert 'torque is not finite' in by_pass.accounting.last_rejection


def test_zero_stamps_in_a_pass_are_answered_at_the_clock_and_kept_zero():
    s = server()
    q = [Q_HOME + [0.0, 0.0, 0.0, 1e-3 * k] for k in range(3)]
    s.raw([setpoint_bytes(x, sec=0, nanosec=0, tfs=(0, 1000 * k)) for k, x in enumerate(q)])
    assert [x[0] for x in s.outputs.states] == [0, 0, 0]
    times, _ = s.stream.state()
    assert times == [T0 * 1e-9 + 1e-6 * k for k in range(3)]  # now + time_from_start


def test_pass_max_is_the_largest_pass_since_the_last_reset():
    s = server()
    assert s.pass_max == 0
    for size, want in ((3, 3), (1, 3), (17, 17), (5, 17)):
        s.raw([setpoint_bytes(Q_HOME, sec=1 + k) for k in range(size)])
        assert s.pass_max == want
    s.pass_max = 0  # what the node's diagnostics do each period
    s.raw([setpoint_bytes(Q_HOME), b'garbage'])
    assert s.pass_max == 2 and s.accounting.rejected_by_kind == {'malformed': 1}


def test_positions_only_setpoints_take_their_rates_from_the_stream():
    s = server()
    rate = np.array([0.2, -0.1, 0.05, 0.4])
    for k in range(4):  # a straight line in joint space at 1 kHz
        ns = 10 * NS + k * 1_000_000
        s.raw([setpoint_bytes(Q_HOME + rate * 1e-3 * k, sec=ns // NS, nanosec=ns % NS)])
    _, _, q, qd, torques = s.outputs.states[-1]
    np.testing.assert_allclose(qd, rate, rtol=1e-6)
    # the acceleration of a straight line is 0: the torque of (q, rate, 0)
    want = joint_torques(ROBOT, q, rate, np.zeros(4)).total
    np.testing.assert_allclose(torques.total, want, rtol=0, atol=1e-6 * np.abs(want).max())


def test_a_setpoint_exactly_at_a_limit_is_inside():
    lim = ROBOT.limits
    at_upper, at_lower = Q_HOME.copy(), Q_HOME.copy()
    at_upper[[0, 3]] = lim.position_upper[[0, 3]]
    at_lower[[0, 3]] = lim.position_lower[[0, 3]]
    s = server()
    s.raw([setpoint_bytes(at_upper), setpoint_bytes(at_lower)])
    assert s.accounting.rejected == 0 and len(s.outputs.states) == 2


def test_a_payload_set_whole_applies_from_the_next_message():
    s = server()
    com, inertia = [0.1, 0.0, -0.2], np.diag([5.0, 6.0, 7.0])
    s.set_payload(120.0, com, inertia)
    qd, qdd = np.array([0.1, -0.3, 0.4, 0.2]), np.array([1.0, 2.0, -3.0, 0.5])
    s.raw([setpoint_bytes(Q_HOME, qd, qdd)])
    want = joint_torques(ROBOT.with_payload(120.0, com, inertia), Q_HOME, qd, qdd).total
    np.testing.assert_allclose(s.outputs.states[-1][4].total, want, rtol=0, atol=1e-9)
    other = joint_torques(ROBOT.with_payload(120.0), Q_HOME, qd, qdd).total
    assert np.max(np.abs(want - other)) > 1.0  # the COM and inertia are in


# ------------------------------------------------------------------------------ trajectory answers
def test_a_positions_only_answer_has_the_input_points_and_two_added_knots():
    s = server(resample_period=0.0)
    data = planner_bytes(0.1)
    s.raw([data])
    _, traj = published(s)
    sent = cdr.parse_joint_trajectory(data)
    t = traj.tfs_sec + 1e-9 * traj.tfs_nanosec
    t_in = sent.tfs_sec + 1e-9 * sent.tfs_nanosec
    assert len(traj) == len(sent) + 2
    at = np.searchsorted(t, t_in)
    np.testing.assert_allclose(t[at], t_in, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(traj.field(0)[at], sent.field(0))
    # the whole answer is the rest-to-rest spline of the core, its torque at every point
    want = rest_to_rest_spline(t_in, sent.field(0))
    np.testing.assert_allclose(t, want.t, rtol=0, atol=1e-9)
    for k, part in ((0, want.q), (1, want.qd), (2, want.qdd)):
        np.testing.assert_allclose(traj.field(k), part, rtol=0, atol=1e-9)
    ans = s.outputs.answers[-1]
    np.testing.assert_allclose(
        ans.torques.total, joint_torques(ROBOT, want.q, want.qd, want.qdd).total, atol=1e-9
    )


def test_an_answer_with_rates_keeps_the_input_points():
    s = server(resample_period=0.0, interfaces=('position',))
    data = planner_bytes(0.1, rates=True)
    s.raw([data])
    _, traj = published(s)
    sent = cdr.parse_joint_trajectory(data)
    assert len(traj) == len(sent) and traj.widths[3] == 0
    for k in range(3):
        np.testing.assert_array_equal(traj.field(k), sent.field(k))
    np.testing.assert_array_equal(traj.tfs_nanosec, sent.tfs_nanosec)  # bit for bit


def test_a_resampled_answer_keeps_the_input_points_with_the_torque_at_every_point():
    s = server(resample_period=0.004, interfaces=('position', 'velocity'))
    data = planner_bytes(0.1, rates=True)
    s.raw([data])
    _, traj = published(s)
    sent = cdr.parse_joint_trajectory(data)
    t = traj.tfs_sec + 1e-9 * traj.tfs_nanosec
    t_in = sent.tfs_sec + 1e-9 * sent.tfs_nanosec
    assert np.all(np.diff(t) <= 0.004 + 1e-9) and len(t) > len(t_in)  # finer where it matters
    at = np.searchsorted(t, t_in - 1e-9)
    np.testing.assert_allclose(t[at], t_in, rtol=0, atol=1e-9)  # every input point kept
    np.testing.assert_allclose(traj.field(0)[at], sent.field(0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.field(1)[at], sent.field(1), rtol=0, atol=1e-12)
    ans = s.outputs.answers[-1]
    p = ans.points
    np.testing.assert_allclose(
        ans.torques.total, joint_torques(ROBOT, p.q, p.qd, p.qdd).total, atol=1e-9
    )


def test_trajectory_refusals_name_their_kind():
    s = server(resample_period=1e-4, max_points=1000)  # 0.8 s at 0.1 ms: 8001 points
    s.raw([planner_bytes(0.1)])
    assert s.accounting.rejected_by_kind == {'too_many_points': 1}
    assert 'max_points' in s.outputs.lines[-1] and s.outputs.trajectories == []
    traj = cdr.parse_joint_trajectory(planner_bytes(0.1, rates=True))
    huge = np.full((9, 4), 1e200)
    huge[-1] = 0.0  # at rest at the end: refused for its torque alone
    data = cdr.build_joint_trajectory(
        0,
        0,
        'base',
        NAMES,
        traj.tfs_sec,
        traj.tfs_nanosec,
        traj.field(0),
        huge,
        huge,
        np.empty((9, 0)),
    )
    s = server()
    s.raw([data])
    assert s.accounting.rejected_by_kind == {'not_finite': 1}
    assert s.outputs.trajectories == [] and s.playback is None


def test_playback_waits_for_its_start_samples_the_knots_and_ends_once():
    s = server(start_lead=0.05)
    s.raw([planner_bytes(0.1)])
    start = s.playback.start_ns
    assert s.playback_tick(start - 1) is None and s.outputs.states == []  # nothing to blend from
    k = s.playback.knots
    mid = start + 120_000_000
    s.playback_tick(mid)
    stamp, _, q, qd, torques = s.outputs.states[-1]
    want = sample_quintic(k.t, k.q, k.qd, k.qdd, 0.12)
    assert stamp == mid
    np.testing.assert_allclose(q, want[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(torques.total, joint_torques(ROBOT, *want).total, atol=1e-9)
    s.playback_tick(start + 10 * NS)
    assert s.outputs.states[-1][0] == start + int(round(k.t[-1] * NS))  # the end, once
    n = len(s.outputs.states)
    assert s.playback is None and s.playback_tick(start + 20 * NS) is None
    assert len(s.outputs.states) == n and s.outputs.timer is False


def test_an_input_of_max_points_points_1_ms_apart_is_answered_with_its_refined_effort():
    # positions only, as a planner sends them: the effort's refinement adds points beyond the
    # input's count, which max_points bounds, not the answer's
    n = 50_000
    s = server(max_points=n, resample_period=0.004)  # the node's defaults
    s.raw([planner_bytes(0.001, n=n)])
    assert s.accounting.rejected_by_kind == {}, s.outputs.lines[-3:]
    _, traj = published(s)
    assert len(traj) > n + 3  # the refinement added points: the case the bound must allow
