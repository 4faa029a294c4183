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

:func:`gather_corners` reads a point's cell corners, blended in time with
the weights (and the rates), into a row of a scratch array -- a lean loop of
random reads, so that a kernel can gather a whole block first and keep many
cache misses in flight (see :mod:`.drag`); :func:`kinematics` then turns
the row into the layout :data:`KIN_U` (velocity, 3), :data:`KIN_G`
(gradient ``du_i/dx_j`` row-major, 9), :data:`KIN_DT` (``du/dt`` from the
rate weights, 3).  The kernel of
:func:`flowseq.sample_gradient` is :data:`gradient`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..status import NONFINITE, OK, OUTSIDE_GRID, OUTSIDE_WINDOW
from ._jit import BLOCK_SIZE, JIT, SCALAR, twins
from .args import unpack
from .gather import lerp, lerp_grad
from .locate import locate_cell
from .sample import point_code

__all__ = ["KIN_U", "KIN_G", "KIN_DT", "KIN_SIZE", "COR_SIZE", "gather_corners", "kinematics", "gradient"]

KIN_U = 0
KIN_G = 3
KIN_DT = 12
#: columns of a kinematics row
KIN_SIZE = 15
#: columns of a corner row: 8 corners x 3 components blended with the weights, the same with the
#: rates, then the cell weights (cx, cy, cz)
COR_SIZE = 51
_COR_RATE = 24
_COR_F = 48


@njit(**SCALAR)
def _add_corners(a, b, ox, oy, oz, w, r, rates, cor, j):
    """Add ``w`` (and ``r``, with ``rates``) times the 8 corners x 3 components of ``a`` to ``cor[j]``."""
    b1 = b + oz
    b2 = b + oy
    b3 = b2 + oz
    b4 = b + ox
    b5 = b4 + oz
    b6 = b4 + oy
    b7 = b6 + oz
    for c in range(3):
        k = 8 * c
        v0, v1, v2, v3 = a[b, c], a[b1, c], a[b2, c], a[b3, c]
        v4, v5, v6, v7 = a[b4, c], a[b5, c], a[b6, c], a[b7, c]
        cor[j, k] += w * v0
        cor[j, k + 1] += w * v1
        cor[j, k + 2] += w * v2
        cor[j, k + 3] += w * v3
        cor[j, k + 4] += w * v4
        cor[j, k + 5] += w * v5
        cor[j, k + 6] += w * v6
        cor[j, k + 7] += w * v7
        if rates:
            k += _COR_RATE
            cor[j, k] += r * v0
            cor[j, k + 1] += r * v1
            cor[j, k + 2] += r * v2
            cor[j, k + 3] += r * v3
            cor[j, k + 4] += r * v4
            cor[j, k + 5] += r * v5
            cor[j, k + 6] += r * v6
            cor[j, k + 7] += r * v7


@njit(**SCALAR)
def gather_corners(x, y, z, geom, u0, u1, u2, u3, tw, rw, nframes, rates, cor, j):
    """Row ``j`` of ``cor``: the time-blended corners of the gradient cell of a point (a lean gather).

    Returns ``(ok, base, ox, oy, oz, cx, cy, cz)`` of the gradient cell
    (:func:`~flowseq.kernels.locate.locate_cell`); the row is zero when
    ``ok`` is False (a cell outside the window).  ``rates`` False skips the
    rate sums (a steady field: ``du/dt = 0``).  The trilinear blend is
    linear in the corners, so blending the corners in time and then
    interpolating is the blend of the frames' interpolants; with one frame of
    weight 1 the corners are the stored values exactly.
    """
    for c in range(COR_SIZE):
        cor[j, c] = 0.0
    ok, b, ox, oy, oz, cx, cy, cz = locate_cell(x, y, z, geom)
    if not ok:
        return ok, b, ox, oy, oz, cx, cy, cz
    cor[j, _COR_F] = cx
    cor[j, _COR_F + 1] = cy
    cor[j, _COR_F + 2] = cz
    _add_corners(u0, b, ox, oy, oz, tw[0], rw[0], rates, cor, j)
    if nframes > 1:
        _add_corners(u1, b, ox, oy, oz, tw[1], rw[1], rates, cor, j)
        if nframes > 2:
            _add_corners(u2, b, ox, oy, oz, tw[2], rw[2], rates, cor, j)
            if nframes > 3:
                _add_corners(u3, b, ox, oy, oz, tw[3], rw[3], rates, cor, j)
    return ok, b, ox, oy, oz, cx, cy, cz


@njit(**SCALAR)
def kinematics(cor, j, inv_h, rates, kin):
    """Row ``j`` of ``kin`` from row ``j`` of ``cor``: velocity, ``du_i/dx_j`` and ``du/dt``."""
    cx = cor[j, _COR_F]
    cy = cor[j, _COR_F + 1]
    cz = cor[j, _COR_F + 2]
    for c in range(3):
        k = 8 * c
        v, dx, dy, dz = lerp_grad(
            cor[j, k],
            cor[j, k + 1],
            cor[j, k + 2],
            cor[j, k + 3],
            cor[j, k + 4],
            cor[j, k + 5],
            cor[j, k + 6],
            cor[j, k + 7],
            cx,
            cy,
            cz,
        )
        kin[j, KIN_U + c] = v
        kin[j, KIN_G + 3 * c] = dx * inv_h[0]
        kin[j, KIN_G + 3 * c + 1] = dy * inv_h[1]
        kin[j, KIN_G + 3 * c + 2] = dz * inv_h[2]
        dt = 0.0
        if rates:
            k += _COR_RATE
            dt = lerp(
                cor[j, k],
                cor[j, k + 1],
                cor[j, k + 2],
                cor[j, k + 3],
                cor[j, k + 4],
                cor[j, k + 5],
                cor[j, k + 6],
                cor[j, k + 7],
                cx,
                cy,
                cz,
            )
        kin[j, KIN_DT + c] = dt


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
    inv_h = (1.0 / h[0], 1.0 / h[1], 1.0 / h[2])
    kin = np.empty((1, KIN_SIZE))
    cor = np.empty((1, COR_SIZE))
    nbad = 0
    nout = 0
    nwin = 0
    for i in range(start, stop):
        x = np.float64(pts[i, 0])
        y = np.float64(pts[i, 1])
        z = np.float64(pts[i, 2])
        code = point_code(x, y, z, o, hi, tol)
        nbad += code == NONFINITE
        nout += code == OUTSIDE_GRID
        ok = gather_corners(x, y, z, geom, u0, u1, u2, u3, tw, rw, nframes, False, cor, 0)[0]
        kinematics(cor, 0, inv_h, False, kin)
        if code == OK and not ok:
            code = OUTSIDE_WINDOW
            nwin += 1
        status[i] = code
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
