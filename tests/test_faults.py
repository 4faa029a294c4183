"""Real faults (issue 12): write failures under a file-size limit, kill -9, lost frames, missing values,
byte-order marks, header clashes, malformed attributes, OS refusals, printed-precision lattices.

Operating-system faults used (the tests run as root, so permissions do not stop them): ``RLIMIT_FSIZE``
in a subprocess (what a full disk does to a writer), a path through a regular file (ENOTDIR), a name
longer than NAME_MAX (ENAMETOOLONG), a folder under ``/sys`` (sysfs refuses new files even to root:
EACCES), SIGKILL in the middle of a write.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest

import flowseq
from flowseq.cli import main
from flowseq.errors import FieldFileError, FlowseqError, SequenceError, WriteError

ROOT = Path(__file__).resolve().parents[1]
GRID = flowseq.Grid((0, 0, 0), (1, 1, 1), (8, 6, 4))
COMPILE_NOTICE = "flowseq: compiling flowseq's kernels"


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _linear_u() -> np.ndarray:
    x, y, z = np.meshgrid(*GRID.centers(), indexing="ij")
    return np.stack([x + 2 * y, -z, 0.5 + 0 * x], axis=-1)


def _field_file(path: Path, u: np.ndarray | None = None) -> Path:
    flowseq.write_field(flowseq.make_field(GRID, {"U_fluid": _linear_u() if u is None else u}), path)
    return path


def _one_error_line(stderr: str, *needles: str) -> str:
    # the compile notice of a cold kernel cache (a run of this file alone, after an edit) is not an error line
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith(COMPILE_NOTICE)]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("flowseq: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _cli(capsys, *argv: str) -> str:
    assert main(list(argv)) == 2
    return _one_error_line(capsys.readouterr().err)


# -- 1. write failures under a file-size limit (a subprocess; as a full disk behaves) -------------------

_LIMITED = textwrap.dedent(
    """
    import resource, sys
    from flowseq.cli import main
    limit, direct, warm = int(sys.argv[1]), sys.argv[2] == "direct", sys.argv[3:]
    if direct:  # O_DIRECT from the file's first page (small files go through the page cache otherwise)
        import flowseq.tracking.classic, flowseq.tracking.record
        flowseq.tracking.classic.OPEN_READ = flowseq.tracking.record.PAGED_BYTES = 0
    if warm[0] == "track":  # compile and cache the kernels before the limit (the cache is a file too)
        main(warm[:warm.index("-o")] + ["--t-end", "0.02"])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    sys.exit(main(warm))
    """
)


def _run_limited(tmp_path: Path, limit: int, *argv: str, direct: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _LIMITED, str(limit), "direct" if direct else "cached", *argv],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize("suffix", [".nc", ".h5", ".txt"])
def test_convert_under_a_file_size_limit(tmp_path, suffix):
    src = tmp_path / "in"
    src.mkdir()
    big = flowseq.Grid((0, 0, 0), (1, 1, 1), (24, 24, 24))
    flowseq.write_field(flowseq.make_field(big, {"U_fluid": np.ones(big.shape + (3,))}), src / "u.nc")
    out = tmp_path / "out"
    out.mkdir()
    proc = _run_limited(out, 40000, "convert", str(src / "u.nc"), "o" + suffix, "-q")
    assert proc.returncode == 2, proc.stderr  # not a traceback (1), not a signal (< 0)
    _one_error_line(proc.stderr, "writing o" + suffix, "failed: file too large", "ulimit -f")
    assert os.listdir(out) == []  # no partial target, no temporary


@pytest.mark.parametrize("direct", [False, True], ids=["page-cache", "o-direct"])
def test_track_under_a_file_size_limit_keeps_complete_records(tmp_path, direct):
    field = _field_file(tmp_path / "u.nc", np.zeros(GRID.shape + (3,)))
    args = ["track", str(field), "--fluid_viscosity", "1e-6", "--fluid_density", "1000", "-n", "200"]
    args += ["--t-end", "5", "--dt", "0.01", "-q", "-o", "tracks.nc"]
    proc = _run_limited(tmp_path, 300_000, *args, direct=direct)
    assert proc.returncode == 2, proc.stderr  # no segmentation fault when the writer is collected
    line = _one_error_line(proc.stderr, "writing tracks.nc.part failed: file too large", "kept in tracks.nc.part")
    kept = int(line.split("the ")[-1].split(" complete")[0])
    assert kept > 0
    assert not (tmp_path / "tracks.nc").exists()
    ds = flowseq.tracking.open_trajectories(tmp_path / "tracks.nc.part")
    assert ds.sizes["obs"] == kept and ds.attrs["flowseq_complete"] == 0
    assert np.isfinite(ds["x"].values).all() and np.isfinite(ds["time"].values).all()
    np.testing.assert_allclose(np.diff(ds["time"].values), 0.01)


# -- kill -9 in the middle of a write ----------------------------------------------------------------


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 300.0) -> None:
    start = time.monotonic()
    while not ready():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - start < timeout
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_kill_9_during_convert_leaves_no_target(tmp_path):
    frames = []
    big = flowseq.Grid((0, 0, 0), (1, 1, 1), (32, 32, 32))
    for k in range(12):
        path = tmp_path / f"f{k}.nc"
        flowseq.write_field(flowseq.make_field(big, {"U_fluid": np.full(big.shape + (3,), float(k))}), path)
        frames.append(f"{0.1 * k} {path.name}")
    (tmp_path / "run.seq").write_text("\n".join(frames) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    code = "import sys, time\nimport flowseq.io.writer as w\nfrom flowseq.cli import main\n"
    code += "real = w.FrameWriter.write\n"
    code += "def slow(self, *a, **k):\n    real(self, *a, **k)\n    time.sleep(0.2)\n"
    code += "w.FrameWriter.write = slow\nsys.exit(main(sys.argv[1:]))\n"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "convert", str(tmp_path / "run.seq"), str(out / "all.nc"), "-q"],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    seen: list[float] = []

    def writing() -> bool:  # the temporary file has been there for half a second: frames are being written
        if not seen and os.listdir(out):
            seen.append(time.monotonic())
        return bool(seen) and time.monotonic() - seen[0] > 0.5

    _kill_when(proc, writing)
    assert not (out / "all.nc").exists()  # nothing half-written under the target name
    left = os.listdir(out)
    assert all(n.startswith(".all.nc.") and n.endswith(".part") for n in left), left


def test_kill_9_during_track_leaves_a_readable_part(tmp_path):
    field = _field_file(tmp_path / "u.nc", np.zeros(GRID.shape + (3,)))
    args = ["track", str(field), "--fluid_viscosity", "1e-6", "--fluid_density", "1000", "-n", "50"]
    args += ["--t-end", "1000", "--dt", "0.001", "-q", "-o", "tracks.nc"]
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from flowseq.cli import main; sys.exit(main(sys.argv[1:]))", *args],
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    part = tmp_path / "tracks.nc.part"
    _kill_when(proc, lambda: part.exists() and part.stat().st_size > 200_000)
    assert not (tmp_path / "tracks.nc").exists()
    ds = flowseq.tracking.open_trajectories(part)
    assert ds.sizes["obs"] > 0 and ds.attrs["flowseq_complete"] == 0
    assert np.isfinite(ds["z"].values).all()


# -- OS refusals: one line naming the path, exit 2, nothing written --------------------------------------


def test_output_inside_a_regular_file(tmp_path, capsys):
    field = _field_file(tmp_path / "u.nc")
    (tmp_path / "plain.txt").write_text("not a folder\n")
    bad = tmp_path / "plain.txt" / "out.nc"
    line = _cli(capsys, "convert", str(field), str(bad), "-q")
    assert str(bad) in line and "plain.txt is a file, not a folder" in line
    with pytest.raises(WriteError, match="plain.txt is a file, not a folder") as info:
        flowseq.write_field(flowseq.read_field(field), bad)
    assert isinstance(info.value, OSError) and isinstance(info.value, FlowseqError)
    assert sorted(os.listdir(tmp_path)) == ["plain.txt", "u.nc"]


def test_name_too_long(tmp_path, capsys):
    field = _field_file(tmp_path / "u.nc")
    bad = tmp_path / ("a" * 300 + ".nc")
    line = _cli(capsys, "convert", str(field), str(bad), "-q")
    assert "the file name is too long" in line and "aaaa" in line
    with pytest.raises(WriteError, match="the file name is too long"):
        flowseq.write_field(flowseq.read_field(field), bad)
    assert os.listdir(tmp_path) == ["u.nc"]


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs sysfs")
def test_a_folder_the_os_refuses(tmp_path, capsys):
    field = _field_file(tmp_path / "u.nc")
    line = _cli(capsys, "convert", str(field), "/sys/flowseq_out.nc", "-q")
    assert "/sys/flowseq_out.nc" in line and ("permission denied" in line or "read-only" in line)


@pytest.mark.parametrize("name", ["out.vtk", "out.foo", "out.csv"])
def test_unknown_output_suffix_lists_the_formats(tmp_path, capsys, name):
    field = _field_file(tmp_path / "u.nc")
    line = _cli(capsys, "convert", str(field), str(tmp_path / name), "-q")
    assert "unknown output suffix" in line and ".nc" in line and ".h5" in line and ".txt" in line
    with pytest.raises(FlowseqError, match="unknown output suffix"):
        flowseq.write_field(flowseq.read_field(field), tmp_path / name)
    assert os.listdir(tmp_path) == ["u.nc"]


def test_drag_checks_every_time_before_writing(tmp_path, capsys):
    times = [0.0, 1.0]
    for k, t in enumerate(times):
        _field_file(tmp_path / f"u{k}.nc", np.full(GRID.shape + (3,), t))
    (tmp_path / "run.seq").write_text("0 u0.nc\n1 u1.nc\n")
    (tmp_path / "p.csv").write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.5,0,0,0,0.001\n")
    common = [str(tmp_path / "run.seq"), str(tmp_path / "p.csv"), "--fluid_viscosity", "1e-6"]
    common += ["--fluid_density", "1000", "-o", str(tmp_path / "f.csv")]
    line = _cli(capsys, "drag", *common, "--time", "0.5", "--time", "99")
    assert "99" in line
    assert sorted(os.listdir(tmp_path)) == ["p.csv", "run.seq", "u0.nc", "u1.nc"]  # not even the first output
    (tmp_path / "f_0001.csv").write_text("in the way\n")
    line = _cli(capsys, "drag", *common, "--time", "0.5", "--time", "0.7")
    assert "f_0001.csv exists" in line and not (tmp_path / "f_0000.csv").exists()


# -- 2. missing values ----------------------------------------------------------------------------------


def _with_missing(path: Path, attr: str, cells) -> None:
    if path.suffix == ".nc" and attr == "_FillValue":  # netCDF sets it only when the variable is made
        ds = flowseq.read_field(path)
        u = ds["U_fluid"].values.copy()
        for cell in cells:
            u[cell] = -999.0
        ds["U_fluid"].values = u
        ds.to_netcdf(path.with_suffix(".tmp"), encoding={"U_fluid": {"_FillValue": -999.0}})
        os.replace(path.with_suffix(".tmp"), path)
    elif path.suffix == ".nc":
        with netCDF4.Dataset(path, "a") as nc:
            var = nc["U_fluid"]
            var.setncattr(attr, -999.0)
            for cell in cells:
                var[cell] = -999.0
    else:
        import h5py

        with h5py.File(path, "a") as f:
            f["U_fluid"].attrs[attr] = -999.0
            for cell in cells:
                f["U_fluid"][cell] = -999.0


@pytest.mark.parametrize("suffix", [".nc", ".h5"])
@pytest.mark.parametrize("attr", ["_FillValue", "missing_value"])
def test_missing_values_are_never_data(tmp_path, capsys, suffix, attr):
    import xarray as xr

    path = _field_file(tmp_path / f"u{suffix}")
    _with_missing(path, attr, [(3, 2, 1, 0), (5, 4, 2, 1)])
    match = r"u\.(nc|h5): variable 'U_fluid' has 2 missing cell\(s\) .* first at cell \(3, 2, 1\)"
    with pytest.raises(FieldFileError, match=match):
        flowseq.read_field(path)
    with pytest.raises(FieldFileError, match=match):
        xr.open_dataset(path, engine="flowseq").load()
    # the explicit policy: the neighbour fill of interpolate mode; a linear field's interior cells come back exactly
    filled = flowseq.read_field(path, missing="fill")["U_fluid"].values
    np.testing.assert_allclose(filled, _linear_u(), rtol=0, atol=1e-12)
    lazy = xr.open_dataset(path, engine="flowseq", missing="fill")["U_fluid"].values
    np.testing.assert_allclose(lazy, _linear_u(), atol=1e-12)
    line = _cli(capsys, "info", str(path))
    assert "2 missing cell(s)" in line and path.name in line


@pytest.mark.parametrize("layout", ["multi-time file", "sequence file"])
def test_a_sequence_fills_missing_cells_when_asked_and_names_the_frame_otherwise(tmp_path, layout):
    import pickle

    frames = [_linear_u(), 2 * _linear_u(), 3 * _linear_u()]
    cell = (3, 2, 1)  # interior: the face-neighbour mean of a linear field is exact there
    if layout == "multi-time file":
        path = tmp_path / "seq.nc"
        flowseq.write_field(flowseq.make_field(GRID, {"U_fluid": np.stack(frames)}, time=[0.0, 0.5, 1.0]), path)
        with netCDF4.Dataset(path, "a") as nc:
            nc["U_fluid"].setncattr("missing_value", -999.0)
            nc["U_fluid"][(1, *cell, 0)] = -999.0
        where = r"seq\.nc: variable 'U_fluid', frame 1 \(time 0\.5\) has 1 missing cell\(s\)"
    else:
        for k, u in enumerate(frames):
            _field_file(tmp_path / f"u{k}.nc", u)
        _with_missing(tmp_path / "u1.nc", "missing_value", [(*cell, 0)])
        path = tmp_path / "run.seq"
        path.write_text("0 u0.nc\n0.5 u1.nc\n1 u2.nc\n")
        where = r"run\.seq:2: frame 1 \(time 0\.5, .*u1\.nc\) cannot be read: .*1 missing cell\(s\)"
    centre = np.array([GRID.centers()[a][cell[a]] for a in range(3)])
    law, box = flowseq.Stokes(1e-6, 1000.0), flowseq.Block(0, 1, 0, 1, 0, 1)
    with pytest.raises(FieldFileError, match=where):
        flowseq.DragForce(flowseq.open_sequence(path), law, region=box).fluid_velocity([centre], time=0.5)
    filled = flowseq.open_sequence(path, missing="fill")
    expected = 2 * np.array([centre[0] + 2 * centre[1], -centre[2], 0.5])
    np.testing.assert_allclose(
        flowseq.DragForce(filled, law, region=box).fluid_velocity([centre], time=0.5)[0], expected, atol=1e-12
    )
    # the policy travels with the sequence (pickled as its opener and options)
    again = pickle.loads(pickle.dumps(filled))
    np.testing.assert_allclose(
        flowseq.DragForce(again, law, region=box).fluid_velocity([centre], time=0.5)[0], expected, atol=1e-12
    )
    with pytest.raises(FlowseqError, match=r"missing='maybe' is not a valid choice"):
        flowseq.open_sequence(path, missing="maybe")


def _seq_with_a_bad_frame(tmp_path) -> Path:
    """A NetCDF-4 sequence (a string coordinate, as flowseq writes) whose frame 1 has a missing cell."""
    path = tmp_path / "seq.nc"
    frames = np.stack([_linear_u(), 2 * _linear_u(), 3 * _linear_u()])
    flowseq.write_field(flowseq.make_field(GRID, {"U_fluid": frames}, time=[0.0, 0.5, 1.0]), path)
    with netCDF4.Dataset(path, "a") as nc:
        nc["U_fluid"].setncattr("missing_value", -999.0)
        nc["U_fluid"][1, 3, 2, 1, 0] = -999.0
    return path


@pytest.mark.parametrize("where", ["foreground", "background"])
def test_a_sequence_whose_frame_failed_closes_its_file_when_let_go(tmp_path, where):
    import gc
    import weakref

    path = _seq_with_a_bad_frame(tmp_path)
    law, box = flowseq.Stokes(1e-6, 1000.0), flowseq.Block(0, 1, 0, 1, 0, 1)
    gc.disable()  # by reference counting alone, as soon as the last user lets go: no cycle keeps it
    try:
        seq = flowseq.open_sequence(path)
        src = seq._store._src
        handle, source = src._handle, weakref.ref(src)
        drag = flowseq.DragForce(seq, law, region=box)
        if where == "foreground":
            with pytest.raises(FieldFileError, match=r"frame 1 \(time 0\.5\) has 1 missing cell"):
                drag.fluid_velocity([[0.4, 0.4, 0.4]], time=0.5)
        else:  # at t = 0 frame 1 is prefetched, and fails in the prefetch thread
            drag.fluid_velocity([[0.4, 0.4, 0.4]], time=0.0)
            seq._cache.wait()
        del seq, src, drag
        assert source() is None
        assert not handle.isopen()
    finally:
        gc.enable()


def test_the_lazy_dataset_of_a_sequence_closes_its_file_when_closed(tmp_path):
    path = _seq_with_a_bad_frame(tmp_path)
    seq = flowseq.open_sequence(path)
    handle = seq._store._src._handle
    ds = seq.dataset
    del seq  # as xr.open_dataset(index, engine="flowseq") leaves it: only the dataset
    np.testing.assert_allclose(ds["U_fluid"].isel(time=0).values, _linear_u(), atol=1e-12)
    assert handle.isopen()
    ds.close()
    assert not handle.isopen()


def test_a_file_reopened_after_its_sequence_failed_reads_again(tmp_path):
    # netCDF-C crashed (SIGSEGV in HDF5, reading the string coordinate's fill value) opening a file again
    # while the handles of failed sequences piled up, held by tracebacks: in a subprocess, 100 times
    path = _seq_with_a_bad_frame(tmp_path)
    code = f"""
import flowseq
law, box = flowseq.Stokes(1e-6, 1000.0), flowseq.Block(0, 1, 0, 1, 0, 1)
for k in range(100):
    try:
        flowseq.DragForce(flowseq.open_sequence({str(path)!r}), law, region=box).fluid_velocity([[0.4, 0.4, 0.4]], time=0.5)
    except flowseq.FlowseqError:
        pass
    seq = flowseq.open_sequence({str(path)!r}, missing="fill")
    flowseq.DragForce(seq, law, region=box).fluid_velocity([[0.4, 0.4, 0.4]], time=0.0)
print("read", k + 1)
"""
    done = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "read 100", done.stderr[-2000:]


def test_a_source_collected_inside_its_own_lock_is_closed_at_the_next_safe_point(tmp_path):
    from flowseq.io import reader
    from flowseq.io.reader import open_frames

    path = _field_file(tmp_path / "u.nc")
    src = open_frames(path)
    handle, lock = src._handle, src.lock
    with lock:  # as if the collector ran in the middle of a library call of this thread
        del src
        assert handle.isopen() and len(reader._ORPHANS) == 1  # not closed from the finalizer
    with open_frames(path) as again:  # the next source closes it before using the library
        assert not reader._ORPHANS and not handle.isopen()
        assert again.read_frame(0)["U_fluid"].shape == (8, 6, 4, 3)


def test_missing_value_in_a_sequence_frame_names_it(tmp_path):
    ds = flowseq.make_field(GRID, {"U_fluid": np.stack([_linear_u()] * 3)}, time=[0.0, 0.5, 1.0])
    path = tmp_path / "seq.nc"
    flowseq.write_field(ds, path)
    with netCDF4.Dataset(path, "a") as nc:
        nc["U_fluid"].setncattr("missing_value", -999.0)
        nc["U_fluid"][2, 1, 1, 1, 2] = -999.0
    with pytest.raises(FieldFileError, match=r"frame 2 \(time 1\) has 1 missing cell\(s\)"):
        flowseq.read_field(path)
    with pytest.raises(FlowseqError, match=r"missing='maybe' is not a valid choice"):
        flowseq.read_field(path, missing="maybe")


# -- 3, 4. sequences: a variable in some frames only, frames lost after opening -------------------------------


def _sequence(tmp_path: Path, n: int = 4, rho_for=()) -> Path:
    lines = []
    for k in range(n):
        _field_file(tmp_path / f"f{k}.nc", np.full(GRID.shape + (3,), float(k)))
        line = f"{0.1 * k:g} f{k}.nc"
        if k in rho_for:
            flowseq.write_field(
                flowseq.make_field(GRID, {"rho_fluid": np.full(GRID.shape, 1000.0)}), tmp_path / f"r{k}.nc"
            )
            line += f" r{k}.nc"
        lines.append(line)
    path = tmp_path / "run.seq"
    path.write_text("# a run\n" + "\n".join(lines) + "\n")
    return path


def test_density_in_some_frames_only_is_refused_at_open(tmp_path, capsys):
    path = _sequence(tmp_path, rho_for=(2,))
    with pytest.raises(SequenceError, match=r"run\.seq:2: a density file is named .* frame 0 \(time 0, line 2\)"):
        flowseq.open_sequence(path)
    line = _cli(capsys, "info", str(path))
    assert "frame 1 (time 0.1, line 3)" in line and "frame 3 (time 0.3, line 5)" in line


def test_frames_lost_after_opening_name_time_index_and_line(tmp_path):
    path = _sequence(tmp_path)
    seq = flowseq.open_sequence(path)
    (tmp_path / "f2.nc").unlink()
    with (tmp_path / "f3.nc").open("r+b") as fh:
        fh.truncate(200)
    with pytest.raises(FieldFileError, match=r"run\.seq:4: frame 2 \(time 0\.2, .*f2\.nc\) cannot be read: .*no such"):
        seq.at(0.2)
    with pytest.raises(FieldFileError, match=r"run\.seq:5: frame 3 \(time 0\.3, .*f3\.nc\) cannot be read"):
        seq.at(0.3)
    assert float(seq.at(0.05)["U_fluid"].values.mean()) == pytest.approx(0.5)  # the other times still work
    other = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    flowseq.write_field(flowseq.make_field(other, {"U_fluid": np.zeros((4, 4, 4, 3))}), tmp_path / "f2.nc")
    with pytest.raises(SequenceError, match=r"run\.seq:4: frame 2 .* is on the grid"):
        seq.at(0.2)
    seq.close()


# -- 5. text header clashes ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "header, match",
    [
        ("x y z x", r"column\(s\) 'x' would make a variable 'x'"),
        ("x y z U_x U_y U_z component", r"column\(s\) 'component' would make a variable 'component'"),
        ("x y z x_x x_y x_z", r"column\(s\) 'x_x x_y x_z' would make a variable 'x'"),
        ("x y z U_x U_y U_z U_x", r"column 'U_x' appears twice"),
        ("x y z U_x U_y U_z U_fluid", r"variable 'U_fluid' appears twice"),
        ("x y z time 1", r"field 'time' in the header takes a name"),
    ],
)
def test_header_clashes(tmp_path, capsys, header, match):
    path = tmp_path / "h.txt"
    ncol = len(header.split()) - 3 if not header.endswith(" 1") else 1
    path.write_text(header + "\n" + "0.5 0.5 0.5 " + " ".join(["1"] * ncol) + "\n")
    with pytest.raises(FieldFileError, match=r"h\.txt:1: " + match):
        flowseq.read_field(path, grid=flowseq.Grid((0, 0, 0), (1, 1, 1), (1, 1, 1)))
    line = _cli(capsys, "convert", str(path), str(tmp_path / "o.nc"), "-q")
    assert "h.txt:1:" in line and not (tmp_path / "o.nc").exists()


def test_csv_column_mapped_to_a_reserved_name(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("a,b,c,u,v,w,t\n0.5,0.5,0.5,1,2,3,4\n")
    columns = {"x": "a", "y": "b", "z": "c", "U_x": "u", "U_y": "v", "U_z": "w", "time": "t"}
    with pytest.raises(FieldFileError, match=r"e\.csv:1: .*'time'"):
        flowseq.read_field(path, columns=columns, grid=flowseq.Grid((0, 0, 0), (1, 1, 1), (1, 1, 1)))


# -- 6. byte-order marks and CRLF ---------------------------------------------------------------------------


def test_bom_and_crlf_in_a_sequence_file(tmp_path, capsys):
    path = _sequence(tmp_path, n=2)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", b"\r\n"))
    seq = flowseq.open_sequence(path)
    assert list(seq.times) == [0.0, 0.1]
    seq.close()
    assert main(["info", str(path)]) == 0
    assert "2 frames" in capsys.readouterr().out


def test_bom_and_crlf_in_a_dem_script(tmp_path):
    cube = flowseq.Grid((0, 0, 0), (1, 1, 1), (8, 8, 8))
    flowseq.write_field(flowseq.make_field(cube, {"U_fluid": np.ones(cube.shape + (3,))}), tmp_path / "u.nc")
    text = "region box block 0 1 0 1 0 1 units box\r\n"
    text += "fix d all dragforce/field Schiller_Naumann fluid_viscosity 1e-6 fluid_density 1000 region box &\r\n"
    text += "    binsize 0.125 file u.nc\r\n"
    script = tmp_path / "in.drag"
    script.write_bytes(b"\xef\xbb\xbf" + text.encode())
    drag = flowseq.script.from_script(script)
    assert drag is not None  # the first line (the region) was read, not skipped


def test_bom_and_crlf_in_a_particle_csv(tmp_path):
    from flowseq.io.particles import read_particles

    path = tmp_path / "p.csv"
    path.write_bytes(b"\xef\xbb\xbfx,y,z,vx,vy,vz,radius\r\n0.5,0.5,0.5,1,2,3,0.001\r\n")
    pos, vel, rad = read_particles(path)
    np.testing.assert_array_equal(pos, [[0.5, 0.5, 0.5]])
    np.testing.assert_array_equal(vel, [[1, 2, 3]])
    np.testing.assert_array_equal(rad, [0.001])


# -- 7. malformed attributes ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "attr, value, variable, match",
    [
        ("period", "two", None, r"attribute 'period' = 'two' is not a number"),
        ("period", -1.0, None, r"attribute 'period' = -1.0 must be finite numbers > 0"),
        ("grid_lo", "abc", None, r"attribute 'grid_lo' = 'abc' is not a number"),
        ("scale_factor", "x", "U_fluid", r"attribute 'scale_factor' of variable 'U_fluid' = 'x' is not a number"),
        ("units", 5.0, "U_fluid", r"attribute 'units' of variable 'U_fluid' .* is not a string"),
    ],
)
def test_malformed_attributes_name_file_and_attribute(tmp_path, capsys, attr, value, variable, match):
    ds = flowseq.make_field(GRID, {"U_fluid": np.stack([_linear_u()] * 2)}, time=[0.0, 1.0])
    path = tmp_path / "s.nc"
    flowseq.write_field(ds, path)
    with netCDF4.Dataset(path, "a") as nc:
        (nc if variable is None else nc[variable]).setncattr(attr, value)
    with pytest.raises(FieldFileError, match=r"s\.nc: " + match):
        flowseq.read_field(path)
    with pytest.raises(FieldFileError, match=match):
        flowseq.open_sequence(path, periodic=True)
    assert "s.nc" in _cli(capsys, "info", str(path))


# -- 9. lattices printed with six decimals -----------------------------------------------------------------------


def test_six_decimal_lattice_is_inferred_and_uneven_refused(tmp_path):
    n = 128
    xs = [f"{(i + 0.5) / n:.6f}" for i in range(n)]
    lines = ["x y z U_x U_y U_z"] + [f"{x} 0.500000 0.500000 1 2 3" for x in xs]
    path = tmp_path / "dem.txt"
    path.write_text("\n".join(lines) + "\n")
    ds = flowseq.read_field(path, grid="infer")
    grid = flowseq.Grid.from_dataset(ds)
    assert grid.shape == (n, 1, 1)
    np.testing.assert_allclose(grid.spacing[0], 1 / n, rtol=1e-4)
    lines[60] = lines[60].replace(xs[59], f"{(59 + 0.5) / n + 2e-4:.6f}")  # one point off by 2.5% of a cell
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FlowseqError, match="not evenly spaced"):
        flowseq.read_field(path, grid="infer")
