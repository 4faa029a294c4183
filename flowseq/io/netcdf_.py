"""NetCDF field files (through the netCDF4 library).

Layout (NetCDF-4 format): dimensions ``x``, ``y``, ``z``, ``component`` (3,
only when a vector is stored) and ``time`` (for a sequence, first); the
coordinate variables ``x``, ``y``, ``z`` (cell centres, float64), ``time``
(float64) and ``component`` (strings ``"x" "y" "z"``); one variable per
field, with ``units`` and ``long_name``; the global attributes ``grid_lo``,
``grid_hi`` (float64) and ``grid_shape`` (int64) that rebuild the grid bit
for bit, plus any others of the dataset (e.g. ``period``).  A variable with
a ``time`` dimension is chunked ``(1, nx, ny, nz[, 3])``, one frame per
chunk; a steady one is contiguous.  No compression: a frame is one
contiguous read.

The netCDF-C library is not thread-safe, so every call into it here holds
the module-wide :data:`NETCDF_LOCK`.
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

from ._atomic import close_netcdf
from ._missing import MissingPolicy
from .detect import sniff_magic
from .reader import FrameSource
from .schema import COORDINATE_NAMES, Header, number_attr
from .writer import FrameWriter as _FrameWriterBase
from .writer import write_dataset

if TYPE_CHECKING:
    from ..grid import Grid
    from ..regions import Region

__all__ = ["read_netcdf", "write_netcdf", "open_frames", "NetCDFFrameSource", "FrameWriter", "NETCDF_LOCK"]


def _xarray_locks():
    """xarray's netCDF-C and HDF5 locks, combined as its netCDF4 backend combines them (its order); None without."""
    try:
        from xarray.backends.locks import HDF5_LOCK, NETCDFC_LOCK, combine_locks
    except ImportError:  # pragma: no cover - an xarray without them
        return None
    return combine_locks([NETCDFC_LOCK, HDF5_LOCK])


class LibraryLock:
    """The lock around flowseq's netCDF-C calls: re-entrant, and xarray's locks with it.

    netCDF-C is not thread-safe.  A thread's first hold of this lock also
    takes xarray's netCDF-C and HDF5 locks (as xarray's netCDF4 backend
    combines them: xarray 2026 takes a combination in the order of the
    locks' identities, which differs from process to process), and its last
    hold lets them go.  So a call of flowseq's never runs beside one that
    xarray makes under its locks, in any thread (the data of a lazily opened
    dataset, dask's reads), and every thread takes the locks in one order:
    this one first (no flowseq code runs inside xarray's locks).
    :meth:`alone` holds flowseq's part only, around a call through xarray's
    netCDF4 backend, which takes xarray's (non-reentrant) locks itself; a
    hold of the whole lock within it takes xarray's locks as usual.
    """

    def __init__(self) -> None:
        self._own = threading.RLock()
        self._local = threading.local()  # per thread: whole holds (depth), and xarray's locks while taken

    def acquire(self, blocking: bool = True) -> bool:
        if not self._own.acquire(blocking):
            return False
        local = self._local
        try:
            depth = getattr(local, "depth", 0)
            if depth == 0:
                xarray = _xarray_locks()
                if xarray is not None and not xarray.acquire(blocking=blocking):
                    self._own.release()  # (non-blocking, xarray's held elsewhere: none of them held)
                    return False
                local.xarray = xarray
            local.depth = depth + 1
        except BaseException:  # (interrupted while waiting for xarray's): nothing left held
            if getattr(local, "depth", 0) == 0:
                self._own.release()
            raise
        return True

    def release(self) -> None:
        local = self._local
        local.depth -= 1
        try:
            if local.depth == 0:
                xarray, local.xarray = getattr(local, "xarray", None), None
                if xarray is not None:
                    xarray.release()
        finally:
            self._own.release()

    def __enter__(self) -> LibraryLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _is_owned(self) -> bool:
        """Whether this thread holds the lock (whole or :meth:`alone`)."""
        return self._own._is_owned()

    @contextlib.contextmanager
    def alone(self):
        """Hold flowseq's part only: around ``xr.open_dataset`` and other calls that take xarray's locks."""
        if getattr(self._local, "depth", 0):
            raise RuntimeError(
                "flowseq's netCDF-C lock is held by this thread with xarray's locks: a call through xarray's "
                "netCDF4 backend here would wait for them forever"
            )
        with self._own:
            yield


#: held around every netCDF-C call made by flowseq (the library is not thread-safe): see LibraryLock
NETCDF_LOCK = LibraryLock()

#: variable attributes that describe the encoding, not the field
_ENCODING_ATTRS = {"_FillValue", "missing_value", "scale_factor", "add_offset", "coordinates", "_Unsigned", "_Encoding"}

#: chunk length of an unlimited time coordinate
_TIME_CHUNK = 512


def _is_plain_hdf5(path) -> bool:
    """An HDF5 file not written by netCDF-C (it lacks ``_NCProperties``): h5py reads it better."""
    if sniff_magic(path) != "hdf5":
        return False
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return "_NCProperties" not in f.attrs
    except Exception:
        return False


class NetCDFFrameSource(FrameSource):
    """A :class:`~flowseq.io.reader.FrameSource` over a NetCDF file."""

    format = "netcdf"
    format_name = "NetCDF"

    def _make_lock(self):
        return NETCDF_LOCK

    def _open(self):
        import netCDF4

        nc = netCDF4.Dataset(self.path, "r")
        # cells marked missing (_FillValue, missing_value, valid_range, unwritten) come back masked
        nc.set_auto_mask(True)
        nc.set_always_mask(False)
        for var in nc.variables.values():
            if var.ndim >= 3:
                # no chunk cache: a frame is read once, and a chunk that fits the
                # cache would be read whole into it and then copied (2-3x slower
                # for a full frame, ~50x for a small window)
                var.set_var_chunk_cache(size=0)
        return nc

    @staticmethod
    def _close_handle(handle) -> None:
        try:
            handle.close()
        except Exception:
            pass

    def _read_header(self, nc) -> Header:
        dims = {name: len(d) for name, d in nc.dimensions.items()}
        coords, coord_attrs = {}, {}
        variables = {}
        for name, var in nc.variables.items():
            attrs = {k: var.getncattr(k) for k in var.ncattrs() if k not in _ENCODING_ATTRS}
            if name in ("x", "y", "z", "time") and var.dimensions == (name,):
                coords[name] = np.asarray(var[:], dtype=np.float64)
                coord_attrs[name] = attrs
                continue
            if name in COORDINATE_NAMES:
                continue
            for key in ("scale_factor", "add_offset"):
                if key in var.ncattrs():
                    number_attr(self.path, key, var.getncattr(key), where=name)
            dtype = var.dtype if isinstance(var.dtype, np.dtype) else np.dtype(object)
            if "scale_factor" in var.ncattrs() or "add_offset" in var.ncattrs():
                dtype = np.dtype(np.float64)
            variables[name] = (tuple(var.dimensions), dtype, attrs, tuple(var.shape))
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        return Header(dims=dims, coords=coords, coord_attrs=coord_attrs, attrs=attrs, variables=variables)

    def _read_raw(self, nc, name: str, key: tuple) -> np.ndarray:
        return nc.variables[name][key]


def open_frames(
    path: str | os.PathLike,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    *,
    keep_open: bool = True,
    missing: MissingPolicy = "error",
) -> FrameSource:
    """Open a NetCDF field file for frame-by-frame reading; see :func:`flowseq.io.reader.open_frames`.

    An HDF5 file that netCDF-C did not write (no ``_NCProperties``) is
    handed to :func:`flowseq.io.hdf5_.open_frames`.
    """
    if _is_plain_hdf5(path):
        from . import hdf5_

        return hdf5_.open_frames(path, window, halo, keep_open=keep_open, missing=missing)
    return NetCDFFrameSource(path, window=window, halo=halo, keep_open=keep_open, missing=missing)


def read_netcdf(
    path: str | os.PathLike,
    *,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    dtype: DTypeLike | None = None,
    grid: Grid | None = None,
    missing: MissingPolicy = "error",
) -> xr.Dataset:
    """Read a NetCDF field file into an in-memory dataset (SPEC §2).

    Parameters
    ----------
    path : path
    window : (lo, hi), optional
        Read only the cells covering this box plus ``halo`` cells (a
        hyperslab read: the rest of the file is not touched).
    halo : int
        Cells added around the window.
    dtype : str, optional
        Convert the values (e.g. ``"float64"``); by default they keep the
        stored float type (float32 files give float32 arrays; computations
        cast to float64 themselves).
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
        The file cannot be read, is not a flowseq field (no x, y, z
        dimensions, no field variables), has grid attributes that disagree
        with its coordinates, or holds a value that is not finite.
    """
    with open_frames(path, window, halo, missing=missing) as src:
        src.check_grid(grid)
        return src.load(dtype=dtype)


class FrameWriter(_FrameWriterBase):
    """Write a NetCDF field file frame by frame; see :class:`flowseq.io.writer.FrameWriter`.

    Examples
    --------
    >>> import numpy as np, flowseq
    >>> from flowseq.io import netcdf_
    >>> g = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    >>> with netcdf_.FrameWriter("seq.nc", g, {"U_fluid": 3}, attrs={"period": 2.0}) as w:  # doctest: +SKIP
    ...     for t in (0.0, 1.0):
    ...         w.write(t, {"U_fluid": np.full(g.shape + (3,), t)})
    """

    format_name = "NetCDF"
    cf = True

    def _create(self, tmp: Path) -> None:
        import netCDF4

        with NETCDF_LOCK:
            nc = netCDF4.Dataset(tmp, "w", format="NETCDF4")
            self._file = nc
            try:
                nc.set_auto_mask(False)
                lead: tuple[str, ...] = ()
                if not self._steady:
                    nc.createDimension("time", self.nframes)
                    tv = nc.createVariable(
                        "time", "f8", ("time",), chunksizes=(min(_TIME_CHUNK, self.nframes or _TIME_CHUNK),)
                    )
                    _set_attrs(tv, self.time_attrs)
                    lead = ("time",)
                for ax, n, c in zip("xyz", self.grid.shape, self.grid.centers()):
                    nc.createDimension(ax, n)
                    v = nc.createVariable(ax, "f8", (ax,))
                    v[:] = c
                    _set_attrs(v, self.coord_attrs[ax])
                if any(n == 3 for n in self.variables.values()):
                    nc.createDimension("component", 3)
                    cv = nc.createVariable("component", str, ("component",))
                    cv[:] = np.array(["x", "y", "z"], dtype=object)
                for name, ncomp in self.variables.items():
                    dims = lead + ("x", "y", "z") + (("component",) if ncomp == 3 else ())
                    shape = self._shape(ncomp)
                    if self._steady:
                        v = nc.createVariable(name, self.dtype, dims, contiguous=True, fill_value=False)
                    else:
                        v = nc.createVariable(name, self.dtype, dims, chunksizes=(1,) + shape, fill_value=False)
                    _set_attrs(v, self.var_attrs[name])
                _set_attrs(nc, self.attrs)
            except BaseException:
                close_netcdf(nc)
                self._file = None
                raise

    def _write_frame(self, k: int, time, arrays: dict[str, np.ndarray]) -> None:
        nc = self._file
        with NETCDF_LOCK:
            for name, arr in arrays.items():
                if self._steady:
                    nc.variables[name][...] = arr
                else:
                    nc.variables[name][k, ...] = arr
            if not self._steady:
                nc.variables["time"][k] = time

    def _finish(self) -> None:
        nc, self._file = self._file, None
        if nc is not None:
            with NETCDF_LOCK:
                failed = close_netcdf(nc)
            if failed is not None:
                raise failed


def _set_attrs(obj, attrs: dict) -> None:
    for key, value in attrs.items():
        if isinstance(value, list):
            obj.setncattr_string(key, value)
        else:
            obj.setncattr(key, value)


def write_netcdf(
    ds: xr.Dataset, path: str | os.PathLike, *, force: bool = False, dtype: DTypeLike | None = None
) -> Path:
    """Write a field dataset to a NetCDF-4 file, atomically.

    Parameters
    ----------
    ds : xr.Dataset
        A field (SPEC §2), steady or with a ``time`` dimension.  A dataset
        without ``grid_*`` attributes gets its grid inferred from its
        evenly spaced centre coordinates.
    path : path
    force : bool
        Overwrite an existing file (otherwise :class:`OutputExistsError`).
    dtype : "float32" or "float64", optional
        Storage type; by default float32 variables stay float32 and all
        others are stored as float64.

    Notes
    -----
    Written to a temporary file beside ``path`` and renamed into place, so
    an interrupted write never leaves a partial file.  A sequence is written
    one frame at a time (one frame per chunk).
    """
    return write_dataset(FrameWriter, ds, path, force=force, dtype=dtype)
