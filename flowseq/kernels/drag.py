"""The fused drag pass and the fluid the drag sees.

Per particle, in one pass: region test -> (MRF position mapping) -> cell
location (:mod:`.locate`) -> gather of the corners of each of the K <= 4
frames -> time blend -> (MRF velocity rotation) -> drag law -> force, and a
status code (:mod:`flowseq.status`).

Arguments come in groups (tuples), built once per ``DragForce`` or per call:

``particles``
    ``(pos (N,3), vel (N,3), rad (N,))``, all float32 or all float64.
``frames``
    ``(velocity 4-tuple of (ncells, 3), density 4-tuple of (ncells,))``;
    unused slots repeat frame 0 (:func:`flowseq.source.pack_frames`).
``params``
    float64 vector of the scalar groups (:mod:`.args`): grid geometry, time
    weights and frame count, region, drag law, physics ``(nu,
    rho_constant, attenuate, smallest_bin)`` and flags ``(interp, use_rho,
    check_mesh, want_fluid)`` (fluid pass: ``(interp, use_rho, want_rho)``).
``mrf``
    float64 ``(M, MRF_ROW)`` (:mod:`.mrf`), or None without an MRF region
    (a type of its own: numba drops the MRF code from that compilation).
``outs``
    ``(force (N,3) float64, fluid (N,3) or (1,3) float64, status (N,) int8)``.

How the code is written (it matters ~10x for speed): functions that take
field arrays are straight-line leaves (:mod:`.gather`); the per-call groups
are tuples of scalars unpacked once per block; particles are processed in
blocks of :data:`~._jit.BLOCK_SIZE`: phase 1 gathers the block's fluid
velocity (and density) -- a lean loop of random reads, so the CPU keeps many
cache misses in flight -- and phase 2 checks each particle and turns the
gathered velocity into the force while the block is still in L1.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..status import MESH_CHECK, NEGATIVE_RADIUS, NONFINITE, OK, OUTSIDE_REGION, OUTSIDE_WINDOW
from ._jit import BLOCK_SIZE, JIT, SCALAR, twins
from .args import unpack
from .gather import bin3, blend1, tri3
from .laws import drag_factor
from .locate import locate
from .mrf import IDENTITY_FRAME, frozen_position, lab_velocity, mrf_frame, region_of
from .regions import inside

__all__ = ["gather_block", "particle_code", "drag", "fluid"]


@njit(**JIT)
def gather_block(start, stop, pos, frames, tw, nframes, geom, interp, use_rho, mrf, out_u, out_rho, rho_off, status):
    """Fluid velocity (into ``out_u[i]``) and density (into ``out_rho[i - rho_off]``) of particles ``start..stop-1``.

    ``status[i]`` becomes ``OUTSIDE_WINDOW`` (and the values 0) where a cell
    the value needs is not in the window, else ``OK``.  Every position, NaN
    and inf included, maps to a valid cell of a whole grid: other checks are
    the caller's.  Inside an MRF region the position is rotated into the
    frozen-rotor field and the velocity rotated back.
    """
    (u0, u1, u2, u3), (r0, r1, r2, r3) = frames
    w0, w1, w2, w3 = tw
    frame = IDENTITY_FRAME  # the MRF frame of the current particle (identity until a region holds it)
    loaded = -1  # the MRF row whose frame that is
    for i in range(start, stop):
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        m = -1
        if mrf is not None:  # None (no MRF) is a type: that compilation has none of the MRF code
            m = region_of(mrf, x, y, z)
        sx, sy, sz = x, y, z
        if mrf is not None and m >= 0:
            if m != loaded:
                frame = mrf_frame(mrf, m)
                loaded = m
            sx, sy, sz = frozen_position(frame, x, y, z)
        ok, b, ox, oy, oz, fx, fy, fz = locate(sx, sy, sz, geom, interp)
        if not ok:
            status[i] = OUTSIDE_WINDOW
            out_u[i, 0] = 0.0
            out_u[i, 1] = 0.0
            out_u[i, 2] = 0.0
            if use_rho:
                out_rho[i - rho_off] = 0.0
            continue
        status[i] = OK
        if interp:
            vx, vy, vz = tri3(u0, b, ox, oy, oz, fx, fy, fz)
        else:
            vx, vy, vz = bin3(u0, b)
        ux, uy, uz = w0 * vx, w0 * vy, w0 * vz
        if nframes > 1:
            if interp:
                vx, vy, vz = tri3(u1, b, ox, oy, oz, fx, fy, fz)
            else:
                vx, vy, vz = bin3(u1, b)
            ux, uy, uz = ux + w1 * vx, uy + w1 * vy, uz + w1 * vz
            if nframes > 2:
                if interp:
                    vx, vy, vz = tri3(u2, b, ox, oy, oz, fx, fy, fz)
                else:
                    vx, vy, vz = bin3(u2, b)
                ux, uy, uz = ux + w2 * vx, uy + w2 * vy, uz + w2 * vz
                if nframes > 3:
                    if interp:
                        vx, vy, vz = tri3(u3, b, ox, oy, oz, fx, fy, fz)
                    else:
                        vx, vy, vz = bin3(u3, b)
                    ux, uy, uz = ux + w3 * vx, uy + w3 * vy, uz + w3 * vz
        if mrf is not None and m >= 0:
            ux, uy, uz = lab_velocity(frame, x, y, z, ux, uy, uz)
        out_u[i, 0] = ux
        out_u[i, 1] = uy
        out_u[i, 2] = uz
        if use_rho:
            rho = blend1(r0, r1, r2, r3, tw, nframes, interp, b, ox, oy, oz, fx, fy, fz)
            out_rho[i - rho_off] = rho


@njit(**SCALAR)
def particle_code(x, y, z, vx, vy, vz, r, rcode, rp, gathered, check_mesh, hmin):
    """The status of one particle of the drag pass: the first of the checks below it fails, else ``OK``.

    Non-finite values (``NONFINITE``), a negative radius, outside the region
    ``(rcode, rp)`` (``OUTSIDE_REGION``, not an error), the gather's code
    ``gathered`` (``OUTSIDE_WINDOW`` from :func:`gather_block`), larger than
    the smallest bin ``hmin`` with ``check_mesh`` (``MESH_CHECK``: the force
    is still computed).  The tracker's fused step uses the same rule.
    """
    if not (
        math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(z)
        and math.isfinite(vx)
        and math.isfinite(vy)
        and math.isfinite(vz)
        and math.isfinite(r)
    ):
        return NONFINITE
    if r < 0.0:
        return NEGATIVE_RADIUS
    if not inside(rcode, rp, x, y, z):
        return OUTSIDE_REGION
    if gathered == OUTSIDE_WINDOW:
        return OUTSIDE_WINDOW
    if check_mesh and 2.0 * r > hmin:
        return MESH_CHECK
    return OK


@njit(**JIT)
def _drag_block(start, stop, particles, frames, params, mrf, outs):
    """Forces on particles ``start..stop-1``; returns the counts ``(outside_window, nonfinite, negative, too_big)``.

    With ``want_fluid`` the fluid velocity the drag used goes into
    ``fluid`` (zero where the force is zero by rule, as ``fluid_velocity``
    gives it).
    """
    pos, vel, rad = particles
    out, fluid, status = outs
    geom, tw, nframes, (rcode, rp), (lcode, lp), phys, flags = unpack(params)
    interp, use_rho, check_mesh, want_fluid = flags
    nu, rho_c, att, hmin = phys
    rho_b = np.empty(stop - start if use_rho else 1)
    gather_block(start, stop, pos, frames, tw, nframes, geom, interp, use_rho, mrf, out, rho_b, start, status)
    nwin = 0
    nbad = 0
    nneg = 0
    nmesh = 0
    for i in range(start, stop):
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        vx = np.float64(vel[i, 0])
        vy = np.float64(vel[i, 1])
        vz = np.float64(vel[i, 2])
        r = np.float64(rad[i])
        k = 0.0
        wx = 0.0
        wy = 0.0
        wz = 0.0
        if want_fluid:
            fluid[i, 0] = 0.0
            fluid[i, 1] = 0.0
            fluid[i, 2] = 0.0
        code = particle_code(x, y, z, vx, vy, vz, r, rcode, rp, status[i], check_mesh, hmin)
        status[i] = code
        if code == NONFINITE:
            nbad += 1
        elif code == NEGATIVE_RADIUS:
            nneg += 1
        elif code == OUTSIDE_WINDOW:
            nwin += 1
        elif code == MESH_CHECK:
            nmesh += 1
        if code == OK or code == MESH_CHECK:
            rho = rho_b[i - start] if use_rho else rho_c
            if want_fluid:
                fluid[i, 0] = out[i, 0]
                fluid[i, 1] = out[i, 1]
                fluid[i, 2] = out[i, 2]
            wx = out[i, 0] - vx
            wy = out[i, 1] - vy
            wz = out[i, 2] - vz
            k = att * drag_factor(lcode, lp, nu, rho, r, math.sqrt(wx * wx + wy * wy + wz * wz))
        out[i, 0] = k * wx
        out[i, 1] = k * wy
        out[i, 2] = k * wz
    return nwin, nbad, nneg, nmesh


def _drag(particles, frames, params, mrf, outs):
    """Fused drag over all particles.  Returns ``(n_outside_window, n_nonfinite, n_negative_radius, n_too_big)``."""
    # a parallel loop takes arrays, not tuples of arrays: unpack here, pack again per block
    pos, vel, rad = particles
    (u0, u1, u2, u3), (r0, r1, r2, r3) = frames
    out, fluid, status = outs
    n = pos.shape[0]
    nwin = 0
    nbad = 0
    nneg = 0
    nmesh = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c0, c1, c2, c3 = _drag_block(
            blk * BLOCK_SIZE,
            min(n, (blk + 1) * BLOCK_SIZE),
            (pos, vel, rad),
            ((u0, u1, u2, u3), (r0, r1, r2, r3)),
            params,
            mrf,
            (out, fluid, status),
        )
        nwin += c0
        nbad += c1
        nneg += c2
        nmesh += c3
    return nwin, nbad, nneg, nmesh


#: (serial, parallel) compilations of the fused drag pass
drag = twins(_drag)


@njit(**JIT)
def _fluid_block(start, stop, pos, frames, params, mrf, out_u, out_rho, status):
    geom, tw, nframes, (rcode, rp), _, phys, flags = unpack(params)
    interp, use_rho, want_rho = flags[0], flags[1], flags[2]
    rho_const = phys[1]
    off = start - start  # an int64, not the literal 0: the drag pass's gather_block serves this pass too
    gather_block(
        start, stop, pos, frames, tw, nframes, geom, interp, use_rho and want_rho, mrf, out_u, out_rho, off, status
    )
    nwin = 0
    nbad = 0
    for i in range(start, stop):
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        code = OK
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            code = NONFINITE
            nbad += 1
        elif not inside(rcode, rp, x, y, z):
            code = OUTSIDE_REGION
        elif status[i] == OUTSIDE_WINDOW:
            code = OUTSIDE_WINDOW
            nwin += 1
        status[i] = code
        if code != OK:
            out_u[i, 0] = 0.0
            out_u[i, 1] = 0.0
            out_u[i, 2] = 0.0
            if want_rho:
                out_rho[i] = 0.0
        elif want_rho and not use_rho:
            out_rho[i] = rho_const
    return nwin, nbad


def _fluid(pos, frames, params, mrf, out_u, out_rho, status):
    """Fluid velocity (and density) at particles inside the region, zero elsewhere.  Returns ``(n_outside_window, n_nonfinite)``."""
    (u0, u1, u2, u3), (r0, r1, r2, r3) = frames  # unpacked for the parallel loop (see _drag)
    n = pos.shape[0]
    nwin = 0
    nbad = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c0, c1 = _fluid_block(
            blk * BLOCK_SIZE,
            min(n, (blk + 1) * BLOCK_SIZE),
            pos,
            ((u0, u1, u2, u3), (r0, r1, r2, r3)),
            params,
            mrf,
            out_u,
            out_rho,
            status,
        )
        nwin += c0
        nbad += c1
    return nwin, nbad


#: (serial, parallel) compilations of the fluid pass
fluid = twins(_fluid)
