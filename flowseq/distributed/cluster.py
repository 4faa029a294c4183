"""The dask cluster for ``flowseq track --dask``: :func:`client_for`, a local cluster or a scheduler's address."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from ..errors import FlowseqError
from ._compat import import_distributed
from ._tasks import THREADS_ENV

if TYPE_CHECKING:  # pragma: no cover
    import distributed

__all__ = ["client_for", "WORKER_ENV"]

#: environment of the worker processes :func:`client_for` starts: one numba thread per task.
#: (Not ``NUMBA_NUM_THREADS`` itself: a spawned worker may import numba, while re-importing the
#: ``__main__`` script, before the nanny sets its environment, and numba then refuses a different
#: ``NUMBA_NUM_THREADS`` at its next compilation; distributed already sets ``OMP_NUM_THREADS=1``.)
WORKER_ENV = {THREADS_ENV: "1"}


def client_for(scheduler: str, n_workers: int | None = None, **cluster_kwargs: object) -> distributed.Client:
    """The ``dask.distributed.Client`` for ``flowseq track --dask SCHEDULER``.

    Parameters
    ----------
    scheduler : str
        ``"local"``: start a :class:`~distributed.LocalCluster` of worker
        processes with one thread each, whose flowseq kernels use one numba
        thread (:data:`WORKER_ENV`); closing the client stops it.
        Otherwise the address of a running scheduler, e.g.
        ``"tcp://10.0.0.5:8786"``; its workers are set up by whoever started
        them (start them with ``NUMBA_NUM_THREADS`` or ``FLOWSEQ_NUMBA_THREADS``
        set to the cores per worker divided by its threads).
    n_workers : int, optional
        Worker processes of the local cluster (default: one per core).
        Only for ``"local"``.
    **cluster_kwargs
        Further keywords for ``LocalCluster`` (e.g. ``memory_limit``).

    Returns
    -------
    distributed.Client
        Close it (``client.close()`` or ``with client:``) when done.

    Raises
    ------
    FlowseqError
        An empty scheduler, ``n_workers`` with an address, a bad
        ``n_workers``, or a scheduler that cannot be reached.
    """
    distributed = import_distributed()
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise FlowseqError(
            f"the dask scheduler must be 'local' or an address such as tcp://host:8786, got {scheduler!r}"
        )
    scheduler = scheduler.strip()
    if scheduler == "local":
        if n_workers is None:
            n_workers = os.cpu_count() or 1
        if isinstance(n_workers, bool) or not isinstance(n_workers, (int, np.integer)) or n_workers < 1:
            raise FlowseqError(f"n_workers must be a whole number >= 1, got {n_workers!r}")
        env = dict(WORKER_ENV)
        env.update(cluster_kwargs.pop("env", {}) or {})
        kwargs = {"threads_per_worker": 1, "processes": True, "dashboard_address": ":0", "env": env}
        kwargs.update(cluster_kwargs)
        return distributed.Client(n_workers=int(n_workers), **kwargs)
    if n_workers is not None:
        raise FlowseqError(
            f"n_workers={n_workers!r} is for --dask local; the scheduler {scheduler} has the workers that were "
            "started for it"
        )
    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        return distributed.Client(address, timeout=cluster_kwargs.pop("timeout", 10), **cluster_kwargs)
    except (OSError, TimeoutError) as exc:
        raise FlowseqError(
            f"cannot reach the dask scheduler at {address} ({exc}); start one with `dask scheduler` and "
            "`dask worker ADDRESS`, or use 'local' for a cluster on this machine"
        ) from None
