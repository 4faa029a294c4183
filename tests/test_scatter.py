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
