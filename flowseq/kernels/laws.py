"""Drag laws inside kernels: ``Cd Re``, its log-slope and the Newton-regime ``Cd`` of each law, and the drag factor.

A law is ``(code, params)``: one of the ``LAW_*`` codes below and a tuple of
:data:`LAW_NPARAMS` parameters (:attr:`flowseq.drag.DragLaw.kernel_params`).
"""

from __future__ import annotations

import math

from numba import njit

from ._jit import JIT, SCALAR

__all__ = [
    "LAW_SCHILLER_NAUMANN",
    "LAW_CONSTANT_CD",
    "LAW_STOKES",
    "LAW_DALLAVALLE",
    "LAW_HAIDER_LEVENSPIEL",
    "LAW_NPARAMS",
    "cd_times_re",
    "newton_cd",
    "drag_factor",
    "cd_times_re_array",
    "ln_slope",
    "ln_slope_array",
]


# drag law codes (see flowseq.drag)
LAW_SCHILLER_NAUMANN = 0
LAW_CONSTANT_CD = 1
LAW_STOKES = 2
LAW_DALLAVALLE = 3
LAW_HAIDER_LEVENSPIEL = 4
#: length of a law's parameter vector
LAW_NPARAMS = 4


@njit(**SCALAR)
def _power(x, a):
    """``x ** a`` for ``x >= 0`` as ``exp(a log x)``: two fast calls instead of libm ``pow`` (~10% of a drag call)."""
    if x > 0.0:
        return math.exp(a * math.log(x))
    return 0.0


@njit(**SCALAR)
def cd_times_re(code, p, re):
    """``Cd(Re) * Re`` of the law ``code`` with the parameter 4-tuple ``p``: finite at ``Re = 0``.

    Writing the force through ``Cd * Re`` (see :func:`drag_factor`) makes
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


@njit(**SCALAR)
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


@njit(**SCALAR)
def drag_factor(code, p, nu, rho, r, speed):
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


@njit(**JIT)
def cd_times_re_array(code, prm, re, out):
    p = (prm[0], prm[1], prm[2], prm[3])
    for i in range(re.shape[0]):
        out[i] = cd_times_re(code, p, re[i])


@njit(**SCALAR)
def ln_slope(code, p, re):
    """``d ln(Cd Re) / d ln Re`` of the law ``code`` at ``re >= 0``, in closed form (1 for ``re = inf``: Newton regime).

    ``F ∝ |U| (Cd Re)``, so ``1 + ln_slope`` is the exponent of ``|F| ∝ |U|^n``
    at that Reynolds number: the tracker's tangent drag rate.
    """
    if not re < math.inf:
        return 1.0
    if code == LAW_SCHILLER_NAUMANN:
        q = 0.15 * _power(re, 0.687)
        if 0.44 * re >= 24.0 * (1.0 + q):  # the Newton branch of the max
            return 1.0
        return 0.687 * q / (1.0 + q)
    if code == LAW_CONSTANT_CD:
        return 1.0
    if code == LAW_STOKES:
        return 0.0
    if code == LAW_DALLAVALLE:
        s = 0.63 * math.sqrt(re)
        return s / (s + 4.8)
    if code == LAW_HAIDER_LEVENSPIEL:
        q = p[0] * _power(re, p[1])
        e = re + p[3]
        ne = p[2] * re * re / e
        return (24.0 * p[1] * q + ne * (re + 2.0 * p[3]) / e) / (24.0 * (1.0 + q) + ne)
    return math.nan


@njit(**JIT)
def ln_slope_array(code, prm, re, out):
    """:func:`ln_slope` of every ``re`` into ``out``."""
    p = (prm[0], prm[1], prm[2], prm[3])
    for i in range(re.shape[0]):
        out[i] = ln_slope(code, p, re[i])
