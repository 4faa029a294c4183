"""Benchmark: where a track run recording every step to a file spends its time, part by part.

Runs recording none and recording every step to a file, in turn, ``rounds``
times, on a field of ``bench_track.py`` (steady or transient), and times the
recorder's parts in the file runs (wrapping its methods in this process,
``time.perf_counter`` and the thread's own CPU, ``time.thread_time``):
making the file (``create``, inside ``init``), each record (``record``, of
which the copy into the file's block, ``store``, and taking a block,
``next block``), the end (``finish``, of which opening the result, ``open``),
and the writer thread's CPU (``writer``, which shares the machine's cores
with the stepping, and ``writer, last block``, once the stepping is over:
``finish`` waits for it).  Prints the medians over the rounds, less the same
parts in the run recording none, each as a share of that run (the
baseline), beside the difference of the two runs: what the parts do not account for is the stepping slowed by the
recording's traffic through the memory and the caches, or by the
machine.

    python benchmarks/bench_record_parts.py [n_particles steps rounds field]   # 100000 20 5 steady
"""

from __future__ import annotations

import collections
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import bench_track as bt  # noqa: E402

from flowseq import track  # noqa: E402
from flowseq.tracking import outputs, record  # noqa: E402

#: (owner, method, part): the recorder's parts timed
PARTS = (
    (record.Recorder, "__init__", "init"),
    (outputs.TrajectoryWriter, "__init__", "create"),
    (record.Recorder, "record", "record"),
    (record._FileBlock, "store", "store"),
    (record.Recorder, "_next_block", "next block"),
    (record.Recorder, "finish", "finish"),
    (record, "open_trajectories", "open"),
    (record.Recorder, "_write", "writer"),
)


def _timed(fn, part: str, acc: dict):
    def timed(*args, **kwargs):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            if part == "writer":  # the thread's CPU; the run's last block apart (the stepping is over then)
                acc["writer, last block" if args[1] == "last" else part] += time.thread_time() - c0
            else:
                acc[part] += time.perf_counter() - t0

    return timed


def main(n: int = 100_000, steps: int = 20, rounds: int = 5, field: str = "steady") -> None:
    drag = bt.drags()[field]
    pos, rad = bt.particles(n)
    vel = drag.fluid_velocity(pos, time=0.0)
    kw = dict(t_end=steps * bt.DT, dt=bt.DT)
    acc: dict[str, float] = collections.defaultdict(float)
    names = [part for _, _, part in PARTS] + ["writer, last block"]
    print(f"{field}, {n} particles x {steps} steps, load average {os.getloadavg()[0]:.2f}")
    parts: dict[str, dict[str, list[float]]] = {kind: collections.defaultdict(list) for kind in ("none", "file")}
    real = [(owner, name, getattr(owner, name)) for owner, name, _ in PARTS]
    try:
        for owner, name, part in PARTS:
            setattr(owner, name, _timed(getattr(owner, name), part, acc))
        with tempfile.TemporaryDirectory() as tmp:
            target = Path(tmp) / "rec.nc"

            def run(kind: str):
                def timed_run():
                    acc.clear()
                    if kind == "none":
                        track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw)
                    else:
                        track(drag, pos, vel, rad, 2500.0, output=target, **kw).close()
                    for part in names:
                        parts[kind][part].append(acc[part])

                return timed_run

            # bench_track's rounds (the file system synced, untimed, before each run and before the file of
            # the run before is removed); the first round warms up
            remove = {kind: lambda: target.unlink(missing_ok=True) for kind in ("none", "file")}
            timings = bt._timings({kind: run(kind) for kind in remove}, rounds + 1, before=remove)
            runs = {kind: t[1:] for kind, t in timings.items()}
            parts = {kind: {part: t[1:] for part, t in by_part.items()} for kind, by_part in parts.items()}
    finally:
        for owner, name, fn in real:
            setattr(owner, name, fn)
    none = statistics.median(runs["none"])
    diff = statistics.median(f - b for f, b in zip(runs["file"], runs["none"]))
    print(
        f"recording none {none * 1e3:.1f} ms (median), to a file minus none {diff * 1e3:+.1f} ms ({diff / none:+.1%})"
    )
    print("the file run's parts, less the same parts of the run recording none (whose recorder keeps two states):")
    net = {part: statistics.median(parts["file"][part]) - statistics.median(parts["none"][part]) for part in names}
    for part in names:
        print(f"  {part:18s} {net[part] * 1e3:7.1f} ms  {net[part] / none:6.1%} of the run recording none")
    stepping = net["init"] + net["record"] + net["finish"]  # finish waits for the last block
    print(
        f"  the stepping thread's parts {stepping * 1e3:.1f} ms, the writer's CPU while the stepping runs "
        f"{net['writer'] * 1e3:.1f} ms; the difference not in the stepping thread's parts: {(diff - stepping) * 1e3:+.1f} ms, "
        f"less half the writer's CPU (a second core shared with the stepping): {(diff - stepping - net['writer'] / 2) * 1e3:+.1f} ms"
    )
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*(int(a) for a in args[:3]), *args[3:4])
