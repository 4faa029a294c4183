"""Benchmark: field memory per rank when each of 2 ranks reads its half of the domain.

Writes a 128^3 NetCDF field (U and rho, float64), then in separate
processes reads (a) the whole field and (b) each x-slab half with
``read_field(path, window=..., halo=1)``, as ``examples/mpi_drag.py`` does
on 2 ranks.  Prints each rank's field bytes and peak RSS increase over the
single-process read (target: field memory per rank <= 0.6x).

Run::

    python benchmarks/bench_window_memory.py [--size 128]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_CHILD = r"""
import sys
import numpy as np
import flowseq


def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024


path, part = sys.argv[1], sys.argv[2]
g = flowseq.Grid.from_dataset(flowseq.read_field(path, window=((0, 0, 0), (1e-3, 1e-3, 1e-3)), halo=0))  # warm imports
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")
base = status("VmRSS")
if part == "all":
    ds = flowseq.read_field(path)
else:
    k, n = (int(v) for v in part.split("/"))
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
    lo[0], hi[0] = k / n, (k + 1) / n
    ds = flowseq.read_field(path, window=(lo, hi), halo=1)
nbytes = sum(v.nbytes for v in ds.data_vars.values())
print(nbytes, status("VmHWM") - base, dict(ds.sizes))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=128)
    args = ap.parse_args()
    import flowseq

    n = args.size
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "field.nc"
        grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (n, n, n))
        rng = np.random.default_rng(0)
        flowseq.write_field(
            flowseq.make_field(
                grid, {"U_fluid": rng.random(grid.shape + (3,)), "rho_fluid": 1 + rng.random(grid.shape)}
            ),
            path,
        )

        def run(part):
            out = subprocess.run(
                [sys.executable, "-c", _CHILD, str(path), part], capture_output=True, text=True, check=True
            )
            nbytes, rss, sizes = out.stdout.strip().split(" ", 2)
            return int(nbytes), int(rss), sizes

        full_bytes, full_rss, full_sizes = run("all")
        print(
            f"single process: field {full_bytes / 2**20:.1f} MiB {full_sizes}, peak RSS increase {full_rss / 2**20:.1f} MiB"
        )
        for k in range(2):
            b, rss, sizes = run(f"{k}/2")
            print(
                f"rank {k} of 2 (halo 1): field {b / 2**20:.1f} MiB {sizes}, peak RSS increase {rss / 2**20:.1f} MiB; "
                f"ratio field {b / full_bytes:.3f}, RSS {rss / full_rss:.3f}  (target <= 0.6)"
            )


if __name__ == "__main__":
    main()
