"""The one guess of a path's format: directory layout, magic bytes, suffix, first line.

:func:`detect` answers for every caller (``read_field``, the frame readers,
the xarray engine, the sequence index, the command line); :func:`identify`
is the same rule without the fallback, for callers that must know whether
a file is positively one of flowseq's (the engine's ``guess_can_open``).

The rule, first match wins:

1. a directory holding one of the files of :data:`LAYOUTS`;
2. the first bytes (:data:`MAGIC`): an HDF5 or a classic NetCDF file;
3. the suffix (:data:`SUFFIXES`);
4. the first meaningful line of the file (text before ``#``, not blank),
   by :data:`LINE_RULES`: commas make a CSV export, ``x y z ...`` the DEM
   field header, ``<time> <file> [<rho-file>]`` or ``period <T>`` a
   sequence index.

A new format is one entry in one of these tables (e.g. a directory holding
``system/controlDict`` in :data:`LAYOUTS`, ``".vtu"`` or ``".pvd"`` in
:data:`SUFFIXES`) plus its name in :data:`Kind`.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from ..seqfile import COMMENT, PERIOD_KEYWORD

__all__ = [
    "Kind",
    "KINDS",
    "BINARY_KINDS",
    "CFD_KINDS",
    "HDF5_MAGIC",
    "CDF_MAGICS",
    "MAGIC",
    "NETCDF_SUFFIXES",
    "HDF5_SUFFIXES",
    "CSV_SUFFIXES",
    "SEQUENCE_SUFFIXES",
    "VTK_SUFFIXES",
    "SUFFIXES",
    "LAYOUTS",
    "LINE_RULES",
    "HEAD_BYTES",
    "detect",
    "identify",
    "sniff_magic",
    "suffix_kind",
    "read_head",
    "is_number",
]

#: the formats flowseq reads
Kind = Literal["netcdf", "hdf5", "csv", "text", "sequence", "foam", "vtk", "pvd", "series"]
KINDS: tuple[Kind, ...] = ("netcdf", "hdf5", "csv", "text", "sequence", "foam", "vtk", "pvd", "series")
#: the self-describing binary formats (read frame by frame, carry their grid)
BINARY_KINDS: tuple[Kind, ...] = ("netcdf", "hdf5")
#: CFD outputs: scattered points mapped onto a grid (:mod:`flowseq.io.cfd`)
CFD_KINDS: tuple[Kind, ...] = ("foam", "vtk", "pvd", "series")

# -- constants --------------------------------------------------------------------

#: first bytes of an HDF5 file (so also of a netCDF-4 file)
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: first bytes of a classic NetCDF file: CDF-1 (classic), CDF-2 (64-bit offset), CDF-5
CDF_MAGICS = (b"CDF\x01", b"CDF\x02", b"CDF\x05")
#: first bytes -> the container they mark
MAGIC: tuple[tuple[bytes, Kind], ...] = ((HDF5_MAGIC, "hdf5"),) + tuple((m, "netcdf") for m in CDF_MAGICS)

NETCDF_SUFFIXES = (".nc", ".nc4", ".cdf", ".netcdf")
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5")
CSV_SUFFIXES = (".csv",)
SEQUENCE_SUFFIXES = (".seq",)
#: VTK files (one frame each) and their collections (:mod:`flowseq.io.vtk`)
VTK_SUFFIXES = (".vtu", ".vtk", ".vtr", ".vts", ".vtp")
#: suffix (lower case) -> kind
SUFFIXES: dict[str, Kind] = {
    **dict.fromkeys(NETCDF_SUFFIXES, "netcdf"),
    **dict.fromkeys(HDF5_SUFFIXES, "hdf5"),
    **dict.fromkeys(CSV_SUFFIXES, "csv"),
    **dict.fromkeys(SEQUENCE_SUFFIXES, "sequence"),
    **dict.fromkeys(VTK_SUFFIXES, "vtk"),
    ".pvd": "pvd",
    ".series": "series",
}

#: directory layouts: (a file inside the directory, the kind it marks)
LAYOUTS: tuple[tuple[str, Kind], ...] = (("system/controlDict", "foam"),)

#: bytes read to guess a format (magic bytes and the first meaningful line)
HEAD_BYTES = 65536

_BOM = "\ufeff"

# -- the first meaningful line ---------------------------------------------------


def is_number(token: str) -> bool:
    """Whether ``float(token)`` accepts ``token`` (a header word, a time, a file name?)."""
    try:
        float(token)
    except ValueError:
        return False
    return True


def _has_commas(line: str, tokens: list[str]) -> bool:
    """A CSV export (whatever its suffix: Fluent writes ``.txt``, ``.dat`` or none)."""
    return "," in line


def _is_field_header(line: str, tokens: list[str]) -> bool:
    """The DEM field format: a header whose first columns are ``x y z``."""
    return [t.lower() for t in tokens[:3]] == ["x", "y", "z"]


def _is_sequence_line(line: str, tokens: list[str]) -> bool:
    """A sequence index line: ``period <T>``, or ``<time> <U-file> [<rho-file>]``.

    The first line decides (the sequence parser then checks every line and
    names a bad one); a second number instead of a file name is a data line.
    """
    if tokens[0].lower() == PERIOD_KEYWORD:
        return True
    return 2 <= len(tokens) <= 3 and is_number(tokens[0]) and not is_number(tokens[1])


#: (kind, test of the first meaningful line and its tokens), in order
LINE_RULES: tuple[tuple[Kind, Callable[[str, list[str]], bool]], ...] = (
    ("csv", _has_commas),
    ("text", _is_field_header),
    ("sequence", _is_sequence_line),
)


def _first_line(head: bytes) -> tuple[str, list[str]] | None:
    """The first line of ``head`` that is not blank once its comment is cut, and its tokens."""
    if b"\0" in head:
        return None  # binary
    text = head.decode("utf-8", "replace")
    if text.startswith(_BOM):
        text = text[1:]
    for raw in text.splitlines():
        line = raw.split(COMMENT, 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if '"' in raw:  # a quoted file name with spaces (sequence lines)
            try:
                tokens = shlex.split(raw, comments=True, posix=True) or tokens
            except ValueError:
                pass
        return line, tokens
    return None


def _line_kind(head: bytes) -> Kind | None:
    found = _first_line(head)
    if found is None:
        return None
    line, tokens = found
    return next((kind for kind, rule in LINE_RULES if rule(line, tokens)), None)


# -- public -----------------------------------------------------------------------


def read_head(path: str | os.PathLike, nbytes: int = HEAD_BYTES) -> bytes | None:
    """The first ``nbytes`` bytes of a file, or None when it cannot be read; never raises."""
    if not isinstance(path, (str, os.PathLike)):
        return None  # (an int would be taken for a file descriptor, and closed)
    try:
        with open(path, "rb") as fh:
            return fh.read(nbytes)
    except (OSError, TypeError, ValueError):
        return None


def sniff_magic(path_or_head: str | os.PathLike | bytes) -> Kind | None:
    """The container the first bytes mark: ``"hdf5"`` (HDF5, so also netCDF-4), ``"netcdf"`` (classic), or None.

    Takes a path or the bytes already read; never raises.
    """
    head = path_or_head if isinstance(path_or_head, bytes) else read_head(path_or_head, 8)
    if not head:
        return None
    return next((kind for magic, kind in MAGIC if head.startswith(magic)), None)


def suffix_kind(path: str | os.PathLike) -> Kind | None:
    """The kind the suffix of ``path`` names (:data:`SUFFIXES`), or None; never raises."""
    try:
        return SUFFIXES.get(Path(path).suffix.lower())
    except TypeError:
        return None


def identify(path: str | os.PathLike) -> Kind | None:
    """The format of ``path`` when something positively marks it, else None; never raises.

    The layout of a directory, then the magic bytes, then the suffix, then
    the first meaningful line (see the module docstring).  An HDF5 file is
    ``"hdf5"`` when its suffix says so and ``"netcdf"`` otherwise (netCDF-4
    files are HDF5 files; the NetCDF reader hands plain HDF5 files to h5py).
    """
    try:
        return _identify(Path(path))
    except Exception:  # a path the OS refuses (a NUL byte, a loop of links, ...): nothing marks it
        return None


def _identify(p: Path) -> Kind | None:
    if p.is_dir():
        return next((kind for marker, kind in LAYOUTS if (p / marker).is_file()), None)
    head = read_head(p)
    by_suffix = suffix_kind(p)
    container = sniff_magic(head) if head else None
    if container == "hdf5":
        return "hdf5" if by_suffix == "hdf5" else "netcdf"
    if container is not None:
        return container
    if by_suffix is not None:
        return by_suffix
    return _line_kind(head) if head else None


def detect(path: str | os.PathLike) -> Kind:
    """The format of ``path``: :func:`identify`, else ``"text"``; never raises.

    ``"text"`` is the fallback because the DEM text reader is the one that
    explains what a file that is none of these lacks (its header line).

    Examples
    --------
    >>> detect("frames/U_0000.nc")  # a missing file: by its suffix
    'netcdf'
    """
    return identify(path) or "text"
