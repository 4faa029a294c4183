"""Scattered points (the cells or nodes of a CFD mesh) onto a flowseq :class:`~flowseq.grid.Grid`.

A :class:`PointMap` is built **once** per mesh, from the points and the grid;
mapping a frame's values is then one sparse matrix product
(:func:`flowseq.kernels.sparse.csr_apply`; plus, for ``"bin"``, the
neighbour fill of empty bins).  Three methods:

- ``"linear"`` (default): barycentric interpolation in the Delaunay
  triangulation of the points (:class:`scipy.spatial.Delaunay`).  A field
  linear in x, y, z is reproduced exactly inside the points' convex hull.
- ``"nearest"``: the value of the nearest point (:class:`scipy.spatial.cKDTree`).
- ``"bin"``: the mean of the points inside each grid cell, empty cells filled
  from their face neighbours (the DEM engine's ``regular_mesh no``, the rule
  of :func:`flowseq.io._binning.fill_from_neighbours`).

Grid cell centres outside the points' convex hull (``"linear"``) take the
nearest point's value and a :class:`~flowseq.errors.FlowseqWarning` says how
many did, or ``outside="error"`` refuses them.

Planar cases: an axis along which the points do not spread (a mesh one cell
thick, as OpenFOAM writes 2-D cases) or along which the grid has a single
cell is left out, and the mapping is made in the plane (or line) of the
other axes; coincident points (after leaving an axis out) are averaged.
"""

from __future__ import annotations

import warnings
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..errors import FieldError, FlowseqWarning, check_option
from ..grid import Grid
from ..kernels.sparse import csr_apply, index_dtype
from ._binning import fill_from_neighbours, user_stacklevel

__all__ = ["Mapping", "Outside", "MAPPINGS", "PointMap", "FLAT_RTOL"]

#: how scattered points are mapped onto the grid
Mapping = Literal["linear", "nearest", "bin"]
MAPPINGS: tuple[str, ...] = ("linear", "nearest", "bin")
#: what a grid cell outside the points' convex hull gets: the nearest point's value (warned), or an error
Outside = Literal["nearest", "error"]

#: an axis along which the points spread less than this fraction of their largest extent is flat
FLAT_RTOL = 1e-9


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(v):.6g}" for v in p) + ")"


def _transforms(tri, pts: np.ndarray) -> np.ndarray:
    """scipy's ``Delaunay.transform`` layout, computed in one vectorised pass (NaN for a degenerate simplex).

    ``out[s, :d, :]`` inverts the matrix whose columns are ``v_i - v_d``;
    ``out[s, d, :]`` is ``v_d``.
    """
    x = pts[tri.simplices]  # (ns, d+1, d)
    d = x.shape[2]
    a = np.swapaxes(x[:, :d, :] - x[:, d : d + 1, :], 1, 2)  # columns v_i - v_d
    out = np.empty((len(x), d + 1, d))
    out[:, d, :] = x[:, d, :]
    if d == 2:
        det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
        adj = np.stack([a[:, 1, 1], -a[:, 0, 1], -a[:, 1, 0], a[:, 0, 0]], axis=1).reshape(-1, 2, 2)
    else:
        c0, c1, c2 = a[:, :, 0], a[:, :, 1], a[:, :, 2]
        # rows of the adjugate are the cross products of the columns
        adj = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)
        det = np.einsum("ij,ij->i", c0, adj[:, 0, :])
    scale = np.abs(a).max(axis=(1, 2)) ** d
    bad = ~(np.abs(det) > 1e-12 * scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        out[:, :d, :] = adj / det[:, None, None]
    out[bad, :d, :] = np.nan
    return out


def _locate(tri, pts: np.ndarray, queries: np.ndarray, tree) -> tuple[np.ndarray, np.ndarray]:
    """The simplex of ``tri`` holding each query (-1 outside the hull) and its barycentric weights."""
    from ..kernels._jit import run
    from ..kernels.simplex import locate_simplices

    trans = _transforms(tri, pts)
    _, near = tree.query(queries)
    start = tri.vertex_to_simplex[near]
    start[start < 0] = 0
    n, d = queries.shape
    simplex = np.empty(n, dtype=np.int64)
    weights = np.empty((n, d + 1))
    max_steps = int(8 * tri.nsimplex ** (1.0 / d)) + 100
    run(
        locate_simplices,
        n,
        trans,
        np.ascontiguousarray(tri.neighbors, dtype=np.int64),
        np.ascontiguousarray(start, dtype=np.int64),
        np.ascontiguousarray(queries),
        max_steps,
        simplex,
        weights,
    )
    return simplex, weights


def _unsigned(a: np.ndarray, itype: type) -> np.ndarray:
    """The non-negative integers ``a`` as ``itype``: a view where the size matches (int32 as uint32), else a copy."""
    if a.dtype.itemsize == np.dtype(itype).itemsize and a.dtype.kind == "i" and a.flags.c_contiguous:
        return a.view(itype)
    return a.astype(itype)


class PointMap:
    """The linear map from values at scattered points to values at the grid's cell centres.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The points (mesh cell centres or nodes).
    grid : Grid
        The target grid.
    method : {"linear", "nearest", "bin"}
        See the module docstring.
    outside : {"nearest", "error"}
        ``"linear"``: grid cells outside the points' convex hull take the
        nearest point's value (a ``FlowseqWarning`` counts them), or raise.
    source : str
        What to call the points in messages (a file or case).

    Attributes
    ----------
    npoints : int
        Number of points the map takes.
    outside_cells : int
        Grid cells outside the hull (``"linear"``) or, for ``"bin"``, points
        outside the grid.
    axes : tuple of int
        The axes the mapping is made in (all three unless planar).
    """

    def __init__(
        self,
        points: ArrayLike,
        grid: Grid,
        method: Mapping = "linear",
        *,
        outside: Outside = "nearest",
        source: str = "<points>",
    ) -> None:
        self.method = check_option("mapping", method, Mapping)
        self.outside = check_option("outside", outside, Outside)
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise FieldError(f"{source}: points must be shaped (N, 3), got {pts.shape}")
        if len(pts) == 0:
            raise FieldError(f"{source}: the mesh has no points")
        if not np.isfinite(pts).all():
            raise FieldError(f"{source}: the mesh has non-finite point coordinates")
        self.grid = grid
        self.source = source
        self.npoints = len(pts)
        self.outside_cells = 0
        self.axes = self._in_plane_axes(pts, grid)
        if self.method == "bin":
            self._matrix = self._bin_matrix(pts)
        else:
            self._matrix = self._interp_matrix(pts)
        # the matrix as csr_apply takes it: unsigned indices, float64 weights (built once, used every frame)
        m = self._matrix
        itype = index_dtype(m.nnz, m.shape[1])
        self._csr = (_unsigned(m.indptr, itype), _unsigned(m.indices, itype), np.ascontiguousarray(m.data, np.float64))

    # -- construction ------------------------------------------------------------
    @staticmethod
    def _in_plane_axes(pts: np.ndarray, grid: Grid) -> tuple[int, ...]:
        extent = pts.max(axis=0) - pts.min(axis=0)
        scale = max(float(extent.max()), 1e-300)
        return tuple(a for a in range(3) if extent[a] > FLAT_RTOL * scale and grid.shape[a] > 1)

    def _merged(self, pts: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """The distinct points in the mapping's axes, and the (distinct x N) matrix averaging coincident ones."""
        reduced = np.ascontiguousarray(pts[:, self.axes])
        uniq, inverse, counts = np.unique(reduced, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.ravel()
        if len(uniq) == len(reduced):
            # no duplicates: the identity, in the order of the distinct points
            perm = sp.csr_matrix((np.ones(len(pts)), (inverse, np.arange(len(pts)))), shape=(len(uniq), len(pts)))
            return uniq, perm
        avg = sp.csr_matrix((1.0 / counts[inverse], (inverse, np.arange(len(pts)))), shape=(len(uniq), len(pts)))
        return uniq, avg

    def _interp_matrix(self, pts: np.ndarray) -> sp.csr_matrix:
        from scipy.spatial import cKDTree

        uniq, avg = self._merged(pts)
        centres = self.grid.center_points()[:, self.axes]
        ncells, d = len(centres), len(self.axes)
        if d == 0:  # one cell (or flat points along every axis the grid spans): the mean
            w = sp.csr_matrix(np.full((ncells, len(uniq)), 1.0 / len(uniq)))
            return (w @ avg).tocsr()
        if self.method == "nearest":
            _, near = cKDTree(uniq).query(centres)
            w = sp.csr_matrix((np.ones(ncells), (np.arange(ncells), near)), shape=(ncells, len(uniq)))
            return (w @ avg).tocsr()
        rows, cols, vals, out = self._barycentric(uniq, centres)
        if out.size:
            self.outside_cells = int(out.size)
            self._report_outside(out, ncells, len(uniq))
            _, near = cKDTree(uniq).query(centres[out])
            rows = np.concatenate([rows, out])
            cols = np.concatenate([cols, near])
            vals = np.concatenate([vals, np.ones(out.size)])
        w = sp.csr_matrix((vals, (rows, cols)), shape=(ncells, len(uniq)))
        return (w @ avg).tocsr()

    def _barycentric(self, uniq: np.ndarray, centres: np.ndarray):
        """(rows, cols, weights) of the cells inside the hull, and the indices of the cells outside."""
        ncells, d = centres.shape
        if d == 1:
            x = uniq[:, 0]  # sorted by np.unique
            q = centres[:, 0]
            inside = (q >= x[0]) & (q <= x[-1])
            cells = np.flatnonzero(inside)
            if len(x) == 1:
                return cells, np.zeros(cells.size, dtype=np.int64), np.ones(cells.size), np.flatnonzero(~inside)
            k = np.clip(np.searchsorted(x, q[cells], side="right") - 1, 0, len(x) - 2)
            t = (q[cells] - x[k]) / (x[k + 1] - x[k])
            rows = np.concatenate([cells, cells])
            cols = np.concatenate([k, k + 1])
            return rows, cols, np.concatenate([1.0 - t, t]), np.flatnonzero(~inside)
        from scipy.spatial import Delaunay, QhullError, cKDTree

        if len(uniq) <= d:
            return self._all_outside(ncells)
        try:
            tri = Delaunay(uniq)
        except QhullError:  # the points lie in a lower-dimensional set: no volume to interpolate in
            return self._all_outside(ncells)
        simplex, bary = _locate(tri, uniq, centres, cKDTree(uniq))
        cells = np.flatnonzero(simplex >= 0)
        rows = np.repeat(cells, d + 1)
        cols = tri.simplices[simplex[cells]].ravel()
        return rows, cols.astype(np.int64), bary[cells].ravel(), np.flatnonzero(simplex < 0)

    @staticmethod
    def _all_outside(ncells: int):
        empty = np.empty(0, dtype=np.int64)
        return empty, empty, np.empty(0), np.arange(ncells)

    def _report_outside(self, out: np.ndarray, ncells: int, npoints: int) -> None:
        example = self.grid.cell_center(int(out[0]))
        msg = (
            f"{self.source}: {out.size} of {ncells} grid cells lie outside the convex hull of the "
            f"{npoints} mesh points (e.g. the cell centred at {_fmt(example)})"
        )
        if self.outside == "error":
            raise FieldError(msg + "; shrink the region, or pass outside='nearest' to give them the nearest value")
        warnings.warn(msg + "; they take the nearest point's value", FlowseqWarning, stacklevel=user_stacklevel())

    def _bin_matrix(self, pts: np.ndarray) -> sp.csr_matrix:
        g = self.grid
        p = pts.copy()
        for a in range(3):
            if g.shape[a] == 1:  # a single cell along a: every point is in its plane
                p[:, a] = 0.5 * (g.lo[a] + g.hi[a])
        flat = g.flat_indices(p)
        inside = np.flatnonzero(flat >= 0)
        self.outside_cells = int(len(pts) - inside.size)
        if inside.size == 0:
            raise FieldError(
                f"{self.source}: none of the {len(pts)} mesh points lies inside the grid ({_fmt(g.lo)} to "
                f"{_fmt(g.hi)}); the points span {_fmt(pts.min(axis=0))} to {_fmt(pts.max(axis=0))}"
            )
        if self.outside_cells:
            warnings.warn(
                f"{self.source}: {self.outside_cells} of {len(pts)} mesh points lie outside the grid "
                f"({_fmt(g.lo)} to {_fmt(g.hi)}) and were skipped",
                FlowseqWarning,
                stacklevel=user_stacklevel(),
            )
        counts = np.bincount(flat[inside], minlength=g.ncells)
        self._defined = counts > 0
        w = 1.0 / counts[flat[inside]]
        return sp.csr_matrix((w, (flat[inside], inside)), shape=(g.ncells, len(pts)))

    # -- use -----------------------------------------------------------------------
    @property
    def matrix(self) -> sp.csr_matrix:
        """The (ncells x npoints) sparse matrix (before the neighbour fill of ``"bin"``)."""
        return self._matrix

    def apply(self, values: ArrayLike, name: str = "values") -> np.ndarray:
        """Map one variable's values at the points onto the grid.

        Parameters
        ----------
        values : array_like, shape (N,) or (N, k)
            One value (or k components) per point, in the order of the points.
        name : str
            What to call the variable in an error.

        Returns
        -------
        ndarray of float64
            ``grid.shape`` (scalar) or ``grid.shape + (k,)``.
        """
        v = np.asarray(values, dtype=np.float64)
        if v.shape[0] != self.npoints:
            raise FieldError(
                f"{self.source}: {name} has {v.shape[0]} values, but the mesh has {self.npoints} points; "
                "the mesh of a sequence must not change"
            )
        columns = np.ascontiguousarray(v.reshape(self.npoints, -1))
        out = np.empty((self._matrix.shape[0], columns.shape[1]))
        csr_apply(*self._csr, columns, out)  # the matrix product, as scipy's (same sums; bench_cfd.py times it)
        if self.method == "bin" and not self._defined.all():
            fill_from_neighbours(out, self._defined, self.grid.shape)
        shape = self.grid.shape if v.ndim == 1 else self.grid.shape + v.shape[1:]
        return out.reshape(shape)
