"""Benchmark of FluidForces.compute against DragForce.compute, in the same run.

Field 128^3 (U float64, random), 10^6 particles at random positions,
Schiller-Naumann, constant density.  Prints the ratios (targets of issue 16):

- drag alone through ``FluidForces`` vs ``DragForce`` (target <= 1.05);
- every term on (Saffman-Mei lift, Rubinow-Keller Magnus, pressure gradient
  from the velocity, added mass, torque) vs ``DragForce`` (target <= 2.5);
- each term alone vs ``DragForce`` (for reading where the time goes);
- a transient 2-frame linear sequence, every term on (the time derivative
  from the blend's rate weights) vs its ``DragForce``;
- every term in a rotating region (MRF) holding every particle vs
  ``DragForce`` with the same region.

The machine is shared and noisy: the variants are timed round-robin and
every timing is the median of several rounds.

Run:  python benchmarks/bench_forces.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import flowseq
from flowseq.sequence import sequence_from_dataset


def timed_round_robin(fns: dict, rounds: int) -> dict:
    """Median wall time of each callable, calling them in turn ``rounds`` times."""
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="64^3 and 10^5 particles")
    opts = ap.parse_args()
    n_side, n = (64, 100_000) if opts.quick else (128, 1_000_000)
    rng = np.random.default_rng(0)
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (n_side,) * 3)
    u = rng.normal(size=grid.shape + (3,))
    ds = flowseq.make_field(grid, {"U_fluid": u})
    region = flowseq.Block(0, 1, 0, 1, 0, 1)
    law = flowseq.SchillerNaumann(1e-6, 1000.0)
    pos = rng.uniform(0, 1, (n, 3))
    vel = rng.normal(size=(n, 3))
    rad = rng.uniform(1e-5, 1e-3, n)
    omp = rng.normal(size=(n, 3))
    every = dict(
        lift=flowseq.SaffmanMei(),
        magnus=flowseq.RubinowKeller(),
        pressure_gradient=True,
        added_mass=0.5,
        torque=True,
    )
    drag = flowseq.DragForce(ds, law, region=region)
    alone = flowseq.FluidForces(ds, law, region=region)
    full = flowseq.FluidForces(ds, law, region=region, **every)
    singles = {k: flowseq.FluidForces(ds, law, region=region, **{k: v}) for k, v in every.items()}
    fns = {
        "DragForce": lambda: drag.compute(pos, vel, rad),
        "FluidForces drag alone": lambda: alone.compute(pos, vel, rad),
        "FluidForces all terms": lambda: full.compute(pos, vel, rad, angular_velocities=omp),
    }
    for k, ff in singles.items():
        fns[f"  {k} alone"] = lambda ff=ff: ff.compute(pos, vel, rad, angular_velocities=omp)
    seq = sequence_from_dataset(
        flowseq.make_field(grid, {"U_fluid": np.stack([u, u[::-1]])}, time=[0.0, 1.0]), blend="kernel"
    )
    sdrag = flowseq.DragForce(seq, law, region=region)
    sfull = flowseq.FluidForces(seq, law, region=region, **every)
    fns["DragForce, 2-frame sequence"] = lambda: sdrag.compute(pos, vel, rad, time=0.3)
    fns["FluidForces all terms, 2-frame sequence"] = lambda: sfull.compute(
        pos, vel, rad, time=0.3, angular_velocities=omp
    )
    # a rotor holding every particle (its axis through the box's centre): the field read where the frozen
    # rotor is, the kinematics turned into the lab's; against DragForce with the same rotor
    rotor = flowseq.MRF(flowseq.Cylinder("z", 0.5, 0.5, 0.75, -0.1, 1.1), 3.0, velocity="relative")
    mdrag = flowseq.DragForce(ds, law, region=region, mrf=rotor)
    mfull = flowseq.FluidForces(ds, law, region=region, mrf=rotor, **every)
    fns["DragForce, MRF"] = lambda: mdrag.compute(pos, vel, rad, time=0.3)
    fns["FluidForces all terms, MRF"] = lambda: mfull.compute(pos, vel, rad, time=0.3, angular_velocities=omp)
    for fn in fns.values():  # compile and warm up
        fn()
    t = timed_round_robin(fns, 3 if opts.quick else 7)
    base = t["DragForce"]
    print(f"field {n_side}^3 float64, {n:.0e} particles; DragForce.compute {base * 1e3:.1f} ms")
    for k, v in t.items():
        ref = t["DragForce, 2-frame sequence"] if "sequence" in k else t["DragForce, MRF"] if "MRF" in k else base
        print(f"{k:45s} {v * 1e3:8.1f} ms   ratio {v / ref:5.2f}")
    print(
        f"targets: drag alone <= 1.05 (got {t['FluidForces drag alone'] / base:.2f}), "
        f"all terms <= 2.5 (got {t['FluidForces all terms'] / base:.2f})"
    )


if __name__ == "__main__":
    main()
