"""Parse one ``fix ID group-ID dragforce/field[/transient] ...`` line into a :class:`FixConfig`.

The line is read by walking the keyword table
(:data:`flowseq.script.keywords.KEYWORDS`): each keyword's value is read by
the reader of its ``kind``, then the rules that join keywords are checked in
turn (a law's own keywords, the obligatory keywords, the MRF pair, the
region references, ``period``).  Every error names the line, quotes it and
lists the valid choices.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..drag import DRAG_LAWS, law_parameters
from ..errors import ScriptError
from .config import FixConfig, RegionConfig
from .keywords import (
    BY_NAME,
    EXTENSION_DRAG_LAWS,
    EXTENSION_KEYWORDS,
    FIX_STYLES,
    KEYWORDS,
    PAGE_DRAG_LAWS,
    PAGE_KEYWORDS,
    RANGES,
    STEADY,
    TRANSIENT,
    Keyword,
    default,
    keywords_for,
    laws_taking,
)
from .lines import Source
from .regions import lookup_region
from .values import flag, is_number, number, resolve, suggest

__all__ = ["parse_fix", "valid_list"]


@dataclass(frozen=True)
class _Line:
    """The fix line being read: its label for messages, where it is, the folder paths resolve against."""

    label: str
    src: Source
    base_dir: Path

    def error(self, message: str) -> ScriptError:
        """The ScriptError ``"<label>: <message>"`` naming this line."""
        return self.src.error(f"{self.label}: {message}")


def valid_list(style: str) -> str:
    """``valid keywords for <style>: ... (flowseq extensions: ...)``."""
    page = ", ".join(PAGE_KEYWORDS[style])
    ext = ", ".join(EXTENSION_KEYWORDS[style])
    return f"valid keywords for {style}: {page} (flowseq extensions: {ext})"


# ---------------------------------------------------------------------------
# one reader per kind of value: (keyword, args, index of the value, line) -> (value, next index)
# ---------------------------------------------------------------------------
def _read_number(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[float, int]:
    tok = args[k]
    value = number(tok, f"{line.label}: {kw.name}", line.src)
    if kw.range is not None:
        test, must = RANGES[kw.range]
        if not test(value):
            raise line.error(f"{kw.name} {must}, got {tok}")
    return value, k + 1


def _read_flag(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[bool, int]:
    return flag(args[k], f"{line.label}: {kw.name}", line.src), k + 1


def _read_choice(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[str, int]:
    if args[k] not in kw.choices:
        raise line.error(f"{kw.name} must be one of {', '.join(kw.choices)}, got {args[k]!r}")
    return args[k], k + 1


def _read_path(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[Path, int]:
    return resolve(args[k], line.base_dir), k + 1


def _read_region_id(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[str, int]:
    return args[k], k + 1  # looked up after the obligatory keywords are checked


def _read_binsize(kw: Keyword, args: list[str], k: int, line: _Line) -> tuple[float | tuple[float, ...], int]:
    what = f"{line.label}: binsize"
    sizes = [number(args[k], what, line.src)]
    k += 1
    # flowseq extension: three bin sizes (x y z)
    if k + 1 < len(args) and is_number(args[k]) and is_number(args[k + 1]):
        sizes += [number(args[k], what, line.src), number(args[k + 1], what, line.src)]
        k += 2
    elif k < len(args) and is_number(args[k]):
        raise line.error("binsize takes one number (or three: x y z), got two")
    if any(s <= 0 for s in sizes):
        raise line.error(f"binsize must be positive, got {' '.join(f'{s:g}' for s in sizes)}")
    return (sizes[0] if len(sizes) == 1 else tuple(sizes)), k


_READERS: dict[str, Callable[[Keyword, list[str], int, _Line], tuple[object, int]]] = {
    "number": _read_number,
    "flag": _read_flag,
    "choice": _read_choice,
    "path": _read_path,
    "region": _read_region_id,
    "binsize": _read_binsize,
}


# ---------------------------------------------------------------------------
# the line
# ---------------------------------------------------------------------------
def _drag_law(args: list[str], line: _Line) -> str:
    """The drag law, the first argument after the style."""
    if not args or args[0] not in DRAG_LAWS:
        got = f"got {args[0]!r}{suggest(args[0], DRAG_LAWS)}" if args else "got nothing"
        raise line.error(
            f"the first argument after the style must be the drag law "
            f"({', '.join(PAGE_DRAG_LAWS)}; flowseq extensions: {', '.join(EXTENSION_DRAG_LAWS)}), {got}"
        )
    return args[0]


def _refused(name: str, style: str, allowed: dict[str, Keyword], line: _Line) -> ScriptError:
    """The error for a keyword ``style`` does not take (the other style's, or unknown)."""
    if name in BY_NAME:
        other = TRANSIENT if style == STEADY else STEADY
        why = f"{name!r} {BY_NAME[name].elsewhere or f'is only for {other}'}"
        return line.error(f"{why}; {valid_list(style)}")
    return line.error(f"unknown keyword {name!r}{suggest(name, allowed)}; {valid_list(style)}")


def _read_keywords(args: list[str], style: str, line: _Line) -> tuple[dict[str, object], list[str]]:
    """Each ``keyword value`` pair after the drag law: values by keyword name, and the keywords in order."""
    allowed = {kw.name: kw for kw in keywords_for(style)}
    values: dict[str, object] = {}
    order: list[str] = []
    k = 1
    while k < len(args):
        name = args[k]
        kw = allowed.get(name)
        if kw is None:
            raise _refused(name, style, allowed, line)
        if name in values:
            raise line.error(f"keyword {name!r} is given twice; give it once")
        if k + 1 >= len(args):
            raise line.error(f"keyword {name!r} needs a value")
        order.append(name)
        values[name], k = _READERS[kw.kind](kw, args, k + 1, line)
    return values, order


def _check_law_keywords(values: dict, law: str, line: _Line) -> None:
    """A law's own keyword (``Cd``, ``sphericity``) only with a law that takes it (the registry says which)."""
    takes = law_parameters(law)
    for kw in KEYWORDS:
        parameter = kw.law_parameter
        if parameter is not None and kw.name in values and parameter not in takes:
            laws = " or ".join(laws_taking(parameter))
            raise line.error(f"keyword {kw.name!r} is only for the {laws} drag law (this fix uses {law})")


def _is_obligatory(kw: Keyword, law: str, values: dict) -> bool:
    parameter = kw.law_parameter
    if parameter is not None:
        return law_parameters(law).get(parameter, False)
    if kw.obligatory and kw.when is not None:
        flag_name, wanted = kw.when
        return values.get(flag_name, default(flag_name)) == wanted
    return kw.obligatory


def _check_obligatory(values: dict, style: str, law: str, line: _Line) -> None:
    """Every obligatory keyword is given; all missing ones are reported at once, in the page's order."""
    missing = [kw.name for kw in keywords_for(style) if _is_obligatory(kw, law, values) and kw.name not in values]
    # without ``file`` but with ``file_coords`` the coordinates are written
    # first (by the builder), then it stops: as the DEM engine does
    coords_only = "file" in missing and set(missing) <= {"file", "file_rho"} and "file_coords" in values
    if missing and not coords_only:
        s = "s" if len(missing) > 1 else ""
        extra = "".join(f" ({BY_NAME[name].missing_hint})" for name in missing if BY_NAME[name].missing_hint)
        raise line.error(f"missing obligatory keyword{s}: {', '.join(missing)}{extra}; {valid_list(style)}")


def _check_mrf(values: dict, line: _Line) -> None:
    """``MRF_region`` and ``MRF_angular_velocity``: both or neither; ``MRF_velocity`` only with them."""
    has_r, has_w = "MRF_region" in values, "MRF_angular_velocity" in values
    if has_r != has_w:
        given, absent = ("MRF_region", "MRF_angular_velocity") if has_r else ("MRF_angular_velocity", "MRF_region")
        raise line.error(f"{given} is given without {absent}; the MRF needs both")
    if "MRF_velocity" in values and not has_r:
        raise line.error("MRF_velocity needs MRF_region and MRF_angular_velocity")


def _regions(values: dict, style: str, line: _Line, regions: dict, later: dict, note: str) -> dict[str, RegionConfig]:
    """The regions the region keywords name, looked up in table order and checked against their styles."""
    found: dict[str, RegionConfig] = {}
    for kw in keywords_for(style):
        if kw.kind != "region" or kw.name not in values:
            continue
        rc = lookup_region(values[kw.name], f"{line.label}: {kw.name}", regions, later, line.src, note)
        if kw.region_styles and rc.style not in kw.region_styles:
            raise line.error(f"{kw.name} {rc.region_id!r} is a {rc.style}; {kw.region_rule}")
        found[kw.name] = rc
    return found


def parse_fix(tokens: list[str], src: Source, regions: dict, later: dict, base_dir: Path, note: str = "") -> FixConfig:
    """The :class:`FixConfig` of one fix line.

    Parameters
    ----------
    tokens : list of str
        The command's tokens: ``fix ID group-ID style law keyword value ...``
        (``style`` a key of :data:`~flowseq.script.keywords.FIX_STYLES`).
    src : Source
        Where the line is, for errors.
    regions : dict
        Region ID -> :class:`RegionConfig` defined before the line.
    later : dict
        Region IDs first defined after the line -> their line number.
    base_dir : Path
        Folder relative file names resolve against.
    note : str
        Added to an "unknown region" message (``include`` lines).

    Raises
    ------
    ScriptError
        The line cannot be understood; the message names the line and lists the valid choices.
    """
    fix_id, group, style = tokens[1], tokens[2], FIX_STYLES[tokens[3]]
    args = tokens[4:]
    line = _Line(f"fix {fix_id} ({style})", src, base_dir)
    law = _drag_law(args, line)
    values, order = _read_keywords(args, style, line)
    _check_law_keywords(values, law, line)
    _check_obligatory(values, style, law, line)
    _check_mrf(values, line)
    found = _regions(values, style, line, regions, later, note)
    if "period" in values and not values.get("is_periodic_in_time", False):
        raise line.error("period needs is_periodic_in_time yes")
    fields = {kw.attr: values.get(kw.name, kw.default) for kw in KEYWORDS if kw.kind != "region"}
    for kw in KEYWORDS:
        if kw.kind == "region":
            rc = found.get(kw.name)
            fields[kw.attr] = rc.region if rc else None
            fields[kw.attr + "_id"] = rc.region_id if rc else None
    return FixConfig(fix_id=fix_id, group=group, style=style, source=src, drag_law=law, keywords=tuple(order), **fields)
