"""Large arrays whose memory is mapped and faulted in at once, before a run fills them.

A run that records in memory knows at its start how much it will hold (the
records times the particles times 48 bytes: 4.8 GB for 10⁶ particles and
100 records).  :func:`prefaulted` maps that memory with ``MAP_POPULATE``, so
the kernel faults every page in within one call, instead of the run taking
one page fault per 4 KiB as it fills the array.  On Linux that is cheaper
everywhere, and much cheaper on a virtual machine whose host takes back
the guest's free memory (measured on the 2-core development VM: 0.5-0.9 ms
per MiB mapped with ``MAP_POPULATE``, 8-14 ms per MiB faulted page by page).

Elsewhere (no ``MAP_POPULATE``), and below :data:`PREFAULT_MIN_BYTES`, it is ``np.empty``.
"""

from __future__ import annotations

import math
import mmap

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["PREFAULT_MIN_BYTES", "prefaulted"]

#: arrays smaller than this come from ``np.empty``: below glibc's largest mmap threshold
#: (32 MiB) the allocator may hand back memory a previous run freed, already in memory
PREFAULT_MIN_BYTES = 32 << 20


def prefaulted(shape: tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """An uninitialised C-contiguous array of ``shape``, its pages already in memory.

    The array owns its mapping (through its ``base``): the memory is
    returned to the system when the last view of it goes away.
    """
    dtype = np.dtype(dtype)
    nbytes = math.prod(shape) * dtype.itemsize
    flags = getattr(mmap, "MAP_POPULATE", 0)
    if nbytes < PREFAULT_MIN_BYTES or not flags:
        return np.empty(shape, dtype)
    try:
        buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | flags)
    except OSError:  # no such mapping here (or no memory for it now): the allocator's way
        return np.empty(shape, dtype)
    return np.frombuffer(buf, dtype=dtype).reshape(shape)
