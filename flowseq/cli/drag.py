"""``flowseq drag``: the drag forces on the particles of a CSV file, at one or several times."""

from __future__ import annotations

import argparse
from pathlib import Path

from .options import (
    UserError,
    add_command,
    add_model_options,
    add_read_options,
    add_sequence_options,
    drag_force,
    open_field,
    refuse_existing,
)
from .terms import add_term_options, fluid_forces

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``drag`` on the subcommand set ``sub``."""
    p = add_command(
        sub,
        "drag",
        "drag forces on the particles of a CSV file",
        "Compute the drag force on each particle of a CSV file (columns x y z vx vy vz radius) in a field,\n"
        "at one or several times of a sequence; options named as on the DEM fix dragforce/field page.",
        [
            "flowseq drag data_samples/steady_U.nc particles.csv -o forces.csv --fluid_viscosity 1e-6 "
            "--fluid_density 1000",
            "flowseq drag data_samples/vortex.seq particles.csv -o forces.nc --time 0.25 --periodic "
            "--fluid_viscosity 1e-6 --fluid_density 1000",
        ],
    )
    p.add_argument("field", metavar="FIELD_OR_SEQUENCE", help="field file (text, CSV, NetCDF, HDF5) or sequence file")
    p.add_argument("particles", metavar="PARTICLES.csv", help="CSV with columns x y z vx vy vz radius")
    p.add_argument("-o", "--output", required=True, help="forces: .csv or .nc")
    p.add_argument(
        "--time",
        type=float,
        action="append",
        help="time (needed for a sequence); repeat for several, written as OUTPUT_0000.csv, OUTPUT_0001.csv, ...",
    )
    add_read_options(p)
    add_sequence_options(p)
    add_model_options(p)
    add_term_options(p)
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the forces on ``args.particles``: one file, or one per ``--time`` (``OUTPUT_0000``, ...)."""
    from ..io.particles import check_forces_target, read_particles, write_forces

    out = Path(args.output)
    refuse_existing(out, args.force)
    times = args.time or [None]
    # every output and every time is checked before anything is written
    paths = [out] if len(times) == 1 else [out.with_name(f"{out.stem}_{k:04d}{out.suffix}") for k in range(len(times))]
    for path in paths:
        check_forces_target(path, args.force)
    field = open_field(args.field, args)
    drag = drag_force(field, args)
    drag = fluid_forces(drag, args) or drag  # with terms: a dict, each term its own columns
    pos, vel, rad = read_particles(args.particles)
    if hasattr(field, "times") and not args.time:
        raise UserError(f"{args.field} is a transient sequence: give the time(s) with --time T")
    forces = [drag.compute(pos, vel, rad, time=t) for t in times]
    for path, t, f in zip(paths, times, forces):
        write_forces(path, pos, f, time=t, force=args.force)
    if len(times) > 1:
        out = out.with_name(f"{out.stem}_NNNN{out.suffix}")
    print(f"wrote {out}: forces on {len(pos)} particles at {len(times)} time(s)")
    return 0
