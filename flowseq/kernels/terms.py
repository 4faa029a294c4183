"""The force and torque models beyond drag, per particle, inside kernels.

Each function takes plain floats (the relative velocity ``U = u - v``, the
fluid vorticity ``w = curl u`` or the relative rotation ``W = w/2 - w_p``,
the diameter ``d``, the kinematic viscosity ``nu`` and the density
``rho``) and returns the force (or the torque coefficient).  Zero relative
velocity, vorticity or rotation gives exactly zero (no 0/0).  The formulas
and their sources are documented on the Python classes in
:mod:`flowseq.forces` (``SaffmanMei``, ``RubinowKeller``, ``OesterleDinh``)
and on ``FluidForces``.
"""

from __future__ import annotations

import math

from numba import njit

from ._jit import SCALAR

__all__ = [
    "LIFT_NONE",
    "LIFT_SAFFMAN_MEI",
    "MAGNUS_NONE",
    "MAGNUS_RUBINOW_KELLER",
    "MAGNUS_OESTERLE_DINH",
    "cross",
    "saffman_mei",
    "magnus",
    "torque_coefficient",
]

LIFT_NONE = 0
LIFT_SAFFMAN_MEI = 1
MAGNUS_NONE = 0
MAGNUS_RUBINOW_KELLER = 1
MAGNUS_OESTERLE_DINH = 2

#: Saffman's constant, Mei's fit and its high-Re form 1.615 * 0.0524 / sqrt(2)
_SAFFMAN = 1.615
_MEI_A = 0.3314
_MEI_RE = 40.0
_MEI_HIGH = 1.615 * 0.0524 / math.sqrt(2.0)
#: Dennis et al. (1980) rotational drag fit, and the end of the Stokes range
_DENNIS_A = 12.9
_DENNIS_B = 128.4
_STOKES_RE_R = 32.0


@njit(**SCALAR)
def cross(ax, ay, az, bx, by, bz):
    """``a x b``."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(**SCALAR)
def saffman_mei(ux, uy, uz, wx, wy, wz, d, nu, rho):
    """Saffman's shear lift with Mei's correction: ``1.615 d^2 rho sqrt(nu/|w|) C (U x w)``.

    ``C = (1 - 0.3314 b^1/2) exp(-Re_p/10) + 0.3314 b^1/2`` for ``Re_p <= 40``
    and ``0.0524 (b Re_p)^1/2`` above, ``b = Re_s/(2 Re_p) = |w| d/(2|U|)``;
    above 40 (and for ``nu = 0``) the force is ``1.615 * 0.0524/sqrt(2) rho d^3 (U x w)``.
    """
    wm = math.sqrt(wx * wx + wy * wy + wz * wz)
    um = math.sqrt(ux * ux + uy * uy + uz * uz)
    if wm == 0.0 or um == 0.0:
        return 0.0, 0.0, 0.0
    cx, cy, cz = cross(ux, uy, uz, wx, wy, wz)
    if nu > 0.0 and um * d / nu <= _MEI_RE:
        sb = math.sqrt(0.5 * wm * d / um)
        c = (1.0 - _MEI_A * sb) * math.exp(-0.1 * um * d / nu) + _MEI_A * sb
        k = _SAFFMAN * d * d * rho * math.sqrt(nu / wm) * c
    else:
        k = _MEI_HIGH * rho * d * d * d
    return k * cx, k * cy, k * cz


@njit(**SCALAR)
def magnus(code, ux, uy, uz, ox, oy, oz, d, nu, rho):
    """The Magnus (rotation) lift for the relative rotation ``W = (ox, oy, oz)``.

    Rubinow–Keller: ``(pi/8) rho d^3 W x U``.  Oesterlé–Bui Dinh:
    ``(pi/8) rho d^2 C_L |U| (W x U)/|W|`` with ``C_L = 0.45 + (Re_r/Re_p -
    0.45) exp(-0.05684 Re_r^0.4 Re_p^0.3)``, ``Re_r = |W| d^2/nu``, ``Re_p =
    |U| d/nu`` (``Re_r/Re_p = |W| d/|U|``; ``C_L = 0.45`` for ``nu = 0``).
    """
    cx, cy, cz = cross(ox, oy, oz, ux, uy, uz)
    if code == MAGNUS_RUBINOW_KELLER:
        k = 0.125 * math.pi * rho * d * d * d
        return k * cx, k * cy, k * cz
    wm = math.sqrt(ox * ox + oy * oy + oz * oz)
    um = math.sqrt(ux * ux + uy * uy + uz * uz)
    if wm == 0.0 or um == 0.0:
        return 0.0, 0.0, 0.0
    cl = 0.45
    if nu > 0.0:
        rer = wm * d * d / nu
        rep = um * d / nu
        cl = 0.45 + (wm * d / um - 0.45) * math.exp(-0.05684 * rer**0.4 * rep**0.3)
    k = 0.125 * math.pi * rho * d * d * cl * um / wm
    return k * cx, k * cy, k * cz


@njit(**SCALAR)
def torque_coefficient(wm, d, nu, rho):
    """``k`` with the fluid torque ``T = k W`` for the relative rotation of magnitude ``wm``.

    ``T = (rho/2)(d/2)^5 C_R |W| W = rho nu d^3 (C_R Re_r)/64 W`` with
    ``C_R Re_r = 64 pi`` for ``Re_r = wm d^2/nu <= 32`` (Stokes, ``T = pi mu d^3 W``)
    and ``12.9 Re_r^1/2 + 128.4`` above (Dennis et al. 1980); 0 for ``nu = 0``.
    """
    if not nu > 0.0:
        return 0.0
    rer = wm * d * d / nu
    crre = 64.0 * math.pi if rer <= _STOKES_RE_R else _DENNIS_A * math.sqrt(rer) + _DENNIS_B
    return rho * nu * d * d * d * crre / 64.0
