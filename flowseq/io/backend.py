"""The ``flowseq`` xarray engine: ``xr.open_dataset(path, engine="flowseq", ...)``.

Registered in ``pyproject.toml`` under ``[project.entry-points."xarray.backends"]``.
It opens every file :func:`flowseq.read_field` reads, with the same keywords:

- DEM text fields and CSV exports (``region=``/``binsize=``, ``grid=``,
  ``interpolate=``, ``regular_mesh=``, ``columns=``, ``rho_file=``): read in
  full by :func:`flowseq.read_field`;
- flowseq NetCDF/HDF5 files: opened lazily (indexing one time reads one
  frame, or one window), through :mod:`flowseq.io._frames`;
- sequence index files: handed to :func:`flowseq.sequence.open_sequence`
  (the hook below), whose ``.dataset`` is returned.

``window=(lo, hi)`` and ``halo=`` select a sub-box for every kind of file.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterable
from pathlib import Path

from xarray.backends import BackendEntrypoint

from ..errors import FieldFileError, FlowseqError
from . import CDF_MAGIC as _CDF_MAGIC
from . import HDF5_MAGIC as _HDF5_MAGIC

__all__ = ["FlowseqBackendEntrypoint"]


#: suffixes of sequence index files
SEQUENCE_SUFFIXES = (".seq",)

#: bytes read by guess_can_open
_SNIFF_BYTES = 4096


def _meaningful_lines(text: str, limit: int = 5) -> list[list[str]]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            out.append(line.split())
            if len(out) >= limit:
                break
    return out


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _looks_like_field_text(text: str) -> bool:
    """The DEM field format: a header line whose first columns are ``x y z``."""
    lines = _meaningful_lines(text, 1)
    return bool(lines) and [t.lower() for t in lines[0][:3]] == ["x", "y", "z"]


def _looks_like_sequence(text: str) -> bool:
    """A sequence index: lines ``<time> <U-file> [<rho-file>]`` and optionally ``period <T>``."""
    lines = _meaningful_lines(text, 3)
    if not lines:
        return False
    for tokens in lines:
        if tokens[0] == "period":
            if len(tokens) != 2 or not _is_number(tokens[1]):
                return False
        elif not (2 <= len(tokens) <= 3 and _is_number(tokens[0]) and not _is_number(tokens[1])):
            return False
    return True


def _head(path: Path) -> bytes | None:
    try:
        with open(path, "rb") as fh:
            return fh.read(_SNIFF_BYTES)
    except OSError:
        return None


def _as_path(filename_or_obj) -> Path:
    if isinstance(filename_or_obj, (str, os.PathLike)):
        return Path(filename_or_obj)
    raise FlowseqError(
        f"the flowseq engine opens files by path, got {type(filename_or_obj).__name__}; pass a file name"
    )


def _as_region(region):
    """A region, or 6 numbers ``(xlo, xhi, ylo, yhi, zlo, zhi)`` taken as a Block."""
    if region is None or hasattr(region, "bounds"):
        return region
    try:
        vals = [float(v) for v in region]
    except (TypeError, ValueError):
        raise FlowseqError(f"region must be a flowseq region or 6 numbers xlo xhi ylo yhi zlo zhi, got {region!r}") from None
    if len(vals) != 6:
        raise FlowseqError(f"region as numbers needs 6 (xlo xhi ylo yhi zlo zhi), got {len(vals)}")
    from ..regions import Block

    return Block(*vals)


# -- sequence hook ----------------------------------------------------------------
# Sequence index files belong to flowseq.sequence.  If flowseq.sequence or
# flowseq.seqfile provides ``is_sequence_file(path) -> bool`` it decides what a
# sequence is; otherwise a file with a SEQUENCE_SUFFIXES suffix, or whose first
# lines read like an index (``<time> <file>``), is one.  ``open_sequence(path, **keywords)`` must return
# an object with a ``.dataset`` (a lazy xr.Dataset with a time dimension).
# Until flowseq.sequence implements it (the placeholder raises
# NotImplementedError) opening a sequence is a clear error, nothing else.


def _sequence_module():
    try:
        return importlib.import_module("flowseq.sequence")
    except ImportError:
        return None


def _sequence_probe():
    for name in ("flowseq.sequence", "flowseq.seqfile"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        probe = getattr(module, "is_sequence_file", None)
        if callable(probe):
            return probe
    return None


def _is_sequence(path: Path) -> bool:
    probe = _sequence_probe()
    if probe is not None:
        try:
            return bool(probe(path))
        except NotImplementedError:
            pass
    if path.suffix.lower() in SEQUENCE_SUFFIXES:
        return True
    head = _head(path)
    if head is None or head.startswith(_HDF5_MAGIC) or head.startswith(_CDF_MAGIC) or b"\0" in head:
        return False
    return _looks_like_sequence(head.decode("utf-8", "replace"))


def _open_sequence_dataset(path: Path, **keywords):
    seq = _sequence_module()
    opener = getattr(seq, "open_sequence", None) if seq is not None else None
    if not callable(opener):
        raise FlowseqError(f"{path} is a sequence index, but this flowseq has no flowseq.sequence.open_sequence")
    try:
        sequence = opener(path, **keywords)
    except NotImplementedError:
        raise FlowseqError(
            f"{path} is a sequence index, but reading sequences is not available yet in this flowseq "
            "(flowseq.sequence.open_sequence is not implemented)"
        ) from None
    return sequence.dataset


# ---------------------------------------------------------------------------------


class FlowseqBackendEntrypoint(BackendEntrypoint):
    """xarray engine for flowseq field files (DEM text, CSV, NetCDF, HDF5, sequence index).

    Examples
    --------
    >>> import xarray as xr, flowseq
    >>> ds = xr.open_dataset("U.txt", engine="flowseq",  # doctest: +SKIP
    ...                      region=flowseq.Block(0, 1, 0, 1, 0, 1), binsize=0.1)
    """

    description = "flowseq CFD fields: DEM text format, CSV exports, flowseq NetCDF/HDF5, sequence index files"
    url = ""
    open_dataset_parameters = (
        "filename_or_obj",
        "drop_variables",
        "grid",
        "region",
        "binsize",
        "interpolate",
        "regular_mesh",
        "rho_file",
        "columns",
        "window",
        "halo",
        "periodic",
        "period",
        "extrapolation",
        "time_interpolation",
    )

    def open_dataset(
        self,
        filename_or_obj,
        *,
        drop_variables: str | Iterable[str] | None = None,
        grid=None,
        region=None,
        binsize=None,
        interpolate: bool = False,
        regular_mesh: bool = True,
        rho_file=None,
        columns=None,
        window=None,
        halo: int = 1,
        periodic: bool = False,
        period: float | None = None,
        extrapolation: str = "error",
        time_interpolation: str = "linear",
    ):
        """Open a flowseq field file; keywords as :func:`flowseq.read_field`.

        ``region`` may also be six numbers ``(xlo, xhi, ylo, yhi, zlo,
        zhi)``.  NetCDF/HDF5 files are opened lazily; the sequence keywords
        (``periodic``, ``period``, ``extrapolation``,
        ``time_interpolation``) apply to sequence index files only.
        """
        from . import file_kind, read_field, resolve_grid
        from ._frames import open_frames

        path = _as_path(filename_or_obj)
        region = _as_region(region)
        if not path.exists():
            raise FieldFileError("no such file", path)
        kind = file_kind(path)
        if kind == "text" and _is_sequence(path):
            keywords = dict(periodic=periodic, period=period, extrapolation=extrapolation,
                            time_interpolation=time_interpolation)
            for key, value in dict(grid=grid, region=region, binsize=binsize, window=window).items():
                if value is not None:
                    keywords[key] = value
            if interpolate:
                keywords["interpolate"] = True
            if not regular_mesh:
                keywords["regular_mesh"] = False
            if window is not None:
                keywords["halo"] = halo
            ds = _open_sequence_dataset(path, **keywords)
        elif kind in ("netcdf", "hdf5") and rho_file is None and columns is None:
            expected = resolve_grid(grid, region, binsize) if any(v is not None for v in (grid, region, binsize)) else None
            src = open_frames(path, window, halo)
            try:
                src.check_grid(expected)
                ds = src.to_dataset()
            except BaseException:
                src.close()
                raise
        else:
            ds = read_field(
                path,
                grid=grid,
                region=region,
                binsize=binsize,
                interpolate=interpolate,
                regular_mesh=regular_mesh,
                rho_file=rho_file,
                columns=columns,
                window=window,
                halo=halo,
            )
        if drop_variables is not None:
            names = [drop_variables] if isinstance(drop_variables, str) else list(drop_variables)
            ds = ds.drop_vars(names, errors="ignore")
        return ds

    def guess_can_open(self, filename_or_obj) -> bool:
        """Whether this looks like a flowseq file: magic bytes first, then the suffix; never raises.

        True for NetCDF/HDF5 magic (xarray asks its own engines first, so
        those normally open plain ``.nc`` files), for text whose first line
        is the DEM header ``x y z ...``, and for sequence indices (suffix
        ``.seq`` or lines ``<time> <file>``).
        """
        try:
            if not isinstance(filename_or_obj, (str, os.PathLike)):
                return False
            path = Path(filename_or_obj)
            head = _head(path)
            if head:
                if head.startswith(_HDF5_MAGIC) or head.startswith(_CDF_MAGIC):
                    return True
                if b"\0" in head:
                    return False
                text = head.decode("utf-8", "replace")
                if _looks_like_field_text(text) or _looks_like_sequence(text):
                    return True
            return path.suffix.lower() in SEQUENCE_SUFFIXES
        except Exception:
            return False

