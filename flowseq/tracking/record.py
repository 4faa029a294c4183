"""Where :func:`flowseq.track` puts what it records: the trajectory file, VTK files, memory, a picture.

:func:`check_outputs` refuses every existing output before any is created;
a :class:`Recorder` then takes each recorded state, notes an interruption on
the exception that caused it, and builds the returned dataset (and the
picture) at the end.  The file formats are :mod:`flowseq.tracking.outputs`.

Recording is kept off the stepping's critical path: states kept in memory are
taken without a copy when the stepper hands them over (``owned=True``), and
the files are written by one writer thread fed through a bounded queue
(:class:`_Background`), whose first error is raised in the stepping thread at
the next record (or at the end).  :meth:`Recorder.settle` waits until every
state handed over is written, so a callback sees the files as a synchronous
writer would leave them.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Mapping

import numpy as np
import xarray as xr

from .outputs import TrajectoryWriter, VTKSeriesWriter, check_trajectory_target, open_trajectories, trajectory_dataset

__all__ = ["check_outputs", "Recorder"]

#: states waiting for the writer thread at most (each holds 48 bytes per particle)
_QUEUE_SIZE = 4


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
    spin : bool
        Also record the particles' angular velocity (``wx, wy, wz``).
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
        spin: bool = False,
    ):
        self.radii, self.density, self.attrs = radii, density, attrs
        self.length_unit, self.time_unit = units
        n = len(radii)
        #: when each particle first left the drag region (NaN: not yet)
        self.exit_time = np.full(n, np.nan)
        self.kept: list[tuple] = []  # (t, x, v, w or None)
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
                spin=spin,
            )

        self._exit_snapshot: np.ndarray | None = None
        has_files = self.writer is not None or self.vtk_writer is not None
        self._background = _Background(self._write, _QUEUE_SIZE) if has_files else None

    def _write(self, t: float, x: np.ndarray, v: np.ndarray, exit_time: np.ndarray, w=None) -> None:
        if self.writer is not None:
            self.writer.append(t, x, v, exit_time, spin=w)
        if self.vtk_writer is not None:
            self.vtk_writer.write(t, x, v, self.radii)

    def record(
        self,
        t: float,
        x: np.ndarray,
        v: np.ndarray,
        owned: bool = False,
        exits_changed: bool = True,
        spin: np.ndarray | None = None,
    ) -> None:
        """Record the state of every particle at ``t``.

        With ``owned`` the caller hands ``x`` and ``v`` (and ``spin``, the
        angular velocities) over (it never writes them again) and they are
        kept without a copy; ``exits_changed=False`` says ``exit_time`` did
        not change since the last record.
        """
        if not owned:
            x, v = x.copy(), v.copy()
            spin = None if spin is None else spin.copy()
        if self.writer is None:
            self.kept.append((t, x, v, spin))
        if self._background is not None:
            if exits_changed or self._exit_snapshot is None:
                self._exit_snapshot = self.exit_time.copy()
            self._background.put((t, x, v, self._exit_snapshot, spin))

    def settle(self) -> None:
        """Wait until every recorded state is written (and raise the writer's error, if any)."""
        if self._background is not None:
            self._background.settle()

    def _stop_background(self) -> None:
        """Write what is queued, end the writer thread and raise its error, if any."""
        if self._background is not None:
            bg, self._background = self._background, None
            bg.close()

    def interrupted(self, exc: BaseException, k: int, t: float) -> None:
        """Close the trajectory file as it is and say on ``exc`` where the recorded states are."""
        try:
            self._stop_background()
        except BaseException:  # keep the original error; the writer's own is its cause or a consequence
            pass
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
        self._stop_background()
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
            angular_velocities=np.stack([e[3] for e in kept]) if kept[0][3] is not None else None,
            length_unit=self.length_unit,
            time_unit=self.time_unit,
            attrs=self.attrs,
        )


class _Background:
    """One daemon thread calling ``fn(*item)`` for the items of a bounded queue, in order.

    Its first error is kept (later items are dropped) and raised in the
    calling thread by :meth:`put`, :meth:`settle` or :meth:`close`.
    """

    def __init__(self, fn: Callable, size: int) -> None:
        self._fn = fn
        self._queue: queue.Queue = queue.Queue(maxsize=size)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="flowseq-track-writer", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is None:
                    self._fn(*item)
            except BaseException as exc:  # handed to the calling thread
                self._error = exc
            finally:
                self._queue.task_done()

    def _check(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, item: tuple) -> None:
        """Queue ``item`` (waits while the queue is full)."""
        self._check()
        self._queue.put(item)

    def settle(self) -> None:
        """Wait until every queued item is done."""
        self._queue.join()
        self._check()

    def close(self) -> None:
        """Do the queued items, end the thread."""
        self._queue.put(None)
        self._thread.join()
        self._check()
