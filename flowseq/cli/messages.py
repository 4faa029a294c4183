"""What the command line says when something is wrong: in its own terms, once prefixed, short.

The library words its errors for Python callers (``pass interpolate=True``);
:func:`in_cli_terms` rewrites them, through the one table :data:`CLI_TERMS`,
into the options a command-line user types (``pass --interpolate``), so that
no library message has to know who called it.  :func:`usage_message` turns
argparse's complaints into one line with a "did you mean ...?" and the
``--help`` of the subcommand in use; :func:`error_lines` gives the lines
``flowseq: error: ...`` prints (one prefix; a long quoted context is cut).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable

__all__ = ["CLI_TERMS", "in_cli_terms", "suggest", "usage_message", "error_lines"]

#: Python keyword phrases of library messages -> the command-line options that say the same
#: (longest first where one phrase contains another)
CLI_TERMS: tuple[tuple[str, str], ...] = (
    ("force=True (or --force)", "--force"),
    ("force=True", "--force"),
    ("interpolate=True", "--interpolate"),
    ("regular_mesh=False", "--scattered"),
    ("extrapolation='hold'", "--extrapolation hold"),
    ("periodic=True", "--periodic"),
    ("periodic=False", "no --periodic"),
    ("period=<T>", "--period T"),
    ("region= and binsize=", "--region and --binsize"),
    ("region= with binsize=", "--region with --binsize"),
    ("grid=Grid(...), or grid='infer'", "or neither (the grid is then inferred)"),
    ("grid='infer'", "no --region/--binsize"),
    ("columns={'x': ..., 'y': ..., 'z': ..., 'U_x': ..., 'U_y': ..., 'U_z': ...}", "--columns x=...,y=...,z=...,U_x=...,U_y=...,U_z=..."),
    ("(columns='paraview' or 'fluent')", "(--columns paraview or fluent)"),
    ("an explicit columns= mapping", "an explicit --columns mapping"),
    ("columns=", "--columns"),
    ("read_field(..., rho_file=...)", "--rho FILE"),
    ("check_mesh=False", "no --check_mesh"),
    ("pass time=...", "pass --time"),
)  # fmt: skip

#: longest quoted context line kept under the first line of a message
MAX_CONTEXT = 100


def in_cli_terms(message: str) -> str:
    """``message`` with every Python keyword phrase of :data:`CLI_TERMS` replaced by its option."""
    for python, cli in CLI_TERMS:
        message = message.replace(python, cli)
    return message


def suggest(word: str, choices: Iterable[str], quote: str = "") -> str:
    """``"; did you mean X?"`` for the closest of ``choices`` to ``word`` (quoted by ``quote``), or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {quote}{close[0]}{quote}?" if close else ""


_CHOICE = re.compile(
    r"^(?P<head>argument (?P<arg>[^:]+): invalid choice: '(?P<word>[^']*)' \(choose from (?P<from>.*)\))$"
)


def usage_message(message: str, prog: str, options: Iterable[str]) -> str:
    """argparse's ``message`` as one line: a suggestion for a misspelt option or choice, and where help is.

    Parameters
    ----------
    message : str
        What argparse said (``unrecognized arguments: --t-ned``, ``argument
        --on-exit: invalid choice: 'stopp' (choose from ...)``, ...).
    prog : str
        The (sub)command in use, e.g. ``flowseq track``: its ``--help`` is named.
    options : iterable of str
        The option strings of that (sub)command, for suggestions.
    """
    options = [o for o in options if o.startswith("--")]
    if message.startswith("unrecognized arguments: "):
        words = message.split(": ", 1)[1].split()
        flags = [w.split("=", 1)[0] for w in words if w.startswith("-")]
        if flags:
            what = "unrecognized option" + ("s " if len(flags) > 1 else " ") + ", ".join(flags)
            message = what + suggest(flags[0], options)
    else:
        m = _CHOICE.match(message)
        if m:
            choices = [c.strip().strip("'") for c in m.group("from").split(",")]
            message = m.group("head") + suggest(m.group("word"), choices, quote="'")
    return f"{message} (see {prog} --help)"


def error_lines(message: str) -> list[str]:
    """The lines printed for a user mistake: ``flowseq: error: <first line>``, then its context, cut short.

    Whitespace runs in the first line become single spaces; each further line
    of the message (a quoted input line, say) is indented and cut to
    :data:`MAX_CONTEXT` characters.
    """
    first, *rest = message.strip().split("\n")
    lines = ["flowseq: error: " + " ".join(first.split())]
    for line in rest:
        line = " ".join(line.split())
        if line:
            lines.append("  " + (line if len(line) <= MAX_CONTEXT else line[: MAX_CONTEXT - 4].rstrip() + " ..."))
    return lines
