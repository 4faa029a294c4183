"""Converting a sequence: :func:`convert_sequence` writes all its frames to one NetCDF/HDF5 file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import DTypeLike

from .core import FlowSequence

__all__ = ["convert_sequence"]


def convert_sequence(
    seq: FlowSequence,
    out_path: str | os.PathLike,
    *,
    force: bool = False,
    dtype: DTypeLike | None = None,
    progress: bool = True,
    length_units: str = "m",
    time_units: str = "s",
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
    length_units, time_units : str
        Units of the coordinates and times (default SI); NetCDF files write
        the times as CF ``"seconds since 1970-01-01 00:00:00"``.
    """
    from ..io.writer import open_frame_writer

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
        length_units=length_units,
        time_units=time_units,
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
