"""Optional pictures: particle trajectories drawn over a slice of the fluid speed.

matplotlib is imported inside :func:`plot_trajectories` only (it is the
``plot`` extra: ``python -m pip install ".[plot]"`` in a checkout, or just
matplotlib; :func:`has_matplotlib` says whether it is there); no pyplot state
is touched, so it works headless and inside other programs' figures.  Axes
and colour bars carry the units the trajectories record (SI by default).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from ..errors import FlowseqError
from ..io.schema import plain_time_unit

if TYPE_CHECKING:
    from ..force import DragForce

__all__ = ["plot_trajectories", "has_matplotlib", "MATPLOTLIB_HINT"]

_AXES = ("x", "y", "z")

#: how to get the plots
MATPLOTLIB_HINT = "python -m pip install matplotlib (or '.[plot]' in a flowseq checkout)"


def has_matplotlib() -> bool:
    """Whether matplotlib can be imported (the plots need it)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _matplotlib():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise FlowseqError(
            "plotting needs matplotlib, which is not installed: pip install 'flowseq[plot]' (or matplotlib; "
            "in a flowseq checkout: python -m pip install '.[plot]')"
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
    length, tunit = _units(trajectories)
    n = trajectories.sizes.get("trajectory", 0)
    if box is not None:
        _draw_field(fig, ax, drag, box, (ia, ib, ic), resolution, offset, time, f"{length}/{tunit}", max(1, n))
    coloured = _draw_paths(fig, ax, trajectories, plane, max_trajectories, length)
    ax.set_xlabel(f"{plane[0]} [{length}]")
    ax.set_ylabel(f"{plane[1]} [{length}]")
    ax.set_aspect("equal", adjustable="box")
    if title is None:
        title = _title(trajectories, drag, n, coloured, time, tunit)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, format=fmt)
    return path


def _units(trajectories: xr.Dataset) -> tuple[str, str]:
    """The length and time units the trajectories record (``m``, ``s`` when they say nothing)."""
    length = trajectories["x"].attrs.get("units", "m") if "x" in trajectories else "m"
    tunit = trajectories["time"].attrs.get("units", "s") if "time" in trajectories else "s"
    return str(length), plain_time_unit(tunit)


def _field_name(drag) -> str | None:
    """The file the drag's field came from, if it says."""
    source = getattr(drag, "source", None)
    name = getattr(source, "source", None)
    if name is None and getattr(source, "dataset", None) is not None:
        name = source.dataset.encoding.get("source")
    return Path(str(name)).name if name else None


def _title(trajectories: xr.Dataset, drag, n: int, coloured: bool, time: float | None, tunit: str) -> str:
    """``<field>: N trajectories, t = a to b s; fluid speed at t = b s``."""
    title = f"{n} trajectories"
    name = _field_name(drag)
    if name:
        title = f"{name}: {title}"
    t = trajectories["time"].values if "time" in trajectories else np.empty(0)
    if t.size:
        title += f", t = {float(t[0]):g} to {float(t[-1]):g} {tunit}"
    if coloured:
        title += " (colour: radius)"
    if time is not None and drag is not None:
        title += f";\nfluid speed at t = {time:g} {tunit}"
    return title


def _draw_field(fig, ax, drag, box, axes, resolution: int, offset: float | None, time, speed_unit: str, chunk: int):
    """The fluid speed and streamlines in the slice ``axes[2] = offset`` of the region's bounding box.

    The speed is sampled ``chunk`` points at a time: as many as the run
    tracked, so the run's compiled kernels serve the picture too.
    """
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
    where = np.flatnonzero(inside)
    for k in range(0, where.size, chunk):
        idx = where[k : k + chunk]
        vel[idx] = drag.fluid_velocity(np.ascontiguousarray(pts[idx]), time=time)
    speed = np.sqrt((vel**2).sum(axis=1)).reshape(A.shape)
    mesh = ax.pcolormesh(A, B, speed, shading="auto", cmap="Blues")
    fig.colorbar(mesh, cax=_bar_axes(ax), label=f"fluid speed [{speed_unit}]")
    ua, ub = vel[:, ia].reshape(A.shape), vel[:, ib].reshape(A.shape)
    if np.isfinite(ua).any():
        ax.streamplot(
            a, b, np.nan_to_num(ua), np.nan_to_num(ub), color="0.55", density=1.0, linewidth=0.5, arrowsize=0.6
        )
    ax.set_xlim(lo[ia], hi[ia])
    ax.set_ylim(lo[ib], hi[ib])


def _draw_paths(fig, ax, trajectories: xr.Dataset, plane: str, max_trajectories: int, length: str) -> bool:
    """The projected paths (coloured by radius, with a colour bar, when radii differ); whether coloured."""
    pa = np.asarray(trajectories[plane[0]].transpose("trajectory", "obs").values)
    pb = np.asarray(trajectories[plane[1]].transpose("trajectory", "obs").values)
    n = pa.shape[0]
    pick = np.unique(np.linspace(0, n - 1, min(n, max_trajectories)).round().astype(int)) if n else np.arange(0)
    colour = None
    if "radius" in trajectories:
        r = np.asarray(trajectories["radius"].values)[pick]
        span_r = np.ptp(r) if r.size else 0
        if span_r > 0:
            colour = _radius_colours(fig, ax, r, length)
    for j, i in enumerate(pick):
        ax.plot(pa[i], pb[i], lw=0.7, color=colour[j] if colour is not None else "C1")
    if pick.size:
        ax.plot(pa[pick, 0], pb[pick, 0], "k.", ms=2, label="start")
        ax.plot(pa[pick, -1], pb[pick, -1], "o", mfc="none", mec="k", ms=3, mew=0.5, label="end")
        ax.legend(loc="upper right", fontsize=7)
    return colour is not None


def _bar_axes(ax):
    """A new colour bar's axes, right of ``ax`` (and of its earlier bars), exactly as tall as ``ax`` is drawn."""
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    divider = getattr(ax, "_flowseq_bars", None)
    if divider is None:
        divider = ax._flowseq_bars = make_axes_locatable(ax)
        pad = 0.1
    else:
        pad = 0.75  # room for the earlier bar's ticks and label [inches]
    return divider.append_axes("right", size=0.14, pad=pad)


def _radius_colours(fig, ax, r: np.ndarray, length: str) -> np.ndarray:
    """One colour per radius, and the radius colour bar (in micro-units of ``length`` when that reads better)."""
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    scale, unit = (1e6, f"µ{length}") if length == "m" and r.max() < 1e-3 else (1.0, length)
    cmap = matplotlib.colormaps["plasma"].resampled(256)
    norm = Normalize(r.min() * scale, r.max() * scale)
    # the top of plasma is pale yellow, invisible on the speed's light blues: use 0..0.85 of it
    shown = matplotlib.colors.ListedColormap(cmap(np.linspace(0.0, 0.85, 256)))
    fig.colorbar(ScalarMappable(norm=norm, cmap=shown), cax=_bar_axes(ax), label=f"particle radius [{unit}]")
    return shown(norm(r * scale))
