"""Dask support: drag on chunked particle arrays, tracking spread over a dask cluster.

Particles are independent in one-way coupling, so cutting a particle set
into chunks and treating each chunk on its own gives exactly the answers of
one call over all of them.  This module holds

- :func:`is_dask_collection`, the cheap test with which
  :meth:`flowseq.DragForce.compute` hands dask inputs over to
  :func:`compute_dask`;
- :func:`compute_dask`, the drag on dask arrays of particles: the fused
  kernel runs once per particle chunk, on the workers, and the result is a
  lazy ``(N, 3)`` dask array chunked like the positions (nothing is gathered
  into one process);
- :func:`track_dask`, :func:`flowseq.track` run chunk by chunk on a
  ``dask.distributed`` cluster and concatenated along ``trajectory`` in the
  particles' order (``flowseq track --dask SCHEDULER``);
- :func:`client_for`, the ``dask.distributed.Client`` for a scheduler address
  or ``"local"`` (a :class:`~distributed.LocalCluster` of single-threaded
  worker processes);
- :class:`DragRecipe`, :class:`SequenceRecipe` and :func:`recipe_for`: how a
  :class:`~flowseq.DragForce` travels to a worker.  A ``DragForce`` over a
  :class:`~flowseq.FlowSequence` holds a prefetch thread, locks and open
  files, so it is never pickled itself: its recipe (the constructor
  arguments, the field as a Dataset or as the path and options the sequence
  was opened with) is, and each worker process rebuilds the ``DragForce``
  once and keeps it (with its frame cache) for the following chunks and
  time steps.

dask and distributed are optional dependencies (``pip install
"flowseq[dask]"``); they are imported only inside the functions that need
them.
"""

from __future__ import annotations

import contextlib
import copyreg
import math
import os
import re
import sys
import threading
import uuid
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from .errors import FlowseqError, FlowseqWarning, ParticleInputError, SequenceError
from .grid import Grid

__all__ = [
    "is_dask_collection",
    "compute_dask",
    "track_dask",
    "client_for",
    "recipe_for",
    "DragRecipe",
    "SequenceRecipe",
    "WORKER_ENV",
    "THREADS_ENV",
]

#: environment variable read by flowseq's dask tasks: the numba threads each task's kernels use
THREADS_ENV = "FLOWSEQ_NUMBA_THREADS"

#: environment of the worker processes :func:`client_for` starts: one numba thread per task.
#: (Not ``NUMBA_NUM_THREADS`` itself: a spawned worker may import numba, while re-importing the
#: ``__main__`` script, before the nanny sets its environment, and numba then refuses a different
#: ``NUMBA_NUM_THREADS`` at its next compilation; distributed already sets ``OMP_NUM_THREADS=1``.)
WORKER_ENV = {THREADS_ENV: "1"}

#: drag objects a worker process keeps rebuilt at once (least recently used dropped first)
_BUILT_MAX = 4

#: :func:`track_dask` cuts the particles into this many chunks per worker thread by default
_CHUNKS_PER_THREAD = 2

#: keywords of :func:`flowseq.track` that cannot be honoured chunk by chunk
_UNSUPPORTED_TRACK = {
    "vtk": "it writes one VTK series per run; run flowseq.track in-process for VTK output",
    "callback": "it would see each chunk's particles separately; run flowseq.track in-process to use one",
}

_PARTICLE_INDEX = re.compile(r"\bparticle (\d+)")


def _dask_missing(exc: ImportError) -> FlowseqError:
    return FlowseqError(
        f"dask support needs the optional packages dask and distributed ({exc}); "
        'install them with pip install "flowseq[dask]" (or pip install "dask[array]" distributed)'
    )


def _import_dask_array():
    try:
        import dask.array as da
    except ImportError as exc:
        raise _dask_missing(exc) from None
    return da


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise _dask_missing(exc) from None
    return distributed


# ==========================================================================
# detection


def is_dask_collection(x) -> bool:
    """Whether ``x`` is a dask collection (a dask array, or an xarray object backed by one).

    Cheap enough for every :meth:`~flowseq.DragForce.compute` call: a numpy
    array, or any object when dask has not been imported, answers ``False``
    without importing dask.
    """
    if type(x) is np.ndarray or "dask" not in sys.modules:
        return False
    from dask.base import is_dask_collection as _is_collection

    return bool(_is_collection(x))


# ==========================================================================
# recipes: how a DragForce travels to a worker


def _reduce_grid(grid: Grid):
    return Grid, (grid.lo, grid.hi, grid.shape)


if "__reduce__" not in Grid.__dict__:
    # Grid is immutable (its __setattr__ raises), so pickle's default rebuild fails; rebuild it from lo, hi, shape
    copyreg.pickle(Grid, _reduce_grid)


class _ProcessCache:
    """Objects rebuilt in this process from recipes, by token (least recently used dropped first)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._items: OrderedDict[str, object] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, token: str, make: Callable[[], object]):
        with self._lock:
            if token in self._items:
                self._items.move_to_end(token)
                return self._items[token]
            obj = make()  # rare (once per worker and drag): building under the lock keeps one copy
            self._items[token] = obj
            while len(self._items) > self.capacity:
                _, old = self._items.popitem(last=False)
                _close_built(old)
            return obj

    def clear(self) -> None:
        with self._lock:
            while self._items:
                _close_built(self._items.popitem()[1])


def _close_built(drag) -> None:
    """Close the FlowSequence of a drag this process rebuilt (its prefetch thread, its files)."""
    source = getattr(drag, "source", None)
    if getattr(source, "_flowseq_rebuilt", False):
        try:
            source.close()
        except Exception:  # pragma: no cover - closing is best effort
            pass


_BUILT = _ProcessCache(_BUILT_MAX)


class SequenceRecipe:
    """How to open a :class:`~flowseq.FlowSequence` again in another process.

    Parameters
    ----------
    kind : {"file", "dataset"}
        Reopen with :func:`flowseq.open_sequence` (``target`` an absolute
        path) or :func:`flowseq.sequence.sequence_from_dataset` (``target`` an
        ``xr.Dataset`` with a ``time`` dimension).
    target : str or xr.Dataset
    options : dict
        Keywords of the opening function.
    expect : dict
        ``times``, ``grid``, ``period`` and ``variables`` of the original
        sequence; the rebuilt one must have the same, or :meth:`build` raises.

    Notes
    -----
    The workers must see the files at the same absolute path as the client
    (the same machine, or a shared file system).
    """

    def __init__(self, kind: str, target, options: dict, expect: dict):
        if kind not in ("file", "dataset"):
            raise FlowseqError(f"SequenceRecipe kind must be 'file' or 'dataset', got {kind!r}")
        self.kind = kind
        self.target = target
        self.options = dict(options)
        self.expect = dict(expect)

    @classmethod
    def from_sequence(cls, seq) -> SequenceRecipe:
        """The recipe of an open sequence (from ``seq._open_args`` when the sequence keeps them)."""
        expect = {
            "times": np.array(seq.times, dtype=np.float64),
            "grid": seq.grid,
            "period": seq.period,
            "variables": tuple(seq.variables),
        }
        hook = getattr(seq, "_open_args", None)
        if hook is not None:
            kind, target, options = hook
            if kind == "file":
                target = str(Path(target).resolve())
            return cls(kind, target, options, expect)
        return cls(*_sequence_open_args(seq), expect)

    def build(self):
        """Open the sequence (prefetching as the original did) and check it is the same one."""
        from .sequence import open_sequence, sequence_from_dataset

        try:
            if self.kind == "file":
                seq = open_sequence(self.target, **self.options)
            else:
                seq = sequence_from_dataset(self.target, **self.options)
        except FlowseqError as exc:
            if hasattr(exc, "add_note"):
                exc.add_note(
                    "flowseq.distributed: reopening the sequence on a dask worker failed; the workers must "
                    "see the sequence's files at the same absolute path as the client"
                )
            raise
        problem = self._difference(seq)
        if problem:
            seq.close()
            where = self.target if self.kind == "file" else "the in-memory dataset"
            raise SequenceError(
                f"the sequence reopened on a dask worker from {where} differs from the client's: {problem}; "
                "was the file changed after it was opened? Open it again and rerun"
            )
        seq._flowseq_rebuilt = True
        return seq

    def _difference(self, seq) -> str | None:
        exp = self.expect
        times = np.asarray(seq.times, dtype=np.float64)
        if times.shape != exp["times"].shape or not np.array_equal(times, exp["times"]):
            return f"its {times.size} frame times differ from the {exp['times'].size} expected"
        if not seq.grid.isclose(exp["grid"]):
            return f"its grid {seq.grid} is not {exp['grid']}"
        if seq.period != exp["period"]:
            return f"its period {seq.period!r} is not {exp['period']!r}"
        if tuple(seq.variables) != exp["variables"]:
            return f"its variables {tuple(seq.variables)} are not {exp['variables']}"
        return None

    def __repr__(self) -> str:
        target = self.target if self.kind == "file" else "<dataset>"
        return f"SequenceRecipe({self.kind!r}, {target!r}, {self.options!r})"


def _sequence_open_args(seq) -> tuple[str, object, dict]:
    """``(kind, target, options)`` read from a FlowSequence's attributes (no ``_open_args`` hook)."""
    from .sequence import _ListStore, _MemoryStore, _MultiTimeStore

    store = getattr(seq, "_store", None)
    cache = getattr(seq, "_cache", None)
    try:
        options = {
            "periodic": bool(seq.periodic),
            "period": seq.period,
            "extrapolation": seq.extrapolation,
            "time_interpolation": seq.time_interpolation,
            "cache_frames": int(seq.cache_frames),
            "prefetch": bool(cache.prefetch_enabled),
            "blend": seq.blend,
        }
        if isinstance(store, _MemoryStore):
            return "dataset", store._ds, options
        if isinstance(store, _MultiTimeStore):
            src = store._src
            if src.grid.shape != src.file_grid.shape:
                # a window: its sub-grid's faces select exactly its cells again, with no halo
                options.update(window=(src.grid.lo, src.grid.hi), halo=0)
            return "file", str(Path(store.source).resolve()), options
        if isinstance(store, _ListStore):
            options.update(
                grid=store._text_grid,
                interpolate=store._interpolate,
                regular_mesh=store._regular_mesh,
                window=store._window,
                halo=store._halo,
            )
            return "file", str(Path(store.index.path).resolve()), options
    except AttributeError as exc:
        raise SequenceError(
            f"cannot tell how {seq!r} was opened, so dask workers cannot open it again ({exc}); "
            "pass track_dask a factory that opens it (e.g. functools.partial of a function that calls "
            "flowseq.open_sequence and returns the DragForce)"
        ) from None
    raise SequenceError(
        f"cannot send {seq!r} to dask workers: its frames come from a {type(store).__name__}, not a file or a "
        "dataset; pass track_dask a factory that builds the DragForce on the worker"
    )


class DragRecipe:
    """The constructor arguments of a :class:`~flowseq.DragForce`, to rebuild it in another process.

    Made by :func:`recipe_for`.  Pickling sends ``field`` (an ``xr.Dataset``
    for a steady field, a :class:`SequenceRecipe` for a sequence), the drag
    law, the region and the options; :meth:`build` makes the ``DragForce``
    once per process and returns the same object on later calls.

    Parameters
    ----------
    field : xr.Dataset, SequenceRecipe or field source
    model : DragLaw
    options : dict
        ``region``, ``attenuate``, ``interpolate_run``, ``check_mesh``,
        ``use_density_field``, ``mrf``.
    token : str, optional
        Identity of the recipe (default: a new random one); equal tokens
        share the rebuilt object in a process.
    """

    def __init__(self, field, model, options: dict, token: str | None = None):
        self.field = field
        self.model = model
        self.options = dict(options)
        self.token = token or uuid.uuid4().hex
        self._local = None  # weakref to the original DragForce (same process only; not pickled)
        self._shipped: dict = {}  # client id -> Future of this recipe on its workers (lives as long as the recipe)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_local"] = None
        state["_shipped"] = {}
        return state

    def build(self):
        """The ``DragForce``: the original in its own process, else rebuilt once per process."""
        original = self._local() if self._local is not None else None
        if original is not None:
            return original
        return _BUILT.get(self.token, self._make)

    def _make(self):
        from .force import DragForce

        field = self.field.build() if isinstance(self.field, SequenceRecipe) else self.field
        try:
            with warnings.catch_warnings():
                # the client was warned when it built the original (e.g. fluid_density 0)
                warnings.simplefilter("ignore", FlowseqWarning)
                return DragForce(field, self.model, **self.options)
        except BaseException:
            if getattr(field, "_flowseq_rebuilt", False):
                field.close()
            raise

    def __dask_tokenize__(self):
        return ("flowseq.DragRecipe", self.token)

    def __repr__(self) -> str:
        return f"DragRecipe({self.field!r:.80}, {self.model!r}, token={self.token[:8]})"


class _FactoryRecipe:
    """A zero-argument callable run once per worker process to make the drag object."""

    def __init__(self, factory: Callable[[], object], token: str | None = None):
        self.factory = factory
        self.token = token or uuid.uuid4().hex

    def build(self):
        return _BUILT.get(self.token, self._make)

    def __dask_tokenize__(self):
        return ("flowseq.FactoryRecipe", self.token)

    def _make(self):
        drag = self.factory()
        if not (callable(getattr(drag, "compute", None)) and callable(getattr(drag, "fluid_velocity", None))):
            raise FlowseqError(
                f"the drag factory {self.factory!r} returned {type(drag).__name__}; it must return a "
                "flowseq.DragForce (an object with .compute and .fluid_velocity)"
            )
        return drag


_RECIPES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_RECIPES_LOCK = threading.Lock()


def recipe_for(drag) -> DragRecipe:
    """The :class:`DragRecipe` of a :class:`~flowseq.DragForce` (the same one on every call).

    Parameters
    ----------
    drag : DragForce or DragRecipe

    Returns
    -------
    DragRecipe
        Picklable; ``recipe.build()`` on a worker gives a ``DragForce`` that
        computes the same forces.  The recipe is made once per ``drag``, so a
        worker keeps one rebuilt ``DragForce`` (and one frame cache) for all
        the calls made with it.

    Notes
    -----
    The constructor arguments come from ``drag._init_args`` when the
    ``DragForce`` keeps them, else from its attributes (``source``, ``model``,
    ``region``, ``attenuate``, ...).  A steady field travels as its
    Dataset; a :class:`~flowseq.FlowSequence` as a :class:`SequenceRecipe`.
    """
    if isinstance(drag, DragRecipe):
        return drag
    from .force import DragForce
    from .source import SteadySource
    from .sequence import FlowSequence

    if not isinstance(drag, DragForce):
        raise FlowseqError(f"expected a flowseq.DragForce, got {type(drag).__name__}")
    with _RECIPES_LOCK:
        recipe = _RECIPES.get(drag)
        if recipe is not None:
            return recipe
        args = getattr(drag, "_init_args", None)
        if args is not None:
            args = dict(args)
            field = args.pop("field")
            model = args.pop("model")
        else:
            source = drag.source
            field = source.dataset if isinstance(source, SteadySource) else source
            model = drag.model
            args = {
                "region": drag.region,
                "attenuate": drag.attenuate,
                "interpolate_run": drag.interpolate_run,
                "check_mesh": drag.check_mesh,
                "use_density_field": drag.use_density_field,
                "mrf": list(drag.mrf) or None,
            }
        if isinstance(field, FlowSequence):
            field = SequenceRecipe.from_sequence(field)
        recipe = DragRecipe(field, model, args)
        recipe._local = weakref.ref(drag)
        _RECIPES[drag] = recipe
        return recipe


def _as_recipe(drag):
    """A DragForce, DragRecipe or zero-argument factory as something with ``.build()``."""
    if isinstance(drag, (DragRecipe, _FactoryRecipe)):
        return drag
    if callable(getattr(drag, "compute", None)):
        return recipe_for(drag)
    if callable(drag):
        return _FactoryRecipe(drag)
    raise FlowseqError(
        f"drag must be a flowseq.DragForce, a DragRecipe or a zero-argument callable returning a DragForce, "
        f"got {type(drag).__name__}"
    )


def _resolve(recipe):
    return recipe.build() if isinstance(recipe, (DragRecipe, _FactoryRecipe)) else recipe


# ==========================================================================
# running kernels in dask's threads

_LAYER_LOCK = threading.Lock()
_LAYER_SAFE: bool | None = None  # whether numba's threading layer may be entered by two threads at once


def _limit_threads() -> None:
    """Use ``$FLOWSEQ_NUMBA_THREADS`` numba threads in this thread (numba's setting is per thread)."""
    want = os.environ.get(THREADS_ENV)
    if not want:
        return
    import numba

    try:
        n = max(1, min(int(want), numba.config.NUMBA_NUM_THREADS))
    except ValueError:
        raise FlowseqError(f"{THREADS_ENV} must be a whole number of threads, got {want!r}") from None
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)


@contextlib.contextmanager
def _kernel_guard():
    """Run flowseq kernels in a dask task: numba threads per ``$FLOWSEQ_NUMBA_THREADS``, layer serialised if needed.

    numba's ``workqueue`` threading layer must not be entered by two threads
    at once (dask's threaded scheduler, or a worker with several threads);
    the ``omp`` and ``tbb`` layers may, and are left alone.
    """
    global _LAYER_SAFE
    _limit_threads()
    safe = _LAYER_SAFE
    if safe is None:
        import numba

        try:
            safe = _LAYER_SAFE = numba.threading_layer() != "workqueue"
        except ValueError:  # no parallel kernel has run yet in this process: be careful this time
            safe = False
    if safe:
        yield
    else:
        with _LAYER_LOCK:
            yield


def _shifted(exc: FlowseqError, start: int) -> FlowseqError:
    """``exc`` with the chunk-local particle index in its message made global (``+ start``)."""
    if start == 0:
        return exc
    msg = str(exc)
    new = _PARTICLE_INDEX.sub(lambda m: f"particle {int(m.group(1)) + start}", msg, count=1)
    if new == msg:
        return exc
    try:
        out = type(exc)(new)
    except Exception:  # an error class with another signature: keep it as it is
        return exc
    for note in getattr(exc, "__notes__", ()):
        out.add_note(note)
    return out


# ==========================================================================
# compute_dask


from .time_interp import as_time as _check_time  # noqa: E402
from .particles import as_particle_array  # noqa: E402


def _aligned(positions, velocities, radii):
    """The three inputs as dask arrays chunked alike along the particles (axis 0), one chunk across."""
    da = _import_dask_array()
    arrays = {
        "positions": as_particle_array("positions", positions, 2, lazy=True),
        "velocities": as_particle_array("velocities", velocities, 2, lazy=True),
        "radii": as_particle_array("radii", radii, 1, lazy=True),
    }
    n = [int(a.shape[0]) for a in arrays.values()]
    if len(set(n)) != 1:
        raise ParticleInputError(
            f"positions, velocities and radii must describe the same particles: got {n[0]}, {n[1]} and {n[2]} rows"
        )
    ref = next((a for a in arrays.values() if is_dask_collection(a)), None)
    if ref is None:
        raise FlowseqError("compute_dask needs at least one dask array among positions, velocities and radii")
    rows = ref.chunks[0]
    out = []
    for name, a in arrays.items():
        chunks = (rows, (3,)) if a.ndim == 2 else (rows,)
        if is_dask_collection(a):
            a = a if a.chunks == chunks else a.rechunk(chunks)
        else:
            a = da.from_array(a, chunks=chunks)
        out.append(a)
    return out


def _scheduler_client():
    """The distributed Client that will run a graph built now (the current one), or None (local schedulers)."""
    if "distributed" not in sys.modules:
        return None
    import dask
    from distributed import Client

    get = dask.base.get_scheduler()
    owner = get if isinstance(get, Client) else getattr(get, "__self__", None)
    return owner if isinstance(owner, Client) else None


_SCATTER_LOCK = threading.Lock()


def _shipped(client, recipe):
    """The recipe broadcast to every worker (a Future), once per client and recipe.

    The Future is kept on the recipe, which lives as long as its DragForce:
    when the drag is dropped, the workers free their copy.
    """
    if not isinstance(recipe, DragRecipe):
        return client.scatter(recipe, broadcast=True, hash=False)
    with _SCATTER_LOCK:
        fut = recipe._shipped.get(client.id)
        if fut is None or fut.status != "finished":
            fut = client.scatter(recipe, broadcast=True, hash=False)
            recipe._shipped[client.id] = fut
        return fut


def _drag_block(pos, vel, rad, recipe, time, block_info=None):
    """One chunk: the fused drag kernel on ``(c, 3)``, ``(c, 3)``, ``(c, 1)`` blocks."""
    drag = _resolve(recipe)
    start = int(block_info[0]["array-location"][0][0]) if block_info else 0
    try:
        with _kernel_guard():
            return drag.compute(pos, vel, rad[:, 0], time=time)
    except FlowseqError as exc:
        raise _shifted(exc, start) from None


def compute_dask(drag, positions, velocities, radii, time=None, out=None, *, client=None):
    """Drag forces on dask arrays of particles, one kernel call per chunk, on the workers.

    Parameters
    ----------
    drag : DragForce or DragRecipe
        Its field may be steady or a :class:`~flowseq.FlowSequence`.
    positions, velocities : (N, 3) dask array or array_like
        [length], [length/time].  At least one of the three inputs is a dask
        array; the others are cut to its chunks along the particles (axis 0;
        the first dask array among positions, velocities, radii sets them),
        and a chunking across the 3 components is merged.
    radii : (N,) dask array or array_like
        [length], >= 0.
    time : float, optional
        [time]; required for a transient field or with an MRF.
    out : None
        Not supported (the result is lazy); present so that
        ``DragForce.compute(..., out=)`` fails clearly.
    client : distributed.Client, optional
        The client that will compute the result.  Default: the current one
        (the default client, or the one of ``with client.as_current():``);
        with none, dask's local schedulers.

    Returns
    -------
    (N, 3) float64 dask array
        Lazy forces [mass length/time^2], chunked like the positions along
        axis 0, one chunk across the components.  Each chunk equals
        ``drag.compute`` on those particles, bit for bit.

    Raises
    ------
    ParticleInputError
        Wrong shapes, different numbers of rows, unknown chunk sizes (here);
        non-finite values or negative radii (when the chunk is computed; the
        particle index in the message counts over all particles).
    FlowseqError
        ``time`` missing for a transient field or an MRF, or ``out`` given.

    Notes
    -----
    With a ``dask.distributed`` client, the drag's recipe
    (see :func:`recipe_for`; for a steady field it carries the Dataset) is
    broadcast to the workers once per client and drag, and each worker
    process rebuilds the ``DragForce`` once; later calls at other times
    reuse it and its frame cache.  With dask's local schedulers the drag
    itself is used.  Give the cores either to worker processes (one
    thread each, as ``client_for("local")`` does) or to numba's threads in
    fewer workers, not to both, or they compete.

    Examples
    --------
    >>> import dask.array as da  # doctest: +SKIP
    >>> pos = da.random.default_rng(0).uniform(0, 1, (10_000_000, 3), chunks=(1_000_000, 3))  # doctest: +SKIP
    >>> forces = compute_dask(drag, pos, da.zeros_like(pos), da.full(len(pos), 1e-4, chunks=pos.chunks[0]))  # doctest: +SKIP
    >>> forces.sum(axis=0).compute()  # doctest: +SKIP
    """
    if out is not None:
        raise FlowseqError(
            "out= cannot be filled from dask arrays: the forces are a lazy dask array; compute it (or store it "
            "with dask.array.store) yourself, or pass numpy arrays to fill out="
        )
    t = _check_time(time)
    if t is None and getattr(drag, "is_transient", False):
        raise FlowseqError("a FlowSequence needs a time: pass time=... to compute() / fluid_velocity()")
    if t is None and getattr(drag, "mrf", None):
        raise FlowseqError("an MRF region rotates with time: pass time=... to compute() / fluid_velocity()")
    pos, vel, rad = _aligned(positions, velocities, radii)
    da = _import_dask_array()
    client = client if client is not None else _scheduler_client()
    recipe = recipe_for(drag)
    # a distributed client: the recipe is broadcast once; local schedulers use the drag itself (via the recipe)
    ship = _shipped(client, recipe) if client is not None else recipe
    return da.map_blocks(
        _drag_block,
        pos,
        vel,
        rad[:, None],
        ship,
        t,
        dtype=np.float64,
        chunks=(pos.chunks[0], (3,)),
        meta=np.empty((0, 3), dtype=np.float64),
        token="flowseq-drag",
    )


# ==========================================================================
# client_for


def client_for(scheduler: str, n_workers: int | None = None, **cluster_kwargs):
    """The ``dask.distributed.Client`` for ``flowseq track --dask SCHEDULER``.

    Parameters
    ----------
    scheduler : str
        ``"local"``: start a :class:`~distributed.LocalCluster` of worker
        processes with one thread each, whose flowseq kernels use one numba
        thread (:data:`WORKER_ENV`); closing the client stops it.
        Otherwise the address of a running scheduler, e.g.
        ``"tcp://10.0.0.5:8786"``; its workers are set up by whoever started
        them (start them with ``NUMBA_NUM_THREADS`` or ``FLOWSEQ_NUMBA_THREADS``
        set to the cores per worker divided by its threads).
    n_workers : int, optional
        Worker processes of the local cluster (default: one per core).
        Only for ``"local"``.
    **cluster_kwargs
        Further keywords for ``LocalCluster`` (e.g. ``memory_limit``).

    Returns
    -------
    distributed.Client
        Close it (``client.close()`` or ``with client:``) when done.

    Raises
    ------
    FlowseqError
        An empty scheduler, ``n_workers`` with an address, a bad
        ``n_workers``, or a scheduler that cannot be reached.
    """
    distributed = _import_distributed()
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise FlowseqError(
            f"the dask scheduler must be 'local' or an address such as tcp://host:8786, got {scheduler!r}"
        )
    scheduler = scheduler.strip()
    if scheduler == "local":
        if n_workers is None:
            n_workers = os.cpu_count() or 1
        if isinstance(n_workers, bool) or not isinstance(n_workers, (int, np.integer)) or n_workers < 1:
            raise FlowseqError(f"n_workers must be a whole number >= 1, got {n_workers!r}")
        env = dict(WORKER_ENV)
        env.update(cluster_kwargs.pop("env", {}) or {})
        kwargs = {"threads_per_worker": 1, "processes": True, "dashboard_address": ":0", "env": env}
        kwargs.update(cluster_kwargs)
        return distributed.Client(n_workers=int(n_workers), **kwargs)
    if n_workers is not None:
        raise FlowseqError(
            f"n_workers={n_workers!r} is for --dask local; the scheduler {scheduler} has the workers that were "
            "started for it"
        )
    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        return distributed.Client(address, timeout=cluster_kwargs.pop("timeout", 10), **cluster_kwargs)
    except (OSError, TimeoutError) as exc:
        raise FlowseqError(
            f"cannot reach the dask scheduler at {address} ({exc}); start one with `dask scheduler` and "
            "`dask worker ADDRESS`, or use 'local' for a cluster on this machine"
        ) from None


# ==========================================================================
# track_dask


def _chunk_edges(n: int, chunk_size: int) -> list[tuple[int, int]]:
    return [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]


def _per_particle(name: str, value, n: int, allow_scalar: bool):
    """``value`` checked for length; returned as a dask array, an ndarray, or a scalar/None."""
    if value is None:
        return None
    if isinstance(value, (xr.DataArray, xr.Variable)):
        value = value.data
    arr = value if is_dask_collection(value) else np.asarray(value)
    if arr.ndim == 0 and allow_scalar:
        return value
    if arr.ndim and is_dask_collection(arr) and any(math.isnan(c) for c in arr.chunks[0]):
        raise ParticleInputError(
            f"{name} has unknown chunk sizes (NaN, e.g. after boolean indexing); "
            f"call {name}.compute_chunk_sizes() first"
        )
    if arr.ndim == 0 or arr.shape[0] != n:
        what = "a number or " if allow_scalar else ""
        raise ParticleInputError(
            f"{name} must be {what}one row per particle: positions has {n} rows, {name} has shape {arr.shape}"
        )
    return arr


def _track_chunk(recipe, data: dict, start: int, kwargs: dict):
    """Run :func:`flowseq.track` on one chunk of particles (on a worker)."""
    from .tracking import track

    drag = _resolve(recipe)
    data = {k: (np.asarray(v) if is_dask_collection(v) else v) for k, v in data.items()}
    try:
        with _kernel_guard():
            ds = track(
                drag, data["positions"], data["velocities"], data["radii"], data["particle_density"], **kwargs
            )
    except FlowseqError as exc:
        raise _shifted(exc, start) from None
    return ds.load()


def _combine(parts: list[xr.Dataset]) -> xr.Dataset:
    """Chunk results concatenated along ``trajectory``, ids 0..N-1 as one run gives them."""
    if len(parts) == 1:
        return parts[0]
    ds = xr.concat(
        parts, dim="trajectory", data_vars="minimal", coords="minimal", compat="override", combine_attrs="override"
    )
    ids = ds["trajectory"]
    n = ds.sizes["trajectory"]
    return ds.assign_coords(trajectory=("trajectory", np.arange(n, dtype=ids.dtype), ids.attrs))


def _write_combined(result: xr.Dataset, output, *, force: bool, flush_every: int, units) -> xr.Dataset:
    """Write the combined trajectories as :func:`flowseq.track` writes them; return the file opened."""
    from .tracking.outputs import TrajectoryWriter, open_trajectories

    length_unit, time_unit = units
    skip = {"Conventions", "featureType", "title", "source", "flowseq_complete"}
    attrs = {k: v for k, v in result.attrs.items() if k not in skip}
    n = result.sizes["trajectory"]
    writer = TrajectoryWriter(
        output, n,
        radii=result["radius"].values if "radius" in result else None,
        density=result["particle_density"].values if "particle_density" in result else None,
        force=force, flush_every=flush_every, length_unit=length_unit, time_unit=time_unit, attrs=attrs,
    )
    try:
        exit_time = result["exit_time"].values
        times = result["time"].values
        xyz = [result[c].values for c in ("x", "y", "z")]
        vxyz = [result[c].values for c in ("vx", "vy", "vz")]
        for j, t in enumerate(times):
            pos = np.stack([a[:, j] for a in xyz], axis=1)
            vel = np.stack([a[:, j] for a in vxyz], axis=1)
            writer.append(float(t), pos, vel, exit_time)
    except BaseException:
        writer.close(complete=False)
        raise
    return open_trajectories(writer.close(complete=True))


def track_dask(
    drag,
    positions,
    velocities,
    radii,
    particle_density,
    *,
    client=None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    chunk_size: int | None = None,
    **track_kwargs,
) -> xr.Dataset:
    """:func:`flowseq.track` on a dask.distributed cluster, the particles cut into chunks.

    Parameters
    ----------
    drag : DragForce, DragRecipe or callable
        The drag (shipped as its :func:`recipe_for`), or a picklable
        zero-argument callable that builds it, called once per worker
        process (e.g. ``functools.partial(make_drag, "seq.txt")``).
    positions : (N, 3) array or dask array
        Initial positions [length].
    velocities : (N, 3) array, dask array or None
        Initial velocities [length/time]; ``None`` starts at rest.
    radii, particle_density : float, (N,) array or dask array
        [length], [mass/length^3].
    client : distributed.Client, optional
        The cluster to use.  Default: the client made from ``scheduler``,
        else the current default client.
    scheduler : str, optional
        ``"local"`` or a scheduler address (see :func:`client_for`); the
        client made from it is closed at the end.
    n_workers : int, optional
        Workers of a ``"local"`` cluster.
    chunk_size : int, optional
        Particles per task (default: the particles split into two chunks
        per worker thread; a dask array input keeps its own chunks unless
        this is given).
    **track_kwargs
        Keywords of :func:`flowseq.track` (``t_end`` and ``dt`` are
        required).  ``output`` is written once, from the combined result, at
        the end (refused before the run if it exists, unless ``force``);
        ``plot`` is drawn at the end; ``progress`` counts finished chunks;
        ``vtk`` and ``callback`` are not supported.

    Returns
    -------
    xarray.Dataset
        The same dataset as ``flowseq.track`` over all particles at once
        (dims ``trajectory`` N, ``obs``); with ``output``, the written file
        opened lazily.  It is gathered into the calling process: about
        ``48 * N * n_obs`` bytes.

    Raises
    ------
    FlowseqError
        No cluster, bad ``chunk_size``, unsupported keywords, a sequence the
        workers cannot open; the errors of :func:`flowseq.track`, with the
        particle index counted over all particles.
    """
    from .io._atomic import check_writable
    from .tracking.outputs import check_trajectory_target

    for key, why in _UNSUPPORTED_TRACK.items():
        if track_kwargs.get(key) is not None:
            raise FlowseqError(f"track_dask does not support {key}=: {why}")
        track_kwargs.pop(key, None)
    output = track_kwargs.pop("output", None)
    force = bool(track_kwargs.pop("force", False))
    plot = track_kwargs.pop("plot", None)
    progress = bool(track_kwargs.pop("progress", False))
    flush_every = track_kwargs.pop("flush_every", 10)
    units = track_kwargs.get("units", ("m", "s"))
    for key in ("t_end", "dt"):
        if key not in track_kwargs:
            raise FlowseqError(f"track_dask needs {key}= (as flowseq.track does)")

    # ---- particles: shapes and lengths (the values are checked by track on the workers)
    pos = positions.data if isinstance(positions, (xr.DataArray, xr.Variable)) else positions
    pos = pos if is_dask_collection(pos) else np.asarray(pos)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ParticleInputError(f"positions must have shape (N, 3), got {pos.shape}")
    if is_dask_collection(pos) and any(math.isnan(c) for c in pos.chunks[0]):
        raise ParticleInputError(
            "positions has unknown chunk sizes (NaN, e.g. after boolean indexing); "
            "call positions.compute_chunk_sizes() first"
        )
    n = int(pos.shape[0])
    if n == 0:
        raise ParticleInputError("positions is empty: give at least one particle")
    inputs = {
        "positions": pos,
        "velocities": _per_particle("velocities", velocities, n, allow_scalar=False),
        "radii": _per_particle("radii", radii, n, allow_scalar=True),
        "particle_density": _per_particle("particle_density", particle_density, n, allow_scalar=True),
    }
    if chunk_size is not None and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1
    ):
        raise FlowseqError(f"chunk_size must be a whole number of particles >= 1, got {chunk_size!r}")

    # ---- outputs: refuse before the run
    if output is not None:
        check_trajectory_target(output, force)
    if plot is not None:
        from .tracking.plot import _matplotlib

        _matplotlib()
        check_writable(plot, force)
    recipe = _as_recipe(drag)

    # ---- the cluster
    own_client = None
    if client is None and scheduler is not None:
        client = own_client = client_for(scheduler, n_workers)
    elif client is None:
        distributed = _import_distributed()
        try:
            client = distributed.default_client()
        except ValueError:
            raise FlowseqError(
                "track_dask needs a dask.distributed cluster: pass client=Client(...), or scheduler='local' "
                "(a cluster on this machine) or a scheduler address such as 'tcp://host:8786'"
            ) from None
    elif scheduler is not None:
        raise FlowseqError("give track_dask either client= or scheduler=, not both")
    try:
        parts = _run_chunks(client, recipe, inputs, n, chunk_size, track_kwargs, progress)
    finally:
        if own_client is not None:
            own_client.close()
    result = _combine(parts)
    if output is not None:
        result = _write_combined(result, output, force=force, flush_every=flush_every, units=units)
    if plot is not None:
        from .tracking.plot import plot_trajectories

        local = recipe.build()
        plot_trajectories(result, plot, drag=local, time=float(track_kwargs["t_end"]), force=force)
    return result


def _run_chunks(client, recipe, inputs: dict, n: int, chunk_size, kwargs: dict, progress: bool) -> list:
    """Submit one :func:`_track_chunk` per chunk; the results in the particles' order."""
    lazy = {k: v for k, v in inputs.items() if is_dask_collection(v)}
    if chunk_size is None and "positions" in lazy:
        rows = lazy["positions"].chunks[0]
        edges, a = [], 0
        for c in rows:
            edges.append((a, a + int(c)))
            a += int(c)
    else:
        if chunk_size is None:
            threads = sum(client.nthreads().values()) or 1
            chunk_size = max(1, math.ceil(n / (_CHUNKS_PER_THREAD * threads)))
        edges = _chunk_edges(n, int(chunk_size))
    rows = tuple(b - a for a, b in edges)

    # numpy pieces of one chunk travel together (one scatter per chunk, round-robin over the workers)
    eager = [
        {k: (v[a:b] if isinstance(v, np.ndarray) and v.ndim >= 1 else v) for k, v in inputs.items() if k not in lazy}
        for a, b in edges
    ]
    scattered = client.scatter(eager, hash=False)
    # dask pieces: the blocks of each array cut to the same chunks, computed where the scheduler likes
    blocks: dict[str, list] = {}
    for k, v in lazy.items():
        chunks = (rows, (3,)) if v.ndim == 2 else (rows,)
        v = v if v.chunks == chunks else v.rechunk(chunks)
        blocks[k] = client.compute(list(v.to_delayed().ravel()))
    ship = _shipped(client, recipe)
    token = uuid.uuid4().hex
    futures = []
    for i, (a, _) in enumerate(edges):
        data = {k: blocks[k][i] for k in blocks}
        futures.append(
            client.submit(_merge_and_track, ship, scattered[i], data, a, kwargs, key=f"flowseq-track-{token}-{i}")
        )
    if progress:
        from distributed import as_completed
        from tqdm.auto import tqdm

        with tqdm(total=len(futures), unit="chunk", desc="track (dask)") as bar:
            for _ in as_completed(futures):
                bar.update(1)
    try:
        return client.gather(futures)
    except BaseException:
        client.cancel(futures)
        raise


def _merge_and_track(recipe, eager: dict, lazy: dict, start: int, kwargs: dict):
    data = dict(eager)
    data.update(lazy)
    return _track_chunk(recipe, data, start, kwargs)
