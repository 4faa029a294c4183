"""What a flowseq NetCDF/HDF5 field file looks like, and the check of a file's header against it.

On disk a field is: dimensions ``x``, ``y``, ``z`` (``time`` first for a
sequence, ``component`` of length 3 last for a vector); coordinate variables
``x``, ``y``, ``z`` (cell centres), ``time``, ``component``; one variable per
field; the root attributes ``grid_lo``, ``grid_hi`` (float64) and
``grid_shape`` (int64) that record the grid bit for bit.  A variable with a
``time`` dimension is chunked one frame per chunk, a steady one is stored
contiguously, so a frame is always one contiguous read.

This module holds that layout (:data:`COORDINATE_NAMES`,
:data:`CANONICAL_DIMS`), what a format module reads from a file before any
field data (:class:`Header`), the attribute types both formats store
exactly (:func:`clean_attrs`), and :func:`interpret_header`, which turns a
header into the grid, times and variable layouts of SPEC §2, so that both
formats accept and refuse the same files.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import FieldError, FieldFileError, FlowseqWarning, GridError
from ..field import SPATIAL_DIMS
from ..grid import Grid

__all__ = [
    "COORDINATE_NAMES",
    "CANONICAL_DIMS",
    "STORAGE_DTYPES",
    "VariableInfo",
    "VarLayout",
    "Header",
    "clean_attrs",
    "interpret_header",
    "check_attributes",
    "number_attr",
    "CF_CONVENTIONS",
    "LENGTH_UNITS",
    "TIME_UNITS",
    "TIME_REFERENCE",
    "plain_time_unit",
    "cf_time_units",
    "cf_coordinate_attrs",
    "cf_time_attrs",
    "cf_global_attrs",
    "velocity_units",
    "strip_cf_defaults",
]

#: names reserved for the coordinates of a field file
COORDINATE_NAMES = ("time", "x", "y", "z", "component")

#: canonical order of the dimensions of a field variable
CANONICAL_DIMS = ("time", "x", "y", "z", "component")

#: storage types a writer accepts
STORAGE_DTYPES = ("float32", "float64")

#: the root attributes that record the grid
GRID_ATTRS = ("grid_lo", "grid_hi", "grid_shape")

#: relative tolerance (of the spacing) between stored coordinates and the grid's centres
_COORD_RTOL = 1e-6


class VariableInfo(NamedTuple):
    """What a file holds under one variable name."""

    ncomp: int
    """1 for a scalar, 3 for a vector."""
    dtype: np.dtype
    """The type :meth:`FrameSource.read_frame` returns (the stored float type)."""
    units: str | None
    """The ``units`` attribute, if any."""


@dataclass
class VarLayout:
    """How one field variable is stored: its dimensions in file order, components, read type."""

    name: str
    file_dims: tuple[str, ...]
    ncomp: int
    dtype: np.dtype
    attrs: dict
    has_time: bool


@dataclass
class Header:
    """What a format module reads from a file before any field data."""

    dims: dict[str, int]
    coords: dict[str, np.ndarray]
    coord_attrs: dict[str, dict]
    attrs: dict
    #: name -> (dimension names in file order, or None where unknown; dtype; attrs; shape)
    variables: dict[str, tuple[tuple[str | None, ...], np.dtype, dict, tuple[int, ...]]] = field(default_factory=dict)


# -- CF conventions -----------------------------------------------------------

#: the CF version every NetCDF file flowseq writes follows
CF_CONVENTIONS = "CF-1.8"
#: default units of lengths (x, y, z, radii) and times: SI
LENGTH_UNITS = "m"
TIME_UNITS = "s"
#: the reference CF needs in a time's units: a simulation's times count from this
#: instant ("seconds since 1970-01-01 00:00:00"); flowseq's readers give the raw
#: numbers (float seconds), plain xarray decodes them as dates from 1970
TIME_REFERENCE = "1970-01-01 00:00:00"
#: time unit names in CF (udunits) words
_TIME_WORDS = {"s": "seconds", "sec": "seconds", "second": "seconds", "seconds": "seconds",
               "ms": "milliseconds", "milliseconds": "milliseconds", "min": "minutes", "minutes": "minutes",
               "h": "hours", "hours": "hours", "d": "days", "days": "days"}  # fmt: skip


def cf_time_units(units: str | None = TIME_UNITS) -> str:
    """CF time units with a reference: ``"s"`` -> ``"seconds since 1970-01-01 00:00:00"``; kept if it has one."""
    u = (units or TIME_UNITS).strip()
    if " since " in u:
        return u
    word = _TIME_WORDS.get(u.lower())
    if word is None:
        raise FieldError(f"time units {u!r}: use one of {', '.join(sorted(set(_TIME_WORDS)))}")
    return f"{word} since {TIME_REFERENCE}"


#: short names of CF time words, for labels and messages
_TIME_SHORT = {"seconds": "s", "milliseconds": "ms", "minutes": "min", "hours": "h", "days": "d"}


def plain_time_unit(units: str | None) -> str:
    """The unit alone, for labels: ``"seconds since 1970-01-01 00:00:00"`` -> ``"s"`` (the inverse of :func:`cf_time_units`)."""
    word = str(units or TIME_UNITS).split(" since ")[0].strip()
    return _TIME_SHORT.get(word.lower(), word)


def cf_coordinate_attrs(axis: str, length_units: str = LENGTH_UNITS) -> dict:
    """Attributes of the cell-centre coordinate ``axis`` (``"x"``, ``"y"``, ``"z"``): units, and ``positive`` on z.

    ``standard_name`` ``projection_{x,y}_coordinate`` says they are Cartesian
    (not longitude/latitude); ``z`` is a height, positive up.
    """
    attrs = {"long_name": f"cell centre {axis}", "units": length_units, "axis": axis.upper()}
    if axis == "z":
        attrs["positive"] = "up"
    else:
        attrs["standard_name"] = f"projection_{axis}_coordinate"
    return attrs


def cf_time_attrs(time_units: str | None = TIME_UNITS, given: Mapping | None = None) -> dict:
    """Attributes of a ``time`` coordinate: ``given`` ones, with CF units (a reference) and ``standard_name``."""
    attrs = {"standard_name": "time", "long_name": "time", "axis": "T", "calendar": "standard", **dict(given or {})}
    attrs["units"] = cf_time_units(attrs.get("units", time_units))
    return attrs


def cf_global_attrs(attrs: Mapping | None, title: str) -> dict:
    """Root attributes: ``attrs`` with ``Conventions``, and a ``title`` and ``history`` unless given."""
    from .. import __name__ as package

    out = dict(attrs or {})
    out["Conventions"] = CF_CONVENTIONS
    out.setdefault("title", title)
    out.setdefault("history", f"written by {package}")
    return out


#: the root attributes a writer adds by default (value, or None for any) and a reader leaves out again
_DEFAULT_GLOBALS = {"Conventions": CF_CONVENTIONS, "title": None, "history": "written by flowseq"}
_DEFAULT_TITLES = ("flowseq field", "flowseq field sequence")


def strip_cf_defaults(attrs: Mapping, variable: str | None = None) -> dict:
    """``attrs`` without the CF decorations a flowseq writer added by default.

    So that a field read back is the field written: the root ``Conventions``
    and default ``title``/``history``; a variable's ``long_name`` that is
    just its name; the time's default CF ``units``, ``calendar`` and
    ``standard_name`` (``variable="time"``).
    """
    from ..field import LONG_NAMES

    out = dict(attrs)
    if variable == "time":
        for key, value in (("standard_name", "time"), ("calendar", "standard"), ("units", cf_time_units())):
            if out.get(key) == value:
                del out[key]
        return out
    if variable is not None:
        if out.get("long_name") == variable and variable not in LONG_NAMES:
            del out["long_name"]
        return out
    for key, value in _DEFAULT_GLOBALS.items():
        if key in out and (out[key] == value or (key == "title" and out[key] in _DEFAULT_TITLES)):
            del out[key]
    return out


def velocity_units(length_units: str = LENGTH_UNITS, time_units: str = TIME_UNITS) -> str:
    """The units of a velocity in a system of ``length_units`` and ``time_units`` (``"m s-1"``)."""
    return f"{length_units} {time_units}-1"


# -- attributes ---------------------------------------------------------------


def clean_attrs(attrs: Mapping | None, where: str) -> dict:
    """Attributes in a form both NetCDF and HDF5 store exactly.

    Strings, numbers and 1-D arrays of numbers are kept (numbers as int64 or
    float64), lists of strings become lists of ``str``, booleans become
    ``0``/``1``.  Anything else is an error that names the attribute.
    """
    out: dict = {}
    for key, value in (attrs or {}).items():
        if not isinstance(key, str) or not key or key.startswith("_") or "/" in key:
            raise FieldError(
                f"{where}: attribute name {key!r} cannot be stored; use a non-empty string "
                "that does not start with '_' or contain '/'"
            )
        if isinstance(value, str):
            out[key] = value
            continue
        if isinstance(value, (bool, np.bool_)):
            out[key] = np.int8(int(value))
            continue
        if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value):
            out[key] = [str(v) for v in value]
            continue
        arr = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray, np.generic, int, float)) else None
        if arr is not None and arr.dtype.kind == "b":
            arr = arr.astype(np.int8)
        if arr is None or arr.dtype.kind not in "iuf" or arr.ndim > 1 or (arr.ndim == 1 and arr.size == 0):
            raise FieldError(
                f"{where}: attribute {key!r} = {value!r} cannot be stored in NetCDF/HDF5; "
                "use a string, a number or a 1-D list of numbers"
            )
        if arr.dtype.kind in "iu":
            arr = arr.astype(np.int64)
        elif arr.dtype != np.float32:
            arr = arr.astype(np.float64)
        out[key] = arr[()] if arr.ndim == 0 else arr
    return out


def number_attr(path, key: str, value, *, where: str = "", size: int | None = None, positive: bool = False):
    """An attribute flowseq reads as numbers, checked: finite floats (one, or ``size``); the value.

    Raises
    ------
    FieldFileError
        Naming ``path`` and the attribute (``where`` names its variable).
    """
    owner = f" of variable {where!r}" if where else ""
    value = value.item() if isinstance(value, np.generic) else value
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FieldFileError(f"attribute {key!r}{owner} = {value!r} is not a number", path) from None
    want = 1 if size is None else size
    if arr.size != want:
        raise FieldFileError(f"attribute {key!r}{owner} = {value!r} must hold {want} number(s), not {arr.size}", path)
    if not np.isfinite(arr).all() or (positive and not (arr > 0).all()):
        need = "finite numbers > 0" if positive else "finite numbers"
        raise FieldFileError(f"attribute {key!r}{owner} = {value!r} must be {need}", path)
    return float(arr[0]) if size is None else arr


def check_attributes(path, header: Header) -> None:
    """Every attribute flowseq reads from a file, checked; a bad one is a FieldFileError naming it."""
    attrs = header.attrs
    if "period" in attrs:
        number_attr(path, "period", attrs["period"], positive=True)
    for key in GRID_ATTRS:
        if key in attrs:
            number_attr(path, key, attrs[key], size=3, positive=key == "grid_shape")
    for name, (_, _, vattrs, _) in header.variables.items():
        units = vattrs.get("units")
        if units is not None and not isinstance(units, str):
            raise FieldFileError(f"attribute 'units' of variable {name!r} = {units!r} is not a string", path)


# -- header -> data model -----------------------------------------------------


def _infer_dims(shape: tuple[int, ...], dims: dict[str, int], nt: int | None) -> tuple[str, ...] | None:
    """Dimension names of an array without dimension scales, from its shape (canonical order)."""
    spatial = tuple(dims.get(d, -1) for d in SPATIAL_DIMS)
    candidates = []
    if nt is not None:
        candidates += [
            (("time",) + SPATIAL_DIMS + ("component",), (nt,) + spatial + (3,)),
            (("time",) + SPATIAL_DIMS, (nt,) + spatial),
        ]
    candidates += [(SPATIAL_DIMS + ("component",), spatial + (3,)), (SPATIAL_DIMS, spatial)]
    for names, shp in candidates:
        if tuple(shape) == shp:
            return names
    return None


def interpret_header(
    path: str | os.PathLike, header: Header, fmt: str
) -> tuple[Grid, np.ndarray | None, dict[str, VarLayout], dict, dict]:
    """Check a file's header against the data model.

    Parameters
    ----------
    path : path
        The file, for messages.
    header : Header
        What the format module read.
    fmt : str
        The format's name for messages (``"NetCDF"``, ``"HDF5"``).

    Returns
    -------
    (grid, times, layouts, attrs, time_attrs)
        The file's :class:`Grid`; its frame times (float64) or None for a
        steady file; ``name -> VarLayout`` of the field variables; the
        global attributes without ``grid_*``; the time coordinate's attributes.

    Raises
    ------
    FieldFileError
        Naming ``path``, for a file that is not a flowseq field or whose grid
        attributes disagree with its coordinates.
    """
    check_attributes(path, header)
    dims = header.dims
    missing = [d for d in SPATIAL_DIMS if d not in dims]
    if missing:
        found = ", ".join(dims) or "none"
        raise FieldFileError(
            f"not a flowseq field: no {', '.join(missing)} dimension(s) (dimensions found: {found}); "
            f"a field {fmt} file has dimensions x, y, z (and time); write one with flowseq.write_field",
            path,
        )
    if "component" in dims and dims["component"] != 3:
        raise FieldFileError(
            f"dimension 'component' has length {dims['component']}; a vector field has 3 components (x, y, z)", path
        )
    grid = _header_grid(path, header)
    times, time_attrs = _header_times(path, header)
    layouts = _header_layouts(path, header, None if times is None else times.size)
    attrs = strip_cf_defaults({k: v for k, v in header.attrs.items() if not k.startswith("grid_")})
    return grid, times, layouts, attrs, time_attrs


def _header_grid(path, header: Header) -> Grid:
    """The grid: from the ``grid_*`` attributes if all three are there, else from the centre coordinates."""
    dims = header.dims
    gkeys = [k for k in GRID_ATTRS if k in header.attrs]
    if gkeys and len(gkeys) < 3:
        absent = [k for k in GRID_ATTRS if k not in gkeys]
        raise FieldFileError(
            f"inconsistent grid attributes: has {', '.join(gkeys)} but not {', '.join(absent)}; "
            "write the file with flowseq.write_field or remove the partial grid attributes",
            path,
        )
    if not gkeys:
        absent = [ax for ax in SPATIAL_DIMS if ax not in header.coords]
        if absent:
            raise FieldFileError(
                f"not a flowseq field: no grid attributes (grid_lo, grid_hi, grid_shape) and no "
                f"{', '.join(absent)} coordinate variable(s) to infer the grid from",
                path,
            )
        try:
            return Grid.from_centers(header.coords["x"], header.coords["y"], header.coords["z"])
        except (FieldError, GridError) as exc:
            raise FieldFileError(f"cannot infer the grid from the coordinates: {exc}", path) from None
    try:
        grid = Grid(
            header.attrs["grid_lo"],
            header.attrs["grid_hi"],
            np.asarray(header.attrs["grid_shape"]).reshape(-1).tolist(),
        )
    except GridError as exc:
        raise FieldFileError(f"inconsistent grid attributes: {exc}", path) from None
    for k, ax in enumerate(SPATIAL_DIMS):
        if dims[ax] != grid.shape[k]:
            raise FieldFileError(
                f"inconsistent grid attributes: grid_shape says {grid.shape[k]} cells along {ax} "
                f"but dimension {ax} has length {dims[ax]}",
                path,
            )
    centres = grid.centers()
    h = grid.spacing
    for k, ax in enumerate(SPATIAL_DIMS):
        if ax in header.coords:
            c = header.coords[ax]
            if c.shape != centres[k].shape or not np.all(np.abs(c - centres[k]) <= _COORD_RTOL * h[k]):
                worst = int(np.argmax(np.abs(c - centres[k]))) if c.shape == centres[k].shape else 0
                raise FieldFileError(
                    f"inconsistent grid attributes: coordinate {ax}[{worst}] = {c[worst]:.9g} but the grid "
                    f"(grid_lo/grid_hi/grid_shape) puts that cell centre at {centres[k][worst]:.9g}",
                    path,
                )
    return grid


def _header_times(path, header: Header) -> tuple[np.ndarray | None, dict]:
    """The frame times (finite, strictly increasing) and the time coordinate's attributes."""
    if "time" not in header.dims:
        return None, {}
    if "time" not in header.coords:
        raise FieldFileError("the file has a time dimension but no time coordinate variable", path)
    times = np.asarray(header.coords["time"], dtype=np.float64)
    if times.size == 0:
        raise FieldFileError("the file has a time dimension with no frames in it", path)
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        raise FieldFileError(f"time of frame {bad[0]} is {times[bad[0]]}; frame times must be finite", path)
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise FieldFileError(
            f"frame times must be strictly increasing: frame {k} has time {times[k]:.9g} and "
            f"frame {k + 1} has time {times[k + 1]:.9g}",
            path,
        )
    return times, strip_cf_defaults(dict(header.coord_attrs.get("time", {})), "time")


def _header_layouts(path, header: Header, nt: int | None) -> dict[str, VarLayout]:
    """The field variables of a header (others are skipped with a warning)."""
    dims = header.dims
    layouts: dict[str, VarLayout] = {}
    skipped = []
    for name, (vdims, dtype, vattrs, shape) in header.variables.items():
        if name in COORDINATE_NAMES or len(shape) == 0:
            continue  # coordinates, and 0-d metadata variables (e.g. a CRS)
        if any(d is None for d in vdims):
            inferred = _infer_dims(shape, dims, nt)
            if inferred is None:
                skipped.append(f"{name}{tuple(shape)}")
                continue
            vdims = inferred
        for d, n in zip(vdims, shape):
            if d in dims and dims[d] != n:
                raise FieldFileError(
                    f"variable {name!r} has length {n} along {d} but the {d} dimension has length {dims[d]}", path
                )
        dset = set(vdims)
        if len(dset) != len(vdims) or not set(SPATIAL_DIMS) <= dset or not dset <= set(CANONICAL_DIMS):
            skipped.append(f"{name}{tuple(vdims)}")
            continue
        if np.dtype(dtype).kind not in "iuf":
            skipped.append(f"{name} ({np.dtype(dtype)})")
            continue
        rdtype = np.dtype(dtype) if np.dtype(dtype).kind == "f" else np.dtype(np.float64)
        layouts[name] = VarLayout(
            name=name,
            file_dims=tuple(vdims),
            ncomp=3 if "component" in dset else 1,
            dtype=rdtype,
            attrs=strip_cf_defaults(dict(vattrs), name),
            has_time="time" in dset,
        )
    if skipped:
        warnings.warn(
            f"{path}: skipped variable(s) that are not fields on the grid: {', '.join(skipped)}",
            FlowseqWarning,
            stacklevel=5,
        )
    if not layouts:
        raise FieldFileError(
            "not a flowseq field: no variable has dimensions (x, y, z) or (x, y, z, component) "
            f"(variables found: {', '.join(header.variables) or 'none'})",
            path,
        )
    return layouts
