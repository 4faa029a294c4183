"""The ``flowseq`` xarray engine: ``xr.open_dataset(path, engine="flowseq", ...)``."""

from __future__ import annotations

import io
import types

import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq import Block, Grid, make_field
from flowseq.errors import FieldFileError, FlowseqError
from flowseq.io import hdf5_, netcdf_
from flowseq.io.backend import FlowseqBackendEntrypoint

GRID = Grid((0.0, 0.0, 0.0), (0.4, 0.3, 0.2), (4, 3, 2))  # spacing 0.1 on every axis


@pytest.fixture
def seq_field(rng):
    return make_field(
        GRID,
        {"U_fluid": rng.normal(size=(3,) + GRID.shape + (3,)), "rho_fluid": rng.uniform(1, 2, size=(3,) + GRID.shape)},
        time=[0.0, 1.0, 2.0],
        units={"U_fluid": "m/s"},
        attrs={"period": 3.0},
    )


@pytest.fixture(params=["nc", "h5"])
def binary_file(request, seq_field, tmp_path):
    path = tmp_path / f"seq.{request.param}"
    (netcdf_.write_netcdf if request.param == "nc" else hdf5_.write_hdf5)(seq_field, path)
    return path


def write_text_field(path, u_of):
    """A DEM text field on GRID, points in reverse order; values from ``u_of(x, y, z)``."""
    lines = ["x y z U_x U_y U_z"]
    for x, y, z in GRID.center_points()[::-1]:
        ux, uy, uz = u_of(x, y, z)
        lines.append(f"{x:.6f} {y:.6f} {z:.6f} {float(ux)!r} {float(uy)!r} {float(uz)!r}")
    path.write_text("\n".join(lines) + "\n")


def test_engine_is_registered():
    engines = xr.backends.list_engines()
    assert "flowseq" in engines and isinstance(engines["flowseq"], FlowseqBackendEntrypoint)
    ep = FlowseqBackendEntrypoint()
    assert "NetCDF" in ep.description
    for key in (
        "filename_or_obj",
        "drop_variables",
        "region",
        "binsize",
        "grid",
        "interpolate",
        "columns",
        "rho_file",
        "window",
        "halo",
    ):
        assert key in ep.open_dataset_parameters


def test_binary_files_open_lazily_and_identically(binary_file, seq_field):
    with xr.open_dataset(binary_file, engine="flowseq") as ds:
        assert ds["U_fluid"].variable._in_memory is False
        xr.testing.assert_identical(ds.load(), seq_field)


def test_binary_window_and_drop_variables(binary_file, seq_field):
    with xr.open_dataset(
        binary_file,
        engine="flowseq",
        window=((0.15, 0.05, 0.0), (0.25, 0.15, 0.05)),
        halo=0,
        drop_variables="rho_fluid",
    ) as ds:
        assert list(ds.data_vars) == ["U_fluid"]
        # x cells 1, 2; y cells 0, 1; z cell 0
        assert ds.sizes["x"] == 2 and ds.sizes["y"] == 2 and ds.sizes["z"] == 1
        np.testing.assert_array_equal(ds["U_fluid"].values, seq_field["U_fluid"].values[:, 1:3, 0:2, 0:1])
        assert Grid.from_dataset(ds).isclose(Grid((0.1, 0.0, 0.0), (0.3, 0.2, 0.1), (2, 2, 1)))


def test_binary_grid_must_agree(binary_file):
    with pytest.raises(FieldFileError, match="differs from the grid asked for"):
        xr.open_dataset(binary_file, engine="flowseq", region=(0, 1, 0, 1, 0, 1), binsize=0.1)
    with xr.open_dataset(binary_file, engine="flowseq", region=(0, 0.4, 0, 0.3, 0, 0.2), binsize=0.1) as ds:
        assert Grid.from_dataset(ds) == GRID


def test_steady_binary_file(seq_field, tmp_path):
    steady = seq_field.isel(time=0, drop=True)
    path = tmp_path / "f.nc"
    flowseq.write_field(steady, path)
    with xr.open_dataset(path, engine="flowseq") as ds:
        xr.testing.assert_identical(ds.load(), steady)


def _text_or_skip(call):
    try:
        return call()
    except NotImplementedError:
        pytest.skip("flowseq.io.text.read_text is not written yet")


def test_text_file_through_the_engine(tmp_path):
    path = tmp_path / "U.txt"
    write_text_field(path, lambda x, y, z: (x + 2 * y, -z, 0.5))
    ds = _text_or_skip(
        lambda: xr.open_dataset(path, engine="flowseq", region=Block(0, 0.4, 0, 0.3, 0, 0.2), binsize=0.1)
    )
    assert Grid.from_dataset(ds) == GRID
    u = ds["U_fluid"].values
    x, y, z = GRID.centers()
    np.testing.assert_allclose(u[..., 0], x[:, None, None] + 2 * y[None, :, None] + 0 * z, rtol=0, atol=1e-5)
    np.testing.assert_allclose(u[..., 1], np.broadcast_to(-z, GRID.shape), rtol=0, atol=1e-5)
    np.testing.assert_array_equal(u[..., 2], 0.5)
    # the same through read_field, and with the region given as six numbers
    xr.testing.assert_identical(ds, flowseq.read_field(path, region=Block(0, 0.4, 0, 0.3, 0, 0.2), binsize=0.1))
    ds6 = xr.open_dataset(
        path,
        engine="flowseq",
        region=(0, 0.4, 0, 0.3, 0, 0.2),
        binsize=0.1,
        window=((0, 0, 0), (0.1, 0.1, 0.1)),
        halo=0,
    )
    np.testing.assert_array_equal(ds6["U_fluid"].values, u[:1, :1, :1])


def test_text_file_needs_a_grid(tmp_path):
    path = tmp_path / "U.txt"
    write_text_field(path, lambda x, y, z: (1.0, 2.0, 3.0))
    with pytest.raises(FlowseqError, match="needs a grid: pass region= and binsize="):
        _text_or_skip(lambda: xr.open_dataset(path, engine="flowseq"))


def test_region_as_numbers_must_be_six():
    with pytest.raises(FlowseqError, match=r"region as numbers needs 6 \(xlo xhi ylo yhi zlo zhi\), got 4"):
        FlowseqBackendEntrypoint().open_dataset(__file__, region=(0, 1, 0, 1))


def test_file_objects_and_missing_files_are_refused(tmp_path):
    ep = FlowseqBackendEntrypoint()
    with pytest.raises(FlowseqError, match="the flowseq engine opens files by path, got BytesIO"):
        ep.open_dataset(io.BytesIO(b"x y z"))
    with pytest.raises(FieldFileError, match=r"nothere\.nc: no such file"):
        ep.open_dataset(tmp_path / "nothere.nc")


def test_guess_can_open(binary_file, tmp_path):
    ep = FlowseqBackendEntrypoint()
    assert ep.guess_can_open(binary_file) and ep.guess_can_open(str(binary_file))
    field = tmp_path / "U.dat"
    field.write_text("\n# exported\nx y z U_x U_y U_z\n0 0 0 1 2 3\n")
    assert ep.guess_can_open(field)
    seq = tmp_path / "frames.txt"
    seq.write_text("# a sequence\nperiod 2.0\n0.0 U_0.txt\n1.0 U_1.txt rho_1.txt\n")
    assert ep.guess_can_open(seq)
    other = tmp_path / "notes.txt"
    other.write_text("some notes\n1 2 3\n")
    assert not ep.guess_can_open(other)
    data = tmp_path / "numbers.txt"
    data.write_text("0.0 1.0 2.0\n")
    assert not ep.guess_can_open(data)
    assert ep.guess_can_open(tmp_path / "missing.seq")  # unreadable: by suffix
    assert not ep.guess_can_open(tmp_path / "missing.txt")
    for odd in (None, 3, io.BytesIO(b"CDF"), tmp_path, object()):
        assert ep.guess_can_open(odd) is False


def test_sequence_hook_without_sequence_support(tmp_path, monkeypatch):
    import flowseq.sequence as seqmod

    def not_yet(*a, **k):
        raise NotImplementedError("open_sequence")

    monkeypatch.setattr(seqmod, "open_sequence", not_yet)
    path = tmp_path / "flow.seq"
    path.write_text("0.0 U_0.txt\n1.0 U_1.txt\n")
    with pytest.raises(
        FlowseqError, match=r"flow\.seq is a sequence index, but reading sequences is not available yet"
    ):
        xr.open_dataset(path, engine="flowseq")


def test_sequence_hook_hands_over_to_open_sequence(tmp_path, monkeypatch, seq_field):
    import flowseq.sequence as seqmod

    seen = {}

    def fake_open_sequence(path, **keywords):
        seen["path"], seen["keywords"] = path, keywords
        return types.SimpleNamespace(dataset=seq_field)

    monkeypatch.setattr(seqmod, "open_sequence", fake_open_sequence)
    path = tmp_path / "frames.txt"
    path.write_text("0.0 U_0.txt\n1.0 U_1.txt\n")
    ds = xr.open_dataset(
        path, engine="flowseq", periodic=True, region=Block(0, 1, 0, 1, 0, 1), binsize=0.5, drop_variables=["rho_fluid"]
    )
    assert seen["path"] == path
    kw = seen["keywords"]
    assert kw["periodic"] is True and kw["binsize"] == 0.5 and kw["extrapolation"] == "error"
    assert "window" not in kw
    assert list(ds.data_vars) == ["U_fluid"]
    np.testing.assert_array_equal(ds["U_fluid"].values, seq_field["U_fluid"].values)


def test_lazy_time_indexing_reads_one_frame(binary_file, seq_field, monkeypatch):
    from flowseq.io.reader import FrameSource

    calls = []
    real = FrameSource._read_block

    def counting(self, name, tkey, spatial, ckey=slice(None)):
        calls.append((name, tkey))
        return real(self, name, tkey, spatial, ckey)

    monkeypatch.setattr(FrameSource, "_read_block", counting)
    ds = xr.open_dataset(binary_file, engine="flowseq")
    assert calls == []
    np.testing.assert_array_equal(ds["U_fluid"].isel(time=2).values, seq_field["U_fluid"].values[2])
    assert calls == [("U_fluid", 2)]
    ds.close()
