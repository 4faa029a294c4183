"""dask and distributed as optional dependencies: imported on demand, a clear message when missing."""

from __future__ import annotations

import sys
from types import ModuleType

import numpy as np

from ..errors import FlowseqError

__all__ = ["is_dask_collection", "import_dask_array", "import_distributed"]


def _dask_missing(exc: ImportError) -> FlowseqError:
    return FlowseqError(
        f"dask support needs the optional packages dask and distributed ({exc}); "
        'install them with pip install "flowseq[dask]" (or pip install "dask[array]" distributed)'
    )


def import_dask_array() -> ModuleType:
    """``dask.array``, or a :class:`~flowseq.errors.FlowseqError` saying how to install it."""
    try:
        import dask.array as da
    except ImportError as exc:
        raise _dask_missing(exc) from None
    return da


def import_distributed() -> ModuleType:
    """``distributed``, or a :class:`~flowseq.errors.FlowseqError` saying how to install it."""
    try:
        import distributed
    except ImportError as exc:
        raise _dask_missing(exc) from None
    return distributed


def is_dask_collection(x: object) -> bool:
    """Whether ``x`` is a dask collection (a dask array, or an xarray object backed by one).

    Cheap enough for every :meth:`~flowseq.DragForce.compute` call: a numpy
    array, or any object when dask has not been imported, answers ``False``
    without importing dask.
    """
    if type(x) is np.ndarray or "dask" not in sys.modules:
        return False
    from dask.base import is_dask_collection as _is_collection

    return bool(_is_collection(x))
