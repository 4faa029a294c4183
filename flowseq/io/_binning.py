"""Putting the points of a text/CSV file into the bins of a :class:`~flowseq.grid.Grid`.

Shared by :mod:`flowseq.io.text` and :mod:`flowseq.io.csv_`.  Batches of parsed
rows (``x y z v0 v1 ...``, from :class:`~flowseq.io._parse.RowReader`) are
scattered straight into preallocated per-variable arrays, with one small
per-cell counter, so reading needs the result plus one batch of memory:

* :class:`ExactBinner` — each point sets the bin that contains it; a point
  outside the grid, a bin set twice and (at the end) a bin never set are
  errors that name the file, the line(s), the point and the bin.
* :class:`MeanBinner` — each bin gets the mean of its points; points outside
  the grid are counted and skipped; empty bins are then filled from their
  face neighbours by :func:`fill_from_neighbours`.
* :func:`infer_lattice` — the grid whose cell centres are the points.

The bin of a point is the one rule of :mod:`flowseq.kernels.locate`, as in
:meth:`Grid.bin_indices`; the kernels are in :mod:`flowseq.kernels.binning`.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from ..errors import FieldError, FieldFileError, FlowseqWarning
from ..grid import Grid, spacing_tolerance
from ..kernels import binning as _kb

__all__ = [
    "ExactBinner",
    "MeanBinner",
    "LatticeCollector",
    "InferHint",
    "fill_from_neighbours",
    "infer_lattice",
    "run",
    "user_stacklevel",
]


# -- helpers -------------------------------------------------------------------


def user_stacklevel() -> int:
    """``stacklevel`` for :func:`warnings.warn` that points at the first frame outside flowseq."""
    import sys

    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    level = 1
    frame = sys._getframe(1)
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(pkg + os.sep):
        frame = frame.f_back
        level += 1
    return level


def _fmt_point(p) -> str:
    return "(" + ", ".join(f"{float(v):.9g}" for v in p) + ")"


def _grid_args(grid: Grid) -> tuple:
    return (grid.kernel_geometry(),)


def fill_from_neighbours(values: np.ndarray, defined: np.ndarray, shape: Sequence[int]) -> int:
    """Fill the undefined cells of ``values`` in passes from their face neighbours.

    Parameters
    ----------
    values : ndarray, shape (ncells, k)
        Cell values in canonical order, modified in place.
    defined : ndarray of bool, shape (ncells,)
        Which cells hold a value.  At least one must.
    shape : 3 ints
        ``(nx, ny, nz)``.

    Returns
    -------
    int
        The number of passes.

    Notes
    -----
    Each pass sets every undefined cell that has at least one face neighbour
    (of the six) defined *before that pass* to the mean of those neighbours;
    passes repeat until every cell is set.  A row of five cells holding
    ``0 . . . 8`` becomes ``0 0 4 8 8``.
    """
    nx, ny, nz = (int(n) for n in shape)
    out = values.reshape(nx * ny * nz, -1)
    return int(_kb.fill_passes(out, np.ascontiguousarray(defined, dtype=np.uint8).ravel(), nx, ny, nz))


# -- binners -------------------------------------------------------------------


class _Binner:
    """Common part: the per-variable output arrays ``(ncells, ncomp)``."""

    def __init__(self, grid: Grid, layout: Sequence[tuple[str, int, int]], path: str | os.PathLike) -> None:
        self.grid = grid
        self.path = path
        #: (name, first value column, number of components)
        self.layout = list(layout)
        self.args = _grid_args(grid)
        self.flat = np.empty(0, dtype=np.int64)
        self.npoints = 0

    def _flat(self, n: int) -> np.ndarray:
        if self.flat.size < n:
            self.flat = np.empty(max(n, 1), dtype=np.int64)
        return self.flat

    def arrays(self) -> dict[str, np.ndarray]:
        """Each variable as ``(nx, ny, nz)`` or ``(nx, ny, nz, 3)``."""
        out = {}
        for (name, _, k), arr in zip(self.layout, self.out):
            out[name] = arr.reshape(self.grid.shape + ((k,) if k > 1 else ()))
        return out

    def _bin_text(self, flat: int) -> str:
        ijk = tuple(int(v) for v in np.unravel_index(int(flat), self.grid.shape))
        return f"cell {ijk} centred at {_fmt_point(self.grid.cell_center(flat))}"


class ExactBinner(_Binner):
    """Exact mode: every bin receives exactly one point.

    Parameters
    ----------
    grid : Grid
    layout : sequence of (name, column, ncomp)
        Where each variable's values are among the value columns (column 0
        is the first column after ``x y z``).
    path : path
        The file, for messages.
    rescan : callable, optional
        ``rescan()`` iterates the file's batches again from the start; used
        only to name the first line of a bin that was set twice.
    """

    def __init__(
        self,
        grid: Grid,
        layout: Sequence[tuple[str, int, int]],
        path: str | os.PathLike,
        rescan: Callable[[], Iterable[tuple[np.ndarray, np.ndarray]]] | None = None,
    ) -> None:
        super().__init__(grid, layout, path)
        ncells = grid.ncells
        self.out = [np.empty((ncells, k)) for _, _, k in self.layout]
        self.counts = np.zeros(ncells, dtype=np.uint8)
        self.rescan = rescan

    def add(self, vals: np.ndarray, lines: np.ndarray) -> None:
        n = vals.shape[0]
        flat = self._flat(n)
        status, r = _kb.bin_exact(vals, n, *self.args, self.counts, flat)
        if status == 1:
            g = self.grid
            raise FieldFileError(
                f"point {_fmt_point(vals[r, :3])} lies outside the grid, which spans "
                f"{_fmt_point(g.lo)} to {_fmt_point(g.hi)}; in exact mode every point must fall in a cell: "
                "check region/binsize, or pass interpolate=True to skip points outside",
                self.path,
                int(lines[r]),
            )
        if status == 2:
            f = _cell_of_py(self.grid, vals[r, :3])
            first = self._first_line_in(f)
            by = f"line {first}" if first is not None else "an earlier line"
            raise FieldFileError(
                f"point {_fmt_point(vals[r, :3])} falls in {self._bin_text(f)}, which {by} already set; "
                "in exact mode each cell takes exactly one point: "
                "check that binsize is not coarser than the point spacing, or pass interpolate=True to average",
                self.path,
                int(lines[r]),
            )
        for (_, col0, _), out in zip(self.layout, self.out):
            _kb.scatter(vals, n, flat, 3 + col0, out)
        self.npoints += n

    def _first_line_in(self, flat: int) -> int | None:
        if self.rescan is None:
            return None
        for vals, lines in self.rescan():
            r = _kb.find_row_in_bin(vals, vals.shape[0], *self.args, flat)
            if r >= 0:
                return int(lines[r])
        return None

    def finish(self) -> dict[str, np.ndarray]:
        empty = np.flatnonzero(self.counts == 0)
        if empty.size:
            g = self.grid
            if self.npoints == 0:
                raise FieldFileError(
                    f"the file has no data lines after the header; the grid needs {g.ncells} points, one per cell",
                    self.path,
                )
            more = f" ({empty.size} of {g.ncells} cells received no point)" if empty.size > 1 else ""
            raise FieldFileError(
                f"{self._bin_text(empty[0])} received no point{more}; in exact mode every cell needs exactly one "
                f"line ({g.ncells} cells, {self.npoints} points read): check region/binsize, or pass "
                "interpolate=True to fill empty cells from their neighbours",
                self.path,
            )
        return self.arrays()


def _cell_of_py(grid: Grid, p) -> int:
    return int(grid.flat_indices(np.asarray(p, dtype=np.float64)[None, :])[0])


class MeanBinner(_Binner):
    """Interpolate mode: bin means, then empty bins filled from their neighbours."""

    def __init__(self, grid: Grid, layout: Sequence[tuple[str, int, int]], path: str | os.PathLike) -> None:
        super().__init__(grid, layout, path)
        ncells = grid.ncells
        self.out = [np.zeros((ncells, k)) for _, _, k in self.layout]
        self.counts = np.zeros(ncells, dtype=np.uint32)
        self.outside = 0
        self.data_lo = np.full(3, np.inf)
        self.data_hi = np.full(3, -np.inf)

    def add(self, vals: np.ndarray, lines: np.ndarray) -> None:
        n = vals.shape[0]
        flat = self._flat(n)
        out = _kb.bin_count(vals, n, *self.args, self.counts, flat)
        if out:
            self.data_lo = np.minimum(self.data_lo, vals[:, :3].min(axis=0))
            self.data_hi = np.maximum(self.data_hi, vals[:, :3].max(axis=0))
        self.outside += int(out)
        for (_, col0, _), arr in zip(self.layout, self.out):
            _kb.scatter_add(vals, n, flat, 3 + col0, arr)
        self.npoints += n

    def finish(self) -> dict[str, np.ndarray]:
        g = self.grid
        inside = self.npoints - self.outside
        if inside == 0:
            if self.npoints == 0:
                raise FieldFileError("the file has no data lines after the header", self.path)
            raise FieldFileError(
                f"none of the {self.npoints} points lies inside the grid ({_fmt_point(g.lo)} to {_fmt_point(g.hi)}); "
                f"the points span {_fmt_point(self.data_lo)} to {_fmt_point(self.data_hi)}: check region/binsize",
                self.path,
            )
        if self.outside:
            warnings.warn(
                f"{self.path}: {self.outside} of {self.npoints} points lie outside the grid "
                f"({_fmt_point(g.lo)} to {_fmt_point(g.hi)}) and were skipped",
                FlowseqWarning,
                stacklevel=user_stacklevel(),
            )
        defined = (self.counts > 0).view(np.uint8)
        for arr in self.out:
            _kb.divide(arr, self.counts)
            if inside and not defined.all():
                _kb.fill_passes(arr, defined, *g.shape)
        return self.arrays()


# -- lattice inference -----------------------------------------------------------


class LatticeCollector:
    """Collect the distinct coordinate values of the points, batch by batch."""

    def __init__(self):
        self.parts: list[list[np.ndarray]] = [[], [], []]
        self.sizes = [0, 0, 0]
        self.uniq = [np.empty(0), np.empty(0), np.empty(0)]
        self.npoints = 0

    def add(self, vals: np.ndarray, lines: np.ndarray) -> None:
        self.npoints += vals.shape[0]
        for a in range(3):
            u = np.unique(vals[:, a])
            self.parts[a].append(u)
            self.sizes[a] += u.size
            if self.sizes[a] > 4 * self.uniq[a].size + 200_000:
                self._compact(a)

    def _compact(self, a: int) -> None:
        self.uniq[a] = np.unique(np.concatenate([self.uniq[a], *self.parts[a]]))
        self.parts[a] = []
        self.sizes[a] = 0

    def finish(self) -> dict:
        return {}

    def values(self) -> list[np.ndarray]:
        for a in range(3):
            self._compact(a)
        return self.uniq


def _merge_close(u: np.ndarray) -> np.ndarray:
    """Merge sorted distinct values closer than 1e-6 of their range (print rounding)."""
    if u.size < 2:
        return u
    tol = 1e-6 * (u[-1] - u[0])
    gap = np.diff(u) > tol
    starts = np.concatenate([[0], np.flatnonzero(gap) + 1])
    sums = np.add.reduceat(u, starts)
    counts = np.diff(np.concatenate([starts, [u.size]]))
    return sums / counts


_INFER_HINT = (
    "grid='infer' needs points that are the centres of a regular lattice; "
    "otherwise give region= and binsize= (with interpolate=True, or regular_mesh=False for scattered points)"
)


def infer_lattice(collector: LatticeCollector, path: str | os.PathLike, *, complete: bool = True) -> Grid:
    """The grid whose cell centres are the distinct coordinates of the points.

    With ``complete`` the lattice must have as many nodes as there are
    points (each present once is checked when the points are binned).
    """
    axes = [_merge_close(u) for u in collector.values()]
    n = collector.npoints
    if n == 0:
        raise FieldFileError("the file has no data lines after the header; cannot infer a grid", path)
    for name, c in zip("xyz", axes):
        if c.size > 1:
            d = np.diff(c)
            h = (c[-1] - c[0]) / (c.size - 1)
            if np.any(np.abs(d - h) > spacing_tolerance(c, h)):  # the grid's rule (printed precision)
                raise FieldFileError(
                    f"the {c.size} distinct {name} coordinates of the points are not evenly spaced "
                    f"(steps from {d.min():.6g} to {d.max():.6g}); {_INFER_HINT}",
                    path,
                )
    nodes = math.prod(c.size for c in axes)
    if complete and nodes != n:
        shape = " x ".join(str(c.size) for c in axes)
        raise FieldFileError(
            f"the points have {shape} distinct x, y, z coordinates, a lattice of {nodes} cells, "
            f"but the file has {n} points; {_INFER_HINT}",
            path,
        )
    try:
        return Grid.from_centers(*axes)
    except (FieldError, ValueError) as exc:
        raise FieldFileError(f"cannot infer a grid: {exc}; {_INFER_HINT}", path) from None


class InferHint:
    """Wrap a binner so that its errors (not the parser's) say the grid was inferred."""

    def __init__(self, sink: ExactBinner | MeanBinner) -> None:
        self.sink = sink

    def _wrap(self, exc: FieldFileError) -> FieldFileError:
        new = FieldFileError(f"{exc} (while reading with grid='infer': {_INFER_HINT})")
        new.path, new.line = exc.path, exc.line
        return new

    def add(self, vals: np.ndarray, lines: np.ndarray) -> None:
        try:
            self.sink.add(vals, lines)
        except FieldFileError as exc:
            raise self._wrap(exc) from None

    def finish(self) -> dict[str, np.ndarray]:
        try:
            return self.sink.finish()
        except FieldFileError as exc:
            raise self._wrap(exc) from None


def run(
    batches: Iterable[tuple[np.ndarray, np.ndarray]], sink: ExactBinner | MeanBinner | InferHint | LatticeCollector
) -> dict[str, np.ndarray]:
    """Feed every batch to ``sink`` and return its arrays (the reader is closed even on error)."""
    it = iter(batches)
    try:
        for vals, lines in it:
            sink.add(vals, lines)
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    return sink.finish()
