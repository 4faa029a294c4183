"""Bounded memory over a long sequence.

A 200-frame sequence of 64^3 NetCDF frames is stepped forward at dt = 1/10
of the frame spacing, with drag on the particles every step; the same run
over a 2-frame sequence (periodic, so that it takes the same steps) is the
baseline.  Each run is a fresh subprocess; its peak RSS (``ru_maxrss``) is
compared.  Target: the long run's peak exceeds the baseline's by no more
than 4 frames' worth.

Scaled down: 2*10^4 particles by default (``--n 100000`` for the full size;
the particle arrays are the same in both runs, so the comparison holds).

Run:  /work/venv/bin/python benchmarks/bench_sequence_memory.py [--frames 200] [--cells 64] [--n 20000]
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_frames(folder: Path, nframes: int, cells: int) -> tuple[Path, Path, int]:
    from flowseq.grid import Grid
    from flowseq.io.writer import open_frame_writer

    grid = Grid((0, 0, 0), (1, 1, 1), (cells,) * 3)
    rng = np.random.default_rng(0)
    first = folder / "u0000.nc"
    with open_frame_writer(first, grid, {"U_fluid": 3}, nframes=1) as w:
        w.write(0.0, {"U_fluid": rng.normal(size=grid.shape + (3,))})
    for k in range(1, nframes):  # same data, its own file: memory does not care about the values
        shutil.copyfile(first, folder / f"u{k:04d}.nc")
    long_seq = folder / "long.txt"
    long_seq.write_text("".join(f"{0.1 * k!r} u{k:04d}.nc\n" for k in range(nframes)))
    short_seq = folder / "short.txt"
    short_seq.write_text("0.0 u0000.nc\n0.1 u0001.nc\n")
    return long_seq, short_seq, grid.ncells * 3 * 8


def child(seqfile: str, periodic: bool, steps: int, n: int) -> None:
    import flowseq
    from flowseq.sequence import open_sequence

    rng = np.random.default_rng(1)
    pos = rng.uniform(0.01, 0.99, (n, 3))
    vel = rng.normal(size=(n, 3))
    rad = np.full(n, 1e-3)
    out = np.empty((n, 3))
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    t0 = time.perf_counter()
    with open_sequence(seqfile, periodic=periodic) as seq:
        drag = flowseq.DragForce(seq, model=law, region=flowseq.Block(0, 1, 0, 1, 0, 1))
        dt = 0.01  # frame spacing 0.1
        trace = []
        for k in range(steps):
            drag.compute(pos, vel, rad, time=k * dt, out=out)
            if k % max(1, steps // 10) == 0:
                trace.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)
        stats = seq.stats.as_dict()
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"rss_kb": rss_kb, "stats": stats, "seconds": time.perf_counter() - t0, "trace_mb": trace}))


def run_child(seqfile: Path, periodic: bool, steps: int, n: int) -> dict:
    cmd = [sys.executable, __file__, "--child", str(seqfile), "--steps", str(steps), "--n", str(n)]
    if periodic:
        cmd.append("--periodic")
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--cells", type=int, default=64)
    ap.add_argument(
        "--n",
        type=int,
        default=20_000,
        help="particles (the issue's size is 100000; the default is "
        "smaller so that the two runs stay within ~2 minutes on a shared 2-core box; the memory "
        "held for particles is the same in both runs)",
    )
    ap.add_argument("--child")
    ap.add_argument("--steps", type=int)
    ap.add_argument("--periodic", action="store_true")
    ap.add_argument("--only", choices=("long", "short"), help="run one of the two (debugging)")
    args = ap.parse_args(argv)
    if args.child:
        child(args.child, args.periodic, args.steps, args.n)
        return
    with tempfile.TemporaryDirectory() as tmp:
        long_seq, short_seq, frame_bytes = make_frames(Path(tmp), args.frames, args.cells)
        steps = (args.frames - 1) * 10 + 1  # t = 0 .. t_last at a tenth of the frame spacing
        long_run = run_child(long_seq, False, steps, args.n)
        short_run = run_child(short_seq, True, steps, args.n)
    extra = (long_run["rss_kb"] - short_run["rss_kb"]) * 1024
    mb = 1024 * 1024
    print(
        f"[memory] {args.frames} frames of {args.cells}^3 (U float64, {frame_bytes / mb:.1f} MB/frame), "
        f"{steps} steps at dt = spacing/10, {args.n:.0e} particles"
    )
    print(
        f"  peak RSS, {args.frames}-frame run : {long_run['rss_kb'] / 1024:8.1f} MB  ({long_run['seconds']:.1f} s, "
        f"loads {long_run['stats']['loads']}, prefetched {long_run['stats']['prefetch_loads']}, "
        f"max frames held {long_run['stats']['max_held']})"
    )
    print(f"    peak RSS over the run (MB): {long_run['trace_mb']}")
    print(
        f"  peak RSS, 2-frame run        : {short_run['rss_kb'] / 1024:8.1f} MB  ({short_run['seconds']:.1f} s, "
        f"loads {short_run['stats']['loads']})"
    )
    print(f"    peak RSS over the run (MB): {short_run['trace_mb']}")
    print(f"  excess                       : {extra / mb:8.1f} MB = {extra / frame_bytes:.2f} frames (target <= 4)")


if __name__ == "__main__":
    main()
