"""Numba kernels of the particle tracker: the drag rates and the exact step of the linearised motion.

:mod:`flowseq.tracking.model` linearises the drag about the particles' state
and calls :func:`rates` for the acceleration and relaxation rate of each
particle; :func:`advance` then integrates the linear equation of motion
exactly over a step.  :func:`rate_one` and :func:`advance_one` are the
per-particle bodies of both, shared with the fused step of
:mod:`flowseq.kernels.step`.  :func:`phi1` and :func:`psi1` are the two integrals of
``exp(-beta t)`` it needs, written to stay accurate as ``beta dt -> 0``;
:func:`phi_psi` gives both from one ``expm1``.
"""

from __future__ import annotations

import math

from numba import njit

from ._jit import SCALAR

__all__ = ["phi_psi", "phi1", "psi1", "rate_one", "rates", "advance_one", "advance"]


@njit(**SCALAR)
def phi_psi(beta: float, dt: float) -> tuple[float, float]:
    """``(phi1(beta, dt), psi1(beta, dt))`` with one ``expm1`` for both (bit for bit the same values)."""
    z = beta * dt
    em = math.expm1(-z) if z > 1e-8 else 0.0
    phi = -em / beta if z > 1e-8 else dt * (1.0 - 0.5 * z)
    if z > 1e-4:
        psi = dt * dt * (z + em) / (z * z)
    else:
        psi = dt * dt * (0.5 - z / 6.0 + z * z / 24.0)
    return phi, psi


@njit(**SCALAR)
def phi1(beta: float, dt: float) -> float:
    """``(1 - exp(-beta dt)) / beta`` (-> dt as beta -> 0)."""
    return phi_psi(beta, dt)[0]


@njit(**SCALAR)
def psi1(beta: float, dt: float) -> float:
    """``(beta dt - 1 + exp(-beta dt)) / beta^2`` (-> dt^2/2 as beta -> 0)."""
    return phi_psi(beta, dt)[1]


@njit(**SCALAR)
def rate_one(fx, fy, fz, ux, uy, uz, vx, vy, vz, m, r, inside, geff, g, nu, g_dt, zero_rel, probe_rel):
    """One particle's ``(a0, a1, a2, beta, e0, e1, e2, speed, still)`` from its force ``f``, fluid ``u`` and velocity ``v``.

    ``a = f/m + g geff``; inside the region, ``beta = |f|/(m |u - v|)`` and
    ``e`` the unit relative velocity; ``still`` marks a (numerically) zero
    relative velocity, for which ``speed`` is the probe speed (else ``|u - v|``).
    """
    a0 = fx / m + g[0] * geff
    a1 = fy / m + g[1] * geff
    a2 = fz / m + g[2] * geff
    if not inside:
        return a0, a1, a2, 0.0, 0.0, 0.0, 0.0, 0.0, False
    r0 = ux - vx
    r1 = uy - vy
    r2 = uz - vz
    s = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    scale = max(math.sqrt(ux**2 + uy**2 + uz**2), math.sqrt(vx**2 + vy**2 + vz**2), g_dt, 1e-30)
    if nu > 0.0:
        scale = max(scale, nu / r)
    if s > zero_rel * scale:
        f = math.sqrt(fx**2 + fy**2 + fz**2)
        return a0, a1, a2, f / (m * s), r0 / s, r1 / s, r2 / s, s, False
    return a0, a1, a2, 0.0, 0.0, 0.0, 0.0, probe_rel * scale, True


@njit(cache=True, nogil=True, error_model="numpy")
def rates(
    force,
    u,
    v,
    mass,
    radii,
    inside,
    gravity,
    rho_ratio,
    nu,
    g_dt,
    zero_rel,
    probe_rel,
    accel,
    beta,
    direction,
    speed,
    still,
):
    """Per particle: acceleration ``F/m + g_eff``, secant rate, unit relative velocity (:func:`rate_one`).

    ``still[i]`` marks particles inside the region with (numerically) zero
    relative velocity; for them ``speed[i]`` is set to the probe speed.
    """
    g = (gravity[0], gravity[1], gravity[2])
    for i in range(force.shape[0]):
        geff = 1.0 - rho_ratio[i] if inside[i] else 1.0
        a0, a1, a2, b, e0, e1, e2, s, st = rate_one(
            force[i, 0],
            force[i, 1],
            force[i, 2],
            u[i, 0],
            u[i, 1],
            u[i, 2],
            v[i, 0],
            v[i, 1],
            v[i, 2],
            mass[i],
            radii[i],
            inside[i],
            geff,
            g,
            nu,
            g_dt,
            zero_rel,
            probe_rel,
        )
        accel[i, 0], accel[i, 1], accel[i, 2] = a0, a1, a2
        direction[i, 0], direction[i, 1], direction[i, 2] = e0, e1, e2
        beta[i] = b
        speed[i] = s
        still[i] = st


@njit(**SCALAR)
def advance_one(x, v, v_lin, a, bp, bt, e, dt):
    """Exact step of one particle's linearised motion: the new ``(x, v)`` as two 3-tuples (see :func:`advance`)."""
    e0, e1, e2 = e
    d0, d1, d2 = v_lin[0] - v[0], v_lin[1] - v[1], v_lin[2] - v[2]
    dpar = d0 * e0 + d1 * e1 + d2 * e2
    a0 = a[0] + bp * d0 + (bt - bp) * dpar * e0
    a1 = a[1] + bp * d1 + (bt - bp) * dpar * e1
    a2 = a[2] + bp * d2 + (bt - bp) * dpar * e2
    apar = a0 * e0 + a1 * e1 + a2 * e2
    fp, gp = phi_psi(bp, dt)
    ft, gt = phi_psi(bt, dt) if bt != bp else (fp, gp)
    return (
        (
            x[0] + v[0] * dt + gp * a0 + (gt - gp) * apar * e0,
            x[1] + v[1] * dt + gp * a1 + (gt - gp) * apar * e1,
            x[2] + v[2] * dt + gp * a2 + (gt - gp) * apar * e2,
        ),
        (
            v[0] + fp * a0 + (ft - fp) * apar * e0,
            v[1] + fp * a1 + (ft - fp) * apar * e1,
            v[2] + fp * a2 + (ft - fp) * apar * e2,
        ),
    )


@njit(cache=True, nogil=True, error_model="numpy")
def advance(x, v, v_lin, accel, beta_perp, beta_par, direction, dt, x_out, v_out):
    """Exact step of ``dv/dt = a - J (v - v_lin)`` from ``(x, v)`` over ``dt``.

    ``J = beta_par e e^T + beta_perp (I - e e^T)``; the constant part is
    ``a_eff = a + J (v_lin - v)``, and ``v = v0 + phi(J) a_eff``, ``x = x0 +
    v0 dt + psi(J) a_eff`` (:func:`advance_one`).
    """
    for i in range(x.shape[0]):
        (x0, x1, x2), (v0, v1, v2) = advance_one(
            (x[i, 0], x[i, 1], x[i, 2]),
            (v[i, 0], v[i, 1], v[i, 2]),
            (v_lin[i, 0], v_lin[i, 1], v_lin[i, 2]),
            (accel[i, 0], accel[i, 1], accel[i, 2]),
            beta_perp[i],
            beta_par[i],
            (direction[i, 0], direction[i, 1], direction[i, 2]),
            dt,
        )
        x_out[i, 0], x_out[i, 1], x_out[i, 2] = x0, x1, x2
        v_out[i, 0], v_out[i, 1], v_out[i, 2] = v0, v1, v2
