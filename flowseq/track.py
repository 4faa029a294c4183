"""Particle tracking: one-way coupled particles moved through a steady or transient field.

:func:`track` integrates the motion of spheres under drag (from a
:class:`~flowseq.force.DragForce`, any law, MRF and transient sequences
included), gravity and optional buoyancy, and writes their trajectories
(:mod:`flowseq.trajectory`).  :func:`seed_particles` places particles in a
region (:func:`flowseq.io.particles.read_particles` reads them from a file), and
:func:`run_sample` runs the bundled transient sample (``flowseq track`` with
no arguments).

The integrator is an exponential (Rosenbrock-type) midpoint scheme on the
drag linearised about the current state, so it stays stable and converges to
the exact terminal velocity whatever the ratio of the time step to the
particle response time (see :func:`track`, Notes).
"""

from __future__ import annotations

import math
import os
import time as _time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr
from numba import njit

from .errors import FlowseqError, OutputExistsError, ParticleInputError, TimeRangeError
from .particles import as_per_particle, as_vectors

__all__ = ["track", "seed_particles", "run_sample", "sample_dir", "sample_drag", "SAMPLE_DEFAULTS"]

#: |U_rel| below this fraction of the velocity scale counts as zero relative velocity
_ZERO_REL = 1e-10
#: size of the relative-velocity probe (fraction of the velocity scale) used when U_rel = 0
_PROBE_REL = 1e-7
#: step (in ln Re) of the central difference for d ln(Cd Re) / d ln Re
_DLN = 1e-4


# ---------------------------------------------------------------------------
# input checking


def _finite_scalar(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParticleInputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParticleInputError(f"{name} must be finite, got {value!r}")
    return v


# ---------------------------------------------------------------------------
# the drag linearisation


@njit(cache=True, nogil=True, error_model="numpy")
def _phi1(beta: float, dt: float) -> float:
    """``(1 - exp(-beta dt)) / beta`` (-> dt as beta -> 0)."""
    z = beta * dt
    if z > 1e-8:
        return -math.expm1(-z) / beta
    return dt * (1.0 - 0.5 * z)


@njit(cache=True, nogil=True, error_model="numpy")
def _psi1(beta: float, dt: float) -> float:
    """``(beta dt - 1 + exp(-beta dt)) / beta^2`` (-> dt^2/2 as beta -> 0)."""
    z = beta * dt
    if z > 1e-4:
        return dt * dt * (z + math.expm1(-z)) / (z * z)
    return dt * dt * (0.5 - z / 6.0 + z * z / 24.0)


@njit(cache=True, nogil=True, error_model="numpy")
def _rates_kernel(force, u, v, mass, radii, inside, gravity, rho_ratio, nu, g_dt, zero_rel, probe_rel,
                  accel, beta, direction, speed, still):
    """Per particle: acceleration ``F/m + g_eff``, secant rate, unit relative velocity.

    ``still[i]`` marks particles inside the region with (numerically) zero
    relative velocity; for them ``speed[i]`` is set to the probe speed.
    """
    for i in range(force.shape[0]):
        m = mass[i]
        geff = 1.0 - rho_ratio[i] if inside[i] else 1.0
        for c in range(3):
            accel[i, c] = force[i, c] / m + gravity[c] * geff
            direction[i, c] = 0.0
        beta[i] = 0.0
        still[i] = False
        speed[i] = 0.0
        if not inside[i]:
            continue
        r0 = u[i, 0] - v[i, 0]
        r1 = u[i, 1] - v[i, 1]
        r2 = u[i, 2] - v[i, 2]
        s = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        scale = max(math.sqrt(u[i, 0] ** 2 + u[i, 1] ** 2 + u[i, 2] ** 2),
                    math.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2), g_dt, 1e-30)
        if nu > 0.0:
            scale = max(scale, nu / radii[i])
        if s > zero_rel * scale:
            f = math.sqrt(force[i, 0] ** 2 + force[i, 1] ** 2 + force[i, 2] ** 2)
            beta[i] = f / (m * s)
            direction[i, 0] = r0 / s
            direction[i, 1] = r1 / s
            direction[i, 2] = r2 / s
            speed[i] = s
        else:
            still[i] = True
            speed[i] = probe_rel * scale


@njit(cache=True, nogil=True, error_model="numpy")
def _advance_kernel(x, v, v_lin, accel, beta_perp, beta_par, direction, dt, x_out, v_out):
    """Exact step of ``dv/dt = a - J (v - v_lin)`` from ``(x, v)`` over ``dt``.

    ``J = beta_par e e^T + beta_perp (I - e e^T)``; the constant part is
    ``a_eff = a + J (v_lin - v)``, and ``v = v0 + phi(J) a_eff``, ``x = x0 +
    v0 dt + psi(J) a_eff``.
    """
    for i in range(x.shape[0]):
        e0, e1, e2 = direction[i, 0], direction[i, 1], direction[i, 2]
        bp, bt = beta_perp[i], beta_par[i]
        d0, d1, d2 = v_lin[i, 0] - v[i, 0], v_lin[i, 1] - v[i, 1], v_lin[i, 2] - v[i, 2]
        dpar = d0 * e0 + d1 * e1 + d2 * e2
        a0 = accel[i, 0] + bp * d0 + (bt - bp) * dpar * e0
        a1 = accel[i, 1] + bp * d1 + (bt - bp) * dpar * e1
        a2 = accel[i, 2] + bp * d2 + (bt - bp) * dpar * e2
        apar = a0 * e0 + a1 * e1 + a2 * e2
        fp, ft = _phi1(bp, dt), _phi1(bt, dt)
        gp, gt = _psi1(bp, dt), _psi1(bt, dt)
        v_out[i, 0] = v[i, 0] + fp * a0 + (ft - fp) * apar * e0
        v_out[i, 1] = v[i, 1] + fp * a1 + (ft - fp) * apar * e1
        v_out[i, 2] = v[i, 2] + fp * a2 + (ft - fp) * apar * e2
        x_out[i, 0] = x[i, 0] + v[i, 0] * dt + gp * a0 + (gt - gp) * apar * e0
        x_out[i, 1] = x[i, 1] + v[i, 1] * dt + gp * a1 + (gt - gp) * apar * e1
        x_out[i, 2] = x[i, 2] + v[i, 2] * dt + gp * a2 + (gt - gp) * apar * e2


class _Linearisation:
    """Acceleration and drag relaxation rates of every particle at one state ``(x, v)``."""

    __slots__ = ("v", "accel", "beta_perp", "beta_par", "direction")

    def __init__(self, v, accel, beta_perp, beta_par, direction):
        self.v = v  # (N,3) the velocity linearised about
        self.accel = accel  # (N,3) total acceleration F/m + g_eff
        self.beta_perp = beta_perp  # (N,) secant rate |F|/(m |U_rel|)  [1/time]
        self.beta_par = beta_par  # (N,) tangent rate d|F|/d|U_rel| / m [1/time]
        self.direction = direction  # (N,3) unit U_rel (0 where U_rel = 0)

    def advance(self, x: np.ndarray, v: np.ndarray, dt: float):
        """Integrate the linearised motion exactly from ``(x, v)`` over ``dt``."""
        x_out = np.empty_like(x)
        v_out = np.empty_like(v)
        _advance_kernel(x, v, self.v, self.accel, self.beta_perp, self.beta_par, self.direction, dt, x_out, v_out)
        return x_out, v_out


class _Model:
    """Everything :func:`track` needs from the drag object, checked once."""

    def __init__(self, drag, radii, mass, density, gravity, buoyancy):
        for attr in ("compute", "fluid_velocity"):
            if not callable(getattr(drag, attr, None)):
                raise ParticleInputError(
                    f"drag must be a flowseq.DragForce (or have .compute and .fluid_velocity); {type(drag).__name__} has no .{attr}"
                )
        self.drag = drag
        import inspect

        # a DragForce hands back the fluid velocity of the same pass (no second kernel call);
        # only a compute that names fluid_out (not one taking **kwargs) is trusted to fill it
        try:
            self.fused = "fluid_out" in inspect.signature(drag.compute).parameters
        except (TypeError, ValueError):
            self.fused = False
        self.region = getattr(drag, "region", None)
        law = getattr(drag, "model", None)
        self.law = law if law is not None and hasattr(law, "cd") else None
        self.nu = float(getattr(law, "fluid_viscosity", 0.0)) if law is not None else 0.0
        self._all = (radii, mass, density)
        self.radii = radii
        self.mass = mass
        self.gravity = gravity
        self.g_norm = float(np.linalg.norm(gravity))
        self.buoyancy = bool(buoyancy)
        self.density = density
        if self.buoyancy:
            if getattr(drag, "use_density_field", False):
                if not callable(getattr(drag, "fluid_density", None)):
                    raise ParticleInputError(
                        "buoyancy with use_density_field needs a DragForce that samples the density "
                        "(.fluid_density(positions, time)); give the law a constant fluid_density instead"
                    )
                self.rho_const = None
            else:
                if law is None or not hasattr(law, "fluid_density"):
                    raise ParticleInputError("buoyancy needs the fluid density: the drag object has no .model.fluid_density")
                self.rho_const = float(law.fluid_density)

    def select(self, mask: np.ndarray | None) -> None:
        """Restrict the per-particle arrays to ``mask`` (``None``: all particles again)."""
        if mask is None:
            self.radii, self.mass, self.density = self._all
        else:
            self.radii, self.mass, self.density = (a[mask] for a in self._all)

    def inside(self, x: np.ndarray) -> np.ndarray:
        if self.region is None:
            return np.ones(len(x), dtype=bool)
        return np.asarray(self.region.contains(x), dtype=bool)

    def _ln_slope(self, re: np.ndarray) -> np.ndarray:
        """``d ln(Cd Re) / d ln Re`` of the law (0 for a law-free drag object: Stokes-like)."""
        law = self.law
        if law is None or re.size == 0:
            return np.zeros_like(re)
        fin = np.isfinite(re)
        out = np.ones_like(re)  # Newton regime (nu = 0): Cd Re ∝ Re
        if fin.any():
            r = np.maximum(re[fin], 1e-12)
            f = getattr(law, "cd_times_re", None)
            if f is None:
                def f(q):
                    return law.cd(q) * q
            hi = np.asarray(f(r * math.exp(_DLN)), dtype=np.float64)
            lo = np.asarray(f(r * math.exp(-_DLN)), dtype=np.float64)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (np.log(hi) - np.log(lo)) / (2 * _DLN)
            out[fin] = np.where(np.isfinite(s), s, 0.0)
        # physical laws have |F| ∝ |U|^(1..2); keep the rate positive and bounded
        return np.clip(out, -0.5, 2.0)

    def linearise(self, x: np.ndarray, v: np.ndarray, t: float, dt: float) -> _Linearisation:
        n = len(x)
        x = np.ascontiguousarray(x, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        u = np.zeros((n, 3))
        if self.fused:
            force = self.drag.compute(x, v, self.radii, time=t, fluid_out=u)  # u: 0 outside the region
        else:
            force = np.ascontiguousarray(self.drag.compute(x, v, self.radii, time=t), dtype=np.float64)
        inside = np.ascontiguousarray(self.inside(x))
        all_in = bool(inside.all())
        idx = None if all_in else np.flatnonzero(inside)
        if not self.fused:
            if all_in:
                u[:] = self.drag.fluid_velocity(x, time=t)
            elif idx.size:
                u[idx] = self.drag.fluid_velocity(x[idx], time=t)
        rho_ratio = np.zeros(n)
        if self.buoyancy and (all_in or idx.size):
            sel = slice(None) if all_in else idx
            if self.rho_const is not None:
                rho_ratio[sel] = self.rho_const / self.density[sel]
            else:
                rho = np.asarray(self.drag.fluid_density(x[sel], time=t), dtype=np.float64).reshape(-1)
                rho_ratio[sel] = rho / self.density[sel]
        accel = np.empty((n, 3))
        beta = np.empty(n)
        direction = np.empty((n, 3))
        speed = np.empty(n)
        still = np.empty(n, dtype=np.bool_)
        _rates_kernel(force, u, v, self.mass, self.radii, inside, self.gravity, rho_ratio, self.nu,
                      self.g_norm * dt, _ZERO_REL, _PROBE_REL, accel, beta, direction, speed, still)
        if still.any():
            # U_rel = 0 gives F = 0: take the rate of a tiny relative velocity (the Re -> 0 limit)
            j = np.flatnonzero(still)
            vp = v[j].copy()
            vp[:, 2] -= speed[j]
            fp = np.asarray(self.drag.compute(x[j], vp, self.radii[j], time=t), dtype=np.float64)
            beta[j] = np.sqrt(np.einsum("ij,ij->i", fp, fp)) / (self.mass[j] * speed[j])
        sel = slice(None) if all_in else idx
        beta_par = beta.copy()
        if self.law is not None and (all_in or idx.size):
            with np.errstate(divide="ignore"):
                re = 2.0 * self.radii[sel] * speed[sel] / self.nu if self.nu > 0 else np.full(n if all_in else idx.size, np.inf)
            beta_par[sel] = beta[sel] * (1.0 + self._ln_slope(re))
        return _Linearisation(v, accel, beta, beta_par, direction)


def _step(model: _Model, x, v, t: float, dt: float):
    """One exponential midpoint step; returns the new positions and velocities."""
    h = 0.5 * dt
    x_mid, v_mid = model.linearise(x, v, t, dt).advance(x, v, h)
    # re-linearise at the midpoint and integrate the full step from the start state
    return model.linearise(x_mid, v_mid, t + h, dt).advance(x, v, dt)


# ---------------------------------------------------------------------------
# the public tracker


def _check_time_range(drag, t0: float, t1: float) -> None:
    """Fail before the run, not in its middle, when a non-periodic sequence does not cover it."""
    source = getattr(drag, "source", None)
    times = getattr(source, "times", None)
    if times is None or getattr(source, "period", None) is not None:
        return
    if getattr(source, "extrapolation", "error") != "error" or len(times) == 0:
        return
    lo, hi = float(times[0]), float(times[-1])
    tol = 1e-9 * max(abs(lo), abs(hi), hi - lo, 1.0)
    if t0 < lo - tol or t1 > hi + tol:
        raise TimeRangeError(
            f"the run from t = {t0:g} to {t1:g} leaves the time range {lo:g} .. {hi:g} of the field's sequence; "
            "shorten the run, or open the sequence with periodic=True or extrapolation='hold'"
        )


def _describe(obj) -> str:
    try:
        return repr(obj)[:200]
    except Exception:  # pragma: no cover - a repr that fails is not our business
        return type(obj).__name__


def track(
    drag,
    positions,
    velocities,
    radii,
    particle_density,
    *,
    t_start: float = 0.0,
    t_end: float,
    dt: float,
    gravity=(0.0, 0.0, -9.81),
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
    on_exit: str = "continue",
) -> xr.Dataset:
    """Move one-way coupled particles through a field under drag, gravity and buoyancy.

    Parameters
    ----------
    drag : DragForce
        Gives the drag on each particle (``.compute``) and the fluid velocity
        (``.fluid_velocity``); its field may be steady or a transient
        :class:`~flowseq.FlowSequence`, with or without MRF.  Particles
        outside ``drag.region`` feel gravity only.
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
        :mod:`flowseq.trajectory`: it grows as ``<output>.part`` and is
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
        ``t_end`` (:func:`flowseq.plot.plot_trajectories`; needs matplotlib).
    callback : callable, optional
        ``callback(step, time, positions, velocities)`` after every step
        (arrays are read-only views); an exception raised in it stops the run
        like any other interruption.
    flush_every : int
        Recorded steps between syncs of the output file to disk.
    units : (str, str)
        Length and time units written into the file's ``units`` attributes.
    on_exit : {"continue", "stop"}
        What happens to a particle that leaves the drag region: it goes on
        under gravity alone (``"continue"``), or it stops where it was first
        seen outside, with zero velocity (``"stop"``: deposition on a floor,
        escape through an outlet).  Either way the time it first left is
        recorded in ``exit_time``.

    Returns
    -------
    xarray.Dataset
        Dimensions ``trajectory`` (N) and ``obs``; ``time(obs)``; ``x, y, z,
        vx, vy, vz (trajectory, obs)``; ``radius`` and ``particle_density``
        per trajectory, and ``exit_time`` (when it first left the drag
        region; NaN if it never did); CF ``featureType = "trajectory"``.  With ``output``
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
    With the drag ``F(v)`` linearised about a state, the particle obeys

    .. math:: \\dot v = a - J (v - v_0), \\qquad a = F(v_0)/m + g_{eff},

    where ``J`` has the tangent rate ``beta_par = (d|F|/d|U|)/m`` along the
    relative velocity ``U = u - v`` and the secant rate ``beta_perp =
    |F|/(m |U|)`` across it (``beta = 1/tau`` is the inverse particle
    response time; for ``U = 0`` it is taken from a tiny relative velocity:
    the Stokes limit ``Re -> 0``).  This linear ODE is solved exactly over the
    step: ``v = v_0 + phi(J) a`` and ``x = x_0 + v_0 dt + psi(J) a`` with
    ``phi(beta) = (1 - e^{-beta dt})/beta`` and ``psi(beta) = (beta dt - 1 +
    e^{-beta dt})/beta^2``.  A half step from ``(x_n, v_n, t_n)`` gives the
    midpoint state; the full step re-linearises there, ``a_eff = a_m + J_m
    (v_m - v_n)``, and integrates from ``(x_n, v_n)``.  The scheme is second
    order when ``dt << tau``; when ``dt >> tau`` it reduces to the explicit
    midpoint rule for a tracer (``v -> u + tau g``), and each step makes two
    Newton iterations on the force balance ``F(v)/m + g_eff = 0``, so the
    terminal velocity is exact at any ``dt``.  The fluid velocity's change
    along the path enters explicitly (through the midpoint).

    ``g_eff = g (1 - rho_f/rho_p)`` with buoyancy, ``g`` without, and ``g``
    outside the drag region.  The particle mass is ``4/3 pi r^3 rho_p``.
    """
    # ---- inputs
    pos = as_vectors("positions", positions, None)
    n = pos.shape[0]
    if n == 0:
        raise ParticleInputError("positions is empty: give at least one particle")
    vel = np.zeros((n, 3)) if velocities is None else as_vectors("velocities", velocities, n)
    rad = as_per_particle("radii", radii, n, "a radius")
    rho_p = as_per_particle("particle_density", particle_density, n, "a particle density")
    t0 = _finite_scalar("t_start", t_start)
    t1 = _finite_scalar("t_end", t_end)
    step = _finite_scalar("dt", dt)
    if step <= 0:
        raise ParticleInputError(f"dt must be positive, got {dt!r}")
    if t1 < t0:
        raise ParticleInputError(f"t_end ({t1!r}) is before t_start ({t0!r}); give t_end >= t_start")
    if isinstance(output_every, bool) or not isinstance(output_every, (int, np.integer)) or output_every < 1:
        raise ParticleInputError(f"output_every must be a positive integer, got {output_every!r}")
    g = as_vectors("gravity", gravity, 1)[0]
    mass = (4.0 / 3.0) * math.pi * rad**3 * rho_p
    model = _Model(drag, rad, mass, rho_p, g, buoyancy)
    if on_exit not in ("continue", "stop"):
        raise ParticleInputError(f"on_exit must be 'continue' or 'stop', got {on_exit!r}")
    if callback is not None and not callable(callback):
        raise ParticleInputError(f"callback must be callable, got {type(callback).__name__}")

    _check_time_range(drag, t0, t1)
    n_steps = max(0, math.ceil((t1 - t0) / step - 1e-9))
    length_unit, time_unit = units
    attrs = {
        "flowseq_t_start": t0,
        "flowseq_t_end": t1,
        "flowseq_dt": step,
        "flowseq_output_every": int(output_every),
        "flowseq_gravity": g,
        "flowseq_buoyancy": int(bool(buoyancy)),
        "flowseq_on_exit": on_exit,
        "flowseq_drag": _describe(drag),
    }

    # ---- outputs (check all before any is created)
    from .trajectory import TrajectoryWriter, VTKSeriesWriter, check_trajectory_target

    if plot is not None:
        from .io._atomic import check_writable
        from .plot import _matplotlib

        _matplotlib()  # fail now, not after the run, when matplotlib is missing
        check_writable(plot, force)
    if output is not None:
        check_trajectory_target(output, force)
    writer = None
    vtk_writer = None
    if vtk is not None:
        vtk_writer = VTKSeriesWriter(vtk, force=force)
    if output is not None:
        writer = TrajectoryWriter(
            output, n, radii=rad, density=rho_p, force=force, flush_every=flush_every,
            length_unit=length_unit, time_unit=time_unit, attrs=attrs,
        )
    kept: list[tuple[float, np.ndarray, np.ndarray]] = []

    exit_time = np.full(n, np.nan)
    stop = on_exit == "stop"

    def record(t, x, v):
        if writer is not None:
            writer.append(t, x, v, exit_time)
        else:
            kept.append((t, x.copy(), v.copy()))
        if vtk_writer is not None:
            vtk_writer.write(t, x, v, rad)

    from tqdm.auto import tqdm

    bar = tqdm(total=n_steps, disable=not progress, unit="step", desc="track", leave=True)
    x, v, t = pos, vel, t0
    active = np.ones(n, dtype=bool)
    if model.region is not None:
        outside = ~model.inside(x)
        exit_time[outside] = t0
        if stop:
            active &= ~outside
            v = np.where(outside[:, None], 0.0, v)
    k = 0
    try:
        record(t, x, v)
        for k in range(1, n_steps + 1):
            t_next = t1 if k == n_steps else t0 + k * step
            if active.all():
                x, v = _step(model, x, v, t, t_next - t)
            elif active.any():
                model.select(active)
                xa, va = _step(model, x[active], v[active], t, t_next - t)
                model.select(None)
                x, v = x.copy(), v.copy()
                x[active], v[active] = xa, va
            t = t_next
            if model.region is not None:
                left = np.isnan(exit_time) & ~model.inside(x)
                if left.any():
                    exit_time[left] = t
                    if stop:
                        active &= ~left
                        v = v.copy()
                        v[left] = 0.0
            if k % output_every == 0 or k == n_steps:
                record(t, x, v)
            if callback is not None:
                xv, vv = x.view(), v.view()
                xv.flags.writeable = False
                vv.flags.writeable = False
                callback(k, t, xv, vv)
            bar.update(1)
    except BaseException as exc:
        bar.close()
        model.select(None)
        if writer is not None:
            try:
                where = writer.close(complete=False)
            except Exception:  # keep the original error; the file is what it is
                where = writer.part
            if hasattr(exc, "add_note"):
                exc.add_note(
                    f"flowseq.track: interrupted at step {k} (t = {t:g}); the trajectories recorded so far "
                    f"({writer.n_written} observations) are in {where}"
                )
        raise
    bar.close()

    if writer is not None:
        final = writer.close(complete=True)
        from .trajectory import open_trajectories

        result = open_trajectories(final)
    else:
        from .trajectory import trajectory_dataset

        result = trajectory_dataset(
            [e[0] for e in kept], np.stack([e[1] for e in kept]), np.stack([e[2] for e in kept]),
            radii=rad, density=rho_p, exit_time=exit_time, length_unit=length_unit, time_unit=time_unit, attrs=attrs,
        )
    if plot is not None:
        from .plot import plot_trajectories

        plot_trajectories(result, plot, drag=drag, time=t1, force=force)
    return result


# ---------------------------------------------------------------------------
# particle sets


def seed_particles(region, n: int, radius, *, seed=None, rng: np.random.Generator | None = None, velocity=None):
    """Place ``n`` particles uniformly at random inside ``region``.

    Parameters
    ----------
    region : Block, Cylinder, Cone or Sphere
    n : int
        Number of particles, >= 1.
    radius : float, (lo, hi) or (n,) array
        One radius [length], a range drawn uniformly, or one per particle.
    seed : int, optional
        Seed of a new :func:`numpy.random.default_rng` (ignored with ``rng``).
    rng : numpy.random.Generator, optional
    velocity : 3 floats, optional
        Initial velocity of every particle (default at rest).

    Returns
    -------
    positions : (n, 3) array
    velocities : (n, 3) array
    radii : (n,) array
        Ready for ``track(drag, *seed_particles(...), particle_density, ...)``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParticleInputError(f"n must be a positive integer, got {n!r}")
    gen = rng if rng is not None else np.random.default_rng(seed)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in region.bounds)
    out = np.empty((0, 3))
    for _ in range(200):
        need = n - len(out)
        cand = lo + (hi - lo) * gen.random((max(2 * need, 16), 3))
        cand = cand[np.asarray(region.contains(cand), dtype=bool)]
        out = np.concatenate([out, cand[:need]])
        if len(out) >= n:
            break
    else:
        raise ParticleInputError(f"could not place {n} particles inside {region!r}: is its volume zero?")
    r = np.asarray(radius, dtype=np.float64)
    if r.ndim == 0:
        radii = np.full(n, float(r))
    elif r.shape == (2,) and n != 2:
        radii = r[0] + (r[1] - r[0]) * gen.random(n)
    elif r.shape == (n,):
        radii = r.copy()
    else:
        raise ParticleInputError(f"radius must be a number, (lo, hi) or shape ({n},), got shape {r.shape}")
    radii = as_per_particle("radius", radii, n, "a radius")
    vel = np.zeros((n, 3)) if velocity is None else np.broadcast_to(as_vectors("velocity", velocity, 1)[0], (n, 3)).copy()
    return out, vel, radii


# ---------------------------------------------------------------------------
# the bundled sample

#: the default run of :func:`run_sample`
SAMPLE_DEFAULTS = {
    "n_particles": 200,
    "radius": (40e-6, 160e-6),
    "particle_density": 2500.0,
    "seed_block": (0.02, 0.10, 0.02, 0.14, 0.07, 0.11),
    "t_end": 4.0,
    "dt": 0.005,
    "output_every": 10,
    "seed": 0,
}


def sample_dir() -> Path:
    """The folder holding the bundled sample (``vortex.seq``, ``vortex.in``, ...).

    Looked for in ``$FLOWSEQ_SAMPLE_DIR``, ``<package>/data_samples``,
    ``<package>/../data_samples`` (a source checkout), ``./data_samples`` and
    ``<prefix>/share/flowseq/data_samples``.
    """
    import sys

    here = Path(__file__).resolve().parent
    candidates = []
    if os.environ.get("FLOWSEQ_SAMPLE_DIR"):
        candidates.append(Path(os.environ["FLOWSEQ_SAMPLE_DIR"]))
    candidates += [
        here / "data_samples",
        here.parent / "data_samples",
        Path.cwd() / "data_samples",
        Path(sys.prefix) / "share" / "flowseq" / "data_samples",
    ]
    for c in candidates:
        if (c / "vortex.seq").is_file():
            return c
    raise FlowseqError(
        "the bundled sample was not found (looked in " + ", ".join(str(c) for c in candidates) + "); "
        "run 'python data_samples/make_samples.py' in a flowseq checkout, or set FLOWSEQ_SAMPLE_DIR"
    )


def _new_name(out_dir: Path, base: str, suffixes: tuple[str, ...]) -> str:
    for i in range(10_000):
        name = base if i == 0 else f"{base}_{i}"
        if not any((out_dir / (name + s)).exists() for s in suffixes):
            return name
    raise OutputExistsError(f"{out_dir} holds {base}, {base}_1 ... {base}_9999 already; clean it up or give name=")


def sample_drag():
    """The DragForce of the bundled sample, read from its DEM script ``vortex.in``.

    ``vortex.seq`` (periodic, 16 frames of moving vortices), Schiller–Naumann
    drag in water, region = the whole grid.
    """
    from .script import from_script

    drags = from_script(sample_dir() / "vortex.in")
    return drags["drag"]


def run_sample(
    out_dir: str | os.PathLike = ".",
    name: str | None = None,
    force: bool = False,
    progress: bool = True,
    *,
    plot: bool | None = None,
    **overrides,
) -> dict:
    """Run the bundled transient sample: sand grains settling through moving vortices.

    Parameters
    ----------
    out_dir : path
        Folder for the outputs.
    name : str, optional
        Base name of the outputs (``NAME.nc``, ``NAME.png``).  By default the
        first of ``flowseq_track_sample``, ``flowseq_track_sample_1``, ...
        none of whose outputs exist, so nothing is ever overwritten.
    force : bool
        With an explicit ``name``: overwrite its outputs.
    progress : bool
        Show a progress bar.
    plot : bool, optional
        Draw ``NAME.png`` (default: when matplotlib is installed).
    **overrides
        Replace entries of :data:`SAMPLE_DEFAULTS` (``n_particles``,
        ``t_end``, ``dt``, ...).

    Returns
    -------
    dict
        ``output``, ``plot`` (path or None), ``n_particles``, ``n_steps``,
        ``n_obs``, ``t_end``, ``in_region`` (particles still suspended at
        the end), ``settled`` (stopped on the floor), ``left_elsewhere``,
        ``mean_height_drop``, ``max_speed``, ``seconds``, ``sample`` (the
        sample folder) and ``text``: a short printable summary.
    """
    from .regions import Block

    unknown = set(overrides) - set(SAMPLE_DEFAULTS)
    if unknown:
        raise FlowseqError(f"run_sample: unknown option(s) {sorted(unknown)}; valid: {sorted(SAMPLE_DEFAULTS)}")
    cfg = {**SAMPLE_DEFAULTS, **overrides}
    out = Path(out_dir)
    if not out.is_dir():
        raise OutputExistsError(f"output folder {out} does not exist")
    if plot is None:
        try:
            import matplotlib  # noqa: F401

            plot = True
        except ImportError:
            plot = False
    if name is None:
        name = _new_name(out, "flowseq_track_sample", (".nc", ".nc.part", ".png"))
    nc_path = out / f"{name}.nc"
    png_path = out / f"{name}.png" if plot else None

    drag = sample_drag()
    pos, _, rad = seed_particles(Block(*cfg["seed_block"]), int(cfg["n_particles"]), cfg["radius"], seed=cfg["seed"])
    vel = drag.fluid_velocity(pos, time=0.0)
    clock = _time.perf_counter()
    ds = track(
        drag, pos, vel, rad, cfg["particle_density"], t_end=cfg["t_end"], dt=cfg["dt"], buoyancy=True,
        output=nc_path, output_every=cfg["output_every"], force=force, progress=progress, plot=png_path, on_exit="stop",
    )
    seconds = _time.perf_counter() - clock
    final = np.column_stack([ds[c].isel(obs=-1).values for c in ("x", "y", "z")])
    left = np.isfinite(ds["exit_time"].values)
    lo, hi = (np.asarray(b) for b in drag.region.bounds)
    floor = left & (final[:, 2] < lo[2])
    speed = np.sqrt(ds["vx"] ** 2 + ds["vy"] ** 2 + ds["vz"] ** 2)
    n_steps = max(0, math.ceil(cfg["t_end"] / cfg["dt"] - 1e-9))
    summary = {
        "output": str(nc_path),
        "plot": str(png_path) if png_path else None,
        "n_particles": int(ds.sizes["trajectory"]),
        "n_steps": n_steps,
        "n_obs": int(ds.sizes["obs"]),
        "t_end": float(cfg["t_end"]),
        "in_region": int(np.count_nonzero(~left)),
        "settled": int(np.count_nonzero(floor)),
        "left_elsewhere": int(np.count_nonzero(left & ~floor)),
        "mean_height_drop": float(np.mean(pos[:, 2] - final[:, 2])),
        "max_speed": float(speed.max()),
        "seconds": seconds,
        "sample": str(sample_dir()),
    }
    ds.close()
    lines = [
        f"flowseq track: bundled sample {summary['sample']}/vortex.seq (periodic, moving vortices)",
        f"  {summary['n_particles']} sand grains (r = {cfg['radius'][0] * 1e6:g}-{cfg['radius'][1] * 1e6:g} um), "
        f"{n_steps} steps of dt = {cfg['dt']:g} s to t = {cfg['t_end']:g} s in {seconds:.1f} s",
        f"  at the end: {summary['in_region']} suspended, {summary['settled']} settled on the floor, "
        f"{summary['left_elsewhere']} carried out; mean height drop {summary['mean_height_drop'] * 1000:.1f} mm, "
        f"max speed {summary['max_speed']:.3g} m/s",
        f"  trajectories: {nc_path} ({summary['n_obs']} observations)",
    ]
    if png_path:
        lines.append(f"  plot: {png_path}")
    summary["text"] = "\n".join(lines)
    return summary
