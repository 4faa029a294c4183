"""Benchmark of DragForce.compute against named baselines measured in the same run.

Field 128^3 (U float64, random), 10^6 particles at random positions,
Schiller-Naumann, constant density.  Prints:

- flowseq vs scipy.interpolate.RegularGridInterpolator + numpy drag (target >= 10x);
- flowseq vs a random-gather lower bound: one np.take of the 8 corner rows per
  particle from the (ncells, 3) array (target <= 2x);
- the gain of sorting particles by cell;
- throughput at 10^4 vs 10^6 particles (target >= 0.5) and the median latency
  of a 1-particle call (target <= 30 us);
- float32 storage: throughput and memory;
- a 2-frame time blend (transient source);
- JIT compile time of the first call in a fresh process, and in a second
  process that loads numba's on-disk cache.

The machine is shared and noisy: the variants are timed round-robin and
every timing is the median of several rounds.  Sorting by cell and float32
storage pay off when the field does not fit in the last-level cache (the
header prints its size); where it fits, the gather is latency/compute bound.

Run:  /work/venv/bin/python benchmarks/bench_drag.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np


def last_level_cache() -> str:
    """Size of the CPU's last-level cache (Linux), for reading the sorted/float32 numbers."""
    import glob

    sizes = []
    for d in glob.glob("/sys/devices/system/cpu/cpu0/cache/index*"):
        try:
            with open(os.path.join(d, "level")) as fl, open(os.path.join(d, "size")) as fs:
                sizes.append((int(fl.read()), fs.read().strip()))
        except OSError:
            pass
    return f"L{max(sizes)[0]} {max(sizes)[1]}" if sizes else "unknown"


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def build(n_cells: int, n_particles: int, seed: int = 0):
    import flowseq

    rng = np.random.default_rng(seed)
    grid = flowseq.Grid((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (n_cells,) * 3)
    u = rng.normal(size=grid.shape + (3,))
    field = flowseq.make_field(grid, {"U_fluid": u})
    pos = rng.random((n_particles, 3))
    vel = rng.normal(size=(n_particles, 3))
    rad = 1e-3 * (0.5 + rng.random(n_particles))
    law = flowseq.SchillerNaumann(fluid_viscosity=2e-4, fluid_density=1000.0)
    region = flowseq.Block(0, 1, 0, 1, 0, 1)
    return grid, field, u, pos, vel, rad, law, region


def scipy_baseline(grid, u, pos, vel, rad, law):
    """The same computation with scipy's RegularGridInterpolator and numpy."""
    from scipy.interpolate import RegularGridInterpolator

    x, y, z = grid.centers()
    interp = RegularGridInterpolator((x, y, z), u, method="linear", bounds_error=False, fill_value=None)
    lo = np.array([x[0], y[0], z[0]])
    hi = np.array([x[-1], y[-1], z[-1]])

    def run():
        uf = interp(np.clip(pos, lo, hi))  # held constant in the boundary half cells
        rel = uf - vel
        speed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        re = speed * 2 * rad / law.fluid_viscosity
        with np.errstate(divide="ignore", invalid="ignore"):
            cd = np.maximum(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))
        f = 0.5 * law.fluid_density * cd * np.pi * rad**2 * speed
        return f[:, None] * rel

    return run


def corner_indices(grid, pos):
    """(N, 8) flat indices of the 8 corner cells of each particle (clamped like the kernel)."""
    n = np.array(grid.shape)
    t = np.clip((pos - grid.lo) / grid.spacing - 0.5, 0.0, n - 1)
    i0 = np.minimum(np.floor(t).astype(np.int64), n - 2)
    ny, nz = grid.shape[1], grid.shape[2]
    base = (i0[:, 0] * ny + i0[:, 1]) * nz + i0[:, 2]
    offs = np.array([(a * ny + b) * nz + c for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    return base[:, None] + offs[None, :]


COLD_SCRIPT = textwrap.dedent(
    """
    import json, time, numpy as np
    t0 = time.perf_counter()
    import flowseq
    t_import = time.perf_counter() - t0
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (16, 16, 16))
    field = flowseq.make_field(grid, {"U_fluid": np.ones(grid.shape + (3,))})
    drag = flowseq.DragForce(field, flowseq.SchillerNaumann(2e-4, 1000.0), region=flowseq.Block(0, 1, 0, 1, 0, 1))
    rng = np.random.default_rng(0)
    out = {"import": t_import}
    from flowseq.kernels._jit import PARALLEL_MIN
    for label, n in (("serial", 10), ("parallel", 2 * PARALLEL_MIN)):
        pos, vel, rad = rng.random((n, 3)), np.zeros((n, 3)), np.full(n, 1e-3)
        t0 = time.perf_counter(); drag.compute(pos, vel, rad); first = time.perf_counter() - t0
        later = []
        for _ in range(20):
            t0 = time.perf_counter(); drag.compute(pos, vel, rad); later.append(time.perf_counter() - t0)
        out[label] = [first, sorted(later)[10]]
    print(json.dumps(out))
    """
)


def jit_cache_check():
    """First-call time in a fresh process with an empty cache, then in a second process using it.

    The serial call compiles the shared helpers, so the parallel first call
    (made second) shows only its own extra compile time.
    """
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        res = []
        for _ in range(2):
            p = subprocess.run([sys.executable, "-c", COLD_SCRIPT], env=env, capture_output=True, text=True, check=True)
            res.append(json.loads(p.stdout.strip().splitlines()[-1]))
    return res


class TwoFrameSource:
    """Minimal transient source (the protocol of flowseq.force.SteadySource): linear blend of two frames."""

    is_transient = True
    times = None  # the FieldSource protocol's attribute (unused here)
    variables = ("U_fluid",)

    def __init__(self, grid, a, b):
        self.grid, self.a, self.b = grid, a, b

    def frames_at(self, time, names, *, npoints=None):
        return [(1.0 - time, {"U_fluid": self.a}), (time, {"U_fluid": self.b})]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="64^3 field, 2e5 particles, fewer repeats")
    args = ap.parse_args(argv)
    n_cells, n_part, rep = (64, 200_000, 3) if args.quick else (128, 1_000_000, 7)

    import numba

    import flowseq

    print(
        f"flowseq benchmark: {n_cells}^3 field, {n_part:.0e} particles, Schiller-Naumann, "
        f"numba {numba.__version__}, {numba.get_num_threads()} threads, median of {rep}, "
        f"last-level cache {last_level_cache()}"
    )
    grid, field, u, pos, vel, rad, law, region = build(n_cells, n_part)
    drag = flowseq.DragForce(field, law, region=region)
    out = np.empty((n_part, 3))

    t0 = time.perf_counter()
    drag.compute(pos[:10], vel[:10], rad[:10])
    t_ser = time.perf_counter() - t0
    t0 = time.perf_counter()
    drag.compute(pos, vel, rad, out=out)
    t_par = time.perf_counter() - t0
    print(f"first calls in this process (compile or cache load): serial {t_ser:.2f} s, parallel {t_par:.2f} s")

    # the variants, timed round-robin so that load from other processes hits them alike
    base = scipy_baseline(grid, u, pos, vel, rad, law)
    ref = base()
    drag.compute(pos, vel, rad, out=out)
    err = np.abs(ref - out).max() / np.abs(ref).max()  # the baseline computes the same numbers

    u2 = u.reshape(-1, 3)
    idx8 = corner_indices(grid, pos)
    buf = np.empty((n_part, 8, 3))

    order = np.argsort(grid.flat_indices(pos), kind="stable")
    ps, vs, rs = pos[order], vel[order], rad[order]

    field32 = field.astype(np.float32)
    drag32 = flowseq.DragForce(field32, law, region=region)
    drag32.compute(pos[:10], vel[:10], rad[:10])
    mem64 = grid.ncells * 3 * drag.storage_dtype.itemsize  # the stored velocity
    mem32 = grid.ncells * 3 * drag32.storage_dtype.itemsize

    u_b = u * 0.5 + 1.0
    drag_t = flowseq.DragForce(TwoFrameSource(grid, u, u_b), law, region=region)
    drag_t.compute(pos[:10], vel[:10], rad[:10], time=0.3)

    n_small = 10_000
    out_s = np.empty((n_small, 3))
    ps4, vs4, rs4 = pos[:n_small].copy(), vel[:n_small].copy(), rad[:n_small].copy()

    def small_batch():  # 20 calls of 1e4 particles, timed together
        for _ in range(20):
            drag.compute(ps4, vs4, rs4, out=out_s)

    variants = {
        "flowseq": lambda: drag.compute(pos, vel, rad, out=out),
        "scipy": base,
        "take": lambda: np.take(u2, idx8, axis=0, out=buf),
        "sorted": lambda: drag.compute(ps, vs, rs, out=out),
        "float32": lambda: drag32.compute(pos, vel, rad, out=out),
        "2-frame": lambda: drag_t.compute(pos, vel, rad, time=0.3, out=out),
        "small": small_batch,
    }
    for f in variants.values():
        f()
    times = {k: [] for k in variants}
    for rnd in range(rep):
        for k, f in variants.items():
            if k == "scipy" and rnd >= max(2, rep // 2):
                continue  # slow: fewer repeats
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    t_fs, t_sp, t_lb, t_sorted, t_32, t_2f = (
        med[k] for k in ("flowseq", "scipy", "take", "sorted", "float32", "2-frame")
    )
    t_small = med["small"] / 20
    rate = n_part / t_fs
    rate_small = n_small / t_small
    print(f"\nflowseq DragForce.compute        {t_fs * 1e3:8.1f} ms   {rate:.3g} particles/s")
    print(
        f"scipy RGI + numpy drag           {t_sp * 1e3:8.1f} ms   {n_part / t_sp:.3g} particles/s   (max rel diff {err:.1e})"
    )
    print(f"lower bound: np.take 8 corners   {t_lb * 1e3:8.1f} ms   {n_part / t_lb:.3g} particles/s")
    print(f"flowseq, particles sorted by cell{t_sorted * 1e3:8.1f} ms   {n_part / t_sorted:.3g} particles/s")
    print(f"flowseq at 1e4 particles         {t_small * 1e3:8.3f} ms   {rate_small:.3g} particles/s")
    print(
        f"flowseq, float32 storage         {t_32 * 1e3:8.1f} ms   {n_part / t_32:.3g} particles/s   "
        f"U memory {mem32 / 2**20:.0f} MiB vs {mem64 / 2**20:.0f} MiB"
    )
    print(f"flowseq, 2-frame time blend      {t_2f * 1e3:8.1f} ms   {n_part / t_2f:.3g} particles/s")

    p1, v1, r1, o1 = pos[:1].copy(), vel[:1].copy(), rad[:1].copy(), np.empty((1, 3))
    for _ in range(200):
        drag.compute(p1, v1, r1, out=o1)
    lat = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            drag.compute(p1, v1, r1, out=o1)
        lat.append((time.perf_counter() - t0) / 2000)
    t_one = statistics.median(lat)
    lat_alloc = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            drag.compute(p1, v1, r1)
        lat_alloc.append((time.perf_counter() - t0) / 2000)
    print(
        f"flowseq, 1 particle (latency)    {t_one * 1e6:8.1f} us with out=, {statistics.median(lat_alloc) * 1e6:.1f} us without"
    )

    print("\nJIT compile (fresh NUMBA_CACHE_DIR, two subprocesses, 16^3 field):")
    try:
        cold, warm = jit_cache_check()
        for label in ("serial", "parallel"):
            print(
                f"  {label:8s} first call: process 1 {cold[label][0]:6.2f} s (compile), process 2 {warm[label][0]:6.3f} s "
                f"(cache); later calls {warm[label][1] * 1e3:.3f} ms (median)"
            )
        print(f"  import flowseq: {cold['import']:.2f} s / {warm['import']:.2f} s")
        cache_ok = warm["serial"][0] < 0.2 * cold["serial"][0] and warm["parallel"][0] < 0.2 * cold["parallel"][0]
    except subprocess.CalledProcessError as exc:  # pragma: no cover
        print("  subprocess failed:", exc.stderr[-2000:])
        cold = warm = None
        cache_ok = False

    print("\nratios (same run):")
    print(f"  flowseq / scipy RGI baseline speed-up      {t_sp / t_fs:6.1f}x   (target >= 10)")
    print(f"  flowseq time / np.take lower bound          {t_fs / t_lb:6.2f}    (target <= 2)")
    print(f"  sorted-by-cell speed-up                     {t_fs / t_sorted:6.2f}x")
    print(f"  throughput 1e4 / throughput {n_part:.0e}       {rate_small / rate:6.2f}    (target >= 0.5)")
    print(f"  1-particle call                             {t_one * 1e6:6.1f} us (target <= 30)")
    print(f"  float32 storage speed-up, memory            {t_fs / t_32:6.2f}x, {mem32 / mem64:.2f} of float64")
    print(f"  2-frame blend time / steady time            {t_2f / t_fs:6.2f}")
    if cold:
        print(
            f"  on-disk cache removes the compile time      {'yes' if cache_ok else 'NO'} "
            f"(parallel first call {cold['parallel'][0]:.2f} s -> {warm['parallel'][0]:.3f} s)"
        )


if __name__ == "__main__":
    main()
