"""The region test inside kernels: whether a point lies in a Block, Cylinder, Cone or Sphere.

A region is ``(code, params)``: ``Region.kernel_code`` and the 8
``Region.kernel_params`` as a tuple; bit for bit the arithmetic of
``Region.contains`` (same surface tolerance).
"""

from __future__ import annotations

from numba import njit

from ..regions import _SURFACE_RTOL, BLOCK, CONE, CYLINDER, SPHERE
from ._jit import SCALAR

__all__ = ["inside"]


@njit(**SCALAR)
def _in_range(v, lo, hi):
    tol = _SURFACE_RTOL * max(max(abs(lo), abs(hi)), 1.0)
    return v >= lo - tol and v <= hi + tol


@njit(**SCALAR)
def inside(code, p, x, y, z):
    """Whether ``(x, y, z)`` lies in the region ``code`` with the 8-tuple ``p``; the surface is inside.

    Bit-for-bit the same arithmetic as ``Region.contains`` in
    :mod:`flowseq.regions` (same surface tolerance).
    """
    if code == BLOCK:
        return _in_range(x, p[0], p[3]) and _in_range(y, p[1], p[4]) and _in_range(z, p[2], p[5])
    if code == CYLINDER or code == CONE:
        ax = int(p[0])
        if ax == 0:
            s, a, b = x, y, z
        elif ax == 1:
            s, a, b = y, x, z
        else:
            s, a, b = z, x, y
        lo = p[5]
        hi = p[6]
        if not _in_range(s, lo, hi):
            return False
        sc = min(max(s, lo), hi)
        f = (sc - lo) / (hi - lo)
        r = p[3] + f * (p[4] - p[3])
        rr = r * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        d1 = a - p[1]
        d2 = b - p[2]
        return d1 * d1 + d2 * d2 <= rr * rr
    if code == SPHERE:
        dx = x - p[0]
        dy = y - p[1]
        dz = z - p[2]
        rr = p[3] * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        return dx * dx + dy * dy + dz * dz <= rr * rr
    return False
