"""Missing values in binary field files: cells masked by ``_FillValue``, ``missing_value`` or a valid range.

A format module's ``_read_raw`` returns a ``numpy.ma.MaskedArray`` where
cells are missing (netCDF4 masks them itself; :func:`mask_missing` does it
for h5py from the same attributes).  :func:`resolve_missing` then applies the
reader's policy (:data:`MissingPolicy`): ``"error"`` (default) refuses the
block with a :class:`~flowseq.errors.FieldFileError` naming how many cells are
missing and the first one; ``"fill"`` sets them from their face neighbours,
as interpolate mode fills empty bins (:func:`flowseq.io._binning.fill_from_neighbours`).
A fill number is never taken as data.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np

from ..errors import FieldFileError

__all__ = ["MissingPolicy", "MISSING_ATTRS", "missing_markers", "mask_missing", "resolve_missing"]

#: what a reader does with missing cells
MissingPolicy = Literal["error", "fill"]

#: the attributes that mark cells as missing (CF conventions)
MISSING_ATTRS = ("_FillValue", "missing_value", "valid_min", "valid_max", "valid_range")


def missing_markers(attrs: Mapping, where: str) -> dict[str, np.ndarray] | None:
    """The missing-value attributes of a variable, as 1-D float arrays (None when it has none).

    Raises
    ------
    FieldFileError
        An attribute that is not a number (``where`` names the file and variable).
    """
    found = {}
    for key in MISSING_ATTRS:
        if key not in attrs:
            continue
        try:
            value = np.asarray(attrs[key], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise FieldFileError(f"attribute {key} = {attrs[key]!r} is not a number", where) from None
        if value.size == 0 or (key == "valid_range" and value.size != 2):
            raise FieldFileError(f"attribute {key} = {attrs[key]!r} has {value.size} value(s)", where)
        found[key] = value
    return found or None


def mask_missing(raw: np.ndarray, markers: Mapping[str, np.ndarray] | None) -> np.ndarray:
    """``raw`` (stored values, before unpacking) masked where ``markers`` say a cell is missing."""
    if not markers:
        return raw
    values = np.asarray(raw)
    mask = np.zeros(values.shape, dtype=bool)
    for key in ("_FillValue", "missing_value"):
        for v in markers.get(key, ()):
            mask |= np.isnan(values) if np.isnan(v) else values == np.asarray(v).astype(values.dtype)
    lo = markers.get("valid_range", markers.get("valid_min", [None]))[0]
    hi = markers["valid_range"][1] if "valid_range" in markers else markers.get("valid_max", [None])[0]
    with np.errstate(invalid="ignore"):
        if lo is not None:
            mask |= values < lo
        if hi is not None:
            mask |= values > hi
    return np.ma.masked_array(values, mask) if mask.any() else raw


def resolve_missing(
    arr: np.ndarray, mask: np.ndarray, policy: MissingPolicy, *, path, name: str, frames, starts, grid
) -> None:
    """Refuse or fill (in place) the missing cells of a block read; ``arr`` and ``mask`` in canonical order.

    Parameters
    ----------
    arr, mask : ndarray
        The block, shaped ``(nframes, nx, ny, nz[, 3])`` (frames first, every
        spatial axis present), and where it is missing.
    policy : "error" or "fill"
    path, name : for the message
    frames : list of (index, time or None)
        The frames of the block, for the message.
    starts : 3 ints
        File indices of the block's first cell.
    grid : Grid
        The file's grid (for the first missing cell's centre).
    """
    shape = arr.shape[1:4]
    cells = mask.reshape(mask.shape[:4] + (-1,)).any(axis=-1)  # a cell with any component missing
    if policy == "error":
        # a NaN marked missing (xarray writes _FillValue = NaN) is left to the value check, which names it
        cells &= np.isfinite(arr).reshape(cells.shape + (-1,)).all(axis=-1)
        if not cells.any():
            return
        k, i, j, m = (int(v) for v in np.argwhere(cells)[0])
        cell = (i + starts[0], j + starts[1], m + starts[2])
        centre = grid.cell_center(np.ravel_multi_index(cell, grid.shape))
        index, time = frames[k]
        frame = "" if time is None else f", frame {index} (time {time:.9g})"
        total = int(cells.sum())
        raise FieldFileError(
            f"variable {name!r}{frame} has {total} missing cell(s) (_FillValue, missing_value or outside "
            f"valid_range), the first at cell {cell} centred at {tuple(round(float(c), 9) for c in centre)}; "
            "missing values are not data: pass missing='fill' to fill them from their neighbours",
            path,
        )
    from ._binning import fill_from_neighbours

    for k in range(arr.shape[0]):
        defined = ~cells[k].reshape(-1)
        if not defined.any():
            index, time = frames[k]
            frame = "" if time is None else f" in frame {index} (time {time:.9g})"
            raise FieldFileError(f"variable {name!r}: every cell read{frame} is missing; nothing to fill from", path)
        values = arr[k].reshape(int(np.prod(shape)), -1)
        fill_from_neighbours(values, defined, shape)
