"""The exceptions and warnings flowseq raises.

Every error caused by user input derives from :class:`FlowseqError`, itself a
:class:`ValueError`, so ``except ValueError`` keeps working for callers that
do not know flowseq.  Messages say what was wrong, where (file:line, frame,
time) and what to do about it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import get_args

__all__ = [
    "FlowseqError",
    "GridError",
    "RegionError",
    "FieldFileError",
    "OutputExistsError",
    "WriteError",
    "FieldError",
    "SequenceError",
    "TimeRangeError",
    "ParticleInputError",
    "MeshCheckError",
    "OutsideWindowError",
    "ScriptError",
    "FlowseqWarning",
    "as_number",
    "check_option",
]


class FlowseqError(ValueError):
    """Base of every error caused by user input."""


class GridError(FlowseqError):
    """A grid cannot be built (bad bounds, bad bin size, too many cells)."""


class RegionError(FlowseqError):
    """A region is ill-defined or does not fit the field it is used with."""


class FieldFileError(FlowseqError):
    """A field file is malformed; the message names the file and line."""

    def __init__(self, message: str, path: object = None, line: int | None = None):
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(where + message)
        self.path = path
        self.line = line


class OutputExistsError(FlowseqError):
    """An output file exists and overwriting was not allowed."""


class WriteError(FlowseqError, OSError):
    """Writing an output failed (no space, file too large, read-only, bad path); names the file and why.

    ``path`` is the file, ``errno`` the operating system's error number when known.  It is also an
    ``OSError``, so ``except OSError`` still catches a failed write.
    """

    def __init__(self, message: str, path: object = None, errno: int | None = None):
        super().__init__(message)
        self.path = path
        self.errno = errno


class FieldError(FlowseqError):
    """A dataset does not follow flowseq's field data model."""


class SequenceError(FlowseqError):
    """A transient sequence is malformed (index file, frames, period)."""


class TimeRangeError(FlowseqError):
    """A time lies outside the range a sequence covers."""


class ParticleInputError(FlowseqError):
    """Particle positions, velocities or radii are malformed."""


class MeshCheckError(FlowseqError):
    """``check_mesh``: a particle is larger than the field's smallest bin."""


class OutsideWindowError(FlowseqError):
    """A particle in the drag region needs field cells that the field's window does not hold."""


class ScriptError(FlowseqError):
    """A DEM input script line cannot be understood."""


class FlowseqWarning(UserWarning):
    """Something was done that the user may not have intended."""


@contextlib.contextmanager
def reopening(what: str, files: str = "its files") -> Iterator[None]:
    """Around reopening the files of an unpickled ``what``: a FlowseqError raised notes where they must be."""
    try:
        yield
    except FlowseqError as exc:
        note = (
            f"flowseq: reopening a pickled {what} failed; where it is unpickled (a dask worker, an MPI "
            f"rank, another process) {files} must be at the same absolute path"
        )
        if hasattr(exc, "add_note"):  # Python >= 3.11 (it prints the notes with the error)
            exc.add_note(note)
        else:  # 3.10: kept where 3.11 keeps them, for code that reads them
            exc.__notes__ = [*getattr(exc, "__notes__", []), note]
        raise


def check_option(name: str, value: object, alias: object) -> str:
    """Check ``value`` against the choices of the ``typing.Literal`` ``alias``.

    Raises
    ------
    FlowseqError
        When ``value`` is not one of the choices; the message lists them.
    """
    choices = get_args(alias)
    if value not in choices:
        listed = ", ".join(repr(c) for c in choices)
        raise FlowseqError(f"{name}={value!r} is not a valid choice; use one of {listed}")
    return value


def as_number(
    name: str, value: object, *, error: type[FlowseqError] = FlowseqError, nonnegative: bool = False
) -> float:
    """``value`` as a finite float: the one check of a scalar option.

    Parameters
    ----------
    name : str
        The option, for the message (e.g. ``"attenuate"``, ``"SchillerNaumann: fluid_viscosity"``).
    value : object
        What the user gave.
    error : FlowseqError subclass
        Raised when the value is not acceptable.
    nonnegative : bool
        Also refuse negative values.

    Raises
    ------
    error
        ``"{name} must be a number, got ..."``, ``"... must be finite, got ..."`` or, with
        ``nonnegative``, ``"... must be a finite number >= 0, got ..."``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if nonnegative and not (math.isfinite(v) and v >= 0):
        raise error(f"{name} must be a finite number >= 0, got {value!r}")
    if not math.isfinite(v):
        raise error(f"{name} must be finite, got {value!r}")
    return v
