"""The checks of :func:`flowseq.track`'s arguments, made before anything runs or is written.

:func:`check_particles` turns the particle arrays into float64 copies (through
:mod:`flowseq.particles`, the one particle-input check), :func:`check_times`
the start, end and step, :func:`check_options` the keywords, and
:func:`check_time_range` refuses a run that a non-periodic sequence does not
cover.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParticleInputError, TimeRangeError, as_number
from ..particles import as_per_particle, as_vectors

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = [
    "Particles",
    "check_particles",
    "check_times",
    "check_output_every",
    "check_options",
    "check_time_range",
    "finite_scalar",
]


class Particles(NamedTuple):
    """The checked particle set: ``(N, 3)`` positions and velocities, ``(N,)`` radii and densities."""

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    density: np.ndarray

    @property
    def mass(self) -> np.ndarray:
        """``4/3 pi r^3 rho_p`` of each particle."""
        return (4.0 / 3.0) * math.pi * self.radii**3 * self.density


def finite_scalar(name: str, value: object) -> float:
    """``value`` as a finite float.

    Raises
    ------
    ParticleInputError
        Not a number, or not finite.
    """
    return as_number(name, value, error=ParticleInputError)


def check_particles(
    positions: ArrayLike, velocities: ArrayLike | None, radii: ArrayLike, particle_density: ArrayLike
) -> Particles:
    """Check the particle arguments of :func:`flowseq.track` (``velocities=None``: at rest).

    Raises
    ------
    ParticleInputError
        No particle, a wrong shape or row count, a non-finite value, a radius
        or density that is not positive.
    """
    pos = as_vectors("positions", positions, None)
    n = pos.shape[0]
    if n == 0:
        raise ParticleInputError("positions is empty: give at least one particle")
    vel = np.zeros((n, 3)) if velocities is None else as_vectors("velocities", velocities, n)
    rad = as_per_particle("radii", radii, n, "a radius")
    rho_p = as_per_particle("particle_density", particle_density, n, "a particle density")
    return Particles(pos, vel, rad, rho_p)


def check_times(t_start: float, t_end: float, dt: float) -> tuple[float, float, float]:
    """``(t_start, t_end, dt)`` as floats, with ``dt > 0`` and ``t_end >= t_start``.

    Raises
    ------
    ParticleInputError
        A value that is not a finite number, ``dt <= 0`` or ``t_end < t_start``.
    """
    t0 = finite_scalar("t_start", t_start)
    t1 = finite_scalar("t_end", t_end)
    step = finite_scalar("dt", dt)
    if step <= 0:
        raise ParticleInputError(f"dt must be positive, got {dt!r}")
    if t1 < t0:
        raise ParticleInputError(f"t_end ({t1!r}) is before t_start ({t0!r}); give t_end >= t_start")
    return t0, t1, step


def check_output_every(output_every: int) -> int:
    """``output_every`` as a positive int.

    Raises
    ------
    ParticleInputError
        Not a positive integer (a bool is not one).
    """
    if isinstance(output_every, bool) or not isinstance(output_every, (int, np.integer)) or output_every < 1:
        raise ParticleInputError(f"output_every must be a positive integer, got {output_every!r}")
    return int(output_every)


def check_options(on_exit: str, callback: Callable | None) -> None:
    """Check ``on_exit`` and ``callback``.

    Raises
    ------
    ParticleInputError
        ``on_exit`` not ``"continue"`` or ``"stop"``; a callback that is not callable.
    """
    if on_exit not in ("continue", "stop"):
        raise ParticleInputError(f"on_exit must be 'continue' or 'stop', got {on_exit!r}")
    if callback is not None and not callable(callback):
        raise ParticleInputError(f"callback must be callable, got {type(callback).__name__}")


def check_time_range(drag: DragForce, t0: float, t1: float) -> None:
    """Fail before the run, not in its middle, when a non-periodic sequence does not cover it.

    Raises
    ------
    TimeRangeError
        ``drag.source`` is a sequence with ``extrapolation="error"`` whose
        times do not cover ``t0 .. t1``.
    """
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
