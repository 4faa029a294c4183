"""Generic CSV field exports (ParaView, Fluent, ...) read with a column mapping.

A CSV export is a header line of (possibly quoted) column names, then one line
of comma-separated numbers per point.  ``columns`` says which column holds the
coordinates ``x``, ``y``, ``z`` and each field, by flowseq name::

    {"x": "Points:0", "y": "Points:1", "z": "Points:2",
     "U_x": "U:0", "U_y": "U:1", "U_z": "U:2", "rho_fluid": "rho"}

Component names ``NAME_x NAME_y NAME_z`` make the vector ``NAME`` (``U_x U_y
U_z`` the velocity ``U_fluid``), as in the text format.  Presets cover the
common exports so that no mapping is needed:

=============  =======================================  ==========================================
preset         coordinates                              velocity (density, if present)
=============  =======================================  ==========================================
``paraview``   ``Points:0 Points:1 Points:2`` (or       ``U:0 U:1 U:2`` (or ``U_0``...),
               ``Points_0``...)                          ``rho``
``fluent``     ``x-coordinate y-coordinate z-coordinate``  ``x-velocity y-velocity z-velocity``,
                                                          ``density``
=============  =======================================  ==========================================

``columns=None`` detects the columns from the header with every preset's names
(and plain ``x y z U_x U_y U_z rho_fluid``).  Columns that are not mapped are
ignored (map them to carry them, e.g. ``{"p": "p"}``); their cells need not be
numbers.

Points then go into the grid exactly as in the text format
(:func:`flowseq.io.text.read_text`): same exact and interpolate modes, same
errors, same bounded memory.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from typing import Literal

import xarray as xr

from ..errors import FieldError, FieldFileError, FlowseqError
from ..field import check_variable_names
from ..grid import Grid
from ._parse import RowReader, read_first_line
from .text import COMPONENT_SUFFIXES, read_points

__all__ = ["read_csv", "read_csv_header", "resolve_columns", "PRESETS"]

#: the candidate header names of each flowseq column, per preset (first found wins)
PRESETS: dict[str, dict[str, tuple[str, ...]]] = {
    "paraview": {
        "x": ("Points:0", "Points_0"),
        "y": ("Points:1", "Points_1"),
        "z": ("Points:2", "Points_2"),
        "U_x": ("U:0", "U_0"),
        "U_y": ("U:1", "U_1"),
        "U_z": ("U:2", "U_2"),
        "rho_fluid": ("rho", "rho_fluid"),
    },
    "fluent": {
        "x": ("x-coordinate",),
        "y": ("y-coordinate",),
        "z": ("z-coordinate",),
        "U_x": ("x-velocity",),
        "U_y": ("y-velocity",),
        "U_z": ("z-velocity",),
        "rho_fluid": ("density",),
    },
    "plain": {
        "x": ("x", "X"),
        "y": ("y", "Y"),
        "z": ("z", "Z"),
        "U_x": ("U_x", "Ux", "u"),
        "U_y": ("U_y", "Uy", "v"),
        "U_z": ("U_z", "Uz", "w"),
        "rho_fluid": ("rho_fluid", "rho", "density"),
    },
}
#: columns a preset may leave out
_OPTIONAL = ("rho_fluid",)
_COORDS = ("x", "y", "z")


def read_csv_header(path: str | os.PathLike, delimiter: str = ",") -> tuple[list[str], int, int]:
    """Column names of a CSV file (quotes and surrounding spaces removed), its line number and data offset."""
    line, line_no, offset = read_first_line(path)
    names = [n.strip() for n in next(csv.reader([line], delimiter=delimiter, skipinitialspace=True))]
    if len(names) > 1 and names[-1] == "":
        names = names[:-1]  # a trailing separator
    if len(names) < 4:
        raise FieldFileError(
            f"the header {line.strip()!r} has {len(names)} column(s); a CSV field needs at least x, y, z and "
            f"one value, separated by {delimiter!r}",
            path,
            line_no,
        )
    return names, line_no, offset


def _available(names: list[str]) -> str:
    return ", ".join(repr(n) for n in names)


def _from_preset(names: list[str], candidates: dict[str, tuple[str, ...]]) -> dict[str, str] | None:
    found = {}
    for key, cands in candidates.items():
        hit = next((c for c in cands if c in names), None)
        if hit is None:
            if key in _OPTIONAL:
                continue
            return None
        found[key] = hit
    return found


def _expand_vectors(mapping: Mapping[str, str], names: list[str]) -> dict[str, str]:
    """``{"U_fluid": "U"}`` -> ``U_x U_y U_z`` mapped to ``U:0 U:1 U:2`` (or ``U_0``, ``U_x``...)."""
    out: dict[str, str] = {}
    for key, col in mapping.items():
        if not isinstance(key, str) or not isinstance(col, str):
            raise FlowseqError(f"columns must map flowseq names to CSV header names (strings), got {key!r}: {col!r}")
        if col in names or key in _COORDS or key.endswith(COMPONENT_SUFFIXES):
            out[key] = col
            continue
        base = "U" if key == "U_fluid" else key
        trials = (
            [f"{col}:{i}" for i in "012"],
            [f"{col}_{i}" for i in "012"],
            [f"{col}_{c}" for c in "xyz"],
            [f"{col}{c}" for c in "xyz"],
            [f"{col}_{c}" for c in "XYZ"],
            [f"{col}{c}" for c in "XYZ"],
        )
        for trial in trials:
            if all(t in names for t in trial):
                for suffix, t in zip(COMPONENT_SUFFIXES, trial):
                    out[base + suffix] = t
                break
        else:
            out[key] = col  # reported as missing below
    return out


def resolve_columns(
    names: list[str],
    columns: Mapping[str, str] | Literal["paraview", "fluent", "auto"] | None,
    path: str | os.PathLike | None = None,
    line_no: int | None = None,
) -> dict[str, str]:
    """The mapping ``{flowseq name: header name}`` to use for a header.

    ``columns`` is an explicit mapping, a preset name, or ``None``/"auto" to
    detect the columns.  A mapped column missing from the header is an error
    that lists the available headers.
    """
    if columns is None or columns == "auto":
        for cands in PRESETS.values():
            found = _from_preset(names, cands)
            if found is not None:
                return found
        raise FieldFileError(
            "cannot tell which columns hold the coordinates and the velocity; the header has "
            f"{_available(names)}; pass columns={{'x': ..., 'y': ..., 'z': ..., 'U_x': ..., 'U_y': ..., 'U_z': ...}} "
            "or a preset (columns='paraview' or 'fluent')",
            path,
            line_no,
        )
    if isinstance(columns, str):
        if columns not in PRESETS:
            raise FlowseqError(
                f"unknown CSV preset {columns!r}; choose one of {', '.join(repr(k) for k in PRESETS)}, 'auto', or a mapping"
            )
        found = _from_preset(names, PRESETS[columns])
        if found is None:
            need = [k for k, c in PRESETS[columns].items() if k not in _OPTIONAL and not any(n in names for n in c)]
            want = ", ".join(f"{k} ({' or '.join(repr(c) for c in PRESETS[columns][k])})" for k in need)
            raise FieldFileError(
                f"the {columns} preset finds no column for {want}; the header has {_available(names)}; "
                "pass an explicit columns= mapping",
                path,
                line_no,
            )
        return found
    if not isinstance(columns, Mapping):
        raise FlowseqError(f"columns must be a mapping, a preset name or None, got {type(columns).__name__}")
    mapping = _expand_vectors(columns, names)
    missing_coords = [c for c in _COORDS if c not in mapping]
    if missing_coords:
        raise FlowseqError(
            f"columns must map {', '.join(repr(c) for c in missing_coords)} to the coordinate columns "
            f"(the header has {_available(names)})"
        )
    if len(mapping) == 3:
        raise FlowseqError(
            "columns maps only the coordinates; map at least one field, e.g. 'U_x': ..., 'U_y': ..., 'U_z': ..."
        )
    missing = [(k, v) for k, v in mapping.items() if v not in names]
    if missing:
        k, v = missing[0]
        raise FieldFileError(
            f"column {v!r} (for {k}) is not in the header; available columns: {_available(names)}", path, line_no
        )
    return mapping


def _layout(mapping: dict[str, str]) -> tuple[list[str], list[tuple[str, int, int]]]:
    """Value keys in column order (vector components together) and the variable layout."""
    keys: list[str] = []
    for key in mapping:
        if key in _COORDS or key in keys:
            continue
        if key.endswith(COMPONENT_SUFFIXES):
            base = key[:-2]
            comps = [base + s for s in COMPONENT_SUFFIXES]
            have = [c for c in comps if c in mapping]
            if len(have) != 3:
                lacking = [c for c in comps if c not in mapping]
                raise FlowseqError(
                    f"columns maps {', '.join(have)} but not {', '.join(lacking)}; a vector needs all three"
                )
            keys.extend(comps)
        else:
            keys.append(key)
    layout = []
    i = 0
    while i < len(keys):
        key = keys[i]
        if key.endswith("_x") and i + 2 < len(keys) and keys[i + 1] == key[:-2] + "_y":
            base = key[:-2]
            layout.append(("U_fluid" if base == "U" else base, i, 3))
            i += 3
        else:
            layout.append((key, i, 1))
            i += 1
    names = [v for v, _, _ in layout]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise FlowseqError(f"columns maps the field {sorted(dup)[0]!r} twice")
    return keys, layout


def read_csv(
    path: str | os.PathLike,
    *,
    columns: Mapping[str, str] | Literal["paraview", "fluent", "auto"] | None = None,
    grid: Grid | Literal["infer"],
    interpolate: bool = False,
    regular_mesh: bool = True,
    progress: bool = False,
    delimiter: str = ",",
) -> xr.Dataset:
    """Read a CSV export (ParaView, Fluent, ...) onto a grid.

    Parameters
    ----------
    path : path
        Header line of column names (quoted or not), then one line of
        numbers per point.
    columns : mapping, "paraview", "fluent", "auto" or None
        ``{flowseq name: header name}``: ``x``, ``y``, ``z`` and the fields
        (``U_x U_y U_z`` -> ``U_fluid``, ``rho_fluid``, any other scalar or
        ``NAME_x NAME_y NAME_z`` vector; ``{"U_fluid": "U"}`` finds
        ``U:0 U:1 U:2``).  A preset name, or ``None``/``"auto"`` to detect the
        columns from the header.  Unmapped columns are ignored.
    grid, interpolate, regular_mesh, progress
        As for :func:`flowseq.io.text.read_text`.
    delimiter : str
        The separator (default ``","``); spaces around it are ignored and
        one trailing separator per line is allowed.

    Returns
    -------
    xarray.Dataset
        The field (float64), attribute ``source`` the file and
        ``csv_columns`` the mapping used.

    Raises
    ------
    FieldFileError
        A mapped column missing from the header (the message lists the
        available ones), a malformed line, and the binning errors of the text
        format.
    """
    if not isinstance(delimiter, str) or len(delimiter) != 1 or delimiter in "\n\r\"'" or delimiter.isalnum():
        raise FlowseqError(f"delimiter must be one separator character such as ',' or ';', got {delimiter!r}")
    names, line_no, offset = read_csv_header(path, delimiter)
    mapping = resolve_columns(names, columns, path, line_no)
    used = [mapping[c] for c in _COORDS] + [mapping[k] for k in _layout(mapping)[0]]
    dup = [n for n in set(used) if names.count(n) > 1]
    if dup:
        raise FieldFileError(f"column {dup[0]!r} appears more than once in the header", path, line_no)
    keys, layout = _layout(mapping)
    try:
        check_variable_names([(name, [name]) for name, *_ in layout])
    except FieldError as exc:
        raise FieldFileError(f"{exc}; check columns=", path, line_no) from None
    out_col = {mapping[c]: a for a, c in enumerate(_COORDS)}
    for i, k in enumerate(keys):
        out_col[mapping[k]] = 3 + i
    colmap = [out_col.get(n, -1) for n in names]
    coords_only = [c if c is not None and c < 3 else -1 for c in colmap]

    def reader(cm, prog):
        return RowReader(
            path, offset=offset, first_line=line_no + 1, colmap=cm, names=names, delimiter=delimiter, progress=prog
        )

    ds = read_points(
        path,
        reader=lambda prog=False: reader(colmap, prog),
        coords_reader=lambda prog=False: reader(coords_only, prog),
        layout=layout,
        grid=grid,
        interpolate=interpolate,
        regular_mesh=regular_mesh,
        progress=progress,
        source_format="csv",
    )
    ds.attrs["csv_columns"] = ", ".join(f"{k}={v}" for k, v in mapping.items())
    return ds
