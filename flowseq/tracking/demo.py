"""The bundled sample: sand grains settling through a periodic flow of moving vortices.

:func:`run_sample` is ``flowseq track`` with no arguments: it reads
:func:`sample_drag` from the sample folder (:func:`sample_dir`), seeds
:data:`SAMPLE_DEFAULTS` particles, tracks them and returns a summary
(:mod:`flowseq.tracking.summary`).
"""

from __future__ import annotations

import math
import os
import time as _time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FlowseqError, OutputExistsError
from .loop import track
from .plot import has_matplotlib
from .seed import seed_particles
from .summary import summarise, summary_text

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = ["run_sample", "sample_dir", "sample_drag", "SAMPLE_DEFAULTS"]

#: the default run of :func:`run_sample`
SAMPLE_DEFAULTS = {
    "n_particles": 200,
    "radius": (40e-6, 160e-6),
    "particle_density": 2500.0,
    "seed_block": (0.02, 0.10, 0.02, 0.14, 0.07, 0.11),
    "t_end": 4.0,
    "dt": 0.005,
    "output_every": 10,
    "seed": 0,
}


def sample_dir() -> Path:
    """The folder holding the bundled sample (``vortex.seq``, ``vortex.in``, ...).

    Looked for in ``$FLOWSEQ_SAMPLE_DIR``, ``<package>/data_samples``,
    ``<package>/../data_samples`` (a source checkout),
    ``<prefix>/share/flowseq/data_samples`` (where ``pip install`` puts it)
    and, last, ``./data_samples`` (a folder of that name in the current
    directory, another project's say, does not hide the installed sample).
    """
    import sys

    here = Path(__file__).resolve().parent.parent  # the flowseq package
    candidates = []
    if os.environ.get("FLOWSEQ_SAMPLE_DIR"):
        candidates.append(Path(os.environ["FLOWSEQ_SAMPLE_DIR"]))
    candidates += [
        here / "data_samples",
        here.parent / "data_samples",
        Path(sys.prefix) / "share" / "flowseq" / "data_samples",
        Path.cwd() / "data_samples",
    ]
    for c in candidates:
        if (c / "vortex.seq").is_file():
            return c
    raise FlowseqError(
        "the bundled sample was not found (looked in " + ", ".join(str(c) for c in candidates) + "); "
        "run 'python data_samples/make_samples.py' in a flowseq checkout, or set FLOWSEQ_SAMPLE_DIR"
    )


def _new_name(out_dir: Path, base: str, suffixes: tuple[str, ...]) -> str:
    """The first of ``base``, ``base_1``, ... with none of ``suffixes`` taken in ``out_dir``."""
    for i in range(10_000):
        name = base if i == 0 else f"{base}_{i}"
        if not any((out_dir / (name + s)).exists() for s in suffixes):
            return name
    raise OutputExistsError(f"{out_dir} holds {base}, {base}_1 ... {base}_9999 already; clean it up or give name=")


def sample_drag() -> DragForce:
    """The DragForce of the bundled sample, read from its DEM script ``vortex.in``.

    ``vortex.seq`` (periodic, 16 frames of moving vortices), Schiller–Naumann
    drag in water, region = the whole grid.
    """
    from ..script import from_script

    drags = from_script(sample_dir() / "vortex.in")
    return drags["drag"]


def run_sample(
    out_dir: str | os.PathLike = ".",
    name: str | None = None,
    force: bool = False,
    progress: bool = True,
    *,
    plot: bool | str | os.PathLike | None = None,
    output: str | os.PathLike | None = None,
    vtk: str | os.PathLike | None = None,
    **overrides: Any,
) -> dict:
    """Run the bundled transient sample: sand grains settling through moving vortices.

    Parameters
    ----------
    out_dir : path
        Folder for the outputs.
    name : str, optional
        Base name of the outputs (``NAME.nc``, ``NAME.png``).  By default the
        first of ``flowseq_track_sample``, ``flowseq_track_sample_1``, ...
        none of whose outputs exist, so nothing is ever overwritten.
    force : bool
        With an explicit ``name``: overwrite its outputs.
    progress : bool
        Show a progress bar.
    plot : bool or path, optional
        Draw ``NAME.png`` (default: when matplotlib is installed; when it is
        not, the summary says the plot was skipped and how to get it), or
        the image file given.
    output : path, optional
        The trajectory file, instead of ``OUT_DIR/NAME.nc``.
    vtk : path, optional
        Also write ParaView files into this folder.
    **overrides
        Replace entries of :data:`SAMPLE_DEFAULTS` (``n_particles``,
        ``t_end``, ``dt``, ...).

    Returns
    -------
    dict
        ``output``, ``plot`` (path or None), ``n_particles``, ``n_steps``,
        ``n_obs``, ``t_end``, ``in_region`` (particles still suspended at
        the end), ``settled`` (stopped on the floor), ``left_elsewhere``,
        ``mean_height_drop``, ``max_speed``, ``seconds`` (the run, after
        ``compile_seconds`` of compiling or loading the kernels),
        ``plot_skipped`` (matplotlib missing), ``vtk``, ``sample`` (the
        sample folder) and ``text``: a short printable summary.

    Before the run, the kernels it uses are compiled (or loaded from numba's
    cache) by :func:`flowseq._firstrun.warm_up`, which says so on stderr when
    they are compiled; the progress bar starts after that.
    """
    from .._firstrun import warm_up
    from ..regions import Block

    unknown = set(overrides) - set(SAMPLE_DEFAULTS)
    if unknown:
        raise FlowseqError(f"run_sample: unknown option(s) {sorted(unknown)}; valid: {sorted(SAMPLE_DEFAULTS)}")
    cfg = {**SAMPLE_DEFAULTS, **overrides}
    out = Path(out_dir)
    if not out.is_dir():
        raise OutputExistsError(f"output folder {out} does not exist")
    skipped = plot is None and not has_matplotlib()
    if plot is None:
        plot = not skipped
    if name is None:
        name = _new_name(out, "flowseq_track_sample", (".nc", ".nc.part", ".png"))
    nc_path = Path(output) if output is not None else out / f"{name}.nc"
    png_path = out / f"{name}.png" if plot is True else (Path(plot) if plot else None)

    drag = sample_drag()
    pos, _, rad = seed_particles(Block(*cfg["seed_block"]), int(cfg["n_particles"]), cfg["radius"], seed=cfg["seed"])
    physics = dict(buoyancy=True, on_exit="stop")
    compile_seconds = warm_up(
        drag, pos, None, rad, cfg["particle_density"], t_end=cfg["t_end"], dt=cfg["dt"], fluid=True, **physics
    )
    vel = drag.fluid_velocity(pos, time=0.0)
    clock = _time.perf_counter()
    ds = track(
        drag,
        pos,
        vel,
        rad,
        cfg["particle_density"],
        t_end=cfg["t_end"],
        dt=cfg["dt"],
        output=nc_path,
        output_every=cfg["output_every"],
        force=force,
        progress=progress,
        plot=png_path,
        vtk=vtk,
        **physics,
    )
    seconds = _time.perf_counter() - clock
    end = summarise(ds, pos, drag.region)
    ds.close()
    summary = {
        "output": str(nc_path),
        "plot": str(png_path) if png_path else None,
        "n_particles": end["n_particles"],
        "n_steps": max(0, math.ceil(cfg["t_end"] / cfg["dt"] - 1e-9)),
        "n_obs": end["n_obs"],
        "t_end": float(cfg["t_end"]),
        **{k: end[k] for k in ("in_region", "settled", "left_elsewhere", "mean_height_drop", "max_speed")},
        "seconds": seconds,
        "compile_seconds": compile_seconds,
        "plot_skipped": skipped,
        "vtk": str(vtk) if vtk is not None else None,
        "sample": str(sample_dir()),
    }
    summary["text"] = summary_text(summary, cfg)
    return summary
