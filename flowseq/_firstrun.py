"""The first run on a machine: say that the kernels are being compiled, compile what the run uses, before the run.

numba compiles flowseq's kernels on their first call and keeps them in its
on-disk cache; that first call takes seconds, and a progress bar started
before it looks hung.  :func:`warm_up` runs one step of the run to come
(same particles, same field, same kernels and types) before the run's own
progress bar starts, and when the on-disk cache does not hold the kernels it
uses, it first says so, once, on stderr (:func:`compile_notice`)::

    flowseq: compiling flowseq's kernels for this machine, once: about 6 s

The command line (:mod:`flowseq.cli.track`) and the bundled sample
(:func:`flowseq.tracking.run_sample`) call it; a library caller may too.
"""

from __future__ import annotations

import sys
import time as _time
from typing import TYPE_CHECKING, Any, TextIO

from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from .force import DragForce

__all__ = ["COMPILE_SECONDS", "uncompiled", "compile_notice", "warm_up"]

#: compile time of each group of kernels, measured with an empty cache on the 2-core
#: development machine (the notice's estimate; parallel twins take about as long again):
#: the tracker's fused step (with the gather every pass shares), the fluid pass, and the
#: drag pass with the unfused integrator (a drag that is not a DragForce)
COMPILE_SECONDS = {"step": 5.5, "fluid": 0.7, "drag": 6.0}


def _kernels(n: int, fluid: bool, fused: bool = True) -> dict[str, list[tuple[Any, bool]]]:
    """The dispatchers a run of ``n`` particles calls, by group of :data:`COMPILE_SECONDS`.

    Each with whether it takes the MRF rows (``mrf``: an array, or None
    without an MRF region, which numba compiles separately).
    """
    from .kernels import drag as kd
    from .kernels import integrate as ki
    from .kernels import step as ks
    from .kernels._jit import PARALLEL_MIN

    twin = 0 if n < PARALLEL_MIN else 1
    if fused:
        groups = {"step": [(kd.gather_block, True), (ks.stage[twin], True), (ks.first_exits, False)]}
    else:
        groups = {"drag": [(kd.gather_block, True), (kd.drag[twin], True), (ki.rates, False), (ki.advance, False)]}
    if fluid:
        groups["fluid"] = [(kd.fluid[twin], True)]
    return groups


def _signatures(dispatcher) -> list[tuple]:
    """The argument types of every compilation of ``dispatcher``: in this process, and in the on-disk cache for this CPU."""
    sigs = [tuple(sig) for sig in dispatcher.signatures]
    cache = getattr(dispatcher, "_cache", None)
    if cache is not None and hasattr(cache, "_cache_file"):
        # an index key is (signature, target machine, code hashes): only this machine's entries load
        machine = dispatcher.targetctx.codegen().magic_tuple()
        sigs += [tuple(key[0]) for key in cache._cache_file._load_index() if key[1] == machine]
    return sigs


def _cached(dispatcher, takes_mrf: bool = False, mrf: bool = False) -> bool:
    """Whether ``dispatcher`` has a compilation for a run with (``mrf``) or without an MRF region.

    Looks in this process and in numba's on-disk cache (for this source and machine).
    """
    from numba.core import types

    try:
        sigs = _signatures(dispatcher)
    except Exception:  # numba's cache layout is private: when unsure, say nothing
        return True
    if not takes_mrf:
        return bool(sigs)
    return any(any(isinstance(t, types.NoneType) for t in sig) != mrf for sig in sigs)


def uncompiled(n: int, *, fluid: bool = False, fused: bool = True, mrf: bool = False) -> list[str]:
    """The groups of kernels (keys of :data:`COMPILE_SECONDS`) a run of ``n`` particles would compile.

    ``fused``: the run's drag is a :class:`~flowseq.DragForce` (the tracker's
    fused step); ``mrf``: it has an MRF region.
    """
    groups = _kernels(n, fluid, fused)
    return [name for name, kernels in groups.items() if not all(_cached(k, m, mrf) for k, m in kernels)]


def compile_notice(groups: list[str], n: int, stream: TextIO | None = None) -> None:
    """Say on ``stream`` (stderr) that the kernel ``groups`` are being compiled, and about how long it takes."""
    from .kernels._jit import PARALLEL_MIN

    seconds = sum(COMPILE_SECONDS[g] for g in groups) * (1 if n < PARALLEL_MIN else 2)
    print(
        f"flowseq: compiling flowseq's kernels for this machine, once: about {seconds:.0f} s",
        file=stream or sys.stderr,
        flush=True,
    )


def warm_up(
    drag: DragForce,
    positions: ArrayLike,
    velocities: ArrayLike | None,
    radii: ArrayLike,
    particle_density: ArrayLike,
    *,
    t_start: float = 0.0,
    t_end: float,
    dt: float,
    fluid: bool = False,
    notice: bool = True,
    **options: Any,
) -> float:
    """Compile (or load) the kernels a :func:`flowseq.track` run will call, by running its first step; the seconds.

    Parameters
    ----------
    drag, positions, velocities, radii, particle_density, t_start, t_end, dt
        As for the run to come (:func:`flowseq.track`).
    fluid : bool
        The run also samples the fluid velocity (a plot, ``--start-with-fluid``).
    notice : bool
        Print :func:`compile_notice` on stderr first when the cache lacks a kernel.
    **options
        Further keywords of :func:`flowseq.track` that change what it computes
        (``gravity``, ``buoyancy``, ``on_exit``); outputs are not written.

    Returns
    -------
    float
        Wall time of the warm-up [s] when it compiled kernels; 0.0 when
        numba's cache held them all (loading them is part of any run).
    """
    import numpy as np

    from .tracking.loop import track
    from .tracking.model import FusedModel

    n = len(np.atleast_2d(np.asarray(positions)))
    clock = _time.perf_counter()
    base = getattr(drag, "drag", drag)  # a FluidForces: its DragForce's kernels
    missing = uncompiled(n, fluid=fluid, fused=FusedModel.usable(drag), mrf=bool(getattr(base, "mrf", ())))
    if missing and notice:
        compile_notice(missing, n)
    h = min(float(dt), float(t_end) - float(t_start))
    if h > 0:
        track(drag, positions, velocities, radii, particle_density, t_start=t_start, t_end=t_start + h, dt=h, **options)
    if fluid:
        # a time inside the first step: sequences blend there, as in the run (a FluidForces: the plot
        # samples its DragForce)
        base.fluid_velocity(np.asarray(positions, dtype=np.float64), time=t_start + 0.5 * max(h, 0.0))
    return _time.perf_counter() - clock if missing else 0.0
