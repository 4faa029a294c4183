"""The ``flowseq`` xarray engine: ``xr.open_dataset(path, engine="flowseq", ...)``.

Registered in ``pyproject.toml`` under ``[project.entry-points."xarray.backends"]``.
It opens every file :func:`flowseq.read_field` reads, with the same keywords:

- DEM text fields and CSV exports (``region=``/``binsize=``, ``grid=``,
  ``interpolate=``, ``regular_mesh=``, ``columns=``, ``rho_file=``): read in
  full by :func:`flowseq.read_field`;
- flowseq NetCDF/HDF5 files: opened lazily (indexing one time reads one
  frame, or one window), through :mod:`flowseq.io.reader`;
- sequence index files: handed to :func:`flowseq.sequence.open_sequence`
  whose ``.dataset`` is returned.

``window=(lo, hi)`` and ``halo=`` select a sub-box for every kind of file.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from numpy.typing import ArrayLike
from xarray.backends import BackendEntrypoint

from ..errors import FieldFileError, FlowseqError
from .detect import BINARY_KINDS, detect, identify

if TYPE_CHECKING:
    import xarray as xr

    from ..grid import Grid
    from ..regions import Region
    from ..time_interp import Extrapolation, TimeInterpolation

__all__ = ["FlowseqBackendEntrypoint"]

#: the kinds :meth:`FlowseqBackendEntrypoint.guess_can_open` claims (a CSV needs a column mapping)
_ENGINE_KINDS = ("netcdf", "hdf5", "text", "sequence")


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
        raise FlowseqError(
            f"region must be a flowseq region or 6 numbers xlo xhi ylo yhi zlo zhi, got {region!r}"
        ) from None
    if len(vals) != 6:
        raise FlowseqError(f"region as numbers needs 6 (xlo xhi ylo yhi zlo zhi), got {len(vals)}")
    from ..regions import Block

    return Block(*vals)


def _open_sequence_dataset(path: Path, **keywords):
    """The lazy dataset of a sequence index, through :func:`flowseq.sequence.open_sequence`."""
    from .. import sequence

    try:
        opened = sequence.open_sequence(path, **keywords)
    except NotImplementedError:
        raise FlowseqError(
            f"{path} is a sequence index, but reading sequences is not available yet in this flowseq "
            "(flowseq.sequence.open_sequence is not implemented)"
        ) from None
    return opened.dataset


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
        "missing",
        "periodic",
        "period",
        "extrapolation",
        "time_interpolation",
    )

    def open_dataset(
        self,
        filename_or_obj: str | os.PathLike,
        *,
        drop_variables: str | Iterable[str] | None = None,
        grid: Grid | Literal["infer"] | None = None,
        region: Region | Sequence[float] | None = None,
        binsize: ArrayLike | None = None,
        interpolate: bool = False,
        regular_mesh: bool = True,
        rho_file: str | os.PathLike | None = None,
        columns: Mapping[str, str] | Literal["paraview", "fluent", "auto"] | None = None,
        window: ArrayLike | Region | None = None,
        halo: int = 1,
        missing: Literal["error", "fill"] = "error",
        periodic: bool = False,
        period: float | None = None,
        extrapolation: Extrapolation = "error",
        time_interpolation: TimeInterpolation = "linear",
    ) -> xr.Dataset:
        """Open a flowseq field file; keywords as :func:`flowseq.read_field`.

        ``region`` may also be six numbers ``(xlo, xhi, ylo, yhi, zlo,
        zhi)``.  NetCDF/HDF5 files are opened lazily; the sequence keywords
        (``periodic``, ``period``, ``extrapolation``,
        ``time_interpolation``) apply to sequence index files only.
        """
        from . import read_field, resolve_grid
        from .reader import open_frames

        path = _as_path(filename_or_obj)
        region = _as_region(region)
        if not path.exists():
            raise FieldFileError("no such file", path)
        kind = detect(path)
        if kind == "sequence":
            keywords = dict(
                periodic=periodic, period=period, extrapolation=extrapolation, time_interpolation=time_interpolation
            )
            for key, value in dict(grid=grid, region=region, binsize=binsize, window=window).items():
                if value is not None:
                    keywords[key] = value
            if interpolate:
                keywords["interpolate"] = True
            if not regular_mesh:
                keywords["regular_mesh"] = False
            if window is not None:
                keywords["halo"] = halo
            if missing != "error":
                keywords["missing"] = missing
            ds = _open_sequence_dataset(path, **keywords)
        elif kind in BINARY_KINDS and rho_file is None and columns is None:
            expected = (
                resolve_grid(grid, region, binsize) if any(v is not None for v in (grid, region, binsize)) else None
            )
            src = open_frames(path, window, halo, missing=missing)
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
                missing=missing,
            )
        if drop_variables is not None:
            names = [drop_variables] if isinstance(drop_variables, str) else list(drop_variables)
            ds = ds.drop_vars(names, errors="ignore")
        return ds

    def guess_can_open(self, filename_or_obj: object) -> bool:
        """Whether this is a flowseq file (:func:`flowseq.io.detect.identify`); never raises.

        True for NetCDF/HDF5 (magic bytes, else the suffix; xarray asks its
        own engines first, so those normally open plain ``.nc`` files), for
        text whose first line is the DEM header ``x y z ...``, and for
        sequence indices (suffix ``.seq`` or lines ``<time> <file>``).
        """
        if not isinstance(filename_or_obj, (str, os.PathLike)):
            return False
        return identify(filename_or_obj) in _ENGINE_KINDS
