"""Benchmark: a track run's file through the page cache or with ``O_DIRECT``, and the steal time of each.

Three runs interleaved, ``rounds`` times, on the steady field of
``bench_track.py``: recording none; recording every step to a file with
``O_DIRECT`` (past netCDF-C's first read; the run's last block through the
page cache); the same through the page cache (what the recorder does for as
much of a file as the kernel leaves dirty without writing back in the
background, :func:`flowseq._writeback.dirty_budget`, printed: all of these
runs' files on a machine with a few GB of memory).  Prints each run's
time and the ticks (10 ms, all CPUs) ``/proc/stat`` counts as user, system
and steal time (on a VM: the host's work, such as the VM's disk writes),
then the median and best of each over recording none.  The file system is
synced, untimed, before each run and before the file of the run before is
removed: the page cache's write back happens after the run it belongs to
(as it would after a user's run), not in the next one, and not never (a file
removed with its pages dirty is never written).  Warns when the folder's
file system takes no ``O_DIRECT`` (tmpfs): the two ways are then the same.

    python benchmarks/bench_record_paging.py [n_particles steps rounds]   # 100000 40 4
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import bench_track as bt  # noqa: E402

from flowseq import track  # noqa: E402
from flowseq._writeback import dirty_budget  # noqa: E402
from flowseq.tracking import record  # noqa: E402


def _ticks() -> np.ndarray:
    """user, nice, system, idle, iowait, irq, softirq, steal (Linux)."""
    with open("/proc/stat") as fh:
        return np.array([int(x) for x in fh.readline().split()[1:9]])


def main(n: int = 100_000, steps: int = 40, rounds: int = 4) -> None:
    drag = bt.drags()["steady"]
    pos, rad = bt.particles(n)
    vel = drag.fluid_velocity(pos, time=0.0)
    kw = dict(t_end=steps * bt.DT, dt=bt.DT)
    real = record.PAGED_BYTES
    # the recorder's own rule (Recorder._write) with the threshold at 0 or past any file: O_DIRECT
    # from the first block on (past netCDF-C's first read), or the page cache throughout
    throughout = {"none": real, "O_DIRECT": 0, "page cache": 2**62}

    print(f"{n} particles x {steps} steps, load average {os.getloadavg()[0]:.2f}")
    print(
        f"the recorder's page cache budget here: {dirty_budget() / 2**20:.0f} MiB; a file {(steps + 1) * n * 48 / 2**20:.0f} MiB"
    )
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "rec.nc"
        try:
            os.close(os.open(Path(tmp) / "probe", os.O_CREAT | os.O_WRONLY | os.O_DIRECT))
        except OSError:
            print(f"warning: {tmp} takes no O_DIRECT: both ways go through the page cache")

        def none():
            track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw)

        def to_file():
            track(drag, pos, vel, rad, 2500.0, output=target, **kw).close()

        runs = {"none": none, "O_DIRECT": to_file, "page cache": to_file}
        ticks: dict[str, list[np.ndarray]] = {k: [] for k in runs}

        def switched(name: str):
            def run():
                record.PAGED_BYTES = throughout[name]
                try:
                    c0 = _ticks()
                    runs[name]()
                    ticks[name].append(_ticks() - c0)
                finally:
                    record.PAGED_BYTES = real

            return run

        # bench_track's rounds (the file system synced, untimed, before each run and before the file of the
        # run before is removed); the first round warms up
        fns = {name: switched(name) for name in runs}
        remove = {name: lambda: target.unlink(missing_ok=True) for name in runs}
        times = {name: t[1:] for name, t in bt._timings(fns, rounds + 1, before=remove).items()}
    for r in range(rounds):
        for name in runs:
            d = ticks[name][r + 1]
            print(
                f"  {name:10s} {times[name][r] * 1e3:7.0f} ms  ticks: user {d[0]:4d} system {d[2]:3d} steal {d[7]:3d}"
            )
    base = times["none"]
    for name in ("O_DIRECT", "page cache"):
        med = statistics.median(times[name]) / statistics.median(base)
        print(f"{name:10s} / none: median {med:.3f}, best {min(times[name]) / min(base):.3f}")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:4]))
