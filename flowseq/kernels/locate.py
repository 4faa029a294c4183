"""The one cell-location rule: which cell (and which corners, with what weights) a point falls in.

Every caller locates points here: ``Grid.bin_indices``, the text readers'
binning and every sampling kernel.  A grid is described to the kernels by
the tuple of :meth:`flowseq.grid.Grid.kernel_geometry`::

    (origin, spacing, root_shape, offset, shape, root_hi)

``origin``, ``spacing``, ``root_shape`` and ``root_hi`` are those of the
*whole* grid; a window (a sub-grid that keeps its parent) adds its index
``offset`` into the whole grid and its own ``shape``.  A point is located on
the whole grid, with the whole grid's arithmetic, and only then shifted into
the window; so a window gives bit-identical cells and weights to the whole
grid, whatever the spacing.

Along an axis with origin ``o``, spacing ``h`` and ``N`` cells:

- the **bin** of ``p`` is ``floor((p - o)/h)``; a point on the ``hi`` face
  belongs to the last bin (:func:`axis_bin`, -1 outside;
  :func:`axis_bin_clamped` clamps to ``0..N-1`` for points already known
  to be inside up to rounding);
- the **trilinear** cell is ``i = floor(t)``, ``t = (p - o)/h - 0.5``, with
  weight ``t - i`` on cell ``i + 1``; held at the outermost centre in the
  half cells next to the faces and on an axis with one cell (:func:`axis_lerp`);
- the **gradient** cell is the pair ``i, i + 1`` with ``i = floor(t)``
  clamped to ``0..N-2``, and the weight ``t - i`` clamped to ``0..1``
  (:func:`axis_cell`): in the interior the trilinear cell itself; in a half
  cell next to a face, the outermost full cell with the weight at its end,
  so the value is the held value of the trilinear rule (bit for bit) and
  the difference along the axis is the slope of that outermost cell; on an
  axis with one cell, that cell with step 0 (slope 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit import JIT, SCALAR

__all__ = [
    "in_window",
    "axis_bin",
    "axis_bin_clamped",
    "axis_lerp",
    "axis_cell",
    "locate",
    "locate_cell",
    "bin_of",
    "cell_of",
    "bin_points",
]


@njit(**SCALAR)
def axis_bin(p, o, h, hi, n):
    """``floor((p - o)/h)``, ``n - 1`` on the ``hi`` face, -1 outside ``o..hi`` (NaN too)."""
    if p == hi:
        return n - 1
    t = math.floor((p - o) / h)
    if t >= 0.0 and t < n:
        return int(t)
    return -1


@njit(**SCALAR)
def axis_bin_clamped(p, o, h, n):
    """The bin of :func:`axis_bin` clamped to ``0..n-1`` (NaN gives 0)."""
    t = (p - o) / h
    if not t > 0.0:
        return 0
    if not t < n - 1:
        return n - 1
    return int(math.floor(t))


@njit(**SCALAR)
def axis_lerp(p, o, h, n):
    """Lower cell, step to the upper cell (0 or 1) and weight of the upper one along an axis.

    Linear between cell centres ``o + (k + 0.5) h``; held at the outermost
    centre in the half cells next to the faces (and beyond, for points within
    the rounding tolerance of the grid) and on an axis with one cell.  Any
    input, NaN and inf included, gives a valid cell.
    """
    t = (p - o) / h - 0.5
    if n == 1 or not t > 0.0:
        return 0, 0, 0.0
    if not t < n - 1:
        return n - 1, 0, 0.0
    i = int(math.floor(t))
    return i, 1, t - i


@njit(**SCALAR)
def axis_cell(p, o, h, n):
    """Lower cell, step (0 or 1) and clamped weight of the *gradient* cell along an axis.

    ``i = floor(t)`` clamped to ``0..n-2`` (``t = (p - o)/h - 0.5``) and the
    weight ``t - i`` clamped to ``0..1``: equal to :func:`axis_lerp` inside
    the centres; in the half cells next to the faces the outermost full cell
    (weight 0 or 1 there, so the value is the held one).  One cell: ``(0, 0,
    0.0)``.  NaN gives cell 0.
    """
    if n == 1:
        return 0, 0, 0.0
    t = (p - o) / h - 0.5
    if not t > 0.0:
        return 0, 1, 0.0
    if not t < n - 1:
        return n - 2, 1, 1.0
    i = int(math.floor(t))
    return i, 1, t - i


@njit(**SCALAR)
def in_window(ix, iy, iz, sx, sy, sz, off, n):
    """``(ok, base, ox, oy, oz)``: whole-grid cell ``(ix, iy, iz)`` and its upper steps in the window's flat arrays.

    ``ok`` is False (and the rest 0) when the cell or an upper corner it
    needs lies outside the window (``off`` its offset, ``n`` its shape).
    """
    ix -= off[0]
    iy -= off[1]
    iz -= off[2]
    if not (ix >= 0 and iy >= 0 and iz >= 0 and ix + sx < n[0] and iy + sy < n[1] and iz + sz < n[2]):
        return False, 0, 0, 0, 0
    ny = n[1]
    nz = n[2]
    return True, (ix * ny + iy) * nz + iz, sx * ny * nz, sy * nz, sz


@njit(**SCALAR)
def locate_cell(x, y, z, geom):
    """``(ok, base, ox, oy, oz, cx, cy, cz)``: the gradient cell of a point (:func:`axis_cell`) in the window.

    As :func:`locate` in trilinear mode, except in the half cells next to
    the grid's faces, where the cell is the outermost full cell (its
    weights 0 or 1 along that axis): the trilinear value there is the same,
    and the cell's corners also give the slope along the axis.
    """
    o = geom[0]
    h = geom[1]
    big = geom[2]
    off = geom[3]
    n = geom[4]
    ix, sx, cx = axis_cell(x, o[0], h[0], big[0])
    iy, sy, cy = axis_cell(y, o[1], h[1], big[1])
    iz, sz, cz = axis_cell(z, o[2], h[2], big[2])
    ok, b, ox, oy, oz = in_window(ix, iy, iz, sx, sy, sz, off, n)
    if not ok:
        return False, 0, 0, 0, 0, 0.0, 0.0, 0.0
    return True, b, ox, oy, oz, cx, cy, cz


@njit(**SCALAR)
def locate(x, y, z, geom, interp):
    """``(ok, base, ox, oy, oz, fx, fy, fz)``: the cell of a point in the local (window) arrays.

    ``base`` is the flat index of the lower corner in the window, ``ox, oy,
    oz`` the flat steps to the upper corners (0 where the weight is 0) and
    ``fx, fy, fz`` the upper weights; in bin mode (``interp`` False) steps
    and weights are 0.  ``ok`` is False when a cell the value needs lies
    outside the window (never for a whole grid); the rest is then 0.
    """
    o = geom[0]
    h = geom[1]
    big = geom[2]
    off = geom[3]
    n = geom[4]
    if interp:
        ix, sx, fx = axis_lerp(x, o[0], h[0], big[0])
        iy, sy, fy = axis_lerp(y, o[1], h[1], big[1])
        iz, sz, fz = axis_lerp(z, o[2], h[2], big[2])
    else:
        ix, sx, fx = axis_bin_clamped(x, o[0], h[0], big[0]), 0, 0.0
        iy, sy, fy = axis_bin_clamped(y, o[1], h[1], big[1]), 0, 0.0
        iz, sz, fz = axis_bin_clamped(z, o[2], h[2], big[2]), 0, 0.0
    ok, b, ox, oy, oz = in_window(ix, iy, iz, sx, sy, sz, off, n)
    if not ok:
        return False, 0, 0, 0, 0, 0.0, 0.0, 0.0
    return True, b, ox, oy, oz, fx, fy, fz


@njit(**SCALAR)
def bin_of(x, y, z, geom):
    """Local ``(i, j, k)`` of the bin holding ``(x, y, z)`` (:func:`axis_bin`), ``(-1, -1, -1)`` outside the window."""
    o = geom[0]
    h = geom[1]
    big = geom[2]
    off = geom[3]
    n = geom[4]
    hi = geom[5]
    i = axis_bin(x, o[0], h[0], hi[0], big[0]) - off[0]
    j = axis_bin(y, o[1], h[1], hi[1], big[1]) - off[1]
    k = axis_bin(z, o[2], h[2], hi[2], big[2]) - off[2]
    if i < 0 or j < 0 or k < 0 or i >= n[0] or j >= n[1] or k >= n[2]:
        return -1, -1, -1
    return i, j, k


@njit(**SCALAR)
def cell_of(x, y, z, geom):
    """Flat index of the bin holding ``(x, y, z)`` in the local (window) arrays, -1 outside (:func:`bin_of`)."""
    i, j, k = bin_of(x, y, z, geom)
    if i < 0:
        return -1
    n = geom[4]
    return (i * n[1] + j) * n[2] + k


@njit(**JIT)
def bin_points(pts, geom, out):
    """Local ``(i, j, k)`` bin of each point into ``out`` (N, 3) int64; ``-1`` on every axis outside.

    Serial: it serves ``Grid.bin_indices`` (a lookup, not a hot path).
    """
    for r in range(pts.shape[0]):
        i, j, k = bin_of(np.float64(pts[r, 0]), np.float64(pts[r, 1]), np.float64(pts[r, 2]), geom)
        out[r, 0] = i
        out[r, 1] = j
        out[r, 2] = k
