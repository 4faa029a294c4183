"""Frame-by-frame access to flowseq's binary field files (NetCDF and HDF5).

This module holds what both binary formats share:

- :class:`FrameSource`, opened by :func:`open_frames` (or the format's own
  ``open_frames``): the header of a file (grid, times, variables,
  attributes) without any field data; :meth:`FrameSource.read_frame` then
  reads one frame, or only the window of it, straight from disk.
- :class:`FrameWriter` (base of the NetCDF and HDF5 writers, chosen by
  :func:`open_frame_writer`): writes a field frame by frame, atomically.
- The checks that turn a file's header into flowseq's data model
  (SPEC §2), so that both formats accept and refuse the same files.

On disk a field is: dimensions ``x``, ``y``, ``z`` (``time`` first for a
sequence, ``component`` of length 3 last for a vector); coordinate variables
``x``, ``y``, ``z`` (cell centres), ``time``, ``component``; one variable per
field; the root attributes ``grid_lo``, ``grid_hi`` (float64) and
``grid_shape`` (int64) that record the grid bit for bit.  A variable with a
``time`` dimension is chunked one frame per chunk, a steady one is stored
contiguously, so a frame is always one contiguous read.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr
from xarray.backends.common import BackendArray
from xarray.core import indexing

from ..errors import FieldError, FieldFileError, FlowseqError, FlowseqWarning, GridError, SequenceError
from ..field import COMPONENTS, LONG_NAMES, SPATIAL_DIMS, make_field
from ..grid import Grid
from ._atomic import atomic_output, check_writable
from . import CDF_MAGIC as _CDF_MAGIC
from . import HDF5_MAGIC as _HDF5_MAGIC

__all__ = [
    "VariableInfo",
    "FrameSource",
    "FrameWriter",
    "open_frames",
    "open_frame_writer",
    "COORDINATE_NAMES",
]

#: names reserved for the coordinates of a field file
COORDINATE_NAMES = ("time", "x", "y", "z", "component")

#: canonical order of the dimensions of a field variable
CANONICAL_DIMS = ("time", "x", "y", "z", "component")

#: storage types a writer accepts
STORAGE_DTYPES = ("float32", "float64")

#: relative tolerance (of the spacing) between stored coordinates and the grid's centres
_COORD_RTOL = 1e-6



class VariableInfo(NamedTuple):
    """What a file holds under one variable name."""

    ncomp: int
    """1 for a scalar, 3 for a vector."""
    dtype: np.dtype
    """The type :meth:`FrameSource.read_frame` returns (the stored float type)."""
    units: str | None
    """The ``units`` attribute, if any."""


@dataclass
class _VarLayout:
    name: str
    file_dims: tuple[str, ...]
    ncomp: int
    dtype: np.dtype
    attrs: dict
    has_time: bool


@dataclass
class _Header:
    """What a format module reads from a file before any field data."""

    dims: dict[str, int]
    coords: dict[str, np.ndarray]
    coord_attrs: dict[str, dict]
    attrs: dict
    #: name -> (dimension names in file order, or None where unknown; dtype; attrs; shape)
    variables: dict[str, tuple[tuple[str | None, ...], np.dtype, dict, tuple[int, ...]]] = field(default_factory=dict)


def sniff(path: str | os.PathLike) -> str | None:
    """``"hdf5"``, ``"cdf"`` (classic NetCDF) or None, from the first bytes; never raises."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        return None
    if head.startswith(_HDF5_MAGIC):
        return "hdf5"
    if head.startswith(_CDF_MAGIC):
        return "cdf"
    return None


# -- attributes ---------------------------------------------------------------


def clean_attrs(attrs: Mapping | None, where: str) -> dict:
    """Attributes in a form both NetCDF and HDF5 store exactly.

    Strings, numbers and 1-D arrays of numbers are kept (numbers as int64 or
    float64), lists of strings become lists of ``str``, booleans become
    ``0``/``1``.  Anything else is an error that names the attribute.
    """
    out: dict = {}
    for key, value in (attrs or {}).items():
        if not isinstance(key, str) or not key or key.startswith("_") or "/" in key:
            raise FieldError(
                f"{where}: attribute name {key!r} cannot be stored; use a non-empty string "
                "that does not start with '_' or contain '/'"
            )
        if isinstance(value, str):
            out[key] = value
            continue
        if isinstance(value, (bool, np.bool_)):
            out[key] = np.int8(int(value))
            continue
        if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value):
            out[key] = [str(v) for v in value]
            continue
        arr = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray, np.generic, int, float)) else None
        if arr is not None and arr.dtype.kind == "b":
            arr = arr.astype(np.int8)
        if arr is None or arr.dtype.kind not in "iuf" or arr.ndim > 1 or (arr.ndim == 1 and arr.size == 0):
            raise FieldError(
                f"{where}: attribute {key!r} = {value!r} cannot be stored in NetCDF/HDF5; "
                "use a string, a number or a 1-D list of numbers"
            )
        if arr.dtype.kind in "iu":
            arr = arr.astype(np.int64)
        elif arr.dtype != np.float32:
            arr = arr.astype(np.float64)
        out[key] = arr[()] if arr.ndim == 0 else arr
    return out


# -- header -> data model -----------------------------------------------------


def _infer_dims(shape: tuple[int, ...], dims: dict[str, int], nt: int | None) -> tuple[str, ...] | None:
    """Dimension names of an array without dimension scales, from its shape (canonical order)."""
    spatial = tuple(dims.get(d, -1) for d in SPATIAL_DIMS)
    candidates = []
    if nt is not None:
        candidates += [(("time",) + SPATIAL_DIMS + ("component",), (nt,) + spatial + (3,)), (("time",) + SPATIAL_DIMS, (nt,) + spatial)]
    candidates += [(SPATIAL_DIMS + ("component",), spatial + (3,)), (SPATIAL_DIMS, spatial)]
    for names, shp in candidates:
        if tuple(shape) == shp:
            return names
    return None


def interpret_header(path, header: _Header, fmt: str):
    """Check a file's header against the data model.

    Returns ``(grid, times, layouts, attrs, time_attrs)``; raises
    :class:`FieldFileError` naming ``path`` for a file that is not a flowseq
    field or whose grid attributes disagree with its coordinates.
    """
    dims = header.dims
    missing = [d for d in SPATIAL_DIMS if d not in dims]
    if missing:
        found = ", ".join(dims) or "none"
        raise FieldFileError(
            f"not a flowseq field: no {', '.join(missing)} dimension(s) (dimensions found: {found}); "
            f"a field {fmt} file has dimensions x, y, z (and time); write one with flowseq.write_field",
            path,
        )
    if "component" in dims and dims["component"] != 3:
        raise FieldFileError(
            f"dimension 'component' has length {dims['component']}; a vector field has 3 components (x, y, z)", path
        )

    # grid: attributes if all three are there, else the centre coordinates
    gkeys = [k for k in ("grid_lo", "grid_hi", "grid_shape") if k in header.attrs]
    if gkeys and len(gkeys) < 3:
        absent = [k for k in ("grid_lo", "grid_hi", "grid_shape") if k not in gkeys]
        raise FieldFileError(
            f"inconsistent grid attributes: has {', '.join(gkeys)} but not {', '.join(absent)}; "
            "write the file with flowseq.write_field or remove the partial grid attributes",
            path,
        )
    if gkeys:
        try:
            grid = Grid(header.attrs["grid_lo"], header.attrs["grid_hi"], np.asarray(header.attrs["grid_shape"]).reshape(-1).tolist())
        except GridError as exc:
            raise FieldFileError(f"inconsistent grid attributes: {exc}", path) from None
        for k, ax in enumerate(SPATIAL_DIMS):
            if dims[ax] != grid.shape[k]:
                raise FieldFileError(
                    f"inconsistent grid attributes: grid_shape says {grid.shape[k]} cells along {ax} "
                    f"but dimension {ax} has length {dims[ax]}",
                    path,
                )
        centres = grid.centers()
        h = grid.spacing
        for k, ax in enumerate(SPATIAL_DIMS):
            if ax in header.coords:
                c = header.coords[ax]
                if c.shape != centres[k].shape or not np.all(np.abs(c - centres[k]) <= _COORD_RTOL * h[k]):
                    worst = int(np.argmax(np.abs(c - centres[k]))) if c.shape == centres[k].shape else 0
                    raise FieldFileError(
                        f"inconsistent grid attributes: coordinate {ax}[{worst}] = {c[worst]:.9g} but the grid "
                        f"(grid_lo/grid_hi/grid_shape) puts that cell centre at {centres[k][worst]:.9g}",
                        path,
                    )
    else:
        absent = [ax for ax in SPATIAL_DIMS if ax not in header.coords]
        if absent:
            raise FieldFileError(
                f"not a flowseq field: no grid attributes (grid_lo, grid_hi, grid_shape) and no "
                f"{', '.join(absent)} coordinate variable(s) to infer the grid from",
                path,
            )
        try:
            grid = Grid.from_centers(header.coords["x"], header.coords["y"], header.coords["z"])
        except (FieldError, GridError) as exc:
            raise FieldFileError(f"cannot infer the grid from the coordinates: {exc}", path) from None

    # times
    times = None
    time_attrs: dict = {}
    if "time" in dims:
        if "time" not in header.coords:
            raise FieldFileError("the file has a time dimension but no time coordinate variable", path)
        times = np.asarray(header.coords["time"], dtype=np.float64)
        if times.size == 0:
            raise FieldFileError("the file has a time dimension with no frames in it", path)
        bad = np.flatnonzero(~np.isfinite(times))
        if bad.size:
            raise FieldFileError(f"time of frame {bad[0]} is {times[bad[0]]}; frame times must be finite", path)
        steps = np.diff(times)
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise FieldFileError(
                f"frame times must be strictly increasing: frame {k} has time {times[k]:.9g} and "
                f"frame {k + 1} has time {times[k + 1]:.9g}",
                path,
            )
        time_attrs = dict(header.coord_attrs.get("time", {}))

    # variables
    nt = None if times is None else times.size
    layouts: dict[str, _VarLayout] = {}
    skipped = []
    for name, (vdims, dtype, vattrs, shape) in header.variables.items():
        if name in COORDINATE_NAMES or len(shape) == 0:
            continue  # coordinates, and 0-d metadata variables (e.g. a CRS)
        if any(d is None for d in vdims):
            inferred = _infer_dims(shape, dims, nt)
            if inferred is None:
                skipped.append(f"{name}{tuple(shape)}")
                continue
            vdims = inferred
        for d, n in zip(vdims, shape):
            if d in dims and dims[d] != n:
                raise FieldFileError(
                    f"variable {name!r} has length {n} along {d} but the {d} dimension has length {dims[d]}", path
                )
        dset = set(vdims)
        if len(dset) != len(vdims) or not set(SPATIAL_DIMS) <= dset or not dset <= set(CANONICAL_DIMS):
            skipped.append(f"{name}{tuple(vdims)}")
            continue
        if np.dtype(dtype).kind not in "iuf":
            skipped.append(f"{name} ({np.dtype(dtype)})")
            continue
        rdtype = np.dtype(dtype) if np.dtype(dtype).kind == "f" else np.dtype(np.float64)
        layouts[name] = _VarLayout(
            name=name,
            file_dims=tuple(vdims),
            ncomp=3 if "component" in dset else 1,
            dtype=rdtype,
            attrs=dict(vattrs),
            has_time="time" in dset,
        )
    if skipped:
        import warnings

        warnings.warn(
            f"{path}: skipped variable(s) that are not fields on the grid: {', '.join(skipped)}",
            FlowseqWarning,
            stacklevel=4,
        )
    if not layouts:
        raise FieldFileError(
            "not a flowseq field: no variable has dimensions (x, y, z) or (x, y, z, component) "
            f"(variables found: {', '.join(header.variables) or 'none'})",
            path,
        )
    attrs = {k: v for k, v in header.attrs.items() if not k.startswith("grid_")}
    return grid, times, layouts, attrs, time_attrs


# -- reading ------------------------------------------------------------------


def _first_bad(arr: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first non-finite value of ``arr``, or None (one cheap pass when all are finite)."""
    with np.errstate(all="ignore"):
        total = arr.sum()
    if np.isfinite(total):
        return None
    bad = np.argwhere(~np.isfinite(arr))
    return tuple(int(i) for i in bad[0]) if bad.size else None


class FrameSource:
    """One NetCDF or HDF5 field file, read frame by frame.

    Made by :func:`open_frames`; opening reads the header only (grid,
    coordinates, times, attributes), never field data.

    Attributes
    ----------
    path : Path
    format : str
        ``"netcdf"`` or ``"hdf5"``.
    times : ndarray of float64, or None
        Frame times; None for a steady file (one frame, index 0).
    grid : Grid
        The grid of the frames returned: the window's sub-grid when a
        window was given, else the file's grid.
    file_grid : Grid
        The grid of the whole file.
    slices : (slice, slice, slice)
        Where :attr:`grid` lies in :attr:`file_grid`.
    variables : dict of str to VariableInfo
        ``name -> (ncomp, dtype, units)``.
    var_attrs : dict of str to dict
        All attributes of each variable (``units``, ``long_name``, ...).
    attrs : dict
        The file's global attributes without the ``grid_*`` ones (those are
        in :attr:`grid`), e.g. ``period``.
    time_attrs : dict
        Attributes of the time coordinate (e.g. its ``units``).
    lock : threading.RLock
        Held during every read; all methods take it themselves.
    """

    format = "?"

    def __init__(self, path, *, window=None, halo: int = 1, keep_open: bool = True):
        self.path = Path(path)
        self._keep_open = bool(keep_open)
        self._handle = None
        self._closed = False
        self.lock = self._make_lock()
        with self.lock:
            handle = self._open_checked()
            try:
                header = self._read_header(handle)
            except FlowseqError:
                self._close_handle(handle)
                raise
            except Exception as exc:  # a library error while reading the header
                self._close_handle(handle)
                raise FieldFileError(f"cannot read the {self.format_name} header ({exc})", self.path) from None
            if self._keep_open:
                self._handle = handle
            else:
                self._close_handle(handle)
        try:
            grid, times, layouts, attrs, time_attrs = interpret_header(self.path, header, self.format_name)
            if window is None:
                sub, slices = grid, tuple(slice(0, n) for n in grid.shape)
            else:
                from ..window import parse_window, window_slices

                lo, hi = parse_window(window)
                sub, slices = window_slices(grid, lo, hi, halo)
        except BaseException:
            self.close()
            raise
        self.file_grid: Grid = grid
        self.grid: Grid = sub
        self.slices: tuple[slice, slice, slice] = slices
        self.times: np.ndarray | None = times
        self._layouts = layouts
        self.attrs: dict = attrs
        self.time_attrs: dict = time_attrs
        self.variables: dict[str, VariableInfo] = {
            n: VariableInfo(lay.ncomp, lay.dtype, lay.attrs.get("units")) for n, lay in layouts.items()
        }
        self.var_attrs: dict[str, dict] = {n: dict(lay.attrs) for n, lay in layouts.items()}

    # -- format hooks (subclasses) ---------------------------------------
    format_name = "?"

    def _make_lock(self):
        return threading.RLock()

    def _open(self):
        raise NotImplementedError

    def _close_handle(self, handle) -> None:
        raise NotImplementedError

    def _read_header(self, handle) -> _Header:
        raise NotImplementedError

    def _read_raw(self, handle, name: str, key: tuple) -> np.ndarray:
        """``variable[key]`` in the file's dimension order (ints drop their dimension)."""
        raise NotImplementedError

    # -- plumbing ----------------------------------------------------------
    def _open_checked(self):
        try:
            return self._open()
        except FlowseqError:
            raise
        except Exception as exc:
            raise FieldFileError(
                f"cannot be read as {self.format_name} ({type(exc).__name__}: {exc}); "
                f"check that it is a complete {self.format_name} file",
                self.path,
            ) from None

    def _handle_for_read(self):
        if self._closed:
            raise FlowseqError(f"{self.path}: the frame source is closed; open it again with open_frames")
        if self._handle is not None:
            return self._handle, False
        return self._open_checked(), True

    def __len__(self) -> int:
        return 1 if self.times is None else int(self.times.size)

    @property
    def nframes(self) -> int:
        """Number of frames (1 for a steady file)."""
        return len(self)

    @property
    def frame_nbytes(self) -> int:
        """Bytes of one frame of all variables, as read (window included)."""
        n = self.grid.ncells
        return int(sum(n * info.ncomp * info.dtype.itemsize for info in self.variables.values()))

    def _frame_index(self, i) -> int:
        n = len(self)
        if i is None:
            if self.times is None:
                return 0
            raise SequenceError(f"{self.path}: the file holds {n} frames; give the frame index to read")
        try:
            k = int(i)
        except (TypeError, ValueError):
            raise SequenceError(f"{self.path}: frame index must be a whole number, got {i!r}") from None
        if k != i or not -n <= k < n:
            span = "a steady field (frame 0 only)" if self.times is None else (
                f"{n} frames (0..{n - 1}, times {self.times[0]:.9g}..{self.times[-1]:.9g})"
            )
            raise SequenceError(f"{self.path}: frame {i!r} does not exist; the file holds {span}")
        return k % n

    def _names(self, names) -> list[str]:
        if names is None:
            return list(self._layouts)
        if isinstance(names, str):
            names = [names]
        names = list(names)
        unknown = [n for n in names if n not in self._layouts]
        if unknown:
            raise FieldError(
                f"{self.path} has no variable(s) {', '.join(map(repr, unknown))}; "
                f"it holds {', '.join(self._layouts)}"
            )
        return names

    def _read_block(self, name: str, tkey, spatial: tuple, ckey=slice(None)) -> np.ndarray:
        """Read one variable at absolute file indices, as a canonical-order contiguous array.

        ``tkey`` is an int, a step-1 slice or None (steady); ``spatial`` three
        ints or step-1 slices into the file grid.  Values are checked to be
        finite.  The caller holds the lock.
        """
        lay = self._layouts[name]
        canon = {"x": spatial[0], "y": spatial[1], "z": spatial[2], "component": ckey}
        if lay.has_time:
            canon["time"] = tkey
        file_key = tuple(canon[d] for d in lay.file_dims)
        handle, temporary = self._handle_for_read()
        try:
            arr = self._read_raw(handle, name, file_key)
        except FlowseqError:
            raise
        except Exception as exc:
            where = f" frame {tkey}" if isinstance(tkey, (int, np.integer)) else ""
            raise FieldFileError(
                f"cannot read variable {name!r}{where} ({type(exc).__name__}: {exc}); the file may be damaged",
                self.path,
            ) from None
        finally:
            if temporary:
                self._close_handle(handle)
        arr = np.asarray(arr)
        kept = [d for d in lay.file_dims if not isinstance(canon[d], (int, np.integer))]
        order = [d for d in CANONICAL_DIMS if d in kept]
        if kept != order:
            arr = arr.transpose([kept.index(d) for d in order])
        arr = np.asarray(arr, dtype=lay.dtype, order="C")  # (ascontiguousarray would make 0-d 1-d)
        bad = _first_bad(arr)
        if bad is not None:
            self._not_finite(name, canon, order, arr[bad], bad)
        if not lay.has_time and isinstance(tkey, slice) and self.times is not None:
            nsel = len(range(*tkey.indices(self.times.size)))
            arr = np.ascontiguousarray(np.broadcast_to(arr[None], (nsel,) + arr.shape))
        return arr

    def _not_finite(self, name: str, canon: dict, order: list, value, bad: tuple) -> None:
        where = dict(zip(order, bad))
        absolute = {}
        for d, key in canon.items():
            if isinstance(key, slice):
                absolute[d] = (key.start or 0) + where.get(d, 0)
            else:
                absolute[d] = None if key is None else int(key)
        cell = tuple(absolute[d] for d in SPATIAL_DIMS)
        centre = self.file_grid.cell_center(np.ravel_multi_index(cell, self.file_grid.shape))
        comp = f" component {COMPONENTS[absolute['component']]}" if self.variables[name].ncomp == 3 else ""
        frame = absolute.get("time")
        when = "" if frame is None or self.times is None else f" in frame {frame} (time {self.times[frame]:.9g})"
        raise FieldFileError(
            f"variable {name!r}{comp} is {value} at cell {cell} "
            f"(centre {tuple(round(float(c), 9) for c in centre)}){when}; field values must be finite numbers",
            self.path,
        )

    # -- public ------------------------------------------------------------
    def read_frame(self, i=0, names: Iterable[str] | str | None = None) -> dict[str, np.ndarray]:
        """Read frame ``i`` (the window only, when one was given).

        Parameters
        ----------
        i : int
            Frame index (negative counts from the end); 0 for a steady file.
        names : str or list of str, optional
            Variables to read; all by default.

        Returns
        -------
        dict of str to ndarray
            Contiguous arrays shaped ``grid.shape`` (scalar) or
            ``grid.shape + (3,)`` (vector), in the stored float type.
        """
        k = self._frame_index(i)
        names = self._names(names)
        out = {}
        with self.lock:
            for name in names:
                out[name] = self._read_block(name, None if self.times is None else k, self.slices)
        return out

    def read_all(self, names=None) -> dict[str, np.ndarray]:
        """Every frame of each variable: arrays with a leading time axis for a sequence file."""
        names = self._names(names)
        out = {}
        with self.lock:
            for name in names:
                out[name] = self._read_block(name, None if self.times is None else slice(0, len(self)), self.slices)
        return out

    def check_grid(self, expected) -> None:
        """Raise :class:`FieldFileError` unless the file's grid agrees with ``expected`` (a Grid; None skips)."""
        if isinstance(expected, Grid) and not self.file_grid.isclose(expected):
            raise FieldFileError(f"the file's grid {self.file_grid} differs from the grid asked for {expected}", self.path)

    def frame_dataset(self, i=0, names=None) -> xr.Dataset:
        """Frame ``i`` as a steady field dataset (SPEC §2) on :attr:`grid`."""
        return self._dataset(self.read_frame(i, names), time=None)

    def load(self, names=None, dtype=None) -> xr.Dataset:
        """The whole file (window applied) as an in-memory field dataset.

        ``dtype`` (e.g. ``"float64"``) converts the values; by default they
        keep the stored float type.
        """
        data = self.read_all(names)
        if dtype is not None:
            data = {n: a.astype(dtype, copy=False) for n, a in data.items()}
        return self._dataset(data, time=self.times)

    def _dataset(self, data, time) -> xr.Dataset:
        ds = make_field(self.grid, data, time=time, attrs=self.attrs)
        for name in data:
            ds[name].attrs = dict(self.var_attrs[name])
        if time is not None and self.time_attrs:
            ds["time"].attrs.update(self.time_attrs)
        return ds

    def to_dataset(self, names=None) -> xr.Dataset:
        """A lazy field dataset: indexing it reads only the frames (and cells) asked for.

        The dataset keeps this source open; close it with ``ds.close()``.
        """
        names = self._names(names)
        ds = make_field(self.grid, {}, time=self.times, attrs=self.attrs)
        if self.times is not None and self.time_attrs:
            ds["time"].attrs.update(self.time_attrs)
        lead = ("time",) if self.times is not None else ()
        for name in names:
            info = self.variables[name]
            dims = lead + SPATIAL_DIMS + (("component",) if info.ncomp == 3 else ())
            shape = ((len(self),) if lead else ()) + self.grid.shape + ((3,) if info.ncomp == 3 else ())
            arr = indexing.LazilyIndexedArray(_LazyFrameArray(self, name, shape, info.dtype, bool(lead)))
            ds[name] = xr.Variable(dims, arr, dict(self.var_attrs[name]))
        if any(self.variables[n].ncomp == 3 for n in names) and "component" not in ds.coords:
            ds = ds.assign_coords(component=("component", np.array(COMPONENTS)))
        ds.set_close(self.close)
        return ds

    def close(self) -> None:
        """Close the file (idempotent)."""
        with self.lock:
            if self._handle is not None:
                try:
                    self._close_handle(self._handle)
                finally:
                    self._handle = None
            self._closed = True

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        # a source the user forgot to close: close its handle under the lock, so
        # that garbage collection never runs library calls beside another thread's read
        try:
            if getattr(self, "_handle", None) is not None:
                self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    def __repr__(self) -> str:
        t = "steady" if self.times is None else f"{len(self)} frames, t = {self.times[0]:.6g}..{self.times[-1]:.6g}"
        return f"<{type(self).__name__} {self.path} ({t}; {', '.join(self.variables)}; {self.grid.describe()})>"


class _LazyFrameArray(BackendArray):
    """An xarray backend array over one variable of a :class:`FrameSource`."""

    def __init__(self, source: FrameSource, name: str, shape: tuple[int, ...], dtype, has_time: bool):
        self.source = source
        self.name = name
        self.shape = shape
        self.dtype = np.dtype(dtype)
        self.has_time = has_time

    def __getitem__(self, key):
        return indexing.explicit_indexing_adapter(key, self.shape, indexing.IndexingSupport.BASIC, self._raw)

    def _raw(self, key: tuple) -> np.ndarray:
        src = self.source
        offsets = ([0] if self.has_time else []) + [s.start for s in src.slices]
        offsets += [0] * (len(self.shape) - len(offsets))
        file_keys, post = [], []
        for k, n, off in zip(key, self.shape, offsets):
            if isinstance(k, (int, np.integer)):
                file_keys.append(int(k) + (n if k < 0 else 0) + off)
                continue
            r = range(*k.indices(n))
            if len(r) == 0:
                out_shape = [len(range(*kk.indices(nn))) for kk, nn in zip(key, self.shape) if isinstance(kk, slice)]
                return np.empty(out_shape, dtype=self.dtype)
            lo, hi = min(r), max(r) + 1
            file_keys.append(slice(lo + off, hi + off))
            post.append(slice(None, None, r.step) if r.step > 0 else slice(hi - lo - 1, None, r.step))
        tkey = file_keys.pop(0) if self.has_time else None
        ckey = file_keys[3] if len(file_keys) > 3 else slice(None)
        with src.lock:
            arr = src._read_block(self.name, tkey, tuple(file_keys[:3]), ckey)
        return arr[tuple(post)]


# -- writing ------------------------------------------------------------------


def check_storage_dtype(dtype) -> np.dtype:
    """The storage dtype for a writer: float32 or float64."""
    if dtype is None:
        return np.dtype(np.float64)
    try:
        dt = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt is None or dt.name not in STORAGE_DTYPES:
        raise FlowseqError(f"storage dtype must be 'float32' or 'float64', got {dtype!r}")
    return dt


class FrameWriter:
    """Write a field file frame by frame (base of the NetCDF and HDF5 writers).

    Parameters
    ----------
    path : path
        The file to write; it appears only when the ``with`` block ends
        without an error (temporary file beside it, then rename).
    grid : Grid
    variables : dict of str to int
        ``name -> ncomp`` (1 scalar, 3 vector) of the fields each frame has.
    nframes : int, optional
        The number of frames; fixes the time dimension.  None (default)
        makes it unlimited.
    attrs : dict, optional
        Global attributes (e.g. ``period``); ``grid_*`` are set from ``grid``.
    dtype : "float64" or "float32"
        Storage type of the fields.
    force : bool
        Overwrite an existing file.
    units : dict of str to str, optional
        ``units`` attribute per variable.
    var_attrs : dict of str to dict, optional
        Further attributes per variable (``long_name`` defaults to
        flowseq's own name for ``U_fluid`` and ``rho_fluid``).
    time_attrs : dict, optional
        Attributes of the time coordinate (e.g. ``units``).

    Examples
    --------
    >>> with open_frame_writer("seq.nc", grid, {"U_fluid": 3}, attrs={"period": 1.0}) as w:  # doctest: +SKIP
    ...     for t, u in frames:
    ...         w.write(t, {"U_fluid": u})
    """

    format_name = "?"

    def __init__(
        self,
        path,
        grid: Grid,
        variables: Mapping[str, int],
        *,
        nframes: int | None = None,
        attrs: Mapping | None = None,
        dtype="float64",
        force: bool = False,
        units: Mapping[str, str] | None = None,
        var_attrs: Mapping[str, Mapping] | None = None,
        time_attrs: Mapping | None = None,
        _steady: bool = False,
    ):
        if not isinstance(grid, Grid):
            raise FieldError(f"grid must be a flowseq Grid, got {type(grid).__name__}")
        self.path = Path(path)
        self.grid = grid
        self.dtype = check_storage_dtype(dtype)
        self.force = bool(force)
        self._steady = bool(_steady)
        if not variables:
            raise FieldError(f"{self.path}: a field file needs at least one variable")
        self.variables: dict[str, int] = {}
        for name, ncomp in variables.items():
            if not isinstance(name, str) or not name or "/" in name or name.startswith("_"):
                raise FieldError(f"variable name {name!r} cannot be stored; use a non-empty name without '/'")
            if name in COORDINATE_NAMES:
                raise FieldError(
                    f"variable name {name!r} is reserved for a coordinate ({', '.join(COORDINATE_NAMES)}); rename it"
                )
            if ncomp not in (1, 3):
                raise FieldError(f"variable {name!r}: ncomp must be 1 (scalar) or 3 (vector), got {ncomp!r}")
            self.variables[name] = int(ncomp)
        if nframes is not None:
            if int(nframes) != nframes or nframes < 1:
                raise FieldError(f"nframes must be a whole number >= 1 or None, got {nframes!r}")
            nframes = int(nframes)
        self.nframes = 1 if self._steady else nframes
        self.attrs = clean_attrs({k: v for k, v in (attrs or {}).items() if not str(k).startswith("grid_")}, str(self.path))
        self.attrs.update(grid.to_attrs())
        self.var_attrs: dict[str, dict] = {}
        for name in self.variables:
            va = {}
            if name in LONG_NAMES:
                va["long_name"] = LONG_NAMES[name]
            va.update((var_attrs or {}).get(name, {}))
            if units and units.get(name):
                va["units"] = units[name]
            self.var_attrs[name] = clean_attrs(
                {k: v for k, v in va.items() if k not in ("_FillValue", "missing_value", "coordinates")},
                f"{self.path} variable {name!r}",
            )
        self.time_attrs = clean_attrs({"long_name": "time", "axis": "T", **dict(time_attrs or {})}, f"{self.path} time")
        self.count = 0
        self._last_time: float | None = None
        self._atomic = None
        self._used = False
        self._file = None
        self._lock = threading.RLock()
        check_writable(self.path, self.force)

    # -- format hooks --------------------------------------------------------
    def _create(self, tmp: Path) -> None:
        raise NotImplementedError

    def _write_frame(self, k: int, time: float | None, arrays: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    # -- protocol --------------------------------------------------------------
    def _shape(self, ncomp: int) -> tuple[int, ...]:
        return self.grid.shape + ((3,) if ncomp == 3 else ())

    def __enter__(self) -> FrameWriter:
        if self._used:
            raise FlowseqError(f"{self.path}: a FrameWriter writes one file once; make a new one")
        self._used = True
        self._atomic = atomic_output(self.path, force=self.force)
        tmp = self._atomic.__enter__()
        try:
            self._create(tmp)
        except BaseException:
            self._atomic.__exit__(*sys.exc_info())
            raise
        return self

    def write(self, time: float | None, arrays: Mapping[str, np.ndarray]) -> None:
        """Append one frame.

        Parameters
        ----------
        time : float
            The frame's time; strictly greater than the previous frame's.
        arrays : dict of str to array
            One array per variable, shaped ``grid.shape`` or
            ``grid.shape + (3,)``; values must be finite.
        """
        if self._atomic is None:
            raise FlowseqError(f"{self.path}: use the writer in a 'with' block before writing frames")
        k = self.count
        if self.nframes is not None and k >= self.nframes:
            raise SequenceError(f"{self.path}: frame {k} is one too many; the writer was made for nframes={self.nframes}")
        if not self._steady:
            try:
                t = float(time)
            except (TypeError, ValueError):
                raise SequenceError(f"{self.path}: frame {k} needs a time, got {time!r}") from None
            if not math.isfinite(t):
                raise SequenceError(f"{self.path}: frame {k} has time {t}; times must be finite")
            if self._last_time is not None and not t > self._last_time:
                raise SequenceError(
                    f"{self.path}: frame times must be strictly increasing: frame {k - 1} has time "
                    f"{self._last_time:.9g} and frame {k} has time {t:.9g}"
                )
        else:
            t = None
        missing = [n for n in self.variables if n not in arrays]
        extra = [n for n in arrays if n not in self.variables]
        if missing or extra:
            raise FieldError(
                f"{self.path}: frame {k} must hold exactly the variables {', '.join(self.variables)}"
                + (f"; missing {', '.join(missing)}" if missing else "")
                + (f"; unexpected {', '.join(extra)}" if extra else "")
            )
        prepared = {}
        for name, ncomp in self.variables.items():
            a = np.asarray(arrays[name])
            if a.dtype.kind not in "iuf":
                raise FieldError(f"{self.path}: variable {name!r} of frame {k} is not numeric (dtype {a.dtype})")
            if a.shape != self._shape(ncomp):
                raise FieldError(
                    f"{self.path}: variable {name!r} of frame {k} has shape {a.shape}; the grid needs {self._shape(ncomp)}"
                )
            with np.errstate(over="ignore", invalid="ignore"):
                stored = np.ascontiguousarray(a, dtype=self.dtype)
            bad = _first_bad(stored)
            if bad is not None:
                cell = bad[:3]
                why = (
                    f"overflows {self.dtype.name} (value {a[bad]:.6g})"
                    if np.isfinite(a[bad])
                    else f"is {a[bad]}"
                )
                raise FieldError(
                    f"{self.path}: variable {name!r} of frame {k} {why} at cell {cell} "
                    f"(centre {tuple(round(float(c), 9) for c in self.grid.cell_center(np.ravel_multi_index(cell, self.grid.shape)))}); "
                    "field values must be finite"
                )
            prepared[name] = stored
        with self._lock:
            self._write_frame(k, t, prepared)
        self.count = k + 1
        self._last_time = t

    def __exit__(self, etype, exc, tb):
        atomic, self._atomic = self._atomic, None
        try:
            self._finish()
        except BaseException as finish_error:
            if etype is None:
                atomic.__exit__(type(finish_error), finish_error, finish_error.__traceback__)
                raise
        if etype is None and self.count == 0:
            err = SequenceError(f"{self.path}: no frame was written; the file was not written")
            atomic.__exit__(SequenceError, err, None)
            raise err
        if etype is None and self.nframes is not None and self.count != self.nframes:
            err = SequenceError(
                f"{self.path}: {self.count} frame(s) written but nframes={self.nframes} was given; "
                "the file was not written"
            )
            atomic.__exit__(SequenceError, err, None)
            raise err
        # on success this renames the temporary file into place; after an
        # error it removes the temporary file (and the error propagates)
        atomic.__exit__(etype, exc, tb)
        return False


# -- dataset -> writer ----------------------------------------------------------


def write_dataset(writer_cls, ds: xr.Dataset, path, *, force: bool = False, dtype=None) -> Path:
    """Write a field dataset with ``writer_cls`` (a :class:`FrameWriter` subclass).

    A dataset with a ``time`` dimension is written frame by frame (one
    frame in memory at a time); a variable without ``time`` in such a
    dataset is repeated in every frame.  ``dtype=None`` keeps float32
    storage for float32 variables and uses float64 otherwise.
    """
    from ..field import field_grid

    if not isinstance(ds, xr.Dataset):
        raise FieldError(f"write needs an xarray.Dataset, got {type(ds).__name__}")
    grid = field_grid(ds)  # checks the coordinates against the grid attributes
    names = []
    for name, var in ds.data_vars.items():
        dims = set(var.dims)
        if len(dims) != var.ndim or not set(SPATIAL_DIMS) <= dims or not dims <= set(CANONICAL_DIMS):
            raise FieldError(
                f"variable {name!r} has dimensions {var.dims}; a field variable has (time,) x, y, z (, component)"
            )
        if "component" in dims and var.sizes["component"] != 3:
            raise FieldError(f"variable {name!r} has {var.sizes['component']} components; a vector has 3")
        if var.dtype.kind not in "iuf":
            raise FieldError(f"variable {name!r} is not numeric (dtype {var.dtype})")
        names.append(str(name))
    if not names:
        raise FieldError("the dataset has no field variables to write")
    if dtype is None:
        kinds = {ds[n].dtype for n in names}
        dtype = "float32" if kinds == {np.dtype(np.float32)} else "float64"
    has_time = "time" in ds.dims
    times = None
    if has_time:
        if "time" not in ds.coords:
            raise FieldError("the dataset has a time dimension but no time coordinate")
        tv = ds["time"].values
        if tv.dtype.kind not in "iuf":
            raise FieldError(f"time must be numbers (e.g. seconds), got dtype {tv.dtype}; convert it first")
        times = tv.astype(np.float64)
    variables = {n: 3 if "component" in ds[n].dims else 1 for n in names}
    canon = {n: [d for d in CANONICAL_DIMS if d in ds[n].dims] for n in names}
    writer = writer_cls(
        path,
        grid,
        variables,
        nframes=None if not has_time else len(times),
        attrs=ds.attrs,
        dtype=dtype,
        force=force,
        var_attrs={n: ds[n].attrs for n in names},
        time_attrs={k: v for k, v in ds["time"].attrs.items() if not k.startswith("_")} if has_time else None,
        _steady=not has_time,
    )
    with writer:
        if not has_time:
            writer.write(None, {n: ds[n].transpose(*canon[n]).values for n in names})
        else:
            for k in range(len(times)):
                frame = {}
                for n in names:
                    v = ds[n].transpose(*canon[n])
                    frame[n] = (v.isel(time=k) if "time" in v.dims else v).values
                writer.write(times[k], frame)
    return Path(path)


# -- dispatch -----------------------------------------------------------------


def open_frames(path, window=None, halo: int = 1, *, keep_open: bool = True) -> FrameSource:
    """Open a NetCDF or HDF5 field file for frame-by-frame reading (header only).

    The library is chosen from the file's first bytes, then its suffix:
    classic NetCDF and NetCDF-4 files go through netCDF4, other HDF5 files
    through h5py.

    Parameters
    ----------
    path : path
    window : (lo, hi), 6 numbers or region, optional
        Read only the cells covering this box (see
        :func:`flowseq.window.window_slices`).
    halo : int
        Cells added around the window.
    keep_open : bool
        Keep the file open between reads (default, faster); False reopens it
        for every read (for many files open at once).
    """
    from . import file_kind, hdf5_, netcdf_

    p = Path(path)
    if not p.exists():
        raise FieldFileError("no such file", p)
    kind = file_kind(p)
    if kind == "hdf5":
        return hdf5_.open_frames(p, window, halo, keep_open=keep_open)
    if kind == "netcdf" or sniff(p) is not None:
        return netcdf_.open_frames(p, window, halo, keep_open=keep_open)
    raise FieldFileError("is not a NetCDF or HDF5 file (frame-by-frame reading needs one of those)", p)


def open_frame_writer(path, grid: Grid, variables: Mapping[str, int], **kwargs) -> FrameWriter:
    """A :class:`FrameWriter` for ``path`` by its suffix: ``.h5``/``.hdf5`` HDF5, else NetCDF."""
    from . import HDF5_SUFFIXES, NETCDF_SUFFIXES, hdf5_, netcdf_

    suffix = Path(path).suffix.lower()
    if suffix not in HDF5_SUFFIXES + NETCDF_SUFFIXES:
        raise FlowseqError(f"cannot write frames to {path}: the file name must end in .nc or .h5")
    cls = hdf5_.FrameWriter if suffix in HDF5_SUFFIXES else netcdf_.FrameWriter
    return cls(path, grid, variables, **kwargs)
