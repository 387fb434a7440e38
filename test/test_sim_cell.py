"""The simulated cell without ROS: the gain rule, JTC's law in lockstep with the plant, the holds.

Expectations come from the core (mass matrix, rotor inertia, gravity torque) and from the JTC
port's own public sampling (:func:`pt1300_dynamics.control.jtc.jtc_sample`), never from the cell.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import pt1300_dynamics as pt
from pt1300_dynamics.control.jtc import (
    JtcConfig,
    LocalTrajectory,
    Point,
    Trajectory,
    jtc_sample,
    trajectory_view,
)
from pt1300_dynamics.sim.cell import (
    GAIN_POSE,
    NS,
    SimCell,
    controller_parameters,
    gains_parameters,
    rule_gains,
)

NOMINAL = pt.load_robot()
CONTROLLERS = pt.default_config_path().parent / 'controllers.yaml'
REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'sim_cell.launch.py'


def launch_module():
    spec = importlib.util.spec_from_file_location('sim_cell_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # launch and launch_ros are imported only when launching
    return module


def share(*parts):
    return str(REPO.joinpath(*parts))


def config(gains=None, **kwargs):
    return JtcConfig(
        joints=NOMINAL.joint_names,
        command_interfaces=('effort',),
        state_interfaces=('position', 'velocity'),
        gains=rule_gains(NOMINAL) if gains is None else gains,
        update_rate=1000,
        **kwargs,
    )


class Msg:
    """A trajectory_msgs/JointTrajectory shaped object (no ROS here)."""

    class Stamp:
        def __init__(self, ns):
            self.sec, self.nanosec = divmod(int(ns), NS)

    class Header:
        def __init__(self, ns):
            self.stamp = Msg.Stamp(ns)
            self.frame_id = ''

    class P:
        def __init__(self, tfs_ns, **fields):
            self.time_from_start = Msg.Stamp(tfs_ns)
            for k in ('positions', 'velocities', 'accelerations', 'effort'):
                setattr(self, k, list(fields.get(k, [])))

    def __init__(self, stamp_ns, names, t, **fields):
        self.header = Msg.Header(stamp_ns)
        self.joint_names = list(names)
        self.points = [
            Msg.P(int(round(ti * NS)), **{k: v[i] for k, v in fields.items() if v is not None})
            for i, ti in enumerate(t)
        ]


def test_rule_gains_place_both_poles_of_each_joint_at_minus_omega():
    gains = rule_gains(NOMINAL, digits=0)
    q = pt.inverse_kinematics(NOMINAL, GAIN_POSE).q
    d = NOMINAL.drive
    m = np.diag(pt.mass_matrix(NOMINAL, q)) + d.gear_ratio**2 * d.rotor_inertia
    w = 2 * math.pi * 5.0
    for j, name in enumerate(NOMINAL.joint_names):
        g = gains[name]
        # s^2 m + s d + p = m (s + w)^2: a double pole at -w
        roots = np.roots([m[j], g.d, g.p])
        np.testing.assert_allclose(roots, [-w, -w], rtol=1e-6)
        assert g.i == 0.0 and g.ff_velocity_scale == 0.0
    rounded = rule_gains(NOMINAL)
    for name in NOMINAL.joint_names:
        assert float(f'{gains[name].p:.3g}') == rounded[name].p


def test_controllers_yaml_carries_the_rule_gains_and_jtc_with_effort():
    text = yaml.safe_load(CONTROLLERS.read_text())
    name, rate, params = controller_parameters(text)
    assert name == 'arm_controller' and rate == 1000
    assert params['command_interfaces'] == ['effort']
    assert params['state_interfaces'] == ['position', 'velocity']
    assert params['joints'] == list(NOMINAL.joint_names)
    want = gains_parameters(rule_gains(NOMINAL), names=('p', 'i', 'd', 'ff_velocity_scale'))
    assert {k: params[k] for k in want} == want
    manager = text['controller_manager']['ros__parameters']
    assert manager['joint_state_broadcaster']['type'] == (
        'joint_state_broadcaster/JointStateBroadcaster'
    )
    # a JTC would configure with these parameters
    JtcConfig.from_parameters(
        {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
        | {'update_rate': rate}
    )


def test_launch_file_declares_its_arguments_and_remaps_the_node_onto_the_controller():
    module = launch_module()
    doc = module.__doc__
    for name, (_default, text) in module.ARGUMENTS.items():
        assert f'{name}:=' in doc and text, name
    args = {name: default for name, (default, _) in module.ARGUMENTS.items()}
    conf = module.configuration(args, share=share)
    cell = conf['sim_cell']['parameters'][0]
    node_file, node = conf['dynamics_node']['parameters']
    assert cell['controller_name'] == 'arm_controller' and cell['update_rate'] == 1000
    assert cell['command_interfaces'] == ['effort']
    assert cell['use_sim_time'] and node['use_sim_time']
    assert conf['dynamics_node']['remappings'] == [
        ('feedforward/trajectory', 'arm_controller/joint_trajectory')
    ]
    assert node['controller_period'] == pytest.approx(1e-3)
    assert node['controller_command_interfaces'] == ['effort']
    assert Path(node_file) == REPO / 'config' / 'pt1300_node.yaml'
    assert 'dynamics_node' in yaml.safe_load(Path(node_file).read_text())


def test_launch_description_starts_the_cell_and_the_node_remapped_onto_the_controller():
    pytest.importorskip('launch', reason='launch is not on PyPI: runs on a ROS host')
    pytest.importorskip('launch_ros', reason='launch_ros is not on PyPI: runs on a ROS host')
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchContext

    description = launch_module().generate_launch_description()
    context = LaunchContext()
    for arg in description.entities:
        if isinstance(arg, DeclareLaunchArgument):
            context.launch_configurations[arg.name] = arg.default_value[0].perform(context)
    (opaque,) = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    nodes = opaque.execute(context)
    assert [n.node_executable for n in nodes] == ['sim_cell', 'dynamics_node']


def test_the_controllers_few_samples_equal_jtcs_bulk_sampling_bit_for_bit():
    # Trajectory.sample of one or two times (the controller's update) takes a per-sample path;
    # its values must be those of the array path, for every polynomial degree and both methods.
    rng = np.random.default_rng(3)
    n, dof = 40, 4
    for trial in range(24):  # every degree and effort combination twice
        t = np.cumsum(rng.uniform(0.001, 0.1, n))
        t -= t[0]
        has = np.ones((n, 4), dtype=bool)
        has[:, 1 + trial % 3 :] = trial % 4 == 3  # quintic, cubic, linear, and effort-free
        values = [rng.normal(size=(n, dof)) * has[:, [k]] for k in range(4)]
        local = LocalTrajectory(0, np.rint(t * NS).astype(np.int64), *values, has)
        for method in ('splines', 'none'):
            traj = Trajectory(local, start_ns=NS, interpolation_method=method)
            traj.set_point_before(NS - 5_000_000, Point(*rng.normal(size=(2, dof)), None, None))
            times = rng.integers(NS - 4_000_000, NS + int(t[-1] * NS) + 100_000_000, 30)
            bulk = traj.sample(times)
            for a in range(0, len(times), 2):
                few = traj.sample(times[a : a + 2])
                for got, want in zip(few, bulk):
                    np.testing.assert_array_equal(got, want[a : a + 2])


@pytest.fixture(scope='module')
def plant_cls():
    pytest.importorskip('mujoco')
    from pt1300_dynamics.sim.plant import Plant

    return Plant


def test_cell_commands_jtc_law_with_effort_sampled_one_period_ahead(plant_cls):
    """Each update commands effort(t + T) + p e(t) + d e_dot(t), e from jtc_sample at t, and the
    plant gets it clamped; the reference is jtc_sample of the trajectory received."""
    robot = NOMINAL
    gains = rule_gains(robot)
    cell = SimCell(plant_cls(robot), config(gains))
    q0 = cell.state.position
    t = np.linspace(0.0, 0.5, 26)
    q = q0 + np.outer(np.sin(np.pi * t / 0.5) ** 2, [0.05, 0.02, -0.03, 0.1])
    qd = np.gradient(q, t, axis=0)
    qd[-1] = 0.0
    effort = np.outer(np.ones_like(t), pt.gravity_torque(robot, q0)) + 50.0 * np.outer(
        t, [1, 2, 3, 4]
    )
    for _ in range(5):
        cell.step()
    stamp = cell.time_ns + 20_000_000
    refusal, late = cell.receive(
        trajectory_view(Msg(stamp, robot.joint_names, t, positions=q, velocities=qd, effort=effort))
    )
    assert refusal is None and not late
    p = np.array([gains[n].p for n in robot.joint_names])
    d = np.array([gains[n].d for n in robot.joint_names])
    rows = []
    for _ in range(600):
        now = cell.time_ns
        before = cell.state
        cell.step()
        snap = cell.snapshot()
        assert snap.time_ns == now
        if now >= stamp:
            assert snap.trajectory_start_ns == stamp
            rows.append((now, before, snap))
    rel = np.array([(now - stamp) / NS for now, _, _ in rows])
    at = jtc_sample(t, q, qd, None, effort, rel)
    ahead = jtc_sample(t, q, qd, None, effort, rel + 1e-3)
    ref = np.array([s.reference.positions for _, _, s in rows])
    np.testing.assert_allclose(ref, at.q, rtol=0, atol=1e-12)
    ref_v = np.array([s.reference.velocities for _, _, s in rows])
    np.testing.assert_allclose(ref_v, at.qd, rtol=0, atol=1e-10)
    e = at.q - np.array([b.position for _, b, _ in rows])
    ed = at.qd - np.array([b.velocity for _, b, _ in rows])
    want = ahead.effort + p * e + d * ed
    np.testing.assert_allclose([s.output for _, _, s in rows], want, rtol=1e-12, atol=1e-6)
    lim = robot.limits.effort
    applied = [s.applied for _, _, s in rows]
    np.testing.assert_allclose(applied, np.clip(want, -lim, lim), rtol=1e-12, atol=1e-6)
    # after the last point JTC keeps commanding it, effort included
    assert not snap.holding
    np.testing.assert_allclose(snap.reference.effort, effort[-1], rtol=1e-12)


def test_cell_refuses_what_jtc_refuses_and_counts_late_arrivals(plant_cls):
    robot = NOMINAL
    cell = SimCell(plant_cls(robot), config())
    for _ in range(500):
        cell.step()
    q0 = cell.state.position
    names = robot.joint_names
    t = [0.0, 0.2]
    q = [q0, q0 + 0.01]
    stale, _ = cell.receive(trajectory_view(Msg(cell.time_ns - 300_000_000, names, t, positions=q)))
    assert stale.kind == 'stale_stamp' and 'ends in the past' in str(stale)
    moving, _ = cell.receive(
        trajectory_view(Msg(0, names, t, positions=q, velocities=[np.zeros(4), np.ones(4)]))
    )
    assert moving.kind == 'not_at_rest'
    unknown, _ = cell.receive(trajectory_view(Msg(0, ['a', 'b', 'c', 'd'], t, positions=q)))
    assert unknown.kind == 'joint_names'
    _, late = cell.receive(trajectory_view(Msg(cell.time_ns - 100_000_000, names, t, positions=q)))
    assert late
    n = cell.counters
    assert (n.received, n.refused, n.accepted, n.late) == (4, 3, 1, 2)


def test_cell_holds_as_jtc_does_after_activation_effort_zero_so_the_arm_sags_by_g_over_kp(
    plant_cls,
):
    robot = NOMINAL
    gains = rule_gains(robot)
    plant = plant_cls(robot)
    cell = SimCell(plant, config(gains))
    q0 = cell.state.position
    for _ in range(800):  # 25 time constants 1 / omega of the rule's gains
        s = cell.step()
    kp = np.array([gains[n].p for n in robot.joint_names])
    # at rest the PID alone, p (q0 - q), holds the gravity torque, to within stiction's F_c
    held = pt.gravity_torque(robot, s.position) - kp * (q0 - s.position)
    assert np.all(np.abs(held) <= robot.drive.coulomb * (1 + 1e-3)), held
    sag = s.position - q0
    assert np.all(sag[1:3] < -1e-3), sag  # by about g / p: 1.5 and 3.4 mrad
    assert cell.snapshot().holding
    np.testing.assert_allclose(cell.snapshot().reference.effort, 0.0)
