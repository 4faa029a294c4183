"""Kernel of the scattered-point mapping: which Delaunay simplex holds each query point, and its barycentric weights.

Used by :mod:`flowseq.io.scatter`.  scipy's ``Delaunay.find_simplex`` needs
``Delaunay.transform``, which scipy computes one simplex at a time through
LAPACK (over a minute for 10^5 points here); the transforms are computed
instead in one vectorised numpy pass (:func:`flowseq.io.scatter`) and the
points are located by a visibility walk through the simplices' neighbours,
started at a simplex of each query's nearest mesh point.

A walk that crosses the hull (a neighbour ``-1`` across a face with a
negative weight) proves the query outside the convex hull, which is convex.
A walk that meets a degenerate simplex or runs too long falls back to a scan
of every simplex.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import SCALAR, twins

__all__ = ["locate_simplices", "EPS"]

#: a barycentric weight >= -EPS counts as inside (a point on a shared face is in either simplex)
EPS = 1e-10


@njit(**SCALAR)
def _weights(trans, s, q, d, b):
    """Barycentric weights of ``q`` in simplex ``s`` into ``b``; False when the simplex is degenerate."""
    if not np.isfinite(trans[s, 0, 0]):
        return False
    last = 1.0
    for i in range(d):
        acc = 0.0
        for j in range(d):
            acc += trans[s, i, j] * (q[j] - trans[s, d, j])
        b[i] = acc
        last -= acc
    b[d] = last
    return True


def _locate_body(trans, neighbors, start, queries, max_steps, simplex, weights):
    n, d = queries.shape
    ns = trans.shape[0]
    for k in prange(n):
        q = queries[k]
        b = weights[k]
        s = start[k]
        found = -1
        scan = True
        for _ in range(max_steps):
            if not _weights(trans, s, q, d, b):
                break
            worst = 0
            for i in range(1, d + 1):
                if b[i] < b[worst]:
                    worst = i
            if b[worst] >= -EPS:
                found = s
                scan = False
                break
            nxt = neighbors[s, worst]
            if nxt < 0:  # beyond a hull face: outside the (convex) hull
                scan = False
                break
            s = nxt
        if scan:
            for t in range(ns):
                if _weights(trans, t, q, d, b):
                    ok = True
                    for i in range(d + 1):
                        if b[i] < -EPS:
                            ok = False
                            break
                    if ok:
                        found = t
                        break
        simplex[k] = found


#: ``(serial, parallel)``: ``(trans, neighbors, start, queries, max_steps, simplex_out, weights_out)``
locate_simplices = twins(_locate_body)
