"""Per-particle status codes: what a kernel found for each particle, in one table.

Every kernel that evaluates particles writes one code per particle into an
``int8`` array (as Parcels' ``StatusCode`` does); the Python caller turns the
first error code into an exception that names the particle, without
rescanning the input.  ``DragForce.compute(..., status=array)`` and
``fluid_velocity(..., status=array)`` hand the codes to the caller.

=====================  ====  ==================================================
name                   code  meaning
=====================  ====  ==================================================
``OK``                 0     inside the region: the force was computed
``OUTSIDE_REGION``     1     outside the drag region: zero force, not an error
``OUTSIDE_WINDOW``     2     inside the region but the cells it needs are not in the window (+ halo)
``OUTSIDE_GRID``       3     (sampling) outside the field's grid
``NONFINITE``          4     a position, velocity or radius is NaN or infinite
``NEGATIVE_RADIUS``    5     the radius is negative
``MESH_CHECK``         6     ``check_mesh``: the particle is larger than the smallest bin
``EXITED``             7     (tracking) left the drag region in this step: its exit time was noted
``STOPPED``            8     (tracking) stopped since it left the region (``on_exit="stop"``): not moved
=====================  ====  ==================================================
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np

__all__ = ["StatusCode", "STATUS_DTYPE", "DRAG_COUNTS", "tally", "first_error"]

#: dtype of status arrays
STATUS_DTYPE = np.dtype(np.int8)


class StatusCode(enum.IntEnum):
    """The codes kernels write per particle (see the module docstring)."""

    OK = 0
    OUTSIDE_REGION = 1
    OUTSIDE_WINDOW = 2
    OUTSIDE_GRID = 3
    NONFINITE = 4
    NEGATIVE_RADIUS = 5
    MESH_CHECK = 6
    EXITED = 7
    STOPPED = 8


# plain ints for the kernels (numba reads module globals as compile-time constants)
OK = int(StatusCode.OK)
OUTSIDE_REGION = int(StatusCode.OUTSIDE_REGION)
OUTSIDE_WINDOW = int(StatusCode.OUTSIDE_WINDOW)
OUTSIDE_GRID = int(StatusCode.OUTSIDE_GRID)
NONFINITE = int(StatusCode.NONFINITE)
NEGATIVE_RADIUS = int(StatusCode.NEGATIVE_RADIUS)
MESH_CHECK = int(StatusCode.MESH_CHECK)
EXITED = int(StatusCode.EXITED)
STOPPED = int(StatusCode.STOPPED)

#: how many codes there are (the length of a kernel's count vector)
N_CODES = len(StatusCode)

#: the order in which errors are reported when several kinds occur in one call
ERROR_ORDER = (NONFINITE, NEGATIVE_RADIUS, OUTSIDE_GRID, OUTSIDE_WINDOW, MESH_CHECK)


#: the order of the counts the drag-type kernels return (drag, forces, tracker step)
DRAG_COUNTS = (OUTSIDE_WINDOW, NONFINITE, NEGATIVE_RADIUS, MESH_CHECK)


def tally(codes: Sequence[int], counts: Sequence[int]) -> np.ndarray:
    """The ``(N_CODES,)`` count vector from a kernel's counts of ``codes`` (in that order)."""
    out = np.zeros(N_CODES, dtype=np.int64)
    out[list(codes)] = counts
    return out


def first_error(
    counts: np.ndarray, status: np.ndarray, errors: Sequence[int] = ERROR_ORDER
) -> tuple[int, int, int] | None:
    """``(code, first particle index, how many)`` of the first error kind present, or None.

    Parameters
    ----------
    counts : (N_CODES,) int array
        How many particles got each code (the kernel's return value).
    status : (N,) int8 array
        The per-particle codes.
    errors : sequence of int
        The codes that are errors here, most important first.
    """
    for code in errors:
        if counts[code]:
            return code, int(np.flatnonzero(status == code)[0]), int(counts[code])
    return None
