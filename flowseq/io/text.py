"""The DEM text field format: reading, writing, and the coordinates file (SPEC §3).

A text field file is a header line that starts with ``x y z`` followed by the
fields, either as component columns::

    x y z U_x U_y U_z rho_fluid

or as name/length pairs::

    x y z U_fluid 3 rho_fluid 1

then one line per point: its three coordinates and the values.  Columns are
separated by any whitespace and blank lines are ignored.  Reading puts the
points into the bins of a :class:`~flowseq.grid.Grid`, either exactly (every
bin gets exactly one point) or by averaging and filling empty bins from their
neighbours; see :func:`read_text`.

The file is parsed in chunks straight into the result arrays
(:mod:`flowseq.io._parse`, :mod:`flowseq.io._binning`), so reading needs the
memory of the result plus a few megabytes, whatever the size of the file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import xarray as xr

from ..errors import FieldError, FieldFileError, FlowseqError
from ..field import RESERVED_NAMES, VELOCITY, field_grid, group_columns, make_field
from ..grid import Grid
from . import _binning
from ._atomic import atomic_output
from ._parse import RowReader, read_first_line
from .detect import is_number

__all__ = ["read_text", "read_header", "parse_header", "write_text", "write_coords", "COORDINATE_COLUMNS"]

#: the first three header words
COORDINATE_COLUMNS = ("x", "y", "z")
#: the component suffixes of a vector's columns
COMPONENT_SUFFIXES = ("_x", "_y", "_z")
#: rows formatted per block when writing
_WRITE_ROWS = 65536


# -- header ------------------------------------------------------------------------


def parse_header(
    line: str, path: str | os.PathLike | None = None, line_no: int | None = None
) -> list[tuple[str, list[int]]]:
    """The variables of a header line: ``[(name, [value column, ...]), ...]``.

    Value columns count from 0 after ``x y z``.  Both header styles are
    understood: component columns (``x y z U_x U_y U_z rho_fluid``, grouped by
    :func:`flowseq.field.group_columns`) and name/length pairs
    (``x y z U_fluid 3 rho_fluid 1``; lengths 1 or 3).
    """
    words = line.split()
    if len(words) < 3 or [w.lower() for w in words[:3]] != list(COORDINATE_COLUMNS):
        shown = line if len(line) <= 80 else line[:77] + "..."
        raise FieldFileError(
            f"the header line must start with 'x y z' (e.g. 'x y z U_x U_y U_z' or 'x y z U_fluid 3'), got {shown!r}",
            path,
            line_no,
        )
    rest = words[3:]
    if not rest:
        raise FieldFileError(
            "the header names no field after 'x y z' (a coordinates file?); a field file needs value "
            "columns, e.g. 'x y z U_x U_y U_z' or 'x y z rho_fluid'",
            path,
            line_no,
        )
    if len(rest) % 2 == 0 and all(w.isdigit() for w in rest[1::2]) and not any(w.isdigit() for w in rest[0::2]):
        groups: list[tuple[str, list[int]]] = []
        col = 0
        seen = set()
        for name, length in zip(rest[0::2], rest[1::2]):
            n = int(length)
            if n not in (1, 3):
                raise FieldFileError(
                    f"field {name!r} has length {n} in the header; a field is a scalar (1) or a vector (3)",
                    path,
                    line_no,
                )
            if name in seen:
                raise FieldFileError(f"field {name!r} appears twice in the header", path, line_no)
            if name in RESERVED_NAMES:
                raise FieldFileError(
                    f"field {name!r} in the header takes a name of the field's coordinates "
                    f"({', '.join(RESERVED_NAMES)}); rename it",
                    path,
                    line_no,
                )
            seen.add(name)
            groups.append((name, list(range(col, col + n))))
            col += n
        return groups
    bad = [w for w in rest if is_number(w)]
    if bad:
        raise FieldFileError(
            f"the header has the number {bad[0]!r} where a column name was expected; write component "
            "columns ('x y z U_x U_y U_z') or name/length pairs ('x y z U_fluid 3 rho_fluid 1')",
            path,
            line_no,
        )
    try:
        return group_columns(rest)
    except FieldError as exc:
        shown = line.strip() if len(line.strip()) <= 80 else line.strip()[:77] + "..."
        raise FieldFileError(f"{exc} (header {shown!r})", path, line_no) from None


def read_header(path: str | os.PathLike) -> list[tuple[str, int]]:
    """The fields a text file holds, from its header line only: ``[(name, ncomponents), ...]``.

    Examples
    --------
    A file with header ``x y z U_x U_y U_z rho_fluid`` gives
    ``[("U_fluid", 3), ("rho_fluid", 1)]``.
    """
    line, line_no, _ = read_first_line(path)
    return [(name, len(cols)) for name, cols in parse_header(line, path, line_no)]


def _value_names(groups: list[tuple[str, list[int]]]) -> list[str]:
    names: list[str] = []
    for name, cols in groups:
        if len(cols) == 1:
            names.append(name)
        else:
            base = "U" if name == VELOCITY else name
            names.extend(base + s for s in COMPONENT_SUFFIXES)
    return names


# -- reading -------------------------------------------------------------------------


def read_text(
    path: str | os.PathLike,
    *,
    grid: Grid | Literal["infer"],
    interpolate: bool = False,
    regular_mesh: bool = True,
    progress: bool = False,
) -> xr.Dataset:
    """Read a DEM text field file onto a grid.

    Parameters
    ----------
    path : path
        The file (header ``x y z ...``, then one line per point).
    grid : Grid or "infer"
        The grid the points are put into; ``"infer"`` when the points are the
        centres of a regular lattice (their distinct coordinates along each
        axis are evenly spaced and every lattice point is present once).
    interpolate : bool
        ``False`` (exact): each point sets the bin that contains it and every
        bin must receive exactly one point.  ``True``: each bin gets the mean
        of its points, points outside the grid are skipped (with a
        :class:`~flowseq.errors.FlowseqWarning` giving their number) and empty
        bins are filled from their neighbours.
    regular_mesh : bool
        ``False`` for scattered points (e.g. the cell centres of an
        unstructured mesh); implies ``interpolate=True``.
    progress : bool
        Show a progress bar over the bytes read.

    Returns
    -------
    xarray.Dataset
        The field (float64): ``U_fluid (x, y, z, component)`` from ``U_x U_y
        U_z``, every other field under its name; attribute ``source`` is the
        file.

    Raises
    ------
    FieldFileError
        A malformed line (wrong number of columns, a token that is not a
        number, a value that is not finite), and in exact mode a point outside
        the grid, a bin set twice or a bin left empty; the message names the
        file, the line(s), the point and the bin.

    Notes
    -----
    The bin of a point ``p`` is ``floor((p - lo) / spacing)`` per axis, a
    point on the ``hi`` face belonging to the last bin
    (:meth:`Grid.bin_indices`).  In interpolate mode the empty bins are filled
    in passes: each pass sets every empty bin that has at least one of its six
    face neighbours defined before the pass to the mean of those neighbours
    (:func:`flowseq.io._binning.fill_from_neighbours`).
    """
    line, line_no, offset = read_first_line(path)
    groups = parse_header(line, path, line_no)
    value_names = _value_names(groups)
    names = list(COORDINATE_COLUMNS) + value_names
    layout = [(name, cols[0], len(cols)) for name, cols in groups]

    def reader(colmap, progress_=False):
        return RowReader(path, offset=offset, first_line=line_no + 1, colmap=colmap, names=names, progress=progress_)

    full = np.arange(len(names))
    return read_points(
        path,
        reader=lambda prog=False: reader(full, prog),
        coords_reader=lambda prog=False: reader(np.r_[0, 1, 2, np.full(len(value_names), -1)], prog),
        layout=layout,
        grid=grid,
        interpolate=interpolate,
        regular_mesh=regular_mesh,
        progress=progress,
        source_format="text",
    )


def read_points(
    path: str | os.PathLike,
    *,
    reader: Callable[..., Iterable[tuple[np.ndarray, np.ndarray]]],
    coords_reader: Callable[[bool], Iterable[tuple[np.ndarray, np.ndarray]]],
    layout: Sequence[tuple[str, int, int]],
    grid: Grid | Literal["infer"],
    interpolate: bool,
    regular_mesh: bool,
    progress: bool,
    source_format: str,
    units: Mapping[str, str] | None = None,
) -> xr.Dataset:
    """Bin the rows of ``reader()`` (``x y z`` then value columns) into a field (text and CSV)."""
    if not regular_mesh:
        interpolate = True
    inferred = isinstance(grid, str)
    bar = None  # with an inferred grid, one progress bar over both passes (the lattice, then the values)
    try:
        if inferred:
            if grid != "infer":
                raise FlowseqError(f"grid must be a Grid or 'infer', got {grid!r}")
            if not regular_mesh:
                raise FlowseqError(
                    "grid='infer' needs points on a regular lattice; for scattered points (regular_mesh=False) "
                    "give region= and binsize="
                )
            coords, rows = coords_reader(), reader()
            if progress:
                bar = _two_pass_bar(path, (coords, rows))
            collector = _binning.LatticeCollector()
            _binning.run(coords, collector)
            grid = _binning.infer_lattice(collector, path, complete=not interpolate)
        elif not isinstance(grid, Grid):
            raise FlowseqError(f"grid must be a Grid or 'infer', got {type(grid).__name__}")
        else:
            rows = reader(progress)
        if interpolate:
            sink = _binning.MeanBinner(grid, layout, path)
        else:
            sink = _binning.ExactBinner(grid, layout, path, rescan=lambda: iter(reader()))
            if inferred:
                sink = _binning.InferHint(sink)
        arrays = _binning.run(rows, sink)
    finally:
        if bar is not None:
            bar.close()
    attrs = {
        "source": os.fspath(path),
        "source_format": source_format,
        "read_mode": "interpolate" if interpolate else "exact",
    }
    return make_field(grid, arrays, attrs=attrs, units=units)


def _two_pass_bar(path: str | os.PathLike, passes: Sequence[RowReader]):
    """One tqdm bar over the bytes of every pass in ``passes`` (each ticks it as it reads)."""
    from tqdm.auto import tqdm

    total = sum(p.size - p.offset for p in passes)
    bar = tqdm(
        total=total, unit="B", unit_scale=True, desc=f"{os.path.basename(path)} (grid, then values)", leave=False
    )
    for p in passes:
        p.progress = bar.update
    return bar


# -- writing -------------------------------------------------------------------------


def _frame(ds: xr.Dataset) -> xr.Dataset:
    if "time" in ds.dims:
        if ds.sizes["time"] != 1:
            raise FieldError(
                f"the text format holds one frame but the dataset has {ds.sizes['time']} times; "
                "write one with ds.isel(time=i)"
            )
        ds = ds.isel(time=0)
    return ds


def _text_columns(ds: xr.Dataset) -> list[tuple[list[str], np.ndarray]]:
    """(column names, (ncells, k) float64 values) of each variable, in canonical cell order."""
    out = []
    for name, var in ds.data_vars.items():
        name = str(name)
        if not name or any(ch.isspace() for ch in name):
            raise FieldError(f"variable {name!r} cannot be a text column: names must not contain whitespace")
        dims = set(var.dims)
        if dims == {"x", "y", "z"}:
            arr = var.transpose("x", "y", "z").values.reshape(-1, 1)
            cols = [name]
        elif dims == {"x", "y", "z", "component"} and var.sizes["component"] == 3:
            if name == "U":
                raise FieldError("vector 'U' would be written as U_x U_y U_z, which reads back as U_fluid; rename it")
            arr = var.transpose("x", "y", "z", "component").values.reshape(-1, 3)
            base = "U" if name == VELOCITY else name
            cols = [base + s for s in COMPONENT_SUFFIXES]
        else:
            raise FieldError(
                f"variable {name!r} has dimensions {var.dims}; the text format holds scalars on (x, y, z) "
                "and vectors on (x, y, z, component)"
            )
        arr = np.asarray(arr, dtype=np.float64)
        bad = ~np.isfinite(arr)
        if bad.any():
            flat = int(np.flatnonzero(bad.any(axis=1))[0])
            ijk = tuple(int(v) for v in np.unravel_index(flat, tuple(ds.sizes[d] for d in "xyz")))
            raise FieldError(
                f"variable {name!r} is not finite at cell {ijk} ({int(bad.any(axis=1).sum())} cells); "
                "the text format needs finite values"
            )
        out.append((cols, arr))
    if not out:
        raise FieldError("the dataset has no variable to write")
    return out


def _write_rows(fh, points_of, values: list[np.ndarray], ncells: int, fmt: str, ncol: int) -> None:
    for start in range(0, ncells, _WRITE_ROWS):
        stop = min(start + _WRITE_ROWS, ncells)
        block = np.empty((stop - start, ncol))
        block[:, :3] = points_of(start, stop)
        c = 3
        for arr in values:
            block[:, c : c + arr.shape[1]] = arr[start:stop]
            c += arr.shape[1]
        fh.write(((fmt * (stop - start)) % tuple(block.ravel().tolist())).encode("ascii"))


def _points_between(grid: Grid):
    x, y, z = grid.centers()
    nx, ny, nz = grid.shape

    def points_of(start, stop):
        f = np.arange(start, stop)
        return np.stack([x[f // (ny * nz)], y[(f // nz) % ny], z[f % nz]], axis=1)

    return points_of


def write_text(ds: xr.Dataset, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write a field in the DEM text format (header ``x y z ...``, one line per cell).

    Parameters
    ----------
    ds : xarray.Dataset
        A field (one frame).  ``U_fluid`` is written as ``U_x U_y U_z``, any
        other vector ``NAME`` as ``NAME_x NAME_y NAME_z``, scalars under their
        names.
    path : path
        Target; written beside it and renamed into place.
    force : bool
        Overwrite an existing file.

    Notes
    -----
    Lines follow the canonical cell order (x outermost, z innermost); each
    number is written with the shortest digits that read back to the same
    double (``repr``), so reading the file with the same grid gives back the
    identical field.
    """
    ds = _frame(ds)
    grid = field_grid(ds)
    columns = _text_columns(ds)
    header = " ".join(list(COORDINATE_COLUMNS) + [c for cols, _ in columns for c in cols])
    ncol = 3 + sum(arr.shape[1] for _, arr in columns)
    fmt = " ".join(["%r"] * ncol) + "\n"
    with atomic_output(path, force=force) as tmp, open(tmp, "wb") as fh:
        fh.write((header + "\n").encode("ascii"))
        _write_rows(fh, _points_between(grid), [arr for _, arr in columns], grid.ncells, fmt, ncol)
    return Path(path)


def coordinate_decimals(grid: Grid) -> int:
    """Decimals of the coordinates file: at least 6, and 1e-6 of the smallest bin size."""
    h = float(np.min(grid.spacing))
    return max(6, math.ceil(-math.log10(h)) + 6)


def write_coords(grid: Grid, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write the coordinates file of ``grid``: header ``x y z``, one line per bin centre.

    Parameters
    ----------
    grid : Grid
    path : path
        Target; written beside it and renamed into place.
    force : bool
        Overwrite an existing file.

    Notes
    -----
    Lines follow the canonical cell order (x outermost, then y, z innermost).
    Coordinates are written in fixed notation with
    ``max(6, ceil(-log10(h_min)) + 6)`` decimals (``h_min`` the smallest bin
    size), so each printed centre is within ``1e-6 h_min`` of the true centre
    and a field file built from the list reads back in exact mode.  For the
    2 x 2 x 1 grid of ``Block(-1, 1, -1, 1, 0, 1)`` with bin size 1 this is::

        x y z
        -0.500000 -0.500000 0.500000
        -0.500000 0.500000 0.500000
        0.500000 -0.500000 0.500000
        0.500000 0.500000 0.500000
    """
    if not isinstance(grid, Grid):
        raise FlowseqError(f"write_coords needs a Grid, got {type(grid).__name__}")
    p = coordinate_decimals(grid)
    fmt = " ".join([f"%.{p}f"] * 3) + "\n"
    tiny = 0.5 * 10.0**-p
    points = _points_between(grid)

    def points_of(start, stop):
        pts = points(start, stop)
        pts[np.abs(pts) < tiny] = 0.0  # no "-0.000000"
        return pts

    with atomic_output(path, force=force) as tmp, open(tmp, "wb") as fh:
        fh.write(b"x y z\n")
        _write_rows(fh, points_of, [], grid.ncells, fmt, 3)
    return Path(path)
