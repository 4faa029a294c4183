"""The field-source contract: what ``DragForce``, ``sample`` and ``track`` ask of a field.

A *field source* is anything that gives, for a time, the 1 to 4 weighted
frames whose sum is the field at that time (:class:`FieldSource`).  A steady
``xr.Dataset`` becomes one through :class:`SteadySource`;
:class:`~flowseq.sequence.FlowSequence` is one.  This module also holds the
one frame packer (:func:`pack_frames`: a source's answer flattened and
checked for the kernels), the one request of the field's time derivative
(:func:`frames_with_rates`: ``frames_at(..., rates=True)``) and the one
value check of field data (:func:`check_values`: finite, density >= 0),
used by every reader and store.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import xarray as xr
from numpy.typing import DTypeLike

from .errors import FieldError
from .field import DENSITY, field_grid
from .grid import Grid
from .particles import FLOAT_TYPES

__all__ = [
    "FieldSource",
    "SteadySource",
    "as_source",
    "Frames",
    "pack_frames",
    "frames_with_rates",
    "check_values",
    "MAX_FRAMES",
]

#: the most frames one blend may need (a cubic blend)
MAX_FRAMES = 4

#: ``[(weight, {name: array}), ...]``: a field at one time as a weighted sum of frames
FrameTerms = list[tuple[float, dict[str, np.ndarray]]]
#: ``[(weight, rate, {name: array}), ...]``: the field and its time derivative as weighted sums of frames
RateTerms = list[tuple[float, float, dict[str, np.ndarray]]]


@runtime_checkable
class FieldSource(Protocol):
    """What every field source provides.

    Attributes
    ----------
    grid : Grid
        The grid every frame lives on (a window's grid keeps its parent, see
        :class:`~flowseq.grid.Grid`).
    variables : tuple of str
        Names of the variables each frame holds (``"U_fluid"``, ``"rho_fluid"``, ...).
    is_transient : bool
        Whether the field depends on time; ``time=None`` is then refused.
    times : ndarray or None
        Frame times [time] of a transient source, None for a steady one.
    """

    grid: Grid
    variables: tuple[str, ...]
    is_transient: bool

    @property
    def times(self) -> np.ndarray | None: ...

    def frames_at(self, time: float | None, names: Sequence[str], *, npoints: int | None = None) -> FrameTerms:
        """The weights and arrays of the 1 to 4 frames whose weighted sum is the field at ``time``.

        ``time`` is a float, or None for a steady source.  Each dict maps
        every name asked for to a C-contiguous array in canonical cell order
        (vectors ``(nx, ny, nz, 3)``, scalars ``(nx, ny, nz)``), float32 or
        float64, only read, and only during the call.  ``npoints`` is the
        number of points the caller will sample (a source may use it to
        choose where to blend); the weights sum to 1.  An out-of-range time
        raises the source's own error (e.g. ``TimeRangeError``).

        A source that knows its time derivative also accepts ``rates=True``
        and then returns triples ``(weight, rate, arrays)``: the same frames
        and weights, and rates [1/time] (summing to 0) with ``sum rate_k
        F_k = dF/dt`` at ``time``, from the source's own time blend (never
        blended on the grid beforehand).  A steady source gives
        ``[(1.0, 0.0, arrays)]``.  Callers ask through
        :func:`frames_with_rates`.
        """
        ...


def check_values(arrays: Mapping[str, np.ndarray], where: str, *, error: type[Exception] = FieldError) -> None:
    """Every value finite and the density never negative; one cheap pass when all is well.

    Parameters
    ----------
    arrays : mapping of name to array
        Field variables, spatial axes first in canonical order.
    where : str
        Where the data came from, for the message (a file, a frame and its time).
    error : exception type
        Raised on bad data (a :class:`~flowseq.errors.FlowseqError`).

    Raises
    ------
    error
        Naming the variable, the number of bad values, the first bad cell and the fix.
    """
    for name, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.dtype.kind != "f":
            continue
        with np.errstate(all="ignore"):
            total = arr.sum()
        if not np.isfinite(total):
            bad = ~np.isfinite(arr)
            if bad.any():
                first = np.argwhere(bad)[0]
                cell = tuple(int(v) for v in first[:3])
                raise error(
                    f"{where}: {name!r} has {int(bad.sum())} non-finite values, the first "
                    f"{float(arr[tuple(first)])!r} in cell {cell}; fill them before using the field"
                )
        if name == DENSITY and arr.size and float(arr.min()) < 0:
            cell = tuple(int(v) for v in np.unravel_index(int(np.argmin(arr)), arr.shape)[:3])
            raise error(
                f"{where}: {DENSITY!r} is negative ({float(arr.min()):g}) in cell {cell}; a density must be >= 0"
            )


class SteadySource:
    """A steady field (an ``xr.Dataset``) seen as a :class:`FieldSource`.

    Parameters
    ----------
    ds : xr.Dataset
        A field (SPEC §2) without a ``time`` dimension (or with one frame).

    The arrays are prepared (made contiguous and checked) once, on first use,
    and kept.
    """

    is_transient = False
    times = None

    def __init__(self, ds: xr.Dataset):
        if not isinstance(ds, xr.Dataset):
            raise FieldError(f"a steady field must be an xarray.Dataset, got {type(ds).__name__}")
        if "time" in ds.dims:
            nt = ds.sizes["time"]
            if nt != 1:
                raise FieldError(
                    f"the dataset has a time dimension with {nt} frames; open it with "
                    "flowseq.open_sequence(path) for a transient field, or pick one frame with ds.isel(time=k)"
                )
            ds = ds.isel(time=0)
        self.grid: Grid = field_grid(ds)
        self.variables: tuple[str, ...] = tuple(str(n) for n in ds.data_vars)
        self.dataset = ds
        self._arrays: dict[str, np.ndarray] = {}

    def __reduce__(self):
        return (SteadySource, (self.dataset,))

    def array(self, name: str) -> np.ndarray:
        """The stored array of ``name``: ``(nx, ny, nz[, 3])``, C-contiguous, float32 or float64."""
        if name not in self._arrays:
            self._arrays[name] = _storage_array(self.dataset, name, self.grid)
        return self._arrays[name]

    def frames_at(
        self, time: float | None, names: Sequence[str], *, npoints: int | None = None, rates: bool = False
    ) -> FrameTerms | RateTerms:
        """``[(1.0, {name: array})]``: a steady field is one frame at every time (rate 0 with ``rates``)."""
        arrays = {n: self.array(n) for n in names}
        return [(1.0, 0.0, arrays)] if rates else [(1.0, arrays)]

    def __repr__(self) -> str:
        return f"SteadySource({self.grid.describe()}, variables={list(self.variables)})"


def _storage_array(ds: xr.Dataset, name: str, grid: Grid) -> np.ndarray:
    """``ds[name]`` as a C-contiguous ``(nx, ny, nz[, 3])`` array, float32/float64 kept as stored."""
    if name not in ds.data_vars:
        raise FieldError(f"the field has no variable {name!r}; it has {', '.join(map(str, ds.data_vars)) or 'none'}")
    var = ds[name]
    spatial = ("x", "y", "z")
    extra = [d for d in var.dims if d not in spatial]
    if any(d not in var.dims for d in spatial) or extra not in ([], ["component"]):
        raise FieldError(f"variable {name!r} has dimensions {var.dims}; expected (x, y, z) or (x, y, z, component)")
    if extra and var.sizes["component"] != 3:
        raise FieldError(f"variable {name!r} has {var.sizes['component']} components; a vector has 3")
    arr = np.asarray(var.transpose(*spatial, *extra).values)
    if arr.dtype not in FLOAT_TYPES:
        if arr.dtype.kind not in "fiu":
            raise FieldError(f"variable {name!r} has dtype {arr.dtype}; a field variable must hold numbers")
        arr = arr.astype(np.float64)
    arr = np.ascontiguousarray(arr)
    if arr.shape[:3] != grid.shape:
        raise FieldError(f"variable {name!r} has spatial shape {arr.shape[:3]}, the grid has {grid.shape}")
    check_values({name: arr}, "the field")
    return arr


def as_source(field: xr.Dataset | FieldSource) -> FieldSource:
    """A field source for ``field``: a :class:`SteadySource` for a Dataset, the object itself for a source."""
    if isinstance(field, xr.Dataset):
        return SteadySource(field)
    if isinstance(field, FieldSource):
        return field
    raise FieldError(
        f"a field must be an xarray.Dataset (steady) or a FlowSequence (transient), got {type(field).__name__}"
    )


class Frames:
    """A source's answer packed for the kernels.

    Attributes
    ----------
    arrays : dict of name to 4-tuple of ndarray
        Per variable, read-only flat views ``(ncells, C)`` of the frames
        (``(ncells,)`` for a scalar), all of one dtype; unused slots repeat
        frame 0.
    weights : (4,) float64 ndarray
        The time weights; 0 for unused slots.
    n : int
        How many frames are used (1 to 4).
    dtype : numpy dtype
        The storage type (float32 or float64).
    rates : (4,) float64 ndarray
        The weights of the time derivative (:func:`frames_with_rates`); 0
        when the source gave none.
    """

    __slots__ = ("arrays", "weights", "n", "dtype", "rates")

    def __init__(
        self,
        arrays: dict[str, tuple[np.ndarray, ...]],
        weights: np.ndarray,
        n: int,
        dtype: np.dtype,
        rates: np.ndarray | None = None,
    ):
        self.arrays = arrays
        self.weights = weights
        self.n = n
        self.dtype = dtype
        self.rates = np.zeros(MAX_FRAMES) if rates is None else rates


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _flat_view(arr, grid: Grid, name: str, k: int) -> np.ndarray:
    if not isinstance(arr, np.ndarray) or arr.shape[:3] != grid.shape or arr.ndim not in (3, 4):
        got = getattr(arr, "shape", type(arr).__name__)
        want = grid.shape + tuple(arr.shape[3:4]) if isinstance(arr, np.ndarray) else grid.shape
        raise FieldError(f"frame {k} of the field source: {name!r} has shape {got}, expected {want}")
    view = np.ascontiguousarray(arr)
    view = view.reshape(-1, arr.shape[3]) if arr.ndim == 4 else view.reshape(-1)
    return _readonly(view.view())


def pack_frames(terms: FrameTerms, grid: Grid, names: Iterable[str], *, dtype: DTypeLike | None = None) -> Frames:
    """Check a :meth:`FieldSource.frames_at` answer and flatten it for the kernels.

    Parameters
    ----------
    terms : list of (weight, dict) or of (weight, rate, dict)
        1 to 4 weighted frames (with their rates: :func:`frames_with_rates`).
    grid : Grid
        The source's grid (the arrays' spatial shape).
    names : iterable of str
        The variables to pack; the first sets the storage type, the others
        are converted to it when they differ.
    dtype : numpy dtype, optional
        Force this storage type for every variable.

    Returns
    -------
    Frames

    Raises
    ------
    FieldError
        Not 1 to 4 frames, a frame that is not ``(weight, {name: array})``, or an array of the wrong shape.
    """
    names = list(names)
    if not isinstance(terms, (list, tuple)) or not 1 <= len(terms) <= MAX_FRAMES:
        n = len(terms) if isinstance(terms, (list, tuple)) else type(terms).__name__
        raise FieldError(f"a field source must give 1 to {MAX_FRAMES} frames (weight, arrays), got {n}")
    flat: dict[str, list[np.ndarray]] = {n: [] for n in names}
    weights = np.zeros(MAX_FRAMES)
    rates = np.zeros(MAX_FRAMES)
    for k, item in enumerate(terms):
        try:
            w, *rate, arrays = item
            frame = [arrays[n] for n in names]
            w = float(w)
            if len(rate) > 1:
                raise ValueError(f"{len(item)} items")
            rates[k] = float(rate[0]) if rate else 0.0
        except (TypeError, ValueError, KeyError) as exc:
            raise FieldError(
                f"frame {k} of the field source must be (weight, {{{', '.join(map(repr, names))}: array}}), "
                f"got {type(item).__name__} ({exc})"
            ) from None
        for n, arr in zip(names, frame):
            flat[n].append(_flat_view(arr, grid, n, k))
        weights[k] = w
    if dtype is None:
        first = {a.dtype for a in flat[names[0]]}
        dtype = next(iter(first)) if len(first) == 1 and next(iter(first)) in FLOAT_TYPES else np.dtype(np.float64)
    dtype = np.dtype(dtype)
    nterms = len(terms)
    packed = {}
    for n in names:
        views = [a if a.dtype == dtype else _readonly(a.astype(dtype)) for a in flat[n]]
        packed[n] = tuple(views[k] if k < nterms else views[0] for k in range(MAX_FRAMES))
    return Frames(packed, weights, nterms, dtype, rates)


def frames_with_rates(source: FieldSource, time: float | None, names: Sequence[str], *, npoints: int | None = None):
    """The frames, weights and time-derivative weights of ``source`` at ``time`` (``frames_at(..., rates=True)``).

    Returns
    -------
    list of (weight, rate, dict)
        See :meth:`FieldSource.frames_at`; ``[(1.0, 0.0, arrays)]`` for a steady source.

    Raises
    ------
    FieldError
        A transient source that cannot give its time derivative (its
        ``frames_at`` takes no ``rates=``).
    """
    try:
        terms = source.frames_at(time, names, npoints=npoints, rates=True)
    except TypeError as exc:
        if "rates" not in str(exc):
            raise
        if not source.is_transient:
            return [(w, 0.0, a) for w, a in source.frames_at(time, names, npoints=npoints)]
        raise FieldError(
            f"the field source {type(source).__name__} gives no time derivative (its frames_at takes no rates=); "
            "the material derivative Du/Dt needs one: implement frames_at(..., rates=True)"
        ) from None
    return terms
