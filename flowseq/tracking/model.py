r"""The tracker's physics: the drag linearised about the particles' state, and one time step.

:class:`Model` holds what :func:`flowseq.track` needs from the drag object
(checked once) and the particles' radii, masses and densities;
:meth:`Model.linearise` evaluates the drag at a state ``(x, v, t)`` and
returns a :class:`Linearisation`: the acceleration and the drag relaxation
rates across (secant) and along (tangent, from the law's ``Cd(Re)``) the
relative velocity.  :func:`step` is the exponential midpoint step built on
it.  The per-particle loops are the kernels of :mod:`flowseq.kernels.integrate`.

That path serves any drag object with ``compute`` and ``fluid_velocity``.
For a :class:`~flowseq.DragForce`, :class:`FusedModel` does the same step in
two parallel passes of :mod:`flowseq.kernels.step` (gather, drag,
linearisation and update fused per particle; exits and status from the
kernel's codes), with the same arithmetic.  The tangent rate's slope
``d ln(Cd Re)/d ln Re`` is the law's closed form
(:func:`flowseq.kernels.laws.ln_slope`) on both paths; only a foreign law
object (with ``cd`` but no ``kernel_code``) is differentiated numerically.

The scheme
----------
With the drag ``F(v)`` linearised about a state, the particle obeys

.. math:: \dot v = a - J (v - v_0), \qquad a = F(v_0)/m + g_{eff},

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

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParticleInputError
from ..kernels import integrate as _k
from ..kernels import laws as _laws
from ..kernels import step as _ks
from ..kernels._jit import BLOCK_SIZE, run
from ..status import ERROR_ORDER, EXITED, N_CODES, STATUS_DTYPE

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = ["Model", "Linearisation", "step", "FusedModel"]

#: |U_rel| below this fraction of the velocity scale counts as zero relative velocity
_ZERO_REL = 1e-10
#: size of the relative-velocity probe (fraction of the velocity scale) used when U_rel = 0
_PROBE_REL = 1e-7
#: step (in ln Re) of the central difference for d ln(Cd Re) / d ln Re of a foreign law
_DLN = 1e-4
#: physical laws have |F| ∝ |U|^(1..2): the slope is kept in this range (the rate positive and bounded)
_SLOPE_CLIP = (-0.5, 2.0)


class Linearisation:
    """Acceleration and drag relaxation rates of every particle at one state ``(x, v)``."""

    __slots__ = ("v", "accel", "beta_perp", "beta_par", "direction")

    def __init__(
        self, v: np.ndarray, accel: np.ndarray, beta_perp: np.ndarray, beta_par: np.ndarray, direction: np.ndarray
    ) -> None:
        self.v = v  # (N,3) the velocity linearised about
        self.accel = accel  # (N,3) total acceleration F/m + g_eff
        self.beta_perp = beta_perp  # (N,) secant rate |F|/(m |U_rel|)  [1/time]
        self.beta_par = beta_par  # (N,) tangent rate d|F|/d|U_rel| / m [1/time]
        self.direction = direction  # (N,3) unit U_rel (0 where U_rel = 0)

    def advance(self, x: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Integrate the linearised motion exactly from ``(x, v)`` over ``dt``."""
        x_out = np.empty_like(x)
        v_out = np.empty_like(v)
        _k.advance(x, v, self.v, self.accel, self.beta_perp, self.beta_par, self.direction, dt, x_out, v_out)
        return x_out, v_out


class Model:
    """Everything :func:`flowseq.track` needs from the drag object, checked once.

    The drag object's ``compute(positions, velocities, radii, time=None,
    out=None, fluid_out=None)`` is always called with ``fluid_out``: it fills
    that ``(N, 3)`` array with the fluid velocity at the particles (as
    :meth:`flowseq.DragForce.compute` does) in the same pass as the force.
    """

    def __init__(
        self,
        drag: DragForce,
        radii: np.ndarray,
        mass: np.ndarray,
        density: np.ndarray,
        gravity: np.ndarray,
        buoyancy: bool,
    ) -> None:
        for attr in ("compute", "fluid_velocity"):
            if not callable(getattr(drag, attr, None)):
                raise ParticleInputError(
                    f"drag must be a flowseq.DragForce (or have .compute and .fluid_velocity); {type(drag).__name__} has no .{attr}"
                )
        self.drag = drag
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
        self.rho_const = _constant_density(drag, law) if self.buoyancy else None

    def select(self, mask: np.ndarray | None) -> None:
        """Restrict the per-particle arrays to ``mask`` (``None``: all particles again)."""
        if mask is None:
            self.radii, self.mass, self.density = self._all
        else:
            self.radii, self.mass, self.density = (a[mask] for a in self._all)

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Which of the positions ``x`` are inside the drag region (all of them without one)."""
        if self.region is None:
            return np.ones(len(x), dtype=bool)
        return np.asarray(self.region.contains(x), dtype=bool)

    def _ln_slope(self, re: np.ndarray) -> np.ndarray:
        """``d ln(Cd Re) / d ln Re`` of the law (0 for a law-free drag object: Stokes-like)."""
        law = self.law
        if law is None or re.size == 0:
            return np.zeros_like(re)
        code = getattr(law, "kernel_code", -1)
        if code >= 0:  # a flowseq law: its closed form
            out = np.empty_like(re)
            _laws.ln_slope_array(int(code), np.asarray(law.kernel_params, dtype=np.float64), re, out)
            return np.clip(out, *_SLOPE_CLIP)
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
        return np.clip(out, *_SLOPE_CLIP)

    def _density_ratio(self, x: np.ndarray, t: float, sel) -> np.ndarray:
        """``rho_f / rho_p`` of the particles ``sel`` (inside the region), 0 elsewhere and without buoyancy."""
        rho_ratio = np.zeros(len(x))
        if self.buoyancy and sel is not None:
            if self.rho_const is not None:
                rho_ratio[sel] = self.rho_const / self.density[sel]
            else:
                rho = np.asarray(self.drag.fluid_density(x[sel], time=t), dtype=np.float64).reshape(-1)
                rho_ratio[sel] = rho / self.density[sel]
        return rho_ratio

    def _probe_rate(self, x, v, t, j, speed, beta) -> None:
        """U_rel = 0 gives F = 0: set ``beta[j]`` to the rate of a tiny relative velocity (the Re -> 0 limit)."""
        vp = v[j].copy()
        vp[:, 2] -= speed[j]
        fp = np.asarray(self.drag.compute(x[j], vp, self.radii[j], time=t), dtype=np.float64)
        beta[j] = np.sqrt(np.einsum("ij,ij->i", fp, fp)) / (self.mass[j] * speed[j])

    def _tangent_rate(self, beta, speed, sel, count: int) -> np.ndarray:
        """The rate along U_rel, ``beta (1 + d ln(Cd Re)/d ln Re)``, of the ``count`` particles ``sel``."""
        beta_par = beta.copy()
        if self.law is not None and sel is not None:
            with np.errstate(divide="ignore"):
                re = 2.0 * self.radii[sel] * speed[sel] / self.nu if self.nu > 0 else np.full(count, np.inf)
            beta_par[sel] = beta[sel] * (1.0 + self._ln_slope(re))
        return beta_par

    def linearise(self, x: np.ndarray, v: np.ndarray, t: float, dt: float) -> Linearisation:
        """Evaluate the drag at ``(x, v, t)`` and linearise it there (``dt`` sets the velocity scale ``|g| dt``)."""
        n = len(x)
        x = np.ascontiguousarray(x, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        u = np.zeros((n, 3))
        # the fluid velocity of the same pass (0 outside the region)
        force = np.ascontiguousarray(self.drag.compute(x, v, self.radii, time=t, fluid_out=u), dtype=np.float64)
        inside = np.ascontiguousarray(self.inside(x))
        all_in = bool(inside.all())
        idx = None if all_in else np.flatnonzero(inside)
        # the particles inside the region: all, their indices, or None when there are none
        sel = slice(None) if all_in else (idx if idx.size else None)
        count = n if all_in else idx.size
        rho_ratio = self._density_ratio(x, t, sel)
        accel = np.empty((n, 3))
        beta = np.empty(n)
        direction = np.empty((n, 3))
        speed = np.empty(n)
        still = np.empty(n, dtype=np.bool_)
        _k.rates(
            force,
            u,
            v,
            self.mass,
            self.radii,
            inside,
            self.gravity,
            rho_ratio,
            self.nu,
            self.g_norm * dt,
            _ZERO_REL,
            _PROBE_REL,
            accel,
            beta,
            direction,
            speed,
            still,
        )
        if still.any():
            self._probe_rate(x, v, t, np.flatnonzero(still), speed, beta)
        beta_par = self._tangent_rate(beta, speed, sel, count)
        return Linearisation(v, accel, beta, beta_par, direction)


def _constant_density(drag, law) -> float | None:
    """The fluid density buoyancy uses: the law's constant, or None when the drag samples a density field."""
    if getattr(drag, "use_density_field", False):
        if not callable(getattr(drag, "fluid_density", None)):
            raise ParticleInputError(
                "buoyancy with use_density_field needs a DragForce that samples the density "
                "(.fluid_density(positions, time)); give the law a constant fluid_density instead"
            )
        return None
    if law is None or not hasattr(law, "fluid_density"):
        raise ParticleInputError("buoyancy needs the fluid density: the drag object has no .model.fluid_density")
    return float(law.fluid_density)


def step(model: Model, x: np.ndarray, v: np.ndarray, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One exponential midpoint step; returns the new positions and velocities."""
    h = 0.5 * dt
    x_mid, v_mid = model.linearise(x, v, t, dt).advance(x, v, h)
    # re-linearise at the midpoint and integrate the full step from the start state
    return model.linearise(x_mid, v_mid, t + h, dt).advance(x, v, dt)


class FusedModel:
    """The exponential midpoint step of :func:`step` for a :class:`~flowseq.DragForce`, in two fused passes.

    State arrays are allocated once; :meth:`step` writes into the caller's
    output arrays.  ``exit_time`` (NaN until a particle first leaves the
    region) is filled by the kernel; with ``stop`` a particle that leaves is
    stopped there (zero velocity, not moved again).
    """

    def __init__(self, model: Model, stop: bool, exit_time: np.ndarray) -> None:
        self.drag = model.drag
        n = len(model.radii)
        self.n = n
        self.stop = bool(stop)
        self.g_norm = model.g_norm
        self.exit_time = exit_time
        self.active = np.ones(n, dtype=np.uint8)
        self.per = (model.radii, model.mass, model.density, self.active, exit_time)
        self.tp = _ks.tracker_params(model.gravity, _ZERO_REL, _PROBE_REL, model.buoyancy, stop, _SLOPE_CLIP)
        self.work = (np.empty((n, 3)), np.empty(n), np.empty(n, dtype=STATUS_DTYPE))
        self.mid = (np.empty((n, 3)), np.empty((n, 3)))
        self.counts = np.zeros(((n + BLOCK_SIZE - 1) // BLOCK_SIZE, N_CODES), dtype=np.int64)

    @staticmethod
    def usable(drag: object) -> bool:
        """Whether ``drag`` is a DragForce whose drag pass is the library's own (not overridden)."""
        from ..force import DragForce

        return isinstance(drag, DragForce) and type(drag).compute is DragForce.compute

    @property
    def status(self) -> np.ndarray:
        """The per-particle status codes of the last pass (:mod:`flowseq.status`)."""
        return self.work[2]

    def first_exits(self, x: np.ndarray, v: np.ndarray, t: float) -> int:
        """Note ``t`` as the exit time of the particles outside the region at the start (stopping them with ``stop``)."""
        params = self.drag.kernel_inputs(t, 0)[0]
        return int(_ks.first_exits(x, v, self.active, self.exit_time, params, t, self.stop))

    def step(self, x: np.ndarray, v: np.ndarray, t: float, t_next: float, x_out: np.ndarray, v_out: np.ndarray) -> int:
        """Step from ``(x, v)`` at ``t`` to ``t_next`` into ``(x_out, v_out)``; returns how many particles left the region.

        ``(x_out, v_out)`` may be ``(x, v)``: the full stage reads each
        particle's start state before it writes the particle's new one.
        """
        dt = t_next - t
        h = 0.5 * dt
        xm, vm = self.mid
        self._stage((x, v, x, v, xm, vm), t, h, dt, t + h, False)
        tally = self._stage((x, v, xm, vm, x_out, v_out), t + h, dt, dt, t_next, True)
        return int(tally[EXITED])

    def _stage(self, state: tuple, t_lin: float, tau: float, dt: float, t_end: float, exits: bool) -> np.ndarray:
        """One pass: linearise at ``state[2:4]`` (time ``t_lin``), integrate over ``tau``; the drag errors raised."""
        params, frames, mrf = self.drag.kernel_inputs(t_lin, self.n)
        _ks.set_stage(self.tp, tau, t_end, exits, self.g_norm * dt)
        counts = self.counts
        counts.fill(0)
        run(_ks.stage, self.n, *state, *self.per, frames, params, mrf, self.tp, *self.work, counts)
        tally = counts.sum(axis=0)
        if tally[list(ERROR_ORDER)].any():
            self.drag.raise_for_status(tally, self.status, state[2], state[3], self.per[0], t_lin)
        return tally
