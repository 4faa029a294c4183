"""Transient flow: a sequence of frames, opened lazily, blended in time.

:func:`open_sequence` opens a sequence file (one ``<time> <U-file>
[<rho-file>]`` line per frame, see :mod:`flowseq.seqfile`) or a NetCDF/HDF5
file with a ``time`` dimension, and returns a :class:`FlowSequence`.
Opening reads only the index (and the header of the first frame); frames
are read when first needed, held in a small :class:`~flowseq.frame_cache.FrameCache`
(the frames of one blend plus one prefetched), and blended in time by the
rule of :mod:`flowseq.time_interp`.

A :class:`FlowSequence` is also a *field source* for
:class:`~flowseq.force.DragForce`: ``.grid``, ``.variables``,
``.is_transient`` and ``.frames_at(time, names, *, npoints)``, which returns the
``(weight, arrays)`` terms of the blend for the fused kernel.
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Literal

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

from .errors import FieldError, FlowseqError, FlowseqWarning, SequenceError
from .field import COMPONENTS, DENSITY, VELOCITY, make_field
from .frame_cache import FrameCache
from .grid import Grid
from .time_interp import Extrapolation, TimeAxis, TimeInterpolation, blend_arrays, check_option, resolve_period

#: where frames are blended: in the drag kernel (per particle), once per time on
#: the grid, or chosen per call from the number of points (``frames_at(npoints=)``)
Blend = Literal["auto", "kernel", "grid"]

#: ``blend="auto"`` blends on the grid when a call has at least this many points per cell
AUTO_GRID_POINTS_PER_CELL = 0.1

__all__ = ["open_sequence", "FlowSequence", "convert_sequence", "sequence_from_dataset"]

#: frames a blend needs, per method; the default cache holds one more (the prefetch)
FRAMES_PER_BLEND = {"linear": 2, "cubic": 4}

#: default relative tolerance of ``check_periodic``
CHECK_PERIODIC_RTOL = 1e-6

_F32_EPS = float(np.finfo(np.float32).eps)


# ---------------------------------------------------------------------------
# frame stores: where the frames come from
# ---------------------------------------------------------------------------
class _Store:
    """Where the frames of a sequence come from (internal protocol).

    ``times`` (float64), ``time_dtype``, ``grid`` (may load frame 0),
    ``variables`` (name -> (ncomp, dtype, units)), ``attrs``, ``file_period``,
    ``source`` (for messages), ``load(i) -> dict[name, ndarray]`` (thread-safe),
    ``where(i)`` (what to name frame i in a message), ``close()``.
    """

    times: np.ndarray
    time_dtype = np.float64
    attrs: dict
    file_period: float | None = None
    source: str = "<sequence>"

    def where(self, i: int) -> str:
        return f"frame {i} (t={self.times[i]:g}) of {self.source}"

    def close(self) -> None:
        pass


@contextlib.contextmanager
def _binary_io():
    """Hold xarray's netCDF-C and HDF5 locks around a NetCDF/HDF5 read.

    The netCDF-C library is not thread-safe.  flowseq's readers serialise their
    own calls (``flowseq.io.netcdf_.NETCDF_LOCK``), but a frame prefetched in
    the background must not run either while the caller's thread uses xarray's
    netCDF4 backend (``xr.open_dataset``, ``to_netcdf``), which takes these
    locks (in this order).
    """
    try:
        from xarray.backends.locks import HDF5_LOCK, NETCDFC_LOCK
    except ImportError:  # pragma: no cover - an xarray without them
        yield
        return
    with NETCDFC_LOCK, HDF5_LOCK:
        yield


def _contiguous(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {}
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        a.flags.writeable = False
        out[name] = a
    return out


def _ds_variables(ds: xr.Dataset) -> dict[str, tuple[int, np.dtype, str | None]]:
    out = {}
    for name, v in ds.data_vars.items():
        if not set(("x", "y", "z")) <= set(v.dims):
            continue
        ncomp = 3 if v.dims and v.dims[-1] == "component" else 1
        out[name] = (ncomp, np.dtype(v.dtype), v.attrs.get("units"))
    return out


def _check_frame_values(arrays: Mapping[str, np.ndarray], where: str) -> None:
    """Every value finite and the density never negative: a frame is checked once, when it is loaded."""
    for name, arr in arrays.items():
        with np.errstate(all="ignore"):
            total = arr.sum()
        if not np.isfinite(total):
            bad = np.argwhere(~np.isfinite(arr))
            if bad.size:
                cell = tuple(int(v) for v in bad[0][:3])
                raise SequenceError(f"{where}: {name} has a non-finite value in cell {cell}; fill it in the frame file")
        if name == DENSITY and arr.size and float(arr.min()) < 0:
            cell = tuple(int(v) for v in np.unravel_index(int(np.argmin(arr)), arr.shape)[:3])
            raise SequenceError(
                f"{where}: {DENSITY} is negative ({float(arr.min()):g}) in cell {cell}; a density must be >= 0"
            )


class _MemoryStore(_Store):
    """Frames of an in-memory dataset with a ``time`` dimension."""

    def __init__(self, ds: xr.Dataset, source: str = "<dataset>"):
        if "time" not in ds.dims:
            raise FieldError("the dataset has no 'time' dimension; a sequence needs one frame per time")
        self._ds = ds.transpose("time", "x", "y", "z", ...)
        self.times = np.asarray(ds["time"].values, dtype=np.float64)
        self.time_dtype = np.dtype(ds["time"].dtype)
        self.grid = Grid.from_dataset(ds)
        self.variables = _ds_variables(self._ds)
        self.attrs = {k: v for k, v in ds.attrs.items() if not k.startswith("grid_")}
        p = ds.attrs.get("period")
        self.file_period = None if p is None else float(np.asarray(p).ravel()[0])
        self.source = source

    def load(self, i: int) -> dict[str, np.ndarray]:
        return _contiguous({n: self._ds[n].isel(time=i).values for n in self.variables})


class _MultiTimeStore(_Store):
    """Frames of one NetCDF/HDF5 file with a ``time`` dimension."""

    def __init__(self, path: Path, window=None, halo: int = 1, grid=None):
        from .io._frames import open_frames

        self.source = str(path)
        self._src = open_frames(path, window=window, halo=halo)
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
        p = self.attrs.get("period")
        self.file_period = None if p is None else float(np.asarray(p).ravel()[0])

    def load(self, i: int) -> dict[str, np.ndarray]:
        with _binary_io():
            arrays = self._src.read_frame(i, list(self.variables))
        return _contiguous(arrays)

    def close(self) -> None:
        self._src.close()


class _ListStore(_Store):
    """Frames listed in a sequence file, one file (or a U and a rho file) each."""

    def __init__(self, index, *, grid=None, region=None, binsize=None, interpolate=False, regular_mesh=True,
                 window=None, halo=1):
        from .io import file_kind, resolve_grid

        self.index = index
        self.source = str(index.path)
        self.times = np.array(index.times, dtype=np.float64)
        self.file_period = index.period
        self.attrs = {}
        self._interpolate = bool(interpolate) or not regular_mesh
        self._regular_mesh = bool(regular_mesh)
        self._window = window
        self._halo = halo
        self._text_grid = resolve_grid(grid, region, binsize)
        self._grid: Grid | None = None
        self._grid_lock = threading.Lock()
        first = index.entries[0]
        self._binary = file_kind(first.u_path) in ("netcdf", "hdf5")
        if self._binary:
            from .io._frames import open_frames

            src = open_frames(first.u_path, window=window, halo=halo)
            try:
                self._grid = src.grid
                self.variables = dict(src.variables)
                if src.times is not None and len(src.times) != 1:
                    raise SequenceError(
                        f"{index.where(0)}: frame file {first.u_path} holds {len(src.times)} times; a frame "
                        "of a sequence file is one snapshot (a file with a time dimension is a sequence itself: "
                        "open it directly)"
                    )
            finally:
                src.close()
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

    @staticmethod
    def _text_variables(path: Path) -> dict:
        from .io.text import read_header

        return {name: (int(ncomp), np.dtype(np.float64), None) for name, ncomp in read_header(path)}

    def check_headers(self) -> None:
        """Read the header of every frame file now; a frame on another grid (binary
        frames) or with other variables is an error naming it."""
        from .io import file_kind
        from .io._frames import open_frames

        ref_vars = {n for n in self.variables if n != DENSITY or self.index.entries[0].rho_path is None}
        for i, e in enumerate(self.index.entries):
            if file_kind(e.u_path) in ("netcdf", "hdf5"):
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
        from .window import parse_window, window_slices

        lo, hi = parse_window(self._window)
        return window_slices(grid, lo, hi, self._halo)[0]

    @property
    def grid(self) -> Grid:
        if self._grid is None:  # text frames on an inferred grid: read frame 0
            with self._grid_lock:
                if self._grid is None:
                    self._grid, arrays = self._read(0)
                    self._first = arrays
        return self._grid

    def _entry_is_binary(self, i: int) -> bool:
        from .io import file_kind

        return file_kind(self.index.entries[i].u_path) in ("netcdf", "hdf5")

    def _read(self, i: int) -> tuple[Grid, dict]:
        if self._entry_is_binary(i):
            with _binary_io():
                return self._read_entry(i)
        return self._read_entry(i)

    def _read_entry(self, i: int) -> tuple[Grid, dict]:
        from .io import read_field

        e = self.index.entries[i]
        if self._entry_is_binary(i):
            from .io import file_kind
            from .io._frames import open_frames

            src = open_frames(e.u_path, window=self._window, halo=self._halo)
            try:
                g = src.grid
                if src.times is not None and len(src.times) != 1:
                    raise SequenceError(
                        f"{self.index.where(i)}: frame file {e.u_path} holds {len(src.times)} times; "
                        "a frame of a sequence file is one snapshot"
                    )
                arrays = dict(src.read_frame(0))
            finally:
                src.close()
            if e.rho_path is not None:
                if file_kind(e.rho_path) in ("netcdf", "hdf5"):
                    rsrc = open_frames(e.rho_path, window=self._window, halo=self._halo)
                    try:
                        if not rsrc.grid.isclose(g):
                            raise SequenceError(
                                f"{self.index.where(i)}: density file {e.rho_path} is on the grid {rsrc.grid}, "
                                f"the velocity file on {g}"
                            )
                        rho = rsrc.read_frame(0)
                    finally:
                        rsrc.close()
                    if DENSITY not in rho:
                        raise SequenceError(f"{self.index.where(i)}: density file {e.rho_path} has no {DENSITY!r}")
                    arrays[DENSITY] = rho[DENSITY]
                else:
                    ds = read_field(e.u_path, rho_file=e.rho_path, interpolate=self._interpolate,
                                    window=self._window, halo=self._halo)
                    g = Grid.from_dataset(ds)
                    arrays = {n: ds[n].values for n in _ds_variables(ds)}
        else:
            # a text frame among binary ones goes onto the grid of frame 0 unless a grid was given
            text_grid = self._text_grid if self._text_grid is not None else (self._grid if self._binary else None)
            ds = read_field(e.u_path, grid=text_grid, interpolate=self._interpolate, rho_file=e.rho_path,
                            regular_mesh=self._regular_mesh, window=self._window, halo=self._halo)
            g = Grid.from_dataset(ds)
            arrays = {n: ds[n].values for n in _ds_variables(ds)}
        return g, _contiguous(arrays)

    def load(self, i: int) -> dict[str, np.ndarray]:
        if i == 0 and getattr(self, "_first", None) is not None:
            arrays, self._first = self._first, None
            return arrays
        g, arrays = self._read(i)
        ref = self.grid
        if not g.isclose(ref):
            e = self.index.entries[i]
            raise SequenceError(
                f"{self.index.where(i)}: frame {i} (t={e.time:g}, {e.u_path}) is on the grid {g}, but the "
                f"sequence is on {ref} (frame 0); all frames of a sequence must share one grid"
            )
        missing = [n for n in self.variables if n not in arrays]
        if missing:
            e = self.index.entries[i]
            raise SequenceError(
                f"{self.index.where(i)}: frame {i} ({e.u_path}) has no {', '.join(missing)}, which frame 0 has; "
                "all frames of a sequence must hold the same variables"
            )
        return {n: arrays[n] for n in self.variables}

    def where(self, i: int) -> str:
        e = self.index.entries[i]
        return f"frame {i} (t={e.time:g}, {e.u_path}, {self.index.where(i)})"


# ---------------------------------------------------------------------------
# lazy xarray view
# ---------------------------------------------------------------------------
class _SequenceArray(BackendArray):
    """One variable of a sequence as a lazily indexed ``(time, x, y, z[, component])`` array."""

    def __init__(self, seq: FlowSequence, name: str, shape: tuple[int, ...], dtype):
        self._seq = seq
        self.name = name
        self.shape = shape
        self.dtype = np.dtype(dtype)

    def __getitem__(self, key: indexing.ExplicitIndexer):
        return indexing.explicit_indexing_adapter(key, self.shape, indexing.IndexingSupport.OUTER, self._getitem)

    def _getitem(self, key: tuple) -> np.ndarray:
        tkey, rest = key[0], key[1:]
        n = self.shape[0]
        scalar_time = isinstance(tkey, (int, np.integer))
        if scalar_time:
            frames = [int(tkey) % n if tkey < 0 else int(tkey)]
        elif isinstance(tkey, slice):
            frames = list(range(n))[tkey]
        else:
            frames = [int(i) for i in np.asarray(tkey).ravel()]
        parts = []
        for i in frames:
            arr = self._seq._cache.get(i)[self.name]
            parts.append(_outer_index(arr, rest))
        if scalar_time:
            return np.array(parts[0])
        if not parts:
            probe = _outer_index(np.empty(self.shape[1:], dtype=self.dtype), rest)
            return np.empty((0,) + probe.shape, dtype=self.dtype)
        return np.stack(parts)


def _outer_index(arr: np.ndarray, key: tuple) -> np.ndarray:
    """Apply an outer-indexing key (ints, slices, 1-D int arrays) axis by axis."""
    out = arr
    axis = 0
    for k in key:
        if isinstance(k, (int, np.integer)):
            out = out[(slice(None),) * axis + (int(k),)]
        else:
            out = out[(slice(None),) * axis + (k,)]
            axis += 1
    return out


# ---------------------------------------------------------------------------
# the sequence
# ---------------------------------------------------------------------------
class FlowSequence:
    """A transient flow: frames at increasing times, blended in time on demand.

    Build one with :func:`open_sequence` (files) or :func:`sequence_from_dataset`
    (an in-memory dataset with a ``time`` dimension).

    Attributes
    ----------
    times : ndarray of float64
        Frame times [time].
    period : float or None
        The period of a periodic sequence, ``None`` otherwise.
    stats : CacheStats
        Frame loads, cache hits, prefetches (``stats.loads`` counts frames read).
    """

    is_transient = True

    def __init__(
        self,
        store: _Store,
        *,
        periodic: bool = False,
        period: float | None = None,
        extrapolation: Extrapolation = "error",
        time_interpolation: TimeInterpolation = "linear",
        cache_frames: int | None = None,
        prefetch: bool = True,
        check_periodic: bool | float = False,
        blend: Blend = "auto",
    ):
        if not isinstance(periodic, (bool, np.bool_)):
            raise FlowseqError(f"periodic must be True or False, got {periodic!r}")
        check_option("extrapolation", extrapolation, Extrapolation)
        check_option("time_interpolation", time_interpolation, TimeInterpolation)
        self.blend = check_option("blend", blend, Blend)
        self._store = store
        self.periodic = bool(periodic)
        self.time_interpolation = time_interpolation
        self.extrapolation = extrapolation
        times = store.times
        self.period = resolve_period(times, self.periodic, period, store.file_period, store.source)
        self.file_period = store.file_period
        range_tol = 0.0
        if np.dtype(store.time_dtype).itemsize < 8 or np.all(times.astype(np.float32) == times):
            # times stored as float32 (or exactly representable so): a time given in
            # float64 may lie a float32 rounding beyond the last frame; not out of range
            range_tol = 4 * _F32_EPS * float(np.max(np.abs(times)))
        self._axis = TimeAxis(times, self.period, extrapolation=extrapolation, method=time_interpolation,
                              range_tol=range_tol)
        need = FRAMES_PER_BLEND[time_interpolation]
        if cache_frames is None:
            cache_frames = need + 1
        if not isinstance(cache_frames, (int, np.integer)) or isinstance(cache_frames, bool) or cache_frames < min(
            need, len(times)
        ):
            raise FlowseqError(
                f"cache_frames={cache_frames!r} cannot hold the {need} frames a {time_interpolation} blend needs; "
                f"use a whole number >= {need} (default {need + 1}: one more for the prefetch)"
            )
        self._cache = FrameCache(self._load, int(cache_frames), prefetch=prefetch)
        self._last_time: float | None = None
        self._memo_lock = threading.Lock()
        self._rho_memo: tuple | None = None
        self._grid_memo: tuple | None = None
        self._dataset: xr.Dataset | None = None
        if check_periodic is not False and check_periodic is not None:
            tol = CHECK_PERIODIC_RTOL if check_periodic is True else float(check_periodic)
            self.check_periodic(tol)

    # -- basic properties ----------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        return self._axis.times

    @property
    def grid(self) -> Grid:
        return self._store.grid

    @property
    def variables(self) -> tuple[str, ...]:
        """Names of the field variables each frame holds."""
        return tuple(self._store.variables)

    @property
    def stats(self):
        return self._cache.stats

    @property
    def cache_frames(self) -> int:
        return self._cache.capacity

    @property
    def source(self) -> str:
        return self._store.source

    def __len__(self) -> int:
        return int(self.times.size)

    def __repr__(self) -> str:
        return f"<FlowSequence {self.source}: {self._axis.describe()}, {self.time_interpolation}>"

    def _load(self, i: int) -> dict[str, np.ndarray]:
        arrays = self._store.load(i)
        _check_frame_values(arrays, f"{self.source}: frame {i} (t={self.times[i]:g})")
        return arrays

    # -- frames ----------------------------------------------------------------
    def _check_index(self, i) -> int:
        n = len(self)
        try:
            j = int(i)
        except (TypeError, ValueError):
            raise FlowseqError(f"frame index must be a whole number, got {i!r}") from None
        if j != i or not -n <= j < n:
            raise FlowseqError(f"frame index {i!r} is out of range; the sequence has {n} frames (0 to {n - 1})")
        return j % n

    def frame_arrays(self, i: int) -> dict[str, np.ndarray]:
        """The read-only arrays of frame ``i`` (loaded through the cache)."""
        return self._cache.get(self._check_index(i))

    def frame(self, i: int) -> xr.Dataset:
        """Frame ``i`` as a field dataset (with a scalar ``time`` coordinate)."""
        j = self._check_index(i)
        ds = self._make_dataset(self._cache.get(j))
        return ds.assign_coords(time=float(self.times[j]))

    def _make_dataset(self, arrays: Mapping[str, np.ndarray]) -> xr.Dataset:
        units = {n: v[2] for n, v in self._store.variables.items() if v[2]}
        ds = make_field(self.grid, dict(arrays), attrs=self._store.attrs, units=units)
        return ds

    # -- time blending -----------------------------------------------------------
    def terms(self, time) -> list[tuple[int, float]]:
        """``[(frame, weight), ...]`` of the blend at ``time`` (no frame is loaded)."""
        return self._axis.terms(time)

    def frames_at(
        self, time, names: Iterable[str] | None = None, *, npoints: int | None = None
    ) -> list[tuple[float, dict[str, np.ndarray]]]:
        """The weighted frames whose sum is the field at ``time`` (the field-source protocol).

        Parameters
        ----------
        time : float
            Simulation time [time]; ``None`` is an error (a sequence needs one).
        names : iterable of str, optional
            Variables wanted (default: all).
        npoints : int, optional
            How many points (particles) the caller will sample; with
            ``blend="auto"`` it decides where the frames are blended.

        Returns
        -------
        list of (weight, dict)
            1 term at a frame time, 2 for the linear blend, up to 4 for the
            cubic one; each dict maps a name to a read-only C-contiguous
            ``(nx, ny, nz)`` or ``(nx, ny, nz, 3)`` array.  The weights sum to 1.

        Notes
        -----
        With ``time_interpolation="cubic"`` the density ``rho_fluid`` is blended
        *linearly* between the two bracketing frames (so it stays within
        their range and never turns negative): every term then carries the
        same pre-blended density array, whose weighted sum is that array.

        With ``blend="grid"`` the frames are blended here, once per time, on
        the whole grid (one pass) and a single term ``(1.0, arrays)`` is
        returned: cheaper than blending 2-4 frames per particle in the kernel
        when there are more particles than about a tenth of the cells, at the
        cost of one more frame of memory.  ``blend="auto"`` (default) does so
        when ``npoints >= 0.1 * ncells`` and hands over the frames otherwise
        (also when ``npoints`` is not given).
        """
        names = self._names(names)
        terms = self._axis.terms(time)
        frames = self._cache.get_many(f for f, _ in terms)
        self._prefetch_next(float(time), terms)
        if len(terms) > 1 and (
            self.blend == "grid"
            or (self.blend == "auto" and npoints is not None
                and npoints >= AUTO_GRID_POINTS_PER_CELL * self.grid.ncells)
        ):
            return [(1.0, self._grid_blend(time, terms, frames, names))]
        out = [(w, {n: frames[f][n] for n in names}) for f, w in terms]
        if self.time_interpolation == "cubic" and DENSITY in names and len(terms) > 1:
            rho = self._linear_rho(time)
            for _, d in out:
                d[DENSITY] = rho
        return out

    def _grid_blend(self, time, terms, frames, names) -> dict[str, np.ndarray]:
        """The blended arrays at ``time`` (``blend="grid"``), kept for repeated calls at one time."""
        key = (tuple(terms), tuple(names))
        with self._memo_lock:
            if self._grid_memo is not None and self._grid_memo[0] == key:
                return dict(self._grid_memo[1])
        out = {}
        for n in names:
            if n == DENSITY and self.time_interpolation == "cubic":
                out[n] = self._linear_rho(time)
            else:
                a = blend_arrays([(w, frames[f][n]) for f, w in terms])
                a.flags.writeable = False
                out[n] = a
        with self._memo_lock:
            self._grid_memo = (key, out)
        return dict(out)

    def _names(self, names) -> list[str]:
        avail = self._store.variables
        if names is None:
            return list(avail)
        names = [names] if isinstance(names, str) else list(names)
        missing = [n for n in names if n not in avail]
        if missing:
            raise FieldError(
                f"the sequence {self.source} has no variable {', '.join(map(repr, missing))}; "
                f"it has {', '.join(map(repr, avail)) or 'none'}"
            )
        return names

    def _linear_rho(self, time) -> np.ndarray:
        lin = self._axis.terms(time, method="linear")
        key = tuple(lin)
        with self._memo_lock:
            if self._rho_memo is not None and self._rho_memo[0] == key:
                return self._rho_memo[1]
        frames = self._cache.get_many(f for f, _ in lin)
        rho = blend_arrays([(w, frames[f][DENSITY]) for f, w in lin])
        rho.flags.writeable = False
        with self._memo_lock:
            self._rho_memo = (key, rho)
        return rho

    def _prefetch_next(self, t: float, terms) -> None:
        if not self._cache.prefetch_enabled:
            return
        last = self._last_time
        self._last_time = t
        backward = last is not None and t < last
        lo, hi = self._axis.neighbours(t)
        frame = self._axis.frame_of_node(lo - 1 if backward else hi + 1)
        if frame is not None:
            self._cache.prefetch(frame, keep=[f for f, _ in terms])

    def at(self, time) -> xr.Dataset:
        """The field at ``time``, blended from its frames (a new in-memory dataset, float64).

        See :meth:`frames_at` for the density under cubic blending.
        """
        terms = self.frames_at(time)
        t = float(time)
        if len(terms) == 1:
            arrays = {n: np.array(a, dtype=np.float64) for n, a in terms[0][1].items()}
        else:
            arrays = {n: blend_arrays([(w, d[n]) for w, d in terms]) for n in terms[0][1]}
        ds = self._make_dataset(arrays)
        return ds.assign_coords(time=t)

    # -- checks ------------------------------------------------------------------
    def check_periodic(self, rtol: float = CHECK_PERIODIC_RTOL) -> float | None:
        """Warn when the last frame, closing the default period, differs from the first.

        Returns the largest difference relative to the first frame's largest
        magnitude (``None`` when there is nothing to compare).  Loads frames 0
        and ``n-1``.
        """
        if self.period is None or self._axis.closing != "last":
            return None
        first = self._cache.get(0)
        last = self._cache.get(len(self) - 1)
        worst, where = 0.0, None
        for n in first:
            a = np.asarray(first[n], dtype=np.float64)
            b = np.asarray(last[n], dtype=np.float64)
            scale = float(np.max(np.abs(a))) or 1.0
            d = float(np.max(np.abs(b - a))) / scale
            if d > worst:
                worst, where = d, n
        if worst > rtol:
            warnings.warn(
                f"{self.source}: periodic with the default period t_last - t_0 = {self.period:g}, the last frame "
                f"should be the same state as the first, but {where} differs by {worst:.3g} (relative; tolerance "
                f"{rtol:g}); pass period=<T> if the last frame is not a repeat of the first",
                FlowseqWarning,
                stacklevel=3,
            )
        return worst

    # -- xarray ------------------------------------------------------------------
    @property
    def dataset(self) -> xr.Dataset:
        """A lazy ``xr.Dataset`` with a ``time`` dimension; indexing one time loads one frame."""
        if self._dataset is None:
            self._dataset = self._build_dataset()
        return self._dataset

    def _build_dataset(self) -> xr.Dataset:
        grid = self.grid
        x, y, z = grid.centers()
        n = len(self)
        data_vars = {}
        for name, (ncomp, dtype, units) in self._store.variables.items():
            shape = (n,) + grid.shape + ((3,) if ncomp == 3 else ())
            dims = ("time", "x", "y", "z") + (("component",) if ncomp == 3 else ())
            arr = indexing.LazilyIndexedArray(_SequenceArray(self, name, shape, dtype))
            attrs = {}
            if name == VELOCITY:
                attrs["long_name"] = "fluid velocity"
            elif name == DENSITY:
                attrs["long_name"] = "fluid density"
            if units:
                attrs["units"] = units
            data_vars[name] = xr.Variable(dims, arr, attrs)
        coords = {
            "time": ("time", self.times.copy(), {"long_name": "time", "axis": "T"}),
            "x": ("x", x, {"long_name": "cell centre x", "axis": "X"}),
            "y": ("y", y, {"long_name": "cell centre y", "axis": "Y"}),
            "z": ("z", z, {"long_name": "cell centre z", "axis": "Z"}),
        }
        if any(v[0] == 3 for v in self._store.variables.values()):
            coords["component"] = ("component", np.array(COMPONENTS))
        ds = xr.Dataset(data_vars, coords=coords, attrs=dict(self._store.attrs))
        ds.attrs.update(grid.to_attrs())
        for key, val in self._period_attrs().items():
            ds.attrs[key] = val
        ds.attrs["source"] = self.source
        ds.set_close(self.close)
        return ds

    def _period_attrs(self) -> dict:
        out = {}
        p = self.period if self.period is not None else self.file_period
        if p is not None:
            out["period"] = float(p)
        if self.period is not None:
            out["is_periodic_in_time"] = 1
        return out

    # -- info --------------------------------------------------------------------
    def bytes_per_frame(self) -> int:
        """Bytes one frame takes in memory."""
        ncells = self.grid.ncells
        return int(sum(ncells * ncomp * np.dtype(dt).itemsize for ncomp, dt, _ in self._store.variables.values()))

    def _float64_bytes(self) -> int:
        return int(sum(self.grid.ncells * ncomp * 8 for ncomp, _, _ in self._store.variables.values()))

    def describe(self) -> dict:
        """What ``flowseq info`` shows: times, period, grid, variables, memory."""
        t = self.times
        per = self.bytes_per_frame()
        return {
            "source": self.source,
            "frames": len(self),
            "times": t.copy(),
            "t_start": float(t[0]),
            "t_end": float(t[-1]),
            "min_step": float(np.diff(t).min()) if len(t) > 1 else None,
            "max_step": float(np.diff(t).max()) if len(t) > 1 else None,
            "periodic": self.period is not None,
            "period": self.period,
            "file_period": self.file_period,
            "closing_frame": self._axis.closing,
            "extrapolation": self.extrapolation,
            "time_interpolation": self.time_interpolation,
            "grid": self.grid,
            "grid_description": self.grid.describe(),
            "variables": {n: {"components": c, "dtype": str(np.dtype(d)), "units": u}
                          for n, (c, d, u) in self._store.variables.items()},
            "bytes_per_frame": per,
            "cache_frames": self.cache_frames,
            "blend": self.blend,
            "memory_bound_bytes": per * self.cache_frames + (self._float64_bytes() if self.blend != "kernel" else 0),
            "summary": self._axis.describe(),
        }

    info = describe

    # -- life cycle ----------------------------------------------------------------
    def close(self) -> None:
        """Stop the prefetch thread, drop the cached frames, close open files."""
        self._cache.close()
        self._store.close()

    def __enter__(self) -> FlowSequence:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# opening
# ---------------------------------------------------------------------------
def open_sequence(
    path: str | os.PathLike,
    *,
    periodic: bool = False,
    period: float | None = None,
    extrapolation: Extrapolation = "error",
    time_interpolation: TimeInterpolation = "linear",
    grid: Grid | Literal["infer"] | None = None,
    region=None,
    binsize=None,
    interpolate: bool = False,
    regular_mesh: bool = True,
    cache_frames: int | None = None,
    prefetch: bool = True,
    window=None,
    halo: int = 1,
    check_periodic: bool | float = False,
    blend: Blend = "auto",
    check_headers: bool = False,
) -> FlowSequence:
    """Open a transient sequence lazily (SPEC §4).

    Parameters
    ----------
    path : path
        A sequence file (``<time> <U-file> [<rho-file>]`` per line, optional
        ``period <T>``), or a NetCDF/HDF5 file with a ``time`` dimension.
    periodic : bool
        The flow repeats in time (``is_periodic_in_time``).
    period : float, optional
        Period [time]; default: the sequence file's ``period`` line (or the
        file's ``period`` attribute), else ``t_last - t_0``.  Longer than
        ``t_last - t_0`` adds a virtual closing frame (last blends into first).
    extrapolation : {"error", "hold"}
        Non-periodic: a time outside the frames raises, or uses the nearest end frame.
    time_interpolation : {"linear", "cubic"}
        Linear blend of the two bracketing frames, or a cubic through four.
    grid, region, binsize, interpolate, regular_mesh :
        Text frames: the grid their points go to (``grid=Grid``, ``"infer"``,
        or ``region`` + ``binsize``) and the reader's modes (see
        :func:`flowseq.read_field`).
    cache_frames : int, optional
        Frames held in memory at most (default 3 linear, 5 cubic: one blend
        plus a prefetch).
    prefetch : bool
        Load the next frame in the background while time moves.
    window : (lo, hi), optional
        Read only the cells covering this box plus ``halo`` cells.
    check_periodic : bool or float
        Periodic with the default period: warn (``FlowseqWarning``) when the
        last frame differs from the first by more than this relative
        tolerance (``True``: 1e-6).  Loads those two frames.
    blend : {"auto", "kernel", "grid"}
        Where frames are blended for ``DragForce``/``frames_at``: per
        particle in the fused kernel (2 or 4 frames handed over), or once
        per time over the whole grid, handing over one frame (faster with
        many particles, notably for the cubic; one more frame of memory).
        ``"auto"`` (default) picks the grid when the caller passes
        ``npoints`` >= a tenth of the cells, else the kernel.
    check_headers : bool
        Sequence file: read the header of every frame file at opening, so that
        a frame on another grid (NetCDF/HDF5) or without a variable of frame 0
        is reported now rather than when it is first loaded.  Costs one header
        read per frame (about a millisecond each).

    Returns
    -------
    FlowSequence
        Nothing is loaded yet (except for text frames on ``grid="infer"``,
        whose grid is read from frame 0 when first asked for).
    """
    from .io import file_kind
    from .seqfile import read_sequence_file

    check_option("extrapolation", extrapolation, Extrapolation)
    check_option("time_interpolation", time_interpolation, TimeInterpolation)
    p = Path(path)
    if not p.exists():
        raise SequenceError(f"{p}: no such sequence file")
    if p.is_dir():
        raise SequenceError(f"{p} is a folder; give the sequence file (or a NetCDF/HDF5 file with a time dimension)")
    if file_kind(p) in ("netcdf", "hdf5"):
        if region is not None or binsize is not None:
            raise FlowseqError(f"{p} carries its own grid; region= and binsize= are for text frames")
        store: _Store = _MultiTimeStore(p, window=window, halo=halo, grid=grid)
    else:
        index = read_sequence_file(p)
        store = _ListStore(index, grid=grid, region=region, binsize=binsize, interpolate=interpolate,
                           regular_mesh=regular_mesh, window=window, halo=halo)
        if check_headers:
            store.check_headers()
    try:
        seq = FlowSequence(store, periodic=periodic, period=period, extrapolation=extrapolation,
                           time_interpolation=time_interpolation, cache_frames=cache_frames, prefetch=prefetch,
                           check_periodic=check_periodic, blend=blend)
    except BaseException:
        store.close()
        raise
    return seq


def sequence_from_dataset(
    ds: xr.Dataset,
    *,
    periodic: bool = False,
    period: float | None = None,
    extrapolation: Extrapolation = "error",
    time_interpolation: TimeInterpolation = "linear",
    cache_frames: int | None = None,
    prefetch: bool = True,
    check_periodic: bool | float = False,
    blend: Blend = "auto",
) -> FlowSequence:
    """A :class:`FlowSequence` over an in-memory (or dask/lazy) dataset with a ``time`` dimension.

    Same options as :func:`open_sequence`; a ``period`` attribute of ``ds``
    plays the part of the sequence file's ``period`` line.
    """
    seq = FlowSequence(_MemoryStore(ds), periodic=periodic, period=period, extrapolation=extrapolation,
                       time_interpolation=time_interpolation, cache_frames=cache_frames, prefetch=prefetch,
                       check_periodic=check_periodic, blend=blend)
    return seq


# ---------------------------------------------------------------------------
# conversion
# ---------------------------------------------------------------------------
def convert_sequence(
    seq: FlowSequence,
    out_path: str | os.PathLike,
    *,
    force: bool = False,
    dtype=None,
    progress: bool = True,
) -> Path:
    """Write a whole sequence to one NetCDF (``.nc``) or HDF5 (``.h5``) file with a ``time`` dimension.

    Frames are read and written one at a time (the next one prefetched), so
    memory stays at a few frames whatever the length; the file is written
    beside the target and renamed into place (refused if it exists, unless
    ``force``).  The period (if any) is kept in the ``period`` attribute.

    Parameters
    ----------
    seq : FlowSequence
    out_path : path
        ``.nc`` or ``.h5``.
    dtype : {"float32", "float64"}, optional
        Storage type; default float64 unless every variable is stored as float32.
    progress : bool
        Show a tqdm progress bar.
    """
    from .io._frames import open_frame_writer

    out_path = Path(out_path)
    variables = dict(seq._store.variables)
    if dtype is None:
        dtype = "float32" if all(np.dtype(v[1]) == np.float32 for v in variables.values()) else "float64"
    attrs = dict(seq._store.attrs)
    attrs.update(seq._period_attrs())
    n = len(seq)
    cache = seq._cache
    writer = open_frame_writer(
        out_path,
        seq.grid,
        {name: int(v[0]) for name, v in variables.items()},
        nframes=n,
        attrs=attrs,
        dtype=dtype,
        force=force,
        units={name: v[2] for name, v in variables.items() if v[2]},
    )
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n, desc=f"writing {out_path.name}", unit="frame")
    try:
        with writer:
            for i in range(n):
                arrays = cache.get(i)
                if i + 1 < n:
                    cache.prefetch(i + 1, keep=[i])
                writer.write(float(seq.times[i]), arrays)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out_path

