"""Geometric regions, built with the numbers of the DEM ``region`` command.

``Block``, ``Cylinder``, ``Cone`` and ``Sphere`` take their arguments in the
same order as ``region ID block|cylinder|cone|sphere ...`` in a DEM input
script.  Each answers ``contains(points)`` (a point on the surface is inside)
and ``bounds`` (its axis-aligned bounding box).

For the numba kernels a region is also a small code and parameter vector
(``kernel_code``, ``kernel_params``) evaluated inside the numba kernels, so
the fused drag kernel can test the true shape per particle.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .errors import RegionError, as_number

__all__ = ["Region", "Block", "Cylinder", "Cone", "Sphere", "AXES"]

Axis = Literal["x", "y", "z"]
AXES = ("x", "y", "z")

#: relative tolerance on the surface, so that points written from the
#: region's own numbers count as inside despite rounding
_SURFACE_RTOL = 1e-12

#: region codes understood by the kernels
BLOCK, CYLINDER, CONE, SPHERE = 0, 1, 2, 3


def _finite(name: str, value: float) -> float:
    return as_number(name, value, error=RegionError)


def _check_axis(axis: str) -> int:
    if axis not in AXES:
        raise RegionError(f"axis must be one of 'x', 'y', 'z', got {axis!r}")
    return AXES.index(axis)


def _as_points(points: ArrayLike) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 1 and pts.shape[0] == 3:
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise RegionError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


def _tol(scale: float) -> float:
    return _SURFACE_RTOL * max(abs(scale), 1.0)


class Region:
    """Base class of the regions; subclasses set ``kernel_code``."""

    kernel_code: int = -1

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def contains(self, points: ArrayLike) -> np.ndarray:
        raise NotImplementedError

    @property
    def kernel_params(self) -> np.ndarray:
        """Parameters for :func:`inside`, float64 of length 8."""
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


class Block(Region):
    """Axis-aligned box ``xlo..xhi, ylo..yhi, zlo..zhi``."""

    kernel_code = BLOCK

    def __init__(self, xlo: float, xhi: float, ylo: float, yhi: float, zlo: float, zhi: float):
        vals = [
            _finite(n, v) for n, v in zip(("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"), (xlo, xhi, ylo, yhi, zlo, zhi))
        ]
        self.lo = np.array(vals[0::2])
        self.hi = np.array(vals[1::2])
        for k, ax in enumerate(AXES):
            if not self.hi[k] > self.lo[k]:
                raise RegionError(f"Block: {ax}hi ({self.hi[k]:g}) must be greater than {ax}lo ({self.lo[k]:g})")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lo.copy(), self.hi.copy()

    def contains(self, points: ArrayLike) -> np.ndarray:
        p = _as_points(points)
        tol = np.array([_tol(max(abs(a), abs(b))) for a, b in zip(self.lo, self.hi)])
        return np.all((p >= self.lo - tol) & (p <= self.hi + tol), axis=1)

    @property
    def kernel_params(self) -> np.ndarray:
        out = np.zeros(8)
        out[0:3] = self.lo
        out[3:6] = self.hi
        return out

    def __repr__(self) -> str:
        (xl, yl, zl), (xh, yh, zh) = self.lo.tolist(), self.hi.tolist()
        return f"Block({xl!r}, {xh!r}, {yl!r}, {yh!r}, {zl!r}, {zh!r})"


class _AxialRegion(Region):
    """A Cylinder or Cone: an axis, its position ``c1, c2``, an extent ``lo..hi``."""

    axis: str
    axis_index: int
    c1: float
    c2: float
    lo: float
    hi: float

    def _init_axis(self, axis, c1, c2, lo, hi):
        self.axis_index = _check_axis(axis)
        self.axis = axis
        self.c1 = _finite("c1", c1)
        self.c2 = _finite("c2", c2)
        self.lo = _finite("lo", lo)
        self.hi = _finite("hi", hi)
        if not self.hi > self.lo:
            raise RegionError(f"{type(self).__name__}: hi ({self.hi:g}) must be greater than lo ({self.lo:g})")

    @property
    def cross_axes(self) -> tuple[int, int]:
        """Indices of the two coordinates ``c1, c2`` refer to (SPEC §1)."""
        return {0: (1, 2), 1: (0, 2), 2: (0, 1)}[self.axis_index]

    @property
    def origin(self) -> np.ndarray:
        """A point on the axis line (at ``lo`` along the axis)."""
        o = np.zeros(3)
        a, b = self.cross_axes
        o[a], o[b], o[self.axis_index] = self.c1, self.c2, self.lo
        return o

    @property
    def direction(self) -> np.ndarray:
        """Unit vector of the axis, pointing to +axis."""
        d = np.zeros(3)
        d[self.axis_index] = 1.0
        return d

    def _radius_at(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @property
    def max_radius(self) -> float:
        raise NotImplementedError

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.zeros(3), np.zeros(3)
        a, b = self.cross_axes
        r = self.max_radius
        lo[a], hi[a] = self.c1 - r, self.c1 + r
        lo[b], hi[b] = self.c2 - r, self.c2 + r
        lo[self.axis_index], hi[self.axis_index] = self.lo, self.hi
        return lo, hi

    def contains(self, points: ArrayLike) -> np.ndarray:
        p = _as_points(points)
        a, b = self.cross_axes
        s = p[:, self.axis_index]
        d1 = p[:, a] - self.c1
        d2 = p[:, b] - self.c2
        r = self._radius_at(np.clip(s, self.lo, self.hi))
        tol_s = _tol(max(abs(self.lo), abs(self.hi)))
        rr = r * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        return (s >= self.lo - tol_s) & (s <= self.hi + tol_s) & (d1 * d1 + d2 * d2 <= rr * rr)


class Cylinder(_AxialRegion):
    """Circular cylinder along ``axis``; ``c1, c2`` locate the axis, ``lo..hi`` its extent."""

    kernel_code = CYLINDER

    def __init__(self, axis: Axis, c1: float, c2: float, radius: float, lo: float, hi: float):
        self._init_axis(axis, c1, c2, lo, hi)
        self.radius = _finite("radius", radius)
        if not self.radius > 0:
            raise RegionError(f"Cylinder: radius must be positive, got {self.radius:g}")

    def _radius_at(self, s):
        return np.full_like(s, self.radius)

    @property
    def max_radius(self) -> float:
        return self.radius

    @property
    def kernel_params(self) -> np.ndarray:
        return np.array([self.axis_index, self.c1, self.c2, self.radius, self.radius, self.lo, self.hi, 0.0])

    def __repr__(self) -> str:
        return f"Cylinder({self.axis!r}, {self.c1!r}, {self.c2!r}, {self.radius!r}, {self.lo!r}, {self.hi!r})"


class Cone(_AxialRegion):
    """Truncated cone along ``axis``: radius ``radlo`` at ``lo`` growing linearly to ``radhi`` at ``hi``."""

    kernel_code = CONE

    def __init__(self, axis: Axis, c1: float, c2: float, radlo: float, radhi: float, lo: float, hi: float):
        self._init_axis(axis, c1, c2, lo, hi)
        self.radlo = _finite("radlo", radlo)
        self.radhi = _finite("radhi", radhi)
        if self.radlo < 0 or self.radhi < 0 or max(self.radlo, self.radhi) <= 0:
            raise RegionError(f"Cone: radlo and radhi must be >= 0 and not both 0, got {self.radlo:g}, {self.radhi:g}")

    def _radius_at(self, s):
        f = (s - self.lo) / (self.hi - self.lo)
        return self.radlo + f * (self.radhi - self.radlo)

    @property
    def max_radius(self) -> float:
        return max(self.radlo, self.radhi)

    @property
    def kernel_params(self) -> np.ndarray:
        return np.array([self.axis_index, self.c1, self.c2, self.radlo, self.radhi, self.lo, self.hi, 0.0])

    def __repr__(self) -> str:
        return (
            f"Cone({self.axis!r}, {self.c1!r}, {self.c2!r}, {self.radlo!r}, {self.radhi!r}, {self.lo!r}, {self.hi!r})"
        )


class Sphere(Region):
    """Sphere of ``radius`` about ``(x, y, z)``."""

    kernel_code = SPHERE

    def __init__(self, x: float, y: float, z: float, radius: float):
        self.center = np.array([_finite("x", x), _finite("y", y), _finite("z", z)])
        self.radius = _finite("radius", radius)
        if not self.radius > 0:
            raise RegionError(f"Sphere: radius must be positive, got {self.radius:g}")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.center - self.radius, self.center + self.radius

    def contains(self, points: ArrayLike) -> np.ndarray:
        p = _as_points(points)
        d = p - self.center
        rr = self.radius * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        return np.einsum("ij,ij->i", d, d) <= rr * rr

    @property
    def kernel_params(self) -> np.ndarray:
        out = np.zeros(8)
        out[0:3] = self.center
        out[3] = self.radius
        return out

    def __repr__(self) -> str:
        x, y, z = self.center.tolist()
        return f"Sphere({x!r}, {y!r}, {z!r}, {self.radius!r})"
