"""Numba kernels of the hot path: region test, cell location, gather, time blend, drag.

The classes in :mod:`flowseq.sampling`, :mod:`flowseq.drag` and
:mod:`flowseq.force` validate their input once and then call one of the
outer kernels below (``drag_*``, ``fluid_*``, ``sample_*``, each a parallel
and a serial twin), which do per particle, in one pass: region test ->
(MRF position mapping) -> cell location -> gather of the 8 corner rows of
each of the K <= 4 frames -> time blend -> (MRF velocity rotation) -> drag.

Array conventions
-----------------
- A field variable is stored flat: ``(ncells, C)`` (C = 3 for a vector, 1
  for a scalar; density frames are ``(ncells,)``) in canonical cell order,
  float32 or float64; arithmetic is float64.
- Frames come as a 4-tuple of arrays of one type plus ``nframes`` (1..4) and
  the time weights ``tw`` (float64, 4); unused slots repeat frame 0.
- ``geom`` is float64 ``[lo_x, lo_y, lo_z, h_x, h_y, h_z]``, ``shape`` int64
  ``[nx, ny, nz]``.
- A region is ``(code, params)``: ``Region.kernel_code`` and the 8
  ``Region.kernel_params`` (as a ``(1, 8)`` array).
- A drag law is ``(code, params)``: the ``LAW_*`` codes below and
  :data:`LAW_NPARAMS` parameters.
- MRF regions are the rows of a float64 ``(M, MRF_ROW)`` array (M = 0 for
  none), built by :func:`mrf_row`.

How the code is written (it matters ~10x for speed)
---------------------------------------------------
Numba reference-counts arrays passed between functions; a helper that takes
an array *and* branches costs two atomic calls per particle (measured: 5-10x
slower).  So: functions that take field arrays are straight-line leaves that
only index them (``_tri3``, ``_bin3``, ...); everything that branches takes
scalars and tuples only; the per-call parameters (grid, region, law,
weights) are unpacked into tuples once per block; small helpers are inlined
at numba-IR level (``_SCALAR``).  Particles are processed in blocks of
:data:`BLOCK_SIZE`: phase 1 gathers the block's fluid velocity (and density)
into ``out`` -- a lean loop of random reads, so the CPU keeps many cache
misses in flight -- and phase 2 checks each particle and turns the gathered
velocity into the force while the block is still in L1.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from ..regions import _SURFACE_RTOL, BLOCK, CONE, CYLINDER, SPHERE

__all__ = [
    "LAW_SCHILLER_NAUMANN",
    "LAW_CONSTANT_CD",
    "LAW_STOKES",
    "LAW_DALLAVALLE",
    "LAW_HAIDER_LEVENSPIEL",
    "LAW_NPARAMS",
    "MRF_ROW",
    "PARALLEL_MIN",
    "BLOCK_SIZE",
    "CHUNK_BLOCKS",
    "region_inside",
    "cd_times_re",
    "newton_cd",
    "mrf_row",
    "run",
]

#: below this many particles the serial kernels are used.  A parallel call
#: waits for every thread: on a machine shared with other processes a 1e4-particle
#: call measured 7 ms in parallel vs 0.8 ms serial; above ~3e4 threads pay off.
PARALLEL_MIN = 32768
#: particles per block of the kernels
BLOCK_SIZE = 256
#: blocks handed to a thread at a time: callers set ``numba.set_parallel_chunksize``
#: to this (dynamic scheduling, robust to a core shared with another process)
CHUNK_BLOCKS = 8

_JIT = dict(cache=True, fastmath=False, error_model="numpy", nogil=True)
#: small helpers (scalar-only, and the straight-line gathers) are inlined at numba-IR level
_SCALAR = dict(_JIT, inline="always")

# drag law codes (see flowseq.drag)
LAW_SCHILLER_NAUMANN = 0
LAW_CONSTANT_CD = 1
LAW_STOKES = 2
LAW_DALLAVALLE = 3
LAW_HAIDER_LEVENSPIEL = 4
#: length of a law's parameter vector
LAW_NPARAMS = 4

# MRF row layout: one rotating region per row
_M_CODE = 0  # region code (CYLINDER or CONE)
_M_REGION = 1  # 8 region parameters: 1..8
_M_ORIGIN = 9  # a point on the axis: 9..11
_M_RPOS = 12  # R(-w t), row-major 3x3: maps a position into the frozen field: 12..20
_M_RVEL = 21  # R(+w t), row-major 3x3: rotates the sampled velocity back: 21..29
_M_OMEGA = 30  # angular velocity vector w * axis: 30..32
_M_RELATIVE = 33  # 1.0: the field is relative to the rotating frame, add Omega x (x - o)
#: length of an MRF row
MRF_ROW = 34


def run(serial, parallel, n: int, *args):
    """Call the serial kernel below :data:`PARALLEL_MIN` items, else the parallel one with dynamic chunks."""
    if n < PARALLEL_MIN:
        return serial(*args)
    old = numba.set_parallel_chunksize(CHUNK_BLOCKS)
    try:
        return parallel(*args)
    finally:
        numba.set_parallel_chunksize(old)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` [rad] about the unit vector ``axis`` (right-hand rule)."""
    d = np.asarray(axis, dtype=np.float64)
    c, s = math.cos(angle), math.sin(angle)
    cross = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    return c * np.eye(3) + s * cross + (1.0 - c) * np.outer(d, d)


def mrf_row(region, angular_velocity: float, relative: bool, time: float) -> np.ndarray:
    """The kernel row of one rotating region at ``time``.

    Parameters
    ----------
    region : Cylinder or Cone
        Its axis line is the rotation axis (``origin``, ``direction``).
    angular_velocity : float
        [rad/time], positive about +axis by the right-hand rule.
    relative : bool
        The field holds velocity relative to the rotating frame; the kernel
        then adds ``Omega x (x - o)``.
    time : float
        [time]; the field is the frozen-rotor snapshot at angle 0.

    Notes
    -----
    For a particle at ``x`` inside the region, with ``o`` on the axis:
    ``x' = R(-w t)(x - o) + o`` is where the field is sampled and
    ``u = R(w t) u_field(x')`` (+ ``Omega x (x - o)`` when relative).
    """
    row = np.zeros(MRF_ROW)
    row[_M_CODE] = region.kernel_code
    row[_M_REGION : _M_REGION + 8] = region.kernel_params
    row[_M_ORIGIN : _M_ORIGIN + 3] = region.origin
    angle = float(angular_velocity) * float(time)
    row[_M_RPOS : _M_RPOS + 9] = _rotation(region.direction, -angle).ravel()
    row[_M_RVEL : _M_RVEL + 9] = _rotation(region.direction, angle).ravel()
    row[_M_OMEGA : _M_OMEGA + 3] = float(angular_velocity) * region.direction
    row[_M_RELATIVE] = 1.0 if relative else 0.0
    return row


# ==========================================================================
# scalar helpers (no arrays)


@njit(**_SCALAR)
def _in_range(v, lo, hi):
    tol = _SURFACE_RTOL * max(max(abs(lo), abs(hi)), 1.0)
    return v >= lo - tol and v <= hi + tol


@njit(**_SCALAR)
def _inside(code, p, x, y, z):
    """Whether ``(x, y, z)`` lies in the region ``code`` with the 8-tuple ``p``; the surface is inside.

    Bit-for-bit the same arithmetic as ``Region.contains`` in
    :mod:`flowseq.regions` (same surface tolerance).
    """
    if code == BLOCK:
        return _in_range(x, p[0], p[3]) and _in_range(y, p[1], p[4]) and _in_range(z, p[2], p[5])
    if code == CYLINDER or code == CONE:
        ax = int(p[0])
        if ax == 0:
            s, a, b = x, y, z
        elif ax == 1:
            s, a, b = y, x, z
        else:
            s, a, b = z, x, y
        lo = p[5]
        hi = p[6]
        if not _in_range(s, lo, hi):
            return False
        sc = min(max(s, lo), hi)
        f = (sc - lo) / (hi - lo)
        r = p[3] + f * (p[4] - p[3])
        rr = r * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        d1 = a - p[1]
        d2 = b - p[2]
        return d1 * d1 + d2 * d2 <= rr * rr
    if code == SPHERE:
        dx = x - p[0]
        dy = y - p[1]
        dz = z - p[2]
        rr = p[3] * (1.0 + _SURFACE_RTOL) + _SURFACE_RTOL
        return dx * dx + dy * dy + dz * dz <= rr * rr
    return False


@njit(**_SCALAR)
def _power(x, a):
    """``x ** a`` for ``x >= 0`` as ``exp(a log x)``: two fast calls instead of libm ``pow`` (~10% of a drag call)."""
    if x > 0.0:
        return math.exp(a * math.log(x))
    return 0.0


@njit(**_SCALAR)
def cd_times_re(code, p, re):
    """``Cd(Re) * Re`` of the law ``code`` with the parameter 4-tuple ``p``: finite at ``Re = 0``.

    Writing the force through ``Cd * Re`` (see :func:`_drag_factor`) makes
    zero relative velocity give exactly zero force without a 0/0.
    """
    if code == LAW_SCHILLER_NAUMANN:
        return max(0.44 * re, 24.0 * (1.0 + 0.15 * _power(re, 0.687)))
    if code == LAW_CONSTANT_CD:
        return p[0] * re
    if code == LAW_STOKES:
        return 24.0
    if code == LAW_DALLAVALLE:
        q = 0.63 * math.sqrt(re) + 4.8
        return q * q
    if code == LAW_HAIDER_LEVENSPIEL:
        return 24.0 * (1.0 + p[0] * _power(re, p[1])) + p[2] * re * re / (re + p[3])
    return math.nan


@njit(**_SCALAR)
def newton_cd(code, p):
    """``Cd`` as ``Re -> inf`` (viscosity 0): the Newton-regime value of the law."""
    if code == LAW_SCHILLER_NAUMANN:
        return 0.44
    if code == LAW_CONSTANT_CD:
        return p[0]
    if code == LAW_STOKES:
        return 0.0
    if code == LAW_DALLAVALLE:
        return 0.63 * 0.63
    if code == LAW_HAIDER_LEVENSPIEL:
        return p[2]
    return math.nan


@njit(**_SCALAR)
def _drag_factor(code, p, nu, rho, r, speed):
    """``k`` with ``F = k * U_rel`` for one particle (``attenuate`` excluded).

    ``F = 0.5 rho Cd A |U| U`` with ``A = pi r^2`` and ``Re = |U| 2 r / nu``
    is written ``F = rho pi r nu (Cd Re) / 4 * U``; with ``nu = 0`` (or an
    overflowing Re) the Newton-regime ``Cd`` is used in the first form.
    """
    if nu > 0.0:
        re = speed * 2.0 * r / nu
        if re < math.inf:
            return 0.25 * rho * math.pi * r * nu * cd_times_re(code, p, re)
    return 0.5 * rho * math.pi * r * r * newton_cd(code, p) * speed


@njit(**_SCALAR)
def _axis_lerp(p, lo, h, n):
    """Lower cell, step to the upper cell (0 or 1) and weight of the upper one along an axis.

    Linear between cell centres ``lo + (k + 0.5) h``; held at the outermost
    centre in the half cells next to the faces (and beyond, for points within
    the rounding tolerance of the grid) and on an axis with one cell.  Any
    input, NaN and inf included, gives a valid cell.
    """
    t = (p - lo) / h - 0.5
    if n == 1 or not t > 0.0:
        return 0, 0, 0.0
    if not t < n - 1:
        return n - 1, 0, 0.0
    i = int(math.floor(t))
    return i, 1, t - i


@njit(**_SCALAR)
def _axis_bin(p, lo, h, n):
    """The bin ``floor((p - lo)/h)`` holding ``p``, clamped to ``0..n-1`` (the hi face is in the last bin)."""
    t = (p - lo) / h
    if not t > 0.0:
        return 0
    if not t < n - 1:
        return n - 1
    return int(math.floor(t))


@njit(**_SCALAR)
def _locate(x, y, z, g, nx, ny, nz, interp):
    """Base flat index, the three corner offsets and the three upper weights of a point.

    ``g`` is the tuple ``(lo_x, lo_y, lo_z, h_x, h_y, h_z)``.  In bin mode the
    offsets and weights are 0.
    """
    if interp:
        ix, sx, fx = _axis_lerp(x, g[0], g[3], nx)
        iy, sy, fy = _axis_lerp(y, g[1], g[4], ny)
        iz, sz, fz = _axis_lerp(z, g[2], g[5], nz)
    else:
        ix, sx, fx = _axis_bin(x, g[0], g[3], nx), 0, 0.0
        iy, sy, fy = _axis_bin(y, g[1], g[4], ny), 0, 0.0
        iz, sz, fz = _axis_bin(z, g[2], g[5], nz), 0, 0.0
    return (ix * ny + iy) * nz + iz, sx * ny * nz, sy * nz, sz, fx, fy, fz


@njit(**_SCALAR)
def _lerp(c000, c001, c010, c011, c100, c101, c110, c111, fx, fy, fz):
    """Trilinear blend of 8 corner values (nested lerps, z innermost)."""
    gz = 1.0 - fz
    gy = 1.0 - fy
    v00 = gz * c000 + fz * c001
    v01 = gz * c010 + fz * c011
    v10 = gz * c100 + fz * c101
    v11 = gz * c110 + fz * c111
    return (1.0 - fx) * (gy * v00 + fy * v01) + fx * (gy * v10 + fy * v11)


@njit(**_SCALAR)
def _rotate(m, x, y, z):
    """``m @ (x, y, z)`` for a row-major 9-tuple ``m``."""
    return (
        m[0] * x + m[1] * y + m[2] * z,
        m[3] * x + m[4] * y + m[5] * z,
        m[6] * x + m[7] * y + m[8] * z,
    )


# ==========================================================================
# leaf helpers: take arrays, only index them (no branches, no further array passing)


@njit(**_SCALAR)
def _tri3(a, b, ox, oy, oz, fx, fy, fz):
    """Trilinear 3-vector of the flat ``(ncells, 3)`` array ``a``."""
    b1 = b + oz
    b2 = b + oy
    b3 = b2 + oz
    b4 = b + ox
    b5 = b4 + oz
    b6 = b4 + oy
    b7 = b6 + oz
    return (
        _lerp(a[b, 0], a[b1, 0], a[b2, 0], a[b3, 0], a[b4, 0], a[b5, 0], a[b6, 0], a[b7, 0], fx, fy, fz),
        _lerp(a[b, 1], a[b1, 1], a[b2, 1], a[b3, 1], a[b4, 1], a[b5, 1], a[b6, 1], a[b7, 1], fx, fy, fz),
        _lerp(a[b, 2], a[b1, 2], a[b2, 2], a[b3, 2], a[b4, 2], a[b5, 2], a[b6, 2], a[b7, 2], fx, fy, fz),
    )


@njit(**_SCALAR)
def _bin3(a, b):
    return np.float64(a[b, 0]), np.float64(a[b, 1]), np.float64(a[b, 2])


@njit(**_SCALAR)
def _tri1(a, b, ox, oy, oz, fx, fy, fz):
    """Trilinear value of the flat ``(ncells,)`` array ``a``."""
    b2 = b + oy
    b4 = b + ox
    b6 = b4 + oy
    return _lerp(a[b], a[b + oz], a[b2], a[b2 + oz], a[b4], a[b4 + oz], a[b6], a[b6 + oz], fx, fy, fz)


@njit(**_SCALAR)
def _tri_c(a, c, b, ox, oy, oz, fx, fy, fz):
    """Trilinear value of column ``c`` of the flat ``(ncells, C)`` array ``a``."""
    b2 = b + oy
    b4 = b + ox
    b6 = b4 + oy
    return _lerp(a[b, c], a[b + oz, c], a[b2, c], a[b2 + oz, c], a[b4, c], a[b4 + oz, c], a[b6, c], a[b6 + oz, c], fx, fy, fz)


@njit(**_JIT)
def _mrf_params(mrf, j):
    """Region code and 8-tuple of MRF row ``j``."""
    o = _M_REGION
    return int(mrf[j, _M_CODE]), (
        mrf[j, o], mrf[j, o + 1], mrf[j, o + 2], mrf[j, o + 3], mrf[j, o + 4], mrf[j, o + 5], mrf[j, o + 6], mrf[j, o + 7]
    )


@njit(**_JIT)
def _mrf_frame(mrf, j):
    """Origin, R(-wt), R(+wt), Omega and the relative flag of MRF row ``j`` as tuples."""
    o, p, v, w = _M_ORIGIN, _M_RPOS, _M_RVEL, _M_OMEGA
    return (
        (mrf[j, o], mrf[j, o + 1], mrf[j, o + 2]),
        (mrf[j, p], mrf[j, p + 1], mrf[j, p + 2], mrf[j, p + 3], mrf[j, p + 4], mrf[j, p + 5], mrf[j, p + 6], mrf[j, p + 7], mrf[j, p + 8]),
        (mrf[j, v], mrf[j, v + 1], mrf[j, v + 2], mrf[j, v + 3], mrf[j, v + 4], mrf[j, v + 5], mrf[j, v + 6], mrf[j, v + 7], mrf[j, v + 8]),
        (mrf[j, w], mrf[j, w + 1], mrf[j, w + 2]),
        mrf[j, _M_RELATIVE],
    )


# ==========================================================================
# per-call parameter unpacking (once per block)


@njit(**_JIT)
def _geometry(geom, shape):
    return (geom[0], geom[1], geom[2], geom[3], geom[4], geom[5]), shape[0], shape[1], shape[2]


@njit(**_JIT)
def _tuple8(p):
    return p[0, 0], p[0, 1], p[0, 2], p[0, 3], p[0, 4], p[0, 5], p[0, 6], p[0, 7]


@njit(**_JIT)
def _tuple4(p):
    return p[0], p[1], p[2], p[3]


# ==========================================================================
# public scalar entry points (for tests and other kernels)


@njit(**_JIT)
def region_inside(code, prm, x, y, z):
    """Whether ``(x, y, z)`` lies in the region ``(code, prm)``, ``prm`` its 8 ``kernel_params``."""
    return _inside(code, (prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7]), x, y, z)


@njit(**_JIT)
def _cd_times_re_array(code, prm, re, out):
    p = _tuple4(prm)
    for i in range(re.shape[0]):
        out[i] = cd_times_re(code, p, re[i])


# ==========================================================================
# phase 1: the fluid seen by a block of particles


@njit(**_JIT)
def _gather_block(start, stop, pos, u0, u1, u2, u3, r0, r1, r2, r3, tw, nframes, geom, shape, interp, use_rho, mrf,
                  out_u, out_rho, rho_off):
    """Fluid velocity (into ``out_u[i]``) and density (into ``out_rho[i - rho_off]``) of particles ``start..stop-1``.

    Every position, NaN and inf included, maps to a valid cell: checks are
    the caller's.  Inside an MRF region the position is rotated into the
    frozen-rotor field and the velocity rotated back.
    """
    g, nx, ny, nz = _geometry(geom, shape)
    w0, w1, w2, w3 = tw[0], tw[1], tw[2], tw[3]
    nmrf = mrf.shape[0]
    # MRF frame of the current particle (identity until a region holds it)
    org = (0.0, 0.0, 0.0)
    rpos = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    rvel = rpos
    omega = org
    relative = 0.0
    loaded = -1  # the MRF row whose frame is in the variables above
    for i in range(start, stop):
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        m = -1
        if nmrf > 0:
            for j in range(nmrf):
                code, rp = _mrf_params(mrf, j)
                if _inside(code, rp, x, y, z):
                    m = j
                    break
        sx, sy, sz = x, y, z
        if m >= 0:
            if m != loaded:
                org, rpos, rvel, omega, relative = _mrf_frame(mrf, m)
                loaded = m
            qx, qy, qz = _rotate(rpos, x - org[0], y - org[1], z - org[2])
            sx, sy, sz = qx + org[0], qy + org[1], qz + org[2]
        b, ox, oy, oz, fx, fy, fz = _locate(sx, sy, sz, g, nx, ny, nz, interp)
        if interp:
            vx, vy, vz = _tri3(u0, b, ox, oy, oz, fx, fy, fz)
        else:
            vx, vy, vz = _bin3(u0, b)
        ux, uy, uz = w0 * vx, w0 * vy, w0 * vz
        if nframes > 1:
            if interp:
                vx, vy, vz = _tri3(u1, b, ox, oy, oz, fx, fy, fz)
            else:
                vx, vy, vz = _bin3(u1, b)
            ux, uy, uz = ux + w1 * vx, uy + w1 * vy, uz + w1 * vz
            if nframes > 2:
                if interp:
                    vx, vy, vz = _tri3(u2, b, ox, oy, oz, fx, fy, fz)
                else:
                    vx, vy, vz = _bin3(u2, b)
                ux, uy, uz = ux + w2 * vx, uy + w2 * vy, uz + w2 * vz
                if nframes > 3:
                    if interp:
                        vx, vy, vz = _tri3(u3, b, ox, oy, oz, fx, fy, fz)
                    else:
                        vx, vy, vz = _bin3(u3, b)
                    ux, uy, uz = ux + w3 * vx, uy + w3 * vy, uz + w3 * vz
        if m >= 0:
            ux, uy, uz = _rotate(rvel, ux, uy, uz)
            rx, ry, rz = x - org[0], y - org[1], z - org[2]
            ux += relative * (omega[1] * rz - omega[2] * ry)
            uy += relative * (omega[2] * rx - omega[0] * rz)
            uz += relative * (omega[0] * ry - omega[1] * rx)
        out_u[i, 0] = ux
        out_u[i, 1] = uy
        out_u[i, 2] = uz
        if use_rho:
            if interp:
                rho = w0 * _tri1(r0, b, ox, oy, oz, fx, fy, fz)
                if nframes > 1:
                    rho += w1 * _tri1(r1, b, ox, oy, oz, fx, fy, fz)
                    if nframes > 2:
                        rho += w2 * _tri1(r2, b, ox, oy, oz, fx, fy, fz)
                        if nframes > 3:
                            rho += w3 * _tri1(r3, b, ox, oy, oz, fx, fy, fz)
            else:
                rho = w0 * r0[b]
                if nframes > 1:
                    rho += w1 * r1[b]
                    if nframes > 2:
                        rho += w2 * r2[b]
                        if nframes > 3:
                            rho += w3 * r3[b]
            out_rho[i - rho_off] = rho


# ==========================================================================
# the fused drag pass
#
# Argument list shared by drag_parallel / drag_serial:
#   pos (N,3), vel (N,3), rad (N,)  particle arrays, all float32 or all float64
#   ufr   4-tuple of (ncells, 3) velocity frames;  rfr 4-tuple of (ncells,) densities
#   tw    float64 (4,) time weights;  nframes 1..4
#   geom  float64 [lo(3), h(3)];  shape int64 [nx, ny, nz]
#   rcode, rprm  region code and float64 (1, 8) parameters
#   lcode, lprm  drag-law code and float64 (4,) parameters
#   phys  float64 [nu, rho_constant, attenuate, smallest_bin]
#   interp, use_rho, check_mesh  flags
#   mrf   float64 (M, MRF_ROW), M = 0 for none
#   out   float64 (N, 3)


@njit(**_JIT)
def _drag_block(start, stop, pos, vel, rad, u0, u1, u2, u3, r0, r1, r2, r3, tw, nframes, geom, shape, rcode, rprm, lcode,
                lprm, phys, interp, use_rho, check_mesh, mrf, out, fluid, want_fluid):
    """Forces on particles ``start..stop-1`` into ``out``; returns ``(n_nonfinite, n_negative, n_too_big)``.

    With ``want_fluid`` the fluid velocity the drag used goes into ``fluid``
    (zero outside the region, as ``fluid_velocity`` gives it).
    """
    rho_b = np.empty(stop - start if use_rho else 1)
    _gather_block(start, stop, pos, u0, u1, u2, u3, r0, r1, r2, r3, tw, nframes, geom, shape, interp, use_rho, mrf, out,
                  rho_b, start)
    rp = _tuple8(rprm)
    lp = _tuple4(lprm)
    nu, rho_c, att, hmin = phys[0], phys[1], phys[2], phys[3]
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
        if not (
            math.isfinite(x)
            and math.isfinite(y)
            and math.isfinite(z)
            and math.isfinite(vx)
            and math.isfinite(vy)
            and math.isfinite(vz)
            and math.isfinite(r)
        ):
            nbad += 1
        elif r < 0.0:
            nneg += 1
        elif _inside(rcode, rp, x, y, z):
            if check_mesh and 2.0 * r > hmin:
                nmesh += 1
            rho = rho_b[i - start] if use_rho else rho_c
            if want_fluid:
                fluid[i, 0] = out[i, 0]
                fluid[i, 1] = out[i, 1]
                fluid[i, 2] = out[i, 2]
            wx = out[i, 0] - vx
            wy = out[i, 1] - vy
            wz = out[i, 2] - vz
            k = att * _drag_factor(lcode, lp, nu, rho, r, math.sqrt(wx * wx + wy * wy + wz * wz))
        out[i, 0] = k * wx
        out[i, 1] = k * wy
        out[i, 2] = k * wz
    return nbad, nneg, nmesh


@njit(parallel=True, **_JIT)
def drag_parallel(pos, vel, rad, ufr, rfr, tw, nframes, geom, shape, rcode, rprm, lcode, lprm, phys, interp, use_rho,
                  check_mesh, mrf, out, fluid, want_fluid):
    """Fused drag over all particles (threads).  Returns ``(n_nonfinite, n_negative_radius, n_too_big)``."""
    u0, u1, u2, u3 = ufr
    r0, r1, r2, r3 = rfr
    n = pos.shape[0]
    nbad = 0
    nneg = 0
    nmesh = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2, c3 = _drag_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pos, vel, rad, u0, u1, u2, u3, r0, r1,
                                 r2, r3, tw, nframes, geom, shape, rcode, rprm, lcode, lprm, phys, interp, use_rho,
                                 check_mesh, mrf, out, fluid, want_fluid)
        nbad += c1
        nneg += c2
        nmesh += c3
    return nbad, nneg, nmesh


@njit(**_JIT)
def drag_serial(pos, vel, rad, ufr, rfr, tw, nframes, geom, shape, rcode, rprm, lcode, lprm, phys, interp, use_rho,
                check_mesh, mrf, out, fluid, want_fluid):
    """Serial twin of :func:`drag_parallel` for small particle counts."""
    u0, u1, u2, u3 = ufr
    r0, r1, r2, r3 = rfr
    n = pos.shape[0]
    nbad = 0
    nneg = 0
    nmesh = 0
    for blk in range((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2, c3 = _drag_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pos, vel, rad, u0, u1, u2, u3, r0, r1,
                                 r2, r3, tw, nframes, geom, shape, rcode, rprm, lcode, lprm, phys, interp, use_rho,
                                 check_mesh, mrf, out, fluid, want_fluid)
        nbad += c1
        nneg += c2
        nmesh += c3
    return nbad, nneg, nmesh


# ==========================================================================
# fluid velocity / density as the drag sees it


@njit(**_JIT)
def _fluid_block(start, stop, pos, u0, u1, u2, u3, r0, r1, r2, r3, tw, nframes, geom, shape, rcode, rprm, rho_const,
                 interp, use_rho, want_rho, mrf, out_u, out_rho):
    _gather_block(start, stop, pos, u0, u1, u2, u3, r0, r1, r2, r3, tw, nframes, geom, shape, interp, use_rho and want_rho,
                  mrf, out_u, out_rho, 0)
    rp = _tuple8(rprm)
    nbad = 0
    for i in range(start, stop):
        x = np.float64(pos[i, 0])
        y = np.float64(pos[i, 1])
        z = np.float64(pos[i, 2])
        ok = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
        if not ok:
            nbad += 1
        if not (ok and _inside(rcode, rp, x, y, z)):
            out_u[i, 0] = 0.0
            out_u[i, 1] = 0.0
            out_u[i, 2] = 0.0
            if want_rho:
                out_rho[i] = 0.0
        elif want_rho and not use_rho:
            out_rho[i] = rho_const
    return nbad


@njit(parallel=True, **_JIT)
def fluid_parallel(pos, ufr, rfr, tw, nframes, geom, shape, rcode, rprm, rho_const, interp, use_rho, want_rho, mrf,
                   out_u, out_rho):
    """Fluid velocity (and density) at particles inside the region, zero outside.  Returns ``n_nonfinite``."""
    u0, u1, u2, u3 = ufr
    r0, r1, r2, r3 = rfr
    n = pos.shape[0]
    nbad = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        nbad += _fluid_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pos, u0, u1, u2, u3, r0, r1, r2, r3, tw,
                             nframes, geom, shape, rcode, rprm, rho_const, interp, use_rho, want_rho, mrf, out_u, out_rho)
    return nbad


@njit(**_JIT)
def fluid_serial(pos, ufr, rfr, tw, nframes, geom, shape, rcode, rprm, rho_const, interp, use_rho, want_rho, mrf,
                 out_u, out_rho):
    """Serial twin of :func:`fluid_parallel`."""
    u0, u1, u2, u3 = ufr
    r0, r1, r2, r3 = rfr
    n = pos.shape[0]
    nbad = 0
    for blk in range((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        nbad += _fluid_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pos, u0, u1, u2, u3, r0, r1, r2, r3, tw,
                             nframes, geom, shape, rcode, rprm, rho_const, interp, use_rho, want_rho, mrf, out_u, out_rho)
    return nbad


# ==========================================================================
# plain sampling of any variable (C components)


@njit(**_JIT)
def _sample_block(start, stop, pts, f0, f1, f2, f3, tw, nframes, geom, shape, tol, interp, out):
    """Values at points ``start..stop-1``; NaN (and counted) for non-finite or outside points."""
    g, nx, ny, nz = _geometry(geom, shape)
    w0, w1, w2, w3 = tw[0], tw[1], tw[2], tw[3]
    t0, t1, t2 = tol[0], tol[1], tol[2]
    ncomp = out.shape[1]
    nbad = 0
    nout = 0
    for i in range(start, stop):
        x = np.float64(pts[i, 0])
        y = np.float64(pts[i, 1])
        z = np.float64(pts[i, 2])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            nbad += 1
            for c in range(ncomp):
                out[i, c] = math.nan
            continue
        if (
            x < g[0] - t0
            or x > g[0] + nx * g[3] + t0
            or y < g[1] - t1
            or y > g[1] + ny * g[4] + t1
            or z < g[2] - t2
            or z > g[2] + nz * g[5] + t2
        ):
            nout += 1
            for c in range(ncomp):
                out[i, c] = math.nan
            continue
        b, ox, oy, oz, fx, fy, fz = _locate(x, y, z, g, nx, ny, nz, interp)
        for c in range(ncomp):
            if interp:
                v = w0 * _tri_c(f0, c, b, ox, oy, oz, fx, fy, fz)
                if nframes > 1:
                    v += w1 * _tri_c(f1, c, b, ox, oy, oz, fx, fy, fz)
                    if nframes > 2:
                        v += w2 * _tri_c(f2, c, b, ox, oy, oz, fx, fy, fz)
                        if nframes > 3:
                            v += w3 * _tri_c(f3, c, b, ox, oy, oz, fx, fy, fz)
            else:
                v = w0 * f0[b, c]
                if nframes > 1:
                    v += w1 * f1[b, c]
                    if nframes > 2:
                        v += w2 * f2[b, c]
                        if nframes > 3:
                            v += w3 * f3[b, c]
            out[i, c] = v
    return nbad, nout


@njit(parallel=True, **_JIT)
def sample_parallel(pts, fr, tw, nframes, geom, shape, tol, interp, out):
    """Sample the flat ``(ncells, C)`` frames at points.  Returns ``(n_nonfinite, n_outside)``."""
    f0, f1, f2, f3 = fr
    n = pts.shape[0]
    nbad = 0
    nout = 0
    for blk in prange((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2 = _sample_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pts, f0, f1, f2, f3, tw, nframes, geom,
                               shape, tol, interp, out)
        nbad += c1
        nout += c2
    return nbad, nout


@njit(**_JIT)
def sample_serial(pts, fr, tw, nframes, geom, shape, tol, interp, out):
    """Serial twin of :func:`sample_parallel`."""
    f0, f1, f2, f3 = fr
    n = pts.shape[0]
    nbad = 0
    nout = 0
    for blk in range((n + BLOCK_SIZE - 1) // BLOCK_SIZE):
        c1, c2 = _sample_block(blk * BLOCK_SIZE, min(n, (blk + 1) * BLOCK_SIZE), pts, f0, f1, f2, f3, tw, nframes, geom,
                               shape, tol, interp, out)
        nbad += c1
        nout += c2
    return nbad, nout
