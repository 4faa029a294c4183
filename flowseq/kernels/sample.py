"""Plain sampling of any field variable (C components) at points, with a status per point."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..status import NONFINITE, OK, OUTSIDE_GRID, OUTSIDE_WINDOW
from ._jit import BLOCK_SIZE, JIT, SCALAR, twins
from .args import unpack
from .gather import tri_c
from .locate import locate

__all__ = ["sample", "point_code"]


@njit(**SCALAR)
def point_code(x, y, z, o, hi, tol):
    """``OK``, ``NONFINITE`` or ``OUTSIDE_GRID`` (beyond ``o .. hi`` by more than ``tol``) for a sampling point."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return NONFINITE
    if (
        x < o[0] - tol[0]
        or x > hi[0] + tol[0]
        or y < o[1] - tol[1]
        or y > hi[1] + tol[1]
        or z < o[2] - tol[2]
        or z > hi[2] + tol[2]
    ):
        return OUTSIDE_GRID
    return OK


@njit(**JIT)
def _sample_block(start, stop, pts, frames, params, out, status):
    """Values at points ``start..stop-1``; NaN (and a status) for non-finite, outside or unavailable points.

    ``params`` (:mod:`.args`) holds the grid, the weights, the outside-grid
    tolerances in the physics slots and ``interp`` as the first flag.
    """
    f0, f1, f2, f3 = frames
    geom, tw, nframes, _, _, tol, flags = unpack(params)
    interp = flags[0]
    w0, w1, w2, w3 = tw
    o = geom[0]
    hi = geom[5]
    ncomp = out.shape[1]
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
        ok, b, ox, oy, oz, fx, fy, fz = locate(x, y, z, geom, interp)
        if code == OK and not ok:
            code = OUTSIDE_WINDOW
            nwin += 1
        status[i] = code
        if code != OK:
            for c in range(ncomp):
                out[i, c] = math.nan
            continue
        for c in range(ncomp):
            if interp:
                v = w0 * tri_c(f0, c, b, ox, oy, oz, fx, fy, fz)
                if nframes > 1:
                    v += w1 * tri_c(f1, c, b, ox, oy, oz, fx, fy, fz)
                    if nframes > 2:
                        v += w2 * tri_c(f2, c, b, ox, oy, oz, fx, fy, fz)
                        if nframes > 3:
                            v += w3 * tri_c(f3, c, b, ox, oy, oz, fx, fy, fz)
            else:
                v = w0 * f0[b, c]
                if nframes > 1:
                    v += w1 * f1[b, c]
                    if nframes > 2:
                        v += w2 * f2[b, c]
                        if nframes > 3:
                            v += w3 * f3[b, c]
            out[i, c] = v
    return nbad, nout, nwin


def _sample(pts, frames, params, out, status):
    """Sample the flat ``(ncells, C)`` frames at points.  Returns ``(n_nonfinite, n_outside_grid, n_outside_window)``."""
    f0, f1, f2, f3 = frames  # a parallel loop takes arrays, not tuples of arrays
    n = pts.shape[0]
    nbad = 0
    nout = 0
    nwin = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2, c3 = _sample_block(
            blk * BLOCK_SIZE,
            min(n, (blk + 1) * BLOCK_SIZE),
            pts,
            (f0, f1, f2, f3),
            params,
            out,
            status,
        )
        nbad += c1
        nout += c2
        nwin += c3
    return nbad, nout, nwin


#: (serial, parallel) compilations of the sampling pass
sample = twins(_sample)
