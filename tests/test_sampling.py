"""Spatial sampling: trilinear exactness, held half cells, one-cell axes, bin mode, errors."""

from __future__ import annotations

import numpy as np
import pytest

import flowseq
from flowseq import FlowseqError, Grid, make_field, sample
from flowseq.errors import FieldError, ParticleInputError
from flowseq.kernels import _jit as K
from flowseq.sampling import Sampler

COEF = np.array(
    [
        [1.0, 2.0, -3.0, 0.5],  # U_x = 1 + 2x - 3y + 0.5z
        [-2.0, 0.25, 1.5, 4.0],
        [0.5, -1.0, 0.0, 2.0],
    ]
)


def linear(points, coef):
    p = np.asarray(points, dtype=np.float64)
    return coef[..., 0] + p[:, :1] * coef[..., 1] + p[:, 1:2] * coef[..., 2] + p[:, 2:3] * coef[..., 3]


def linear_field(grid, dtype=np.float64):
    """U and rho linear in x, y, z at the cell centres."""
    c = grid.center_points()
    u = linear(c, COEF).reshape(grid.shape + (3,))
    rho = (1000.0 + 3.0 * c[:, 0] - 2.0 * c[:, 1] + 7.0 * c[:, 2]).reshape(grid.shape)
    return make_field(grid, {"U_fluid": u.astype(dtype), "rho_fluid": rho.astype(dtype)})


def held(grid, points):
    """Points with each coordinate clamped to the outermost centres: where the value is held (by hand)."""
    x, y, z = grid.centers()
    lo = np.array([x[0], y[0], z[0]])
    hi = np.array([x[-1], y[-1], z[-1]])
    return np.clip(points, lo, hi)


@pytest.fixture
def grid():
    return Grid((-1.0, 0.0, 2.0), (1.5, 2.0, 3.5), (5, 4, 3))


@pytest.fixture
def field(grid):
    return linear_field(grid)


def random_points(rng, grid, n):
    return grid.lo + rng.random((n, 3)) * (grid.hi - grid.lo)


def ref_trilinear(grid, arr, pts):
    """Independent numpy trilinear with clamping (arr (nx, ny, nz, C))."""
    n = np.array(grid.shape)
    t = np.clip((pts - grid.lo) / grid.spacing - 0.5, 0.0, n - 1)
    i0 = np.minimum(np.floor(t).astype(int), np.maximum(n - 2, 0))
    f = t - i0
    i1 = np.minimum(i0 + 1, n - 1)
    out = 0.0
    for cx in (0, 1):
        wx = f[:, 0] if cx else 1 - f[:, 0]
        ix = i1[:, 0] if cx else i0[:, 0]
        for cy in (0, 1):
            wy = f[:, 1] if cy else 1 - f[:, 1]
            iy = i1[:, 1] if cy else i0[:, 1]
            for cz in (0, 1):
                wz = f[:, 2] if cz else 1 - f[:, 2]
                iz = i1[:, 2] if cz else i0[:, 2]
                out = out + (wx * wy * wz)[:, None] * arr[ix, iy, iz].astype(np.float64)
    return out


# -- trilinear ------------------------------------------------------------------


def test_trilinear_exact_on_linear_field(rng, grid, field):
    pts = random_points(rng, grid, 500)
    got = sample(field, "U_fluid", pts)
    np.testing.assert_allclose(got, linear(held(grid, pts), COEF), rtol=1e-12, atol=1e-12)


def test_boundary_half_cells_held_constant(grid, field):
    x, y, z = grid.centers()
    pts = np.array(
        [
            [grid.lo[0], 1.0, 2.75],  # on the x lo face
            [-0.9, 1.0, 2.75],  # in the x lo half cell
            [x[0], 1.0, 2.75],  # on the first centre
            [grid.hi[0], grid.hi[1], grid.hi[2]],  # the hi corner
            [1.45, 0.1, 3.4],  # hi-x, lo-y, hi-z half cells at once
            [0.3, 1.9, 2.01],
        ]
    )
    expected_pts = np.array(
        [
            [x[0], 1.0, 2.75],
            [x[0], 1.0, 2.75],
            [x[0], 1.0, 2.75],
            [x[-1], y[-1], z[-1]],
            [x[-1], y[0], z[-1]],
            [0.3, y[-1], z[0]],
        ]
    )
    got = sample(field, "U_fluid", pts)
    np.testing.assert_allclose(got, linear(expected_pts, COEF), rtol=1e-12, atol=1e-12)
    # and along the held axis the value does not change
    a = sample(field, "U_fluid", [[-1.0, 0.7, 2.2], [-0.76, 0.7, 2.2]])
    np.testing.assert_array_equal(a[0], a[1])


def test_scalar_variable(rng, grid, field):
    pts = random_points(rng, grid, 200)
    h = held(grid, pts)
    got = sample(field, "rho_fluid", pts)
    assert got.shape == (200,)
    np.testing.assert_allclose(got, 1000.0 + 3.0 * h[:, 0] - 2.0 * h[:, 1] + 7.0 * h[:, 2], rtol=1e-13)


def test_one_cell_axis_is_constant(rng):
    grid = Grid((0.0, -1.0, 0.0), (2.0, 1.0, 1.0), (4, 1, 3))
    field = linear_field(grid)
    pts = random_points(rng, grid, 200)
    got = sample(field, "U_fluid", pts)
    # y is held at the single centre (0.0) everywhere
    np.testing.assert_allclose(got, linear(held(grid, pts), COEF), rtol=1e-12, atol=1e-12)
    assert np.all(held(grid, pts)[:, 1] == 0.0)
    single = Grid((0, 0, 0), (1, 1, 1), (1, 1, 1))
    f1 = make_field(single, {"U_fluid": np.array([[[[1.0, 2.0, 3.0]]]])})
    np.testing.assert_array_equal(
        sample(f1, "U_fluid", random_points(rng, single, 5)), np.tile([1.0, 2.0, 3.0], (5, 1))
    )


def test_single_point_shapes(grid, field):
    v = sample(field, "U_fluid", [0.0, 1.0, 3.0])
    assert v.shape == (3,)
    np.testing.assert_allclose(v, linear([[0.0, 1.0, 3.0]], COEF)[0], rtol=1e-12)
    assert sample(field, "rho_fluid", (0.0, 1.0, 3.0)).shape == ()


def test_kernel_matches_numpy_reference_random_data(rng):
    """Random (non-linear) data, serial and parallel paths, to 1e-12."""
    grid = Grid((0.0, 0.0, 0.0), (1.0, 2.0, 0.5), (7, 9, 4))
    u = rng.random(grid.shape + (3,)) + 0.5
    field = make_field(grid, {"U_fluid": u})
    for n in (100, K.PARALLEL_MIN + 7):
        pts = random_points(rng, grid, n)
        np.testing.assert_allclose(sample(field, "U_fluid", pts), ref_trilinear(grid, u, pts), rtol=1e-12)


def test_float32_storage_and_points(rng, grid):
    f32 = linear_field(grid, np.float32)
    assert f32["U_fluid"].dtype == np.float32
    pts = random_points(rng, grid, 300)
    got = sample(f32, "U_fluid", pts)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, ref_trilinear(grid, f32["U_fluid"].values, pts), rtol=1e-12)
    got32 = sample(f32, "U_fluid", pts.astype(np.float32))
    np.testing.assert_allclose(
        got32, ref_trilinear(grid, f32["U_fluid"].values, pts.astype(np.float32).astype(np.float64)), rtol=1e-12
    )


# -- bin-value mode ---------------------------------------------------------------


def test_bin_value_mode(rng, grid, field):
    pts = random_points(rng, grid, 300)
    # points exactly on internal faces, the lo face and the hi face
    h = grid.spacing
    faces = np.array([grid.lo + h * [1, 2, 1], grid.lo, grid.hi, [grid.lo[0] + 3 * h[0], 1.0, grid.hi[2]]])
    pts = np.vstack([pts, faces])
    got = sample(field, "U_fluid", pts, interpolate_run=False)
    idx = grid.bin_indices(pts)
    assert np.all(idx >= 0)
    np.testing.assert_array_equal(got, field["U_fluid"].values[idx[:, 0], idx[:, 1], idx[:, 2]])
    # the value is the bin centre's value of the linear field
    centres = grid.lo + (idx + 0.5) * grid.spacing
    np.testing.assert_allclose(got, linear(centres, COEF), rtol=1e-12, atol=1e-12)
    rho = sample(field, "rho_fluid", faces, interpolate_run=False)
    fi = grid.bin_indices(faces)
    np.testing.assert_array_equal(rho, field["rho_fluid"].values[fi[:, 0], fi[:, 1], fi[:, 2]])


# -- field sources -------------------------------------------------------------------


class TwoFrames:
    """A minimal transient field source (the protocol flowseq.source.FieldSource)."""

    is_transient = True
    variables = ("U_fluid", "rho_fluid")
    times = np.array([0.0, 2.0])

    def __init__(self, grid, a, b):
        self.grid = grid
        self.a, self.b = a, b

    def frames_at(self, time, names, *, npoints=None):
        w = time / 2.0
        return [(1.0 - w, {n: self.a[n].values for n in names}), (w, {n: self.b[n].values for n in names})]


def test_transient_source_blends(rng, grid, field):
    other = field.copy(deep=True)
    other["U_fluid"] = other["U_fluid"] * 3.0 + 1.0
    src = TwoFrames(grid, field, other)
    pts = random_points(rng, grid, 50)
    a = sample(field, "U_fluid", pts)
    b = sample(other, "U_fluid", pts)
    np.testing.assert_allclose(sample(src, "U_fluid", pts, time=0.5), 0.75 * a + 0.25 * b, rtol=1e-12)
    np.testing.assert_allclose(Sampler(src, "U_fluid")(pts, time=2.0), b, rtol=1e-12)
    with pytest.raises(FlowseqError, match=r"a FlowSequence needs a time: pass time=\.\.\. to sample\(\)"):
        sample(src, "U_fluid", pts)


def test_dataset_variants(rng, grid, field):
    pts = random_points(rng, grid, 20)
    expected = sample(field, "U_fluid", pts)
    # transposed storage and a length-1 time dimension are accepted
    transposed = field.transpose("component", "z", "y", "x")
    np.testing.assert_allclose(sample(transposed, "U_fluid", pts), expected, rtol=1e-13)
    one_frame = field.expand_dims(time=[0.0])
    np.testing.assert_allclose(sample(one_frame, "U_fluid", pts), expected, rtol=1e-13)
    with pytest.raises(FieldError, match=r"time dimension with 2 frames; open it with flowseq.open_sequence"):
        sample(
            flowseq.make_field(grid, {"U_fluid": np.zeros((2,) + grid.shape + (3,))}, time=[0.0, 1.0]), "U_fluid", pts
        )


# -- errors ----------------------------------------------------------------------------


def test_point_outside_grid(grid, field):
    with pytest.raises(
        ParticleInputError,
        match=r"point 1 \(1\.6, 1, 3\) lies outside the grid, which covers \(-1, 0, 2\) \.\. \(1\.5, 2, 3\.5\)",
    ):
        sample(field, "U_fluid", [[0.0, 1.0, 3.0], [1.6, 1.0, 3.0]])
    # within the rounding tolerance it is still on the face
    v = sample(field, "U_fluid", [[1.5 + 1e-12, 1.0, 3.0]])
    np.testing.assert_allclose(v, sample(field, "U_fluid", [[1.5, 1.0, 3.0]]), rtol=1e-12)


def test_sampling_errors(grid, field):
    with pytest.raises(ParticleInputError, match=r"point 0 \(nan, 1, 3\) has a non-finite coordinate"):
        sample(field, "U_fluid", [[np.nan, 1.0, 3.0]])
    with pytest.raises(FieldError, match=r"the field has no variable 'T'; it has U_fluid, rho_fluid"):
        sample(field, "T", [[0.0, 1.0, 3.0]])
    with pytest.raises(
        ParticleInputError, match=r"points must be an array of numbers with shape \(N, 3\), got float64 \(2, 2\)"
    ):
        sample(field, "U_fluid", np.zeros((2, 2)))
    with pytest.raises(FieldError, match=r"a field must be an xarray.Dataset \(steady\) or a FlowSequence"):
        sample({"U_fluid": 1}, "U_fluid", [[0.0, 1.0, 3.0]])
    bad = field.copy(deep=True)
    bad["U_fluid"].values[1, 2, 0, 1] = np.inf
    with pytest.raises(FieldError, match=r"'U_fluid' has 1 non-finite values, the first inf in cell \(1, 2, 0\)"):
        sample(bad, "U_fluid", [[0.0, 1.0, 3.0]])


def test_empty_points(field):
    assert sample(field, "U_fluid", np.zeros((0, 3))).shape == (0, 3)
