"""The structured grid a field lives on.

A :class:`Grid` is an axis-aligned block ``lo..hi`` split into
``shape = (nx, ny, nz)`` equal cells.  The canonical cell order (files,
coordinate lists, flattening) is x outermost, then y, then z innermost: C
order of an array shaped ``(nx, ny, nz)``.

A *window* (:meth:`Grid.subgrid`) is a block of whole cells of a grid that
keeps its parent: the parent's origin and spacing and its own index offset.
It locates points exactly as the whole grid does (the one rule of
:mod:`flowseq.kernels.locate`), so a field on a window gives the same bits
as the whole field wherever the window holds the cells a value needs.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import FieldError, GridError

if TYPE_CHECKING:
    import xarray as xr

    from .regions import Region

__all__ = ["Grid", "DEFAULT_MAX_CELLS"]

#: the DEM command's limit on the number of cells
DEFAULT_MAX_CELLS = 8_000_000

#: slack when counting how many bins of a size fit in a length
_FIT_EPS = 1e-9

#: relative tolerance when recognising evenly spaced centres
_UNIFORM_RTOL = 1e-6

#: tolerance (relative to the spacing) between coordinates and the centres of a dataset's grid attributes
_COORD_RTOL = 1e-6


def _vec3(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise GridError(f"{name} must be a scalar or 3 numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise GridError(f"{name} must be finite, got {value!r}")
    return arr


#: the most printed-precision jitter tolerated, relative to the spacing
_PRINTED_RTOL = 1e-3


def _printed_decimals(c: np.ndarray) -> int | None:
    """The decimals the centres were printed with (``0.007812`` -> 6), or None when they look unrounded."""
    scale = max(1.0, float(np.max(np.abs(c))))
    for digits in range(16):
        if np.all(np.abs(c - np.round(c, digits)) <= 1e-9 * scale * 10.0**-digits):
            return digits
    return None


def spacing_tolerance(c: np.ndarray, h: float) -> float:
    """How far a step may be from the mean spacing: 1e-6 of it, or the jitter the printed decimals imply.

    Centres printed with ``d`` decimals are each off by up to half a unit of
    the last digit, so a step by up to one unit (``10**-d``); that much is
    tolerated when it is below ``_PRINTED_RTOL`` of the spacing.  A lattice
    really uneven beyond its printed precision is still refused.
    """
    tol = _UNIFORM_RTOL * abs(h)
    digits = _printed_decimals(c)
    if digits is not None:
        jitter = 1.0001 * 10.0**-digits
        if jitter <= _PRINTED_RTOL * abs(h):
            tol = max(tol, jitter)
    return tol


def _uniform_axis(name: str, centers: np.ndarray) -> float | None:
    """Spacing of evenly spaced, increasing centres; None for a single centre."""
    c = np.asarray(centers, dtype=np.float64)
    if c.ndim != 1 or c.size == 0:
        raise FieldError(f"coordinate {name!r} must be a non-empty 1-D array")
    if c.size == 1:
        return None
    d = np.diff(c)
    h = (c[-1] - c[0]) / (c.size - 1)
    if not h > 0 or np.any(np.abs(d - h) > spacing_tolerance(c, h)):
        raise FieldError(
            f"coordinate {name!r} is not evenly spaced and increasing "
            f"(steps from {d.min():g} to {d.max():g}); flowseq fields live on a regular grid"
        )
    return float(h)


class Grid:
    """An axis-aligned block ``lo..hi`` of ``shape`` equal cells.

    Parameters
    ----------
    lo, hi : 3 floats
        Corners of the block [length].
    shape : 3 ints
        Number of cells along x, y, z.
    """

    __slots__ = ("lo", "hi", "shape", "parent", "offset", "_geom")

    def __init__(self, lo: ArrayLike, hi: ArrayLike, shape: Sequence[int]) -> None:
        lo = _vec3("lo", lo)
        hi = _vec3("hi", hi)
        try:
            shp = tuple(operator.index(n) for n in shape)
        except TypeError:
            raise GridError(f"shape must be 3 whole numbers >= 1, got {shape!r}") from None
        if len(shp) != 3 or any(n < 1 for n in shp):
            raise GridError(f"shape must be 3 whole numbers >= 1, got {shape!r}")
        for k, ax in enumerate("xyz"):
            if not hi[k] > lo[k]:
                raise GridError(f"grid {ax}hi ({hi[k]:g}) must be greater than {ax}lo ({lo[k]:g})")
        lo.flags.writeable = False
        hi.flags.writeable = False
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "shape", shp)
        object.__setattr__(self, "parent", None)
        object.__setattr__(self, "offset", (0, 0, 0))
        object.__setattr__(self, "_geom", None)

    def __setattr__(self, name, value):
        raise AttributeError("Grid is immutable")

    def __reduce__(self):
        if self.parent is None:
            return (Grid, (self.lo, self.hi, self.shape))
        start = np.array(self.offset)
        return (_window_of, (self.parent, tuple(start), tuple(start + np.array(self.shape))))

    # -- windows -----------------------------------------------------------
    @property
    def root(self) -> Grid:
        """The whole grid: the parent of a window, the grid itself otherwise."""
        return self if self.parent is None else self.parent

    @property
    def is_window(self) -> bool:
        """Whether this grid is a window of a larger one (see :meth:`subgrid`)."""
        return self.parent is not None

    def subgrid(self, start: ArrayLike, stop: ArrayLike) -> Grid:
        """The cells ``start[a]..stop[a]-1`` of this grid as a window that keeps the whole grid.

        Parameters
        ----------
        start, stop : 3 ints
            Cell index ranges along x, y, z, in this grid's indices.

        Returns
        -------
        Grid
            The whole grid itself when the range covers it; otherwise a
            window whose ``parent`` is the whole grid and whose ``offset`` is
            its first cell's index in it.  Its ``lo``/``hi`` are the faces of
            the first and last cells, computed from the whole grid's origin
            and spacing (the whole grid's own faces where they coincide).
        """
        root = self.root
        a = np.array(self.offset) + np.asarray(start, dtype=np.int64)
        b = np.array(self.offset) + np.asarray(stop, dtype=np.int64)
        big = np.array(root.shape)
        if np.any(a < 0) or np.any(b > big) or np.any(b <= a):
            raise GridError(
                f"sub-grid cells {tuple(int(v) for v in start)}..{tuple(int(v) for v in stop)} do not lie "
                f"within the grid's {self.shape} cells"
            )
        if np.all(a == 0) and np.all(b == big):
            return root
        h = root.spacing
        lo = np.where(a == 0, root.lo, root.lo + a * h)
        hi = np.where(b == big, root.hi, root.lo + b * h)
        sub = Grid(lo, hi, tuple(int(v) for v in b - a))
        object.__setattr__(sub, "parent", root)
        object.__setattr__(sub, "offset", tuple(int(v) for v in a))
        return sub

    def kernel_geometry(self) -> tuple:
        """The grid as the kernels see it: ``(origin, spacing, root_shape, offset, shape, root_hi)``.

        See :mod:`flowseq.kernels.locate`: origin, spacing, shape and hi face
        of the whole grid, then this grid's offset in it and its own shape.
        """
        if self._geom is None:
            root = self.root
            geom = (
                tuple(float(v) for v in root.lo),
                tuple(float(v) for v in root.spacing),
                tuple(int(v) for v in root.shape),
                tuple(int(v) for v in self.offset),
                tuple(int(v) for v in self.shape),
                tuple(float(v) for v in root.hi),
            )
            object.__setattr__(self, "_geom", geom)
        return self._geom

    # -- construction ------------------------------------------------------
    @classmethod
    def from_bounds(cls, lo: ArrayLike, hi: ArrayLike, binsize: ArrayLike, max_cells: int = DEFAULT_MAX_CELLS) -> Grid:
        """Grid of ``lo..hi`` with bins of at least ``binsize`` (scalar or 3-vector).

        Per axis ``n = max(1, floor(L/b + 1e-9))``; the real spacing ``L/n``
        is the bin size rounded up so that a whole number of bins fits.
        """
        lo = _vec3("lo", lo)
        hi = _vec3("hi", hi)
        b = _vec3("binsize", binsize)
        if np.any(b <= 0):
            raise GridError(f"binsize must be positive, got {binsize!r}")
        length = hi - lo
        if np.any(length <= 0):
            raise GridError(f"grid bounds must have hi > lo on every axis, got lo={lo.tolist()} hi={hi.tolist()}")
        shape = tuple(max(1, math.floor(L / bb + _FIT_EPS)) for L, bb in zip(length, b))
        ncells = math.prod(shape)
        if ncells > max_cells:
            raise GridError(
                f"binsize {_fmt_vec(b)} gives {shape[0]} x {shape[1]} x {shape[2]} = {ncells} cells, "
                f"more than the limit of {max_cells}; use a binsize of at least "
                f"{_fmt_vec(_fitting_binsize(length, b, max_cells))}"
            )
        return cls(lo, hi, shape)

    @classmethod
    def from_region(cls, region: Region, binsize: ArrayLike, max_cells: int = DEFAULT_MAX_CELLS) -> Grid:
        """Grid over the bounding box of ``region`` (see :meth:`from_bounds`)."""
        lo, hi = region.bounds
        return cls.from_bounds(lo, hi, binsize, max_cells=max_cells)

    @classmethod
    def from_centers(cls, x: ArrayLike, y: ArrayLike, z: ArrayLike) -> Grid:
        """Grid whose cell centres are the given evenly spaced 1-D arrays.

        An axis with a single centre gets the smallest spacing of the other
        axes, or 1 where every axis has one cell.
        """
        axes = [np.asarray(c, dtype=np.float64).ravel() for c in (x, y, z)]
        h = [_uniform_axis(n, c) for n, c in zip("xyz", axes)]
        known = [v for v in h if v is not None]
        fill = min(known) if known else 1.0
        h = np.array([fill if v is None else v for v in h])
        lo = np.array([c[0] for c in axes]) - 0.5 * h
        hi = np.array([c[-1] for c in axes]) + 0.5 * h
        # centres read from text carry rounding: give the faces their shortest decimal
        # within 1e-9 of a cell (0.01 - 0.02/2 is 0, not 1.7e-18)
        lo = np.array([_snap(v, 1e-9 * hh) for v, hh in zip(lo, h)])
        hi = np.array([_snap(v, 1e-9 * hh) for v, hh in zip(hi, h)])
        return cls(lo, hi, tuple(c.size for c in axes))

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> Grid:
        """The grid of a field dataset: its ``grid_*`` attributes, else its coordinates."""
        attrs = ds.attrs
        if all(k in attrs for k in ("grid_lo", "grid_hi", "grid_shape")):
            try:
                grid = cls(attrs["grid_lo"], attrs["grid_hi"], np.asarray(attrs["grid_shape"]).tolist())
                grid = _window_from_attrs(grid, attrs)
            except GridError as exc:
                raise FieldError(f"dataset has invalid grid attributes: {exc}") from None
            centres, h = grid.centers(), grid.spacing
            for k, ax in enumerate("xyz"):
                if ax in ds.coords and ds.sizes.get(ax) != grid.shape[k]:
                    raise FieldError(
                        f"dataset attribute grid_shape says {grid.shape[k]} cells along {ax} "
                        f"but the {ax} coordinate has {ds.sizes.get(ax)}"
                    )
                if ax in ds.coords:
                    c = np.asarray(ds[ax].values, dtype=np.float64)
                    off = np.abs(c - centres[k])
                    if np.any(off > _COORD_RTOL * h[k]):
                        j = int(np.argmax(off))
                        raise FieldError(
                            f"coordinate {ax}[{j}] = {c[j]:.9g} but the dataset's grid attributes "
                            f"(grid_lo/grid_hi/grid_shape) put that cell centre at {centres[k][j]:.9g}; "
                            "after moving or slicing the coordinates drop the grid_* attributes "
                            "(ds.attrs.pop(...)) so the grid is inferred from them"
                        )
            return grid
        missing = [ax for ax in "xyz" if ax not in ds.coords]
        if missing:
            raise FieldError(
                f"dataset has no grid attributes and no coordinate(s) {', '.join(missing)}; "
                "a field needs x, y, z cell-centre coordinates"
            )
        return cls.from_centers(ds["x"].values, ds["y"].values, ds["z"].values)

    # -- geometry ----------------------------------------------------------
    @property
    def spacing(self) -> np.ndarray:
        """Cell size along x, y, z (a window's is its parent's, bit for bit)."""
        if self.parent is not None:
            return self.parent.spacing
        return (self.hi - self.lo) / np.array(self.shape)

    @property
    def ncells(self) -> int:
        return math.prod(self.shape)

    def centers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell-centre coordinates along x, y, z: ``lo + (k + 0.5) * spacing`` (a window's are its parent's)."""
        root = self.root
        h = root.spacing
        return tuple(
            root.lo[a] + (np.arange(off, off + n) + 0.5) * h[a]
            for a, (off, n) in enumerate(zip(self.offset, self.shape))
        )

    def center_points(self) -> np.ndarray:
        """All cell centres as an ``(ncells, 3)`` array in canonical order."""
        x, y, z = self.centers()
        pts = np.empty(self.shape + (3,))
        pts[..., 0] = x[:, None, None]
        pts[..., 1] = y[None, :, None]
        pts[..., 2] = z[None, None, :]
        return pts.reshape(-1, 3)

    def bin_indices(self, points: ArrayLike) -> np.ndarray:
        """``(N, 3)`` integer bin of each point, ``-1`` on every axis for a point outside.

        The bin is ``floor((p - lo) / spacing)``; a point on the ``hi`` face
        belongs to the last bin.
        """
        from .kernels.locate import bin_points

        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        idx = np.empty(p.shape, dtype=np.int64)
        bin_points(p, self.kernel_geometry(), idx)
        return idx

    def flat_indices(self, points: ArrayLike) -> np.ndarray:
        """Canonical flat cell index of each point, ``-1`` for a point outside."""
        idx = self.bin_indices(points)
        nx, ny, nz = self.shape
        flat = (idx[:, 0] * ny + idx[:, 1]) * nz + idx[:, 2]
        flat[idx[:, 0] < 0] = -1
        return flat

    def cell_center(self, flat_index: int) -> np.ndarray:
        """Centre of the cell with the given canonical flat index."""
        ijk = np.array(np.unravel_index(int(flat_index), self.shape)) + np.array(self.offset)
        return self.root.lo + (ijk + 0.5) * self.spacing

    def contains_box(self, lo: ArrayLike, hi: ArrayLike) -> bool:
        """Whether the box ``lo..hi`` lies within the grid (with rounding slack)."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        tol = 1e-9 * np.maximum(np.abs(self.hi - self.lo), 1.0)
        return bool(np.all(lo >= self.lo - tol) and np.all(hi <= self.hi + tol))

    # -- attributes --------------------------------------------------------
    def to_attrs(self) -> dict:
        """The dataset attributes that record this grid exactly (a window's parent and offset too)."""
        attrs = {
            "grid_lo": self.lo.astype(np.float64).copy(),
            "grid_hi": self.hi.astype(np.float64).copy(),
            "grid_shape": np.array(self.shape, dtype=np.int64),
        }
        if self.parent is not None:
            attrs["grid_parent_lo"] = self.parent.lo.astype(np.float64).copy()
            attrs["grid_parent_hi"] = self.parent.hi.astype(np.float64).copy()
            attrs["grid_parent_shape"] = np.array(self.parent.shape, dtype=np.int64)
            attrs["grid_offset"] = np.array(self.offset, dtype=np.int64)
        return attrs

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Grid):
            return NotImplemented
        return (
            self.shape == other.shape
            and np.array_equal(self.lo, other.lo)
            and np.array_equal(self.hi, other.hi)
            and self.offset == other.offset
            and self.parent == other.parent
        )

    def __hash__(self) -> int:
        return hash((self.shape, tuple(self.lo), tuple(self.hi), self.offset))

    def isclose(self, other: Grid, rtol: float = 1e-9) -> bool:
        """Same shape, and corners equal to a relative tolerance of the extent."""
        if self.shape != other.shape:
            return False
        ext = np.maximum(np.abs(self.hi - self.lo), 1e-300)
        return bool(
            np.all(np.abs(self.lo - other.lo) <= rtol * ext) and np.all(np.abs(self.hi - other.hi) <= rtol * ext)
        )

    def __repr__(self) -> str:
        if self.parent is not None:
            return (
                f"Grid(lo={self.lo.tolist()}, hi={self.hi.tolist()}, shape={self.shape}, "
                f"window at offset {self.offset} of {self.parent!r})"
            )
        return f"Grid(lo={self.lo.tolist()}, hi={self.hi.tolist()}, shape={self.shape})"

    def describe(self) -> str:
        """One line for humans: bounds, shape, spacing."""
        h = self.spacing
        return (
            f"{self.shape[0]} x {self.shape[1]} x {self.shape[2]} cells ({self.ncells}), "
            f"lo ({_fmt_vec(self.lo)}), hi ({_fmt_vec(self.hi)}), spacing ({_fmt_vec(h)})"
            + (
                f", a window at cell offset {self.offset} of {self.parent.shape} cells"
                if self.parent is not None
                else ""
            )
        )


_PARENT_ATTRS = ("grid_parent_lo", "grid_parent_hi", "grid_parent_shape", "grid_offset")


def _window_from_attrs(grid: Grid, attrs) -> Grid:
    """``grid`` as the window its ``grid_parent_*``/``grid_offset`` attributes describe (itself without them)."""
    if not all(k in attrs for k in _PARENT_ATTRS):
        return grid
    parent = Grid(attrs["grid_parent_lo"], attrs["grid_parent_hi"], np.asarray(attrs["grid_parent_shape"]).tolist())
    start = np.asarray(attrs["grid_offset"], dtype=np.int64).reshape(-1)
    if start.shape != (3,):
        raise GridError(f"grid_offset must be 3 whole numbers, got {attrs['grid_offset']!r}")
    window = parent.subgrid(start, start + np.array(grid.shape))
    if not window.isclose(grid):
        raise GridError(
            f"grid_lo/grid_hi ({grid.lo.tolist()} .. {grid.hi.tolist()}) are not the faces of cells "
            f"{start.tolist()} + {grid.shape} of the parent grid {parent!r}"
        )
    return window


def _window_of(parent: Grid, start, stop) -> Grid:
    return parent.subgrid(start, stop)


def _snap(value: float, tol: float) -> float:
    """The number with the fewest decimals within ``tol`` of ``value``."""
    for decimals in range(0, 18):
        cand = round(value, decimals)
        if abs(cand - value) <= tol:
            return float(cand)
    return float(value)


def _fmt_vec(v: Sequence[float]) -> str:
    v = np.asarray(v, dtype=float)
    if np.all(v == v[0]):
        return f"{v[0]:.6g}"
    return " ".join(f"{x:.6g}" for x in v)


def _round_up_3(x: float) -> float:
    """``x`` rounded up to three significant digits."""
    step = 10.0 ** (math.floor(math.log10(x)) - 2)
    return float(f"{math.ceil(x / step * (1 - 1e-12)) * step:.3g}")


def _fitting_binsize(length: np.ndarray, b: np.ndarray, max_cells: int) -> np.ndarray:
    """A bin size proportional to ``b`` (3 significant digits) that gives <= max_cells cells."""
    n = np.maximum(1, np.floor(length / b + _FIT_EPS))
    scale = (math.prod(n) / max_cells) ** (1.0 / 3.0)
    while True:
        cand = np.array([_round_up_3(x) for x in b * scale])
        if math.prod(np.maximum(1, np.floor(length / cand + _FIT_EPS))) <= max_cells:
            return cand
        scale *= 1.01
