"""The sequence file: a plain-text index of the frames of a transient flow.

One snapshot per line, ``<time> <U-file> [<rho-file>]``; paths are relative
to the sequence file's folder; ``#`` starts a comment; an optional line
``period <T>`` gives the period of a periodic flow::

    # pump, one revolution
    period 0.04
    0.000  frames/U_0000.nc
    0.005  frames/U_0001.nc
    0.010  frames/U_0002.txt  frames/rho_0002.txt

Parsing reads this index only (no frame file is opened) and is strict: times
strictly increasing, every frame file present, every token a number or a
path where one is expected.  A file name with spaces is written in double
quotes.
"""

from __future__ import annotations

import math
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path

from .errors import SequenceError

__all__ = [
    "SequenceEntry",
    "SequenceIndex",
    "read_sequence_file",
    "parse_sequence",
    "looks_like_sequence_file",
    "check_density_column",
]

COMMENT = "#"
PERIOD_KEYWORD = "period"
LINE_FORM = "'<time> <U-file> [<rho-file>]' or 'period <T>'"


@dataclass(frozen=True)
class SequenceEntry:
    """One frame of a sequence file."""

    time: float
    u_path: Path
    rho_path: Path | None
    line: int


@dataclass
class SequenceIndex:
    """The parsed sequence file: its frames in time order and its ``period`` line."""

    path: Path
    entries: list[SequenceEntry] = field(default_factory=list)
    period: float | None = None
    period_line: int | None = None

    @property
    def times(self) -> list[float]:
        return [e.time for e in self.entries]

    def where(self, k: int) -> str:
        """``file:line`` of frame ``k``."""
        return f"{self.path}:{self.entries[k].line}"


def _error(path, line: int, message: str) -> SequenceError:
    return SequenceError(f"{path}:{line}: {message}")


def _number(token: str, what: str, path, line: int) -> float:
    try:
        value = float(token)
    except ValueError:
        raise _error(path, line, f"{what} {token!r} is not a number; each line is {LINE_FORM}") from None
    if not math.isfinite(value):
        raise _error(path, line, f"{what} {token!r} is not finite")
    return value


def _tokens(text: str, path, line: int) -> list[str]:
    body = text.split(COMMENT, 1)[0] if '"' not in text else text
    if '"' in body:
        try:
            return shlex.split(body, comments=True, posix=True)
        except ValueError as exc:
            raise _error(path, line, f"cannot split the line ({exc}); close the quotes around a file name") from None
    return body.split()


def parse_sequence(
    text: str,
    path: str | os.PathLike = "<sequence>",
    *,
    base: str | os.PathLike | None = None,
    check_files: bool = True,
) -> SequenceIndex:
    """Parse the text of a sequence file.

    Parameters
    ----------
    text : str
        The file's contents.
    path : path
        Name used in messages (and, unless ``base`` is given, whose folder the
        frame paths are relative to).
    base : path, optional
        Folder the frame paths are relative to.
    check_files : bool
        Check that every frame file exists.

    Raises
    ------
    SequenceError
        A malformed line (``file:line``), times not strictly increasing (both
        lines named), a missing frame file (its path and line), no frame at all,
        or a second ``period`` line.
    """
    path = Path(path)
    base = Path(base) if base is not None else path.parent
    index = SequenceIndex(path=path)
    prev: SequenceEntry | None = None
    # a byte-order mark is not part of the first line; splitlines takes CRLF line ends
    for lineno, raw in enumerate(text.removeprefix("\ufeff").splitlines(), start=1):
        toks = _tokens(raw, path, lineno)
        if not toks:
            continue
        if toks[0].lower() == PERIOD_KEYWORD:
            if len(toks) != 2:
                raise _error(path, lineno, f"a period line is 'period <T>', got {len(toks) - 1} value(s)")
            if index.period is not None:
                raise _error(path, lineno, f"a second 'period' line (the first is line {index.period_line})")
            p = _number(toks[1], "period", path, lineno)
            if p <= 0:
                raise _error(path, lineno, f"period {toks[1]} must be positive")
            index.period, index.period_line = p, lineno
            continue
        if [t.lower() for t in toks[:3]] == ["x", "y", "z"]:
            raise _error(
                path,
                lineno,
                "this is the header of a field file ('x y z ...'), not a sequence file; read a single field "
                "with flowseq.read_field, or list frame files as '<time> <U-file>' lines",
            )
        if len(toks) not in (2, 3):
            raise _error(
                path,
                lineno,
                f"expected {LINE_FORM}, got {len(toks)} token(s): {' '.join(toks)!r}",
            )
        t = _number(toks[0], "time", path, lineno)
        files = []
        for tok in toks[1:]:
            p = Path(tok)
            p = p if p.is_absolute() else base / p
            if check_files and not p.is_file():
                raise _error(path, lineno, f"frame file {p} does not exist")
            files.append(p)
        entry = SequenceEntry(t, files[0], files[1] if len(files) > 1 else None, lineno)
        if prev is not None and not t > prev.time:
            raise _error(
                path,
                lineno,
                f"time {toks[0]} is not greater than the time {prev.time!r} on line {prev.line}; "
                "times must be strictly increasing",
            )
        index.entries.append(entry)
        prev = entry
    if not index.entries:
        raise SequenceError(f"{path}: the sequence file lists no frame; each line is {LINE_FORM}")
    return index


def check_density_column(index: SequenceIndex) -> None:
    """Refuse an index that names a density file for some frames only (the others would have no density).

    Called when a sequence is opened: the error names the frames that lack one (time, line).
    """
    lacking = [(k, e) for k, e in enumerate(index.entries) if e.rho_path is None]
    if not lacking or len(lacking) == len(index.entries):
        return
    having = next(e for e in index.entries if e.rho_path is not None)
    listed = ", ".join(f"frame {k} (time {e.time:g}, line {e.line})" for k, e in lacking[:5])
    more = f" and {len(lacking) - 5} more" if len(lacking) > 5 else ""
    raise SequenceError(
        f"{index.path}:{lacking[0][1].line}: a density file is named on some lines (first line {having.line}) "
        f"but not for {listed}{more}; a variable must be in every frame: name a density file on every line, "
        "or on none"
    )


def read_sequence_file(path: str | os.PathLike, *, check_files: bool = True) -> SequenceIndex:
    """Read and parse a sequence file (see :func:`parse_sequence`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except FileNotFoundError:
        raise SequenceError(f"{path}: no such sequence file") from None
    except UnicodeDecodeError:
        raise SequenceError(
            f"{path}: not a text file; a sequence file lists '<time> <U-file> [<rho-file>]' lines"
        ) from None
    return parse_sequence(text, path, check_files=check_files)


def looks_like_sequence_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a sequence file by :func:`flowseq.io.detect.detect`; never raises.

    A sequence file has the suffix ``.seq``, or its first meaningful line is
    ``period <T>`` or a number (a time) and a file name; a field file starts
    with the header ``x y z ...``.
    """
    from .io.detect import detect

    return detect(path) == "sequence"
