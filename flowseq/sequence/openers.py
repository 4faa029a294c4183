"""Opening a sequence: :func:`open_sequence` (files) and :func:`sequence_from_dataset` (a dataset).

Each opener picks the frame store (:mod:`flowseq.sequence.stores`), builds the
:class:`~flowseq.sequence.FlowSequence` and hands it the opener and the
arguments it was called with, which is what the sequence pickles as.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import xarray as xr
from numpy.typing import ArrayLike

from ..errors import FlowseqError, SequenceError, check_option
from ..grid import Grid
from ..io._missing import MissingPolicy
from ..time_interp import Extrapolation, TimeInterpolation
from .cfd_stores import ScatteredStore
from .core import Blend, FlowSequence
from .stores import ListStore, MemoryStore, MultiTimeStore, Store

if TYPE_CHECKING:
    from ..io.scatter import Mapping, Outside
    from ..regions import Region

__all__ = ["open_sequence", "sequence_from_dataset"]


def open_sequence(
    path: str | os.PathLike,
    *,
    periodic: bool = False,
    period: float | None = None,
    extrapolation: Extrapolation = "error",
    time_interpolation: TimeInterpolation = "linear",
    grid: Grid | Literal["infer"] | None = None,
    region: Region | None = None,
    binsize: float | ArrayLike | None = None,
    interpolate: bool = False,
    regular_mesh: bool = True,
    cache_frames: int | None = None,
    prefetch: bool = True,
    window: ArrayLike | Region | None = None,
    halo: int = 1,
    check_periodic: bool | float = False,
    blend: Blend = "auto",
    check_headers: bool = False,
    times: tuple[float, float] | None = None,
    mapping: Mapping = "linear",
    outside: Outside = "nearest",
    missing: MissingPolicy = "error",
) -> FlowSequence:
    """Open a transient sequence lazily (SPEC §4).

    Parameters
    ----------
    path : path
        A sequence file (``<time> <U-file> [<rho-file>]`` per line, optional
        ``period <T>``), a NetCDF/HDF5 file with a ``time`` dimension, an
        OpenFOAM case directory (its time directories but ``0`` are the
        frames), or a ParaView ``.pvd`` / VTK ``.series`` collection.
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
    times : (t_first, t_last), optional
        OpenFOAM case or VTK collection: only the frames within this range.
    mapping : {"linear", "nearest", "bin"}
        OpenFOAM case or VTK collection: how the scattered points go onto the
        grid (:mod:`flowseq.io.scatter`); built once, at the first frame.
    outside : {"nearest", "error"}
        ``mapping="linear"``: grid cells outside the points' convex hull take
        the nearest value (with a warning), or raise.
    missing : {"error", "fill"}
        NetCDF/HDF5 frames (and density files): cells marked missing
        (``_FillValue``, ``missing_value``, a valid range) make loading the
        frame an error naming it (default), or are filled from their face
        neighbours, as :func:`flowseq.read_field` does.  Other formats mark
        no cell missing.

    Returns
    -------
    FlowSequence
        Nothing is loaded yet (except for text frames on ``grid="infer"``,
        whose grid is read from frame 0 when first asked for).  It pickles
        as the absolute path and these options (``check_periodic`` aside):
        unpickled, it is opened again.
    """
    from ..io import file_kind, resolve_grid
    from ..io.detect import CFD_KINDS
    from ..seqfile import read_sequence_file

    check_option("extrapolation", extrapolation, Extrapolation)
    check_option("time_interpolation", time_interpolation, TimeInterpolation)
    check_option("missing", missing, MissingPolicy)
    p = Path(path)
    if not p.exists():
        raise SequenceError(f"{p}: no such sequence file")
    kind = file_kind(p)
    if p.is_dir() and kind != "foam":
        raise SequenceError(
            f"{p} is a folder but not an OpenFOAM case (no system/controlDict); give the sequence file "
            "(or a NetCDF/HDF5 file with a time dimension)"
        )
    if kind not in CFD_KINDS and (times is not None or mapping != "linear" or outside != "nearest"):
        raise FlowseqError(f"{p}: times=, mapping= and outside= are for OpenFOAM cases and VTK collections")
    if kind in CFD_KINDS:
        if window is not None:
            raise FlowseqError(f"{p}: window= is not supported for CFD outputs; give the window's grid as grid=")
        store: Store = ScatteredStore(
            p, resolve_grid(grid, region, binsize), times=times, mapping=mapping, outside=outside, kind=kind
        )
    elif kind in ("netcdf", "hdf5"):
        if region is not None or binsize is not None:
            raise FlowseqError(f"{p} carries its own grid; region= and binsize= are for text frames")
        store = MultiTimeStore(p, window=window, halo=halo, grid=grid, missing=missing)
    else:
        index = read_sequence_file(p)
        store = ListStore(
            index,
            grid=grid,
            region=region,
            binsize=binsize,
            interpolate=interpolate,
            regular_mesh=regular_mesh,
            window=window,
            halo=halo,
            missing=missing,
        )
        if check_headers:
            store.check_headers()
    options = {
        "periodic": periodic,
        "period": period,
        "extrapolation": extrapolation,
        "time_interpolation": time_interpolation,
        "cache_frames": cache_frames,
        "prefetch": prefetch,
        "blend": blend,
    }
    # what the sequence pickles as (the periodicity check, which loads two frames, is made here, once)
    keywords = {
        **options,
        "grid": grid,
        "region": region,
        "binsize": binsize,
        "interpolate": interpolate,
        "regular_mesh": regular_mesh,
        "window": window,
        "halo": halo,
        "check_headers": check_headers,
        "times": times,
        "mapping": mapping,
        "outside": outside,
        "missing": missing,
    }
    try:
        seq = FlowSequence(
            store,
            check_periodic=check_periodic,
            opened_with=(open_sequence, (os.path.abspath(p),), keywords),
            **options,
        )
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
    plays the part of the sequence file's ``period`` line.  The sequence
    pickles with ``ds`` itself.
    """
    options = {
        "periodic": periodic,
        "period": period,
        "extrapolation": extrapolation,
        "time_interpolation": time_interpolation,
        "cache_frames": cache_frames,
        "prefetch": prefetch,
        "blend": blend,
    }
    # pickled as the dataset and these options (the periodicity check, which loads two frames, is made here, once)
    return FlowSequence(
        MemoryStore(ds), check_periodic=check_periodic, opened_with=(sequence_from_dataset, (ds,), options), **options
    )
