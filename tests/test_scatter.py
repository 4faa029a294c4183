"""The mapping of scattered points onto the grid (flowseq.io.scatter, issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from cfd_cases import linear_u  # noqa: E402

from flowseq import Grid  # noqa: E402
from flowseq.errors import FieldError, FlowseqError, FlowseqWarning  # noqa: E402
from flowseq.io.scatter import PointMap  # noqa: E402


@pytest.fixture
def points():
    return np.random.default_rng(3).uniform(-0.1, 1.1, (3000, 3))


def test_linear_reproduces_a_linear_field_inside_the_hull(points):
    g = Grid([0, 0, 0], [1, 1, 1], (9, 7, 5))
    m = PointMap(points, g)
    assert m.outside_cells == 0 and m.axes == (0, 1, 2)
    out = m.apply(linear_u(points))
    np.testing.assert_allclose(out.reshape(-1, 3), linear_u(g.center_points()), atol=1e-12)
    # weights: rows sum to one, at most four points per cell
    np.testing.assert_allclose(np.asarray(m.matrix.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    assert np.diff(m.matrix.indptr).max() <= 4


def test_a_regular_lattice_degenerate_for_delaunay_is_exact():
    x = (np.arange(6) + 0.5) / 6
    pts = np.stack(np.meshgrid(x, x, x, indexing="ij"), -1).reshape(-1, 3)
    g = Grid([x[0], x[0], x[0]], [x[-1], x[-1], x[-1]], (7, 7, 7))
    out = PointMap(pts, g).apply(linear_u(pts))
    np.testing.assert_allclose(out.reshape(-1, 3), linear_u(g.center_points()), atol=1e-12)


def test_nearest_takes_the_nearest_point():
    pts = np.array([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9]])
    g = Grid([0, 0, 0], [1, 1, 1], (2, 2, 2))
    out = PointMap(pts, g, "nearest").apply(np.array([1.0, 2.0]))
    assert out[0, 0, 0] == 1.0 and out[1, 1, 1] == 2.0


def test_bin_is_the_mean_with_neighbour_fill():
    # a row of five cells holding 0 . . . 8 (means of two points each at the ends) becomes 0 0 4 8 8
    pts = np.array([[0.1, 0.5, 0.5], [0.15, 0.5, 0.5], [4.6, 0.5, 0.5], [4.9, 0.5, 0.5]])
    g = Grid([0, 0, 0], [5, 1, 1], (5, 1, 1))
    out = PointMap(pts, g, "bin").apply(np.array([-1.0, 1.0, 6.0, 10.0]))
    np.testing.assert_allclose(out.ravel(), [0, 0, 4, 8, 8])


def test_outside_the_hull_warns_or_raises(points):
    g = Grid([-1, -1, -1], [2, 2, 2], (3, 3, 3))
    with pytest.warns(FlowseqWarning, match=r"26 of 27 grid cells lie outside the convex hull of the 3000 mesh points"):
        m = PointMap(points, g)
    assert m.outside_cells == 26
    with pytest.raises(FieldError, match=r"26 of 27 grid cells lie outside"):
        PointMap(points, g, outside="error")


def test_flat_points_and_one_cell_axes_map_in_the_plane(points):
    flat = points.copy()
    flat[:, 1] = 0.25
    g = Grid([0, -3, 0], [1, 3, 1], (6, 1, 5))
    m = PointMap(flat, g)
    assert m.axes == (0, 2)
    q = g.center_points()
    q[:, 1] = 0.25
    np.testing.assert_allclose(m.apply(linear_u(flat)).reshape(-1, 3), linear_u(q), atol=1e-12)
    # 3-D points, a grid one cell thick: the plane of x and z; coincident points after the projection averaged
    g1 = Grid([0, 0.4, 0], [1, 0.6, 1], (6, 1, 5))
    stacked = np.concatenate([points, points + [0, 0.01, 0]])
    vals = np.concatenate([np.ones(len(points)), 3 * np.ones(len(points))])
    np.testing.assert_allclose(PointMap(stacked, g1).apply(vals), 2.0)


def test_a_line_maps_in_one_dimension():
    pts = np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)])
    g = Grid([0, -1, -1], [1, 1, 1], (4, 1, 1))
    out = PointMap(pts, g).apply(2 * pts[:, 0] + 1)
    np.testing.assert_allclose(out.ravel(), 2 * g.centers()[0] + 1)


def test_bad_input():
    g = Grid([0, 0, 0], [1, 1, 1], (2, 2, 2))
    with pytest.raises(
        FlowseqError, match=r"mapping=.cubic. is not a valid choice; use one of .linear., .nearest., .bin."
    ):
        PointMap(np.zeros((3, 3)), g, "cubic")
    with pytest.raises(FieldError, match=r"points must be shaped \(N, 3\)"):
        PointMap(np.zeros((3, 2)), g)
    m = PointMap(np.random.default_rng(0).uniform(0, 1, (50, 3)), g, "nearest")
    with pytest.raises(FieldError, match=r"U has 49 values, but the mesh has 50 points"):
        m.apply(np.zeros(49), "U")


def _random_csr(rng, rows: int, cols: int, lengths) -> object:
    """A CSR matrix whose rows have the given numbers of entries (repeated columns allowed, in random order)."""
    import scipy.sparse as sp

    lengths = np.asarray(lengths)
    indptr = np.concatenate([[0], np.cumsum(lengths)])
    indices = rng.integers(0, cols, indptr[-1])
    data = rng.standard_normal(indptr[-1])
    return sp.csr_matrix((data, indices, indptr), shape=(rows, cols))


@pytest.mark.parametrize("k", [1, 2, 3, 9])
@pytest.mark.parametrize("itype", [np.uint32, np.uint64])
def test_csr_apply_gives_scipys_product_bit_for_bit(k, itype):
    """Rows of 0 to 7 entries (the three- and four-entry rows are written out, the rest looped), any component count."""
    from flowseq.kernels.sparse import csr_apply

    rng = np.random.default_rng(11)
    rows, cols = 500, 300
    m = _random_csr(rng, rows, cols, rng.integers(0, 8, rows))
    assert {0, 1, 3, 4, 7} <= set(np.diff(m.indptr))
    values = rng.standard_normal((cols, k))
    out = np.full((rows, k), np.nan)
    csr_apply(m.indptr.astype(itype), m.indices.astype(itype), m.data, values, out)
    expected = m @ values
    assert np.array_equal(out.view(np.uint64), expected.view(np.uint64))  # the same sums in the same order
    # a second way: each row summed by hand, in entry order
    r = 17
    terms = [m.data[j] * values[m.indices[j]] for j in range(m.indptr[r], m.indptr[r + 1])]
    np.testing.assert_array_equal(out[r], sum(terms, np.zeros(k)))
    # a row of -0.0 terms sums to +0.0, as scipy's (a sum from 0.0): the sign bit too
    zeros = np.full((cols, k), -0.0)
    csr_apply(m.indptr.astype(itype), m.indices.astype(itype), m.data, zeros, out)
    assert np.array_equal(out.view(np.uint64), (m @ zeros).view(np.uint64)) and not np.signbit(out).any()


def test_csr_apply_index_type():
    from flowseq.kernels.sparse import index_dtype

    assert index_dtype(10, 2**32 - 1) is np.uint32
    assert index_dtype(2**32, 5) is np.uint64 and index_dtype(5, 2**32) is np.uint64


@pytest.mark.parametrize("method", ["linear", "nearest", "bin"])
def test_apply_is_the_matrix_product(points, method):
    """apply (flowseq's kernel) equals scipy's product with the map's matrix, scalars and vectors, every method."""
    g = Grid([0, 0, 0], [1, 1, 1], (9, 7, 5))
    with pytest.warns(FlowseqWarning) if method == "bin" else _no_warning():
        m = PointMap(points, g, method)
    rng = np.random.default_rng(5)
    for values in (rng.standard_normal(len(points)), rng.standard_normal((len(points), 3))):
        out = m.apply(values)
        expected = m.matrix @ values.reshape(len(points), -1)
        if method == "bin":  # then the empty cells are filled from their neighbours: compare the others
            filled = np.asarray(m.matrix.sum(axis=1)).ravel() > 0
            assert filled.any()
            np.testing.assert_array_equal(out.reshape(len(filled), -1)[filled], expected[filled])
        else:
            assert np.array_equal(out.reshape(expected.shape).view(np.uint64), expected.view(np.uint64))
        assert out.shape == g.shape + values.shape[1:]


def _no_warning():
    import contextlib

    return contextlib.nullcontext()
