"""pt1300 record and excite --send on a ROS graph, in process: a recorder and a sender against
a test publisher and subscriber (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, this run's domain)."""

import threading

import numpy as np
import pytest
from ros_fixtures import DOMAIN_ID, Client, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.ident import bag

pytestmark = requires_ros
pytest.importorskip('rosbags')
NAMES = list(pt.load_robot().joint_names)


@pytest.fixture
def ros_env(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture
def client(ros_env):
    c = Client('pt1300_test_record_send')
    yield c
    c.close()


def in_thread(fn, **kwargs):
    """Run ``fn(**kwargs)`` in a thread; returns (thread, box with 'result' or 'error')."""
    box = {}

    def run():
        try:
            box['result'] = fn(**kwargs)
        except BaseException as exc:  # handed to the test
            box['error'] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, box


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_record_writes_the_published_joint_states_with_their_header_stamps(
    client, tmp_path, storage
):
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState

    from pt1300_dynamics.ros.record import record

    pub = client.node.create_publisher(JointState, '/joint_states', 10)
    stop, ready = threading.Event(), threading.Event()
    out = tmp_path / 'rec'
    thread, box = in_thread(
        record, topic='/joint_states', out=out, storage=storage, wait=10.0, stop=stop, ready=ready
    )
    assert client.spin_until(lambda: ready.is_set() or 'error' in box, 15.0), box
    assert client.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    n = 50
    rng = np.random.default_rng(0)
    q, qd, tau = (rng.normal(size=(n, 4)) for _ in range(3))
    sent = []
    for k in range(n):
        msg = JointState()
        # stamps of the sampling instants, unrelated to when the recorder receives them
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100, 5_000_000 * k + 1234
        msg.name = NAMES[::-1]
        msg.position, msg.velocity, msg.effort = (a[k, ::-1].tolist() for a in (q, qd, tau))
        pub.publish(msg)
        sent.append(100 + (5_000_000 * k + 1234) * 1e-9)
        client.spin_for(0.002)
    # reliable and acknowledged: every message reached the recorder's reader
    assert pub.wait_for_all_acked(Duration(seconds=5))
    client.spin_for(0.3)
    stop.set()
    thread.join(10.0)
    assert 'error' not in box, box.get('error')
    rec = box['result']
    assert (rec.path, rec.msgtype, rec.count, rec.storage) == (
        out,
        'sensor_msgs/msg/JointState',
        n,
        storage,
    )
    got = bag.read_joint_states(out, '/joint_states', NAMES)
    np.testing.assert_array_equal(got.t, bag.stamp_seconds(100, np.arange(n) * 5_000_000 + 1234))
    np.testing.assert_allclose(got.t, sent, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.q, q)
    np.testing.assert_array_equal(got.qd, qd)
    np.testing.assert_array_equal(got.tau, tau)
    meta = (out / 'metadata.yaml').read_text()
    assert f'storage_identifier: {storage}' in meta and 'reliability: reliable' in meta


def test_record_says_when_nothing_publishes_the_topic(ros_env, tmp_path):
    from pt1300_dynamics.ros.record import record

    with pytest.raises(TimeoutError, match='no publisher of /nobody_here within 0.5 s'):
        record('/nobody_here', tmp_path / 'x', wait=0.5)
    assert not (tmp_path / 'x').exists()


def test_send_publishes_the_faded_excitation_as_a_trajectory_jtc_accepts(client):
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.control.jtc import JtcConfig, trajectory_view, validate_trajectory
    from pt1300_dynamics.ident import excitation as ex
    from pt1300_dynamics.ros.send import joint_trajectory_message, send_trajectory

    robot = pt.load_robot()
    period = 4.0
    rng = np.random.default_rng(3)
    lim = robot.limits
    q0 = 0.5 * (lim.position_lower + lim.position_upper)
    q0[2] = q0[1] + 0.5 * (lim.elbow_lower + lim.elbow_upper)  # mid-range elbow, as designed
    coefficients = (q0, 0.05 * rng.normal(size=(4, 2)), 0.05 * rng.normal(size=(4, 2)))
    t = np.arange(0.0, period, 0.02)
    excitation = ex.Excitation(
        t,
        *ex.fourier_series(coefficients, period, t),
        period,
        coefficients,
        condition=0.0,
        margins={},
        improved=False,
        message='a hand-made series',
    )
    faded = ex.faded_excitation(robot, excitation, periods=1, fade=2.0)
    msg = joint_trajectory_message(NAMES, faded.t, faded.q, faded.qd, faded.qdd)
    topic = '/arm_controller/joint_trajectory'
    inbox = client.listen(JointTrajectory, topic)
    thread, box = in_thread(send_trajectory, topic=topic, msg=msg, wait=10.0)
    assert client.spin_until(lambda: inbox, 15.0), box
    thread.join(10.0)
    assert box.get('result') == 1, box
    got = inbox[0]
    assert list(got.joint_names) == NAMES and len(got.points) == len(faded.t)
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (0, 0)  # start on receipt
    view = trajectory_view(got)
    for field, want in (('positions', faded.q), ('velocities', faded.qd)):
        np.testing.assert_array_equal(view.field(field), want)
    np.testing.assert_array_equal(view.field('accelerations'), faded.qdd)
    assert view.counts[:, 3].max() == 0  # no effort: no feedforward
    tfs = view.tfs_sec + 1e-9 * view.tfs_nanosec
    np.testing.assert_allclose(tfs, faded.t, rtol=0, atol=1e-9)
    config = JtcConfig(
        joints=NAMES, command_interfaces=('effort',), state_interfaces=('position', 'velocity')
    )
    assert validate_trajectory(view, config, now_ns=10**18) is None


def test_send_reaches_a_subscriber_discovered_after_the_first(client):
    """The controller and a monitor of its topic: publishing at the first match would leave
    the one discovered a moment later without the (volatile) trajectory."""
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.ros.send import joint_trajectory_message, send_trajectory

    t = np.linspace(0.0, 1.0, 11)
    q = np.zeros((11, 4))
    msg = joint_trajectory_message(NAMES, t, q, q, q)
    topic = '/late/joint_trajectory'
    first = client.listen(JointTrajectory, topic)
    thread, box = in_thread(send_trajectory, topic=topic, msg=msg, wait=10.0, settle=2.0)
    assert client.spin_until(lambda: client.node.count_publishers(topic) > 0, 10.0)
    client.spin_for(0.2)  # the sender has matched the first by now
    second = client.listen(JointTrajectory, topic)
    assert client.spin_until(lambda: first and second, 15.0), box
    thread.join(10.0)
    assert box.get('result') == 2, box
    assert len(first) == len(second) == 1 and len(second[0].points) == 11


def test_send_waits_for_as_many_subscribers_as_asked(client):
    """``subscribers=2``: the second, matched a second after the first, gets it too."""
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.ros.send import joint_trajectory_message, send_trajectory

    t = np.linspace(0.0, 1.0, 11)
    q = np.zeros((11, 4))
    msg = joint_trajectory_message(NAMES, t, q, q, q)
    topic = '/two/joint_trajectory'
    first = client.listen(JointTrajectory, topic)
    thread, box = in_thread(
        send_trajectory, topic=topic, msg=msg, wait=10.0, subscribers=2, settle=0.0
    )
    assert client.spin_until(lambda: client.node.count_publishers(topic) > 0, 10.0)
    client.spin_for(1.0)
    assert not first, 'published before the second subscriber'
    second = client.listen(JointTrajectory, topic)
    assert client.spin_until(lambda: first and second, 15.0), box
    thread.join(10.0)
    assert box.get('result') == 2, box


def test_pt1300_record_and_excite_send_on_the_command_line(client, tmp_path, capsys):
    import json

    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pt1300_dynamics.cli import main

    # pt1300 record --duration: the messages of a publisher that runs all along
    pub = client.node.create_publisher(JointState, '/cli/joint_states', 10)
    out = tmp_path / 'rec'
    argv = ['record', '--topic', '/cli/joint_states', '--out', str(out), '--duration', '1.5']
    thread, box = in_thread(main, argv=argv + ['--storage', 'sqlite3', '--json'])
    k = 0
    while thread.is_alive() and k < 2000:
        msg = JointState(name=NAMES, position=[0.1 * k] * 4, effort=[1.0] * 4)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 1_000_000 * k
        pub.publish(msg)
        client.spin_for(0.005)
        k += 1
    thread.join(10.0)
    assert box.get('result') == 0, (box, capsys.readouterr().err)
    report = json.loads(capsys.readouterr().out)
    assert report['type'] == 'sensor_msgs/msg/JointState' and report['storage'] == 'sqlite3'
    got = bag.read_joint_states(out, '/cli/joint_states', NAMES)
    assert len(got.t) == report['messages'] > 10
    first = int(round((got.t[0] - 7.0) * 1e3))  # the publisher's k of the first one recorded
    np.testing.assert_allclose(got.t, 7.0 + 1e-3 * (first + np.arange(len(got.t))), atol=1e-9)
    np.testing.assert_allclose(got.q[:, 0], 0.1 * (first + np.arange(len(got.t))), atol=1e-12)

    # pt1300 excite --send: the trajectory written to --out is the one the controller receives
    topic = '/cli_controller/joint_trajectory'
    inbox = client.listen(JointTrajectory, topic)
    csv_path = tmp_path / 'excite.csv'
    argv = ['excite', '--period', '4', '--harmonics', '2', '--maxiter', '1', '--periods', '1']
    argv += ['--fade', '4', '--send', topic, '--out', str(csv_path), '--json']
    thread, box = in_thread(main, argv=argv)
    assert client.spin_until(lambda: inbox or not thread.is_alive(), 60.0), box
    thread.join(10.0)
    assert box.get('result') == 0, (box, capsys.readouterr().err)
    report = json.loads(capsys.readouterr().out)
    assert report['sent'] == topic and report['fade'] == 4.0
    data = np.loadtxt(csv_path, delimiter=',', skiprows=1)
    msg = inbox[0]
    assert len(msg.points) == len(data) == report['samples']
    np.testing.assert_allclose(data[0, 1:5], report['start'], atol=1e-12)
    for k in (0, len(data) // 2, len(data) - 1):
        p = msg.points[k]
        assert p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec == pytest.approx(
            data[k, 0], abs=1e-9
        )
        np.testing.assert_allclose(p.positions, data[k, 1:5], rtol=0, atol=1e-12)
        np.testing.assert_allclose(p.velocities, data[k, 5:9], rtol=0, atol=1e-12)
        np.testing.assert_allclose(p.accelerations, data[k, 9:13], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(msg.points[-1].velocities, np.zeros(4))
