"""The lazy xarray view of a sequence: one ``BackendArray`` per variable, one frame read per time indexed.

:func:`lazy_dataset` builds the ``xr.Dataset`` behind
:attr:`FlowSequence.dataset <flowseq.sequence.FlowSequence.dataset>`: its
variables are :class:`SequenceArray` objects wrapped in xarray's lazy
indexing, so indexing one time loads one frame (through the sequence's frame
cache) and nothing is read before.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import xarray as xr
from numpy.typing import DTypeLike
from xarray.backends import BackendArray
from xarray.core import indexing

from ..field import COMPONENTS, DENSITY, VELOCITY
from ..grid import Grid

__all__ = ["SequenceArray", "lazy_dataset"]

#: ``load(i) -> {name: array}``: frame ``i`` of a sequence
FrameLoader = Callable[[int], Mapping[str, np.ndarray]]


class SequenceArray(BackendArray):
    """One variable of a sequence as a lazily indexed ``(time, x, y, z[, component])`` array.

    Parameters
    ----------
    load : callable
        ``load(i)`` gives frame ``i`` (a mapping of name to array).
    name : str
        The variable.
    shape : tuple of int
        ``(ntimes, nx, ny, nz[, 3])``.
    dtype : numpy dtype
        The stored type.
    """

    def __init__(self, load: FrameLoader, name: str, shape: tuple[int, ...], dtype: DTypeLike) -> None:
        self._load = load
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
        parts = [_outer_index(self._load(i)[self.name], rest) for i in frames]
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


def lazy_dataset(
    load: FrameLoader,
    grid: Grid,
    times: np.ndarray,
    variables: Mapping[str, tuple[int, np.dtype, str | None]],
    attrs: Mapping,
    close: Callable[[], None],
) -> xr.Dataset:
    """A lazy field dataset with a ``time`` dimension over the frames ``load`` gives.

    Parameters
    ----------
    load : callable
        ``load(i)``: frame ``i``.
    grid : Grid
        The frames' grid.
    times : 1-D array
        Frame times [time].
    variables : mapping
        name -> ``(ncomp, dtype, units)``.
    attrs : mapping
        Global attributes (the grid's are added).
    close : callable
        Called when the dataset is closed.
    """
    x, y, z = grid.centers()
    n = len(times)
    data_vars = {}
    for name, (ncomp, dtype, units) in variables.items():
        shape = (n,) + grid.shape + ((3,) if ncomp == 3 else ())
        dims = ("time", "x", "y", "z") + (("component",) if ncomp == 3 else ())
        arr = indexing.LazilyIndexedArray(SequenceArray(load, name, shape, dtype))
        var_attrs = {}
        if name == VELOCITY:
            var_attrs["long_name"] = "fluid velocity"
        elif name == DENSITY:
            var_attrs["long_name"] = "fluid density"
        if units:
            var_attrs["units"] = units
        data_vars[name] = xr.Variable(dims, arr, var_attrs)
    coords = {
        "time": ("time", np.array(times, dtype=np.float64), {"long_name": "time", "axis": "T"}),
        "x": ("x", x, {"long_name": "cell centre x", "axis": "X"}),
        "y": ("y", y, {"long_name": "cell centre y", "axis": "Y"}),
        "z": ("z", z, {"long_name": "cell centre z", "axis": "Z"}),
    }
    if any(v[0] == 3 for v in variables.values()):
        coords["component"] = ("component", np.array(COMPONENTS))
    ds = xr.Dataset(data_vars, coords=coords, attrs=dict(attrs))
    ds.attrs.update(grid.to_attrs())
    ds.set_close(close)
    return ds
