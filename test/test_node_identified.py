"""The node on an identified robot config: what `pt1300 identify` writes is what it serves.

A cell integrator identifies their robot (docs/IDENTIFICATION.md) and points the node's
``robot_config`` at the result. Here the identified file is made from standard parameters that
differ from the packaged ones by 10-40 % (masses, COMs, full inertia matrices, friction), as
:func:`identification.identified_config` writes them, and the node's answers (setpoint stream,
inverse_dynamics service, payload change) must equal the core on that file, and differ from the
packaged robot's: so the node really reads the identified dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_fixtures import InProcessNode, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import joint_torques
from pt1300_dynamics.ident import identification as idf
from pt1300_dynamics.ident import regressor as reg

pytestmark = requires_ros
NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
PAYLOAD = 300.0


def _perturbed_standard(robot, rng):
    """Physically consistent standard parameters, each body changed by 10-40 %."""
    pi = []
    for body in robot.bodies:
        scale = 1.0 + rng.choice([-1, 1]) * rng.uniform(0.1, 0.4)
        com = body.com + rng.uniform(-0.05, 0.05, 3)
        turn, _ = np.linalg.qr(np.eye(3) + 0.2 * rng.normal(size=(3, 3)))
        inertia = scale * turn @ body.inertia @ turn.T + 0.05 * np.eye(3)
        pi.append(reg.body_parameters(scale * body.mass, com, 0.5 * (inertia + inertia.T)))
    pi.append(np.zeros(10))  # the payload slot: kept from the YAML by identified_config
    d = robot.drive
    pi += [d.viscous * 1.3 + 1.0, d.coulomb * 0.7 + 2.0, d.rotor_inertia * 1.2]
    return np.concatenate(pi)


@pytest.fixture(scope='module')
def identified(tmp_path_factory):
    nominal = pt.load_robot()
    rng = np.random.default_rng(12)
    config = idf.identified_config(nominal, _perturbed_standard(nominal, rng), note='test')
    path = tmp_path_factory.mktemp('identified') / 'identified.yaml'
    robot = idf.write_identified_yaml(path, config)
    return path, robot, nominal


@pytest.fixture(scope='module')
def node(identified, ros_workspace):
    path, _, _ = identified
    node = InProcessNode({'robot_config': str(path), 'payload_mass': PAYLOAD})
    yield node
    node.close()


def _setpoint_bytes(q, qd, qdd, sec):
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=NAMES)
    msg.header.stamp.sec = sec
    msg.points = [
        JointTrajectoryPoint(positions=list(q), velocities=list(qd), accelerations=list(qdd))
    ]
    return serialize_message(msg)


def test_node_serves_the_identified_dynamics(identified, node):
    path, robot, nominal = identified
    assert node.node.server.robot.source == str(path)
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 1.1, 0.3]).q
    qd, qdd = np.array([0.3, -0.4, 0.5, 1.0]), np.array([1.0, 2.0, -1.5, 3.0])
    node.node.on_joint_trajectory(_setpoint_bytes(q, qd, qdd, 7))
    node.node.on_joint_trajectory(_setpoint_bytes(q + 0.01, qd, qdd, 8))
    # the torque each joint must deliver: the identified bodies and the identified drive train
    want = [joint_torques(robot, q + dq, qd, qdd, payload_mass=PAYLOAD).total for dq in (0.0, 0.01)]
    got = [np.array(m.effort) for m in node.outbox['state'][-2:]]
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-9)
    packaged = joint_torques(nominal, q, qd, qdd, payload_mass=PAYLOAD).total
    assert np.max(np.abs(got[0] - packaged)) > 0.01 * np.max(np.abs(packaged)), (
        'the node answers as the packaged robot: the identified config was not used'
    )


def test_inverse_dynamics_service_and_payload_change_on_the_identified_robot(identified, node):
    from pt1300_dynamics.srv import InverseDynamics

    _, robot, _ = identified
    q = pt.inverse_kinematics(robot, [2.0, 0.5, 0.9, 0.0]).q
    req = InverseDynamics.Request()
    req.state.name = NAMES
    req.state.position = list(q)
    req.state.velocity = [0.2, 0.1, -0.3, 0.5]
    req.acceleration = [0.5, -1.0, 1.0, 0.0]
    res = node.node.service_callbacks['inverse_dynamics'](req, InverseDynamics.Response())
    assert res.success, res.message
    want = joint_torques(robot, q, req.state.velocity, req.acceleration, payload_mass=PAYLOAD)
    np.testing.assert_allclose(res.effort.total, want.total, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(res.effort.friction, want.friction, rtol=1e-12, atol=1e-9)
    # the payload stays a separate point mass at the TCP on the identified bodies
    from rclpy.parameter import Parameter

    assert node.node.set_parameters([Parameter('payload_mass', value=800.0)])[0].successful
    res = node.node.service_callbacks['inverse_dynamics'](req, InverseDynamics.Response())
    want = joint_torques(robot, q, req.state.velocity, req.acceleration, payload_mass=800.0)
    np.testing.assert_allclose(res.effort.total, want.total, rtol=1e-12, atol=1e-9)


def test_a_bug_while_answering_is_logged_and_counted_and_the_node_keeps_serving(identified, node):
    """An exception out of the answer path must not leave the executor (it ends the process)."""
    _, robot, _ = identified
    q = pt.inverse_kinematics(robot, [1.8, 0.0, 1.0, 0.0]).q
    z = np.zeros(4)
    server = node.node.server
    real = server.raw
    before = dict(node.node.accounting.rejected_by_kind)

    def broken(messages):
        raise RuntimeError('injected')

    server.raw = broken
    try:
        node.node.on_joint_trajectory(_setpoint_bytes(q, z, z, 20))
    finally:
        server.raw = real
    kinds = node.node.accounting.rejected_by_kind
    assert kinds.get('internal', 0) == before.get('internal', 0) + 1
    assert 'RuntimeError: injected' in node.node.accounting.last_rejection
    count = len(node.outbox['state'])
    node.node.on_joint_trajectory(_setpoint_bytes(q, z, z, 21))
    assert len(node.outbox['state']) == count + 1
    np.testing.assert_allclose(
        node.outbox['state'][-1].effort,
        joint_torques(robot, q, z, z, payload_mass=node.node.server.robot.payload_mass).total,
        rtol=1e-12,
        atol=1e-9,
    )
