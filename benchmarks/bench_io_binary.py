"""Reading one frame from NetCDF and HDF5 field files, against a raw binary read.

A 3-frame sequence on a 128^3 grid (``U_fluid`` vector + ``rho_fluid``
scalar, float64: 64 MiB per frame) is written with the frame writers of
:mod:`flowseq.io.netcdf_` and :mod:`flowseq.io.hdf5_`, and the same bytes
to a raw ``.bin`` file.  Then, with the files in the page cache:

* ``read_frame`` with the file kept open, and reopened for every read;
* a windowed read (a 32^3 box plus a halo of 1);
* ``open_frames`` alone (header only).

Baseline: ``np.fromfile`` of the raw file at the frame's offset (the
fastest a frame can come off the page cache into a fresh array).  Each
figure is the best of several repeats; the ratio printed is time / baseline
(1.0 = as fast as the raw read).

Run:  /work/venv/bin/python benchmarks/bench_io_binary.py [--cells 128] [--repeat 5] [--float32]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from flowseq import Grid
from flowseq.io import hdf5_, netcdf_, writer


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=128)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--float32", action="store_true")
    args = ap.parse_args(argv)
    n = args.cells
    dtype = np.float32 if args.float32 else np.float64
    grid = Grid((0, 0, 0), (1, 1, 1), (n, n, n))
    rng = np.random.default_rng(0)
    u = rng.normal(size=grid.shape + (3,)).astype(dtype)
    rho = rng.uniform(900, 1100, size=grid.shape).astype(dtype)
    frame_bytes = u.nbytes + rho.nbytes
    print(f"grid {n}^3, {args.frames} frames, {np.dtype(dtype).name}, {frame_bytes / 2**20:.0f} MiB per frame")

    with tempfile.TemporaryDirectory(dir=".", prefix=".bench_io_") as tmp:
        tmp = Path(tmp)
        paths = {"NetCDF": tmp / "seq.nc", "HDF5": tmp / "seq.h5"}
        for label, path in paths.items():
            t0 = time.perf_counter()
            with writer.open_frame_writer(
                path, grid, {"U_fluid": 3, "rho_fluid": 1}, nframes=args.frames, dtype=np.dtype(dtype).name
            ) as w:
                for k in range(args.frames):
                    w.write(float(k), {"U_fluid": u + k, "rho_fluid": rho})
            print(f"write {label:7s} {args.frames} frames: {time.perf_counter() - t0:.2f} s")
        raw = tmp / "seq.bin"
        with open(raw, "wb") as fh:
            for k in range(args.frames):
                (u + k).tofile(fh)
                rho.tofile(fh)

        counter = iter(range(10**9))

        def raw_read():
            k = next(counter) % args.frames
            a = np.fromfile(raw, dtype=dtype, count=u.size, offset=k * frame_bytes)
            b = np.fromfile(raw, dtype=dtype, count=rho.size, offset=k * frame_bytes + u.nbytes)
            return a.reshape(u.shape), b.reshape(rho.shape)

        raw_read()  # warm the page cache
        base = best(raw_read, args.repeat)
        print(f"\nbaseline raw np.fromfile frame read: {base * 1e3:8.1f} ms  ({frame_bytes / base / 2**30:.2f} GiB/s)")

        results = {}
        for label, path in paths.items():
            module = netcdf_ if label == "NetCDF" else hdf5_
            for keep in (True, False):
                src = module.open_frames(path, keep_open=keep)
                src.read_frame(0)
                check = src.read_frame(1)
                assert np.array_equal(check["U_fluid"], u + 1)
                t = best(lambda: src.read_frame(next(counter) % args.frames), args.repeat)
                src.close()
                results[(label, keep)] = t
                how = "kept open" if keep else "reopened "
                print(f"{label:7s} read_frame, file {how}: {t * 1e3:8.1f} ms   ratio vs raw {t / base:5.2f}")
            lo, hi = np.full(3, 0.375), np.full(3, 0.625)  # 32^3 cells at 128^3, plus a halo of 1
            src = module.open_frames(path, window=(lo, hi), halo=1)
            t = best(lambda: src.read_frame(next(counter) % args.frames), args.repeat)
            wbytes = src.frame_nbytes
            src.close()
            print(
                f"{label:7s} windowed {src.grid.shape} read: {t * 1e3:8.2f} ms "
                f"({wbytes / t / 2**30:.2f} GiB/s; {wbytes / frame_bytes:.1%} of the frame)"
            )
            t = best(lambda: module.open_frames(path).close(), args.repeat)
            print(f"{label:7s} open_frames (header only) + close: {t * 1e3:8.2f} ms")
        nc, h5 = results[("NetCDF", True)], results[("HDF5", True)]
        print(f"\nNetCDF / HDF5 frame read time (kept open): {nc / h5:.2f}")
        print(
            f"reopen / keep-open: NetCDF {results[('NetCDF', False)] / nc:.2f}, HDF5 {results[('HDF5', False)] / h5:.2f}"
        )


if __name__ == "__main__":
    main()
