"""CF-1.8 compliance of every NetCDF file flowseq writes, and the CLI on CFD outputs (issue 14)."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
import xarray as xr

pytest.importorskip("scipy")
pytest.importorskip("foamlib")

from cfd_cases import block_mesh, linear_u, write_case  # noqa: E402

import flowseq  # noqa: E402
from flowseq.cli import main  # noqa: E402
from flowseq.io.particles import write_forces  # noqa: E402
from flowseq.io.schema import TIME_REFERENCE, cf_time_units  # noqa: E402

REGION = ["0.2", "0.8", "0.2", "0.8", "0.2", "0.8"]


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    mesh = block_mesh([0, 0, 0], [1, 1, 1], (5, 5, 5))
    c = mesh[4]
    fields = {"0": {"U": ("uniform", [0, 0, 0])}}
    fields.update({f"{t:g}": {"U": linear_u(c, t)} for t in (0.5, 1.0, 1.5)})
    return write_case(tmp_path_factory.mktemp("cf") / "case", mesh, fields, binary=True)


def cf_errors(path) -> list:
    """The failed high-priority (error) checks of the IOOS compliance checker, cf:1.8."""
    checker = pytest.importorskip("compliance_checker.runner")
    checker.CheckSuite.load_all_available_checkers()
    report = f"{path}.json"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        checker.ComplianceChecker.run_checker(
            str(path), ["cf:1.8"], 0, "normal", output_filename=report, output_format="json"
        )
    with open(report) as fh:
        result = json.load(fh)["cf:1.8"]
    return [
        (r["name"], r["msgs"]) for r in result["all_priorities"] if r["weight"] == 3 and r["value"][0] < r["value"][1]
    ]


def test_time_units_have_a_reference():
    assert cf_time_units("s") == f"seconds since {TIME_REFERENCE}"
    assert cf_time_units("hours since 2000-01-01") == "hours since 2000-01-01"


def test_field_file(case, tmp_path):
    grid = flowseq.Grid([0.2] * 3, [0.8] * 3, (3, 3, 3))
    ds = flowseq.read_field(case, grid=grid)
    out = flowseq.write_field(ds, tmp_path / "f.nc")
    assert cf_errors(out) == []
    with xr.open_dataset(out, engine="netcdf4") as raw:
        assert raw.attrs["Conventions"] == "CF-1.8"
        assert raw["x"].attrs["units"] == "m" and raw["z"].attrs["positive"] == "up"
    # flowseq's own reader gives the field back as written
    xr.testing.assert_identical(flowseq.read_field(out), ds)


def test_converted_sequence_via_the_cli(case, tmp_path, capsys):
    out = tmp_path / "s.nc"
    args = ["convert", str(case), str(out), "--region", *REGION, "--binsize", "0.2", "--times", "0.5", "1", "-q"]
    assert main(args) == 0
    assert "2 frames" in capsys.readouterr().out
    assert cf_errors(out) == []
    with xr.open_dataset(out, engine="netcdf4", decode_times=False) as raw:
        assert raw["time"].attrs["units"] == f"seconds since {TIME_REFERENCE}"
        np.testing.assert_array_equal(raw["time"].values, [0.5, 1.0])
    with xr.open_dataset(out, engine="netcdf4") as decoded:  # plain xarray: dates from the reference
        assert decoded["time"].values[1] == np.datetime64("1970-01-01T00:00:01")
    seq = flowseq.open_sequence(out)  # flowseq: float seconds
    np.testing.assert_array_equal(seq.times, [0.5, 1.0])
    with xr.open_dataset(out, engine="flowseq") as eng:
        assert eng["time"].dtype == np.float64
    grid = flowseq.Grid.from_region(flowseq.Block(*map(float, REGION)), 0.2)
    np.testing.assert_allclose(
        seq.at(0.75)["U_fluid"].values.reshape(-1, 3), linear_u(grid.center_points(), 0.75), atol=1e-12
    )
    # a decoded dataset writes back to the same seconds
    with xr.open_dataset(out, engine="netcdf4") as decoded:
        again = flowseq.write_field(decoded.load(), tmp_path / "again.nc")
    np.testing.assert_array_equal(flowseq.open_sequence(again).times, [0.5, 1.0])


def test_info_lists_times_fields_and_mesh(case, capsys):
    assert main(["info", str(case)]) == 0
    text = capsys.readouterr().out
    assert "OpenFOAM case, 4 time directories, 125 cells" in text
    assert "times: 0, 0.5, 1, 1.5" in text and "U_fluid (vector)" in text
    assert main(["info", str(case), "--region", *REGION, "--binsize", "0.2", "--mapping", "nearest"]) == 0
    assert "transient sequence of 3 frames" in capsys.readouterr().out


def test_convert_needs_a_grid(case, tmp_path, capsys):
    assert main(["convert", str(case), str(tmp_path / "x.nc")]) == 2
    assert "give the grid with --region and --binsize" in capsys.readouterr().err


def test_drag_and_track_accept_a_case_and_write_cf_files(case, tmp_path):
    particles = tmp_path / "p.csv"
    particles.write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.5,0,0,0,0.001\n0.4,0.6,0.5,0,0,0,0.001\n")
    common = ["--region", *REGION, "--binsize", "0.2", "--fluid_viscosity", "1e-3", "--fluid_density", "1000"]
    forces = tmp_path / "f.nc"
    assert main(["drag", str(case), str(particles), "-o", str(forces), "--time", "1.0", *common]) == 0
    assert cf_errors(forces) == []
    traj = tmp_path / "t.nc"
    args = ["track", str(case), "--particles", str(particles), "--t-end", "1.0", "--dt", "0.1", "-o", str(traj)]
    assert main([*args, *common, "--extrapolation", "hold"]) == 0
    assert cf_errors(traj) == []
    with flowseq.open_trajectories(traj) as t:
        assert t["time"].dtype == np.float64


def test_forces_file_without_time(tmp_path):
    out = write_forces(tmp_path / "f.nc", np.zeros((3, 3)), np.ones((3, 3)))
    assert cf_errors(out) == []
    with xr.open_dataset(out) as ds:
        assert ds["fx"].attrs["units"] == "N" and ds["x"].attrs["units"] == "m"


@pytest.mark.parametrize("unit", ["s", "ms", "min", "h", "d"])
def test_plain_time_unit_inverts_the_cf_units(unit):
    # labels and summaries show the unit alone, not the CF reference
    from flowseq.io.schema import cf_time_units, plain_time_unit

    assert cf_time_units(unit).endswith(" since 1970-01-01 00:00:00")
    assert plain_time_unit(cf_time_units(unit)) == unit
    assert plain_time_unit(None) == "s"


def test_plot_labels_use_the_plain_time_unit():
    from flowseq.tracking.outputs import trajectory_dataset
    from flowseq.tracking.plot import _title, _units

    pos = np.zeros((2, 1, 3))
    ds = trajectory_dataset(np.array([0.0, 4.0]), pos, pos)
    assert ds["time"].attrs["units"].startswith("seconds since")
    length, tunit = _units(ds)
    assert (length, tunit) == ("m", "s")
    assert "t = 0 to 4 s" in _title(ds, None, 1, False, None, tunit)
