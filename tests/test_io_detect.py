"""The one format detector (flowseq.io.detect): magic bytes, suffix, first line, directory layout."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import flowseq
from flowseq import Grid, make_field
from flowseq.io import detect as det
from flowseq.io.detect import detect, identify, sniff_magic, suffix_kind

GRID = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))


@pytest.fixture
def netcdf4_file(tmp_path):
    """A netCDF-4 field (an HDF5 file underneath) named without a known suffix."""
    path = tmp_path / "field.nc"
    flowseq.write_field(make_field(GRID, {"rho_fluid": np.ones(GRID.shape)}), path)
    odd = tmp_path / "field.dat"
    odd.write_bytes(path.read_bytes())
    return path, odd


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_magic_bytes_come_first(netcdf4_file, tmp_path):
    nc, odd = netcdf4_file
    assert sniff_magic(nc) == "hdf5" and sniff_magic(nc.read_bytes()[:8]) == "hdf5"
    assert detect(nc) == "netcdf"
    # an HDF5 container is netCDF unless its suffix says HDF5 (the NetCDF reader hands plain HDF5 to h5py)
    assert detect(odd) == "netcdf"
    as_h5 = tmp_path / "field.h5"
    as_h5.write_bytes(nc.read_bytes())
    assert detect(as_h5) == "hdf5"
    with h5py.File(tmp_path / "plain.h5", "w") as f:
        f["a"] = np.zeros(3)
    assert detect(tmp_path / "plain.h5") == "hdf5"
    # classic NetCDF (CDF-1, CDF-2, CDF-5) whatever the suffix, even a misleading one
    for version in (1, 2, 5):
        classic = tmp_path / f"classic{version}.csv"
        classic.write_bytes(b"CDF" + bytes([version]) + bytes(60))
        assert sniff_magic(classic) == "netcdf" and detect(classic) == "netcdf"
    # "CDF" followed by text is not the magic
    assert sniff_magic(b"CDF stuff\n") is None


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        pytest.param("a.nc", "netcdf", id="nc"),
        pytest.param("a.NC4", "netcdf", id="nc4-upper"),
        pytest.param("a.cdf", "netcdf", id="cdf"),
        pytest.param("a.h5", "hdf5", id="h5"),
        pytest.param("a.hdf5", "hdf5", id="hdf5"),
        pytest.param("a.csv", "csv", id="csv"),
        pytest.param("a.seq", "sequence", id="seq"),
    ],
)
def test_suffix_when_the_file_cannot_be_read(tmp_path, name, kind):
    assert suffix_kind(name) == kind
    assert identify(tmp_path / name) == kind == detect(tmp_path / name)


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        pytest.param("x y z U_x U_y U_z\n0 0 0 1 2 3\n", "text", id="field-header"),
        pytest.param("\n# exported\nX Y Z rho_fluid\n", "text", id="header-after-comment"),
        pytest.param("\ufeffx y z T\n", "text", id="bom"),
        pytest.param("x y z # columns a, b\n", "text", id="comma-in-comment"),
        pytest.param('"Points:0","Points:1","Points:2","U:0"\n', "csv", id="csv-header"),
        pytest.param("# a, b\ncellnumber, x-coordinate\n", "csv", id="csv-after-comment"),
        pytest.param("# pump\nperiod 0.04\n0 U_0.nc\n", "sequence", id="period"),
        pytest.param("0.0 frames/U_0.txt frames/rho_0.txt\n", "sequence", id="time-file-rho"),
        pytest.param('0.0 "frames/U 0.nc" "frames/rho 0.nc"\n', "sequence", id="quoted-names"),
    ],
)
def test_first_meaningful_line(tmp_path, text, kind):
    for name in ("f.txt", "f.dat", "f"):
        assert identify(write(tmp_path, name, text)) == kind
        assert detect(tmp_path / name) == kind


@pytest.mark.parametrize(
    "text",
    [
        pytest.param("0.5 0.5 0.5 1 2 3\n", id="data-line"),
        pytest.param("0.0 1.0\n", id="two-numbers"),
        pytest.param("some notes\n0 U.nc\n", id="words"),
        pytest.param("# only a comment\n\n", id="comments-only"),
        pytest.param("", id="empty"),
    ],
)
def test_nothing_marks_it_then_text(tmp_path, text):
    path = write(tmp_path, "f.txt", text)
    assert identify(path) is None
    assert detect(path) == "text"  # the text reader says what the file lacks


def test_binary_without_magic_and_directories(tmp_path):
    blob = tmp_path / "blob.bin"
    blob.write_bytes(b"0 U.nc\n\0\1\2")
    assert identify(blob) is None and detect(blob) == "text"
    assert identify(tmp_path) is None and detect(tmp_path) == "text"


@pytest.mark.parametrize("odd", [None, 3, object(), "bad\0name.nc", b"bytes"])
def test_never_raises(odd):
    assert identify(odd) is None or identify(odd) in det.KINDS
    assert detect(odd) in det.KINDS
    assert sniff_magic(odd) is None or isinstance(odd, bytes)


def test_a_new_format_is_one_table_entry(tmp_path, monkeypatch):
    case = tmp_path / "case"
    (case / "system").mkdir(parents=True)
    (case / "system" / "controlDict").write_text("FoamFile {}\n")
    assert detect(case) == "foam"  # the entry issue 14 added; without it the folder is nothing known
    monkeypatch.setattr(det, "LAYOUTS", ())
    assert detect(case) == "text"
    monkeypatch.setattr(det, "LAYOUTS", (("system/controlDict", "foam"),))
    assert detect(case) == "foam"
    monkeypatch.setitem(det.SUFFIXES, ".pvd", "pvd")
    assert detect(write(tmp_path, "run.pvd", "<?xml version='1.0'?>\n")) == "pvd"


def test_callers_agree(netcdf4_file, tmp_path):
    """The reader dispatch, the engine, the sequence index and read_field use the one rule."""
    from flowseq.io import file_kind
    from flowseq.io.backend import FlowseqBackendEntrypoint
    from flowseq.seqfile import looks_like_sequence_file

    nc, odd = netcdf4_file
    seq = write(tmp_path, "frames.txt", "0 field.nc\n1 field.dat\n")
    assert file_kind is detect
    assert looks_like_sequence_file(seq) and not looks_like_sequence_file(nc)
    ep = FlowseqBackendEntrypoint()
    assert ep.guess_can_open(odd) and ep.guess_can_open(seq)
    assert not ep.guess_can_open(write(tmp_path, "e.csv", "x,y,z,U\n"))  # a CSV needs a column mapping
    np.testing.assert_array_equal(flowseq.read_field(odd)["rho_fluid"].values, np.ones(GRID.shape))
