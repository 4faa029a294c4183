"""CFD outputs read straight from the solver's files: the frames of an OpenFOAM case or a VTK series.

A CFD output is a set of scattered points (an unstructured mesh's cell
centres or nodes) and, per frame, values at those points.  The readers
(:mod:`flowseq.io.foam`, :mod:`flowseq.io.vtk`) give it as a
:class:`ScatteredFrames`; :class:`flowseq.io.scatter.PointMap` maps it onto
a grid, built once per mesh.  This module holds that contract, the naming
rule (``U`` -> ``U_fluid``, ``rho`` -> ``rho_fluid``, others as named), the
choice of frames (``time=`` / ``times=``), :func:`open_scattered` (which
reader for which path) and :func:`read_scattered_field` (one frame onto a grid).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import FieldFileError, FlowseqError
from ..field import DENSITY, VELOCITY, make_field
from ..grid import Grid
from .detect import CFD_KINDS
from .scatter import Mapping, Outside, PointMap

__all__ = [
    "CFD_KINDS",
    "CFD_NAMES",
    "ScatteredFrames",
    "flowseq_name",
    "select_times",
    "pick_time",
    "open_scattered",
    "read_scattered_field",
]

#: a CFD variable name -> flowseq's name (every other name is kept)
CFD_NAMES = {"U": VELOCITY, "rho": DENSITY}

#: relative tolerance of a time asked for against a frame's time
TIME_RTOL = 1e-9


def flowseq_name(name: str) -> str:
    """flowseq's name for a CFD variable: ``U`` -> ``U_fluid``, ``rho`` -> ``rho_fluid``, others unchanged."""
    return CFD_NAMES.get(name, name)


class ScatteredFrames:
    """Frames of values at a fixed set of scattered points (what the CFD readers provide).

    Attributes
    ----------
    times : ndarray of float64
        Every frame's time, increasing.
    source : str
        What to call the output in messages.
    """

    times: np.ndarray
    source: str

    def points(self) -> np.ndarray:
        """The ``(N, 3)`` points (the same for every frame)."""
        raise NotImplementedError

    def variables(self, i: int = 0) -> dict[str, int]:
        """flowseq name -> number of components (1 or 3) of frame ``i``."""
        raise NotImplementedError

    def read(self, i: int, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Frame ``i``: flowseq name -> values at the points, ``(N,)`` or ``(N, 3)``."""
        raise NotImplementedError

    def where(self, i: int) -> str:
        """What to call frame ``i`` in a message."""
        return f"{self.source} at t={self.times[i]:g}"

    def describe(self) -> str:
        """One line: frames, points."""
        return f"{len(self.times)} frames, {len(self.points())} points"


def select_times(times: np.ndarray, window: Sequence[float] | None, source: str, *, skip_zero: bool) -> np.ndarray:
    """Indices of the frames of a sequence: those within ``window = (t_first, t_last)`` (inclusive), or all.

    ``skip_zero``: without a window, leave out a frame at t = 0 (an OpenFOAM
    case's initial condition) when there are others.
    """
    times = np.asarray(times, dtype=np.float64)
    if window is None:
        keep = np.arange(len(times))
        if skip_zero and len(times) > 1:
            keep = keep[times != 0.0]
    else:
        try:
            t0, t1 = (float(t) for t in window)
        except (TypeError, ValueError):
            raise FlowseqError(f"times must be (t_first, t_last), got {window!r}") from None
        if t1 < t0:
            raise FlowseqError(f"times=({t0:g}, {t1:g}): t_last is before t_first")
        tol = TIME_RTOL * max(abs(t0), abs(t1), 1e-300)
        keep = np.flatnonzero((times >= t0 - tol) & (times <= t1 + tol))
    if keep.size == 0:
        have = ", ".join(f"{t:g}" for t in times) or "none"
        raise FlowseqError(f"{source}: no frame within times={tuple(window) if window else None}; its times are {have}")
    return keep


def pick_time(times: np.ndarray, time: float | None, source: str) -> int:
    """The index of the frame at ``time`` (None: the latest)."""
    if len(times) == 0:
        raise FieldFileError("holds no frame", source)
    if time is None:
        return len(times) - 1
    t = float(time)
    hit = np.flatnonzero(np.abs(times - t) <= TIME_RTOL * max(abs(t), 1e-300))
    if hit.size == 0:
        raise FlowseqError(f"{source}: no frame at time={t:g}; its times are {', '.join(f'{x:g}' for x in times)}")
    return int(hit[0])


def open_scattered(path: str | os.PathLike, kind: str | None = None) -> ScatteredFrames:
    """The frames of an OpenFOAM case, a VTK file or a ``.pvd``/``.series`` collection."""
    from .detect import detect

    kind = kind or detect(path)
    if kind == "foam":
        from .foam import FoamFrames

        return FoamFrames(Path(path))
    if kind in ("vtk", "pvd", "series"):
        from .vtk import VtkFrames

        return VtkFrames(Path(path), kind)
    raise FlowseqError(f"{path} is not an OpenFOAM case, a VTK file or a .pvd/.series collection")


def read_scattered_field(
    path: str | os.PathLike,
    grid: Grid,
    *,
    kind: str | None = None,
    time: float | None = None,
    mapping: Mapping = "linear",
    outside: Outside = "nearest",
) -> xr.Dataset:
    """One frame of a CFD output mapped onto ``grid`` (see :func:`flowseq.read_field`)."""
    frames = open_scattered(path, kind)
    i = pick_time(frames.times, time, frames.source)
    pmap = PointMap(frames.points(), grid, mapping, outside=outside, source=frames.source)
    values = frames.read(i)
    data = {name: pmap.apply(v, name) for name, v in values.items()}
    attrs = {"source": str(path), "time": float(frames.times[i]), "mapping": mapping}
    return make_field(grid, data, attrs=attrs)
