"""A ROS user's first five minutes, step by step as typed on a Jazzy host.

``colcon build`` (the ``ros_workspace`` fixture: this repo under ``src/``, a plain build),
``ros2 pkg executables``, ``ros2 run pt1300_dynamics dynamics_node`` with no arguments,
``ros2 service call`` of FK and IK, ``ros2 topic pub`` of a one-point JointTrajectory with the
joints in another order, ``ros2 param describe/set payload_mass``, and the node in a namespace
as ``ros2 launch ... namespace:=cell_a`` starts it. There is no ros2 CLI on PyPI: each step does
what that command does (the ament index lookup of ros2run/ros2pkg, the service and topic calls
of ros2service/ros2topic/ros2param).
"""

import os

import numpy as np
import pytest
from ros_fixtures import Client, NodeProcess, requires_ros

import pt1300_dynamics as pt

pytestmark = requires_ros


@pytest.fixture(scope='module')
def user(ros_workspace, tmp_path_factory):
    """``ros2 run pt1300_dynamics dynamics_node`` (no arguments) and a client."""
    tmp = tmp_path_factory.mktemp('user')
    node = NodeProcess(ros_workspace['env'], log_path=tmp / 'node.log')
    ns_node = NodeProcess(
        ros_workspace['env'], log_path=tmp / 'cell_a.log', ros_args=['-r', '__ns:=/cell_a']
    )
    client = Client('pt1300_user')
    yield {'node': node, 'ns_node': ns_node, 'client': client}
    client.close()
    for proc in (node, ns_node):
        log = proc.stop()
        assert proc.proc.returncode == 0, log


def test_ros2_pkg_executables_lists_the_node_the_cli_and_the_cell(ros_workspace):
    from ament_index_python.packages import get_package_prefix

    os.environ['AMENT_PREFIX_PATH'] = ros_workspace['env']['AMENT_PREFIX_PATH']
    lib = os.path.join(get_package_prefix('pt1300_dynamics'), 'lib', 'pt1300_dynamics')
    exes = sorted(f for f in os.listdir(lib) if os.access(os.path.join(lib, f), os.X_OK))
    assert exes == ['dynamics_node', 'pt1300', 'sim_cell']


def test_ros2_run_with_no_arguments_serves_fk_and_ik(user):
    from pt1300_dynamics.srv import ComputeFK, ComputeIK

    client, robot = user['client'], pt.load_robot()
    fk_cli = client.node.create_client(ComputeFK, '/dynamics_node/compute_fk')
    q = [0.0, 1.3, -0.8, 0.0]
    fk = client.call(fk_cli, ComputeFK.Request(position=q), timeout=30.0)
    assert fk.success, user['node'].log()
    want = pt.forward_kinematics(robot, q)
    np.testing.assert_allclose(
        [fk.pose.position.x, fk.pose.position.y, fk.pose.position.z, fk.yaw], want, atol=1e-12
    )
    ik_cli = client.node.create_client(ComputeIK, '/dynamics_node/compute_ik')
    req = ComputeIK.Request()
    req.position.x, req.position.z = 1.8, 0.8
    ik = client.call(ik_cli, req)
    assert ik.success and list(ik.name) == list(robot.joint_names)
    np.testing.assert_allclose(
        pt.forward_kinematics(robot, ik.position)[:3], [1.8, 0, 0.8], atol=1e-12
    )
    req.position.x = 4.0
    far = client.call(ik_cli, req)
    assert not far.success and 'out of reach' in far.message, far.message


def test_ros2_topic_pub_one_point_in_any_joint_order_is_answered_with_effort(user):
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    client = user['client']
    box = client.listen(JointState, 'feedforward/joint_states')
    pub = client.node.create_publisher(JointTrajectory, 'joint_trajectory', 10)
    assert client.spin_until(lambda: client.matched(pub), 20.0)
    q = {'joint_1': 0.1, 'joint_2': 1.3, 'joint_3': -0.8, 'joint_4': 0.2}
    order = ['joint_3', 'joint_1', 'joint_4', 'joint_2']
    msg = JointTrajectory(
        joint_names=order, points=[JointTrajectoryPoint(positions=[q[n] for n in order])]
    )
    msg.header.stamp.sec = 42
    pub.publish(msg)
    assert client.spin_until(lambda: any(m.header.stamp.sec == 42 for m in box), 10.0), user[
        'node'
    ].log()
    state = next(m for m in box if m.header.stamp.sec == 42)
    robot = pt.load_robot()  # the packaged defaults: the YAML's payload
    want = pt.inverse_dynamics(
        robot, [q[n] for n in robot.joint_names], np.zeros(4), np.zeros(4)
    ).total
    assert list(state.name) == list(robot.joint_names)
    np.testing.assert_allclose(state.effort, want, rtol=1e-12, atol=1e-9)


def test_ros2_param_describe_and_set_payload_mass(user):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    client = user['client']
    desc = client.call(
        client.node.create_client(DescribeParameters, '/dynamics_node/describe_parameters'),
        DescribeParameters.Request(names=['payload_mass', 'model', 'max_points']),
    )
    mass, model, points = desc.descriptors
    assert not mass.read_only and mass.floating_point_range[0].from_value == 0.0
    assert mass.floating_point_range[0].to_value == 5000.0
    assert model.read_only and 'full, paper' in model.additional_constraints
    assert points.integer_range[0].from_value == 1
    set_cli = client.node.create_client(SetParameters, '/dynamics_node/set_parameters')

    def set_mass(value):
        p = Parameter(
            name='payload_mass',
            value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value),
        )
        return client.call(set_cli, SetParameters.Request(parameters=[p])).results[0]

    refused = set_mass(-5.0)
    assert not refused.successful and refused.reason
    accepted = set_mass(250.0)
    assert accepted.successful, accepted.reason


def test_namespace_as_ros2_launch_namespace_cell_a(user):
    from pt1300_dynamics.srv import ComputeFK

    client = user['client']
    fk = client.call(
        client.node.create_client(ComputeFK, '/cell_a/dynamics_node/compute_fk'),
        ComputeFK.Request(position=[0.0, 1.3, -0.8, 0.0]),
        timeout=30.0,
    )
    assert fk.success, user['ns_node'].log()
    names = dict(client.node.get_topic_names_and_types())
    assert client.spin_until(
        lambda: '/cell_a/feedforward/joint_states' in dict(client.node.get_topic_names_and_types()),
        10.0,
    ), names
    assert '/cell_a/joint_trajectory' in dict(client.node.get_topic_names_and_types())


def test_planner_trajectory_is_answered_jtc_ready(user):
    """Positions only, 0.1 s apart (as MoveIt sends), stamp 0: the feedforward trajectory comes
    back with an explicit start, from rest to rest, resampled (default 4 ms, the input's points
    kept), a default JTC accepts it, and the effort JTC then applies is within 0.1 % of the
    peak of the torque each joint must deliver (drive train included)."""
    from builtin_interfaces.msg import Duration
    from rcl_interfaces.srv import GetParameters
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pt1300_dynamics.control.feedforward import feedforward_trajectory, jtc_effort_error
    from pt1300_dynamics.control.jtc import JtcConfig, trajectory_view, validate_trajectory
    from pt1300_dynamics.core.interpolation import sample_quintic

    client = user['client']
    mass = (
        client.call(
            client.node.create_client(GetParameters, '/dynamics_node/get_parameters'),
            GetParameters.Request(names=['payload_mass']),
        )
        .values[0]
        .double_value
    )
    robot = pt.load_robot().with_payload(mass=mass)  # as set by the param test above
    box = client.listen(JointTrajectory, 'feedforward/trajectory')
    pub = client.node.create_publisher(JointTrajectory, 'joint_trajectory', 10)
    assert client.spin_until(lambda: client.matched(pub), 20.0)
    t = np.append(np.arange(0.0, 0.95, 0.1), 1.0)
    q = pt.linear_move_at(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, t).q
    msg = JointTrajectory(joint_names=list(robot.joint_names))
    msg.header.frame_id = 'planner_77'  # stamp 0: start as soon as the controller can
    for ti, qi in zip(t, q):
        ns = int(round(ti * 1e9))
        msg.points.append(
            JointTrajectoryPoint(
                positions=list(qi), time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)
            )
        )
    sent = client.node.get_clock().now().nanoseconds
    assert client.publish_until(
        pub, msg, lambda: any(m.header.frame_id == 'planner_77' for m in box)
    ), user['node'].log()
    out = next(m for m in box if m.header.frame_id == 'planner_77')
    start = out.header.stamp.sec * 10**9 + out.header.stamp.nanosec
    assert sent < start  # an explicit start, ahead of the receipt
    jtc = JtcConfig(list(robot.joint_names), ('effort',), ('position', 'velocity'))
    assert validate_trajectory(trajectory_view(out), jtc, start) is None
    tt = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in out.points])
    qq, qd, qdd, tau = (
        np.array([getattr(p, f) for p in out.points])
        for f in ('positions', 'velocities', 'accelerations', 'effort')
    )
    # every point kept, the steps at most 4 ms, the positions of the rest-to-rest spline
    assert np.all(np.isin(np.round(t * 1e9), np.round(tt * 1e9))) and np.max(np.diff(tt)) < 0.004
    knots = feedforward_trajectory(robot, t, q, at_rest=True).knots
    inside = tt <= 1.0
    np.testing.assert_allclose(qq[inside], sample_quintic(*knots, tt[inside])[0], atol=1e-12)
    for v in (qd, qdd):
        np.testing.assert_array_equal(v[[0, -1]], 0.0)
    # [effort]: JTC applies at t the effort of t + 1 ms with its PID on the error at t
    err = jtc_effort_error(robot, tt, qq, qd, qdd, tau, lead=0.001, drive=True)
    assert np.all(err.relative <= 1e-3), err.relative


def test_effort_commands_for_an_effort_controller_during_playback(ros_workspace, tmp_path):
    """effort_command_topic: Float64MultiArray in the controller's joint order at each
    playback sample, the same torques as the playback's joint states, and at the end the
    torque that holds the arm at the final position (gravity and payload, nothing inertial)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    node = NodeProcess(
        ros_workspace['env'],
        log_path=tmp_path / 'node.log',
        ros_args=['-r', '__ns:=/cell_e'],
        params=[
            ('effort_command_topic', '/cell_e/effort_controller/commands'),
            ('effort_command_joints', '[joint_4,joint_3,joint_2,joint_1]'),
        ],
    )
    client = Client('pt1300_effort_client')
    try:
        commands = client.listen(Float64MultiArray, '/cell_e/effort_controller/commands', 500)
        states = client.listen(JointState, '/cell_e/feedforward/joint_states', 500)
        pub = client.node.create_publisher(JointTrajectory, '/cell_e/joint_trajectory', 10)
        assert client.spin_until(lambda: client.matched(pub), 20.0), node.log()
        robot = pt.load_robot()
        q0 = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
        msg = JointTrajectory(joint_names=list(robot.joint_names))  # stamp 0: start now
        for k in range(3):
            p = JointTrajectoryPoint(positions=list(q0 + [0.1 * k, 0.02 * k, 0.02 * k, 0.0]))
            p.time_from_start.nanosec = 150_000_000 * k
            msg.points.append(p)
        pub.publish(msg)
        end_q = np.array(msg.points[-1].positions)

        def held():
            return any(
                np.allclose(s.position, end_q, atol=1e-12) and not any(s.velocity) for s in states
            )

        assert client.spin_until(lambda: len(commands) >= 20 and held(), 20.0), node.log()
        client.spin_for(0.3)
        # each command is the effort of a playback state, in the controller's joint order
        efforts = np.array([s.effort for s in states])[:, ::-1]  # joint_4 .. joint_1
        for c in commands:
            assert np.min(np.max(np.abs(efforts - np.array(c.data)), axis=1)) <= 1e-9
        hold = pt.gravity_torque(robot, end_q)[::-1]  # the packaged payload
        np.testing.assert_allclose(commands[-1].data, hold, rtol=0, atol=1e-9)
    finally:
        client.close()
        log = node.stop()
    assert node.proc.returncode == 0, log


JTC_TOPIC = '/cell_j/arm_controller/joint_trajectory'


def test_feedforward_trajectory_remapped_onto_a_jtc_topic(ros_workspace, tmp_path):
    """``-r dynamics_node:feedforward/trajectory:=/cell_j/arm_controller/joint_trajectory`` (a
    rule for this node only, in a namespace): the answer arrives on the controller's topic,
    written by the node's own trajectory participant (process.trajectory_writer), which
    resolves the name as the node does; the unremapped topic has no publisher. With
    ``trajectory_participant:=false`` the node itself publishes it."""
    from pt1300_dynamics.ros.process import WRITER_SUFFIX

    for own, writer in (
        (True, 'dynamics_node' + WRITER_SUFFIX),
        (False, 'dynamics_node'),
    ):
        node = NodeProcess(
            ros_workspace['env'],
            log_path=tmp_path / f'node_{own}.log',
            ros_args=[
                '-r',
                '__ns:=/cell_j',
                '-r',
                f'dynamics_node:feedforward/trajectory:={JTC_TOPIC}',
            ],
            params=[('trajectory_participant', str(own).lower())],
        )
        client = Client(f'pt1300_jtc_client_{own}')
        try:
            _answered_on_jtc_topic(client, node, writer)
        finally:
            client.close()
            log = node.stop()
        assert node.proc.returncode == 0, log
        assert 'Traceback' not in log, log


def _answered_on_jtc_topic(client, node, writer):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    robot = pt.load_robot()
    q0 = pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q
    box = client.listen(JointTrajectory, JTC_TOPIC)
    pub = client.node.create_publisher(JointTrajectory, '/cell_j/joint_trajectory', 10)
    assert client.spin_until(lambda: client.matched(pub), 20.0), node.log()
    msg = JointTrajectory(joint_names=list(robot.joint_names))
    msg.header.frame_id = 'jtc_91'  # stamp 0: the node answers with an explicit start
    for k in range(3):
        p = JointTrajectoryPoint(positions=list(q0 + [0.05 * k, 0.01 * k, 0.0, 0.0]))
        p.time_from_start.nanosec = 100_000_000 * k
        msg.points.append(p)
    assert client.publish_until(
        pub, msg, lambda: any(m.header.frame_id == 'jtc_91' for m in box)
    ), node.log()
    assert all(len(p.effort) == 4 for p in box[-1].points)

    def publishers():
        return [
            (i.node_namespace, i.node_name)
            for i in client.node.get_publishers_info_by_topic(JTC_TOPIC)
        ]

    # The node names arrive on ros_discovery_info, which can trail the DDS endpoints: until
    # then the graph says _NODE_NAME_UNKNOWN_.
    client.spin_until(lambda: all(n != '_NODE_NAME_UNKNOWN_' for _, n in publishers()), 10.0)
    assert publishers() == [('/cell_j', writer)]
    assert client.node.get_publishers_info_by_topic('/cell_j/feedforward/trajectory') == []


def test_sigint_mid_move_leaves_the_hold_torque_of_the_last_commanded_position(
    ros_workspace, tmp_path
):
    """Ctrl-C while a trajectory plays: before it exits the node publishes, on the effort stream
    and the state topic, the torque that holds the arm at the last commanded position (gravity
    and payload), within 0.2 s, and waits for it to be acknowledged: an effort controller keeps
    its last command, which must hold the arm, not push it."""
    import signal
    import time

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    node = NodeProcess(
        ros_workspace['env'],
        log_path=tmp_path / 'node.log',
        ros_args=['-r', '__ns:=/cell_s'],
        params=[('effort_command_topic', '/cell_s/effort_controller/commands')],
    )
    client = Client('pt1300_sigint_client')
    try:
        commands = client.listen(Float64MultiArray, '/cell_s/effort_controller/commands', 1000)
        states = client.listen(JointState, '/cell_s/feedforward/joint_states', 1000)
        pub = client.node.create_publisher(JointTrajectory, '/cell_s/joint_trajectory', 10)
        assert client.spin_until(lambda: client.matched(pub), 20.0), node.log()
        robot = pt.load_robot()
        t = np.linspace(0.0, 3.0, 31)
        q = pt.linear_move_at(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], 3.0, t).q
        msg = JointTrajectory(joint_names=list(robot.joint_names))
        for ti, qi in zip(t, q):
            p = JointTrajectoryPoint(positions=list(qi))
            ns = int(round(ti * 1e9))
            p.time_from_start.sec, p.time_from_start.nanosec = ns // 10**9, ns % 10**9
            msg.points.append(p)
        pub.publish(msg)
        assert client.spin_until(lambda: len(commands) >= 200, 20.0), node.log()
        moving = np.max(np.abs(states[-1].velocity))
        assert moving > 0.05  # mid-move
        node.proc.send_signal(signal.SIGINT)
        sent, n = time.monotonic(), len(commands)

        def held():
            return any(not any(s.velocity) for s in states[-5:])

        assert client.spin_until(held, 2.0), node.log()
        arrived = time.monotonic() - sent
        node.proc.wait(10.0)
        client.spin_for(0.1)
        last_state = next(s for s in reversed(states) if not any(s.velocity))
        hold = pt.gravity_torque(robot, np.array(last_state.position))
        np.testing.assert_allclose(last_state.effort, hold, rtol=0, atol=1e-9)
        np.testing.assert_allclose(commands[-1].data, hold, rtol=0, atol=1e-9)
        assert len(commands) > n
        # the last position commanded before the signal: the playback sample before the hold
        before = [s for s in states if any(s.velocity)][-1]
        np.testing.assert_array_equal(last_state.position, before.position)
        assert arrived < 0.2, arrived
    finally:
        client.close()
        log = node.stop()
    assert node.proc.returncode == 0, log
    assert 'hold torque of the last commanded position' in log, log
