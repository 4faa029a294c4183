"""The fused pass of :class:`flowseq.FluidForces`: drag and the forces beyond it, and the fluid torque.

Per particle, in one pass: region test -> gradient cell
(:func:`~flowseq.kernels.locate.locate_cell`) -> velocity, velocity
gradient and ``du/dt`` of the K <= 4 frames (:func:`~flowseq.kernels.gradient.kinematics`)
-> vorticity ``w = curl u``, material acceleration ``Du/Dt = du/dt + (grad u) u``
-> the drag law and the models of :mod:`.terms` -> forces, torque and a
status code (:mod:`flowseq.status`).  In an MRF region the field is read
where the frozen rotor is, and its kinematics turned into the lab's
(:func:`~.mrf.lab_kinematics`).

Arguments, grouped as in :mod:`.drag`:

``particles``
    ``(pos, vel, rad, omega_p, accel)``; ``omega_p`` and ``accel`` (N, 3)
    float64, or (1, 3) when not given (flags below).
``frames``
    ``(velocity, density, pressure)``, each a 4-tuple of flat frame views
    (unused slots repeat frame 0; density and pressure (1,) when unused).
``params``
    the packed vector of :mod:`.args` (grid, weights, region, law,
    physics ``(nu, rho_constant, attenuate, smallest_bin)``, flags
    ``(interp, use_rho, check_mesh)``).
``terms``
    float64 vector, :data:`N_TERMS` slots: 0-3 the time-derivative weights,
    4 lift code, 5 Magnus code (:mod:`.terms`), 6 pressure mode (0 off, 1
    ``rho V Du/Dt``, 2 ``-V grad p``), 7 ``C_A``, 8 torque, 9 kinematic
    pressure, 10 transient (use the rates), 11 write the coupling columns,
    12 ``omega_p`` given, 13 ``accel`` given.
``outs``
    ``(out (N_OUT, N, 3), coupling (N, N_COUPLING) or (1, N_COUPLING), status (N,) int8)``.
    ``out`` slots: :data:`OUT_DRAG` ... :data:`OUT_TORQUE`; coupling columns:
    fluid velocity (0-2), the explicit force (3-5: lift + Magnus + pressure
    gradient + ``C_A rho V Du/Dt``), half the vorticity (6-8), the drag
    factor ``k`` with ``F_drag = k (u - v)`` (9), the added mass
    ``C_A rho V`` (10), the torque factor with ``T = k_r (w/2 - w_p)`` (11).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..status import MESH_CHECK, NEGATIVE_RADIUS, NONFINITE, OK, OUTSIDE_REGION, OUTSIDE_WINDOW
from ._jit import BLOCK_SIZE, JIT, twins
from .args import unpack
from .gather import blend1, tri1_grad
from .gradient import COR_SIZE, KIN_DT, KIN_G, KIN_SIZE, KIN_U, gather_corners, kinematics
from .laws import drag_factor
from .locate import locate
from .mrf import frozen_position, lab_kinematics, lab_velocity, mrf_frame, region_of, rotate
from .regions import inside
from .terms import LIFT_SAFFMAN_MEI, magnus, saffman_mei, torque_coefficient

__all__ = [
    "N_TERMS",
    "N_OUT",
    "N_COUPLING",
    "OUT_DRAG",
    "OUT_LIFT",
    "OUT_MAGNUS",
    "OUT_PRESSURE",
    "OUT_ADDED_MASS",
    "OUT_TOTAL",
    "OUT_TORQUE",
    "forces",
]

N_TERMS = 14
OUT_DRAG = 0
OUT_LIFT = 1
OUT_MAGNUS = 2
OUT_PRESSURE = 3
OUT_ADDED_MASS = 4
OUT_TOTAL = 5
OUT_TORQUE = 6
#: vectors the pass writes per particle
N_OUT = 7
#: columns of the coupling output
N_COUPLING = 12
# auxiliary columns of phase 1: drag velocity (3), density, grad p (3)
_AUX = 7


@njit(**JIT)
def _gather(start, stop, pos, frames, params, terms, mrf, kin, aux, status):
    """Phase 1: kinematics (:mod:`.gradient`), drag velocity, density and pressure gradient of a block.

    First a lean loop of reads (the cell corners, blended in time, and the
    density and pressure), then the arithmetic on the gathered block.  In an
    MRF region (``mrf`` rows, or None) the frozen-rotor field is read at the
    rotated position and its velocity, gradient, ``du/dt`` and pressure
    gradient are turned into the lab's (:func:`~.mrf.lab_kinematics`).
    """
    (u0, u1, u2, u3), (r0, r1, r2, r3), (p0, p1, p2, p3) = frames
    geom, tw, nframes, _, _, phys, flags = unpack(params)
    interp, use_rho = flags[0], flags[1]
    h = geom[1]
    inv_h = (1.0 / h[0], 1.0 / h[1], 1.0 / h[2])
    rw = (terms[0], terms[1], terms[2], terms[3])
    pfield = int(terms[6]) == 2
    rates = terms[10] != 0.0
    w0, w1, w2, w3 = tw
    cor = np.empty((stop - start, COR_SIZE))
    rows = np.full(stop - start if mrf is not None else 1, -1, dtype=np.int64)  # each particle's MRF row (-1: none)
    for i in range(start, stop):
        j = i - start
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        if mrf is not None:  # None (no MRF) is a type: that compilation has none of the MRF code
            m = region_of(mrf, x, y, z)
            rows[j] = m
            if m >= 0:
                x, y, z = frozen_position(mrf_frame(mrf, m), x, y, z)
        ok, b, ox, oy, oz, cx, cy, cz = gather_corners(x, y, z, geom, u0, u1, u2, u3, tw, rw, nframes, rates, cor, j)
        for c in range(_AUX):
            aux[j, c] = 0.0
        if not ok:
            status[i] = OUTSIDE_WINDOW
            continue
        status[i] = OK
        bb = b if interp else locate(x, y, z, geom, False)[1]
        if not interp:
            for c in range(3):
                v = w0 * u0[bb, c]
                if nframes > 1:
                    v += w1 * u1[bb, c]
                    if nframes > 2:
                        v += w2 * u2[bb, c]
                        if nframes > 3:
                            v += w3 * u3[bb, c]
                aux[j, c] = v
        rho = phys[1]
        if use_rho:
            rho = blend1(r0, r1, r2, r3, tw, nframes, interp, bb, ox, oy, oz, cx, cy, cz)
        aux[j, 3] = rho
        if pfield:
            _, gx, gy, gz = tri1_grad(p0, b, ox, oy, oz, cx, cy, cz)
            gx, gy, gz = w0 * gx, w0 * gy, w0 * gz
            if nframes > 1:
                _, ax, ay, az = tri1_grad(p1, b, ox, oy, oz, cx, cy, cz)
                gx, gy, gz = gx + w1 * ax, gy + w1 * ay, gz + w1 * az
                if nframes > 2:
                    _, ax, ay, az = tri1_grad(p2, b, ox, oy, oz, cx, cy, cz)
                    gx, gy, gz = gx + w2 * ax, gy + w2 * ay, gz + w2 * az
                    if nframes > 3:
                        _, ax, ay, az = tri1_grad(p3, b, ox, oy, oz, cx, cy, cz)
                        gx, gy, gz = gx + w3 * ax, gy + w3 * ay, gz + w3 * az
            aux[j, 4] = gx * inv_h[0]
            aux[j, 5] = gy * inv_h[1]
            aux[j, 6] = gz * inv_h[2]
    for i in range(start, stop):
        j = i - start
        kinematics(cor, j, inv_h, rates, kin)
        if mrf is not None and rows[j] >= 0 and status[i] == OK:
            _to_lab(mrf_frame(mrf, rows[j]), pos[i, 0], pos[i, 1], pos[i, 2], kin, aux, j, interp)
        if interp:
            aux[j, 0] = kin[j, KIN_U]
            aux[j, 1] = kin[j, KIN_U + 1]
            aux[j, 2] = kin[j, KIN_U + 2]


@njit(**JIT)
def _to_lab(frame, x, y, z, kin, aux, j, interp):
    """Row ``j`` of the block's kinematics and auxiliary columns, read in the frozen-rotor field, as the lab sees them."""
    x, y, z = np.float64(x), np.float64(y), np.float64(z)
    u = (kin[j, KIN_U], kin[j, KIN_U + 1], kin[j, KIN_U + 2])
    g = KIN_G
    grad = (
        kin[j, g],
        kin[j, g + 1],
        kin[j, g + 2],
        kin[j, g + 3],
        kin[j, g + 4],
        kin[j, g + 5],
        kin[j, g + 6],
        kin[j, g + 7],
        kin[j, g + 8],
    )
    dt = (kin[j, KIN_DT], kin[j, KIN_DT + 1], kin[j, KIN_DT + 2])
    u, grad, dt = lab_kinematics(frame, x, y, z, u, grad, dt)
    for c in range(3):
        kin[j, KIN_U + c] = u[c]
        kin[j, KIN_DT + c] = dt[c]
    for c in range(9):
        kin[j, g + c] = grad[c]
    if not interp:  # the drag's velocity is the bin's, not the interpolated one
        ux, uy, uz = lab_velocity(frame, x, y, z, aux[j, 0], aux[j, 1], aux[j, 2])
        aux[j, 0], aux[j, 1], aux[j, 2] = ux, uy, uz
    px, py, pz = rotate(frame[2], aux[j, 4], aux[j, 5], aux[j, 6])  # the pressure gradient turns with the field
    aux[j, 4], aux[j, 5], aux[j, 6] = px, py, pz


@njit(**JIT)
def _put(out, k, i, fx, fy, fz):
    out[k, i, 0] = fx
    out[k, i, 1] = fy
    out[k, i, 2] = fz


@njit(**JIT)
def _forces_block(start, stop, particles, frames, params, terms, mrf, outs):
    """Forces on particles ``start..stop-1``; returns the counts ``(outside_window, nonfinite, negative, too_big)``."""
    pos, vel, rad, omp, acc = particles
    out, cpl, status = outs
    geom, tw, nframes, (rcode, rp), (lcode, lp), phys, flags = unpack(params)
    check_mesh = flags[2]
    nu, _, att, hmin = phys
    lift = int(terms[4])
    mcode = int(terms[5])
    pmode = int(terms[6])
    ca = terms[7]
    torque = terms[8] != 0.0
    kinematic = terms[9] != 0.0
    want_cpl = terms[11] != 0.0
    has_omp = terms[12] != 0.0
    has_acc = terms[13] != 0.0
    kin = np.empty((stop - start, KIN_SIZE))
    aux = np.empty((stop - start, _AUX))
    _gather(start, stop, pos, frames, params, terms, mrf, kin, aux, status)
    nwin = 0
    nbad = 0
    nneg = 0
    nmesh = 0
    for i in range(start, stop):
        j = i - start
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        vx = np.float64(vel[i, 0])
        vy = np.float64(vel[i, 1])
        vz = np.float64(vel[i, 2])
        r = np.float64(rad[i])
        qx, qy, qz = (omp[i, 0], omp[i, 1], omp[i, 2]) if has_omp else (0.0, 0.0, 0.0)
        ax, ay, az = (acc[i, 0], acc[i, 1], acc[i, 2]) if has_acc else (0.0, 0.0, 0.0)
        finite = True
        for v in (x, y, z, vx, vy, vz, r, qx, qy, qz, ax, ay, az):
            finite = finite and math.isfinite(v)
        code = OK
        if not finite:
            code = NONFINITE
            nbad += 1
        elif r < 0.0:
            code = NEGATIVE_RADIUS
            nneg += 1
        elif not inside(rcode, rp, x, y, z):
            code = OUTSIDE_REGION
        elif status[i] == OUTSIDE_WINDOW:
            code = OUTSIDE_WINDOW
            nwin += 1
        elif check_mesh and 2.0 * r > hmin:
            code = MESH_CHECK
            nmesh += 1
        if code != OK and code != MESH_CHECK:
            status[i] = code
            for k in range(N_OUT):
                _put(out, k, i, 0.0, 0.0, 0.0)
            if want_cpl:
                for c in range(cpl.shape[1]):
                    cpl[i, c] = 0.0
            continue
        status[i] = code
        rho = aux[j, 3]
        d = 2.0 * r
        vol = math.pi * d * d * d / 6.0
        # relative velocity and the drag
        wx = aux[j, 0] - vx
        wy = aux[j, 1] - vy
        wz = aux[j, 2] - vz
        kd = att * drag_factor(lcode, lp, nu, rho, r, math.sqrt(wx * wx + wy * wy + wz * wz))
        tx, ty, tz = kd * wx, kd * wy, kd * wz
        _put(out, OUT_DRAG, i, tx, ty, tz)
        # fluid kinematics: vorticity and Du/Dt = du/dt + (grad u) u
        g = KIN_G
        ox = kin[j, g + 7] - kin[j, g + 5]
        oy = kin[j, g + 2] - kin[j, g + 6]
        oz = kin[j, g + 3] - kin[j, g + 1]
        ux, uy, uz = kin[j, KIN_U], kin[j, KIN_U + 1], kin[j, KIN_U + 2]
        dx = kin[j, KIN_DT] + kin[j, g] * ux + kin[j, g + 1] * uy + kin[j, g + 2] * uz
        dy = kin[j, KIN_DT + 1] + kin[j, g + 3] * ux + kin[j, g + 4] * uy + kin[j, g + 5] * uz
        dz = kin[j, KIN_DT + 2] + kin[j, g + 6] * ux + kin[j, g + 7] * uy + kin[j, g + 8] * uz
        # relative rotation
        sx, sy, sz = 0.5 * ox - qx, 0.5 * oy - qy, 0.5 * oz - qz
        ex, ey, ez = 0.0, 0.0, 0.0  # the explicit force (coupling)
        if lift == LIFT_SAFFMAN_MEI:
            fx, fy, fz = saffman_mei(wx, wy, wz, ox, oy, oz, d, nu, rho)
            _put(out, OUT_LIFT, i, fx, fy, fz)
            ex, ey, ez = ex + fx, ey + fy, ez + fz
        if mcode != 0:
            fx, fy, fz = magnus(mcode, wx, wy, wz, sx, sy, sz, d, nu, rho)
            _put(out, OUT_MAGNUS, i, fx, fy, fz)
            ex, ey, ez = ex + fx, ey + fy, ez + fz
        if pmode == 1:
            k = rho * vol
            fx, fy, fz = k * dx, k * dy, k * dz
            _put(out, OUT_PRESSURE, i, fx, fy, fz)
            ex, ey, ez = ex + fx, ey + fy, ez + fz
        elif pmode == 2:
            k = -vol * (rho if kinematic else 1.0)
            fx, fy, fz = k * aux[j, 4], k * aux[j, 5], k * aux[j, 6]
            _put(out, OUT_PRESSURE, i, fx, fy, fz)
            ex, ey, ez = ex + fx, ey + fy, ez + fz
        ma = ca * rho * vol
        if ca != 0.0:
            _put(out, OUT_ADDED_MASS, i, ma * (dx - ax), ma * (dy - ay), ma * (dz - az))
        _put(out, OUT_TOTAL, i, tx + ex + ma * (dx - ax), ty + ey + ma * (dy - ay), tz + ez + ma * (dz - az))
        kr = 0.0
        if torque:
            kr = torque_coefficient(math.sqrt(sx * sx + sy * sy + sz * sz), d, nu, rho)
            _put(out, OUT_TORQUE, i, kr * sx, kr * sy, kr * sz)
        if want_cpl:
            ma_dx, ma_dy, ma_dz = ma * dx, ma * dy, ma * dz
            row = (aux[j, 0], aux[j, 1], aux[j, 2], ex + ma_dx, ey + ma_dy, ez + ma_dz)
            for c in range(6):
                cpl[i, c] = row[c]
            cpl[i, 6] = 0.5 * ox
            cpl[i, 7] = 0.5 * oy
            cpl[i, 8] = 0.5 * oz
            cpl[i, 9] = kd
            cpl[i, 10] = ma
            cpl[i, 11] = kr
    return nwin, nbad, nneg, nmesh


def _forces(particles, frames, params, terms, mrf, outs):
    """The fused pass over all particles.  Returns ``(n_outside_window, n_nonfinite, n_negative_radius, n_too_big)``.

    ``mrf``: the MRF rows (:mod:`.mrf`), or None without an MRF region.
    """
    # a parallel loop takes arrays, not tuples of arrays: unpack here, pack again per block
    pos, vel, rad, omp, acc = particles
    (u0, u1, u2, u3), (r0, r1, r2, r3), (p0, p1, p2, p3) = frames
    out, cpl, status = outs
    n = pos.shape[0]
    nwin = 0
    nbad = 0
    nneg = 0
    nmesh = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c0, c1, c2, c3 = _forces_block(
            blk * BLOCK_SIZE,
            min(n, (blk + 1) * BLOCK_SIZE),
            (pos, vel, rad, omp, acc),
            ((u0, u1, u2, u3), (r0, r1, r2, r3), (p0, p1, p2, p3)),
            params,
            terms,
            mrf,
            (out, cpl, status),
        )
        nwin += c0
        nbad += c1
        nneg += c2
        nmesh += c3
    return nwin, nbad, nneg, nmesh


#: (serial, parallel) compilations of the fused forces pass
forces = twins(_forces)
