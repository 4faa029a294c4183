"""Turn parsed fixes into :class:`~flowseq.force.DragForce` objects: :func:`build`, :func:`from_script`.

Each keyword's value goes to the option its ``to`` column in the keyword
table names (:data:`flowseq.script.keywords.KEYWORDS`): the drag law
(through :func:`flowseq.drag.law_from_options`), the grid, ``read_field`` or
``open_sequence``, the MRF and the ``DragForce``.
"""

from __future__ import annotations

import os
import warnings
from typing import TYPE_CHECKING

from ..drag import law_from_options, law_parameters
from ..errors import FlowseqError, FlowseqWarning, ScriptError
from .config import FixConfig
from .keywords import KEYWORDS, STEADY
from .parse import parse_script_text, read_input

if TYPE_CHECKING:
    from ..drag import DragLaw
    from ..force import DragForce

__all__ = ["build", "from_script", "options"]


def options(cfg: FixConfig, target: str) -> dict[str, object]:
    """The options of ``target`` (``"DragForce"``, ``"read_field"``, ...) that ``cfg``'s keywords give.

    Parameters
    ----------
    cfg : FixConfig
        A parsed fix.
    target : str
        The part before the dot in the keyword table's ``to`` column.

    Returns
    -------
    dict
        Option name -> the keyword's value (its default when left out).
    """
    out: dict[str, object] = {}
    for kw in KEYWORDS:
        for t in kw.to:
            owner, _, option = t.partition(".")
            if owner == target:
                out[option] = getattr(cfg, kw.attr)
    return out


def _drag_law(cfg: FixConfig) -> DragLaw:
    takes = law_parameters(cfg.drag_law)
    opts = {k: v for k, v in options(cfg, "law").items() if k in ("fluid_viscosity", "fluid_density") or k in takes}
    return law_from_options(cfg.drag_law, **opts)


def _read_steady(cfg: FixConfig, grid):
    from ..io import read_field

    opts = options(cfg, "read_field")
    if not cfg.use_density_field:
        opts["rho_file"] = None
        if cfg.file_rho is not None:
            src = cfg.source
            warnings.warn(
                f"{src.name}:{src.line}: fix {cfg.fix_id}: file_rho is ignored because use_density_field is no "
                f"(the constant fluid_density {cfg.fluid_density:g} is used)",
                FlowseqWarning,
                stacklevel=5,
            )
    return read_field(**opts, grid=grid)


def _open_sequence(cfg: FixConfig, grid):
    from ..sequence import open_sequence

    opts = options(cfg, "open_sequence")
    # scattered points (regular_mesh no) are always interpolated
    opts["interpolate"] = cfg.interpolate or not cfg.regular_mesh
    return open_sequence(**opts, grid=grid)


def _build(cfg: FixConfig) -> DragForce:
    from ..force import DragForce
    from ..grid import Grid
    from ..io import write_coords

    grid = Grid.from_region(**options(cfg, "Grid"))
    if cfg.file_coords is not None:
        # as the DEM engine does: the coordinates file is overwritten
        write_coords(grid, **options(cfg, "write_coords"), force=True)
    if cfg.style == STEADY and cfg.file is None:
        missing = "file" + (", file_rho" if cfg.use_density_field and cfg.file_rho is None else "")
        raise cfg.source.error(
            f"fix {cfg.fix_id} ({cfg.style}): missing obligatory keyword: {missing}. The grid's "
            f"coordinates ({grid.describe()}) were written to {cfg.file_coords}: fill in the values and "
            "give that file as 'file'"
        )
    field = _read_steady(cfg, grid) if cfg.style == STEADY else _open_sequence(cfg, grid)
    mrf = None
    if cfg.has_mrf:
        from ..mrf import MRF

        mrf = MRF(**options(cfg, "MRF"))
    return DragForce(field, _drag_law(cfg), **options(cfg, "DragForce"), mrf=mrf)


def build(config: FixConfig) -> DragForce:
    """Make the :class:`~flowseq.force.DragForce` one parsed fix line describes.

    The grid is ``Grid.from_region(region, binsize)`` over the fix region's
    bounding box.  ``file_coords`` (if given) is written first, overwriting
    an existing file.  The steady style reads ``file`` on that grid with
    ``interpolate`` and ``regular_mesh`` (and ``file_rho`` when
    ``use_density_field yes``); the transient style opens ``sequence_file``
    with ``is_periodic_in_time`` and that grid for its text frames.

    Parameters
    ----------
    config : FixConfig
        One entry of :func:`parse_script` ``(...).fixes``.

    Returns
    -------
    DragForce

    Raises
    ------
    ScriptError
        Anything flowseq refuses while building (a grid too fine, a field
        file that does not fit, ...): the message names the script line and
        then gives the underlying error.  A steady fix without ``file``
        raises after writing ``file_coords``.
    """
    if not isinstance(config, FixConfig):
        raise ScriptError(f"build takes a FixConfig (from parse_script), got {type(config).__name__}")
    try:
        return _build(config)
    except ScriptError:
        raise
    except FlowseqError as exc:
        message = str(config.source.error(f"fix {config.fix_id} ({config.style}): {exc}"))
        raise _in_script(exc, message) from exc


def from_script(text_or_path: str | os.PathLike) -> dict[str, DragForce]:
    """Build the drag forces configured in a DEM input script.

    Reads the ``region`` lines and the ``fix ID group-ID dragforce/field``
    and ``fix ID group-ID dragforce/field/transient`` lines (the syntax,
    keywords and defaults of the DEM reference page; ``dragforce`` is read as
    ``dragforce/field``); every other command is ignored.

    Parameters
    ----------
    text_or_path : str or os.PathLike
        A ``pathlib.Path`` is a script file.  A ``str`` that contains no
        newline and names an existing file is that file; any other ``str``
        is script text.

    Returns
    -------
    dict
        ``{fix_id: DragForce}`` in script order.

    Raises
    ------
    ScriptError
        A line cannot be understood, or the script configures no drag force.
        A fix with ``file_coords`` but no ``file`` writes the coordinates
        file and then raises, as the DEM engine does.

    Examples
    --------
    >>> drags = flowseq.from_script("in.drag")          # doctest: +SKIP
    >>> forces = drags["drag"].compute(x, v, r, time=0.0)  # doctest: +SKIP
    """
    text, name, base_dir, was_path = read_input(text_or_path)
    config = parse_script_text(text, name=name, base_dir=base_dir)
    if not config.fixes:
        hint = ""
        if not was_path and "\n" not in text and "\r" not in text:
            hint = f" (the string was read as script text: no file {text.strip()!r} exists)"
        raise ScriptError(
            f"{name}: no 'fix ID group-ID dragforce/field ...' or 'dragforce/field/transient' line found{hint}"
        )
    return {fix_id: build(cfg) for fix_id, cfg in config.fixes.items()}


_COMBINED: dict = {}


def _in_script(exc: FlowseqError, message: str) -> ScriptError:
    """A ScriptError carrying ``message`` that is also an instance of ``type(exc)``.

    So ``except ScriptError`` and ``except FieldFileError`` (say) both catch
    an error raised while building a fix, and its message names the line.
    """
    cls = type(exc)
    combined = _COMBINED.get(cls)
    if combined is None:
        try:
            combined = type(f"Script{cls.__name__}", (ScriptError, cls), {"__module__": cls.__module__})
        except TypeError:  # pragma: no cover - incompatible layout
            return ScriptError(message)
        _COMBINED[cls] = combined
    err = combined.__new__(combined)
    Exception.__init__(err, message)
    err.__dict__.update(exc.__dict__)
    return err
