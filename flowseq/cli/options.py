"""The command line's shared layer: option groups, their conversion, opening the input, one-line errors.

Every subcommand module (:mod:`~flowseq.cli.convert`, ...) builds its parser
from the option groups here and turns the parsed options into library calls
with the helpers here.  A user mistake (a :class:`UserError`, any
:class:`~flowseq.errors.FlowseqError`, a missing file) is printed by
:func:`run` as ``flowseq: error: ...`` on stderr (one line, plus an indented
quoted context for a script line), with exit status :data:`EXIT_USAGE` and
no traceback; library messages are put in command-line terms on the way
(:mod:`flowseq.cli.messages`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from ..errors import FlowseqError
from .messages import error_lines, in_cli_terms, usage_message

if TYPE_CHECKING:
    import xarray as xr

    from ..force import DragForce
    from ..sequence import FlowSequence

__all__ = [
    "EXIT_USAGE",
    "UserError",
    "Parser",
    "add_command",
    "add_grid_options",
    "add_read_options",
    "add_sequence_options",
    "add_model_options",
    "binsize",
    "grid_kwargs",
    "columns",
    "refuse_existing",
    "is_sequence",
    "open_field",
    "drag_force",
    "run",
]

#: exit status of a user mistake
EXIT_USAGE = 2
#: exit status after Ctrl-C
EXIT_INTERRUPTED = 130

#: the block options' metavars
_BLOCK = ("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI")


class UserError(Exception):
    """A mistake on the command line, reported as one line."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block), with a suggestion and the right ``--help``."""

    def error(self, message: str) -> NoReturn:
        raise UserError(usage_message(message, self.prog, self._option_string_actions))

    def parse_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None):
        """As argparse's, but an unknown option is reported by the subcommand it was given to."""
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            self._command_parser(ns).error("unrecognized arguments: " + " ".join(extras))
        return ns

    def _command_parser(self, ns: argparse.Namespace) -> argparse.ArgumentParser:
        """The parser of the subcommand ``ns`` chose (this one if none)."""
        for action in self._subparsers._group_actions if self._subparsers else ():
            chosen = action.choices.get(getattr(ns, action.dest, None) or "")
            if chosen is not None:
                return chosen
        return self


def add_command(sub: argparse._SubParsersAction, name: str, summary: str, description: str, examples: Sequence[str]):
    """A subcommand parser whose ``--help`` has a ``description`` and ``examples`` (shell lines)."""
    epilog = "examples:\n" + "\n".join(f"  {line}" for line in examples)
    return sub.add_parser(
        name,
        help=summary,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


# -- option groups -------------------------------------------------------------


def add_grid_options(
    p: argparse.ArgumentParser, *, required: bool = False, title: str = "grid (text/CSV input)"
) -> None:
    """``--region`` and ``--binsize``: the grid of a text/CSV input (``title``: the help group's name)."""
    g = p.add_argument_group(title)
    g.add_argument(
        "--region",
        nargs=6,
        type=float,
        metavar=_BLOCK,
        required=required,
        help="block the grid covers (as the DEM 'region block' command)",
    )
    g.add_argument(
        "--binsize",
        nargs="+",
        type=float,
        metavar="B",
        required=required,
        help="bin size, one number or three (rounded up to fit a whole number of bins)",
    )


def add_read_options(p: argparse.ArgumentParser) -> None:
    """The grid options and how to read a text/CSV input."""
    add_grid_options(p)
    g = p.add_argument_group("reading text/CSV")
    g.add_argument("--interpolate", action="store_true", help="average points per bin, fill empty bins from neighbours")
    g.add_argument(
        "--scattered",
        action="store_true",
        help="points are scattered (e.g. cell centres of an unstructured mesh); implies --interpolate",
    )
    g.add_argument("--rho", metavar="FILE", help="separate density file (header 'x y z rho_fluid')")
    g.add_argument(
        "--columns",
        metavar="MAP",
        help="CSV column mapping NAME=HEADER,... (e.g. x=Points:0,y=Points:1,z=Points:2,U_x=U:0,U_y=U:1,U_z=U:2) "
        "or a preset name (paraview, fluent)",
    )


def add_sequence_options(p: argparse.ArgumentParser) -> None:
    """How to open a transient sequence."""
    g = p.add_argument_group("transient sequences")
    g.add_argument("--periodic", action="store_true", help="the sequence is periodic in time")
    g.add_argument("--period", type=float, help="period (default: the sequence file's, else t_last - t_0)")
    g.add_argument(
        "--extrapolation", choices=("error", "hold"), default="error", help="outside the covered times (non-periodic)"
    )
    g.add_argument("--time-interpolation", choices=("linear", "cubic"), default="linear", help="blend between frames")
    g = p.add_argument_group("CFD outputs (OpenFOAM case, VTK file, .pvd/.series)")
    g.add_argument("--times", nargs=2, type=float, metavar=("T0", "T1"), help="only the frames within T0..T1")
    g.add_argument(
        "--mapping",
        choices=("linear", "nearest", "bin"),
        default="linear",
        help="scattered points onto the grid: Delaunay linear (default), nearest point, or bin mean",
    )


def add_model_options(p: argparse.ArgumentParser) -> None:
    """The drag model, with the names of the DEM ``fix dragforce/field`` page."""
    from ..drag import LAW_CHOICES

    g = p.add_argument_group("drag model (names as on the DEM fix dragforce/field page)")
    g.add_argument(
        "--model",
        default=LAW_CHOICES[0],
        help=", ".join(f"{name} (default)" if k == 0 else name for k, name in enumerate(LAW_CHOICES)),
    )
    g.add_argument("--Cd", "--cd", dest="cd", type=float, help="drag coefficient for const_Cd")
    g.add_argument(
        "--fluid_viscosity",
        "--fluid-viscosity",
        dest="fluid_viscosity",
        type=float,
        help="kinematic viscosity (required; 0 for the Newton regime)",
    )
    g.add_argument(
        "--fluid_density",
        "--fluid-density",
        dest="fluid_density",
        type=float,
        help="fluid density (required unless --use_density_field)",
    )
    g.add_argument("--sphericity", type=float, help="particle sphericity for haider_levenspiel (default 1)")
    g.add_argument(
        "--drag-region",
        nargs=6,
        type=float,
        metavar=_BLOCK,
        help="block in which particles get a force (default: the whole field)",
    )
    g.add_argument("--attenuate", type=float, default=1.0, help="scale factor of the drag")
    g.add_argument(
        "--interpolateRun",
        "--interpolate-run",
        dest="interpolate_run",
        choices=("yes", "no"),
        default="yes",
        help="trilinear interpolation to the particle (yes) or the bin value (no)",
    )
    g.add_argument(
        "--use_density_field",
        "--use-density-field",
        dest="use_density_field",
        action="store_true",
        help="use the rho_fluid field instead of --fluid_density",
    )
    g.add_argument(
        "--check_mesh",
        "--check-mesh",
        dest="check_mesh",
        action="store_true",
        help="refuse particles larger than the smallest bin (as the DEM fix's check_mesh)",
    )


# -- options -> library arguments ------------------------------------------------------


def binsize(values: Sequence[float] | None) -> float | tuple[float, ...] | None:
    """``--binsize``: one number, or three."""
    if values is None:
        return None
    if len(values) not in (1, 3):
        raise UserError(f"--binsize takes one number or three, got {len(values)}")
    return values[0] if len(values) == 1 else tuple(values)


def grid_kwargs(args: argparse.Namespace) -> dict:
    """``region=`` and ``binsize=`` for the readers, or nothing (the grid is inferred)."""
    from ..regions import Block

    if (args.region is None) != (args.binsize is None):
        raise UserError("--region and --binsize go together (or give neither to infer the grid from the points)")
    if args.region is None:
        return {}
    return {"region": Block(*args.region), "binsize": binsize(args.binsize)}


def columns(spec: str | None) -> str | dict[str, str] | None:
    """``--columns``: a preset name, or ``NAME=HEADER,...`` as a mapping."""
    if spec is None:
        return None
    if "=" not in spec:
        return spec
    mapping = {}
    for item in spec.split(","):
        name, sep, header = item.partition("=")
        if not sep or not name.strip() or not header.strip():
            raise UserError(f"--columns: {item!r} is not NAME=HEADER")
        mapping[name.strip()] = header.strip()
    return mapping


def refuse_existing(path: Path, force: bool) -> None:
    """An existing output is refused unless ``--force`` was given; so is a path that cannot be written."""
    from ..io._atomic import check_writable

    if path.exists() and not force:
        raise UserError(f"{path} exists; pass --force to overwrite it")
    check_writable(path, True)  # a missing folder, a path through a file, a name too long: before any work


# -- opening the input -----------------------------------------------------------------


def is_sequence(path: str | Path) -> bool:
    """A sequence file, or a NetCDF/HDF5 file with a ``time`` dimension."""
    from ..io.detect import BINARY_KINDS, detect

    kind = detect(path)
    if kind not in BINARY_KINDS:
        return kind in ("sequence", "foam", "pvd", "series")
    from ..io.reader import open_frames

    with open_frames(path) as src:
        return src.times is not None


def open_field(path: str, args: argparse.Namespace, *, progress: bool = False) -> xr.Dataset | FlowSequence:
    """A steady ``xr.Dataset`` or a ``FlowSequence``, from any supported input."""
    from ..io import read_field
    from ..io.detect import BINARY_KINDS, CFD_KINDS, detect
    from ..sequence import open_sequence

    if not Path(path).exists():
        raise UserError(f"{path}: no such file")
    grid_kw = grid_kwargs(args)
    if detect(path) in CFD_KINDS:
        return _open_cfd(path, args, grid_kw)
    scattered = getattr(args, "scattered", False)
    interpolate = getattr(args, "interpolate", False) or scattered
    # text, CSV and a sequence index (whose frames may be text) have no grid of their own
    text_like = detect(path) not in BINARY_KINDS
    if is_sequence(path):
        if getattr(args, "rho", None) or getattr(args, "columns", None):
            raise UserError(
                f"{path} is a sequence: --rho and --columns apply to one field file; "
                "name density files on the sequence lines ('<time> <U-file> <rho-file>')"
            )
        if text_like and not grid_kw:
            grid_kw = {"grid": "infer"}
        return open_sequence(
            path,
            **_time_options(args),
            interpolate=interpolate,
            regular_mesh=not scattered,
            **grid_kw,
        )
    if text_like and not grid_kw:
        grid_kw = {"grid": "infer"}
    return read_field(
        path,
        interpolate=interpolate,
        regular_mesh=not scattered,
        rho_file=args.rho,
        columns=columns(args.columns),
        progress=progress,
        **grid_kw,
    )


def _time_options(args: argparse.Namespace) -> dict:
    """The sequence options of :func:`add_sequence_options` as ``open_sequence`` keywords."""
    return {
        "periodic": args.periodic or args.period is not None,
        "period": args.period,
        "extrapolation": args.extrapolation,
        "time_interpolation": args.time_interpolation,
    }


def _open_cfd(path: str, args: argparse.Namespace, grid_kw: dict) -> xr.Dataset | FlowSequence:
    """An OpenFOAM case or ``.pvd``/``.series`` as a sequence, one VTK file as a field, mapped onto the grid."""
    from ..io import read_field
    from ..sequence import open_sequence

    if not grid_kw:
        raise UserError(f"{path} is a CFD output (scattered points): give the grid with --region and --binsize")
    mapping = getattr(args, "mapping", "linear")
    if not is_sequence(path):
        return read_field(path, mapping=mapping, **grid_kw)
    return open_sequence(
        path,
        **_time_options(args),
        times=getattr(args, "times", None),
        mapping=mapping,
        **grid_kw,
    )


# -- the drag model --------------------------------------------------------------------


def _law(args: argparse.Namespace):
    from ..drag import law_from_options

    if args.fluid_viscosity is None:
        raise UserError("--fluid_viscosity is required (kinematic viscosity; 0 for the Newton regime)")
    if args.fluid_density is None and not args.use_density_field:
        raise UserError("--fluid_density is required unless --use_density_field is given")
    return law_from_options(
        args.model,
        cd=args.cd,
        fluid_viscosity=args.fluid_viscosity,
        fluid_density=args.fluid_density if args.fluid_density is not None else 0.0,
        sphericity=args.sphericity,
    )


def drag_force(field: xr.Dataset | FlowSequence, args: argparse.Namespace) -> DragForce:
    """The ``DragForce`` the model options describe, over ``field``."""
    from ..field import field_grid
    from ..force import DragForce
    from ..regions import Block

    grid = field.grid if hasattr(field, "times") else field_grid(field)
    if args.drag_region:
        region = Block(*args.drag_region)
    else:
        region = Block(grid.lo[0], grid.hi[0], grid.lo[1], grid.hi[1], grid.lo[2], grid.hi[2])
    return DragForce(
        field,
        _law(args),
        region=region,
        attenuate=args.attenuate,
        interpolate_run=args.interpolate_run == "yes",
        check_mesh=args.check_mesh,
        use_density_field=args.use_density_field,
    )


# -- running -------------------------------------------------------------------------------


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv``, run the chosen command, and turn a user mistake into one line; the exit status."""
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        return args.func(args)
    except UserError as exc:
        print("\n".join(error_lines(str(exc))), file=sys.stderr)
        return EXIT_USAGE
    except FlowseqError as exc:
        print("\n".join(error_lines(in_cli_terms(str(exc)))), file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # any refusal of the operating system: one line naming the path
        from ..io._atomic import os_reason

        path = exc.filename if exc.filename is not None else "?"
        print(f"flowseq: error: {path}: {os_reason(exc, exc.filename)[1]}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("flowseq: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
