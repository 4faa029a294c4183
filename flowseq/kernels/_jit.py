"""How flowseq compiles its kernels: the numba options, one body compiled serial and parallel, the dispatch.

A kernel that loops over particles is written once, with ``prange``, and
compiled twice by :func:`twins`: ``parallel=True`` for large calls and
serial (``prange`` runs as ``range``) below :data:`PARALLEL_MIN` particles,
where waiting for the threads costs more than they give.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numba
from numba import njit

from . import _cache

# before any kernel is defined: numba picks a function's cache folder when it is decorated
_cache.install()

__all__ = ["JIT", "SCALAR", "PARALLEL_MIN", "BLOCK_SIZE", "CHUNK_BLOCKS", "twins", "run"]

#: options of every kernel: cached on disk, IEEE arithmetic, no GIL
JIT = dict(cache=True, fastmath=False, error_model="numpy", nogil=True)
#: small helpers (scalar-only, and the straight-line gathers) are inlined by LLVM into
#: every caller (``forceinline``: LLVM's ``alwaysinline``), not at numba-IR level
#: (``inline="always"``), which types the helper again at every call site: that doubled
#: the first run's compile time (13.8 s -> 7.1 s for the tracker) for the same machine code
SCALAR = dict(JIT, forceinline=True)

#: below this many particles the serial kernels are used.  A parallel call
#: waits for every thread: on a machine shared with other processes a 1e4-particle
#: call measured 7 ms in parallel vs 0.8 ms serial; above ~3e4 threads pay off.
PARALLEL_MIN = 32768
#: particles per block of the kernels
BLOCK_SIZE = 256
#: blocks handed to a thread at a time (dynamic scheduling, robust to a core shared with another process)
CHUNK_BLOCKS = 8


def _renamed(fn: Callable, suffix: str) -> Callable:
    """A copy of the Python function ``fn`` under another name (numba caches by qualified name)."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__ + suffix
    copy.__doc__ = fn.__doc__
    copy.__module__ = fn.__module__
    return copy


def twins(fn: Callable) -> tuple[Callable, Callable]:
    """``(serial, parallel)`` compilations of the one kernel body ``fn`` (which loops with ``prange``)."""
    return njit(**JIT)(_renamed(fn, "_serial")), njit(parallel=True, **JIT)(_renamed(fn, "_parallel"))


def run(kernel: tuple[Callable, Callable], n: int, *args: Any) -> Any:
    """Call the serial twin below :data:`PARALLEL_MIN` items, else the parallel one with dynamic chunks."""
    serial, parallel = kernel
    if n < PARALLEL_MIN:
        return serial(*args)
    old = numba.set_parallel_chunksize(CHUNK_BLOCKS)
    try:
        return parallel(*args)
    finally:
        numba.set_parallel_chunksize(old)
