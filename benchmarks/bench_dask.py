"""Drag throughput on a dask.distributed LocalCluster: 2 workers against 1 (the baseline).

Each worker is a process with one thread and ``NUMBA_NUM_THREADS=1``
(``flowseq.distributed.client_for("local", n)``).  The particles (10^7 by
default) are made on the workers and kept there (``persist``), chunk ``i`` of positions, velocities and radii together on worker ``i mod W``,
so what is timed is :func:`flowseq.distributed.compute_dask` -- the fused drag kernel,
one call per chunk -- plus a sum of the forces per chunk, not the shipping
of particles.  The clusters take turns, one at a time, for ``--rounds``
rounds, so that a change in the load of a shared machine hits both alike;
the best run of each is kept.

Run::

    python benchmarks/bench_dask.py                 # 10^7 particles, chunks of 10^6
    python benchmarks/bench_dask.py --n 2000000 --repeat 3

Prints the throughput of each cluster and the ratio 2 workers / 1 worker
(the target on a 2-core machine is >= 1.6), and checks that both give the
same summed force, bit for bit.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _field_drag():
    import flowseq

    region = flowseq.Block(0.0, 1.0, 0.0, 1.0, 0.0, 1.0)
    grid = flowseq.Grid.from_region(region, 1.0 / 64)
    u = np.random.default_rng(0).normal(0.0, 0.5, grid.shape + (3,))
    field = flowseq.make_field(grid, {"U_fluid": u})
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-6, fluid_density=1000.0)
    return flowseq.DragForce(field, law, region=flowseq.Cylinder("z", 0.5, 0.5, 0.45, 0.0, 1.0))


def _make_chunk(seed: int, size: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, (size, 3)), rng.normal(0.0, 0.5, (size, 3)), rng.uniform(1e-4, 1e-3, size)


def _particles(client, n: int, chunk: int):
    """Particles made on the workers, chunk i on worker i mod W (its positions, velocities, radii together).

    The numbers depend on the chunk only, so every cluster gets the same particles.
    """
    import operator

    import dask
    import dask.array as da
    from distributed import wait

    workers = sorted(client.scheduler_info()["workers"])
    sizes = [min(chunk, n - a) for a in range(0, n, chunk)]
    parts = [
        client.submit(_make_chunk, 1000 + i, size, workers=[workers[i % len(workers)]], pure=False)
        for i, size in enumerate(sizes)
    ]
    arrays = []
    for k, width in enumerate((3, 3, None)):
        blocks = [
            da.from_delayed(dask.delayed(operator.getitem)(part, k), (size, width) if width else (size,), np.float64)
            for part, size in zip(parts, sizes)
        ]
        arrays.append(da.concatenate(blocks))
    arrays = client.persist(arrays)
    wait(arrays)
    del parts
    return arrays


def _run(client, drag, arrays) -> tuple[float, np.ndarray]:
    from flowseq.distributed import compute_dask

    pos, vel, rad = arrays
    t0 = time.perf_counter()
    total = client.compute(compute_dask(drag, pos, vel, rad, client=client).sum(axis=0)).result()
    return time.perf_counter() - t0, total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=10_000_000, help="particles (default 1e7)")
    parser.add_argument("--chunk", type=int, default=1_000_000, help="particles per chunk (default 1e6)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per cluster and round (best is kept)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of (1 worker, then 2 workers)")
    args = parser.parse_args(argv)

    from flowseq.distributed import client_for

    drag = _field_drag()
    print(f"drag: {drag!r}")
    print(
        f"{args.n:.3g} particles in chunks of {args.chunk:.3g}; machine: {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
    best = {1: float("inf"), 2: float("inf")}
    totals: dict[int, np.ndarray] = {}
    for _ in range(args.rounds):
        for w in (1, 2):  # one cluster at a time (an idle cluster beside slows the other down)
            with client_for("local", n_workers=w) as client:
                data = _particles(client, args.n, args.chunk)
                total = _run(client, drag, data)[1]  # warm-up: the workers load the kernels, rebuild the drag
                if totals.setdefault(w, total) is not total and not np.array_equal(total, totals[w]):
                    raise SystemExit(f"{w} worker(s): the summed force changed between rounds")
                for _ in range(args.repeat):
                    best[w] = min(best[w], _run(client, drag, data)[0])
    same = np.array_equal(totals[1], totals[2])
    for w in (1, 2):
        print(f"{w} worker(s) x 1 thread: best {best[w]:.3f} s, {args.n / best[w] / 1e6:.2f} M particles/s")
    ratio = best[1] / best[2]
    print(f"summed force equal on both clusters: {same}")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    print(f"ratio 2 workers / 1 worker (baseline: 1 worker): {ratio:.2f}x  (target >= 1.6)")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
