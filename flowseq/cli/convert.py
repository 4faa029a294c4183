"""``flowseq convert``: a text/CSV field or a sequence to one NetCDF (.nc) or HDF5 (.h5) file."""

from __future__ import annotations

import argparse
from pathlib import Path

from .options import (
    UserError,
    add_command,
    add_read_options,
    add_sequence_options,
    is_sequence,
    open_field,
    refuse_existing,
)

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``convert`` on the subcommand set ``sub``."""
    p = add_command(
        sub,
        "convert",
        "text/CSV field, a sequence, an OpenFOAM case or a VTK series -> NetCDF (.nc) or HDF5 (.h5)",
        "Convert a field file (text, CSV, NetCDF, HDF5), a whole sequence, an OpenFOAM case or a VTK series\n"
        "to one NetCDF or HDF5 file.  A text/CSV field needs a grid: --region with --binsize, or none when its\n"
        "points are a lattice's centres.",
        [
            "flowseq convert data_samples/steady_U.txt U.nc --region 0 0.32 0 0.32 0 0.16 --binsize 0.02",
            "flowseq convert data_samples/vortex.seq vortex.nc --periodic",
        ],
    )
    p.add_argument(
        "input",
        help="text/CSV field, NetCDF/HDF5 field, sequence file, OpenFOAM case directory, VTK file or .pvd/.series",
    )
    p.add_argument("output", help="output file: .nc, .h5 (or .txt)")
    add_read_options(p)
    add_sequence_options(p)
    p.add_argument("--float32", action="store_true", help="store values as float32 (half the size)")
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Convert ``args.input`` to ``args.output``; a sequence becomes one file with a time dimension."""
    from ..grid import Grid
    from ..io import writable_kind, write_field
    from ..io.detect import BINARY_KINDS, suffix_kind

    out = Path(args.output)
    refuse_existing(out, args.force)
    writable_kind(out)  # an unknown suffix is refused before the input is read
    dtype = "float32" if args.float32 else None
    if is_sequence(args.input):
        from ..sequence import convert_sequence

        if suffix_kind(out) not in BINARY_KINDS:
            raise UserError(
                f"{args.input} is a sequence: it converts to one .nc or .h5 file with a time dimension, not {out.name}"
            )
        seq = open_field(args.input, args)
        convert_sequence(seq, out, force=args.force, dtype=dtype, progress=not args.quiet)
        print(f"wrote {out}: {len(seq)} frames on {seq.grid.describe()}")
        return 0
    ds = open_field(args.input, args, progress=not args.quiet)
    write_field(ds, out, force=args.force, dtype=dtype)
    print(f"wrote {out}: {', '.join(ds.data_vars)} on {Grid.from_dataset(ds).describe()}")
    return 0
