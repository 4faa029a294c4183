"""Particle and force files of ``flowseq drag``: :func:`read_particles`, :func:`write_forces`."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import FlowseqError, ParticleInputError
from ._atomic import atomic_output, check_writable, close_netcdf

__all__ = ["read_particles", "write_forces", "check_forces_target", "FORCE_SUFFIXES", "PARTICLE_COLUMNS"]

#: columns of a particle file, in the order :func:`read_particles` returns them
PARTICLE_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "radius")


def _split(line: str, comma: bool) -> list[str]:
    if comma:
        return [t.strip().strip('"').strip("'").strip() for t in line.rstrip("\r\n").split(",")]
    return line.split()


def read_particles(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a particle file: a header naming ``x y z vx vy vz radius``, then one line per particle.

    Parameters
    ----------
    path : path
        Text file, comma- or whitespace-separated (decided by the header
        line); the columns may come in any order, extra columns are ignored,
        blank lines are skipped.

    Returns
    -------
    positions : (N, 3) float64 ndarray
    velocities : (N, 3) float64 ndarray
    radii : (N,) float64 ndarray

    Raises
    ------
    ParticleInputError
        Missing header columns, a line with the wrong number of columns, a
        token that is not a number, a non-finite value or a negative radius;
        the message starts with ``path:line:``.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise ParticleInputError(f"{path}: no such particle file")
    header = None
    header_line = 0
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            if line.strip():
                header, header_line = line, lineno
                break
    if header is None:
        raise ParticleInputError(f"{path}: the file is empty; expected a header line 'x y z vx vy vz radius'")
    comma = "," in header
    names = [t.lower() for t in _split(header, comma)]
    missing = [c for c in PARTICLE_COLUMNS if c not in names]
    if missing:
        raise ParticleInputError(
            f"{path}:{header_line}: the header must name the columns {' '.join(PARTICLE_COLUMNS)} "
            f"(comma or whitespace separated); missing {', '.join(missing)} in {header.strip()!r}"
        )
    cols = [names.index(c) for c in PARTICLE_COLUMNS]
    data = None
    try:
        frame = pd.read_csv(
            path,
            sep="," if comma else r"\s+",
            header=None,
            skiprows=header_line,
            skip_blank_lines=True,
            dtype=np.float64,
            engine="c",
        )
        values = frame.to_numpy(dtype=np.float64)
        if values.shape[1] == len(names):
            data = values[:, cols]
            if not (np.isfinite(values).all() and (data[:, 6] >= 0).all()):
                data = None
    except pd.errors.EmptyDataError:
        data = np.empty((0, len(PARTICLE_COLUMNS)))
    except (ValueError, pd.errors.ParserError):
        data = None
    if data is None:
        _scan_particle_file(path, header_line, names, comma)  # raises with the line
        raise ParticleInputError(f"{path}: could not be read as a particle table")  # pragma: no cover
    return np.ascontiguousarray(data[:, 0:3]), np.ascontiguousarray(data[:, 3:6]), np.ascontiguousarray(data[:, 6])


def _scan_particle_file(path: Path, header_line: int, names: list[str], comma: bool) -> None:
    """Find the first bad line of a particle file and raise an error naming it (error path only)."""
    ncol = len(names)
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            if lineno <= header_line or not line.strip():
                continue
            tokens = _split(line, comma)
            if len(tokens) != ncol:
                raise ParticleInputError(
                    f"{path}:{lineno}: expected {ncol} columns ({' '.join(names)}), got {len(tokens)}"
                )
            for name, tok in zip(names, tokens):
                try:
                    v = float(tok)
                except ValueError:
                    raise ParticleInputError(f"{path}:{lineno}: {tok!r} in column {name} is not a number") from None
                if not math.isfinite(v):
                    raise ParticleInputError(f"{path}:{lineno}: value {tok!r} in column {name} is not finite")
                if name == "radius" and v < 0:
                    raise ParticleInputError(f"{path}:{lineno}: radius {tok} is negative")


def write_forces(
    path: str | os.PathLike,
    positions: ArrayLike,
    forces: ArrayLike | Mapping[str, ArrayLike],
    *,
    force: bool = False,
    time: float | None = None,
    length_units: str = "m",
    force_units: str = "N",
) -> Path:
    """Write particle positions and forces: ``.csv`` or ``.nc`` by suffix.

    Parameters
    ----------
    path : path
        ``.csv``: header ``x,y,z,fx,fy,fz`` (``time,`` first when ``time`` is
        given), full-precision values.  ``.nc``: NetCDF with variables
        ``x, y, z, fx, fy, fz`` over the dimension ``particle`` (and a scalar
        ``time``).
    positions, forces : (N, 3) array_like
        [length], [force].  ``forces`` may also be the dict of
        :meth:`flowseq.FluidForces.compute`: ``"total"`` is then written as
        ``fx, fy, fz`` and every other entry as its own columns
        (``drag_fx, drag_fy, drag_fz``, ``lift_fx``, ..., the torque as
        ``tx, ty, tz``).
    force : bool
        Overwrite an existing file.
    time : float, optional
        The time the forces were computed at [s]; in a NetCDF file it is a
        CF time, ``seconds since 1970-01-01 00:00:00`` (read it back as a
        number with ``xr.open_dataset(path, decode_times=False)``).
    length_units, force_units : str
        ``units`` of the positions and forces in a NetCDF file (default SI:
        ``"m"``, ``"N"``).

    The file is written beside the target and renamed into place (atomic).
    """
    p = check_forces_target(path, force)
    pos = np.asarray(positions, dtype=np.float64)
    terms = dict(forces) if isinstance(forces, Mapping) else {"total": forces}
    if "total" not in terms:
        raise FlowseqError(f"forces given as a dict need a 'total' entry (FluidForces.compute's), got {sorted(terms)}")
    columns = {"x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2]}
    for name in ["total"] + [n for n in terms if n != "total"]:
        f = np.asarray(terms[name], dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3 or f.shape != pos.shape:
            raise FlowseqError(f"positions and forces must both have shape (N, 3), got {pos.shape} and {f.shape}")
        prefix = "t" if name == "torque" else "f" if name == "total" else f"{name}_f"
        for k, axis in enumerate("xyz"):
            columns[prefix + axis] = f[:, k]
    with atomic_output(p, force=force) as tmp:
        if p.suffix.lower() == ".csv":
            import pandas as pd

            table = pd.DataFrame(columns)
            if time is not None:
                table.insert(0, "time", float(time))
            table.to_csv(tmp, index=False)
        else:
            _write_forces_netcdf(tmp, columns, time, length_units, force_units)
    return p


#: the suffixes :func:`write_forces` writes
FORCE_SUFFIXES = (".csv", ".nc")


def check_forces_target(path: str | os.PathLike, force: bool) -> Path:
    """Refuse a forces file :func:`write_forces` cannot write (suffix, existing file, folder); the path."""
    p = Path(path)
    if p.suffix.lower() not in FORCE_SUFFIXES:
        raise FlowseqError(f"cannot write forces to {p}: the file name must end in .csv or .nc")
    return check_writable(p, force)


def _write_forces_netcdf(
    tmp: Path, columns: dict[str, np.ndarray], time: float | None, length_units: str = "m", force_units: str = "N"
) -> None:
    """The NetCDF forces file: ``x y z fx fy fz`` over ``particle`` (closed safely after a failed write), CF-1.8."""
    import netCDF4

    from .netcdf_ import NETCDF_LOCK
    from .schema import cf_global_attrs, cf_time_attrs

    units = dict.fromkeys(("x", "y", "z"), length_units) | dict.fromkeys(("fx", "fy", "fz"), force_units)
    names = {c: f"particle position {c}" for c in "xyz"} | {
        f"f{c}": f"force on the particle, {c} component" for c in "xyz"
    }
    with NETCDF_LOCK:  # netCDF-C is not thread-safe: a prefetch thread may be reading frames
        nc = netCDF4.Dataset(tmp, "w", format="NETCDF4")
        try:
            nc.createDimension("particle", len(columns["x"]))
            for name, values in columns.items():
                var = nc.createVariable(name, "f8", ("particle",), fill_value=False)
                long_name, unit = names.get(name), units.get(name)
                if long_name is None:  # a term of FluidForces: NAME_fx ..., or the torque tx ty tz
                    torque = name in ("tx", "ty", "tz")
                    what = "fluid torque" if torque else name[:-3].replace("_", " ") + " force"
                    long_name = f"{what} on the particle, {name[-1]} component"
                    unit = f"{force_units} {length_units}" if torque else force_units
                var.setncatts({"long_name": long_name, "units": unit})
                if name == "z":
                    var.setncattr("positive", "up")
                if time is not None:
                    var.setncattr("coordinates", "time")  # read back as a scalar coordinate, as xarray writes it
                var[:] = values
            if time is not None:
                tv = nc.createVariable("time", "f8", ())
                tv.setncatts(cf_time_attrs())
                tv[...] = float(time)
            nc.setncatts(cf_global_attrs({}, "drag forces on particles (flowseq)"))
        except BaseException:
            close_netcdf(nc)
            raise
        failed = close_netcdf(nc)
    if failed is not None:
        raise failed
