"""Read a DEM input script into a :class:`ScriptConfig`: its regions and drag-force fixes.

What is read (the DEM ``fix dragforce/field`` page, SPEC §7):

- ``region ID block|cylinder|cone|sphere args... [side in] [units box]``,
  ``region ID delete`` (:mod:`flowseq.script.regions`);
- ``fix ID group-ID dragforce/field ...``, ``fix ID group-ID
  dragforce/field/transient ...`` (``dragforce`` is a synonym of
  ``dragforce/field``; :mod:`flowseq.script.fix`), ``unfix ID``.

Every other command is ignored (``include`` files are not followed, DEM
variables are not expanded).  ``#`` starts a comment (outside quotes); a
line whose last character before any comment is ``&`` continues on the next
line (:mod:`flowseq.script.lines`).  No file is read but the script.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ScriptError
from .config import ScriptConfig
from .fix import parse_fix
from .keywords import FIX_STYLES
from .lines import Source, commands
from .regions import read_region_line
from .values import suggest

__all__ = ["parse_script", "parse_script_text", "read_input"]


def read_input(text_or_path: str | os.PathLike) -> tuple[str, str, Path | None, bool]:
    """``(text, name, base_dir, was_path_like)`` of what :func:`parse_script` or ``from_script`` was given.

    A path-like is a script file; a ``str`` with no newline that names an
    existing file is that file; any other ``str`` is the script text.

    Raises
    ------
    ScriptError
        A path-like that is not a file, or neither a ``str`` nor a path-like.
    """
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


def _not_a_drag_fix(tokens: list[str], src: Source) -> ScriptError | None:
    """The error for a ``fix`` line that looks like a drag-force fix but is not one, or None."""
    if len(tokens) >= 4 and tokens[3].startswith("dragforce"):
        return src.error(
            f"unknown fix style {tokens[3]!r}{suggest(tokens[3], FIX_STYLES)}; flowseq reads {', '.join(FIX_STYLES)}"
        )
    if len(tokens) >= 3 and tokens[2] in FIX_STYLES:
        return src.error(
            f"the group-ID is missing: a fix line reads 'fix ID group-ID {tokens[2]} ...' "
            f"(e.g. 'fix {tokens[1]} all {tokens[2]} ...')"
        )
    if len(tokens) < 4 and any(t.startswith("dragforce") for t in tokens):
        return src.error("a fix line reads 'fix ID group-ID dragforce/field ...'; the ID or the group-ID is missing")
    return None


def _include_note(includes: list[int]) -> str:
    if not includes:
        return ""
    lines = ", ".join(map(str, includes))
    return f" (flowseq does not read 'include' files (line {lines}): put the region lines in this script)"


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

    Raises
    ------
    ScriptError
        A line cannot be understood.
    """
    base = Path(base_dir if base_dir is not None else os.getcwd()).resolve()
    cmds = list(commands(text, name))
    # first line at which each region ID is defined, to explain forward references
    first_def: dict[str, int] = {}
    for tokens, src in cmds:
        if tokens[0] == "region" and len(tokens) >= 2:
            first_def.setdefault(tokens[1], src.line)
    regions: dict = {}
    fixes: dict = {}
    includes: list[int] = []
    for tokens, src in cmds:
        cmd = tokens[0]
        if cmd == "include":
            includes.append(src.line)
        elif cmd == "region":
            read_region_line(tokens, src, regions)
        elif cmd == "fix" and len(tokens) >= 4 and tokens[3] in FIX_STYLES:
            later = {r: line for r, line in first_def.items() if line > src.line}
            cfg = parse_fix(tokens, src, regions, later, base, _include_note(includes))
            # as in the DEM engine, a fix with an existing ID replaces it
            fixes.pop(cfg.fix_id, None)
            fixes[cfg.fix_id] = cfg
        elif cmd == "fix" and (error := _not_a_drag_fix(tokens, src)) is not None:
            raise error
        elif cmd == "unfix" and len(tokens) >= 2:
            fixes.pop(tokens[1], None)
    return ScriptConfig(name=name, base_dir=base, regions=regions, fixes=fixes)


def parse_script(text_or_path: str | os.PathLike) -> ScriptConfig:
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
    text, name, base_dir, _ = read_input(text_or_path)
    return parse_script_text(text, name=name, base_dir=base_dir)
