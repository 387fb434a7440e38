"""The monitoring proof through ROS, shortened: sim_cell and dynamics_node as launched.

The truth robot is the packaged YAML 10-40 % off (seed 11); the node runs on a model identified
from it (monitoring_fixtures), with its default bands (no calibration here: bench/monitoring.py
--ros calibrates through ROS), ``collision_reaction: hold``, on the cell's ``/clock``; the cell
adds 1.5 % of each joint's peak torque as noise to the measured effort. One session, in order:
an announced 300 kg pick and the loaded leg through the node (the payload estimate 0.5 s into the
motion), an unannounced drop (a payload mismatch, not a collision), the drop announced, then a
2 kN push at tool0 through ``~/apply_wrench`` (``monitor/collision`` within 10 ms of sim time,
the joints named, and the controller given a hold at the measured position, where the arm
comes to rest). Everything is judged on the stamps, which are the measurements' sim time.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_fixtures import DOMAIN_ID, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.sim.lockstep import standard_cycle
from pt1300_dynamics.sim.truth import perturbed_config

pytest.importorskip('cvxpy')
pytest.importorskip('mujoco')
from monitoring_fixtures import cycle_noise, identified_model  # noqa: E402

pytestmark = requires_ros

REPO = Path(__file__).resolve().parents[1]
NS = 1_000_000_000
NOMINAL = pt.load_robot()
NAMES = list(NOMINAL.joint_names)
RTF = 1.0  # the cell's pace (the launch file's default)
# The cell's pace while the test sends the leg or drops the bag: the wall time those take
# (answers, parameter calls, their delivery) costs this little sim time, so the drop's instant
# is known to the sim time of a period or two however loaded the machine is.
TELL_RTF = 0.01


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.fixture(scope='module')
def session(ros_workspace, tmp_path_factory):
    from pt1300_dynamics.msg import CollisionState, PayloadEstimate

    from pt1300_dynamics.ros.cell_client import CellClient, launched_cell

    tmp = tmp_path_factory.mktemp('monitoring_ros')
    truth_path = tmp / 'truth.yaml'
    truth_path.write_text(yaml.safe_dump(perturbed_config(NOMINAL, seed=11)))
    truth = pt.load_robot(truth_path)
    model_path = tmp / 'identified.yaml'
    model = identified_model(NOMINAL, truth, model_path)
    loaded, empty, q0 = standard_cycle(model, 300.0)
    procs = launched_cell(
        REPO,
        {'truth_config': truth_path, 'robot_config': model_path},
        tmp,
        env=ros_workspace['env'],
        cell={
            'torque_noise': cycle_noise(truth, loaded, empty).tolist(),
            'noise_seed': 3001,
            'initial_positions': q0.tolist(),
            'payload_mass': 0.0,
        },
        node={'payload_mass': 0.0, 'collision_reaction': 'hold'},
    )
    client = CellClient('pt1300_monitoring_test', domain_id=DOMAIN_ID)
    s = {
        'client': client,
        'loaded': loaded,
        'collision': client.listen(CollisionState, '/monitor/collision', depth=1000),
        'payload': client.listen(PayloadEstimate, '/monitor/payload', depth=1000),
        'log': lambda: '\n'.join(p.log()[-4000:] for p in procs),
    }
    assert client.wait_matched('controller', 'node', timeout=60.0), s['log']()
    assert client.wait_for(lambda: client.sim_time() > 0.2, 60.0), s['log']()
    try:
        run(s)
        yield s
    finally:
        client.close()
        logs = [p.stop() for p in procs]
    for p, log in zip(procs, logs):
        assert p.proc.returncode == 0, log
        assert 'Traceback' not in log, log
    assert 'not a safety function' in logs[1]


def run(s):
    """The session's events; their sim times into ``s``."""
    from geometry_msgs.msg import Wrench
    from pt1300_dynamics.srv import ApplyWrench

    from pt1300_dynamics.ros.cell_client import stamp_of, trajectory

    c, leg = s['client'], s['loaded']
    c.set_parameters('/dynamics_node', payload_mass=300.0)  # a pick is announced first
    c.set_parameters('/sim_cell', payload_mass=300.0)
    c.wait_sim(c.sim_time() + 0.3)
    seen = len(c.sent_to_controller)
    with c.slowed(TELL_RTF, RTF):
        for _ in range(3):  # the node's trajectory writer may match the cell after its first
            c.send('node', trajectory(NAMES, leg.t, leg.q, leg.qd, leg.qdd))
            if c.wait_for(lambda: any(len(m.points) > 1 for m in c.sent_to_controller[seen:]), 10):
                break
    answer = next(m for m in c.sent_to_controller[seen:] if len(m.points) > 1)
    s['start'] = start = stamp_of(answer) / NS
    assert c.wait_sim(start + 0.75), s['log']()
    with c.slowed(TELL_RTF, RTF):
        s['drop'] = (c.sim_now(),)
        c.set_parameters('/sim_cell', payload_mass=0.0)  # the bag drops, unannounced
        s['drop'] += (c.sim_now(),)
    assert c.wait_sim(s['drop'][1] + 0.15), s['log']()
    c.set_parameters('/dynamics_node', payload_mass=0.0)  # now it is
    assert c.wait_sim(start + 1.1), s['log']()
    s['holds_before'] = len(c.sent_to_controller)
    force = 2000.0 * np.array([0.0, 1.0, 0.3]) / np.hypot(1.0, 0.3)
    req = ApplyWrench.Request(duration=0.05)
    req.wrench = Wrench()
    req.wrench.force.x, req.wrench.force.y, req.wrench.force.z = force.tolist()
    res = c.call(ApplyWrench, '/sim_cell/apply_wrench', req)
    assert res.success, res.message
    s['push'] = res.start.sec + res.start.nanosec * 1e-9
    assert c.wait_sim(s['push'] + 1.5), s['log']()


def test_the_payload_picked_is_estimated_within_5kg_half_a_second_into_the_motion(session):
    s = session
    after = [m for m in s['payload'] if s['start'] + 0.5 <= stamp(m) < s['drop'][0]]
    assert after, s['log']()
    print(f'\n300 kg picked: {after[0].mass:.2f} +- {after[0].std_error:.2f} kg at 0.5 s')
    assert abs(after[0].mass - 300.0) <= 5.0 and after[0].consistent
    off = [
        (round(stamp(m) - s['start'], 3), round(m.mass, 1))
        for m in after
        if abs(m.mass - 300.0) > 5.0
    ]
    assert not off, f'estimates off by more than 5 kg, (s into the motion, kg): {off}'


def test_an_unannounced_drop_is_a_payload_mismatch_not_a_collision(session):
    s = session
    t0, t1 = s['drop']
    window = [m for m in s['collision'] if t0 <= stamp(m) < s['push']]
    assert window and not any(m.collision for m in window)
    flagged = [stamp(m) for m in s['payload'] if stamp(m) >= t0 and not m.consistent]
    assert flagged, 'the drop was never flagged'
    # [t0, t1]: the cell's clock around the set, at TELL_RTF (a few ms of sim time apart)
    print(f'\nunannounced drop: payload mismatch {1e3 * (flagged[0] - t1):.0f} ms after the set')
    assert flagged[0] - t1 <= 0.25


def test_a_2kN_push_is_a_collision_within_10ms_naming_the_joints_and_the_arm_is_held(session):
    s = session
    c = s['client']
    hits = [m for m in s['collision'] if m.collision and stamp(m) >= s['push']]
    assert hits, s['log']()
    latency = stamp(hits[0]) - s['push']
    named = set().union(*(set(m.joints) for m in hits if stamp(m) <= s['push'] + 0.01))
    print(
        f'\n2 kN push: collision after {1e3 * latency:.0f} ms of sim time, joints {sorted(named)}'
    )
    assert latency <= 0.010
    assert 'joint_1' in named  # tangential: the waist carries it
    # the reaction: a one-point hold at the measured position reached the controller
    holds = [m for m in c.sent_to_controller[s['holds_before'] :] if len(m.points) == 1]
    assert holds, s['log']()
    near = c.states(stamp(hits[0]) - 0.002, stamp(hits[0]) + 0.002)
    at = near.q[int(np.argmin(np.abs(near.t - stamp(hits[0]))))]  # the state it was flagged at
    np.testing.assert_allclose(holds[0].points[0].positions, at, atol=1e-9)
    # braking from the swing at the effort limits takes ~0.5 s, the 5 Hz PD settles after it
    late = c.states(s['push'] + 1.3, s['push'] + 1.5)
    assert np.max(np.abs(late.qd)) < 0.02, 'the arm did not come to rest'
    assert np.max(np.abs(late.q - holds[0].points[0].positions)) < 0.01, 'not where it was held'
