"""The issue-6 services of dynamics_node across processes: ~/max_payload and ~/fastest_move.

The answers must equal the library functions (pt1300 max-payload / pt1300 fastest use the same).
"""

import math

import numpy as np
import pytest
from ros_fixtures import Client, NodeProcess, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import joint_torques
from pt1300_dynamics.design import engineering

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
PAYLOAD = 250.0


@pytest.fixture(scope='module')
def robot():
    return pt.load_robot(model='full').with_payload(mass=PAYLOAD)


@pytest.fixture(scope='module')
def session(ros_workspace, tmp_path_factory):
    from pt1300_dynamics.srv import FastestMove, MaxPayload

    tmp = tmp_path_factory.mktemp('eng')
    params = tmp / 'params.yaml'
    params.write_text(f'dynamics_node:\n  ros__parameters:\n    payload_mass: {PAYLOAD}\n')
    node = NodeProcess(ros_workspace['env'], params_file=params, log_path=tmp / 'node.log')
    client = Client('pt1300_engineering_client')
    mp = client.node.create_client(MaxPayload, '/dynamics_node/max_payload')
    fm = client.node.create_client(FastestMove, '/dynamics_node/fastest_move')
    ready = client.spin_until(lambda: mp.service_is_ready() and fm.service_is_ready(), 20.0)
    assert ready, f'services not discovered; node log:\n{node.log()}'
    yield {'client': client, 'mp': mp, 'fm': fm}
    client.close()
    log = node.stop()
    assert node.proc.returncode == 0, log


def test_max_payload_service_equals_the_library(session, robot):
    from pt1300_dynamics.srv import MaxPayload

    q = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    req = MaxPayload.Request()
    req.state.name = NAMES[::-1]  # any order, matched by name
    req.state.position = list(q[::-1])
    res = session['client'].call(session['mp'], req)
    want = engineering.max_payload(robot, q)
    assert res.success, res.message
    assert res.max_payload_mass == pytest.approx(want.mass, rel=1e-12)
    assert res.binding_joint == NAMES[want.joint]
    qd, qdd = [0.0, 0.4, 0.6, 0.0], [0.0, 2.0, 3.0, 0.0]
    req = MaxPayload.Request(acceleration=qdd, include_drive=True)
    req.state.name, req.state.position, req.state.velocity = NAMES, list(q), qd
    res = session['client'].call(session['mp'], req)
    want = engineering.max_payload(robot, q, qd, qdd, drive=True)
    assert res.success and res.max_payload_mass == pytest.approx(want.mass, rel=1e-12)


def test_max_payload_service_refuses_bad_requests_and_keeps_serving(session, robot):
    from pt1300_dynamics.srv import MaxPayload

    req = MaxPayload.Request()
    req.state.name, req.state.position = NAMES, [0.0, math.nan, 0.0, 0.0]
    res = session['client'].call(session['mp'], req)
    assert not res.success and 'NaN' in res.message
    req.state.name, req.state.position = ['joint_1', 'elbow', 'joint_3', 'joint_4'], [0.0] * 4
    res = session['client'].call(session['mp'], req)
    assert not res.success and 'elbow' in res.message
    req.state.name, req.state.position = NAMES, [0.0, 1.3, -0.8, 0.0]
    assert session['client'].call(session['mp'], req).success


def test_fastest_move_service_equals_the_library(session, robot):
    from pt1300_dynamics.srv import FastestMove

    req = FastestMove.Request(override_payload=True, payload_mass=300.0)
    req.start.x, req.start.z, req.goal.x, req.goal.z = 1.8, 0.8, 1.8, 1.5
    res = session['client'].call(session['fm'], req)
    want = engineering.fastest_duration(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], payload_mass=300.0)
    assert res.success, res.message
    assert res.duration == pytest.approx(want.duration, rel=1e-12)
    assert (res.binding_joint, res.binding_limit) == (NAMES[want.joint], want.limit)
    req = FastestMove.Request(include_drive=True)  # the node's payload parameter
    req.start.x, req.start.z, req.goal.x, req.goal.z = 1.8, 0.8, 1.8, 1.5
    res = session['client'].call(session['fm'], req)
    want = engineering.fastest_duration(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], drive=True)
    assert res.success and res.duration == pytest.approx(want.duration, rel=1e-12)


def test_fastest_move_service_refuses_infeasible_and_bad_requests(session):
    from pt1300_dynamics.srv import FastestMove

    req = FastestMove.Request()
    req.start.x, req.start.z, req.goal.x, req.goal.z = 1.8, 0.8, 6.0, 0.8
    res = session['client'].call(session['fm'], req)
    assert not res.success and 'out of reach' in res.message
    req.goal.x, req.override_payload, req.payload_mass = 1.8, True, -4.0
    res = session['client'].call(session['fm'], req)
    assert not res.success and 'payload_mass' in res.message
    req.branch, req.override_payload = 'sideways', False
    res = session['client'].call(session['fm'], req)
    assert not res.success and 'branch' in res.message
    assert np.isfinite(
        session['client']
        .call(
            session['fm'], FastestMove.Request(start=req.start, goal=type(req.goal)(x=1.8, z=1.5))
        )
        .duration
    )


# ------------------------------------------------------------------------------ loads
def _loads_client(session):
    from pt1300_dynamics.srv import JointLoads

    return session['client'].node.create_client(JointLoads, '/dynamics_node/joint_loads')


def test_joint_loads_service_equals_the_library(session, robot):
    from pt1300_dynamics.srv import JointLoads

    q = np.array([0.3, 1.3, -0.8, 0.2])
    qd, qdd = np.array([0.2, 0.4, -0.3, 0.5]), np.array([1.0, -2.0, 3.0, 0.5])
    req = JointLoads.Request(acceleration=list(qdd[::-1]))
    req.state.name = NAMES[::-1]  # any order, matched by name
    req.state.position, req.state.velocity = list(q[::-1]), list(qd[::-1])
    res = session['client'].call(_loads_client(session), req)
    assert res.success, res.message
    want = pt.joint_loads(robot, q, qd, qdd)
    assert list(res.hinge_names) == list(want.names) and list(res.hinge_kinds) == list(want.kinds)
    got = np.array([[v.x, v.y, v.z] for v in res.force])
    np.testing.assert_allclose(got, want.force, rtol=0, atol=1e-9 * np.abs(want.force).max())
    got = np.array([[v.x, v.y, v.z] for v in res.moment])
    np.testing.assert_allclose(got, want.moment, rtol=0, atol=1e-9 * np.abs(want.moment).max())
    np.testing.assert_allclose(res.rod_axial_tree_end, want.rod_axial[:, 0], rtol=1e-12)
    np.testing.assert_allclose(res.transmission_angle, want.transmission_angle, rtol=1e-12)
    wrench = pt.base_wrench(robot, q, qd, qdd)
    f = res.foundation.force
    np.testing.assert_allclose([f.x, f.y, f.z], wrench.force, rtol=1e-12)
    bearing = pt.slewing_bearing_loads(wrench)
    assert res.bearing_tilting == pytest.approx(float(bearing.tilting), rel=1e-12)
    req.state.position = [0.0, math.nan, 0.0, 0.0]
    bad = session['client'].call(_loads_client(session), req)
    assert not bad.success and 'NaN' in bad.message


def test_set_payload_service_applies_the_whole_payload(session, robot):
    from pt1300_dynamics.srv import InverseDynamics, SetPayload
    from rcl_interfaces.srv import GetParameters

    client = session['client']
    setter = client.node.create_client(SetPayload, '/dynamics_node/set_payload')
    idyn = client.node.create_client(InverseDynamics, '/dynamics_node/inverse_dynamics')
    getter = client.node.create_client(GetParameters, '/dynamics_node/get_parameters')
    req = SetPayload.Request()
    p = req.payload
    p.m, p.com.x, p.com.z = 180.0, 0.3, -0.2
    p.ixx, p.iyy, p.izz, p.ixy = 12.0, 15.0, 20.0, 1.5
    try:
        assert client.call(setter, req).success
        q, qd, qdd = [0.3, 1.3, -0.8, 0.2], [0.2, 0.4, -0.3, 0.5], [1.0, -2.0, 3.0, 0.5]
        ireq = InverseDynamics.Request(acceleration=qdd)
        ireq.state.name, ireq.state.position, ireq.state.velocity = NAMES, q, qd
        res = client.call(idyn, ireq)
        full = robot.with_payload(
            180.0, [0.3, 0.0, -0.2], [[12.0, 1.5, 0.0], [1.5, 15.0, 0.0], [0.0, 0.0, 20.0]]
        )
        np.testing.assert_allclose(
            res.effort.total, joint_torques(full, q, qd, qdd).total, rtol=1e-12
        )
        mass = client.call(getter, GetParameters.Request(names=['payload_mass']))
        assert mass.values[0].double_value == 180.0  # the parameter follows the service
        bad = SetPayload.Request()
        bad.payload.m, bad.payload.ixx, bad.payload.iyy, bad.payload.izz = 10.0, 1.0, 1.0, 5.0
        res = client.call(setter, bad)
        assert not res.success and 'triangle' in res.message, res.message
        bad.payload.m = -1.0
        res = client.call(setter, bad)
        assert not res.success and 'payload_mass' in res.message
    finally:  # the other tests of the module expect the point payload of PAYLOAD kg
        back = SetPayload.Request()
        back.payload.m = PAYLOAD
        assert client.call(setter, back).success
