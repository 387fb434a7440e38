"""Shared set-up of the server, rule and node tests: the robot, JointTrajectory bytes, the
server's settings and the consuming controller (a default JTC).

No rclpy: the bytes come from :func:`pt1300_dynamics.io.cdr.build_joint_trajectory`, which
test_cdr.py proves equal to ``serialize_message`` at every byte but the padding.
"""

from __future__ import annotations

import numpy as np

import pt1300_dynamics as pt
from pt1300_dynamics.control.jtc import JtcConfig
from pt1300_dynamics.control.server import Settings
from pt1300_dynamics.io import cdr

PAYLOAD = 300.0
ROBOT = pt.load_robot(model='full').with_payload(mass=PAYLOAD)
NAMES = ROBOT.joint_names
LIM = ROBOT.limits
Q_HOME = pt.inverse_kinematics(ROBOT, [1.8, 0.0, 0.8, 0.0]).q
MAX_POINTS = 40


def controller(interfaces=('effort',), **kw):
    """The consuming controller: a JTC with ``interfaces`` and JTC's defaults otherwise."""
    return JtcConfig(
        joints=NAMES, command_interfaces=interfaces, state_interfaces=('position', 'velocity'), **kw
    )


def settings(
    max_points=MAX_POINTS,
    resample_period=0.0,
    drive=True,
    interfaces=('effort',),
    controller_period=0.001,
    start_lead=0.1,
    **jtc,
):
    return Settings(
        ROBOT,
        NAMES,
        max_points,
        'elbow_up',
        resample_period,
        drive,
        controller(interfaces, **jtc),
        controller_period,
        start_lead,
    )


def setpoint_bytes(
    q, qd=None, qdd=None, *, names=NAMES, frame_id='base', sec=1, nanosec=0, tfs=(0, 0), effort=None
):
    """One-point JointTrajectory bytes; ``q``, ``qd``, ``qdd`` in the node's joint order.

    ``names`` is the message's own order (a permutation of :data:`NAMES`, or any names: then
    the values are written in the order given).
    """
    if sorted(names) == sorted(NAMES):
        order = [list(NAMES).index(n) for n in names]
    else:
        order = list(range(len(names)))

    def row(v):
        return np.empty((1, 0)) if v is None else np.asarray(v, dtype=float)[order][None]

    return cdr.build_joint_trajectory(
        sec,
        nanosec,
        frame_id,
        list(names),
        [tfs[0]],
        [tfs[1]],
        row(q),
        row(qd),
        row(qdd),
        np.empty((1, 0)) if effort is None else np.asarray(effort, dtype=float)[None],
    )


def trajectory_bytes(n=5, dt=0.05, sec=1, nanosec=0, frame_id='base'):
    """A small multi-point JointTrajectory (positions only) around the home position."""
    t = dt * np.arange(n)
    q = Q_HOME + np.linspace(0.0, 1.0, n)[:, None] * np.array([0.1, 0.05, 0.05, 0.2])
    ns = np.round(t * 1e9).astype(np.int64)
    empty = np.empty((n, 0))
    return cdr.build_joint_trajectory(
        sec, nanosec, frame_id, list(NAMES), ns // 10**9, ns % 10**9, q, empty, empty, empty
    )


def near_home(rng, m, spread=0.05):
    """``m`` positions (m, 4) around the home position, inside every limit."""
    return Q_HOME + rng.normal(0.0, spread, (m, 4))


def elbow_violation():
    """Positions each inside its joint's range whose elbow angle (q3 - q2) is not."""
    q = Q_HOME.copy()
    q[1] = LIM.position_lower[1] + 0.05
    q[2] = min(LIM.position_upper[2] - 0.01, q[1] + LIM.elbow_upper + 0.2)
    assert np.all(q >= LIM.position_lower) and np.all(q <= LIM.position_upper)
    assert q[2] - q[1] > LIM.elbow_upper
    return q


def assert_torques_close(got, want, what=''):
    """Torques of the same rows computed in batches of other sizes: equal to rounding.

    The core evaluates a batch as one matrix product (pt1300_dynamics.core.compiled): a
    matrix-vector product for one row and a matrix-matrix one for many round differently (BLAS), by
    an ulp or two of the largest term. Allowed: 1e-13 of the row's largest torque, each part.
    """
    for part in want._fields:
        a, b = np.asarray(getattr(got, part)), np.asarray(getattr(want, part))
        assert a.shape == b.shape, (what, part)
        scale = np.maximum(1.0, np.abs(b).max(axis=-1, keepdims=True))
        assert np.all(np.abs(a - b) <= 1e-13 * scale), (what, part, np.abs(a - b).max())
