"""Human-readable descriptions of fields and sequences (``flowseq info``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from .grid import Grid

if TYPE_CHECKING:
    from .sequence import FlowSequence

__all__ = ["describe", "describe_cfd"]


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"  # pragma: no cover


def _variable_lines(ds: xr.Dataset) -> list[str]:
    lines = []
    for name, var in ds.data_vars.items():
        vals = np.asarray(var.values, dtype=np.float64)
        units = var.attrs.get("units", "")
        kind = "vector" if var.dims and var.dims[-1] == "component" else "scalar"
        if kind == "vector":
            mag = np.sqrt(np.sum(vals * vals, axis=-1))
            rng = ", ".join(f"{c} [{vals[..., k].min():.6g}, {vals[..., k].max():.6g}]" for k, c in enumerate("xyz"))
            rng += f", |{name}| [{mag.min():.6g}, {mag.max():.6g}]"
        else:
            rng = f"[{vals.min():.6g}, {vals.max():.6g}]"
        u = f" ({units})" if units else ""
        lines.append(f"  {name}{u}: {kind}, {var.dtype}, {rng}")
    return lines


def _frame_bytes(ds: xr.Dataset) -> int:
    return int(sum(v.dtype.itemsize * v.size for v in ds.data_vars.values()))


def describe(obj: xr.Dataset | FlowSequence, path: str | None = None) -> str:
    """Describe a field ``xr.Dataset`` or a ``FlowSequence``: grid, times, variables, memory."""
    head = [f"{path}:"] if path else []
    if isinstance(obj, xr.Dataset):
        grid = Grid.from_dataset(obj)
        lines = head + [
            "  steady field",
            f"  grid: {grid.describe()}",
            "  variables:",
        ]
        lines += ["  " + s for s in _variable_lines(obj)]
        nbytes = _frame_bytes(obj)
        lines.append(f"  memory: {_bytes(nbytes)} as stored, {_bytes(_float64_bytes(obj))} as float64")
        return "\n".join(lines)
    seq = obj
    times = np.asarray(seq.times, dtype=np.float64)
    lines = head + [f"  transient sequence of {len(seq)} frames", f"  grid: {seq.grid.describe()}"]
    if len(times) > 1:
        dt = np.diff(times)
        spacing = f"dt {dt[0]:.6g}" if np.allclose(dt, dt[0], rtol=1e-9) else f"dt {dt.min():.6g} .. {dt.max():.6g}"
    else:
        spacing = "one frame"
    lines.append(f"  times: {times[0]:.6g} .. {times[-1]:.6g} ({spacing})")
    file_period = getattr(seq, "file_period", None)
    if seq.period is not None:
        lines.append(f"  period: {seq.period:.6g} (periodic)")
    elif file_period is not None:
        lines.append(f"  period: {file_period:.6g} in the file, but opened as not periodic (use --periodic)")
    else:
        lines.append("  period: none (not periodic)")
    first = seq.frame(0)
    lines.append("  variables (frame 0):")
    lines += ["  " + s for s in _variable_lines(first)]
    nbytes = _frame_bytes(first)
    lines.append(f"  memory per frame: {_bytes(nbytes)} as loaded; all {len(seq)} frames: {_bytes(nbytes * len(seq))}")
    return "\n".join(lines)


def _float64_bytes(ds: xr.Dataset) -> int:
    return int(sum(8 * v.size for v in ds.data_vars.values()))


def describe_cfd(path: str) -> str:
    """Describe a CFD output (OpenFOAM case, VTK file, ``.pvd``/``.series``): times, fields, mesh size.

    Reads the mesh (its cell centres or nodes) and no field values.
    """
    from .io.cfd import open_scattered

    frames = open_scattered(path)
    times = np.asarray(frames.times, dtype=np.float64)
    pts = frames.points()
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    shown = ", ".join(f"{t:g}" for t in times[:12]) + (f", ... ({len(times)} in all)" if len(times) > 12 else "")
    fields = frames.variables(len(times) - 1)
    lines = [
        f"{path}:",
        f"  {frames.describe()}",
        f"  times: {shown}",
        "  fields (latest time): "
        + (", ".join(f"{n} ({'vector' if k == 3 else 'scalar'})" for n, k in fields.items()) or "none"),
        f"  mesh: {len(pts)} points spanning ({', '.join(f'{v:.6g}' for v in lo)}) to ({', '.join(f'{v:.6g}' for v in hi)})",
        "  (give --region and --binsize to map it onto a grid)",
    ]
    return "\n".join(lines)
