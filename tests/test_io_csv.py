"""CSV field exports: ParaView- and Fluent-style headers, column mappings, presets, errors."""

from __future__ import annotations

import numpy as np
import pytest

import flowseq
from flowseq import Block, Grid
from flowseq.errors import FieldFileError, FlowseqError, FlowseqWarning
from flowseq.io import csv_


@pytest.fixture
def grid():
    return Grid.from_region(Block(0, 2, 0, 1, 0, 3), 1.0)  # 2 x 1 x 3 cells


@pytest.fixture
def values(grid, rng):
    return rng.standard_normal((grid.ncells, 4))  # U_x U_y U_z rho


def paraview_csv(path, grid, values, *, sep=":"):
    # ParaView's "Save Data" of cell centres: quoted headers, extra arrays, points last
    pts = grid.center_points()
    lines = [
        f'"U{sep}0","U{sep}1","U{sep}2","p","rho","vtkValidPointMask","Points{sep}0","Points{sep}1","Points{sep}2"'
    ]
    for (ux, uy, uz, rho), (x, y, z) in zip(values.tolist(), pts.tolist()):
        lines.append(f"{ux!r},{uy!r},{uz!r},0.5,{rho!r},1,{x!r},{y!r},{z!r}")
    path.write_text("\n".join(lines) + "\n")
    return path


def fluent_csv(path, grid, values):
    # Fluent ASCII export: node numbers, spaces after the commas, %e numbers
    pts = grid.center_points()
    lines = ["nodenumber, x-coordinate, y-coordinate, z-coordinate, x-velocity, y-velocity, z-velocity, density"]
    for i, ((x, y, z), (ux, uy, uz, rho)) in enumerate(zip(pts.tolist(), values.tolist())):
        lines.append(f"{i + 1:10d}, {x:.15e}, {y:.15e}, {z:.15e}, {ux:.15e}, {uy:.15e}, {uz:.15e}, {rho:.15e}")
    path.write_text("\n".join(lines) + "\n")
    return path


def check(ds, values, rtol=0.0):
    np.testing.assert_allclose(ds["U_fluid"].values.reshape(-1, 3), values[:, :3], rtol=rtol, atol=0)
    np.testing.assert_allclose(ds["rho_fluid"].values.ravel(), values[:, 3], rtol=rtol, atol=0)


@pytest.mark.parametrize("sep", [":", "_"])
def test_paraview_export_explicit_preset_and_auto(tmp_path, grid, values, sep):
    f = paraview_csv(tmp_path / "pv.csv", grid, values, sep=sep)
    mapping = {
        "x": f"Points{sep}0", "y": f"Points{sep}1", "z": f"Points{sep}2",
        "U_x": f"U{sep}0", "U_y": f"U{sep}1", "U_z": f"U{sep}2", "rho_fluid": "rho",
    }  # fmt: skip
    for columns in (mapping, "paraview", None, "auto"):
        ds = csv_.read_csv(f, columns=columns, grid=grid)
        check(ds, values)
        assert sorted(ds.data_vars) == ["U_fluid", "rho_fluid"]  # p and vtkValidPointMask are ignored
        assert ds.attrs["source_format"] == "csv"
    # through the public reader, which dispatches on the suffix
    ds = flowseq.read_field(f, region=Block(0, 2, 0, 1, 0, 3), binsize=1.0)
    check(ds, values)
    assert ds.attrs["csv_columns"].startswith(f"x=Points{sep}0")


def test_fluent_export(tmp_path, grid, values):
    f = fluent_csv(tmp_path / "fl.csv", grid, values)
    for columns in ("fluent", None):
        check(csv_.read_csv(f, columns=columns, grid=grid), values, rtol=1e-15)
    explicit = {
        "x": "x-coordinate", "y": "y-coordinate", "z": "z-coordinate",
        "U_x": "x-velocity", "U_y": "y-velocity", "U_z": "z-velocity",
    }  # fmt: skip
    ds = flowseq.read_field(f, grid=grid, columns=explicit)
    assert list(ds.data_vars) == ["U_fluid"]
    # the numbers are read as float() reads them
    want = np.array([[float(t) for t in ln.split(",")[4:7]] for ln in f.read_text().splitlines()[1:]])
    np.testing.assert_array_equal(ds["U_fluid"].values.reshape(-1, 3), want)


def test_vector_by_base_name_and_extra_fields(tmp_path, grid, values):
    f = paraview_csv(tmp_path / "pv.csv", grid, values)
    ds = csv_.read_csv(
        f, columns={"x": "Points:0", "y": "Points:1", "z": "Points:2", "U_fluid": "U", "p": "p"}, grid=grid
    )
    np.testing.assert_array_equal(ds["U_fluid"].values.reshape(-1, 3), values[:, :3])
    np.testing.assert_array_equal(ds["p"].values, 0.5)


def test_missing_column_lists_the_headers(tmp_path, grid, values):
    f = paraview_csv(tmp_path / "pv.csv", grid, values)
    with pytest.raises(
        FieldFileError,
        match=r"pv\.csv:1: column 'velocity:0' \(for U_x\) is not in the header; available columns: "
        r"'U:0', 'U:1', 'U:2', 'p', 'rho', 'vtkValidPointMask', 'Points:0'",
    ):
        csv_.read_csv(
            f,
            columns={
                "x": "Points:0",
                "y": "Points:1",
                "z": "Points:2",
                "U_x": "velocity:0",
                "U_y": "U:1",
                "U_z": "U:2",
            },
            grid=grid,
        )
    with pytest.raises(
        FieldFileError, match=r"the fluent preset finds no column for x \('x-coordinate'\).*the header has 'U:0'"
    ):
        csv_.read_csv(f, columns="fluent", grid=grid)


def test_mapping_errors(tmp_path, grid, values):
    f = paraview_csv(tmp_path / "pv.csv", grid, values)
    with pytest.raises(FlowseqError, match=r"columns must map 'z' to the coordinate columns"):
        csv_.read_csv(f, columns={"x": "Points:0", "y": "Points:1", "U_fluid": "U"}, grid=grid)
    with pytest.raises(FlowseqError, match=r"columns maps U_x, U_y but not U_z; a vector needs all three"):
        csv_.read_csv(
            f, columns={"x": "Points:0", "y": "Points:1", "z": "Points:2", "U_x": "U:0", "U_y": "U:1"}, grid=grid
        )
    with pytest.raises(FlowseqError, match=r"columns maps only the coordinates"):
        csv_.read_csv(f, columns={"x": "Points:0", "y": "Points:1", "z": "Points:2"}, grid=grid)
    with pytest.raises(FlowseqError, match=r"unknown CSV preset 'openfoam'; choose one of 'paraview', 'fluent'"):
        csv_.read_csv(f, columns="openfoam", grid=grid)


def test_auto_detection_failure(tmp_path, grid):
    f = tmp_path / "odd.csv"
    f.write_text("a,b,c,d\n1,2,3,4\n")
    with pytest.raises(
        FieldFileError,
        match=r"odd\.csv:1: cannot tell which columns hold the coordinates and the velocity; the header has 'a', 'b', 'c', 'd'",
    ):
        flowseq.read_field(f, grid=grid)


def test_bad_lines(tmp_path):
    grid = Grid([0, 0, 0], [1, 1, 2], (1, 1, 2))
    head = "x,y,z,T,label\n0.5,0.5,0.5,1,a b c\n"
    cases = [
        ("0.5,0.5,1.5,,x", r"b\.csv:3: empty value in column 4 \('T'\)"),
        ("0.5,0.5,1.5,abc,x", r"b\.csv:3: 'abc' is not a number \(column 4, 'T'\)"),
        ("0.5,0.5,1.5,1 2,x", r"b\.csv:3: '1 2' is not a number \(column 4, 'T'\)"),
        ("0.5,0.5,1.5,nan,x", r"b\.csv:3: value 'nan' is not finite"),
        ("0.5,0.5,1.5,1", r"b\.csv:3: line has 4 columns but the header has 5 .*','-separated"),
        ("0.5,0.5,1.5,1,x,y", r"b\.csv:3: line has 6 columns but the header has 5"),
    ]
    cols = {"x": "x", "y": "y", "z": "z", "T": "T"}
    for line, match in cases:
        f = tmp_path / "b.csv"
        f.write_text(head + line + "\n")
        with pytest.raises(FieldFileError, match=match):
            csv_.read_csv(f, columns=cols, grid=grid)
    # a text label in an unmapped column, spaces and one trailing comma are fine
    f.write_text('x, y, z, T, label,\n 0.5 , 0.5, 0.5, 1, a b c,\r\n\n0.5,0.5,1.5,2,"q",\n')
    ds = csv_.read_csv(f, columns=cols, grid=grid)
    np.testing.assert_array_equal(ds["T"].values.ravel(), [1, 2])


def test_semicolon_separator_and_interpolate(tmp_path):
    grid = Grid([0, 0, 0], [3, 1, 1], (3, 1, 1))
    f = tmp_path / "s.csv"
    f.write_text(
        '"x";"y";"z";"U_x";"U_y";"U_z"\n0.2;0.5;0.5;1;0;0\n0.8;0.5;0.5;3;0;0\n2.5;0.5;0.5;5;0;0\n9;9;9;0;0;0\n'
    )
    with pytest.warns(FlowseqWarning, match=r"1 of 4 points lie outside the grid"):
        ds = csv_.read_csv(f, columns=None, grid=grid, interpolate=True, delimiter=";")
    # bin means 2 and 5, the middle bin filled with their mean
    np.testing.assert_array_equal(ds["U_fluid"].values[:, 0, 0, 0], [2.0, 3.5, 5.0])
    with pytest.raises(FlowseqError, match=r"delimiter must be one separator character"):
        csv_.read_csv(f, columns=None, grid=grid, delimiter="ab")


def test_csv_exact_mode_errors_and_inferred_grid(tmp_path, grid, values):
    f = paraview_csv(tmp_path / "pv.csv", grid, values)
    small = Grid.from_region(Block(0, 1, 0, 1, 0, 3), 1.0)
    with pytest.raises(FieldFileError, match=r"pv\.csv:5: point \(1\.5, 0\.5, 0\.5\) lies outside the grid"):
        csv_.read_csv(f, columns="paraview", grid=small)
    ds = csv_.read_csv(f, columns="paraview", grid="infer")
    assert Grid.from_dataset(ds).isclose(grid)
    check(ds, values)


@pytest.mark.parametrize("interpolate", [True, False])
def test_inferred_grid_reads_twice_under_one_progress_bar(tmp_path, grid, values, interpolate, monkeypatch):
    # the lattice pass and the value pass tick one bar, whose total is both passes' bytes
    import tqdm.auto

    bars = []

    class Bar(tqdm.auto.tqdm):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            bars.append(self)

    monkeypatch.setattr(tqdm.auto, "tqdm", Bar)
    f = paraview_csv(tmp_path / "f.csv", grid, values)
    header = len(f.read_text().splitlines()[0]) + 1
    ds = flowseq.read_field(f, grid="infer", interpolate=interpolate, progress=True)
    check(ds, values)
    assert len(bars) == 1
    assert "grid, then values" in bars[0].desc
    assert bars[0].total == bars[0].n == 2 * (f.stat().st_size - header)
