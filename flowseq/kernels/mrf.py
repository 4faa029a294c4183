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

if TYPE_CHECKING:
    from ..regions import Cone, Cylinder

__all__ = ["MRF_ROW", "mrf_row", "mrf_params", "mrf_frame", "rotate"]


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
