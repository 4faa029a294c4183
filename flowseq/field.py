"""flowseq's field data model: an ``xarray.Dataset`` on a :class:`~flowseq.grid.Grid`.

A field has dimensions ``x, y, z`` (and ``time`` first for a sequence) whose
coordinates are the cell centres.  ``U_fluid`` is a vector with a trailing
``component = ["x", "y", "z"]`` dimension, ``rho_fluid`` an optional scalar;
any other scalar or vector read from a file is carried along under its name.
The attributes ``grid_lo``, ``grid_hi`` and ``grid_shape`` record the grid
exactly, so that every format round-trips to the identical grid.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr

from .errors import FieldError
from .grid import Grid

__all__ = [
    "VELOCITY",
    "DENSITY",
    "COMPONENTS",
    "make_field",
    "group_columns",
    "check_variable_names",
    "RESERVED_NAMES",
    "field_grid",
    "vector_names",
    "scalar_names",
]

VELOCITY = "U_fluid"
DENSITY = "rho_fluid"
COMPONENTS = ("x", "y", "z")
SPATIAL_DIMS = ("x", "y", "z")

#: long names of the variables flowseq knows
LONG_NAMES = {
    VELOCITY: "fluid velocity",
    DENSITY: "fluid density",
}

#: names the data model takes for itself: a variable cannot have one
RESERVED_NAMES = ("x", "y", "z", "time", "component")

#: the DEM format's component columns of the velocity
_VELOCITY_COLUMNS = ("U_x", "U_y", "U_z")


def group_columns(names: Sequence[str]) -> list[tuple[str, list[int]]]:
    """Group value column names into variables: ``[(name, [column, ...]), ...]``.

    Columns ``NAME_x NAME_y NAME_z`` (consecutive, in that order) form the
    vector ``NAME``; ``U_x U_y U_z`` form the velocity ``U_fluid``.  Every
    other column is a scalar under its own name.
    """
    out: list[tuple[str, list[int]]] = []
    i = 0
    names = list(names)
    while i < len(names):
        n = names[i]
        if n.endswith("_x") and i + 2 < len(names):
            base = n[:-2]
            if names[i + 1] == base + "_y" and names[i + 2] == base + "_z":
                out.append(
                    (VELOCITY if (n, names[i + 1], names[i + 2]) == _VELOCITY_COLUMNS else base, [i, i + 1, i + 2])
                )
                i += 3
                continue
        out.append((n, [i]))
        i += 1
    check_variable_names([(name, [names[c] for c in cols]) for name, cols in out])
    for k, n in enumerate(names):  # e.g. U_x U_y U_z ... U_x: a component given twice
        if n in names[:k]:
            raise FieldError(
                f"column {n!r} appears twice (value columns {names.index(n) + 1} and {k + 1} after x y z); "
                "each component is given once"
            )
    return out


def check_variable_names(variables: Sequence[tuple[str, Sequence[str]]]) -> None:
    """Refuse variable names that collide: with a coordinate or the data model's names, or with each other.

    ``variables`` is ``[(name, [the columns it is read from]), ...]``.

    Raises
    ------
    FieldError
        Naming the clash and the columns (the readers add the file and header line).
    """
    seen: dict[str, Sequence[str]] = {}
    for name, cols in variables:
        where = " ".join(cols)
        if name in RESERVED_NAMES:
            raise FieldError(
                f"column(s) {where!r} would make a variable {name!r}, a name the field's coordinates take "
                f"({', '.join(RESERVED_NAMES)}); rename the column(s)"
            )
        if name in seen:
            raise FieldError(
                f"variable {name!r} appears twice among the columns: from {' '.join(seen[name])!r} and from {where!r}"
            )
        seen[name] = cols


def make_field(
    grid: Grid,
    data: Mapping[str, np.ndarray],
    *,
    time: Sequence[float] | None = None,
    attrs: Mapping | None = None,
    units: Mapping[str, str] | None = None,
) -> xr.Dataset:
    """Build a field dataset on ``grid``.

    Parameters
    ----------
    grid : Grid
    data : mapping of name to array
        Each array shaped ``(nx, ny, nz)`` (scalar) or ``(nx, ny, nz, 3)``
        (vector), with a leading time axis when ``time`` is given.
    time : sequence of float, optional
        Frame times; adds a leading ``time`` dimension.
    attrs : mapping, optional
        Extra dataset attributes (``grid_*`` are always set from ``grid``).
    units : mapping of name to str, optional
        ``units`` attribute of each variable.
    """
    lead: tuple[str, ...] = ("time",) if time is not None else ()
    nlead = len(lead)
    variables = {}
    for name, arr in data.items():
        arr = np.asarray(arr)
        spatial = arr.shape[nlead : nlead + 3]
        if spatial != grid.shape:
            raise FieldError(f"variable {name!r} has spatial shape {spatial}, the grid has {grid.shape}")
        if arr.ndim == nlead + 3:
            dims = lead + SPATIAL_DIMS
        elif arr.ndim == nlead + 4 and arr.shape[-1] == 3:
            dims = lead + SPATIAL_DIMS + ("component",)
        else:
            raise FieldError(
                f"variable {name!r} has shape {arr.shape}; expected {lead + grid.shape} or {lead + grid.shape + (3,)}"
            )
        var_attrs = {}
        if name in LONG_NAMES:
            var_attrs["long_name"] = LONG_NAMES[name]
        if units and name in units and units[name]:
            var_attrs["units"] = units[name]
        variables[name] = xr.Variable(dims, arr, var_attrs)
    x, y, z = grid.centers()
    coords = {
        "x": ("x", x, {"long_name": "cell centre x", "axis": "X"}),
        "y": ("y", y, {"long_name": "cell centre y", "axis": "Y"}),
        "z": ("z", z, {"long_name": "cell centre z", "axis": "Z"}),
    }
    if any(v.ndim and v.dims[-1] == "component" for v in variables.values()):
        coords["component"] = ("component", np.array(COMPONENTS))
    if time is not None:
        coords["time"] = ("time", np.asarray(time, dtype=np.float64), {"long_name": "time", "axis": "T"})
    ds = xr.Dataset(variables, coords=coords)
    if attrs:
        ds.attrs.update({k: v for k, v in attrs.items() if not k.startswith("grid_")})
    ds.attrs.update(grid.to_attrs())
    return ds


def field_grid(ds: xr.Dataset) -> Grid:
    """The grid of a field dataset, checking that it has the dimensions of the model."""
    for dim in SPATIAL_DIMS:
        if dim not in ds.dims:
            raise FieldError(f"dataset has no {dim!r} dimension; a field has dimensions x, y, z (and time)")
    return Grid.from_dataset(ds)


def vector_names(ds: xr.Dataset) -> list[str]:
    """Names of the vector variables (trailing ``component`` dimension)."""
    return [n for n, v in ds.data_vars.items() if v.dims and v.dims[-1] == "component"]


def scalar_names(ds: xr.Dataset) -> list[str]:
    """Names of the scalar variables."""
    return [n for n, v in ds.data_vars.items() if not (v.dims and v.dims[-1] == "component")]
