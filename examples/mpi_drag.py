"""Drag on particles split over MPI ranks, each rank reading only its part of the field.

The field's grid is cut along x into one slab per rank.  Rank ``r`` owns
the particles whose x falls in slab ``r`` and reads, with
``flowseq.read_field(path, window=(lo, hi), halo=1)`` (or
``open_sequence(..., window=..., halo=...)`` for a transient field), only
the cells that cover its slab plus one cell around it -- enough for
trilinear sampling at the slab's faces to see both neighbouring cell
centres.  Each rank builds a ``DragForce`` on its window with the *global*
drag region (a window keeps its parent grid, so flowseq locates particles
exactly as on the whole field) and computes the drag on its own particles;
rank 0 gathers the forces in the particles' original order and writes them.
The result equals a single-process computation on the whole field, bit for
bit, for any grid spacing.

Run the demo on the bundled periodic vortex sample (it checks itself
against one process and says where it wrote the forces)::

    mpiexec -n 2 python examples/mpi_drag.py

or on your own field::

    mpiexec -n 2 python examples/mpi_drag.py FIELD.nc PARTICLES.npz -o FORCES.npy \\
        --viscosity 1e-6 --density 1000 [--time T] [--periodic]

``FIELD`` is a NetCDF/HDF5 field or a sequence (a ``.seq`` file, or a
NetCDF/HDF5 file with a ``time`` dimension; then give ``--time``).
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
from flowseq.errors import FlowseqError, ParticleInputError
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


def field_grid_of(path: str | Path) -> tuple[flowseq.Grid, bool]:
    """The grid of a field or sequence file, and whether it is transient, from its header only.

    flowseq's xarray engine opens these files lazily: no field data is read.
    """
    if not Path(path).exists():
        raise FlowseqError(f"{path}: no such field file")
    with xr.open_dataset(path, engine="flowseq") as ds:
        return flowseq.Grid.from_dataset(ds), "time" in ds.dims


def open_window(path: str | Path, window, halo: int, transient: bool, **sequence_options):
    """The part of the field at ``path`` covering ``window`` plus ``halo`` cells: a Dataset or a FlowSequence."""
    if transient:
        return flowseq.open_sequence(path, window=window, halo=halo, **sequence_options)
    return flowseq.read_field(path, window=window, halo=halo)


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
    outside: str = "error",
    periodic: bool = False,
    **drag_options,
) -> tuple[np.ndarray | None, dict]:
    """Drag on all particles, each rank working on its x slab of the field.

    Parameters
    ----------
    field_path : path
        NetCDF or HDF5 field file, or a sequence (``.seq``, or NetCDF/HDF5 with a time dimension).
    positions, velocities : (N, 3) arrays
        [length], [length/time]; every rank passes the same particles and
        keeps those of its slab.
    radii : (N,) array
        [length].
    model : drag law
        E.g. ``flowseq.SchillerNaumann(fluid_viscosity=..., fluid_density=...)``.
    region : Block, Cylinder, Cone or Sphere, optional
        Where particles get drag, in global coordinates (it must fit the
        field's whole grid); default the whole grid.
    halo : int
        Cells read around each slab (1 is what trilinear sampling needs).
    time : float, optional
        Passed to ``DragForce.compute`` (needed for a sequence).
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    outside : {"error", "zero"}
        What a particle in the region whose cells lie beyond the rank's
        window (plus halo) gets: an error naming it, or zero force.
    periodic : bool
        Open a sequence as periodic in time.
    **drag_options
        Further ``DragForce`` keywords (``attenuate``, ``interpolate_run``,
        ``check_mesh``, ``use_density_field``, ``mrf``).

    Returns
    -------
    forces : (N, 3) array on rank 0, ``None`` on the other ranks
    info : dict
        This rank's ``rank``, number of ``particles``, the window's
        ``cells`` and the file's ``grid_cells``.
    """
    if comm is None:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    grid, transient = field_grid_of(field_path)
    if region is None:
        region = grid_block(grid)
    edges = slab_edges(grid, size)
    mine = np.flatnonzero(slab_owner(positions[:, 0], edges) == rank)
    options = {"periodic": periodic} if transient else {}
    field = open_window(field_path, slab_window(grid, edges, rank), halo, transient, **options)
    sub = field.grid if transient else flowseq.Grid.from_dataset(field)
    drag = flowseq.DragForce(field, model, region=region, outside=outside, **drag_options)
    forces = drag.compute(positions[mine], velocities[mine], radii[mine], time=time)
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


# -- the demo on the bundled sample -------------------------------------------------

#: the demo: the bundled periodic vortex sequence, 2000 sand grains, t = 0.3
DEMO = {
    "field": Path(__file__).resolve().parents[1] / "data_samples" / "vortex.seq",
    "n_particles": 2000,
    "time": 0.3,
    "viscosity": 1.0e-6,
    "density": 1000.0,
    "seed": 2026,
}


def demo_particles(grid: flowseq.Grid, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` particles spread over ``grid`` (seeded), slow, with radii of 50-150 um."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(grid.lo, grid.hi, size=(n, 3))
    vel = rng.normal(0.0, 0.01, size=(n, 3))
    radii = rng.uniform(5e-5, 1.5e-4, size=n)
    return pos, vel, radii


def new_name(stem: str, suffix: str) -> Path:
    """``stem + suffix`` in the current folder, or ``stem_1 + suffix``, ...: a name that does not exist yet."""
    path = Path(stem + suffix)
    k = 1
    while path.exists():
        path = Path(f"{stem}_{k}{suffix}")
        k += 1
    return path


def run_demo(comm) -> int:
    """Distributed drag on the bundled sample, checked against one process on rank 0; returns the exit status."""
    cfg = DEMO
    grid, _ = field_grid_of(cfg["field"])
    pos, vel, radii = demo_particles(grid, cfg["n_particles"], cfg["seed"])
    model = flowseq.SchillerNaumann(fluid_viscosity=cfg["viscosity"], fluid_density=cfg["density"])
    forces, info = distributed_drag(cfg["field"], pos, vel, radii, model, time=cfg["time"], comm=comm, periodic=True)
    infos = comm.gather(info, root=0)
    if comm.Get_rank() != 0:
        return 0
    with flowseq.open_sequence(cfg["field"], periodic=True) as seq:
        want = flowseq.DragForce(seq, model, region=grid_block(grid)).compute(pos, vel, radii, time=cfg["time"])
    out = new_name("mpi_drag_forces", ".npy")
    with atomic_output(out) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, forces)
    for i in infos:
        print(f"rank {i['rank']}: {i['particles']} particles, read {i['cells']} of {i['grid_cells']} cells", flush=True)
    same = bool(np.array_equal(forces, want))
    verdict = "equal the single-process result bit for bit" if same else "DIFFER from the single-process result"
    print(
        f"{comm.Get_size()} rank(s), {len(pos)} particles in the vortex sample at t = {cfg['time']:g}: the forces "
        f"{verdict}; wrote {out.resolve()}",
        flush=True,
    )
    return 0 if same else 1


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
        share_cores(comm)
        try:
            return run_demo(comm)
        except FlowseqError as exc:
            _abort(comm, exc)
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0] + " With no arguments: a demo on the bundled sample."
    )
    parser.add_argument("field", help="NetCDF/HDF5 field file, or a sequence (.seq, or NetCDF/HDF5 with time)")
    parser.add_argument("particles", help=".npz with positions, velocities, radii")
    parser.add_argument("-o", "--output", required=True, help="forces (N, 3) as .npy, written by rank 0")
    parser.add_argument("--viscosity", type=float, required=True, help="kinematic fluid viscosity")
    parser.add_argument("--density", type=float, required=True, help="fluid density")
    parser.add_argument(
        "--outside",
        choices=("error", "zero"),
        default="error",
        help="a particle in the region beyond its rank's window + halo: an error (default) or zero force",
    )
    parser.add_argument("--periodic", action="store_true", help="a sequence is periodic in time")
    parser.add_argument(
        "--region",
        type=float,
        nargs=6,
        metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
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
            args.field,
            positions,
            velocities,
            radii,
            model,
            region=flowseq.Block(*args.region) if args.region else None,
            halo=args.halo,
            time=args.time,
            comm=comm,
            outside=args.outside,
            periodic=args.periodic,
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
            print(f"wrote the forces of {len(positions)} particles to {Path(args.output).resolve()}", flush=True)
    except FlowseqError as exc:
        _abort(comm, exc)
    return 0


def _abort(comm, exc: BaseException) -> None:
    """Print the error of this rank and stop every rank."""
    print(f"mpi_drag.py (rank {comm.Get_rank()}): error: {exc}", file=sys.stderr, flush=True)
    # give mpiexec a moment to forward the message: Abort kills every rank at once,
    # and output still in flight can be lost with them
    time.sleep(1.0)
    comm.Abort(1)


if __name__ == "__main__":
    sys.exit(main())
