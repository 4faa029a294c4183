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
``(weight, arrays)`` terms of the blend for the fused kernel.  It pickles as
the opener and the arguments it was opened with.

The package, one concern per module:

- :mod:`~flowseq.sequence.stores`: where the frames come from (a dataset, a
  multi-time NetCDF/HDF5 file, the files of a sequence file);
- :mod:`~flowseq.sequence.lazy`: the lazy xarray view (``FlowSequence.dataset``);
- :mod:`~flowseq.sequence.core`: :class:`FlowSequence` (blending, cache, pickling);
- :mod:`~flowseq.sequence.openers`: :func:`open_sequence`, :func:`sequence_from_dataset`;
- :mod:`~flowseq.sequence.convert`: :func:`convert_sequence`.
"""

from __future__ import annotations

from .convert import convert_sequence
from .core import (
    AUTO_GRID_POINTS_PER_CELL,
    CHECK_PERIODIC_RTOL,
    FRAMES_PER_BLEND,
    Blend,
    FlowSequence,
)
from .openers import open_sequence, sequence_from_dataset

__all__ = [
    "open_sequence",
    "FlowSequence",
    "convert_sequence",
    "sequence_from_dataset",
    "Blend",
    "AUTO_GRID_POINTS_PER_CELL",
    "CHECK_PERIODIC_RTOL",
    "FRAMES_PER_BLEND",
]
