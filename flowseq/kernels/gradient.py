"""Fluid kinematics at points: velocity, velocity gradient and time derivative, from the K <= 4 frames.

The gradient is the exact gradient of the trilinear interpolant in the
*gradient cell* of :func:`flowseq.kernels.locate.locate_cell`: inside the
cell centres it is the derivative of the very blend :func:`flowseq.sample`
evaluates; in a half cell next to a face (where the value is held) the
derivative along that axis is the slope of the outermost full cell (the
interpolant continued linearly), and the derivatives along the other axes
are those of the held value; on an axis with one cell it is 0.  So it is
exact for a linear field everywhere, boundary half cells included, and
continuous across the outermost centres.

:func:`kinematics` adds one point's blended values into a row of a scratch
array with the layout :data:`KIN_U` (velocity, 3), :data:`KIN_G` (gradient
``du_i/dx_j`` row-major, 9, in physical units once :func:`scale_gradient`
ran), :data:`KIN_DT` (``du/dt`` from the rate weights, 3).  The kernel of
:func:`flowseq.sample_gradient` is :data:`gradient`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..status import NONFINITE, OK, OUTSIDE_GRID, OUTSIDE_WINDOW
from ._jit import BLOCK_SIZE, JIT, SCALAR, twins
from .args import unpack
from .gather import tri_c_grad
from .locate import locate_cell

__all__ = ["KIN_U", "KIN_G", "KIN_DT", "KIN_SIZE", "kin_frame", "kinematics", "scale_gradient", "gradient"]

KIN_U = 0
KIN_G = 3
KIN_DT = 12
#: columns of a kinematics row
KIN_SIZE = 15


@njit(**SCALAR)
def kin_frame(a, b, ox, oy, oz, cx, cy, cz, w, r, kin, j):
    """Add frame ``a``'s velocity and gradient (weight ``w``) and its rate term (weight ``r``) to ``kin[j]``."""
    for c in range(3):
        v, dx, dy, dz = tri_c_grad(a, c, b, ox, oy, oz, cx, cy, cz)
        kin[j, KIN_U + c] += w * v
        kin[j, KIN_G + 3 * c] += w * dx
        kin[j, KIN_G + 3 * c + 1] += w * dy
        kin[j, KIN_G + 3 * c + 2] += w * dz
        kin[j, KIN_DT + c] += r * v


@njit(**SCALAR)
def kinematics(x, y, z, geom, u0, u1, u2, u3, tw, rw, nframes, rates, kin, j):
    """Row ``j`` of ``kin``: blended velocity, gradient (cell units) and ``du/dt`` at a point.

    Returns ``(ok, base, ox, oy, oz, cx, cy, cz)`` of the gradient cell
    (:func:`~flowseq.kernels.locate.locate_cell`); the row is zero when
    ``ok`` is False (a cell outside the window).  ``rates`` False skips the
    rate sums (a steady field: ``du/dt = 0``).
    """
    for c in range(KIN_SIZE):
        kin[j, c] = 0.0
    ok, b, ox, oy, oz, cx, cy, cz = locate_cell(x, y, z, geom)
    if not ok:
        return ok, b, ox, oy, oz, cx, cy, cz
    r0 = rw[0] if rates else 0.0
    kin_frame(u0, b, ox, oy, oz, cx, cy, cz, tw[0], r0, kin, j)
    if nframes > 1:
        kin_frame(u1, b, ox, oy, oz, cx, cy, cz, tw[1], rw[1], kin, j)
        if nframes > 2:
            kin_frame(u2, b, ox, oy, oz, cx, cy, cz, tw[2], rw[2], kin, j)
            if nframes > 3:
                kin_frame(u3, b, ox, oy, oz, cx, cy, cz, tw[3], rw[3], kin, j)
    return ok, b, ox, oy, oz, cx, cy, cz


@njit(**SCALAR)
def scale_gradient(kin, j, h):
    """Turn row ``j``'s gradient from cell units into ``du_i/dx_j`` (divide column ``j`` by the spacing)."""
    for c in range(3):
        kin[j, KIN_G + 3 * c] /= h[0]
        kin[j, KIN_G + 3 * c + 1] /= h[1]
        kin[j, KIN_G + 3 * c + 2] /= h[2]


@njit(**JIT)
def _gradient_block(start, stop, pts, frames, params, rates, out, status):
    """``du_i/dx_j`` at points ``start..stop-1`` into ``out`` (N, 3, 3); NaN (and a status) for bad points.

    ``params`` as for :mod:`.sample` (grid, weights, tolerances in the
    physics slots); ``rates`` (4,) the time-derivative weights (unused here).
    """
    u0, u1, u2, u3 = frames
    geom, tw, nframes, _, _, tol, _ = unpack(params)
    o = geom[0]
    h = geom[1]
    hi = geom[5]
    rw = (rates[0], rates[1], rates[2], rates[3])
    kin = np.empty((1, KIN_SIZE))
    nbad = 0
    nout = 0
    nwin = 0
    for i in range(start, stop):
        x = np.float64(pts[i, 0])
        y = np.float64(pts[i, 1])
        z = np.float64(pts[i, 2])
        code = OK
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            code = NONFINITE
            nbad += 1
        elif (
            x < o[0] - tol[0]
            or x > hi[0] + tol[0]
            or y < o[1] - tol[1]
            or y > hi[1] + tol[1]
            or z < o[2] - tol[2]
            or z > hi[2] + tol[2]
        ):
            code = OUTSIDE_GRID
            nout += 1
        ok = kinematics(x, y, z, geom, u0, u1, u2, u3, tw, rw, nframes, False, kin, 0)[0]
        if code == OK and not ok:
            code = OUTSIDE_WINDOW
            nwin += 1
        status[i] = code
        scale_gradient(kin, 0, h)
        for a in range(3):
            for b in range(3):
                out[i, a, b] = kin[0, KIN_G + 3 * a + b] if code == OK else math.nan
    return nbad, nout, nwin


def _gradient(pts, frames, params, rates, out, status):
    """Velocity gradients at points.  Returns ``(n_nonfinite, n_outside_grid, n_outside_window)``."""
    f0, f1, f2, f3 = frames  # a parallel loop takes arrays, not tuples of arrays
    n = pts.shape[0]
    nbad = 0
    nout = 0
    nwin = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2, c3 = _gradient_block(
            blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pts, (f0, f1, f2, f3), params, rates, out, status
        )
        nbad += c1
        nout += c2
        nwin += c3
    return nbad, nout, nwin


#: (serial, parallel) compilations of the gradient pass
gradient = twins(_gradient)
