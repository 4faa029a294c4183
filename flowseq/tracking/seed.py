"""Particle sets: :func:`seed_particles` places particles at random in a region.

(:func:`flowseq.io.particles.read_particles` reads them from a file.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParticleInputError
from ..particles import as_per_particle, as_vectors

if TYPE_CHECKING:
    from ..regions import Region

__all__ = ["seed_particles"]


def seed_particles(
    region: Region,
    n: int,
    radius: ArrayLike,
    *,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    velocity: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    vel = (
        np.zeros((n, 3)) if velocity is None else np.broadcast_to(as_vectors("velocity", velocity, 1)[0], (n, 3)).copy()
    )
    return out, vel, radii
