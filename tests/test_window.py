"""Windows: which cells cover a box (plus halo), and the sub-field they give."""

from __future__ import annotations

import numpy as np
import pytest

from flowseq import Block, Grid, make_field
from flowseq.errors import GridError
from flowseq.window import parse_window, select_window, window_slices


@pytest.fixture
def unit10():
    return Grid((0, 0, 0), (1, 1, 1), (10, 10, 10))


def covering_cells(grid: Grid, lo, hi) -> list[range]:
    """Second method: per axis, the cells whose open extent overlaps the box (brute force)."""
    out = []
    h = grid.spacing
    for a in range(3):
        faces_lo = grid.lo[a] + np.arange(grid.shape[a]) * h[a]
        faces_hi = faces_lo + h[a]
        sel = np.flatnonzero((faces_hi > lo[a] + 1e-12) & (faces_lo < hi[a] - 1e-12))
        out.append(range(sel[0], sel[-1] + 1))
    return out


def test_interior_box_without_and_with_halo(unit10):
    sub, sl = window_slices(unit10, (0.25, 0.31, 0.05), (0.45, 0.39, 0.95), halo=0)
    # x: cells 2, 3, 4 (0.2..0.5); y: cell 3 only (0.3..0.4); z: cells 0..9
    assert sl == (slice(2, 5), slice(3, 4), slice(0, 10))
    assert sub.shape == (3, 1, 10)
    np.testing.assert_allclose(sub.lo, [0.2, 0.3, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(sub.hi, [0.5, 0.4, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(sub.spacing, unit10.spacing, rtol=1e-12)

    sub1, sl1 = window_slices(unit10, (0.25, 0.31, 0.05), (0.45, 0.39, 0.95), halo=1)
    assert sl1 == (slice(1, 6), slice(2, 5), slice(0, 10))
    np.testing.assert_allclose(sub1.lo, [0.1, 0.2, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(sub1.hi, [0.6, 0.5, 1.0], rtol=0, atol=1e-15)


def test_bounds_on_cell_faces_select_exactly_the_cells_between(unit10):
    # 0.2/0.1 and 0.5/0.1 are not exact in binary; they still count as faces
    sub, sl = window_slices(unit10, (0.2, 0.0, 0.7), (0.5, 0.1, 1.0), halo=0)
    assert sl == (slice(2, 5), slice(0, 1), slice(7, 10))


def test_clipped_to_the_grid_with_exact_outer_faces():
    g = Grid((-1.0, 0.0, 2.0), (1.0, 3.0, 2.5), (4, 6, 1))  # spacing 0.5, 0.5, 0.5
    sub, sl = window_slices(g, (-5.0, 2.6, 2.1), (-0.8, 9.0, 2.2), halo=2)
    # x: box covers cell 0 (-1..-0.5), halo 2 -> 0..2, clipped at 0
    # y: box covers cell 5 (2.5..3), halo 2 -> 3..5, clipped at 6
    # z: a single cell
    assert sl == (slice(0, 3), slice(3, 6), slice(0, 1))
    assert sub.lo[0] == g.lo[0] and sub.hi[1] == g.hi[1]  # outer faces are the grid's, bit for bit
    assert sub.lo[2] == g.lo[2] and sub.hi[2] == g.hi[2]
    np.testing.assert_allclose([sub.hi[0], sub.lo[1]], [0.5, 1.5], rtol=0, atol=1e-15)


def test_agrees_with_brute_force_overlap(rng):
    g = Grid((-0.3, 1.0, 5.0), (0.9, 1.7, 5.4), (12, 7, 5))
    for _ in range(50):
        a = rng.uniform(g.lo - 0.2, g.hi + 0.2)
        b = rng.uniform(g.lo - 0.2, g.hi + 0.2)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if np.any(hi <= g.lo) or np.any(lo >= g.hi):
            continue
        _, sl = window_slices(g, lo, hi, halo=0)
        expected = covering_cells(g, lo, hi)
        assert [range(s.start, s.stop) for s in sl] == expected
        _, sl2 = window_slices(g, lo, hi, halo=2)
        for s, e, n in zip(sl2, expected, g.shape):
            assert (s.start, s.stop) == (max(0, e.start - 2), min(n, e.stop + 2))


def test_window_forms_are_equivalent(unit10):
    a = window_slices(unit10, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), 1)
    lo, hi = parse_window((0.1, 0.4, 0.2, 0.5, 0.3, 0.6))
    b = window_slices(unit10, lo, hi, 1)
    lo, hi = parse_window(Block(0.1, 0.4, 0.2, 0.5, 0.3, 0.6))
    c = window_slices(unit10, lo, hi, 1)
    assert a == b == c


@pytest.mark.parametrize(
    "lo, hi, halo, match",
    [
        pytest.param((0.6, 0, 0), (0.5, 1, 1), 1, r"window xlo \(0\.6\) is greater than xhi \(0\.5\)", id="lo>hi"),
        pytest.param((0, 0.5, 0), (1, 0.5, 1), 1, r"window is empty along y: ylo = yhi = 0\.5", id="empty"),
        pytest.param(
            (2, 0, 0), (3, 1, 1), 1, r"lies entirely outside the grid lo \(0, 0, 0\), hi \(1, 1, 1\)", id="outside"
        ),
        pytest.param((0, 0, -1), (1, 1, 0), 1, r"entirely outside the grid .* along z", id="touching-face"),
        pytest.param((0, 0, 0), (1, 1, 1), -1, r"halo must be a whole number of cells >= 0, got -1", id="halo"),
        pytest.param((0, 0, 0), (1, 1, 1), 1.5, r"halo must be a whole number", id="halo-float"),
        pytest.param((0, 0), (1, 1), 1, r"window corners must be 3 numbers each", id="2d"),
        pytest.param((0, 0, np.nan), (1, 1, 1), 1, r"window corners must be finite", id="nan"),
    ],
)
def test_errors_name_the_bounds(unit10, lo, hi, halo, match):
    with pytest.raises(GridError, match=match):
        window_slices(unit10, lo, hi, halo)


def test_parse_window_refuses_other_shapes():
    with pytest.raises(GridError, match=r"window must be \(lo, hi\) with two 3-vectors, six numbers"):
        parse_window((1, 2, 3))
    with pytest.raises(GridError, match=r"window must be"):
        parse_window(5.0)


def test_select_window_equals_the_slice_of_the_full_field(rng):
    g = Grid((0, 0, 0), (2.0, 1.0, 0.5), (8, 4, 2))
    u = rng.normal(size=(3,) + g.shape + (3,))
    rho = rng.uniform(900, 1100, size=(3,) + g.shape)
    ds = make_field(g, {"U_fluid": u, "rho_fluid": rho}, time=[0.0, 0.5, 1.0], units={"U_fluid": "m/s"})
    out = select_window(ds, ((0.6, 0.3, 0.0), (1.1, 0.6, 0.2)), halo=1)
    sub, (sx, sy, sz) = window_slices(g, (0.6, 0.3, 0.0), (1.1, 0.6, 0.2), 1)
    # by hand: x cells 2..4 plus halo -> 1..5; y cells 1..2 plus halo -> 0..3; z cell 0 plus halo -> 0..1
    assert (sx, sy, sz) == (slice(1, 6), slice(0, 4), slice(0, 2))
    np.testing.assert_array_equal(out["U_fluid"].values, u[:, 1:6, 0:4, 0:2])
    np.testing.assert_array_equal(out["rho_fluid"].values, rho[:, 1:6, 0:4, 0:2])
    assert out["U_fluid"].values.flags.c_contiguous
    assert Grid.from_dataset(out) == sub
    np.testing.assert_allclose(out["x"].values, ds["x"].values[1:6], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(out["time"].values, [0.0, 0.5, 1.0])
    assert out["U_fluid"].attrs["units"] == "m/s"


def test_select_window_on_single_cell_axis(rng):
    g = Grid((0, 0, 0), (1, 1, 0.1), (5, 5, 1))
    rho = rng.uniform(size=g.shape)
    out = select_window(make_field(g, {"rho_fluid": rho}), ((0.41, 0.41, 0.05), (0.59, 0.59, 0.06)), halo=0)
    assert out.sizes == {"x": 1, "y": 1, "z": 1}
    assert out["rho_fluid"].values[0, 0, 0] == rho[2, 2, 0]
