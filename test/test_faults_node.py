"""Faults at start-up and at run time: bad robot configs, payload changes while streaming.

Start-up refusals run the node the way ``ros2 run`` does (the colcon-built executable) and check
the exit status and the message; run-time behaviour is driven in process (see test_fuzz_node).
Longer faults (kill and restart, a subscriber that disappears, streaming under load) are in
bench/reliability.py (``make reliability``).
"""

import subprocess
import sys
import time

import numpy as np
import pytest
from ros_fixtures import (  # noqa: F401
    REPO,
    InProcessNode,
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


def _filled(points):
    """Checked points with their rates filled as the node fills them."""
    from pt1300_dynamics.core.interpolation import JointPoints, fill_rates

    return JointPoints(points.t, points.q, *fill_rates(*points))


def _setpoint(q, qd, qdd, sec):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec = sec
    msg.points = [
        JointTrajectoryPoint(positions=list(q), velocities=list(qd), accelerations=list(qdd))
    ]
    return msg


def _trajectory(q0, n, sec):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec = sec
    for i in range(n):
        p = JointTrajectoryPoint(positions=list(q0 + 0.001 * i))
        p.time_from_start.nanosec = 10_000_000 * i
        msg.points.append(p)
    return msg


def test_payload_change_applies_from_the_next_message_whole(inproc):
    """A payload change applies whole, from the next message on.

    Payload sets interleaved with setpoints and a trajectory: each answer uses one payload, the
    one in force when its message arrived; a running playback keeps the trajectory's.
    """
    from pt1300_dynamics.ros.validate import parse_joint_trajectory
    from rclpy.parameter import Parameter

    node = inproc.node
    robot = pt.load_robot()
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    rng = np.random.default_rng(5)
    masses = [300.0, 0.0, 1234.5, 50.0, 300.0]
    for k, mass in enumerate(masses):
        assert node.set_parameters([Parameter('payload_mass', value=mass)])[0].successful
        qd, qdd = rng.uniform(-1, 1, 4), rng.uniform(-2, 2, 4)
        node.on_joint_trajectory(_setpoint(q, qd, qdd, 100 + k))
        want = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=mass).total
        np.testing.assert_allclose(inproc.outbox['state'][-1].effort, want, atol=1e-9)
    # A trajectory computed at 80 kg, then the payload changes before its playback runs.
    assert node.set_parameters([Parameter('payload_mass', value=80.0)])[0].successful
    msg = _trajectory(q, 20, 200)
    node.on_joint_trajectory(msg)
    assert node.set_parameters([Parameter('payload_mass', value=900.0)])[0].successful
    pts = _filled(parse_joint_trajectory(msg, NAMES, 100))
    np.testing.assert_allclose(
        [p.effort for p in inproc.outbox['trajectory'][-1].points],
        pt.inverse_dynamics(robot, pts.q, pts.qd, pts.qdd, payload_mass=80.0).total,
        atol=1e-9,
    )
    node.playback_tick()  # stamp far in the past: the last point, at the trajectory's mass
    last = inproc.outbox['state'][-1]
    np.testing.assert_allclose(
        last.effort,
        pt.inverse_dynamics(robot, pts.q[-1], pts.qd[-1], pts.qdd[-1], payload_mass=80.0).total,
        atol=1e-9,
    )
    # The next message uses the new mass.
    node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 300))
    np.testing.assert_allclose(
        inproc.outbox['state'][-1].effort,
        pt.inverse_dynamics(robot, q, np.zeros(4), np.zeros(4), payload_mass=900.0).total,
        atol=1e-9,
    )


def test_refused_payload_changes_nothing(inproc):
    from rclpy.parameter import Parameter

    node = inproc.node
    for bad in (-1.0, float('inf'), 1e7):
        res = node.set_parameters([Parameter('payload_mass', value=bad)])[0]
        assert not res.successful and 'payload_mass' in res.reason
        assert node.engine.robot.payload_mass == 300.0
    # Two parameters in one call, one of them bad: neither is applied.
    res = node.set_parameters_atomically(
        [Parameter('payload_mass', value=10.0), Parameter('ik_branch', value='sideways')]
    )
    assert not res.successful
    assert node.engine.robot.payload_mass == 300.0 and node.engine.settings.branch == 'elbow_up'


# ------------------------------------------------------------------- trajectories on the worker
@pytest.fixture()
def held(ros_workspace, monkeypatch):
    """An in-process node, not settled, whose worker stops in fill_rates until ``gate``.

    Yields ``(node, gate, started)``: ``started`` is set when a trajectory reaches the gate.
    """
    import threading

    from pt1300_dynamics.ros import engine

    gate, started = threading.Event(), threading.Event()
    real = engine.fill_rates

    def gated(*args):
        if threading.current_thread().name != 'pt1300-trajectories':
            return real(*args)  # the node's warm-up at start-up
        started.set()
        assert gate.wait(30.0), 'test gate never opened'
        return real(*args)

    monkeypatch.setattr(engine, 'fill_rates', gated)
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
    from pt1300_dynamics.ros.validate import parse_joint_trajectory
    from rclpy.parameter import Parameter

    inproc, gate, started = held
    node, box = inproc.node, inproc.outbox
    robot, q = _q_home()
    traj = _trajectory(q, 20, 200)
    node.on_joint_trajectory(traj)
    assert started.wait(10.0)
    # The payload changes while the trajectory is computed: it keeps the one it arrived with.
    assert node.set_parameters([Parameter('payload_mass', value=900.0)])[0].successful
    node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 300))
    assert len(box['state']) == 1 and box['trajectory'] == []  # answered before the trajectory
    np.testing.assert_allclose(
        box['state'][0].effort,
        pt.inverse_dynamics(robot, q, np.zeros(4), np.zeros(4), payload_mass=900.0).total,
        atol=1e-9,
    )
    gate.set()
    assert node.finish_trajectories(30.0)
    assert len(box['trajectory']) == 1 and box['trajectory'][0].header.stamp.sec == 200
    pts = _filled(parse_joint_trajectory(traj, NAMES, 100))
    np.testing.assert_allclose(
        [p.effort for p in box['trajectory'][0].points],
        pt.inverse_dynamics(robot, pts.q, pts.qd, pts.qdd, payload_mass=300.0).total,
        atol=1e-9,
    )
    assert node.engine.playback is None  # the setpoint came later: no playback of the older message
    # With nothing after it, a trajectory plays back.
    node.on_joint_trajectory(_trajectory(q, 20, 400))
    assert node.finish_trajectories(30.0)
    assert node.engine.playback is not None and node.engine.playback.header.sec == 400
    assert node.accounting.rejected == 0


def test_waiting_trajectories_are_bounded_and_the_older_superseded(held):
    """max_points 30: one 20-point trajectory runs, one waits; a third supersedes the waiting."""
    inproc, gate, started = held
    node, box = inproc.node, inproc.outbox
    _, q = _q_home()
    node.on_joint_trajectory(_trajectory(q, 20, 1))
    assert started.wait(10.0)
    node.on_joint_trajectory(_trajectory(q, 20, 2))
    node.on_joint_trajectory(_trajectory(q, 20, 3))
    assert node.accounting.rejected_by_kind == {'superseded': 1}
    assert 'newer trajectory' in node.accounting.last_rejection
    gate.set()
    assert node.finish_trajectories(30.0)
    assert [m.header.stamp.sec for m in box['trajectory']] == [1, 3]
    assert node.engine.playback.header.sec == 3
    assert node.accounting.received == 3 and node.accounting.rejected == 1


def test_a_bug_in_the_worker_is_reported_and_the_next_message_answered(held, monkeypatch):
    from pt1300_dynamics.ros import engine

    inproc, gate, _ = held
    gate.set()
    node, box = inproc.node, inproc.outbox
    _, q = _q_home()
    real = engine.fill_rates
    calls = []

    def broken_once(*args):
        calls.append(1)
        if len(calls) == 1:
            raise ZeroDivisionError('injected')
        return real(*args)

    monkeypatch.setattr(engine, 'fill_rates', broken_once)
    node.on_joint_trajectory(_trajectory(q, 10, 1))
    assert node.finish_trajectories(30.0)
    assert node.accounting.rejected_by_kind == {'internal': 1} and box['trajectory'] == []
    assert 'ZeroDivisionError: injected' in node.accounting.last_rejection
    node.on_joint_trajectory(_trajectory(q, 10, 2))
    assert node.finish_trajectories(30.0)
    assert [m.header.stamp.sec for m in box['trajectory']] == [2]


_RSS_AFTER_FREES = """
import sys
from pt1300_dynamics.ros import runtime
def rss_mb():
    for line in open('/proc/self/status'):
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
fixed = sys.argv[1] == 'fixed' and runtime.fix_mmap_threshold()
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


def test_a_large_answer_is_published_without_holding_the_gil():
    """rclpy's publish keeps the GIL while Fast DDS writes (tens of ms for a 50 000-point
    answer here, ~200 ms under load, while the executor answers no setpoint): the worker
    publishes through runtime.publish_serialized, during which another thread runs, and the
    bytes arrive as sent. rclpy's publish is the contrast (the other thread does not run)."""
    import threading

    from ros_fixtures import Client
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.ros import cdr, runtime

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

        assert others_progress(runtime.publish_serialized) > 0
        assert client.spin_until(lambda: got, 20.0), 'the answer did not arrive'
        assert got[0] == data
        assert others_progress(lambda p, d: p.publish(d)) == 0, (
            "rclpy's publish lets go of the GIL now: runtime.publish_serialized can go"
        )
        assert client.spin_until(lambda: len(got) == 2, 20.0)
    finally:
        client.close()


def test_long_trajectories_give_their_memory_back_when_freed(ros_workspace, monkeypatch):
    """malloc_trim runs (on the worker) once a long answer is collected and when its playback
    is replaced; short ones cost no trim."""
    from pt1300_dynamics.ros import runtime

    trims = []
    monkeypatch.setattr(runtime, 'trim_heap', lambda: trims.append(1))
    inproc = InProcessNode({'max_points': 20000}, name='pt1300_trim')
    try:
        node = inproc.node
        _, q = _q_home()
        node.on_joint_trajectory(_trajectory(q, 50, 1))
        assert trims == []
        from trajectory_msgs.msg import JointTrajectoryPoint

        long = _trajectory(q, 0, 2)
        for i in range(runtime.TRIM_POINTS):  # 1 ms apart, at rest
            p = JointTrajectoryPoint(positions=list(q))
            p.time_from_start.sec, p.time_from_start.nanosec = divmod(i * 1_000_000, 10**9)
            long.points.append(p)
        node.on_joint_trajectory(long)
        assert node.accounting.rejected == 0, node.accounting.last_rejection
        assert len(trims) == 1 and node.engine.playback.header.sec == 2
        node.on_joint_trajectory(_setpoint(q, np.zeros(4), np.zeros(4), 3))  # stops playback
        assert node.finish_trajectories(10.0)
        assert len(trims) == 2 and node.engine.playback is None
    finally:
        inproc.close()


def test_huge_rates_are_refused_without_numpy_warnings(inproc):
    """Finite rates so large that the torques overflow: refused as not_finite, stderr clean."""
    import warnings

    node = inproc.node
    _, q = _q_home()
    huge = np.full(4, 1e200)
    traj = _trajectory(q, 3, 7)
    for p in traj.points:
        p.velocities, p.accelerations = list(huge), list(huge)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        node.on_joint_trajectory(_setpoint(q, huge, huge, 6))
        node.on_joint_trajectory(traj)  # on the worker thread
    assert node.accounting.rejected_by_kind == {'not_finite': 2}, node.accounting.rejected_by_kind
    assert [w for w in caught if issubclass(w.category, RuntimeWarning)] == []
