"""Logical lines of a DEM input script: tokens, ``&`` continuation, ``#`` comments.

:func:`commands` turns script text into ``(tokens, Source)`` pairs, one per
command; :class:`Source` remembers where the command came from (script
name, first and last line, the text) and makes the :class:`ScriptError`
that names and quotes it.

Tokens are separated by whitespace; a quoted part (``"..."`` or ``'...'``)
may hold spaces, ``#`` and ``&``; ``#`` outside quotes ends the line.  A line
whose last character outside a comment is an unquoted ``&`` continues on the
next line (a comment-only line inside the command is skipped, a blank line
ends it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from ..errors import ScriptError

__all__ = ["Source", "split_line", "commands"]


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


def _token(raw: str, i: int, name: str, lineno: int) -> tuple[str, int, bool]:
    """The token starting at ``raw[i]``: its text, the index after it, whether it ends in an unquoted ``&``."""
    tok: list[str] = []
    amp_end = False
    n = len(raw)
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
    return "".join(tok), i, amp_end


def split_line(raw: str, name: str, lineno: int) -> tuple[list[str], bool]:
    """Tokens of one physical line, and whether it continues on the next.

    Parameters
    ----------
    raw : str
        The physical line.
    name : str
        The script's name, for the error message.
    lineno : int
        The line's number, for the error message.

    Returns
    -------
    tokens : list of str
        The line's tokens, quotes removed; a final continuation ``&`` is dropped.
    continues : bool
        Whether the line's last character outside a comment is an unquoted ``&``.

    Raises
    ------
    ScriptError
        A quote is not closed on the line.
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
        tok, i, cont = _token(raw, i, name, lineno)
        tokens.append(tok)
    if cont:
        last = tokens.pop()[:-1]
        if last:
            tokens.append(last)
    return tokens, cont


def commands(text: str, name: str) -> Iterator[tuple[list[str], Source]]:
    """Yield ``(tokens, Source)`` per command, joining ``&`` continuation lines.

    Comments are removed from each physical line before the ``&`` test, so
    ``... &   # note`` continues too; a comment-only line inside a continued
    command is skipped, a blank line ends it.

    Parameters
    ----------
    text : str
        The script.
    name : str
        The script's name, for error messages.

    Raises
    ------
    ScriptError
        A quote is not closed, or the last line ends in ``&``.
    """
    lines = text.removeprefix("\ufeff").splitlines()  # a byte-order mark is not part of the first line
    pending: list[str] | None = None
    start = 0
    texts: list[str] = []
    for k, raw in enumerate(lines, start=1):
        tokens, cont = split_line(raw, name, k)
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
