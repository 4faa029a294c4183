"""The ``flowseq`` command line: ``convert``, ``coords``, ``info``, ``drag``, ``track``.

A thin argparse layer over the library, one module per subcommand
(:mod:`~flowseq.cli.convert`, :mod:`~flowseq.cli.coords`,
:mod:`~flowseq.cli.info`, :mod:`~flowseq.cli.drag`,
:mod:`~flowseq.cli.track`) over the shared options of
:mod:`~flowseq.cli.options`.  Heavy modules are imported inside the command
that needs them.  A user mistake (any :class:`~flowseq.errors.FlowseqError`,
a missing file, a bad option) prints one line ``flowseq: error: ...`` on
stderr and exits with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import convert, coords, drag, info, track
from .options import Parser, run

__all__ = ["main", "build_parser"]

#: the subcommands, in the order ``flowseq --help`` lists them
COMMANDS = (convert, coords, info, drag, track)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``flowseq`` and its subcommands."""
    parser = Parser(prog="flowseq", description="One-way CFD -> DEM coupling: fields, sequences, drag, tracking.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _version() -> str:
    from .. import __version__

    return f"flowseq {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    return run(build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
