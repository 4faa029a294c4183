"""Windows: the part of a field's grid that covers a box, plus a halo.

A window is an axis-aligned box ``lo..hi``.  :func:`window_slices` finds the
cells of a grid that cover it, adds ``halo`` cells on every side (so that
trilinear sampling near the box edges still has both neighbours), clips to
the grid, and returns the sub-grid with the index slices into the full grid.
:func:`select_window` applies that to an in-memory dataset; the NetCDF/HDF5
frame sources (:mod:`flowseq.io.reader`) use the slices to read only the
hyperslab from disk.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from .errors import GridError
from .field import SPATIAL_DIMS, field_grid
from .grid import Grid

if TYPE_CHECKING:
    from .regions import Region

__all__ = ["parse_window", "window_slices", "select_window"]

#: a bound within this many cells of a cell face counts as on the face
_FACE_SNAP = 1e-9


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in v) + ")"


def parse_window(window: ArrayLike | Region) -> tuple[np.ndarray, np.ndarray]:
    """The corners ``(lo, hi)`` of a window given in any accepted form.

    Parameters
    ----------
    window : (lo, hi), 6 numbers, or region
        ``(lo, hi)`` with two 3-vectors [length]; or six numbers
        ``(xlo, xhi, ylo, yhi, zlo, zhi)`` in the order of ``Block`` and of
        ``--region``; or any object with a ``bounds`` attribute (a region),
        whose bounding box is used.

    Returns
    -------
    lo, hi : ndarray of 3 float64
    """
    if hasattr(window, "bounds"):
        lo, hi = window.bounds
    else:
        try:
            parts = list(window)
        except TypeError:
            parts = None
        if parts is not None and len(parts) == 6 and all(np.ndim(p) == 0 for p in parts):
            lo, hi = parts[0::2], parts[1::2]
        elif parts is not None and len(parts) == 2:
            lo, hi = parts
        else:
            raise GridError(
                f"window must be (lo, hi) with two 3-vectors, six numbers (xlo, xhi, ylo, yhi, zlo, zhi) "
                f"or a region; got {window!r}"
            )
    try:
        lo = np.asarray(lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise GridError(f"window corners must be numbers, got lo={lo!r} hi={hi!r}") from None
    if lo.shape != (3,) or hi.shape != (3,):
        raise GridError(f"window corners must be 3 numbers each, got lo={lo.tolist()} hi={hi.tolist()}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise GridError(f"window corners must be finite, got lo={lo.tolist()} hi={hi.tolist()}")
    return lo, hi


def _check_halo(halo) -> int:
    try:
        h = int(halo)
    except (TypeError, ValueError):
        raise GridError(f"halo must be a whole number of cells >= 0, got {halo!r}") from None
    if h != halo or h < 0:
        raise GridError(f"halo must be a whole number of cells >= 0, got {halo!r}")
    return h


def _snap(t: float) -> float:
    r = round(t)
    return float(r) if abs(t - r) <= _FACE_SNAP * max(1.0, abs(t)) else t


def window_slices(grid: Grid, lo: ArrayLike, hi: ArrayLike, halo: int = 1) -> tuple[Grid, tuple[slice, slice, slice]]:
    """The cells of ``grid`` covering the box ``lo..hi``, plus ``halo`` cells around it.

    Parameters
    ----------
    grid : Grid
        The full grid.
    lo, hi : 3 floats
        Corners of the window [length]; ``lo < hi`` on every axis.  Parts
        of the box outside the grid are clipped away.
    halo : int
        Extra cells added on every side (then clipped to the grid).

    Returns
    -------
    sub_grid : Grid
        The grid of the selected cells, a window that keeps the whole grid
        (:meth:`Grid.subgrid`: same origin and spacing, its index offset),
        so that it locates points bit for bit as the whole grid does; its
        ``lo``/``hi`` are the faces of the first and last selected cells.
        The whole grid itself when the window covers it.
    slices : (slice, slice, slice)
        Index ranges along x, y, z into the full grid (step 1).

    Raises
    ------
    GridError
        ``lo > hi`` or ``lo == hi`` along an axis (empty window), or a
        window that does not overlap the grid.

    Notes
    -----
    Along each axis with spacing ``h`` the covering cells are
    ``floor((lo - grid.lo)/h) .. ceil((hi - grid.lo)/h) - 1``; a bound
    within ``1e-9`` cells of a face counts as on the face, so a window
    whose bounds are cell faces selects exactly the cells between them.
    """
    lo, hi = parse_window((lo, hi))
    halo = _check_halo(halo)
    for k, ax in enumerate("xyz"):
        if lo[k] > hi[k]:
            raise GridError(
                f"window {ax}lo ({lo[k]:.6g}) is greater than {ax}hi ({hi[k]:.6g}) "
                f"(window lo {_fmt(lo)}, hi {_fmt(hi)}); give lo <= hi on every axis"
            )
        if lo[k] == hi[k]:
            raise GridError(
                f"window is empty along {ax}: {ax}lo = {ax}hi = {lo[k]:.6g} "
                f"(window lo {_fmt(lo)}, hi {_fmt(hi)}); a window needs hi > lo on every axis"
            )
    h = grid.spacing
    starts, stops = [], []
    for k, ax in enumerate("xyz"):
        n = grid.shape[k]
        t0 = _snap((lo[k] - grid.lo[k]) / h[k])
        t1 = _snap((hi[k] - grid.lo[k]) / h[k])
        if t1 <= 0 or t0 >= n:
            raise GridError(
                f"window lo {_fmt(lo)}, hi {_fmt(hi)} lies entirely outside the grid "
                f"lo {_fmt(grid.lo)}, hi {_fmt(grid.hi)} (no overlap along {ax})"
            )
        i0 = max(0, math.floor(t0) - halo)
        i1 = min(n, math.ceil(t1) + halo)
        starts.append(i0)
        stops.append(i1)
    sub = grid.subgrid(starts, stops)
    return sub, tuple(slice(int(a), int(b)) for a, b in zip(starts, stops))


def select_window(ds: xr.Dataset, window: ArrayLike | Region, halo: int = 1) -> xr.Dataset:
    """The part of a field dataset covering ``window``, plus ``halo`` cells.

    Parameters
    ----------
    ds : xr.Dataset
        A field (SPEC §2), steady or with a ``time`` dimension.
    window : (lo, hi), 6 numbers, or region
        See :func:`parse_window`.
    halo : int
        Cells added on every side of the covering cells.

    Returns
    -------
    xr.Dataset
        The selected cells, in memory, as contiguous arrays; coordinates are
        the centres of the sub-grid and the ``grid_*`` attributes record it.
    """
    grid = field_grid(ds)
    lo, hi = parse_window(window)
    sub, (sx, sy, sz) = window_slices(grid, lo, hi, halo)
    out = ds.isel(x=sx, y=sy, z=sz)
    for name in list(out.data_vars):
        var = out[name].variable
        if any(d in var.dims for d in SPATIAL_DIMS):
            out[name] = xr.Variable(var.dims, np.ascontiguousarray(var.values), var.attrs, encoding=var.encoding)
    cx, cy, cz = sub.centers()
    out = out.assign_coords(
        x=("x", cx, ds["x"].attrs if "x" in ds.coords else {}),
        y=("y", cy, ds["y"].attrs if "y" in ds.coords else {}),
        z=("z", cz, ds["z"].attrs if "z" in ds.coords else {}),
    )
    out.attrs.update(sub.to_attrs())
    return out
