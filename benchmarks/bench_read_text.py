"""Benchmark: reading a DEM text field file, flowseq vs pandas vs numpy.loadtxt.

Generates an ``N^3``-cell text frame (header ``x y z U_x U_y U_z``, default
``N = 128``, i.e. 2,097,152 lines) in a temporary folder and times, in this one
process:

* ``flowseq.io.text.read_text(path, grid=...)`` — exact mode, grid given;
* ``pandas.read_csv(path, sep=r"\\s+")`` — the baseline of the ratio;
* ``numpy.loadtxt(path, skiprows=1)`` — on the whole file (``--loadtxt-fraction K``
  reads only the first 1/K of the lines and scales the time by K, said in the output).

Each reader is run ``--repeat`` times and the best time is kept; the numba
kernels are compiled (or loaded from cache) on a tiny file first.  Then a
subprocess reads the file again and reports its peak RSS increase over the
resulting array's size (Linux ``VmHWM`` after resetting it, else
``resource.getrusage``).  The machine's load average is printed: the timings
are only meaningful on an otherwise idle machine.

Run::

    /work/venv/bin/python benchmarks/bench_read_text.py            # 128^3, %.6e
    /work/venv/bin/python benchmarks/bench_read_text.py --size 64 --fmt %.8g
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def write_frame(path: Path, n: int, fmt: str, seed: int = 0) -> None:
    """An n^3 frame on the unit cube, canonical order, values ``fmt``-formatted."""
    rng = np.random.default_rng(seed)
    h = 1.0 / n
    c = (np.arange(n) + 0.5) * h
    line = " ".join([fmt] * 6) + "\n"
    with open(path, "w") as fh:
        fh.write("x y z U_x U_y U_z\n")
        for i in range(n):
            block = np.empty((n * n, 6))
            block[:, 0] = c[i]
            block[:, 1] = np.repeat(c, n)
            block[:, 2] = np.tile(c, n)
            block[:, 3:] = rng.standard_normal((n * n, 3)) * [1.0, 0.1, 1e-3]
            fh.write((line * (n * n)) % tuple(block.ravel().tolist()))


def best(fn, repeat: int) -> tuple[float, float, object]:
    """Best wall time, the CPU time (all threads) of that run, and the result."""
    t_best, c_best, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        t, c = time.perf_counter() - t0, time.process_time() - c0
        if t < t_best:
            t_best, c_best = t, c
    return t_best, c_best, out


_MEMORY_CHILD = r"""
import resource, sys
import numpy as np
from flowseq import Grid
from flowseq.io import text


def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return None


n = int(sys.argv[2])
grid = Grid(np.zeros(3), np.ones(3), (n, n, n))
text.read_text(sys.argv[3], grid=Grid(np.zeros(3), np.ones(3), (2, 2, 2)))  # warm: kernels, imports
import gc; gc.collect()
try:  # reset the peak-RSS mark (Linux), so the peak is that of the read alone
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    base, how = status("VmRSS"), "VmHWM"
except OSError:
    base, how = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "ru_maxrss"
ds = text.read_text(sys.argv[1], grid=grid)
peak = status("VmHWM") if how == "VmHWM" else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(peak - base, ds["U_fluid"].nbytes, how)
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=128, help="cells per axis (default 128: 2,097,152 lines)")
    ap.add_argument("--fmt", default="%.6e", help="number format of the values (default %%.6e)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per reader; the best is kept")
    ap.add_argument("--keep", metavar="DIR", help="write the frame into DIR and reuse it if already there")
    ap.add_argument(
        "--loadtxt-fraction", type=int, default=1,
        help="numpy.loadtxt reads only 1/K of the lines and its time is scaled by K (default 1: the whole file)",
    )  # fmt: skip
    args = ap.parse_args(argv)

    import pandas as pd

    from flowseq import Grid
    from flowseq.io import _parse, text

    n = args.size
    grid = Grid(np.zeros(3), np.ones(3), (n, n, n))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"bench_frame_{n}_{args.fmt.replace('%', '').replace('.', '_')}.txt"
        t0 = time.perf_counter()
        if not path.exists():
            write_frame(path, n, args.fmt)
        size_mb = path.stat().st_size / 1e6
        print(
            f"file: {n}^3 = {n**3:,} lines, {size_mb:.1f} MB, values {args.fmt} (ready in {time.perf_counter() - t0:.1f} s)"
        )

        # warm-up on a tiny file: numba kernels compiled or loaded from cache
        tiny = Path(tmp) / "tiny.txt"
        write_frame(tiny, 2, args.fmt)
        t0 = time.perf_counter()
        text.read_text(tiny, grid=Grid(np.zeros(3), np.ones(3), (2, 2, 2)))
        print(f"warm-up (kernel compile or cache load): {time.perf_counter() - t0:.2f} s")

        t_fs, c_fs, ds = best(lambda: text.read_text(path, grid=grid), args.repeat)
        t_pd, c_pd, df = best(lambda: pd.read_csv(path, sep=r"\s+"), args.repeat)
        # same numbers? pandas' default float parser is not always correctly rounded; compare loosely
        u_pd = df[["U_x", "U_y", "U_z"]].to_numpy()
        same = np.allclose(ds["U_fluid"].values.reshape(-1, 3), u_pd, rtol=1e-15, atol=0)
        del df, u_pd

        k = max(1, args.loadtxt_fraction)
        t_np, c_np, _ = best(lambda: np.loadtxt(path, skiprows=1, max_rows=n**3 // k), 1)
        t_np_full, c_np = t_np * k, c_np * k
        cpu = f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""

        print(f"flowseq read_text (exact, grid given): {t_fs:.3f} s wall, {c_fs:.3f} s CPU ({size_mb / t_fs:.0f} MB/s)")
        print(f"pandas.read_csv(sep=r'\\s+'):           {t_pd:.3f} s wall, {c_pd:.3f} s CPU")
        scaled = f" (1/{k} of the lines, times x{k})" if k > 1 else ""
        print(f"numpy.loadtxt(skiprows=1){scaled}:      {t_np_full:.3f} s wall, {c_np:.3f} s CPU")
        print(f"machine: {cpu}; flowseq parse threads: {_parse.PARSE_THREADS}")
        print(f"values equal to pandas' (rtol 1e-15): {same}")
        print(f"ratio flowseq/pandas  = {t_fs / t_pd:.2f} wall  (target <= 1.0)")
        print(f"ratio loadtxt/flowseq = {t_np_full / t_fs:.1f} wall  (target >= 4); CPU time ratio {c_np / c_fs:.1f}")
        del ds

        out = subprocess.run(
            [sys.executable, "-c", _MEMORY_CHILD, str(path), str(n), str(tiny)],
            capture_output=True, text=True, check=False,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )  # fmt: skip
        if out.returncode == 0:
            grown, result, how = out.stdout.split()[-3:]
            grown, result = int(grown), int(result)
            print(
                f"peak RSS increase while reading ({how}, separate process): {grown / 1e6:.1f} MB "
                f"for a {result / 1e6:.1f} MB result (ratio {grown / result:.2f}; target <= 4)"
            )
        else:
            print("memory measurement failed:", out.stderr.strip().splitlines()[-1:])


if __name__ == "__main__":
    main()
