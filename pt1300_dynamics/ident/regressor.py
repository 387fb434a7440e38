"""The torque regressor of the closed chain: ``tau = Y(q, qd, qdd) pi``, linear in the parameters.

Every body contributes its 10 *standard parameters* about its own frame origin, in its own axes
(Pinocchio's order, ``Inertia.toDynamicParameters``)::

    [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz],   I = I_com + m (|c|^2 1 - c c^T)

and the drive train three per joint: viscous ``F_v`` (N*m*s/rad), Coulomb ``F_c`` (N*m, with the
YAML's smooth sign ``tanh(qd / friction_band)``) and the motor-side rotor inertia ``J_m``
(kg*m^2, reflected as ``N^2 J_m qdd``). The payload is the last body (``robot.all_bodies()``).

Why it is exact and cheap. The core's lumped sums (:mod:`pt1300_dynamics.core.dynamics`) are linear
in the per-body constants: the mass, the products of mass with the COM coefficients, and the
body-frame inertia per orientation group. Written about the body origin they are linear in the
standard parameters (the ``m c c^T`` translational terms of a COM offset are the parallel-axis part
of ``I``). So each standard parameter has its own polynomial in the kinematic monomials, found once
by the same polarization as the compiled inverse dynamics: the closed chain's ``G^T`` projection is
built in (no cut joints, as for the Kane torques). ``Y`` is evaluated as the monomials that any
parameter uses, a few small matmuls to its distinct entries (the coefficients fall apart into
independent blocks) and one gather that writes every entry of ``Y`` once; most of the time goes to
writing ``Y`` itself, 4 x p doubles per point (488 for the packaged robot; docs/IDENTIFICATION.md,
section 6).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..core import compiled as _cmp
from ..core.kinematics import broadcast_joint_arrays
from ..core.model import Robot

__all__ = [
    'BODY_PARAMETERS',
    'DRIVE_PARAMETERS',
    'CompiledRegressor',
    'compile_regressor',
    'regressor',
    'torque',
    'parameter_names',
    'standard_parameters',
    'body_parameters',
    'body_from_parameters',
]

BODY_PARAMETERS = ('m', 'mx', 'my', 'mz', 'Ixx', 'Ixy', 'Iyy', 'Ixz', 'Iyz', 'Izz')
DRIVE_PARAMETERS = ('viscous', 'coulomb', 'rotor_inertia')
N_BODY = len(BODY_PARAMETERS)
# (row, column) of the symmetric inertia entries in the order of BODY_PARAMETERS[4:]
INERTIA_ENTRIES = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
# Points per block of monomial products and matmuls: their temporaries (~140 rows x 512) stay in
# L2, and every matmul stays below OpenBLAS's threading threshold (m n k <= 262 144), whose thread
# hand-off costs more than the product on a loaded 2-core machine. A chunk's values (~100 per
# point, 6 MB) stay in L3 until one gather per chunk spreads them into Y (bench/
# identification_speed.py; the block's matmuls merged by _blocks up to _MERGED entries).
_BLOCK = 512
_CHUNK = 16 * _BLOCK
_MERGED = 450


class CompiledRegressor(NamedTuple):
    """The regressor's constants for one body set and payload shape (:func:`compile_regressor`).

    ``terms`` gives the monomials of the rigid-body columns. Of the coefficient matrix from
    monomials to the 4 x n_rigid entries of ``Y`` (joint-major) about 1 % is nonzero and most
    nonzero rows repeat (bodies of one group share their inertia columns), so only its
    ``n_distinct`` distinct entries are computed. Their matrix (monomials x distinct entries, 3 %
    nonzero) falls apart into independent blocks: ``terms`` lists the monomials block by block,
    the entries are numbered block by block too, and ``blocks`` holds each block as
    ``(first monomial, end, first entry, end, coefficients (monomials x entries))``, one small
    dense matmul. ``columns`` (4, n_rigid + 12) says where each entry of ``Y[..., :, :]`` comes
    from in a point's row of values: a distinct entry (< n_distinct), the zero at
    ``n_distinct``, then the 12 drive values ``qd``, ``tanh(qd / friction_band)``, ``N^2 qdd``.
    ``gear_ratio`` and ``friction_band`` are ``None`` without a drive train.
    """

    names: tuple
    n_rigid: int
    n_distinct: int
    terms: object
    blocks: tuple
    columns: np.ndarray
    gear_ratio: np.ndarray
    friction_band: float


def body_parameters(mass: float, com: npt.ArrayLike, inertia: npt.ArrayLike) -> np.ndarray:
    """Standard parameters (10,) of a body, in :data:`BODY_PARAMETERS` order.

    From its mass (kg), COM (3,) in m and inertia about the COM (3, 3) in kg*m^2, all in the
    body frame.
    """
    c = np.asarray(com, dtype=float).reshape(3)
    inertia = np.asarray(inertia, dtype=float).reshape(3, 3)
    origin = inertia + mass * (c @ c * np.eye(3) - np.outer(c, c))
    return np.concatenate([[mass], mass * c, [origin[i, j] for i, j in INERTIA_ENTRIES]])


def body_from_parameters(pi: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mass, com, inertia about the COM)`` from standard parameters (..., 10).

    The inverse of :func:`body_parameters` where the mass is > 0.
    """
    pi = np.asarray(pi, dtype=float)
    m = pi[..., 0]
    com = pi[..., 1:4] / m[..., None]
    origin = np.empty(pi.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(INERTIA_ENTRIES):
        origin[..., i, j] = origin[..., j, i] = pi[..., 4 + k]
    cc = np.einsum('...i,...i->...', com, com)[..., None, None] * np.eye(3)
    return m, com, origin - m[..., None, None] * (cc - np.einsum('...i,...j->...ij', com, com))


def parameter_names(robot: Robot, drive: bool = True) -> tuple[str, ...]:
    """Names of the columns of :func:`regressor`.

    ``<body>.<parameter>`` (payload last), then ``drive.<parameter>.<joint>`` (viscous, Coulomb,
    rotor inertia, each for every joint).
    """
    names = tuple(f'{b.name}.{p}' for b in robot.all_bodies() for p in BODY_PARAMETERS)
    if drive:
        names += tuple(f'drive.{p}.{j}' for p in DRIVE_PARAMETERS for j in robot.joint_names)
    return names


def standard_parameters(
    robot: Robot, payload_mass: float | None = None, drive: bool = True
) -> np.ndarray:
    """The robot's own parameter vector ``pi`` (p,), in :func:`parameter_names` order.

    ``regressor(robot, q, qd, qdd) @ pi`` is the joint torque of
    :func:`pt1300_dynamics.core.drive.drive_torques` (``drive=True``) or
    :func:`pt1300_dynamics.inverse_dynamics` (``drive=False``). ``payload_mass`` overrides the
    payload mass as there (its inertia about its COM stays).
    """
    pi = [body_parameters(b.mass, b.com, b.inertia) for b in robot.all_bodies(payload_mass)]
    if drive:
        d = _require_drive(robot)
        pi += [d.viscous, d.coulomb, d.rotor_inertia]
    return np.concatenate(pi)


def _require_drive(robot):
    if robot.drive is None:
        raise ValueError(
            f'{robot.source}: no `drive:` section, so no friction or rotor inertia '
            'columns; use drive=False'
        )
    return robot.drive


def _unit_lumps(body, gravity):
    """The 10 lumps (compiled.Lump) of one body, one per standard parameter at value 1."""
    group = np.array([_cmp.GROUP[body.orientation]])
    zero_i = np.zeros((1, 3, 3))

    def lump(C, mass=1.0, inertia=zero_i):
        return _cmp.make_lump(np.array([mass]), C[None], group, inertia, gravity)

    def coefficients(com):
        return type(body)(
            body.name,
            1.0,
            body.orientation,
            body.point,
            body.main_arm,
            body.forearm,
            np.asarray(com, dtype=float),
            zero_i[0],
        ).com_coefficients()

    C_o = coefficients(np.zeros(3))
    out = [lump(C_o)]
    base = lump(C_o)
    for i in range(3):
        E = coefficients(np.eye(3)[i]) - C_o
        both, alone = lump(C_o + E), lump(E)
        # the cross terms m c_i (L_o^T L_E + L_E^T L_o); m c_i c_j L_E^T L_E is the parallel
        # axis part of the origin inertia. Gravity is linear in C: its c_i part is lump(E).bg.
        out.append(
            _cmp.Lump(
                both.A - base.A - alone.A, both.B - base.B - alone.B, alone.bg, np.zeros((4, 3, 3))
            )
        )
    for i, j in INERTIA_ENTRIES:
        unit = np.zeros((1, 3, 3))
        unit[0, i, j] = unit[0, j, i] = 1.0
        out.append(lump(C_o, mass=0.0, inertia=unit))
    return out


def compile_regressor(robot: Robot) -> CompiledRegressor:
    """Build the regressor constants of ``robot`` (~0.1-0.3 s); see :class:`CompiledRegressor`.

    Depends on the body set's geometry and the payload's COM, not on any mass or inertia: one
    compilation serves every parameter vector, the identified ones included.
    """
    bodies = robot.all_bodies()
    cache = {}  # the inertia columns depend on the group only, the others on the origin too

    def polys(key, lumps):
        if key not in cache:
            cache[key] = np.stack([_total(_cmp.stacked_poly(_cmp.polarize(x))) for x in lumps], -1)
        return cache[key]

    parts = []
    for body in bodies:
        lumps = _unit_lumps(body, robot.gravity)
        origin = (body.orientation, body.point.tobytes(), body.main_arm, body.forearm)
        parts += [polys(origin, lumps[:4]), polys(body.orientation, lumps[4:])]
    K = np.concatenate(parts, -1)  # (420 rows, 4 joints, n_rigid)
    scale = np.max(np.abs(K), axis=(0, 1), keepdims=True)
    K = np.where(np.abs(K) > 1e-12 * np.maximum(scale, 1e-300), K, 0.0)  # polarization round-off
    used = np.flatnonzero(np.any(K != 0.0, axis=(1, 2)))
    fpairs, ta = np.unique(_cmp.TERM_F[used], axis=0, return_inverse=True)
    wpairs, tb = np.unique(_cmp.TERM_W[used], axis=0, return_inverse=True)
    n_rigid, p = K.shape[-1], K.shape[-1] + 12
    KT = K[used].reshape(len(used), 4 * n_rigid).T
    target = np.flatnonzero(np.any(KT != 0.0, axis=1))
    distinct, source = np.unique(KT[target], axis=0, return_inverse=True)
    rows, cols, blocks = _blocks(distinct.T != 0.0)
    n_distinct = len(cols)
    position = np.empty(n_distinct, dtype=int)
    position[cols] = np.arange(n_distinct)
    columns = np.full(4 * p, n_distinct)  # the zero, unless set below
    columns[(target // n_rigid) * p + target % n_rigid] = position[source.ravel()]
    columns = columns.reshape(4, p)
    joint = np.arange(4)
    for k in range(3):  # qd, tanh(qd / band), N^2 qdd
        columns[joint, n_rigid + 4 * k + joint] = n_distinct + 1 + 4 * k + joint
    terms = _cmp.Terms(
        tuple(fpairs.T), tuple(wpairs.T), (ta.ravel()[rows], tb.ravel()[rows]), None, None, None
    )
    coefficients = distinct.T[rows][:, cols]
    drive = robot.drive
    return CompiledRegressor(
        parameter_names(robot, drive is not None),
        n_rigid,
        n_distinct,
        terms,
        tuple(
            (r0, r1, c0, c1, np.ascontiguousarray(coefficients[r0:r1, c0:c1]))
            for r0, r1, c0, c1 in blocks
        ),
        columns,
        None if drive is None else drive.gear_ratio.copy(),
        None if drive is None else drive.friction_band,
    )


def _blocks(nonzero):
    """Split a sparsity pattern (rows, columns) into independent dense blocks for matmuls.

    Rows are linked when they share a column; the connected sets are blocks, taken largest
    first, and consecutive ones are merged while the merged dense block has at most
    :data:`_MERGED` entries (a matmul call costs as much as a few hundred more multiply-adds
    per point). Returns the row order, the column order and the ``(r0, r1, c0, c1)`` of every
    block in them.
    """
    link = nonzero.astype(float) @ nonzero.T.astype(float) > 0.0
    while True:  # transitive closure
        closed = link.astype(float) @ link.astype(float) > 0.0
        if np.array_equal(closed, link):
            break
        link = closed
    parts = [
        (np.flatnonzero(r), np.flatnonzero(np.any(nonzero[r], axis=0)))
        for r in np.unique(link, axis=0)
    ]
    parts.sort(key=lambda part: -len(part[0]) * len(part[1]))
    rows, cols, blocks = [], [], []
    for r, c in parts:
        if (
            blocks
            and (len(rows) + len(r) - blocks[-1][0]) * (len(cols) + len(c) - blocks[-1][2])
            <= _MERGED
        ):
            blocks[-1] = (blocks[-1][0], len(rows) + len(r), blocks[-1][2], len(cols) + len(c))
        else:
            blocks.append((len(rows), len(rows) + len(r), len(cols), len(cols) + len(c)))
        rows += list(r)
        cols += list(c)
    return np.array(rows, dtype=int), np.array(cols, dtype=int), blocks


def _total(K):
    """Per-joint totals of a ``_stacked`` coefficient table: inertial + velocity + gravity."""
    return K[:, _cmp.INERTIAL] + K[:, _cmp.VELOCITY] + K[:, _cmp.GRAVITY]


def _compiled(robot):
    d = robot.drive
    drive = None if d is None else (d.gear_ratio.tobytes(), d.friction_band)
    return _cmp.cached(robot, ('regressor', robot.joint_names, drive), compile_regressor)


def regressor(
    robot: Robot,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    drive: bool = True,
    compiled: CompiledRegressor | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Joint torque regressor ``Y`` with ``tau = Y @ pi`` (N*m per parameter unit).

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (..., 4)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
    drive : bool
        Append the 12 drive-train columns (viscous, Coulomb, rotor inertia per joint); needs the
        YAML's ``drive:`` section (gear ratios and friction band).
    compiled : CompiledRegressor, optional
        From :func:`compile_regressor`; by default built on first use
        (:func:`pt1300_dynamics.core.compiled.cached`).
    out : ndarray, optional
        A writeable C-contiguous float64 array of the result's shape, written fully and
        returned. Reusing one spares the kernel zeroing fresh pages for every call (a quarter
        to a third of the time for large batches; docs/IDENTIFICATION.md, section 6).

    Returns
    -------
    ndarray, shape (..., 4, p)
        Columns in :func:`parameter_names` order: 10 per body (payload last), then the drive's.
        ``Y @ standard_parameters(robot)`` equals ``drive_torques(...).total`` (or
        ``inverse_dynamics(...).total`` with ``drive=False``). ``out`` if given.
    """
    q, qd, qdd = broadcast_joint_arrays(q, qd, qdd)
    comp = _compiled(robot) if compiled is None else compiled
    if drive and comp.gear_ratio is None:
        _require_drive(robot)
    shape = q.shape[:-1]
    n = q.size // 4
    nr, nd = comp.n_rigid, comp.n_distinct
    index = (comp.columns if drive else comp.columns[:, :nr]).reshape(-1)
    q2, qd2, qdd2 = q.reshape(n, 4), qd.reshape(n, 4), qdd.reshape(n, 4)
    if out is None:
        out = np.empty(shape + (4, len(index) // 4))
    else:
        _check_out(out, shape + (4, len(index) // 4))
    Y = out.reshape(n, len(index))  # a view: out is C-contiguous
    values = np.empty((min(n, _CHUNK), nd + 13))  # per point: distinct entries, 0, drive values
    values[:, nd] = 0.0
    work = _workspace(comp.terms, min(n, _BLOCK))
    for s in range(0, n, _CHUNK):
        e = min(s + _CHUNK, n)
        for i in range(s, e, _BLOCK):
            j = min(i + _BLOCK, e)
            v = values[i - s : j - s]
            prod = _products(comp.terms, q2[i:j], qd2[i:j], qdd2[i:j], work)
            for r0, r1, c0, c1, coefficients in comp.blocks:
                np.matmul(prod[r0:r1].T, coefficients, out=v[:, c0:c1])
            if drive:
                v[:, nd + 1 : nd + 5] = qd2[i:j]
                np.tanh(qd2[i:j] / comp.friction_band, out=v[:, nd + 5 : nd + 9])
                np.multiply(comp.gear_ratio**2, qdd2[i:j], out=v[:, nd + 9 :])
        np.take(values[: e - s], index, axis=1, out=Y[s:e], mode='clip')  # Y written once
    return out


def _check_out(out, shape):
    """Refuse an ``out`` that :func:`regressor` cannot write as one row per point."""
    if not isinstance(out, np.ndarray):
        got = type(out).__name__
    elif (
        out.shape == shape
        and out.dtype == np.float64
        and out.flags.c_contiguous
        and out.flags.writeable
    ):
        return
    else:
        got = (
            f'{out.dtype} array of shape {out.shape}, C-contiguous {out.flags.c_contiguous}, '
            f'writeable {out.flags.writeable}'
        )
    raise ValueError(
        f'Expected `out` to be a writeable C-contiguous float64 array of shape {shape}, got {got}'
    )


def _workspace(terms, n):
    """Rows for :func:`_products` of up to ``n`` points: f (7), w (9), two of n_terms."""
    f, w = np.empty((7, n)), np.empty((9, n))
    f[0] = w[0] = 1.0
    return f, w, np.empty((len(terms.term[0]), n)), np.empty((len(terms.term[0]), n))


def _products(terms, q, qd, qdd, work):
    """:func:`pt1300_dynamics.core.compiled.term_products` into the rows of :func:`_workspace`.

    The same numbers; reusing the rows block after block spares allocating and faulting in
    ~1 MB of temporaries per block, and ``np.take`` copies whole rows faster than indexing.
    """
    m = len(q)
    f, w, prod, other = (a[:, :m] for a in work)
    x = np.ascontiguousarray(q[:, 1:].T)
    np.cos(x, out=f[1::2])
    np.sin(x, out=f[2::2])
    w[1:5] = qd.T
    w[5:] = qdd.T
    (fi, fj), (wk, wl), (ta, tb) = terms.fpair, terms.wpair, terms.term
    ff, ww = np.take(f, fi, axis=0, mode='clip'), np.take(w, wk, axis=0, mode='clip')
    ff *= np.take(f, fj, axis=0, mode='clip')
    ww *= np.take(w, wl, axis=0, mode='clip')
    np.take(ff, ta, axis=0, out=prod, mode='clip')
    np.take(ww, tb, axis=0, out=other, mode='clip')
    return np.multiply(prod, other, out=prod)


def _check_parameters(pi, p):
    pi = np.asarray(pi, dtype=float)
    if pi.shape != (p,):
        raise ValueError(f'Expected `pi` to have shape ({p},), got {pi.shape}')
    return pi


def torque(
    robot: Robot,
    pi: npt.ArrayLike,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    drive: bool = True,
) -> np.ndarray:
    """``Y(q, qd, qdd) @ pi`` (N*m), shape (..., 4): the torques of any parameter vector."""
    Y = regressor(robot, q, qd, qdd, drive=drive)
    return Y @ _check_parameters(pi, Y.shape[-1])
