"""The time blend of whole frames: ``out = sum_j w_j a_j`` over flat arrays, in one pass.

One kernel body, :func:`_blend_flat`, compiled twice by
:func:`~flowseq.kernels._jit.twins`: in parallel (:func:`blend_flat_parallel`,
``prange`` over threads) and serially (:func:`blend_flat_serial`, where numba
runs ``prange`` as ``range``), for arrays too small to pay the parallel
dispatch.  :func:`blend_flat` picks one by size (a blend loops over values,
not particles: its threshold is its own, :data:`BLEND_PARALLEL_MIN`).  The
time rule (which frames, which weights) is :mod:`flowseq.time_interp`'s;
this module only sums.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import prange

from ._jit import twins

__all__ = ["BLEND_PARALLEL_MIN", "blend_flat", "blend_flat_parallel", "blend_flat_serial"]

#: below this many values a blend runs on one thread (no parallel dispatch cost)
BLEND_PARALLEL_MIN = 1 << 21


def _blend_flat(out, a0, a1, a2, a3, w, k):  # pragma: no cover - compiled
    """``out = sum_j w[j] a_j`` over the first ``k`` (2..4) flat arrays."""
    for i in prange(out.size):
        v = w[0] * a0[i] + w[1] * a1[i]
        if k > 2:
            v += w[2] * a2[i]
            if k > 3:
                v += w[3] * a3[i]
        out[i] = v


#: :func:`_blend_flat` on the calling thread, and on numba's threads
blend_flat_serial, blend_flat_parallel = twins(_blend_flat)


def blend_flat(out: np.ndarray, arrays: Sequence[np.ndarray], weights: np.ndarray, k: int) -> None:
    """Fill ``out`` with the blend of the first ``k`` (2..4) of four flat ``arrays``.

    Parameters
    ----------
    out : (n,) float64 ndarray
        Filled in place.
    arrays : 4 flat (n,) arrays
        Of one dtype (float32 or float64); unused slots may repeat the first.
    weights : (4,) float64 ndarray
        The weights; only the first ``k`` are used.
    k : int
        How many arrays are blended, 2 to 4.
    """
    kernel = blend_flat_parallel if out.size >= BLEND_PARALLEL_MIN else blend_flat_serial
    kernel(out, arrays[0], arrays[1], arrays[2], arrays[3], weights, k)
