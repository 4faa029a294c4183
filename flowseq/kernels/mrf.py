"""Rotating (MRF) regions inside kernels: the packed row of one region, and its helpers.

MRF regions reach the kernels as the rows of a float64 ``(M, MRF_ROW)`` array,
each built by :func:`mrf_row` at the call's time; without an MRF region the
kernels get None, a type of its own (numba then compiles none of the MRF code).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from ._jit import JIT, SCALAR
from .regions import inside

if TYPE_CHECKING:
    from ..regions import Cone, Cylinder

__all__ = [
    "MRF_ROW",
    "IDENTITY_FRAME",
    "mrf_row",
    "mrf_params",
    "mrf_frame",
    "rotate",
    "region_of",
    "frozen_position",
    "lab_velocity",
    "lab_kinematics",
]


# MRF row layout: one rotating region per row
_M_CODE = 0  # region code (CYLINDER or CONE)
_M_REGION = 1  # 8 region parameters: 1..8
_M_ORIGIN = 9  # a point on the axis: 9..11
_M_RPOS = 12  # R(-w t), row-major 3x3: maps a position into the frozen field: 12..20
_M_RVEL = 21  # R(+w t), row-major 3x3: rotates the sampled velocity back: 21..29
_M_OMEGA = 30  # angular velocity vector w * axis: 30..32
_M_RELATIVE = 33  # 1.0: the field is relative to the rotating frame, add Omega x (x - o)
#: length of an MRF row
MRF_ROW = 34
#: the frame (:func:`mrf_frame`) of a point in no MRF region: origin, R(-w t), R(w t), Omega, relative
IDENTITY_FRAME = (
    (0.0, 0.0, 0.0),
    (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    (0.0, 0.0, 0.0),
    0.0,
)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` [rad] about the unit vector ``axis`` (right-hand rule)."""
    d = np.asarray(axis, dtype=np.float64)
    c, s = math.cos(angle), math.sin(angle)
    cross = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    return c * np.eye(3) + s * cross + (1.0 - c) * np.outer(d, d)


def mrf_row(region: Cylinder | Cone, angular_velocity: float, relative: bool, time: float) -> np.ndarray:
    """The kernel row of one rotating region at ``time``.

    Parameters
    ----------
    region : Cylinder or Cone
        Its axis line is the rotation axis (``origin``, ``direction``).
    angular_velocity : float
        [rad/time], positive about +axis by the right-hand rule.
    relative : bool
        The field holds velocity relative to the rotating frame; the kernel
        then adds ``Omega x (x - o)``.
    time : float
        [time]; the field is the frozen-rotor snapshot at angle 0.

    Notes
    -----
    For a particle at ``x`` inside the region, with ``o`` on the axis:
    ``x' = R(-w t)(x - o) + o`` is where the field is sampled and
    ``u = R(w t) u_field(x')`` (+ ``Omega x (x - o)`` when relative).
    """
    row = np.zeros(MRF_ROW)
    row[_M_CODE] = region.kernel_code
    row[_M_REGION : _M_REGION + 8] = region.kernel_params
    row[_M_ORIGIN : _M_ORIGIN + 3] = region.origin
    angle = float(angular_velocity) * float(time)
    row[_M_RPOS : _M_RPOS + 9] = _rotation(region.direction, -angle).ravel()
    row[_M_RVEL : _M_RVEL + 9] = _rotation(region.direction, angle).ravel()
    row[_M_OMEGA : _M_OMEGA + 3] = float(angular_velocity) * region.direction
    row[_M_RELATIVE] = 1.0 if relative else 0.0
    return row


@njit(**SCALAR)
def rotate(m, x, y, z):
    """``m @ (x, y, z)`` for a row-major 9-tuple ``m``."""
    return (
        m[0] * x + m[1] * y + m[2] * z,
        m[3] * x + m[4] * y + m[5] * z,
        m[6] * x + m[7] * y + m[8] * z,
    )


@njit(**JIT)
def mrf_params(mrf, j):
    """Region code and 8-tuple of MRF row ``j``."""
    o = _M_REGION
    return int(mrf[j, _M_CODE]), (
        mrf[j, o],
        mrf[j, o + 1],
        mrf[j, o + 2],
        mrf[j, o + 3],
        mrf[j, o + 4],
        mrf[j, o + 5],
        mrf[j, o + 6],
        mrf[j, o + 7],
    )


@njit(**SCALAR)
def _matrix(mrf, j, o):
    """The row-major 3x3 matrix stored from column ``o`` of MRF row ``j``, as a 9-tuple."""
    r = mrf[j]
    return (r[o], r[o + 1], r[o + 2], r[o + 3], r[o + 4], r[o + 5], r[o + 6], r[o + 7], r[o + 8])


@njit(**JIT)
def mrf_frame(mrf, j):
    """Origin, R(-wt), R(+wt), Omega and the relative flag of MRF row ``j`` as tuples."""
    o, w = _M_ORIGIN, _M_OMEGA
    return (
        (mrf[j, o], mrf[j, o + 1], mrf[j, o + 2]),
        _matrix(mrf, j, _M_RPOS),
        _matrix(mrf, j, _M_RVEL),
        (mrf[j, w], mrf[j, w + 1], mrf[j, w + 2]),
        mrf[j, _M_RELATIVE],
    )


@njit(**SCALAR)
def region_of(mrf, x, y, z):
    """The row of the first MRF region of ``mrf`` that holds ``(x, y, z)``; -1 if none does."""
    for j in range(mrf.shape[0]):
        code, rp = mrf_params(mrf, j)
        if inside(code, rp, x, y, z):
            return j
    return -1


@njit(**SCALAR)
def frozen_position(frame, x, y, z):
    """Where the frozen-rotor field is sampled for the point ``(x, y, z)``: ``x' = R(-w t)(x - o) + o``."""
    org, rpos = frame[0], frame[1]
    qx, qy, qz = rotate(rpos, x - org[0], y - org[1], z - org[2])
    return qx + org[0], qy + org[1], qz + org[2]


@njit(**SCALAR)
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@njit(**SCALAR)
def lab_velocity(frame, x, y, z, ux, uy, uz):
    """The velocity at ``(x, y, z)`` from the frozen field's ``u`` at ``x'``: ``R(w t) u`` (+ ``Omega x (x - o)``, relative)."""
    org, _, rvel, omega, relative = frame
    ux, uy, uz = rotate(rvel, ux, uy, uz)
    rx, ry, rz = x - org[0], y - org[1], z - org[2]
    ux += relative * (omega[1] * rz - omega[2] * ry)
    uy += relative * (omega[2] * rx - omega[0] * rz)
    uz += relative * (omega[0] * ry - omega[1] * rx)
    return ux, uy, uz


@njit(**SCALAR)
def lab_kinematics(frame, x, y, z, u, g, dt):
    """Velocity, gradient (row-major 9-tuple, ``g[3 i + j] = du_i/dx_j``) and ``du/dt`` at ``(x, y, z)`` in the lab.

    From the frozen field's ``u``, ``g`` and ``dt`` (its own time
    derivative, a sequence's) at ``x' = R^T (x - o) + o``, ``R = R(w t)``,
    ``Omega = w axis``.  With ``u_r = R u``, ``G_r = R g R^T``:

    - ``u = u_r`` (+ ``Omega x (x - o)`` for a relative field);
    - ``grad u = G_r`` (+ the matrix of ``Omega x``, for a relative field);
    - ``du/dt = R dt + Omega x u_r - G_r (Omega x (x - o))``: the field turns
      with the rotor (``dR/dt = [Omega x] R``) while the point stays, so the
      point sees the frozen field at a position moving as ``dx'/dt = -R^T
      (Omega x (x - o))``; a relative field's ``Omega x (x - o)`` does not
      depend on time.
    """
    org, _, rvel, omega, relative = frame
    ur = rotate(rvel, u[0], u[1], u[2])
    # the columns of G_r = R (g R^T): column k is R g (row k of R)
    c0 = rotate(g, rvel[0], rvel[1], rvel[2])
    c1 = rotate(g, rvel[3], rvel[4], rvel[5])
    c2 = rotate(g, rvel[6], rvel[7], rvel[8])
    c0 = rotate(rvel, c0[0], c0[1], c0[2])
    c1 = rotate(rvel, c1[0], c1[1], c1[2])
    c2 = rotate(rvel, c2[0], c2[1], c2[2])
    gr = (c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2])
    wr = _cross(omega, (x - org[0], y - org[1], z - org[2]))
    rd = rotate(rvel, dt[0], dt[1], dt[2])
    wu = _cross(omega, ur)
    gw = rotate(gr, wr[0], wr[1], wr[2])
    dtl = (rd[0] + wu[0] - gw[0], rd[1] + wu[1] - gw[1], rd[2] + wu[2] - gw[2])
    ul = (ur[0] + relative * wr[0], ur[1] + relative * wr[1], ur[2] + relative * wr[2])
    wx, wy, wz = relative * omega[0], relative * omega[1], relative * omega[2]
    gl = (gr[0], gr[1] - wz, gr[2] + wy, gr[3] + wz, gr[4], gr[5] - wx, gr[6] - wy, gr[7] + wx, gr[8])
    return ul, gl, dtl
