"""Drag forces on particles from a steady or transient field: :class:`DragForce`.

This module holds

- :class:`SteadySource`, the *field-source protocol* (what ``DragForce`` and
  :func:`flowseq.sample` need from a field) and its implementation for a
  steady ``xr.Dataset``; :class:`~flowseq.sequence.FlowSequence` implements the
  same protocol for transient fields;
- :class:`DragForce`, configuration checked once at construction, then one
  fused numba pass per call (region test, gather, trilinear or bin value,
  time blend, MRF, drag law) — see :mod:`flowseq.kernels.drag`;
- :func:`read_particles` / :func:`write_forces`, the particle and force files
  of ``flowseq drag``, and :func:`~flowseq.drag.law_from_options`
  (re-exported from :mod:`flowseq.drag`).
"""

from __future__ import annotations

import sys
import warnings
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from .drag import DragLaw
from .errors import (
    FieldError,
    FlowseqError,
    FlowseqWarning,
    MeshCheckError,
    OutsideWindowError,
    ParticleInputError,
    RegionError,
    as_number,
    check_option,
)
from .field import DENSITY, VELOCITY
from .grid import Grid
from .kernels import args as _args
from .kernels import drag as _kd
from .kernels._jit import run
from .kernels.mrf import frozen_position, mrf_frame, mrf_row, region_of
from .particles import as_points, check_out, fmt_point, particle_arrays
from .regions import Region
from .source import FieldSource, Frames, as_source, pack_frames
from .status import (
    DRAG_COUNTS,
    ERROR_ORDER,
    NEGATIVE_RADIUS,
    NONFINITE,
    OUTSIDE_WINDOW,
    STATUS_DTYPE,
    first_error,
    tally,
)
from .time_interp import as_time

if TYPE_CHECKING:
    import xarray as xr

    from .mrf import MRF

# the per-call flag slots of the kernels' parameter vector (flowseq.kernels.args)
_WANT_FLUID = 44  # drag pass: also write the fluid velocity
_WANT_RHO = 43  # fluid pass: also sample the density

#: what happens to a particle in the region whose cells lie outside the field's window
Outside = Literal["error", "zero"]

__all__ = ["DragForce"]


# ==========================================================================
# particle errors


def _first_nonfinite(**arrays) -> tuple[int, str, float] | None:
    """The first particle index with a non-finite value: (index, array name, value)."""
    best = None
    for name, a in arrays.items():
        bad = ~np.isfinite(a)
        if a.ndim == 2:
            rows = np.flatnonzero(bad.any(axis=1))
        else:
            rows = np.flatnonzero(bad)
        if rows.size and (best is None or rows[0] < best[0]):
            i = int(rows[0])
            row = a[i]
            value = float(row[np.flatnonzero(~np.isfinite(row))[0]]) if a.ndim == 2 else float(row)
            best = (i, name, value)
    return best


# ==========================================================================
# DragForce

_NO_MRF = None  # no MRF region: the kernels' compilation without the MRF code
_NO_FLUID = np.zeros((1, 3))  # the kernel's fluid output when none is asked for
_NO_RHO = {
    np.dtype(t): np.zeros(1, dtype=t) for t in (np.float32, np.float64)
}  # the density slot without a density field


class DragForce:
    """Drag on particles from a steady or transient fluid field (``fix dragforce/field``).

    Parameters
    ----------
    field : xr.Dataset or FlowSequence
        A steady field (Dataset with ``U_fluid``) or any field source (see
        :class:`SteadySource` for the protocol), e.g. a ``FlowSequence``.
    model : DragLaw
        The drag law with its ``fluid_viscosity`` [length^2/time] and
        ``fluid_density`` [mass/length^3], e.g. ``SchillerNaumann(2e-4, 1000)``.
    region : Block, Cylinder, Cone or Sphere
        Only particles inside it (its true shape; the surface counts as
        inside) feel drag; all others get exactly zero.  Its bounding box
        must lie within the field's grid.
    attenuate : float
        Factor [-] (>= 0) applied to every force.
    interpolate_run : bool
        ``True``: trilinear between cell centres (held constant in the half
        cells at the faces); ``False``: the value of the bin holding the
        particle.
    check_mesh : bool
        Refuse particles (in the region) whose diameter exceeds the field's
        smallest bin size (:class:`~flowseq.errors.MeshCheckError`).
    use_density_field : bool
        Use the field's ``rho_fluid``, sampled like the velocity, instead of
        the model's constant ``fluid_density``.
    mrf : MRF or list of MRF, optional
        Rotating regions (SPEC §6): inside one, the particle position is
        rotated into the frozen-rotor field and the sampled velocity rotated
        back.  Needs ``time``.

    Notes
    -----
    For a particle at ``x`` with velocity ``v`` and radius ``r``:

    .. math::

        U = u(x) - v, \\quad Re = |U|\\,2r/\\nu, \\quad A = \\pi r^2,

        F = a \\cdot \\tfrac12 \\rho\\, C_d(Re)\\, A\\, |U|\\, U

    with ``a`` = ``attenuate``.  It is evaluated as
    ``F = a rho pi r nu (Cd Re)/4 U`` so that ``U = 0`` gives exactly 0; with
    ``nu = 0`` the law's Newton-regime ``Cd`` is used.

    Examples
    --------
    >>> import numpy as np, flowseq
    >>> grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    >>> u = np.zeros(grid.shape + (3,)); u[..., 0] = 1.0
    >>> field = flowseq.make_field(grid, {"U_fluid": u})
    >>> drag = flowseq.DragForce(field, flowseq.Stokes(1e-3, 1000.0), region=flowseq.Block(0, 1, 0, 1, 0, 1))
    >>> f = drag.compute(np.array([[0.5, 0.5, 0.5]]), np.zeros((1, 3)), np.array([1e-3]))
    >>> bool(np.isclose(f[0, 0], 3 * np.pi * 1.0 * 2e-3 * 1.0))   # 3 pi mu d U
    True
    """

    def __init__(
        self,
        field: xr.Dataset | FieldSource,
        model: DragLaw,
        *,
        region: Region,
        attenuate: float = 1.0,
        interpolate_run: bool = True,
        check_mesh: bool = False,
        use_density_field: bool = False,
        mrf: MRF | list[MRF] | tuple[MRF, ...] | None = None,
        outside: Outside = "error",
    ) -> None:
        self._args = (field, model)
        self._options = dict(
            region=region,
            attenuate=attenuate,
            interpolate_run=interpolate_run,
            check_mesh=check_mesh,
            use_density_field=use_density_field,
            mrf=mrf,
            outside=outside,
        )
        self.source = as_source(field)
        grid: Grid = self.source.grid
        self.grid = grid
        if not isinstance(model, DragLaw):
            raise FlowseqError(
                f"model must be a drag law such as flowseq.SchillerNaumann(fluid_viscosity, fluid_density), "
                f"got {type(model).__name__}"
            )
        self.model = model
        if not isinstance(region, Region):
            raise RegionError(f"region must be a Block, Cylinder, Cone or Sphere, got {type(region).__name__}")
        _check_in_grid("region", region, grid.root)
        self.region = region
        self.outside = check_option("outside", outside, Outside)
        att = as_number("attenuate", attenuate, nonnegative=True)
        self.attenuate = att
        self.interpolate_run = bool(interpolate_run)
        self.check_mesh = bool(check_mesh)
        self.use_density_field = bool(use_density_field)
        variables = set(self.source.variables)
        if VELOCITY not in variables:
            raise FieldError(
                f"the field has no {VELOCITY!r} (fluid velocity); it has {', '.join(sorted(variables)) or 'nothing'}"
            )
        if self.use_density_field and DENSITY not in variables:
            raise FieldError(
                f"use_density_field=True needs a {DENSITY!r} variable in the field; read it with "
                f"read_field(..., rho_file=...) (file_rho in a DEM script), or give the model a fluid_density instead"
            )
        if not self.use_density_field and model.fluid_density == 0.0:
            warnings.warn(
                f"{model!r} has fluid_density 0 and use_density_field is off: every drag force will be zero",
                FlowseqWarning,
                stacklevel=2,
            )
        self.mrf = _mrf_list(mrf, grid)
        self._names = (VELOCITY, DENSITY) if self.use_density_field else (VELOCITY,)
        # everything the kernels need, built once
        self._hmin = float(np.min(grid.spacing))
        geom = grid.kernel_geometry()
        rg = (int(region.kernel_code), region.kernel_params)
        law = (int(model.kernel_code), model.kernel_params)
        phys = (float(model.fluid_viscosity), float(model.fluid_density), att, self._hmin)
        base = (self.interpolate_run, self.use_density_field)
        self._drag_params = _args.pack(geom, rg, law, phys, base + (self.check_mesh,))
        self._fluid_params = _args.pack(geom, rg, law, phys, base)
        self._frames: Frames | None = None
        if not self.source.is_transient:
            self._frames = self._pack(self.source.frames_at(None, self._names, npoints=None))

    def __reduce__(self):
        """Pickled as its constructor arguments: a restored copy is built (and checked) afresh."""
        return (_rebuild_drag, (self._args, self._options))

    # -- properties --------------------------------------------------------
    @property
    def is_transient(self) -> bool:
        """Whether the field depends on time (``time`` is then required)."""
        return bool(self.source.is_transient)

    @property
    def storage_dtype(self) -> np.dtype | None:
        """dtype of the stored velocity (float32 or float64; ``None`` for a transient source, known per call)."""
        return None if self._frames is None else self._frames.dtype

    def __repr__(self) -> str:
        return (
            f"DragForce({self.model!r}, region={self.region!r}, attenuate={self.attenuate!r}, "
            f"interpolate_run={self.interpolate_run}, check_mesh={self.check_mesh}, "
            f"use_density_field={self.use_density_field}, mrf={len(self.mrf)} region(s), grid: {self.grid.describe()})"
        )

    # -- per call ----------------------------------------------------------
    def _pack(self, terms) -> Frames:
        fr = pack_frames(terms, self.grid, self._names)
        if not self.use_density_field:
            fr.arrays[DENSITY] = (_NO_RHO[fr.dtype],) * 4
        return fr

    def _frames_for(self, time, npoints: int) -> Frames:
        if self._frames is not None:
            return self._frames
        if time is None:
            raise FlowseqError("a FlowSequence needs a time: pass time=... to compute() / fluid_velocity()")
        return self._pack(self.source.frames_at(time, self._names, npoints=npoints))

    def _mrf_rows(self, time) -> np.ndarray | None:
        if not self.mrf:
            return _NO_MRF
        if time is None:
            raise FlowseqError("an MRF region rotates with time: pass time=... to compute() / fluid_velocity()")
        return np.stack([mrf_row(m.region, m.angular_velocity, m.velocity == "relative", time) for m in self.mrf])

    def compute(
        self,
        positions: ArrayLike,
        velocities: ArrayLike,
        radii: ArrayLike,
        time: float | None = None,
        out: np.ndarray | None = None,
        fluid_out: np.ndarray | None = None,
        status: np.ndarray | None = None,
    ) -> np.ndarray:
        """Drag force on each particle.

        Parameters
        ----------
        positions, velocities : (N, 3) array_like
            Particle positions [length] and velocities [length/time]
            (float32 or float64).  Dask arrays are computed chunk by chunk
            on their scheduler and give a lazy dask array back
            (:func:`flowseq.distributed.compute_dask`).
        radii : (N,) array_like
            Particle radii [length], >= 0.
        time : float, optional
            [time]; required for a transient field or with an MRF, ignored
            for a steady field.
        out : (N, 3) float64 ndarray, optional
            C-contiguous array to fill in place (and return).  Its contents
            are unspecified if an error is raised.
        fluid_out : (N, 3) float64 ndarray, optional
            Also fill this with the fluid velocity the drag used (what
            :meth:`fluid_velocity` returns: zero outside the region), in the
            same pass.
        status : (N,) int8 ndarray, optional
            Filled with each particle's :class:`~flowseq.status.StatusCode`
            (``OK``, ``OUTSIDE_REGION``, ``OUTSIDE_WINDOW`` with
            ``outside="zero"``, ...), also when an error is raised.

        Returns
        -------
        (N, 3) float64 ndarray
            Force [mass length/time^2]; exactly 0 for particles outside the region.

        Raises
        ------
        ParticleInputError
            Wrong shapes, a non-finite value or a negative radius (naming the
            first bad particle).
        MeshCheckError
            ``check_mesh=True`` and a particle in the region is larger than
            the smallest bin.
        OutsideWindowError
            A particle in the region needs cells outside the field's window
            (plus halo), with ``outside="error"``.
        """
        if _has_dask(positions, velocities, radii):
            if fluid_out is not None:
                raise FlowseqError("fluid_out= is not available with dask arrays; call fluid_velocity() instead")
            from .distributed import compute_dask

            return compute_dask(self, positions, velocities, radii, time=time, out=out)
        pos, vel, rad = particle_arrays(positions, velocities, radii)
        n = pos.shape[0]
        out = check_out(out, n)
        fluid = _NO_FLUID if fluid_out is None else check_out(fluid_out, n, "fluid_out")
        if fluid_out is not None and np.shares_memory(fluid, out):
            raise FlowseqError("fluid_out and out must be different arrays")
        status = _check_status(status, n)
        t = as_time(time)
        params, frames, mrf = self.kernel_inputs(t, n)
        if n == 0:
            return out
        params[_WANT_FLUID] = 1.0 if fluid_out is not None else 0.0
        counts = run(_kd.drag, n, (pos, vel, rad), frames, params, mrf, (out, fluid, status))
        nwin, nbad, nneg, nmesh = counts
        if nwin or nbad or nneg or nmesh:
            self._raise_status(tally(DRAG_COUNTS, counts), status, pos, vel, rad, t)
        return out

    def kernel_inputs(self, time: float | None, n: int) -> tuple[np.ndarray, tuple, np.ndarray | None]:
        """What the drag pass needs at ``time`` for ``n`` particles: ``(params, frames, mrf)``.

        The groups of :mod:`flowseq.kernels.drag` (``params`` a fresh copy with
        the time weights set), for :meth:`compute` and for kernels that fuse
        the drag pass into more work (the tracker's step,
        :mod:`flowseq.kernels.step`).
        """
        fr = self._frames_for(time, n)
        mrf = self._mrf_rows(time)
        return _args.set_weights(self._drag_params, fr.weights, fr.n), _kernel_frames(fr), mrf

    def raise_for_status(
        self,
        counts: np.ndarray,
        status: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        time: float | None = None,
    ) -> None:
        """Raise the error :meth:`compute` raises for these particles, from a drag kernel's status codes.

        ``counts`` holds how many particles got each code (length
        ``N_CODES``), ``status`` the per-particle codes; nothing is raised
        when no error code is present (``OUTSIDE_WINDOW`` with ``outside="zero"`` is none).
        """
        self._raise_status(counts, status, positions, velocities, radii, time)

    def _raise_status(self, tally, status, pos, vel=None, rad=None, time=None) -> None:
        """The error of the first bad particle, from the kernel's status codes (or nothing, for ``outside="zero"``)."""
        errors = [c for c in ERROR_ORDER if not (c == OUTSIDE_WINDOW and self.outside == "zero")]
        found = first_error(tally, status, errors)
        if found is None:
            return
        code, i, count = found
        if code == NONFINITE:
            arrays = {"positions": pos} if vel is None else {"positions": pos, "velocities": vel, "radii": rad}
            _, name, value = _first_nonfinite(**{k: v[i : i + 1] for k, v in arrays.items()})
            more = f" ({count} particle(s) affected)" if vel is not None else ""
            what = "positions, velocities and radii" if vel is not None else "positions"
            raise ParticleInputError(
                f"particle {i}: {name} has the non-finite value {value!r}{more}; {what} must be finite"
            )
        if code == NEGATIVE_RADIUS:
            raise ParticleInputError(
                f"particle {i}: radius {float(rad[i])!r} is negative ({count} particle(s)); radii must be >= 0"
            )
        if code == OUTSIDE_WINDOW:
            g = self.grid
            when = f" at t={time:g}" if time is not None else ""
            where = f"{fmt_point(pos[i])}{when} is inside the drag region but outside"
            rows = self._mrf_rows(time) if self.mrf and time is not None else None
            point = [float(v) for v in pos[i]]
            m = region_of(rows, *point) if rows is not None else -1  # the kernels' rule: their rotor, if any
            if m >= 0:  # its field is read where the frozen rotor is
                sample = frozen_position(mrf_frame(rows, m), *point)
                where = (
                    f"{fmt_point(pos[i])}{when} is in a rotating region, and the field is read at its rotated "
                    f"position {fmt_point(sample)}, which is outside"
                )
            raise OutsideWindowError(
                f"particle {i} at {where} the field's window "
                f"{fmt_point(g.lo)} .. {fmt_point(g.hi)} (cells {g.offset} + {g.shape} of the whole grid; "
                f"{count} particle(s)); read a window (plus halo) that covers this rank's particles, or pass "
                f"outside='zero' to give such particles zero force"
            )
        hmin = self._hmin
        d = float(2.0 * rad[i])
        raise MeshCheckError(
            f"check_mesh: particle {i} in the region has diameter {d:.6g}, larger than the smallest bin size "
            f"{hmin:.6g} of the field's grid ({count} particle(s) too large); use a coarser grid, "
            "smaller particles, or check_mesh=False"
        )

    def _fluid(self, positions, time, want_rho: bool, status=None):
        pos = as_points("positions", positions)
        n = pos.shape[0]
        status = _check_status(status, n)
        t = as_time(time)
        fr = self._frames_for(t, n)
        mrf = self._mrf_rows(t)
        out_u = np.empty((n, 3))
        out_rho = np.empty(n if want_rho else 1)
        if n:
            params = _args.set_weights(self._fluid_params, fr.weights, fr.n)
            params[_WANT_RHO] = 1.0 if want_rho else 0.0
            nwin, nbad = run(_kd.fluid, n, pos, _kernel_frames(fr), params, mrf, out_u, out_rho, status)
            if nwin or nbad:
                self._raise_status(tally((OUTSIDE_WINDOW, NONFINITE), (nwin, nbad)), status, pos, time=t)
        return out_u, out_rho

    def fluid_velocity(
        self, positions: ArrayLike, time: float | None = None, status: np.ndarray | None = None
    ) -> np.ndarray:
        """The fluid velocity the drag sees at each position.

        Parameters
        ----------
        positions : (N, 3) array_like
            [length].
        time : float, optional
            As for :meth:`compute`.
        status : (N,) int8 ndarray, optional
            As for :meth:`compute`.

        Returns
        -------
        (N, 3) float64 ndarray
            [length/time]: the sampled (time-blended, MRF-rotated) velocity
            for positions inside the region, 0 outside it (where particles do
            not see the fluid).  To sample the field anywhere on its grid use
            :func:`flowseq.sample`.
        """
        return self._fluid(positions, time, False, status)[0]

    def fluid_density(
        self, positions: ArrayLike, time: float | None = None, status: np.ndarray | None = None
    ) -> np.ndarray:
        """The fluid density the drag uses at each position: (N,) [mass/length^3], 0 outside the region."""
        return self._fluid(positions, time, True, status)[1]


def _kernel_frames(fr: Frames) -> tuple:
    """The drag kernels' frames group: the velocity frames and the density frames."""
    return fr.arrays[VELOCITY], fr.arrays[DENSITY]


def _check_status(status, n: int) -> np.ndarray:
    """A caller's ``(n,)`` int8 status array, or a new one."""
    if status is None:
        return np.empty(n, dtype=STATUS_DTYPE)
    if not isinstance(status, np.ndarray) or status.dtype != STATUS_DTYPE or status.shape != (n,):
        got = (
            f"{status.dtype} array of shape {status.shape}" if isinstance(status, np.ndarray) else type(status).__name__
        )
        raise FlowseqError(f"status must be an int8 array of shape ({n},), got {got}")
    if not status.flags.c_contiguous or not status.flags.writeable:
        raise FlowseqError("status must be a C-contiguous, writeable array (e.g. np.empty(N, dtype=np.int8))")
    return status


def _rebuild_drag(args: tuple, options: dict) -> DragForce:
    return DragForce(*args, **options)


def _has_dask(*arrays) -> bool:
    """Whether an input is a dask collection (without importing dask when it is not loaded)."""
    if "dask" not in sys.modules:
        return False
    from .distributed import is_dask_collection

    return any(is_dask_collection(a) for a in arrays)


def _check_in_grid(what: str, region: Region, grid: Grid) -> None:
    lo, hi = region.bounds
    if not grid.contains_box(lo, hi):
        raise RegionError(
            f"the {what} {region!r} reaches beyond the field's grid: its bounding box is "
            f"({', '.join(f'{v:.6g}' for v in lo)}) .. ({', '.join(f'{v:.6g}' for v in hi)}), the grid covers "
            f"({', '.join(f'{v:.6g}' for v in grid.lo)}) .. ({', '.join(f'{v:.6g}' for v in grid.hi)}); "
            f"use a smaller region or a field that covers it"
        )


def _mrf_list(mrf, grid: Grid) -> tuple:
    """``mrf`` (None, one MRF or a list/tuple of them) as a tuple of MRF, checked once against ``grid``.

    An object with ``region`` and ``angular_velocity`` (and optionally
    ``velocity``) attributes is remade as an :class:`~flowseq.mrf.MRF`, so
    every region passes the one validation of the MRF constructor; the set is
    then checked against the field (overlaps are an error, a region reaching
    beyond the grid a warning; see :func:`flowseq.mrf.check_mrfs`).
    """
    from .mrf import MRF, check_mrfs

    if mrf is None:
        return ()
    items = []
    for m in mrf if isinstance(mrf, (list, tuple)) else (mrf,):
        if not isinstance(m, MRF):
            if not (hasattr(m, "region") and hasattr(m, "angular_velocity")):
                raise FlowseqError(
                    f"mrf must be a flowseq.MRF or a list of them, got {type(m).__name__}; "
                    f"make one with flowseq.MRF(Cylinder(...) or Cone(...), angular_velocity)"
                )
            m = MRF(m.region, m.angular_velocity, getattr(m, "velocity", "absolute"))
        items.append(m)
    check_mrfs(items, grid)
    return tuple(items)
