"""Load spectra along a move and the payload load diagram, for the mechanical designer.

* :func:`load_channels` - every pin, hinge, rod and foundation load of a sampled trajectory as
  named scalar channels (one column each, SI units).
* :func:`load_spectrum` / :func:`cycle_load_spectrum` - peak, RMS, minimum and maximum of every
  channel along a trajectory or along the standard palletizing cycle.
* :func:`load_diagram` - the largest payload mass against COM offset (along and across the tool
  axis) and against payload inertia within the torque limits along the standard cycle, as
  palletizer datasheets show it.
"""

from __future__ import annotations

import csv
from os import PathLike
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core.dynamics import inverse_dynamics
from ..core.loads import base_wrench, joint_loads, slewing_bearing_loads
from ..core.model import Payload, Robot, make_payload
from ..core.motion import Trajectory, linear_move_at
from ..io.plots import pyplot, save_figure
from .engineering import STANDARD_CYCLE, fastest_duration

__all__ = [
    'LoadSpectrum',
    'load_channels',
    'load_spectrum',
    'cycle_legs',
    'cycle_load_spectrum',
    'write_spectrum_csv',
    'plot_spectrum',
    'LoadDiagram',
    'load_diagram',
    'write_load_diagram_csv',
    'plot_load_diagram',
]


class LoadSpectrum(NamedTuple):
    """Named load channels sampled along a trajectory and their statistics.

    ``channels`` and ``units`` name the ``c`` columns of ``values`` (n, c) at times ``t`` (n,);
    ``peak`` is max ``|x|`` (at ``peak_time``), ``rms`` the time RMS (trapezoidal), ``minimum``
    and ``maximum`` the signed extremes (a rod's largest compression and tension), each (c,).
    """

    channels: tuple
    units: tuple
    t: np.ndarray
    values: np.ndarray
    peak: np.ndarray
    peak_time: np.ndarray
    rms: np.ndarray
    minimum: np.ndarray
    maximum: np.ndarray


def load_channels(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """Every load of the chain at rows of states (n, 4) as named channels.

    Channels: per hinge its radial (in-plane) force; per tree hinge its axial force and bending
    moment (a loop pin carries neither, see :mod:`pt1300_dynamics.core.loads`); per rod the axial
    force at both ends (tension > 0); per loop the transmission angle; the foundation's axial
    force, radial force, tilting moment and yaw torque.

    Returns
    -------
    names : tuple of str
    units : tuple of str
    values : ndarray, shape (n, c)
    """
    jl = joint_loads(robot, q, qd, qdd, payload_mass)
    bearing = slewing_bearing_loads(base_wrench(robot, q, qd, qdd, payload_mass))
    names, units, cols = [], [], []

    def add(name, unit, x):
        names.append(name)
        units.append(unit)
        cols.append(np.asarray(x))

    for i, (name, kind) in enumerate(zip(jl.names, jl.kinds)):
        add(f'{name} radial force', 'N', jl.radial[..., i])
        if kind != 'pin':
            add(f'{name} axial force', 'N', jl.axial[..., i])
            add(f'{name} bending moment', 'N m', jl.bending[..., i])
    for r, rod in enumerate(jl.rod_names):
        add(f'{rod} axial force, tree end', 'N', jl.rod_axial[..., r, 0])
        add(f'{rod} axial force, pin end', 'N', jl.rod_axial[..., r, 1])
    for k, loop in enumerate(jl.loop_names):
        add(f'{loop} transmission angle', 'rad', jl.transmission_angle[..., k])
    add('foundation axial force', 'N', bearing.axial)
    add('foundation radial force', 'N', bearing.radial)
    add('foundation tilting moment', 'N m', bearing.tilting)
    add('foundation yaw torque', 'N m', bearing.yaw)
    return tuple(names), tuple(units), np.stack(cols, -1)


def _statistics(t, names, units, values):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or values.shape[0] != t.size or not t[-1] > t[0]:
        raise ValueError(
            f'Expected `t` (n,) increasing with n >= 2 matching {values.shape[0]} '
            f'samples, got {t.shape}'
        )
    span = t[-1] - t[0]
    sq = values**2
    rms = np.sqrt(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)[:, None], axis=0) / span)
    i = np.argmax(np.abs(values), axis=0)
    cols = np.arange(values.shape[1])
    return LoadSpectrum(
        names,
        units,
        t,
        values,
        np.abs(values[i, cols]),
        t[i],
        rms,
        values.min(axis=0),
        values.max(axis=0),
    )


def load_spectrum(
    robot: Robot,
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    payload_mass: float | None = None,
) -> LoadSpectrum:
    """Peak, RMS and extremes of every load channel along a sampled trajectory.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, non-decreasing (a repeated time joins two segments).
    q, qd, qdd : array_like, shape (n, 4)
        Joint positions, velocities, accelerations (rad, rad/s, rad/s^2).

    Returns
    -------
    LoadSpectrum
    """
    names, units, values = load_channels(robot, q, qd, qdd, payload_mass)
    return _statistics(t, names, units, values)


def cycle_legs(
    robot: Robot,
    payload: Payload | None = None,
    pick: npt.ArrayLike = STANDARD_CYCLE['pick'],
    lift: float = STANDARD_CYCLE['lift'],
    across: npt.ArrayLike = STANDARD_CYCLE['across'],
    swing_yaw: float = 0.0,
    samples: int = 2000,
) -> list[tuple[Trajectory, Robot]]:
    """The six legs of the standard cycle as ``(trajectory, robot)`` pairs, fastest feasible.

    The legs of :func:`~pt1300_dynamics.design.engineering.cycle_time` (lift, swing, lower loaded;
    the same back unloaded), each a modified-trapezoid line at its
    :func:`~pt1300_dynamics.design.engineering.fastest_duration` on ``samples + 1`` points, with the
    robot carrying ``payload`` (default the configured one) on the loaded legs and nothing on the
    unloaded ones. ``swing_yaw`` (rad) turns the tool during the swing (a layer turned for the
    pallet pattern), and back on the return; 0 (the standard cycle) keeps it fixed.
    """
    loaded = robot if payload is None else robot.with_payload(*payload)
    empty = robot.with_payload(0.0, np.zeros(3), np.zeros(3))
    p0 = np.append(np.asarray(pick, dtype=float), 0.0)
    up = p0 + [0.0, 0.0, lift, 0.0]
    over = up + np.append(np.asarray(across, dtype=float), float(swing_yaw))
    place = over - [0.0, 0.0, lift, 0.0]
    legs = []
    for a, b, leg_robot in (
        (p0, up, loaded),
        (up, over, loaded),
        (over, place, loaded),
        (place, over, empty),
        (over, up, empty),
        (up, p0, empty),
    ):
        T = fastest_duration(leg_robot, a, b).duration
        traj = linear_move_at(robot, a, b, T, np.linspace(0.0, T, samples + 1), check_limits=False)
        legs.append((traj, leg_robot))
    return legs


def cycle_load_spectrum(
    robot: Robot, payload: Payload | None = None, samples: int = 400
) -> LoadSpectrum:
    """:func:`load_spectrum` along the standard cycle (legs joined end to end in time)."""
    ts, blocks, names, units = [], [], None, None
    t0 = 0.0
    for traj, leg_robot in cycle_legs(robot, payload, samples=samples):
        names, units, values = load_channels(leg_robot, traj.q, traj.qd, traj.qdd)
        ts.append(t0 + traj.t)
        blocks.append(values)
        t0 += traj.t[-1]
    return _statistics(np.concatenate(ts), names, units, np.concatenate(blocks))


def write_spectrum_csv(path: str | PathLike, spectrum: LoadSpectrum) -> None:
    """One row per channel: name, unit, peak, time of peak, RMS, minimum, maximum (SI units)."""
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['channel', 'unit', 'peak', 'peak_time', 'rms', 'minimum', 'maximum'])
        for k, name in enumerate(spectrum.channels):
            w.writerow(
                [
                    name,
                    spectrum.units[k],
                    float(spectrum.peak[k]),
                    float(spectrum.peak_time[k]),
                    float(spectrum.rms[k]),
                    float(spectrum.minimum[k]),
                    float(spectrum.maximum[k]),
                ]
            )


def plot_spectrum(path: str | PathLike, spectrum: LoadSpectrum, title: str | None = None) -> None:
    """Pin radial forces, rod axial forces and foundation loads against time (PNG)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 10), sharex=True)
    groups = (
        ('radial force', 'pin / hinge radial force [kN]', 1e-3),
        ('axial force, ', 'rod axial force (tension > 0) [kN]', 1e-3),
        ('foundation', 'foundation loads [kN, kN m]', 1e-3),
    )
    for ax, (key, label, scale) in zip(axes, groups):
        for k, name in enumerate(spectrum.channels):
            if key in name:
                ax.plot(spectrum.t, spectrum.values[:, k] * scale, lw=1, label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc='upper right', ncol=2)
    axes[-1].set_xlabel('t [s]')
    save_figure(fig, path, title, dpi=110)


# --------------------------------------------------------------------------------------------
class LoadDiagram(NamedTuple):
    """Largest payload mass (kg) within the torque limits along the standard cycle.

    ``offset`` (m): COM distance from the TCP; ``along`` the mass with the COM that far down the
    tool axis, ``across`` with it that far off the axis in the horizontal plane (the worst of
    ``directions`` bearings). ``inertia`` (kg*m^2): the payload's yaw inertia ``Izz`` (a flat
    layer: ``Ixx = Iyy = Izz / 2``), COM at the TCP; ``by_inertia`` the mass. ``binding_*`` give
    the binding joint's index; ``swing_yaw`` (rad) the tool's turn on the swing. The cycle is
    timed for ``reference`` (the rated payload), as a datasheet's rated cycle is. A mass of 0
    marks an offset or inertia that exceeds a limit even without mass (its inertia alone).
    """

    offset: np.ndarray
    along: np.ndarray
    across: np.ndarray
    inertia: np.ndarray
    by_inertia: np.ndarray
    binding_along: np.ndarray
    binding_across: np.ndarray
    binding_inertia: np.ndarray
    reference: Payload
    durations: tuple
    swing_yaw: float = 0.0


def _per_kg(robot, legs, com, inertia=(0.0, 0.0, 0.0)):
    """Torques on the loaded legs (n, 4) without payload mass and per kg, COM and inertia held."""
    shaped = robot.with_payload(com=com, inertia=make_payload(0.0, com, inertia).inertia)
    q, qd, qdd = (
        np.concatenate([getattr(traj, k) for traj, _ in legs[:3]]) for k in ('q', 'qd', 'qdd')
    )
    t0 = inverse_dynamics(shaped, q, qd, qdd, payload_mass=0.0).total
    return t0, inverse_dynamics(shaped, q, qd, qdd, payload_mass=1.0).total - t0


def _largest_mass(robot, t0, t1):
    """Largest m >= 0 with ``|t0 + m t1| <= limit`` everywhere, and the binding joint.

    ``(0, joint)`` when ``t0`` alone exceeds a limit.
    """
    lim = robot.limits.effort
    if np.any(np.abs(t0) > lim):
        return 0.0, int(np.argwhere(np.abs(t0) > lim)[0][1])
    with np.errstate(divide='ignore', invalid='ignore'):
        bound = np.where(np.abs(t1) > 0.0, (lim - np.sign(t1) * t0) / np.abs(t1), np.inf)
    i, j = np.unravel_index(np.argmin(bound), bound.shape)
    return float(bound[i, j]), int(j)


def load_diagram(
    robot: Robot,
    offsets: npt.ArrayLike | None = None,
    inertias: npt.ArrayLike | None = None,
    directions: int = 8,
    reference: Payload | None = None,
    swing_yaw: float = 0.0,
    samples: int = 2000,
) -> LoadDiagram:
    """Allowed payload mass against COM offset and against payload inertia (see LoadDiagram).

    ``offsets`` (m, default 0 to 0.8 in 17 steps), ``inertias`` (Izz, kg*m^2, default 0 to 400).

    The standard cycle's legs (:func:`cycle_legs`, ``swing_yaw`` included) are timed once for
    ``reference`` (default the configured payload), then kept; for every COM offset or inertia the
    largest mass keeping every joint torque within its limit on the loaded legs is exact. With COM
    and inertia held the torques are affine in the mass (as in
    :func:`~pt1300_dynamics.design.engineering.max_payload_along`); the per-kg torque is quadratic
    in the COM offset along a fixed direction and the massless part affine in the inertia, so three
    offsets per direction and two inertias give every point of the diagram exactly.
    """
    offsets = np.linspace(0.0, 0.8, 17) if offsets is None else offsets
    inertias = np.linspace(0.0, 400.0, 17) if inertias is None else inertias
    ref = robot.payload_spec if reference is None else reference
    legs = cycle_legs(robot, ref, swing_yaw=swing_yaw, samples=samples)
    durations = tuple(float(traj.t[-1]) for traj, _ in legs)
    offsets = np.asarray(offsets, dtype=float)
    inertias = np.asarray(inertias, dtype=float)

    def along_direction(u):
        t0, a = _per_kg(robot, legs, np.zeros(3))
        b = _per_kg(robot, legs, u)[1]
        c = _per_kg(robot, legs, -u)[1]
        lin, quad = 0.5 * (b - c), 0.5 * (b + c) - a  # per-kg torque: a + d lin + d^2 quad
        return [_largest_mass(robot, t0, a + d * lin + d * d * quad) for d in offsets]

    along = along_direction(np.array([0.0, 0.0, -1.0]))
    bearings = 2.0 * np.pi * np.arange(directions) / directions
    sweeps = [along_direction(np.array([np.cos(b), np.sin(b), 0.0])) for b in bearings]
    across = [min(col, key=lambda r: r[0]) for col in zip(*sweeps)]
    t0, a = _per_kg(robot, legs, np.zeros(3))
    t0_J = _per_kg(robot, legs, np.zeros(3), [0.5, 0.5, 1.0])[0] - t0
    by_inertia = [_largest_mass(robot, t0 + J * t0_J, a) for J in inertias]
    return LoadDiagram(
        offsets,
        np.array([r[0] for r in along]),
        np.array([r[0] for r in across]),
        inertias,
        np.array([r[0] for r in by_inertia]),
        np.array([r[1] for r in along]),
        np.array([r[1] for r in across]),
        np.array([r[1] for r in by_inertia]),
        ref,
        durations,
        float(swing_yaw),
    )


def write_load_diagram_csv(path: str | PathLike, robot: Robot, diagram: LoadDiagram) -> None:
    """The diagram as two tables in one CSV: by COM offset, then by inertia (SI units)."""
    names = robot.joint_names
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                'com_offset_m',
                'mass_along_tool_axis_kg',
                'binding_along',
                'mass_across_tool_axis_kg',
                'binding_across',
            ]
        )
        for k, d in enumerate(diagram.offset):
            w.writerow(
                [
                    float(d),
                    float(diagram.along[k]),
                    names[diagram.binding_along[k]],
                    float(diagram.across[k]),
                    names[diagram.binding_across[k]],
                ]
            )
        w.writerow([])
        w.writerow(['inertia_izz_kgm2', 'mass_kg', 'binding'])
        for k, J in enumerate(diagram.inertia):
            w.writerow([float(J), float(diagram.by_inertia[k]), names[diagram.binding_inertia[k]]])


def plot_load_diagram(
    path: str | PathLike, robot: Robot, diagram: LoadDiagram, title: str | None = None
) -> None:
    """Datasheet-style load diagram: allowed mass against COM offset and against inertia (PNG)."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(diagram.offset * 1000.0, diagram.along, 'o-', label='COM down the tool axis')
    ax1.plot(
        diagram.offset * 1000.0,
        diagram.across,
        's-',
        label='COM across the tool axis (worst bearing)',
    )
    ax1.set_xlabel('COM offset from the TCP [mm]')
    ax1.set_ylabel('allowed payload [kg]')
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.plot(diagram.inertia, diagram.by_inertia, 'o-')
    ax2.set_xlabel('payload yaw inertia Izz [kg m$^2$] (flat layer, Ixx = Iyy = Izz/2)')
    ax2.set_ylabel('allowed payload [kg]')
    ax2.grid(True, alpha=0.3)
    cyc = sum(diagram.durations)
    yaw = (
        f', tool turned {np.degrees(diagram.swing_yaw):g} deg on the swing'
        if diagram.swing_yaw
        else ''
    )
    save_figure(
        fig,
        path,
        title
        or f'{robot.name} load diagram: torque limits along the '
        f'standard cycle ({cyc:.2f} s, timed for {diagram.reference.mass:g} kg{yaw})',
        dpi=110,
    )
