"""The ``flowseq`` command line: ``convert``, ``coords``, ``info``, ``drag``, ``track``.

A thin argparse layer over the library.  Heavy modules are imported inside
the command that needs them.  A user mistake (any :class:`FlowseqError`, a
missing file, a bad option) prints one line ``flowseq: error: ...`` on
stderr and exits with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .errors import FlowseqError

__all__ = ["main", "build_parser"]

EXIT_USAGE = 2


class _UserError(Exception):
    """A mistake on the command line, reported as one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        raise _UserError(f"{self.prog}: {message} (see {self.prog} --help)")


# -- shared option groups ---------------------------------------------------
def _add_grid_options(p: argparse.ArgumentParser, *, required: bool = False) -> None:
    g = p.add_argument_group("grid (text/CSV input)")
    g.add_argument(
        "--region",
        nargs=6,
        type=float,
        metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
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


def _add_read_options(p: argparse.ArgumentParser) -> None:
    _add_grid_options(p)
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


def _add_sequence_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("transient sequences")
    g.add_argument("--periodic", action="store_true", help="the sequence is periodic in time")
    g.add_argument("--period", type=float, help="period (default: the sequence file's, else t_last - t_0)")
    g.add_argument(
        "--extrapolation", choices=("error", "hold"), default="error", help="outside the covered times (non-periodic)"
    )
    g.add_argument(
        "--time-interpolation", choices=("linear", "cubic"), default="linear", help="blend between frames"
    )


def _add_model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("drag model (names as on the DEM fix dragforce/field page)")
    g.add_argument(
        "--model",
        default="Schiller_Naumann",
        help="Schiller_Naumann (default), const_Cd, stokes, dallavalle, haider_levenspiel",
    )
    g.add_argument("--Cd", "--cd", dest="cd", type=float, help="drag coefficient for const_Cd")
    g.add_argument(
        "--fluid_viscosity", "--fluid-viscosity", dest="fluid_viscosity", type=float, help="kinematic viscosity"
    )
    g.add_argument("--fluid_density", "--fluid-density", dest="fluid_density", type=float, help="fluid density")
    g.add_argument("--sphericity", type=float, help="particle sphericity for haider_levenspiel (default 1)")
    g.add_argument(
        "--drag-region",
        nargs=6,
        type=float,
        metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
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
    g.add_argument("--check_mesh", "--check-mesh", dest="check_mesh", action="store_true")


# -- helpers ------------------------------------------------------------------
def _binsize(values):
    if values is None:
        return None
    if len(values) not in (1, 3):
        raise _UserError(f"--binsize takes one number or three, got {len(values)}")
    return values[0] if len(values) == 1 else tuple(values)


def _grid_kwargs(args) -> dict:
    from .regions import Block

    if (args.region is None) != (args.binsize is None):
        raise _UserError("--region and --binsize go together (or give neither to infer the grid from the points)")
    if args.region is None:
        return {}
    return {"region": Block(*args.region), "binsize": _binsize(args.binsize)}


def _columns(spec: str | None):
    if spec is None:
        return None
    if "=" not in spec:
        return spec
    mapping = {}
    for item in spec.split(","):
        name, sep, header = item.partition("=")
        if not sep or not name.strip() or not header.strip():
            raise _UserError(f"--columns: {item!r} is not NAME=HEADER")
        mapping[name.strip()] = header.strip()
    return mapping


def _is_sequence(path: str | Path) -> bool:
    """A sequence file, or a NetCDF/HDF5 file with a ``time`` dimension."""
    from .io import file_kind
    from .seqfile import looks_like_sequence_file

    if file_kind(path) not in ("netcdf", "hdf5"):
        return looks_like_sequence_file(path)
    from .io._frames import open_frames

    with open_frames(path) as src:
        return src.times is not None


def _open_field(path: str, args, *, progress: bool = False):
    """A steady ``xr.Dataset`` or a ``FlowSequence``, from any supported input."""
    from .io import file_kind, read_field
    from .sequence import open_sequence

    if not Path(path).exists():
        raise _UserError(f"{path}: no such file")
    grid_kw = _grid_kwargs(args)
    scattered = getattr(args, "scattered", False)
    interpolate = getattr(args, "interpolate", False) or scattered
    text_like = file_kind(path) in ("text", "csv")
    if _is_sequence(path):
        if getattr(args, "rho", None) or getattr(args, "columns", None):
            raise _UserError(
                f"{path} is a sequence: --rho and --columns apply to one field file; "
                "name density files on the sequence lines ('<time> <U-file> <rho-file>')"
            )
        if text_like and not grid_kw:
            grid_kw = {"grid": "infer"}
        return open_sequence(
            path,
            periodic=args.periodic or args.period is not None,
            period=args.period,
            extrapolation=args.extrapolation,
            time_interpolation=args.time_interpolation,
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
        columns=_columns(args.columns),
        progress=progress,
        **grid_kw,
    )


# -- commands -----------------------------------------------------------------
def _cmd_convert(args) -> int:
    from .io import write_field

    out = Path(args.output)
    if out.exists() and not args.force:
        raise _UserError(f"{out} exists; pass --force to overwrite it")
    dtype = "float32" if args.float32 else None
    if _is_sequence(args.input):
        from .io import HDF5_SUFFIXES, NETCDF_SUFFIXES
        from .sequence import convert_sequence

        if out.suffix.lower() not in NETCDF_SUFFIXES + HDF5_SUFFIXES:
            raise _UserError(f"{args.input} is a sequence: it converts to one .nc or .h5 file with a time dimension, not {out.name}")

        seq = _open_field(args.input, args)
        convert_sequence(seq, out, force=args.force, dtype=dtype, progress=not args.quiet)
        print(f"wrote {out}: {len(seq)} frames on {seq.grid.describe()}")
        return 0
    ds = _open_field(args.input, args, progress=not args.quiet)
    write_field(ds, out, force=args.force, dtype=dtype)
    from .grid import Grid

    print(f"wrote {out}: {', '.join(ds.data_vars)} on {Grid.from_dataset(ds).describe()}")
    return 0


def _cmd_coords(args) -> int:
    from .grid import Grid
    from .io import write_coords
    from .regions import Block

    grid = Grid.from_region(Block(*args.region), _binsize(args.binsize))
    write_coords(grid, args.output, force=args.force)
    print(f"wrote {args.output}: {grid.ncells} bin centres of {grid.describe()}")
    return 0


def _cmd_info(args) -> int:
    from .info import describe

    obj = _open_field(args.file, args)
    print(describe(obj, args.file))
    return 0


def _law(args):
    from .drag import law_from_options

    if args.fluid_viscosity is None:
        raise _UserError("--fluid_viscosity is required (kinematic viscosity; 0 for the Newton regime)")
    if args.fluid_density is None and not args.use_density_field:
        raise _UserError("--fluid_density is required unless --use_density_field is given")
    return law_from_options(
        args.model,
        cd=args.cd,
        fluid_viscosity=args.fluid_viscosity,
        fluid_density=args.fluid_density if args.fluid_density is not None else 0.0,
        sphericity=args.sphericity,
    )


def _drag_force(field, args):
    """The ``DragForce`` the model options describe, over ``field``."""
    from .field import field_grid
    from .force import DragForce
    from .regions import Block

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


def _cmd_drag(args) -> int:
    from .io.particles import read_particles, write_forces

    out = Path(args.output)
    if out.exists() and not args.force:
        raise _UserError(f"{out} exists; pass --force to overwrite it")
    field = _open_field(args.field, args)
    drag = _drag_force(field, args)
    pos, vel, rad = read_particles(args.particles)
    if hasattr(field, "times") and not args.time:
        raise _UserError(f"{args.field} is a transient sequence: give the time(s) with --time T")
    times = args.time or [None]
    if len(times) == 1:
        write_forces(out, pos, drag.compute(pos, vel, rad, time=times[0]), time=times[0], force=args.force)
    else:
        for k, t in enumerate(times):
            path = out.with_name(f"{out.stem}_{k:04d}{out.suffix}")
            write_forces(path, pos, drag.compute(pos, vel, rad, time=t), time=t, force=args.force)
        out = out.with_name(f"{out.stem}_NNNN{out.suffix}")
    print(f"wrote {out}: forces on {len(pos)} particles at {len(times)} time(s)")
    return 0


def _cmd_track(args) -> int:
    from .tracking import run_sample

    if args.field is None and args.script is None:
        changed = _changed_options(args, ignore=("quiet", "force"))
        if changed:
            raise _UserError(
                f"give a FIELD_OR_SEQUENCE or --script for {', '.join(changed)}; "
                "'flowseq track' with no arguments runs the bundled sample"
            )
        summary = run_sample(".", progress=not args.quiet)
        print(summary["text"])
        return 0
    if args.field is not None and args.script is not None:
        raise _UserError("give a FIELD_OR_SEQUENCE or --script, not both")
    return _track_configured(args)


_MODEL_OPTIONS = (
    "model", "cd", "fluid_viscosity", "fluid_density", "sphericity", "drag_region", "attenuate",
    "interpolate_run", "use_density_field", "check_mesh", "region", "binsize", "interpolate", "scattered", "rho",
    "columns", "periodic", "period", "extrapolation", "time_interpolation",
)


def _changed_options(args, *, ignore=(), only=None) -> list[str]:
    """The ``--options`` of ``args`` that differ from the defaults of its command."""
    defaults = vars(build_parser().parse_args([args.command]))
    names = [k for k in vars(args) if k not in ("func", "command", "field", *ignore)]
    if only is not None:
        names = [k for k in names if k in only]
    return ["--" + k.replace("_", "-") for k in names if getattr(args, k) != defaults.get(k)]


def _script_drag(args):
    from .script import from_script

    ignored = _changed_options(args, only=_MODEL_OPTIONS)
    if ignored:
        raise _UserError(
            f"the drag comes from {args.script}; {', '.join(ignored)} would be ignored: "
            "set them in the script's fix line instead"
        )

    fixes = from_script(Path(args.script))
    if args.fix is None:
        if len(fixes) > 1:
            raise _UserError(f"{args.script} defines several drag fixes ({', '.join(fixes)}); choose one with --fix")
        return next(iter(fixes.values()))
    if args.fix not in fixes:
        raise _UserError(f"{args.script} has no drag fix {args.fix!r}; it has {', '.join(fixes)}")
    return fixes[args.fix]


def _track_configured(args) -> int:
    from .io.particles import read_particles
    from .regions import Block
    from .tracking import seed_particles, track

    if args.t_end is None:
        raise _UserError("--t-end is required (and --dt)")
    if args.dt is None:
        raise _UserError("--dt is required")
    if args.script is not None:
        drag = _script_drag(args)
        default_name = Path(args.script).stem
    else:
        drag = _drag_force(_open_field(args.field, args), args)
        default_name = Path(args.field).stem
    if args.particles:
        pos, vel, rad = read_particles(args.particles)
    else:
        region = Block(*args.seed_region) if args.seed_region else drag.region
        pos, vel, rad = seed_particles(region, args.count, args.radius, seed=args.seed)
        if args.start_with_fluid:
            vel = drag.fluid_velocity(pos, time=args.t_start)
    output = Path(args.output) if args.output else Path(f"{default_name}_tracks.nc")
    options = dict(
        t_start=args.t_start,
        t_end=args.t_end,
        dt=args.dt,
        gravity=tuple(args.gravity),
        buoyancy=args.buoyancy,
        output=output,
        output_every=args.output_every,
        force=args.force,
        progress=not args.quiet,
        plot=args.plot,
        on_exit=args.on_exit,
    )
    if args.dask:
        from .distributed import track_dask

        if args.vtk:
            raise _UserError("--vtk is not available with --dask; run without --dask to write ParaView files")
        ds = track_dask(
            drag, pos, vel, rad, args.particle_density,
            scheduler=args.dask, n_workers=args.dask_workers, chunk_size=args.dask_chunk, **options,
        )
    else:
        ds = track(drag, pos, vel, rad, args.particle_density, vtk=args.vtk, **options)
    z = ds["z"].values
    print(
        f"tracked {ds.sizes['trajectory']} particles from t = {args.t_start:g} to {args.t_end:g} "
        f"({ds.sizes['obs']} records); mean height change {float((z[:, -1] - z[:, 0]).mean()):.4g}; wrote {output}"
        + (f", {args.plot}" if args.plot else "")
        + (f", {args.vtk}/" if args.vtk else "")
    )
    return 0


def _add_track_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("particles and time stepping")
    g.add_argument("--fix", help="which drag fix of --script to use (when it has several)")
    g.add_argument("--particles", metavar="CSV", help="particles: columns x y z vx vy vz radius")
    g.add_argument(
        "--seed-region",
        nargs=6,
        type=float,
        metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
        help="seed particles at random in this block (default: the drag region)",
    )
    g.add_argument("-n", "--count", type=int, default=100, help="particles to seed (default 100)")
    g.add_argument("--radius", type=float, default=1e-4, help="radius of seeded particles (default 1e-4)")
    g.add_argument("--seed", type=int, default=0, help="random seed for seeding (default 0)")
    g.add_argument(
        "--start-with-fluid", action="store_true", help="seeded particles start with the local fluid velocity"
    )
    g.add_argument("--particle-density", type=float, default=2500.0, help="particle density (default 2500)")
    g.add_argument("--t-start", type=float, default=0.0, help="start time (default 0)")
    g.add_argument("--t-end", type=float, help="end time")
    g.add_argument("--dt", type=float, help="time step (stable for any dt: the drag is integrated exponentially)")
    g.add_argument(
        "--gravity", nargs=3, type=float, default=(0.0, 0.0, -9.81), metavar=("GX", "GY", "GZ"), help="(default 0 0 -9.81)"
    )
    g.add_argument("--buoyancy", action="store_true", help="add buoyancy -rho_f V g")
    g.add_argument(
        "--on-exit",
        choices=("continue", "stop"),
        default="continue",
        help="particles leaving the drag region go on under gravity, or stop there",
    )
    g = p.add_argument_group("scaling out")
    g.add_argument(
        "--dask",
        metavar="SCHEDULER",
        help="track the particles in chunks on a dask.distributed cluster: 'local' or an address (tcp://host:8786)",
    )
    g.add_argument("--dask-workers", type=int, metavar="N", help="worker processes of --dask local (default: one per core)")
    g.add_argument("--dask-chunk", type=int, metavar="N", help="particles per dask task")
    g = p.add_argument_group("outputs")
    g.add_argument("-o", "--output", help="trajectory NetCDF file (default: <input name>_tracks.nc)")
    g.add_argument("--output-every", type=int, default=1, help="record every k-th step (default 1)")
    g.add_argument("--plot", metavar="PNG", help="draw the trajectories over a field slice (needs matplotlib)")
    g.add_argument("--vtk", metavar="DIR", help="write ParaView particle files (.vtp + .pvd) into DIR")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flowseq", description="One-way CFD -> DEM coupling: fields, sequences, drag, tracking.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("convert", help="text/CSV field or a sequence -> NetCDF (.nc) or HDF5 (.h5)")
    p.add_argument("input", help="text/CSV field, NetCDF/HDF5 field, or sequence file")
    p.add_argument("output", help="output file: .nc, .h5 (or .txt)")
    _add_read_options(p)
    _add_sequence_options(p)
    p.add_argument("--float32", action="store_true", help="store values as float32 (half the size)")
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser("coords", help="write the coordinates file of a grid (one line per bin centre)")
    _add_grid_options(p, required=True)
    p.add_argument("-o", "--output", required=True, help="coordinates file to write")
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.set_defaults(func=_cmd_coords)

    p = sub.add_parser("info", help="describe a field or a sequence")
    p.add_argument("file", help="field file or sequence file")
    _add_read_options(p)
    _add_sequence_options(p)
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("drag", help="drag forces on the particles of a CSV file")
    p.add_argument("field", metavar="FIELD_OR_SEQUENCE")
    p.add_argument("particles", metavar="PARTICLES.csv", help="CSV with columns x y z vx vy vz radius")
    p.add_argument("-o", "--output", required=True, help="forces: .csv or .nc")
    p.add_argument(
        "--time",
        type=float,
        action="append",
        help="time (needed for a sequence); repeat for several, written as OUTPUT_0000.csv, OUTPUT_0001.csv, ...",
    )
    _add_read_options(p)
    _add_sequence_options(p)
    _add_model_options(p)
    p.add_argument("--force", action="store_true", help="overwrite OUTPUT if it exists")
    p.set_defaults(func=_cmd_drag)

    p = sub.add_parser("track", help="move particles through a field (no arguments: the bundled sample)")
    p.add_argument("field", nargs="?", metavar="FIELD_OR_SEQUENCE")
    p.add_argument("--script", help="DEM input script with region and fix dragforce/field[/transient] lines")
    _add_read_options(p)
    _add_sequence_options(p)
    _add_model_options(p)
    _add_track_options(p)
    p.add_argument("--force", action="store_true", help="overwrite outputs if they exist")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_track)
    return parser


def _version() -> str:
    from . import __version__

    return f"flowseq {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        return args.func(args)
    except (_UserError, FlowseqError) as exc:
        print(f"flowseq: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except (FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        print(f"flowseq: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("flowseq: interrupted", file=sys.stderr)
        return 130


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
