"""``flowseq track``: move particles through a field; with no arguments, the bundled sample."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io.schema import plain_time_unit
from .options import (
    UserError,
    add_command,
    add_model_options,
    add_read_options,
    add_sequence_options,
    drag_force,
    open_field,
)
from .terms import add_term_options, fluid_forces

__all__ = ["add_parser", "run"]

#: the options the bundled sample takes (where its outputs go); any other needs a field or a script
_SAMPLE_OPTIONS = ("quiet", "force", "output", "plot", "vtk", "output_every")

#: the options that describe the drag (and its field): a script's fix line sets them instead
_MODEL_OPTIONS = (
    "model", "cd", "fluid_viscosity", "fluid_density", "sphericity", "drag_region", "attenuate",
    "interpolate_run", "use_density_field", "check_mesh", "region", "binsize", "interpolate", "scattered", "rho",
    "columns", "periodic", "period", "extrapolation", "time_interpolation",
)  # fmt: skip


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``track`` on the subcommand set ``sub``."""
    p = add_command(
        sub,
        "track",
        "move particles through a field (no arguments: the bundled sample)",
        "Move one-way coupled particles through a steady or transient field under drag, gravity and\n"
        "buoyancy, and write their trajectories to NetCDF (and a picture, ParaView files).  The drag comes\n"
        "from the model options, or from the fix line of a DEM --script.  With no arguments (or only output\n"
        "options): the bundled sample, sand grains settling through moving vortices, with new output names.\n"
        "Particles that leave the drag region stop there (--on-exit continue: they fall on under gravity).",
        [
            "flowseq track",
            "flowseq track --plot sample.png -o sample.nc --force",
            "flowseq track --script data_samples/vortex.in --t-end 2 --dt 0.005 -n 500 -o sand.nc --plot sand.png",
            "flowseq track data_samples/steady_U.nc --fluid_viscosity 1e-6 --fluid_density 1000 --t-end 1 --dt 0.01",
        ],
    )
    p.add_argument(
        "field",
        nargs="?",
        metavar="FIELD_OR_SEQUENCE",
        help="field file (text, CSV, NetCDF, HDF5) or sequence file; none (and no --script): the bundled sample",
    )
    p.add_argument("--script", help="DEM input script with region and fix dragforce/field[/transient] lines")
    add_read_options(p)
    add_sequence_options(p)
    add_model_options(p)
    _add_track_options(p)
    add_term_options(p)
    p.add_argument("--force", action="store_true", help="overwrite outputs if they exist")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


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
    g.add_argument("--t-end", type=float, help="end time (required, except for the bundled sample)")
    g.add_argument(
        "--dt",
        type=float,
        help="time step (required, except for the bundled sample; stable for any dt: the drag is integrated "
        "exponentially)",
    )
    g.add_argument(
        "--gravity",
        nargs=3,
        type=float,
        default=(0.0, 0.0, -9.81),
        metavar=("GX", "GY", "GZ"),
        help="gravitational acceleration (default 0 0 -9.81)",
    )
    g.add_argument("--buoyancy", action="store_true", help="add buoyancy -rho_f V g")
    g.add_argument(
        "--on-exit",
        choices=("stop", "continue"),
        default="stop",
        help="particles leaving the drag region stop there (default), or go on under gravity (continue)",
    )
    g = p.add_argument_group("scaling out")
    g.add_argument(
        "--dask",
        metavar="SCHEDULER",
        help="track the particles in chunks on a dask.distributed cluster: 'local' or an address (tcp://host:8786)",
    )
    g.add_argument(
        "--dask-workers", type=int, metavar="N", help="worker processes of --dask local (default: one per core)"
    )
    g.add_argument("--dask-chunk", type=int, metavar="N", help="particles per dask task")
    g = p.add_argument_group("outputs")
    g.add_argument("-o", "--output", help="trajectory NetCDF file (default: <input name>_tracks.nc)")
    g.add_argument("--output-every", type=int, default=1, help="record every k-th step (default 1)")
    g.add_argument(
        "--plot", metavar="PNG", help="draw the trajectories over a slice of the fluid speed (needs matplotlib)"
    )
    g.add_argument("--vtk", metavar="DIR", help="write ParaView particle files (.vtp + .pvd) into DIR")


def run(args: argparse.Namespace) -> int:
    """Track from a field or a script; with neither (and no other option), run the bundled sample."""
    from ..tracking import run_sample

    _check_plot(args.plot)
    if args.field is None and args.script is None:
        changed = _changed_options(args, ignore=_SAMPLE_OPTIONS)
        if changed:
            raise UserError(
                f"give a FIELD_OR_SEQUENCE or --script for {', '.join(changed)}; "
                "'flowseq track' with no arguments (or only -o, --plot, --vtk, --output-every, --force, -q) "
                "runs the bundled sample"
            )
        outputs = dict(output=args.output, vtk=args.vtk, plot=args.plot)
        if args.output_every != 1:
            outputs["output_every"] = args.output_every
        summary = run_sample(".", force=args.force, progress=not args.quiet, **outputs)
        print(summary["text"])
        return 0
    if args.field is not None and args.script is not None:
        raise UserError("give a FIELD_OR_SEQUENCE or --script, not both")
    return _track_configured(args)


def _check_plot(plot: str | None) -> None:
    """``--plot`` without matplotlib is refused before the run, not after it."""
    from ..tracking.plot import MATPLOTLIB_HINT, has_matplotlib

    if plot and not has_matplotlib():
        raise UserError(f"--plot needs matplotlib, which is not installed: {MATPLOTLIB_HINT}")


def _changed_options(args: argparse.Namespace, *, ignore=(), only=None) -> list[str]:
    """The ``--options`` of ``args`` that differ from the defaults of its command."""
    from . import build_parser

    defaults = vars(build_parser().parse_args([args.command]))
    names = [k for k in vars(args) if k not in ("func", "command", "field", *ignore)]
    if only is not None:
        names = [k for k in names if k in only]
    return ["--" + k.replace("_", "-") for k in names if getattr(args, k) != defaults.get(k)]


def _script_drag(args: argparse.Namespace):
    """The ``DragForce`` of the script's (chosen) drag fix; model options on the command line are refused."""
    from ..script import from_script

    ignored = _changed_options(args, only=_MODEL_OPTIONS)
    if ignored:
        raise UserError(
            f"the drag comes from {args.script}; {', '.join(ignored)} would be ignored: "
            "set them in the script's fix line instead"
        )

    fixes = from_script(Path(args.script))
    if args.fix is None:
        if len(fixes) > 1:
            raise UserError(f"{args.script} defines several drag fixes ({', '.join(fixes)}); choose one with --fix")
        return next(iter(fixes.values()))
    if args.fix not in fixes:
        raise UserError(f"{args.script} has no drag fix {args.fix!r}; it has {', '.join(fixes)}")
    return fixes[args.fix]


def _particles(args: argparse.Namespace, drag):
    """Positions, velocities and radii: read from ``--particles``, else seeded in ``--seed-region``."""
    from ..io.particles import read_particles
    from ..regions import Block
    from ..tracking import seed_particles

    if args.particles:
        return read_particles(args.particles)
    region = Block(*args.seed_region) if args.seed_region else drag.region
    pos, vel, rad = seed_particles(region, args.count, args.radius, seed=args.seed)
    if args.start_with_fluid:
        vel = drag.fluid_velocity(pos, time=args.t_start)
    return pos, vel, rad


def _track_configured(args: argparse.Namespace) -> int:
    from ..tracking import track

    if args.t_end is None:
        raise UserError("--t-end is required (and --dt)")
    if args.dt is None:
        raise UserError("--dt is required")
    if args.script is not None:
        drag = _script_drag(args)
        default_name = Path(args.script).stem
    else:
        drag = drag_force(open_field(args.field, args), args)
        default_name = Path(args.field).stem
    pos, vel, rad = _particles(args, drag)
    drag = fluid_forces(drag, args) or drag  # the terms asked for (--lift, --added-mass, ...)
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
        from ..distributed import track_dask

        if args.vtk:
            raise UserError("--vtk is not available with --dask; run without --dask to write ParaView files")
        ds = track_dask(
            drag, pos, vel, rad, args.particle_density,
            scheduler=args.dask, n_workers=args.dask_workers, chunk_size=args.dask_chunk, **options,
        )  # fmt: skip
    else:
        from .._firstrun import warm_up

        physics = {k: options[k] for k in ("gravity", "buoyancy", "on_exit")}
        warm_up(drag, pos, vel, rad, args.particle_density, t_start=args.t_start, t_end=args.t_end, dt=args.dt,
                fluid=bool(args.plot), **physics)  # fmt: skip
        ds = track(drag, pos, vel, rad, args.particle_density, vtk=args.vtk, **options)
    z = ds["z"].values
    length = ds["z"].attrs.get("units", "m")
    tunit = plain_time_unit(ds["time"].attrs.get("units", "s"))  # "s", not "seconds since 1970-..."
    print(
        f"tracked {ds.sizes['trajectory']} particles from t = {args.t_start:g} to {args.t_end:g} {tunit} "
        f"({ds.sizes['obs']} records); mean height change {float((z[:, -1] - z[:, 0]).mean()):.4g} {length}; "
        f"wrote {output}" + (f", {args.plot}" if args.plot else "") + (f", {args.vtk}/" if args.vtk else "")
    )
    return 0
