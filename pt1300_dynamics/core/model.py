"""The robot description: geometry, joints, bodies and payload, loaded once from YAML and frozen.

A body's centre of mass is linear in the kinematic features ``f(q) = [1, cos q2, sin q2, cos q3,
sin q3, cos q4, sin q4]``, in turret-frame components ``(e_r, e_t, e_z)``::

    p_k(q) = C_k @ f(q)

because every body frame origin is ``point + a u(q2) + b u(q3)`` and every body frame is turned by
q2, q3 or q4 only (see docs/MODEL.md). ``C_k`` (3 x 7) is computed here, once, from the YAML data;
the algorithms in :mod:`pt1300_dynamics.core.dynamics` never look at body names again.
"""

from __future__ import annotations

import ast
import copy
import math
import operator
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import yaml

__all__ = [
    'Body',
    'Drive',
    'Geometry',
    'JointLimits',
    'Robot',
    'ConfigError',
    'load_robot',
    'default_config_path',
    'ORIENTATIONS',
    'N_FEATURES',
    'Payload',
    'make_payload',
    'payload_from_moments',
]

ORIENTATIONS = ('main_arm', 'forearm', 'level', 'tool')
N_FEATURES = 7  # [1, c2, s2, c3, s3, c4, s4]
_GEOMETRY_KEYS = ('l0', 'l1', 'l2', 'l3', 'd0', 'd3', 'd4', 'r_c')


class ConfigError(ValueError):
    """A robot YAML file that cannot describe a physical robot; the message names the field."""


# --------------------------------------------------------------------------------------------
# Restricted arithmetic for YAML numbers such as "0.45*l1" or "-90*deg".
_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNOPS = {ast.UAdd: operator.pos, ast.USub: operator.neg}


def _evaluate(value, symbols, where):
    """Return ``value`` as a float; strings are parsed as arithmetic over ``symbols``."""
    if isinstance(value, bool):
        raise ConfigError(f'{where}: expected a number, got {value!r}')
    if isinstance(value, (int, float)):
        out = float(value)
    elif isinstance(value, str):
        try:
            tree = ast.parse(value, mode='eval')
        except SyntaxError as exc:
            raise ConfigError(f'{where}: cannot parse {value!r} as arithmetic') from exc

        def walk(node):
            if isinstance(node, ast.Expression):
                return walk(node.body)
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, (int, float))
                and not isinstance(node.value, bool)
            ):
                return float(node.value)
            if isinstance(node, ast.Name):
                if node.id not in symbols:
                    raise ConfigError(
                        f'{where}: unknown name {node.id!r} in {value!r} '
                        f'(known: {", ".join(sorted(symbols))})'
                    )
                return symbols[node.id]
            if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
                return _BINOPS[type(node.op)](walk(node.left), walk(node.right))
            if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
                return _UNOPS[type(node.op)](walk(node.operand))
            raise ConfigError(
                f'{where}: only numbers, names and + - * / ** are allowed, got {value!r}'
            )

        try:
            out = walk(tree)
        except ZeroDivisionError as exc:
            raise ConfigError(f'{where}: division by zero in {value!r}') from exc
    else:
        raise ConfigError(f'{where}: expected a number, got {type(value).__name__} {value!r}')
    if not math.isfinite(out):
        raise ConfigError(f'{where}: value is not finite ({value!r})')
    return out


def _vector(value, n, symbols, where):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f'{where}: expected a list of {n} numbers, got {value!r}')
    return np.array([_evaluate(v, symbols, f'{where}[{i}]') for i, v in enumerate(value)])


def _inertia(value, symbols, where):
    """Diagonal [Ixx, Iyy, Izz] or a symmetric 3x3 matrix; checked physically valid."""
    if (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(isinstance(row, (list, tuple)) for row in value)
    ):
        inertia = np.array(
            [_vector(row, 3, symbols, f'{where}[{i}]') for i, row in enumerate(value)]
        )
    else:
        inertia = np.diag(_vector(value, 3, symbols, where))
    if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12):
        raise ConfigError(f'{where}: inertia matrix is not symmetric')
    eig = np.linalg.eigvalsh(inertia)
    scale = max(1.0, float(np.max(np.abs(eig))))
    if eig[0] < -1e-12 * scale:
        raise ConfigError(
            f'{where}: inertia is not positive semi-definite '
            f'(principal moments {np.round(eig, 6).tolist()})'
        )
    a, b, c = np.sort(eig)
    if a + b < c - 1e-9 * scale:
        raise ConfigError(
            f'{where}: principal moments {np.round(eig, 6).tolist()} violate the '
            'triangle inequality (no rigid body has them)'
        )
    return inertia


def _mapping(data, where):
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping, got {type(data).__name__}')
    return data


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    """The paper's D-H symbols (metres), eq (2)-(4), plus the drive crank length ``r_c``."""

    l0: float
    l1: float
    l2: float
    l3: float
    d0: float
    d3: float
    d4: float
    r_c: float


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Joint-side limits. Positions in rad, velocities in rad/s, efforts in N*m."""

    position_lower: np.ndarray
    position_upper: np.ndarray
    elbow_lower: float  # on q3 - q2
    elbow_upper: float
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True, eq=False)
class Drive:
    """Per-joint drive train, each field an array of 4 (one per joint).

    Gear ratio N (joint angle = motor angle / N), rotor inertia (motor side, kg*m^2), viscous
    (N*m*s/rad) and Coulomb (N*m) friction on the joint side with a smooth sign
    ``tanh(qd / friction_band)``, and the motor limits (motor side: peak and rated torque in N*m,
    maximum speed in rad/s).
    """

    gear_ratio: np.ndarray
    rotor_inertia: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    friction_band: float
    motor_peak_torque: np.ndarray
    motor_rated_torque: np.ndarray
    motor_max_speed: np.ndarray


@dataclass(frozen=True, eq=False)
class Body:
    """One rigid body. ``com`` and ``inertia`` are in the body frame (see the YAML header)."""

    name: str
    mass: float
    orientation: str
    point: np.ndarray  # (2,) [r, z] in the turret frame
    main_arm: float  # origin coefficient of u(q2), m
    forearm: float  # origin coefficient of u(q3), m
    com: np.ndarray  # (3,)
    inertia: np.ndarray  # (3, 3) about the COM

    def com_coefficients(self) -> np.ndarray:
        """Return ``C`` (3 x 7) with ``p_com = C @ f(q)`` in turret components (e_r, e_t, e_z)."""
        cx, cy, cz = self.com
        a, b = self.main_arm, self.forearm
        C = np.zeros((3, N_FEATURES))
        C[0, 0], C[2, 0] = self.point
        # origin: a u(q2) + b u(q3); u(q) = (cos q, 0, sin q)
        C[0, 1] += a
        C[2, 2] += a
        C[0, 3] += b
        C[2, 4] += b
        if self.orientation in ('main_arm', 'forearm'):
            # R(q) c = cx u(q) + cy e_t + cz w(q), w(q) = (-sin q, 0, cos q)
            ic, is_ = (1, 2) if self.orientation == 'main_arm' else (3, 4)
            C[0, ic] += cx
            C[0, is_] -= cz
            C[2, ic] += cz
            C[2, is_] += cx
            C[1, 0] += cy
        elif self.orientation == 'level':
            C[:, 0] += self.com
        else:  # tool: Rz(q4) c
            C[0, 5] += cx
            C[0, 6] -= cy
            C[1, 5] += cy
            C[1, 6] += cx
            C[2, 0] += cz
        return C


@dataclass(frozen=True, eq=False)
class Robot:
    """A frozen robot description; algorithms are functions ``algorithm(robot, q, ...)``.

    Attributes
    ----------
    bodies : tuple of Body
        The active body set (``model``), without the payload.
    payload : Body
        The payload, a ``tool`` body at the TCP; its mass is the default ``payload_mass``.
    """

    name: str
    gravity: float
    geometry: Geometry
    joint_names: tuple[str, ...]
    limits: JointLimits
    model: str
    bodies: tuple[Body, ...]
    payload: Body
    source: str
    available_models: tuple[str, ...] = field(default=())
    _raw: dict | None = field(default=None, repr=False)
    drive: Drive | None = None  # None when the YAML has no `drive:` section

    @property
    def payload_mass(self) -> float:
        return self.payload.mass

    def raw_config(self) -> dict:
        """A deep copy of the parsed YAML mapping the robot was built from.

        As read: expressions unevaluated, every body set, the payload as loaded (not a later
        :meth:`with_payload`).
        """
        return copy.deepcopy(self._raw)

    @property
    def identified(self) -> dict | None:
        """The ``identified:`` entry of an identified YAML (``pt1300 identify``), else None."""
        entry = (self._raw or {}).get('identified')
        return dict(entry) if isinstance(entry, dict) else None

    @property
    def payload_spec(self) -> Payload:
        """The configured payload as a :class:`Payload` (mass, COM in the tool frame, inertia)."""
        pay = self.payload
        return Payload(pay.mass, pay.com.copy(), pay.inertia.copy())

    def with_model(self, model: str) -> Robot:
        """Return the same robot, payload included, with another body set (paper or full)."""
        pay = self.payload
        return build_robot(self._raw, model=model, source=self.source).with_payload(
            mass=pay.mass, com=pay.com, inertia=pay.inertia
        )

    def with_payload(
        self,
        mass: float | None = None,
        com: npt.ArrayLike | None = None,
        inertia: npt.ArrayLike | None = None,
    ) -> Robot:
        """Return the same robot with another payload (SI units, tool frame at the TCP)."""
        pay = self.payload
        mass = pay.mass if mass is None else _payload_mass(mass)
        com = pay.com if com is None else _payload_com(com)
        inertia = (
            pay.inertia
            if inertia is None
            else _inertia(np.asarray(inertia, dtype=float).tolist(), {}, 'payload.inertia')
        )
        new = Body(
            pay.name,
            mass,
            pay.orientation,
            pay.point,
            pay.main_arm,
            pay.forearm,
            com.copy(),
            inertia.copy(),
        )
        return Robot(
            self.name,
            self.gravity,
            self.geometry,
            self.joint_names,
            self.limits,
            self.model,
            self.bodies,
            new,
            self.source,
            self.available_models,
            self._raw,
            self.drive,
        )

    def all_bodies(self, payload_mass: float | None = None) -> tuple[Body, ...]:
        """The body set plus the payload (with ``payload_mass`` if given), as a tuple."""
        pay = self.payload
        if payload_mass is not None:
            pay = Body(
                pay.name,
                _payload_mass(payload_mass),
                pay.orientation,
                pay.point,
                pay.main_arm,
                pay.forearm,
                pay.com,
                pay.inertia,
            )
        return self.bodies + (pay,)


class Payload(NamedTuple):
    """A payload: mass, COM offset and inertia, as the gripper holds it.

    ``mass`` (kg), ``com`` (3,) in the tool frame at the TCP (m), ``inertia`` (3, 3) about the
    COM in tool axes (kg*m^2).

    Build it with :func:`make_payload` (validated); apply it with ``robot.with_payload(*p)``.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def make_payload(
    mass: float, com: npt.ArrayLike = (0.0, 0.0, 0.0), inertia: npt.ArrayLike = (0.0, 0.0, 0.0)
) -> Payload:
    """A validated :class:`Payload`.

    Parameters
    ----------
    mass : float
        kg, finite and >= 0.
    com : array_like, shape (3,)
        COM offset in the tool frame (z up, at the TCP), m.
    inertia : array_like, shape (3,) or (3, 3)
        About the COM in tool axes, kg*m^2: principal ``[Ixx, Iyy, Izz]`` or a symmetric matrix,
        positive semi-definite and within the triangle inequality (a rigid body's).

    Raises
    ------
    ValueError
        The message names the field and what was expected.
    """
    inertia = np.asarray(inertia, dtype=float)
    if inertia.shape not in ((3,), (3, 3)):
        raise ValueError(f'Expected payload inertia of shape (3,) or (3, 3), got {inertia.shape}')
    if not np.all(np.isfinite(inertia)):
        raise ValueError(f'payload inertia must be finite, got {inertia.tolist()}')
    return Payload(
        _payload_mass(mass), _payload_com(com), _inertia(inertia.tolist(), {}, 'payload.inertia')
    )


def payload_from_moments(
    mass: float,
    com: npt.ArrayLike,
    ixx: float,
    ixy: float,
    ixz: float,
    iyy: float,
    iyz: float,
    izz: float,
) -> Payload:
    """A validated :class:`Payload` from the six inertia moments (as ``geometry_msgs/Inertia``)."""
    inertia = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
    return make_payload(mass, com, inertia)


def _payload_com(com):
    c = np.asarray(com, dtype=float)
    if c.shape != (3,):
        raise ValueError(f'Expected payload com of shape (3,), got {c.shape}')
    if not np.all(np.isfinite(c)):
        raise ValueError(f'payload com must be finite, got {c.tolist()}')
    return c.copy()


def _payload_mass(mass):
    try:
        m = float(mass)
    except (TypeError, ValueError):
        raise ValueError(f'payload mass must be a number in kg, got {mass!r}') from None
    if not math.isfinite(m) or m < 0.0:
        raise ValueError(f'payload mass must be finite and >= 0 kg, got {mass!r}')
    return m


# --------------------------------------------------------------------------------------------
def default_config_path() -> Path:
    """Locate the packaged ``config/pt1300.yaml`` (source tree, pip/colcon install or ament)."""
    return packaged_config('pt1300.yaml')


def packaged_file(relative: str) -> Path:
    """Locate a file the package installs under ``share/pt1300_dynamics`` (or the checkout's).

    ``relative`` is its path there, e.g. ``config/pt1300.yaml`` or ``package.xml``: looked up in
    the source tree, then ``<prefix>/share/pt1300_dynamics`` of a colcon or pip install.
    """
    here = Path(__file__).resolve().parents[1]  # the pt1300_dynamics package directory
    candidates = [here.parent / relative]
    # <prefix>/lib/pythonX.Y/site-packages/pt1300_dynamics -> <prefix>/share/pt1300_dynamics
    for prefix in (here.parents[3] if len(here.parents) > 3 else None, Path(sys.prefix)):
        if prefix is not None:
            candidates.append(prefix / 'share' / 'pt1300_dynamics' / relative)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f'packaged {relative} not found; looked in ' + ', '.join(str(p) for p in candidates)
    )


def packaged_config(name: str) -> Path:
    """Locate the packaged ``config/<name>`` (source tree, pip/colcon install or ament)."""
    return packaged_file(f'config/{name}')


def package_version() -> str:
    """The package's version: ``<version>`` of its ``package.xml``, the one source of it."""
    import xml.etree.ElementTree as ET

    try:
        return ET.parse(packaged_file('package.xml')).getroot().findtext('version', '').strip()
    except (FileNotFoundError, ET.ParseError):
        return '0+unknown'


def load_robot(path: str | PathLike | None = None, model: str | None = None) -> Robot:
    """Load a robot description from YAML.

    Parameters
    ----------
    path : str or Path, optional
        The robot YAML; ``None`` loads the packaged ``config/pt1300.yaml``.
    model : {'full', 'paper'}, optional
        Body set; default the file's ``model`` entry.

    Returns
    -------
    Robot

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ConfigError
        The file is malformed or physically invalid; the message names the field.
    """
    path = default_config_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        raise FileNotFoundError(f'robot config not found: {path}') from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from None
    return build_robot(raw, model=model, source=str(path))


def build_robot(raw: Mapping, model: str | None, source: str) -> Robot:
    """A :class:`Robot` from a parsed robot YAML (a mapping), as :func:`load_robot` reads it.

    ``model`` picks the body set (None: the mapping's own); ``source`` names where the
    mapping came from in error messages. Raises :class:`ConfigError` naming the field.
    """
    raw = _mapping(raw, source)
    for key in ('geometry', 'joints', 'bodies', 'body_sets', 'payload'):
        if key not in raw:
            raise ConfigError(f'{source}: missing section {key!r}')
    const = {'pi': math.pi, 'deg': math.pi / 180.0, 'rpm': math.pi / 30.0}
    geo_raw = _mapping(raw['geometry'], 'geometry')
    missing = [k for k in _GEOMETRY_KEYS if k not in geo_raw]
    if missing:
        raise ConfigError(f'geometry: missing {", ".join(missing)}')
    geo = {k: _evaluate(geo_raw[k], const, f'geometry.{k}') for k in _GEOMETRY_KEYS}
    for k in ('l1', 'l2', 'r_c'):
        if geo[k] <= 0.0:
            raise ConfigError(f'geometry.{k}: must be > 0 m, got {geo[k]}')
    for k in ('l0', 'l3', 'd0', 'd3', 'd4'):
        if abs(geo[k]) > 100.0:
            raise ConfigError(f'geometry.{k}: {geo[k]} m is not a robot dimension')
    geometry = Geometry(**geo)
    symbols = dict(const, **geo)

    gravity = _evaluate(raw.get('gravity', 9.80665), symbols, 'gravity')
    if gravity < 0.0:
        raise ConfigError(f'gravity: must be >= 0 m/s^2, got {gravity}')

    joints = _mapping(raw['joints'], 'joints')
    names = joints.get('names', ['joint_1', 'joint_2', 'joint_3', 'joint_4'])
    if (
        not isinstance(names, list)
        or len(names) != 4
        or len(set(names)) != 4
        or not all(isinstance(n, str) and n for n in names)
    ):
        raise ConfigError(f'joints.names: expected 4 distinct names, got {names!r}')
    try:
        lower = _vector(joints['position_lower'], 4, symbols, 'joints.position_lower')
        upper = _vector(joints['position_upper'], 4, symbols, 'joints.position_upper')
        elbow = (
            _evaluate(joints['elbow_lower'], symbols, 'joints.elbow_lower'),
            _evaluate(joints['elbow_upper'], symbols, 'joints.elbow_upper'),
        )
        vel = _vector(joints['velocity'], 4, symbols, 'joints.velocity')
        eff = _vector(joints['effort'], 4, symbols, 'joints.effort')
    except KeyError as exc:
        raise ConfigError(f'joints: missing {exc.args[0]!r}') from None
    if np.any(lower >= upper):
        raise ConfigError('joints.position_lower: must be below position_upper for every joint')
    if elbow[0] >= elbow[1]:
        raise ConfigError('joints.elbow_lower: must be below elbow_upper')
    if np.any(vel <= 0.0) or np.any(eff <= 0.0):
        raise ConfigError('joints.velocity / joints.effort: limits must be > 0')
    limits = JointLimits(lower, upper, elbow[0], elbow[1], vel, eff)

    sets = _mapping(raw['body_sets'], 'body_sets')
    model = raw.get('model', 'full') if model is None else model
    if model not in sets:
        raise ConfigError(f'model: unknown body set {model!r} (have: {", ".join(sets)})')
    bodies_raw = _mapping(raw['bodies'], 'bodies')
    names_in_set = sets[model]
    if not isinstance(names_in_set, list) or not names_in_set:
        raise ConfigError(f'body_sets.{model}: expected a non-empty list of body names')
    bodies = []
    for bname in names_in_set:
        if bname not in bodies_raw:
            raise ConfigError(f'body_sets.{model}: no body named {bname!r} under bodies')
        bodies.append(_body(bname, bodies_raw[bname], symbols, f'bodies.{bname}'))

    pay_raw = _mapping(raw['payload'], 'payload')
    try:
        pay_mass = _payload_mass(_evaluate(pay_raw.get('mass', 0.0), symbols, 'payload.mass'))
    except ValueError as exc:
        raise ConfigError(f'payload.mass: {exc}') from None
    payload = Body(
        'payload',
        pay_mass,
        'tool',
        np.array([geometry.l0 + geometry.l3, geometry.d0 - geometry.d3 - geometry.d4]),
        geometry.l1,
        geometry.l2,
        _vector(pay_raw.get('com', [0, 0, 0]), 3, symbols, 'payload.com'),
        _inertia(pay_raw.get('inertia', [0, 0, 0]), symbols, 'payload.inertia'),
    )
    drive = _drive(raw['drive'], symbols) if raw.get('drive') is not None else None
    robot = Robot(
        str(raw.get('name', 'robot')),
        gravity,
        geometry,
        tuple(names),
        limits,
        model,
        tuple(bodies),
        payload,
        source,
        tuple(sets),
        raw,
        drive,
    )
    if 'home_pose' in joints:
        from .kinematics import inverse_kinematics  # kinematics needs a Robot: import late

        home = _vector(joints['home_pose'], 4, symbols, 'joints.home_pose')
        ik = inverse_kinematics(robot, home)
        if not ik.success:
            raise ConfigError(
                f'joints.home_pose {home.tolist()}: the geometry and limits cannot '
                f'reach it ({ik.reason})'
            )
    return robot


def _drive(data, symbols):
    data = _mapping(data, 'drive')
    vectors = {}
    for key in (
        'gear_ratio',
        'rotor_inertia',
        'viscous',
        'coulomb',
        'motor_peak_torque',
        'motor_rated_torque',
        'motor_max_speed',
    ):
        if key not in data:
            raise ConfigError(f'drive: missing {key!r}')
        vectors[key] = _vector(data[key], 4, symbols, f'drive.{key}')
    for key in ('gear_ratio', 'motor_peak_torque', 'motor_rated_torque', 'motor_max_speed'):
        if np.any(vectors[key] <= 0.0):
            raise ConfigError(f'drive.{key}: must be > 0 for every joint')
    for key in ('rotor_inertia', 'viscous', 'coulomb'):
        if np.any(vectors[key] < 0.0):
            raise ConfigError(f'drive.{key}: must be >= 0 for every joint')
    band = _evaluate(data.get('friction_band', 0.01), symbols, 'drive.friction_band')
    if band <= 0.0:
        raise ConfigError(f'drive.friction_band: must be > 0 rad/s, got {band}')
    return Drive(friction_band=band, **vectors)


def _body(name, data, symbols, where):
    data = _mapping(data, where)
    for key in ('mass', 'orientation', 'origin', 'com', 'inertia'):
        if key not in data:
            raise ConfigError(f'{where}: missing {key!r}')
    mass = _evaluate(data['mass'], symbols, f'{where}.mass')
    if mass < 0.0:
        raise ConfigError(f'{where}.mass: must be >= 0 kg, got {mass}')
    orientation = data['orientation']
    if orientation not in ORIENTATIONS:
        raise ConfigError(
            f'{where}.orientation: expected one of {", ".join(ORIENTATIONS)}, got {orientation!r}'
        )
    origin = _mapping(data['origin'], f'{where}.origin')
    unknown = set(origin) - {'point', 'main_arm', 'forearm'}
    if unknown:
        raise ConfigError(f'{where}.origin: unknown key(s) {", ".join(sorted(unknown))}')
    point = _vector(origin.get('point', [0, 0]), 2, symbols, f'{where}.origin.point')
    a = _evaluate(origin.get('main_arm', 0.0), symbols, f'{where}.origin.main_arm')
    b = _evaluate(origin.get('forearm', 0.0), symbols, f'{where}.origin.forearm')
    com = _vector(data['com'], 3, symbols, f'{where}.com')
    inertia = _inertia(data['inertia'], symbols, f'{where}.inertia')
    return Body(name, mass, orientation, point, a, b, com, inertia)
