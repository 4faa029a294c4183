"""``flowseq coords``: the coordinates file of a grid (one line per bin centre)."""

from __future__ import annotations

import argparse

from .options import add_command, add_grid_options, binsize

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``coords`` on the subcommand set ``sub``."""
    p = add_command(
        sub,
        "coords",
        "write the coordinates file of a grid (one line per bin centre)",
        "Write the bin centres of the grid --region/--binsize, one 'x y z' line each, in the file order of\n"
        "the readers: fill in the values and read it back exactly.",
        ["flowseq coords --region -1 1 -1 1 0 1 --binsize 1 -o coords.txt"],
    )
    add_grid_options(p, required=True, title="grid")
    p.add_argument("-o", "--output", required=True, help="coordinates file to write")
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the bin centres of ``Grid.from_region(--region, --binsize)`` to ``--output``."""
    from ..grid import Grid
    from ..io import write_coords
    from ..regions import Block

    grid = Grid.from_region(Block(*args.region), binsize(args.binsize))
    write_coords(grid, args.output, force=args.force)
    print(f"wrote {args.output}: {grid.ncells} bin centres of {grid.describe()}")
    return 0
