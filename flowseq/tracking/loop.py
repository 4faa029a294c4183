"""The stepping loop: :func:`track` moves one-way coupled particles through a steady or transient field.

:func:`track` checks its arguments (:mod:`flowseq.tracking.validate`),
builds the drag model (:mod:`flowseq.tracking.model`), opens the outputs
(:mod:`flowseq.tracking.record`) and steps the particles, noting when each
first leaves the drag region.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from ..errors import ParticleInputError
from ..particles import as_vectors
from .fluid_model import FluidModel, FluidStepper, tracked_forces
from .model import FusedModel, Model, step
from .record import Recorder, check_outputs
from .validate import check_options, check_output_every, check_particles, check_time_range, check_times

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = ["track"]


def track(
    drag: DragForce,
    positions: ArrayLike,
    velocities: ArrayLike | None,
    radii: ArrayLike,
    particle_density: ArrayLike,
    *,
    t_start: float = 0.0,
    t_end: float,
    dt: float,
    gravity: ArrayLike = (0.0, 0.0, -9.81),
    buoyancy: bool = False,
    output: str | os.PathLike | None = None,
    output_every: int = 1,
    force: bool = False,
    progress: bool = False,
    vtk: str | os.PathLike | None = None,
    plot: str | os.PathLike | None = None,
    callback: Callable | None = None,
    flush_every: int = 10,
    units: tuple[str, str] = ("m", "s"),
    on_exit: str = "stop",
    angular_velocities: ArrayLike | None = None,
) -> xr.Dataset:
    """Move one-way coupled particles through a field under drag, gravity and buoyancy.

    Parameters
    ----------
    drag : DragForce or FluidForces
        Gives the drag on each particle (``.compute``) and the fluid velocity
        (``.fluid_velocity``); its field may be steady or a transient
        :class:`~flowseq.FlowSequence`, with or without MRF.  Particles
        outside ``drag.region`` feel gravity only.  A
        :class:`~flowseq.FluidForces` adds its terms (added mass implicit)
        and, with ``torque=True``, the particles' spin
        (:mod:`flowseq.tracking.fluid_model`); with no term it is tracked as
        its ``DragForce``.  Another object may stand
        in for a DragForce if it has the same ``.fluid_velocity(positions,
        time=None)`` and ``.compute(positions, velocities, radii, time=None,
        out=None, fluid_out=None)``: ``track`` always passes ``fluid_out``, an
        ``(N, 3)`` float64 array that ``compute`` must fill with the fluid
        velocity at the particles (as :meth:`flowseq.DragForce.compute` does);
        ``.region``, ``.model`` (the law) and ``.source`` are used when present.
    positions : (N, 3) array
        Initial positions [length].
    velocities : (N, 3) array or None
        Initial velocities [length/time]; ``None`` starts at rest.
    radii : float or (N,) array
        Particle radii [length], > 0.
    particle_density : float or (N,) array
        Particle density [mass/length^3], > 0.
    t_start, t_end : float
        Start and end time [time]; ``t_end >= t_start``.  A transient field
        is sampled at these times (periodic sequences wrap).
    dt : float
        Time step [time], > 0; the last step is shortened to end on ``t_end``.
    gravity : 3 floats
        Gravitational acceleration [length/time^2].
    buoyancy : bool
        Add the buoyancy ``-rho_f V g`` inside the drag region, with
        ``rho_f`` the law's ``fluid_density`` (or the sampled density field
        when the DragForce uses one and offers ``.fluid_density``).
    output : path, optional
        CF trajectory NetCDF file, written incrementally (see
        :mod:`flowseq.tracking.outputs`: it grows as ``<output>.part`` and is
        renamed at the end).  Refused if it exists, unless ``force``.
    output_every : int
        Record every ``output_every``-th step (the initial and the final
        state are always recorded).
    force : bool
        Overwrite existing outputs.
    progress : bool
        Show a progress bar (tqdm).
    vtk : path, optional
        Folder for ParaView files: one ``particles_NNNNNN.vtp`` per recorded
        step and ``particles.pvd`` with their times.
    plot : path, optional
        Image of the trajectories over a slice of the fluid speed at
        ``t_end`` (:func:`flowseq.tracking.plot.plot_trajectories`; needs matplotlib).
    callback : callable, optional
        ``callback(step, time, positions, velocities)`` after every step
        (arrays are read-only views); an exception raised in it stops the run
        like any other interruption.
    flush_every : int
        Recorded steps between syncs of the output file to disk.
    units : (str, str)
        Length and time units written into the file's ``units`` attributes.
    on_exit : {"stop", "continue"}
        What happens to a particle that leaves the drag region: by default it
        stops where it was first seen outside, with zero velocity (``"stop"``:
        deposition on a floor, escape through an outlet), or it goes on
        under gravity alone (``"continue"``).  Either way the time it first left is
        recorded in ``exit_time``.
    angular_velocities : (N, 3) array, optional
        Initial angular velocities [1/time] of particles tracked with their
        spin (a :class:`~flowseq.FluidForces` of ``torque=True``); by
        default they start without spin.  Refused for other forces, which do
        not track the spin.

    Returns
    -------
    xarray.Dataset
        Dimensions ``trajectory`` (N) and ``obs``; ``time(obs)``; ``x, y, z,
        vx, vy, vz (trajectory, obs)``; ``radius`` and ``particle_density``
        per trajectory, and ``exit_time`` (when it first left the drag
        region; NaN if it never did); CF ``featureType = "trajectory"``.
        With a ``FluidForces`` of ``torque=True`` also the angular velocity
        ``wx, wy, wz (trajectory, obs)``, from ``angular_velocities`` (default 0).  With ``output``
        it is the written file, opened lazily.

    Raises
    ------
    ParticleInputError
        Malformed positions, velocities, radii or densities; ``dt <= 0``;
        ``t_end < t_start``.
    TimeRangeError
        A non-periodic sequence (``extrapolation="error"``) does not cover
        ``t_start .. t_end``.
    OutputExistsError
        ``output`` (or its ``.part``), the VTK files or the plot exist and
        ``force`` is not set.

    Notes
    -----
    The integrator is an exponential (Rosenbrock-type) midpoint scheme on the
    drag linearised about the current state (:mod:`flowseq.tracking.model`
    gives the equations): second order when ``dt << tau``, the explicit
    midpoint rule for a tracer when ``dt >> tau``, stable for any ``dt/tau``,
    and exact in the terminal velocity at any ``dt``.

    ``g_eff = g (1 - rho_f/rho_p)`` with buoyancy, ``g`` without, and ``g``
    outside the drag region.  The particle mass is ``4/3 pi r^3 rho_p``.
    """
    p = check_particles(positions, velocities, radii, particle_density)
    t0, t1, dt_ = check_times(t_start, t_end, dt)
    every = check_output_every(output_every)
    g = as_vectors("gravity", gravity, 1)[0]
    base, fluid = tracked_forces(drag)  # a FluidForces: its DragForce, and itself when it has terms
    per = (p.radii, p.mass, p.density, g, buoyancy)
    model = Model(base, *per) if fluid is None else FluidModel(fluid, *per)
    check_options(on_exit, callback)
    spin = _initial_spin(angular_velocities, model, len(p.radii))
    check_time_range(base, t0, t1)
    n_steps = max(0, math.ceil((t1 - t0) / dt_ - 1e-9))
    length_unit, time_unit = units
    attrs = {
        "flowseq_t_start": t0,
        "flowseq_t_end": t1,
        "flowseq_dt": dt_,
        "flowseq_output_every": every,
        "flowseq_gravity": g,
        "flowseq_buoyancy": int(bool(buoyancy)),
        "flowseq_on_exit": on_exit,
        "flowseq_drag": _describe(drag),
    }
    check_outputs(output, vtk, plot, force)  # all of them before any is created
    rec = Recorder(
        output,
        vtk,
        p.radii,
        p.density,
        n_records=_n_records(n_steps, every),
        force=force,
        flush_every=flush_every,
        units=(length_unit, time_unit),
        attrs=attrs,
        spin=getattr(model, "spins", False),
    )
    times = (t0, t1, dt_, n_steps)
    _run(model, rec, p.positions, p.velocities, times, every, on_exit == "stop", callback, progress, spin)
    result = rec.finish()
    if plot is not None:
        from .plot import plot_trajectories

        plot_trajectories(result, plot, drag=base, time=t1, force=force)
    return result


def _recorded(k: int, n_steps: int, every: int) -> bool:
    """Whether step ``k`` (1..n_steps) is recorded: every ``every``-th step, and the last one."""
    return k % every == 0 or k == n_steps


def _n_records(n_steps: int, every: int) -> int:
    """How many states a run of ``n_steps`` records: the initial one and those of :func:`_recorded`."""
    return 1 + n_steps // every + (1 if n_steps % every else 0)


def _describe(obj) -> str:
    try:
        return repr(obj)[:200]
    except Exception:  # pragma: no cover - a repr that fails is not our business
        return type(obj).__name__


def check_spin_tracked(tracked: bool) -> None:
    """Refuse an initial spin where the forces track none (a FluidForces without torque=True, a drag)."""
    if not tracked:
        raise ParticleInputError(
            "angular_velocities: only a FluidForces with torque=True tracks the particles' spin; "
            "add torque=True to the FluidForces, or leave angular_velocities out"
        )


def _initial_spin(angular_velocities: ArrayLike | None, model: Model, n: int) -> np.ndarray | None:
    """The checked ``(N, 3)`` initial spin, or None (no spin given: it starts at 0 where it is tracked)."""
    if angular_velocities is None:
        return None
    check_spin_tracked(getattr(model, "spins", False))
    return as_vectors("angular_velocities", angular_velocities, n)


def _run(model: Model, rec: Recorder, x, v, times, every: int, stop: bool, callback, progress: bool, spin=None) -> None:
    """Step from ``t0`` to ``t1`` and record; an interruption leaves the file readable and says where."""
    from tqdm.auto import tqdm

    t0, t1, dt, n_steps = times
    if isinstance(model, FluidModel):
        stepper = FluidStepper(model, stop, rec.exit_time, spin)
    elif FusedModel.usable(model.drag):
        stepper = _Fused(model, stop, rec.exit_time, callback is not None)
    else:
        stepper = _Generic(model, stop, rec.exit_time)
    bar = tqdm(total=n_steps, disable=not progress, unit="step", desc="track", leave=True)
    t = t0
    k = 0
    try:
        v = stepper.start(x, v, t0)
        rec.record(t, x, v, spin=getattr(stepper, "spin", None))
        for k in range(1, n_steps + 1):
            t_next = t1 if k == n_steps else t0 + k * dt
            x, v = stepper.step(x, v, t, t_next)
            t = t_next
            if _recorded(k, n_steps, every):
                rec.record(t, x, v, spin=getattr(stepper, "spin", None))
            if callback is not None:
                rec.settle()  # the callback sees the files as they are after this step
                xv, vv = x.view(), v.view()
                xv.flags.writeable = False
                vv.flags.writeable = False
                callback(k, t, xv, vv)
            bar.update(1)
    except BaseException as exc:
        bar.close()
        model.select(None)
        rec.interrupted(exc, k, t)
        raise
    bar.close()


class _Fused:
    """Steps of :class:`~flowseq.tracking.model.FusedModel`, in place.

    The recorder copies what it records, so the state is updated in place;
    only states shown to a callback (``hand_out``) are never written again:
    then every step makes new arrays.
    """

    def __init__(self, model: Model, stop: bool, exit_time: np.ndarray, hand_out: bool) -> None:
        self.fused = FusedModel(model, stop, exit_time)
        self.hand_out = hand_out

    def start(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        self.fused.first_exits(x, v, t)
        return v

    def step(self, x, v, t: float, t_next: float):
        """Step from ``(x, v)``: the new state, in ``x`` and ``v`` themselves unless they were handed out."""
        xo, vo = (np.empty_like(x), np.empty_like(v)) if self.hand_out else (x, v)
        self.fused.step(x, v, t, t_next, xo, vo)
        return xo, vo


class _Generic:
    """Steps of :func:`~flowseq.tracking.model.step` for any drag object; every step makes new arrays."""

    def __init__(self, model: Model, stop: bool, exit_time: np.ndarray) -> None:
        self.model, self.stop, self.exit_time = model, stop, exit_time
        self.active = np.ones(len(exit_time), dtype=bool)

    def start(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        model = self.model
        if model.region is not None:
            outside = ~model.inside(x)
            self.exit_time[outside] = t
            if self.stop:
                self.active &= ~outside
                v = np.where(outside[:, None], 0.0, v)
        return v

    def step(self, x, v, t: float, t_next: float):
        model = self.model
        x, v = _advance(model, x, v, self.active, t, t_next - t)
        if model.region is not None:
            v = _note_exits(model, x, v, t_next, self.exit_time, self.active, self.stop)
        return x, v


def _advance(model: Model, x, v, active: np.ndarray, t: float, h: float):
    """Step the ``active`` particles over ``h``; the others stay where they are."""
    if active.all():
        return step(model, x, v, t, h)
    if active.any():
        model.select(active)
        xa, va = step(model, x[active], v[active], t, h)
        model.select(None)
        x, v = x.copy(), v.copy()
        x[active], v[active] = xa, va
    return x, v


def _note_exits(model: Model, x, v, t: float, exit_time: np.ndarray, active: np.ndarray, stop: bool):
    """Record ``t`` as the exit time of particles seen outside the region for the first time.

    With ``stop`` they leave ``active`` (in place) and their velocity is set to
    zero; returns the velocities.
    """
    left = np.isnan(exit_time) & ~model.inside(x)
    if left.any():
        exit_time[left] = t
        if stop:
            active &= ~left
            v = v.copy()
            v[left] = 0.0
    return v
