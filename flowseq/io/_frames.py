"""TEMPORARY old import path of :func:`open_frames` and :func:`open_frame_writer`.

Kept only for importers outside the ``io`` branch (``flowseq/sequence.py``,
``tests/test_dask.py``, ``benchmarks/``); delete this file once they import
from :mod:`flowseq.io.reader` and :mod:`flowseq.io.writer`.
"""

from __future__ import annotations

from .reader import open_frames
from .writer import open_frame_writer

__all__ = ["open_frames", "open_frame_writer"]
