"""Large arrays whose memory is mapped and faulted in at once, in small pages, before a run fills them.

A run that records in memory knows at its start how much it will hold (the
records times the particles times 48 bytes: 4.8 GB for 10⁶ particles and
100 records).  ``np.empty`` asks the kernel for transparent huge pages for
arrays of 4 MiB and more (numpy's ``madvise(MADV_HUGEPAGE)``), and the run
then faults them in one 2 MiB page at a time as it fills the array.
:func:`prefaulted` maps the memory itself, with ``MAP_POPULATE`` and
without that advice, so the kernel faults every (4 KiB) page in within one
call.  Measured on the 2-core development VM (480 MiB, fresh process each
time): 0.3-0.4 ms per MiB mapped this way, 0.4 ms per MiB faulted in 4 KiB
pages by the run, 10-14 ms per MiB in huge pages (the host backs each 2 MiB
page when it is first touched).  A write-once record gains nothing from
huge pages; the fields the kernels gather from at random keep them.  (With
transparent huge pages set to ``always`` rather than ``madvise``, the kernel
may still back the mapping with huge pages; ``MAP_POPULATE`` then faults them
in at once.)  The whole block is committed when it is made: a run whose
records do not fit in memory fails at its start, not after hours.

Elsewhere (no ``MAP_POPULATE``), and below :data:`PREFAULT_MIN_BYTES`, it is ``np.empty``.
"""

from __future__ import annotations

import math
import mmap

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["PREFAULT_MIN_BYTES", "prefaulted", "page_aligned"]

#: arrays smaller than this come from ``np.empty``: below glibc's largest mmap threshold
#: (32 MiB) the allocator may hand back memory a previous run freed, already in memory
PREFAULT_MIN_BYTES = 32 << 20


def prefaulted(shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """An uninitialised C-contiguous array of ``shape``, its pages already in memory.

    The array owns its mapping (through its ``base``): the memory is
    returned to the system when the last view of it goes away.
    """
    shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(k) for k in shape)
    dtype = np.dtype(dtype)
    nbytes = math.prod(shape) * dtype.itemsize
    buf = _mapped(nbytes) if nbytes >= PREFAULT_MIN_BYTES else None
    if buf is None:
        return np.empty(shape, dtype)
    return np.frombuffer(buf, dtype=dtype).reshape(shape)


def page_aligned(nbytes: int) -> np.ndarray:
    """``nbytes`` (rounded up to whole pages) uninitialised bytes starting on a page, faulted in at once.

    For buffers handed to ``O_DIRECT`` writes (:mod:`flowseq.tracking.classic`),
    whatever their size.  Without ``MAP_POPULATE``, an aligned view of ``np.empty``.
    """
    size = -(-max(int(nbytes), 1) // mmap.PAGESIZE) * mmap.PAGESIZE
    buf = _mapped(size)
    if buf is not None:
        return np.frombuffer(buf, dtype=np.uint8)
    raw = np.empty(size + mmap.PAGESIZE, dtype=np.uint8)
    skip = -raw.ctypes.data % mmap.PAGESIZE
    return raw[skip : skip + size]


def _mapped(nbytes: int) -> mmap.mmap | None:
    """A private anonymous mapping of ``nbytes``, faulted in at once (``MAP_POPULATE``); None where there is none."""
    flags = getattr(mmap, "MAP_POPULATE", 0)
    if not flags:
        return None
    try:
        return mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | flags)
    except (OSError, OverflowError, ValueError):  # no such mapping here, or not this size: the allocator's way
        return None
