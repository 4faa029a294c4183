"""Benchmark: ``flowseq convert`` of a 128^3 text frame, and reading the result back.

In one process, on the 2,097,152-line frame of ``bench_read_text.py``
(header ``x y z U_x U_y U_z``):

* the NetCDF that ``flowseq convert`` wrote vs the text file, both read with
  ``flowseq.read_field`` (ratio text time / NetCDF time; target >= 15);
* the peak memory of ``flowseq convert`` (a subprocess running the CLI
  in-process after its imports, its peak RSS increase over the resulting
  array's size; target <= 4).

Run::

    python benchmarks/bench_convert.py [--size 128]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_read_text import best, write_frame  # noqa: E402

_CONVERT_CHILD = r"""
import sys
from flowseq.cli import main
import flowseq.io.text, flowseq.io.netcdf_  # noqa: F401 - imports before the baseline


def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024


src, dst, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
# compile / load the kernels on a tiny file first, so the baseline includes them
import numpy as np, flowseq
g = flowseq.Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
flowseq.write_field(flowseq.make_field(g, {"U_fluid": np.zeros((2, 2, 2, 3))}), dst + ".warm.txt", force=True)
main(["convert", dst + ".warm.txt", dst + ".warm.nc", "-q", "--force"])
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # reset the peak-RSS mark
base = status("VmRSS")
main(["convert", src, dst, "-q", "--region", "0", "1", "0", "1", "0", "1", "--binsize", str(1.0 / n)])
print(status("VmHWM") - base)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import flowseq

    n = args.size
    with tempfile.TemporaryDirectory() as tmp:
        txt = Path(tmp) / "U.txt"
        nc = Path(tmp) / "U.nc"
        print(f"writing a {n}^3 text frame ...", flush=True)
        write_frame(txt, n, "%.6e")
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _CONVERT_CHILD, str(txt), str(nc), str(n)],
            capture_output=True,
            text=True,
            check=True,
        )
        t_convert = time.perf_counter() - t0
        grown = int(out.stdout.strip().splitlines()[-1])
        array_bytes = n**3 * 3 * 8
        grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (n, n, n))
        flowseq.read_field(nc)  # warm: page cache, imports
        t_txt, _, _ = best(lambda: flowseq.read_field(txt, grid=grid), args.repeat)
        t_nc, _, _ = best(lambda: flowseq.read_field(nc), args.repeat)
        load = os.getloadavg()[0]
        print(f"load average (1 min): {load:.2f}")
        print(f"flowseq convert (subprocess, incl. start-up): {t_convert:.2f} s")
        print(f"read_field text:   {t_txt * 1e3:8.1f} ms")
        print(f"read_field NetCDF: {t_nc * 1e3:8.1f} ms")
        print(f"ratio text / NetCDF load time: {t_txt / t_nc:.1f}  (target >= 15)")
        print(
            f"convert peak RSS increase: {grown / 1e6:.1f} MB for a {array_bytes / 1e6:.1f} MB array: "
            f"ratio {grown / array_bytes:.2f}  (target <= 4)"
        )


if __name__ == "__main__":
    main()
