"""Drag on dask arrays of particles: :func:`compute_dask`, the fused kernel once per chunk, on the workers.

Particles are independent in one-way coupling, so each chunk computed on its
own gives, bit for bit, the forces of one call over all the particles.  The
result is a lazy ``(N, 3)`` dask array chunked like the positions; nothing is
gathered into one process.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import FlowseqError, ParticleInputError
from ..particles import as_particle_array
from ..time_interp import as_time
from ._compat import import_dask_array, is_dask_collection
from ._tasks import global_index, kernel_guard
from .shipping import landed, on_cluster, shipment_of

if TYPE_CHECKING:  # pragma: no cover
    import dask.array
    import distributed

    from ..force import DragForce

__all__ = ["compute_dask"]


def _aligned(positions, velocities, radii):
    """The three inputs as dask arrays chunked alike along the particles (axis 0), one chunk across."""
    da = import_dask_array()
    arrays = {
        "positions": as_particle_array("positions", positions, 2, lazy=True),
        "velocities": as_particle_array("velocities", velocities, 2, lazy=True),
        "radii": as_particle_array("radii", radii, 1, lazy=True),
    }
    n = [int(a.shape[0]) for a in arrays.values()]
    if len(set(n)) != 1:
        raise ParticleInputError(
            f"positions, velocities and radii must describe the same particles: got {n[0]}, {n[1]} and {n[2]} rows"
        )
    ref = next((a for a in arrays.values() if is_dask_collection(a)), None)
    if ref is None:
        raise FlowseqError("compute_dask needs at least one dask array among positions, velocities and radii")
    rows = ref.chunks[0]
    out = []
    for a in arrays.values():
        chunks = (rows, (3,)) if a.ndim == 2 else (rows,)
        if is_dask_collection(a):
            a = a if a.chunks == chunks else a.rechunk(chunks)
        else:
            a = da.from_array(a, chunks=chunks)
        out.append(a)
    return out


def _scheduler_client():
    """The distributed Client that will run a graph built now (the current one), or None (local schedulers)."""
    if "distributed" not in sys.modules:
        return None
    import dask
    from distributed import Client

    get = dask.base.get_scheduler()
    owner = get if isinstance(get, Client) else getattr(get, "__self__", None)
    return owner if isinstance(owner, Client) else None


def _drag_block(pos, vel, rad, shipment, time, block_info=None):
    """One chunk: the fused drag kernel on ``(c, 3)``, ``(c, 3)``, ``(c, 1)`` blocks."""
    drag = landed(shipment)
    start = int(block_info[0]["array-location"][0][0]) if block_info else 0
    try:
        with kernel_guard():
            return drag.compute(pos, vel, rad[:, 0], time=time)
    except FlowseqError as exc:
        raise global_index(exc, start) from None


def compute_dask(
    drag: DragForce,
    positions: ArrayLike | dask.array.Array,
    velocities: ArrayLike | dask.array.Array,
    radii: ArrayLike | dask.array.Array,
    time: float | None = None,
    out: None = None,
    *,
    client: distributed.Client | None = None,
) -> dask.array.Array:
    """Drag forces on dask arrays of particles, one kernel call per chunk, on the workers.

    Parameters
    ----------
    drag : DragForce
        Its field may be steady or a :class:`~flowseq.FlowSequence`.
    positions, velocities : (N, 3) dask array or array_like
        [length], [length/time].  At least one of the three inputs is a dask
        array; the others are cut to its chunks along the particles (axis 0;
        the first dask array among positions, velocities, radii sets them),
        and a chunking across the 3 components is merged.
    radii : (N,) dask array or array_like
        [length], >= 0.
    time : float, optional
        [time]; required for a transient field or with an MRF.
    out : None
        Not supported (the result is lazy); present so that
        ``DragForce.compute(..., out=)`` fails clearly.
    client : distributed.Client, optional
        The client that will compute the result.  Default: the current one
        (the default client, or the one of ``with client.as_current():``);
        with none, dask's local schedulers.

    Returns
    -------
    (N, 3) float64 dask array
        Lazy forces [mass length/time^2], chunked like the positions along
        axis 0, one chunk across the components.  Each chunk equals
        ``drag.compute`` on those particles, bit for bit.

    Raises
    ------
    ParticleInputError
        Wrong shapes, different numbers of rows, unknown chunk sizes (here);
        non-finite values or negative radii (when the chunk is computed; the
        particle index in the message counts over all particles).
    FlowseqError
        ``time`` missing for a transient field or an MRF, or ``out`` given.

    Notes
    -----
    With a ``dask.distributed`` client, the pickled drag (a steady field
    travels as its Dataset, a sequence as its path and options) is
    broadcast to the workers once per client and drag, and each worker
    process unpickles it once (:mod:`flowseq.distributed.shipping`); later
    calls at other times reuse it and its frame cache.  With dask's local
    schedulers the drag itself is used.  Give the cores either to worker processes (one
    thread each, as ``client_for("local")`` does) or to numba's threads in
    fewer workers, not to both, or they compete.

    Examples
    --------
    >>> import dask.array as da  # doctest: +SKIP
    >>> pos = da.random.default_rng(0).uniform(0, 1, (10_000_000, 3), chunks=(1_000_000, 3))  # doctest: +SKIP
    >>> forces = compute_dask(drag, pos, da.zeros_like(pos), da.full(len(pos), 1e-4, chunks=pos.chunks[0]))  # doctest: +SKIP
    >>> forces.sum(axis=0).compute()  # doctest: +SKIP
    """
    if out is not None:
        raise FlowseqError(
            "out= cannot be filled from dask arrays: the forces are a lazy dask array; compute it (or store it "
            "with dask.array.store) yourself, or pass numpy arrays to fill out="
        )
    if not callable(getattr(drag, "compute", None)):
        raise FlowseqError(f"compute_dask needs a flowseq.DragForce, got {type(drag).__name__}")
    t = as_time(time)
    if t is None and getattr(drag, "is_transient", False):
        raise FlowseqError("a FlowSequence needs a time: pass time=... to compute() / fluid_velocity()")
    if t is None and getattr(drag, "mrf", None):
        raise FlowseqError("an MRF region rotates with time: pass time=... to compute() / fluid_velocity()")
    pos, vel, rad = _aligned(positions, velocities, radii)
    da = import_dask_array()
    client = client if client is not None else _scheduler_client()
    # a distributed client: the drag is broadcast once; local schedulers use the drag itself
    shipment = shipment_of(drag)
    shipment = on_cluster(shipment, client) if client is not None else shipment
    return da.map_blocks(
        _drag_block,
        pos,
        vel,
        rad[:, None],
        shipment,
        t,
        dtype=np.float64,
        chunks=(pos.chunks[0], (3,)),
        meta=np.empty((0, 3), dtype=np.float64),
        token="flowseq-drag",
    )
