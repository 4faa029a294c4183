"""The frame store of a CFD output: an OpenFOAM case or a VTK series, mapped onto a grid.

:class:`ScatteredStore` reads frames from a :class:`flowseq.io.cfd.ScatteredFrames`
(:mod:`flowseq.io.foam`, :mod:`flowseq.io.vtk`) and maps them onto the grid
with one :class:`flowseq.io.scatter.PointMap`, built once (at the first
frame loaded; thread-safe, the prefetch thread loads frames too): each frame
then costs reading its values plus one sparse product per variable.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import FlowseqError, SequenceError
from ..grid import Grid
from .stores import Frame, Store, _contiguous

__all__ = ["ScatteredStore"]


class ScatteredStore(Store):
    """Frames of an OpenFOAM case or a ``.pvd``/``.series`` collection (or one VTK file) on ``grid``.

    Parameters
    ----------
    path : path
        The case directory or collection.
    grid : Grid
        The grid the points are mapped onto.
    times : (t_first, t_last), optional
        Keep the frames within this range; default every frame (an OpenFOAM
        case's ``0``, its initial condition, left out).
    mapping, outside :
        See :class:`flowseq.io.scatter.PointMap`.
    kind : str, optional
        The format (:mod:`flowseq.io.detect`), if known.
    """

    def __init__(
        self,
        path: str | Path,
        grid: Grid,
        *,
        times: Sequence[float] | None = None,
        mapping: str = "linear",
        outside: str = "nearest",
        kind: str | None = None,
    ) -> None:
        from ..errors import check_option
        from ..io.cfd import open_scattered, select_times
        from ..io.detect import detect
        from ..io.scatter import Mapping, Outside

        self.mapping = check_option("mapping", mapping, Mapping)
        self.outside = check_option("outside", outside, Outside)
        if not isinstance(grid, Grid):
            raise FlowseqError(
                f"{path}: a CFD output needs the grid its points go onto: pass region= and binsize=, or grid=Grid(...)"
            )
        kind = kind or detect(path)
        self.frames = open_scattered(path, kind)
        self.source = self.frames.source
        self._index = select_times(self.frames.times, times, self.source, skip_zero=kind == "foam")
        self.times = self.frames.times[self._index]
        self.grid = grid
        self.attrs = {"source": str(path), "mapping": self.mapping}
        self.variables = {
            name: (k, np.dtype(np.float64), None) for name, k in self.frames.variables(int(self._index[0])).items()
        }
        if not self.variables:
            raise SequenceError(f"{self.frames.where(int(self._index[0]))}: no scalar or vector field to read")
        self._map = None
        self._lock = threading.Lock()

    def point_map(self):
        """The mapping of the points onto the grid (built on first use, once)."""
        if self._map is None:
            from ..io.scatter import PointMap

            with self._lock:
                if self._map is None:
                    self._map = PointMap(
                        self.frames.points(), self.grid, self.mapping, outside=self.outside, source=self.source
                    )
        return self._map

    def load(self, i: int) -> Frame:
        pmap = self.point_map()
        j = int(self._index[i])
        values = self.frames.read(j, list(self.variables))
        return _contiguous({name: pmap.apply(values[name], name) for name in self.variables})

    def where(self, i: int) -> str:
        return f"frame {i} ({self.frames.where(int(self._index[i]))})"
