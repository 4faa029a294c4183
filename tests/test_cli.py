"""The command line, run in-process: each command, and its error exits."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flowseq
from flowseq.cli import main

REGION = ["-1", "1", "-1", "1", "0", "1"]


@pytest.fixture
def text_field(tmp_path, rng):
    """A 4 x 4 x 2 text field on Block(-1, 1, -1, 1, 0, 1) with bin size 0.5."""
    grid = flowseq.Grid.from_region(flowseq.Block(-1, 1, -1, 1, 0, 1), 0.5)
    ds = flowseq.make_field(
        grid, {"U_fluid": rng.normal(size=grid.shape + (3,)), "rho_fluid": 1 + rng.random(grid.shape)}
    )
    path = tmp_path / "U.txt"
    flowseq.write_field(ds, path)
    return path, ds


def _one_error_line(capsys, match):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flowseq: error: ")
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


def test_coords_reproduces_reference_example(tmp_path, capsys):
    out = tmp_path / "coords.txt"
    assert main(["coords", "--region", *REGION, "--binsize", "1", "-o", str(out)]) == 0
    rows = np.loadtxt(out, skiprows=1)
    assert out.read_text().splitlines()[0].split() == ["x", "y", "z"]
    np.testing.assert_array_equal(rows, [[-0.5, -0.5, 0.5], [-0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.5, 0.5, 0.5]])
    assert "4 bin centres" in capsys.readouterr().out
    # exists: refused in one line, then --force overwrites
    assert main(["coords", "--region", *REGION, "--binsize", "1", "-o", str(out)]) == 2
    _one_error_line(capsys, "exists")
    assert main(["coords", "--region", *REGION, "--binsize", "0.5", "-o", str(out), "--force"]) == 0
    assert len(np.loadtxt(out, skiprows=1)) == 32


def test_convert_text_to_netcdf_with_region(text_field, tmp_path):
    path, ds = text_field
    out = tmp_path / "U.nc"
    assert main(["convert", str(path), str(out), "--region", *REGION, "--binsize", "0.5", "-q"]) == 0
    back = flowseq.read_field(out)
    np.testing.assert_array_equal(back["U_fluid"].values, ds["U_fluid"].values)
    np.testing.assert_array_equal(back["rho_fluid"].values, ds["rho_fluid"].values)
    assert flowseq.Grid.from_dataset(back) == flowseq.Grid.from_dataset(ds)


def test_convert_infers_grid_and_stores_float32(text_field, tmp_path):
    path, ds = text_field
    out = tmp_path / "U32.h5"
    assert main(["convert", str(path), str(out), "--float32", "-q"]) == 0
    back = flowseq.read_field(out)
    assert back["U_fluid"].dtype == np.float32
    np.testing.assert_allclose(back["U_fluid"].values, ds["U_fluid"].values, rtol=1e-7)
    assert flowseq.Grid.from_dataset(back).isclose(flowseq.Grid.from_dataset(ds))


def test_convert_errors(text_field, tmp_path, capsys):
    path, _ = text_field
    assert main(["convert", str(tmp_path / "nope.txt"), str(tmp_path / "o.nc")]) == 2
    _one_error_line(capsys, "no such file")
    out = tmp_path / "o.nc"
    out.write_text("keep me")
    assert main(["convert", str(path), str(out), "-q"]) == 2
    _one_error_line(capsys, "exists; pass --force")
    assert out.read_text() == "keep me"
    # a region that does not hold the points: the reader's error, one line
    assert (
        main(
            [
                "convert",
                str(path),
                str(tmp_path / "p.nc"),
                "--region",
                "0",
                "1",
                "0",
                "1",
                "0",
                "1",
                "--binsize",
                "0.5",
                "-q",
            ]
        )
        == 2
    )
    _one_error_line(capsys, "U.txt:")
    assert not (tmp_path / "p.nc").exists()
    assert main(["convert", str(path), str(tmp_path / "q.nc"), "--region", *REGION]) == 2
    _one_error_line(capsys, "--region and --binsize go together")


def test_info_reports_grid_and_value_ranges(text_field, tmp_path, capsys):
    path, ds = text_field
    out = tmp_path / "U.nc"
    flowseq.write_field(ds, out)
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4 x 4 x 2 cells (32)" in text
    rho = ds["rho_fluid"].values
    assert f"[{rho.min():.6g}, {rho.max():.6g}]" in text
    assert "U_fluid" in text and "memory" in text


def test_drag_matches_hand_calculation(tmp_path, capsys):
    # uniform flow U = (2, 0, 0) over particles at rest: Schiller-Naumann by hand
    grid = flowseq.Grid.from_region(flowseq.Block(0, 1, 0, 1, 0, 1), 0.25)
    u = np.zeros(grid.shape + (3,))
    u[..., 0] = 2.0
    field = tmp_path / "U.nc"
    flowseq.write_field(flowseq.make_field(grid, {"U_fluid": u}), field)
    particles = tmp_path / "p.csv"
    particles.write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.5,0,0,0,0.001\n0.2,0.7,0.1,0.5,0,0,0.002\n")
    out = tmp_path / "f.csv"
    args = ["drag", str(field), str(particles), "-o", str(out), "--fluid_viscosity", "1e-3", "--fluid_density", "1000"]
    assert main(args) == 0
    got = np.genfromtxt(out, delimiter=",", names=True)
    for k, (v, r) in enumerate([(0.0, 0.001), (0.5, 0.002)]):
        urel = 2.0 - v
        re = urel * 2 * r / 1e-3
        cd = max(0.44, 24 / re * (1 + 0.15 * re**0.687))
        expected = 0.5 * 1000 * cd * math.pi * r * r * urel * urel
        assert got["fx"][k] == pytest.approx(expected, rel=1e-12)
        assert got["fy"][k] == 0 and got["fz"][k] == 0
    assert main(args) == 2
    _one_error_line(capsys, "exists")
    assert main(["drag", str(field), str(particles), "-o", str(tmp_path / "g.csv"), "--fluid_density", "1"]) == 2
    _one_error_line(capsys, "--fluid_viscosity is required")
    assert main([*args[:4], str(tmp_path / "h.csv"), *args[5:], "--model", "magic"]) == 2
    _one_error_line(capsys, "unknown drag law 'magic'")


def test_usage_errors_are_one_line(capsys):
    assert main(["frobnicate"]) == 2
    _one_error_line(capsys, "invalid choice")
    assert main(["coords", "--binsize", "1", "-o", "x.txt"]) == 2
    _one_error_line(capsys, "--region")
    assert main(["coords", "--region", *REGION, "--binsize", "1", "2", "-o", "x.txt"]) == 2
    _one_error_line(capsys, "one number or three")


@pytest.mark.parametrize("command", ["convert", "coords", "info", "drag", "track"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: flowseq " + command in capsys.readouterr().out


def test_columns_on_whitespace_text_is_an_error(text_field):
    path, _ = text_field
    with pytest.raises(flowseq.FlowseqError, match="whitespace-separated text"):
        flowseq.read_field(path, grid="infer", columns={"x": "x"})


@pytest.fixture
def sequence_file(tmp_path):
    """Three NetCDF frames, U_x = 1 + t, and a sequence file with a period line."""
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    lines = ["# a comment, with a comma", "period 3"]
    for k, t in enumerate([0.0, 1.0, 2.0]):
        u = np.zeros(grid.shape + (3,))
        u[..., 0] = 1.0 + t
        flowseq.write_field(flowseq.make_field(grid, {"U_fluid": u}), tmp_path / f"U_{k}.nc")
        lines.append(f"{t} U_{k}.nc")
    path = tmp_path / "run.seq"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_info_on_a_sequence(sequence_file, capsys):
    assert main(["info", str(sequence_file)]) == 0
    text = capsys.readouterr().out
    assert "transient sequence of 3 frames" in text
    assert "times: 0 .. 2 (dt 1)" in text
    assert "period: 3 in the file, but opened as not periodic" in text
    assert main(["info", str(sequence_file), "--periodic"]) == 0
    assert "period: 3 (periodic)" in capsys.readouterr().out


def test_convert_sequence_round_trips(sequence_file, tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["convert", str(sequence_file), str(out), "--periodic", "-q"]) == 0
    seq = flowseq.open_sequence(out, periodic=True)
    np.testing.assert_array_equal(seq.times, [0.0, 1.0, 2.0])
    assert seq.period == 3.0
    # the virtual closing frame: halfway from t = 2 (U_x = 3) back to t = 3 (frame 0, U_x = 1)
    assert float(seq.at(2.5)["U_fluid"][0, 0, 0, 0]) == pytest.approx(2.0, rel=1e-14)
    seq.close()


def test_info_on_a_sequence_of_text_frames_infers_the_grid(tmp_path, capsys):
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 2))
    for k in range(2):
        u = np.full(grid.shape + (3,), float(k))
        flowseq.write_field(flowseq.make_field(grid, {"U_fluid": u}), tmp_path / f"U_{k}.txt")
    path = tmp_path / "frames.txt"  # no .seq suffix: the first line says it is an index
    path.write_text("0.0 U_0.txt\n0.5 U_1.txt\n")
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "transient sequence of 2 frames" in text
    assert "grid: 4 x 4 x 2 cells (32), lo (0), hi (1), spacing (0.25 0.25 0.5)" in text


def test_drag_on_a_sequence_needs_a_time(sequence_file, tmp_path, capsys):
    particles = tmp_path / "p.csv"
    particles.write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.5,0,0,0,0.001\n")
    common = [
        str(sequence_file),
        str(particles),
        "--fluid_viscosity",
        "0",
        "--fluid_density",
        "1000",
        "--model",
        "const_Cd",
        "--Cd",
        "0.5",
    ]
    assert main(["drag", *common[:2], "-o", str(tmp_path / "f.csv"), *common[2:]]) == 2
    _one_error_line(capsys, "give the time(s) with --time")
    assert (
        main(["drag", *common[:2], "-o", str(tmp_path / "f.csv"), *common[2:], "--time", "0.5", "--time", "1.5"]) == 0
    )
    for k, ux in enumerate([1.5, 2.5]):  # blended linearly between frames
        got = np.genfromtxt(tmp_path / f"f_{k:04d}.csv", delimiter=",", names=True)
        assert float(got["fx"]) == pytest.approx(0.5 * 1000 * 0.5 * math.pi * 1e-6 * ux * ux, rel=1e-12)


def test_convert_sequence_refuses_a_text_output(sequence_file, tmp_path, capsys):
    assert main(["convert", str(sequence_file), str(tmp_path / "run.txt"), "-q"]) == 2
    _one_error_line(capsys, "converts to one .nc or .h5 file")
    assert not (tmp_path / "run.txt").exists()
    assert main(["info", str(sequence_file), "--rho", "r.txt"]) == 2
    _one_error_line(capsys, "--rho and --columns apply to one field file")


def test_track_options_without_a_field_are_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["track", "--t-end", "0.1", "-n", "3"]) == 2
    _one_error_line(capsys, "give a FIELD_OR_SEQUENCE or --script for --count, --t-end")
    assert list(tmp_path.iterdir()) == []  # the sample did not run


def test_track_script_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    grid = flowseq.Grid.from_region(flowseq.Block(0, 1, 0, 1, 0, 1), 0.5)
    flowseq.write_field(flowseq.make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,))}), tmp_path / "u.nc")
    script = tmp_path / "two.in"
    script.write_text(
        "region box block 0 1 0 1 0 1\n"
        "fix a all dragforce/field Schiller_Naumann fluid_viscosity 1e-6 fluid_density 1000 region box binsize 0.5 file u.nc\n"
        "fix b all dragforce/field const_Cd Cd 0.5 fluid_viscosity 1e-6 fluid_density 1000 region box binsize 0.5 file u.nc\n"
    )
    base = ["track", "--script", str(script), "--t-end", "0.01", "--dt", "0.01", "-n", "2", "-q"]
    assert main(base) == 2
    _one_error_line(capsys, "defines several drag fixes (a, b); choose one with --fix")
    assert main([*base, "--fix", "c"]) == 2
    _one_error_line(capsys, "has no drag fix 'c'; it has a, b")
    assert main([*base, "--fix", "a", "--attenuate", "2"]) == 2
    _one_error_line(capsys, "--attenuate would be ignored: set them in the script's fix line")
    assert main([*base, "--fix", "a", "--dask", "local", "--vtk", "v"]) == 2
    _one_error_line(capsys, "--vtk is not available with --dask")
    assert main(["track", str(tmp_path / "u.nc"), "--script", str(script), "--t-end", "1", "--dt", "1"]) == 2
    _one_error_line(capsys, "give a FIELD_OR_SEQUENCE or --script, not both")
    assert main([*base, "--fix", "b", "-o", "b.nc"]) == 0
    assert (tmp_path / "b.nc").exists()
    # the summary gives the time span in seconds, not the file's CF unit string ("seconds since ...")
    assert "from t = 0 to 0.01 s (" in capsys.readouterr().out


def test_python_dash_m_flowseq(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "c.txt"
    proc = subprocess.run(
        [sys.executable, "-m", "flowseq", "coords", "--region", *REGION, "--binsize", "1", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert len(out.read_text().splitlines()) == 5
    bad = subprocess.run([sys.executable, "-m", "flowseq", "coords"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
