"""The node's services, on one public context: request -> library call -> response.

``~/compute_fk``, ``~/compute_ik``, ``~/inverse_dynamics``, ``~/plan_move`` (the same code path
as ``pt1300 move``), the engineering answers ``~/max_payload`` and ``~/fastest_move``
(``pt1300 max-payload``, ``pt1300 fastest``), ``~/joint_loads`` (``pt1300 loads``) and
``~/set_payload`` (a ``geometry_msgs/Inertia``). Bad requests answer ``success=false`` with the
reason; FK/ID/loads outside the joint limits answer with a warning.

The handlers read the node's state only through :class:`ServiceContext`, which the node
creates and keeps current; nothing here reaches into the node.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import Header

import pt1300_dynamics as pt
from pt1300_dynamics import analysis, engineering, model
from pt1300_dynamics.ros import convert, parameters
from pt1300_dynamics.ros.trajectory import InputError, joint_order

__all__ = ['ServiceContext', 'register']


@dataclass
class ServiceContext:
    """What the services need from the node.

    ``robot()`` is the robot with the payload in force; ``branch()``/``frame_id()`` the current
    parameter values; ``stamp()`` the node clock's now as a message; ``apply_payload(p)`` makes a
    :class:`~pt1300_dynamics.model.Payload` the node's payload from the next message on.
    """

    names: list
    payload_max: float
    max_plan_samples: int
    robot: Callable
    branch: Callable
    frame_id: Callable
    stamp: Callable
    apply_payload: Callable


def register(node, ctx):
    """Create every service on ``node`` (``~/<name>``); return ``{name: callback}``.

    A callback is what the service runs, ``callback(request, response) -> response``: tests
    and in-process callers use the same one.
    """
    from pt1300_dynamics.srv import (
        ComputeFK,
        ComputeIK,
        FastestMove,
        InverseDynamics,
        JointLoads,
        MaxPayload,
        PlanMove,
        SetPayload,
    )
    callbacks = {}
    for srv, name, handler in (
            (ComputeFK, 'compute_fk', compute_fk), (ComputeIK, 'compute_ik', compute_ik),
            (InverseDynamics, 'inverse_dynamics', inverse_dynamics),
            (PlanMove, 'plan_move', plan_move), (MaxPayload, 'max_payload', max_payload),
            (FastestMove, 'fastest_move', fastest_move),
            (JointLoads, 'joint_loads', joint_loads), (SetPayload, 'set_payload', set_payload)):
        callbacks[name] = _answering(ctx, handler)
        node.create_service(srv, f'~/{name}', callbacks[name])
    return callbacks


def _answering(ctx, handler):
    """A service callback: refusals (InputError, ValueError) become success=false + reason."""
    def callback(request, response):
        try:
            handler(ctx, request, response)
        except (InputError, ValueError) as exc:  # ConfigError, PlanningError are ValueErrors
            response.success, response.message = False, str(exc)
        return response
    return callback


# ------------------------------------------------------------------------------ request checks
def joint_vector(ctx, names, values, what):
    """Values in node joint order from a (names, values) pair; empty names: node order."""
    values = np.asarray(values, dtype=float)
    if len(names) == 0:
        if values.shape != (4,):
            raise InputError('array_length', f'{what}: expected 4 values in the order '
                                             f'{ctx.names}, got {values.size}')
        out = values
    else:
        idx = joint_order(names, ctx.names)
        if values.shape != (len(names),):
            raise InputError('array_length', f'{what}: {values.size} values for '
                                             f'{len(names)} names')
        out = values[idx]
    if not np.all(np.isfinite(out)):
        raise InputError('not_finite', f'{what} has NaN or inf')
    return out


def request_state(ctx, state, acceleration):
    """``q, qd, qdd`` in node order from a request's JointState and accelerations.

    Empty velocity or acceleration arrays mean zero (a static request).
    """
    q = joint_vector(ctx, state.name, state.position, 'state.position')
    qd = (np.zeros(4) if len(state.velocity) == 0 else
          joint_vector(ctx, state.name, state.velocity, 'state.velocity'))
    qdd = (np.zeros(4) if len(acceleration) == 0 else
           joint_vector(ctx, state.name, acceleration, 'acceleration'))
    return q, qd, qdd


def payload_override(ctx, override, mass):
    """The request's payload mass (kg) if it overrides the node's, else None."""
    if not override:
        return None
    reason = parameters.check('payload_mass', float(mass), high=ctx.payload_max)
    if reason:
        raise InputError('payload', reason)
    return float(mass)


def branch_of(ctx, branch):
    branch = branch or ctx.branch()
    if branch not in pt.BRANCHES:
        raise InputError('branch', f'branch must be one of {pt.BRANCHES}, got {branch!r}')
    return branch


def line_request(ctx, request):
    """Start and goal poses, IK branch and payload of a PlanMove or FastestMove request."""
    s, g = request.start, request.goal
    return ([s.x, s.y, s.z, request.start_yaw], [g.x, g.y, g.z, request.goal_yaw],
            branch_of(ctx, request.branch),
            payload_override(ctx, request.override_payload, request.payload_mass))


def check_plan_size(ctx, duration, dt):
    """Refuse a plan of more than ``max_plan_samples`` before the core allocates it."""
    if math.isfinite(duration) and math.isfinite(dt) and duration > 0.0 and dt > 0.0:
        n = duration / dt + 1.0
        if n > ctx.max_plan_samples:
            raise InputError('too_many_points', f'duration {duration:g} s at sample_period '
                                                f'{dt:g} s gives ~{n:.3g} samples, more than '
                                                f'max_plan_samples {ctx.max_plan_samples}')


def checked_torques(robot, q, qd, qdd, payload_mass=None):
    """The core's inverse dynamics, refused (``not_finite``) unless every torque is finite.

    Finite but huge rates overflow the dynamics: the refusal says so, so numpy's overflow
    warnings are silenced here (``np.errstate`` is per thread) instead of reaching stderr.
    """
    with np.errstate(over='ignore', invalid='ignore'):
        effort = pt.inverse_dynamics(robot, q, qd, qdd, payload_mass=payload_mass)
    finite = np.isfinite(effort.total)
    if not finite.all():
        i = int(np.flatnonzero(~finite.reshape(-1, 4).all(axis=1))[0])
        raise InputError('not_finite', f'point {i}: the torque is not finite (velocities or '
                                       'accelerations too large)')
    return effort


def _limit_warning(robot, q):
    ok, why = pt.check_joint_limits(robot, q)
    return '' if ok else f'warning: {why}'


# ------------------------------------------------------------------------------ handlers
def compute_fk(ctx, request, response):
    robot = ctx.robot()
    q = joint_vector(ctx, request.name, request.position, 'position')
    pose = pt.forward_kinematics(robot, q)
    response.pose = convert.pose_msg(pose)
    response.yaw = float(pose[3])
    response.success, response.message = True, _limit_warning(robot, q)


def compute_ik(ctx, request, response):
    p = request.position
    ik = pt.inverse_kinematics(ctx.robot(), [p.x, p.y, p.z, request.yaw],
                               branch=branch_of(ctx, request.branch))
    response.name = list(ctx.names)
    response.success, response.message = bool(ik.success), str(ik.reason)
    if ik.success:
        response.position = convert.f64(ik.q)


def inverse_dynamics(ctx, request, response):
    robot = ctx.robot()
    q, qd, qdd = request_state(ctx, request.state, request.acceleration)
    mass = payload_override(ctx, request.override_payload, request.payload_mass)
    effort = checked_torques(robot, q, qd, qdd, payload_mass=mass)
    response.effort = convert.effort_components(request.state.header, ctx.names, effort)
    response.success, response.message = True, _limit_warning(robot, q)


def plan_move(ctx, request, response):
    start, goal, branch, mass = line_request(ctx, request)
    dt = request.sample_period or 0.001
    check_plan_size(ctx, request.duration, dt)
    move = analysis.plan_move(ctx.robot(), start, goal, request.duration, dt=dt,
                              payload_mass=mass, branch=branch)
    traj, summary = move.trajectory, move.summary
    header = Header(frame_id=ctx.frame_id(), stamp=ctx.stamp())
    response.trajectory = convert.joint_trajectory(
        header, ctx.names, traj.t, traj.q, traj.qd, traj.qdd, move.effort.total)
    response.peak_effort = convert.f64(summary.peak_torque)
    response.peak_effort_time = convert.f64(summary.peak_time)
    response.rms_effort = convert.f64(summary.rms_torque)
    response.peak_velocity = convert.f64(summary.peak_speed)
    response.peak_power = convert.f64(summary.peak_power)
    response.success, response.message = True, ''


def max_payload(ctx, request, response):
    q, qd, qdd = request_state(ctx, request.state, request.acceleration)
    res = engineering.max_payload(ctx.robot(), q, qd, qdd, drive=request.include_drive)
    response.binding_joint = ctx.names[res.joint]
    if not res.feasible:
        response.success = False
        response.message = f'{ctx.names[res.joint]} is over its torque limit without payload'
        return
    response.max_payload_mass = res.mass
    response.success = True


def fastest_move(ctx, request, response):
    start, goal, branch, mass = line_request(ctx, request)
    res = engineering.fastest_duration(ctx.robot(), start, goal, payload_mass=mass,
                                       drive=request.include_drive, branch=branch)
    response.duration = res.duration
    response.binding_joint = ctx.names[res.joint]
    response.binding_limit = res.limit
    response.success = True


def _vectors(rows, cls):
    return [cls(x=float(r[0]), y=float(r[1]), z=float(r[2])) for r in rows]


def joint_loads(ctx, request, response):
    robot = ctx.robot()
    q, qd, qdd = request_state(ctx, request.state, request.acceleration)
    mass = payload_override(ctx, request.override_payload, request.payload_mass)
    with np.errstate(over='ignore', invalid='ignore'):
        jl = pt.joint_loads(robot, q, qd, qdd, payload_mass=mass)
        wrench = pt.base_wrench(robot, q, qd, qdd, payload_mass=mass)
    if not (np.all(np.isfinite(jl.force)) and np.all(np.isfinite(jl.moment))):
        raise InputError('not_finite', 'the loads are not finite (velocities or accelerations '
                                       'too large)')
    bearing = pt.slewing_bearing_loads(wrench)
    response.hinge_names, response.hinge_kinds = list(jl.names), list(jl.kinds)
    response.hinge_point = _vectors(jl.point, Point)
    response.force, response.moment = _vectors(jl.force, Vector3), _vectors(jl.moment, Vector3)
    response.axial, response.radial = convert.f64(jl.axial), convert.f64(jl.radial)
    response.bending = convert.f64(jl.bending)
    response.rod_names = list(jl.rod_names)
    response.rod_axial_tree_end = convert.f64(jl.rod_axial[..., 0])
    response.rod_axial_pin_end = convert.f64(jl.rod_axial[..., 1])
    response.loop_names = list(jl.loop_names)
    response.transmission_angle = convert.f64(jl.transmission_angle)
    response.foundation.force = _vectors([wrench.force], Vector3)[0]
    response.foundation.torque = _vectors([wrench.moment], Vector3)[0]
    response.bearing_axial, response.bearing_radial = float(bearing.axial), \
        float(bearing.radial)
    response.bearing_tilting, response.bearing_yaw = float(bearing.tilting), float(bearing.yaw)
    response.success, response.message = True, _limit_warning(robot, q)


def set_payload(ctx, request, response):
    p = request.payload
    reason = parameters.check('payload_mass', float(p.m), high=ctx.payload_max)
    if reason:
        raise InputError('payload', reason)
    payload = model.payload_from_moments(p.m, [p.com.x, p.com.y, p.com.z], p.ixx, p.ixy,
                                         p.ixz, p.iyy, p.iyz, p.izz)
    ctx.apply_payload(payload)
    response.success, response.message = True, ''
