"""Read the drag-force setup of a DEM input script (SPEC §7).

:func:`from_script` reads the ``region`` and ``fix ID group-ID
dragforce/field[/transient] ...`` lines of a DEM input script and returns the
configured :class:`~flowseq.force.DragForce` objects by fix ID.  It works in
two steps that can also be called on their own:

- :func:`parse_script` -- text to :class:`~flowseq._script_parse.FixConfig`
  records (every keyword's value, the regions, absolute paths); reads and
  writes no file;
- :func:`build` -- one ``FixConfig`` to a ``DragForce``: builds the grid from
  the region and bin size, writes ``file_coords``, reads the field (or opens
  the sequence), and makes the drag law and the MRF.
"""

from __future__ import annotations

import inspect
import os
import warnings
from pathlib import Path

from ._script_parse import (
    EXTENSION_KEYWORDS,
    PAGE_KEYWORDS,
    STEADY,
    TRANSIENT,
    FixConfig,
    RegionConfig,
    ScriptConfig,
    Source,
    parse_script_text,
)
from .errors import FlowseqError, FlowseqWarning, ScriptError

__all__ = [
    "from_script",
    "parse_script",
    "build",
    "FixConfig",
    "RegionConfig",
    "ScriptConfig",
    "Source",
    "PAGE_KEYWORDS",
    "EXTENSION_KEYWORDS",
    "STEADY",
    "TRANSIENT",
]


def _read_input(text_or_path) -> tuple[str, str, Path | None, bool]:
    """``(text, name, base_dir, was_path_like)`` of what :func:`from_script` was given."""
    if isinstance(text_or_path, os.PathLike):
        path = Path(text_or_path)
        if not path.is_file():
            raise ScriptError(f"script file {path} does not exist (or is not a file)")
        return path.read_text(encoding="utf-8", errors="replace"), str(path), path.resolve().parent, True
    if not isinstance(text_or_path, str):
        raise ScriptError(
            f"from_script takes script text, a path string or a pathlib.Path, got {type(text_or_path).__name__}"
        )
    s = text_or_path
    if "\n" not in s and "\r" not in s and s.strip() and os.path.isfile(s):
        path = Path(s)
        return path.read_text(encoding="utf-8", errors="replace"), str(path), path.resolve().parent, True
    return s, "<script>", None, False


def parse_script(text_or_path) -> ScriptConfig:
    """Parse a DEM input script into configurations, reading no field file.

    Parameters
    ----------
    text_or_path : str or os.PathLike
        A ``pathlib.Path`` (or other path-like) is a script file.  A ``str``
        is a script file if it contains no newline and names an existing
        file; otherwise it is the script text itself.

    Returns
    -------
    ScriptConfig
        ``.regions`` (region ID -> :class:`RegionConfig`) and ``.fixes``
        (fix ID -> :class:`FixConfig`, in script order).  Relative file names
        are resolved against the script's folder when a file was given, else
        against the current folder.

    Raises
    ------
    ScriptError
        A line cannot be understood; the message names ``script:line``,
        quotes the line and lists the valid choices.
    """
    text, name, base_dir, _ = _read_input(text_or_path)
    return parse_script_text(text, name=name, base_dir=base_dir)


def from_script(text_or_path) -> dict:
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
    text, name, base_dir, was_path = _read_input(text_or_path)
    config = parse_script_text(text, name=name, base_dir=base_dir)
    if not config.fixes:
        hint = ""
        if not was_path and "\n" not in text and "\r" not in text:
            hint = f" (the string was read as script text: no file {text.strip()!r} exists)"
        raise ScriptError(
            f"{name}: no 'fix ID group-ID dragforce/field ...' or 'dragforce/field/transient' line found{hint}"
        )
    return {fix_id: build(cfg) for fix_id, cfg in config.fixes.items()}


# ---------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------
def _drag_law(cfg: FixConfig):
    from . import drag

    kw = {"fluid_viscosity": cfg.fluid_viscosity, "fluid_density": cfg.fluid_density}
    if cfg.drag_law == "Schiller_Naumann":
        return drag.SchillerNaumann(**kw)
    if cfg.drag_law == "const_Cd":
        return drag.ConstantCd(cfg.cd, **kw)
    if cfg.drag_law == "Stokes":
        return drag.Stokes(**kw)
    if cfg.drag_law == "Dallavalle":
        return drag.Dallavalle(**kw)
    if cfg.drag_law == "Haider_Levenspiel":
        return drag.HaiderLevenspiel(sphericity=cfg.sphericity, **kw)
    raise AssertionError(cfg.drag_law)  # the parser admits only the laws above


def _open_sequence(cfg: FixConfig, grid):
    from .sequence import open_sequence

    kwargs = dict(
        periodic=cfg.periodic,
        period=cfg.period,
        extrapolation=cfg.extrapolation,
        time_interpolation=cfg.time_interpolation,
        grid=grid,
        # scattered points (regular_mesh no) are always interpolated
        interpolate=cfg.interpolate or not cfg.regular_mesh,
    )
    try:
        params = inspect.signature(open_sequence).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins only
        params = {}
    if "regular_mesh" in params:
        kwargs["regular_mesh"] = cfg.regular_mesh
    return open_sequence(cfg.sequence_file, **kwargs)


def _build(cfg: FixConfig):
    from .force import DragForce
    from .grid import Grid
    from .io import read_field, write_coords

    src = cfg.source
    grid = Grid.from_region(cfg.region, cfg.binsize)
    if cfg.file_coords is not None:
        # as the DEM engine does: the coordinates file is overwritten
        write_coords(grid, cfg.file_coords, force=True)
    if cfg.style == STEADY and cfg.file is None:
        missing = "file" + (", file_rho" if cfg.use_density_field and cfg.file_rho is None else "")
        raise src.error(
            f"fix {cfg.fix_id} ({cfg.style}): missing obligatory keyword: {missing}. The grid's "
            f"coordinates ({grid.describe()}) were written to {cfg.file_coords}: fill in the values and "
            "give that file as 'file'"
        )
    if cfg.style == STEADY:
        rho_file = None
        if cfg.use_density_field:
            rho_file = cfg.file_rho
        elif cfg.file_rho is not None:
            warnings.warn(
                f"{src.name}:{src.line}: fix {cfg.fix_id}: file_rho is ignored because use_density_field is no "
                f"(the constant fluid_density {cfg.fluid_density:g} is used)",
                FlowseqWarning,
                stacklevel=4,
            )
        field = read_field(
            cfg.file, grid=grid, interpolate=cfg.interpolate, regular_mesh=cfg.regular_mesh, rho_file=rho_file
        )
    else:
        field = _open_sequence(cfg, grid)
    mrf = None
    if cfg.has_mrf:
        from .mrf import MRF

        mrf = MRF(cfg.mrf_region, cfg.mrf_angular_velocity, velocity=cfg.mrf_velocity)
    return DragForce(
        field,
        _drag_law(cfg),
        region=cfg.region,
        attenuate=cfg.attenuate,
        interpolate_run=cfg.interpolate_run,
        check_mesh=cfg.check_mesh,
        use_density_field=cfg.use_density_field,
        mrf=mrf,
    )


def build(config: FixConfig):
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

