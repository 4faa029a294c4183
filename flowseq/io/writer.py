"""Writing flowseq's binary field files (NetCDF and HDF5) frame by frame, atomically.

:class:`FrameWriter` is the base of the NetCDF and HDF5 writers
(:mod:`flowseq.io.netcdf_`, :mod:`flowseq.io.hdf5_`, which supply the
library calls); :func:`open_frame_writer` picks one by the file's suffix, and
:func:`write_dataset` writes a whole field dataset through one, a frame at a
time.  The file appears only when writing ended without an error
(:mod:`flowseq.io._atomic`); the layout written is :mod:`flowseq.io.schema`'s.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import DTypeLike

from ..errors import FieldError, FlowseqError, SequenceError
from ..field import LONG_NAMES, SPATIAL_DIMS
from ..grid import Grid
from ..source import check_values
from ._atomic import atomic_output, check_writable, release_after_failure, write_error
from .schema import (
    CANONICAL_DIMS,
    COORDINATE_NAMES,
    LENGTH_UNITS,
    STORAGE_DTYPES,
    TIME_REFERENCE,
    TIME_UNITS,
    cf_coordinate_attrs,
    cf_global_attrs,
    cf_time_attrs,
    clean_attrs,
)

__all__ = ["FrameWriter", "open_frame_writer", "write_dataset", "check_storage_dtype"]


def open_frame_writer(path: str | os.PathLike, grid: Grid, variables: Mapping[str, int], **kwargs: Any) -> FrameWriter:
    """A :class:`FrameWriter` for ``path`` by its suffix: ``.h5``/``.hdf5`` HDF5, ``.nc`` NetCDF.

    ``kwargs`` are those of :class:`FrameWriter`.
    """
    from . import hdf5_, netcdf_
    from .detect import suffix_kind

    kind = suffix_kind(path)
    if kind not in ("hdf5", "netcdf"):
        raise FlowseqError(f"cannot write frames to {path}: the file name must end in .nc or .h5")
    cls = hdf5_.FrameWriter if kind == "hdf5" else netcdf_.FrameWriter
    return cls(path, grid, variables, **kwargs)


def check_storage_dtype(dtype: DTypeLike | None) -> np.dtype:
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
    length_units, time_units : str
        The units of the coordinates (default ``"m"``) and of the times
        (default ``"s"``, written as ``"seconds since 1970-01-01 00:00:00"``
        in NetCDF files, as CF needs a reference).  flowseq's readers give
        the stored numbers as they are (float seconds by default).

    Examples
    --------
    >>> with open_frame_writer("seq.nc", grid, {"U_fluid": 3}, attrs={"period": 1.0}) as w:  # doctest: +SKIP
    ...     for t, u in frames:
    ...         w.write(t, {"U_fluid": u})
    """

    format_name = "?"
    #: write the CF conventions' attributes (NetCDF); HDF5 files keep flowseq's own
    cf = False

    def __init__(
        self,
        path: str | os.PathLike,
        grid: Grid,
        variables: Mapping[str, int],
        *,
        nframes: int | None = None,
        attrs: Mapping | None = None,
        dtype: DTypeLike | None = "float64",
        force: bool = False,
        units: Mapping[str, str] | None = None,
        var_attrs: Mapping[str, Mapping] | None = None,
        time_attrs: Mapping | None = None,
        length_units: str = LENGTH_UNITS,
        time_units: str = TIME_UNITS,
        _steady: bool = False,
    ) -> None:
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
        self.attrs = clean_attrs(
            {k: v for k, v in (attrs or {}).items() if not str(k).startswith("grid_")}, str(self.path)
        )
        self.attrs.update(grid.to_attrs())
        if self.cf:
            self.attrs = cf_global_attrs(self.attrs, "flowseq field" if self._steady else "flowseq field sequence")
        self.coord_attrs = {ax: cf_coordinate_attrs(ax, length_units) for ax in SPATIAL_DIMS}
        self.var_attrs: dict[str, dict] = {}
        for name in self.variables:
            va = {}
            if name in LONG_NAMES or self.cf:  # CF: every variable has a long_name
                va["long_name"] = LONG_NAMES.get(name, name)
            va.update((var_attrs or {}).get(name, {}))
            if units and units.get(name):
                va["units"] = units[name]
            self.var_attrs[name] = clean_attrs(
                {k: v for k, v in va.items() if k not in ("_FillValue", "missing_value", "coordinates")},
                f"{self.path} variable {name!r}",
            )
        given = {"long_name": "time", "axis": "T", **dict(time_attrs or {})}
        self.time_attrs = clean_attrs(cf_time_attrs(time_units, given) if self.cf else given, f"{self.path} time")
        self.count = 0
        self._last_time: float | None = None
        self._atomic = None
        self._atomic_tmp: Path | None = None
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
        self._atomic = atomic_output(self.path, force=self.force, translate=False)
        tmp = self._atomic_tmp = self._atomic.__enter__()
        try:
            with self._library_call():
                self._create(tmp)
        except BaseException:
            self._atomic.__exit__(*sys.exc_info())
            raise
        return self

    @contextlib.contextmanager
    def _library_call(self):
        """A failed write of the library (no space, file too large, ...) as one WriteError naming the file."""
        try:
            yield
        except (OSError, RuntimeError) as exc:
            if isinstance(exc, FlowseqError):
                raise
            raise write_error(self.path, exc, probe=self._atomic_tmp) from None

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
            raise SequenceError(
                f"{self.path}: frame {k} is one too many; the writer was made for nframes={self.nframes}"
            )
        t = None if self._steady else self._check_time(k, time)
        missing = [n for n in self.variables if n not in arrays]
        extra = [n for n in arrays if n not in self.variables]
        if missing or extra:
            raise FieldError(
                f"{self.path}: frame {k} must hold exactly the variables {', '.join(self.variables)}"
                + (f"; missing {', '.join(missing)}" if missing else "")
                + (f"; unexpected {', '.join(extra)}" if extra else "")
            )
        prepared = {name: self._prepare(k, name, ncomp, arrays[name]) for name, ncomp in self.variables.items()}
        with self._lock, self._library_call():
            self._write_frame(k, t, prepared)
        self.count = k + 1
        self._last_time = t

    def _check_time(self, k: int, time) -> float:
        """The time of frame ``k``: a finite number after the previous frame's."""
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
        return t

    def _prepare(self, k: int, name: str, ncomp: int, value) -> np.ndarray:
        """One variable of frame ``k`` checked (shape, :func:`~flowseq.source.check_values`) and in the storage type."""
        a = np.asarray(value)
        if a.dtype.kind not in "iuf":
            raise FieldError(f"{self.path}: variable {name!r} of frame {k} is not numeric (dtype {a.dtype})")
        if a.shape != self._shape(ncomp):
            raise FieldError(
                f"{self.path}: variable {name!r} of frame {k} has shape {a.shape}; the grid needs {self._shape(ncomp)}"
            )
        check_values({name: a}, f"{self.path}, frame {k}")
        with np.errstate(over="ignore", invalid="ignore"):
            stored = np.ascontiguousarray(a, dtype=self.dtype)
        if a.dtype.kind == "f" and stored.dtype.itemsize < a.dtype.itemsize:
            self._check_overflow(k, name, a, stored)
        return stored

    def _check_overflow(self, k: int, name: str, a: np.ndarray, stored: np.ndarray) -> None:
        """Finite values that a narrower storage type turned into infinities."""
        with np.errstate(all="ignore"):
            total = stored.sum()
        if np.isfinite(total):
            return
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(stored))[0])
        cell = bad[:3]
        centre = self.grid.cell_center(np.ravel_multi_index(cell, self.grid.shape))
        raise FieldError(
            f"{self.path}: variable {name!r} of frame {k} overflows {self.dtype.name} (value {a[bad]:.6g}) "
            f"at cell {cell} (centre {tuple(round(float(c), 9) for c in centre)}); field values must be finite"
        )

    def __exit__(self, etype, exc, tb):
        atomic, self._atomic = self._atomic, None
        try:
            with self._library_call():
                self._finish()
        except BaseException as finish_error:
            if etype is None:
                release_after_failure(finish_error)
                atomic.__exit__(type(finish_error), finish_error, finish_error.__traceback__)
                raise
        if exc is not None:
            release_after_failure(exc)  # the file is closed: let its library objects go now, quietly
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


def write_dataset(
    writer_cls: type[FrameWriter],
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    force: bool = False,
    dtype: DTypeLike | None = None,
) -> Path:
    """Write a field dataset with ``writer_cls`` (a :class:`FrameWriter` subclass).

    A dataset with a ``time`` dimension is written frame by frame (one
    frame in memory at a time); a variable without ``time`` in such a
    dataset is repeated in every frame.  The coordinates' ``units`` (default
    ``"m"``) and the time's (default seconds; decoded datetimes are turned
    back into seconds since :data:`~flowseq.io.schema.TIME_REFERENCE`) are
    written in CF form.  ``dtype=None`` keeps float32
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
        if (
            tv.dtype.kind == "M"
        ):  # decoded CF times (plain xarray on a flowseq file): back to seconds since the reference
            tv = (tv - np.datetime64(TIME_REFERENCE.replace(" ", "T"))) / np.timedelta64(1, "s")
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
        length_units=ds["x"].attrs.get("units", LENGTH_UNITS) if "x" in ds.coords else LENGTH_UNITS,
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
