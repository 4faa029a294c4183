"""Drag split over 2 MPI ranks, each reading only its slab's window (examples/mpi_drag.py).

The gathered forces must equal a single-process computation on the whole
field bit for bit; without the halo the cells beyond a slab's face are
missing and particles near the cut get different forces.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flowseq

pytest.importorskip("mpi4py")
try:
    from mpi4py import MPI  # noqa: F401 -- loads the MPI library (the mpich wheel's)
except (ImportError, RuntimeError) as exc:  # mpi4py installed without any MPI library
    pytest.skip(f"mpi4py finds no MPI library ({exc}); pip install mpich", allow_module_level=True)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mpi_drag.py"
NU, RHO = 1.0e-3, 1000.0


def _mpiexec():
    local = Path(sys.executable).parent / "mpiexec"
    return str(local) if local.exists() else shutil.which("mpiexec")


MPIEXEC = _mpiexec()
needs_mpiexec = pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (pip install mpich)")


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("mpi_drag_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def case(tmp_path):
    """A random velocity field on 16 x 8 x 8 cells and 300 particles, a third of them near the cut x = 0.5."""
    rng = np.random.default_rng(7)
    grid = flowseq.Grid((0.0, 0.0, 0.0), (1.0, 0.5, 0.5), (16, 8, 8))
    u = rng.normal(0.0, 0.5, size=grid.shape + (3,))
    field_path = tmp_path / "field.nc"
    flowseq.write_field(flowseq.make_field(grid, {"U_fluid": u}), field_path)
    n = 300
    pos = rng.uniform(grid.lo, grid.hi, size=(n, 3))
    h = grid.spacing[0]
    pos[: n // 3, 0] = rng.uniform(0.5 - h, 0.5 + h, size=n // 3)  # both sides of the cut
    pos[0, 0] = 0.5  # exactly on it
    vel = rng.normal(0.0, 0.2, size=(n, 3))
    radii = rng.uniform(1e-4, 5e-3, size=n)
    particles = tmp_path / "particles.npz"
    np.savez(particles, positions=pos, velocities=vel, radii=radii)
    return field_path, particles, pos, vel, radii, grid


def serial_forces(field_path, pos, vel, radii, grid):
    ds = flowseq.read_field(field_path)
    region = flowseq.Block(grid.lo[0], grid.hi[0], grid.lo[1], grid.hi[1], grid.lo[2], grid.hi[2])
    model = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)
    return flowseq.DragForce(ds, model, region=region).compute(pos, vel, radii)


def run_example(*args, timeout=120):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [MPIEXEC, "-n", "2", sys.executable, str(EXAMPLE), *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, stdin=subprocess.DEVNULL)


def test_slab_owner_by_hand(example):
    edges = np.array([0.0, 0.5, 1.0])
    x = np.array([0.0, 0.49, 0.5, 1.0, -1.0, 2.0])
    assert example.slab_owner(x, edges).tolist() == [0, 0, 1, 1, 0, 1]
    grid = flowseq.Grid((0.0, 0.0, 0.0), (1.0, 0.5, 0.5), (16, 8, 8))
    lo, hi = example.slab_window(grid, example.slab_edges(grid, 2), 1)
    assert lo.tolist() == [0.5, 0.0, 0.0] and hi.tolist() == [1.0, 0.5, 0.5]


@needs_mpiexec
def test_two_ranks_equal_one_process_bit_for_bit(case, tmp_path):
    field_path, particles, pos, vel, radii, grid = case
    out = tmp_path / "forces.npy"
    proc = run_example(field_path, particles, "-o", out, "--viscosity", NU, "--density", RHO)
    assert proc.returncode == 0, proc.stderr
    forces = np.load(out)
    want = serial_forces(field_path, pos, vel, radii, grid)
    assert np.count_nonzero(np.all(want == 0.0, axis=1)) == 0  # every particle is in the region
    assert np.array_equal(forces, want)
    # each rank read its 8 x-cells plus one halo cell on the cut side, all of y and z
    lines = sorted(ln for ln in proc.stdout.splitlines() if ln.startswith("rank "))
    assert lines == [
        f"rank 0: {np.count_nonzero(pos[:, 0] < 0.5)} particles, read (9, 8, 8) of (16, 8, 8) cells",
        f"rank 1: {np.count_nonzero(pos[:, 0] >= 0.5)} particles, read (9, 8, 8) of (16, 8, 8) cells",
    ]


@needs_mpiexec
def test_without_halo_the_cut_is_an_error_or_zero(case, tmp_path):
    # halo 0: a particle in the half cell next to the cut needs the centre beyond it, which the
    # rank did not read.  By default that is an error naming the particle; with --outside zero
    # it gets zero force, and every other particle keeps the whole field's force bit for bit
    field_path, particles, pos, vel, radii, grid = case
    out = tmp_path / "forces.npy"
    proc = run_example(field_path, particles, "-o", out, "--viscosity", NU, "--density", RHO, "--halo", 0)
    assert proc.returncode != 0
    assert "is inside the drag region but outside the field's window" in proc.stderr
    assert not out.exists()
    proc = run_example(
        field_path, particles, "-o", out, "--viscosity", NU, "--density", RHO, "--halo", 0, "--outside", "zero"
    )
    assert proc.returncode == 0, proc.stderr
    forces = np.load(out)
    want = serial_forces(field_path, pos, vel, radii, grid)
    h = grid.spacing[0]
    zeroed = np.all(forces == 0.0, axis=1)
    near_cut = np.abs(pos[:, 0] - 0.5) < h / 2
    assert zeroed.any() and not zeroed[~near_cut].any()
    assert np.array_equal(forces[~zeroed], want[~zeroed])


@needs_mpiexec
def test_no_argument_demo_checks_itself(tmp_path):
    # mpiexec -n 2 python examples/mpi_drag.py: the bundled periodic vortex sample (spacing 0.01),
    # checked against one process by the example itself, forces written under a new name here
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [MPIEXEC, "-n", "2", sys.executable, str(EXAMPLE)]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path, stdin=subprocess.DEVNULL
    )
    assert proc.returncode == 0, proc.stderr
    assert "the forces equal the single-process result bit for bit" in proc.stdout
    forces = np.load(tmp_path / "mpi_drag_forces.npy")
    assert forces.shape == (2000, 3) and np.all(np.isfinite(forces)) and np.any(forces != 0.0)
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path, stdin=subprocess.DEVNULL
    )
    assert proc.returncode == 0 and (tmp_path / "mpi_drag_forces_1.npy").exists()  # never overwrites


def test_one_rank_in_process_equals_serial(case, example):
    from mpi4py import MPI

    field_path, particles, pos, vel, radii, grid = case
    model = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)
    forces, info = example.distributed_drag(field_path, pos, vel, radii, model, comm=MPI.COMM_SELF)
    assert info["cells"] == (16, 8, 8)
    assert np.array_equal(forces, serial_forces(field_path, pos, vel, radii, grid))


def test_missing_particle_array_is_an_error(tmp_path, example):
    bad = tmp_path / "p.npz"
    np.savez(bad, positions=np.zeros((2, 3)), radii=np.ones(2))
    with pytest.raises(flowseq.FlowseqError, match=r"p.npz: no array 'velocities'; the file needs positions"):
        example.read_particles(bad)


@needs_mpiexec
def test_missing_field_stops_every_rank(case, tmp_path):
    _, particles, *_ = case
    proc = run_example(tmp_path / "nope.nc", particles, "-o", tmp_path / "f.npy", "--viscosity", NU, "--density", RHO)
    assert proc.returncode != 0
    assert "nope.nc: no such field file" in proc.stderr
    assert not (tmp_path / "f.npy").exists()


class FakeComm:
    """Stands in for one rank of a communicator; ranks run one after another, root last."""

    def __init__(self, rank, size, parts):
        self.rank, self.size, self.parts = rank, size, parts

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size

    def gather(self, obj, root=0):
        self.parts.append(obj)
        return list(self.parts) if self.rank == root else None


@pytest.mark.parametrize(
    "region, options",
    [
        pytest.param(flowseq.Sphere(0.5, 0.25, 0.25, 0.2), {}, id="sphere-across-the-cut"),
        pytest.param(flowseq.Cylinder("x", 0.25, 0.25, 0.15, 0.3, 0.9), {"interpolate_run": False}, id="cylinder-bins"),
        pytest.param(flowseq.Block(0.1, 0.6, 0.0, 0.5, 0.1, 0.4), {"attenuate": 0.5}, id="block-attenuated"),
    ],
)
def test_three_ranks_any_region_equal_serial(case, example, region, options):
    # the decomposition logic, in process: three slab ranks run one after another
    field_path, particles, pos, vel, radii, grid = case
    model = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)
    parts = []
    for rank in (1, 2, 0):
        forces, info = example.distributed_drag(
            field_path, pos, vel, radii, model, region=region, comm=FakeComm(rank, 3, parts), **options
        )
        assert info["cells"][0] < 16
    want = flowseq.DragForce(flowseq.read_field(field_path), model, region=region, **options).compute(pos, vel, radii)
    inside = region.contains(pos)
    assert 0 < inside.sum() < len(pos)
    assert np.all(want[~inside] == 0.0) and np.all(np.any(want[inside] != 0.0, axis=1))
    assert np.array_equal(forces, want)


def test_region_beyond_the_grid_is_an_error(case, example):
    field_path, particles, pos, vel, radii, grid = case
    model = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)
    msg = r"reaches beyond the field's grid: its bounding box is .*use a smaller region"
    with pytest.raises(flowseq.FlowseqError, match=msg):
        example.distributed_drag(
            field_path, pos, vel, radii, model, region=flowseq.Sphere(0.9, 0.25, 0.25, 0.2), comm=FakeComm(0, 1, [])
        )


@needs_mpiexec
def test_existing_output_is_refused(case, tmp_path):
    field_path, particles, *_ = case
    out = tmp_path / "forces.npy"
    out.write_bytes(b"keep me")
    proc = run_example(field_path, particles, "-o", out, "--viscosity", NU, "--density", RHO)
    assert proc.returncode != 0
    assert "forces.npy exists; pass force=True (or --force) to overwrite it" in proc.stderr
    assert out.read_bytes() == b"keep me"


def test_hdf5_field_two_ranks_equal_serial(case, example, tmp_path):
    # the same field as HDF5: the window read and the header-only grid work there too
    field_path, particles, pos, vel, radii, grid = case
    h5 = tmp_path / "field.h5"
    flowseq.write_field(flowseq.read_field(field_path), h5)
    model = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)
    parts = []
    example.distributed_drag(h5, pos, vel, radii, model, comm=FakeComm(1, 2, parts))
    forces, info = example.distributed_drag(h5, pos, vel, radii, model, comm=FakeComm(0, 2, parts))
    assert info["cells"] == (9, 8, 8)
    assert np.array_equal(forces, serial_forces(field_path, pos, vel, radii, grid))
