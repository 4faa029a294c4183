"""The scalar arguments of a kernel call, packed into one float64 vector.

A numba parallel loop takes arrays and plain scalars, not tuples, so the
scalar groups of a call (the grid geometry, the time weights, the region,
the drag law, the physical constants and the flags) travel to the kernels
as one vector with the fixed layout below, built by :func:`pack` (once per
``DragForce``; only the weights change per call, :func:`set_weights`), and
are unpacked into tuples once per block by :func:`unpack`.

=========  =======================================================
slots      what
=========  =======================================================
0-17       grid: origin, spacing, root shape, offset, shape, root hi
           (:meth:`flowseq.grid.Grid.kernel_geometry`)
18-21      time weights of the 4 frame slots
22         number of frames used (1..4)
23-31      region: code, 8 parameters
32-36      drag law: code, 4 parameters
37-40      physics: viscosity, constant density, attenuate, smallest bin
           (sampling: the 3 outside-grid tolerances, then 0)
41-44      flags (1.0 / 0.0)
=========  =======================================================

Integers (cell counts, codes) are stored exactly (all well below 2**53).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from ._jit import SCALAR

__all__ = ["N_PARAMS", "pack", "set_weights", "unpack"]

#: length of the parameter vector
N_PARAMS = 45
_W = 18
_NF = 22
_REGION = 23
_LAW = 32
_PHYS = 37
_FLAGS = 41


def pack(
    geom: tuple,
    region: tuple[int, Sequence[float]] | None = None,
    law: tuple[int, Sequence[float]] | None = None,
    phys: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    flags: Sequence[bool] = (),
) -> np.ndarray:
    """The parameter vector of a call (weights: one frame of weight 1 until :func:`set_weights`)."""
    p = np.zeros(N_PARAMS)
    p[0:18] = [v for part in geom for v in part]
    p[_W] = 1.0
    p[_NF] = 1.0
    if region is not None:
        p[_REGION] = region[0]
        p[_REGION + 1 : _REGION + 9] = region[1]
    if law is not None:
        p[_LAW] = law[0]
        p[_LAW + 1 : _LAW + 5] = law[1]
    p[_PHYS : _PHYS + len(phys)] = phys
    p[_FLAGS : _FLAGS + len(flags)] = [1.0 if f else 0.0 for f in flags]
    return p


def set_weights(params: np.ndarray, weights: Sequence[float], n: int) -> np.ndarray:
    """A copy of ``params`` with the time weights of a call."""
    p = params.copy()
    p[_W : _W + 4] = weights
    p[_NF] = n
    return p


@njit(**SCALAR)
def unpack(p):
    """``(geom, weights, nframes, region, law, phys, flags)`` tuples from a parameter vector."""
    geom = (
        (p[0], p[1], p[2]),
        (p[3], p[4], p[5]),
        (int(p[6]), int(p[7]), int(p[8])),
        (int(p[9]), int(p[10]), int(p[11])),
        (int(p[12]), int(p[13]), int(p[14])),
        (p[15], p[16], p[17]),
    )
    tw = (p[_W], p[_W + 1], p[_W + 2], p[_W + 3])
    r = _REGION
    region = (int(p[r]), (p[r + 1], p[r + 2], p[r + 3], p[r + 4], p[r + 5], p[r + 6], p[r + 7], p[r + 8]))
    law = (int(p[_LAW]), (p[_LAW + 1], p[_LAW + 2], p[_LAW + 3], p[_LAW + 4]))
    phys = (p[_PHYS], p[_PHYS + 1], p[_PHYS + 2], p[_PHYS + 3])
    flags = (p[_FLAGS] != 0.0, p[_FLAGS + 1] != 0.0, p[_FLAGS + 2] != 0.0, p[_FLAGS + 3] != 0.0)
    return geom, tw, int(p[_NF]), region, law, phys, flags
