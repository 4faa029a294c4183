"""The transient sequence: :class:`FlowSequence`, frames at increasing times blended in time on demand.

A :class:`FlowSequence` holds a frame store (:mod:`flowseq.sequence.stores`:
where the frames come from), a :class:`~flowseq.time_interp.TimeAxis` (which
frames, with which weights, make the field at a time) and a small
:class:`~flowseq.frame_cache.FrameCache` (the frames of one blend plus one
prefetched).  It is a *field source* (:class:`flowseq.source.FieldSource`):
``.grid``, ``.variables``, ``.is_transient``, ``.times`` and
``.frames_at(time, names, *, npoints)``.

A sequence pickles itself as the opener and the arguments it was opened with
(:meth:`FlowSequence.__reduce__`): unpickled, in this process or another, it
is the same sequence opened afresh (its own cache, nothing loaded), checked
to have the same times, period, variables and grid.
"""

from __future__ import annotations

import functools
import threading
import warnings
import weakref
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Literal

import numpy as np
import xarray as xr

from ..errors import FieldError, FlowseqError, FlowseqWarning, SequenceError, reopening
from ..field import DENSITY, make_field
from ..frame_cache import FrameCache
from ..grid import Grid
from ..source import check_values
from ..time_interp import (
    Extrapolation,
    TimeAxis,
    TimeInterpolation,
    blend_arrays,
    check_option,
    resolve_period,
)
from .lazy import lazy_dataset
from .stores import Store

if TYPE_CHECKING:
    from ..frame_cache import CacheStats

__all__ = [
    "FlowSequence",
    "Blend",
    "OpenedWith",
    "AUTO_GRID_POINTS_PER_CELL",
    "FRAMES_PER_BLEND",
    "CHECK_PERIODIC_RTOL",
]

#: where frames are blended: in the drag kernel (per particle), once per time on
#: the grid, or chosen per call from the number of points (``frames_at(npoints=)``)
Blend = Literal["auto", "kernel", "grid"]

#: ``blend="auto"`` blends on the grid when a call has at least this many points per cell
AUTO_GRID_POINTS_PER_CELL = 0.1

#: frames a blend needs, per method; the default cache holds one more (the prefetch)
FRAMES_PER_BLEND = {"linear": 2, "cubic": 4}

#: default relative tolerance of ``check_periodic``
CHECK_PERIODIC_RTOL = 1e-6

#: ``(opener, args, keywords)``: how a sequence was opened, so that ``opener(*args, **keywords)`` opens it again
OpenedWith = tuple[Callable[..., "FlowSequence"], tuple, dict]

_F32_EPS = float(np.finfo(np.float32).eps)


def _load_checked(store: Store, axis: TimeAxis, i: int) -> dict[str, np.ndarray]:
    """Frame ``i`` of ``store``, its values checked (finite, density >= 0)."""
    arrays = store.load(i)
    check_values(arrays, f"{store.source}: frame {i} (t={axis.times[i]:g})", error=SequenceError)
    return arrays


def _close_parts(cache: FrameCache, store: Store) -> None:
    """Stop the prefetch thread, drop the cached frames, close the store's files."""
    cache.close()
    store.close()


class _Frames:
    """The frames behind a sequence's lazy dataset: its cache's frames, and what ``ds.close()`` closes.

    Not the sequence itself, which it would keep in a cycle (the sequence
    holds its dataset): its cache and store, and a weak reference to it.
    Pickled as the sequence (for dask workers): as the live sequence when
    there is one (checked as it is then, and the same unpickled sequence when
    pickled with it), else as it was when the dataset was made (the xarray
    engine keeps the dataset and drops the sequence).
    """

    def __init__(self, seq: FlowSequence) -> None:
        self._cache, self._store = seq._cache, seq._store
        self._seq = weakref.ref(seq)
        self._reduced = seq._reduced()

    def get(self, i: int):
        return self._cache.get(i)

    def close(self) -> None:
        _close_parts(self._cache, self._store)

    def __reduce__(self):
        if self._reduced is None:
            raise SequenceError(
                "cannot pickle the dataset of a sequence built from a frame store directly: nothing records how "
                "to open it again; open it with flowseq.open_sequence or flowseq.sequence.sequence_from_dataset"
            )
        seq = self._seq()
        return (_Frames, (seq,)) if seq is not None else (_frames_of, self._reduced)


def _frames_of(reopen: Callable[..., FlowSequence], args: tuple) -> _Frames:
    """Unpickle the :class:`_Frames` of a sequence no longer there: the sequence reopened (:func:`_reopen`)."""
    return _Frames(reopen(*args))


class FlowSequence:
    """A transient flow: frames at increasing times, blended in time on demand.

    Build one with :func:`open_sequence` (files) or :func:`sequence_from_dataset`
    (an in-memory dataset with a ``time`` dimension).

    Parameters
    ----------
    store : Store
        Where the frames come from (:mod:`flowseq.sequence.stores`).
    periodic, period, extrapolation, time_interpolation, cache_frames, prefetch, check_periodic, blend :
        As for :func:`open_sequence`.
    opened_with : (opener, args, keywords), optional
        How to open this sequence again: ``opener(*args, **keywords)``.  The
        openers pass it; it is what the sequence pickles as.  Without it the
        sequence cannot be pickled.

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
        store: Store,
        *,
        periodic: bool = False,
        period: float | None = None,
        extrapolation: Extrapolation = "error",
        time_interpolation: TimeInterpolation = "linear",
        cache_frames: int | None = None,
        prefetch: bool = True,
        check_periodic: bool | float = False,
        blend: Blend = "auto",
        opened_with: OpenedWith | None = None,
    ):
        if not isinstance(periodic, (bool, np.bool_)):
            raise FlowseqError(f"periodic must be True or False, got {periodic!r}")
        check_option("extrapolation", extrapolation, Extrapolation)
        check_option("time_interpolation", time_interpolation, TimeInterpolation)
        self.blend = check_option("blend", blend, Blend)
        self._store = store
        self._opened_with = opened_with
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
        self._axis = TimeAxis(
            times, self.period, extrapolation=extrapolation, method=time_interpolation, range_tol=range_tol
        )
        need = FRAMES_PER_BLEND[time_interpolation]
        if cache_frames is None:
            cache_frames = need + 1
        if (
            not isinstance(cache_frames, (int, np.integer))
            or isinstance(cache_frames, bool)
            or cache_frames < min(need, len(times))
        ):
            raise FlowseqError(
                f"cache_frames={cache_frames!r} cannot hold the {need} frames a {time_interpolation} blend needs; "
                f"use a whole number >= {need} (default {need + 1}: one more for the prefetch)"
            )
        # the loader holds the store and the times, not the sequence: a sequence in no reference
        # cycle is freed (and its file closed) as soon as its last user lets go, not at some later
        # collection (an HDF5 file opened again and again meanwhile crashed HDF5)
        self._cache = FrameCache(
            functools.partial(_load_checked, store, self._axis), int(cache_frames), prefetch=prefetch
        )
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
    def stats(self) -> CacheStats:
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
    def terms(self, time: float) -> list[tuple[int, float]]:
        """``[(frame, weight), ...]`` of the blend at ``time`` (no frame is loaded)."""
        return self._axis.terms(time)

    def frames_at(
        self,
        time: float | None,
        names: Iterable[str] | None = None,
        *,
        npoints: int | None = None,
        rates: bool = False,
    ) -> list[tuple[float, dict[str, np.ndarray]]] | list[tuple[float, float, dict[str, np.ndarray]]]:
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
        rates : bool
            Also give the weights of the time derivative: triples ``(weight,
            rate, arrays)`` from :meth:`~flowseq.time_interp.TimeAxis.rate_terms`
            (the frames are then never blended on the grid here).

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
        (also when ``npoints`` is not given).  ``ncells`` is the *whole*
        grid's (a window's parent's), so that a window and the whole field
        make the same choice for the same particles and agree bit for bit.
        """
        names = self._names(names)
        if rates:
            return self._rate_frames(time, names)
        terms = self._axis.terms(time)
        frames = self._cache.get_many(f for f, _ in terms)
        self._prefetch_next(float(time), terms)
        if len(terms) > 1 and (
            self.blend == "grid"
            or (
                self.blend == "auto"
                and npoints is not None
                and npoints >= AUTO_GRID_POINTS_PER_CELL * self.grid.root.ncells
            )
        ):
            return [(1.0, self._grid_blend(time, terms, frames, names))]
        out = [(w, {n: frames[f][n] for n in names}) for f, w in terms]
        if self.time_interpolation == "cubic" and DENSITY in names and len(terms) > 1:
            rho = self._linear_rho(time)
            for _, d in out:
                d[DENSITY] = rho
        return out

    def _rate_frames(self, time, names) -> list[tuple[float, float, dict[str, np.ndarray]]]:
        """``frames_at(..., rates=True)``: the frames with their weights and rates (cubic: density linear)."""
        terms = self._axis.rate_terms(time)
        frames = self._cache.get_many(f for f, _, _ in terms)
        self._prefetch_next(float(time), [(f, w) for f, w, _ in terms])
        out = [(w, r, {n: frames[f][n] for n in names}) for f, w, r in terms]
        if self.time_interpolation == "cubic" and DENSITY in names and len(terms) > 1:
            rho = self._linear_rho(time)
            for _, _, d in out:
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

    def at(self, time: float) -> xr.Dataset:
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
        frames = _Frames(self)
        ds = lazy_dataset(frames.get, self.grid, self.times, self._store.variables, self._store.attrs, frames.close)
        for key, val in self._period_attrs().items():
            ds.attrs[key] = val
        ds.attrs["source"] = self.source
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
            "variables": {
                n: {"components": c, "dtype": str(np.dtype(d)), "units": u}
                for n, (c, d, u) in self._store.variables.items()
            },
            "bytes_per_frame": per,
            "cache_frames": self.cache_frames,
            "blend": self.blend,
            "memory_bound_bytes": per * self.cache_frames + (self._float64_bytes() if self.blend != "kernel" else 0),
            "summary": self._axis.describe(),
        }

    info = describe

    # -- pickling --------------------------------------------------------------------
    def __reduce__(self):
        """Pickled as its opener and the arguments it was opened with (plus what to check on reopening).

        Unpickling opens the sequence afresh (its own frame cache and
        prefetch thread, no frame loaded), in this process or another, and
        checks that it has the same frame times, period, variables and grid
        (:class:`~flowseq.errors.SequenceError` if its files changed).  The
        files must be at the same absolute path where it is unpickled.
        """
        reduced = self._reduced()
        if reduced is None:
            raise SequenceError(
                f"cannot pickle {self!r}: it was built from a frame store directly, so nothing records how to "
                "open it again; open it with flowseq.open_sequence or flowseq.sequence.sequence_from_dataset"
            )
        return reduced

    def _reduced(self) -> tuple | None:
        """:meth:`__reduce__`'s value now; None for a sequence that cannot be pickled."""
        if self._opened_with is None:
            return None
        opener, args, keywords = self._opened_with
        expect = {
            "times": np.array(self.times),
            "period": self.period,
            "variables": self._variable_infos(),
            "grid": self._store.known_grid(),
        }
        return (_reopen, (opener, args, keywords, expect))

    def _variable_infos(self) -> dict[str, tuple]:
        """``name -> (ncomp, dtype, units)`` of the frames' variables, as the store says."""
        return {name: tuple(info) for name, info in self._store.variables.items()}

    def _difference(self, expect: Mapping) -> str | None:
        """How this sequence differs from ``expect`` (see :meth:`__reduce__`), ``None`` if it does not."""
        times = expect["times"]
        if self.times.shape != times.shape or not np.array_equal(self.times, times):
            return f"its {self.times.size} frame times differ from the {times.size} pickled"
        if self.period != expect["period"]:
            return f"its period {self.period!r} is not {expect['period']!r}"
        variables = expect["variables"]
        if isinstance(variables, dict):  # (name -> ncomp, dtype, units)
            if self._variable_infos() != variables:
                return f"its variables {self._variable_infos()} are not {variables}"
        elif self.variables != tuple(variables):  # (a pickle of before: the names alone)
            return f"its variables {self.variables} are not {tuple(variables)}"
        grid, known = expect["grid"], self._store.known_grid()
        if grid is not None and known is not None and not known.isclose(grid):
            return f"its grid {known} is not {grid}"
        return None

    # -- life cycle ----------------------------------------------------------------
    def close(self) -> None:
        """Stop the prefetch thread, drop the cached frames, close open files."""
        _close_parts(self._cache, self._store)

    def __enter__(self) -> FlowSequence:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _reopen(opener: Callable[..., FlowSequence], args: tuple, keywords: dict, expect: Mapping) -> FlowSequence:
    """Unpickle a :class:`FlowSequence`: ``opener(*args, **keywords)``, checked against ``expect``."""
    with reopening("FlowSequence"):
        seq = opener(*args, **keywords)
    problem = seq._difference(expect)
    if problem:
        seq.close()
        raise SequenceError(
            f"{seq.source}: the sequence reopened after pickling differs from the one pickled: {problem}; "
            "were its files changed after it was opened? Open it again"
        )
    return seq
