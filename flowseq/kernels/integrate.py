"""Numba kernels of the particle tracker: the drag rates and the exact step of the linearised motion.

:mod:`flowseq.tracking.model` linearises the drag about the particles' state
and calls :func:`rates` for the acceleration and relaxation rate of each
particle; :func:`advance` then integrates the linear equation of motion
exactly over a step.  :func:`phi1` and :func:`psi1` are the two integrals of
``exp(-beta t)`` it needs, written to stay accurate as ``beta dt -> 0``.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["phi1", "psi1", "rates", "advance"]


@njit(cache=True, nogil=True, error_model="numpy")
def phi1(beta: float, dt: float) -> float:
    """``(1 - exp(-beta dt)) / beta`` (-> dt as beta -> 0)."""
    z = beta * dt
    if z > 1e-8:
        return -math.expm1(-z) / beta
    return dt * (1.0 - 0.5 * z)


@njit(cache=True, nogil=True, error_model="numpy")
def psi1(beta: float, dt: float) -> float:
    """``(beta dt - 1 + exp(-beta dt)) / beta^2`` (-> dt^2/2 as beta -> 0)."""
    z = beta * dt
    if z > 1e-4:
        return dt * dt * (z + math.expm1(-z)) / (z * z)
    return dt * dt * (0.5 - z / 6.0 + z * z / 24.0)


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
        scale = max(
            math.sqrt(u[i, 0] ** 2 + u[i, 1] ** 2 + u[i, 2] ** 2),
            math.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2),
            g_dt,
            1e-30,
        )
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
def advance(x, v, v_lin, accel, beta_perp, beta_par, direction, dt, x_out, v_out):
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
        fp, ft = phi1(bp, dt), phi1(bt, dt)
        gp, gt = psi1(bp, dt), psi1(bt, dt)
        v_out[i, 0] = v[i, 0] + fp * a0 + (ft - fp) * apar * e0
        v_out[i, 1] = v[i, 1] + fp * a1 + (ft - fp) * apar * e1
        v_out[i, 2] = v[i, 2] + fp * a2 + (ft - fp) * apar * e2
        x_out[i, 0] = x[i, 0] + v[i, 0] * dt + gp * a0 + (gt - gp) * apar * e0
        x_out[i, 1] = x[i, 1] + v[i, 1] * dt + gp * a1 + (gt - gp) * apar * e1
        x_out[i, 2] = x[i, 2] + v[i, 2] * dt + gp * a2 + (gt - gp) * apar * e2
