"""Where :func:`flowseq.track` puts what it records: the trajectory file, VTK files, memory, a picture.

:func:`check_outputs` refuses every existing output before any is created;
a :class:`Recorder` then takes each recorded state, notes an interruption on
the exception that caused it, and builds the returned dataset (and the
picture) at the end.  The file formats are :mod:`flowseq.tracking.outputs`.

Recording is kept off the stepping's critical path.  In memory, each
recorded state is copied (by the kernel :func:`flowseq.kernels.step.store`)
into one block for the whole run (their number is known at the start), one
``(obs, trajectory)`` array per component (x y z vx vy vz, and wx wy wz when
the run records the spin), and the dataset is made of its transposed views,
with no copy at the end.  To a file, each state is copied (by
:func:`flowseq.kernels.step.store_be`) into a block of the file's own bytes
(:class:`flowseq.tracking.classic.RecordBlock`: big-endian records of a few
MiB, a divisor of ``flush_every`` of them), and each full block goes to one
writer thread (:class:`_Background`) that writes it with one pass while the
stepping fills another block (a second one is made only if the first is still
being written when the stepping needs it): a block that ends within the file's
page cache budget goes through the page cache (as much as the kernel leaves
dirty without writing back in the background,
:func:`flowseq._writeback.dirty_budget`, or :data:`PAGED_BYTES` bytes when that
is set: the kernel writes them back after the run), a later one its whole pages
with ``O_DIRECT``.  The file is synced every ``flush_every`` records; the run's
last block goes through the page cache, the faster way once the stepping is
over.  The writer's first error is raised in the stepping thread at the next
record (or at the end).  VTK files are written by the same thread, one per
record.  :meth:`Recorder.settle` waits until every state handed over is
written, so a callback sees the files as a synchronous writer would leave
them.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Mapping

import numpy as np
import xarray as xr

from .._memory import prefaulted
from .._writeback import dirty_budget
from ..errors import WriteError
from ..kernels import step as _ks
from .classic import RecordBlock
from .outputs import TrajectoryWriter, check_trajectory_target, open_trajectories, trajectory_dataset
from .vtp import VTKSeriesWriter

__all__ = ["check_outputs", "Recorder"]

#: records waiting for the writer thread at most
_QUEUE_SIZE = 4
#: blocks of records a trajectory file is written from at most: one filled by the stepping, one written.
#: The second is made only when the stepping would wait for the first (a block is a record or more:
#: 48 MB at 10⁶ particles, 14 ms to map and fault in, where the writer is done long before the next step)
_FILE_BLOCKS = 2
#: the largest block of records handed to the file's writer [bytes] (a block holds one record at least)
_BLOCK_BYTES = 4 * 2**20
#: the file's first bytes [bytes] that go through the page cache, the rest with ``O_DIRECT``; None (the
#: default): as many as the kernel leaves dirty without writing back in the background while the run goes
#: on (:func:`flowseq._writeback.dirty_budget`, read when the file is made: half the threshold, less what
#: is dirty already; 1.2 GB on the 24 GB development VM).  Through the page cache, a write is a copy and
#: the kernel writes the file back after the run; with ``O_DIRECT`` no CPU copies it, but the disk's
#: writes happen during the run, and on a VM they take CPU time from the stepping (steal time: the host's
#: work for the VM's disk).  Past the budget the kernel would write back during the run anyway: then
#: ``O_DIRECT`` saves the copy
PAGED_BYTES: int | None = None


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


def _block_size(flush_every: int, n: int, components: int = 6) -> int:
    """Records per block to the file: the largest divisor of ``flush_every`` within :data:`_BLOCK_BYTES`.

    A divisor, so that the file is synced every ``flush_every`` records exactly.
    """
    fit = max(1, _BLOCK_BYTES // (8 * components * n))
    return max(d for d in range(1, min(fit, flush_every) + 1) if flush_every % d == 0)


class _Block:
    """Records in memory: ``states[c, j]`` is component ``c`` (x y z vx vy vz [wx wy wz]) of record ``j``."""

    def __init__(self, size: int, n: int, components: int) -> None:
        self.states = prefaulted((components, size, n))  # a run's worth in memory: faulted in at once
        self.times = np.empty(size)
        self.k = 0  # records held

    @property
    def full(self) -> bool:
        return self.k == len(self.times)

    def store(self, j: int, t: float, x: np.ndarray, v: np.ndarray, spin: np.ndarray | None) -> None:
        _ks.store(np.ascontiguousarray(x), np.ascontiguousarray(v), self.states, j)
        if spin is not None:
            self.states[6:9, j] = np.asarray(spin).T
        self.times[j] = t

    def positions(self, j: int) -> np.ndarray:
        return self.states[0:3, j].T

    def velocities(self, j: int) -> np.ndarray:
        return self.states[3:6, j].T

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The records held: positions, velocities and spin (None without), each ``(3, k, n)``."""
        k = self.k
        spin = self.states[6:9, :k] if len(self.states) > 6 else None
        return self.states[0:3, :k], self.states[3:6, :k], spin


class _FileBlock:
    """Records in the trajectory file's own bytes (:class:`~flowseq.tracking.classic.RecordBlock`).

    ``exits`` holds the exit times at the block's last record (one buffer
    per block: the writer reads it while the stepping fills the other block).
    """

    def __init__(self, records: RecordBlock, n: int) -> None:
        self.records = records
        self.exits = np.full(n, np.nan)

    @property
    def k(self) -> int:
        return self.records.k

    @k.setter
    def k(self, value: int) -> None:
        self.records.k = value

    @property
    def full(self) -> bool:
        return self.records.k == self.records.capacity

    def store(self, j: int, t: float, x: np.ndarray, v: np.ndarray, spin: np.ndarray | None) -> None:
        rec = self.records
        rec.put_time(j, "time", t)
        rec.put(j, "x", x)
        rec.put(j, "vx", v)
        if spin is not None:
            rec.put(j, "wx", spin)

    def time(self, j: int) -> float:
        return float(self.records.column(j, "time")[0])

    def _triple(self, j: int, names: tuple[str, str, str]) -> np.ndarray:
        return np.stack([self.records.column(j, name) for name in names], axis=1).astype(np.float64)

    def positions(self, j: int) -> np.ndarray:
        return self._triple(j, ("x", "y", "z"))

    def velocities(self, j: int) -> np.ndarray:
        return self._triple(j, ("vx", "vy", "vz"))


class Recorder:
    """The recorded states of a run: written to ``output`` (and ``vtk``) as they come, or kept in memory.

    Parameters
    ----------
    output, vtk : path or None
        The trajectory file and the VTK folder (see :func:`flowseq.track`).
    radii, density : (N,) arrays
    n_records : int
        How many states the run records (the blocks kept in memory are
        allocated once for all of them).
    force : bool
    flush_every : int
    units : (str, str)
        Length and time units.
    attrs : mapping
        The run parameters, global attributes of the dataset.
    spin : bool
        Also record the particles' angular velocity (``wx, wy, wz``): three
        more components of each block.
    """

    def __init__(
        self,
        output: str | os.PathLike | None,
        vtk: str | os.PathLike | None,
        radii: np.ndarray,
        density: np.ndarray,
        *,
        n_records: int,
        force: bool,
        flush_every: int,
        units: tuple[str, str],
        attrs: Mapping,
        spin: bool = False,
    ):
        self.radii, self.density, self.attrs = radii, density, attrs
        self.length_unit, self.time_unit = units
        n = self.n = len(radii)
        self.spin = bool(spin)
        components = 9 if self.spin else 6
        #: when each particle first left the drag region (NaN: not yet)
        self.exit_time = np.full(n, np.nan)
        self._exits_noted = 0  # exit times set when the last block was handed to the file's writer
        self.vtk_writer = VTKSeriesWriter(vtk, force=force) if vtk is not None else None
        self.writer = None
        self._free: queue.Queue | None = None  # the file's blocks not being written
        if output is not None:
            self._paged = dirty_budget()  # the file's first bytes through the page cache (PAGED_BYTES)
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
                spin=self.spin,
            )
            self._free = queue.Queue()
            self._block_records = min(_block_size(self.writer.flush_every, n, components), n_records)
            self._made = 0  # blocks made so far
            self._block: _Block | _FileBlock | None = None
            self._handed = 0  # records handed to the writer thread
            self._n_records = n_records
        else:
            self._block = _Block(n_records, n, components)  # the whole run
        has_files = self.writer is not None or self.vtk_writer is not None
        self._background = _Background(self._write, _QUEUE_SIZE, self._release) if has_files else None

    def _write(self, what: str, block: _Block | _FileBlock, j_or_exits) -> None:
        if what == "vtk":
            j = j_or_exits
            t = block.time(j) if isinstance(block, _FileBlock) else block.times[j]
            self.vtk_writer.write(t, block.positions(j), block.velocities(j), self.radii)
        else:  # a block of the trajectory file, then the file synced
            # the run's last block has nothing to share the CPU with: the page cache, the faster way
            paged = self._paged if PAGED_BYTES is None else PAGED_BYTES
            direct = what != "last" and block.records.end > paged
            self.writer.append_records(block.records, j_or_exits, direct=direct)

    def _release(self, what: str, block: _Block | _FileBlock, _) -> None:
        """After a block is written (or dropped after an error): the stepping may fill it again."""
        if what != "vtk":
            self._free.put(block)

    def record(
        self,
        t: float,
        x: np.ndarray,
        v: np.ndarray,
        spin: np.ndarray | None = None,
    ) -> None:
        """Record the state of every particle at ``t`` (copied: the caller may change ``x`` and ``v`` after).

        ``spin`` is the angular velocities ``(N, 3)`` (copied too), needed
        when the recorder records the spin.
        """
        if self.spin and spin is None:
            raise ValueError("this run records the spin: Recorder.record needs spin=")
        block = self._block
        if block is None:  # the next of the file's blocks, placed after the records handed over
            self._check_writer()
            block = self._block = self._next_block()
            block.records.start(self._handed)
        if block.full:
            raise RuntimeError("flowseq.track recorded more states than it announced")
        j = block.k
        block.store(j, t, x, v, spin if self.spin else None)
        block.k = j + 1
        if self._background is None:
            return
        if self.vtk_writer is not None:
            self._background.put(("vtk", block, j))
        last = self.writer is not None and self._handed + block.k == self._n_records
        if self.writer is not None and (block.full or last):
            self._hand_over(last=last)

    def _next_block(self) -> _FileBlock:
        """A free block of the file's: one written already, or a new one while the writer has them all."""
        try:
            return self._free.get_nowait()
        except queue.Empty:
            if self._made < _FILE_BLOCKS:
                try:
                    records = self.writer.new_block(self._block_records)
                except WriteError:  # the writer thread's failed write closed the file: raise its error
                    self._background.settle()
                    raise
                self._made += 1
                return _FileBlock(records, self.n)
        return self._free.get()

    def _check_writer(self) -> None:
        if self._background is not None:
            self._background.check()

    def _hand_over(self, last: bool = False) -> None:
        """Give the block being filled to the writer thread, with the exit times if they changed."""
        block, self._block = self._block, None
        self._handed += block.k
        exits = None  # unchanged since the last block: not written again (8 MB at 10⁶ particles)
        # an exit time is set once (NaN -> a time): more of them set is the change.  Counted here, not
        # taken from the steps, whose tallies count a particle's exit under its status code (one
        # outside the field's window, say, exits uncounted)
        noted = self.n - int(np.count_nonzero(np.isnan(self.exit_time)))
        if noted != self._exits_noted:
            exits = block.exits
            np.copyto(exits, self.exit_time)  # the file's exit times: those of the block's last record
            self._exits_noted = noted
        self._background.put(("last" if last else "file", block, exits))

    def settle(self) -> None:
        """Wait until every recorded state is written (and raise the writer's error, if any)."""
        if self._background is not None:
            self._background.settle()

    def _stop_background(self) -> None:
        """Write what is recorded, end the writer thread and raise its error, if any."""
        if self._background is None:
            return
        try:
            if self.writer is not None and self._block is not None and self._block.k:
                self._hand_over(last=True)
        finally:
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
        block = self._block
        pos, vel, spin = block.columns()
        return trajectory_dataset(
            block.times[: block.k],
            pos,
            vel,
            radii=self.radii,
            density=self.density,
            exit_time=self.exit_time,
            angular_velocities=spin,
            length_unit=self.length_unit,
            time_unit=self.time_unit,
            attrs=self.attrs,
            by_component=True,
        )


class _Background:
    """One daemon thread calling ``fn(*item)`` for the items of a bounded queue, in order.

    Its first error is kept (later items are dropped) and raised in the
    calling thread by :meth:`put`, :meth:`check`, :meth:`settle` or
    :meth:`close`.  ``release(*item)`` follows every item, done or dropped.
    """

    def __init__(self, fn: Callable, size: int, release: Callable) -> None:
        self._fn = fn
        self._release = release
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
                if item is not None:
                    self._release(*item)
                self._queue.task_done()

    def check(self) -> None:
        """Raise the thread's error, if any."""
        if self._error is not None:
            raise self._error

    def put(self, item: tuple) -> None:
        """Queue ``item`` (waits while the queue is full)."""
        self.check()
        self._queue.put(item)

    def settle(self) -> None:
        """Wait until every queued item is done."""
        self._queue.join()
        self.check()

    def close(self) -> None:
        """Do the queued items, end the thread."""
        self._queue.put(None)
        self._thread.join()
        self.check()
