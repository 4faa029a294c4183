"""Dask support: drag on chunked particle arrays, tracking spread over a dask cluster.

Particles are independent in one-way coupling, so cutting a particle set
into chunks and treating each chunk on its own gives exactly the answers of
one call over all of them.  This package holds

- :func:`is_dask_collection`, the cheap test with which
  :meth:`flowseq.DragForce.compute` hands dask inputs over to
  :func:`compute_dask` (:mod:`~flowseq.distributed._compat`, with the
  optional imports);
- :func:`compute_dask`, the drag on dask arrays of particles: the fused
  kernel runs once per particle chunk, on the workers, and the result is a
  lazy ``(N, 3)`` dask array chunked like the positions (nothing is gathered
  into one process) (:mod:`~flowseq.distributed.drag`);
- :func:`track_dask`, :func:`flowseq.track` run chunk by chunk on a
  ``dask.distributed`` cluster and concatenated along ``trajectory`` in the
  particles' order (``flowseq track --dask SCHEDULER``)
  (:mod:`~flowseq.distributed.track`);
- :func:`client_for`, the ``dask.distributed.Client`` for a scheduler address
  or ``"local"`` (a :class:`~distributed.LocalCluster` of single-threaded
  worker processes) (:mod:`~flowseq.distributed.cluster`);
- how a drag reaches the workers (:mod:`~flowseq.distributed.shipping`): a
  :class:`~flowseq.DragForce` pickles itself (a sequence as its path and
  options), is broadcast once per client and drag, and each worker process
  unpickles it once and keeps it, with its frame cache, for the following
  chunks and time steps; and what every task runs its kernels under
  (:mod:`~flowseq.distributed._tasks`: numba's threads, indices made global).

dask and distributed are optional dependencies (``pip install
"flowseq[dask]"``); they are imported only inside the functions that need
them.
"""

from __future__ import annotations

from ._compat import is_dask_collection
from ._tasks import THREADS_ENV
from .cluster import WORKER_ENV, client_for
from .drag import compute_dask
from .track import track_dask

__all__ = [
    "is_dask_collection",
    "compute_dask",
    "track_dask",
    "client_for",
    "WORKER_ENV",
    "THREADS_ENV",
]
