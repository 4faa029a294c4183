"""Gathers: the trilinear (or bin) value of a flat field array at a located point.

Straight-line leaves that only index the arrays they are given (no
branches, no further array passing: numba reference-counts arrays passed
between functions, and a helper that takes an array and branches costs two
atomic operations per particle).  Corner offsets and weights come from
:func:`flowseq.kernels.locate.locate`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import SCALAR

__all__ = ["lerp", "tri3", "tri1", "tri_c", "bin3", "lerp_grad", "tri1_grad", "blend1"]


@njit(**SCALAR)
def lerp(c000, c001, c010, c011, c100, c101, c110, c111, fx, fy, fz):
    """Trilinear blend of 8 corner values (nested lerps, z innermost)."""
    gz = 1.0 - fz
    gy = 1.0 - fy
    v00 = gz * c000 + fz * c001
    v01 = gz * c010 + fz * c011
    v10 = gz * c100 + fz * c101
    v11 = gz * c110 + fz * c111
    return (1.0 - fx) * (gy * v00 + fy * v01) + fx * (gy * v10 + fy * v11)


@njit(**SCALAR)
def tri3(a, b, ox, oy, oz, fx, fy, fz):
    """Trilinear 3-vector of the flat ``(ncells, 3)`` array ``a``."""
    b1 = b + oz
    b2 = b + oy
    b3 = b2 + oz
    b4 = b + ox
    b5 = b4 + oz
    b6 = b4 + oy
    b7 = b6 + oz
    return (
        lerp(a[b, 0], a[b1, 0], a[b2, 0], a[b3, 0], a[b4, 0], a[b5, 0], a[b6, 0], a[b7, 0], fx, fy, fz),
        lerp(a[b, 1], a[b1, 1], a[b2, 1], a[b3, 1], a[b4, 1], a[b5, 1], a[b6, 1], a[b7, 1], fx, fy, fz),
        lerp(a[b, 2], a[b1, 2], a[b2, 2], a[b3, 2], a[b4, 2], a[b5, 2], a[b6, 2], a[b7, 2], fx, fy, fz),
    )


@njit(**SCALAR)
def bin3(a, b):
    return np.float64(a[b, 0]), np.float64(a[b, 1]), np.float64(a[b, 2])


@njit(**SCALAR)
def tri1(a, b, ox, oy, oz, fx, fy, fz):
    """Trilinear value of the flat ``(ncells,)`` array ``a``."""
    b2 = b + oy
    b4 = b + ox
    b6 = b4 + oy
    return lerp(a[b], a[b + oz], a[b2], a[b2 + oz], a[b4], a[b4 + oz], a[b6], a[b6 + oz], fx, fy, fz)


@njit(**SCALAR)
def tri_c(a, c, b, ox, oy, oz, fx, fy, fz):
    """Trilinear value of column ``c`` of the flat ``(ncells, C)`` array ``a``."""
    b2 = b + oy
    b4 = b + ox
    b6 = b4 + oy
    return lerp(
        a[b, c], a[b + oz, c], a[b2, c], a[b2 + oz, c], a[b4, c], a[b4 + oz, c], a[b6, c], a[b6 + oz, c], fx, fy, fz
    )


@njit(**SCALAR)
def lerp_grad(c000, c001, c010, c011, c100, c101, c110, c111, fx, fy, fz):
    """The trilinear value of 8 corners (as :func:`lerp`, bit for bit) and its derivatives in cell units.

    Returns ``(value, d/dfx, d/dfy, d/dfz)``: the exact partial derivatives
    of the trilinear blend with respect to its weights (divide by the
    spacing for physical derivatives).
    """
    gz = 1.0 - fz
    gy = 1.0 - fy
    gx = 1.0 - fx
    v00 = gz * c000 + fz * c001
    v01 = gz * c010 + fz * c011
    v10 = gz * c100 + fz * c101
    v11 = gz * c110 + fz * c111
    a = gy * v00 + fy * v01
    b = gy * v10 + fy * v11
    dz = gx * (gy * (c001 - c000) + fy * (c011 - c010)) + fx * (gy * (c101 - c100) + fy * (c111 - c110))
    return (1.0 - fx) * a + fx * b, b - a, gx * (v01 - v00) + fx * (v11 - v10), dz


@njit(**SCALAR)
def tri1_grad(a, b, ox, oy, oz, fx, fy, fz):
    """Trilinear value and cell-unit derivatives of the flat ``(ncells,)`` array ``a`` (:func:`lerp_grad`)."""
    b2 = b + oy
    b4 = b + ox
    b6 = b4 + oy
    return lerp_grad(a[b], a[b + oz], a[b2], a[b2 + oz], a[b4], a[b4 + oz], a[b6], a[b6 + oz], fx, fy, fz)


@njit(**SCALAR)
def blend1(r0, r1, r2, r3, tw, nframes, interp, b, ox, oy, oz, fx, fy, fz):
    """The time blend ``sum_k tw[k] r_k`` of up to 4 scalar frames at a located point (trilinear, or bin ``b``)."""
    if interp:
        v = tw[0] * tri1(r0, b, ox, oy, oz, fx, fy, fz)
        if nframes > 1:
            v += tw[1] * tri1(r1, b, ox, oy, oz, fx, fy, fz)
            if nframes > 2:
                v += tw[2] * tri1(r2, b, ox, oy, oz, fx, fy, fz)
                if nframes > 3:
                    v += tw[3] * tri1(r3, b, ox, oy, oz, fx, fy, fz)
        return v
    v = tw[0] * r0[b]
    if nframes > 1:
        v += tw[1] * r1[b]
        if nframes > 2:
            v += tw[2] * r2[b]
            if nframes > 3:
                v += tw[3] * r3[b]
    return v
