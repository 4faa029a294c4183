"""``flowseq info``: describe a field or a sequence (grid, times, variables, memory)."""

from __future__ import annotations

import argparse

from .options import add_command, add_read_options, add_sequence_options, open_field

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``info`` on the subcommand set ``sub``."""
    p = add_command(
        sub,
        "info",
        "describe a field or a sequence",
        "Print the grid, the times and period, the variables and their ranges, and the memory per frame.",
        ["flowseq info data_samples/vortex.seq", "flowseq info data_samples/steady_U.nc"],
    )
    p.add_argument("file", help="field file, sequence file, OpenFOAM case directory, VTK file or .pvd/.series")
    add_read_options(p)
    add_sequence_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print :func:`flowseq.info.describe` of ``args.file``."""
    from ..info import describe, describe_cfd
    from ..io.detect import CFD_KINDS, detect

    if detect(args.file) in CFD_KINDS and args.region is None and args.binsize is None:
        print(describe_cfd(args.file))
        return 0
    obj = open_field(args.file, args)
    print(describe(obj, args.file))
    return 0
