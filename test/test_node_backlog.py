"""dynamics_node across processes: a burst of setpoints is answered in passes, each once.

The node runs as ``ros2 run`` starts it (in a namespace of its own); a client in pytest sends
one setpoint, then a long trajectory that holds the node's executor (``trajectory_worker:
false``), then a burst of one-point setpoints as fast as it can, so they wait in the node's
input queue and are taken together. Checked: every answer is one of the setpoints sent and
comes once (on the state and on the effort topic); the last ``input_depth`` sent (what a
keep-last queue of that depth keeps, at least) are all answered, with the stamp, positions and
velocities sent and the torque each joint must deliver (rigid body and drive train) at the
node's payload; the diagnostics report a pass of more than one message. No timing is asserted
(a shared 2-core machine).
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_fixtures import Client, NodeProcess, requires_ros
from setpoint_fixtures import NAMES, PAYLOAD, ROBOT, assert_torques_close, near_home

from pt1300_dynamics.core.drive import JointTorques, joint_torques
from pt1300_dynamics.io import cdr
from pt1300_dynamics.ros import parameters

pytestmark = requires_ros

NS = '/backlog'
INPUT_DEPTH = parameters.by_name('input_depth').default
BURST = INPUT_DEPTH + 100  # more than the queue keeps
HOLD_POINTS = 20_000  # the trajectory that holds the executor (~0.1 s of work)
PERMUTED = ['joint_2', 'joint_4', 'joint_1', 'joint_3']
PARAMS = f"""\
/**:
  ros__parameters:
    model: full
    payload_mass: {PAYLOAD}
    max_points: {HOLD_POINTS}
    resample_period: 0.0
    trajectory_worker: false
    diagnostics_period: 0.2
    frame_id: backlog_base
"""
STATE, EFFORT, DIAG = 'feedforward/joint_states', 'feedforward/effort_components', '/diagnostics'


@pytest.fixture(scope='module')
def session(ros_workspace, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from pt1300_dynamics.msg import EffortComponents
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    tmp = tmp_path_factory.mktemp('backlog')
    params = tmp / 'params.yaml'
    params.write_text(PARAMS)
    node = NodeProcess(
        ros_workspace['env'],
        params_file=params,
        log_path=tmp / 'node.log',
        ros_args=['-r', f'__ns:={NS}'],
    )
    client = Client('pt1300_backlog_client')
    for msg_type, topic in ((JointState, STATE), (EffortComponents, EFFORT)):
        client.listen(msg_type, f'{NS}/{topic}', qos=4 * BURST)
    client.listen(DiagnosticArray, DIAG, qos=100)
    # deep enough that the writer keeps every message until the node has it
    pub = client.node.create_publisher(JointTrajectory, f'{NS}/joint_trajectory', BURST + 10)
    ready = client.spin_until(lambda: client.matched(pub), 30.0)
    try:
        assert ready, f'node not discovered; its log:\n{node.log()}'
        yield {'node': node, 'client': client, 'pub': pub}
    finally:
        client.close()
        log = node.stop()
        assert node.proc.returncode == 0, log


def _stamp(msg):
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def _setpoint(q, qd, qdd, sec, nanosec=0):
    """Bytes as a controller sends them, the joints in its own order (PERMUTED)."""
    order = [NAMES.index(n) for n in PERMUTED]
    return cdr.build_joint_trajectory(
        sec,
        nanosec,
        'controller',
        PERMUTED,
        [0],
        [0],
        q[None, order],
        qd[None, order],
        qdd[None, order],
        np.empty((1, 0)),
    )


def _hold(client):
    """A long trajectory whose stamp is far ahead: computed in the executor, never played."""
    now = client.node.get_clock().now().nanoseconds // 10**9
    t = 1e-3 * np.arange(HOLD_POINTS)
    q = near_home(np.random.default_rng(1), 1)[0] + 0.05 * np.sin(t)[:, None]
    ns = np.round(t * 1e9).astype(np.int64)
    empty = np.empty((HOLD_POINTS, 0))
    return cdr.build_joint_trajectory(
        now + 100_000, 0, 'hold', list(NAMES), ns // 10**9, ns % 10**9, q, empty, empty, empty
    )


def _values(box):
    return [
        {kv.key: kv.value for kv in m.status[0].values}
        for m in box
        if m.status and m.status[0].name.startswith(NS)
    ]


def test_a_burst_is_answered_in_passes_each_setpoint_once(session):
    client, pub = session['client'], session['pub']
    states, efforts = client.inbox[f'{NS}/{STATE}'], client.inbox[f'{NS}/{EFFORT}']
    diag = client.inbox[DIAG]
    rng = np.random.default_rng(2024)
    # one setpoint first: the node is answering
    q0 = near_home(rng, 1)[0]
    pub.publish(_setpoint(q0, np.zeros(4), np.zeros(4), sec=7))
    assert client.spin_until(lambda: any(_stamp(m) == (7, 0) for m in states), 20.0), session[
        'node'
    ].log()
    q, qd, qdd = (
        near_home(rng, BURST),
        rng.normal(0.0, 0.5, (BURST, 4)),
        rng.normal(0.0, 2.0, (BURST, 4)),
    )
    stamps = [(1_000_000 + i, 1000 * i + 1) for i in range(BURST)]
    burst = [_setpoint(q[i], qd[i], qdd[i], *stamps[i]) for i in range(BURST)]
    pub.publish(_hold(client))
    for data in burst:
        pub.publish(data)
    index = {s: i for i, s in enumerate(stamps)}
    last = set(stamps[-INPUT_DEPTH:])

    def answered(box):
        return {_stamp(m) for m in box} & last == last

    ok = client.spin_until(lambda: answered(states) and answered(efforts), 120.0)
    assert ok, (
        f'{len(last - {_stamp(m) for m in states})} of the last {INPUT_DEPTH} '
        f'not answered; node log:\n{session["node"].log()}'
    )
    reports = len(_values(diag))
    client.spin_until(lambda: len(_values(diag)) >= reports + 2, 10.0)  # and any late copies
    for box, what in ((states, 'joint_states'), (efforts, 'effort_components')):
        got = [_stamp(m) for m in box if _stamp(m) in index]
        assert len(got) == len(set(got)), f'{what}: a setpoint answered twice'
        assert len(got) >= INPUT_DEPTH
        assert got == sorted(got, key=index.get), f'{what}: answers out of order'
    by_stamp = {_stamp(m): m for m in efforts}
    for state in states:
        i = index.get(_stamp(state))
        if i is None:
            continue
        assert list(state.name) == list(NAMES) and state.header.frame_id == 'controller'
        np.testing.assert_array_equal(state.position, q[i])
        np.testing.assert_array_equal(state.velocity, qd[i])
        effort = by_stamp[_stamp(state)]
        assert list(effort.name) == list(NAMES)
        want = joint_torques(ROBOT, q[i], qd[i], qdd[i])  # with the drive train
        assert_torques_close(
            JointTorques(*(np.asarray(getattr(effort, f), dtype=float) for f in want._fields)),
            want,
            f'setpoint {i}',
        )
        np.testing.assert_array_equal(state.effort, effort.total)
    kept = len({_stamp(m) for m in states} & set(index))
    values = _values(diag)
    pass_max = max((int(v['messages_per_pass_max']) for v in values), default=0)
    assert pass_max > 1, f'no pass of more than one message ({kept} answered): {values[-3:]}'
    assert values and int(values[-1]['rejected']) == 0, values[-1]
