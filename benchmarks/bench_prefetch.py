"""Hidden frame loads: the background prefetch of a FlowSequence.

Particles are stepped through a sequence of NetCDF frames at dt = 1/10 of
the frame spacing (a frame switch every 10 steps), with drag computed every
step.  The mean step time is compared, in one process, over the same steps:

* baseline: an in-memory *steady* field (frame 0);
* transient from files, prefetch on (the target: within 1.2x of the baseline
  when a frame loads faster than the 10 steps between switches compute);
* transient from files, prefetch off;
* transient with every frame already in memory (no I/O at all): the cost of
  blending two frames instead of reading one, which no prefetch can hide;
* the transient runs again with ``blend="grid"`` (frames blended once per
  time on the grid, one frame handed to the kernel).

Run:  /work/venv/bin/python benchmarks/bench_prefetch.py [--frames 12] [--cells 96] [--n 50000]

The default sizes make a frame's load (~20 MB NetCDF) a sizeable part of,
but shorter than, the compute between two frame switches.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import flowseq
from flowseq.field import make_field
from flowseq.grid import Grid
from flowseq.io.writer import open_frame_writer
from flowseq.sequence import open_sequence, sequence_from_dataset

SPACING = 0.1
STEPS_PER_FRAME = 10


def make_frames(folder: Path, nframes: int, grid: Grid) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(0)
    u = rng.normal(size=grid.shape + (3,))
    first = folder / "u0000.nc"
    with open_frame_writer(first, grid, {"U_fluid": 3}, nframes=1) as w:
        w.write(0.0, {"U_fluid": u})
    for k in range(1, nframes):
        shutil.copyfile(first, folder / f"u{k:04d}.nc")
    seq = folder / "seq.txt"
    seq.write_text("".join(f"{SPACING * k!r} u{k:04d}.nc\n" for k in range(nframes)))
    return seq, u


def run(field, steps: int, pos, vel, rad, transient: bool) -> np.ndarray:
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    drag = flowseq.DragForce(field, model=law, region=flowseq.Block(0, 1, 0, 1, 0, 1))
    out = np.empty_like(pos)
    dt = SPACING / STEPS_PER_FRAME
    for t in (0.5 * dt, 0.0):  # warm-up: JIT (blends and exact frames), first frames
        drag.compute(pos, vel, rad, time=t if transient else None, out=out)
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        drag.compute(pos, vel, rad, time=(k * dt if transient else None), out=out)
        times[k] = time.perf_counter() - t0
    return times


ROUNDS = 2


def _keep(results: dict, key, arr: np.ndarray, stats) -> None:
    """Keep the round with the lowest mean step time."""
    if key not in results or arr.mean() < results[key][0].mean():
        results[key] = (arr, stats)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--cells", type=int, default=96)
    ap.add_argument("--n", type=int, default=50_000)
    args = ap.parse_args(argv)
    grid = Grid((0, 0, 0), (1, 1, 1), (args.cells,) * 3)
    rng = np.random.default_rng(1)
    pos = rng.uniform(0.01, 0.99, (args.n, 3))
    vel = rng.normal(size=(args.n, 3))
    rad = np.full(args.n, 1e-3)
    steps = (args.frames - 1) * STEPS_PER_FRAME
    with tempfile.TemporaryDirectory() as tmp:
        seqfile, u0 = make_frames(Path(tmp), args.frames, grid)
        steady = make_field(grid, {"U_fluid": u0})
        with open_sequence(seqfile, prefetch=False) as probe:  # a frame's load time (page cache warm)
            probe.frame_arrays(0)
            nprobe = min(5, args.frames - 1)
            t0 = time.perf_counter()
            for k in range(1, nprobe + 1):
                probe.frame_arrays(k)
            load = (time.perf_counter() - t0) / nprobe
        with open_sequence(seqfile) as seq:
            ds = seq.dataset.load()
        # every configuration runs once per round, rounds interleaved, best round kept:
        # machine noise (other jobs, clock ramp) hits all of them alike
        results: dict = {}
        for _ in range(ROUNDS):
            arr = run(steady, steps, pos, vel, rad, transient=False)
            _keep(results, "steady", arr, None)
            for blend in ("kernel", "grid"):
                for prefetch in (True, False):
                    with open_sequence(seqfile, prefetch=prefetch, blend=blend) as seq:
                        arr = run(seq, steps, pos, vel, rad, transient=True)
                        _keep(results, (blend, prefetch), arr, seq.stats.as_dict())
            _keep(results, "memory", run(sequence_from_dataset(ds), steps, pos, vel, rad, transient=True), None)
    base = results.pop("steady")[0]
    mem = results.pop("memory")[0]
    b = base.mean()
    print(
        f"[prefetch] {args.frames} frames of {args.cells}^3, {args.n:.0e} particles, {steps} steps, "
        f"a frame switch every {STEPS_PER_FRAME} steps"
    )
    print(f"  frame load time                        : {load * 1e3:8.1f} ms")
    print(
        f"  compute between switches (steady x{STEPS_PER_FRAME}) : {b * STEPS_PER_FRAME * 1e3:8.1f} ms"
        f"  -> load {'<' if load < b * STEPS_PER_FRAME else '>='} compute"
    )
    print(f"  mean step, steady in-memory (baseline) : {b * 1e3:8.2f} ms")
    for (blend, prefetch), (arr, st) in results.items():
        label = f"files, blend={blend!r:8} prefetch {'on ' if prefetch else 'off'}"
        print(
            f"  mean step, {label}: {arr.mean() * 1e3:8.2f} ms  ratio {arr.mean() / b:5.2f}x  "
            f"(max step {arr.max() * 1e3:.1f} ms; waits {st['waits']}, prefetched {st['prefetch_loads']})"
        )
    print(
        f"  mean step, all frames in memory, blend='kernel'       : {mem.mean() * 1e3:8.2f} ms  "
        f"ratio {mem.mean() / b:5.2f}x  (the cost of blending 2 frames per particle; no I/O)"
    )
    on_k, on_g = results["kernel", True][0].mean(), results["grid", True][0].mean()
    print(f"  ratio prefetch on / steady, blend='kernel'            : {on_k / b:6.2f}x   (target <= 1.2x)")
    print(f"  ratio prefetch on / steady, blend='grid'              : {on_g / b:6.2f}x   (target <= 1.2x)")
    print(
        f"  ratio prefetch on / in-memory transient (kernel)      : {on_k / mem.mean():6.2f}x   (1 = loads fully hidden)"
    )


if __name__ == "__main__":
    main()
