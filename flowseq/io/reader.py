"""Reading flowseq's binary field files (NetCDF and HDF5) frame by frame.

:func:`open_frames` opens a file by its format (:func:`flowseq.io.detect.detect`)
and returns a :class:`FrameSource`: the header of the file (grid, times,
variables, attributes) without any field data.  :meth:`FrameSource.read_frame`
then reads one frame, or only the window of it (a hyperslab), straight from
disk; :meth:`FrameSource.to_dataset` wraps the file as a lazy
``xr.Dataset``.  The format modules (:mod:`flowseq.io.netcdf_`,
:mod:`flowseq.io.hdf5_`) subclass :class:`FrameSource` with the calls of
their library; what a file must look like is :mod:`flowseq.io.schema`.
Every block read is checked by :func:`flowseq.source.check_values`.
"""

from __future__ import annotations

import atexit
import os
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike, DTypeLike
from xarray.backends.common import BackendArray
from xarray.core import indexing

from ..errors import FieldError, FieldFileError, FlowseqError, SequenceError, check_option, reopening
from ..field import COMPONENTS, SPATIAL_DIMS, make_field
from ..grid import Grid
from ..source import check_values
from ._missing import MissingPolicy, resolve_missing
from .schema import CANONICAL_DIMS, Header, VariableInfo, interpret_header

if TYPE_CHECKING:
    from ..regions import Region

__all__ = ["FrameSource", "open_frames"]

#: handles of frame sources garbage-collected while open, to be closed at the next safe point
#: (:func:`_close_orphans`).  A source's ``__del__`` never calls the library itself: the cyclic
#: collector runs at any allocation, also in the middle of a netCDF4 or h5py call of the same
#: thread (holding the re-entrant library lock), where closing another handle of the same file
#: crashed netCDF-C (a segmentation fault on the next open of a file whose sequence raised).
_ORPHANS: list[tuple[Callable[[object], None], threading.RLock, object]] = []


def _close_orphans() -> None:
    """Close the handles of collected sources; called by sources when they open, read and close, and at exit."""
    while _ORPHANS:
        try:
            close, lock, handle = _ORPHANS.pop()
        except IndexError:  # another thread took the last one
            return
        with lock:
            close(handle)


atexit.register(_close_orphans)


def open_frames(
    path: str | os.PathLike,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    *,
    keep_open: bool = True,
    missing: MissingPolicy = "error",
) -> FrameSource:
    """Open a NetCDF or HDF5 field file for frame-by-frame reading (header only).

    The library is chosen from the file's first bytes, then its suffix
    (:func:`flowseq.io.detect.detect`): classic NetCDF and NetCDF-4 files go
    through netCDF4, other HDF5 files through h5py.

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
    missing : "error" or "fill"
        Cells the file marks missing (``_FillValue``, ``missing_value``,
        outside ``valid_range``): an error naming how many and the first
        (default), or filled from their face neighbours (:mod:`flowseq.io._missing`).

    Raises
    ------
    FieldFileError
        No such file, or a file that is neither NetCDF nor HDF5.
    """
    from . import hdf5_, netcdf_
    from .detect import detect

    p = Path(path)
    if not p.exists():
        raise FieldFileError("no such file", p)
    kind = detect(p)
    if kind == "hdf5":
        return hdf5_.open_frames(p, window, halo, keep_open=keep_open, missing=missing)
    if kind == "netcdf":
        return netcdf_.open_frames(p, window, halo, keep_open=keep_open, missing=missing)
    raise FieldFileError("is not a NetCDF or HDF5 file (frame-by-frame reading needs one of those)", p)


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

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        window: ArrayLike | Region | None = None,
        halo: int = 1,
        keep_open: bool = True,
        missing: MissingPolicy = "error",
    ) -> None:
        self.path = Path(path)
        self.missing: MissingPolicy = check_option("missing", missing, MissingPolicy)
        # how to open it again (pickling): the absolute path now (the working folder may change), the window
        # as parsed below (what was passed may change, or not pickle)
        self._origin = Path(os.path.abspath(self.path))
        self._opened_with = dict(window=None, halo=halo, keep_open=keep_open, missing=missing)
        self._keep_open = bool(keep_open)
        self._handle = None
        self._closed = False
        self.lock = self._make_lock()
        _close_orphans()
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
                self._opened_with["window"] = (tuple(map(float, lo)), tuple(map(float, hi)))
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

    @staticmethod
    def _close_handle(handle) -> None:
        raise NotImplementedError

    def _read_header(self, handle) -> Header:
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
            span = (
                "a steady field (frame 0 only)"
                if self.times is None
                else (f"{n} frames (0..{n - 1}, times {self.times[0]:.9g}..{self.times[-1]:.9g})")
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
                f"{self.path} has no variable(s) {', '.join(map(repr, unknown))}; it holds {', '.join(self._layouts)}"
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
        mask = np.ma.getmaskarray(arr) if np.ma.isMaskedArray(arr) and np.ma.is_masked(arr) else None
        arr = np.asarray(np.ma.getdata(arr))
        kept = [d for d in lay.file_dims if not isinstance(canon[d], (int, np.integer))]
        order = [d for d in CANONICAL_DIMS if d in kept]
        if kept != order:
            arr = arr.transpose([kept.index(d) for d in order])
            mask = None if mask is None else mask.transpose([kept.index(d) for d in order])
        arr = np.asarray(arr, dtype=lay.dtype, order="C")  # (ascontiguousarray would make 0-d 1-d)
        shape, starts, frames = self._block_geometry(arr, canon, order)
        if mask is not None:
            resolve_missing(
                arr.reshape(shape),
                np.asarray(mask).reshape(shape),
                self.missing,
                path=self.path,
                name=name,
                frames=frames,
                starts=starts,
                grid=self.file_grid,
            )
        self._check_values(name, arr.reshape(shape), starts, frames)
        if not lay.has_time and isinstance(tkey, slice) and self.times is not None:
            nsel = len(range(*tkey.indices(self.times.size)))
            arr = np.ascontiguousarray(np.broadcast_to(arr[None], (nsel,) + arr.shape))
        return arr

    def _block_geometry(self, arr: np.ndarray, canon: dict, order: list):
        """A block's shape with frames first and every spatial axis, its first cell, its frames ``(k, time)``."""
        tkey = canon.get("time")
        if tkey is None:
            frames = [(0, None)]
        elif isinstance(tkey, (int, np.integer)):
            frames = [(int(tkey), float(self.times[tkey]))]
        else:
            frames = [(k, float(self.times[k])) for k in range(*tkey.indices(self.times.size))]
        shape = [len(frames)]
        for d in CANONICAL_DIMS[1:]:
            if d in order:
                shape.append(arr.shape[order.index(d)])
            elif d in SPATIAL_DIMS:
                shape.append(1)
        starts = tuple(
            int(k) if isinstance(k, (int, np.integer)) else int(k.start or 0) for k in (canon[d] for d in SPATIAL_DIMS)
        )
        return tuple(shape), starts, frames

    def _check_values(self, name: str, full: np.ndarray, starts: tuple, frames: list) -> None:
        """:func:`flowseq.source.check_values` on a block read, frame by frame, naming the frame and offset."""
        block = f", cells counted from {starts}" if any(starts) else ""
        for (k, time), view in zip(frames, full):
            frame = "" if time is None else f", frame {k} (time {time:.9g})"
            check_values({name: view}, f"{self.path}{frame}{block}", error=FieldFileError)

    # -- public ------------------------------------------------------------
    def read_frame(self, i: int = 0, names: Iterable[str] | str | None = None) -> dict[str, np.ndarray]:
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
        _close_orphans()  # a source collected during this read waits for no later open
        return out

    def read_all(self, names: Iterable[str] | str | None = None) -> dict[str, np.ndarray]:
        """Every frame of each variable: arrays with a leading time axis for a sequence file."""
        names = self._names(names)
        out = {}
        with self.lock:
            for name in names:
                out[name] = self._read_block(name, None if self.times is None else slice(0, len(self)), self.slices)
        return out

    def check_grid(self, expected: Grid | None) -> None:
        """Raise :class:`FieldFileError` unless the file's grid agrees with ``expected`` (a Grid; None skips)."""
        if isinstance(expected, Grid) and not self.file_grid.isclose(expected):
            raise FieldFileError(
                f"the file's grid {self.file_grid} differs from the grid asked for {expected}", self.path
            )

    def frame_dataset(self, i: int = 0, names: Iterable[str] | str | None = None) -> xr.Dataset:
        """Frame ``i`` as a steady field dataset (SPEC §2) on :attr:`grid`."""
        return self._dataset(self.read_frame(i, names), time=None)

    def load(self, names: Iterable[str] | str | None = None, dtype: DTypeLike | None = None) -> xr.Dataset:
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

    def to_dataset(self, names: Iterable[str] | str | None = None) -> xr.Dataset:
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
        _close_orphans()
        with self.lock:
            if self._handle is not None:
                try:
                    self._close_handle(self._handle)
                finally:
                    self._handle = None
            self._closed = True

    def __reduce__(self):
        """Pickled as the file and how it was opened (a lazy dataset of it pickles with it: dask, a worker).

        Unpickling opens the file again (its header only), in this process or
        another, and checks that its grid, frame times and variables are the
        ones pickled: a :class:`~flowseq.errors.FieldFileError` if the file
        changed.  The file must be at the same absolute path there.
        """
        times = None if self.times is None else np.array(self.times)
        expect = (self.file_grid, times, dict(self.variables), self.slices)
        return (_reopen_source, (type(self), str(self._origin), self._opened_with, expect))

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        # a source the user forgot to close: closed now when no library call can be under way,
        # that is, when this thread does not hold the lock and another does not either;
        # otherwise at the next safe point (_ORPHANS): a finalizer must neither block nor
        # call the library in the middle of another call of this thread
        try:
            handle = getattr(self, "_handle", None)
            if handle is None:
                return
            self._handle = None
            lock = self.lock
            owned = getattr(lock, "_is_owned", lambda: True)()  # (the C RLock's, which Condition uses)
            if not owned and lock.acquire(blocking=False):
                try:
                    type(self)._close_handle(handle)
                finally:
                    lock.release()
            else:
                _ORPHANS.append((type(self)._close_handle, lock, handle))
        except Exception:  # pragma: no cover - interpreter shutdown: the module may be half gone
            pass

    def __repr__(self) -> str:
        t = "steady" if self.times is None else f"{len(self)} frames, t = {self.times[0]:.6g}..{self.times[-1]:.6g}"
        return f"<{type(self).__name__} {self.path} ({t}; {', '.join(self.variables)}; {self.grid.describe()})>"


def _reopen_source(cls: type[FrameSource], path: str, opened_with: dict, expect: tuple) -> FrameSource:
    """Unpickle a :class:`FrameSource`: open ``path`` again, checked against what was pickled."""
    with reopening("field file", "the file"):
        if not Path(path).exists():
            raise FieldFileError("no such file", Path(path))
        src = cls(path, **dict(opened_with, window=None))  # the whole file first: what changed, if anything
    grid, times, variables, slices = expect
    problem = _changed(src, grid, times, variables)
    if problem is None and opened_with["window"] is not None:
        src.close()
        src = cls(path, **opened_with)  # (the same grid: the same cells for the window)
    if problem is None and src.slices != slices:
        problem = f"the window holds the cells {src.slices}, not {slices}"
    if problem is None:
        return src
    src.close()
    raise FieldFileError(
        f"changed after it was opened and pickled: {problem}; open it again (for dask: in the client, and "
        "compute again)",
        Path(path),
    )


def _changed(src: FrameSource, grid: Grid, times: np.ndarray | None, variables: dict) -> str | None:
    """How the reopened ``src`` differs from what was pickled (None: it does not)."""
    if not src.file_grid.isclose(grid):
        return f"its grid {src.file_grid} is not {grid}"
    if (src.times is None) != (times is None):
        return "it is steady now" if src.times is None else f"it holds {len(src)} frame(s) now, not a steady field"
    if times is not None and not np.array_equal(src.times, times):
        return f"its {len(src)} frame times differ from the {len(times)} pickled"
    if dict(src.variables) != variables:
        now = {k: tuple(v) for k, v in src.variables.items()}
        return f"its variables {now} are not { ({k: tuple(v) for k, v in variables.items()}) }"
    return None


class _LazyFrameArray(BackendArray):
    """An xarray backend array over one variable of a :class:`FrameSource`."""

    def __init__(
        self, source: FrameSource, name: str, shape: tuple[int, ...], dtype: DTypeLike, has_time: bool
    ) -> None:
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
