"""Transient throughput and opening cost of flowseq sequences.

1. Throughput: drag on 10^6 random particles in a 128^3 field blended
   between two frames (``DragForce`` on a ``FlowSequence``, fused kernel) against
   ``scipy.interpolate.RegularGridInterpolator`` on both frames + numpy
   blend + numpy Schiller-Naumann drag.  Target: >= 15x.
2. Opening a 1000-frame sequence file (reads the index and the header of
   the first frame only).  Target: <= 1 s.

Run:  /work/venv/bin/python benchmarks/bench_transient.py [--n 1000000] [--cells 128]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import flowseq
from flowseq.grid import Grid
from flowseq.io.writer import open_frame_writer
from flowseq.sequence import open_sequence


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def write_frames(folder: Path, grid: Grid, times, seed=0) -> Path:
    rng = np.random.default_rng(seed)
    lines = []
    for k, t in enumerate(times):
        u = rng.normal(size=grid.shape + (3,))
        path = folder / f"u{k:04d}.nc"
        with open_frame_writer(path, grid, {"U_fluid": 3}, nframes=1) as w:
            w.write(t, {"U_fluid": u})
        lines.append(f"{t!r} {path.name}")
    seq = folder / "seq.txt"
    seq.write_text("\n".join(lines) + "\n")
    return seq


def numpy_scipy_drag(grid, frames, w, pos, vel, rad, nu, rho):
    from scipy.interpolate import RegularGridInterpolator

    x, y, z = grid.centers()
    u = np.zeros((len(pos), 3))
    for wk, f in zip(w, frames):
        rgi = RegularGridInterpolator((x, y, z), f, method="linear", bounds_error=False, fill_value=None)
        u += wk * rgi(pos)
    urel = u - vel
    speed = np.linalg.norm(urel, axis=1)
    re = speed * 2 * rad / nu
    with np.errstate(divide="ignore", invalid="ignore"):
        cd = np.where(re > 0, np.maximum(0.44, 24.0 / re * (1 + 0.15 * re**0.687)), 0.0)
    return (0.5 * rho * cd * np.pi * rad**2 * speed)[:, None] * urel


def throughput(n: int, cells: int) -> None:
    grid = Grid((0, 0, 0), (1, 1, 1), (cells,) * 3)
    h = grid.spacing
    rng = np.random.default_rng(1)
    # inside the hull of the cell centres, where both methods are plain trilinear
    pos = rng.uniform(grid.lo + h / 2, grid.hi - h / 2, (n, 3))
    vel = rng.normal(size=(n, 3))
    rad = rng.uniform(1e-4, 1e-3, n)
    nu, rho = 1e-3, 1000.0
    law = flowseq.SchillerNaumann(fluid_viscosity=nu, fluid_density=rho)
    with tempfile.TemporaryDirectory() as tmp:
        seqfile = write_frames(Path(tmp), grid, [0.0, 1.0])
        timings = {}
        for blend in ("kernel", "grid"):
            with open_sequence(seqfile, prefetch=False, blend=blend) as seq:
                drag = flowseq.DragForce(seq, model=law, region=flowseq.Block(0, 1, 0, 1, 0, 1))
                t = 0.3
                out = np.empty((n, 3))
                drag.compute(pos, vel, rad, time=t, out=out)  # compile + load both frames
                frames = [np.asarray(seq.frame_arrays(k)["U_fluid"]) for k in (0, 1)]
                if blend == "kernel":
                    ref = numpy_scipy_drag(grid, frames, (0.7, 0.3), pos, vel, rad, nu, rho)
                np.testing.assert_allclose(out, ref, rtol=1e-8, atol=1e-12)
                step = iter(range(1, 100))  # a new time every call: no blend is reused
                timings[blend] = best_of(lambda: drag.compute(pos, vel, rad, time=t + 1e-6 * next(step), out=out))
        t_scipy = best_of(lambda: numpy_scipy_drag(grid, frames, (0.7, 0.3), pos, vel, rad, nu, rho), repeat=1)
        t_flowseq = timings["kernel"]
    print(f"[transient] {n:.0e} particles, {cells}^3 cells, 2 frames blended (linear)")
    print(
        f"  flowseq DragForce(FlowSequence).compute : {t_flowseq * 1e3:8.1f} ms  (blend='kernel', frames blended per particle)"
    )
    print(
        f"  same, blend='grid'                      : {timings['grid'] * 1e3:8.1f} ms  (frames blended once per time)"
    )
    print(f"  scipy RGI x2 + numpy blend + drag       : {t_scipy * 1e3:8.1f} ms")
    print(f"  ratio (scipy / flowseq)                 : {t_scipy / t_flowseq:8.1f}x   (target >= 15x)")
    print(f"  ratio (scipy / flowseq blend='grid')    : {t_scipy / timings['grid']:8.1f}x")


def opening(nframes: int = 1000) -> None:
    grid = Grid((0, 0, 0), (1, 1, 1), (8, 8, 8))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        u = np.zeros(grid.shape + (3,))
        first = folder / "u0000.nc"
        with open_frame_writer(first, grid, {"U_fluid": 3}, nframes=1) as w:
            w.write(0.0, {"U_fluid": u})
        data = first.read_bytes()
        for k in range(1, nframes):  # identical copies: the same header, any frame file works
            (folder / f"u{k:04d}.nc").write_bytes(data)
        (folder / "seq.txt").write_text("".join(f"{k * 0.01:.6f} u{k:04d}.nc\n" for k in range(nframes)))
        t_open = best_of(lambda: open_sequence(folder / "seq.txt").close())
        with open_sequence(folder / "seq.txt") as seq:
            loads = seq.stats.loads
    print(
        f"[open] sequence file of {nframes} frames: {t_open * 1e3:.1f} ms (target <= 1000 ms), frames loaded: {loads}"
    )
    print(f"  ratio (target / measured)               : {1.0 / t_open:8.1f}x")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--cells", type=int, default=128)
    args = ap.parse_args(argv)
    opening()
    throughput(args.n, args.cells)


if __name__ == "__main__":
    main()
