r"""Tracking with the forces beyond drag: the step of :func:`flowseq.track` for a :class:`~flowseq.FluidForces`.

:class:`FluidModel` is the tracker's :class:`~flowseq.tracking.model.Model`
with the terms of :meth:`flowseq.FluidForces.coupling` in it, and
:class:`FluidStepper` steps it (with the particles' spin when the forces
have ``torque=True``).  :func:`tracked_forces` says which path a drag object
takes.  A ``FluidForces`` with no term and no torque is tracked as its
:class:`~flowseq.DragForce` (the same answers, bit for bit).

The scheme
----------
With ``m`` the particle mass, ``m_A = C_A rho V`` the added mass and
``M = m + m_A``, :meth:`~flowseq.FluidForces.coupling` gives at a state

.. math:: M \dot v = k (u - v) + F_{ex} + m\, g_{eff},

``k`` the drag factor (``attenuate`` included), ``F_ex`` lift, Magnus,
pressure gradient and ``C_A rho V Du/Dt``.  The added mass is on the left:
it is implicit, and no time-step limit comes from it.  Linearised about the
state as :mod:`flowseq.tracking.model` does for the drag alone, the
relaxation rate across the relative velocity is ``k/M`` and along it
``(k/M)(1 + d ln(Cd Re)/d ln Re)``; ``F_ex`` and the fluid velocity are
held over the (half) step, and the same exponential midpoint step follows
(:func:`fluid_step`).  With ``torque=True`` the spin obeys

.. math:: I \dot\omega_p = k_r (\omega/2 - \omega_p), \qquad I = m d^2/10,

integrated exactly with ``k_r`` and ``omega/2`` of the linearisation state
(the start for the half step, the midpoint for the full step): exact in the
Stokes range of a steady vorticity, where ``k_r = pi mu d^3`` is constant.
The spin enters the Magnus lift and the torque; without ``torque`` the
particles do not spin (``omega_p = 0``).  Outside the region every term is
zero: the spin is kept, the particle feels gravity only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .model import Linearisation, Model

if TYPE_CHECKING:
    from ..forces import FluidForces

__all__ = ["tracked_forces", "FluidModel", "FluidLinearisation", "fluid_step", "FluidStepper"]


def tracked_forces(drag: object) -> tuple[object, FluidForces | None]:
    """``(drag object of the drag-only path, FluidForces or None)`` for ``drag`` given to :func:`flowseq.track`.

    A ``FluidForces`` with terms or torque takes :class:`FluidModel`; one with
    the drag alone is tracked as its ``DragForce``; anything else as it is.
    """
    from ..forces import FluidForces

    if not isinstance(drag, FluidForces):
        return drag, None
    return drag.drag, (None if drag.drag_only else drag)


class FluidLinearisation(Linearisation):
    """A :class:`~flowseq.tracking.model.Linearisation` with the spin's target and relaxation rate."""

    __slots__ = ("spin_target", "spin_rate")

    def __init__(self, lin: Linearisation, spin_target: np.ndarray | None, spin_rate: np.ndarray | None) -> None:
        super().__init__(lin.v, lin.accel, lin.beta_perp, lin.beta_par, lin.direction)
        self.spin_target = spin_target  # (N,3) omega/2 [1/time], or None without torque
        self.spin_rate = spin_rate  # (N,) k_r / I [1/time]

    def spin(self, w: np.ndarray | None, dt: float) -> np.ndarray | None:
        """The spin after ``dt`` from ``w``: ``w + (omega/2 - w)(1 - exp(-rate dt))`` (None without torque)."""
        if self.spin_target is None:
            return None
        relax = -np.expm1(-self.spin_rate * dt)[:, None]
        return w + (self.spin_target - w) * relax


class FluidModel(Model):
    """The tracker's model for a :class:`~flowseq.FluidForces`: drag, the terms, added mass and torque.

    Parameters
    ----------
    forces : FluidForces
    radii, mass, density : (N,) arrays
        Particle radius, mass and density.
    gravity : (3,) array
    buoyancy : bool
        As for :func:`flowseq.track` (a body force: the pressure-gradient term
        does not include it).
    """

    def __init__(
        self,
        forces: FluidForces,
        radii: np.ndarray,
        mass: np.ndarray,
        density: np.ndarray,
        gravity: np.ndarray,
        buoyancy: bool,
    ) -> None:
        super().__init__(forces.drag, radii, mass, density, gravity, buoyancy)
        self.forces = forces
        self.spins = bool(forces.torque)
        self._inertia_all = mass * (2.0 * radii) ** 2 / 10.0
        self.inertia = self._inertia_all

    def select(self, mask: np.ndarray | None) -> None:
        """Restrict the per-particle arrays to ``mask`` (``None``: all particles again)."""
        super().select(mask)
        self.inertia = self._inertia_all if mask is None else self._inertia_all[mask]

    def linearise(self, x: np.ndarray, v: np.ndarray, w: np.ndarray | None, t: float, dt: float) -> FluidLinearisation:
        """Evaluate the forces at ``(x, v, w, t)`` (``w`` the spin, None without torque) and linearise them there."""
        n = len(x)
        x = np.ascontiguousarray(x, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        c = self.forces.coupling(x, v, self.radii, time=t, angular_velocities=w)
        inside = self.inside(x)
        all_in = bool(inside.all())
        idx = None if all_in else np.flatnonzero(inside)
        sel = slice(None) if all_in else (idx if idx.size else None)
        count = n if all_in else idx.size
        geff = 1.0 - self._density_ratio(x, t, sel)  # 1 outside the region and without buoyancy
        total_mass = self.mass + c["added_mass"]
        rel = c["fluid_velocity"] - v
        k = c["drag_coefficient"]
        accel = (k[:, None] * rel + c["explicit_force"]) / total_mass[:, None]
        accel += self.gravity * (geff * self.mass / total_mass)[:, None]
        speed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        moving = speed > 0.0
        direction = np.zeros((n, 3))
        direction[moving] = rel[moving] / speed[moving, None]
        beta = k / total_mass
        beta_par = self._tangent_rate(beta, speed, sel, count)
        lin = Linearisation(v, accel, beta, beta_par, direction)
        if not self.spins:
            return FluidLinearisation(lin, None, None)
        return FluidLinearisation(lin, c["fluid_rotation"], c["torque_coefficient"] / self.inertia)


def fluid_step(
    model: FluidModel, x: np.ndarray, v: np.ndarray, w: np.ndarray | None, t: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One exponential midpoint step (:func:`flowseq.tracking.model.step`'s) with the spin; new ``(x, v, w)``."""
    h = 0.5 * dt
    lin = model.linearise(x, v, w, t, dt)
    x_mid, v_mid = lin.advance(x, v, h)
    lin = model.linearise(x_mid, v_mid, lin.spin(w, h), t + h, dt)
    x_new, v_new = lin.advance(x, v, dt)
    return x_new, v_new, lin.spin(w, dt)


class FluidStepper:
    """Steps of :func:`fluid_step` for :func:`flowseq.track`'s loop; every step makes new arrays.

    ``spin`` is the particles' angular velocity (``(N, 3)``, starting at
    ``spin0``, by default 0) with ``torque=True``, else None; a particle
    stopped by ``on_exit="stop"`` stops spinning too.
    """

    def __init__(self, model: FluidModel, stop: bool, exit_time: np.ndarray, spin0: np.ndarray | None = None) -> None:
        self.model, self.stop, self.exit_time = model, stop, exit_time
        n = len(exit_time)
        self.active = np.ones(n, dtype=bool)
        # (the steps replace the spin array, never write into it: spin0 is not copied)
        self.spin = None if not model.spins else (np.zeros((n, 3)) if spin0 is None else spin0)

    def start(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        """Note the particles outside the region at ``t`` (stopping them with ``stop``); the start velocities."""
        return self._exits(x, v, t)

    def step(self, x: np.ndarray, v: np.ndarray, t: float, t_next: float):
        """Step the active particles from ``t`` to ``t_next``; returns ``(x, v)``."""
        model, active = self.model, self.active
        w = self.spin
        if active.all():
            x, v, w = fluid_step(model, x, v, w, t, t_next - t)
        elif active.any():
            model.select(active)
            xa, va, wa = fluid_step(model, x[active], v[active], None if w is None else w[active], t, t_next - t)
            model.select(None)
            x, v = x.copy(), v.copy()
            x[active], v[active] = xa, va
            if w is not None:
                w = w.copy()
                w[active] = wa
        self.spin = w
        return x, self._exits(x, v, t_next)

    def _exits(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        """Note ``t`` as the exit time of the particles first seen outside; with ``stop`` stop them."""
        if self.model.region is None:
            return v
        left = np.isnan(self.exit_time) & ~self.model.inside(x)
        if left.any():
            self.exit_time[left] = t
            if self.stop:
                self.active &= ~left
                v = v.copy()
                v[left] = 0.0
                if self.spin is not None:
                    self.spin = self.spin.copy()
                    self.spin[left] = 0.0
        return v
