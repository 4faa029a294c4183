"""Kernels of the text readers' binning: points into the bins of a grid, bin means, neighbour fill.

The bin of a point is :func:`flowseq.kernels.locate.cell_of`, the one
cell-location rule (the same as ``Grid.bin_indices``); ``geom`` is
:meth:`flowseq.grid.Grid.kernel_geometry`.  Used by :mod:`flowseq.io._binning`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import JIT, SCALAR
from .locate import cell_of

__all__ = ["bin_exact", "bin_count", "find_row_in_bin", "scatter", "scatter_add", "divide", "fill_passes"]


@njit(**JIT)
def bin_exact(vals, n, geom, counts, flat):
    """Flat bin of each row; (status, row): 1 = row outside, 2 = row's bin already set."""
    for r in range(n):
        f = cell_of(vals[r, 0], vals[r, 1], vals[r, 2], geom)
        if f < 0:
            return 1, r
        if counts[f] != 0:
            return 2, r
        counts[f] = 1
        flat[r] = f
    return 0, n


@njit(**JIT)
def bin_count(vals, n, geom, counts, flat):
    """Flat bin of each row (-1 outside), counting points per bin; returns the number outside."""
    outside = 0
    for r in range(n):
        f = cell_of(vals[r, 0], vals[r, 1], vals[r, 2], geom)
        flat[r] = f
        if f < 0:
            outside += 1
        else:
            counts[f] += 1
    return outside


@njit(**JIT)
def find_row_in_bin(vals, n, geom, target):
    for r in range(n):
        if cell_of(vals[r, 0], vals[r, 1], vals[r, 2], geom) == target:
            return r
    return -1


@njit(**JIT)
def scatter(vals, n, flat, col0, out):
    k = out.shape[1]
    for r in range(n):
        f = flat[r]
        for c in range(k):
            out[f, c] = vals[r, col0 + c]


@njit(**JIT)
def scatter_add(vals, n, flat, col0, out):
    k = out.shape[1]
    for r in range(n):
        f = flat[r]
        if f >= 0:
            for c in range(k):
                out[f, c] += vals[r, col0 + c]


@njit(**JIT)
def divide(out, counts):
    k = out.shape[1]
    for f in range(out.shape[0]):
        if counts[f] > 1:
            for c in range(k):
                out[f, c] /= counts[f]


@njit(**SCALAR)
def face_neighbours(f, nx, ny, nz, nb):
    """Flat indices of the (up to 6) face neighbours of cell ``f`` into ``nb``; returns their count."""
    i = f // (ny * nz)
    j = (f // nz) % ny
    kk = f % nz
    m = 0
    if i > 0:
        nb[m] = f - ny * nz
        m += 1
    if i < nx - 1:
        nb[m] = f + ny * nz
        m += 1
    if j > 0:
        nb[m] = f - nz
        m += 1
    if j < ny - 1:
        nb[m] = f + nz
        m += 1
    if kk > 0:
        nb[m] = f - 1
        m += 1
    if kk < nz - 1:
        nb[m] = f + 1
        m += 1
    return m


@njit(**JIT)
def fill_passes(out, defined, nx, ny, nz):
    """Fill undefined cells pass by pass from face neighbours defined before the pass.

    ``out`` is ``(ncells, k)`` in canonical order, ``defined`` a uint8 mask.
    Returns the number of passes.
    """
    ncells = nx * ny * nz
    k = out.shape[1]
    # state: 0 empty, 1 defined, 2 queued for the current or next pass
    state = np.zeros(ncells, dtype=np.uint8)
    for f in range(ncells):
        if defined[f]:
            state[f] = 1
    front = np.empty(ncells, dtype=np.int64)
    nxt = np.empty(ncells, dtype=np.int64)
    nfront = 0
    nb = np.empty(6, dtype=np.int64)
    for f in range(ncells):
        if state[f] == 0:
            i = f // (ny * nz)
            j = (f // nz) % ny
            kk = f % nz
            if (
                (i > 0 and state[f - ny * nz] == 1)
                or (i < nx - 1 and state[f + ny * nz] == 1)
                or (j > 0 and state[f - nz] == 1)
                or (j < ny - 1 and state[f + nz] == 1)
                or (kk > 0 and state[f - 1] == 1)
                or (kk < nz - 1 and state[f + 1] == 1)
            ):
                front[nfront] = f
                nfront += 1
    for q in range(nfront):
        state[front[q]] = 2
    passes = 0
    acc = np.empty(k)
    while nfront > 0:
        passes += 1
        for q in range(nfront):
            f = front[q]
            m = face_neighbours(f, nx, ny, nz, nb)
            cnt = 0
            for c in range(k):
                acc[c] = 0.0
            for s in range(m):
                g = nb[s]
                if state[g] == 1:
                    cnt += 1
                    for c in range(k):
                        acc[c] += out[g, c]
            for c in range(k):
                out[f, c] = acc[c] / cnt
        for q in range(nfront):
            state[front[q]] = 1
        nnext = 0
        for q in range(nfront):
            f = front[q]
            m = face_neighbours(f, nx, ny, nz, nb)
            for s in range(m):
                g = nb[s]
                if state[g] == 0:
                    state[g] = 2
                    nxt[nnext] = g
                    nnext += 1
        front, nxt = nxt, front
        nfront = nnext
    return passes
