"""Spatial sampling: the value of any field variable at arbitrary points.

:func:`sample` (and :class:`Sampler`, which keeps the prepared arrays for
repeated calls) evaluates a vector (``U_fluid``, ...) or scalar
(``rho_fluid``, ...) variable of a steady field or a transient field source at
N points, with the rules of SPEC §5:

- ``interpolate_run=True``: trilinear between cell centres
  ``lo + (k + 0.5) h``.  In the half cell between the outermost centre and
  the grid face the value is held constant along that axis, and an axis with
  a single cell is constant throughout.
- ``interpolate_run=False``: the value of the bin ``floor((p - lo)/h)``
  holding the point (a point on the ``hi`` face is in the last bin).

Points must lie within the grid (up to a rounding tolerance of ``1e-9`` of
the extent); a point outside is an error naming it and the grid's bounds.
The kernel is :mod:`flowseq.kernels.sample`; the drag computation
(:class:`flowseq.DragForce`) uses the same cell location and gather.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import FieldError, FlowseqError, OutsideWindowError, ParticleInputError
from .kernels import args as _args
from .kernels import sample as _ks
from .kernels._jit import run
from .source import FieldSource, as_source, pack_frames
from .status import NONFINITE, OUTSIDE_GRID, OUTSIDE_WINDOW, STATUS_DTYPE, first_error, tally
from .time_interp import as_time

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["sample", "Sampler", "sample_points"]


def _fmt(v) -> str:
    return ", ".join(f"{float(x):.6g}" for x in v)


class Sampler:
    """Repeated sampling of one variable of a field.

    Parameters
    ----------
    field : xr.Dataset or field source
        A steady field, or a transient source such as a ``FlowSequence``
        (see :class:`flowseq.force.SteadySource` for the protocol).
    name : str
        The variable, e.g. ``"U_fluid"`` or ``"rho_fluid"``.
    interpolate_run : bool
        Trilinear (``True``) or bin value (``False``).

    A steady field's array is prepared once here; calls then cost only the
    kernel.
    """

    def __init__(self, field: xr.Dataset | FieldSource, name: str, interpolate_run: bool = True) -> None:
        self.source = as_source(field)
        self.grid = self.source.grid
        self.name = str(name)
        if self.name not in set(self.source.variables):
            raise FieldError(
                f"the field has no variable {self.name!r}; it has {', '.join(sorted(map(str, self.source.variables))) or 'none'}"
            )
        self.interpolate_run = bool(interpolate_run)
        root = self.grid.root
        tol = tuple(float(v) for v in 1e-9 * np.maximum(np.abs(root.hi - root.lo), 1.0))
        self._params = _args.pack(self.grid.kernel_geometry(), phys=tol, flags=(self.interpolate_run,))
        self._steady = None
        if not self.source.is_transient:
            self._steady = self._prepare(self.source.frames_at(None, [self.name], npoints=None))

    def _prepare(self, terms):
        fr = pack_frames(terms, self.grid, [self.name])
        arrays = fr.arrays[self.name]
        scalar = arrays[0].ndim == 1
        if scalar:
            arrays = tuple(a.reshape(-1, 1) for a in arrays)
        return arrays, fr.weights, fr.n, scalar

    def _raise_status(self, status, pts, nbad: int, nout: int, nwin: int) -> None:
        counts = tally((NONFINITE, OUTSIDE_GRID, OUTSIDE_WINDOW), (nbad, nout, nwin))
        code, i, count = first_error(counts, status)
        if code == NONFINITE:
            raise ParticleInputError(f"point {i} ({_fmt(pts[i])}) has a non-finite coordinate; points must be finite")
        g = self.grid
        if code == OUTSIDE_GRID:
            root = g.root
            raise ParticleInputError(
                f"point {i} ({_fmt(pts[i])}) lies outside the grid, which covers ({_fmt(root.lo)}) .. ({_fmt(root.hi)}) "
                f"({count} point(s) outside); sample only points within the grid"
            )
        raise OutsideWindowError(
            f"point {i} ({_fmt(pts[i])}) needs cells outside the field's window ({_fmt(g.lo)}) .. ({_fmt(g.hi)}) "
            f"(cells {g.offset} + {g.shape} of the whole grid; {count} point(s)); read a larger window or halo"
        )

    def __call__(self, points: ArrayLike, time: float | None = None) -> np.ndarray:
        """Values at ``points`` ((N, 3) or a single (3,) point) [units of the variable].

        Returns ``(N, 3)`` for a vector, ``(N,)`` for a scalar (``(3,)`` or
        ``()`` for a single point), float64.
        """
        pts, single = sample_points(points)
        if self._steady is not None:
            fr, tw, nf, scalar = self._steady
        else:
            if time is None:
                raise FlowseqError("a FlowSequence needs a time: pass time=... to sample()")
            t = as_time(time)
            fr, tw, nf, scalar = self._prepare(self.source.frames_at(t, [self.name], npoints=pts.shape[0]))
        out = np.empty((pts.shape[0], fr[0].shape[1]))
        n = pts.shape[0]
        if n:
            status = np.empty(n, dtype=STATUS_DTYPE)
            params = _args.set_weights(self._params, tw, nf)
            nbad, nout, nwin = run(_ks.sample, n, pts, fr, params, out, status)
            if nbad or nout or nwin:
                self._raise_status(status, pts, nbad, nout, nwin)
        if scalar:
            out = out[:, 0]
        return out[0] if single else out


def sample_points(points: ArrayLike) -> tuple[np.ndarray, bool]:
    """Sampling points as a C-contiguous ``(N, 3)`` float32/float64 array, and whether one ``(3,)`` point was given."""
    pts = np.asarray(points)
    single = pts.ndim == 1 and pts.shape == (3,)
    if single:
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype.kind not in "fiu":
        raise ParticleInputError(f"points must be an array of numbers with shape (N, 3), got {pts.dtype} {pts.shape}")
    if pts.dtype not in (np.float32, np.float64):
        pts = pts.astype(np.float64)
    return np.ascontiguousarray(pts), single


def sample(
    field: xr.Dataset | FieldSource,
    name: str,
    points: ArrayLike,
    interpolate_run: bool = True,
    time: float | None = None,
) -> np.ndarray:
    """Sample the field variable ``name`` at ``points``.

    Parameters
    ----------
    field : xr.Dataset or field source
        A steady field, or a transient one such as a ``FlowSequence``.
    name : str
        Variable name: a vector such as ``"U_fluid"`` or a scalar such as
        ``"rho_fluid"``.
    points : (N, 3) array_like
        Positions [length] within the grid (a single ``(3,)`` point is accepted).
    interpolate_run : bool
        ``True`` (default): trilinear between cell centres, held constant in
        the half cells next to the faces and along single-cell axes;
        ``False``: the value of the bin holding the point.
    time : float, optional
        [time]; required for a transient field, ignored for a steady one.

    Returns
    -------
    ndarray
        ``(N, 3)`` for a vector, ``(N,)`` for a scalar; float64.

    Raises
    ------
    ParticleInputError
        A point outside the grid (naming it and the grid's bounds) or with a
        non-finite coordinate.
    FieldError
        ``name`` is not a variable of the field.

    Notes
    -----
    Along each axis, with ``t = (p - lo)/h - 0.5``, ``i = floor(t)`` and
    ``f = t - i``, the value is ``(1 - f) v_i + f v_{i+1}``; ``t <= 0`` uses
    ``v_0`` and ``t >= n - 1`` uses ``v_{n-1}``.  The three axes combine to
    the usual trilinear blend of the 8 surrounding centres.  For repeated
    sampling of one variable use :class:`Sampler`.

    Examples
    --------
    >>> import numpy as np, flowseq
    >>> grid = flowseq.Grid((0, 0, 0), (4, 1, 1), (4, 1, 1))
    >>> x, _, _ = grid.centers()
    >>> rho = np.broadcast_to(x[:, None, None], grid.shape).copy()   # rho = x at the centres
    >>> field = flowseq.make_field(grid, {"rho_fluid": rho})
    >>> flowseq.sample(field, "rho_fluid", [[0.2, 0.5, 0.5], [1.7, 0.5, 0.5], [3.9, 0.1, 0.9]])
    array([0.5, 1.7, 3.5])
    """
    return Sampler(field, name, interpolate_run)(points, time)
