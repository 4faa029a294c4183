"""HDF5 field files (through h5py).

Layout: one dataset per field, named as the variable (``U_fluid`` shaped
``(nx, ny, nz, 3)``, ``rho_fluid`` ``(nx, ny, nz)``, a leading ``time`` axis
for a sequence); the coordinate datasets ``x``, ``y``, ``z`` (cell centres,
float64), ``time`` (float64) and ``component`` (strings ``"x" "y" "z"``),
each an HDF5 *dimension scale* attached to the matching axis of every field
dataset (whose axes are also labelled), so the file is self-describing and
netCDF-4 readers see the same dimensions; the root attributes ``grid_lo``,
``grid_hi`` (float64) and ``grid_shape`` (int64) that rebuild the grid bit
for bit, plus any others of the dataset (e.g. ``period``); ``units`` and
``long_name`` on each field.  A field with a ``time`` axis is chunked
``(1, nx, ny, nz[, 3])``, one frame per chunk; a steady one is contiguous.

Reading also accepts NetCDF-4 files (they are HDF5) and plain HDF5 files
without dimension scales, whose field datasets are then taken to be in
canonical order ``([time,] x, y, z[, component])`` and recognised by shape.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike, DTypeLike

from ._atomic import GuardedFile
from ._missing import MISSING_ATTRS, MissingPolicy, mask_missing, missing_markers
from .detect import sniff_magic
from .reader import FrameSource
from .schema import COORDINATE_NAMES, Header, number_attr
from .writer import FrameWriter as _FrameWriterBase
from .writer import write_dataset

if TYPE_CHECKING:
    from ..grid import Grid
    from ..regions import Region

__all__ = ["read_hdf5", "write_hdf5", "open_frames", "HDF5FrameSource", "FrameWriter"]

#: attributes of HDF5 dimension scales and of netCDF-4's bookkeeping, never user data
_INTERNAL_ATTRS = {
    "DIMENSION_LIST",
    "DIMENSION_LABELS",
    "REFERENCE_LIST",
    "CLASS",
    "NAME",
    "missing_value",
    "coordinates",
}

#: chunk length of an unlimited time coordinate
_TIME_CHUNK = 512


def _attr_value(value):
    """An attribute as read by h5py, in the types the NetCDF reader gives."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.bytes_):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "OSU":
            items = [v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v) for v in value.ravel()]
            return items[0] if len(items) == 1 else items
        if value.size == 1:
            return value.reshape(())[()]
    return value


def _user_attrs(attrs) -> dict:
    out = {}
    for k in attrs.keys():
        if k.startswith("_") or k in _INTERNAL_ATTRS:
            continue
        try:
            out[k] = _attr_value(attrs[k])
        except Exception:  # an attribute type h5py cannot read: not flowseq's
            continue
    return out


def _dim_names(dset) -> tuple[str | None, ...]:
    """Dimension names of a dataset from its attached scales, else its axis labels."""
    names = []
    for d in dset.dims:
        name = None
        try:
            if len(d):
                name = d[0].name.rsplit("/", 1)[-1] or None
        except Exception:
            name = None
        names.append(name or d.label or None)
    return tuple(names)


class HDF5FrameSource(FrameSource):
    """A :class:`~flowseq.io.reader.FrameSource` over an HDF5 file."""

    format = "hdf5"
    format_name = "HDF5"

    def _make_lock(self):
        return threading.RLock()

    def _open(self):
        import h5py

        # no chunk cache: every frame is read once, straight into its array
        return h5py.File(self.path, "r", rdcc_nbytes=0)

    @staticmethod
    def _close_handle(handle) -> None:
        try:
            handle.close()
        except Exception:
            pass

    def _read_header(self, f) -> Header:
        import h5py

        attrs = _user_attrs(f.attrs)
        dims: dict[str, int] = {}
        coords, coord_attrs = {}, {}
        for name in ("x", "y", "z", "time"):
            obj = f.get(name)
            if isinstance(obj, h5py.Dataset) and obj.ndim == 1:
                coords[name] = np.asarray(obj[()], dtype=np.float64)
                coord_attrs[name] = _user_attrs(obj.attrs)
                dims[name] = obj.shape[0]
        comp = f.get("component")
        if isinstance(comp, h5py.Dataset) and comp.ndim == 1:
            dims["component"] = comp.shape[0]
        if "grid_shape" in attrs:
            shp = np.asarray(attrs["grid_shape"]).reshape(-1)
            if shp.size == 3:
                for ax, n in zip("xyz", shp):
                    dims.setdefault(ax, int(n))
        variables = {}
        self._packing = {}
        self._markers = {}
        for name, obj in f.items():
            if not isinstance(obj, h5py.Dataset) or name in COORDINATE_NAMES:
                continue
            if obj.is_scale:  # a dimension without a variable (netCDF-4 writes these)
                dims.setdefault(name, obj.shape[0] if obj.ndim else 0)
                continue
            vattrs = _user_attrs(obj.attrs)
            markers = {k: _attr_value(obj.attrs[k]) for k in MISSING_ATTRS if k in obj.attrs}
            self._markers[name] = missing_markers(markers, f"{self.path} variable {name!r}")
            dtype = obj.dtype
            scale = obj.attrs.get("scale_factor")
            offset = obj.attrs.get("add_offset")
            if scale is not None or offset is not None:
                self._packing[name] = (
                    1.0 if scale is None else number_attr(self.path, "scale_factor", scale, where=name),
                    0.0 if offset is None else number_attr(self.path, "add_offset", offset, where=name),
                )
                dtype = np.dtype(np.float64)
            variables[name] = (_dim_names(obj), dtype, vattrs, tuple(obj.shape))
        return Header(dims=dims, coords=coords, coord_attrs=coord_attrs, attrs=attrs, variables=variables)

    def _read_raw(self, f, name: str, key: tuple) -> np.ndarray:
        arr = mask_missing(f[name][key], self._markers.get(name))  # before unpacking: markers are stored values
        if name in self._packing:
            scale, offset = self._packing[name]
            arr = arr * scale + offset
        return arr


def open_frames(
    path: str | os.PathLike,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    *,
    keep_open: bool = True,
    missing: MissingPolicy = "error",
) -> FrameSource:
    """Open an HDF5 field file for frame-by-frame reading; see :func:`flowseq.io.reader.open_frames`.

    A classic (non-HDF5) NetCDF file is handed to
    :func:`flowseq.io.netcdf_.open_frames`.
    """
    if sniff_magic(path) == "netcdf":
        from . import netcdf_

        return netcdf_.open_frames(path, window, halo, keep_open=keep_open, missing=missing)
    return HDF5FrameSource(path, window=window, halo=halo, keep_open=keep_open, missing=missing)


def read_hdf5(
    path: str | os.PathLike,
    *,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    dtype: DTypeLike | None = None,
    grid: Grid | None = None,
    missing: MissingPolicy = "error",
) -> xr.Dataset:
    """Read an HDF5 field file into an in-memory dataset (SPEC §2).

    Parameters
    ----------
    path : path
    window : (lo, hi), optional
        Read only the cells covering this box plus ``halo`` cells (a
        hyperslab read).
    halo : int
        Cells added around the window.
    dtype : str, optional
        Convert the values (e.g. ``"float64"``); by default they keep the
        stored float type.
    grid : Grid, optional
        The grid the caller expects; the file's own (whole) grid must agree
        with it (``Grid.isclose``), else :class:`FieldFileError`.
    missing : "error" or "fill"
        Missing cells (``_FillValue``, ``missing_value``, ``valid_range``):
        an error naming them (default), or filled from their neighbours.

    Returns
    -------
    xr.Dataset
        With a ``time`` dimension when the file has one.

    Raises
    ------
    FieldFileError
        The file cannot be read, is not a flowseq field, has grid attributes
        that disagree with its coordinates, or holds a non-finite value.
    """
    with open_frames(path, window, halo, missing=missing) as src:
        src.check_grid(grid)
        return src.load(dtype=dtype)


class FrameWriter(_FrameWriterBase):
    """Write an HDF5 field file frame by frame; see :class:`flowseq.io.writer.FrameWriter`."""

    format_name = "HDF5"

    def _create(self, tmp: Path) -> None:
        import h5py

        # HDF5 writes through a guard: a failed write (disk full) never leaves HDF5 in a state it crashes on
        self._guard = GuardedFile(tmp)
        f = h5py.File(self._guard, "w")
        self._file = f
        try:
            lead: tuple[str, ...] = ()
            scales = {}
            if not self._steady:
                n = self.nframes
                tv = f.create_dataset(
                    "time",
                    shape=(n if n is not None else 0,),
                    maxshape=(n if n is not None else None,),
                    dtype="f8",
                    chunks=None if n is not None else (_TIME_CHUNK,),
                )
                _set_attrs(tv, self.time_attrs)
                tv.make_scale("time")
                scales["time"] = tv
                lead = ("time",)
            for ax, c in zip("xyz", self.grid.centers()):
                v = f.create_dataset(ax, data=np.asarray(c, dtype=np.float64))
                _set_attrs(v, {"long_name": f"cell centre {ax}", "axis": ax.upper()})
                v.make_scale(ax)
                scales[ax] = v
            if any(n == 3 for n in self.variables.values()):
                cv = f.create_dataset(
                    "component", data=np.array(["x", "y", "z"], dtype=object), dtype=h5py.string_dtype()
                )
                cv.make_scale("component")
                scales["component"] = cv
            for name, ncomp in self.variables.items():
                dims = lead + ("x", "y", "z") + (("component",) if ncomp == 3 else ())
                shape = self._shape(ncomp)
                if self._steady:
                    d = f.create_dataset(name, shape=shape, dtype=self.dtype)
                elif self.nframes is not None:
                    d = f.create_dataset(name, shape=(self.nframes,) + shape, dtype=self.dtype, chunks=(1,) + shape)
                else:
                    d = f.create_dataset(
                        name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=self.dtype, chunks=(1,) + shape
                    )
                for i, dim in enumerate(dims):
                    d.dims[i].attach_scale(scales[dim])
                    d.dims[i].label = dim
                _set_attrs(d, self.var_attrs[name])
            _set_attrs(f, self.attrs)
            self._guard.raise_error()
        except BaseException:
            with contextlib.suppress(Exception):
                f.close()
            self._guard.close()
            self._file = None
            raise

    def _write_frame(self, k: int, time, arrays: dict[str, np.ndarray]) -> None:
        self._write_arrays(k, time, arrays)
        self._guard.raise_error()

    def _write_arrays(self, k: int, time, arrays: dict[str, np.ndarray]) -> None:
        f = self._file
        if self._steady:
            for name, arr in arrays.items():
                f[name].write_direct(arr)
            return
        if self.nframes is None:
            f["time"].resize((k + 1,))
            for name in arrays:
                f[name].resize(k + 1, axis=0)
        for name, arr in arrays.items():
            f[name].write_direct(arr, dest_sel=np.s_[k])
        f["time"][k] = time

    def _finish(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            f.close()
        finally:
            self._guard.close()
        self._guard.raise_error()


def _set_attrs(obj, attrs: dict) -> None:
    import h5py

    for key, value in attrs.items():
        if isinstance(value, list):
            obj.attrs[key] = np.array(value, dtype=h5py.string_dtype())
        else:
            obj.attrs[key] = value


def write_hdf5(ds: xr.Dataset, path: str | os.PathLike, *, force: bool = False, dtype: DTypeLike | None = None) -> Path:
    """Write a field dataset to an HDF5 file, atomically.

    Parameters
    ----------
    ds : xr.Dataset
        A field (SPEC §2), steady or with a ``time`` dimension.
    path : path
    force : bool
        Overwrite an existing file (otherwise :class:`OutputExistsError`).
    dtype : "float32" or "float64", optional
        Storage type; by default float32 variables stay float32 and all
        others are stored as float64.

    Notes
    -----
    Written to a temporary file beside ``path`` and renamed into place; a
    sequence is written one frame (one chunk) at a time.
    """
    return write_dataset(FrameWriter, ds, path, force=force, dtype=dtype)
