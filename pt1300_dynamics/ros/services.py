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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import Header

import pt1300_dynamics as pt
from pt1300_dynamics.control import rules
from pt1300_dynamics.control.rules import InputError
from pt1300_dynamics.core.drive import joint_torques
from pt1300_dynamics.design import analysis, engineering
from pt1300_dynamics.ros import convert

__all__ = ['ServiceContext', 'register']


@dataclass
class ServiceContext:
    """What the services need from the node.

    ``settings()`` are the server's settings in force (the robot with its payload, the IK
    branch, whether torques include the drive train); ``frame_id()`` the pose frame;
    ``stamp()`` the node clock's now as a message; ``apply_payload(p)`` makes a
    :class:`~pt1300_dynamics.core.model.Payload` the node's payload from the next message on.
    """

    names: list
    payload_max: float
    max_plan_samples: int
    settings: Callable
    frame_id: Callable
    stamp: Callable
    apply_payload: Callable

    def robot(self):
        return self.settings().robot

    def branch(self):
        return self.settings().branch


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
        (ComputeFK, 'compute_fk', compute_fk),
        (ComputeIK, 'compute_ik', compute_ik),
        (InverseDynamics, 'inverse_dynamics', inverse_dynamics),
        (PlanMove, 'plan_move', plan_move),
        (MaxPayload, 'max_payload', max_payload),
        (FastestMove, 'fastest_move', fastest_move),
        (JointLoads, 'joint_loads', joint_loads),
        (SetPayload, 'set_payload', set_payload),
    ):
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
def _state(ctx, request):
    return rules.request_state(request.state, request.acceleration, ctx.names)


def _payload(ctx, request):
    return rules.payload_override(request.override_payload, request.payload_mass, ctx.payload_max)


def _line(ctx, request):
    return rules.line_request(request, ctx.branch(), ctx.payload_max)


def _limit_warning(robot, q):
    ok, why = pt.check_joint_limits(robot, q)
    return '' if ok else f'warning: {why}'


# ------------------------------------------------------------------------------ handlers
def compute_fk(ctx, request, response):
    robot = ctx.robot()
    q = rules.joint_vector(request.name, request.position, ctx.names, 'position')
    with np.errstate(over='ignore', invalid='ignore'):
        pose = pt.forward_kinematics(robot, q)
    if not np.all(np.isfinite(pose)):
        raise InputError('not_finite', 'the pose is not finite (angles too large)')
    response.pose = convert.pose_msg(pose)
    response.yaw = float(pose[3])
    response.success, response.message = True, _limit_warning(robot, q)


def compute_ik(ctx, request, response):
    p, o = request.position, request.orientation
    yaw = request.yaw
    # the message's default (0, 0, 0, 1) is no tool0 orientation (z up): it means "use yaw"
    if (o.x, o.y, o.z) != (0.0, 0.0, 0.0) or o.w not in (0.0, 1.0):
        yaw = rules.tool0_yaw_of(o.x, o.y, o.z, o.w)  # tool0's orientation as TF has it
    ik = pt.inverse_kinematics(
        ctx.robot(),
        [p.x, p.y, p.z, yaw],
        branch=rules.branch_of(request.branch, ctx.branch()),
    )
    response.name = list(ctx.names)
    response.success, response.message = bool(ik.success), str(ik.reason)
    if ik.success:
        response.position = convert.f64(ik.q)


def inverse_dynamics(ctx, request, response):
    """The torque each joint must deliver at a state (the drive train with include_drive)."""
    settings = ctx.settings()
    robot = settings.robot
    q, qd, qdd = _state(ctx, request)
    mass = _payload(ctx, request)
    with np.errstate(over='ignore', invalid='ignore'):
        torques = joint_torques(robot, q, qd, qdd, payload_mass=mass, drive=settings.drive)
    rules.checked_torque_rows([torques.total])
    response.effort = convert.effort_components(request.state.header, ctx.names, torques)
    response.success, response.message = True, _limit_warning(robot, q)


def plan_move(ctx, request, response):
    start, goal, branch, mass = _line(ctx, request)
    dt = request.sample_period or 0.001
    rules.check_plan_size(request.duration, dt, ctx.max_plan_samples)
    move = analysis.plan_move(
        ctx.robot(), start, goal, request.duration, dt=dt, payload_mass=mass, branch=branch
    )
    traj, summary = move.trajectory, move.summary
    header = Header(frame_id=ctx.frame_id(), stamp=ctx.stamp())
    response.trajectory = convert.joint_trajectory(
        header, ctx.names, traj.t, traj.q, traj.qd, traj.qdd, move.effort.total
    )
    response.peak_effort = convert.f64(summary.peak_torque)
    response.peak_effort_time = convert.f64(summary.peak_time)
    response.rms_effort = convert.f64(summary.rms_torque)
    response.peak_velocity = convert.f64(summary.peak_speed)
    response.peak_power = convert.f64(summary.peak_power)
    response.success, response.message = True, ''


def max_payload(ctx, request, response):
    q, qd, qdd = _state(ctx, request)
    res = engineering.max_payload(ctx.robot(), q, qd, qdd, drive=request.include_drive)
    response.binding_joint = ctx.names[res.joint]
    if not res.feasible:
        response.success = False
        response.message = f'{ctx.names[res.joint]} is over its torque limit without payload'
        return
    response.max_payload_mass = res.mass
    response.success = True


def fastest_move(ctx, request, response):
    start, goal, branch, mass = _line(ctx, request)
    res = engineering.fastest_duration(
        ctx.robot(), start, goal, payload_mass=mass, drive=request.include_drive, branch=branch
    )
    response.duration = res.duration
    response.binding_joint = ctx.names[res.joint]
    response.binding_limit = res.limit
    response.success = True


def _vectors(rows, cls):
    return [cls(x=float(r[0]), y=float(r[1]), z=float(r[2])) for r in rows]


def joint_loads(ctx, request, response):
    robot = ctx.robot()
    q, qd, qdd = _state(ctx, request)
    mass = _payload(ctx, request)
    with np.errstate(over='ignore', invalid='ignore'):
        jl = pt.joint_loads(robot, q, qd, qdd, payload_mass=mass)
        wrench = pt.base_wrench(robot, q, qd, qdd, payload_mass=mass)
    if not (np.all(np.isfinite(jl.force)) and np.all(np.isfinite(jl.moment))):
        raise InputError(
            'not_finite', 'the loads are not finite (velocities or accelerations too large)'
        )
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
    response.bearing_axial, response.bearing_radial = float(bearing.axial), float(bearing.radial)
    response.bearing_tilting, response.bearing_yaw = float(bearing.tilting), float(bearing.yaw)
    response.success, response.message = True, _limit_warning(robot, q)


def set_payload(ctx, request, response):
    ctx.apply_payload(rules.payload_request(request.payload, ctx.payload_max))
    response.success, response.message = True, ''
