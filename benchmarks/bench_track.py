"""Benchmark: flowseq.track's fused step against the kernel passes it contains (issue 15).

On a 128 x 128 x 64 float32 field, steady and transient (a periodic
in-memory sequence of 8 frames), for 1e4, 1e5 and 1e6 particles, prints

- ``track / passes``: the step time of ``track`` over the time of the two
  fused kernel passes it makes per step (:data:`flowseq.kernels.step.stage`),
  called directly on the same state: track's own work is the rest;
- ``track / 2 compute``: the same over two ``DragForce.compute`` calls (the
  drag alone, the baseline of the unfused tracker);
- ``us/p-step``: microseconds per particle-step of ``track``;
- ``rec mem / none`` and ``rec nc / none``: recording every step (in memory;
  to a new NetCDF file: the one of the run before is removed untimed, as
  freeing a large file's blocks is the file system's work) over recording
  none;
- ``bytes/track``: writing the bytes the file records (48 per particle and
  step) with plain ``ndarray.tofile``, alone, over the run without
  recording: what the machine charges for the bytes themselves, the floor
  under ``rec nc/none - 1`` when no core is idle to hide it;
- at 1e6 particles, 2 threads / 1 thread (speed-up), each run in a
  subprocess with ``NUMBA_NUM_THREADS`` (pairs of subprocesses repeated,
  the best of each kept), beside the same speed-up of a trivially parallel
  reference loop in the same subprocesses: the speed-up the machine gives
  at that moment.  Linux shares the CPU between sessions (autogroups), not
  threads: while another session is busy, a process gets its share however
  many threads it runs, and both speed-ups stay near 1.  The CPU time per
  step says whether the second thread adds work (false sharing, contention);
- for scale, a Parcels-style RK4 tracer step in numpy (trilinear sampling of
  the same steady field, 4 stages) in us per particle-step.

Ratios are from one process (interleaved, best of 3); the machine may be
shared: the load average is printed before and after.

    python benchmarks/bench_track.py                # all of it
    python benchmarks/bench_track.py --warm-memory  # the same, glibc keeping freed memory (see below)
    python benchmarks/bench_track.py --recording [rounds]  # only rec nc/none at 1e5 and 1e6 (short and long
                                                    # runs): the median of 5 (or rounds) ABBA rounds' ratios, the
                                                    # best, and the A/A ratio of the runs recording none
    python benchmarks/bench_track.py --threads      # (internal) one thread-scaling run

On the development VM a transparent huge page costs 10-14 ms/MB the first
time it is touched (4 KiB pages: 0.4 ms/MB), and numpy asks for huge pages
for every array of 4 MiB and more: every run pays it for the large arrays it
fills, unless glibc hands back memory the process freed earlier, already
touched.  The recording block in memory (48 bytes per particle and record)
is mapped by flowseq itself, in 4 KiB pages faulted in at once
(:mod:`flowseq._memory`).  ``--warm-memory`` runs with glibc keeping freed
memory in the process (``MALLOC_MMAP_MAX_=0``, ``MALLOC_TRIM_THRESHOLD_``
huge), which measures the work alone.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
import xarray as xr

import flowseq
from flowseq import Block, DragForce, Grid, make_field, track
from flowseq.kernels import step as _ks
from flowseq.kernels._jit import run
from flowseq.sequence.openers import sequence_from_dataset
from flowseq.tracking.model import FusedModel, Model
from flowseq.tracking.validate import check_particles

SHAPE = (128, 128, 64)
REGION = Block(0.0, 1.28, 0.0, 1.28, 0.0, 0.64)
LAW = flowseq.SchillerNaumann(1e-6, 1000.0)
DT = 0.002


def _velocity(grid: Grid, phase: float) -> np.ndarray:
    x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    k = 2 * np.pi / 0.64
    u = np.stack(
        [
            0.2 * np.sin(k * x + phase) * np.cos(k * y),
            -0.2 * np.cos(k * x + phase) * np.sin(k * y),
            0.05 * np.sin(k * z),
        ],
        -1,
    )
    return u.astype(np.float32)


def drags() -> dict[str, DragForce]:
    grid = Grid.from_region(REGION, 0.01)
    assert grid.shape == SHAPE
    steady = DragForce(make_field(grid, {"U_fluid": _velocity(grid, 0.0)}), LAW, region=REGION)
    times = np.arange(8) * 0.05
    frames = [make_field(grid, {"U_fluid": _velocity(grid, 2 * np.pi * t / 0.4)}) for t in times]
    ds = xr.concat([f.assign_coords(time=t) for f, t in zip(frames, times)], dim="time")
    seq = sequence_from_dataset(ds, periodic=True, period=0.4)
    return {"steady": steady, "transient": DragForce(seq, LAW, region=REGION)}


def particles(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    pos = rng.uniform((0.05, 0.05, 0.05), (1.23, 1.23, 0.59), (n, 3))
    rad = rng.uniform(40e-6, 160e-6, n)
    return pos, rad


def _timings(fns: dict, repeat: int = 3, before: dict | None = None) -> dict:
    """Every time of each of ``fns``, ``repeat`` rounds; ``before[k]()`` runs, untimed, before each call of ``fns[k]``.

    Each call starts with the page cache clean (``os.sync``, untimed): the
    kernel writes dirty pages back 30 s after they were written, and the
    bytes an earlier call wrote would otherwise go to disk during a later one.
    The sync comes before ``before[k]()``: a file removed with its pages
    still dirty would never be written at all (a run's write back, left to
    the kernel after the run, is done here, between runs).
    """
    times = {k: [] for k in fns}
    for _ in range(repeat):  # interleaved: a shared machine slows all of them alike
        for k, fn in fns.items():
            if hasattr(os, "sync"):
                os.sync()
            if before and k in before:
                before[k]()
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return times


def _best(fns: dict, repeat: int = 3, before: dict | None = None) -> dict:
    """The best time of each of ``fns`` (see :func:`_timings`)."""
    return {k: min(t) for k, t in _timings(fns, repeat, before).items()}


def _passes(drag: DragForce, pos, vel, rad, steps: int):
    """The two fused passes per step, called directly (no loop, no recording around them)."""
    p = check_particles(pos, vel, rad, 2500.0)
    model = Model(drag, p.radii, p.mass, p.density, np.array([0.0, 0.0, -9.81]), False)
    fused = FusedModel(model, False, np.full(len(pos), np.nan))
    x, v = p.positions, p.velocities
    xo, vo = np.empty_like(x), np.empty_like(v)
    xm, vm = fused.mid

    def go():
        for k in range(steps):
            t = k * DT
            for state, tl, tau, exits in (
                ((x, v, x, v, xm, vm), t, DT / 2, False),
                ((x, v, xm, vm, xo, vo), t + DT / 2, DT, True),
            ):
                params, frames, mrf = drag.kernel_inputs(tl, len(x))
                _ks.set_stage(fused.tp, tau, t + DT, exits, 9.81 * DT)
                fused.counts.fill(0)
                run(_ks.stage, len(x), *state, *fused.per, frames, params, mrf, fused.tp, *fused.work, fused.counts)

    return go


def _rk4_numpy(grid: Grid, u: np.ndarray, pos: np.ndarray, steps: int):
    """A Parcels-style RK4 tracer step: 4 trilinear samples of the steady field, vectorised numpy."""
    lo = np.asarray(grid.lo) + 0.5 * np.asarray(grid.spacing)
    h = np.asarray(grid.spacing)
    n = np.asarray(grid.shape)

    def sample(p):
        t = np.clip((p - lo) / h, 0, n - 1.000001)
        i = np.floor(t).astype(np.int64)
        f = t - i
        out = np.zeros_like(p)
        for dx in (0, 1):
            wx = f[:, 0] if dx else 1 - f[:, 0]
            for dy in (0, 1):
                wy = f[:, 1] if dy else 1 - f[:, 1]
                for dz in (0, 1):
                    wz = f[:, 2] if dz else 1 - f[:, 2]
                    out += (wx * wy * wz)[:, None] * u[i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz]
        return out

    def go():
        p = pos.copy()
        for _ in range(steps):
            k1 = sample(p)
            k2 = sample(p + 0.5 * DT * k1)
            k3 = sample(p + 0.5 * DT * k2)
            k4 = sample(p + DT * k3)
            p += DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    return go


def measure(name: str, drag: DragForce, n: int, steps: int, folder: Path) -> dict:
    pos, rad = particles(n)
    vel = drag.fluid_velocity(pos, time=0.0)
    out = np.empty_like(pos)
    kw = dict(t_end=steps * DT, dt=DT)

    def computes():
        for k in range(steps):
            drag.compute(pos, vel, rad, time=k * DT, out=out)
            drag.compute(pos, vel, rad, time=(k + 0.5) * DT, out=out)

    target = folder / f"{name}_{n}.nc"

    def to_file():
        track(drag, pos, vel, rad, 2500.0, output=target, **kw).close()

    def remove_file():  # the file of the run before: freeing its blocks is the file system's work, not recording
        target.unlink(missing_ok=True)

    record = np.random.default_rng(0).standard_normal((6, n))  # one record's bytes, as the file holds them

    def raw_bytes():
        with open(folder / f"{name}_{n}.raw", "wb") as fh:
            for _ in range(steps + 1):
                record.tofile(fh)

    fns = {
        "track": lambda: track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw),
        "raw": raw_bytes,
        "passes": _passes(drag, pos, vel, rad, steps),
        "computes": computes,
        "rec_mem": lambda: track(drag, pos, vel, rad, 2500.0, output_every=1, **kw),
        "rec_nc": to_file,
    }
    fns["track"]()  # warm up (frames, caches)
    return _best(fns, before={"rec_nc": remove_file})


@numba.njit(parallel=True, cache=True)
def _reference(n: int) -> float:
    """A trivially parallel loop (no memory traffic): how many cores the process gets."""
    acc = np.zeros(64)
    for b in numba.prange(64):
        s = 0.0
        for i in range(n):
            s += math.sin(i * 1e-7 + b)
        acc[b] = s
    return acc.sum()


def _timed(fn) -> tuple[float, float]:
    """Wall and CPU (user + system, every thread) seconds of ``fn()``."""
    c0, t0 = os.times(), time.perf_counter()
    fn()
    t1, c1 = time.perf_counter(), os.times()
    return t1 - t0, (c1.user - c0.user) + (c1.system - c0.system)


def thread_run() -> None:
    """Runs at 1e6 particles with this process's NUMBA_NUM_THREADS: best wall and CPU seconds per step."""
    n, steps = 1_000_000, 3
    _reference(10)
    best = {"reference": min(_timed(lambda: _reference(500_000)) for _ in range(3))}
    for name, drag in drags().items():
        pos, rad = particles(n)
        vel = drag.fluid_velocity(pos, time=0.0)
        fns = {
            f"track-{name}": lambda: track(drag, pos, vel, rad, 2500.0, t_end=steps * DT, dt=DT, output_every=10**9),
            f"passes-{name}": _passes(drag, pos, vel, rad, steps),
        }
        for key, fn in fns.items():
            fn()
            wall, cpu = min(_timed(fn) for _ in range(3))
            best[key] = (wall / steps, cpu / steps)
    for name, (wall, cpu) in best.items():
        print(name, wall, cpu)


def threads(repeat: int = 3) -> dict:
    """``{threads: {name: (wall, cpu)}}``, the best of ``repeat`` pairs of subprocesses."""
    times: dict = {1: {}, 2: {}}
    for _ in range(repeat):
        for k in (1, 2):
            env = dict(os.environ, NUMBA_NUM_THREADS=str(k))
            res = subprocess.run(
                [sys.executable, __file__, "--threads"], env=env, capture_output=True, text=True, check=True
            )
            for line in res.stdout.splitlines():
                name, wall, cpu = line.split()
                times[k][name] = min(times[k].get(name, (np.inf, np.inf)), (float(wall), float(cpu)))
    return times


def main() -> None:
    all_drags = drags()
    warm = all(os.environ.get(k) == v for k, v in _WARM.items())
    print(f"field {SHAPE} float32, {LAW!r}, dt = {DT}; load average {os.getloadavg()[0]:.2f}")
    print("memory: " + ("freed memory kept by glibc (--warm-memory)" if warm else "as the system gives it"))
    print(
        f"{'field':10s} {'N':>8s} {'track/passes':>13s} {'track/2compute':>15s} {'us/p-step':>10s} "
        f"{'rec mem/none':>13s} {'rec nc/none':>12s} {'bytes/track':>12s}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n, steps in ((10_000, 200), (100_000, 20), (1_000_000, 4)):
            for name, drag in all_drags.items():
                b = measure(name, drag, n, steps, Path(tmp))
                print(
                    f"{name:10s} {n:8d} {b['track'] / b['passes']:13.2f} {b['track'] / b['computes']:15.2f} "
                    f"{b['track'] / (steps * n) * 1e6:10.3f} {b['rec_mem'] / b['track']:13.2f} "
                    f"{b['rec_nc'] / b['track']:12.2f} {b['raw'] / b['track']:12.2f}"
                )
    print(f"load average {os.getloadavg()[0]:.2f}")
    t = threads()
    print(f"load average {os.getloadavg()[0]:.2f}")
    for name in t[1]:
        (w1, c1), (w2, c2) = t[1][name], t[2][name]
        print(
            f"{name:17s}: 1 thread {w1 * 1e3:6.0f} ms, 2 threads {w2 * 1e3:6.0f} ms, speed-up {w1 / w2:.2f}; "
            f"CPU 2 threads / 1 thread {c2 / c1:.2f}, cores used {c2 / w2:.2f}"
        )
    steady = all_drags["steady"]
    pos, _ = particles(100_000)
    field = _velocity(steady.grid, 0.0).astype(np.float64)
    rk4 = _best({"rk4": _rk4_numpy(steady.grid, field, pos, 5)}, repeat=2)["rk4"]
    print(f"numpy RK4 tracer (Parcels-style), 1e5 particles: {rk4 / (5 * 100_000) * 1e6:.3f} us/particle-step")


def recording(repeat: int = 5) -> None:
    """``--recording``: only recording every step to a file / none, at 1e5 and 1e6 particles, in ABBA rounds.

    Each round runs none, to a file, to a file, none, back to back (fewer runs
    between the two it compares than in the whole benchmark: no raw writes, no
    in-memory recording filling memory in between); its ratio is the two runs
    to a file over the two recording none, which cancels a drift of the
    machine's speed within the round.  Printed: the median of the ``repeat``
    rounds' ratios (and their range), the best run to a file over the best
    recording none, and the same median for the round's second run recording
    none over its first (A/A, the same work twice): how far two runs of one
    kind differ on the machine at that moment, the noise a ratio stands
    in.  (The second follows a run that wrote a file, the first one that did
    not: the A/A ratio also holds what a file's writing leaves to the runs
    after it, such as the host's work for the disk after the sync.)  Each size
    runs a short and a 5 times longer run: the difference of the two is the
    steps alone, so the ratio of those differences (``per step``, from the
    rounds' medians) is rec nc/none on a step (printed beside the time of a
    step recording none), and what is left of the short run's difference
    (``per run``) is recording's cost once per run: making the file, writing
    the last block, opening the result.
    """
    all_drags = drags()
    print(f"load average {os.getloadavg()[0]:.2f}")
    abba = (("none", "a"), ("nc", "a"), ("nc", "b"), ("none", "b"))
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "rec.nc"
        for n, short in ((100_000, 20), (1_000_000, 4)):
            for name, drag in all_drags.items():
                pos, rad = particles(n)
                vel = drag.fluid_velocity(pos, time=0.0)
                fns = {}
                for steps in (short, 5 * short):
                    kw = dict(t_end=steps * DT, dt=DT)
                    none = lambda kw=kw: track(drag, pos, vel, rad, 2500.0, output_every=10**9, **kw)  # noqa: E731
                    nc = lambda kw=kw: track(drag, pos, vel, rad, 2500.0, output=target, **kw).close()  # noqa: E731
                    for kind, leg in abba:
                        fns[(kind, steps, leg)] = none if kind == "none" else nc
                for steps in (short, 5 * short):  # warm up
                    target.unlink(missing_ok=True)
                    fns[("nc", steps, "a")]()
                    fns[("none", steps, "a")]()
                remove = {key: lambda: target.unlink(missing_ok=True) for key in fns if key[0] == "nc"}
                times = {k: np.array(t) for k, t in _timings(fns, repeat, before=remove).items()}
                median = {}
                for steps in (short, 5 * short):
                    none_a, none_b = times[("none", steps, "a")], times[("none", steps, "b")]
                    nc_a, nc_b = times[("nc", steps, "a")], times[("nc", steps, "b")]
                    ratios, aa = (nc_a + nc_b) / (none_a + none_b), none_b / none_a
                    best = min(nc_a.min(), nc_b.min()) / min(none_a.min(), none_b.min())
                    median[steps] = (np.median(none_a + none_b) / 2, np.median(nc_a + nc_b) / 2)
                    print(
                        f"{name:10s} {n:8d} x {steps:3d} steps: none {median[steps][0] * 1e3:7.1f} ms  "
                        f"to a file {median[steps][1] * 1e3:7.1f} ms (medians)  rec nc/none: median of "
                        f"{repeat} rounds {np.median(ratios):.3f} ({ratios.min():.2f}-{ratios.max():.2f}), best "
                        f"{best:.2f};  none/none (A/A) {np.median(aa):.3f} ({aa.min():.2f}-{aa.max():.2f})"
                    )
                long = 5 * short
                (none_s, nc_s), (none_l, nc_l) = median[short], median[long]
                per_step = (nc_l - nc_s) / (none_l - none_s)
                step = (none_l - none_s) / (long - short)
                per_run = nc_s - none_s - short * (per_step - 1) * step
                print(
                    f"{name:10s} {n:8d}   per step: rec nc/none {per_step:.2f} (a step recording none: {step * 1e3:.1f} ms); "
                    f"per run: {per_run * 1e3:+.1f} ms"
                )
    print(f"load average {os.getloadavg()[0]:.2f}")


_WARM = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(2**46)}

if __name__ == "__main__":
    if "--warm-memory" in sys.argv and any(os.environ.get(k) != v for k, v in _WARM.items()):
        os.execve(sys.executable, [sys.executable, *sys.argv], dict(os.environ, **_WARM))
    if "--threads" in sys.argv:
        thread_run()
    elif "--recording" in sys.argv:
        after = sys.argv[sys.argv.index("--recording") + 1 :]
        recording(max(1, int(after[0])) if after and after[0].isdigit() else 5)
    else:
        main()
