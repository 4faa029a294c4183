"""Rotating regions (MRF): a frozen-rotor field that turns with its machine.

Holds :class:`MRF` (the configuration of one rotating region) and
:func:`check_mrfs`, the validation of a set of them against a field's grid,
done once when a :class:`~flowseq.force.DragForce` is built.

Inside an MRF region (a :class:`~flowseq.regions.Cylinder` or
:class:`~flowseq.regions.Cone`) the stored field is a snapshot of a rotating
machine at angle 0, rotating rigidly at ``angular_velocity`` about the
region's axis (positive direction +axis, right-hand rule).  For a particle
at ``x`` inside the region at time ``t``, with ``o`` a point on the axis and
``R(a)`` the rotation by angle ``a`` about it::

    x' = R(-w t) (x - o) + o
    u(x, t) = R(w t) u_field(x')                  velocity="absolute"
    u(x, t) = R(w t) u_field(x') + W x (x - o)    velocity="relative"

A density field is a scalar: only its sampling position is mapped.  The
arithmetic is done per particle by the fused kernels, from the rows built by
:func:`flowseq.kernels.mrf.mrf_row` (the one packing of an MRF).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from .errors import FlowseqWarning, RegionError
from .regions import Cone, Cylinder, Region

if TYPE_CHECKING:
    from .grid import Grid

__all__ = ["MRF", "check_mrfs"]

VelocityFrame = Literal["absolute", "relative"]
_FRAMES = ("absolute", "relative")

#: at most this many sample points per pair of regions in the overlap test
_MAX_OVERLAP_POINTS = 2_000_000


class MRF:
    """A rotating (multiple reference frame) region.

    Parameters
    ----------
    region : Cylinder or Cone
        The rotating region; its axis line (through ``c1, c2``) is the
        rotation axis.
    angular_velocity : float
        Angular velocity [rad/time] about +axis (right-hand rule); negative
        turns the other way.
    velocity : {"absolute", "relative"}
        Frame of the stored velocity: ``"absolute"`` (lab frame, as
        OpenFOAM's MRF writes it) or ``"relative"`` to the rotating frame
        (Fluent can export either); for ``"relative"`` the frame velocity
        ``W x (x - o)`` is added.

    Raises
    ------
    RegionError
        The region is not a Cylinder or a Cone, ``angular_velocity`` is not a
        finite number, or ``velocity`` is not one of the two frames.

    Notes
    -----
    With ``o`` on the axis, ``W = w e_axis`` and ``R(a)`` the rotation by
    ``a`` about the axis, a particle at ``x`` inside the region at time ``t``
    sees

    .. math::

        x' = R(-w t)(x - o) + o, \\qquad
        u(x, t) = R(w t)\\, u_{field}(x') \\;[+\\; W \\times (x - o)]

    (the bracket for ``velocity="relative"``).  Outside every MRF region the
    field is used as it is.

    Examples
    --------
    >>> import flowseq
    >>> flowseq.MRF(flowseq.Cylinder("z", 0.5, 0.5, 0.3, 0.0, 1.0), 2.0)
    MRF(Cylinder('z', 0.5, 0.5, 0.3, 0.0, 1.0), 2.0, velocity='absolute')
    """

    def __init__(self, region: Region, angular_velocity: float, velocity: VelocityFrame = "absolute"):
        if not isinstance(region, (Cylinder, Cone)):
            style = type(region).__name__.lower()
            raise RegionError(
                f"an MRF region must be a Cylinder or Cone (its axis is the rotation axis), got a {style}: {region!r}"
            )
        try:
            omega = float(angular_velocity)
        except (TypeError, ValueError):
            raise RegionError(f"MRF angular_velocity must be a number [rad/time], got {angular_velocity!r}") from None
        if not math.isfinite(omega):
            raise RegionError(f"MRF angular_velocity must be finite, got {angular_velocity!r}")
        if velocity not in _FRAMES:
            raise RegionError(f"MRF velocity must be one of {', '.join(map(repr, _FRAMES))}, got {velocity!r}")
        self.region = region
        self.angular_velocity = omega
        self.velocity = velocity

    def __repr__(self) -> str:
        return f"MRF({self.region!r}, {self.angular_velocity!r}, velocity={self.velocity!r})"


def _overlap_point(a: Region, b: Region, grid) -> np.ndarray | None:
    """A point inside both regions and the grid, sampled at about the grid's cell size; ``None`` if none."""
    alo, ahi = a.bounds
    blo, bhi = b.bounds
    lo = np.maximum(np.maximum(alo, blo), grid.lo)
    hi = np.minimum(np.minimum(ahi, bhi), grid.hi)
    if np.any(hi <= lo):  # bounding boxes disjoint or only touching
        return None
    n = np.maximum(np.ceil((hi - lo) / grid.spacing).astype(np.int64), 1)
    while math.prod(n.tolist()) > _MAX_OVERLAP_POINTS:
        n = np.maximum(n // 2, 1)
    axes = [lo[k] + (np.arange(n[k]) + 0.5) * (hi[k] - lo[k]) / n[k] for k in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    both = a.contains(pts) & b.contains(pts)
    return pts[np.argmax(both)] if both.any() else None


def check_mrfs(mrfs: Sequence[MRF], grid: Grid) -> None:
    """Validate MRF regions against a field's grid (once, when a DragForce is built).

    Parameters
    ----------
    mrfs : sequence of MRF
    grid : Grid
        The field's grid; for a window, its whole grid is used (a decomposed
        run's MRF regions are global).

    Raises
    ------
    RegionError
        Two regions overlap (tested on points at the grid's cell size within
        the intersection of their bounding boxes and the grid).

    Warns
    -----
    FlowseqWarning
        Part of a region lies outside the grid: particles there get no field,
        and particles whose rotated position falls there sample the nearest
        value on the grid.
    """
    grid = grid.root
    for i, a in enumerate(mrfs):
        for j in range(i + 1, len(mrfs)):
            at = _overlap_point(a.region, mrfs[j].region, grid)
            if at is not None:
                raise RegionError(
                    f"MRF regions {i} ({a.region!r}) and {j} ({mrfs[j].region!r}) overlap, e.g. at "
                    f"({at[0]:.6g}, {at[1]:.6g}, {at[2]:.6g}); give non-overlapping rotating regions"
                )
    for m in mrfs:
        lo, hi = m.region.bounds
        if not grid.contains_box(lo, hi):
            warnings.warn(
                f"part of the MRF region {m.region!r} lies outside the field's grid (region box "
                f"({', '.join(f'{v:.6g}' for v in lo)}) .. ({', '.join(f'{v:.6g}' for v in hi)}), grid "
                f"({', '.join(f'{v:.6g}' for v in grid.lo)}) .. ({', '.join(f'{v:.6g}' for v in grid.hi)})): "
                f"particles there get no field, and those whose rotated position falls there sample the "
                f"nearest value on the grid; extend the field to cover the rotating region",
                FlowseqWarning,
                stacklevel=4,
            )
