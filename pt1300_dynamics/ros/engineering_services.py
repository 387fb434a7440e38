"""The engineering answers of :mod:`pt1300_dynamics.engineering` as services of the node.

``~/max_payload`` and ``~/fastest_move``: a cell controller asks them at run time (can this grasp
be carried from here? how fast may this transfer go?). Thin handlers: request -> the same library
functions as ``pt1300 max-payload`` / ``pt1300 fastest`` -> response; bad requests answer
``success=false`` with the reason.
"""
from __future__ import annotations

from pt1300_dynamics import engineering
from pt1300_dynamics.ros.trajectory import InputError
from pt1300_dynamics.srv import FastestMove, MaxPayload

__all__ = ['register']


def register(node):
    """Create the services on ``node`` (a :class:`pt1300_dynamics.node.DynamicsNode`)."""
    node.create_service(MaxPayload, '~/max_payload', lambda req, res: _max_payload(node, req, res))
    node.create_service(FastestMove, '~/fastest_move',
                        lambda req, res: _fastest_move(node, req, res))


def _max_payload(node, request, response):
    try:
        q, qd, qdd = node._request_state(request.state, request.acceleration)
        res = engineering.max_payload(node._robot, q, qd, qdd, drive=request.include_drive)
    except (InputError, ValueError) as exc:
        response.success, response.message = False, str(exc)
        return response
    response.binding_joint = node._names[res.joint]
    if not res.feasible:
        response.success = False
        response.message = f'{node._names[res.joint]} is over its torque limit without payload'
        return response
    response.max_payload_mass = res.mass
    response.success = True
    return response


def _fastest_move(node, request, response):
    try:
        start, goal, branch, mass = node._line_request(request)
        res = engineering.fastest_duration(node._robot, start, goal, payload_mass=mass,
                                           drive=request.include_drive, branch=branch)
    except (InputError, ValueError) as exc:  # PlanningError is a ValueError
        response.success, response.message = False, str(exc)
        return response
    response.duration = res.duration
    response.binding_joint = node._names[res.joint]
    response.binding_limit = res.limit
    response.success = True
    return response
