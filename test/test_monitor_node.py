"""The node's monitoring over ROS: measured joint states in, monitor/* and /diagnostics out.

In process (ros_fixtures.InProcessNode: the callbacks driven directly, every publish captured),
with measured states made from the model at rest: the drives hold the gravity torque of the
payload really carried, minus ``J^T F`` of a push at tool0. One test runs the built node as its
own process and talks to it over DDS (the new message types, the start-up line).
"""

import time

import numpy as np
import pytest
from ros_fixtures import Client, InProcessNode, NodeProcess, requires_ros

import pt1300_dynamics as pt

pytestmark = requires_ros

ROBOT = pt.load_robot()
NAMES = list(ROBOT.joint_names)
Q = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0]).q
DT = 1e-3
PARAMS = {
    'payload_mass': 300.0,
    'monitor_band_constant': [200.0, 300.0, 300.0, 30.0],
    'monitor_band_factor': [0.05] * 4,
    'collision_reaction': 'hold',
}


def held(mass, force=(0.0, 0.0, 0.0)):
    ext = pt.jacobian(ROBOT, Q).T @ np.append(np.asarray(force, dtype=float), 0.0)
    return (pt.gravity_torque(ROBOT, Q, payload_mass=mass) - ext).tolist()


def joint_state(t, tau, names=NAMES, velocity=True):
    from sensor_msgs.msg import JointState

    msg = JointState()
    ns = int(round(t * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    msg.name = list(names)
    msg.position = [float(x) for x in Q]
    msg.velocity = [0.0] * 4 if velocity else []
    msg.effort = [float(x) for x in tau]
    return msg


def feed(node, t0, n, tau):
    for k in range(n):
        node.node.on_measured_state(joint_state(t0 + k * DT, tau))
    return t0 + n * DT


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def monitor_status(node, level=None):
    out = []
    for arr in node.outbox['diagnostics']:
        for s in arr.status:
            if s.name.endswith(': monitor') and (level is None or s.level == bytes([level])):
                out.append(s)
    return out


@pytest.fixture()
def node(ros_workspace):
    n = InProcessNode(PARAMS, name='pt1300_monitor')
    yield n
    n.close()


def test_at_rest_the_monitor_publishes_at_its_rate_stamped_with_the_measurements(node):
    t = feed(node, 10.0, 200, held(300.0))
    collisions = node.outbox['monitor/collision']
    assert [round(stamp(m), 6) for m in collisions] == [
        round(10.0 + 0.02 * k, 6) for k in range(10)
    ]
    assert not any(m.collision for m in collisions)
    assert all(len(m.residual) == 4 and len(m.threshold) == 4 for m in collisions)
    effort = node.outbox['monitor/external_effort'][-1]
    assert list(effort.name) == NAMES and np.max(np.abs(effort.effort)) < 1e-6
    payload = node.outbox['monitor/payload'][-1]
    assert payload.assumed_mass == 300.0 and payload.consistent
    assert t == pytest.approx(10.2)


def test_a_push_is_a_collision_at_once_naming_the_joint_and_the_controller_gets_a_hold(node):
    t = feed(node, 10.0, 100, held(300.0))
    node.clear()
    feed(node, t, 30, held(300.0, (0.0, 2000.0, 0.0)))  # tangential: the waist alone
    flagged = [m for m in node.outbox['monitor/collision'] if m.collision]
    assert flagged, 'no collision published'
    first = flagged[0]
    assert stamp(first) - t < 0.005 and list(first.joints) == ['joint_1']
    assert abs(first.residual[0]) > first.threshold[0]
    # the reaction: a one-point hold at the measured position with the hold torque
    holds = node.outbox['trajectory']
    assert len(holds) == 1 and len(holds[0].points) == 1
    np.testing.assert_allclose(holds[0].points[0].positions, Q)
    np.testing.assert_allclose(
        holds[0].points[0].effort, pt.gravity_torque(ROBOT, Q, payload_mass=300.0), rtol=1e-9
    )
    errors = monitor_status(node, level=2)
    assert errors and 'collision' in errors[0].message
    assert 'not a safety function' in errors[0].message
    assert node.node.monitor.holds == 1


def test_an_unannounced_drop_is_a_payload_mismatch_published_at_once_not_a_collision(node):
    t = feed(node, 10.0, 100, held(300.0))
    node.clear()
    feed(node, t, 60, held(0.0))
    assert not any(m.collision for m in node.outbox['monitor/collision'])
    payload = node.outbox['monitor/payload']
    changed = [m for m in payload if not m.consistent]
    assert changed and stamp(changed[0]) - t < 0.02
    assert stamp(changed[0]) not in [round(t + 0.02 * k, 9) for k in range(3)]  # at once
    warnings = monitor_status(node, level=1)
    assert warnings and 'payload mismatch' in warnings[0].message
    assert node.outbox['trajectory'] == []  # not a collision: no hold


def test_bands_and_reaction_are_set_at_run_time_and_bad_values_refused(node):
    from rclpy.parameter import Parameter

    n = node.node
    ok = n.set_parameters(
        [Parameter('monitor_band_constant', value=[5000.0, 5000.0, 5000.0, 50.0])]
    )
    assert ok[0].successful
    t = feed(node, 10.0, 100, held(300.0))
    feed(node, t, 40, held(300.0, (0.0, 2000.0, 0.0)))
    last = node.outbox['monitor/collision'][-1]
    assert last.threshold[0] == pytest.approx(5000.0 + 0.05 * abs(last.residual[0]), rel=0.2)
    assert not any(m.collision for m in node.outbox['monitor/collision'])
    for name, value in (
        ('monitor_band_constant', [100.0, -1.0, 100.0, 10.0]),
        ('monitor_band_factor', [0.1, 0.1, 0.1]),
        ('collision_reaction', 'stop'),
        ('monitor_rate', 0.0),
    ):
        assert not n.set_parameters([Parameter(name, value=value)])[0].successful, name
    assert n.set_parameters([Parameter('monitor', value=False)])[0].successful
    node.clear()
    feed(node, 20.0, 100, held(300.0))
    assert node.outbox['monitor/collision'] == []


def test_the_payload_in_force_follows_payload_mass_and_unmonitorable_messages_are_skipped(node):
    from rclpy.parameter import Parameter

    n = node.node
    t = feed(node, 10.0, 50, held(300.0))
    assert n.set_parameters([Parameter('payload_mass', value=120.0)])[0].successful
    t = feed(node, t, 100, held(120.0))
    payload = node.outbox['monitor/payload'][-1]
    assert payload.assumed_mass == 120.0 and payload.consistent
    assert n.monitor.monitor.observer.payload_mass == 120.0
    before = n.monitor.measured
    n.on_measured_state(joint_state(t, held(120.0), velocity=False))
    n.on_measured_state(joint_state(t + DT, held(120.0), names=['a', 'b', 'c', 'd']))
    assert n.monitor.measured == before and n.monitor.skipped == 1
    assert 'not a safety function' in n.monitor.startup_line()


def test_the_built_node_publishes_the_monitor_messages_over_dds(ros_workspace, tmp_path):
    from pt1300_dynamics.msg import CollisionState, PayloadEstimate
    from sensor_msgs.msg import JointState

    proc = NodeProcess(
        ros_workspace['env'],
        params=[('payload_mass', 300.0)],
        log_path=tmp_path / 'node.log',
    )
    client = Client('pt1300_monitor_client')
    try:
        collisions = client.listen(CollisionState, 'monitor/collision')
        payloads = client.listen(PayloadEstimate, 'monitor/payload')
        pub = client.node.create_publisher(JointState, '/joint_states', 10)
        assert client.spin_until(lambda: client.matched(pub), 30.0), proc.log()
        t = time.time()
        for k in range(300):  # at rest with the announced 300 kg, then dropped
            msg = joint_state(t + k * DT, held(300.0 if k < 150 else 0.0))
            pub.publish(msg)
            client.spin_for(0.002)
        assert client.spin_until(lambda: payloads and not payloads[-1].consistent, 10.0)
        assert collisions and not any(m.collision for m in collisions)
    finally:
        client.close()
        log = proc.stop()
    assert 'not a safety function' in log
