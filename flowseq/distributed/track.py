"""Tracking on a dask cluster: :func:`track_dask`, :func:`flowseq.track` run chunk by chunk on the workers.

The particles are cut into chunks, each tracked on its own by a task, and the
results concatenated along ``trajectory`` in the particles' order: the same
dataset one ``flowseq.track`` call over all of them gives.
"""

from __future__ import annotations

import math
import uuid
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from ..errors import FlowseqError, ParticleInputError
from ..particles import as_particle_array
from ..tracking.loop import check_spin_tracked
from ._compat import import_distributed, is_dask_collection
from ._tasks import global_index, kernel_guard
from .cluster import client_for
from .shipping import landed, on_cluster, shipment_of

if TYPE_CHECKING:  # pragma: no cover
    import dask.array
    import distributed

    from ..force import DragForce

__all__ = ["track_dask"]

#: :func:`track_dask` cuts the particles into this many chunks per worker thread by default
_CHUNKS_PER_THREAD = 2

#: keywords of :func:`flowseq.track` that cannot be honoured chunk by chunk
_UNSUPPORTED_TRACK = {
    "vtk": "it writes one VTK series per run; run flowseq.track in-process for VTK output",
    "callback": "it would see each chunk's particles separately; run flowseq.track in-process to use one",
}


def _chunk_edges(n: int, chunk_size: int) -> list[tuple[int, int]]:
    return [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]


def _per_particle(name: str, value, n: int, ndim: int, allow_scalar: bool):
    """``value`` checked (:func:`~flowseq.particles.as_particle_array`) and for length; a dask array, an ndarray,
    or the scalar/None itself."""
    if value is None or (allow_scalar and np.ndim(value) == 0):
        return value
    arr = as_particle_array(name, value, ndim, lazy=True)
    if arr.shape[0] != n:
        what = "a number or " if allow_scalar else ""
        raise ParticleInputError(
            f"{name} must be {what}one row per particle: positions has {n} rows, {name} has shape {arr.shape}"
        )
    return arr


def _one_row(value, n: int | None):
    """A single ``(3,)`` vector as the ``(1, 3)`` rows of one particle, as :func:`flowseq.track` takes it."""
    if value is None or is_dask_collection(value) or np.ndim(value) != 1 or np.shape(value)[0] != 3:
        return value
    return np.asarray(value)[None, :] if n in (None, 1) else value


def _particle_inputs(positions, velocities, radii, particle_density, angular_velocities=None) -> dict:
    """The particles' arrays checked for shape and length (their values are checked by track on the workers)."""
    pos = as_particle_array("positions", _one_row(positions, None), 2, lazy=True)
    n = int(pos.shape[0])
    if n == 0:
        raise ParticleInputError("positions is empty: give at least one particle")
    return {
        "positions": pos,
        "velocities": _per_particle("velocities", _one_row(velocities, n), n, 2, allow_scalar=False),
        "radii": _per_particle("radii", radii, n, 1, allow_scalar=True),
        "particle_density": _per_particle("particle_density", particle_density, n, 1, allow_scalar=True),
        "angular_velocities": _per_particle(
            "angular_velocities", _one_row(angular_velocities, n), n, 2, allow_scalar=False
        ),
    }


def _track_chunk(shipment, data: dict, start: int, kwargs: dict):
    """Run :func:`flowseq.track` on one chunk of particles (on a worker)."""
    from ..tracking import track

    drag = landed(shipment)
    data = {k: (np.asarray(v) if is_dask_collection(v) else v) for k, v in data.items()}
    try:
        with kernel_guard():
            ds = track(
                drag,
                data["positions"],
                data["velocities"],
                data["radii"],
                data["particle_density"],
                angular_velocities=data["angular_velocities"],
                **kwargs,
            )
    except FlowseqError as exc:
        raise global_index(exc, start) from None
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
    from ..tracking.outputs import TrajectoryWriter, open_trajectories

    length_unit, time_unit = units
    skip = {"Conventions", "featureType", "title", "source", "flowseq_complete"}
    attrs = {k: v for k, v in result.attrs.items() if k not in skip}
    n = result.sizes["trajectory"]
    writer = TrajectoryWriter(
        output,
        n,
        radii=result["radius"].values if "radius" in result else None,
        density=result["particle_density"].values if "particle_density" in result else None,
        force=force,
        flush_every=flush_every,
        length_unit=length_unit,
        time_unit=time_unit,
        attrs=attrs,
        spin="wx" in result,
    )
    try:
        exit_time = result["exit_time"].values
        times = result["time"].values
        xyz = [result[c].values for c in ("x", "y", "z")]
        vxyz = [result[c].values for c in ("vx", "vy", "vz")]
        wxyz = [result[c].values for c in ("wx", "wy", "wz")] if writer.spin else None
        for j, t in enumerate(times):
            pos = np.stack([a[:, j] for a in xyz], axis=1)
            vel = np.stack([a[:, j] for a in vxyz], axis=1)
            spin = np.stack([a[:, j] for a in wxyz], axis=1) if wxyz else None
            writer.append(float(t), pos, vel, exit_time, spin=spin)
    except BaseException:
        writer.close(complete=False)
        raise
    return open_trajectories(writer.close(complete=True))


def _run_options(track_kwargs: dict) -> dict:
    """Pop the keywords :func:`track_dask` handles itself (outputs, progress); refuse the unsupported ones."""
    for key, why in _UNSUPPORTED_TRACK.items():
        if track_kwargs.get(key) is not None:
            raise FlowseqError(f"track_dask does not support {key}=: {why}")
        track_kwargs.pop(key, None)
    for key in ("t_end", "dt"):
        if key not in track_kwargs:
            raise FlowseqError(f"track_dask needs {key}= (as flowseq.track does)")
    return {
        "output": track_kwargs.pop("output", None),
        "force": bool(track_kwargs.pop("force", False)),
        "plot": track_kwargs.pop("plot", None),
        "progress": bool(track_kwargs.pop("progress", False)),
        "flush_every": track_kwargs.pop("flush_every", 10),
        "units": track_kwargs.get("units", ("m", "s")),
    }


def _check_outputs(output, plot, force: bool) -> None:
    """Refuse, before the run, outputs that exist (unless ``force``) or cannot be made."""
    from ..io._atomic import check_writable
    from ..tracking.outputs import check_trajectory_target

    if output is not None:
        check_trajectory_target(output, force)
    if plot is not None:
        from ..tracking.plot import _matplotlib

        _matplotlib()
        check_writable(plot, force)


def _the_client(client, scheduler: str | None, n_workers: int | None):
    """``(client, own)``: the cluster to use and whether :func:`track_dask` made it (and closes it)."""
    if client is not None:
        if scheduler is not None:
            raise FlowseqError("give track_dask either client= or scheduler=, not both")
        return client, False
    if scheduler is not None:
        return client_for(scheduler, n_workers), True
    distributed = import_distributed()
    try:
        return distributed.default_client(), False
    except ValueError:
        raise FlowseqError(
            "track_dask needs a dask.distributed cluster: pass client=Client(...), or scheduler='local' "
            "(a cluster on this machine) or a scheduler address such as 'tcp://host:8786'"
        ) from None


def track_dask(
    drag: DragForce,
    positions: ArrayLike | dask.array.Array,
    velocities: ArrayLike | dask.array.Array | None,
    radii: ArrayLike | dask.array.Array,
    particle_density: ArrayLike | dask.array.Array,
    *,
    client: distributed.Client | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    chunk_size: int | None = None,
    **track_kwargs: object,
) -> xr.Dataset:
    """:func:`flowseq.track` on a dask.distributed cluster, the particles cut into chunks.

    Parameters
    ----------
    drag : DragForce or callable
        The drag (pickled, and unpickled once per worker process), or a
        picklable zero-argument callable that builds it, called once per
        worker process (e.g. ``functools.partial(make_drag, "seq.txt")``).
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
    run = _run_options(track_kwargs)
    # the initial spin is per particle: cut into chunks with the other arrays
    spin = track_kwargs.pop("angular_velocities", None)
    if spin is not None and not callable(drag):  # (a drag factory is checked where it is built, on the workers)
        check_spin_tracked(bool(getattr(drag, "torque", False)))
    inputs = _particle_inputs(positions, velocities, radii, particle_density, spin)
    if chunk_size is not None and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1
    ):
        raise FlowseqError(f"chunk_size must be a whole number of particles >= 1, got {chunk_size!r}")
    _check_outputs(run["output"], run["plot"], run["force"])
    shipment = shipment_of(drag)
    client, own = _the_client(client, scheduler, n_workers)
    try:
        parts = _run_chunks(client, shipment, inputs, chunk_size, track_kwargs, run["progress"])
    finally:
        if own:
            client.close()
    result = _combine(parts)
    if run["output"] is not None:
        result = _write_combined(
            result, run["output"], force=run["force"], flush_every=run["flush_every"], units=run["units"]
        )
    if run["plot"] is not None:
        from ..tracking.plot import plot_trajectories

        plot_trajectories(
            result, run["plot"], drag=shipment.drag(), time=float(track_kwargs["t_end"]), force=run["force"]
        )
    return result


def _chunks(client, inputs: dict, chunk_size) -> list[tuple[int, int]]:
    """``(start, stop)`` of each chunk: ``chunk_size``, else the positions' dask chunks, else 2 per worker thread."""
    n = int(inputs["positions"].shape[0])
    if chunk_size is None and is_dask_collection(inputs["positions"]):
        edges, a = [], 0
        for c in inputs["positions"].chunks[0]:
            edges.append((a, a + int(c)))
            a += int(c)
        return edges
    if chunk_size is None:
        threads = sum(client.nthreads().values()) or 1
        chunk_size = max(1, math.ceil(n / (_CHUNKS_PER_THREAD * threads)))
    return _chunk_edges(n, int(chunk_size))


def _run_chunks(client, shipment, inputs: dict, chunk_size, kwargs: dict, progress: bool) -> list:
    """Submit one :func:`_track_chunk` per chunk; the results in the particles' order."""
    lazy = {k: v for k, v in inputs.items() if is_dask_collection(v)}
    edges = _chunks(client, inputs, chunk_size)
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
    shipped = on_cluster(shipment, client)
    token = uuid.uuid4().hex
    futures = []
    for i, (a, _) in enumerate(edges):
        data = {k: blocks[k][i] for k in blocks}
        futures.append(
            client.submit(_merge_and_track, shipped, scattered[i], data, a, kwargs, key=f"flowseq-track-{token}-{i}")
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


def _merge_and_track(shipment, eager: dict, lazy: dict, start: int, kwargs: dict):
    data = dict(eager)
    data.update(lazy)
    return _track_chunk(shipment, data, start, kwargs)
