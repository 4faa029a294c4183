"""What every flowseq dask task runs its kernels under: numba's threads, the threading layer, global indices."""

from __future__ import annotations

import contextlib
import os
import re
import threading
from collections.abc import Iterator

from ..errors import FlowseqError

__all__ = ["THREADS_ENV", "kernel_guard", "global_index"]

#: environment variable read by flowseq's dask tasks: the numba threads each task's kernels use
THREADS_ENV = "FLOWSEQ_NUMBA_THREADS"

_PARTICLE_INDEX = re.compile(r"\bparticle (\d+)")

_LAYER_LOCK = threading.Lock()
_LAYER_SAFE: bool | None = None  # whether numba's threading layer may be entered by two threads at once


def _limit_threads() -> None:
    """Use ``$FLOWSEQ_NUMBA_THREADS`` numba threads in this thread (numba's setting is per thread)."""
    want = os.environ.get(THREADS_ENV)
    if not want:
        return
    import numba

    try:
        n = max(1, min(int(want), numba.config.NUMBA_NUM_THREADS))
    except ValueError:
        raise FlowseqError(f"{THREADS_ENV} must be a whole number of threads, got {want!r}") from None
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)


@contextlib.contextmanager
def kernel_guard() -> Iterator[None]:
    """Run flowseq kernels in a dask task: numba threads per ``$FLOWSEQ_NUMBA_THREADS``, layer serialised if needed.

    numba's ``workqueue`` threading layer must not be entered by two threads
    at once (dask's threaded scheduler, or a worker with several threads);
    the ``omp`` and ``tbb`` layers may, and are left alone.
    """
    global _LAYER_SAFE
    _limit_threads()
    safe = _LAYER_SAFE
    if safe is None:
        import numba

        try:
            safe = _LAYER_SAFE = numba.threading_layer() != "workqueue"
        except ValueError:  # no parallel kernel has run yet in this process: be careful this time
            safe = False
    if safe:
        yield
    else:
        with _LAYER_LOCK:
            yield


def global_index(exc: FlowseqError, start: int) -> FlowseqError:
    """``exc`` with the chunk-local particle index in its message made global (``+ start``)."""
    if start == 0:
        return exc
    msg = str(exc)
    new = _PARTICLE_INDEX.sub(lambda m: f"particle {int(m.group(1)) + start}", msg, count=1)
    if new == msg:
        return exc
    try:
        out = type(exc)(new)
    except Exception:  # an error class with another signature: keep it as it is
        return exc
    for note in getattr(exc, "__notes__", ()):
        out.add_note(note)
    return out
