"""The keywords of ``fix ID group-ID dragforce/field[/transient]``: one declarative table.

:data:`KEYWORDS` is the single place a keyword is defined: its value type
(and choices or range), its default, whether it is obligatory, the styles
it belongs to, whether it is on the DEM reference page or a flowseq
extension, the :class:`~flowseq.script.config.FixConfig` attribute it fills
and the option of the objects built from it (``DragForce``, ``read_field``,
``open_sequence``, the drag law, ``MRF``, the grid) it maps to.
:mod:`flowseq.script.fix` parses a fix line by walking this table and
:mod:`flowseq.script.build` passes the values on through its ``to`` column;
:data:`PAGE_KEYWORDS` and :data:`EXTENSION_KEYWORDS` are derived from it.

Which drag law takes ``Cd`` or ``sphericity`` (and whether it must be given)
comes from the drag-law registry, :data:`flowseq.drag.DRAG_LAWS` and
:data:`flowseq.drag.LAW_PARAMETERS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from ..drag import DRAG_LAWS, PAGE_LAWS, law_parameters

__all__ = [
    "STEADY",
    "TRANSIENT",
    "FIX_STYLES",
    "Keyword",
    "KEYWORDS",
    "BY_NAME",
    "PAGE_KEYWORDS",
    "EXTENSION_KEYWORDS",
    "RANGES",
    "PAGE_DRAG_LAWS",
    "EXTENSION_DRAG_LAWS",
    "keywords_for",
    "default",
    "laws_taking",
]

STEADY = "dragforce/field"
TRANSIENT = "dragforce/field/transient"
#: style names as written in a script -> the style they mean
FIX_STYLES = {"dragforce": STEADY, STEADY: STEADY, TRANSIENT: TRANSIENT}
_BOTH = (STEADY, TRANSIENT)

#: drag laws of the reference page, and flowseq's extensions (from the registry)
PAGE_DRAG_LAWS: tuple[str, ...] = tuple(name for name in DRAG_LAWS if name in PAGE_LAWS)
EXTENSION_DRAG_LAWS: tuple[str, ...] = tuple(name for name in DRAG_LAWS if name not in PAGE_LAWS)

Kind = Literal["number", "flag", "choice", "path", "region", "binsize"]

#: number ranges: name -> (test, what the message says the value must be)
RANGES: dict[str, tuple[Callable[[float], bool], str]] = {
    "nonneg": (lambda v: v >= 0, "must be >= 0"),
    "pos": (lambda v: v > 0, "must be positive"),
    "unit": (lambda v: 0 < v <= 1, "must be in (0, 1]"),
}

#: the law parameters every law takes (the others are a law's own, see ``LAW_PARAMETERS``)
_FLUID = ("fluid_viscosity", "fluid_density")


@dataclass(frozen=True)
class Keyword:
    """One keyword of the fix line.

    Attributes
    ----------
    name : str
        As written in the script.
    kind : str
        The value: ``"number"`` (one DEM number, within :attr:`range`),
        ``"flag"`` (``yes``/``no``), ``"choice"`` (one of :attr:`choices`),
        ``"path"`` (a file name, made absolute), ``"region"`` (a region ID,
        looked up among the script's regions), ``"binsize"`` (one positive
        number, or three).
    attr : str
        The :class:`~flowseq.script.config.FixConfig` attribute it fills (a
        region keyword fills ``attr`` with the region and ``attr + "_id"``
        with its ID).
    to : tuple of str
        ``"target.option"`` of each option the value is passed to when the
        fix is built: ``law`` (:func:`~flowseq.drag.law_from_options`),
        ``Grid`` (``Grid.from_region``), ``write_coords``, ``read_field``,
        ``open_sequence``, ``MRF``, ``DragForce``.
    default : object
        The value when the keyword is left out (the page's default).
    styles : tuple of str
        The fix styles that take the keyword.
    extension : bool
        A flowseq extension, not on the reference page.
    obligatory : bool
        Must be given (see :attr:`when`).  A law's own parameter
        (``law.cd``, ``law.sphericity``) is obligatory as the drag-law
        registry says, and allowed only for the laws that take it.
    when : (str, bool) or None
        Obligatory only when that flag keyword has that value.
    range : str or None
        A key of :data:`RANGES` for a number.
    choices : tuple of str
        The valid values of a choice.
    region_styles : tuple of str
        The region styles a region keyword accepts (empty: any).
    region_rule : str
        The message's reason when a region of another style is named.
    missing_hint : str
        Added to the "missing obligatory keyword" message.
    elsewhere : str
        Why the keyword is refused in the style that does not take it
        (default: ``is only for <the other style>``).
    """

    name: str
    kind: Kind
    attr: str
    to: tuple[str, ...]
    default: object = None
    styles: tuple[str, ...] = _BOTH
    extension: bool = False
    obligatory: bool = False
    when: tuple[str, bool] | None = None
    range: str | None = None
    choices: tuple[str, ...] = ()
    region_styles: tuple[str, ...] = ()
    region_rule: str = ""
    missing_hint: str = ""
    elsewhere: str = ""

    @property
    def law_parameter(self) -> str | None:
        """The drag law's own parameter this keyword gives (``cd``, ``sphericity``), or None."""
        for target in self.to:
            owner, _, option = target.partition(".")
            if owner == "law" and option not in _FLUID:
                return option
        return None


_STEADY_FILE = (
    "is not allowed with dragforce/field/transient: give the frames (and their density files) in the sequence_file"
)

#: every keyword, in the reference page's order, then flowseq's extensions
KEYWORDS: tuple[Keyword, ...] = (
    # -- the drag law's words
    Keyword(
        "fluid_viscosity", "number", "fluid_viscosity", ("law.fluid_viscosity",), 0.0, range="nonneg", obligatory=True
    ),
    Keyword(
        "fluid_density",
        "number",
        "fluid_density",
        ("law.fluid_density",),
        0.0,
        range="nonneg",
        obligatory=True,
        when=("use_density_field", False),
    ),
    Keyword("Cd", "number", "cd", ("law.cd",), None, range="nonneg"),
    # -- the region and the grid
    Keyword("region", "region", "region", ("Grid.region", "DragForce.region"), obligatory=True),
    Keyword("binsize", "binsize", "binsize", ("Grid.binsize",), obligatory=True),
    # -- field keywords
    Keyword("check_mesh", "flag", "check_mesh", ("DragForce.check_mesh",), False),
    Keyword("regular_mesh", "flag", "regular_mesh", ("read_field.regular_mesh", "open_sequence.regular_mesh"), True),
    Keyword("file", "path", "file", ("read_field.path",), styles=(STEADY,), obligatory=True, elsewhere=_STEADY_FILE),
    Keyword("file_coords", "path", "file_coords", ("write_coords.path",)),
    Keyword("use_density_field", "flag", "use_density_field", ("DragForce.use_density_field",), False),
    Keyword(
        "file_rho",
        "path",
        "file_rho",
        ("read_field.rho_file",),
        styles=(STEADY,),
        obligatory=True,
        when=("use_density_field", True),
        missing_hint="use_density_field yes needs file_rho",
        elsewhere=_STEADY_FILE,
    ),
    Keyword("interpolate", "flag", "interpolate", ("read_field.interpolate", "open_sequence.interpolate"), False),
    Keyword("interpolateRun", "flag", "interpolate_run", ("DragForce.interpolate_run",), True),
    Keyword("attenuate", "number", "attenuate", ("DragForce.attenuate",), 1.0),
    Keyword(
        "MRF_region",
        "region",
        "mrf_region",
        ("MRF.region",),
        region_styles=("cylinder", "cone"),
        region_rule="the MRF region must be a cylinder or a cone (its axis is the rotation axis)",
    ),
    Keyword("MRF_angular_velocity", "number", "mrf_angular_velocity", ("MRF.angular_velocity",)),
    # -- the transient style's keywords
    Keyword("sequence_file", "path", "sequence_file", ("open_sequence.path",), styles=(TRANSIENT,), obligatory=True),
    Keyword("is_periodic_in_time", "flag", "periodic", ("open_sequence.periodic",), False, styles=(TRANSIENT,)),
    # -- flowseq extensions
    Keyword("sphericity", "number", "sphericity", ("law.sphericity",), 1.0, range="unit", extension=True),
    Keyword(
        "MRF_velocity",
        "choice",
        "mrf_velocity",
        ("MRF.velocity",),
        "absolute",
        choices=("absolute", "relative"),
        extension=True,
    ),
    Keyword(
        "time_interpolation",
        "choice",
        "time_interpolation",
        ("open_sequence.time_interpolation",),
        "linear",
        styles=(TRANSIENT,),
        choices=("linear", "cubic"),
        extension=True,
    ),
    Keyword(
        "period", "number", "period", ("open_sequence.period",), None, styles=(TRANSIENT,), range="pos", extension=True
    ),
    Keyword(
        "extrapolation",
        "choice",
        "extrapolation",
        ("open_sequence.extrapolation",),
        "error",
        styles=(TRANSIENT,),
        choices=("error", "hold"),
        extension=True,
    ),
)

#: keyword name -> :class:`Keyword`
BY_NAME: dict[str, Keyword] = {kw.name: kw for kw in KEYWORDS}


def keywords_for(style: str, *, extension: bool | None = None) -> tuple[Keyword, ...]:
    """The keywords of ``style`` in table order (only the page's or the extensions' if ``extension`` is given)."""
    return tuple(kw for kw in KEYWORDS if style in kw.styles and (extension is None or kw.extension == extension))


def default(name: str) -> object:
    """The default of keyword ``name``."""
    return BY_NAME[name].default


def laws_taking(parameter: str) -> tuple[str, ...]:
    """The names of the drag laws that take ``parameter`` (``cd``, ``sphericity``)."""
    return tuple(name for name in DRAG_LAWS if parameter in law_parameters(name))


#: keywords of the reference page, per style, in the page's order
PAGE_KEYWORDS: dict[str, tuple[str, ...]] = {
    style: tuple(kw.name for kw in keywords_for(style, extension=False)) for style in _BOTH
}
#: flowseq extensions (documented separately from the page's keywords)
EXTENSION_KEYWORDS: dict[str, tuple[str, ...]] = {
    style: tuple(kw.name for kw in keywords_for(style, extension=True)) for style in _BOTH
}
