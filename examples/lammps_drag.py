"""LAMMPS granular particles settling through a CFD field, drag from flowseq.

LAMMPS integrates the particles (``atom_style sphere``, ``pair_style
granular``, ``fix nve/sphere``); every time step its ``fix external
pf/callback`` hands the local atoms to Python, where
:meth:`flowseq.DragForce.compute` turns the fluid field into drag forces that
LAMMPS adds to the atoms.

Gravity acts through LAMMPS ``fix gravity`` with the buoyancy-reduced
magnitude ``g (1 - rho_f / rho_p)``, so the particles settle towards the
Schiller-Naumann terminal velocity while they are carried along by the fluid.

Run it as a script (one process or several)::

    python examples/lammps_drag.py --steps 400
    mpiexec -n 2 python examples/lammps_drag.py --steps 400

or import it and call :func:`run`, which returns the final velocities.

Needs ``pip install "lammps[mpi]" mpi4py`` (the ``lammps`` wheel brings the
GRANULAR package; its ``[mpi]`` extra brings the ``mpich`` wheel, whose
``mpiexec`` lands in the environment's ``bin/``).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import flowseq
from flowseq.errors import FlowseqError

#: name of the LAMMPS internal variable the callback sets to stop the run
STOP_VARIABLE = "flowseq_stop"

#: default physical set-up (SI units): water and glass beads
FLUID_DENSITY = 1000.0  # [kg/m^3]
FLUID_VISCOSITY = 1.0e-6  # kinematic [m^2/s]
PARTICLE_DENSITY = 2500.0  # [kg/m^3]
GRAVITY = 9.81  # [m/s^2]
RADII = (1.0e-4, 1.5e-4, 2.0e-4)  # [m]
FLUID_VELOCITY = (0.02, 0.0, 0.0)  # [m/s]
BOX = 0.01  # edge of the periodic box [m]


def load_lammps():
    """Import the ``lammps`` module with the MPI library its wheel needs.

    The ``lammps`` wheel's ``liblammps.so`` links ``libmpi.so.12``, which the
    ``mpich`` wheel installs in ``<env>/lib`` -- a folder the dynamic loader
    does not search.  Loading it first, globally, lets ``liblammps.so``
    find it.  ``OMP_NUM_THREADS`` defaults to 1 (the OPENMP package would
    otherwise start a thread per core in every MPI rank).
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    libmpi = Path(sys.prefix) / "lib" / "libmpi.so.12"
    if libmpi.exists():
        ctypes.CDLL(str(libmpi), mode=ctypes.RTLD_GLOBAL)
    import lammps

    return lammps


def _world():
    """``MPI.COMM_WORLD`` when mpi4py is installed, else None."""
    try:
        from mpi4py import MPI
    except ImportError:
        return None
    return MPI.COMM_WORLD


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


def atom_radii(n_atoms: int, radii: Sequence[float] = RADII) -> np.ndarray:
    """Radius of each atom, in atom-ID order: atom ``k`` (0-based) has ``radii[k % len(radii)]``."""
    radii = np.asarray(radii, dtype=np.float64)
    return radii[np.arange(n_atoms) % len(radii)]


def initial_positions(n_side: int, box: float = BOX, seed: int = 0) -> np.ndarray:
    """``n_side**2`` atoms, one per vertical column of an ``n_side x n_side`` lattice.

    Each atom has its own (x, y) column, at a random height, so atoms that
    settle at different speeds never meet.
    """
    rng = np.random.default_rng(seed)
    h = box / n_side
    ix, iy = np.meshgrid(np.arange(n_side), np.arange(n_side), indexing="ij")
    x = (ix.ravel() + 0.5) * h
    y = (iy.ravel() + 0.5) * h
    z = rng.uniform(0.1 * box, 0.9 * box, size=x.size)
    return np.column_stack([x, y, z])


def make_drag(
    fluid_velocity: Sequence[float] = FLUID_VELOCITY,
    *,
    box: float = BOX,
    cells: int = 4,
    fluid_density: float = FLUID_DENSITY,
    fluid_viscosity: float = FLUID_VISCOSITY,
    check_mesh: bool = False,
    window=None,
) -> flowseq.DragForce:
    """A uniform fluid velocity on a grid slightly larger than the periodic box.

    Between two re-neighbourings LAMMPS lets atoms stray out of the periodic
    box by up to half the neighbour skin; the field's region reaches a tenth
    of the box beyond it so that they keep their drag.

    With ``window=(lo, hi)`` (an MPI rank's sub-domain) the ``DragForce``
    holds only the cells covering it, plus one halo cell, and keeps the
    global region: an atom of this rank that strays beyond its window is an
    error naming it (a real CFD field would be read the same way, with
    ``flowseq.read_field(path, window=(lo, hi), halo=1)``).
    """
    margin = 0.1 * box
    region = flowseq.Block(-margin, box + margin, -margin, box + margin, -margin, box + margin)
    grid = flowseq.Grid.from_region(region, (box + 2 * margin) / cells)
    u = np.broadcast_to(np.asarray(fluid_velocity, dtype=np.float64), grid.shape + (3,)).copy()
    field = flowseq.make_field(grid, {"U_fluid": u})
    if window is not None:
        from flowseq.window import select_window

        field = select_window(field, window, halo=1)
    model = flowseq.SchillerNaumann(fluid_viscosity=fluid_viscosity, fluid_density=fluid_density)
    return flowseq.DragForce(field, model, region=region, check_mesh=check_mesh)


def rank_window(lmp, radii: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """This rank's LAMMPS sub-domain widened by the neighbour skin (how far atoms may stray before migrating)."""
    skin = 0.5 * max(radii)
    lo = np.array(lmp.extract_global("sublo"), dtype=np.float64)
    hi = np.array(lmp.extract_global("subhi"), dtype=np.float64)
    return lo - skin, hi + skin


class DragCallback:
    """The ``fix external pf/callback`` function: flowseq drag on the local atoms.

    LAMMPS calls it on every MPI rank with that rank's ``nlocal`` atoms:
    positions ``x`` and the external-force buffer ``f`` are views into
    LAMMPS memory; velocities and radii are read with ``extract_atom``.
    The buffer ``f`` is not cleared between steps, so every call writes all
    of it.  The drag is evaluated at ``time = t_start + ntimestep * dt``
    (what a transient ``FlowSequence`` needs).

    ctypes swallows exceptions raised in a callback, so this one catches
    them: it records the first one, zeroes the force, and sets the LAMMPS
    internal variable :data:`STOP_VARIABLE` that a ``fix halt`` watches, so
    the run stops after the step; :func:`run` then raises.  With several
    ranks the stop flag is agreed on with an allreduce, so that every rank
    leaves the run loop at the same step.
    """

    def __init__(self, lmp, drag, dt: float, comm=None, t_start: float = 0.0):
        self.lmp = lmp
        self.drag = drag
        self.dt = float(dt)
        self.t_start = float(t_start)
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        self.error: BaseException | None = None
        self.error_step: int | None = None
        self.calls = 0
        self.nlocal_min: int | None = None
        self.nlocal_max: int | None = None

    def __call__(self, caller, ntimestep, nlocal, tag, x, f):
        self.calls += 1
        self.nlocal_min = nlocal if self.nlocal_min is None else min(self.nlocal_min, nlocal)
        self.nlocal_max = nlocal if self.nlocal_max is None else max(self.nlocal_max, nlocal)
        try:
            if self.error is None and nlocal > 0:
                v = self.lmp.numpy.extract_atom("v")[:nlocal]
                r = self.lmp.numpy.extract_atom("radius")[:nlocal]
                t = self.t_start + ntimestep * self.dt
                if f.flags.c_contiguous and f.flags.writeable and f.dtype == np.float64:
                    res = self.drag.compute(x, v, r, time=t, out=f)  # straight into LAMMPS' buffer
                    if res is not f:
                        f[:] = res
                else:
                    f[:] = self.drag.compute(x, v, r, time=t)
        except BaseException as exc:  # noqa: BLE001 -- ctypes would swallow it
            self.error = exc
            self.error_step = int(ntimestep)
        failed = self.error is not None
        if self.comm is not None:
            from mpi4py import MPI

            failed = bool(self.comm.allreduce(int(failed), op=MPI.MAX))
        if failed:
            if nlocal > 0:
                f[:] = 0.0
            self.lmp.set_internal_variable(STOP_VARIABLE, 1.0)


def lammps_script(
    *,
    box: float,
    radii: Sequence[float],
    gravity: float,
    dt: float,
) -> str:
    """The LAMMPS commands that set up the box, contacts, integrator and fixes (atoms come later).

    The contacts are soft (Hooke, ``k_n = 0.01`` N/m, mass-proportional
    damping): a 0.1 mm glass bead's contact lasts ~3 ms, a dozen time steps,
    so collisions stay stable at the time step chosen for the drag.  A
    study of collisions wants a stiffer spring and a smaller time step.
    """
    skin = 0.5 * max(radii)
    cutoff = 2.0 * max(radii) + skin
    return f"""
units si
atom_style sphere
atom_modify map array
boundary p p p
newton off
comm_modify vel yes
region box block 0 {box!r} 0 {box!r} 0 {box!r}
create_box {len(radii)} box
pair_style granular
pair_coeff * * hooke 0.01 50.0 tangential linear_nohistory 1.0 0.5 damping mass_velocity
neighbor {skin!r} bin
neigh_modify delay 0 every 1 check yes binsize {cutoff!r}
fix integrate all nve/sphere
fix gravity all gravity {gravity!r} vector 0 0 -1
fix drag all external pf/callback 1 1
variable {STOP_VARIABLE} internal 0
fix stop all halt 1 v_{STOP_VARIABLE} > 0.5 error soft
timestep {dt!r}
thermo 100
"""


def run(
    steps: int = 400,
    *,
    dt: float = 2.5e-4,
    n_side: int = 6,
    radii: Sequence[float] = RADII,
    fluid_velocity: Sequence[float] = FLUID_VELOCITY,
    fluid_density: float = FLUID_DENSITY,
    fluid_viscosity: float = FLUID_VISCOSITY,
    particle_density: float = PARTICLE_DENSITY,
    gravity: float = GRAVITY,
    box: float = BOX,
    drag=None,
    t_start: float = 0.0,
    quiet: bool = True,
    info: dict | None = None,
) -> np.ndarray:
    """Settle ``n_side**2`` particles through the fluid with LAMMPS for ``steps`` steps.

    Parameters
    ----------
    steps : int
        Number of LAMMPS time steps.
    dt : float
        Time step [s].
    n_side : int
        The particles stand on an ``n_side x n_side`` lattice of columns.
    radii : sequence of float
        Particle radii [m], assigned in turn by atom ID (:func:`atom_radii`).
    fluid_velocity : 3 floats
        Uniform fluid velocity [m/s].
    fluid_density, fluid_viscosity, particle_density, gravity : float
        [kg/m^3], kinematic [m^2/s], [kg/m^3], [m/s^2].
    box : float
        Edge of the periodic cubic box [m].
    drag : object with ``compute(positions, velocities, radii, time=)``, optional
        The drag to apply; by default :func:`make_drag` with the fluid above
        (with several MPI ranks, each on a window of its sub-domain).
        Any ``flowseq.DragForce`` works here, e.g. on a field read with
        ``flowseq.read_field`` or a transient ``flowseq.open_sequence``.
    t_start : float
        Time [s] of step 0, passed on as ``time = t_start + step * dt``.
    quiet : bool
        Silence LAMMPS' screen output.
    info : dict, optional
        Filled with this rank's ``rank``, callback ``calls`` and the fewest
        and most local atoms a call saw (``nlocal_min``, ``nlocal_max``).

    Returns
    -------
    numpy.ndarray
        Final velocities ``(n_side**2, 3)`` [m/s] in atom-ID order, the same on
        every MPI rank.

    Raises
    ------
    FlowseqError
        The drag callback raised: the message names the step and the error,
        which is the ``__cause__``.
    """
    lammps = load_lammps()
    comm = _world()
    share_cores(comm)
    args = ["-log", "none", "-nocite"] + (["-screen", "none"] if quiet else [])
    try:
        lmp = lammps.lammps(cmdargs=args, comm=comm) if comm is not None else lammps.lammps(cmdargs=args)
    except OSError as exc:
        raise RuntimeError(
            f"cannot load LAMMPS' shared library ({exc}); the lammps wheel needs the MPI library "
            'libmpi.so.12: pip install mpich (or "lammps[mpi]"), or put your MPI\'s lib folder on LD_LIBRARY_PATH'
        ) from exc
    try:
        reduced_g = gravity * (1.0 - fluid_density / particle_density)
        lmp.commands_string(lammps_script(box=box, radii=radii, gravity=reduced_g, dt=dt))
        if drag is None:
            # one rank alone holds the whole field; several hold a window of their sub-domain each
            window = rank_window(lmp, radii) if comm is not None and comm.Get_size() > 1 else None
            drag = make_drag(
                fluid_velocity, box=box, fluid_density=fluid_density, fluid_viscosity=fluid_viscosity, window=window
            )
        pos = initial_positions(n_side, box)
        n = len(pos)
        types = (np.arange(n) % len(radii)) + 1
        lmp.create_atoms(n, list(range(1, n + 1)), types.tolist(), pos.ravel().tolist())
        for t, r in enumerate(radii, start=1):
            # diameter first: ``set density`` computes the mass from the radius
            lmp.command(f"set type {t} diameter {2.0 * r!r}")
        lmp.command(f"set group all density {particle_density!r}")
        lmp.command("velocity all set 0.0 0.0 0.0")
        callback = DragCallback(lmp, drag, dt, comm, t_start=t_start)
        lmp.set_fix_external_callback("drag", callback)
        lmp.command(f"run {int(steps)}")
        if callback.error is not None or (comm is not None and lmp.extract_variable(STOP_VARIABLE) > 0.5):
            step = lmp.extract_global("ntimestep")
            err = callback.error
            if err is None:
                raise FlowseqError(f"LAMMPS run stopped at step {step}: the drag callback failed on another MPI rank")
            raise FlowseqError(
                f"LAMMPS run stopped at step {step}: the drag callback raised "
                f"{type(err).__name__} at step {callback.error_step}: {err}"
            ) from err
        v = np.ctypeslib.as_array(lmp.gather_atoms("v", 1, 3)).reshape(n, 3).copy()
        if info is not None:
            info.update(
                rank=comm.Get_rank() if comm is not None else 0,
                calls=callback.calls,
                nlocal_min=callback.nlocal_min,
                nlocal_max=callback.nlocal_max,
            )
    finally:
        lmp.close()
    return v


def terminal_velocity(
    radius: float,
    *,
    fluid_density: float = FLUID_DENSITY,
    fluid_viscosity: float = FLUID_VISCOSITY,
    particle_density: float = PARTICLE_DENSITY,
    gravity: float = GRAVITY,
) -> float:
    """Settling speed [m/s] where Schiller-Naumann drag balances buoyant weight.

    Notes
    -----
    Solves ``m g (1 - rho_f/rho_p) = 0.5 rho_f Cd(Re) pi r^2 v^2`` with
    ``Re = 2 r v / nu`` and ``Cd = max(0.44, 24/Re (1 + 0.15 Re^0.687))``.
    """
    from scipy.optimize import brentq

    m = 4.0 / 3.0 * np.pi * radius**3 * particle_density
    weight = m * gravity * (1.0 - fluid_density / particle_density)

    def balance(v):
        re = 2.0 * radius * v / fluid_viscosity
        cd = max(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))
        return 0.5 * fluid_density * cd * np.pi * radius**2 * v**2 - weight

    return brentq(balance, 1e-12, 100.0, xtol=1e-15, rtol=1e-14)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="LAMMPS time steps (default 400)")
    parser.add_argument("--dt", type=float, default=2.5e-4, help="time step [s] (default 2.5e-4)")
    parser.add_argument("--n-side", type=int, default=6, help="particles per lattice side (default 6)")
    parser.add_argument("-o", "--output", help="write the final velocities (N, 3) [m/s] to this .npy file")
    parser.add_argument("--force", action="store_true", help="overwrite --output")
    parser.add_argument("--verbose", action="store_true", help="show LAMMPS' own output")
    args = parser.parse_args(argv)
    info: dict = {}
    try:
        v = run(args.steps, dt=args.dt, n_side=args.n_side, quiet=not args.verbose, info=info)
    except FlowseqError as exc:
        print(f"lammps_drag.py: error: {exc}", file=sys.stderr)
        return 1
    comm = _world()
    infos = comm.gather(info, root=0) if comm is not None else [info]
    if comm is not None and comm.Get_rank() != 0:
        return 0
    if args.output:
        from flowseq.io._atomic import atomic_output

        with atomic_output(args.output, force=args.force) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, v)
    r = atom_radii(len(v))
    print(f"{len(v)} particles after {args.steps} steps of {args.dt} s; fluid velocity {FLUID_VELOCITY} m/s")
    for i in infos:
        print(f"rank {i['rank']}: {i['calls']} callback calls, {i['nlocal_min']}..{i['nlocal_max']} local atoms")
    print(f"{'radius [m]':>12} {'vx mean':>12} {'vz mean':>12} {'vz analytic':>12} {'rel. error':>10}")
    for radius in RADII:
        sel = r == radius
        vt = terminal_velocity(radius)
        vz = v[sel, 2].mean()
        print(f"{radius:12.3e} {v[sel, 0].mean():12.6f} {vz:12.6f} {-vt:12.6f} {abs(vz + vt) / vt:10.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
