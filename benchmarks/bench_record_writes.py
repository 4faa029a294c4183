"""Benchmark: writing a trajectory file's records through the page cache, the ways the writer could.

Writes ``records`` records of ``record_bytes`` each (4.8 MB: one record of
10⁵ particles; 48 MB at 10⁶) to a new file, one ``pwrite`` piece after
another, as :meth:`flowseq.tracking.classic.RecordFile.write` writes a block
through the page cache: in pieces of 256 KiB, 1 MiB (the writer's
:data:`~flowseq.tracking.classic.PIECE_BYTES`) or 4 MiB, with or without the
block's disk blocks allocated first (``fallocate``, the size kept:
:func:`~flowseq.tracking.classic._preallocate`).  Times the writing thread's
CPU (``time.thread_time``, the fallocate calls included): the CPU the writer
thread takes from the stepping.  The ways are interleaved, ``rounds`` times;
the file system is synced and the file removed, untimed, before each.
Prints the median CPU per record and per MB, and its ratio to the baseline:
256 KiB pieces without fallocate, the writer before issue 15's last change.

    python benchmarks/bench_record_writes.py [record_bytes records rounds folder]   # 4800000 21 7 .
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flowseq.tracking import classic

#: (name, piece bytes, fallocate first); the first is the baseline
WAYS = (
    ("256 KiB pieces", 256 * 2**10, False),
    ("1 MiB pieces", 2**20, False),
    ("256 KiB, fallocate", 256 * 2**10, True),
    ("1 MiB, fallocate", 2**20, True),
    ("4 MiB, fallocate", 4 * 2**20, True),
)
#: where the records begin, as in a trajectory file (its header's room)
BASE = 2 * classic.HEADER_ROOM


def write(path: Path, data: np.ndarray, records: int, piece: int, allocate: bool) -> float:
    """CPU seconds per record of writing ``records`` copies of ``data`` to the new file ``path``."""
    view = memoryview(data)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC)
    try:
        c0 = time.thread_time()
        for j in range(records):
            offset = BASE + j * len(data)
            if allocate and classic._preallocate(fd, offset, len(data)) in classic._NO_FALLOCATE:
                raise SystemExit(f"{path.parent}: this file system has no fallocate")
            classic._write_all(fd, view, offset, piece)
        return (time.thread_time() - c0) / records
    finally:
        os.close(fd)


def main(record_bytes: int = 4_800_000, records: int = 21, rounds: int = 7, folder: str = ".") -> None:
    data = np.random.default_rng(0).integers(0, 256, record_bytes, dtype=np.uint8)
    times: dict[str, list[float]] = {name: [] for name, _, _ in WAYS}
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "records"
        for _ in range(rounds):
            for name, piece, allocate in WAYS:
                os.sync()
                path.unlink(missing_ok=True)
                times[name].append(write(path, data, records, piece, allocate))
        path.unlink(missing_ok=True)
    mb = record_bytes / 1e6
    print(f"{records} records of {mb:g} MB to a new file in {Path(folder).resolve()}, {rounds} rounds (medians)")
    base = statistics.median(times[WAYS[0][0]])
    for name, _, _ in WAYS:
        cpu = statistics.median(times[name])
        print(
            f"  {name:20s} {cpu * 1e3:7.3f} ms CPU a record  {cpu * 1e3 / mb:6.3f} ms/MB  "
            f"/ {WAYS[0][0]}: {cpu / base:.3f} (rounds {min(times[name]) / base:.2f}-{max(times[name]) / base:.2f})"
        )


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*(int(a) for a in args[:3]), *args[3:4])
