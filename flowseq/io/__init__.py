"""Field file formats: read and write any supported file by its kind.

=========  ===========================================  ==========================
format     recognised by (:mod:`flowseq.io.detect`)      module
=========  ===========================================  ==========================
NetCDF     magic bytes, ``.nc``, ``.nc4``, ``.cdf``      :mod:`flowseq.io.netcdf_`
HDF5       magic bytes, ``.h5``, ``.hdf5``, ``.hdf``     :mod:`flowseq.io.hdf5_`
CSV        ``.csv``, or commas in the first line          :mod:`flowseq.io.csv_`
text       header ``x y z ...`` (anything else)          :mod:`flowseq.io.text`
sequence   ``.seq``, or ``<time> <file>`` lines          :mod:`flowseq.seqfile`
OpenFOAM   a directory with ``system/controlDict``        :mod:`flowseq.io.foam`
VTK        ``.vtu .vtk .vtr .vts .vtp``                 :mod:`flowseq.io.vtk`
VTK series ``.pvd``, ``.series``                         :mod:`flowseq.io.vtk`
=========  ===========================================  ==========================

CFD outputs (OpenFOAM, VTK) are scattered points mapped onto the grid by
:mod:`flowseq.io.scatter` (:mod:`flowseq.io.cfd` holds their common part).

The binary formats are read frame by frame (:mod:`flowseq.io.reader`) and
written frame by frame (:mod:`flowseq.io.writer`) in the layout of
:mod:`flowseq.io.schema`; the text formats are parsed by
:mod:`flowseq.io._parse` and binned by :mod:`flowseq.io._binning`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import xarray as xr
from numpy.typing import ArrayLike, DTypeLike

from ..errors import FieldFileError, FlowseqError
from ..field import DENSITY
from ..grid import Grid
from .detect import BINARY_KINDS, CFD_KINDS, CSV_SUFFIXES, HDF5_SUFFIXES, NETCDF_SUFFIXES
from .detect import detect as file_kind

if TYPE_CHECKING:
    from ..regions import Region
    from .scatter import Mapping, Outside

__all__ = ["read_field", "write_field", "write_coords", "writable_kind", "file_kind", "resolve_grid"]


def resolve_grid(
    grid: Grid | Literal["infer"] | None = None, region: Region | None = None, binsize: ArrayLike | None = None
) -> Grid | Literal["infer"] | None:
    """The grid a text/CSV reader should use: ``grid``, or ``region`` + ``binsize``."""
    if grid is not None:
        if region is not None or binsize is not None:
            raise FlowseqError("give either grid= or region= with binsize=, not both")
        if isinstance(grid, str):
            if grid != "infer":
                raise FlowseqError(f"grid must be a Grid or 'infer', got {grid!r}")
            return "infer"
        if not isinstance(grid, Grid):
            raise FlowseqError(f"grid must be a Grid or 'infer', got {type(grid).__name__}")
        return grid
    if region is not None or binsize is not None:
        if region is None or binsize is None:
            missing = "binsize" if binsize is None else "region"
            raise FlowseqError(f"a grid from a region needs both region= and binsize=; {missing}= is missing")
        return Grid.from_region(region, binsize)
    return None


def read_field(
    path: str | os.PathLike,
    *,
    grid: Grid | Literal["infer"] | None = None,
    region: Region | None = None,
    binsize: ArrayLike | None = None,
    interpolate: bool = False,
    regular_mesh: bool = True,
    rho_file: str | os.PathLike | None = None,
    columns: Mapping[str, str] | Literal["paraview", "fluent", "auto"] | None = None,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    progress: bool = False,
    missing: Literal["error", "fill"] = "error",
    time: float | None = None,
    mapping: Mapping = "linear",
    outside: Outside = "nearest",
) -> xr.Dataset:
    """Read a field file of any supported format into a dataset (SPEC §2).

    Parameters
    ----------
    path : path
        Text (DEM field format), CSV, NetCDF or HDF5 file; an OpenFOAM case
        directory, a VTK file (``.vtu .vtk .vtr .vts .vtp``) or a
        ``.pvd``/``.series`` collection (these need ``grid`` or ``region`` +
        ``binsize``).
    grid : Grid or "infer", optional
        For text/CSV: the grid the points are assigned to; ``"infer"`` when
        the points are the centres of a regular lattice.
    region, binsize : optional
        For text/CSV: build the grid as ``Grid.from_region(region, binsize)``.
    interpolate : bool
        Text/CSV: average the points of each bin and fill empty bins from
        their neighbours instead of requiring exactly one point per bin.
    regular_mesh : bool
        ``False`` for scattered points (implies ``interpolate``).
    rho_file : path, optional
        A separate density file (header ``x y z rho_fluid``) on the same grid.
    columns : mapping or str, optional
        CSV (a file whose header line has commas, or a ``.csv``): which column holds ``x``, ``y``, ``z`` and each variable, e.g.
        ``{"x": "Points:0", "y": "Points:1", "z": "Points:2", "U_x": "U:0", ...}``.
    window : (lo, hi), optional
        Read only the cells covering the box ``lo..hi`` plus ``halo`` cells.
    progress : bool
        Show a progress bar while parsing large text files.
    missing : "error" or "fill"
        NetCDF/HDF5: cells marked missing (``_FillValue``, ``missing_value``,
        outside ``valid_range``) are an error naming how many and the first
        (default), or are filled from their face neighbours (``"fill"``, as
        interpolate mode fills empty bins).  A fill number is never data.
    time : float, optional
        OpenFOAM case or VTK collection: the time of the frame to read
        (default: the latest).
    mapping : {"linear", "nearest", "bin"}
        CFD outputs: how the scattered points go onto the grid
        (:mod:`flowseq.io.scatter`).
    outside : {"nearest", "error"}
        CFD outputs, ``mapping="linear"``: grid cells outside the points'
        convex hull take the nearest value (with a warning), or raise.
    """
    from . import csv_, hdf5_, netcdf_, text

    kind = file_kind(path)
    windowed = False
    if not Path(path).exists():
        raise FieldFileError("no such file", path)
    if kind in CFD_KINDS:
        ds = _read_cfd(path, kind, grid, region, binsize, rho_file, columns, time, mapping, outside)
    elif kind in BINARY_KINDS:
        if grid is not None or region is not None or binsize is not None:
            # the file carries its own grid; a given one must agree with it
            expected = resolve_grid(grid, region, binsize)
        else:
            expected = None
        reader = netcdf_.read_netcdf if kind == "netcdf" else hdf5_.read_hdf5
        # read only the window's hyperslab, unless a density file must first be joined on the full grid
        windowed = window is not None and rho_file is None
        ds = reader(
            path,
            grid=expected if isinstance(expected, Grid) else None,
            window=window if windowed else None,
            halo=halo,
            missing=missing,
        )
    else:
        target = resolve_grid(grid, region, binsize)
        if target is None:
            raise FlowseqError(
                f"reading the text/CSV file {path} needs a grid: pass region= and binsize=, grid=Grid(...), "
                "or grid='infer' when the points are the centres of a regular lattice"
            )
        if columns is not None and kind != "csv":
            raise FlowseqError(
                f"columns= maps the headers of a comma-separated file, but {path} is whitespace-separated text; "
                "its header line 'x y z ...' names the columns already"
            )
        if kind == "csv":
            ds = csv_.read_csv(
                path,
                columns=columns,
                grid=target,
                interpolate=interpolate,
                regular_mesh=regular_mesh,
                progress=progress,
            )
        else:
            ds = text.read_text(
                path, grid=target, interpolate=interpolate, regular_mesh=regular_mesh, progress=progress
            )
    if rho_file is not None:
        rho = (
            read_field(
                rho_file,
                grid=Grid.from_dataset(ds),
                interpolate=interpolate,
                regular_mesh=regular_mesh,
            )
            if file_kind(rho_file) not in BINARY_KINDS
            else read_field(rho_file, missing=missing)
        )
        if DENSITY not in rho:
            raise FieldFileError(f"density file has no {DENSITY!r} column (header 'x y z {DENSITY}')", rho_file)
        if not Grid.from_dataset(rho).isclose(Grid.from_dataset(ds)):
            raise FieldFileError("density file is on a different grid from the velocity file", rho_file)
        ds[DENSITY] = (rho[DENSITY].dims, rho[DENSITY].values, rho[DENSITY].attrs)
    if window is not None and not windowed:
        from ..window import select_window

        ds = select_window(ds, window, halo)
    return ds


def _read_cfd(path, kind, grid, region, binsize, rho_file, columns, time, mapping, outside) -> xr.Dataset:
    """An OpenFOAM case or VTK output onto the grid asked for."""
    from .cfd import read_scattered_field

    target = resolve_grid(grid, region, binsize)
    if not isinstance(target, Grid):
        raise FlowseqError(
            f"reading {path} needs the grid its points go onto: pass region= and binsize=, or grid=Grid(...)"
        )
    if rho_file is not None or columns is not None:
        raise FlowseqError(f"{path}: rho_file= and columns= are for text/CSV files; a CFD output names its fields")
    return read_scattered_field(path, target, kind=kind, time=time, mapping=mapping, outside=outside)


def write_field(
    ds: xr.Dataset, path: str | os.PathLike, *, force: bool = False, dtype: DTypeLike | None = None
) -> Path:
    """Write a field by the suffix of ``path``: ``.nc`` NetCDF, ``.h5`` HDF5, else text.

    The file is written beside the target and renamed into place; an existing
    file is refused unless ``force=True``.  ``dtype`` (e.g. ``"float32"``)
    sets the storage type of the binary formats.
    """
    from . import hdf5_, netcdf_, text

    kind = writable_kind(path)
    if kind == "netcdf":
        netcdf_.write_netcdf(ds, path, force=force, dtype=dtype)
    elif kind == "hdf5":
        hdf5_.write_hdf5(ds, path, force=force, dtype=dtype)
    else:
        text.write_text(ds, path, force=force)
    return Path(path)


#: the suffixes a field is written to, by format ("" is a name without a suffix: DEM text)
WRITABLE_SUFFIXES = {"netcdf": NETCDF_SUFFIXES, "hdf5": HDF5_SUFFIXES, "text": (".txt", ".dat", "")}


def writable_kind(path: str | os.PathLike) -> str:
    """The format :func:`write_field` writes ``path`` in, by its suffix; an unknown suffix is an error listing them."""
    suffix = Path(path).suffix.lower()
    for kind, suffixes in WRITABLE_SUFFIXES.items():
        if suffix in suffixes:
            return kind
    listed = "; ".join(
        f"{name} ({', '.join(s or 'no suffix' for s in WRITABLE_SUFFIXES[kind])})"
        for kind, name in (("netcdf", "NetCDF"), ("hdf5", "HDF5"), ("text", "DEM text"))
    )
    reading = " (CSV is an input format)" if suffix in CSV_SUFFIXES else ""
    raise FlowseqError(f"cannot write {path}: unknown output suffix {suffix!r}{reading}; flowseq writes {listed}")


def write_coords(grid: Grid, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write the coordinates file of ``grid`` (header ``x y z``, one line per bin centre)."""
    from . import text

    text.write_coords(grid, path, force=force)
    return Path(path)
