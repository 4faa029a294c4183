"""LAMMPS drives flowseq's drag through ``fix external pf/callback`` (examples/lammps_drag.py).

The particles settle through a uniform cross flow; they must reach the
fluid's horizontal velocity and the Schiller-Naumann terminal settling
speed, computed here independently with ``scipy.optimize.brentq``.
"""

from __future__ import annotations

import importlib.util
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lammps")
brentq = pytest.importorskip("scipy.optimize").brentq

from flowseq.errors import FlowseqError, MeshCheckError  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "lammps_drag.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("lammps_drag_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def schiller_naumann_terminal(radius, rho_f, nu, rho_p, g):
    """v with m g (1 - rho_f/rho_p) = 0.5 rho_f Cd(Re) pi r^2 v^2, Cd Schiller-Naumann."""
    volume = 4.0 / 3.0 * math.pi * radius**3

    def balance(v):
        re = 2.0 * radius * v / nu
        cd = max(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))
        return 0.5 * rho_f * cd * math.pi * radius**2 * v * v - volume * rho_p * g * (1.0 - rho_f / rho_p)

    return brentq(balance, 1e-9, 10.0, xtol=1e-14, rtol=1e-13)


# water, glass beads of three sizes, a 2 cm/s cross flow (SI units)
RHO_F, NU, RHO_P, G = 1000.0, 1.0e-6, 2500.0, 9.81
RADII = (1.0e-4, 1.5e-4, 2.0e-4)
U = (0.02, 0.0, 0.0)


def expected_velocities(n):
    radii = np.asarray(RADII)[np.arange(n) % len(RADII)]
    vt = np.array([schiller_naumann_terminal(r, RHO_F, NU, RHO_P, G) for r in radii])
    return np.column_stack([np.full(n, U[0]), np.zeros(n), -vt])


def test_terminal_velocity_hand_check():
    # Stokes regime sanity check of the test's own solver: a tiny bead at Re << 1
    # settles at 2/9 (rho_p - rho_f) g r^2 / (nu rho_f) / (1 + 0.15 Re^0.687)
    r = 1.0e-5
    v = schiller_naumann_terminal(r, RHO_F, NU, RHO_P, G)
    stokes = 2.0 / 9.0 * (RHO_P - RHO_F) * G * r**2 / (NU * RHO_F)
    re = 2 * r * v / NU
    assert v == pytest.approx(stokes / (1 + 0.15 * re**0.687), rel=1e-9)


def test_particles_reach_terminal_velocity(example):
    info = {}
    v = example.run(
        400,
        dt=2.5e-4,
        n_side=5,
        radii=RADII,
        fluid_velocity=U,
        fluid_density=RHO_F,
        fluid_viscosity=NU,
        particle_density=RHO_P,
        gravity=G,
        info=info,
    )
    assert v.shape == (25, 3)
    want = expected_velocities(25)
    # settling speeds differ by radius: 0.023, 0.040, 0.057 m/s
    assert np.unique(np.round(want[:, 2], 4)).size == 3
    # 0.1 s is 10+ relaxation times: within 1e-4 of the terminal velocity
    np.testing.assert_allclose(v[:, 2], want[:, 2], rtol=1e-4)
    np.testing.assert_allclose(v[:, 0], want[:, 0], rtol=1e-4)
    np.testing.assert_allclose(v[:, 1], 0.0, atol=1e-9)
    # the callback ran every step (plus once in the run's setup) and saw every atom
    assert info["calls"] == 401
    assert info["nlocal_min"] == info["nlocal_max"] == 25


def test_no_drag_means_free_fall(example):
    # with a fluid density of 0 there is no drag and no buoyancy: v_z = -g t exactly
    steps, dt = 50, 1.0e-4

    class NoDrag:
        def compute(self, positions, velocities, radii, time=None, out=None):
            return np.zeros_like(positions)

    v = example.run(steps, dt=dt, n_side=3, fluid_density=0.0, drag=NoDrag())
    np.testing.assert_allclose(v[:, 2], -G * steps * dt, rtol=1e-12)
    np.testing.assert_allclose(v[:, :2], 0.0, atol=0)


def test_callback_gets_the_time_of_each_step(example):
    # the callback runs once in the run's setup (step 0), then once per step
    class Recorder:
        def __init__(self):
            self.times = []

        def compute(self, positions, velocities, radii, time=None, out=None):
            self.times.append(time)
            out[:] = 0.0
            return out

    rec = Recorder()
    example.run(4, dt=1.0e-3, t_start=2.0, n_side=2, drag=rec)
    assert rec.times == [2.0 + k * 1.0e-3 for k in range(5)]


def test_callback_error_stops_the_run(example):
    # bins of 0.3 mm are smaller than the 0.4 mm beads: check_mesh raises inside the
    # callback, which ctypes would swallow; run() must stop LAMMPS and raise it
    drag = example.make_drag(U, cells=40, fluid_density=RHO_F, fluid_viscosity=NU, check_mesh=True)
    msg = r"LAMMPS run stopped at step 1: the drag callback raised MeshCheckError at step 0: check_mesh"
    with pytest.raises(FlowseqError, match=msg) as err:
        example.run(300, n_side=3, drag=drag)
    assert isinstance(err.value.__cause__, MeshCheckError)


def _mpiexec():
    local = Path(sys.executable).parent / "mpiexec"
    return str(local) if local.exists() else shutil.which("mpiexec")


def test_lammps_on_two_ranks(tmp_path):
    pytest.importorskip("mpi4py")
    mpiexec = _mpiexec()
    if mpiexec is None:
        pytest.skip("no mpiexec (pip install mpich)")
    out = tmp_path / "v.npy"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [mpiexec, "-n", "2", sys.executable, str(EXAMPLE), "--steps", "300", "--n-side", "6", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stderr
    v = np.load(out)
    np.testing.assert_allclose(v[:, 2], expected_velocities(36)[:, 2], rtol=1e-3)
    np.testing.assert_allclose(v[:, 0], U[0], rtol=1e-3)
    # each rank's callback saw only its own atoms: fewer than all, together all
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("rank ")]
    assert len(lines) == 2, proc.stdout
    for ln in lines:
        lo, hi = ln.split(", ")[1].split(" ")[0].split("..")
        assert 0 < int(lo) <= int(hi) < 36, ln


DRIVER = """
import importlib.util, sys
import numpy as np
from mpi4py import MPI
from flowseq.errors import MeshCheckError
spec = importlib.util.spec_from_file_location("ex", sys.argv[1])
ex = importlib.util.module_from_spec(spec); spec.loader.exec_module(ex)
rank = MPI.COMM_WORLD.Get_rank()

class FailsOnRank1:
    calls = 0
    def compute(self, positions, velocities, radii, time=None, out=None):
        self.calls += 1
        if rank == 1 and self.calls > 20:
            raise MeshCheckError("made to fail on rank 1")
        return np.zeros_like(positions)

try:
    ex.run(300, n_side=4, drag=FailsOnRank1())
except Exception as exc:
    with open(f"{sys.argv[2]}/rank{rank}.txt", "w") as fh:
        fh.write(f"{type(exc).__name__}: {exc} | cause {exc.__cause__!r}")
"""


def test_error_on_one_rank_stops_every_rank(tmp_path):
    # only rank 1's callback fails; without the allreduce rank 0 would run on alone and hang
    pytest.importorskip("mpi4py")
    mpiexec = _mpiexec()
    if mpiexec is None:
        pytest.skip("no mpiexec (pip install mpich)")
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    proc = subprocess.run(
        [mpiexec, "-n", "2", sys.executable, str(driver), str(EXAMPLE), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "rank0.txt").read_text() == (
        "FlowseqError: LAMMPS run stopped at step 20: the drag callback failed on another MPI rank | cause None"
    )
    assert (tmp_path / "rank1.txt").read_text() == (
        "FlowseqError: LAMMPS run stopped at step 20: the drag callback raised MeshCheckError at step 20: "
        "made to fail on rank 1 | cause MeshCheckError('made to fail on rank 1')"
    )
