"""The one check of particle input: positions, velocities, radii and per-particle values.

Every entry point that takes particles (``DragForce.compute``,
``fluid_velocity``, :func:`flowseq.sample`, :func:`flowseq.track`, the dask
layer) checks them here, so that the same mistake gives the same message
everywhere:

- :func:`as_particle_array`, the shape and dtype of one array (an ndarray,
  or a dask array left lazy when ``lazy=True``);
- :func:`particle_arrays`, the three arrays of a drag call, made C-contiguous
  and of one dtype for the kernels (no copy when they already are);
- :func:`as_vectors` / :func:`as_per_particle`, the float64, finite,
  copied inputs of the tracker;
- :func:`check_out`, a caller's output array.

Non-finite values and negative radii on the hot path are found by the
kernels themselves (a per-particle status, :mod:`flowseq.status`); the
checks here cost nothing per particle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import FlowseqError, ParticleInputError

if TYPE_CHECKING:
    import dask.array as da

__all__ = [
    "FLOAT_TYPES",
    "as_particle_array",
    "particle_arrays",
    "as_vectors",
    "as_per_particle",
    "check_out",
    "fmt_point",
]

#: the storage types the kernels take as they are
FLOAT_TYPES = (np.dtype(np.float32), np.dtype(np.float64))
_F64 = np.dtype(np.float64)


def fmt_point(row: Iterable[float]) -> str:
    """``(x, y, z)`` with 6 significant digits, for messages."""
    return "(" + ", ".join(f"{float(v):.6g}" for v in row) + ")"


def _is_lazy(value) -> bool:
    import sys

    if "dask" not in sys.modules:
        return False
    from dask import is_dask_collection

    return bool(is_dask_collection(value))


def as_particle_array(name: str, value: ArrayLike, ndim: int, *, lazy: bool = False) -> np.ndarray | da.Array:
    """``value`` as an array of numbers of shape ``(N, 3)`` (``ndim=2``) or ``(N,)`` (``ndim=1``).

    Parameters
    ----------
    name : str
        What the array is, for messages (``"positions"``, ``"radii"``, ...).
    value : array_like
        The input; an ``xarray.DataArray`` gives its data.
    ndim : {1, 2}
        ``2`` for per-particle vectors, ``1`` for per-particle scalars.
    lazy : bool
        Keep a dask array lazy (its chunk sizes must be known).

    Returns
    -------
    ndarray or dask array
        float32 and float64 are kept as they are, integers become float64.

    Raises
    ------
    ParticleInputError
        Not numbers, the wrong shape, or (lazy) unknown chunk sizes.
    """
    if type(value) is not np.ndarray and hasattr(value, "variable") and hasattr(value, "dims"):
        value = value.data  # xr.DataArray
    if lazy and _is_lazy(value):
        arr = value
        if any(math.isnan(c) for c in arr.chunks[0]):
            raise ParticleInputError(
                f"{name} has unknown chunk sizes (NaN, e.g. after boolean indexing); "
                f"call {name}.compute_chunk_sizes() first"
            )
    else:
        arr = value if type(value) is np.ndarray else np.asarray(value)
    dtype = np.dtype(arr.dtype)
    if dtype.kind not in "fiu":
        raise ParticleInputError(f"{name} must be an array of numbers, got dtype {dtype}")
    if arr.ndim != ndim or (ndim == 2 and arr.shape[1] != 3):
        want = "(N, 3)" if ndim == 2 else "(N,)"
        raise ParticleInputError(f"{name} must have shape {want}, got {arr.shape}")
    if dtype not in FLOAT_TYPES:
        arr = arr.astype(np.float64)
    return arr


def particle_arrays(
    positions: ArrayLike, velocities: ArrayLike, radii: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three arrays of a drag call: checked shapes, one dtype (float32 or float64), C-contiguous.

    Raises
    ------
    ParticleInputError
        A wrong shape, or arrays that describe different numbers of particles.
    """
    pos = as_particle_array("positions", positions, 2)
    vel = as_particle_array("velocities", velocities, 2)
    rad = as_particle_array("radii", radii, 1)
    n = pos.shape[0]
    if vel.shape[0] != n or rad.shape[0] != n:
        raise ParticleInputError(
            "positions, velocities and radii must describe the same particles: "
            f"got {n}, {vel.shape[0]} and {rad.shape[0]} rows"
        )
    if not (pos.dtype == vel.dtype == rad.dtype):
        pos, vel, rad = pos.astype(np.float64), vel.astype(np.float64), rad.astype(np.float64)
    return np.ascontiguousarray(pos), np.ascontiguousarray(vel), np.ascontiguousarray(rad)


def as_points(name: str, value: ArrayLike) -> np.ndarray:
    """Positions as a C-contiguous ``(N, 3)`` float32/float64 array (finiteness is the kernels' check)."""
    return np.ascontiguousarray(as_particle_array(name, value, 2))


def as_vectors(name: str, value: ArrayLike, n: int | None) -> np.ndarray:
    """A float64 ``(N, 3)`` copy of ``value``, finite; a single ``(3,)`` row is accepted when ``n`` is 1 or None.

    Raises
    ------
    ParticleInputError
        Not numbers, the wrong shape or row count, or a non-finite row (naming the particle).
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParticleInputError(f"{name} must be an (N, 3) array of numbers") from None
    if arr.ndim == 1 and arr.shape[0] == 3 and n in (None, 1):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ParticleInputError(f"{name} must have shape (N, 3), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ParticleInputError(f"{name} has {arr.shape[0]} rows but positions has {n}; give one row per particle")
    if not np.isfinite(arr).all():  # (the row-wise test only to name the particle: it is 10x slower)
        i = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ParticleInputError(f"{name} of particle {i} is not finite: {arr[i].tolist()}")
    return arr


def as_per_particle(name: str, value: ArrayLike, n: int, what: str) -> np.ndarray:
    """A float64 ``(n,)`` array from a number or one value per particle, each positive and finite.

    Raises
    ------
    ParticleInputError
        Not numbers, the wrong length, or a value that is not positive and finite (naming the particle).
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParticleInputError(f"{name} must be a number or an (N,) array of numbers") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ParticleInputError(f"{name} must be a number or have shape ({n},), got {arr.shape}")
    bad = ~(np.isfinite(arr) & (arr > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ParticleInputError(f"{name} of particle {i} is {float(arr[i])!r}; {what} must be positive and finite")
    return arr


def check_out(out: np.ndarray | None, n: int, name: str = "out") -> np.ndarray:
    """A caller's ``(n, 3)`` float64 output array, or a new one when ``out`` is None.

    Raises
    ------
    FlowseqError
        Not a C-contiguous, writeable float64 array of shape ``(n, 3)``.
    """
    if out is None:
        return np.empty((n, 3))
    if not isinstance(out, np.ndarray) or out.dtype != _F64 or out.shape != (n, 3):
        got = f"{out.dtype} array of shape {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
        raise FlowseqError(f"{name} must be a float64 array of shape ({n}, 3), got {got}")
    if not out.flags.c_contiguous or not out.flags.writeable:
        raise FlowseqError(f"{name} must be a C-contiguous, writeable array (e.g. np.empty((N, 3)))")
    return out
