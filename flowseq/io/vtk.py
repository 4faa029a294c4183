"""VTK files and their time series: ``.vtu``, ``.vtk``, ``.vtr``, ``.vts``, ``.vtp``, ``.pvd``, ``.series``.

One VTK file is one frame; a ParaView ``.pvd`` collection (``<DataSet
timestep="..." part="..." file="..."/>``, the ``timestep`` attributes are
the frame times, in any order; several parts of one timestep are joined)
or a VTK ``.series`` JSON (``{"files": [{"name": ..., "time": ...}]}``) is a
sequence.  Readers: `meshio <https://github.com/nschloe/meshio>`_ for
``.vtu`` and legacy ``.vtk``; the ``vtk`` package's XML readers for
``.vtr``, ``.vts`` and ``.vtp`` (which meshio does not read).

The points are the cell centres (mean of each cell's nodes) where the file
has cell data, else the nodes (point data); arrays of 1 or 3 components are
read (``U`` -> ``U_fluid``, ``rho`` -> ``rho_fluid``, others by name).
"""

from __future__ import annotations

import json
import threading
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import FieldFileError
from .cfd import ScatteredFrames, flowseq_name

__all__ = ["VtkFrames", "MESHIO_SUFFIXES", "VTK_XML_SUFFIXES", "read_vtk", "read_pvd", "read_series"]

#: read with meshio
MESHIO_SUFFIXES = (".vtu", ".vtk")
#: read with the vtk package's XML readers
VTK_XML_SUFFIXES = (".vtr", ".vts", ".vtp")

_VTK_READERS = {
    ".vtr": "vtkXMLRectilinearGridReader",
    ".vts": "vtkXMLStructuredGridReader",
    ".vtp": "vtkXMLPolyDataReader",
}


def _usable(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {}
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.dtype.kind not in "fiu":
            continue
        if a.ndim == 2 and a.shape[1] == 1:
            a = a[:, 0]
        if a.ndim == 1 or (a.ndim == 2 and a.shape[1] == 3):
            out[flowseq_name(name)] = a.astype(np.float64)
    return out


def _read_meshio(path: Path) -> tuple[np.ndarray, dict, np.ndarray | None, dict]:
    try:
        import meshio
    except ImportError:  # pragma: no cover - the cfd extra is missing
        raise FieldFileError("reading VTK files needs meshio: pip install 'flowseq[cfd]'", path) from None
    try:
        mesh = meshio.read(path)
    except Exception as exc:
        raise FieldFileError(f"cannot read the VTK file: {exc}", path) from None
    pts = np.zeros((len(mesh.points), 3))
    pts[:, : mesh.points.shape[1]] = mesh.points
    centres = None
    cell_data: dict[str, np.ndarray] = {}
    if mesh.cell_data and mesh.cells:
        blocks = []
        for block in mesh.cells:
            data = block.data
            if not isinstance(data, np.ndarray) or data.ndim != 2:
                raise FieldFileError(
                    f"cells of type {block.type} have no fixed node list; cannot place cell data", path
                )
            blocks.append(pts[data].mean(axis=1))
        centres = np.concatenate(blocks)
        cell_data = {name: np.concatenate([np.asarray(b) for b in arrs]) for name, arrs in mesh.cell_data.items()}
    return pts, dict(mesh.point_data), centres, cell_data


def _read_vtk_xml(path: Path) -> tuple[np.ndarray, dict, np.ndarray | None, dict]:
    try:
        import vtk as _vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:  # pragma: no cover - the cfd extra is missing
        raise FieldFileError(
            f"reading {path.suffix} files needs the vtk package: pip install 'flowseq[cfd]'", path
        ) from None
    reader = getattr(_vtk, _VTK_READERS[path.suffix.lower()])()
    reader.SetFileName(str(path))
    reader.Update()
    ds = reader.GetOutput()
    if ds is None or ds.GetNumberOfPoints() == 0:
        raise FieldFileError("cannot read the VTK file (no points)", path)
    if path.suffix.lower() == ".vtr":
        x, y, z = (
            vtk_to_numpy(c).astype(np.float64)
            for c in (ds.GetXCoordinates(), ds.GetYCoordinates(), ds.GetZCoordinates())
        )
        zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")  # VTK order: x fastest
        pts = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    else:
        pts = vtk_to_numpy(ds.GetPoints().GetData()).astype(np.float64)

    def arrays(data) -> dict:
        return {
            data.GetArrayName(k): vtk_to_numpy(data.GetArray(k))
            for k in range(data.GetNumberOfArrays())
            if data.GetArray(k)
        }

    cell_data = arrays(ds.GetCellData())
    centres = None
    if cell_data:
        cc = _vtk.vtkCellCenters()
        cc.SetInputData(ds)
        cc.Update()
        centres = vtk_to_numpy(cc.GetOutput().GetPoints().GetData()).astype(np.float64)
    return pts, arrays(ds.GetPointData()), centres, cell_data


def read_vtk(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The points and arrays of one VTK file: cell centres and cell data if it has any, else nodes and point data."""
    path = Path(path)
    if not path.is_file():
        raise FieldFileError("no such file", path)
    reader = _read_vtk_xml if path.suffix.lower() in VTK_XML_SUFFIXES else _read_meshio
    pts, point_data, centres, cell_data = reader(path)
    cells = _usable(cell_data)
    if cells and centres is not None:
        return centres, cells
    nodes = _usable(point_data)
    if not nodes:
        raise FieldFileError("the file has no point or cell arrays of 1 or 3 components", path)
    return pts, nodes


def read_pvd(path: str | Path) -> list[tuple[float, list[Path]]]:
    """``(time, [files of its parts])`` of a ParaView ``.pvd`` collection, by increasing time."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise FieldFileError(f"cannot read the .pvd collection: {exc}", path) from None
    frames: dict[float, list[tuple[int, Path]]] = {}
    for k, ds in enumerate(root.iter("DataSet")):
        name = ds.get("file")
        if not name:
            raise FieldFileError(f"DataSet {k} has no file attribute", path)
        try:
            t = float(ds.get("timestep", 0.0))
            part = int(ds.get("part", 0))
        except ValueError:
            raise FieldFileError(f"DataSet {k} ({name}): timestep or part is not a number", path) from None
        frames.setdefault(t, []).append((part, path.parent / name))
    if not frames:
        raise FieldFileError("the collection lists no DataSet", path)
    out = []
    for t in sorted(frames):
        parts = sorted(frames[t], key=lambda x: x[0])
        if len({p for p, _ in parts}) != len(parts):
            raise FieldFileError(f"timestep {t:g} lists one part twice", path)
        out.append((t, [f for _, f in parts]))
    return out


def read_series(path: str | Path) -> list[tuple[float, list[Path]]]:
    """``(time, [file])`` of a VTK ``.series`` JSON file, by increasing time."""
    path = Path(path)
    try:
        spec = json.loads(path.read_text())
        entries = [(float(e["time"]), path.parent / str(e["name"])) for e in spec["files"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FieldFileError(
            f'cannot read the .series file (expected {{"files": [{{"name", "time"}}]}}): {exc}', path
        ) from None
    if not entries:
        raise FieldFileError("the series lists no file", path)
    entries.sort(key=lambda e: e[0])
    times = [t for t, _ in entries]
    if len(set(times)) != len(times):
        raise FieldFileError("the series lists one time twice", path)
    return [(t, [f]) for t, f in entries]


class VtkFrames(ScatteredFrames):
    """One VTK file (one frame at t = 0) or the frames of a ``.pvd``/``.series`` collection."""

    def __init__(self, path: Path, kind: str) -> None:
        self.path = Path(path)
        self.source = str(path)
        if not self.path.is_file():
            raise FieldFileError("no such file", path)
        if kind == "pvd":
            self._frames = read_pvd(path)
        elif kind == "series":
            self._frames = read_series(path)
        else:
            self._frames = [(0.0, [self.path])]
        self.times = np.array([t for t, _ in self._frames], dtype=np.float64)
        self._lock = threading.Lock()
        self._points: np.ndarray | None = None
        self._first: dict | None = None

    def _load(self, i: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        parts = [read_vtk(f) for f in self._frames[i][1]]
        if len(parts) == 1:
            return parts[0]
        names = set(parts[0][1])
        for f, (_, arrays) in zip(self._frames[i][1], parts):
            if set(arrays) != names:
                raise FieldFileError(f"its arrays {sorted(arrays)} differ from the first part's {sorted(names)}", f)
        pts = np.concatenate([p for p, _ in parts])
        return pts, {n: np.concatenate([a[n] for _, a in parts]) for n in parts[0][1]}

    def points(self) -> np.ndarray:
        with self._lock:
            if self._points is None:
                self._points, self._first = self._load(0)
        return self._points

    def variables(self, i: int = 0) -> dict[str, int]:
        _, arrays = self._load(i) if i else (None, self._first_arrays())
        return {n: (1 if a.ndim == 1 else 3) for n, a in arrays.items()}

    def _first_arrays(self) -> dict:
        self.points()
        if self._first is not None:
            return self._first
        return self._load(0)[1]

    def read(self, i: int, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        ref = self.points()
        with self._lock:
            first, self._first = (self._first, None) if i == 0 else (None, self._first)
        if first is not None:
            arrays = first
        else:
            pts, arrays = self._load(i)
            if pts.shape != ref.shape or not np.array_equal(pts, ref):
                raise FieldFileError(
                    f"frame {i} (t={self.times[i]:g}) is on another mesh than frame 0 "
                    f"({len(pts)} points vs {len(ref)}); the mesh of a sequence must not change",
                    self.source,
                )
        if names is not None:
            missing = [n for n in names if n not in arrays]
            if missing:
                raise FieldFileError(f"frame {i} (t={self.times[i]:g}) has no {', '.join(missing)}", self.source)
            arrays = {n: arrays[n] for n in names}
        return arrays

    def where(self, i: int) -> str:
        return f"{', '.join(str(f) for f in self._frames[i][1])} (t={self.times[i]:g}) of {self.source}"
