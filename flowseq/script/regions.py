"""``region`` lines of a DEM input script, and looking regions up from a fix.

``region ID block|cylinder|cone|sphere args... [side in] [units box]`` and
``region ID delete``.  A region flowseq cannot represent (another style,
``INF``/``EDGE`` bounds, a variable) is recorded as unusable: it is an error
only when a drag-force fix uses it, since other commands may need it.
"""

from __future__ import annotations

from ..errors import RegionError
from ..regions import Block, Cone, Cylinder, Region, Sphere
from .config import RegionConfig
from .lines import Source
from .values import number, suggest

__all__ = ["REGION_STYLES", "parse_region", "read_region_line", "lookup_region"]

#: the region styles flowseq reads: style -> (class, the names of its numbers)
_SHAPES: dict[str, tuple[type[Region], tuple[str, ...]]] = {
    "block": (Block, ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")),
    "cylinder": (Cylinder, ("axis", "c1", "c2", "radius", "lo", "hi")),
    "cone": (Cone, ("axis", "c1", "c2", "radlo", "radhi", "lo", "hi")),
    "sphere": (Sphere, ("x", "y", "z", "radius")),
}
REGION_STYLES = tuple(_SHAPES)
#: the DEM words for an unbounded / box-edge bound
_OPEN_BOUNDS = {"INF", "-INF", "+INF", "EDGE"}
#: trailing region keywords -> their accepted values
_REGION_KEYWORDS = {"side": ("in",), "units": ("box",)}
#: why a DEM value of a trailing keyword is refused
_REFUSED = {
    ("side", "out"): "flowseq applies drag inside a region only",
    ("units", "lattice"): "flowseq has no lattice, give the region's numbers in box units",
}


def _check_trailing(rest: list[str], rid: str, src: Source) -> None:
    """The trailing ``side in`` / ``units box`` keywords: errors for anything else."""
    for k in range(0, len(rest), 2):
        kw = rest[k]
        if kw not in _REGION_KEYWORDS:
            raise src.error(
                f"unknown region keyword {kw!r}{suggest(kw, _REGION_KEYWORDS)}; valid keywords: side (in), units (box)"
            )
        if k + 1 >= len(rest):
            raise src.error(f"region keyword {kw!r} needs a value: {' or '.join(_REGION_KEYWORDS[kw])}")
        val = rest[k + 1]
        if val not in _REGION_KEYWORDS[kw]:
            why = _REFUSED.get((kw, val), "unknown value")
            raise src.error(
                f"region {rid!r}: '{kw} {val}' is not supported ({why}); valid: side in, units box "
                "(or leave the keyword out)"
            )


def _unusable(tok: str, name: str) -> str | None:
    """Why the bound ``tok`` (for ``name``) makes the region unusable, or None."""
    if tok in _OPEN_BOUNDS:
        return (
            f"has the open bound {tok} for {name}; flowseq needs finite bounds to build the field's grid: "
            "write the number"
        )
    if tok.startswith("v_") or "$" in tok:
        return f"uses the variable {tok} for {name}; flowseq does not expand DEM variables: write the number"
    return None


def _values(rid: str, style: str, names: tuple[str, ...], args: list[str], src: Source) -> list | str:
    """The region's arguments (the axis letter, then numbers), or why the region is unusable."""
    parsed: list = []
    for name, tok in zip(names, args[: len(names)], strict=True):
        if name == "axis":
            if tok not in ("x", "y", "z"):
                raise src.error(f"region {rid!r} ({style}): axis must be x, y or z, got {tok!r}")
            parsed.append(tok)
            continue
        why = _unusable(tok, name)
        if why is not None:
            return why
        parsed.append(number(tok, f"region {rid!r} ({style}) {name}", src))
    return parsed


def parse_region(tokens: list[str], src: Source) -> RegionConfig | str:
    """A :class:`RegionConfig` of a ``region`` line, or the ID of a ``region ID delete`` line.

    Parameters
    ----------
    tokens : list of str
        The command's tokens, ``region`` first.
    src : Source
        Where the line is, for errors.

    Raises
    ------
    ScriptError
        The line is not a valid region line.
    """
    if len(tokens) < 3:
        raise src.error("a region line reads 'region ID style args...'; the ID or the style is missing")
    rid, style = tokens[1], tokens[2]
    if style == "delete" and len(tokens) == 3:
        return rid
    args = tokens[3:]
    if style not in _SHAPES:
        why = f"is of style {style!r}, which flowseq cannot use; a drag-force region must be one of "
        return RegionConfig(rid, style, None, src, unusable=why + ", ".join(REGION_STYLES))
    cls, names = _SHAPES[style]
    if len(args) < len(names):
        raise src.error(f"region {rid!r} ({style}) needs {len(names)} numbers: {' '.join(names)}; got {len(args)}")
    # trailing keywords first: their errors are about this line's syntax
    _check_trailing(args[len(names) :], rid, src)
    parsed = _values(rid, style, names, args, src)
    if isinstance(parsed, str):
        return RegionConfig(rid, style, None, src, unusable=parsed)
    try:
        region = cls(*parsed)
    except RegionError as exc:
        raise src.error(f"region {rid!r}: {exc}") from None
    return RegionConfig(rid, style, region, src)


def read_region_line(tokens: list[str], src: Source, regions: dict[str, RegionConfig]) -> None:
    """Apply one ``region`` line to ``regions`` (region ID -> config): define or delete.

    Raises
    ------
    ScriptError
        The line is not valid, its ID is already defined, or it deletes an
        undefined region.
    """
    rc = parse_region(tokens, src)
    if isinstance(rc, str):
        if rc not in regions:
            raise src.error(f"region {rc!r} cannot be deleted: it is not defined")
        del regions[rc]
        return
    if rc.region_id in regions:
        raise src.error(
            f"region ID {rc.region_id!r} is already defined at line {regions[rc.region_id].source.line}; "
            "use another ID (or 'region ID delete' first)"
        )
    regions[rc.region_id] = rc


def lookup_region(
    rid: str, keyword: str, regions: dict[str, RegionConfig], later: dict[str, int], src: Source, note: str = ""
) -> RegionConfig:
    """The usable region ``rid`` a fix's ``keyword`` names.

    Parameters
    ----------
    rid : str
        The region ID written in the fix.
    keyword : str
        ``"fix ID (style): region"`` (say), the start of the message.
    regions : dict
        The regions defined before the fix.
    later : dict
        Region IDs first defined after the fix -> their line.
    src : Source
        The fix line.
    note : str
        Added to the "unknown region" message (``include`` lines).

    Raises
    ------
    ScriptError
        The region is unknown, defined only later, or unusable.
    """
    if rid in regions:
        rc = regions[rid]
        if rc.region is None:
            raise src.error(f"{keyword} {rid!r}: the region (line {rc.source.line}) {rc.unusable}")
        return rc
    if rid in later:
        raise src.error(
            f"{keyword} {rid!r} is defined only later, at line {later[rid]}; define the region before the fix"
        )
    known = ", ".join(sorted(regions)) or "none"
    raise src.error(f"{keyword}: unknown region ID {rid!r}{suggest(rid, regions)}; defined regions: {known}{note}")
