"""Frame stores: where the frames of a :class:`~flowseq.sequence.FlowSequence` come from.

A store knows a sequence's frame times, its grid and its variables, and loads
one frame on request (thread-safe: the prefetch thread calls it too):

- :class:`MemoryStore`, the frames of an in-memory (or dask) ``xr.Dataset``
  with a ``time`` dimension;
- :class:`MultiTimeStore`, the frames of one NetCDF/HDF5 file with a
  ``time`` dimension;
- :class:`ListStore`, the frames listed in a sequence file
  (:mod:`flowseq.seqfile`), one file (or a velocity and a density file) each,
  in any format :func:`flowseq.read_field` reads.

Values are not checked here: the sequence checks every frame it loads, once
(:func:`flowseq.source.check_values`).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from ..errors import FieldError, FlowseqError, SequenceError
from ..field import DENSITY
from ..grid import Grid
from ..io._missing import MissingPolicy

if TYPE_CHECKING:
    from ..regions import Region
    from ..seqfile import SequenceIndex

__all__ = ["Store", "MemoryStore", "MultiTimeStore", "ListStore", "dataset_variables"]

#: a frame: variable name -> read-only C-contiguous array
Frame = dict[str, np.ndarray]


class Store:
    """What every frame store provides (internal protocol).

    Attributes
    ----------
    times : ndarray of float64
        Frame times [time].
    time_dtype : numpy dtype
        How the times are stored (float32 times widen the covered range by a rounding).
    grid : Grid
        The frames' grid (a :class:`ListStore` on an inferred grid reads frame 0 for it).
    variables : dict
        name -> ``(ncomp, dtype, units)``.
    attrs : dict
        Global attributes carried over to the sequence's datasets.
    file_period : float or None
        The period the file states (``period`` line or attribute).
    source : str
        What to call the sequence in messages.
    """

    times: np.ndarray
    time_dtype = np.float64
    attrs: dict
    file_period: float | None = None
    source: str = "<sequence>"

    def load(self, i: int) -> Frame:
        """Frame ``i`` (thread-safe)."""
        raise NotImplementedError

    def known_grid(self) -> Grid | None:
        """The grid if it is known without loading a frame, else ``None``."""
        return self.grid

    def where(self, i: int) -> str:
        """What to call frame ``i`` in a message."""
        return f"frame {i} (t={self.times[i]:g}) of {self.source}"

    def close(self) -> None:
        """Close open files."""


@contextlib.contextmanager
def _binary_io():
    """Hold flowseq's netCDF-C lock around a NetCDF/HDF5 read: with it, xarray's netCDF-C and HDF5 locks.

    A frame prefetched in the background must not run while another thread
    calls netCDF-C: flowseq's readers and writers, or xarray's netCDF4
    backend reading data under its locks (:class:`flowseq.io.netcdf_.LibraryLock`
    takes those as xarray combines them, in xarray's order: taking them one
    after the other in a fixed order deadlocked against ``xr.open_dataset``
    in the processes where xarray's order was the other one).
    """
    from ..io.netcdf_ import NETCDF_LOCK

    with NETCDF_LOCK:
        yield


def _contiguous(arrays: Mapping[str, np.ndarray]) -> Frame:
    out = {}
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        a.flags.writeable = False
        out[name] = a
    return out


def _same_kind(exc: BaseException, message: str) -> FlowseqError:
    """An error of ``exc``'s flowseq class (a SequenceError for an OSError) with ``message``."""
    if isinstance(exc, FlowseqError) and not isinstance(exc, OSError):
        try:
            return type(exc)(message)
        except Exception:
            pass
    return SequenceError(message)


def _file_period(attrs: Mapping) -> float | None:
    p = attrs.get("period")
    return None if p is None else float(np.asarray(p).ravel()[0])


def _is_binary(path: Path) -> bool:
    from ..io import file_kind

    return file_kind(path) in ("netcdf", "hdf5")


def dataset_variables(ds: xr.Dataset) -> dict[str, tuple[int, np.dtype, str | None]]:
    """The field variables of ``ds``: name -> ``(ncomp, dtype, units)``."""
    out = {}
    for name, v in ds.data_vars.items():
        if not {"x", "y", "z"} <= set(v.dims):
            continue
        ncomp = 3 if v.dims and v.dims[-1] == "component" else 1
        out[name] = (ncomp, np.dtype(v.dtype), v.attrs.get("units"))
    return out


class MemoryStore(Store):
    """Frames of an in-memory dataset with a ``time`` dimension."""

    def __init__(self, ds: xr.Dataset, source: str = "<dataset>"):
        if "time" not in ds.dims:
            raise FieldError("the dataset has no 'time' dimension; a sequence needs one frame per time")
        self._ds = ds.transpose("time", "x", "y", "z", ...)
        self.times = np.asarray(ds["time"].values, dtype=np.float64)
        self.time_dtype = np.dtype(ds["time"].dtype)
        self.grid = Grid.from_dataset(ds)
        self.variables = dataset_variables(self._ds)
        self.attrs = {k: v for k, v in ds.attrs.items() if not k.startswith("grid_")}
        self.file_period = _file_period(ds.attrs)
        self.source = source

    def load(self, i: int) -> Frame:
        # a lazily opened file is read through xarray, which holds its locks around each read, and
        # flowseq's netCDF-C calls hold them too (flowseq.io.netcdf_.LibraryLock): no lock here, where
        # a lazy view of another sequence may wait for that sequence's prefetch thread
        return _contiguous({n: self._ds[n].isel(time=i).values for n in self.variables})


class MultiTimeStore(Store):
    """Frames of one NetCDF/HDF5 file with a ``time`` dimension."""

    def __init__(
        self,
        path: Path,
        window: ArrayLike | Region | None = None,
        halo: int = 1,
        grid: Grid | None = None,
        missing: MissingPolicy = "error",
    ) -> None:
        from ..io.reader import open_frames

        self.source = str(path)
        self._src = open_frames(path, window=window, halo=halo, missing=missing)
        try:
            self._read_header(path, window, grid)
        except BaseException:
            # never leave a netCDF/HDF5 handle to the garbage collector
            self._src.close()
            raise

    def _read_header(self, path: Path, window, grid) -> None:
        if self._src.times is None:
            raise SequenceError(
                f"{path}: the file has no 'time' dimension, so it is a steady field, not a sequence; "
                "read it with flowseq.read_field, or list frames in a sequence file"
            )
        raw = np.asarray(self._src.times)
        self.time_dtype = raw.dtype
        self.times = raw.astype(np.float64)
        self.grid = self._src.grid
        if isinstance(grid, Grid) and window is None and not self.grid.isclose(grid):
            raise SequenceError(f"{path}: the file's grid {self.grid} differs from the grid asked for, {grid}")
        self.variables = dict(self._src.variables)
        self.attrs = {k: v for k, v in dict(getattr(self._src, "attrs", {}) or {}).items() if not k.startswith("grid_")}
        self.file_period = _file_period(self.attrs)

    def load(self, i: int) -> Frame:
        with _binary_io():
            arrays = self._src.read_frame(i, list(self.variables))
        return _contiguous(arrays)

    def close(self) -> None:
        self._src.close()


class ListStore(Store):
    """Frames listed in a sequence file, one file (or a U and a rho file) each.

    Parameters
    ----------
    index : SequenceIndex
        The parsed sequence file.
    grid, region, binsize, interpolate, regular_mesh :
        Text frames: the grid their points go to and the reader's modes
        (see :func:`flowseq.read_field`).
    window, halo :
        Read only the cells covering this box plus ``halo`` cells.
    missing : {"error", "fill"}
        NetCDF/HDF5 frame and density files: what their missing cells do
        (see :func:`flowseq.read_field`).
    """

    def __init__(
        self,
        index: SequenceIndex,
        *,
        grid: Grid | str | None = None,
        region: Region | None = None,
        binsize: float | ArrayLike | None = None,
        interpolate: bool = False,
        regular_mesh: bool = True,
        window: ArrayLike | Region | None = None,
        halo: int = 1,
        missing: MissingPolicy = "error",
    ) -> None:
        from ..io import resolve_grid
        from ..seqfile import check_density_column

        check_density_column(index)  # a variable in some frames only: refused now, from the index alone
        self.index = index
        self.source = str(index.path)
        self.times = np.array(index.times, dtype=np.float64)
        self.file_period = index.period
        self.attrs = {}
        self._interpolate = bool(interpolate) or not regular_mesh
        self._regular_mesh = bool(regular_mesh)
        self._window = window
        self._halo = halo
        self._missing = missing
        self._text_grid = resolve_grid(grid, region, binsize)
        self._grid: Grid | None = None
        self._grid_lock = threading.Lock()
        self._first: Frame | None = None  # frame 0, when it was read to learn the grid
        first = index.entries[0]
        self._binary = _is_binary(first.u_path)
        if self._binary:
            with self._snapshot(0, first.u_path) as src:
                self._grid = src.grid
                self.variables = dict(src.variables)
            if isinstance(self._text_grid, Grid) and window is None and not self._grid.isclose(self._text_grid):
                raise SequenceError(
                    f"{index.where(0)}: frame file {first.u_path} is on the grid {self._grid}, "
                    f"not on the grid asked for, {self._text_grid}"
                )
        else:
            if self._text_grid is None:
                raise FlowseqError(
                    f"{index.path}: the frames are text files, which need a grid: pass region= and binsize=, "
                    "grid=Grid(...), or grid='infer' when the points are the centres of a regular lattice"
                )
            self.variables = self._text_variables(first.u_path)
            if isinstance(self._text_grid, Grid):
                self._grid = self._subgrid(self._text_grid)
        if first.rho_path is not None:
            self.variables.setdefault(DENSITY, (1, np.dtype(np.float64), None))

    @contextlib.contextmanager
    def _snapshot(self, i: int, path: Path):
        """The open NetCDF/HDF5 frame file ``path`` of entry ``i``, refused if it holds several times."""
        from ..io.reader import open_frames

        src = open_frames(path, window=self._window, halo=self._halo, missing=self._missing)
        try:
            if src.times is not None and len(src.times) != 1:
                raise SequenceError(
                    f"{self.index.where(i)}: frame file {path} holds {len(src.times)} times; a frame "
                    "of a sequence file is one snapshot (a file with a time dimension is a sequence itself: "
                    "open it directly)"
                )
            yield src
        finally:
            src.close()

    @staticmethod
    def _text_variables(path: Path) -> dict:
        from ..io.text import read_header

        return {name: (int(ncomp), np.dtype(np.float64), None) for name, ncomp in read_header(path)}

    def check_headers(self) -> None:
        """Read the header of every frame file now; a frame on another grid (binary
        frames) or with other variables is an error naming it."""
        from ..io.reader import open_frames

        ref_vars = {n for n in self.variables if n != DENSITY or self.index.entries[0].rho_path is None}
        for i, e in enumerate(self.index.entries):
            if _is_binary(e.u_path):
                with open_frames(e.u_path, window=self._window, halo=self._halo) as src:
                    names = set(src.variables)
                    if self._grid is not None and not src.grid.isclose(self._grid):
                        raise SequenceError(
                            f"{self.index.where(i)}: frame {i} (t={e.time:g}, {e.u_path}) is on the grid {src.grid}, "
                            f"but frame 0 is on {self._grid}; all frames of a sequence must share one grid"
                        )
            else:
                names = set(self._text_variables(e.u_path))
            missing = ref_vars - names
            if missing:
                raise SequenceError(
                    f"{self.index.where(i)}: frame {i} ({e.u_path}) has no {', '.join(sorted(missing))}, "
                    "which frame 0 has; all frames of a sequence must hold the same variables"
                )

    def _subgrid(self, grid: Grid) -> Grid:
        if self._window is None:
            return grid
        from ..window import parse_window, window_slices

        lo, hi = parse_window(self._window)
        return window_slices(grid, lo, hi, self._halo)[0]

    @property
    def grid(self) -> Grid:
        if self._grid is None:  # text frames on an inferred grid: read frame 0
            with self._grid_lock:
                if self._grid is None:
                    self._grid, self._first = self._read(0)
        return self._grid

    def known_grid(self) -> Grid | None:
        return self._grid

    def _read(self, i: int) -> tuple[Grid, Frame]:
        if _is_binary(self.index.entries[i].u_path):
            with _binary_io():
                return self._read_binary(i)
        return self._read_text(i)

    def _read_binary(self, i: int) -> tuple[Grid, Frame]:
        """Entry ``i`` whose velocity file is NetCDF/HDF5 (its density file of any format)."""
        from ..io import read_field
        from ..io.reader import open_frames

        e = self.index.entries[i]
        with self._snapshot(i, e.u_path) as src:
            g = src.grid
            arrays = dict(src.read_frame(0))
        if e.rho_path is not None and _is_binary(e.rho_path):
            with open_frames(e.rho_path, window=self._window, halo=self._halo, missing=self._missing) as rsrc:
                if not rsrc.grid.isclose(g):
                    raise SequenceError(
                        f"{self.index.where(i)}: density file {e.rho_path} is on the grid {rsrc.grid}, "
                        f"the velocity file on {g}"
                    )
                rho = rsrc.read_frame(0)
            if DENSITY not in rho:
                raise SequenceError(f"{self.index.where(i)}: density file {e.rho_path} has no {DENSITY!r}")
            arrays[DENSITY] = rho[DENSITY]
        elif e.rho_path is not None:
            ds = read_field(
                e.u_path,
                rho_file=e.rho_path,
                interpolate=self._interpolate,
                window=self._window,
                halo=self._halo,
                missing=self._missing,
            )
            g = Grid.from_dataset(ds)
            arrays = {n: ds[n].values for n in dataset_variables(ds)}
        return g, _contiguous(arrays)

    def _read_text(self, i: int) -> tuple[Grid, Frame]:
        """Entry ``i`` whose velocity file is text: onto the grid asked for, else frame 0's (binary frames)."""
        from ..io import read_field

        e = self.index.entries[i]
        text_grid = self._text_grid if self._text_grid is not None else (self._grid if self._binary else None)
        ds = read_field(
            e.u_path,
            grid=text_grid,
            interpolate=self._interpolate,
            rho_file=e.rho_path,
            regular_mesh=self._regular_mesh,
            window=self._window,
            halo=self._halo,
            missing=self._missing,
        )
        g = Grid.from_dataset(ds)
        return g, _contiguous({n: ds[n].values for n in dataset_variables(ds)})

    def load(self, i: int) -> Frame:
        if i == 0 and self._first is not None:
            arrays, self._first = self._first, None
            return arrays
        e = self.index.entries[i]
        try:
            g, arrays = self._read(i)
        except (FlowseqError, OSError) as exc:  # deleted, truncated or replaced since the sequence was opened
            if str(self.index.path) in str(exc) and f"frame {i} " in str(exc):
                raise  # already says where
            message = f"{self.index.where(i)}: frame {i} (time {e.time:g}, {e.u_path}) cannot be read: {exc}"
            raise _same_kind(exc, message) from exc
        ref = self.grid
        if not g.isclose(ref):
            raise SequenceError(
                f"{self.index.where(i)}: frame {i} (t={e.time:g}, {e.u_path}) is on the grid {g}, but the "
                f"sequence is on {ref} (frame 0); all frames of a sequence must share one grid"
            )
        missing = [n for n in self.variables if n not in arrays]
        if missing:
            raise SequenceError(
                f"{self.index.where(i)}: frame {i} ({e.u_path}) has no {', '.join(missing)}, which frame 0 has; "
                "all frames of a sequence must hold the same variables"
            )
        return {n: arrays[n] for n in self.variables}

    def where(self, i: int) -> str:
        e = self.index.entries[i]
        return f"frame {i} (t={e.time:g}, {e.u_path}, {self.index.where(i)})"
