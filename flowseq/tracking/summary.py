"""The summary of a finished run: where the particles ended up, as numbers and as a few printable lines.

:func:`summarise` counts the particles still in the drag region, those that
left through its floor (settled) and those that left elsewhere, and the mean
height drop and largest speed; :func:`summary_text` words it for the
bundled sample (:func:`flowseq.tracking.demo.run_sample`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

if TYPE_CHECKING:
    from ..regions import Region

__all__ = ["summarise", "summary_text"]


def summarise(ds: xr.Dataset, start: np.ndarray, region: Region) -> dict:
    """The end state of the trajectories ``ds`` of particles that started at ``start``.

    Parameters
    ----------
    ds : xarray.Dataset
        As :func:`flowseq.track` returns it (``x, y, z, vx, vy, vz
        (trajectory, obs)``, ``exit_time``).
    start : (N, 3) array
        The initial positions.
    region : Block, Cylinder, Cone or Sphere
        The drag region; a particle that left it below its lowest point
        counts as settled on the floor.

    Returns
    -------
    dict
        ``n_particles``, ``n_obs``, ``in_region`` (never left), ``settled``,
        ``left_elsewhere``, ``mean_height_drop`` and ``max_speed``.
    """
    final = np.column_stack([ds[c].isel(obs=-1).values for c in ("x", "y", "z")])
    left = np.isfinite(ds["exit_time"].values)
    lo, hi = (np.asarray(b) for b in region.bounds)
    floor = left & (final[:, 2] < lo[2])
    speed = np.sqrt(ds["vx"] ** 2 + ds["vy"] ** 2 + ds["vz"] ** 2)
    return {
        "n_particles": int(ds.sizes["trajectory"]),
        "n_obs": int(ds.sizes["obs"]),
        "in_region": int(np.count_nonzero(~left)),
        "settled": int(np.count_nonzero(floor)),
        "left_elsewhere": int(np.count_nonzero(left & ~floor)),
        "mean_height_drop": float(np.mean(start[:, 2] - final[:, 2])),
        "max_speed": float(speed.max()),
    }


def summary_text(summary: dict, cfg: dict) -> str:
    """The printable summary of a run of the bundled sample (``summary`` as :func:`run_sample` returns it)."""
    from .plot import MATPLOTLIB_HINT

    compiled = summary.get("compile_seconds", 0.0)
    lines = [
        f"flowseq track: bundled sample {summary['sample']}/vortex.seq (periodic, moving vortices)",
        f"  {summary['n_particles']} sand grains (r = {cfg['radius'][0] * 1e6:g}-{cfg['radius'][1] * 1e6:g} µm), "
        f"{summary['n_steps']} steps of dt = {cfg['dt']:g} s to t = {cfg['t_end']:g} s in {summary['seconds']:.1f} s"
        + (f" (+ {compiled:.1f} s compiling the kernels, once)" if compiled > 0.0 else ""),
        f"  at the end: {summary['in_region']} suspended, {summary['settled']} settled on the floor, "
        f"{summary['left_elsewhere']} carried out; mean height drop {summary['mean_height_drop'] * 1000:.1f} mm, "
        f"max speed {summary['max_speed']:.3g} m/s",
        f"  trajectories: {summary['output']} ({summary['n_obs']} observations)",
    ]
    if summary["plot"]:
        lines.append(f"  plot: {summary['plot']}")
    elif summary.get("plot_skipped"):
        lines.append(f"  plot: skipped, matplotlib is not installed; to get it: {MATPLOTLIB_HINT}")
    if summary.get("vtk"):
        lines.append(f"  ParaView files: {summary['vtk']}/particles.pvd")
    return "\n".join(lines)
