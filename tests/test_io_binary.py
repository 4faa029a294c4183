"""NetCDF and HDF5 field files: round trips, layout, atomic writes, errors, frame-by-frame access."""

from __future__ import annotations

import os
import threading

import h5py
import netCDF4
import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq import Grid, make_field
from flowseq.errors import FieldError, FieldFileError, FlowseqError, FlowseqWarning, OutputExistsError, SequenceError
from flowseq.io import hdf5_, netcdf_
from flowseq.io.reader import open_frames
from flowseq.io.writer import open_frame_writer
from flowseq.window import window_slices

# an awkward grid: corners that are not short binary fractions (0.1 + 0.2 != 0.3)
GRID = Grid((0.1, -0.3, 1e-7), (0.7, 0.1 + 0.2, 3.3), (4, 3, 2))

FORMATS = {
    "nc": (netcdf_.write_netcdf, netcdf_.read_netcdf, netcdf_),
    "h5": (hdf5_.write_hdf5, hdf5_.read_hdf5, hdf5_),
}


@pytest.fixture(params=["nc", "h5"])
def fmt(request):
    return request.param


@pytest.fixture
def field(rng):
    u = rng.normal(size=GRID.shape + (3,))
    rho = rng.uniform(900, 1100, size=GRID.shape)
    k = rng.uniform(size=GRID.shape)
    return make_field(
        GRID,
        {"U_fluid": u, "rho_fluid": rho, "k": k},
        units={"U_fluid": "m/s", "rho_fluid": "kg/m3", "k": "m2/s2"},
        attrs={"source": "synthetic", "solver_steps": np.int64(12)},
    )


@pytest.fixture
def seq_field(rng):
    times = np.array([0.0, 0.25, 0.5, 1.0])
    u = rng.normal(size=(4,) + GRID.shape + (3,))
    rho = rng.uniform(900, 1100, size=(4,) + GRID.shape)
    return make_field(
        GRID, {"U_fluid": u, "rho_fluid": rho}, time=times, units={"U_fluid": "m/s"}, attrs={"period": 1.5}
    )


def write(fmt, ds, path, **kw):
    return FORMATS[fmt][0](ds, path, **kw)


def read(fmt, path, **kw):
    return FORMATS[fmt][1](path, **kw)


def assert_grid_bits(a: Grid, b: Grid):
    assert a == b
    assert a.lo.tobytes() == b.lo.tobytes() and a.hi.tobytes() == b.hi.tobytes()


# -- round trips ------------------------------------------------------------------


def test_round_trip_is_identical(fmt, field, tmp_path):
    path = tmp_path / f"f.{fmt}"
    write(fmt, field, path)
    back = read(fmt, path)
    xr.testing.assert_identical(back, field)
    assert_grid_bits(Grid.from_dataset(back), GRID)
    assert back["U_fluid"].dtype == np.float64 and back["U_fluid"].values.flags.c_contiguous


def test_sequence_round_trip_keeps_times_and_period(fmt, seq_field, tmp_path):
    path = tmp_path / f"s.{fmt}"
    write(fmt, seq_field, path)
    back = read(fmt, path)
    xr.testing.assert_identical(back, seq_field)
    assert back.attrs["period"] == 1.5
    np.testing.assert_array_equal(back["time"].values, [0.0, 0.25, 0.5, 1.0])


@pytest.mark.parametrize("src, dst", [("nc", "h5"), ("h5", "nc")])
def test_cross_format(src, dst, seq_field, tmp_path):
    a = tmp_path / f"a.{src}"
    write(src, seq_field, a)
    # the other format's reader reads it too (NetCDF-4 is HDF5; h5py files carry dimension scales)
    xr.testing.assert_identical(read(dst, a), seq_field)
    b = tmp_path / f"b.{dst}"
    write(dst, read(src, a), b)
    xr.testing.assert_identical(read(dst, b), seq_field)


def test_hdf5_file_is_self_describing_for_netcdf_readers(seq_field, tmp_path):
    path = tmp_path / "s.h5"
    hdf5_.write_hdf5(seq_field, path)
    with xr.open_dataset(path, engine="netcdf4") as ds:
        assert ds["U_fluid"].dims == ("time", "x", "y", "z", "component")
        np.testing.assert_array_equal(ds["U_fluid"].values, seq_field["U_fluid"].values)
        np.testing.assert_array_equal(ds["time"].values, seq_field["time"].values)
        assert list(ds["component"].values) == ["x", "y", "z"]
        assert ds["U_fluid"].attrs["units"] == "m/s"
    with h5py.File(path) as f:
        assert f["x"].is_scale and f["time"].is_scale
        assert [d.label for d in f["U_fluid"].dims] == ["time", "x", "y", "z", "component"]


def test_write_field_and_read_field_dispatch(fmt, field, tmp_path):
    path = tmp_path / f"f.{fmt}"
    flowseq.write_field(field, path)
    xr.testing.assert_identical(flowseq.read_field(path), field)
    # a grid asked for must agree with the file's
    with pytest.raises(FieldFileError, match="differs from the grid asked for"):
        flowseq.read_field(path, grid=Grid((0, 0, 0), (1, 1, 1), (4, 3, 2)))


def test_float32_storage(fmt, field, tmp_path):
    path = tmp_path / f"f32.{fmt}"
    write(fmt, field, path, dtype="float32")
    if fmt == "nc":
        with netCDF4.Dataset(path) as nc:
            assert nc["U_fluid"].dtype == np.float32 and nc["x"].dtype == np.float64
    else:
        with h5py.File(path) as f:
            assert f["U_fluid"].dtype == np.float32 and f["x"].dtype == np.float64
    back = read(fmt, path)
    assert back["U_fluid"].dtype == np.float32  # readers return the stored type
    np.testing.assert_array_equal(back["U_fluid"].values, field["U_fluid"].values.astype(np.float32))
    assert back["x"].dtype == np.float64
    assert_grid_bits(Grid.from_dataset(back), GRID)
    wide = read(fmt, path, dtype="float64")
    assert wide["rho_fluid"].dtype == np.float64
    np.testing.assert_array_equal(
        wide["rho_fluid"].values, field["rho_fluid"].values.astype(np.float32).astype(np.float64)
    )
    # a float32 dataset stays float32 without being asked
    again = tmp_path / f"again.{fmt}"
    write(fmt, back, again)
    assert read(fmt, again)["k"].dtype == np.float32


def test_float32_overflow_is_refused(fmt, field, tmp_path):
    field["k"][1, 2, 0] = 1e39
    with pytest.raises(
        FieldError, match=r"variable 'k' of frame 0 overflows float32 \(value 1e\+39\) at cell \(1, 2, 0\)"
    ):
        write(fmt, field, tmp_path / f"o.{fmt}", dtype="float32")
    assert os.listdir(tmp_path) == []


def test_bad_storage_dtype(fmt, field, tmp_path):
    with pytest.raises(FlowseqError, match=r"storage dtype must be 'float32' or 'float64', got 'int16'"):
        write(fmt, field, tmp_path / f"x.{fmt}", dtype="int16")


def test_one_frame_is_one_chunk(seq_field, field, tmp_path):
    nx, ny, nz = GRID.shape
    netcdf_.write_netcdf(seq_field, tmp_path / "s.nc")
    netcdf_.write_netcdf(field, tmp_path / "f.nc")
    with netCDF4.Dataset(tmp_path / "s.nc") as nc:
        assert nc["U_fluid"].chunking() == [1, nx, ny, nz, 3]
        assert nc["rho_fluid"].chunking() == [1, nx, ny, nz]
        assert nc["U_fluid"].filters()["zlib"] is False
    with netCDF4.Dataset(tmp_path / "f.nc") as nc:
        assert nc["U_fluid"].chunking() == "contiguous"
    hdf5_.write_hdf5(seq_field, tmp_path / "s.h5")
    hdf5_.write_hdf5(field, tmp_path / "f.h5")
    with h5py.File(tmp_path / "s.h5") as f:
        assert f["U_fluid"].chunks == (1, nx, ny, nz, 3) and f["U_fluid"].compression is None
    with h5py.File(tmp_path / "f.h5") as f:
        assert f["U_fluid"].chunks is None  # contiguous


def test_unsupported_attribute_is_refused(fmt, field, tmp_path):
    field.attrs["meta"] = {"a": 1}
    with pytest.raises(FieldError, match=r"attribute 'meta' = \{'a': 1\} cannot be stored in NetCDF/HDF5"):
        write(fmt, field, tmp_path / f"a.{fmt}")


def test_bool_and_string_list_attributes(fmt, field, tmp_path):
    field.attrs["converged"] = True
    field.attrs["solvers"] = ["simpleFoam", "pimpleFoam"]
    write(fmt, field, tmp_path / f"a.{fmt}")
    back = read(fmt, tmp_path / f"a.{fmt}")
    assert back.attrs["converged"] == 1
    assert list(back.attrs["solvers"]) == ["simpleFoam", "pimpleFoam"]


# -- atomic writes and overwriting ---------------------------------------------------


def test_failure_mid_write_leaves_nothing(fmt, seq_field, tmp_path, monkeypatch):
    module = FORMATS[fmt][2]
    real = module.FrameWriter._write_frame

    def failing(self, k, time, arrays):
        if k == 2:
            raise OSError("disk full")
        real(self, k, time, arrays)

    monkeypatch.setattr(module.FrameWriter, "_write_frame", failing)
    with pytest.raises(OSError, match="disk full"):
        write(fmt, seq_field, tmp_path / f"s.{fmt}")
    assert os.listdir(tmp_path) == []  # no target, no temporary file


def test_failure_keeps_the_old_file(fmt, field, seq_field, tmp_path, monkeypatch):
    path = tmp_path / f"s.{fmt}"
    write(fmt, field, path)
    before = path.read_bytes()
    module = FORMATS[fmt][2]
    monkeypatch.setattr(module.FrameWriter, "_write_frame", lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        write(fmt, seq_field, path, force=True)
    assert path.read_bytes() == before and os.listdir(tmp_path) == [path.name]


def test_overwrite_refused_without_force(fmt, field, seq_field, tmp_path):
    path = tmp_path / f"f.{fmt}"
    write(fmt, field, path)
    before = path.read_bytes()
    with pytest.raises(OutputExistsError, match=rf"f\.{fmt} exists; pass force=True \(or --force\) to overwrite it"):
        write(fmt, seq_field, path)
    assert path.read_bytes() == before
    write(fmt, seq_field, path, force=True)
    xr.testing.assert_identical(read(fmt, path), seq_field)


# -- files that are not flowseq fields -------------------------------------------------


def test_unreadable_files(fmt, tmp_path):
    path = tmp_path / f"junk.{fmt}"
    path.write_bytes(b"this is not a binary field file\n" * 10)
    name = "NetCDF" if fmt == "nc" else "HDF5"
    with pytest.raises(FieldFileError, match=rf"junk\.{fmt}: cannot be read as {name}"):
        read(fmt, path)


def test_truncated_file(fmt, seq_field, tmp_path):
    path = tmp_path / f"t.{fmt}"
    write(fmt, seq_field, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FieldFileError, match=rf"t\.{fmt}: cannot (be )?read"):
        read(fmt, path)


def test_not_a_field(fmt, tmp_path):
    path = tmp_path / f"nofield.{fmt}"
    xr.Dataset({"a": ("t", [1.0, 2.0])}).to_netcdf(path, engine="netcdf4")
    with pytest.raises(
        FieldFileError, match=r"nofield\.\w+: not a flowseq field: no x, y, z dimension\(s\) \(dimensions found: t\)"
    ):
        read(fmt, path)


def test_no_field_variables(fmt, tmp_path):
    path = tmp_path / f"novars.{fmt}"
    xr.Dataset(coords={"x": [0.5, 1.5], "y": [0.5], "z": [0.5]}).assign(label=("x", [1.0, 2.0])).to_netcdf(path)
    with pytest.warns(FlowseqWarning, match=r"skipped variable\(s\) that are not fields on the grid: label"):
        with pytest.raises(FieldFileError, match=r"not a flowseq field: no variable has dimensions \(x, y, z\)"):
            read(fmt, path)


def _to_netcdf_raw(ds, path):
    ds.to_netcdf(path, engine="netcdf4")


def test_inconsistent_grid_attributes(fmt, field, tmp_path):
    bad = field.copy()
    bad.attrs["grid_shape"] = np.array([5, 3, 2])
    path = tmp_path / f"shape.{fmt}"
    _to_netcdf_raw(bad, path)
    with pytest.raises(
        FieldFileError,
        match=r"inconsistent grid attributes: grid_shape says 5 cells along x but dimension x has length 4",
    ):
        read(fmt, path)

    shifted = field.copy()
    shifted.attrs["grid_lo"] = GRID.lo + np.array([0.05, 0, 0])
    path = tmp_path / f"shift.{fmt}"
    _to_netcdf_raw(shifted, path)
    with pytest.raises(FieldFileError, match=r"inconsistent grid attributes: coordinate x\[0\] = 0\.175 but the grid"):
        read(fmt, path)

    partial = field.copy()
    del partial.attrs["grid_shape"]
    path = tmp_path / f"partial.{fmt}"
    _to_netcdf_raw(partial, path)
    with pytest.raises(FieldFileError, match=r"inconsistent grid attributes: has grid_lo, grid_hi but not grid_shape"):
        read(fmt, path)


def test_non_finite_value_is_located(fmt, seq_field, tmp_path):
    seq_field["U_fluid"][2, 1, 2, 0, 1] = np.nan
    path = tmp_path / f"nan.{fmt}"
    _to_netcdf_raw(seq_field, path)
    # the one value check of flowseq.source.check_values, naming the file, the frame and its time
    with pytest.raises(
        FieldFileError,
        match=rf"nan\.{fmt}, frame 2 \(time 0\.5\): 'U_fluid' has 1 non-finite values, the first nan in cell \(1, 2, 0\)",
    ):
        read(fmt, path)
    with FORMATS[fmt][2].open_frames(path) as src:  # the other frames are fine
        src.read_frame(1)
        with pytest.raises(FieldFileError, match=r"frame 2 \(time 0\.5\)"):
            src.read_frame(2)
    # a window counts cells from its own first cell, and says where that is
    lo, hi = GRID.cell_center(np.ravel_multi_index((1, 1, 0), GRID.shape)), GRID.hi
    with FORMATS[fmt][2].open_frames(path, window=(lo, hi), halo=0) as src:
        with pytest.raises(
            FieldFileError, match=r"frame 2 \(time 0\.5\), cells counted from \(1, 1, 0\): .* in cell \(0, 1, 0\)"
        ):
            src.read_frame(2)


def test_times_must_increase(fmt, seq_field, tmp_path):
    bad = seq_field.assign_coords(time=[0.0, 0.5, 0.5, 1.0])
    path = tmp_path / f"t.{fmt}"
    _to_netcdf_raw(bad, path)
    with pytest.raises(FieldFileError, match=r"strictly increasing: frame 1 has time 0\.5 and frame 2 has time 0\.5"):
        read(fmt, path)
    with pytest.raises(SequenceError, match=r"strictly increasing: frame 1 has time 0\.5 and frame 2 has time 0\.5"):
        write(fmt, bad, tmp_path / f"w.{fmt}")


def test_write_refuses_non_fields(fmt, field, tmp_path):
    with pytest.raises(FieldError, match=r"variable 'extra' has dimensions \('x', 'w'\)"):
        write(fmt, field.assign(extra=(("x", "w"), np.zeros((4, 2)))), tmp_path / f"a.{fmt}")
    with pytest.raises(FieldError, match=r"the dataset has no field variables to write"):
        write(fmt, field.drop_vars(["U_fluid", "rho_fluid", "k"]), tmp_path / f"b.{fmt}")


# -- data sets made by hand ----------------------------------------------------------


def test_hand_built_dataset_without_grid_attributes(fmt, rng, tmp_path):
    u = rng.normal(size=(3, 2, 1, 3))
    ds = xr.Dataset(
        {"U_fluid": (("x", "y", "z", "component"), u)},
        coords={"x": [0.5, 1.5, 2.5], "y": [0.0, 0.25], "z": [7.0], "component": ["x", "y", "z"]},
    )
    # SPEC §2: the single z centre gets the smallest spacing of the others (0.25)
    expected = Grid((0.0, -0.125, 6.875), (3.0, 0.375, 7.125), (3, 2, 1))
    raw = tmp_path / f"raw.{fmt}"
    ds.to_netcdf(raw)  # no grid attributes in the file
    back = read(fmt, raw)
    assert Grid.from_dataset(back) == expected
    np.testing.assert_array_equal(back["U_fluid"].values, u)
    mine = tmp_path / f"mine.{fmt}"
    write(fmt, ds, mine)  # written by flowseq: grid attributes added
    back = read(fmt, mine)
    assert Grid.from_dataset(back) == expected and "grid_lo" in back.attrs


def test_every_axis_single_cell(fmt, tmp_path):
    ds = xr.Dataset({"rho_fluid": (("x", "y", "z"), [[[1000.0]]])}, coords={"x": [2.0], "y": [3.0], "z": [4.0]})
    write(fmt, ds, tmp_path / f"one.{fmt}")
    assert Grid.from_dataset(read(fmt, tmp_path / f"one.{fmt}")) == Grid((1.5, 2.5, 3.5), (2.5, 3.5, 4.5), (1, 1, 1))


def test_transposed_variables_are_read_in_canonical_order(fmt, field, tmp_path):
    path = tmp_path / f"zyx.{fmt}"
    field.transpose("component", "z", "y", "x").to_netcdf(path)
    back = read(fmt, path)
    assert back["U_fluid"].dims == ("x", "y", "z", "component")
    np.testing.assert_array_equal(back["U_fluid"].values, field["U_fluid"].values)
    assert back["U_fluid"].values.flags.c_contiguous


def test_plain_hdf5_without_dimension_scales(rng, tmp_path):
    """A bare h5py file (canonical order, no scales) is recognised by shape."""
    times = np.array([1.0, 2.0])
    u = rng.normal(size=(2,) + GRID.shape + (3,))
    rho = rng.uniform(size=GRID.shape)
    path = tmp_path / "bare.h5"
    with h5py.File(path, "w") as f:
        f["time"] = times
        f["U_fluid"] = u
        f["rho_fluid"] = rho  # steady inside a sequence: repeated in every frame
        for k, v in GRID.to_attrs().items():
            f.attrs[k] = v
    back = hdf5_.read_hdf5(path)
    assert Grid.from_dataset(back) == GRID
    np.testing.assert_array_equal(back["U_fluid"].values, u)
    np.testing.assert_array_equal(back["rho_fluid"].values, np.stack([rho, rho]))
    # the NetCDF reader hands such a file to h5py
    xr.testing.assert_identical(netcdf_.read_netcdf(path), back)


# -- frame sources --------------------------------------------------------------------


@pytest.fixture
def seq_files(seq_field, tmp_path):
    out = {}
    for fmt in FORMATS:
        out[fmt] = tmp_path / f"seq.{fmt}"
        write(fmt, seq_field, out[fmt])
    return out


def count_reads(monkeypatch, module):
    cls = module.NetCDFFrameSource if module is netcdf_ else module.HDF5FrameSource
    calls = []
    real = cls._read_raw

    def counting(self, handle, name, key):
        calls.append((name, key))
        return real(self, handle, name, key)

    monkeypatch.setattr(cls, "_read_raw", counting)
    return calls


def test_frame_source_header(fmt, seq_files, seq_field):
    with FORMATS[fmt][2].open_frames(seq_files[fmt]) as src:
        np.testing.assert_array_equal(src.times, [0.0, 0.25, 0.5, 1.0])
        assert src.times.dtype == np.float64
        assert_grid_bits(src.grid, GRID)
        assert src.variables == {
            "U_fluid": (3, np.dtype("float64"), "m/s"),
            "rho_fluid": (1, np.dtype("float64"), None),
        }
        assert src.attrs == {"period": 1.5}
        assert len(src) == 4 and src.frame_nbytes == GRID.ncells * 4 * 8


def test_opening_reads_no_field_data(fmt, seq_files, monkeypatch):
    module = FORMATS[fmt][2]
    calls = count_reads(monkeypatch, module)
    with module.open_frames(seq_files[fmt]) as src:
        assert calls == []
        frame = src.read_frame(1, names=["rho_fluid"])
        assert [c[0] for c in calls] == ["rho_fluid"]
        assert calls[0][1][0] == 1  # only frame 1 was asked of the library
    assert list(frame) == ["rho_fluid"]


def test_h5py_sees_only_coordinate_reads_at_open(seq_files, monkeypatch):
    read_names = []
    real = h5py.Dataset.__getitem__

    def spy(self, key):
        read_names.append(self.name)
        return real(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", spy)
    src = hdf5_.open_frames(seq_files["h5"])
    assert set(read_names) <= {"/x", "/y", "/z", "/time"}
    read_names.clear()
    src.read_frame(3, "U_fluid")
    assert read_names == ["/U_fluid"]
    src.close()


def test_read_frame_values(fmt, seq_files, seq_field):
    with FORMATS[fmt][2].open_frames(seq_files[fmt]) as src:
        for i in (0, 3, -1):
            frame = src.read_frame(i)
            np.testing.assert_array_equal(frame["U_fluid"], seq_field["U_fluid"].values[i])
            np.testing.assert_array_equal(frame["rho_fluid"], seq_field["rho_fluid"].values[i])
            assert frame["U_fluid"].flags.c_contiguous and frame["U_fluid"].shape == GRID.shape + (3,)
        ds = src.frame_dataset(2)
        assert "time" not in ds.dims and Grid.from_dataset(ds) == GRID
        np.testing.assert_array_equal(ds["U_fluid"].values, seq_field["U_fluid"].values[2])
        assert ds["U_fluid"].attrs["units"] == "m/s"


def test_read_frame_errors(fmt, seq_files, field, tmp_path):
    module = FORMATS[fmt][2]
    src = module.open_frames(seq_files[fmt])
    with pytest.raises(
        SequenceError, match=r"frame 4 does not exist; the file holds 4 frames \(0\.\.3, times 0\.\.1\)"
    ):
        src.read_frame(4)
    with pytest.raises(FieldError, match=r"has no variable\(s\) 'p'; it holds U_fluid, rho_fluid"):
        src.read_frame(0, ["p"])
    src.close()
    with pytest.raises(FlowseqError, match="the frame source is closed"):
        src.read_frame(0)
    write(fmt, field, tmp_path / f"steady.{fmt}")
    with module.open_frames(tmp_path / f"steady.{fmt}") as steady:
        assert steady.times is None and len(steady) == 1
        np.testing.assert_array_equal(steady.read_frame()["k"], field["k"].values)
        with pytest.raises(
            SequenceError, match=r"frame 1 does not exist; the file holds a steady field \(frame 0 only\)"
        ):
            steady.read_frame(1)


def test_windowed_source_reads_the_hyperslab_only(fmt, seq_files, seq_field, monkeypatch):
    module = FORMATS[fmt][2]
    lo, hi = (0.3, -0.2, 0.0), (0.45, 0.0, 1.0)
    sub, (sx, sy, sz) = window_slices(GRID, lo, hi, 0)
    assert sub.shape == (2, 2, 1)  # x cells 1, 2; y cells 0, 1; z cell 0
    calls = count_reads(monkeypatch, module)
    with module.open_frames(seq_files[fmt], window=(lo, hi), halo=0) as src:
        assert src.grid == sub and src.file_grid == GRID and src.slices == (sx, sy, sz)
        frame = src.read_frame(2)
    np.testing.assert_array_equal(frame["U_fluid"], seq_field["U_fluid"].values[2, sx, sy, sz])
    np.testing.assert_array_equal(frame["rho_fluid"], seq_field["rho_fluid"].values[2, sx, sy, sz])
    # the library was asked for the window, not the whole frame
    assert calls[0][1][:4] == (2, sx, sy, sz)


def test_windowed_read_equals_the_slice_of_the_full_read(fmt, seq_files):
    full = read(fmt, seq_files[fmt])
    win = read(fmt, seq_files[fmt], window=((0.3, -0.2, 0.0), (0.45, 0.0, 1.0)), halo=0)
    sub, (sx, sy, sz) = window_slices(GRID, (0.3, -0.2, 0.0), (0.45, 0.0, 1.0), 0)
    assert Grid.from_dataset(win) == sub
    np.testing.assert_array_equal(win["U_fluid"].values, full["U_fluid"].values[:, sx, sy, sz])
    via_read_field = flowseq.read_field(seq_files[fmt], window=((0.3, -0.2, 0.0), (0.45, 0.0, 1.0)), halo=0)
    np.testing.assert_array_equal(via_read_field["rho_fluid"].values, win["rho_fluid"].values)


def test_reopen_per_read_gives_the_same(fmt, seq_files, seq_field):
    with FORMATS[fmt][2].open_frames(seq_files[fmt], keep_open=False) as src:
        assert src._handle is None
        np.testing.assert_array_equal(src.read_frame(1)["U_fluid"], seq_field["U_fluid"].values[1])


def test_threads_share_a_source(fmt, seq_files, seq_field):
    results, errors = {}, []
    with open_frames(seq_files[fmt]) as src:

        def work(i):
            try:
                for _ in range(5):
                    results[i] = src.read_frame(i % 4)["U_fluid"]
            except Exception as exc:  # pragma: no cover - reported below
                errors.append(exc)

        threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert errors == []
    for i, arr in results.items():
        np.testing.assert_array_equal(arr, seq_field["U_fluid"].values[i % 4])


def test_lazy_dataset_reads_one_frame(fmt, seq_files, seq_field, monkeypatch):
    module = FORMATS[fmt][2]
    calls = count_reads(monkeypatch, module)
    src = module.open_frames(seq_files[fmt])
    ds = src.to_dataset()
    assert calls == []
    u = ds["U_fluid"].isel(time=1, x=slice(1, 3)).values
    np.testing.assert_array_equal(u, seq_field["U_fluid"].values[1, 1:3])
    assert calls == [("U_fluid", (1, slice(1, 3), slice(0, 3), slice(0, 2), slice(0, 3)))]
    np.testing.assert_array_equal(
        ds["rho_fluid"].isel(time=slice(None, None, -2)).values, seq_field["rho_fluid"].values[::-2]
    )
    point = ds["U_fluid"][3, 2, 1, 0, 2].values  # every index an integer: a 0-d result
    assert point.shape == () and point == seq_field["U_fluid"].values[3, 2, 1, 0, 2]
    picked = ds["rho_fluid"].isel(x=[3, 0], z=1).values  # outer indexing, done by xarray on a basic read
    np.testing.assert_array_equal(picked, seq_field["rho_fluid"].values[:, [3, 0]][..., 1])
    xr.testing.assert_identical(ds.load(), seq_field)
    ds.close()
    assert src._closed


# -- frame writers --------------------------------------------------------------------


@pytest.mark.parametrize("nframes", [None, 3])
def test_frame_writer_round_trip(fmt, rng, tmp_path, nframes):
    module = FORMATS[fmt][2]
    path = tmp_path / f"w.{fmt}"
    frames = [(0.1 * k, rng.normal(size=GRID.shape + (3,)), rng.uniform(size=GRID.shape)) for k in range(3)]
    with module.FrameWriter(
        path, GRID, {"U_fluid": 3, "rho_fluid": 1}, nframes=nframes, attrs={"period": 0.3}, units={"U_fluid": "m/s"}
    ) as w:
        for t, u, rho in frames:
            w.write(t, {"U_fluid": u, "rho_fluid": rho})
            assert not path.exists()  # only renamed into place at the end
    back = read(fmt, path)
    np.testing.assert_array_equal(back["time"].values, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(back["U_fluid"].values, np.stack([f[1] for f in frames]))
    np.testing.assert_array_equal(back["rho_fluid"].values, np.stack([f[2] for f in frames]))
    assert back.attrs["period"] == 0.3 and back["U_fluid"].attrs == {"long_name": "fluid velocity", "units": "m/s"}
    assert_grid_bits(Grid.from_dataset(back), GRID)
    if fmt == "nc":
        with netCDF4.Dataset(path) as nc:
            assert nc.dimensions["time"].isunlimited() == (nframes is None)
            assert nc["U_fluid"].chunking() == [1, *GRID.shape, 3]
    else:
        with h5py.File(path) as f:
            assert f["U_fluid"].maxshape[0] == nframes and f["U_fluid"].chunks == (1, *GRID.shape, 3)


def test_frame_writer_float32(fmt, rng, tmp_path):
    path = tmp_path / f"w32.{fmt}"
    u = rng.normal(size=GRID.shape + (3,))
    with open_frame_writer(path, GRID, {"U_fluid": 3}, dtype="float32") as w:
        w.write(0.0, {"U_fluid": u})
    assert isinstance(w, FORMATS[fmt][2].FrameWriter)
    with open_frames(path) as src:
        assert src.variables["U_fluid"].dtype == np.float32
        np.testing.assert_array_equal(src.read_frame(0)["U_fluid"], u.astype(np.float32))


def test_frame_writer_error_leaves_no_file(fmt, rng, tmp_path):
    path = tmp_path / f"w.{fmt}"
    with pytest.raises(RuntimeError, match="solver crashed"):
        with FORMATS[fmt][2].FrameWriter(path, GRID, {"rho_fluid": 1}) as w:
            w.write(0.0, {"rho_fluid": rng.uniform(size=GRID.shape)})
            raise RuntimeError("solver crashed")
    assert os.listdir(tmp_path) == []


def test_frame_writer_checks(fmt, rng, tmp_path):
    module = FORMATS[fmt][2]
    rho = rng.uniform(size=GRID.shape)
    path = tmp_path / f"w.{fmt}"
    with pytest.raises(SequenceError, match=r"1 frame\(s\) written but nframes=2 was given; the file was not written"):
        with module.FrameWriter(path, GRID, {"rho_fluid": 1}, nframes=2) as w:
            w.write(0.0, {"rho_fluid": rho})
    assert os.listdir(tmp_path) == []
    with pytest.raises(SequenceError, match=r"no frame was written; the file was not written"):
        with module.FrameWriter(path, GRID, {"rho_fluid": 1}):
            pass
    assert os.listdir(tmp_path) == []
    with pytest.raises(SequenceError, match=r"frame 1 is one too many; the writer was made for nframes=1"):
        with module.FrameWriter(path, GRID, {"rho_fluid": 1}, nframes=1) as w:
            w.write(0.0, {"rho_fluid": rho})
            w.write(1.0, {"rho_fluid": rho})
    with module.FrameWriter(path, GRID, {"rho_fluid": 1}) as w:
        w.write(0.0, {"rho_fluid": rho})
        with pytest.raises(SequenceError, match=r"frame 0 has time 0 and frame 1 has time -1"):
            w.write(-1.0, {"rho_fluid": rho})
        with pytest.raises(
            FieldError,
            match=r"frame 1 must hold exactly the variables rho_fluid; missing rho_fluid; unexpected U_fluid",
        ):
            w.write(1.0, {"U_fluid": rho})
        with pytest.raises(
            FieldError, match=r"variable 'rho_fluid' of frame 1 has shape \(4, 3\); the grid needs \(4, 3, 2\)"
        ):
            w.write(1.0, {"rho_fluid": rho[:, :, 0]})
        bad = rho.copy()
        bad[3, 0, 1] = np.inf
        with pytest.raises(
            FieldError, match=r"w\.\w+, frame 1: 'rho_fluid' has 1 non-finite values, the first inf in cell \(3, 0, 1\)"
        ):
            w.write(1.0, {"rho_fluid": bad})
        bad[3, 0, 1] = -2.0
        with pytest.raises(
            FieldError, match=r"frame 1: 'rho_fluid' is negative \(-2\) in cell \(3, 0, 1\); a density must be >= 0"
        ):
            w.write(1.0, {"rho_fluid": bad})
        w.write(1.0, {"rho_fluid": rho})  # the errors above wrote nothing
    assert len(open_frames(path)) == 2
    with pytest.raises(OutputExistsError, match="exists; pass force=True"):
        module.FrameWriter(path, GRID, {"rho_fluid": 1})
    unopened = module.FrameWriter(tmp_path / f"u.{fmt}", GRID, {"rho_fluid": 1})
    with pytest.raises(FlowseqError, match=r"use the writer in a 'with' block before writing frames"):
        unopened.write(0.0, {"rho_fluid": rho})
    with pytest.raises(FieldError, match=r"variable name 'time' is reserved for a coordinate"):
        module.FrameWriter(tmp_path / f"v.{fmt}", GRID, {"time": 1})
    with pytest.raises(FieldError, match=r"variable 'U': ncomp must be 1 \(scalar\) or 3 \(vector\), got 2"):
        module.FrameWriter(tmp_path / f"v.{fmt}", GRID, {"U": 2})


def test_open_frames_dispatch_refuses_text(tmp_path):
    path = tmp_path / "U.txt"
    path.write_text("x y z U_x U_y U_z\n0 0 0 1 2 3\n")
    with pytest.raises(FieldFileError, match=r"U\.txt: is not a NetCDF or HDF5 file"):
        open_frames(path)
    with pytest.raises(FieldFileError, match=r"missing\.nc: no such file"):
        open_frames(tmp_path / "missing.nc")


def test_window_outside_the_file_grid(fmt, seq_files):
    from flowseq.errors import GridError

    with pytest.raises(GridError, match=r"lies entirely outside the grid lo \(0\.1, -0\.3, 1e-07\)"):
        FORMATS[fmt][2].open_frames(seq_files[fmt], window=((5, 5, 5), (6, 6, 6)))


def test_reader_checks_the_expected_grid_against_the_whole_file(fmt, seq_files):
    win = read(fmt, seq_files[fmt], grid=GRID, window=((0.3, -0.2, 0.0), (0.45, 0.0, 1.0)), halo=0)
    assert Grid.from_dataset(win).shape == (2, 2, 1)
    other = Grid(GRID.lo, GRID.hi + 0.5, GRID.shape)
    with pytest.raises(FieldFileError, match=r"seq\.\w+: the file's grid Grid\(.*\) differs from the grid asked for"):
        read(fmt, seq_files[fmt], grid=other)


def test_time_dimension_without_frames(fmt, tmp_path):
    empty = make_field(GRID, {"rho_fluid": np.zeros((0,) + GRID.shape)}, time=[])
    path = tmp_path / f"empty.{fmt}"
    empty.to_netcdf(path)
    with pytest.raises(FieldFileError, match=r"empty\.\w+: the file has a time dimension with no frames in it"):
        read(fmt, path)
