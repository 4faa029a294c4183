"""Particle trajectory output: an incremental CF trajectory NetCDF file (VTK particle files: :mod:`.vtp`).

:class:`TrajectoryWriter` appends one observation (all particles at one
time) after another to a NetCDF file that follows the CF conventions for
discrete sampling geometries (``featureType = "trajectory"``, orthogonal
multidimensional representation with a time common to every trajectory).
:func:`open_trajectories` reads such a file back in the layout
:func:`flowseq.track` returns.  :class:`~flowseq.tracking.vtp.VTKSeriesWriter`
(in :mod:`flowseq.tracking.vtp`, re-exported here) writes one
ParaView-readable ``.vtp`` file per output step plus a ``.pvd`` collection
that carries the times.

The trajectory file is the one documented exception to flowseq's rule that
every output is written to a temporary name and renamed into place at the
end: a long run must leave a readable file when it is interrupted.  So the
file is written under ``<output>.part`` (``trajectories.nc.part``), synced to
disk every ``flush_every`` observations, and renamed to ``<output>`` when the
run completes.  An interrupted run leaves ``<output>.part``: a valid NetCDF
file holding every observation up to the last sync (after a Python exception
or Ctrl-C, every observation made), with the global attribute
``flowseq_complete = 0`` (1 in a finished file).  It uses the NetCDF classic
(64-bit offset) format, whose record dimension ``obs`` is appended by
rewriting only a record count in the header, so the file stays readable by
other processes while it grows and after a hard kill.  The classic format
puts the record dimension first: on disk the variables are ``(obs,
trajectory)``; :func:`open_trajectories` transposes them to ``(trajectory,
obs)``.

netCDF-C writes the header; the data (the fixed variables, then the
records) is written in place by :mod:`flowseq.tracking.classic`, in the
layout of the classic format, with the record count rewritten after the
records it counts (see that module for why, and what it measured).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from xarray.backends import BackendArray
from xarray.core import indexing

from ..errors import OutputExistsError, WriteError
from ..io._atomic import check_writable, close_netcdf, os_reason, release_after_failure, write_error
from ..io.netcdf_ import NETCDF_LOCK
from .classic import RecordBlock, RecordFile, cut_records, reserve_header
from .vtp import VTKSeriesWriter  # noqa: F401  (re-exported: its home before tracking/vtp.py)

__all__ = [
    "TrajectoryWriter",
    "VTKSeriesWriter",
    "open_trajectories",
    "trajectory_dataset",
    "part_path",
    "check_trajectory_target",
    "STATE_VARIABLES",
    "SPIN_VARIABLES",
]

#: the per-observation variables, in file order
STATE_VARIABLES = ("x", "y", "z", "vx", "vy", "vz")
#: the particles' angular velocity, recorded when the forces have torque
SPIN_VARIABLES = ("wx", "wy", "wz")

#: the largest buffer of unwritten observations [bytes]; larger particle sets sync more often
_BUFFER_BYTES = 64 * 2**20

#: the NetCDF format of the trajectory file (see the module docstring)
NETCDF_FORMAT = "NETCDF3_64BIT_OFFSET"

_EXIT_ATTRS = {"long_name": "time the particle first left the drag region (NaN: never)"}

_LONG_NAMES = {
    "x": "particle position x",
    "y": "particle position y",
    "z": "particle position z",
    "vx": "particle velocity x",
    "vy": "particle velocity y",
    "vz": "particle velocity z",
    "wx": "particle angular velocity x",
    "wy": "particle angular velocity y",
    "wz": "particle angular velocity z",
}


def _density_attrs(length_unit: str) -> dict[str, str]:
    # SI lengths: SI density; otherwise the mass unit is unknown, so no units attribute
    attrs = {"long_name": "particle density"}
    if length_unit == "m":
        attrs["units"] = "kg m-3"
    return attrs


def part_path(path: str | os.PathLike) -> Path:
    """The name a trajectory file has while it is written: ``<path>.part``."""
    path = Path(path)
    return path.with_name(path.name + ".part")


def _variable_attrs(length_unit: str, time_unit: str) -> dict[str, dict[str, str]]:
    speed = f"{length_unit} {time_unit}-1"
    from ..io.schema import cf_time_attrs

    # CF: a time coordinate's units name a reference ("seconds since 1970-01-01 00:00:00", io.schema.TIME_REFERENCE)
    attrs = {"time": cf_time_attrs(time_unit)}
    for name in STATE_VARIABLES:
        attrs[name] = {"long_name": _LONG_NAMES[name], "units": length_unit if name in "xyz" else speed}
    for name in SPIN_VARIABLES:
        attrs[name] = {"long_name": _LONG_NAMES[name], "units": f"rad {time_unit}-1"}
    for name in ("vx", "vy", "vz") + SPIN_VARIABLES:
        attrs[name]["coordinates"] = "time x y z"
    return attrs


def _global_attrs(extra: Mapping | None) -> dict:
    from .. import __version__

    attrs = {
        "Conventions": "CF-1.8",
        "featureType": "trajectory",
        "title": "flowseq particle trajectories",
        "source": f"flowseq {__version__} track",
    }
    for key, value in (extra or {}).items():
        if value is None:
            continue
        if isinstance(value, bool):
            value = int(value)
        attrs[key] = value
    return attrs


def check_trajectory_target(path: str | os.PathLike, force: bool) -> Path:
    """Refuse an existing ``path`` or ``<path>.part`` unless ``force``; returns ``path``."""
    path = check_writable(path, force)
    part = part_path(path)
    if part.exists() and not force:
        raise OutputExistsError(
            f"{part} exists (left by an interrupted run?); move it away or pass force=True (or --force)"
        )
    return path


class TrajectoryWriter:
    """Append particle states to a CF trajectory NetCDF file, syncing every ``flush_every``.

    Parameters
    ----------
    path : path
        The final file name.  It is written as ``<path>.part`` and renamed to
        ``path`` by :meth:`close` with ``complete=True``.
    n : int
        Number of particles (trajectories).
    radii, density : (n,) array, optional
        Particle radius [length] and density [mass/length^3], stored per
        trajectory as ``radius`` and ``particle_density``.
    ids : (n,) int array, optional
        Trajectory ids (default ``0 .. n-1``), the ``cf_role =
        "trajectory_id"`` variable ``trajectory``.
    force : bool
        Overwrite an existing ``path`` (and a leftover ``<path>.part``).
    flush_every : int
        Observations buffered in memory between writes + syncs to disk (fewer
        when they would take more than 64 MiB).  :meth:`append` also takes
        blocks of observations, and :meth:`append_records` blocks already in
        the file's layout (:func:`flowseq.track` hands over blocks that
        divide ``flush_every``): a block is written at once, and the file
        synced when ``flush_every`` observations are written since the last
        sync.
    length_unit, time_unit : str
        ``units`` attributes (flowseq is unit-agnostic; SI by default).
    attrs : mapping, optional
        Extra global attributes (run parameters).
    spin : bool
        Also the angular velocity ``wx, wy, wz`` (:meth:`append`'s ``spin``).

    Notes
    -----
    Use it as a context manager: leaving the block normally finishes the
    file; leaving it through an exception writes what is buffered, closes
    the file and leaves it under ``<path>.part`` with ``flowseq_complete = 0``.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        n: int,
        *,
        radii: ArrayLike | None = None,
        density: ArrayLike | None = None,
        ids: ArrayLike | None = None,
        force: bool = False,
        flush_every: int = 10,
        length_unit: str = "m",
        time_unit: str = "s",
        attrs: Mapping | None = None,
        spin: bool = False,
    ) -> None:
        import netCDF4

        self.path = check_trajectory_target(path, force)
        self.force = bool(force)
        self.part = part_path(self.path)
        self.n = int(n)
        self.spin = bool(spin)
        #: the per-observation variables, in file order
        self.variables = STATE_VARIABLES + (SPIN_VARIABLES if self.spin else ())
        # buffered observations hold 6 (9 with spin) float64 per particle: keep the buffer under _BUFFER_BYTES
        per = 72 if self.spin else 48
        self.flush_every = max(1, min(int(flush_every), _BUFFER_BYTES // max(1, per * self.n)))
        # blocks of observations not yet written: (times (k,), positions, velocities, spin or None), each (3, k, n)
        self._buffer: list[tuple] = []
        self._buffered = 0
        self._exit_time: np.ndarray | None = None  # the last exit times given (one buffer for the run)
        self._exits_pending = False  # they are not in the file yet
        #: observations in the file and synced (another process sees them; they survive a kill)
        self.n_written = 0
        self._n_put = 0  # observations in the file, synced or not
        self.closed = False
        self._on_disk = self.part  # where the file is (path once complete and renamed)
        with NETCDF_LOCK:  # netCDF-C is not thread-safe: a prefetch thread may be reading frames
            self._create(netCDF4, ids, radii, density, length_unit, time_unit, attrs)

    def _create(self, netCDF4, ids, radii, density, length_unit, time_unit, attrs) -> None:
        """netCDF-C writes the header (no data: ``set_fill_off``); the fixed variables are written after it."""
        n = (self.n,)
        fixed = {"trajectory": np.arange(self.n, dtype=np.int32) if ids is None else np.asarray(ids, dtype=np.int32)}
        if radii is not None:
            fixed["radius"] = np.asarray(radii, dtype=np.float64)
        if density is not None:
            fixed["particle_density"] = np.asarray(density, dtype=np.float64)
        fixed = {name: np.broadcast_to(values, n) for name, values in fixed.items()}  # before any file is made
        fixed["exit_time"] = np.full(n, np.nan)
        self._records: RecordFile | None = None
        nc = netCDF4.Dataset(self.part, "w", format=NETCDF_FORMAT)
        try:
            nc.set_fill_off()  # every byte is written below: no fill values written first
            nc.createDimension("trajectory", self.n)
            nc.createDimension("obs", None)
            vattrs = _variable_attrs(length_unit, time_unit)
            var = nc.createVariable("time", "f8", ("obs",))  # first: no data yet when the header gets its room
            reserve_header(nc)
            var.setncatts(vattrs["time"])
            var = nc.createVariable("trajectory", "i4", ("trajectory",))
            var.setncatts({"cf_role": "trajectory_id", "long_name": "particle index"})
            for name in self.variables:
                var = nc.createVariable(name, "f8", ("obs", "trajectory"))
                var.setncatts(vattrs[name])
            if radii is not None:
                var = nc.createVariable("radius", "f8", ("trajectory",))
                var.setncatts({"long_name": "particle radius", "units": length_unit})
            if density is not None:
                var = nc.createVariable("particle_density", "f8", ("trajectory",))
                var.setncatts(_density_attrs(length_unit))
            var = nc.createVariable("exit_time", "f8", ("trajectory",), fill_value=np.nan)
            var.setncatts(_EXIT_ATTRS | {"units": time_unit})
            gattrs = _global_attrs(attrs)
            gattrs["flowseq_complete"] = np.int32(0)
            nc.setncatts(gattrs)
            failed = close_netcdf(nc)
            if failed is not None:
                raise failed
            # netCDF-C wrote the header: the data is written in place (netCDF-C's 8 KiB pieces, each
            # read back first, took 15 ms more for the fixed variables of 10⁶ particles)
            self._records = RecordFile(self.part, ("time",) + self.variables, self.n)
            for name, values in fixed.items():
                self._records.write_fixed(name, values)
        except BaseException as exc:
            close_netcdf(nc)
            if self._records is not None:
                self._records.close()
            self.part.unlink(missing_ok=True)
            if isinstance(exc, (OSError, RuntimeError)):
                raise write_error(self.part, exc, probe=self.part) from None
            raise

    def append(
        self,
        time: float | ArrayLike,
        positions: np.ndarray,
        velocities: np.ndarray,
        exit_time: ArrayLike | None = None,
        spin: np.ndarray | None = None,
    ) -> None:
        """Add one observation, or a block of them (and the exit times known so far, and the spin).

        Parameters
        ----------
        time : float or (k,) array
            The time of one observation, or of a block of ``k``.
        positions, velocities : arrays
            One observation: ``(n, 3)`` (copied).  A block: ``(3, k, n)``,
            one ``(obs, trajectory)`` array per component as in the file,
            written before ``append`` returns.
        exit_time : (n,) array, optional
        spin : array, optional
            The angular velocities, shaped as ``velocities``; needed (and
            only used) when the writer was made with ``spin=True``.
        """
        self._set_exits(exit_time)
        if self.spin and spin is None:
            raise ValueError(f"{self.part} records the spin: append needs spin=")
        arrays = (positions, velocities, spin) if self.spin else (positions, velocities)
        if np.ndim(time) == 0:
            times = np.array([float(time)])
            block = [np.array(a, dtype=np.float64).reshape(self.n, 3).T[:, None, :] for a in arrays]
        else:
            times = np.array(time, dtype=np.float64).reshape(-1)
            block = [np.asarray(a, dtype=np.float64) for a in arrays]
            shape = (3, len(times), self.n)
            if any(a.shape != shape for a in block):
                raise ValueError(
                    f"a block of {len(times)} observations needs positions and velocities{' and spin' * self.spin} of shape "
                    f"{shape}, got {' and '.join(str(a.shape) for a in block)}"
                )
        self._buffer.append((times, *block) if self.spin else (times, *block, None))
        self._buffered += len(times)
        self._check_open()
        if self._buffered + self._n_put - self.n_written >= self.flush_every:
            self.flush()
        elif np.ndim(time) != 0:  # a block: written now, synced with the next flush
            self._flush_or_fail(sync=False)

    def new_block(self, capacity: int) -> RecordBlock:
        """An empty block of ``capacity`` observations in the file's own layout, for :meth:`append_records`.

        Fill it with :meth:`RecordBlock.start` (at :attr:`n_put`), then
        ``put_time(j, "time", t)``, ``put(j, "x", positions)``,
        ``put(j, "vx", velocities)`` (and ``put(j, "wx", spin)``) for each
        observation ``j``, and set its ``k``.
        """
        self._check_open()
        return self._records.new_block(capacity)

    @property
    def n_put(self) -> int:
        """Observations in the file or buffered for it: the index of the next one."""
        return self._n_put + self._buffered

    def append_records(self, block: RecordBlock, exit_time: ArrayLike | None = None, *, direct: bool = True) -> None:
        """Write the ``block.k`` observations of a block made by :meth:`new_block` (and the exit times).

        The block must start at the next observation (:attr:`n_put`); it is
        written before ``append_records`` returns (the caller may then fill
        it again), and synced as :meth:`append` would.  ``direct=False``
        writes it through the page cache, which takes CPU but leaves the disk's
        writes for later (see :meth:`RecordFile.write`).
        """
        self._set_exits(exit_time)
        self._check_open()
        if block.layout is not self._records.layout or not 0 <= block.k <= block.capacity:
            raise ValueError(f"this block was not made by new_block of the writer of {self.part}, or is overfull")
        if block.j0 != self.n_put:
            raise ValueError(
                f"this block starts at observation {block.j0}; the next one of {self.part} is {self.n_put}"
            )
        try:
            self._flush(sync=False)  # observations appended before, if any
            self._records.write(block, direct=direct)
        except OSError as exc:
            raise self._failed(exc) from None
        self._n_put += block.k
        if self._n_put - self.n_written >= self.flush_every:
            self.flush()

    def _set_exits(self, exit_time: ArrayLike | None) -> None:
        if exit_time is None:
            return
        # copied into one buffer for the run (a new 8 MB array per observation at 1e6 particles
        # would be faulted in again and again)
        exit_time = np.asarray(exit_time, dtype=np.float64)
        if exit_time.shape != (self.n,):
            raise ValueError(f"exit_time must have shape ({self.n},), one per particle, got {exit_time.shape}")
        if self._exit_time is None:
            self._exit_time = np.empty(self.n)
        np.copyto(self._exit_time, exit_time)
        self._exits_pending = True

    def _check_open(self) -> None:
        if self.closed:
            raise WriteError(f"{self.part} is closed (after a failed write); no more observations can be added")

    def flush(self) -> None:
        """Write the buffered observations and sync the file to disk.

        Raises
        ------
        WriteError
            Writing failed (no space, a file-size limit, ...): the file is
            closed, cut back to the observations synced before, and left as
            ``<path>.part``; the message names it and says why.
        """
        self._flush_or_fail()

    def _flush_or_fail(self, sync: bool = True) -> None:
        try:
            self._flush(sync)
        except OSError as exc:
            raise self._failed(exc) from None

    def _failed(self, exc: BaseException) -> WriteError:
        """Close after a failed write, keep the synced observations readable; the error to raise."""
        self.closed = True
        self._buffer.clear()
        self._buffered = 0
        if self._records is not None:
            self._records.drop_unwritten()  # the failed block's disk blocks, allocated before it was written
            try:
                self._records.close()
            except OSError:  # the first error is the one to report
                pass
        release_after_failure(exc)
        with NETCDF_LOCK:  # netCDF-C checks the file: a prefetch thread may be reading frames
            kept = cut_records(self.part, self.n_written, {"flowseq_complete": 0})  # (set by a close that failed)
        _, reason = os_reason(exc, self.part, self.part)
        where = (
            f"the {self.n_written} complete observation(s) written before are kept in {self.part}"
            if kept
            else f"{self.part} may be damaged"
        )
        return WriteError(f"writing {self.part} failed: {reason}; {where}", self.part, getattr(exc, "errno", None))

    def _flush(self, sync: bool = True) -> None:
        """Write the buffered observations; with ``sync`` also the exit times, then count them in the header.

        "Synced" is what another process, or the file after a kill, sees:
        the written bytes are the operating system's (no ``fsync``: a crash
        of the machine itself may lose the last ones).
        """
        if self.closed:
            return
        if self._buffer:
            if len(self._buffer) == 1:  # one block: written as it is
                times, *parts = self._buffer[0]
            else:
                times = np.concatenate([b[0] for b in self._buffer])
                parts = [
                    None if self._buffer[0][i] is None else np.concatenate([b[i] for b in self._buffer], axis=1)
                    for i in (1, 2, 3)
                ]  # (3, k, n) each
            # time, then each (3, k, n) part's components: the file's order of the record variables
            self._records.write_columns(self._n_put, [times] + [p[c] for p in parts if p is not None for c in range(3)])
            self._n_put += self._buffered
            self._buffer.clear()
            self._buffered = 0
        if not sync:
            return
        if self._exits_pending:
            self._records.write_fixed("exit_time", self._exit_time)
            self._exits_pending = False
        self._records.commit(self._n_put)  # after the records it counts: a reader never sees half a record
        self.n_written = self._n_put

    def close(self, complete: bool = True) -> Path:
        """Flush and close; with ``complete`` mark the file finished and rename it to ``path``.

        Returns the path of the file on disk (``path``, or ``<path>.part``
        when not complete).  On a writer already closed (by a failed write,
        or an earlier ``close``) it does nothing and returns where the file is.

        Raises
        ------
        WriteError
            The last writes or the rename failed, or ``complete`` is asked of
            a writer that a failed write closed (the file stays ``<path>.part``).
        """
        if self.closed:
            if complete and self._on_disk != self.path:
                raise WriteError(
                    f"{self.part} cannot be completed: a write failed or it was closed as incomplete; "
                    f"the observations written before are kept there",
                    self.part,
                )
            return self._on_disk
        self._flush_or_fail()
        try:
            if complete:  # after every record it counts; four bytes of the header, rewritten in place
                self._records.set_global_int("flowseq_complete", 1)
            self._records.close()
        except OSError as exc:  # a delayed write error (NFS reports them at close)
            raise self._failed(exc) from None
        self.closed = True
        if not complete:
            return self.part
        if self.path.exists() and not self.force:
            raise OutputExistsError(f"{self.path} appeared while the run was writing {self.part}; it is left there")
        try:
            os.replace(self.part, self.path)
        except OSError as exc:
            _, reason = os_reason(exc, self.path, self.path)
            raise WriteError(
                f"renaming {self.part} to {self.path} failed: {reason}; the complete file is {self.part}",
                self.part,
                getattr(exc, "errno", None),
            ) from None
        self._on_disk = self.path
        return self.path

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(complete=exc_type is None)


def trajectory_dataset(
    times: ArrayLike,
    positions: ArrayLike,
    velocities: ArrayLike,
    *,
    radii: ArrayLike | None = None,
    density: ArrayLike | None = None,
    ids: ArrayLike | None = None,
    exit_time: ArrayLike | None = None,
    angular_velocities: ArrayLike | None = None,
    length_unit: str = "m",
    time_unit: str = "s",
    attrs: Mapping | None = None,
    by_component: bool = False,
) -> xr.Dataset:
    """Build the trajectory dataset in memory, decoded as :func:`open_trajectories` decodes the file.

    Parameters
    ----------
    times : (n_obs,) array
    positions, velocities : (n_obs, n, 3) arrays
        Or, with ``by_component``, ``(3, n_obs, n)`` arrays: one ``(obs,
        trajectory)`` array per component, the file's layout; the variables
        are then their transposed views (no copy), as :func:`open_trajectories`
        gives the file's.
    angular_velocities : array, optional
        Shaped as ``velocities``; recorded as ``wx, wy, wz``.
    """
    times = np.asarray(times, dtype=np.float64)
    if by_component:
        pos = np.asarray(positions, dtype=np.float64)
        vel = np.asarray(velocities, dtype=np.float64)
        n = pos.shape[2]
        columns = [pos[c].T for c in range(3)] + [vel[c].T for c in range(3)]
        if angular_velocities is not None:
            spin = np.asarray(angular_velocities, dtype=np.float64)
            columns += [spin[c].T for c in range(3)]
    else:
        pos = np.asarray(positions, dtype=np.float64).reshape(len(times), -1, 3)
        vel = np.asarray(velocities, dtype=np.float64).reshape(len(times), -1, 3)
        n = pos.shape[1]
        columns = [pos[:, :, c].T.copy() for c in range(3)] + [vel[:, :, c].T.copy() for c in range(3)]
        if angular_velocities is not None:
            spin = np.asarray(angular_velocities, dtype=np.float64).reshape(len(times), -1, 3)
            columns += [spin[:, :, c].T.copy() for c in range(3)]
    vattrs = _variable_attrs(length_unit, time_unit)
    variables: dict[str, xr.Variable] = {
        "trajectory": xr.Variable(
            "trajectory",
            np.arange(n, dtype=np.int32) if ids is None else np.asarray(ids, dtype=np.int32),
            {"cf_role": "trajectory_id", "long_name": "particle index"},
        ),
        "time": xr.Variable("obs", times, vattrs["time"]),
    }
    for name, column in zip(STATE_VARIABLES + SPIN_VARIABLES, columns):
        variables[name] = xr.Variable(("trajectory", "obs"), column, vattrs[name])
    if radii is not None:
        variables["radius"] = xr.Variable(
            "trajectory",
            np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,)).copy(),
            {"long_name": "particle radius", "units": length_unit},
        )
    if density is not None:
        variables["particle_density"] = xr.Variable(
            "trajectory",
            np.broadcast_to(np.asarray(density, dtype=np.float64), (n,)).copy(),
            _density_attrs(length_unit),
        )
    exits = np.full(n, np.nan) if exit_time is None else np.asarray(exit_time, dtype=np.float64)
    variables["exit_time"] = xr.Variable("trajectory", exits, _EXIT_ATTRS | {"units": time_unit, "_FillValue": np.nan})
    gattrs = _global_attrs(attrs)
    gattrs["flowseq_complete"] = np.int32(1)
    raw = xr.Dataset(variables, attrs=gattrs)
    return xr.decode_cf(raw, decode_times=False)  # times stay float seconds since the start


class _Swapped(BackendArray):
    """A lazily read ``(obs, trajectory)`` variable of the file, seen as ``(trajectory, obs)``.

    Indexed as xarray indexes a backend's arrays (outer indexing); the key
    is swapped, the file's variable read with it, and the result is the
    transposed view of what it gives.  ``Dataset.transpose`` on the lazily
    opened file instead turns every variable into a vectorized index (an
    index array as long as the variable, per dimension): 15 ms against 6 to open the
    file of 10⁶ particles, and reading a variable becomes a gather over all
    of it (75 ms against 15 for ``x`` of 10⁶ particles, 3 observations).
    """

    def __init__(self, variable: xr.Variable) -> None:
        self._variable = variable
        self.shape = variable.shape[::-1]
        self.dtype = variable.dtype

    def __getitem__(self, key):
        if 0 in self.shape:  # no observations (yet): xarray's decomposition of a reversed slice fails there
            return indexing.apply_indexer(indexing.NumpyIndexingAdapter(np.empty(self.shape, self.dtype)), key)
        return indexing.explicit_indexing_adapter(key, self.shape, indexing.IndexingSupport.OUTER, self._get)

    def _get(self, key: tuple) -> np.ndarray:
        return np.asarray(self._variable[key[::-1]].values).T


def _order(dims: tuple) -> tuple:
    """``dims`` as ``transpose("trajectory", "obs", ...)`` orders them."""
    first = tuple(d for d in ("trajectory", "obs") if d in dims)
    return first + tuple(d for d in dims if d not in first)


def open_trajectories(path: str | os.PathLike, **kwargs: Any) -> xr.Dataset:
    """Open a trajectory file written by :func:`flowseq.track`, variables as ``(trajectory, obs)``.

    Works on a finished file and on the ``.part`` file of an interrupted or
    running run (it then holds the observations up to the last sync).
    Extra keywords go to :func:`xarray.open_dataset`; times stay float
    seconds (``decode_times=False``) unless told otherwise.  Nothing is
    read but the header and the coordinates ``trajectory`` and ``time``;
    a variable is read when its values are asked for (or with dask, when
    ``chunks`` is given).
    """
    kwargs.setdefault("decode_times", False)
    # xarray reads the file's attributes after its open without its locks: flowseq's (which a prefetch
    # thread holds while it reads a frame) keeps flowseq's other calls out meanwhile
    with NETCDF_LOCK.alone():
        ds = xr.open_dataset(path, engine="netcdf4", **kwargs)
    cache = kwargs.get("cache")  # as xarray does: a variable read once is kept in memory (unless dask reads it)
    cache = kwargs.get("chunks") is None if cache is None else cache
    swapped = {}
    for name, var in ds.variables.items():
        if var.dims == ("obs", "trajectory") and var.chunks is None:  # dask arrays transpose lazily as they are
            data = indexing.LazilyIndexedArray(_Swapped(var))
            swapped[name] = xr.Variable(
                var.dims[::-1], indexing.MemoryCachedArray(data) if cache else data, var.attrs, var.encoding
            )
    # one new dataset of the same variables and index (assign_coords, assign and transpose each
    # align and merge again: 4 ms of the 20 it took to open the file of 10⁵ particles)
    coords = xr.Coordinates({k: swapped.get(k, v) for k, v in ds.coords.variables.items()}, indexes=ds.xindexes)
    data_vars = {k: swapped.get(k, ds.variables[k]) for k in ds.data_vars}
    out = xr.Dataset(data_vars, coords=coords, attrs=ds.attrs)
    if any(_order(v.dims) != v.dims for v in out.variables.values()):  # dask arrays, or more dimensions
        out = out.transpose("trajectory", "obs", ..., missing_dims="ignore")
    out.encoding = ds.encoding
    out.set_close(ds.close)  # (the new dataset does not close the file by itself)
    return out
