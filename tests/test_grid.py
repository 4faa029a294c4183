"""Grid: bin-size rounding, centres, canonical order, bins, the cell cap."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from flowseq import Block, Cylinder, Grid
from flowseq.errors import FieldError, GridError


def test_reference_four_cell_grid_in_canonical_order():
    # the DEM page's file_coords example: 4 cells, x outermost, z innermost
    g = Grid.from_region(Block(-1, 1, -1, 1, 0, 1), 1.0)
    assert g.shape == (2, 2, 1)
    expected = [[-0.5, -0.5, 0.5], [-0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.5, 0.5, 0.5]]
    np.testing.assert_array_equal(g.center_points(), expected)


def test_binsize_rounded_up_to_whole_bins():
    # L = 1, b = 0.3: floor(3.33) = 3 bins of 1/3 (rounded up from 0.3)
    g = Grid.from_bounds([0, 0, 0], [1, 2, 0.5], 0.3)
    assert g.shape == (3, 6, 1)
    np.testing.assert_allclose(g.spacing, [1 / 3, 2 / 6, 0.5])
    # a bin size that divides exactly despite rounding (0.1 * 10 != 1.0 in binary)
    assert Grid.from_bounds([0, 0, 0], [1, 1, 1], 0.1).shape == (10, 10, 10)
    # a bin size larger than the box gives one cell
    assert Grid.from_bounds([0, 0, 0], [1, 1, 1], 5).shape == (1, 1, 1)
    # vector bin size
    assert Grid.from_bounds([0, 0, 0], [1, 1, 1], [0.5, 0.25, 0.4]).shape == (2, 4, 2)


def test_grid_from_cylinder_uses_bounding_box():
    g = Grid.from_region(Cylinder("z", 0, 0, 1, 0, 2), 0.5)
    np.testing.assert_array_equal(g.lo, [-1, -1, 0])
    assert g.shape == (4, 4, 4)


def test_centers_and_bins():
    g = Grid([0, 0, 0], [4, 2, 1], (4, 2, 1))
    x, y, z = g.centers()
    np.testing.assert_array_equal(x, [0.5, 1.5, 2.5, 3.5])
    np.testing.assert_array_equal(y, [0.5, 1.5])
    np.testing.assert_array_equal(z, [0.5])
    pts = [[0, 0, 0], [4, 2, 1], [3.999, 1.0, 0.5], [4.0001, 1, 0.5], [-1e-9, 0, 0], [2.0, 1.0, 0.5]]
    idx = g.bin_indices(pts)
    np.testing.assert_array_equal(idx, [[0, 0, 0], [3, 1, 0], [3, 1, 0], [-1, -1, -1], [-1, -1, -1], [2, 1, 0]])
    # canonical flat order: x outermost, z innermost
    np.testing.assert_array_equal(g.flat_indices(pts), [0, 7, 7, -1, -1, 5])
    np.testing.assert_array_equal(g.cell_center(5), [2.5, 1.5, 0.5])


def test_cell_cap_names_count_and_a_fitting_binsize():
    with pytest.raises(GridError, match=r"1000 x 1000 x 1000 = 1000000000 cells.*limit of 8000000.*at least 0\.005"):
        Grid.from_bounds([0, 0, 0], [1, 1, 1], 0.001)
    # the suggested bin size really fits
    g = Grid.from_bounds([0, 0, 0], [1, 1, 1], 0.005)
    assert g.ncells <= 8_000_000
    with pytest.raises(GridError, match="more than the limit of 100"):
        Grid.from_bounds([0, 0, 0], [1, 1, 1], 0.1, max_cells=100)


@pytest.mark.parametrize(
    "args, match",
    [
        pytest.param(([0, 0, 0], [1, 1, 1], -1), "binsize must be positive", id="negative"),
        pytest.param(([0, 0, 0], [0, 1, 1], 0.1), "hi > lo", id="flat"),
        pytest.param(([0, 0, 0], [1, 1, 1], [0.1, 0.2]), "binsize must be a scalar or 3 numbers", id="len2"),
    ],
)
def test_from_bounds_errors(args, match):
    with pytest.raises(GridError, match=match):
        Grid.from_bounds(*args)


def test_grid_constructor_errors():
    with pytest.raises(GridError, match="shape must be 3 whole numbers >= 1"):
        Grid([0, 0, 0], [1, 1, 1], (0, 1, 1))
    with pytest.raises(GridError, match="zhi .* must be greater than zlo"):
        Grid([0, 0, 1], [1, 1, 1], (1, 1, 1))


def test_from_dataset_infers_grid_from_coordinates():
    # hand-built dataset, no grid attributes
    ds = xr.Dataset(coords={"x": [0.5, 1.5, 2.5], "y": [1.0, 3.0], "z": [7.0]})
    g = Grid.from_dataset(ds)
    assert g.shape == (3, 2, 1)
    # single-centre axis gets the smallest spacing of the others (1.0)
    np.testing.assert_allclose(g.lo, [0, 0, 6.5])
    np.testing.assert_allclose(g.hi, [3, 4, 7.5])
    one = Grid.from_dataset(xr.Dataset(coords={"x": [2.0], "y": [2.0], "z": [2.0]}))
    np.testing.assert_allclose(one.spacing, [1, 1, 1])


def test_from_dataset_rejects_uneven_coordinates():
    ds = xr.Dataset(coords={"x": [0.0, 1.0, 3.0], "y": [0.0], "z": [0.0]})
    with pytest.raises(FieldError, match="'x' is not evenly spaced"):
        Grid.from_dataset(ds)
    with pytest.raises(FieldError, match="no coordinate"):
        Grid.from_dataset(xr.Dataset(coords={"x": [0.0]}))


def test_grid_attrs_round_trip_exactly():
    g = Grid.from_bounds([0.1, -0.3, 1e-3], [0.7, 0.9, 0.2], 0.013)
    ds = xr.Dataset(attrs=g.to_attrs())
    assert Grid.from_dataset(ds) == g


def test_inferred_faces_are_snapped_to_short_decimals():
    # centres as a text file holds them: 0.01, 0.03, ... 0.15 (spacing 0.02, faces 0 and 0.16)
    z = np.array([float(f"{0.01 + 0.02 * k:.6f}") for k in range(8)])
    g = Grid.from_centers([0.5], [0.5], z)
    assert g.lo[2] == 0.0 and g.hi[2] == 0.16
    np.testing.assert_array_equal(g.centers()[2], z)


def test_shape_must_be_integers():
    with pytest.raises(GridError, match="shape must be 3 whole numbers >= 1"):
        Grid([0, 0, 0], [1, 1, 1], (2.0, 2, 2))


def test_coordinates_that_disagree_with_grid_attributes_are_an_error():
    g = Grid([0, 0, 0], [1, 1, 1], (4, 2, 2))
    x, y, z = g.centers()
    ds = xr.Dataset(coords={"x": x + 10, "y": y, "z": z}, attrs=g.to_attrs())
    with pytest.raises(FieldError, match=r"coordinate x\[0\] = 10.125 but the dataset's grid attributes .* at 0.125"):
        Grid.from_dataset(ds)


def _reference_bins(g, pts):
    """SPEC section 1 in plain numpy: floor((p - lo)/spacing), the hi face in the last bin, -1 outside."""
    idx = np.floor((pts - g.lo) / g.spacing).astype(np.int64)
    idx = np.where(pts == g.hi, np.array(g.shape) - 1, idx)
    outside = np.any((idx < 0) | (idx >= np.array(g.shape)), axis=1)
    idx[outside] = -1
    return idx


def _face_points(rng, g):
    faces = [g.lo[a] + np.arange(n + 1) * g.spacing[a] for a, n in enumerate(g.shape)]
    pts = []
    for a in range(3):
        f = faces[a]
        for v in np.concatenate([f, np.nextafter(f, -np.inf), np.nextafter(f, np.inf)]):
            p = g.lo + rng.random(3) * (g.hi - g.lo)
            p[a] = v
            pts.append(p)
    return np.array(pts + list(g.lo + rng.random((500, 3)) * (g.hi - g.lo) * 1.1 - 0.05 * (g.hi - g.lo)))


def test_reader_binning_agrees_with_grid_bin_indices(rng):
    # the one bin rule (flowseq.kernels.locate), as Grid.bin_indices and the text reader's kernel
    # use it, against SPEC section 1 written out in numpy: on the faces between bins, the lo and
    # hi faces, and just outside
    from flowseq.kernels.locate import cell_of

    g = Grid.from_bounds([0.1, -0.3, 1e-3], [0.7, 0.9, 0.2], 0.013)
    pts = _face_points(rng, g)
    ref = _reference_bins(g, pts)
    np.testing.assert_array_equal(g.bin_indices(pts), ref)
    nx, ny, nz = g.shape
    expected = np.where(ref[:, 0] < 0, -1, (ref[:, 0] * ny + ref[:, 1]) * nz + ref[:, 2])
    geom = g.kernel_geometry()
    got = np.array([cell_of(p[0], p[1], p[2], geom) for p in pts])
    np.testing.assert_array_equal(got, expected)
    assert (expected == -1).any() and (expected >= 0).any()


@pytest.mark.parametrize("h", [0.02, 0.1, 1 / 3, 0.0173])
def test_window_bins_are_the_whole_grids_shifted(rng, h):
    # a window locates a point as its whole grid does, then shifts by its offset
    g = Grid.from_bounds([-0.31, 0.2, 1.0], [0.9, 1.7, 1.9], h)
    start = np.array(g.shape) // 4
    stop = np.maximum(start + 1, 3 * np.array(g.shape) // 4)
    w = g.subgrid(start, stop)
    assert w.parent == g and w.offset == tuple(start) and np.array_equal(w.spacing, g.spacing)
    for a in range(3):
        np.testing.assert_array_equal(w.centers()[a], g.centers()[a][start[a] : stop[a]])
    pts = _face_points(rng, g)
    whole = _reference_bins(g, pts)
    local = whole - start
    inside = (whole[:, 0] >= 0) & np.all((local >= 0) & (local < np.array(w.shape)), axis=1)
    expected = np.where(inside[:, None], local, -1)
    np.testing.assert_array_equal(w.bin_indices(pts), expected)
    assert inside.any() and not inside.all()


def test_window_attrs_round_trip():
    g = Grid((0, 0, 0), (1, 2, 3), (10, 20, 30))
    w = g.subgrid((2, 3, 4), (5, 9, 30))
    ds = xr.Dataset(coords=dict(zip("xyz", w.centers())), attrs=w.to_attrs())
    back = Grid.from_dataset(ds)
    assert back == w and back.parent == g and back.offset == (2, 3, 4)
    assert g.subgrid((0, 0, 0), g.shape) is g
    with pytest.raises(GridError, match=r"sub-grid cells \(0, 0, 0\)..\(11, 1, 1\) do not lie within"):
        g.subgrid((0, 0, 0), (11, 1, 1))


def test_bin_indices_of_many_points(rng):
    # more points than the kernels' parallel threshold
    g = Grid.from_bounds([0.1, -0.3, 1e-3], [0.7, 0.9, 0.2], 0.013)
    pts = g.lo - 0.05 + rng.random((40000, 3)) * (g.hi - g.lo + 0.1)
    np.testing.assert_array_equal(g.bin_indices(pts), _reference_bins(g, pts))
