"""Faults at start-up and at run time: bad robot configs, payload changes while streaming.

Start-up refusals run the node the way ``ros2 run`` does (the colcon-built executable) and check
the exit status and the message; run-time behaviour is driven in process (see test_fuzz_node).
Longer faults (kill and restart, a subscriber that disappears, streaming under load) are in
bench/reliability.py (``make reliability``).
"""

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from ros_fixtures import (  # noqa: F401
    REPO,
    Client,
    InProcessNode,
    NodeProcess,
    node_executable,
    requires_ros,
)

import pt1300_dynamics as pt

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
ROBOT_YAML = (REPO / 'config' / 'pt1300.yaml').read_text()


def _edit(old, new):
    assert old in ROBOT_YAML, f'{old!r} not in config/pt1300.yaml any more: update the test'
    return ROBOT_YAML.replace(old, new, 1)


# name -> (file text or None for a missing file, words the refusal must contain)
BAD_CONFIGS = {
    'missing': (None, ['not found', 'nowhere.yaml']),
    'malformed': (ROBOT_YAML + '\n  : [unclosed\n', ['not valid YAML']),
    'not_a_mapping': ('- just\n- a list\n', ['expected a mapping']),
    'negative_mass': (_edit('    mass: 700.0', '    mass: -700.0'), ['turret', 'mass']),
    'not_positive_definite': (
        _edit('    inertia: [60.0, 60.0, 90.0]', '    inertia: [60.0, 60.0, -90.0]'),
        ['turret', 'inertia'],
    ),
    'unreachable_geometry': (
        _edit('  l1: 1.28', '  l1: 0.20').replace('  l2: 1.35', '  l2: 0.20'),
        ['joints.home_pose'],
    ),
    'bad_expression': (_edit('  l0: 0.30', '  l0: __import__("os")'), ['geometry.l0']),
    'python_object_tag': (
        _edit('  l0: 0.30', '  l0: !!python/object/apply:os.getcwd []'),
        ['not valid YAML'],
    ),
}


@pytest.fixture(scope='module')
def refusals(ros_workspace, tmp_path_factory):
    """Start the node once per bad config, all in parallel; collect (exit status, output)."""
    tmp = tmp_path_factory.mktemp('bad_configs')
    exe = str(node_executable(ros_workspace['env']))
    procs = {}
    for name, (text, _) in BAD_CONFIGS.items():
        path = tmp / ('nowhere.yaml' if text is None else f'{name}.yaml')
        if text is not None:
            path.write_text(text)
        procs[name] = subprocess.Popen(
            [exe, '--ros-args', '-p', f'robot_config:={path}'],
            env=ros_workspace['env'],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
    out = {}
    for name, proc in procs.items():
        try:
            text, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            text, _ = proc.communicate()
            text = 'TIMEOUT (the node kept running)\n' + text
        out[name] = (proc.returncode, text)
    return out


@pytest.mark.parametrize('name', sorted(BAD_CONFIGS))
def test_bad_robot_config_stops_start_up_naming_the_field(refusals, name):
    code, text = refusals[name]
    assert code not in (0, None), f'{name}: exit status {code}\n{text}'
    assert 'cannot start' in text, text
    for word in BAD_CONFIGS[name][1]:
        assert word in text, f'{name}: {word!r} not in the refusal:\n{text}'
    assert 'Traceback' not in text, f'{name}: a traceback instead of a message:\n{text}'


def test_python_object_yaml_runs_nothing(refusals, tmp_path):
    """The !!python/object config is refused by the safe loader before anything runs."""
    marker = tmp_path / 'pwned'
    text = _edit('  l0: 0.30', f'  l0: !!python/object/apply:os.system ["touch {marker}"]')
    with pytest.raises(pt.ConfigError, match='not valid YAML'):
        pt.load_robot(_write(tmp_path / 'evil.yaml', text))
    assert not marker.exists()


def _write(path, text):
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------ payload
@pytest.fixture()
def inproc(ros_workspace):
    node = InProcessNode({'payload_mass': 300.0, 'resample_period': 0.0}, name='pt1300_faults')
    yield node
    node.close()


def _setpoint(q, qd, qdd, sec):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec = sec
    msg.points = [
        JointTrajectoryPoint(positions=list(q), velocities=list(qd), accelerations=list(qdd))
    ]
    return msg


def _trajectory(q0, n, stamp_ns=0):
    """Positions only, 10 ms apart; ``stamp_ns`` 0: start on receipt (+ start_lead)."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    for i in range(n):
        p = JointTrajectoryPoint(positions=list(q0 + 0.001 * i))
        p.time_from_start.nanosec = 10_000_000 * i
        msg.points.append(p)
    return msg


def _ahead(k=0):
    """A stamp (ns) far enough ahead that the node starts nothing during the test; k us later."""
    return time.time_ns() + 1000 * 10**9 + 1000 * k


def _stamp_ns(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _answer_effort(robot, msg, mass, period=0.001):
    """What the node must publish as effort for a positions-only ``msg`` (resample_period 0).

    The rest-to-rest spline through its points (two knots added); each point carries the torque
    each joint must deliver at ``t - period`` (a controller with ``[effort]`` applies the effort
    of the next cycle), the last point its own.
    """
    from pt1300_dynamics.core.drive import joint_torques
    from pt1300_dynamics.core.interpolation import rest_to_rest_spline, sample_quintic

    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    k = rest_to_rest_spline(t, np.array([p.positions for p in msg.points]))
    at = np.clip(k.t - period, k.t[0], k.t[-1])
    at[-1] = k.t[-1]
    state = sample_quintic(k.t, k.q, k.qd, k.qdd, at)
    return k, joint_torques(robot, *state, payload_mass=mass).total


def test_payload_change_applies_from_the_next_message_whole(inproc):
    """A payload change applies whole, from the next message on.

    Payload sets interleaved with setpoints and a trajectory: each answer uses one payload, the
    one in force when its message arrived; a running playback keeps the trajectory's, and its
    end holds the final position against gravity with the new payload, sent to the controller
    as a one-point hold.
    """
    from rclpy.parameter import Parameter

    from pt1300_dynamics.core.drive import joint_torques

    node = inproc.node
    robot = pt.load_robot()
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    rng = np.random.default_rng(5)
    masses = [300.0, 0.0, 1234.5, 50.0, 300.0]
    for k, mass in enumerate(masses):
        assert node.set_parameters([Parameter('payload_mass', value=mass)])[0].successful
        qd, qdd = rng.uniform(-1, 1, 4), rng.uniform(-2, 2, 4)
        node.on_joint_trajectory(_setpoint(q, qd, qdd, 100 + k))
        want = joint_torques(robot, q, qd, qdd, payload_mass=mass).total
        np.testing.assert_allclose(inproc.outbox['state'][-1].effort, want, atol=1e-9)
    # A trajectory computed at 80 kg, then the payload changes while it plays.
    assert node.set_parameters([Parameter('payload_mass', value=80.0)])[0].successful
    msg = _trajectory(q, 20)
    node.on_joint_trajectory(msg)
    sent = len(inproc.outbox['trajectory'])
    assert node.set_parameters([Parameter('payload_mass', value=900.0)])[0].successful
    assert len(inproc.outbox['trajectory']) == sent  # nothing sent while it plays
    answer = inproc.outbox['trajectory'][-1]
    knots, effort = _answer_effort(robot, msg, 80.0)
    assert len(answer.points) == len(msg.points) + 2
    np.testing.assert_allclose([p.positions for p in answer.points], knots.q, atol=1e-12)
    np.testing.assert_allclose([p.effort for p in answer.points], effort, atol=1e-9)
    start = _stamp_ns(answer)
    assert node.server.playback.start_ns == start
    node.server.playback_tick(start + 10**9)  # after its end: the hold of its final position
    last = inproc.outbox['state'][-1]
    assert _stamp_ns(last) == start + int(round(knots.t[-1] * 1e9))
    np.testing.assert_allclose(last.position, knots.q[-1], atol=1e-12)
    np.testing.assert_array_equal(last.velocity, np.zeros(4))
    hold = joint_torques(robot, knots.q[-1], np.zeros(4), np.zeros(4), payload_mass=900.0).total
    np.testing.assert_allclose(last.effort, hold, atol=1e-9)
    assert len(inproc.outbox['trajectory']) == sent + 1
    (point,) = inproc.outbox['trajectory'][-1].points
    np.testing.assert_allclose(point.positions, knots.q[-1], atol=1e-12)
    np.testing.assert_allclose(point.effort, hold, atol=1e-9)
    assert node.server.playback is None
    # The next message uses the new mass.
    node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 300))
    np.testing.assert_allclose(
        inproc.outbox['state'][-1].effort,
        joint_torques(robot, q, np.zeros(4), np.zeros(4), payload_mass=900.0).total,
        atol=1e-9,
    )


@pytest.mark.parametrize('how', ['parameter', 'set_payload'])
def test_a_payload_change_while_holding_reaches_the_controller_in_one_message(inproc, how):
    """Nothing plays: the controller gets a one-point hold at the last commanded position with
    the new hold torque (gravity + payload), one that a default JTC accepts."""
    from pt1300_dynamics.srv import SetPayload
    from rclpy.parameter import Parameter
    from setpoint_fixtures import controller

    from pt1300_dynamics.control.jtc import trajectory_view, validate_trajectory

    node, box = inproc.node, inproc.outbox
    robot = pt.load_robot()
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q + [0.1, 0.05, -0.1, 0.3]
    node.on_joint_trajectory(_setpoint(q, [0.1] * 4, [0.2] * 4, 5))
    assert box['trajectory'] == []
    if how == 'parameter':
        assert node.set_parameters([Parameter('payload_mass', value=0.0)])[0].successful
    else:
        req = SetPayload.Request()
        req.payload.m = 0.0
        assert node.service_callbacks['set_payload'](req, SetPayload.Response()).success
    (hold,) = box['trajectory']
    want = pt.gravity_torque(robot, q, payload_mass=0.0)
    assert list(hold.joint_names) == NAMES and len(hold.points) == 1
    np.testing.assert_array_equal(hold.points[0].positions, q)
    np.testing.assert_array_equal(hold.points[0].velocities, np.zeros(4))
    np.testing.assert_allclose(hold.points[0].effort, want, rtol=0, atol=1e-9)
    now = node.get_clock().now().nanoseconds
    assert validate_trajectory(trajectory_view(hold), controller(), now) is None
    state = box['state'][-1]
    np.testing.assert_allclose(state.effort, want, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(state.position, q)
    loaded = pt.gravity_torque(robot, q, payload_mass=300.0)
    assert np.max(np.abs(loaded - want)) > 100.0  # what a JTC holding the old point kept


def test_refused_payload_changes_nothing(inproc):
    from rclpy.parameter import Parameter

    node = inproc.node
    for bad in (-1.0, float('inf'), 1e7):
        res = node.set_parameters([Parameter('payload_mass', value=bad)])[0]
        assert not res.successful and 'payload_mass' in res.reason
        assert node.server.robot.payload_mass == 300.0
    # Two parameters in one call, one of them bad: neither is applied.
    res = node.set_parameters_atomically(
        [Parameter('payload_mass', value=10.0), Parameter('ik_branch', value='sideways')]
    )
    assert not res.successful
    assert node.server.robot.payload_mass == 300.0 and node.server.settings.branch == 'elbow_up'
    assert inproc.published() == 0  # and sent no hold


# ------------------------------------------------------------------------------ partial goals
def test_a_partial_goal_takes_the_missing_joints_from_the_measured_state(ros_workspace):
    """allow_partial_joints_goal: refused while no state arrived on measured_joint_states_topic;
    then the missing joints come from it (a state of other joints, or NaN, is ignored), and the
    answer names every joint, as a default JTC with partial goals accepts it."""
    from sensor_msgs.msg import JointState
    from setpoint_fixtures import controller
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pt1300_dynamics.control.jtc import trajectory_view, validate_trajectory

    inproc = InProcessNode(
        {'payload_mass': 300.0, 'resample_period': 0.0, 'allow_partial_joints_goal': True},
        name='pt1300_partial',
    )
    try:
        node, box = inproc.node, inproc.outbox
        topics = [s.topic_name for s in node.subscriptions]
        assert '/joint_states' in topics
        _, q = _q_home()
        partial = JointTrajectory(joint_names=['joint_3', 'joint_2'])
        partial.points = [JointTrajectoryPoint(positions=[q[2], q[1]])]
        node.on_joint_trajectory(partial)
        assert node.accounting.rejected_by_kind == {'no_measured_state': 1}
        node.on_measured_state(JointState(name=['gripper'], position=[0.0]))
        node.on_measured_state(JointState(name=NAMES, position=[math.nan] * 4))
        node.on_joint_trajectory(partial)
        assert node.accounting.rejected_by_kind == {'no_measured_state': 2}
        measured = q + [0.2, 0.0, 0.0, -0.3]
        names = ['joint_4', 'gripper', 'joint_1', 'joint_3', 'joint_2']
        position = [measured[3], 0.5, measured[0], measured[2], 9.0]  # joint_2 always given
        node.on_measured_state(JointState(name=names, position=position))
        node.on_joint_trajectory(partial)
        np.testing.assert_array_equal(
            box['state'][-1].position, [measured[0], q[1], q[2], measured[3]]
        )
        move = JointTrajectory(joint_names=['joint_2'])
        for i in range(5):
            p = JointTrajectoryPoint(positions=[q[1] + 0.01 * i])
            p.time_from_start.nanosec = 50_000_000 * i
            move.points.append(p)
        node.on_joint_trajectory(move)
        answer = box['trajectory'][-1]
        assert list(answer.joint_names) == NAMES
        held = np.array([p.positions for p in answer.points])[:, [0, 2, 3]]
        np.testing.assert_allclose(held, np.tile(measured[[0, 2, 3]], (7, 1)), atol=1e-12)
        now = node.get_clock().now().nanoseconds
        assert validate_trajectory(trajectory_view(answer), controller(), now) is None
        assert node.accounting.rejected == 2
    finally:
        inproc.close()


# ------------------------------------------------------------------------------ shutdown
def test_hold_on_shutdown_publishes_the_hold_torque_of_the_last_commanded_position(
    ros_workspace,
):
    """Mid-move: the effort stream's last command is gravity + payload at the last commanded
    position, nothing inertial (an effort controller keeps its last command)."""
    from trajectory_msgs.msg import JointTrajectoryPoint

    inproc = InProcessNode(
        {'payload_mass': 300.0, 'effort_command_topic': 'effort_commands'}, name='pt1300_stop'
    )
    try:
        node, box = inproc.node, inproc.outbox
        robot = pt.load_robot()
        q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
        msg = _trajectory(q, 0)
        for i in range(30):  # 0.29 s, 0.15 rad on every joint
            p = JointTrajectoryPoint(positions=list(q + 0.15 * (i / 29) ** 2))
            p.time_from_start.nanosec = 10_000_000 * i
            msg.points.append(p)
        node.on_joint_trajectory(msg)
        start = node.server.playback.start_ns
        node.server.playback_tick(start + 150_000_000)  # mid-move
        moving = np.array(box['effort_command'][-1].data)
        q_last = np.array(box['state'][-1].position)
        assert node.hold_on_shutdown(timeout=0.1) in (True, False)  # no reader: not asserted
        assert node.server.playback is None
        hold = pt.gravity_torque(robot, q_last, payload_mass=300.0)
        np.testing.assert_allclose(box['effort_command'][-1].data, hold, rtol=0, atol=1e-9)
        state = box['state'][-1]
        np.testing.assert_array_equal(state.position, q_last)
        np.testing.assert_array_equal(state.velocity, np.zeros(4))
        np.testing.assert_allclose(state.effort, hold, rtol=0, atol=1e-9)
        assert np.max(np.abs(moving - hold)) > 1.0  # the move's own torque was not a hold
    finally:
        inproc.close()


def test_sigint_mid_move_leaves_the_hold_torque_of_the_last_commanded_position(
    ros_workspace, tmp_path
):
    """The node as ros2 run starts it, an effort stream, SIGINT while a move plays: the last
    effort command a subscriber receives is gravity + payload at the last commanded position,
    and the node exits cleanly. (No timing is asserted.)"""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    params = tmp_path / 'params.yaml'
    params.write_text(
        '/**:\n  ros__parameters:\n    payload_mass: 300.0\n'  # any namespace
        '    resample_period: 0.0\n    effort_command_topic: /effort_commands\n'
    )
    node = NodeProcess(
        ros_workspace['env'],
        params_file=params,
        log_path=tmp_path / 'node.log',
        ros_args=['-r', '__ns:=/stop'],
    )
    client = Client('pt1300_stop_client')
    try:
        commands = client.listen(Float64MultiArray, '/effort_commands', qos=1000)
        states = client.listen(JointState, '/stop/feedforward/joint_states', qos=1000)
        pub = client.node.create_publisher(JointTrajectory, '/stop/joint_trajectory', 10)
        assert client.spin_until(lambda: client.matched(pub), 30.0), node.log()
        robot, q = _q_home()
        move = _trajectory(q, 0)
        for i in range(301):  # 3 s, 0.3 rad on every joint
            p = JointTrajectoryPoint(
                positions=list(q + 0.3 * (0.5 - 0.5 * math.cos(math.pi * i / 300)))
            )
            p.time_from_start.sec, p.time_from_start.nanosec = divmod(10_000_000 * i, 10**9)
            move.points.append(p)
        pub.publish(move)
        assert client.spin_until(lambda: len(commands) >= 50, 20.0), node.log()  # mid-move
        moving = np.array(commands[-1].data)
        node.proc.send_signal(signal.SIGINT)
        node.proc.wait(20.0)
        client.spin_for(0.5)
        log = node.stop()
        assert node.proc.returncode == 0, log
        assert 'published the hold torque of the last commanded position' in log, log
        last = states[-1]
        np.testing.assert_array_equal(last.velocity, np.zeros(4))
        hold = pt.gravity_torque(robot, np.array(last.position), payload_mass=300.0)
        np.testing.assert_allclose(commands[-1].data, hold, rtol=0, atol=1e-9)
        np.testing.assert_allclose(last.effort, hold, rtol=0, atol=1e-9)
        assert np.max(np.abs(moving - hold)) > 1.0  # the move's own torque was not a hold
    finally:
        client.close()
        node.stop()


# ------------------------------------------------------------------- trajectories on the worker
@pytest.fixture()
def held(ros_workspace, monkeypatch):
    """An in-process node, not settled, whose worker stops computing a trajectory until ``gate``.

    Yields ``(node, gate, started)``: ``started`` is set when a trajectory reaches the gate.
    """
    import threading

    from pt1300_dynamics.control import server

    gate, started = threading.Event(), threading.Event()
    real = server.compute_trajectory

    def gated(*args):
        if threading.current_thread().name == 'pt1300-trajectories':
            started.set()
            assert gate.wait(30.0), 'test gate never opened'
        return real(*args)

    monkeypatch.setattr(server, 'compute_trajectory', gated)
    node = InProcessNode(
        {'payload_mass': 300.0, 'max_points': 30, 'resample_period': 0.0},
        name='pt1300_worker',
        settle=False,
    )
    yield node, gate, started
    gate.set()
    node.close()


def _q_home():
    robot = pt.load_robot()
    return robot, pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q


def test_setpoints_are_answered_while_a_trajectory_is_computed(held):
    """The stream does not wait for a trajectory; the later setpoint wins the playback."""
    from rclpy.parameter import Parameter

    from pt1300_dynamics.core.drive import joint_torques

    inproc, gate, started = held
    node, box = inproc.node, inproc.outbox
    robot, q = _q_home()
    traj = _trajectory(q, 20)
    received = node.get_clock().now().nanoseconds
    node.on_joint_trajectory(traj)
    assert started.wait(10.0)
    # The payload changes while the trajectory is computed: it keeps the one it arrived with.
    assert node.set_parameters([Parameter('payload_mass', value=900.0)])[0].successful
    node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 300))
    assert len(box['state']) == 1 and box['trajectory'] == []  # answered before the trajectory
    np.testing.assert_allclose(
        box['state'][0].effort,
        joint_torques(robot, q, np.zeros(4), np.zeros(4), payload_mass=900.0).total,
        atol=1e-9,
    )
    gate.set()
    assert node.finish_trajectories(30.0)
    (answer,) = box['trajectory']
    assert _stamp_ns(answer) >= received + 100_000_000  # receipt + start_lead, explicit
    _, effort = _answer_effort(robot, traj, 300.0)
    np.testing.assert_allclose([p.effort for p in answer.points], effort, atol=1e-9)
    assert node.server.playback is None  # the setpoint came later: the older one does not play
    # With nothing after it, a trajectory plays back, from the start written in its answer.
    node.on_joint_trajectory(_trajectory(q, 20))
    assert node.finish_trajectories(30.0)
    assert node.server.playback.start_ns == _stamp_ns(box['trajectory'][-1])
    assert node.accounting.rejected == 0


def test_waiting_trajectories_are_bounded_and_the_older_superseded(held):
    """max_points 30: one 20-point trajectory runs, one waits; a third supersedes the waiting."""
    inproc, gate, started = held
    node, box = inproc.node, inproc.outbox
    _, q = _q_home()
    stamps = [_ahead(k) for k in range(3)]
    node.on_joint_trajectory(_trajectory(q, 20, stamps[0]))
    assert started.wait(10.0)
    node.on_joint_trajectory(_trajectory(q, 20, stamps[1]))
    node.on_joint_trajectory(_trajectory(q, 20, stamps[2]))
    assert node.accounting.rejected_by_kind == {'superseded': 1}
    assert 'newer trajectory' in node.accounting.last_rejection
    gate.set()
    assert node.finish_trajectories(30.0)
    assert [_stamp_ns(m) for m in box['trajectory']] == [stamps[0], stamps[2]]
    assert node.server.playback.start_ns == stamps[2]
    assert node.accounting.received == 3 and node.accounting.rejected == 1


def test_a_bug_in_the_worker_is_reported_and_the_next_message_answered(held, monkeypatch):
    from pt1300_dynamics.control import server

    inproc, gate, _ = held
    gate.set()
    node, box = inproc.node, inproc.outbox
    _, q = _q_home()
    real = server.compute_trajectory
    calls = []

    def broken_once(*args):
        calls.append(1)
        if len(calls) == 1:
            raise ZeroDivisionError('injected')
        return real(*args)

    monkeypatch.setattr(server, 'compute_trajectory', broken_once)
    node.on_joint_trajectory(_trajectory(q, 10, _ahead(1)))
    assert node.finish_trajectories(30.0)
    assert node.accounting.rejected_by_kind == {'internal': 1} and box['trajectory'] == []
    assert 'ZeroDivisionError: injected' in node.accounting.last_rejection
    second = _ahead(2)
    node.on_joint_trajectory(_trajectory(q, 10, second))
    assert node.finish_trajectories(30.0)
    assert [_stamp_ns(m) for m in box['trajectory']] == [second]


_RSS_AFTER_FREES = """
import sys
from pt1300_dynamics.ros import process
def rss_mb():
    for line in open('/proc/self/status'):
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
fixed = sys.argv[1] == 'fixed' and process.fix_mmap_threshold()
start = rss_mb()
for _ in range(3):  # one 50 000-point answer's size, freed each time (as Fast DDS frees it)
    answer = bytes(8_400_000)
    del answer
print(fixed, rss_mb() - start)
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc and /proc')
def test_large_buffers_go_back_to_the_os_with_the_fixed_mmap_threshold():
    """glibc by default raises its mmap threshold on every large free, so the next buffer of that
    size comes from the heap and stays resident once freed; main() fixes the threshold first."""
    grown = {}
    for mode in ('default', 'fixed'):
        out = subprocess.run(
            [sys.executable, '-c', _RSS_AFTER_FREES, mode],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.split()
        assert out[0] == str(mode == 'fixed'), out
        grown[mode] = float(out[1])
    assert grown['default'] > 6.0, grown  # one 8.4 MB buffer kept: what the fix is for
    assert grown['fixed'] < 1.0, grown


_RSS_AFTER_TRIM = """
import sys
from pt1300_dynamics.ros import process
def rss_mb():
    for line in open('/proc/self/status'):
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
process.fix_mmap_threshold()
start = rss_mb()
blocks = [bytearray(16_384) for _ in range(4000)]  # 64 MB below the mmap threshold
kept = blocks[::64]  # a few live blocks spread over the heap: the top is never free
del blocks
freed = rss_mb() - start
released = process.release_free_memory()
print(released, freed, rss_mb() - start, len(kept))
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc and /proc')
def test_the_free_pages_of_a_fragmented_heap_go_back_to_the_os():
    """What a max_points answer leaves: its blocks below the mmap threshold freed around a few
    live ones. glibc keeps those pages resident; release_free_memory gives them back."""
    out = subprocess.run(
        [sys.executable, '-c', _RSS_AFTER_TRIM], check=True, capture_output=True, text=True
    ).stdout.split()
    released, freed, trimmed = out[0] == 'True', float(out[1]), float(out[2])
    assert released
    assert freed > 40.0, out  # the holes stay resident: what the trim is for
    assert trimmed < 0.2 * freed, out


def test_the_node_gives_free_memory_back_once_a_large_message_is_answered(inproc, monkeypatch):
    from pt1300_dynamics.io import cdr
    from pt1300_dynamics.ros import process

    calls = []
    monkeypatch.setattr(process, 'release_free_memory', lambda: calls.append(1) or True)
    node = inproc.node
    robot, q = _q_home()
    for n in (2, 20):  # small messages: nothing to give back
        node.on_joint_trajectory(_trajectory(q, n))
        assert node.finish_trajectories(30.0)
    node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 300))
    assert calls == []
    n = 20_000  # 200 s of a slow drift, within the limits
    ns = np.arange(n, dtype=np.int64) * 10_000_000
    e = np.empty((n, 0))
    big = cdr.build_joint_trajectory(
        0, 0, '', NAMES, ns // 10**9, ns % 10**9, q + 1e-6 * np.arange(n)[:, None], e, e, e
    )
    assert len(big) >= process.LARGE_MESSAGE
    node.on_joint_trajectory(big)
    assert node.finish_trajectories(60.0)
    assert calls == [1]
    node.on_joint_trajectory(_trajectory(q, 20))
    assert node.finish_trajectories(30.0)
    assert calls == [1]  # once per large message


def test_a_large_answer_is_published_without_holding_the_gil():
    """rclpy's publish keeps the GIL while Fast DDS writes (1-2 ms for a 50 000-point answer
    to one local subscriber, tens of ms to the node's subscribers under load, while the
    executor answers no setpoint): the worker publishes through process.publish_serialized,
    during which another thread runs, and the bytes arrive as sent. rclpy's publish is the
    contrast (the other thread never runs).

    The other thread runs only if the OS wakes it within the write, which a machine with CPU
    steal does not always do in 1-2 ms: the write is repeated until it has run, up to
    20 times. rclpy's publish must keep it out on each of 3 writes."""
    import threading

    from ros_fixtures import Client
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.io import cdr
    from pt1300_dynamics.ros import process

    n = 50_000
    t = np.arange(n) * 1e-3
    q = np.tile(np.array([0.1, 1.2, -0.4, 0.3]), (n, 1)) + t[:, None]
    sec, nsec = np.floor(t).astype(int), np.round((t % 1.0) * 1e9).astype(int)
    data = cdr.build_joint_trajectory(7, 8, 'base_link', NAMES, sec, nsec, q, q, q, q)
    client = Client('pt1300_gil')
    try:
        got = []
        client.node.create_subscription(
            JointTrajectory, 'pt1300_gil_test', got.append, 10, raw=True
        )
        pub = client.node.create_publisher(JointTrajectory, 'pt1300_gil_test', 10)
        assert client.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)

        def others_progress(publish):
            """How often another thread ran while ``publish(pub, data)`` was called."""
            ran, inside, done = [0], threading.Event(), threading.Event()

            def other():
                inside.wait()
                while not done.is_set():
                    ran[0] += 1
                    time.sleep(0)  # gives the GIL back at once

            interval = sys.getswitchinterval()
            sys.setswitchinterval(10.0)  # no forced switch: it runs only if the GIL is let go
            thread = threading.Thread(target=other)
            try:
                thread.start()
                inside.set()
                publish(pub, data)
                return ran[0]
            finally:
                done.set()
                sys.setswitchinterval(interval)
                thread.join()

        attempts, contrast = 20, 3
        written = []

        def serialized(p, d):
            written.append(process.publish_serialized(p, d))

        runs = []
        while len(runs) < attempts and not any(runs):
            runs.append(others_progress(serialized))
        assert all(written), "rcl refused the bytes: rclpy's publish was used"
        assert any(runs), f'no other thread ran during {attempts} writes'
        assert client.spin_until(lambda: got, 20.0), 'the answer did not arrive'
        assert got[0] == data
        held = [others_progress(lambda p, d: p.publish(d)) for _ in range(contrast)]
        assert held == [0] * contrast, (
            "rclpy's publish lets go of the GIL now: process.publish_serialized can go"
        )
        assert client.spin_until(lambda: len(got) >= min(len(runs) + contrast, 10), 20.0)
    finally:
        client.close()


def test_huge_rates_are_refused_without_numpy_warnings(inproc):
    """Finite rates so large that the torques overflow: refused as not_finite, stderr clean."""
    import warnings

    node = inproc.node
    _, q = _q_home()
    huge = np.full(4, 1e200)
    traj = _trajectory(q, 3)
    for p in traj.points:  # at rest at its end (else refused as a JTC refuses it)
        p.velocities, p.accelerations = (
            list(huge if p is not traj.points[-1] else 0 * huge),
            list(huge),
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        node.on_joint_trajectory(_setpoint(q, huge, huge, 6))
        node.on_joint_trajectory(traj)  # on the worker thread
    assert node.accounting.rejected_by_kind == {'not_finite': 2}, node.accounting.rejected_by_kind
    assert [w for w in caught if issubclass(w.category, RuntimeWarning)] == []
