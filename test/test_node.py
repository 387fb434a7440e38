"""dynamics_node across processes: the node started as ``ros2 run`` would, a client in pytest.

Numbers are checked against the core called directly; no timing assertions except a loose check
that playback arrives at the configured rate (what the issue asks to prove).
"""

import math

import numpy as np
import pytest
from ros_fixtures import Client, NodeProcess, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.core.drive import drive_torques, joint_torques
from pt1300_dynamics.design import analysis

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
MAX_POINTS = 500
PAYLOAD = 300.0
PARAMS = f"""\
dynamics_node:
  ros__parameters:
    model: full
    payload_mass: {PAYLOAD}
    max_points: {MAX_POINTS}
    publish_rate: 500.0
    frame_id: test_base
    resample_period: 0.0   # answers at the input's points (resampling: test_ros_user.py)
"""
STATE, POSE, EFFORT, TRAJ, DIAG = (
    'feedforward/joint_states',
    'feedforward/pose',
    'feedforward/effort_components',
    'feedforward/trajectory',
    'diagnostics',
)


@pytest.fixture(scope='module')
def robot():
    return pt.load_robot(model='full').with_payload(mass=PAYLOAD)


@pytest.fixture(scope='module')
def q_home(robot):
    return pt.inverse_kinematics(robot, [1.8, 0.0, 0.8, 0.0]).q


@pytest.fixture(scope='module')
def session(ros_workspace, tmp_path_factory, q_home):
    """One node process and one client for the module."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from pt1300_dynamics.msg import EffortComponents
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

    tmp = tmp_path_factory.mktemp('node')
    params = tmp / 'params.yaml'
    params.write_text(PARAMS)
    node = NodeProcess(ros_workspace['env'], params_file=params, log_path=tmp / 'node.log')
    client = Client()
    for msg_type, topic in (
        (JointState, STATE),
        (PoseStamped, POSE),
        (EffortComponents, EFFORT),
        (JointTrajectory, TRAJ),
        (DiagnosticArray, DIAG),
    ):
        client.listen(msg_type, topic, qos=200)  # as deep as the node's state outputs
    pub = client.node.create_publisher(JointTrajectory, 'joint_trajectory', 10)
    cpub = client.node.create_publisher(MultiDOFJointTrajectory, 'cartesian_trajectory', 10)
    ready = client.spin_until(lambda: client.matched(pub, cpub), 20.0)
    assert ready, f'node not discovered; its log:\n{node.log()}'
    # The trajectory answers come from the node's own writer participant: one answered proves
    # it has matched this client too (Client.publish_until). Then a clean inbox.
    from builtin_interfaces.msg import Time

    hello = joint_msg(NAMES, [q_home, q_home + 0.01], times=[0.0, 0.01], stamp=Time())
    hello.header.frame_id = 'hello'  # stamp 0 (started when answered): sent again until answered
    assert client.publish_until(
        pub, hello, lambda: any(m.header.frame_id == 'hello' for m in client.inbox[TRAJ])
    ), f'no feedforward trajectory; node log:\n{node.log()}'
    client.spin_for(0.8)  # its playback is over
    for box in client.inbox.values():
        box.clear()
    yield {'node': node, 'client': client, 'pub': pub, 'cpub': cpub}
    client.close()
    log = node.stop()
    assert node.proc.returncode == 0, log


_stamp_counter = [0]


def unique_stamp(ahead=0.3):
    """A stamp no other message of the session carries, ``ahead`` s from now.

    A trajectory's stamp is its start (a JTC refuses one that ends in the past): near, so that
    its playback starts during the test, and 1 us apart from every other one, so that answers
    are told apart by their stamp.
    """
    import time

    from builtin_interfaces.msg import Time

    _stamp_counter[0] += 1
    ns = time.time_ns() + int(ahead * 1e9) + 1000 * _stamp_counter[0]
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def joint_msg(names, rows, times=None, stamp=None, velocities=None, accelerations=None):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp = stamp if stamp is not None else unique_stamp()
    msg.joint_names = list(names)
    times = times if times is not None else [0.0] * len(rows)
    for i, row in enumerate(rows):
        p = JointTrajectoryPoint()
        p.positions = [float(v) for v in row]
        if velocities is not None:
            p.velocities = [float(v) for v in velocities[i]]
        if accelerations is not None:
            p.accelerations = [float(v) for v in accelerations[i]]
        ns = int(round(times[i] * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = ns // 10**9, ns % 10**9
        msg.points.append(p)
    return msg


def same_stamp(a, b):
    return a.sec == b.sec and a.nanosec == b.nanosec


def answered(client, topic, stamp):
    return [m for m in client.inbox[topic] if same_stamp(m.header.stamp, stamp)]


def wait_answer(session, topic, stamp, timeout=10.0):
    client = session['client']
    assert client.spin_until(lambda: answered(client, topic, stamp), timeout), (
        f'no answer on {topic}; node log:\n{session["node"].log()}'
    )
    return answered(client, topic, stamp)[0]


# ------------------------------------------------------------------------------ streaming
def test_streaming_effort_pose_equal_core(session, robot, q_home):
    rng = np.random.default_rng(3)
    q = q_home + np.array([0.2, 0.1, -0.1, 0.3])
    qd, qdd = rng.uniform(-1, 1, 4), rng.uniform(-3, 3, 4)
    order = [2, 0, 3, 1]  # joints matched by name in any order
    msg = joint_msg(
        [NAMES[i] for i in order], [q[order]], velocities=[qd[order]], accelerations=[qdd[order]]
    )
    session['pub'].publish(msg)
    state = wait_answer(session, STATE, msg.header.stamp)
    pose = wait_answer(session, POSE, msg.header.stamp)
    comp = wait_answer(session, EFFORT, msg.header.stamp)
    want = joint_torques(robot, q, qd, qdd)  # the drive train's torque, by default
    assert list(state.name) == NAMES
    np.testing.assert_allclose(state.position, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.velocity, qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.effort, want.total, rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.effort, drive_torques(robot, q, qd, qdd).total, atol=1e-9)
    for part in want._fields:
        np.testing.assert_allclose(getattr(comp, part), getattr(want, part), rtol=0, atol=1e-9)
    x = pt.forward_kinematics(robot, q)
    p = pose.pose
    np.testing.assert_allclose([p.position.x, p.position.y, p.position.z], x[:3], atol=1e-12)
    o = p.orientation  # tool0, as TF has it from the URDF (test_urdf.py proves that frame)
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], pt.tool0_quaternion(x[3]), atol=1e-12)
    assert pose.header.frame_id == 'test_base'


def test_streaming_positions_only_differentiates_the_stream(session, robot, q_home):
    """Positions-only setpoints at 1 kHz: velocity from the stream, not zero."""
    from builtin_interfaces.msg import Time

    rate = np.array([0.1, 0.2, -0.1, 0.0])
    stamps = []
    for k in range(3):
        t = 5000.0 + 0.001 * k
        stamps.append(Time(sec=int(t), nanosec=int(round((t % 1) * 1e9))))
        session['pub'].publish(joint_msg(NAMES, [q_home + rate * 0.001 * k], stamp=stamps[-1]))
    last = wait_answer(session, STATE, stamps[-1])
    np.testing.assert_allclose(last.velocity, rate, atol=1e-6)
    np.testing.assert_allclose(
        last.effort,
        joint_torques(robot, last.position, last.velocity, np.zeros(4)).total,
        atol=1e-6,
    )


# ------------------------------------------------------------------------------ trajectory
def test_trajectory_feedforward_and_playback(session, robot, q_home):
    """A planner's positions: answered JTC-ready, played back from its start, held at its end."""
    from pt1300_dynamics.control.jtc import JtcConfig, trajectory_view, validate_trajectory

    client = session['client']
    t = np.linspace(0.0, 0.6, 31)
    s = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
    q = q_home + s[:, None] * np.array([0.3, 0.2, 0.15, 0.4])
    msg = joint_msg(NAMES, q, times=t)
    session['pub'].publish(msg)
    ff = wait_answer(session, TRAJ, msg.header.stamp)
    start = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    # what a default JTC with command_interfaces [effort] accepts
    jtc = JtcConfig(NAMES, ('effort',), ('position', 'velocity'))
    assert validate_trajectory(trajectory_view(ff), jtc, start) is None
    tf = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in ff.points])
    fq = np.array([p.positions for p in ff.points])
    fqd = np.array([p.velocities for p in ff.points])
    fqdd = np.array([p.accelerations for p in ff.points])
    effort = np.array([p.effort for p in ff.points])
    kept = np.isin(np.round(tf * 1e9), np.round(t * 1e9))
    assert kept.sum() == len(t) and len(tf) == len(t) + 2  # every point, and two added knots
    np.testing.assert_allclose(fq[kept], q, atol=1e-12)
    for v in (fqd, fqdd):
        np.testing.assert_array_equal(v[[0, -1]], 0.0)  # starts and ends at rest
    assert np.max(np.abs(fqd[len(tf) // 2])) > 0.1  # from the spline, not zero
    want = _jtc_effort(robot, ff)
    np.testing.assert_allclose(effort, want, atol=1e-6 * np.abs(want).max())
    np.testing.assert_allclose(effort[-1], pt.gravity_torque(robot, fq[-1]), atol=1e-9)
    # Playback: JointState along the trajectory at publish_rate, stamped start + t.
    end = start + int(round(t[-1] * 1e9))

    def played():
        return [
            m
            for m in client.inbox[STATE]
            if start <= m.header.stamp.sec * 10**9 + m.header.stamp.nanosec <= end
        ]

    client.spin_until(
        lambda: any(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == end for m in played()),
        5.0,
    )
    samples = played()
    assert samples, session['node'].log()
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in samples])
    assert stamps[-1] == end  # the end is published once: the hold of the final position
    last = samples[-1]
    np.testing.assert_allclose(last.position, q[-1], atol=1e-12)
    np.testing.assert_array_equal(last.velocity, 0.0)
    np.testing.assert_allclose(last.effort, pt.gravity_torque(robot, q[-1]), atol=1e-9)
    # The rate is in the stamps: consecutive samples one period apart. How many ticks run
    # depends on the CPU the node gets (a shared 2-core VM skips some): only a loose count.
    assert len(samples) >= 0.25 * 500 * t[-1]
    assert 0.75 / 500 < np.median(np.diff(stamps)) * 1e-9 < 1.25 / 500
    # Between knots (quintic interpolation, then the core), a sample whose effort components
    # arrived too: a slow client's keep-last reader may have dropped some of them.
    client.spin_for(0.2)
    with_components = [m for m in samples[1:-1] if answered(client, EFFORT, m.header.stamp)]
    assert len(with_components) >= 0.5 * len(samples[1:-1])
    mid = with_components[len(with_components) // 2]
    want = joint_torques(robot, mid.position, mid.velocity, _qdd_of(robot, mid, client))
    np.testing.assert_allclose(mid.effort, want.total, atol=1e-9)


def _jtc_effort(robot, ff, period=0.001):
    """The effort a trajectory should carry for JTC with [effort]: its own interpolation's torque.

    JTC commands at t the effort it samples at t + period (with the PID on the error at t), so
    each point carries the torque of the state JTC interpolates one period earlier; the last
    point its own, which JTC keeps commanding after the end.
    """
    from pt1300_dynamics.control.jtc import jtc_sample

    tf = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in ff.points])
    q, qd, qdd = (
        np.array([getattr(p, f) for p in ff.points])
        for f in ('positions', 'velocities', 'accelerations')
    )
    cmd = jtc_sample(tf, q, qd, qdd, None, np.maximum(tf - period, tf[0]))
    want = joint_torques(robot, cmd.q, cmd.qd, cmd.qdd).total
    want[-1] = joint_torques(robot, q[-1], qd[-1], qdd[-1]).total
    return want


def _qdd_of(robot, state, client):
    """Accelerations of a played-back sample, recovered from its inertial torque: M^-1 tau_in."""
    comp = answered(client, EFFORT, state.header.stamp)[0]
    return np.linalg.solve(pt.mass_matrix(robot, state.position), np.array(comp.inertial))


def test_new_trajectory_replaces_running_one(session, q_home):
    client = session['client']
    rclpy = __import__('rclpy')
    t = np.linspace(0.0, 2.0, 11)
    q = q_home + np.linspace(0, 1, 11)[:, None] * np.array([0.2, 0.0, 0.0, 0.0])
    first = joint_msg(NAMES, q, times=t)
    session['pub'].publish(first)
    wait_answer(session, TRAJ, first.header.stamp)
    client.spin_for(0.2)
    second_start = client.node.get_clock().now() + rclpy.duration.Duration(seconds=0.1)
    q2 = np.repeat(q_home[None], 3, axis=0)
    second = joint_msg(NAMES, q2, times=[0.0, 0.1, 0.2], stamp=second_start.to_msg())
    session['pub'].publish(second)
    wait_answer(session, TRAJ, second.header.stamp)
    client.spin_for(0.6)
    after = [
        m
        for m in client.inbox[STATE]
        if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec > second_start.nanoseconds
    ]
    assert after
    first_start = first.header.stamp.sec * 10**9 + first.header.stamp.nanosec
    late_first = [
        m
        for m in client.inbox[STATE]
        if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        > second_start.nanoseconds + 300_000_000
        and m.header.stamp.sec * 10**9 + m.header.stamp.nanosec <= first_start + 2 * 10**9
    ]
    assert not late_first  # the first trajectory's playback stopped


def test_cartesian_paper_move_equals_plan_move(session, robot):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    move = analysis.plan_move(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, dt=0.01)
    tr = move.trajectory
    delta = np.array([0.0, 0.0, 0.7, 0.0])
    law = pt.modified_trapezoid(tr.t / 1.0)
    xd, xdd = law.v[:, None] * delta, law.a[:, None] * delta
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = unique_stamp()
    msg.joint_names = ['tcp']
    for i, ti in enumerate(tr.t):
        p = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = tr.pose[i, :3]
        r = pt.tool0_quaternion(tr.pose[i, 3])  # tool0 as TF has it
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = r
        p.transforms = [tf]
        v, a = Twist(), Twist()
        v.linear.x, v.linear.y, v.linear.z, v.angular.z = xd[i]
        a.linear.x, a.linear.y, a.linear.z, a.angular.z = xdd[i]
        p.velocities, p.accelerations = [v], [a]
        ns = int(round(ti * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = ns // 10**9, ns % 10**9
        msg.points.append(p)
    session['cpub'].publish(msg)
    ff = wait_answer(session, TRAJ, msg.header.stamp)
    np.testing.assert_allclose(np.array([p.positions for p in ff.points]), tr.q, atol=1e-9)
    np.testing.assert_allclose(np.array([p.velocities for p in ff.points]), tr.qd, atol=1e-9)
    np.testing.assert_allclose(np.array([p.accelerations for p in ff.points]), tr.qdd, atol=1e-8)
    effort = np.array([p.effort for p in ff.points])
    want = _jtc_effort(robot, ff)
    np.testing.assert_allclose(effort, want, atol=1e-6 * np.abs(want).max())
    # the rigid part of it is plan_move's (the paper's computation): the drive train is the rest
    drive = joint_torques(robot, tr.q, tr.qd, tr.qdd)
    np.testing.assert_allclose(
        drive.total - drive.rotor_inertia - drive.friction,
        move.effort.total,
        atol=1e-9 * np.abs(move.effort.total).max(),
    )


# ------------------------------------------------------------------------------ services
def test_services_answer(session, robot, q_home):
    from pt1300_dynamics.srv import ComputeFK, ComputeIK, InverseDynamics, PlanMove

    client = session['client']
    node = client.node
    fk = client.call(
        node.create_client(ComputeFK, '/dynamics_node/compute_fk'),
        ComputeFK.Request(name=NAMES, position=list(q_home)),
    )
    assert fk.success, fk.message
    np.testing.assert_allclose([fk.pose.position.x, fk.pose.position.z], [1.8, 0.8], atol=1e-12)
    o = fk.pose.orientation  # tool0 as TF has it
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], pt.tool0_quaternion(fk.yaw), atol=1e-12)

    ik_cli = node.create_client(ComputeIK, '/dynamics_node/compute_ik')
    req = ComputeIK.Request(yaw=0.0)
    req.position.x, req.position.z = 1.8, 0.8
    ik = client.call(ik_cli, req)
    assert ik.success and list(ik.name) == NAMES
    np.testing.assert_allclose(ik.position, q_home, atol=1e-12)
    o = req.orientation  # tool0 as TF has it
    o.x, o.y, o.z, o.w = (float(v) for v in pt.tool0_quaternion(0.3))
    ik = client.call(ik_cli, req)
    assert ik.success and math.isclose(ik.position[0] + ik.position[3], 0.3, abs_tol=1e-12)
    o.x, o.y, o.z, o.w = 0.0, 0.0, 0.6, 0.8  # a z-up frame
    tilted = client.call(ik_cli, req)
    assert not tilted.success and 'z-up' in tilted.message
    o.z, o.w = 0.0, 1.0  # the default: yaw
    req.position.x = 10.0
    far = client.call(ik_cli, req)
    assert not far.success and 'out of reach' in far.message

    id_cli = node.create_client(InverseDynamics, '/dynamics_node/inverse_dynamics')
    qd, qdd = np.array([0.1, -0.2, 0.3, 0.4]), np.array([1.0, 2.0, -1.0, 0.5])
    req = InverseDynamics.Request(acceleration=list(qdd), override_payload=True, payload_mass=120.0)
    req.state.name, req.state.position, req.state.velocity = NAMES, list(q_home), list(qd)
    res = client.call(id_cli, req)
    assert res.success, res.message
    want = joint_torques(robot, q_home, qd, qdd, payload_mass=120.0)
    for part in want._fields:
        np.testing.assert_allclose(getattr(res.effort, part), getattr(want, part), atol=1e-9)
    req.state.position = [0.0, 0.0, float('nan'), 0.0]
    bad = client.call(id_cli, req)
    assert not bad.success and 'NaN' in bad.message

    pm_cli = node.create_client(PlanMove, '/dynamics_node/plan_move')
    req = PlanMove.Request(duration=1.0, sample_period=0.002)
    req.start.x, req.start.z, req.goal.x, req.goal.z = 1.8, 0.8, 1.8, 1.5
    res = client.call(pm_cli, req)
    assert res.success, res.message
    move = analysis.plan_move(robot, [1.8, 0, 0.8], [1.8, 0, 1.5], 1.0, dt=0.002)
    assert len(res.trajectory.points) == len(move.trajectory.t)
    assert all(len(p.effort) == 4 and len(p.accelerations) == 4 for p in res.trajectory.points)
    np.testing.assert_allclose(res.peak_effort, move.summary.peak_torque, rtol=1e-12)
    np.testing.assert_allclose(res.peak_effort_time, move.summary.peak_time, atol=1e-12)
    req.goal.x = 9.0
    res = client.call(pm_cli, req)
    assert not res.success and 'sample' in res.message


# ------------------------------------------------------------------------------ parameters
def test_parameters_from_yaml_and_bad_payload_refused(session, robot, q_home):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    client = session['client']
    get = client.call(
        client.node.create_client(GetParameters, '/dynamics_node/get_parameters'),
        GetParameters.Request(names=['max_points', 'frame_id', 'payload_mass']),
    )
    assert [
        get.values[0].integer_value,
        get.values[1].string_value,
        get.values[2].double_value,
    ] == [MAX_POINTS, 'test_base', PAYLOAD]
    set_cli = client.node.create_client(SetParameters, '/dynamics_node/set_parameters')

    def set_mass(value):
        p = Parameter(
            name='payload_mass',
            value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value),
        )
        return client.call(set_cli, SetParameters.Request(parameters=[p])).results[0]

    for bad in (-5.0, 1e9, float('nan')):
        res = set_mass(bad)
        assert not res.successful and 'payload_mass' in res.reason
    assert set_mass(150.0).successful
    try:
        msg = joint_msg(NAMES, [q_home], velocities=[np.zeros(4)], accelerations=[np.zeros(4)])
        session['pub'].publish(msg)
        state = wait_answer(session, STATE, msg.header.stamp)
        np.testing.assert_allclose(
            state.effort,
            joint_torques(robot, q_home, np.zeros(4), np.zeros(4), payload_mass=150.0).total,
            atol=1e-9,
        )
    finally:
        assert set_mass(PAYLOAD).successful


# ------------------------------------------------------------------------------ bad input
def _bad_inputs(q_home):
    q = np.asarray(q_home)
    two = [q, q + 0.01]
    out_of_limits = q.copy()
    out_of_limits[1] = math.radians(170.0)
    return {
        'empty': joint_msg(NAMES, []),
        'unknown_name': joint_msg(['joint_1', 'joint_2', 'joint_3', 'elbow'], [q]),
        'duplicate_name': joint_msg(['joint_1', 'joint_2', 'joint_2', 'joint_4'], [q]),
        'wrong_length': joint_msg(NAMES, [q[:3]]),
        'wrong_velocity_length': joint_msg(NAMES, [q], velocities=[[0.0, 0.0]]),
        'nan': joint_msg(NAMES, [[q[0], float('nan'), q[2], q[3]]]),
        'inf_velocity': joint_msg(
            NAMES, two, times=[0, 0.1], velocities=[[0, 0, 0, 0], [0, float('inf'), 0, 0]]
        ),
        'non_monotonic_time': joint_msg(NAMES, [q, q, q], times=[0.0, 0.2, 0.1]),
        'out_of_limits': joint_msg(NAMES, [out_of_limits]),
        'too_many_points': joint_msg(
            NAMES, [q] * (MAX_POINTS + 1), times=np.arange(MAX_POINTS + 1) * 1e-3
        ),
        'stale_stamp': joint_msg(NAMES, two, times=[0, 0.1], stamp=unique_stamp(ahead=-60.0)),
        'not_at_rest': joint_msg(
            NAMES, two, times=[0, 0.1], velocities=[[0, 0, 0, 0], [0, 0.2, 0, 0]]
        ),
    }


BAD_KINDS = [
    'empty',
    'unknown_name',
    'duplicate_name',
    'wrong_length',
    'wrong_velocity_length',
    'nan',
    'inf_velocity',
    'non_monotonic_time',
    'out_of_limits',
    'too_many_points',
    'stale_stamp',
    'not_at_rest',
    'unreachable_cartesian',
    'tilted_cartesian',
]


def _cartesian(x, rotation=(0.0, 1.0, 0.0, 0.0)):  # tool0 at yaw 0, z down
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    msg = MultiDOFJointTrajectory()
    msg.header.stamp = unique_stamp()
    msg.joint_names = ['tcp']
    p = MultiDOFJointTrajectoryPoint()
    tf = Transform()
    tf.translation.x, tf.translation.y, tf.translation.z = x
    tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = rotation
    p.transforms = [tf]
    msg.points = [p]
    return msg


@pytest.mark.parametrize('kind', BAD_KINDS)
def test_bad_input_rejected_then_good_answered(session, q_home, kind):
    client = session['client']
    if kind == 'unreachable_cartesian':
        bad, pub = _cartesian([6.0, 0.0, 0.8]), session['cpub']
    elif kind == 'tilted_cartesian':
        bad, pub = _cartesian([1.8, 0.0, 0.8], (0.0, 0.95, 0.3, 0.0)), session['cpub']
    else:
        bad, pub = _bad_inputs(q_home)[kind], session['pub']
    pub.publish(bad)
    good = joint_msg(NAMES, [q_home])
    session['pub'].publish(good)
    wait_answer(session, STATE, good.header.stamp)
    client.spin_for(0.05)
    for topic in (STATE, POSE, EFFORT, TRAJ):
        assert not answered(client, topic, bad.header.stamp), f'{kind}: published on {topic}'
    log = session['node'].log()
    assert 'rejected message' in log


def test_diagnostics_count_rejections(session):
    client = session['client']
    box = client.inbox[DIAG]
    n = len(box)
    assert client.spin_until(lambda: len(box) > n, 5.0)
    status = box[-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == '/dynamics_node: feedforward' and status.hardware_id.startswith('PT1300')
    assert int(values['messages_in']) > 0 and int(values['messages_out']) > 0
    assert int(values['rejected']) >= len(BAD_KINDS)
    assert values['last_rejection']
    assert float(values['compute_ms_median']) > 0.0
    assert float(values['compute_ms_max']) >= float(values['compute_ms_median'])
    # a period with a refusal is WARN or ERROR (the rule is tested in test_diagnostics.py)
    from diagnostic_msgs.msg import DiagnosticStatus

    def period_rejected(status):
        return int({kv.key: kv.value for kv in status.values}['period_rejected'])

    warned = [m.status[0] for m in box if period_rejected(m.status[0])]
    assert warned and all(
        s.level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR) for s in warned
    )


def test_fastdds_profile_is_the_default_and_can_be_declined(session, ros_workspace, tmp_path):
    """Started as ros2 run starts it, the node runs on config/fastdds_node.xml unless told not.

    ``PT1300_FASTDDS_PROFILE=0`` (the launch file's ``fastdds_profile:=false``) declines it; a
    profile Fast DDS could not parse would be logged as an XML parser error (the log is read
    once the process has ended: its stderr is not flushed before).
    """
    from pt1300_dynamics.srv import ComputeFK

    client = session['client']
    logs = []
    for declined in (True, False):
        env = dict(ros_workspace['env'])
        if declined:
            env['PT1300_FASTDDS_PROFILE'] = '0'
        ns = f'/profile_check_{"off" if declined else "on"}'  # not the first node's endpoints
        node = NodeProcess(
            env, log_path=tmp_path / f'node_{declined}.log', ros_args=['-r', f'__ns:={ns}']
        )
        fk = client.node.create_client(ComputeFK, f'{ns}/dynamics_node/compute_fk')
        served = False
        try:  # answered: the node is serving (a SIGINT during start-up would be another test)
            served = (
                fk.wait_for_service(timeout_sec=20.0)
                and client.call(fk, ComputeFK.Request(position=[0.0, 1.2, -0.3, 0.0])).success
            )
        except AssertionError:
            pass  # no answer: reported below with the node's log
        finally:
            client.node.destroy_client(fk)
            log = node.stop()
        assert served and node.proc.returncode == 0, log
        logs.append(log)
    assert 'Fast DDS profile' not in logs[0], logs[0]
    assert 'Fast DDS profile' in logs[1] and 'fastdds_node.xml' in logs[1], logs[1]
    assert 'XMLPARSER' not in logs[1] and 'XML' not in logs[1].replace('fastdds_node.xml', '')


def test_fastdds_profile_only_where_nothing_else_configures_fast_dds():
    import xml.etree.ElementTree as ET

    from pt1300_dynamics.ros.process import FASTDDS_ENV, use_fastdds_profile

    env = {}
    path = use_fastdds_profile(env)
    assert path and path.endswith('fastdds_node.xml')
    assert env == {
        'FASTRTPS_DEFAULT_PROFILES_FILE': path,
        'FASTDDS_DEFAULT_PROFILES_FILE': path,
        'RMW_FASTRTPS_USE_QOS_FROM_XML': '1',
    }
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(path).getroot()
    for kind in ('data_writer', 'data_reader'):
        (profile,) = root.findall(f'p:{kind}', ns)
        assert profile.get('is_default_profile') == 'true'
        assert profile.find('p:historyMemoryPolicy', ns).text == 'DYNAMIC'
    assert root.find('p:data_writer/p:qos/p:publishMode/p:kind', ns).text == 'SYNCHRONOUS'
    (participant,) = root.findall('p:participant', ns)  # a killed process unmatched in 3 s
    assert participant.get('is_default_profile') == 'true'
    discovery = participant.find('p:rtps/p:builtin/p:discovery_config', ns)
    assert discovery.find('p:leaseDuration/p:sec', ns).text == '3'
    assert discovery.find('p:leaseAnnouncement/p:sec', ns).text == '1'
    for name in FASTDDS_ENV:  # the user's own Fast DDS configuration is left alone
        env = {name: 'x'}
        assert use_fastdds_profile(env) is None and env == {name: 'x'}
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_fastdds_profile(env) is None and len(env) == 1
    env = {'PT1300_FASTDDS_PROFILE': '0'}  # declined
    assert use_fastdds_profile(env) is None and len(env) == 1
