"""Generate flowseq's bundled sample fields (deterministic; run from anywhere).

    python data_samples/make_samples.py [--force]

Writes, beside this script:

* ``steady_U.txt`` / ``steady_U.nc`` — a steady field on a 16 x 16 x 8 grid
  (DEM text format ``x y z U_x U_y U_z``, and NetCDF), with ``steady.in``, a
  DEM script that reads the text file;
* ``vortex_00.nc`` ... ``vortex_15.nc`` + ``vortex.seq`` — one period (16
  frames, ``period 2``) of a transient, periodic flow on a 32 x 16 x 12 grid:
  a mean flow in x carrying a row of Taylor–Green-like vortices that are
  advected one wavelength per period and pulse in strength; with
  ``vortex.in``, a DEM script (``fix ... dragforce/field/transient ...
  sequence_file vortex.seq is_periodic_in_time yes``).

The velocity (:func:`vortex_velocity`) is divergence-free:

    x' = x - c t,     A(y, t) = A0 (1 + a_t sin(2 pi t / T)) (1 + a_y cos(2 pi y / Ly))
    u  = U0 + A sin(kx x') cos(kz z)
    v  = 0
    w  = -A (kx / kz) cos(kx x') sin(kz z)

with ``kx = 2 pi / wavelength``, ``kz = pi / H`` (no flow through the floor
and the lid) and ``c = wavelength / T``, so the flow repeats after ``T``.
Units are SI: water (``nu = 1e-6 m^2/s``, ``rho = 1000 kg/m^3``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: parameters of the transient sample flow [SI]
VORTEX = {
    "lo": (0.0, 0.0, 0.0),
    "hi": (0.32, 0.16, 0.12),
    "binsize": 0.01,  # -> 32 x 16 x 12 cells
    "U0": 0.03,  # mean flow [m/s]
    "A0": 0.04,  # vortex velocity amplitude [m/s]
    "wavelength": 0.16,  # [m]: two vortex pairs along x
    "period": 2.0,  # [s]
    "a_t": 0.25,  # relative pulsation of the vortex strength
    "a_y": 0.3,  # relative variation of the strength across y
    "frames": 16,
}

#: the steady sample: the vortex flow frozen at t = 0 on a coarser, taller box
STEADY = {"lo": (0.0, 0.0, 0.0), "hi": (0.32, 0.32, 0.16), "binsize": 0.02}  # -> 16 x 16 x 8

FLUID = {"fluid_viscosity": 1e-6, "fluid_density": 1000.0}


def vortex_velocity(points, t: float, params: dict | None = None) -> np.ndarray:
    """The analytic sample velocity at ``points`` (N, 3) and time ``t`` [s] -> (N, 3) [m/s]."""
    p = {**VORTEX, **(params or {})}
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    height = p["hi"][2] - p["lo"][2]
    ly = p["hi"][1] - p["lo"][1]
    kx = 2.0 * math.pi / p["wavelength"]
    kz = math.pi / height
    c = p["wavelength"] / p["period"]
    amp = p["A0"] * (1.0 + p["a_t"] * math.sin(2.0 * math.pi * t / p["period"]))
    amp = amp * (1.0 + p["a_y"] * np.cos(2.0 * math.pi * (y - p["lo"][1]) / ly))
    xs = x - p["lo"][0] - c * t
    zs = z - p["lo"][2]
    u = p["U0"] + amp * np.sin(kx * xs) * np.cos(kz * zs)
    w = -amp * (kx / kz) * np.cos(kx * xs) * np.sin(kz * zs)
    return np.stack([u, np.zeros_like(u), w], axis=-1)


def _grid(spec):
    from flowseq import Block, Grid

    return Grid.from_region(
        Block(spec["lo"][0], spec["hi"][0], spec["lo"][1], spec["hi"][1], spec["lo"][2], spec["hi"][2]), spec["binsize"]
    )


def _field(grid, t, params=None):
    from flowseq import make_field

    pts = grid.center_points()
    u = vortex_velocity(pts, t, params).reshape(grid.shape + (3,))
    return make_field(
        grid, {"U_fluid": u}, units={"U_fluid": "m s-1"}, attrs={"title": "flowseq sample: moving vortices"}
    )


def _write_nc(ds, path: Path, force: bool) -> None:
    from flowseq import write_field

    write_field(ds, path, force=force, dtype="float32")


def _write_text(grid, u: np.ndarray, path: Path, force: bool) -> None:
    """The DEM text format, written here so that the sample does not depend on flowseq's text writer."""
    from flowseq.io._atomic import atomic_output

    pts = grid.center_points()
    rows = np.column_stack([pts, u.reshape(-1, 3)])
    with atomic_output(path, force=force) as tmp:
        np.savetxt(tmp, rows, fmt="%.6f %.6f %.6f %.9g %.9g %.9g", header="x y z U_x U_y U_z", comments="")


def _write(path: Path, text: str, force: bool) -> None:
    from flowseq.io._atomic import atomic_output

    with atomic_output(path, force=force) as tmp:
        tmp.write_text(text)


def _box(spec) -> str:
    lo, hi = spec["lo"], spec["hi"]
    return f"{lo[0]:g} {hi[0]:g} {lo[1]:g} {hi[1]:g} {lo[2]:g} {hi[2]:g}"


def make_steady(folder: Path = HERE, force: bool = False) -> list[Path]:
    grid = _grid(STEADY)
    params = {"lo": STEADY["lo"], "hi": STEADY["hi"]}
    ds = _field(grid, 0.0, params)
    txt, nc, script = folder / "steady_U.txt", folder / "steady_U.nc", folder / "steady.in"
    _write_text(grid, ds["U_fluid"].values, txt, force)
    _write_nc(ds, nc, force)
    _write(
        script,
        "# flowseq sample: a steady field (the vortex flow frozen at t = 0) read from the DEM text format\n"
        f"region box block {_box(STEADY)} units box\n"
        "fix drag all dragforce/field Schiller_Naumann fluid_viscosity 1e-6 fluid_density 1000 region box &\n"
        f"    binsize {STEADY['binsize']:g} file steady_U.txt\n",
        force,
    )
    return [txt, nc, script]


def make_vortex(folder: Path = HERE, force: bool = False) -> list[Path]:
    grid = _grid(VORTEX)
    n, period = VORTEX["frames"], VORTEX["period"]
    paths = []
    lines = [
        "# flowseq sample: one period of moving, pulsing vortices in a mean flow (see make_samples.py)",
        f"period {period:g}",
    ]
    for k in range(n):
        t = k * period / n
        path = folder / f"vortex_{k:02d}.nc"
        _write_nc(_field(grid, t), path, force)
        paths.append(path)
        lines.append(f"{t:.6g} {path.name}")
    seq = folder / "vortex.seq"
    _write(seq, "\n".join(lines) + "\n", force)
    script = folder / "vortex.in"
    _write(
        script,
        "# flowseq sample: particles in a transient, periodic flow.  Run: flowseq track --script vortex.in\n"
        f"region box block {_box(VORTEX)} units box\n"
        "fix drag all dragforce/field/transient Schiller_Naumann fluid_viscosity 1e-6 fluid_density 1000 region box &\n"
        f"    binsize {VORTEX['binsize']:g} sequence_file vortex.seq is_periodic_in_time yes\n",
        force,
    )
    return paths + [seq, script]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="overwrite existing sample files")
    ap.add_argument("--out", type=Path, default=HERE, help="folder to write into (default: beside this script)")
    args = ap.parse_args(argv)
    written = make_steady(args.out, args.force) + make_vortex(args.out, args.force)
    total = sum(p.stat().st_size for p in written)
    print(f"wrote {len(written)} files, {total / 1e6:.2f} MB, into {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
