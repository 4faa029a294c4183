"""Values written in a DEM input script: DEM numbers, yes/no, file names, suggestions.

Each reader takes the token, what it is (for the message) and the
:class:`~flowseq.script.lines.Source` of the command, and raises the
:class:`~flowseq.errors.ScriptError` that names the line.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable
from pathlib import Path

from .lines import Source

__all__ = ["is_number", "number", "flag", "suggest", "resolve"]

#: a DEM-style number: 1000, 0.0002, .5, 5., 1e-3, -2.5E+02 (no nan/inf/1_000)
_NUMBER_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")


def is_number(tok: str) -> bool:
    """Whether ``tok`` is written as a DEM number."""
    return bool(_NUMBER_RE.match(tok))


def number(tok: str, what: str, src: Source) -> float:
    """The finite number ``tok``; ``what`` names it in the error."""
    if not is_number(tok):
        hint = ""
        if "$" in tok or tok.startswith("v_"):
            hint = " (flowseq does not expand DEM variables: write the number)"
        raise src.error(f"{what} must be a number (like 1000, 0.0002 or 1e-3), got {tok!r}{hint}")
    value = float(tok)
    if not math.isfinite(value):
        raise src.error(f"{what} must be a finite number, got {tok!r}")
    return value


def flag(tok: str, what: str, src: Source) -> bool:
    """``yes`` -> True, ``no`` -> False; anything else is an error."""
    if tok == "yes":
        return True
    if tok == "no":
        return False
    raise src.error(f"{what} takes yes or no, got {tok!r}")


def suggest(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices`` (also by case), or ``""``."""
    choices = list(choices)
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in choices}
        if word.lower() in lowered:
            close = [lowered[word.lower()]]
    return f" (did you mean {close[0]!r}?)" if close else ""


def resolve(path: str, base_dir: Path) -> Path:
    """``path`` as written, or under ``base_dir`` when it is relative."""
    p = Path(path)
    return p if p.is_absolute() else (base_dir / p)
