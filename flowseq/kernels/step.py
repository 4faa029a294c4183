"""The tracker's fused step: one parallel pass per stage of the exponential midpoint scheme.

:func:`flowseq.track` with a :class:`~flowseq.DragForce` moves its particles
with two calls of :data:`stage` per step (the scheme is
:mod:`flowseq.tracking.model`'s).  Per particle, in one pass: the drag
pass's gather and time blend (:func:`flowseq.kernels.drag.gather_block`,
MRF included) and status rule (:func:`~flowseq.kernels.drag.particle_code`),
the drag law (:func:`~flowseq.kernels.laws.drag_factor`), the linearisation
(:func:`~flowseq.kernels.integrate.rate_one`, with the Re -> 0 probe and the
law's closed-form slope :func:`~flowseq.kernels.laws.ln_slope`), the exact
step of the linearised motion (:func:`~flowseq.kernels.integrate.advance_one`)
and, in the full stage, the exit test of the new position.  The arithmetic
is that of the unfused path (``DragForce.compute`` + ``integrate.rates`` +
``integrate.advance``) operation for operation.

A stage linearises at ``(xl, vl)`` and integrates from ``(x0, v0)`` over
``tau`` into ``(xo, vo)``: the half stage has ``xl, vl = x0, v0`` and
``tau = dt/2``; the full stage linearises at the midpoint and integrates over
``dt``.  Arguments come in groups (tuples of arrays; the parallel entry point
takes the arrays one by one, see :mod:`flowseq.kernels.drag`):

``state``
    ``(x0, v0, xl, vl, xo, vo)``, float64 ``(N, 3)``.
``per``
    ``(radius, mass, rho_p, active, exit_time)``, ``(N,)``; ``active`` is
    uint8 (0: stopped, not moved), ``exit_time`` NaN until the particle first
    leaves the region.
``frames, params, mrf``
    Those of the drag pass (:meth:`flowseq.DragForce.kernel_inputs`).
``tp``
    float64 tracker parameters, layout ``T_*`` below (:func:`tracker_params`).
``work``
    ``(fluid (N, 3) float64, rho (N,) float64, status (N,) int8)``, scratch
    and the status codes of the stage (:mod:`flowseq.status`: the drag
    pass's codes, ``EXITED`` for a particle that left in this stage, ``STOPPED``).
``counts``
    int64 ``(nblocks, N_CODES)``: how many particles of each block got each code.

:func:`store` copies a state into the tracker's recording layout in memory
(one ``(obs, trajectory)`` array per component); :func:`store_be` copies
three components into the trajectory file's own bytes (big-endian rows,
:mod:`flowseq.tracking.classic`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from ..status import EXITED, MESH_CHECK, OK, OUTSIDE_REGION, OUTSIDE_WINDOW, STOPPED
from ._jit import BLOCK_SIZE, JIT, SCALAR, twins
from .args import unpack
from .drag import gather_block, particle_code
from .integrate import advance_one, rate_one
from .laws import drag_factor, ln_slope
from .regions import inside

__all__ = ["T_N", "tracker_params", "set_stage", "stage", "first_exits", "store", "store_be"]

# tracker parameter layout
_T_G = 0  # gravity, 3 slots
_T_G_DT = 3  # |g| dt: the velocity scale below which U_rel counts as zero
_T_ZERO_REL = 4
_T_PROBE_REL = 5
_T_BUOYANCY = 6
_T_TAU = 7  # the step the stage integrates over
_T_TIME = 8  # time of the stage's end state (the exit time)
_T_EXITS = 9  # 1.0: test the end state for exits
_T_STOP = 10  # 1.0: on_exit="stop"
_T_SLOPE = 11  # 2 slots: the clip of d ln(Cd Re)/d ln Re
#: length of the tracker parameter vector
T_N = 13


def tracker_params(
    gravity: Sequence[float], zero_rel: float, probe_rel: float, buoyancy: bool, stop: bool, clip: Sequence[float]
) -> np.ndarray:
    """The tracker parameter vector; :func:`set_stage` sets the per-stage slots."""
    tp = np.zeros(T_N)
    tp[_T_G : _T_G + 3] = gravity
    tp[_T_ZERO_REL] = zero_rel
    tp[_T_PROBE_REL] = probe_rel
    tp[_T_BUOYANCY] = 1.0 if buoyancy else 0.0
    tp[_T_STOP] = 1.0 if stop else 0.0
    tp[_T_SLOPE : _T_SLOPE + 2] = clip
    return tp


def set_stage(tp: np.ndarray, tau: float, time: float, exits: bool, g_dt: float) -> None:
    """Set the stage slots of ``tp`` in place: its step, its end time, whether it tests exits, ``|g| dt``."""
    tp[_T_G_DT] = g_dt
    tp[_T_TAU] = tau
    tp[_T_TIME] = time
    tp[_T_EXITS] = 1.0 if exits else 0.0


@njit(**SCALAR)
def _force_rates(code, u, v, r, m, rho, rho_p, law, nu, att, g, tp):
    """``(a, beta_perp, beta_par, e)`` of one particle of code ``code`` linearised at velocity ``v``."""
    lcode, lp = law
    drags = code == OK or code == MESH_CHECK
    held = drags or code == OUTSIDE_WINDOW  # inside the region (zero force outside the window)
    ux, uy, uz = u if drags else (0.0, 0.0, 0.0)
    vx, vy, vz = v
    wx, wy, wz = ux - vx, uy - vy, uz - vz
    k = att * drag_factor(lcode, lp, nu, rho, r, math.sqrt(wx * wx + wy * wy + wz * wz)) if drags else 0.0
    geff = 1.0 - rho / rho_p if (held and tp[_T_BUOYANCY] != 0.0) else 1.0
    a0, a1, a2, beta, e0, e1, e2, speed, still = rate_one(
        k * wx,
        k * wy,
        k * wz,
        ux,
        uy,
        uz,
        vx,
        vy,
        vz,
        m,
        r,
        held,
        geff,
        g,
        nu,
        tp[_T_G_DT],
        tp[_T_ZERO_REL],
        tp[_T_PROBE_REL],
    )
    if still:  # U_rel = 0 gives F = 0: the rate of a tiny relative velocity along -z (the Re -> 0 limit)
        pz = uz - (vz - speed)
        kp = att * drag_factor(lcode, lp, nu, rho, r, math.sqrt(wx * wx + wy * wy + pz * pz)) if drags else 0.0
        fx, fy, fz = kp * wx, kp * wy, kp * pz
        beta = math.sqrt(fx * fx + fy * fy + fz * fz) / (m * speed)
    beta_par = beta
    if held:
        re = 2.0 * r * speed / nu if nu > 0.0 else math.inf
        slope = min(max(ln_slope(lcode, lp, re), tp[_T_SLOPE]), tp[_T_SLOPE + 1])
        beta_par = beta * (1.0 + slope)
    return (a0, a1, a2), beta, beta_par, (e0, e1, e2)


@njit(**SCALAR)
def _first_seen_outside(region, x, y, z, seen):
    """Whether a particle at ``(x, y, z)`` whose exit time is ``seen`` (NaN: none yet) leaves the region now."""
    return math.isnan(seen) and not inside(region[0], region[1], x, y, z)


@njit(**JIT)
def _stage_block(start, stop, state, per, frames, params, mrf, tp, work, counts):
    """One stage for particles ``start..stop-1``; adds their codes to ``counts`` (one row)."""
    x0, v0, xl, vl, xo, vo = state
    rad, mass, rho_p, active, exit_time = per
    fluid, rho_b, status = work
    geom, tw, nframes, region, law, phys, flags = unpack(params)
    interp, use_rho, check_mesh = flags[0], flags[1], flags[2]
    nu, rho_c, att, hmin = phys
    g = (tp[_T_G], tp[_T_G + 1], tp[_T_G + 2])
    tau = tp[_T_TAU]
    exits = tp[_T_EXITS] != 0.0
    stopping = tp[_T_STOP] != 0.0
    off = start - start  # an int64, not the literal 0: the drag pass's gather_block serves this pass too
    gather_block(start, stop, xl, frames, tw, nframes, geom, interp, use_rho, mrf, fluid, rho_b, off, status)
    for i in range(start, stop):
        p0 = (x0[i, 0], x0[i, 1], x0[i, 2])
        q0 = (v0[i, 0], v0[i, 1], v0[i, 2])
        if not active[i]:
            (xo[i, 0], xo[i, 1], xo[i, 2]), (vo[i, 0], vo[i, 1], vo[i, 2]) = p0, q0
            status[i] = STOPPED
            counts[STOPPED] += 1
            continue
        x, y, z = xl[i, 0], xl[i, 1], xl[i, 2]
        vx, vy, vz = vl[i, 0], vl[i, 1], vl[i, 2]
        r = rad[i]
        code = particle_code(x, y, z, vx, vy, vz, r, region[0], region[1], status[i], check_mesh, hmin)
        rho = rho_b[i] if use_rho else rho_c
        u = (fluid[i, 0], fluid[i, 1], fluid[i, 2])
        a, bp, bt, e = _force_rates(code, u, (vx, vy, vz), r, mass[i], rho, rho_p[i], law, nu, att, g, tp)
        (px, py, pz), (qx, qy, qz) = advance_one(p0, q0, (vx, vy, vz), a, bp, bt, e, tau)
        if exits and _first_seen_outside(region, px, py, pz, exit_time[i]):
            exit_time[i] = tp[_T_TIME]
            if code == OK or code == OUTSIDE_REGION:
                code = EXITED
            if stopping:
                qx, qy, qz = 0.0, 0.0, 0.0
                active[i] = 0
        xo[i, 0], xo[i, 1], xo[i, 2] = px, py, pz
        vo[i, 0], vo[i, 1], vo[i, 2] = qx, qy, qz
        status[i] = code
        counts[code] += 1


def _stage(
    x0, v0, xl, vl, xo, vo, rad, mass, rho_p, active, exit_time, frames, params, mrf, tp, fluid, rho, status, counts
):
    """One stage over all particles (the arrays one by one: a parallel loop takes no tuples of arrays)."""
    (u0, u1, u2, u3), (r0, r1, r2, r3) = frames
    n = x0.shape[0]
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        _stage_block(
            blk * BLOCK_SIZE,
            min(n, (blk + 1) * BLOCK_SIZE),
            (x0, v0, xl, vl, xo, vo),
            (rad, mass, rho_p, active, exit_time),
            ((u0, u1, u2, u3), (r0, r1, r2, r3)),
            params,
            mrf,
            tp,
            (fluid, rho, status),
            counts[blk],
        )


#: (serial, parallel) compilations of one stage
stage = twins(_stage)


@njit(**JIT)
def first_exits(x, v, active, exit_time, params, time, stop):
    """Note ``time`` as the exit time of the particles outside the region at the start; returns how many.

    With ``stop`` they become inactive, with zero velocity.  Serial: it runs once per run.
    """
    region = unpack(params)[3]
    count = 0
    for i in range(x.shape[0]):
        if _first_seen_outside(region, x[i, 0], x[i, 1], x[i, 2], exit_time[i]):
            exit_time[i] = time
            count += 1
            if stop:
                active[i] = 0
                v[i, 0] = 0.0
                v[i, 1] = 0.0
                v[i, 2] = 0.0
    return count


@njit(**JIT)
def store(x, v, states, j):
    """``states[c, j, i]`` = component ``c`` of ``(x, v)`` of particle ``i`` (x, y, z, vx, vy, vz).

    Serial: a copy runs at memory speed, and a parallel call would wait for
    threads that a busy machine may not have ready.
    """
    for i in range(x.shape[0]):
        states[0, j, i] = x[i, 0]
        states[1, j, i] = x[i, 1]
        states[2, j, i] = x[i, 2]
        states[3, j, i] = v[i, 0]
        states[4, j, i] = v[i, 1]
        states[5, j, i] = v[i, 2]


_U = np.uint64


@njit(**JIT)
def _swap64(b):
    """The uint64 ``b`` with its eight bytes reversed."""
    b = ((b & _U(0x00FF00FF00FF00FF)) << _U(8)) | ((b >> _U(8)) & _U(0x00FF00FF00FF00FF))
    b = ((b & _U(0x0000FFFF0000FFFF)) << _U(16)) | ((b >> _U(16)) & _U(0x0000FFFF0000FFFF))
    return (b << _U(32)) | (b >> _U(32))


def _store_be(bits, words, first, stride):
    """Columns ``c`` of ``bits`` (float64 values as uint64, ``(N, 3)``) as big-endian float64 into ``words``.

    Value ``i`` of column ``c`` becomes the uint64 word ``first + c * stride
    + i``, which holds the bytes of a big-endian float64 on a little-endian
    machine (the only kind this kernel is for).  One 8-byte store per value:
    twice as fast as two 4-byte ones at 10⁶ particles (4.2 against 8.2 ms a
    record), so the words must be 8-byte aligned (the caller takes another
    way otherwise).  Parallel over blocks of particles
    (:func:`~flowseq.kernels._jit.run`): unlike :func:`store`, it runs
    between the step's parallel passes, in the threads they keep ready.
    """
    n = bits.shape[0]
    for b in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        for i in range(b * BLOCK_SIZE, min(n, (b + 1) * BLOCK_SIZE)):
            for c in range(3):
                words[first + c * stride + i] = _swap64(bits[i, c])


store_be = twins(_store_be)
