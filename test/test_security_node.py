"""Security of the node's inputs: the safe YAML loader only, and no file opened from input.

The node opens one file: the robot config named at start-up, through the core's loader
(``yaml.safe_load``). Nothing in a message, a service request or a run-time parameter is used as
a path; ``robot_config`` is read-only once the node runs. File opens are observed with a Python
audit hook (``sys.addaudithook``: the ``open`` event of every Python-level open and import).
"""

import sys

import numpy as np
import pytest
import yaml
from ros_fixtures import REPO, InProcessNode, requires_ros

import pt1300_dynamics as pt

pytestmark = requires_ros

NAMES = ['joint_1', 'joint_2', 'joint_3', 'joint_4']
HOSTILE = [
    '/etc/passwd',
    '../../../../etc/shadow',
    'file:///etc/hosts',
    '~/.ssh/id_rsa',
    '$(touch /tmp/x)',
    '\x00',
    'C:\\Windows\\win.ini',
]


class _Opens:
    """Paths opened by this process while ``active`` (audit hooks cannot be removed)."""

    active = False
    seen = []

    @classmethod
    def hook(cls, event, args):
        if cls.active and event == 'open':
            cls.seen.append(args[0])


sys.addaudithook(_Opens.hook)


class _WatchOpens:
    def __enter__(self):
        _Opens.seen = []
        _Opens.active = True
        return _Opens.seen

    def __exit__(self, *exc):
        _Opens.active = False


def test_start_up_loads_the_config_through_the_core_safe_loader(
    ros_workspace, tmp_path, monkeypatch
):
    config = tmp_path / 'robot.yaml'
    config.write_text((REPO / 'config' / 'pt1300.yaml').read_text())
    calls = []
    real_load_robot = pt.load_robot

    def spy(path=None, model=None):
        calls.append((path, model))
        return real_load_robot(path, model=model)

    def unsafe(*args, **kwargs):
        raise AssertionError('an unsafe YAML loader was used')

    real_load = yaml.load

    def load(stream, Loader):  # noqa: N803 (PyYAML's name)
        if not issubclass(Loader, yaml.SafeLoader):
            raise AssertionError(f'yaml.load with {Loader.__name__}')
        return real_load(stream, Loader)

    from pt1300_dynamics.ros import node as node_module

    monkeypatch.setattr(node_module, 'load_robot', spy)  # what the node calls
    for name in ('unsafe_load', 'full_load', 'load_all', 'unsafe_load_all', 'full_load_all'):
        monkeypatch.setattr(yaml, name, unsafe)
    monkeypatch.setattr(yaml, 'load', load)
    safe = []
    real_safe_load = yaml.safe_load
    monkeypatch.setattr(yaml, 'safe_load', lambda s: safe.append(1) or real_safe_load(s))
    with _WatchOpens() as opened:
        node = InProcessNode({'robot_config': str(config), 'model': 'paper'})
    try:
        assert calls == [(str(config), 'paper')]
        assert safe, 'the config was not read with yaml.safe_load'
        robot = node.node.server.robot
        assert robot.source == str(config) and robot.model == 'paper'
        config_opens = [p for p in opened if str(p).endswith('.yaml')]
        assert config_opens == [str(config)] or config_opens == [config], opened
    finally:
        node.close()


def test_python_object_tag_is_refused_by_the_loader(tmp_path):
    marker = tmp_path / 'ran'
    evil = tmp_path / 'evil.yaml'
    evil.write_text(
        (REPO / 'config' / 'pt1300.yaml')
        .read_text()
        .replace('  l0: 0.30', f'  l0: !!python/object/apply:os.system ["touch {marker}"]', 1)
    )
    with pytest.raises(pt.ConfigError, match='not valid YAML'):
        pt.load_robot(evil)
    assert not marker.exists()


@pytest.fixture(scope='module')
def secure(ros_workspace):
    node = InProcessNode({'max_points': 20}, name='pt1300_security')
    yield node
    node.close()


def test_robot_config_is_read_only_at_run_time_and_opens_nothing(secure, tmp_path):
    from rclpy.parameter import Parameter

    other = tmp_path / 'other.yaml'
    other.write_text((REPO / 'config' / 'pt1300.yaml').read_text())
    source = secure.node.server.robot.source
    for value in [str(other)] + HOSTILE:
        with _WatchOpens() as opened:
            res = secure.node.set_parameters([Parameter('robot_config', value=value)])[0]
        assert not res.successful and 'read-only' in res.reason, res.reason
        assert opened == [], opened
        assert secure.node.server.robot.source == source
        assert secure.node.get_parameter('robot_config').value == ''


def _messages(q):
    """Good and bad messages whose strings look like paths."""
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import (
        JointTrajectory,
        JointTrajectoryPoint,
        MultiDOFJointTrajectory,
        MultiDOFJointTrajectoryPoint,
    )

    out = []
    for i, text in enumerate(HOSTILE):
        good = JointTrajectory(joint_names=NAMES)
        good.header.frame_id = text
        good.header.stamp.sec = 10 + i
        good.points = [JointTrajectoryPoint(positions=list(q))]
        bad = JointTrajectory(joint_names=NAMES[:3] + [text])
        bad.points = [JointTrajectoryPoint(positions=list(q))]
        cart = MultiDOFJointTrajectory(joint_names=[text])
        cart.header.frame_id = text
        tf = Transform()
        tf.translation.x, tf.translation.z = 1.8, 0.8
        tf.rotation.y, tf.rotation.w = 1.0, 0.0  # tool0 at yaw 0, as TF has it (z down)
        cart.points = [MultiDOFJointTrajectoryPoint(transforms=[tf])]
        out.append((good, bad, cart))
    return out


def _requests(q, text):
    from pt1300_dynamics.srv import ComputeFK, ComputeIK, InverseDynamics, PlanMove

    fk = ComputeFK.Request(name=NAMES[:3] + [text], position=list(q))
    ik = ComputeIK.Request(branch=text)
    ik.position.x, ik.position.z = 1.8, 0.8
    idr = InverseDynamics.Request()
    idr.state.header.frame_id = text
    idr.state.name, idr.state.position = NAMES, list(q)
    plan = PlanMove.Request(duration=0.2, sample_period=0.01, branch=text)
    plan.start.x, plan.start.z, plan.goal.x, plan.goal.z = 1.8, 0.8, 1.8, 0.9
    return [
        (secure_handler, req)
        for secure_handler, req in (
            ('compute_fk', fk),
            ('compute_ik', ik),
            ('inverse_dynamics', idr),
            ('plan_move', plan),
        )
    ]


def test_no_file_is_opened_from_messages_requests_or_parameters(secure):
    from pt1300_dynamics.srv import ComputeFK, ComputeIK, InverseDynamics, PlanMove
    from rclpy.parameter import Parameter

    node = secure.node
    responses = {
        'compute_fk': ComputeFK.Response,
        'compute_ik': ComputeIK.Response,
        'inverse_dynamics': InverseDynamics.Response,
        'plan_move': PlanMove.Response,
    }
    q = pt.inverse_kinematics(pt.load_robot(), [1.8, 0.0, 0.8, 0.0]).q

    def everything():
        for good, bad, cart in _messages(q):
            node.on_joint_trajectory(good)
            node.on_joint_trajectory(bad)
            node.on_cartesian_trajectory(cart)
        for text in HOSTILE:
            for handler, req in _requests(q, text):
                node.service_callbacks[handler](req, responses[handler]())
            node.set_parameters([Parameter('frame_id', value=text)])
            node.set_parameters([Parameter('ik_branch', value=text)])
        node.publish_diagnostics()

    everything()  # once unobserved: lazy imports open their modules the first time
    secure.clear()
    rejected = node.accounting.rejected
    with _WatchOpens() as opened:
        everything()
    assert opened == [], opened
    # The good ones were answered (frame_id is only copied into the answer), the bad refused:
    # per string, the joint setpoint, then the Cartesian one.
    states = secure.outbox['state']
    # (a string crosses the wire as a C string: it ends at a NUL)
    want = [t.split('\x00')[0] for t in HOSTILE for _ in 'jc']
    assert [s.header.frame_id for s in states] == want
    assert node.accounting.rejected - rejected >= len(HOSTILE)
    assert np.isfinite(states[0].effort).all()
    node.set_parameters([Parameter('frame_id', value='base_link')])
