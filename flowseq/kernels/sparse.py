"""A sparse matrix times a block of values: the per-frame work of a :class:`~flowseq.io.scatter.PointMap`.

Mapping a CFD frame onto the grid is one product of the map's CSR matrix
(grid cells × points) with the frame's values.  :func:`csr_apply` does it
with scipy's arithmetic (each row summed in the order of its entries, so
the same float64 results) in 0.55-0.68 of scipy's time for a frame's ``U``
and ``p`` on the development VM (``benchmarks/bench_cfd.py``):
the point indices are unsigned (numba checks a signed index for
wrap-around at every access: the gathers from the values skip it), and a
row of three or four entries (a triangle's or a
tetrahedron's corners: every row of the linear map inside the hull) is one
expression.  Serial and without the GIL: it runs in a sequence's prefetch
thread beside the stepping.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import JIT

__all__ = ["csr_apply", "index_dtype"]


def index_dtype(nnz: int, ncols: int) -> type:
    """The unsigned integer type of :func:`csr_apply`'s indices for a matrix of ``nnz`` entries and ``ncols`` columns."""
    return np.uint32 if max(nnz, ncols) < 2**32 else np.uint64


def csr_apply(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
    """``out[r, c] = sum over j in row r of data[j] * values[indices[j], c]``, in entry order.

    ``indptr, indices``: unsigned (:func:`index_dtype`); ``values`` ``(N, k)``
    and ``out`` ``(rows, k)``: float64.  Every sum starts from 0.0, as
    scipy's (so an all -0.0 row gives 0.0).  One and three components
    (scalar and vector fields) have kernels of their own, alike but for the
    components: a loop over the components costs as much again.  No checks
    (a kernel's): the caller gives indices within ``values``
    (:class:`~flowseq.io.scatter.PointMap` builds them).
    """
    k = values.shape[1]
    if k == 1:
        _apply1(indptr, indices, data, values[:, 0], out[:, 0])
    elif k == 3:
        _apply3(indptr, indices, data, values, out)
    else:
        _apply_k(indptr, indices, data, values, out)


@njit(**JIT)
def _apply1(indptr, indices, data, values, out):
    for r in range(out.shape[0]):
        a = indptr[r]
        b = indptr[r + 1]
        if b - a == 4:
            i0, i1, i2, i3 = indices[a], indices[a + 1], indices[a + 2], indices[a + 3]
            w0, w1, w2, w3 = data[a], data[a + 1], data[a + 2], data[a + 3]
            out[r] = 0.0 + w0 * values[i0] + w1 * values[i1] + w2 * values[i2] + w3 * values[i3]
        elif b - a == 3:
            i0, i1, i2 = indices[a], indices[a + 1], indices[a + 2]
            out[r] = 0.0 + data[a] * values[i0] + data[a + 1] * values[i1] + data[a + 2] * values[i2]
        else:
            s = 0.0
            for j in range(a, b):
                s += data[j] * values[indices[j]]
            out[r] = s


@njit(**JIT)
def _apply3(indptr, indices, data, values, out):
    for r in range(out.shape[0]):
        a = indptr[r]
        b = indptr[r + 1]
        if b - a == 4:
            i0, i1, i2, i3 = indices[a], indices[a + 1], indices[a + 2], indices[a + 3]
            w0, w1, w2, w3 = data[a], data[a + 1], data[a + 2], data[a + 3]
            out[r, 0] = 0.0 + w0 * values[i0, 0] + w1 * values[i1, 0] + w2 * values[i2, 0] + w3 * values[i3, 0]
            out[r, 1] = 0.0 + w0 * values[i0, 1] + w1 * values[i1, 1] + w2 * values[i2, 1] + w3 * values[i3, 1]
            out[r, 2] = 0.0 + w0 * values[i0, 2] + w1 * values[i1, 2] + w2 * values[i2, 2] + w3 * values[i3, 2]
        elif b - a == 3:
            i0, i1, i2 = indices[a], indices[a + 1], indices[a + 2]
            w0, w1, w2 = data[a], data[a + 1], data[a + 2]
            out[r, 0] = 0.0 + w0 * values[i0, 0] + w1 * values[i1, 0] + w2 * values[i2, 0]
            out[r, 1] = 0.0 + w0 * values[i0, 1] + w1 * values[i1, 1] + w2 * values[i2, 1]
            out[r, 2] = 0.0 + w0 * values[i0, 2] + w1 * values[i1, 2] + w2 * values[i2, 2]
        else:
            s0 = s1 = s2 = 0.0
            for j in range(a, b):
                w, i = data[j], indices[j]
                s0 += w * values[i, 0]
                s1 += w * values[i, 1]
                s2 += w * values[i, 2]
            out[r, 0], out[r, 1], out[r, 2] = s0, s1, s2


@njit(**JIT)
def _apply_k(indptr, indices, data, values, out):
    for r in range(out.shape[0]):
        for c in range(values.shape[1]):
            s = 0.0
            for j in range(indptr[r], indptr[r + 1]):
                s += data[j] * values[indices[j], c]
            out[r, c] = s
