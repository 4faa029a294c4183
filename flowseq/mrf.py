"""Rotating regions (MRF): a frozen-rotor field that turns with its machine.

Inside an :class:`MRF` region (a :class:`~flowseq.regions.Cylinder` or
:class:`~flowseq.regions.Cone`) the stored field is a snapshot of a rotating
machine at angle 0, rotating rigidly at ``angular_velocity`` about the
region's axis (positive direction +axis, right-hand rule).  For a particle
at ``x`` inside the region at time ``t``, with ``o`` a point on the axis and
``R(a)`` the rotation by angle ``a`` about it::

    x' = R(-w t) (x - o) + o
    u(x, t) = R(w t) u_field(x')            velocity="absolute"
    u(x, t) = R(w t) u_field(x') + W x (x - o)   velocity="relative"

A density field is a scalar: only its sampling position is mapped.

The fused drag kernel evaluates this per particle from :func:`pack_mrf`; the
numpy functions here are the readable reference and serve the tests.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np

from .errors import FlowseqWarning, RegionError
from .regions import Cone, Cylinder, Region

__all__ = ["MRF", "pack_mrf", "as_mrf_list", "MRF_ROW"]

VelocityFrame = Literal["absolute", "relative"]
_FRAMES = ("absolute", "relative")

#: length of one packed MRF row: region code, 8 region params, axis,
#: origin (3), angular velocity, relative flag, spare
MRF_ROW = 16


class MRF:
    """A rotating (multiple reference frame) region.

    Parameters
    ----------
    region : Cylinder or Cone
        The rotating region; its axis line is the rotation axis.
    angular_velocity : float
        Angular velocity [rad/time] about +axis (right-hand rule); negative
        turns the other way.
    velocity : {"absolute", "relative"}
        Frame of the stored velocity: ``"absolute"`` (lab frame, as OpenFOAM's
        MRF writes it) or ``"relative"`` to the rotating frame (Fluent can
        export either); for ``"relative"`` the frame velocity ``W x (x - o)``
        is added.
    """

    def __init__(self, region: Region, angular_velocity: float, velocity: VelocityFrame = "absolute"):
        if not isinstance(region, (Cylinder, Cone)):
            style = type(region).__name__.lower()
            raise RegionError(f"an MRF region must be a cylinder or a cone, got a {style} ({region!r})")
        try:
            omega = float(angular_velocity)
        except (TypeError, ValueError):
            raise RegionError(f"MRF angular_velocity must be a number, got {angular_velocity!r}") from None
        if not math.isfinite(omega):
            raise RegionError(f"MRF angular_velocity must be finite, got {angular_velocity!r}")
        if velocity not in _FRAMES:
            raise RegionError(f"MRF velocity must be one of {', '.join(map(repr, _FRAMES))}, got {velocity!r}")
        self.region = region
        self.angular_velocity = omega
        self.velocity = velocity

    @property
    def origin(self) -> np.ndarray:
        return self.region.origin

    @property
    def axis_index(self) -> int:
        return self.region.axis_index

    def __repr__(self) -> str:
        return f"MRF({self.region!r}, {self.angular_velocity!r}, velocity={self.velocity!r})"

    # -- numpy reference ---------------------------------------------------
    def rotate(self, vectors: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
        """Rotate ``(N, 3)`` vectors by ``angle`` about +axis (right-hand rule)."""
        v = np.asarray(vectors, dtype=np.float64)
        k = self.axis_index
        p, q = (k + 1) % 3, (k + 2) % 3
        c, s = np.cos(angle), np.sin(angle)
        out = v.copy()
        out[:, p] = c * v[:, p] - s * v[:, q]
        out[:, q] = s * v[:, p] + c * v[:, q]
        return out

    def map_positions(self, points: np.ndarray, time: float) -> np.ndarray:
        """``x' = R(-w t)(x - o) + o`` for the points inside the region; others unchanged."""
        x = np.asarray(points, dtype=np.float64)
        inside = self.region.contains(x)
        out = x.copy()
        o = self.origin
        out[inside] = self.rotate(x[inside] - o, -self.angular_velocity * time) + o
        return out

    def frame_velocity(self, points: np.ndarray) -> np.ndarray:
        """``W x (x - o)``, the velocity of the rotating frame at ``points``."""
        d = np.asarray(points, dtype=np.float64) - self.origin
        k = self.axis_index
        p, q = (k + 1) % 3, (k + 2) % 3
        w = self.angular_velocity
        out = np.zeros_like(d)
        out[:, p] = -w * d[:, q]
        out[:, q] = w * d[:, p]
        return out

    def lab_velocity(self, points: np.ndarray, sampled: np.ndarray, time: float) -> np.ndarray:
        """Lab-frame velocity from the field sampled at the mapped positions."""
        x = np.asarray(points, dtype=np.float64)
        inside = self.region.contains(x)
        out = np.array(sampled, dtype=np.float64, copy=True)
        u = self.rotate(out[inside], self.angular_velocity * time)
        if self.velocity == "relative":
            u = u + self.frame_velocity(x[inside])
        out[inside] = u
        return out

    # -- kernel packing ----------------------------------------------------
    def packed(self) -> np.ndarray:
        row = np.zeros(MRF_ROW)
        row[0] = self.region.kernel_code
        row[1:9] = self.region.kernel_params
        row[9] = self.axis_index
        row[10:13] = self.origin
        row[13] = self.angular_velocity
        row[14] = 1.0 if self.velocity == "relative" else 0.0
        return row


def as_mrf_list(mrf) -> list[MRF]:
    """``None``, one MRF or a sequence of them, as a list (type-checked)."""
    if mrf is None:
        return []
    items = [mrf] if isinstance(mrf, MRF) else list(mrf) if isinstance(mrf, Sequence) else None
    if items is None or not all(isinstance(m, MRF) for m in items):
        raise RegionError(f"mrf must be an MRF, a list of MRF, or None; got {mrf!r}")
    return items


def pack_mrf(mrfs: Sequence[MRF]) -> np.ndarray:
    """The ``(M, MRF_ROW)`` float64 table the kernels read (``M = 0`` for none)."""
    if not mrfs:
        return np.zeros((0, MRF_ROW))
    return np.ascontiguousarray(np.stack([m.packed() for m in mrfs]))


def check_mrfs(mrfs: Sequence[MRF], grid) -> None:
    """Validate MRF regions against a field grid.

    Regions must not overlap (tested on the grid's cell centres); a region
    reaching beyond the grid is allowed but warned about, since particles
    there see no field.
    """
    if not mrfs:
        return
    pts = grid.center_points() if grid.ncells <= 2_000_000 else None
    if pts is not None and len(mrfs) > 1:
        count = np.zeros(len(pts), dtype=np.int64)
        for m in mrfs:
            count += m.region.contains(pts)
        if np.any(count > 1):
            at = pts[np.argmax(count > 1)]
            raise RegionError(
                f"MRF regions overlap (e.g. at ({at[0]:.6g}, {at[1]:.6g}, {at[2]:.6g})); "
                "give non-overlapping rotating regions"
            )
    for m in mrfs:
        lo, hi = m.region.bounds
        if not grid.contains_box(lo, hi):
            warnings.warn(
                f"part of the MRF region {m.region!r} lies outside the field's grid "
                f"(lo {grid.lo.tolist()}, hi {grid.hi.tolist()}); particles there get no field",
                FlowseqWarning,
                stacklevel=3,
            )
