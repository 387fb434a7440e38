"""rosbag2 in and out (ident.bag): joint states by their header stamp, as ROS reads them."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques
from pt1300_dynamics.ident import bag
from pt1300_dynamics.ident import excitation as ex
from pt1300_dynamics.ident import identification as idf

pytest.importorskip('rosbags')
ROBOT = pt.load_robot()
NAMES = list(ROBOT.joint_names)
FS = 200.0


def stamps(n, start_ns=1_765_000_000_123_456_789, seed=0):
    """``n`` stamps at FS with +-0.2 ms jitter, as seconds exactly representable by a bag."""
    rng = np.random.default_rng(seed)
    ns = start_ns + np.round((np.arange(n) / FS + rng.uniform(-2e-4, 2e-4, n)) * 1e9)
    ns = ns.astype(np.int64)
    return bag.stamp_seconds(ns // 1_000_000_000, ns % 1_000_000_000)


@pytest.mark.parametrize('storage', bag.STORAGES)
def test_joint_states_round_trip_by_header_stamp_not_receive_time(tmp_path, storage):
    n = 300
    t = stamps(n)
    rng = np.random.default_rng(1)
    q, qd, tau = (rng.normal(size=(n, 5)) for _ in range(3))
    names = ['gripper', NAMES[2], NAMES[0], NAMES[3], NAMES[1]]  # another order, one more joint
    # the bag's own time: received 1-9 ms late, so the bag's order is not the stamps' order
    received = t + rng.uniform(1e-3, 9e-3, n)
    path = bag.write_joint_states(
        tmp_path / 'b', '/joint_states', t, names, q, qd, tau, storage=storage, received=received
    )
    assert path == tmp_path / 'b' and (path / 'metadata.yaml').is_file()
    got = bag.read_joint_states(path, '/joint_states', NAMES)
    columns = [names.index(j) for j in NAMES]
    np.testing.assert_array_equal(got.t, t)  # each message's header.stamp
    np.testing.assert_array_equal(got.q, q[:, columns])
    np.testing.assert_array_equal(got.qd, qd[:, columns])
    np.testing.assert_array_equal(got.tau, tau[:, columns])
    # positions and efforts only: no velocity
    bag.write_joint_states(tmp_path / 'c', '/js', t, NAMES, q[:, :4], None, tau[:, :4], storage)
    t2, q2, qd2, tau2 = bag.read_joint_states(tmp_path / 'c', '/js')
    assert qd2 is None
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(q2, q[:, :4])


def test_seconds_and_stamps_convert_both_ways():
    # sim time: to the nanosecond
    sec = np.array([0, 1, 3, 4_000_000, 4_194_303])
    nsec = np.array([0, 999_999_999, 5, 500_000_001, 123_456_789])
    back = bag.seconds_stamp(bag.stamp_seconds(sec, nsec))
    np.testing.assert_array_equal(back[0], sec)
    np.testing.assert_array_equal(back[1], nsec)
    # epoch stamps: a float of seconds comes back as the same float
    t = 1.765e9 + np.random.default_rng(0).uniform(0.0, 1e5, 1000)
    np.testing.assert_array_equal(bag.stamp_seconds(*bag.seconds_stamp(t)), t)
    s, ns = bag.seconds_stamp([1.9999999999, -0.25])
    np.testing.assert_array_equal(s, [2, -1])
    np.testing.assert_array_equal(ns, [0, 750_000_000])


def _bag_of(path, messages, topic='/joint_states', msgtype=bag.JOINT_STATE):
    store = bag.typestore()
    with bag.BagWriter(path) as writer:
        conn = writer.add_topic(topic, msgtype)
        for k, msg in enumerate(messages):
            writer.write(conn, 1_000_000 * (k + 1), store.serialize_cdr(msg, msgtype))
    return path


def _joint_state(k, names=NAMES, position=None, velocity=(), effort=None, stamp=None):
    store = bag.typestore()
    types = store.types
    n = len(names)
    sec, nsec = (1, 5_000_000 * k) if stamp is None else stamp
    return types[bag.JOINT_STATE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=''
        ),
        name=list(names),
        position=np.asarray(np.full(n, 0.1 * k) if position is None else position, float),
        velocity=np.asarray(velocity, float),
        effort=np.asarray(np.ones(n) if effort is None else effort, float),
    )


@pytest.mark.parametrize(
    'bad, match',
    [
        ({'names': NAMES[:3]}, rf'message 3 \(header.stamp 1.015000000 s\): no joint {NAMES[3]}'),
        ({'names': NAMES + [NAMES[0]]}, 'message 3 .*: a joint named twice'),
        ({'position': [0.0, 0.0, 0.0]}, 'message 3 .*: position has 3 values for 4 joint names'),
        ({'effort': []}, 'message 3 .*: no effort'),
        ({'effort': [1.0, 2.0]}, 'message 3 .*: effort has 2 values for 4 joint names'),
        ({'velocity': [1.0, 2.0, 3.0, 4.0]}, 'message 3 .*: velocity given, unlike'),
        ({'effort': [1.0, np.nan, 0.0, 0.0]}, 'message 3 .*: a value that is not finite'),
        ({'stamp': (1, 10_000_000)}, 'messages 2 and 3 have the same header.stamp'),
    ],
)
def test_the_first_bad_message_is_refused_by_its_index_and_stamp(tmp_path, bad, match):
    messages = [_joint_state(k) for k in range(6)]
    messages[3] = _joint_state(3, **bad)
    if 'stamp' not in bad:  # a later bad message is not the one named
        messages[5] = _joint_state(5, names=NAMES[:2])
    path = _bag_of(tmp_path / 'b', messages)
    with pytest.raises(ValueError, match=match):
        bag.read_joint_states(path, '/joint_states', NAMES)


def test_a_missing_topic_or_another_type_is_refused_by_name(tmp_path):
    path = _bag_of(tmp_path / 'b', [_joint_state(k) for k in range(3)], topic='/arm/joint_states')
    with pytest.raises(ValueError, match='no topic /joint_states; the bag has /arm/joint_states'):
        bag.read_joint_states(path)
    assert len(bag.read_joint_states(path, '/arm/joint_states').t) == 3
    store = bag.typestore()
    header = store.types['std_msgs/msg/Header'](
        stamp=store.types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='x'
    )
    other = _bag_of(tmp_path / 'c', [header], msgtype='std_msgs/msg/Header')
    with pytest.raises(ValueError, match='is std_msgs/msg/Header, expected sensor_msgs'):
        bag.read_joint_states(other)
    with pytest.raises(FileNotFoundError, match='not a rosbag2 directory'):
        bag.read_joint_states(tmp_path)
    with pytest.raises(FileExistsError):
        bag.write_joint_states(path, '/x', [0.0], NAMES, np.zeros((1, 4)), None, np.zeros((1, 4)))


def _installed_type_hash(msgtype):
    """The RIHS01 hash a ROS 2 installation ships for ``msgtype`` (its type description)."""
    package, _, name = msgtype.split('/')
    prefixes = [sys.prefix] + os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    for prefix in filter(None, prefixes):
        path = Path(prefix, 'share', package, 'msg', f'{name}.json')
        if path.is_file():
            hashes = json.loads(path.read_text())['type_hashes']
            return next(h['hash_string'] for h in hashes if h['type_name'] == msgtype)
    pytest.skip(f'no ROS 2 type description of {msgtype} installed')


def test_the_bag_is_what_a_jazzy_recorder_writes_and_rclpy_reads(tmp_path):
    n = 20
    t = stamps(n)
    q, qd, tau = (np.random.default_rng(k).normal(size=(n, 4)) for k in range(3))
    path = bag.write_joint_states(tmp_path / 'b', '/joint_states', t, NAMES, q, qd, tau)
    meta = (path / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'storage_identifier: mcap' in meta
    assert f'message_count: {n}' in meta and 'type: sensor_msgs/msg/JointState' in meta
    assert 'reliability: reliable' in meta and 'durability: volatile' in meta
    digest = _installed_type_hash(bag.JOINT_STATE)
    assert digest in meta.replace('\n        ', ' ').replace(': \n', ': ')
    serialization = pytest.importorskip('rclpy.serialization')
    joint_state = pytest.importorskip('sensor_msgs.msg').JointState
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        raw = [bytes(data) for _, _, data in reader.messages()]
    assert len(raw) == n
    for k, data in enumerate(raw):
        msg = serialization.deserialize_message(data, joint_state)
        sec, nsec = bag.seconds_stamp(t[k])
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nsec)
        assert list(msg.name) == list(NAMES)
        np.testing.assert_array_equal(msg.position, q[k])
        np.testing.assert_array_equal(msg.velocity, qd[k])
        np.testing.assert_array_equal(msg.effort, tau[k])
    # and a message rclpy serializes (what ros2 bag record stores) reads back here
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 250_000_000
    store = bag.typestore()
    back = store.deserialize_cdr(serialization.serialize_message(msg), bag.JOINT_STATE)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (7, 250_000_000)
    np.testing.assert_array_equal(back.effort, tau[-1])


@pytest.fixture(scope='module')
def recording():
    """24 s of a 3-harmonic series at jittered stamps with dropped messages: the nominal robot
    holding 50 kg, torques with 1 % noise, positions from a 2^20-count encoder."""
    pytest.importorskip('scipy')
    rng = np.random.default_rng(11)
    lim = ROBOT.limits
    q0 = 0.5 * (lim.position_lower + lim.position_upper)
    q0[2] = q0[1] + 0.5 * (lim.elbow_lower + lim.elbow_upper)
    coefficients = (q0, 0.25 * rng.normal(size=(4, 3)), 0.25 * rng.normal(size=(4, 3)))
    t = stamps(int(24 * FS), seed=4)
    keep = rng.random(len(t)) > 0.01
    keep[2000:2004] = False
    t = t[keep]
    q, qd, qdd = ex.fourier_series(coefficients, 8.0, t)
    tau = drive_torques(ROBOT, q, qd, qdd, payload_mass=50.0).total
    tau += 0.01 * np.max(np.abs(tau), axis=0) * rng.normal(size=tau.shape)
    counts = 2.0**20 * ROBOT.drive.gear_ratio / (2.0 * np.pi)
    return t, np.round(q * counts) / counts, tau


def test_a_bag_gives_the_measurement_the_csv_of_the_same_samples_gives(recording, tmp_path):
    # identical arrays, so identify gives identical parameters (test_cli_bag.py: to 1e-9)
    t, q, tau = recording
    csv_path = tmp_path / 'measured.csv'
    idf.write_measurement_csv(csv_path, NAMES, t, q, tau)
    bag.write_joint_states(tmp_path / 'bag', '/joint_states', t, NAMES, q, None, tau, 'sqlite3')
    from_csv = idf.read_measurement_csv(csv_path, NAMES)
    from_bag = bag.read_measurement_bag(tmp_path / 'bag', NAMES)
    assert from_bag.filtered == from_csv.filtered and 'filtfilt' in from_bag.filtered
    for a, b in zip(from_csv[:5], from_bag[:5]):
        np.testing.assert_array_equal(a, b)


def test_replay_of_the_true_model_leaves_the_noise_and_a_wrong_payload_shows(recording):
    from pt1300_dynamics.ident.replay import replay

    t, q, tau = recording
    meas = idf.filtered_rates(t, q, tau)
    right = replay(ROBOT, meas, payload_mass=50.0)
    np.testing.assert_array_equal(right.peak, np.max(np.abs(meas.tau), axis=0))
    # the noise is 1 % of each joint's peak over the whole record, before trimming
    noise = 1.0 * np.max(np.abs(tau), axis=0) / right.peak
    np.testing.assert_allclose(right.rms_percent, noise, rtol=0.05)
    wrong = replay(ROBOT, meas, payload_mass=0.0)
    assert np.all(wrong.rms[1:3] > 3.0 * right.rms[1:3])  # shoulder and elbow carry the mass
