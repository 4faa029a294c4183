"""Cubic vs linear time interpolation: accuracy (convergence) and throughput.

Accuracy: two analytic periodic flows, sampled at 8, 16, 32, 64 frames per
period (periodic sequences, default period), evaluated through
``DragForce.fluid_velocity`` at random times:

* a travelling wave ``u = (sin(k x - w t), 0, 0)``;
* a co-rotating Lamb-Oseen vortex pair whose centres turn about the origin
  (and, without a target, the same pair with a core smaller than the
  distance it moves per frame: under-resolved in time).

The error is measured at random *cell centres*, where trilinear sampling is
exact, so it is the time-interpolation error alone; the error at fully
random positions (time + space error) is printed too.  Targets: at 16
frames/period the cubic error <= 1/4 of the linear one; orders ~2 (linear)
and ~3 (cubic).  The plot goes to ``docs/cubic_convergence.png``.

Throughput: 10^6 particles, 128^3 cells, drag with the cubic blend (4
frames) against the linear one (2 frames), each with the frames blended per
particle in the kernel (``blend="kernel"``: what the default ``"auto"`` does
when the caller gives no ``npoints``) and once per time on the grid
(``blend="grid"``).  Target: cubic >= 0.6x linear.

Run:  /work/venv/bin/python benchmarks/bench_cubic.py [--n 1000000] [--cells 128] [--no-plot]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import flowseq
from flowseq.field import make_field
from flowseq.grid import Grid
from flowseq.sequence import sequence_from_dataset

FPP = (8, 16, 32, 64)
PERIOD = 1.0
OMEGA = 2 * math.pi / PERIOD


# -- analytic flows -------------------------------------------------------------------
def wave(t, x, y, z):
    k = 2 * math.pi
    u = np.zeros(np.broadcast(x, y, z).shape + (3,))
    u[..., 0] = np.sin(k * x - OMEGA * t)
    return u


def vortex_pair(radius=0.35, core=0.3, gamma=1.0):
    """Two co-rotating Lamb-Oseen vortices (core radius ``core``) turning about the origin."""

    def flow(t, x, y, z):
        u = np.zeros(np.broadcast(x, y, z).shape + (3,))
        for sign in (1.0, -1.0):
            cx, cy = sign * radius * math.cos(OMEGA * t), sign * radius * math.sin(OMEGA * t)
            dx, dy = x - cx, y - cy
            r2 = dx * dx + dy * dy
            f = np.where(r2 > 1e-24, -np.expm1(-r2 / core**2) / np.maximum(r2, 1e-300), 1.0 / core**2)
            u[..., 0] += -gamma / (2 * math.pi) * f * dy
            u[..., 1] += gamma / (2 * math.pi) * f * dx
        return u

    return flow


_PLANE = Grid((-1, -1, 0), (1, 1, 0.1), (64, 64, 1))

#: name -> (flow, grid, whether the 16 frames/period target applies)
FLOWS = {
    "travelling wave": (wave, Grid((0, 0, 0), (1, 0.1, 0.1), (64, 2, 2)), True),
    "vortex pair": (vortex_pair(0.35, 0.3), _PLANE, True),
    # a core smaller than the distance a vortex moves between frames at 16
    # frames/period (0.16): under-resolved in time, no target; shows the limit
    "vortex pair, small core": (vortex_pair(0.4, 0.15), _PLANE, False),
}


def sequence(flow, grid, fpp, method):
    x, y, z = grid.centers()
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    times = np.linspace(0.0, PERIOD, fpp + 1)  # last frame == first: default period
    u = np.stack([flow(t, X, Y, Z) for t in times])
    u[-1] = u[0]
    return sequence_from_dataset(
        make_field(grid, {"U_fluid": u}, time=times), periodic=True, time_interpolation=method, prefetch=False
    )


def errors(flow, grid, fpp, method, rng, ntimes=200, npos=200):
    seq = sequence(flow, grid, fpp, method)
    drag = flowseq.DragForce(
        seq,
        model=flowseq.Stokes(fluid_viscosity=1e-3, fluid_density=1.0),
        region=flowseq.Block(*np.ravel(np.column_stack([grid.lo, grid.hi]))),
    )
    pts_c = grid.center_points()
    h = grid.spacing
    e_c, e_r = [], []
    for t in rng.uniform(-3 * PERIOD, 7 * PERIOD, ntimes):
        pc = pts_c[rng.integers(0, len(pts_c), npos)]
        pr = rng.uniform(grid.lo + h / 2, grid.hi - h / 2, (npos, 3))
        for pts, acc in ((pc, e_c), (pr, e_r)):
            got = drag.fluid_velocity(pts, time=t)
            exact = flow(t, pts[:, 0], pts[:, 1], pts[:, 2])
            acc.append(np.abs(got - exact).max(axis=1))
    e_c, e_r = np.concatenate(e_c), np.concatenate(e_r)
    return float(np.sqrt(np.mean(e_c**2))), float(e_c.max()), float(np.sqrt(np.mean(e_r**2)))


def accuracy(plot: bool) -> bool:
    rng = np.random.default_rng(2026)
    results = {}
    ok = True
    for name, (flow, grid, target) in FLOWS.items():
        results[name] = {}
        print(f"[accuracy] {name}: RMS / max error of the fluid velocity at random cell centres and times")
        print(
            f"  {'frames/period':>13} | {'linear rms':>10} {'max':>9} | {'cubic rms':>10} {'max':>9} | cubic/linear | (random pos: lin, cub rms)"
        )
        for fpp in FPP:
            lin = errors(flow, grid, fpp, "linear", rng)
            cub = errors(flow, grid, fpp, "cubic", rng)
            results[name][fpp] = (lin, cub)
            print(
                f"  {fpp:>13} | {lin[0]:10.3e} {lin[1]:9.2e} | {cub[0]:10.3e} {cub[1]:9.2e} | {cub[0] / lin[0]:12.3f} |"
                f" ({lin[2]:.2e}, {cub[2]:.2e})"
            )
        for label, j in (("linear", 0), ("cubic", 1)):
            e = [results[name][f][j][0] for f in FPP]
            orders = [math.log2(e[i] / e[i + 1]) for i in range(len(FPP) - 1)]
            print(f"  order ({label}): " + ", ".join(f"{o:.2f}" for o in orders))
        r16 = results[name][16][1][0] / results[name][16][0][0]
        if target:
            ok &= r16 <= 0.25
            print(
                f"  at 16 frames/period cubic/linear = {r16:.3f} (target <= 0.25): {'OK' if r16 <= 0.25 else 'MISSED'}"
            )
        else:
            print(f"  at 16 frames/period cubic/linear = {r16:.3f} (under-resolved in time: no target)")
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker

        fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 4.2), constrained_layout=True)
        for ax, (name, res) in zip(axes, results.items()):
            f = np.array(FPP, dtype=float)
            lin = np.array([res[k][0][0] for k in FPP])
            cub = np.array([res[k][1][0] for k in FPP])
            ax.loglog(f, lin, "o-", label="linear")
            ax.loglog(f, cub, "s-", label="cubic (Catmull-Rom)")
            ax.loglog(f, lin[0] * (f / f[0]) ** -2, "k:", lw=1, label="slope -2")
            ax.loglog(f, cub[0] * (f / f[0]) ** -3, "k--", lw=1, label="slope -3")
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            ax.set_xticks(FPP, [str(k) for k in FPP])
            ax.set_xlabel("frames per period")
            ax.set_ylabel("RMS error of fluid velocity")
            ax.set_title(name)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
        out = Path(__file__).resolve().parent.parent / "docs" / "cubic_convergence.png"
        out.parent.mkdir(exist_ok=True)
        fig.savefig(out, dpi=110)
        print(f"  plot written to {out}")
    return ok


def throughput(n: int, cells: int) -> None:
    rng = np.random.default_rng(7)
    grid = Grid((0, 0, 0), (1, 1, 1), (cells,) * 3)
    times = np.arange(6, dtype=float)
    u = rng.normal(size=(len(times),) + grid.shape + (3,))
    ds = make_field(grid, {"U_fluid": u}, time=times)
    h = grid.spacing
    pos = rng.uniform(grid.lo + h / 2, grid.hi - h / 2, (n, 3))
    vel = rng.normal(size=(n, 3))
    rad = rng.uniform(1e-4, 1e-3, n)
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    out = np.empty((n, 3))
    res = {}
    for blend in ("kernel", "grid"):
        for method in ("linear", "cubic"):
            seq = sequence_from_dataset(ds, time_interpolation=method, prefetch=False, blend=blend)
            drag = flowseq.DragForce(seq, model=law, region=flowseq.Block(0, 1, 0, 1, 0, 1))
            t = 2.4
            drag.compute(pos, vel, rad, time=t, out=out)
            nfr = len(seq.frames_at(t, ["U_fluid"]))
            # a new time every call, so that no blend is reused
            best = min(_timed(lambda: drag.compute(pos, vel, rad, time=t + 1e-6 * (k + 1), out=out)) for k in range(3))
            res[blend, method] = (best, nfr)
    print(f"[throughput] {n:.0e} particles, {cells}^3 cells")
    for blend in ("kernel", "grid"):
        lin, cub = res[blend, "linear"][0], res[blend, "cubic"][0]
        print(
            f"  blend={blend!r}: linear ({res[blend, 'linear'][1]} term(s)) {lin * 1e3:8.1f} ms, "
            f"cubic ({res[blend, 'cubic'][1]} term(s)) {cub * 1e3:8.1f} ms"
        )
        print(f"    ratio cubic throughput / linear ({blend}) : {lin / cub:6.2f}x   (target >= 0.6x)")
    print(
        f"  ratio cubic blend='grid' / linear blend='kernel': "
        f"{res['kernel', 'linear'][0] / res['grid', 'cubic'][0]:6.2f}x"
    )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--cells", type=int, default=128)
    ap.add_argument("--no-plot", action="store_true")
    args = ap.parse_args(argv)
    accuracy(plot=not args.no_plot)
    throughput(args.n, args.cells)


if __name__ == "__main__":
    main()
