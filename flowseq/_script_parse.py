"""Parse the drag-force lines of a DEM input script into plain configurations.

This module turns script text into :class:`RegionConfig` and
:class:`FixConfig` records -- frozen dataclasses holding every keyword's
value, the resolved region objects and absolute file paths -- without
reading any field file or building any drag object.  :mod:`flowseq.script`
turns a :class:`FixConfig` into a :class:`~flowseq.force.DragForce`.

What is read (the DEM ``fix dragforce/field`` page, SPEC §7):

- ``region ID block|cylinder|cone|sphere args... [side in] [units box]``,
  ``region ID delete``;
- ``fix ID group-ID dragforce/field ...``, ``fix ID group-ID
  dragforce/field/transient ...`` (``dragforce`` is a synonym of
  ``dragforce/field``), ``unfix ID``.

Every other command is ignored (``include`` files are not followed, DEM
variables are not expanded).  ``#`` starts a comment (outside quotes); a
line whose last character before any comment is ``&`` continues on the next
line.  A region flowseq cannot represent (another style, ``INF``/``EDGE``
bounds, a variable) is an error only when a drag-force fix uses it, since
other commands of the script may need it.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from .errors import RegionError, ScriptError
from .regions import Block, Cone, Cylinder, Region, Sphere

__all__ = [
    "Source",
    "RegionConfig",
    "FixConfig",
    "ScriptConfig",
    "parse_script_text",
    "STEADY",
    "TRANSIENT",
    "PAGE_KEYWORDS",
    "EXTENSION_KEYWORDS",
]

STEADY = "dragforce/field"
TRANSIENT = "dragforce/field/transient"
#: style names as written in a script -> the style they mean
FIX_STYLES = {"dragforce": STEADY, STEADY: STEADY, TRANSIENT: TRANSIENT}

#: drag laws of the reference page, and flowseq's extensions
PAGE_DRAG_LAWS = ("Schiller_Naumann", "const_Cd")
EXTENSION_DRAG_LAWS = ("Stokes", "Dallavalle", "Haider_Levenspiel")
DRAG_LAWS = PAGE_DRAG_LAWS + EXTENSION_DRAG_LAWS

#: keywords of the reference page, per style, in the page's order
#: (``Cd`` only for const_Cd)
_LAW_WORDS = ("fluid_viscosity", "fluid_density", "Cd")
_MRF_WORDS = ("MRF_region", "MRF_angular_velocity")
PAGE_KEYWORDS = {
    STEADY: _LAW_WORDS + (
        "region", "binsize", "check_mesh", "regular_mesh", "file", "file_coords", "use_density_field",
        "file_rho", "interpolate", "interpolateRun", "attenuate",
    ) + _MRF_WORDS,
    TRANSIENT: _LAW_WORDS + (
        "region", "binsize", "check_mesh", "regular_mesh", "file_coords", "use_density_field",
        "interpolate", "interpolateRun", "attenuate",
    ) + _MRF_WORDS + ("sequence_file", "is_periodic_in_time"),
}
#: flowseq extensions (documented separately from the page's keywords)
EXTENSION_KEYWORDS = {
    STEADY: ("sphericity", "MRF_velocity"),
    TRANSIENT: ("sphericity", "MRF_velocity", "time_interpolation", "period", "extrapolation"),
}
_ALL_KEYWORDS = set(PAGE_KEYWORDS[STEADY] + PAGE_KEYWORDS[TRANSIENT] + EXTENSION_KEYWORDS[TRANSIENT])

_FLAGS = {
    "check_mesh",
    "regular_mesh",
    "use_density_field",
    "interpolate",
    "interpolateRun",
    "is_periodic_in_time",
}
_CHOICES = {
    "time_interpolation": ("linear", "cubic"),
    "extrapolation": ("error", "hold"),
    "MRF_velocity": ("absolute", "relative"),
}
_PATHS = {"file", "file_coords", "file_rho", "sequence_file"}
_REGION_IDS = {"region", "MRF_region"}
#: numeric keywords and the check on their value
_NUMBERS = {
    "fluid_viscosity": "nonneg",
    "fluid_density": "nonneg",
    "Cd": "nonneg",
    "attenuate": "any",
    "MRF_angular_velocity": "any",
    "period": "pos",
    "sphericity": "unit",
}

#: a DEM-style number: 1000, 0.0002, .5, 5., 1e-3, -2.5E+02 (no nan/inf/1_000)
_NUMBER_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")

REGION_STYLES = ("block", "cylinder", "cone", "sphere")
_REGION_NARGS = {"block": 6, "cylinder": 6, "cone": 7, "sphere": 4}
_REGION_ARGNAMES = {
    "block": ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"),
    "cylinder": ("axis", "c1", "c2", "radius", "lo", "hi"),
    "cone": ("axis", "c1", "c2", "radlo", "radhi", "lo", "hi"),
    "sphere": ("x", "y", "z", "radius"),
}
_REGION_CLASSES = {"block": Block, "cylinder": Cylinder, "cone": Cone, "sphere": Sphere}
#: the DEM words for an unbounded / box-edge bound
_OPEN_BOUNDS = {"INF", "-INF", "+INF", "EDGE"}
_REGION_KEYWORDS = {"side": ("in",), "units": ("box",)}


# ---------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    """Where a command came from: script name, first line number, the command text."""

    name: str
    line: int
    text: str
    last_line: int | None = None

    def error(self, message: str) -> ScriptError:
        """A :class:`ScriptError` that names this line and quotes it."""
        where = f"{self.name}:{self.line}"
        cont = f" (continued to line {self.last_line})" if self.last_line and self.last_line != self.line else ""
        return ScriptError(f"{where}: {message}\n    line {self.line}{cont}: {self.text}")


@dataclass(frozen=True)
class RegionConfig:
    """A ``region`` line: its ID and style, the region, or why it cannot be used.

    ``region`` is ``None`` when the line is valid DEM input that flowseq
    cannot represent (another style, ``INF``/``EDGE`` bounds, variables);
    ``unusable`` then says why, and using the region in a fix is an error.
    """

    region_id: str
    style: str
    region: Region | None
    source: Source
    unusable: str | None = None


@dataclass(frozen=True)
class FixConfig:
    """Every setting of one ``fix ... dragforce/field[/transient]`` line.

    Defaults are those of the DEM reference page; paths are absolute.

    Attributes
    ----------
    fix_id, group : str
        The fix ID and group-ID (the group is recorded, not used).
    style : str
        ``"dragforce/field"`` (also for ``dragforce``) or ``"dragforce/field/transient"``.
    source : Source
        Script name, line and text, for error messages.
    drag_law : str
        ``Schiller_Naumann``, ``const_Cd`` (or the extensions ``Stokes``,
        ``Dallavalle``, ``Haider_Levenspiel``); ``cd`` is ``Cd`` for const_Cd.
    fluid_viscosity, fluid_density : float
        [length^2/time], [mass/length^3]; density 0 when left out with
        ``use_density_field yes``.
    region_id, region : str, Region
        ``region``; the grid is ``Grid.from_region(region, binsize)``.
    binsize : float or 3 floats
        ``binsize`` [length].
    check_mesh, regular_mesh, use_density_field, interpolate, interpolate_run : bool
        The yes/no keywords (``interpolate_run`` is ``interpolateRun``).
    attenuate : float
        ``attenuate``.
    file, file_coords, file_rho, sequence_file : Path or None
        The file keywords; ``file`` is ``None`` for a steady fix only when
        ``file_coords`` is given (the builder writes it, then stops).
    mrf_region_id, mrf_region, mrf_angular_velocity : str, Region, float or None
        ``MRF_region``, ``MRF_angular_velocity`` [rad/time].
    periodic : bool
        ``is_periodic_in_time``.
    sphericity, mrf_velocity, time_interpolation, period, extrapolation :
        flowseq extensions (``sphericity``, ``MRF_velocity``,
        ``time_interpolation``, ``period``, ``extrapolation``).
    keywords : tuple of str
        The keywords written on the line, in order.
    """

    fix_id: str
    group: str
    style: str
    source: Source
    drag_law: str
    fluid_viscosity: float
    fluid_density: float
    region_id: str
    region: Region
    binsize: float | tuple[float, float, float]
    cd: float | None = None
    check_mesh: bool = False
    regular_mesh: bool = True
    file: Path | None = None
    file_coords: Path | None = None
    use_density_field: bool = False
    file_rho: Path | None = None
    interpolate: bool = False
    interpolate_run: bool = True
    attenuate: float = 1.0
    mrf_region_id: str | None = None
    mrf_region: Region | None = None
    mrf_angular_velocity: float | None = None
    sequence_file: Path | None = None
    periodic: bool = False
    # flowseq extensions
    sphericity: float = 1.0
    mrf_velocity: str = "absolute"
    time_interpolation: str = "linear"
    period: float | None = None
    extrapolation: str = "error"
    keywords: tuple[str, ...] = field(default=())

    @property
    def transient(self) -> bool:
        return self.style == TRANSIENT

    @property
    def has_mrf(self) -> bool:
        return self.mrf_region is not None


@dataclass(frozen=True)
class ScriptConfig:
    """All that was read from a script: regions by ID and fixes by ID (script order)."""

    name: str
    base_dir: Path
    regions: dict
    fixes: dict


# ---------------------------------------------------------------------------
# lexing
# ---------------------------------------------------------------------------
def _split_line(raw: str, name: str, lineno: int) -> tuple[list[str], bool]:
    """Tokens of one physical line, and whether it continues on the next.

    Tokens are separated by whitespace; a quoted part (``"..."`` or
    ``'...'``) may hold spaces and ``#``; ``#`` outside quotes ends the line.
    The line continues when its last character outside a comment is an
    unquoted ``&`` (which is dropped).
    """
    tokens: list[str] = []
    cont = False
    i, n = 0, len(raw)
    while i < n:
        if raw[i].isspace():
            i += 1
            continue
        if raw[i] == "#":
            break
        tok: list[str] = []
        amp_end = False  # the token so far ends in an unquoted '&'
        while i < n and not raw[i].isspace() and raw[i] != "#":
            c = raw[i]
            if c in "\"'":
                end = raw.find(c, i + 1)
                if end < 0:
                    raise Source(name, lineno, raw.strip()).error(f"unterminated quote {c} (close it on the same line)")
                tok.append(raw[i + 1 : end])
                amp_end = False
                i = end + 1
                continue
            tok.append(c)
            amp_end = c == "&"
            i += 1
        tokens.append("".join(tok))
        cont = amp_end
    if cont:
        last = tokens.pop()[:-1]
        if last:
            tokens.append(last)
    return tokens, cont


def _commands(text: str, name: str):
    """Yield ``(tokens, Source)`` per command, joining ``&`` continuation lines.

    Comments are removed from each physical line before the ``&`` test, so
    ``... &   # note`` continues too; a comment-only line inside a continued
    command is skipped, a blank line ends it.
    """
    lines = text.splitlines()
    pending: list[str] | None = None
    start = 0
    texts: list[str] = []
    for k, raw in enumerate(lines, start=1):
        tokens, cont = _split_line(raw, name, k)
        if pending is None:
            if not tokens and not cont:
                continue  # blank or comment-only line
            pending, start, texts = [], k, []
        elif not tokens and not cont and raw.strip():
            continue  # a comment-only line inside a continued command is skipped
        pending.extend(tokens)
        texts.append(raw.strip())
        if cont:
            continue
        if pending:
            yield pending, Source(name, start, " ".join(t for t in texts if t), k)
        pending = None
    if pending is not None:
        src = Source(name, start, " ".join(t for t in texts if t), len(lines))
        raise src.error("the last line ends in '&' but no line follows; remove the '&' or add the rest of the command")


# ---------------------------------------------------------------------------
# values
# ---------------------------------------------------------------------------
def _is_number(tok: str) -> bool:
    return bool(_NUMBER_RE.match(tok))


def _number(tok: str, what: str, src: Source) -> float:
    if not _is_number(tok):
        hint = ""
        if "$" in tok or tok.startswith("v_"):
            hint = " (flowseq does not expand DEM variables: write the number)"
        raise src.error(f"{what} must be a number (like 1000, 0.0002 or 1e-3), got {tok!r}{hint}")
    value = float(tok)
    if not math.isfinite(value):
        raise src.error(f"{what} must be a finite number, got {tok!r}")
    return value


def _flag(tok: str, what: str, src: Source) -> bool:
    if tok == "yes":
        return True
    if tok == "no":
        return False
    raise src.error(f"{what} takes yes or no, got {tok!r}")


def _suggest(word: str, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in choices}
        if word.lower() in lowered:
            close = [lowered[word.lower()]]
    return f" (did you mean {close[0]!r}?)" if close else ""


def _resolve(path: str, base_dir: Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else (base_dir / p)


# ---------------------------------------------------------------------------
# region lines
# ---------------------------------------------------------------------------
def _parse_region(tokens: list[str], src: Source) -> RegionConfig | str:
    """A :class:`RegionConfig`, or the ID of a ``region ID delete`` line."""
    if len(tokens) < 3:
        raise src.error("a region line reads 'region ID style args...'; the ID or the style is missing")
    rid, style = tokens[1], tokens[2]
    if style == "delete" and len(tokens) == 3:
        return rid
    args = tokens[3:]
    if style not in REGION_STYLES:
        return RegionConfig(
            rid, style, None, src,
            unusable=f"is of style {style!r}, which flowseq cannot use; a drag-force region must be one of "
            + ", ".join(REGION_STYLES),
        )
    nargs = _REGION_NARGS[style]
    names = _REGION_ARGNAMES[style]
    if len(args) < nargs:
        raise src.error(
            f"region {rid!r} ({style}) needs {nargs} numbers: {' '.join(names)}; got {len(args)}"
        )
    values, rest = args[:nargs], args[nargs:]
    # trailing keywords first: their errors are about this line's syntax
    k = 0
    while k < len(rest):
        kw = rest[k]
        if kw not in _REGION_KEYWORDS:
            raise src.error(
                f"unknown region keyword {kw!r}{_suggest(kw, _REGION_KEYWORDS)}; "
                "valid keywords: side (in), units (box)"
            )
        if k + 1 >= len(rest):
            raise src.error(f"region keyword {kw!r} needs a value: {' or '.join(_REGION_KEYWORDS[kw])}")
        val = rest[k + 1]
        if val not in _REGION_KEYWORDS[kw]:
            if kw == "side" and val == "out":
                why = "flowseq applies drag inside a region only"
            elif kw == "units" and val == "lattice":
                why = "flowseq has no lattice, give the region's numbers in box units"
            else:
                why = "unknown value"
            raise src.error(
                f"region {rid!r}: '{kw} {val}' is not supported ({why}); valid: side in, units box "
                "(or leave the keyword out)"
            )
        k += 2
    parsed: list = []
    for name, tok in zip(names, values):
        if name == "axis":
            if tok not in ("x", "y", "z"):
                raise src.error(f"region {rid!r} ({style}): axis must be x, y or z, got {tok!r}")
            parsed.append(tok)
            continue
        if tok in _OPEN_BOUNDS:
            return RegionConfig(
                rid, style, None, src,
                unusable=f"has the open bound {tok} for {name}; flowseq needs finite bounds "
                "to build the field's grid: write the number",
            )
        if tok.startswith("v_") or "$" in tok:
            return RegionConfig(
                rid, style, None, src,
                unusable=f"uses the variable {tok} for {name}; flowseq does not expand DEM variables: write the number",
            )
        parsed.append(_number(tok, f"region {rid!r} ({style}) {name}", src))
    try:
        region = _REGION_CLASSES[style](*parsed)
    except RegionError as exc:
        raise src.error(f"region {rid!r}: {exc}") from None
    return RegionConfig(rid, style, region, src)


# ---------------------------------------------------------------------------
# fix lines
# ---------------------------------------------------------------------------
def _valid_list(style: str) -> str:
    page = ", ".join(PAGE_KEYWORDS[style])
    ext = ", ".join(EXTENSION_KEYWORDS[style])
    return f"valid keywords for {style}: {page} (flowseq extensions: {ext})"


def _lookup_region(rid: str, keyword: str, regions: dict, later: dict, src: Source, note: str = "") -> RegionConfig:
    if rid in regions:
        rc = regions[rid]
        if rc.region is None:
            raise src.error(
                f"{keyword} {rid!r}: the region (line {rc.source.line}) {rc.unusable}"
            )
        return rc
    if rid in later:
        raise src.error(
            f"{keyword} {rid!r} is defined only later, at line {later[rid]}; define the region before the fix"
        )
    known = ", ".join(sorted(regions)) or "none"
    raise src.error(f"{keyword}: unknown region ID {rid!r}{_suggest(rid, regions)}; defined regions: {known}{note}")


def _parse_fix(tokens, src: Source, regions: dict, later: dict, base_dir: Path, note: str = "") -> FixConfig:
    fix_id, group, written_style = tokens[1], tokens[2], tokens[3]
    style = FIX_STYLES[written_style]
    args = tokens[4:]
    label = f"fix {fix_id} ({style})"
    if not args or args[0] not in DRAG_LAWS:
        got = f"got {args[0]!r}{_suggest(args[0], DRAG_LAWS)}" if args else "got nothing"
        raise src.error(
            f"{label}: the first argument after the style must be the drag law "
            f"({', '.join(PAGE_DRAG_LAWS)}; flowseq extensions: {', '.join(EXTENSION_DRAG_LAWS)}), {got}"
        )
    law = args[0]
    allowed = set(PAGE_KEYWORDS[style] + EXTENSION_KEYWORDS[style])
    values: dict = {}
    order: list[str] = []
    k = 1
    while k < len(args):
        kw = args[k]
        if kw not in allowed:
            if kw in _ALL_KEYWORDS:
                other = TRANSIENT if style == STEADY else STEADY
                if kw in ("file", "file_rho"):
                    why = (
                        f"{kw!r} is not allowed with {TRANSIENT}: give the frames "
                        "(and their density files) in the sequence_file"
                    )
                else:
                    why = f"{kw!r} is only for {other}"
                raise src.error(f"{label}: {why}; {_valid_list(style)}")
            raise src.error(f"{label}: unknown keyword {kw!r}{_suggest(kw, allowed)}; {_valid_list(style)}")
        if kw in values:
            raise src.error(f"{label}: keyword {kw!r} is given twice; give it once")
        if k + 1 >= len(args):
            raise src.error(f"{label}: keyword {kw!r} needs a value")
        tok = args[k + 1]
        k += 2
        order.append(kw)
        if kw in _FLAGS:
            values[kw] = _flag(tok, f"{label}: {kw}", src)
        elif kw in _CHOICES:
            if tok not in _CHOICES[kw]:
                raise src.error(f"{label}: {kw} must be one of {', '.join(_CHOICES[kw])}, got {tok!r}")
            values[kw] = tok
        elif kw in _PATHS:
            values[kw] = _resolve(tok, base_dir)
        elif kw in _REGION_IDS:
            values[kw] = tok  # resolved below, after the obligatory keywords are checked
        elif kw == "binsize":
            sizes = [_number(tok, f"{label}: binsize", src)]
            # flowseq extension: three bin sizes (x y z)
            if k + 1 < len(args) and _is_number(args[k]) and _is_number(args[k + 1]):
                sizes += [_number(args[k], f"{label}: binsize", src), _number(args[k + 1], f"{label}: binsize", src)]
                k += 2
            elif k < len(args) and _is_number(args[k]):
                raise src.error(f"{label}: binsize takes one number (or three: x y z), got two")
            if any(s <= 0 for s in sizes):
                raise src.error(f"{label}: binsize must be positive, got {' '.join(f'{s:g}' for s in sizes)}")
            values[kw] = sizes[0] if len(sizes) == 1 else tuple(sizes)
        else:
            check = _NUMBERS[kw]
            v = _number(tok, f"{label}: {kw}", src)
            if check == "nonneg" and v < 0:
                raise src.error(f"{label}: {kw} must be >= 0, got {tok}")
            if check == "pos" and not v > 0:
                raise src.error(f"{label}: {kw} must be positive, got {tok}")
            if check == "unit" and not 0 < v <= 1:
                raise src.error(f"{label}: {kw} must be in (0, 1], got {tok}")
            values[kw] = v

    # -- keywords that depend on the drag law
    if "Cd" in values and law != "const_Cd":
        raise src.error(f"{label}: keyword 'Cd' is only for the const_Cd drag law (this fix uses {law})")
    if "sphericity" in values and law != "Haider_Levenspiel":
        raise src.error(f"{label}: keyword 'sphericity' is only for the Haider_Levenspiel drag law (this fix uses {law})")

    # -- obligatory keywords, all reported at once
    use_rho = values.get("use_density_field", False)
    # in the page's order: the drag law's words, region, binsize, the files
    required = ["fluid_viscosity"]
    if not use_rho:
        required.append("fluid_density")
    if law == "const_Cd":
        required.append("Cd")
    required += ["region", "binsize"]
    if style == STEADY:
        required.append("file")
        if use_rho:
            required.append("file_rho")
    else:
        required.append("sequence_file")
    missing = [kw for kw in required if kw not in values]
    # without ``file`` but with ``file_coords`` the coordinates are written
    # first (by the builder), then it stops: as the DEM engine does
    coords_only = "file" in missing and set(missing) <= {"file", "file_rho"} and "file_coords" in values
    if missing and not coords_only:
        s = "s" if len(missing) > 1 else ""
        extra = ""
        if "file_rho" in missing:
            extra = " (use_density_field yes needs file_rho)"
        raise src.error(
            f"{label}: missing obligatory keyword{s}: {', '.join(missing)}{extra}; {_valid_list(style)}"
        )

    # -- MRF: both or neither
    has_r, has_w = "MRF_region" in values, "MRF_angular_velocity" in values
    if has_r != has_w:
        given, absent = ("MRF_region", "MRF_angular_velocity") if has_r else ("MRF_angular_velocity", "MRF_region")
        raise src.error(f"{label}: {given} is given without {absent}; the MRF needs both")
    if "MRF_velocity" in values and not has_r:
        raise src.error(f"{label}: MRF_velocity needs MRF_region and MRF_angular_velocity")
    # -- region references
    region_rc = _lookup_region(values["region"], f"{label}: region", regions, later, src, note)
    mrf_rc = None
    if has_r:
        mrf_rc = _lookup_region(values["MRF_region"], f"{label}: MRF_region", regions, later, src, note)
    if mrf_rc is not None and mrf_rc.style not in ("cylinder", "cone"):
        raise src.error(
            f"{label}: MRF_region {mrf_rc.region_id!r} is a {mrf_rc.style}; the MRF region must be "
            "a cylinder or a cone (its axis is the rotation axis)"
        )
    if "period" in values and not values.get("is_periodic_in_time", False):
        raise src.error(f"{label}: period needs is_periodic_in_time yes")

    return FixConfig(
        fix_id=fix_id,
        group=group,
        style=style,
        source=src,
        drag_law=law,
        fluid_viscosity=values["fluid_viscosity"],
        fluid_density=values.get("fluid_density", 0.0),
        region_id=region_rc.region_id,
        region=region_rc.region,
        binsize=values["binsize"],
        cd=values.get("Cd"),
        check_mesh=values.get("check_mesh", False),
        regular_mesh=values.get("regular_mesh", True),
        file=values.get("file"),
        file_coords=values.get("file_coords"),
        use_density_field=use_rho,
        file_rho=values.get("file_rho"),
        interpolate=values.get("interpolate", False),
        interpolate_run=values.get("interpolateRun", True),
        attenuate=values.get("attenuate", 1.0),
        mrf_region_id=mrf_rc.region_id if mrf_rc else None,
        mrf_region=mrf_rc.region if mrf_rc else None,
        mrf_angular_velocity=values.get("MRF_angular_velocity"),
        sequence_file=values.get("sequence_file"),
        periodic=values.get("is_periodic_in_time", False),
        sphericity=values.get("sphericity", 1.0),
        mrf_velocity=values.get("MRF_velocity", "absolute"),
        time_interpolation=values.get("time_interpolation", "linear"),
        period=values.get("period"),
        extrapolation=values.get("extrapolation", "error"),
        keywords=tuple(order),
    )


def parse_script_text(text: str, name: str = "<script>", base_dir: str | os.PathLike | None = None) -> ScriptConfig:
    """Parse script text into a :class:`ScriptConfig` (no file is read or written).

    Parameters
    ----------
    text : str
        The script.
    name : str
        The name used in error messages (the script's path, or ``<script>``).
    base_dir : path, optional
        Folder relative file names resolve against; the current folder if
        omitted.  Stored paths are absolute.
    """
    base = Path(base_dir if base_dir is not None else os.getcwd()).resolve()
    commands = list(_commands(text, name))
    # first line at which each region ID is defined, to explain forward references
    first_def: dict = {}
    for tokens, src in commands:
        if tokens[0] == "region" and len(tokens) >= 2:
            first_def.setdefault(tokens[1], src.line)
    regions: dict = {}
    fixes: dict = {}
    includes: list[int] = []
    for tokens, src in commands:
        cmd = tokens[0]
        if cmd == "include":
            includes.append(src.line)
        if cmd == "region":
            rc = _parse_region(tokens, src)
            if isinstance(rc, str):
                if rc not in regions:
                    raise src.error(f"region {rc!r} cannot be deleted: it is not defined")
                del regions[rc]
                continue
            if rc.region_id in regions:
                raise src.error(
                    f"region ID {rc.region_id!r} is already defined at line {regions[rc.region_id].source.line}; "
                    "use another ID (or 'region ID delete' first)"
                )
            regions[rc.region_id] = rc
        elif cmd == "fix" and len(tokens) >= 4 and tokens[3] in FIX_STYLES:
            later = {r: line for r, line in first_def.items() if line > src.line}
            note = ""
            if includes:
                lines = ", ".join(map(str, includes))
                note = f" (flowseq does not read 'include' files (line {lines}): put the region lines in this script)"
            cfg = _parse_fix(tokens, src, regions, later, base, note)
            # as in the DEM engine, a fix with an existing ID replaces it
            fixes.pop(cfg.fix_id, None)
            fixes[cfg.fix_id] = cfg
        elif cmd == "fix" and len(tokens) >= 4 and tokens[3].startswith("dragforce"):
            raise src.error(
                f"unknown fix style {tokens[3]!r}{_suggest(tokens[3], FIX_STYLES)}; "
                f"flowseq reads {', '.join(FIX_STYLES)}"
            )
        elif cmd == "fix" and len(tokens) >= 3 and tokens[2] in FIX_STYLES:
            raise src.error(
                f"the group-ID is missing: a fix line reads 'fix ID group-ID {tokens[2]} ...' "
                f"(e.g. 'fix {tokens[1]} all {tokens[2]} ...')"
            )
        elif cmd == "fix" and len(tokens) < 4 and any(t.startswith("dragforce") for t in tokens):
            raise src.error("a fix line reads 'fix ID group-ID dragforce/field ...'; the ID or the group-ID is missing")
        elif cmd == "unfix" and len(tokens) >= 2:
            fixes.pop(tokens[1], None)
    return ScriptConfig(name=name, base_dir=base, regions=regions, fixes=fixes)
