"""Drag laws: the drag coefficient of a single particle as a function of Reynolds number.

=====================  ===========================================================
law                    ``Cd(Re)``
=====================  ===========================================================
:class:`SchillerNaumann`  ``max(0.44, 24/Re (1 + 0.15 Re^0.687))`` (the DEM default)
:class:`ConstantCd`       a fixed ``Cd``
:class:`Stokes`           ``24/Re`` (creeping flow)
:class:`Dallavalle`       ``(0.63 + 4.8/sqrt(Re))^2``
:class:`HaiderLevenspiel` ``24/Re (1 + A Re^B) + C/(1 + D/Re)``, A..D from the sphericity
=====================  ===========================================================

Every law takes the keywords ``fluid_viscosity`` (kinematic [length^2/time])
and ``fluid_density`` [mass/length^3]; both default to 0 as in the DEM command
(a density of 0 gives zero force unless a density field is used).  The
Reynolds number is ``Re = |U_rel| d / fluid_viscosity`` with ``d = 2 r``.

A law is also a small integer ``kernel_code`` and a parameter vector
``kernel_params`` for the numba kernels in :mod:`flowseq.kernels.laws`, which
evaluate it through ``Cd * Re`` (:func:`flowseq.kernels.laws.cd_times_re`) so that
zero relative velocity gives exactly zero force.  :func:`law_from_options`
maps the DEM style names (``Schiller_Naumann``, ``const_Cd``) and flowseq's
names to laws.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .errors import FlowseqError, as_number
from .kernels import laws as _k

__all__ = [
    "DragLaw",
    "SchillerNaumann",
    "ConstantCd",
    "Stokes",
    "Dallavalle",
    "HaiderLevenspiel",
    "DRAG_LAWS",
    "PAGE_LAWS",
    "LAW_ALIASES",
    "LAW_PARAMETERS",
    "LAW_NAMES",
    "LAW_CHOICES",
    "law_parameters",
    "law_from_options",
]


def _nonnegative(cls: str, name: str, value) -> float:
    return as_number(f"{cls}: {name}", value, nonnegative=True)


class DragLaw:
    """Base class of the drag laws.

    Parameters
    ----------
    fluid_viscosity : float
        Kinematic viscosity ``nu`` of the fluid [length^2/time], >= 0.  With
        0 every Reynolds number is infinite and the law's Newton-regime
        ``Cd`` (:attr:`newton_cd`) applies.
    fluid_density : float
        Fluid density ``rho`` [mass/length^3], >= 0.  With 0 the force is 0
        unless the :class:`~flowseq.force.DragForce` uses a density field.

    Notes
    -----
    The force on a sphere of radius ``r`` moving at ``v`` through fluid of
    velocity ``u`` is

    .. math:: F = \\tfrac12 \\rho C_d(Re) \\pi r^2 |u - v| (u - v),
              \\qquad Re = |u - v| \\, 2r / \\nu .

    Subclasses define :meth:`cd_times_re` (``Cd * Re``, finite at Re = 0),
    :attr:`newton_cd` and the kernel code.
    """

    #: integer code understood by :func:`flowseq.kernels.laws.cd_times_re`
    kernel_code: int = -1
    #: the name :func:`law_from_options` knows this law by
    name: str = ""

    def __init__(self, fluid_viscosity: float = 0.0, fluid_density: float = 0.0):
        cls = type(self).__name__
        self.fluid_viscosity = _nonnegative(cls, "fluid_viscosity", fluid_viscosity)
        self.fluid_density = _nonnegative(cls, "fluid_density", fluid_density)

    # -- what subclasses provide -----------------------------------------
    def _cd_re_positive(self, re: np.ndarray) -> np.ndarray:
        """``Cd * Re`` for finite ``re >= 0`` (vectorised numpy)."""
        raise NotImplementedError

    @property
    def newton_cd(self) -> float:
        """``Cd`` in the limit ``Re -> inf`` (used when ``fluid_viscosity == 0``)."""
        raise NotImplementedError

    @property
    def kernel_params(self) -> np.ndarray:
        """float64 parameter vector of length 4 for the kernels."""
        return np.zeros(_k.LAW_NPARAMS)

    # -- public API ------------------------------------------------------
    def cd_times_re(self, re: ArrayLike) -> np.ndarray:
        """``Cd(Re) * Re`` for an array of Reynolds numbers (finite at Re = 0; inf at Re = inf)."""
        r = self._check_re(re)
        out = np.empty_like(r)
        fin = np.isfinite(r)
        out[fin] = self._cd_re_positive(r[fin])
        out[~fin] = math.inf if self.newton_cd > 0 else self._cd_re_positive(np.zeros(1))[0]
        return out.reshape(np.shape(re))

    def cd(self, re: ArrayLike) -> np.ndarray:
        """Drag coefficient for an array of Reynolds numbers.

        Parameters
        ----------
        re : array_like
            Reynolds numbers ``|U_rel| 2 r / nu`` [-], >= 0; ``inf`` is allowed.

        Returns
        -------
        ndarray
            ``Cd`` [-], same shape as ``re``.  ``Re = 0`` gives ``inf`` for the
            laws that diverge there (all but :class:`ConstantCd`); ``Re = inf``
            gives :attr:`newton_cd`.
        """
        r = self._check_re(re)
        out = np.empty_like(r)
        pos = np.isfinite(r) & (r > 0)
        out[pos] = self._cd_re_positive(r[pos]) / r[pos]
        out[np.isinf(r)] = self.newton_cd
        zero = r == 0
        if np.any(zero):
            out[zero] = self._cd_at_zero()
        return out.reshape(np.shape(re))

    def _cd_at_zero(self) -> float:
        return math.inf

    def _check_re(self, re: ArrayLike) -> np.ndarray:
        r = np.asarray(re, dtype=np.float64).ravel()
        bad = np.isnan(r) | (r < 0)
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            raise FlowseqError(
                f"{type(self).__name__}.cd: Reynolds numbers must be >= 0, got {float(r[j])!r} at index {j}"
            )
        return r

    def _params_repr(self) -> str:
        return f"fluid_viscosity={self.fluid_viscosity!r}, fluid_density={self.fluid_density!r}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._params_repr()})"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


class SchillerNaumann(DragLaw):
    """Schiller–Naumann drag, capped below by the Newton value 0.44 (the DEM default).

    Parameters
    ----------
    fluid_viscosity : float
        Kinematic viscosity [length^2/time], >= 0.
    fluid_density : float
        Fluid density [mass/length^3], >= 0.

    Notes
    -----
    .. math:: C_d = \\max\\left(0.44,\\; \\frac{24}{Re}\\left(1 + 0.15\\,Re^{0.687}\\right)\\right)

    The correlation of Schiller & Naumann fits the standard drag curve of a
    sphere to about 5 % for ``Re < 800``; the ``max`` with 0.44 (as in the DEM
    command ``fix dragforce/field``) takes over at ``Re ~ 1000``.  For
    ``Re -> 0`` it tends to Stokes drag, ``F = 3 pi mu d U``.

    References
    ----------
    .. [1] L. Schiller, A. Naumann, "Über die grundlegenden Berechnungen bei
       der Schwerkraftaufbereitung", Z. Ver. Dtsch. Ing. 77 (1933) 318–320.
    .. [2] R. Clift, J. R. Grace, M. E. Weber, *Bubbles, Drops, and
       Particles*, Academic Press (1978), Table 5.1.
    """

    kernel_code = _k.LAW_SCHILLER_NAUMANN
    name = "schiller_naumann"

    def _cd_re_positive(self, re):
        return np.maximum(0.44 * re, 24.0 * (1.0 + 0.15 * re**0.687))

    @property
    def newton_cd(self) -> float:
        return 0.44


class ConstantCd(DragLaw):
    """A constant drag coefficient (the DEM style ``const_Cd``).

    Parameters
    ----------
    cd : float
        The drag coefficient [-], >= 0.
    fluid_viscosity : float
        Kinematic viscosity [length^2/time], >= 0 (does not change the force).
    fluid_density : float
        Fluid density [mass/length^3], >= 0.

    Notes
    -----
    .. math:: F = \\tfrac12 \\rho\\, C_d\\, \\pi r^2 |U| U, \\quad C_d = \\text{const}

    References
    ----------
    .. [1] Aspherix manual, ``fix dragforce/field``, style ``const_Cd``.
    """

    kernel_code = _k.LAW_CONSTANT_CD
    name = "const_cd"

    def __init__(self, cd: float, fluid_viscosity: float = 0.0, fluid_density: float = 0.0):
        super().__init__(fluid_viscosity=fluid_viscosity, fluid_density=fluid_density)
        self.cd_value = _nonnegative("ConstantCd", "cd", cd)

    def _cd_re_positive(self, re):
        return self.cd_value * re

    def cd(self, re: ArrayLike) -> np.ndarray:
        r = self._check_re(re)
        return np.full_like(r, self.cd_value).reshape(np.shape(re))

    @property
    def newton_cd(self) -> float:
        return self.cd_value

    @property
    def kernel_params(self) -> np.ndarray:
        p = np.zeros(_k.LAW_NPARAMS)
        p[0] = self.cd_value
        return p

    def _params_repr(self) -> str:
        return f"cd={self.cd_value!r}, " + super()._params_repr()


class Stokes(DragLaw):
    """Stokes (creeping-flow) drag, ``Cd = 24/Re``: ``F = 3 pi mu d U``.

    Parameters
    ----------
    fluid_viscosity : float
        Kinematic viscosity [length^2/time], >= 0.  With 0 (inviscid) the
        Stokes force ``3 pi rho nu d U`` is zero.
    fluid_density : float
        Fluid density [mass/length^3], >= 0.

    Notes
    -----
    .. math:: C_d = \\frac{24}{Re} \\;\\Rightarrow\\; F = 3\\pi\\mu d\\,U,\\quad \\mu = \\rho\\nu

    Valid for ``Re << 1`` (within 10 % up to ``Re ~ 0.3``).

    References
    ----------
    .. [1] G. G. Stokes, "On the effect of the internal friction of fluids on
       the motion of pendulums", Trans. Camb. Phil. Soc. 9 (1851) 8–106.
    """

    kernel_code = _k.LAW_STOKES
    name = "stokes"

    def _cd_re_positive(self, re):
        return np.full_like(re, 24.0)

    @property
    def newton_cd(self) -> float:
        return 0.0

    def cd_times_re(self, re: ArrayLike) -> np.ndarray:
        r = self._check_re(re)
        return np.full_like(r, 24.0).reshape(np.shape(re))


class Dallavalle(DragLaw):
    """Dallavalle's drag coefficient ``Cd = (0.63 + 4.8/sqrt(Re))^2``.

    Parameters
    ----------
    fluid_viscosity : float
        Kinematic viscosity [length^2/time], >= 0.
    fluid_density : float
        Fluid density [mass/length^3], >= 0.

    Notes
    -----
    .. math:: C_d = \\left(0.63 + \\frac{4.8}{\\sqrt{Re}}\\right)^2,
              \\qquad C_d Re = \\left(0.63\\sqrt{Re} + 4.8\\right)^2

    Smooth over the whole range, with the Newton limit ``0.63^2 = 0.3969``
    and ``Cd Re -> 23.04`` as ``Re -> 0`` (slightly below Stokes' 24).  It is
    the single-particle law of Di Felice's voidage correction.

    References
    ----------
    .. [1] J. M. Dallavalle, *Micromeritics: The Technology of Fine
       Particles*, 2nd ed., Pitman, London (1948).
    .. [2] R. Di Felice, "The voidage function for fluid-particle interaction
       systems", Int. J. Multiphase Flow 20 (1994) 153–159.
    """

    kernel_code = _k.LAW_DALLAVALLE
    name = "dallavalle"

    def _cd_re_positive(self, re):
        return (0.63 * np.sqrt(re) + 4.8) ** 2

    @property
    def newton_cd(self) -> float:
        return 0.63 * 0.63


class HaiderLevenspiel(DragLaw):
    """Haider–Levenspiel drag of spherical and non-spherical particles.

    Parameters
    ----------
    fluid_viscosity : float
        Kinematic viscosity [length^2/time], >= 0.
    fluid_density : float
        Fluid density [mass/length^3], >= 0.
    sphericity : float
        Wadell sphericity ``phi`` in (0, 1]: surface of the volume-equivalent
        sphere over the particle's surface (1 for a sphere).  The radius given
        to the force is the volume-equivalent radius.

    Notes
    -----
    .. math::

        C_d = \\frac{24}{Re}\\left(1 + A\\,Re^{B}\\right) + \\frac{C}{1 + D/Re}

        A = \\exp(2.3288 - 6.4581\\phi + 2.4486\\phi^2), \\quad B = 0.0964 + 0.5565\\phi

        C = \\exp(4.905 - 13.8944\\phi + 18.4222\\phi^2 - 10.2599\\phi^3)

        D = \\exp(1.4681 + 12.2584\\phi - 20.7322\\phi^2 + 15.8855\\phi^3)

    (Haider & Levenspiel's eq. 10, the general fit over all sphericities; for
    ``phi = 1`` it lies within 7 % of their sphere-only fit, eq. 11, and
    within 9 % of the standard drag curve of a sphere for ``Re <= 1e5``.)
    Fitted for ``Re < 2.6e5`` and ``phi >= 0.026``.  The Newton limit
    (``Re -> inf``) is ``C`` (0.4373 for a sphere).

    References
    ----------
    .. [1] A. Haider, O. Levenspiel, "Drag coefficient and terminal velocity
       of spherical and nonspherical particles", Powder Technology 58 (1989)
       63–70, doi:10.1016/0032-5910(89)80008-7.
    """

    kernel_code = _k.LAW_HAIDER_LEVENSPIEL
    name = "haider_levenspiel"

    def __init__(self, fluid_viscosity: float = 0.0, fluid_density: float = 0.0, sphericity: float = 1.0):
        super().__init__(fluid_viscosity=fluid_viscosity, fluid_density=fluid_density)
        try:
            phi = float(sphericity)
        except (TypeError, ValueError):
            raise FlowseqError(f"HaiderLevenspiel: sphericity must be a number, got {sphericity!r}") from None
        if not (0.0 < phi <= 1.0):
            raise FlowseqError(f"HaiderLevenspiel: sphericity must be in (0, 1], got {sphericity!r}")
        self.sphericity = phi
        self.A = math.exp(2.3288 - 6.4581 * phi + 2.4486 * phi**2)
        self.B = 0.0964 + 0.5565 * phi
        self.C = math.exp(4.905 - 13.8944 * phi + 18.4222 * phi**2 - 10.2599 * phi**3)
        self.D = math.exp(1.4681 + 12.2584 * phi - 20.7322 * phi**2 + 15.8855 * phi**3)

    def _cd_re_positive(self, re):
        return 24.0 * (1.0 + self.A * re**self.B) + self.C * re * re / (re + self.D)

    @property
    def newton_cd(self) -> float:
        return self.C

    @property
    def kernel_params(self) -> np.ndarray:
        return np.array([self.A, self.B, self.C, self.D])

    def _params_repr(self) -> str:
        return super()._params_repr() + f", sphericity={self.sphericity!r}"


#: the drag-law registry: the names a DEM script writes (the reference page's
#: first, then flowseq's extensions) -> law class.  The script reader takes
#: these names as written; :func:`law_from_options` (the command line) takes
#: them in any case, with ``-`` for ``_``, and the :data:`LAW_ALIASES`.
DRAG_LAWS: dict[str, type[DragLaw]] = {
    "Schiller_Naumann": SchillerNaumann,
    "const_Cd": ConstantCd,
    "Stokes": Stokes,
    "Dallavalle": Dallavalle,
    "Haider_Levenspiel": HaiderLevenspiel,
}
#: the names of :data:`DRAG_LAWS` on the DEM reference page (the others are flowseq's)
PAGE_LAWS: tuple[str, ...] = ("Schiller_Naumann", "const_Cd")
#: other names :func:`law_from_options` accepts (lower case) -> the registry name
LAW_ALIASES: dict[str, str] = {"constant_cd": "const_Cd"}
#: what a law takes beyond ``fluid_viscosity`` and ``fluid_density``:
#: parameter -> whether it is obligatory
LAW_PARAMETERS: dict[type[DragLaw], dict[str, bool]] = {
    ConstantCd: {"cd": True},
    HaiderLevenspiel: {"sphericity": False},
}

#: names accepted by :func:`law_from_options` (lower case) -> law class
LAW_NAMES: dict[str, type[DragLaw]] = {name.lower(): cls for name, cls in DRAG_LAWS.items()} | {
    alias: DRAG_LAWS[name] for alias, name in LAW_ALIASES.items()
}

#: the names :func:`law_from_options` lists (and the command line offers): the page's as
#: written, flowseq's in lower case
LAW_CHOICES: tuple[str, ...] = tuple(name if name in PAGE_LAWS else name.lower() for name in DRAG_LAWS)


def law_parameters(name: str) -> dict[str, bool]:
    """The parameters drag law ``name`` (a :data:`DRAG_LAWS` name) takes beyond the fluid's.

    Parameters
    ----------
    name : str
        A key of :data:`DRAG_LAWS`.

    Returns
    -------
    dict
        Parameter name (``"cd"``, ``"sphericity"``) -> whether it is obligatory.
    """
    return LAW_PARAMETERS.get(DRAG_LAWS[name], {})


def law_from_options(
    name: str,
    cd: float | None = None,
    fluid_viscosity: float = 0.0,
    fluid_density: float = 0.0,
    sphericity: float | None = None,
) -> DragLaw:
    """The drag law called ``name``, built from command-line / script options.

    Parameters
    ----------
    name : str
        ``Schiller_Naumann`` or ``const_Cd`` (the DEM style keywords), or
        ``stokes``, ``dallavalle``, ``haider_levenspiel`` (also
        ``constant_cd``); case and ``-``/``_`` do not matter.
    cd : float, optional
        The drag coefficient; required for ``const_Cd``, refused otherwise.
    fluid_viscosity, fluid_density : float
        [length^2/time], [mass/length^3].
    sphericity : float, optional
        Only for ``haider_levenspiel`` (default 1).
    """
    key = str(name).strip().lower().replace("-", "_")
    cls = LAW_NAMES.get(key)
    if cls is None:
        raise FlowseqError(f"unknown drag law {name!r}; choose one of {', '.join(LAW_CHOICES)}")
    takes = LAW_PARAMETERS.get(cls, {})
    if sphericity is not None and "sphericity" not in takes:
        raise FlowseqError(f"sphericity only applies to haider_levenspiel, not to drag law {name!r}")
    if takes.get("cd") and cd is None:
        raise FlowseqError(f"drag law {name!r} needs a drag coefficient: give cd (Cd in a DEM script)")
    if cd is not None and "cd" not in takes:
        raise FlowseqError(f"cd={cd!r} only applies to const_Cd, not to drag law {name!r}")
    extra = {p: value for p, value in (("cd", cd), ("sphericity", sphericity)) if value is not None}
    return cls(fluid_viscosity=fluid_viscosity, fluid_density=fluid_density, **extra)
