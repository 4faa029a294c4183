"""Benchmark: flowseq.track per step vs the drag evaluations it cannot avoid.

Baseline ("2 x DragForce.compute"): two calls of DragForce.compute per step
(the exponential midpoint scheme evaluates the drag twice per step) on the
same particles, field and times.  Prints track time / baseline time: the
cost of everything else (fluid velocity sampling for the relaxation rates,
the exponential update, region checks, recording).

    python benchmarks/bench_track.py [N]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from flowseq import Block
from flowseq.tracking import sample_drag, seed_particles, track


def main(n: int = 100_000, steps: int = 20, dt: float = 0.005) -> None:
    drag = sample_drag()
    pos, _, rad = seed_particles(Block(0.02, 0.30, 0.01, 0.15, 0.01, 0.11), n, (40e-6, 160e-6), seed=1)
    vel = drag.fluid_velocity(pos, time=0.0)
    track(drag, pos[:10], vel[:10], rad[:10], 2500.0, t_end=2 * dt, dt=dt)  # warm up (numba, frames)
    out = np.empty_like(pos)

    def baseline():
        for k in range(steps):
            drag.compute(pos, vel, rad, time=k * dt, out=out)
            drag.compute(pos, vel, rad, time=(k + 0.5) * dt, out=out)

    def tracked_run():
        track(drag, pos, vel, rad, 2500.0, t_end=steps * dt, dt=dt, output_every=10**9)

    base, tracked = [], []
    for _ in range(3):  # interleaved, best of 3: the machine is shared
        for fn, acc in ((baseline, base), (tracked_run, tracked)):
            t0 = time.perf_counter()
            fn()
            acc.append(time.perf_counter() - t0)
    base, tracked = min(base), min(tracked)
    print(
        f"N = {n}, {steps} steps: track {tracked / steps * 1e3:.1f} ms/step, "
        f"baseline 2 x DragForce.compute {base / steps * 1e3:.1f} ms/step"
    )
    print(f"ratio track / (2 x DragForce.compute) = {tracked / base:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
