"""Benchmark of DragForce.compute with every particle inside an MRF region.

Field 128^3 (U float64, random) on the unit cube, 10^6 particles at random
positions inside the cylinder ``Cylinder("z", 0.5, 0.5, 0.45, 0, 1)``,
Schiller-Naumann, constant density.  The baseline is the same DragForce
without the MRF, on the same particles; the two are timed round-robin
(interleaved) in the same process and each is the median of several rounds.

Target: MRF throughput >= 0.7 x the non-MRF throughput.

The machine is shared: the 1-minute load average is printed before and after.

Run:  /work/venv/bin/python benchmarks/bench_mrf.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def build(n_cells: int, n_particles: int, seed: int = 0):
    import flowseq

    rng = np.random.default_rng(seed)
    grid = flowseq.Grid((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (n_cells,) * 3)
    field = flowseq.make_field(grid, {"U_fluid": rng.normal(size=grid.shape + (3,))})
    cyl = flowseq.Cylinder("z", 0.5, 0.5, 0.45, 0.0, 1.0)
    # uniform in the cylinder: radius ~ sqrt(U), angle uniform
    r = 0.45 * np.sqrt(rng.random(n_particles)) * 0.999
    a = 2 * np.pi * rng.random(n_particles)
    pos = np.column_stack([0.5 + r * np.cos(a), 0.5 + r * np.sin(a), rng.random(n_particles)])
    assert cyl.contains(pos).all()
    vel = rng.normal(size=(n_particles, 3))
    rad = 1e-3 * (0.5 + rng.random(n_particles))
    law = flowseq.SchillerNaumann(fluid_viscosity=2e-4, fluid_density=1000.0)
    region = flowseq.Block(0, 1, 0, 1, 0, 1)
    plain = flowseq.DragForce(field, law, region=region)
    mrf = flowseq.DragForce(field, law, region=region, mrf=flowseq.MRF(cyl, 3.0))
    return plain, mrf, pos, vel, rad


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="32^3 field, 10^5 particles, fewer rounds")
    args = parser.parse_args(argv)
    n_cells, n_part, rounds = (32, 100_000, 5) if args.quick else (128, 1_000_000, 11)

    load0 = os.getloadavg()
    plain, mrf, pos, vel, rad = build(n_cells, n_part)
    out = np.empty((n_part, 3))
    t = 0.37  # any time: the rotation angle is 3 * 0.37 rad
    # warm-up (JIT / numba cache load)
    plain.compute(pos, vel, rad, out=out)
    mrf.compute(pos, vel, rad, time=t, out=out)

    times = {"no MRF": [], "MRF": []}
    for _ in range(rounds):
        t0 = time.perf_counter()
        plain.compute(pos, vel, rad, out=out)
        times["no MRF"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        mrf.compute(pos, vel, rad, time=t, out=out)
        times["MRF"].append(time.perf_counter() - t0)
    load1 = os.getloadavg()

    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"field {n_cells}^3 float64, {n_part} particles (all inside the MRF cylinder), Schiller-Naumann")
    print(f"load average (1 min) before {load0[0]:.2f}, after {load1[0]:.2f}; cores {os.cpu_count()}")
    for k, v in med.items():
        print(
            f"  {k:7s} median {v * 1e3:8.2f} ms  ({n_part / v / 1e6:6.2f} Mparticles/s)  "
            f"[min {min(times[k]) * 1e3:.2f} ms, {rounds} rounds]"
        )
    ratio = med["no MRF"] / med["MRF"]
    print(f"MRF / no-MRF throughput ratio: {ratio:.3f}  (target >= 0.7)")


if __name__ == "__main__":
    main()
