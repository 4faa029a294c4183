"""Optional pictures: particle trajectories drawn over a slice of the fluid speed.

matplotlib is imported inside :func:`plot_trajectories` only (it is the
``plot`` extra: ``pip install 'flowseq[plot]'``); no pyplot state is touched,
so it works headless and inside other programs' figures.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from ..errors import FlowseqError

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = ["plot_trajectories"]

_AXES = ("x", "y", "z")


def _matplotlib():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise FlowseqError(
            "plotting needs matplotlib, which is not installed: pip install 'flowseq[plot]' (or matplotlib)"
        ) from None
    return Figure, FigureCanvasAgg


def plot_trajectories(
    trajectories: xr.Dataset,
    path: str | os.PathLike,
    *,
    drag: DragForce | None = None,
    time: float | None = None,
    plane: str = "xz",
    offset: float | None = None,
    resolution: int = 120,
    max_trajectories: int = 400,
    force: bool = False,
    title: str | None = None,
) -> Path:
    """Draw trajectories projected on a plane, over the fluid speed in a slice of that plane.

    Parameters
    ----------
    trajectories : xarray.Dataset
        As returned by :func:`flowseq.track` (``x, y, z (trajectory, obs)``).
    path : path
        Image file; the format follows the suffix (``.png``, ``.pdf``,
        ``.svg``, ...).  Written beside and renamed into place; refused if it
        exists unless ``force``.
    drag : DragForce, optional
        Source of the background: ``drag.fluid_velocity`` sampled on a
        ``resolution``-point lattice over the region's bounding box (points
        outside the region are left blank).  Without it only the paths are drawn.
    time : float, optional
        Time of the background field (needed for a transient field; default:
        the last observation's time).
    plane : {"xz", "xy", "yz"}
        The projection plane (the first letter is the horizontal axis).
    offset : float, optional
        Position of the slice along the third axis (default: the middle of the region).
    max_trajectories : int
        At most this many paths are drawn (evenly picked).
    """
    if len(plane) != 2 or any(a not in _AXES for a in plane) or plane[0] == plane[1]:
        raise FlowseqError(f"plane must be two different axes out of x, y, z such as 'xz', got {plane!r}")
    Figure, FigureCanvasAgg = _matplotlib()
    from ..io._atomic import atomic_output

    ia, ib = _AXES.index(plane[0]), _AXES.index(plane[1])
    ic = 3 - ia - ib
    if time is None and "time" in trajectories and trajectories["time"].size:
        time = float(trajectories["time"].values[-1])

    box = None
    if drag is not None and getattr(drag, "region", None) is not None:
        box = tuple(np.asarray(b, dtype=np.float64) for b in drag.region.bounds)
    if box is not None and box[1][ia] > box[0][ia]:
        aspect = (box[1][ib] - box[0][ib]) / (box[1][ia] - box[0][ia])
    else:
        aspect = 0.6
    fig = Figure(figsize=(8, float(np.clip(6.4 * aspect + 1.2, 2.5, 8.0))), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if box is not None:
        _draw_field(fig, ax, drag, box, (ia, ib, ic), resolution, offset, time)
    n, coloured = _draw_paths(ax, trajectories, plane, max_trajectories)
    ax.set_xlabel(plane[0])
    ax.set_ylabel(plane[1])
    ax.set_aspect("equal", adjustable="box")
    if title is None:
        title = f"{n} trajectories" + (" (colour: radius)" if coloured else "")
        if time is not None and drag is not None:
            title += f", fluid speed at t = {time:g}"
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, format=fmt)
    return path


def _draw_field(fig, ax, drag, box, axes: tuple[int, int, int], resolution: int, offset: float | None, time) -> None:
    """The fluid speed and streamlines in the slice ``axes[2] = offset`` of the region's bounding box."""
    ia, ib, ic = axes
    lo, hi = box
    span = hi - lo
    na = max(2, int(resolution))
    nb = max(2, int(round(resolution * span[ib] / span[ia]))) if span[ia] > 0 else na
    a = np.linspace(lo[ia], hi[ia], na)
    b = np.linspace(lo[ib], hi[ib], nb)
    A, B = np.meshgrid(a, b)  # (nb, na)
    pts = np.empty((A.size, 3))
    pts[:, ia] = A.ravel()
    pts[:, ib] = B.ravel()
    pts[:, ic] = 0.5 * (lo[ic] + hi[ic]) if offset is None else float(offset)
    inside = np.asarray(drag.region.contains(pts), dtype=bool)
    vel = np.full((A.size, 3), np.nan)
    if inside.any():
        vel[inside] = drag.fluid_velocity(pts[inside], time=time)
    speed = np.sqrt((vel**2).sum(axis=1)).reshape(A.shape)
    mesh = ax.pcolormesh(A, B, speed, shading="auto", cmap="Blues")
    fig.colorbar(mesh, ax=ax, label="fluid speed", shrink=0.9)
    ua, ub = vel[:, ia].reshape(A.shape), vel[:, ib].reshape(A.shape)
    if np.isfinite(ua).any():
        ax.streamplot(
            a, b, np.nan_to_num(ua), np.nan_to_num(ub), color="0.55", density=1.0, linewidth=0.5, arrowsize=0.6
        )
    ax.set_xlim(lo[ia], hi[ia])
    ax.set_ylim(lo[ib], hi[ib])


def _draw_paths(ax, trajectories: xr.Dataset, plane: str, max_trajectories: int) -> tuple[int, bool]:
    """The projected paths (coloured by radius when radii differ); returns their number and whether coloured."""
    pa = np.asarray(trajectories[plane[0]].transpose("trajectory", "obs").values)
    pb = np.asarray(trajectories[plane[1]].transpose("trajectory", "obs").values)
    n = pa.shape[0]
    pick = np.unique(np.linspace(0, n - 1, min(n, max_trajectories)).round().astype(int)) if n else np.arange(0)
    colour = None
    if "radius" in trajectories:
        r = np.asarray(trajectories["radius"].values)[pick]
        span_r = np.ptp(r) if r.size else 0
        if span_r > 0:
            import matplotlib

            colour = matplotlib.colormaps["plasma"]((r - r.min()) / span_r * 0.85)
    for j, i in enumerate(pick):
        ax.plot(pa[i], pb[i], lw=0.7, color=colour[j] if colour is not None else "C1")
    if pick.size:
        ax.plot(pa[pick, 0], pb[pick, 0], "k.", ms=2, label="start")
        ax.plot(pa[pick, -1], pb[pick, -1], "o", mfc="none", mec="k", ms=3, mew=0.5, label="end")
        ax.legend(loc="upper right", fontsize=7)
    return n, colour is not None
