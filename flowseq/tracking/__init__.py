"""Particle tracking: one-way coupled particles moved through a steady or transient field.

:func:`track` integrates the motion of spheres under drag (from a
:class:`~flowseq.DragForce`, any law, MRF and transient sequences
included), gravity and optional buoyancy, and writes their trajectories.
:func:`seed_particles` places particles in a region
(:func:`flowseq.io.particles.read_particles` reads them from a file), and
:func:`run_sample` runs the bundled transient sample (``flowseq track`` with
no arguments).

The package, one concern per module:

- :mod:`~flowseq.tracking.validate`: the checks of ``track``'s arguments;
- :mod:`~flowseq.tracking.model`: the drag linearised about the particles'
  state and the exponential midpoint step (its kernels are
  :mod:`flowseq.kernels.integrate`);
- :mod:`~flowseq.tracking.loop`: ``track`` itself, the stepping loop;
- :mod:`~flowseq.tracking.record`: where the recorded states go;
- :mod:`~flowseq.tracking.outputs`: the CF trajectory file and the VTK series;
- :mod:`~flowseq.tracking.plot`: the optional picture;
- :mod:`~flowseq.tracking.seed`: random particle sets;
- :mod:`~flowseq.tracking.summary`: the summary of a finished run;
- :mod:`~flowseq.tracking.demo`: the bundled sample.

(The package is ``tracking``, not ``track``: ``flowseq.track`` is the function.)
"""

from __future__ import annotations

from .demo import SAMPLE_DEFAULTS, run_sample, sample_dir, sample_drag
from .loop import track
from .outputs import (
    STATE_VARIABLES,
    TrajectoryWriter,
    check_trajectory_target,
    open_trajectories,
    part_path,
    trajectory_dataset,
)
from .plot import plot_trajectories
from .seed import seed_particles
from .vtp import VTKSeriesWriter

__all__ = [
    "track",
    "seed_particles",
    "run_sample",
    "sample_dir",
    "sample_drag",
    "SAMPLE_DEFAULTS",
    "open_trajectories",
    "trajectory_dataset",
    "TrajectoryWriter",
    "VTKSeriesWriter",
    "part_path",
    "check_trajectory_target",
    "STATE_VARIABLES",
    "plot_trajectories",
]
