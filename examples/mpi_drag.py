"""Drag on particles split over MPI ranks, each rank reading only its part of the field.

The field's grid is cut along x into one slab per rank.  Rank ``r`` owns
the particles whose x falls in slab ``r`` and reads, with
``flowseq.read_field(path, window=(lo, hi), halo=1)``, only the cells that
cover its slab plus one cell around it -- enough for trilinear sampling at
the slab's faces to see both neighbouring cell centres.  Each rank computes
the drag on its own particles; rank 0 gathers the forces in the particles'
original order and writes them.  The result equals a single-process
computation on the whole field, bit for bit.

Run::

    mpiexec -n 2 python examples/mpi_drag.py FIELD.nc PARTICLES.npz -o FORCES.npy \\
        --viscosity 1e-6 --density 1000

``PARTICLES.npz`` holds the arrays ``positions`` (N, 3), ``velocities``
(N, 3) and ``radii`` (N,); ``FORCES.npy`` receives the (N, 3) forces.
Without ``mpiexec`` it runs as a single rank.  The ``mpich`` wheel (a
dependency of ``lammps[mpi]``, or ``pip install mpich``) puts ``mpiexec``
in the environment's ``bin/``; ``mpi4py``'s wheel uses that MPI.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

import flowseq
from flowseq.errors import FlowseqError, ParticleInputError, RegionError
from flowseq.io._atomic import atomic_output, check_writable


def share_cores(comm) -> int:
    """Give each MPI rank on a node an equal share of the cores for numba's threads.

    flowseq's drag kernel runs on numba threads, one per core by default;
    with several ranks per node that would oversubscribe the cores.
    Returns the number of threads this rank now uses.
    """
    import numba

    if comm is None or comm.Get_size() == 1:
        return numba.get_num_threads()
    from mpi4py import MPI

    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    per_node = node.Get_size()
    node.Free()
    numba.set_num_threads(max(1, numba.config.NUMBA_NUM_THREADS // per_node))
    return numba.get_num_threads()


def slab_edges(grid: flowseq.Grid, nranks: int) -> np.ndarray:
    """The ``nranks + 1`` x positions [length] that cut ``grid`` into equal slabs."""
    return np.linspace(grid.lo[0], grid.hi[0], nranks + 1)


def slab_owner(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The rank owning each x: slab ``r`` is ``edges[r] <= x < edges[r+1]``.

    Particles beyond the grid go to the first or last slab (their drag is
    zero anyway: they are outside any region that fits the grid).
    """
    return np.searchsorted(edges[1:-1], x, side="right")


def slab_window(grid: flowseq.Grid, edges: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """The box ``(lo, hi)`` of slab ``rank``: its x range, the grid's whole y and z."""
    lo = grid.lo.copy()
    hi = grid.hi.copy()
    lo[0], hi[0] = edges[rank], edges[rank + 1]
    return lo, hi


def grid_block(grid: flowseq.Grid) -> flowseq.Block:
    """The Block covering ``grid``."""
    (x0, y0, z0), (x1, y1, z1) = grid.lo, grid.hi
    return flowseq.Block(x0, x1, y0, y1, z0, z1)


def read_particles(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``positions``, ``velocities``, ``radii`` from a ``.npz`` file."""
    names = ("positions", "velocities", "radii")
    try:
        data = np.load(path)
    except (OSError, ValueError) as exc:
        raise ParticleInputError(f"{path}: cannot read the particle file ({exc})") from None
    with data:
        missing = [n for n in names if n not in data.files]
        if missing:
            raise ParticleInputError(
                f"{path}: no array {missing[0]!r}; the file needs positions (N, 3), velocities (N, 3) and radii (N,)"
            )
        arrays = {n: np.asarray(data[n], dtype=np.float64) for n in names}
    return arrays["positions"], arrays["velocities"], arrays["radii"]


def field_grid_of(path: str | Path) -> flowseq.Grid:
    """The grid of a NetCDF/HDF5 field file, from its header only.

    flowseq's xarray engine opens these files lazily: no field data is read.
    """
    if not Path(path).exists():
        raise FlowseqError(f"{path}: no such field file")
    with xr.open_dataset(path, engine="flowseq") as ds:
        return flowseq.Grid.from_dataset(ds)


def distributed_drag(
    field_path: str | Path,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    model,
    *,
    region=None,
    halo: int = 1,
    time: float | None = None,
    comm=None,
    **drag_options,
) -> tuple[np.ndarray | None, dict]:
    """Drag on all particles, each rank working on its x slab of the field.

    Parameters
    ----------
    field_path : path
        NetCDF or HDF5 field file.
    positions, velocities : (N, 3) arrays
        [length], [length/time]; every rank passes the same particles and
        keeps those of its slab.
    radii : (N,) array
        [length].
    model : drag law
        E.g. ``flowseq.SchillerNaumann(fluid_viscosity=..., fluid_density=...)``.
    region : Block, Cylinder, Cone or Sphere, optional
        Where particles get drag (it must fit the field's grid); default
        the whole grid.
    halo : int
        Cells read around each slab (1 is what trilinear sampling needs).
    time : float, optional
        Passed to ``DragForce.compute``.
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    **drag_options
        Further ``DragForce`` keywords (``attenuate``, ``interpolate_run``,
        ``check_mesh``, ``use_density_field``).

    Returns
    -------
    forces : (N, 3) array on rank 0, ``None`` on the other ranks
    info : dict
        This rank's ``rank``, number of ``particles``, the window's
        ``cells`` and the file's ``grid_cells``.

    Notes
    -----
    A rank's ``DragForce`` covers its whole sub-grid; the region is then
    applied as a mask (``region.contains``), which works for every region
    shape, however the slabs cut it.
    """
    if comm is None:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    grid = field_grid_of(field_path)
    if region is None:
        region = grid_block(grid)
    elif not grid.contains_box(*region.bounds):
        lo, hi = region.bounds
        raise RegionError(
            f"the region {region!r} reaches beyond the field's grid: its bounding box is "
            f"{tuple(float(v) for v in lo)} .. {tuple(float(v) for v in hi)}, the grid covers "
            f"{tuple(float(v) for v in grid.lo)} .. {tuple(float(v) for v in grid.hi)}; use a smaller region"
        )
    edges = slab_edges(grid, size)
    mine = np.flatnonzero(slab_owner(positions[:, 0], edges) == rank)
    lo, hi = slab_window(grid, edges, rank)
    field = flowseq.read_field(field_path, window=(lo, hi), halo=halo)
    sub = flowseq.Grid.from_dataset(field)
    drag = flowseq.DragForce(field, model, region=grid_block(sub), **drag_options)
    pos = positions[mine]
    forces = drag.compute(pos, velocities[mine], radii[mine], time=time)
    forces[~region.contains(pos)] = 0.0
    info = {
        "rank": rank,
        "particles": int(mine.size),
        "cells": tuple(int(n) for n in sub.shape),
        "grid_cells": tuple(int(n) for n in grid.shape),
    }
    parts = comm.gather((mine, forces), root=0)
    if rank != 0:
        return None, info
    out = np.zeros((len(positions), 3), dtype=np.float64)
    for idx, f in parts:
        out[idx] = f
    return out, info


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("field", help="NetCDF/HDF5 field file")
    parser.add_argument("particles", help=".npz with positions, velocities, radii")
    parser.add_argument("-o", "--output", required=True, help="forces (N, 3) as .npy, written by rank 0")
    parser.add_argument("--viscosity", type=float, required=True, help="kinematic fluid viscosity")
    parser.add_argument("--density", type=float, required=True, help="fluid density")
    parser.add_argument(
        "--region", type=float, nargs=6, metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
        help="block where particles get drag (default the whole grid)",
    )
    parser.add_argument("--halo", type=int, default=1, help="cells read around each slab (default 1)")
    parser.add_argument("--time", type=float, default=None, help="time passed to the drag")
    parser.add_argument("--force", action="store_true", help="overwrite the output")
    args = parser.parse_args(argv)

    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    share_cores(comm)
    try:
        if comm.Get_rank() == 0:
            check_writable(args.output, args.force)  # refuse before the work, not after
        positions, velocities, radii = read_particles(args.particles)
        model = flowseq.SchillerNaumann(fluid_viscosity=args.viscosity, fluid_density=args.density)
        forces, info = distributed_drag(
            args.field, positions, velocities, radii, model,
            region=flowseq.Block(*args.region) if args.region else None, halo=args.halo, time=args.time, comm=comm,
        )
        infos = comm.gather(info, root=0)
        if comm.Get_rank() == 0:
            with atomic_output(args.output, force=args.force) as tmp:
                with open(tmp, "wb") as fh:
                    np.save(fh, forces)
            for i in infos:
                print(
                    f"rank {i['rank']}: {i['particles']} particles, read {i['cells']} of {i['grid_cells']} cells",
                    flush=True,
                )
    except FlowseqError as exc:
        print(f"mpi_drag.py (rank {comm.Get_rank()}): error: {exc}", file=sys.stderr, flush=True)
        # give mpiexec a moment to forward the message: Abort kills every rank at once,
        # and output still in flight can be lost with them
        time.sleep(1.0)
        comm.Abort(1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
