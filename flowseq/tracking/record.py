"""Where :func:`flowseq.track` puts what it records: the trajectory file, VTK files, memory, a picture.

:func:`check_outputs` refuses every existing output before any is created;
a :class:`Recorder` then takes each recorded state, notes an interruption on
the exception that caused it, and builds the returned dataset (and the
picture) at the end.  The file formats are :mod:`flowseq.tracking.outputs`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import xarray as xr

from .outputs import TrajectoryWriter, VTKSeriesWriter, check_trajectory_target, open_trajectories, trajectory_dataset

__all__ = ["check_outputs", "Recorder"]


def check_outputs(
    output: str | os.PathLike | None, vtk: str | os.PathLike | None, plot: str | os.PathLike | None, force: bool
) -> None:
    """Refuse an existing ``plot`` or trajectory file (or a missing matplotlib) before anything is written.

    The VTK folder is checked when its writer is created, which writes nothing.
    """
    if plot is not None:
        from ..io._atomic import check_writable
        from .plot import _matplotlib

        _matplotlib()  # fail now, not after the run, when matplotlib is missing
        check_writable(plot, force)
    if output is not None:
        check_trajectory_target(output, force)


class Recorder:
    """The recorded states of a run: written to ``output`` (and ``vtk``) as they come, or kept in memory.

    Parameters
    ----------
    output, vtk : path or None
        The trajectory file and the VTK folder (see :func:`flowseq.track`).
    radii, density : (N,) arrays
    force : bool
    flush_every : int
    units : (str, str)
        Length and time units.
    attrs : mapping
        The run parameters, global attributes of the dataset.
    """

    def __init__(
        self,
        output: str | os.PathLike | None,
        vtk: str | os.PathLike | None,
        radii: np.ndarray,
        density: np.ndarray,
        *,
        force: bool,
        flush_every: int,
        units: tuple[str, str],
        attrs: Mapping,
    ):
        self.radii, self.density, self.attrs = radii, density, attrs
        self.length_unit, self.time_unit = units
        n = len(radii)
        #: when each particle first left the drag region (NaN: not yet)
        self.exit_time = np.full(n, np.nan)
        self.kept: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.vtk_writer = VTKSeriesWriter(vtk, force=force) if vtk is not None else None
        self.writer = None
        if output is not None:
            self.writer = TrajectoryWriter(
                output,
                n,
                radii=radii,
                density=density,
                force=force,
                flush_every=flush_every,
                length_unit=self.length_unit,
                time_unit=self.time_unit,
                attrs=attrs,
            )

    def record(self, t: float, x: np.ndarray, v: np.ndarray) -> None:
        """Record the state of every particle at ``t``."""
        if self.writer is not None:
            self.writer.append(t, x, v, self.exit_time)
        else:
            self.kept.append((t, x.copy(), v.copy()))
        if self.vtk_writer is not None:
            self.vtk_writer.write(t, x, v, self.radii)

    def interrupted(self, exc: BaseException, k: int, t: float) -> None:
        """Close the trajectory file as it is and say on ``exc`` where the recorded states are."""
        if self.writer is None:
            return
        try:
            where = self.writer.close(complete=False)
        except Exception:  # keep the original error; the file is what it is
            where = self.writer.part
        if hasattr(exc, "add_note"):
            exc.add_note(
                f"flowseq.track: interrupted at step {k} (t = {t:g}); the trajectories recorded so far "
                f"({self.writer.n_written} observations) are in {where}"
            )

    def finish(self) -> xr.Dataset:
        """The trajectories: the finished file opened lazily, or the dataset of the states kept in memory."""
        if self.writer is not None:
            return open_trajectories(self.writer.close(complete=True))
        kept = self.kept
        return trajectory_dataset(
            [e[0] for e in kept],
            np.stack([e[1] for e in kept]),
            np.stack([e[2] for e in kept]),
            radii=self.radii,
            density=self.density,
            exit_time=self.exit_time,
            length_unit=self.length_unit,
            time_unit=self.time_unit,
            attrs=self.attrs,
        )
