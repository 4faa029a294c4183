"""The DEM text field format: headers, exact and interpolate reading, grid inference,
the coordinates file, writing, and number parsing (SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flowseq
from flowseq import Block, Grid
from flowseq.errors import FieldError, FieldFileError, FlowseqError, FlowseqWarning, OutputExistsError
from flowseq.io import _parse, _tokenize, text
from flowseq.io._binning import fill_from_neighbours

REF_COORDS = """x y z
-0.500000 -0.500000 0.500000
-0.500000 0.500000 0.500000
0.500000 -0.500000 0.500000
0.500000 0.500000 0.500000
"""


def write(path, body: str):
    path.write_text(body)
    return path


def lines_for(grid: Grid, values: np.ndarray, fmt: str = "%r") -> list[str]:
    """One text line per cell centre (canonical order) with the given value rows."""
    pts = grid.center_points()
    rows = np.hstack([pts, values.reshape(len(pts), -1)])
    return [" ".join(fmt % float(v) for v in row) for row in rows]


@pytest.fixture
def grid4():
    # the DEM page's 4-cell example: Block(-1, 1, -1, 1, 0, 1), binsize 1
    return Grid.from_region(Block(-1, 1, -1, 1, 0, 1), 1.0)


# -- headers ---------------------------------------------------------------------


def test_reference_page_field_and_density_files(tmp_path, grid4):
    # the two example files of the DEM page, as printed there
    u = write(
        tmp_path / "u.txt",
        "x y z                           U_x U_y U_z\n"
        "-0.500000 -0.500000 0.500000    5. 0. 0.\n"
        "-0.500000  0.500000 0.500000    5. 0. 0.\n"
        " 0.500000 -0.500000 0.500000    0. 0. 0.\n"
        " 0.500000  0.500000 0.500000    0. 0. 0.\n",
    )
    rho = write(
        tmp_path / "rho.txt",
        "x y z                           rho_fluid\n"
        "-0.500000 -0.500000 0.500000    1000.\n"
        "-0.500000  0.500000 0.500000    1000.\n"
        " 0.500000 -0.500000 0.500000    1000.\n"
        " 0.500000  0.500000 0.500000    1000.\n",
    )
    ds = flowseq.read_field(u, region=Block(-1, 1, -1, 1, 0, 1), binsize=1.0, rho_file=rho)
    assert ds["U_fluid"].dims == ("x", "y", "z", "component")
    np.testing.assert_array_equal(ds["U_fluid"].values[:, :, 0, 0], [[5, 5], [0, 0]])
    np.testing.assert_array_equal(ds["U_fluid"].values[..., 1:], 0.0)
    np.testing.assert_array_equal(ds["rho_fluid"].values, 1000.0)
    assert ds["U_fluid"].attrs["long_name"] == "fluid velocity"
    assert ds["U_fluid"].dtype == np.float64
    assert ds.attrs["source"] == str(u)
    assert Grid.from_dataset(ds) == grid4


def test_component_and_pair_headers_give_the_same_field(tmp_path, grid4, rng):
    vals = rng.standard_normal((4, 5))
    body = "\n".join(lines_for(grid4, vals)) + "\n"
    a = write(tmp_path / "a.txt", "x y z U_x U_y U_z rho_fluid k\n" + body)
    b = write(tmp_path / "b.txt", "x y z U_fluid 3 rho_fluid 1 k 1\n" + body)
    da = text.read_text(a, grid=grid4)
    db = text.read_text(b, grid=grid4)
    for ds in (da, db):
        assert sorted(ds.data_vars) == ["U_fluid", "k", "rho_fluid"]
        np.testing.assert_array_equal(ds["U_fluid"].values.reshape(4, 3), vals[:, :3])
        np.testing.assert_array_equal(ds["rho_fluid"].values.ravel(), vals[:, 3])
        np.testing.assert_array_equal(ds["k"].values.ravel(), vals[:, 4])
    assert text.read_header(a) == [("U_fluid", 3), ("rho_fluid", 1), ("k", 1)]
    assert text.read_header(b) == [("U_fluid", 3), ("rho_fluid", 1), ("k", 1)]


def test_other_vectors_keep_their_names(tmp_path, grid4, rng):
    vals = rng.standard_normal((4, 7))
    f = write(tmp_path / "f.txt", "x y z U_x U_y U_z T vort_x vort_y vort_z\n" + "\n".join(lines_for(grid4, vals)))
    assert text.read_header(f) == [("U_fluid", 3), ("T", 1), ("vort", 3)]
    ds = text.read_text(f, grid=grid4)
    assert ds["vort"].dims == ("x", "y", "z", "component")
    np.testing.assert_array_equal(ds["vort"].values.reshape(4, 3), vals[:, 4:])


@pytest.mark.parametrize(
    "header, match",
    [
        pytest.param("a b c U_x U_y U_z", r"h\.txt:1: the header line must start with 'x y z'", id="no-xyz"),
        pytest.param("0.5 0.5 0.5 1 2 3", r"must start with 'x y z'", id="no-header"),
        pytest.param("x y z", r"names no field after 'x y z'", id="coords-only"),
        pytest.param("x y z U_fluid 2", r"field 'U_fluid' has length 2.*scalar \(1\) or a vector \(3\)", id="length"),
        pytest.param("x y z T 1 T 1", r"field 'T' appears twice", id="dup-pair"),
        pytest.param("x y z T T", r"variable 'T' appears twice", id="dup-column"),
        pytest.param("x y z U_x 1.5", r"the number '1.5' where a column name was expected", id="number"),
    ],
)
def test_bad_headers(tmp_path, grid4, header, match):
    f = write(tmp_path / "h.txt", header + "\n0 0 0 1 1 1\n")
    with pytest.raises(FieldFileError, match=match):
        text.read_text(f, grid=grid4)


def test_header_after_blank_lines_and_empty_file(tmp_path, grid4):
    f = write(tmp_path / "e.txt", "\n\n   \n")
    with pytest.raises(FieldFileError, match=r"e\.txt: the file is empty"):
        text.read_header(f)
    g = write(tmp_path / "g.txt", "\n\nx y z T\n")
    assert text.read_header(g) == [("T", 1)]
    with pytest.raises(FieldFileError, match=r"g\.txt: the file has no data lines after the header"):
        text.read_text(g, grid=grid4)


# -- malformed lines -----------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, match",
    [
        pytest.param("0.5 0.5 0.5 1 2", r"f\.txt:5: line has 5 columns but the header has 6", id="short"),
        pytest.param("0.5 0.5 0.5 1 2 3 4", r"f\.txt:5: line has 7 columns but the header has 6", id="long"),
        pytest.param("0.5 0.5 0.5 1 abc 3", r"f\.txt:5: 'abc' is not a number \(column 5, 'U_y'\)", id="word"),
        pytest.param("0.5 0.5 0.5 1 1.2.3 3", r"f\.txt:5: '1\.2\.3' is not a number", id="two-points"),
        pytest.param("0.5 0.5 0.5 1 2 3e", r"f\.txt:5: '3e' is not a number \(column 6, 'U_z'\)", id="no-exponent"),
        pytest.param("0.5 0.5 0.5 nan 2 3", r"f\.txt:5: value 'nan' is not finite.*\(column 4, 'U_x'\)", id="nan"),
        pytest.param("0.5 0.5 0.5 1 -inf 3", r"f\.txt:5: value '-inf' is not finite", id="inf"),
        pytest.param(
            "0.5 0.5 0.5 1 2 1e400", r"f\.txt:5: value '1e400' overflows to infinity \(column 6", id="overflow"
        ),
        pytest.param("0.5 0.5 0.5 1 2 1_0", r"f\.txt:5: '1_0' is not a plain decimal number", id="underscore"),
        pytest.param(
            "0.5 0.5 0.5 1 2 1.0D+00",
            r"'1\.0D\+00' is not a number \(a Fortran exponent\? write '1\.0e\+00'\)",
            id="fortran",
        ),
    ],
)
def test_malformed_lines_name_file_and_physical_line(tmp_path, bad, match):
    # line 1 header, line 2 data, line 3 blank, line 4 data, line 5 bad
    grid = Grid([0, 0, 0], [1, 1, 3], (1, 1, 3))
    f = write(tmp_path / "f.txt", f"x y z U_x U_y U_z\n0.5 0.5 1.5 0 0 0\n\n0.5 0.5 2.5 0 0 0\n{bad}\n")
    with pytest.raises(FieldFileError, match=match):
        text.read_text(f, grid=grid)


def test_whitespace_crlf_tabs_blank_lines_and_no_final_newline(tmp_path):
    grid = Grid([0, 0, 0], [2, 1, 1], (2, 1, 1))
    f = tmp_path / "w.txt"
    f.write_bytes(b"x y z\tT\r\n\r\n  0.5\t0.5 0.5   1.5 \r\n\n\t\n1.5 0.5 0.5 -2")
    ds = text.read_text(f, grid=grid)
    np.testing.assert_array_equal(ds["T"].values.ravel(), [1.5, -2.0])


# -- exact mode --------------------------------------------------------------------------


def test_exact_mode_takes_any_point_inside_the_bin(tmp_path, grid4):
    # the page: "any coordinate inside the bin"; a point on the hi face belongs to the last bin
    f = write(
        tmp_path / "f.txt",
        "x y z T\n-0.9 -0.1 0.0 1\n-0.2 0.7 0.99 2\n1.0 -1.0 1.0 3\n0.5 1.0 0.5 4\n",
    )
    ds = text.read_text(f, grid=grid4)
    np.testing.assert_array_equal(ds["T"].values[:, :, 0], [[1, 2], [3, 4]])


def test_exact_mode_point_outside(tmp_path, grid4):
    f = write(tmp_path / "f.txt", "x y z T\n-0.5 -0.5 0.5 1\n-0.5 0.5 0.5 1\n0.5 -0.5 1.25 1\n0.5 0.5 0.5 1\n")
    with pytest.raises(
        FieldFileError,
        match=r"f\.txt:4: point \(0\.5, -0\.5, 1\.25\) lies outside the grid, which spans \(-1, -1, 0\) to \(1, 1, 1\)",
    ):
        text.read_text(f, grid=grid4)


def test_exact_mode_bin_set_twice_names_both_lines(tmp_path, grid4):
    f = write(
        tmp_path / "f.txt",
        "x y z T\n-0.5 -0.5 0.5 1\n\n0.5 0.5 0.5 2\n-0.5 0.5 0.5 3\n0.7 0.2 0.1 4\n0.5 -0.5 0.5 5\n",
    )
    with pytest.raises(
        FieldFileError,
        match=r"f\.txt:6: point \(0\.7, 0\.2, 0\.1\) falls in cell \(1, 1, 0\) centred at \(0\.5, 0\.5, 0\.5\), "
        r"which line 4 already set",
    ):
        text.read_text(f, grid=grid4)


def test_exact_mode_missing_bins(tmp_path, grid4):
    f = write(tmp_path / "f.txt", "x y z T\n-0.5 -0.5 0.5 1\n0.5 0.5 0.5 4\n")
    with pytest.raises(
        FieldFileError,
        match=r"f\.txt: cell \(0, 1, 0\) centred at \(-0\.5, 0\.5, 0\.5\) received no point "
        r"\(2 of 4 cells received no point\)",
    ):
        text.read_text(f, grid=grid4)
    g = write(tmp_path / "g.txt", "x y z T\n-0.5 -0.5 0.5 1\n-0.5 0.5 0.5 2\n0.5 -0.5 0.5 3\n")
    with pytest.raises(FieldFileError, match=r"cell \(1, 1, 0\) centred at \(0\.5, 0\.5, 0\.5\) received no point;"):
        text.read_text(g, grid=grid4)


def test_exact_mode_binsize_that_does_not_divide_the_region(tmp_path, rng):
    # L = (1, 0.7, 0.3), b = 0.13: 7 x 5 x 2 bins of 1/7, 0.14, 0.15
    grid = Grid.from_region(Block(0, 1, 0, 0.7, 0, 0.3), 0.13)
    assert grid.shape == (7, 5, 2)
    vals = rng.standard_normal((grid.ncells, 3))
    # points anywhere inside their bins, in shuffled order
    pts = grid.center_points() + (rng.random((grid.ncells, 3)) - 0.5) * 0.9 * grid.spacing
    order = rng.permutation(grid.ncells)
    rows = [" ".join(repr(float(v)) for v in np.r_[pts[i], vals[i]]) for i in order]
    f = write(tmp_path / "f.txt", "x y z U_x U_y U_z\n" + "\n".join(rows) + "\n")
    ds = flowseq.read_field(f, region=Block(0, 1, 0, 0.7, 0, 0.3), binsize=0.13)
    np.testing.assert_array_equal(ds["U_fluid"].values.reshape(-1, 3), vals)


# -- interpolate mode ---------------------------------------------------------------------


def test_interpolate_fills_a_row_in_passes(tmp_path):
    # the SPEC's example: 5 bins, only the ends defined (0 and 8) -> 0 0 4 8 8
    grid = Grid([0, 0, 0], [5, 1, 1], (5, 1, 1))
    f = write(tmp_path / "row.txt", "x y z T\n0.5 0.5 0.5 0\n4.5 0.5 0.5 8\n")
    ds = text.read_text(f, grid=grid, interpolate=True)
    np.testing.assert_array_equal(ds["T"].values.ravel(), [0, 0, 4, 8, 8])


def test_interpolate_fills_a_plane_by_hand(tmp_path):
    # 3 x 3 cells, (0,0) = 9 and (2,2) = 0 defined.
    # pass 1: (1,0), (0,1) <- 9; (2,1), (1,2) <- 0.
    # pass 2: (1,1) <- mean(9, 9, 0, 0) = 4.5; (2,0) <- mean(9, 0); (0,2) <- mean(9, 0).
    grid = Grid([0, 0, 0], [3, 3, 1], (3, 3, 1))
    f = write(tmp_path / "p.txt", "x y z U_x U_y U_z\n0.5 0.5 0.5 9 1 -9\n2.5 2.5 0.5 0 1 0\n")
    ds = text.read_text(f, grid=grid, interpolate=True)
    expected = np.array([[9, 9, 4.5], [9, 4.5, 0], [4.5, 0, 0]])
    np.testing.assert_array_equal(ds["U_fluid"].values[:, :, 0, 0], expected)
    np.testing.assert_array_equal(ds["U_fluid"].values[:, :, 0, 1], 1.0)
    np.testing.assert_array_equal(ds["U_fluid"].values[:, :, 0, 2], -expected)
    assert ds.attrs["read_mode"] == "interpolate"


def test_fill_uses_only_neighbours_defined_before_the_pass():
    # 1 x 4 x 1 row with the first cell 1: a single pass must not chain 1 -> 1 -> 1 in one go,
    # but the result is the same; check pass count and an asymmetric 3-D case against a direct loop
    values = np.array([[1.0], [0], [0], [0]])
    assert fill_from_neighbours(values, np.array([1, 0, 0, 0], bool), (1, 4, 1)) == 3
    np.testing.assert_array_equal(values.ravel(), 1.0)

    rng = np.random.default_rng(3)
    shape = (4, 3, 5)
    v = rng.standard_normal(60)
    defined = rng.random(60) < 0.15
    defined[7] = True
    ref = v.copy().reshape(shape)
    known = defined.reshape(shape).copy()
    while not known.all():  # the rule, written naively
        new = ref.copy()
        newly = known.copy()
        for i, j, k in np.argwhere(~known):
            nb = [
                (i + di, j + dj, k + dk)
                for di, dj, dk in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
                if 0 <= i + di < shape[0] and 0 <= j + dj < shape[1] and 0 <= k + dk < shape[2]
            ]
            good = [ref[n] for n in nb if known[n]]
            if good:
                new[i, j, k] = np.mean(good)
                newly[i, j, k] = True
        ref, known = new, newly
    got = v.copy().reshape(-1, 1)
    fill_from_neighbours(got, defined, shape)
    np.testing.assert_allclose(got.reshape(shape), ref, rtol=1e-15)


def test_interpolate_averages_points_and_warns_about_outside_points(tmp_path):
    grid = Grid([0, 0, 0], [2, 1, 1], (2, 1, 1))
    f = write(
        tmp_path / "f.txt",
        "x y z T\n0.2 0.5 0.5 1\n0.9 0.1 0.9 2\n0.5 0.5 0.5 6\n1.5 0.5 0.5 10\n"
        "2.5 0.5 0.5 99\n-0.1 0.5 0.5 99\n1.5 1.5 0.5 99\n",
    )
    with pytest.warns(FlowseqWarning, match=r"f\.txt: 3 of 7 points lie outside the grid .* and were skipped"):
        ds = text.read_text(f, grid=grid, interpolate=True)
    np.testing.assert_array_equal(ds["T"].values.ravel(), [3.0, 10.0])


def test_interpolate_with_no_point_inside_is_an_error(tmp_path):
    grid = Grid([0, 0, 0], [1, 1, 1], (2, 2, 2))
    f = write(tmp_path / "f.txt", "x y z T\n5 5 5 1\n6 5 5 2\n")
    with pytest.raises(
        FieldFileError,
        match=r"f\.txt: none of the 2 points lies inside the grid .* the points span \(5, 5, 5\) to \(6, 5, 5\)",
    ):
        text.read_text(f, grid=grid, interpolate=True)


def test_scattered_points_regular_mesh_false(tmp_path):
    # unstructured cell centres: bin means, computed here a second way with bincount
    rng = np.random.default_rng(11)
    grid = Grid([0, 0, 0], [1, 2, 1], (2, 3, 2))
    pts = rng.random((400, 3)) * [1, 2, 1]
    vals = rng.standard_normal((400, 3))
    f = tmp_path / "s.txt"
    np.savetxt(f, np.hstack([pts, vals]), header="x y z U_x U_y U_z", comments="", fmt="%.17g")
    ds = text.read_text(f, grid=grid, regular_mesh=False)
    flat = grid.flat_indices(pts)
    counts = np.bincount(flat, minlength=grid.ncells)
    assert counts.min() > 0
    for c in range(3):
        mean = np.bincount(flat, weights=vals[:, c], minlength=grid.ncells) / counts
        np.testing.assert_allclose(ds["U_fluid"].values[..., c].ravel(), mean, rtol=1e-12)


# -- grid inference -------------------------------------------------------------------------


def test_infer_grid_from_lattice_points(tmp_path, rng):
    grid = Grid([-1, 0, 2], [1, 3, 2.5], (4, 3, 2))
    vals = rng.standard_normal((grid.ncells, 4))
    rows = lines_for(grid, vals, "%.8g")
    rows = [rows[i] for i in rng.permutation(len(rows))]
    f = write(tmp_path / "f.txt", "x y z U_fluid 3 rho_fluid 1\n" + "\n".join(rows) + "\n")
    ds = flowseq.read_field(f, grid="infer")
    got = Grid.from_dataset(ds)
    assert got.shape == (4, 3, 2)
    assert got.isclose(grid, rtol=1e-7)
    np.testing.assert_allclose(ds["rho_fluid"].values.ravel(), vals[:, 3], rtol=1e-7)


def test_infer_grid_single_cell_axis(tmp_path):
    # one z value: that axis gets the smallest spacing of the others (0.5)
    f = write(tmp_path / "f.txt", "x y z T\n0 0 7 1\n0 1 7 2\n0.5 0 7 3\n0.5 1 7 4\n")
    ds = text.read_text(f, grid="infer")
    g = Grid.from_dataset(ds)
    assert g.shape == (2, 2, 1)
    np.testing.assert_allclose(g.lo, [-0.25, -0.5, 6.75])
    np.testing.assert_allclose(g.hi, [0.75, 1.5, 7.25])
    np.testing.assert_array_equal(ds["T"].values[:, :, 0], [[1, 2], [3, 4]])


@pytest.mark.parametrize(
    "rows, match",
    [
        pytest.param(
            ["0 0 0 1", "1 0 0 1", "3 0 0 1"],
            r"f\.txt: the 3 distinct x coordinates of the points are not evenly spaced \(steps from 1 to 2\); "
            r"grid='infer' needs points that are the centres of a regular lattice; otherwise give region= and binsize=",
            id="uneven",
        ),
        pytest.param(
            ["0 0 0 1", "1 0 0 1", "0 1 0 1"],
            r"the points have 2 x 2 x 1 distinct x, y, z coordinates, a lattice of 4 cells, but the file has 3 points",
            id="missing",
        ),
        pytest.param(
            ["0 0 0 1", "1 0 0 1", "0 1 0 1", "0 1 0 2"],
            r"f\.txt:5: point \(0, 1, 0\) falls in cell \(0, 1, 0\) .* which line 4 already set.*"
            r"while reading with grid='infer'",
            id="duplicate",
        ),
    ],
)
def test_infer_grid_failures(tmp_path, rows, match):
    f = write(tmp_path / "f.txt", "x y z T\n" + "\n".join(rows) + "\n")
    with pytest.raises(FieldFileError, match=match):
        text.read_text(f, grid="infer")


def test_infer_grid_parse_errors_have_no_lattice_hint(tmp_path):
    f = write(tmp_path / "f.txt", "x y z T\n0 0 0 1\n1 0 0 x\n")
    with pytest.raises(FieldFileError, match=r"f\.txt:3: 'x' is not a number \(column 4, 'T'\)$"):
        text.read_text(f, grid="infer")


def test_infer_grid_with_scattered_points_is_refused(tmp_path):
    f = write(tmp_path / "f.txt", "x y z T\n0 0 0 1\n")
    with pytest.raises(FlowseqError, match=r"grid='infer' needs points on a regular lattice.*regular_mesh=False"):
        text.read_text(f, grid="infer", regular_mesh=False)
    with pytest.raises(FlowseqError, match=r"grid must be a Grid or 'infer', got 'guess'"):
        text.read_text(f, grid="guess")


# -- coordinates file ----------------------------------------------------------------------


def test_coordinates_file_matches_the_reference_page(tmp_path, grid4):
    out = text.write_coords(grid4, tmp_path / "coords.txt")
    assert out.read_text() == REF_COORDS
    flowseq.write_coords(grid4, tmp_path / "c2.txt")
    assert (tmp_path / "c2.txt").read_text() == REF_COORDS


@pytest.mark.parametrize(
    "region, binsize",
    [
        pytest.param(Block(0, 1, 0, 0.7, 0, 0.3), 0.13, id="not-dividing"),
        pytest.param(Block(-2e-4, 1e-4, 0, 1e-4, 5, 5.0001), 3.3e-5, id="tiny-cells"),
        pytest.param(Block(1e5, 1e5 + 3, -1, 1, 0, 1), [0.7, 0.5, 0.3], id="far-from-origin"),
    ],
)
def test_coordinates_file_filled_reads_back_exactly(tmp_path, rng, region, binsize):
    grid = Grid.from_region(region, binsize)
    coords = text.write_coords(grid, tmp_path / "coords.txt")
    lines = coords.read_text().splitlines()
    assert lines[0] == "x y z" and len(lines) == grid.ncells + 1
    vals = rng.standard_normal((grid.ncells, 3))
    filled = ["x y z U_x U_y U_z"] + [f"{ln} {a!r} {b!r} {c!r}" for ln, (a, b, c) in zip(lines[1:], vals.tolist())]
    f = write(tmp_path / "u.txt", "\n".join(filled) + "\n")
    ds = flowseq.read_field(f, region=region, binsize=binsize)
    np.testing.assert_array_equal(ds["U_fluid"].values.reshape(-1, 3), vals)
    printed = np.loadtxt(coords, skiprows=1).reshape(-1, 3)
    np.testing.assert_allclose(printed, grid.center_points(), rtol=0, atol=1e-6 * grid.spacing.min())


def test_coordinates_file_refuses_to_overwrite(tmp_path, grid4):
    text.write_coords(grid4, tmp_path / "c.txt")
    with pytest.raises(OutputExistsError, match=r"c\.txt exists; pass force=True"):
        text.write_coords(grid4, tmp_path / "c.txt")
    text.write_coords(Grid([0, 0, 0], [1, 1, 1], (1, 1, 1)), tmp_path / "c.txt", force=True)
    assert (tmp_path / "c.txt").read_text() == "x y z\n0.500000 0.500000 0.500000\n"
    with pytest.raises(FlowseqError, match=r"write_coords needs a Grid, got Block"):
        text.write_coords(Block(0, 1, 0, 1, 0, 1), tmp_path / "d.txt")


# -- writing -------------------------------------------------------------------------------


def test_write_then_read_is_identical(tmp_path, rng):
    grid = Grid.from_region(Block(0, 1, 0, 0.7, -0.3, 0.3), 0.13)
    ds = flowseq.make_field(
        grid,
        {
            "U_fluid": rng.standard_normal(grid.shape + (3,)) * 10.0 ** rng.integers(-30, 30, grid.shape + (3,)),
            "rho_fluid": rng.random(grid.shape) * 1000,
            "vort": rng.standard_normal(grid.shape + (3,)),
            "k": np.zeros(grid.shape) - 0.0,
        },
    )
    path = text.write_text(ds, tmp_path / "f.txt")
    header = path.read_text().splitlines()[0]
    assert header == "x y z U_x U_y U_z rho_fluid vort_x vort_y vort_z k"
    back = flowseq.read_field(path, grid=grid)
    assert Grid.from_dataset(back) == grid
    for name in ds.data_vars:
        np.testing.assert_array_equal(back[name].values, ds[name].values)
        assert back[name].dims == ds[name].dims
    # and again through the public writer, then with the inferred grid
    flowseq.write_field(back, tmp_path / "g.txt")
    assert (tmp_path / "g.txt").read_bytes() == path.read_bytes()
    inferred = text.read_text(path, grid="infer")
    assert Grid.from_dataset(inferred).isclose(grid)
    np.testing.assert_array_equal(inferred["U_fluid"].values, ds["U_fluid"].values)


def test_write_text_errors(tmp_path, grid4):
    ds = flowseq.make_field(grid4, {"T": np.ones(grid4.shape)})
    text.write_text(ds, tmp_path / "a.txt")
    with pytest.raises(OutputExistsError, match=r"a\.txt exists"):
        text.write_text(ds, tmp_path / "a.txt")
    seq = flowseq.make_field(grid4, {"T": np.ones((2,) + grid4.shape)}, time=[0, 1])
    with pytest.raises(FieldError, match=r"holds one frame but the dataset has 2 times; write one with ds\.isel"):
        text.write_text(seq, tmp_path / "b.txt")
    bad = flowseq.make_field(grid4, {"T": np.array([[[1.0], [np.nan]], [[1.0], [1.0]]])})
    with pytest.raises(FieldError, match=r"variable 'T' is not finite at cell \(0, 1, 0\) \(1 cells\)"):
        text.write_text(bad, tmp_path / "c.txt")
    u = flowseq.make_field(grid4, {"U": np.ones(grid4.shape + (3,))})
    with pytest.raises(FieldError, match=r"vector 'U' would be written as U_x U_y U_z"):
        text.write_text(u, tmp_path / "d.txt")
    assert not (tmp_path / "b.txt").exists() and not (tmp_path / "c.txt").exists()
    # a one-frame sequence is written as its frame
    one = flowseq.make_field(grid4, {"T": np.full((1,) + grid4.shape, 2.0)}, time=[0.5])
    text.write_text(one, tmp_path / "e.txt")
    np.testing.assert_array_equal(text.read_text(tmp_path / "e.txt", grid=grid4)["T"].values, 2.0)


# -- number parsing and the chunked reader ------------------------------------------------------


def _random_tokens(rng, n):
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-320, 300, n)
    fmts = ["%.6e", "%.8g", "%g", "%.17g", "%.15g", "%.20e", "%.3f", "%.25g", "%E"]
    toks = [fmts[i % len(fmts)] % v for i, v in enumerate(x)]
    toks += [repr(float(v)) for v in x[: n // 4]]
    # random digit strings, up to 30 digits, any exponent (subnormals included)
    for _ in range(n // 2):
        digits = "".join(rng.choice(list("0123456789"), rng.integers(1, 31)))
        k = rng.integers(0, len(digits) + 1)
        e = rng.integers(-340, 300 - k)
        toks.append(f"{rng.choice(['', '-', '+'])}{digits[:k]}.{digits[k:]}e{e}" if k < len(digits) else digits)
    toks += ["9007199254740993", "2.2250738585072011e-308", "4.9406564584124654e-324", "1.7976931348623157e308",
             "0.1", "-0", "+.5", "5.", "0e999999", "1e-999999", "123456789012345678901234567890", "0.000000000000000000000000000123"]  # fmt: skip
    return toks


def test_parse_numbers_equals_float(rng):
    toks = _random_tokens(rng, 20000)
    got = _tokenize.parse_numbers(" ".join(toks))
    want = np.array([float(t) for t in toks])
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))  # bit for bit, signed zeros too


def test_file_reader_parses_like_float_across_chunks_and_batches(tmp_path, rng):
    toks = _random_tokens(rng, 6000)
    n = len(toks) // 3 * 3
    want = np.array([float(t) for t in toks[:n]]).reshape(-1, 3)
    f = tmp_path / "n.txt"
    body = "\n".join(" ".join(row) for row in np.array(toks[:n]).reshape(-1, 3))
    f.write_text("a b c\n" + body + "\n")
    for threads in (0, 2):
        for chunk, batch in ((1 << 20, 1 << 16), (97, 5)):  # tiny chunks: lines cut at chunk ends, buffer growth
            reader = _parse.RowReader(
                f, offset=6, first_line=2, colmap=[0, 1, 2], names="abc", chunk_bytes=chunk, batch_rows=batch,
                threads=threads,
            )  # fmt: skip
            parts, lines = [], []
            for vals, ln in reader:
                parts.append(vals.copy())
                lines.append(ln.copy())
            got = np.concatenate(parts)
            assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
            np.testing.assert_array_equal(np.concatenate(lines), np.arange(2, 2 + len(want)))


def test_reader_error_after_many_lines_reports_its_line(tmp_path):
    grid = Grid([0, 0, 0], [1, 1, 1], (10, 10, 10))
    rows = lines_for(grid, np.zeros(1000), "%.6e")
    rows[876] = rows[876].replace("0.000000e+00", "zero")
    f = write(tmp_path / "f.txt", "x y z T\n" + "\n".join(rows) + "\n")
    with pytest.raises(FieldFileError, match=r"f\.txt:878: 'zero' is not a number \(column 4, 'T'\)"):
        text.read_text(f, grid=grid)
    reader = _parse.RowReader(
        f, offset=8, first_line=2, colmap=[0, 1, 2, 3], names="xyzT", chunk_bytes=300, batch_rows=7
    )
    seen = 0
    with pytest.raises(FieldFileError, match=r"f\.txt:878: 'zero'"):
        for vals, _ in reader:
            seen += len(vals)
    assert seen == 876  # every good line before the bad one was delivered


def test_progress_bar_and_public_dispatch(tmp_path, grid4, capsys):
    f = write(tmp_path / "f.dat", "x y z T\n" + "\n".join(lines_for(grid4, np.arange(4.0))) + "\n")
    ds = flowseq.read_field(f, grid=grid4, progress=True)
    np.testing.assert_array_equal(ds["T"].values.ravel(), np.arange(4.0))
    assert "f.dat" in capsys.readouterr().err


def test_large_frame_reads_in_batches(tmp_path, rng):
    # more lines than one batch and a value written in every style
    grid = Grid([0, 0, 0], [1, 1, 1], (40, 40, 50))
    vals = rng.standard_normal((grid.ncells, 3))
    pts = grid.center_points()
    f = tmp_path / "big.txt"
    with open(f, "w") as fh:
        fh.write("x y z U_x U_y U_z\n")
        block = np.hstack([pts, vals])
        fh.write(("%.17g %.17g %.17g %.17g %.17g %.17g\n" * grid.ncells) % tuple(block.ravel().tolist()))
    assert grid.ncells > _parse.BATCH_ROWS
    ds = text.read_text(f, grid=grid)
    np.testing.assert_array_equal(ds["U_fluid"].values.reshape(-1, 3), vals)
    assert math.prod(ds["U_fluid"].shape) == 3 * grid.ncells


def test_error_while_workers_parse_ahead_stops_them(tmp_path):
    import threading

    grid = Grid([0, 0, 0], [1, 1, 1], (20, 20, 20))
    rows = lines_for(grid, np.zeros(grid.ncells), "%.6e")
    rows[10] = "5 5 5 0"  # outside, early in the file
    f = write(tmp_path / "f.txt", "x y z T\n" + "\n".join(rows) + "\n")
    before = threading.active_count()
    reader = _parse.RowReader(f, offset=8, first_line=2, colmap=[0, 1, 2, 3], names="xyzT", chunk_bytes=4096, threads=2)
    from flowseq.io import _binning

    with pytest.raises(FieldFileError, match=r"f\.txt:12: point \(5, 5, 5\) lies outside the grid"):
        _binning.run(reader, _binning.ExactBinner(grid, [("T", 0, 1)], f))
    assert threading.active_count() == before
