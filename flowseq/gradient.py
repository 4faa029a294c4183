"""The velocity gradient of a field at points: :func:`sample_gradient`.

The gradient is that of the trilinear interpolant :func:`flowseq.sample`
evaluates (the kernel is :mod:`flowseq.kernels.gradient`, the cell rule
:func:`flowseq.kernels.locate.locate_cell`).  A transient field is blended in
time with the same weights as its velocity.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import FlowseqError
from .field import VELOCITY
from .kernels import args as _args
from .kernels import gradient as _kg
from .kernels._jit import run
from .sampling import Sampler, sample_points
from .source import FieldSource
from .status import STATUS_DTYPE
from .time_interp import as_time

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["sample_gradient", "GradientSampler"]


class GradientSampler(Sampler):
    """Repeated sampling of the velocity gradient of a field (see :func:`sample_gradient`).

    Parameters
    ----------
    field : xr.Dataset or field source
        A steady field or a transient source such as a ``FlowSequence``.
    name : str
        The vector variable (default ``"U_fluid"``).
    """

    def __init__(self, field: xr.Dataset | FieldSource, name: str = VELOCITY) -> None:
        super().__init__(field, name, interpolate_run=True)

    def __call__(self, points: ArrayLike, time: float | None = None) -> np.ndarray:
        """``(N, 3, 3)`` float64 ``[:, i, j] = du_i/dx_j`` at ``points`` (``(3, 3)`` for a single point)."""
        pts, single = sample_points(points)
        if self._steady is not None:
            fr, tw, nf, scalar = self._steady
        else:
            if time is None:
                raise FlowseqError("a FlowSequence needs a time: pass time=... to sample_gradient()")
            fr, tw, nf, scalar = self._prepare(self.source.frames_at(as_time(time), [self.name], npoints=None))
        if scalar or fr[0].shape[1] != 3:
            raise FlowseqError(f"sample_gradient needs a vector variable; {self.name!r} is not one")
        n = pts.shape[0]
        out = np.empty((n, 3, 3))
        if n:
            status = np.empty(n, dtype=STATUS_DTYPE)
            params = _args.set_weights(self._params, tw, nf)
            nbad, nout, nwin = run(_kg.gradient, n, pts, fr, params, np.zeros(4), out, status)
            if nbad or nout or nwin:
                self._raise_status(status, pts, nbad, nout, nwin)
        return out[0] if single else out


def sample_gradient(field: xr.Dataset | FieldSource, points: ArrayLike, time: float | None = None) -> np.ndarray:
    """The fluid velocity gradient at ``points``: ``[:, i, j] = du_i/dx_j``.

    Parameters
    ----------
    field : xr.Dataset or field source
        A steady field, or a transient one such as a ``FlowSequence``, with ``U_fluid``.
    points : (N, 3) array_like
        Positions [length] within the grid (a single ``(3,)`` point is accepted).
    time : float, optional
        [time]; required for a transient field, ignored for a steady one.

    Returns
    -------
    (N, 3, 3) float64 ndarray
        [1/time]; ``(3, 3)`` for a single point.

    Raises
    ------
    ParticleInputError
        A point outside the grid or with a non-finite coordinate.

    Notes
    -----
    The exact gradient of the trilinear interpolant of :func:`flowseq.sample`
    between the cell centres.  In the half cell between the outermost centre
    and a face, where ``sample`` holds the value along that axis, the
    derivative along it is the slope of the outermost full cell (the
    one-sided difference of the two outermost centres, blended over the
    other axes like the value); the derivatives along the other axes are
    those of the held value.  On an axis with a single cell the derivative
    along it is 0.  The gradient is therefore exact for a linear field
    everywhere on the grid, and continuous.  A transient field's gradient
    is the time blend of the frames' gradients, with the velocity's weights.

    Examples
    --------
    >>> import numpy as np, flowseq
    >>> grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    >>> x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    >>> u = np.stack([2.0 * y, np.zeros_like(x), np.zeros_like(x)], axis=-1)   # simple shear, rate 2
    >>> g = flowseq.sample_gradient(flowseq.make_field(grid, {"U_fluid": u}), [0.05, 0.5, 0.97])
    >>> np.round(g, 12).tolist()
    [[0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    """
    return GradientSampler(field)(points, time)
