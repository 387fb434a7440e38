"""The simulated cell over ROS, started as sim_cell.launch.py starts it, with dynamics_node.

``ros2 launch`` is not on PyPI: the module fixture does what the launch file does, by hand.
It takes each node's parameters and remappings from the launch file's own ``configuration``
(the packaged controllers.yaml: JTC [effort] with the gains of the rule), starts ``sim_cell``
and ``dynamics_node`` as ``ros2 run`` would (installed executables, ament index), both on the
cell's ``/clock``, the node's ``feedforward/trajectory`` remapped onto the controller. The truth
robot is the packaged YAML 10-40 % off; the node runs on the truth YAML (so that what is left
of the tracking error is the controller's, not the model's).

One run, in order (each test reads what the ones before it left): a move of every joint with
effort fields sent straight to the controller (efforts against the truth drive model, sampling
against jtc_sample), refusals, the paper's move without and with feedforward (the error factors
of the goal, the start offset of node and controller), a payload change while holding, a push.

Expectations come from the core (drive torques, gravity, FK) and from the JTC port's sampling
(:func:`pt1300_dynamics.control.jtc.jtc_sample`), never from the cell.
"""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_fixtures import DOMAIN_ID, requires_ros

import pt1300_dynamics as pt
from pt1300_dynamics.control.jtc import jtc_sample
from pt1300_dynamics.core.drive import drive_torques, joint_torques
from pt1300_dynamics.sim.tracking import Move, joint_move_at, reference, tracking_error
from pt1300_dynamics.sim.truth import perturbed_config

pytestmark = requires_ros

REPO = Path(__file__).resolve().parents[1]
NS = 1_000_000_000
SEED = 11
NOISE = [30.0, 60.0, 60.0, 6.0]  # N*m, the effort noise's standard deviation
PAPER = ((1.8, 0.0, 0.8, 0.0), (1.8, 0.0, 1.5, 0.0), 1.0)
LEAD = 0.1  # s: a trajectory sent straight to the controller starts this long after now
RTF = 0.5  # the cell's pace
# The cell's pace while the test sends a trajectory or announces a payload change: what takes
# wall time (the test's and the node's answers, their delivery) costs this little sim time, so
# a loaded machine does not move a start past its stamp or a hold after the pick.
TELL_RTF = 0.05
NOMINAL = pt.load_robot()
NAMES = list(NOMINAL.joint_names)


@pytest.fixture(scope='module')
def cell(ros_workspace, tmp_path_factory):
    """sim_cell + dynamics_node as the launch file starts them, and a client."""
    from pt1300_dynamics.msg import ControllerState

    from pt1300_dynamics.ros.cell_client import CellClient, launched_cell

    tmp = tmp_path_factory.mktemp('cell')
    truth_path = tmp / 'truth.yaml'
    truth_path.write_text(yaml.safe_dump(perturbed_config(NOMINAL, seed=SEED)))
    procs = launched_cell(
        REPO,
        {'truth_config': truth_path, 'robot_config': truth_path},
        tmp,
        env=ros_workspace['env'],
        cell={'torque_noise': NOISE, 'noise_seed': SEED, 'real_time_factor': RTF},
    )
    cell_params = procs[0].parameters
    client = CellClient('pt1300_cell_test', domain_id=DOMAIN_ID)
    from sensor_msgs.msg import JointState

    run = {
        'client': client,
        'procs': procs,
        'truth': pt.load_robot(truth_path),
        'gains': {k: v for k, v in cell_params.items() if k.startswith('gains.')},
        'controller_state': client.listen(
            ControllerState, '/arm_controller/controller_state', depth=1000
        ),
        'playback': client.listen(JointState, '/feedforward/joint_states', depth=1000),
        'log': lambda: '\n'.join(p.log()[-4000:] for p in procs),
    }
    assert client.wait_matched('controller', 'node', timeout=60.0), run['log']()
    assert client.wait_for(lambda: client.sim_time() > 0.05, 60.0), run['log']()
    yield run
    client.close()
    logs = [p.stop() for p in procs]
    for p, log in zip(procs, logs):
        assert p.proc.returncode == 0, log
        assert 'Traceback' not in log, log


def gain(run, joint, name):
    return run['gains'][f'gains.{joint}.{name}']


def send_direct(run, t, q, qd, qdd, effort=None):
    """Straight to the controller, stamped now + LEAD; the stamp (ns) once the cell samples it."""
    from pt1300_dynamics.ros.cell_client import trajectory

    c = run['client']
    with c.slowed(TELL_RTF, RTF):
        stamp = int(round((c.sim_now() + LEAD) * NS))
        c.send('controller', trajectory(NAMES, t, q, qd, qdd, stamp_ns=stamp, effort=effort))
        assert started(run, stamp), run['log']()
    return stamp


def started(run, stamp, timeout=30.0):
    box = run['controller_state']
    return run['client'].wait_for(lambda: any(start_ns(m) == stamp for m in box[-200:]), timeout)


def start_ns(msg):
    return msg.trajectory_start.sec * NS + msg.trajectory_start.nanosec


def send_to_node(run, t, q, qd, qdd):
    """To dynamics_node (zero stamp); the stamp of its answer once the controller samples it."""
    from pt1300_dynamics.ros.cell_client import stamp_of, trajectory

    c = run['client']
    with c.slowed(TELL_RTF, RTF):
        for _ in range(3):  # the node's trajectory writer may match the cell after its first
            seen = len(c.sent_to_controller)
            c.send('node', trajectory(NAMES, t, q, qd, qdd))
            assert c.wait_for(
                lambda seen=seen: any(len(m.points) > 1 for m in c.sent_to_controller[seen:]),
                30.0,
            ), run['log']()
            answer = next(m for m in c.sent_to_controller[seen:] if len(m.points) > 1)
            if started(run, stamp_of(answer), timeout=15.0):
                return stamp_of(answer), answer
    raise AssertionError('the controller never started the answer:\n' + run['log']())


def points(robot, move, dt=0.01):
    n = max(1, math.ceil(move.duration / dt - 1e-9))
    t = np.linspace(0.0, move.duration, n + 1)
    q, qd, qdd = move.sample(robot, t)
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0
    return t, q, qd, qdd


# ------------------------------------------------------------------------------- every joint
@pytest.fixture(scope='module')
def joint_run(cell):
    """Out and back on every joint (0.6 s each way), effort = the truth model's, straight to the
    controller; the joint states and controller states of it."""
    c, truth = cell['client'], cell['truth']
    q0 = c.states().q[-1]
    dq = np.array([0.2, 0.15, -0.15, 0.5])
    half = np.linspace(0.0, 0.6, 61)
    out = joint_move_at(q0, q0 + dq, 0.6, half)
    back = joint_move_at(q0 + dq, q0, 0.6, half[1:])
    t = np.r_[half, 0.6 + half[1:]]
    q, qd, qdd = (np.vstack([a, b]) for a, b in zip(out, back))
    effort = joint_torques(truth, q, qd, qdd).total
    stamp = send_direct(cell, t, q, qd, qdd, effort)
    end = stamp / NS + t[-1] + 0.2
    assert c.wait_sim(end + 0.01), cell['log']()
    states = c.states(stamp / NS - 0.01, end)
    ctrl = [
        m
        for m in cell['controller_state']
        if stamp <= m.header.stamp.sec * NS + m.header.stamp.nanosec <= end * NS
    ]
    return dict(stamp=stamp, t=t, q=q, qd=qd, qdd=qdd, effort=effort, states=states, ctrl=ctrl)


def test_measured_effort_equals_the_truth_drive_torques_at_the_measured_states(cell, joint_run):
    # effort[k] acted over (t_k-1, t_k]: the drive model at the period's middle state, the
    # acceleration that period's mean (finite difference of the measured velocities)
    s, truth = joint_run['states'], cell['truth']
    dt = np.diff(s.t)
    whole = np.abs(dt - 1e-3) < 1e-9  # consecutive periods (a dropped message skips a pair)
    q_mid = 0.5 * (s.q[1:] + s.q[:-1])
    qd_mid = 0.5 * (s.qd[1:] + s.qd[:-1])
    qdd = np.diff(s.qd, axis=0) / dt[:, None]
    model = drive_torques(truth, q_mid, qd_mid, qdd).total
    moving = np.abs(qd_mid) > 10.0 * truth.drive.friction_band  # Coulomb = its sign there
    residual = (s.effort[1:] - model)[whole[:, None] & moving]
    sigma = np.broadcast_to(NOISE, moving.shape)[whole[:, None] & moving]
    z = residual / sigma
    print(
        f'{len(z)} samples: residual / noise mean {z.mean():.3f}, std {z.std():.3f}, '
        f'max {np.abs(z).max():.2f}'
    )
    assert len(z) > 2000
    assert abs(z.mean()) < 5.0 / math.sqrt(len(z)) + 0.05  # no bias beyond the model's 3e-4
    assert 0.9 < z.std() < 1.1  # the noise, and nothing else of its size
    assert np.abs(z).max() < 5.5


def test_the_cells_controller_samples_as_jtc_samples_and_commands_its_law(cell, joint_run):
    run = joint_run
    stamp, t = run['stamp'], run['t']
    ctrl = run['ctrl']
    assert len(ctrl) > 100, cell['log']()
    at = np.array([m.header.stamp.sec * NS + m.header.stamp.nanosec - stamp for m in ctrl]) / NS
    want = jtc_sample(t, run['q'], run['qd'], run['qdd'], run['effort'], at)
    ahead = jtc_sample(t, run['q'], run['qd'], run['qdd'], run['effort'], at + 1e-3)
    ref = np.array([m.reference.positions for m in ctrl])
    np.testing.assert_allclose(ref, want.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose([m.reference.velocities for m in ctrl], want.qd, atol=1e-9)
    np.testing.assert_allclose([m.reference.accelerations for m in ctrl], want.qdd, atol=1e-7)
    np.testing.assert_allclose([m.reference.effort for m in ctrl], want.effort, atol=1e-9)
    # the feedback is the joint state the update read, at the same stamp
    states = run['states']
    by_stamp = {round(ti * NS): qi for ti, qi in zip(states.t, states.q)}
    for m in ctrl[::50]:
        key = m.header.stamp.sec * NS + m.header.stamp.nanosec
        if key in by_stamp:
            np.testing.assert_allclose(m.feedback.positions, by_stamp[key], atol=1e-15)
    # output = effort(t + T) + p e + d e_dot, e at t
    p = np.array([gain(cell, j, 'p') for j in NAMES])
    d = np.array([gain(cell, j, 'd') for j in NAMES])
    e = want.q - np.array([m.feedback.positions for m in ctrl])
    ed = want.qd - np.array([m.feedback.velocities for m in ctrl])
    law = ahead.effort + p * e + d * ed
    np.testing.assert_allclose([m.output.effort for m in ctrl], law, rtol=1e-9, atol=1e-6)


def test_trajectories_a_jtc_refuses_are_refused_by_the_cell_and_logged_as_jtc_logs_them(
    cell, joint_run
):
    from pt1300_dynamics.ros.cell_client import trajectory

    c = cell['client']
    q0 = c.states().q[-1]
    now = c.sim_now()
    before = cell['controller_state'][-1]
    two = ([0.0, 0.2], np.stack([q0, q0]))
    bad = {
        'ends in the past': trajectory(NAMES, *two, stamp_ns=int((now - 0.5) * NS)),
        'Velocity of last trajectory point of joint': trajectory(
            NAMES, *two, qd=np.stack([np.zeros(4), np.full(4, 0.1)])
        ),
        "Incoming joint j9 doesn't match": trajectory(
            ['joint_1', 'joint_2', 'joint_3', 'j9'], *two
        ),
        'is not strictly increasing': trajectory(NAMES, [0.0, 0.0], two[1]),
        "Joints on incoming trajectory don't match": trajectory(NAMES[:3], two[0], two[1][:, :3]),
    }
    for msg in bad.values():
        c.send('controller', msg)
    log = cell['procs'][0].log
    assert c.wait_for(lambda: all(text in log() for text in bad), 30.0), log()
    assert all('[ERROR]' in line for line in log().splitlines() if 'ends in the past' in line)
    c.wait_sim(c.sim_time() + 0.05)
    assert start_ns(cell['controller_state'][-1]) == start_ns(before)  # nothing started


# --------------------------------------------------------------------------- the paper's move
@pytest.fixture(scope='module')
def paper_runs(cell, joint_run):
    """The paper's move (300 kg) with PID alone, then with the node's (truth) feedforward."""
    c, robot = cell['client'], NOMINAL
    log_from = len(cell['procs'][0].log())
    q_start = pt.inverse_kinematics(robot, PAPER[0]).q
    runs = {}
    moves = []
    # PID alone: a hold at the start (no effort), then the move
    hold = Move(q_start, q_start, 0.3, kind='joints')
    hold.t0 = send_direct(cell, *points(robot, hold)) / NS
    move = Move(*PAPER)
    move.t0 = send_direct(cell, *points(robot, move)) / NS
    moves += [hold, move]
    assert c.wait_sim(move.t0 + move.duration + 0.3), cell['log']()
    runs['none'] = (move.t0, move.t0 + move.duration + 0.3)
    # back to the start through the node (it ends on the node's hold torque), then the move
    back = Move(np.asarray(PAPER[1]), np.asarray(PAPER[0]), 1.0)
    back.t0 = send_to_node(cell, *points(robot, back))[0] / NS
    assert c.wait_sim(back.t0 + back.duration + 0.3), cell['log']()
    move = Move(*PAPER)
    stamp, answer = send_to_node(cell, *points(robot, move))
    move.t0 = stamp / NS
    moves += [back, move]
    assert c.wait_sim(move.t0 + move.duration + 0.3), cell['log']()
    runs['truth'] = (move.t0, move.t0 + move.duration + 0.3)
    late = [line for line in cell['procs'][0].log()[log_from:].splitlines() if 'after its' in line]
    assert not late, late  # every trajectory reached the controller before its start
    errors = {}
    for name, (t0, t1) in runs.items():
        s = c.states(t0, t1)
        errors[name] = tracking_error(robot, s.t, s.q, reference(robot, moves, s.t))
    return dict(errors=errors, answer=answer, stamp=stamp, move=move)


def test_truth_feedforward_cuts_the_max_tcp_error_tenfold_and_below_a_millimetre(paper_runs):
    none, truth = paper_runs['errors']['none'], paper_runs['errors']['truth']
    print(
        f'max TCP error: PID alone {1e3 * none.tcp_max:.3f} mm, with the truth feedforward '
        f'{1e3 * truth.tcp_max:.4f} mm ({none.tcp_max / truth.tcp_max:.0f}x); RMS '
        f'{1e3 * none.tcp_rms:.3f} / {1e3 * truth.tcp_rms:.4f} mm'
    )
    assert truth.tcp_max <= 1e-3
    assert none.tcp_max >= 10.0 * truth.tcp_max


def test_node_playback_and_the_controller_start_within_one_controller_period(cell, paper_runs):
    """The node answers the zero-stamp move with an explicit start; the controller starts it
    there (its reported trajectory start), and the node's playback (feedforward/joint_states)
    is that same motion on the same clock: at each playback stamp s, the controller's
    reference is jtc_sample of the answer at s - start, and (q_node - q_ctrl) / qd is the offset
    of the two starts."""
    from pt1300_dynamics.ros.cell_client import stamp_of

    stamp, answer = paper_runs['stamp'], paper_runs['answer']
    started_at = [start_ns(m) for m in cell['controller_state'] if start_ns(m) >= stamp]
    assert started_at and started_at[0] == stamp  # the controller started at the answer's stamp
    assert stamp_of(answer) == stamp
    tfs = np.array(
        [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in answer.points]
    )
    fields = [
        np.array([getattr(p, f) for p in answer.points])
        for f in ('positions', 'velocities', 'accelerations', 'effort')
    ]
    playback = [m for m in cell['playback'] if stamp <= stamp_of(m) <= stamp + NS]
    at = np.array([stamp_of(m) - stamp for m in playback]) / NS
    ctrl = jtc_sample(tfs, *fields, at)
    q_node = np.array([m.position for m in playback])
    qd_node = np.array([m.velocity for m in playback])
    j = np.argmax(np.abs(qd_node), axis=1)
    rows = np.arange(len(j))
    moving = np.abs(qd_node[rows, j]) > 0.2
    rows, j = rows[moving], j[moving]
    offsets = (q_node - ctrl.q)[rows, j] / qd_node[rows, j]
    print(
        f'{len(offsets)} playback samples in motion: node - controller start '
        f'{1e3 * np.median(offsets):.4f} ms (max {1e3 * np.abs(offsets).max():.4f} ms); first '
        f'playback stamp {1e3 * at.min():.3f} ms after the start'
    )
    assert len(offsets) > 50
    assert np.all(np.abs(offsets) <= 1e-3)


def test_a_payload_change_while_holding_reaches_the_controller_in_one_message_and_the_arm_holds(
    cell, paper_runs
):
    c, truth = cell['client'], cell['truth']
    q_goal = pt.inverse_kinematics(truth, PAPER[1]).q
    settle = c.sim_time()
    held = c.states(settle - 0.1, settle).q.mean(axis=0)
    prior = start_ns(cell['controller_state'][-1])
    errors = cell['procs'][0].log().count('[ERROR]')
    seen = len(c.sent_to_controller)
    # place: the bag leaves the gripper and the cell says so at the same instant (the test's
    # and the node's wall-time latencies at TELL_RTF)
    with c.slowed(TELL_RTF, RTF):
        c.set_parameters('/sim_cell', payload_mass=0.0)
        t_change = c.sim_now()
        c.set_parameters('/dynamics_node', payload_mass=0.0)
        assert c.wait_for(lambda: len(c.sent_to_controller) > seen, 10.0), cell['log']()
        assert c.wait_for(lambda: start_ns(cell['controller_state'][-1]) > prior, 10.0)
    assert c.wait_sim(c.sim_time() + 0.5), cell['log']()
    new = c.sent_to_controller[seen:]
    assert len(new) == 1 and len(new[0].points) == 1, [len(m.points) for m in new]
    hold = new[0].points[0]
    want = pt.gravity_torque(truth, hold.positions, payload_mass=0.0)
    np.testing.assert_allclose(hold.effort, want, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(hold.positions, q_goal, atol=1e-9)
    # the controller took it (not refused) and commands its effort
    last = cell['controller_state'][-1]
    taken = start_ns(last)
    assert taken > prior and cell['procs'][0].log().count('[ERROR]') == errors, cell['log']()
    np.testing.assert_allclose(last.reference.effort, want, rtol=1e-12)
    assert c.wait_sim(taken / NS + 0.5), cell['log']()  # the recording trails the cell
    after = c.states(taken / NS + 0.3, taken / NS + 0.5).q
    kp = np.array([gain(cell, j, 'p') for j in NAMES])
    sag = (pt.gravity_torque(truth, q_goal) - want) / kp  # what PID alone would let it move
    moved = np.abs(after - held).max(axis=0)
    print(
        f"hold taken {1e3 * (taken / NS - t_change):.1f} ms of sim time after the cell's "
        f'payload changed; moved {1e3 * moved} mrad; PID alone: {1e3 * np.abs(sag)} mrad'
    )
    assert np.all(moved[1:3] < 0.1 * np.abs(sag[1:3]))


def test_apply_wrench_pushes_tool0_from_the_next_period(cell, paper_runs):
    from geometry_msgs.msg import Wrench
    from pt1300_dynamics.srv import ApplyWrench

    c, truth = cell['client'], cell['truth']
    now = c.sim_now()
    req = ApplyWrench.Request(wrench=Wrench(), duration=0.05)
    req.wrench.force.z = -2000.0
    res = c.call(ApplyWrench, '/sim_cell/apply_wrench', req)
    assert res.success, res.message
    start = res.start.sec + 1e-9 * res.start.nanosec
    assert now <= start <= now + 0.1
    assert c.wait_sim(start + 0.1), cell['log']()
    s = c.states(start - 0.02, start + 0.1)
    q = s.q[s.t <= start].mean(axis=0)
    dq = s.q[s.t > start][:20].mean(axis=0) - q  # the first 20 ms of the push
    jt_f = pt.jacobian(truth, q)[:3].T @ np.array([0.0, 0.0, -2000.0])
    j = int(np.argmax(np.abs(jt_f[:3])))
    print(f'J^T F = {jt_f} N*m, moved {dq} rad')
    assert np.sign(dq[j]) == np.sign(np.linalg.solve(pt.mass_matrix(truth, q), jt_f)[j])
    bad = c.call(ApplyWrench, '/sim_cell/apply_wrench', ApplyWrench.Request(duration=0.0))
    assert not bad.success and 'duration' in bad.message
