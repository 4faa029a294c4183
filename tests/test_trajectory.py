"""Trajectory output: the CF NetCDF file (incremental, interruption-safe), VTK files, the plot."""

from __future__ import annotations

import base64
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import xarray as xr

from flowseq import Block, DragForce, Grid, SchillerNaumann, make_field, track
from flowseq.errors import FlowseqError, OutputExistsError
from flowseq.tracking.outputs import TrajectoryWriter, VTKSeriesWriter, open_trajectories, part_path

STATE = ("x", "y", "z", "vx", "vy", "vz")


@pytest.fixture
def drag():
    """A uniform stream of 0.2 m/s in x filling a 2 m box."""
    region = Block(-1, 1, -1, 1, -1, 1)
    grid = Grid.from_region(region, 0.5)
    u = np.zeros(grid.shape + (3,))
    u[..., 0] = 0.2
    ds = make_field(grid, {"U_fluid": u})
    return DragForce(ds, SchillerNaumann(fluid_viscosity=1e-6, fluid_density=1000.0), region=region)


@pytest.fixture
def particles(rng):
    pos = rng.uniform(-0.5, 0.5, (5, 3))
    return pos, np.zeros((5, 3)), rng.uniform(5e-5, 2e-4, 5)


class FailingDrag:
    """Wraps a DragForce and raises inside its n-th call of compute."""

    def __init__(self, inner, fail_at):
        self.inner, self.fail_at, self.calls = inner, fail_at, 0
        self.model, self.region = inner.model, inner.region

    def fluid_velocity(self, positions, time=None):
        return self.inner.fluid_velocity(positions, time)

    def compute(self, positions, velocities, radii, time=None, out=None, fluid_out=None):
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("solver blew up")
        return self.inner.compute(positions, velocities, radii, time=time, out=out, fluid_out=fluid_out)


def test_file_is_cf_trajectory_and_matches_the_result(tmp_path, drag, particles):
    out = tmp_path / "traj.nc"
    ds = track(drag, *particles, 2500.0, t_end=0.2, dt=0.01, output=out, output_every=4)
    assert out.exists() and not part_path(out).exists()
    raw = xr.open_dataset(out, engine="netcdf4", decode_times=False)  # CF times: float seconds since a reference
    assert raw.attrs["featureType"] == "trajectory"
    assert raw.attrs["Conventions"].startswith("CF-")
    assert raw.attrs["flowseq_complete"] == 1
    assert raw["trajectory"].attrs["cf_role"] == "trajectory_id"
    np.testing.assert_array_equal(raw["trajectory"].values, np.arange(5))
    assert (
        raw["time"].attrs["standard_name"] == "time"
        and raw["time"].attrs["units"] == "seconds since 1970-01-01 00:00:00"
    )
    assert raw["x"].attrs["units"] == "m" and raw["vz"].attrs["units"] == "m s-1"
    assert set(raw.sizes) == {"trajectory", "obs"} and raw.sizes["obs"] == 6
    np.testing.assert_allclose(raw["time"].values, [0, 0.04, 0.08, 0.12, 0.16, 0.2])
    np.testing.assert_array_equal(raw["radius"].values, particles[2])
    raw.close()
    # the returned dataset is the file; the in-memory run gives the same
    mem = track(drag, *particles, 2500.0, t_end=0.2, dt=0.01, output_every=4)
    xr.testing.assert_identical(ds.load(), mem)
    xr.testing.assert_identical(open_trajectories(out).load(), mem)
    # the particles are carried downstream towards 0.2 m/s
    assert np.all(mem["vx"].values[:, -1] > 0.15)


def test_existing_output_is_refused_unless_force(tmp_path, drag, particles):
    out = tmp_path / "traj.nc"
    out.write_text("precious")
    with pytest.raises(OutputExistsError, match="traj.nc exists; pass force=True"):
        track(drag, *particles, 2500.0, t_end=0.02, dt=0.01, output=out)
    assert out.read_text() == "precious"
    track(drag, *particles, 2500.0, t_end=0.02, dt=0.01, output=out, force=True)
    assert xr.open_dataset(out, engine="netcdf4", decode_times=False).sizes["obs"] == 3


def test_interrupted_run_leaves_a_readable_part_file(tmp_path, drag, particles):
    out = tmp_path / "traj.nc"
    full = track(drag, *particles, 2500.0, t_end=0.3, dt=0.01, output_every=2)
    failing = FailingDrag(drag, fail_at=2 * 13 + 1)  # two compute calls per step: dies in step 14
    with pytest.raises(RuntimeError, match="solver blew up") as info:
        track(failing, *particles, 2500.0, t_end=0.3, dt=0.01, output=out, output_every=2, flush_every=3)
    part = part_path(out)
    assert not out.exists() and part.exists()
    assert any(str(part) in note for note in getattr(info.value, "__notes__", [str(part)]))
    got = open_trajectories(part)
    assert got.attrs["flowseq_complete"] == 0
    # steps 0, 2, ..., 12 were recorded before the failure: 7 observations, all on disk
    assert got.sizes["obs"] == 7
    for name in STATE:
        np.testing.assert_array_equal(got[name].values, full[name].values[:, :7])
    got.close()
    # a rerun refuses to overwrite the leftover without force
    with pytest.raises(OutputExistsError, match=r"traj.nc.part exists \(left by an interrupted run\?\)"):
        track(drag, *particles, 2500.0, t_end=0.3, dt=0.01, output=out)
    track(drag, *particles, 2500.0, t_end=0.3, dt=0.01, output=out, force=True)
    assert out.exists() and not part.exists()


def test_file_is_readable_while_the_run_goes_on(tmp_path, drag, particles):
    out = tmp_path / "traj.nc"
    seen = {}

    def peek(step, t, x, v):
        if step in (3, 7):
            with xr.open_dataset(part_path(out), engine="netcdf4", decode_times=False) as ds:
                seen[step] = (ds.sizes["obs"], ds["x"].values.copy())

    track(drag, *particles, 2500.0, t_end=0.1, dt=0.01, output=out, flush_every=3, callback=peek)
    # after step 3, observations 0..3 are made and 3 synced; after step 7, 8 made and 6 synced
    assert seen[3][0] == 3 and seen[7][0] == 6
    final = xr.open_dataset(out, engine="netcdf4", decode_times=False)
    np.testing.assert_array_equal(seen[7][1], final["x"].values[:6])


def test_writer_syncs_every_flush_every(tmp_path):
    path = tmp_path / "w.nc"
    w = TrajectoryWriter(path, 2, flush_every=2)
    for k in range(3):
        w.append(0.1 * k, np.full((2, 3), k, dtype=float), np.zeros((2, 3)))
    with xr.open_dataset(part_path(path), engine="netcdf4", decode_times=False) as ds:
        assert ds.sizes["obs"] == 2
    w.close()
    with xr.open_dataset(path, engine="netcdf4", decode_times=False) as ds:
        np.testing.assert_allclose(ds["time"].values, [0, 0.1, 0.2])
        np.testing.assert_array_equal(ds["z"].values[:, 1], [0, 1, 2])


def _read_vtp(path):
    """A tiny VTK XML PolyData reader: {array name: ndarray} for inline base64 or ascii arrays."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData" and root.get("byte_order") == "LittleEndian"
    piece = root.find("PolyData/Piece")
    arrays = {"_n": int(piece.get("NumberOfPoints"))}
    types = {"Float64": "<f8", "Int64": "<i8", "Int32": "<i4"}
    for el in piece.iter("DataArray"):
        dtype = np.dtype(types[el.get("type")])
        if el.get("format") == "binary":
            raw = base64.b64decode(el.text)
            nbytes = int(np.frombuffer(raw[:4], "<u4")[0])
            data = np.frombuffer(raw[4 : 4 + nbytes], dtype)
            assert data.nbytes == nbytes
        else:
            data = np.array(el.text.split(), dtype=dtype)
        ncomp = int(el.get("NumberOfComponents", "1"))
        arrays[el.get("Name")] = data.reshape(-1, ncomp) if ncomp > 1 else data
    return arrays


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_vtk_files_parse_and_hold_the_states(tmp_path, drag, particles, binary, monkeypatch):
    folder = tmp_path / "vtk"
    if not binary:
        import flowseq.tracking.outputs as tr

        monkeypatch.setattr(tr.VTKSeriesWriter, "__init__", _ascii_init(tr.VTKSeriesWriter.__init__))
    ds = track(drag, *particles, 2500.0, t_end=0.05, dt=0.01, output_every=2, vtk=folder)
    pvd = ET.parse(folder / "particles.pvd").getroot()
    entries = pvd.findall("Collection/DataSet")
    np.testing.assert_allclose([float(e.get("timestep")) for e in entries], ds["time"].values)
    for j, e in enumerate(entries):
        arr = _read_vtp(folder / e.get("file"))
        assert arr["_n"] == 5
        expected = np.column_stack([ds[c].values[:, j] for c in ("x", "y", "z")])
        np.testing.assert_array_equal(arr["Points"], expected)
        np.testing.assert_array_equal(arr["velocity"][:, 0], ds["vx"].values[:, j])
        np.testing.assert_array_equal(arr["radius"], particles[2])
        np.testing.assert_array_equal(arr["connectivity"], np.arange(5))
        np.testing.assert_array_equal(arr["offsets"], np.arange(1, 6))
    with pytest.raises(
        OutputExistsError,
        match=r"already holds the VTK output of an earlier run \(4 particles_\*.vtp file\(s\) and particles.pvd\)",
    ):
        track(drag, *particles, 2500.0, t_end=0.05, dt=0.01, vtk=folder)


def _ascii_init(init):
    def wrapped(self, folder, **kw):
        kw["binary"] = False
        init(self, folder, **kw)

    return wrapped


def test_vtk_writer_refuses_a_file_as_folder(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputExistsError, match="exists and is not a folder"):
        VTKSeriesWriter(tmp_path / "f")


def test_plot_is_written(tmp_path, drag, particles):
    pytest.importorskip("matplotlib")
    png = tmp_path / "traj.png"
    track(drag, *particles, 2500.0, t_end=0.05, dt=0.01, plot=png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(OutputExistsError, match="traj.png exists"):
        track(drag, *particles, 2500.0, t_end=0.05, dt=0.01, plot=png)


def test_plot_colour_bars_are_as_tall_as_the_plot(tmp_path, drag, particles, monkeypatch):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    drawn = []
    real = Figure.savefig

    def keep(fig, *args, **kwargs):
        drawn.append(fig)
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    track(drag, *particles, 2500.0, t_end=0.05, dt=0.01, plot=tmp_path / "traj.png")  # radii differ: two bars
    (fig,) = drawn
    ax, *bars = fig.axes
    assert [b.get_ylabel() for b in bars] == ["fluid speed [m/s]", "particle radius [µm]"]
    box = ax.get_position()  # as drawn: equal aspect shrinks the plot
    for bar in bars:
        where = bar.get_position()
        assert where.y0 == pytest.approx(box.y0, abs=1e-6) and where.height == pytest.approx(box.height, abs=1e-6)
        assert where.x0 > box.x1  # right of the plot, not over it
    assert bars[1].get_position().x0 > bars[0].get_position().x1


def test_plot_without_matplotlib_says_what_to_install(tmp_path, drag, particles, monkeypatch):
    from flowseq.tracking.plot import plot_trajectories

    ds = track(drag, *particles, 2500.0, t_end=0.02, dt=0.01)
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(FlowseqError, match=r"plotting needs matplotlib.*pip install 'flowseq\[plot\]'"):
        plot_trajectories(ds, tmp_path / "p.png", drag=drag)
    assert not (tmp_path / "p.png").exists()
    # track(plot=...) finds out before the run, so no trajectory file is left behind
    with pytest.raises(FlowseqError, match="plotting needs matplotlib"):
        track(drag, *particles, 2500.0, t_end=0.02, dt=0.01, output=tmp_path / "t.nc", plot=tmp_path / "p.png")
    assert not (tmp_path / "t.nc").exists() and not (tmp_path / "t.nc.part").exists()


def test_plot_rejects_a_bad_plane(tmp_path, drag, particles):
    from flowseq.tracking.plot import plot_trajectories

    ds = track(drag, *particles, 2500.0, t_end=0.02, dt=0.01)
    with pytest.raises(FlowseqError, match="plane must be two different axes"):
        plot_trajectories(ds, tmp_path / "p.png", plane="xx")


def test_outputs_are_checked_before_anything_is_written(tmp_path, drag, particles):
    (tmp_path / "traj.nc").write_text("old")
    with pytest.raises(OutputExistsError, match="traj.nc exists"):
        track(drag, *particles, 2500.0, t_end=0.02, dt=0.01, output=tmp_path / "traj.nc", vtk=tmp_path / "vtk")
    assert not (tmp_path / "vtk").exists()


_KILLED_RUN = """
import os, signal, sys
import numpy as np
from flowseq import track

class LinearDrag:
    def fluid_velocity(self, positions, time=None):
        return np.zeros_like(positions)
    def compute(self, positions, velocities, radii, time=None, out=None, fluid_out=None):
        if fluid_out is not None:
            fluid_out[:] = 0.0
        return -1e-6 * np.asarray(velocities)

def die(step, t, x, v):
    if step == 9:
        os.kill(os.getpid(), signal.SIGKILL)  # no Python cleanup at all

track(LinearDrag(), np.zeros((3, 3)), None, 1e-3, 2500.0, t_end=1.0, dt=0.1,
      output=sys.argv[1], flush_every=4, callback=die)
"""


def test_killed_run_leaves_the_synced_observations(tmp_path):
    import subprocess

    out = tmp_path / "traj.nc"
    proc = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(out)], capture_output=True, timeout=120)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    # observations 0..9 were made; 8 had been synced (flush_every=4) when the process died
    with xr.open_dataset(part_path(out), engine="netcdf4", decode_times=False) as ds:
        assert ds.sizes["obs"] == 8
        np.testing.assert_allclose(ds["time"].values, 0.1 * np.arange(8), atol=1e-12)
        assert np.all(np.diff(ds["z"].values[:, 0]) < 0)  # falling
        assert ds.attrs["flowseq_complete"] == 0


def test_writer_takes_one_exit_time_per_particle(tmp_path):
    pos = np.zeros((3, 3))
    with TrajectoryWriter(tmp_path / "t.nc", 3) as w:
        with pytest.raises(ValueError, match=r"exit_time must have shape \(3,\), one per particle, got \(2,\)"):
            w.append(0.0, pos, pos, exit_time=[1.0, 2.0])
        w.append(0.0, pos, pos, exit_time=[None, 0.5, np.nan])  # None: not left (NaN), as before
        w.append(1.0, pos, pos, exit_time=[0.7, 0.5, np.nan])  # the last exit times given are the file's
    ds = open_trajectories(tmp_path / "t.nc")
    np.testing.assert_array_equal(ds["exit_time"].values, [0.7, 0.5, np.nan])


def test_the_installed_sample_comes_before_a_data_samples_folder_here(tmp_path, monkeypatch):
    import sys

    from flowseq.tracking import demo

    site = tmp_path / "site" / "flowseq" / "tracking"
    site.mkdir(parents=True)
    monkeypatch.setattr(demo, "__file__", str(site / "demo.py"))  # an installed package: no sample beside it
    installed = tmp_path / "prefix" / "share" / "flowseq" / "data_samples"
    other = tmp_path / "project" / "data_samples"  # another project's folder of that name
    for folder in (installed, other):
        folder.mkdir(parents=True)
        (folder / "vortex.seq").write_text("0 a.nc\n")
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "prefix"))
    monkeypatch.delenv("FLOWSEQ_SAMPLE_DIR", raising=False)
    monkeypatch.chdir(tmp_path / "project")
    assert demo.sample_dir() == installed
    (installed / "vortex.seq").unlink()
    assert demo.sample_dir() == other  # still found there, last


def test_open_trajectories_indexes_the_file_as_netcdf_c_reads_it_transposed(tmp_path):
    rng = np.random.default_rng(11)
    n, k = 23, 5
    x, v = rng.standard_normal((k, n, 3)), rng.standard_normal((k, n, 3))
    with TrajectoryWriter(tmp_path / "t.nc", n) as w:
        for j in range(k):
            w.append(0.1 * j, x[j], v[j])
    import netCDF4

    with netCDF4.Dataset(tmp_path / "t.nc") as nc:
        file = {name: np.asarray(nc[name][:]).T for name in ("x", "vy")}  # (obs, trajectory) on disk
    ds = open_trajectories(tmp_path / "t.nc")
    assert ds["x"].dims == ("trajectory", "obs") and ds["x"].shape == (n, k)
    keys = [
        {},
        {"trajectory": 4},
        {"obs": -1},
        {"trajectory": slice(20, 2, -3), "obs": [4, 0, 2]},
        {"trajectory": [0, 22, 5], "obs": slice(1, None)},
        {"trajectory": -2, "obs": 3},
    ]
    for name in ("x", "vy"):
        for key in keys:
            want = file[name][tuple(key.get(d, slice(None)) for d in ("trajectory", "obs"))]
            np.testing.assert_array_equal(ds[name].isel(key).values, want)
    np.testing.assert_array_equal(ds["x"].values[:, 2], x[2, :, 0])  # and the states given
    chunked = open_trajectories(tmp_path / "t.nc", chunks={})  # dask: transposed by dask
    assert chunked["vy"].chunks is not None
    xr.testing.assert_identical(chunked.load(), ds.load())
    ds.close()
    chunked.close()


def test_open_trajectories_puts_trajectory_and_obs_first_in_every_variable(tmp_path):
    import netCDF4

    rng = np.random.default_rng(12)
    n, k = 7, 3
    path = tmp_path / "t.nc"
    with TrajectoryWriter(path, n) as w:
        for j in range(k):
            w.append(0.1 * j, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)))
    q = rng.standard_normal((k, n, 2))  # variables another tool added: (obs, trajectory, c) and (obs, c)
    with netCDF4.Dataset(path, "a") as nc:
        nc.createDimension("c", 2)
        nc.createVariable("q", "f8", ("obs", "trajectory", "c"))[:] = q
        nc.createVariable("s", "f8", ("obs", "c"))[:] = q[:, 0, :]
    with open_trajectories(path) as ds:
        assert ds["q"].dims == ("trajectory", "obs", "c") and ds["s"].dims == ("obs", "c")
        np.testing.assert_array_equal(ds["q"].values, q.transpose(1, 0, 2))
        np.testing.assert_array_equal(ds["s"].values, q[:, 0, :])
        assert ds["x"].dims == ("trajectory", "obs")
        assert ds.encoding["source"] == str(path) and ds.encoding["unlimited_dims"] == {"obs"}
        assert ds["x"].encoding["original_shape"] == (k, n)  # the variable's shape in the file
    # without a variable along obs, the dataset still opens (there is nothing to put first)
    drop = ["time", "x", "y", "z", "vx", "vy", "vz", "q", "s"]
    with open_trajectories(path, drop_variables=drop) as ds:
        assert dict(ds.sizes) == {"trajectory": n}


def _open_descriptors(path) -> int:
    """This process's file descriptors open on ``path`` (Linux)."""
    fds = "/proc/self/fd"
    return sum(os.path.realpath(os.path.join(fds, fd)) == str(path) for fd in os.listdir(fds))


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="counts descriptors in /proc")
def test_open_trajectories_closes_the_file_and_reads_a_variable_once(tmp_path, monkeypatch):
    from flowseq.tracking import outputs

    n = 30
    x = np.random.default_rng(4).standard_normal((n, 3))
    with TrajectoryWriter(tmp_path / "t.nc", n) as w:
        for j in range(3):
            w.append(0.5 * j, x, -x)
    path = (tmp_path / "t.nc").resolve()
    reads, real = [], outputs._Swapped._get
    monkeypatch.setattr(outputs._Swapped, "_get", lambda self, key: reads.append(key) or real(self, key))
    ds = open_trajectories(path)
    assert _open_descriptors(path) == 1
    first, again = ds["vx"].values, ds["vx"].values
    np.testing.assert_array_equal(first, np.repeat(-x[:, :1], 3, axis=1))
    assert again is first or np.shares_memory(again, first)
    assert len(reads) == 1  # kept in memory once read, as xarray's cache=True does
    ds.close()
    assert _open_descriptors(path) == 0
    with open_trajectories(path, cache=None) as ds:  # None: xarray's default, cached without dask
        ds["vx"].values, ds["vx"].values
        assert len(reads) == 2
    with open_trajectories(path, cache=False) as ds:
        ds["vx"].values, ds["vx"].values
        assert len(reads) == 4
    assert _open_descriptors(path) == 0


def test_open_trajectories_of_a_file_with_no_observations_yet(tmp_path):
    w = TrajectoryWriter(tmp_path / "t.nc", 4)
    ds = open_trajectories(w.part)
    assert ds["x"].shape == (4, 0)
    assert ds["x"].isel(obs=slice(None, None, -1)).values.shape == (4, 0)
    assert ds["vz"].isel(trajectory=1).values.shape == (0,)
    assert ds["y"].isel(trajectory=[0, 2]).values.shape == (2, 0)
    assert ds["y"].isel(trajectory=[3, 1], obs=[]).values.shape == (2, 0)
    ds.close()
    w.close(complete=False)
