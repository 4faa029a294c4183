"""Benchmark: what recording every step costs in ``track`` against what its bytes cost alone (issue 15).

In one process, at 10⁵ particles × 20 steps (steady field of
``bench_track.py``), in interleaved rounds (none, to a file, in memory,
the bytes alone, none), each run over the mean of its round's two runs
recording none:

- ``rec nc``: recording every step to a new NetCDF file (the one of the
  round before removed untimed);
- ``rec mem``: recording every step in memory (the run's block is new
  memory);
- ``bytes``: only writing the bytes the file records (48 per particle and
  record) with ``ndarray.tofile`` to a new file, no stepping;

and, apart, the price of new memory on this machine: writing the same bytes
into the page cache right after as many were freed, and again after 5 s
idle (on a VM with free page reporting the freed memory has gone back to the
host by then, and comes back page by page).

    python benchmarks/bench_record_floor.py [rounds] [particles] [steps]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_track as bt  # noqa: E402

from flowseq import track  # noqa: E402


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 15
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 100_000
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 20
    drag = bt.drags()["steady"]
    pos, rad = bt.particles(n)
    vel = drag.fluid_velocity(pos, time=0.0)
    kw = dict(t_end=steps * bt.DT, dt=bt.DT)
    record = np.random.default_rng(0).standard_normal((6, n))
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        target, raw = Path(tmp) / "rec.nc", Path(tmp) / "raw"

        def write_bytes():
            with open(raw, "wb") as fh:
                for _ in range(steps + 1):
                    record.tofile(fh)

        fns = {
            "none": lambda: track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw),
            "rec nc": lambda: track(drag, pos, vel, rad, 2500.0, output=target, **kw).close(),
            "rec mem": lambda: track(drag, pos, vel, rad, 2500.0, **kw),
            "bytes": write_bytes,
            "none again": lambda: track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw),
        }
        for fn in fns.values():  # compile, warm the caches
            fn()
        times = {k: [] for k in fns}
        print(f"{n} particles x {steps} steps, {rounds} rounds; load average {os.getloadavg()[0]:.2f}")
        for _ in range(rounds):
            for name, fn in fns.items():
                target.unlink(missing_ok=True)
                raw.unlink(missing_ok=True)
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
        t = {k: np.array(v) for k, v in times.items()}
        base = (t["none"] + t["none again"]) / 2
        for name in fns:
            r = t[name] / base
            print(
                f"{name:11s} median {np.median(t[name]) * 1e3:7.1f} ms   / none: median {np.median(r):.3f} "
                f"(quartiles {np.quantile(r, 0.25):.3f}, {np.quantile(r, 0.75):.3f})"
            )

        # the price of new memory: the same bytes into the page cache, right after as many were freed / 5 s later
        def cpu_write() -> float:
            c0 = time.process_time()
            write_bytes()
            return time.process_time() - c0

        fresh, later = [], []
        for _ in range(4):
            cpu_write()
            raw.unlink()  # frees the file's page cache
            fresh.append(cpu_write())
            raw.unlink()
            time.sleep(5.0)
            later.append(cpu_write())
            raw.unlink()
        mb = record.nbytes * (steps + 1) / 1e6
        print(
            f"writing {mb:.0f} MB into the page cache: {np.median(fresh) * 1e3:.1f} ms of CPU right after as much "
            f"was freed, {np.median(later) * 1e3:.1f} ms after 5 s idle (ratio {np.median(later) / np.median(fresh):.1f})"
        )
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
