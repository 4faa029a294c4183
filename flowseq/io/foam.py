"""OpenFOAM case directories: time directories as frames, the mesh's cell centres as the points.

A case is a directory holding ``system/controlDict``.  Its frames are its
time directories (names that are numbers); its points are the cell centres
of ``constant/polyMesh`` (a static mesh), computed as OpenFOAM computes them
(face centres and areas from triangles about each face's mean point, cell
centres as the volume-weighted centroids of the face pyramids), or read
from a ``C`` field where the case has no ``polyMesh``.  Volume fields
(``volScalarField``, ``volVectorField``) are read by name with
`foamlib <https://github.com/gerlero/foamlib>`_, ASCII or binary, a
``uniform`` value broadcast to every cell; tensors and surface fields are
left out.

A decomposed case (``processor0``, ``processor1``, ... and no time
directory but ``0`` in the case itself) is read part by part and the parts
joined: the points are scattered anyway, so it need not be reconstructed.
A case with reconstructed times is read from those.
"""

from __future__ import annotations

import gzip
import re
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import FieldFileError
from .cfd import ScatteredFrames, flowseq_name

__all__ = ["FoamFrames", "CONTROL_DICT", "is_case", "time_directories", "cell_centres"]

#: the file that marks a case directory
CONTROL_DICT = "system/controlDict"
#: field classes read (number of components)
FIELD_CLASSES = {"volScalarField": 1, "volVectorField": 3}
#: fields of a case that are the mesh, not the flow
MESH_FIELDS = frozenset({"C", "Cx", "Cy", "Cz", "V"})

_CLASS = re.compile(rb"\bclass\s+([A-Za-z0-9_<>:]+)\s*;")
_PROCESSOR = re.compile(r"processor(\d+)$")


def _foamlib():
    try:
        import foamlib
    except ImportError:  # pragma: no cover - the cfd extra is missing
        raise FieldFileError(
            "reading OpenFOAM cases needs foamlib: pip install 'flowseq[cfd]' (or pip install foamlib)"
        ) from None
    return foamlib


def is_case(path: str | Path) -> bool:
    """Whether ``path`` is an OpenFOAM case directory (it holds ``system/controlDict``)."""
    return (Path(path) / CONTROL_DICT).is_file()


def time_directories(root: Path) -> list[tuple[float, str]]:
    """``(time, name)`` of the time directories of ``root``, by increasing time."""
    out = []
    for p in root.iterdir():
        if not p.is_dir():
            continue
        try:
            t = float(p.name)
        except ValueError:
            continue
        if np.isfinite(t):
            out.append((t, p.name))
    return sorted(out)


def _field_class(path: Path) -> str | None:
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    m = _CLASS.search(head)
    return m.group(1).decode() if m else None


def _read_list(path: Path):
    try:
        return _foamlib().FoamFile(path)[None]
    except FileNotFoundError:
        raise FieldFileError("no such mesh file", path) from None
    except Exception as exc:
        raise FieldFileError(f"cannot read the OpenFOAM mesh file: {exc}", path) from None


def _faces(raw) -> tuple[np.ndarray, np.ndarray]:
    """``(offsets, labels)`` of a ``faceList`` (ASCII: a list of arrays) or ``faceCompactList``."""
    if isinstance(raw, tuple) and len(raw) == 2:
        return np.asarray(raw[0], dtype=np.int64), np.asarray(raw[1], dtype=np.int64)
    arr = np.asarray(raw) if not isinstance(raw, list) else None
    if arr is not None and arr.ndim == 2:  # every face with the same number of points
        n, k = arr.shape
        return np.arange(0, n * k + 1, k, dtype=np.int64), arr.astype(np.int64).ravel()
    sizes = np.fromiter((len(f) for f in raw), dtype=np.int64, count=len(raw))
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    return offsets, np.concatenate([np.asarray(f, dtype=np.int64) for f in raw])


def cell_centres(
    points: np.ndarray, offsets: np.ndarray, labels: np.ndarray, owner: np.ndarray, neighbour: np.ndarray
) -> np.ndarray:
    """Cell centres of a polyMesh, as OpenFOAM's ``primitiveMesh`` computes them.

    Each face is split into triangles about its mean point: the face centre is
    their area-weighted centroid, the area vector their sum.  Each cell is
    split into pyramids (a face and an estimated centre, the mean of its face
    centres): the cell centre is their volume-weighted centroid.
    """
    offsets, labels = np.asarray(offsets, dtype=np.int64), np.asarray(labels, dtype=np.int64)
    owner, neighbour = np.asarray(owner, dtype=np.int64), np.asarray(neighbour, dtype=np.int64)
    sizes = np.diff(offsets)
    start = offsets[:-1]
    p = points[labels]
    pavg = np.add.reduceat(p, start, axis=0) / sizes[:, None]
    nxt = np.arange(1, len(labels) + 1)
    nxt[offsets[1:] - 1] = start
    pn = p[nxt]
    pa = np.repeat(pavg, sizes, axis=0)
    n = np.cross(pn - p, pa - p)
    a = np.sqrt(np.einsum("ij,ij->i", n, n))
    area = np.add.reduceat(a, start)
    fc = np.add.reduceat(a[:, None] * (p + pn + pa), start, axis=0) / (3.0 * np.where(area > 0, area, 1.0))[:, None]
    fc[area <= 0] = pavg[area <= 0]
    fa = 0.5 * np.add.reduceat(n, start, axis=0)
    nint = len(neighbour)
    ncells = int(max(owner.max(initial=-1), neighbour.max(initial=-1))) + 1
    cells = np.concatenate([owner, neighbour])
    face_of = np.concatenate([np.arange(len(owner)), np.arange(nint)])
    nfaces = np.bincount(cells, minlength=ncells)
    cest = np.stack([np.bincount(cells, fc[face_of, k], ncells) for k in range(3)], axis=1) / nfaces[:, None]
    sign = np.concatenate([np.ones(len(owner)), -np.ones(nint)])
    vol3 = sign * np.einsum("ij,ij->i", fa[face_of], fc[face_of] - cest[cells])
    pc = 0.75 * fc[face_of] + 0.25 * cest[cells]
    vsum = np.bincount(cells, vol3, ncells)
    centre = np.stack([np.bincount(cells, vol3 * pc[:, k], ncells) for k in range(3)], axis=1)
    good = np.abs(vsum) > 1e-300
    centre[good] /= vsum[good, None]
    centre[~good] = cest[~good]
    return centre


class _Part:
    """One mesh of a case: the case itself, or one ``processorN`` directory."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._centres: np.ndarray | None = None

    def centres(self, time_names: Sequence[str]) -> np.ndarray:
        if self._centres is None:
            mesh = self.root / "constant" / "polyMesh"
            if (mesh / "owner").exists() or (mesh / "owner.gz").exists():
                self._centres = self._from_mesh(mesh)
            else:
                self._centres = self._from_c_field(mesh, time_names)
        return self._centres

    @staticmethod
    def _from_mesh(mesh: Path) -> np.ndarray:
        def f(name):
            p = mesh / name
            return p if p.exists() or not (mesh / (name + ".gz")).exists() else mesh / (name + ".gz")

        points = np.asarray(_read_list(f("points")), dtype=np.float64).reshape(-1, 3)
        offsets, labels = _faces(_read_list(f("faces")))
        owner = np.asarray(_read_list(f("owner")), dtype=np.int64).ravel()
        neighbour = np.asarray(_read_list(f("neighbour")), dtype=np.int64).ravel()
        if len(owner) != len(offsets) - 1 or len(neighbour) > len(owner):
            raise FieldFileError(
                f"the mesh has {len(offsets) - 1} faces, {len(owner)} owners and {len(neighbour)} neighbours", mesh
            )
        return cell_centres(points, offsets, labels, owner, neighbour)

    def _from_c_field(self, mesh: Path, time_names: Sequence[str]) -> np.ndarray:
        for d in ["constant", *time_names]:
            c = self.root / d / "C"
            if c.is_file():
                return np.asarray(_foamlib().FoamFieldFile(c).internal_field, dtype=np.float64).reshape(-1, 3)
        raise FieldFileError(
            "the case has no constant/polyMesh (points, faces, owner, neighbour) and no C field; "
            "run blockMesh, or postProcess -func writeCellCentres",
            self.root,
        )


class FoamFrames(ScatteredFrames):
    """The time directories of an OpenFOAM case (see the module docstring)."""

    def __init__(self, case: Path) -> None:
        self.case = Path(case)
        self.source = str(case)
        if not is_case(self.case):
            raise FieldFileError(f"not an OpenFOAM case: there is no {CONTROL_DICT}", case)
        times = time_directories(self.case)
        procs = sorted(
            (int(m.group(1)), p)
            for p in self.case.iterdir()
            if p.is_dir() and (m := _PROCESSOR.match(p.name)) is not None
        )
        self.decomposed = bool(procs) and all(t == 0.0 for t, _ in times)
        roots = [p for _, p in procs] if self.decomposed else [self.case]
        self.parts = [_Part(r) for r in roots]
        if self.decomposed:
            times = time_directories(roots[0])
        if not times:
            raise FieldFileError("the case has no time directory (0, 0.1, ...)", case)
        self.times = np.array([t for t, _ in times], dtype=np.float64)
        self.names = [n for _, n in times]
        self._lock = threading.Lock()
        self._points: np.ndarray | None = None
        self._sizes: list[int] = []

    def describe(self) -> str:
        how = f", decomposed in {len(self.parts)} processor directories" if self.decomposed else ""
        return f"OpenFOAM case, {len(self.times)} time directories, {len(self.points())} cells{how}"

    def points(self) -> np.ndarray:
        with self._lock:
            if self._points is None:
                parts = [part.centres(self.names) for part in self.parts]
                self._sizes = [len(c) for c in parts]
                self._points = np.concatenate(parts) if len(parts) > 1 else parts[0]
        return self._points

    def _files(self, i: int) -> dict[str, tuple[str, int]]:
        """Raw field name -> (file name, components) in time directory ``i`` of the first part."""
        d = self.parts[0].root / self.names[i]
        out = {}
        for p in sorted(d.iterdir()) if d.is_dir() else ():
            name = p.name[:-3] if p.name.endswith(".gz") else p.name
            if not p.is_file() or name in MESH_FIELDS or name.startswith("."):
                continue
            k = FIELD_CLASSES.get(_field_class(p) or "")
            if k is not None:
                out[name] = (p.name, k)
        return out

    def variables(self, i: int = 0) -> dict[str, int]:
        return {flowseq_name(raw): k for raw, (_, k) in self._files(i).items()}

    def read(self, i: int, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        files = self._files(i)
        if not files:
            raise FieldFileError(f"time directory {self.names[i]} holds no volScalarField or volVectorField", self.case)
        self.points()  # the part sizes
        out = {}
        for raw, (fname, k) in files.items():
            name = flowseq_name(raw)
            if names is not None and name not in names:
                continue
            chunks = [
                self._read_values(part.root / self.names[i] / fname, k, n) for part, n in zip(self.parts, self._sizes)
            ]
            out[name] = np.concatenate(chunks) if len(chunks) > 1 else chunks[0]
        if names is not None:
            missing = [n for n in names if n not in out]
            if missing:
                raise FieldFileError(f"time directory {self.names[i]} has no {', '.join(missing)}", self.case)
        return out

    @staticmethod
    def _read_values(path: Path, k: int, ncells: int) -> np.ndarray:
        try:
            raw = _foamlib().FoamFieldFile(path).internal_field
        except FileNotFoundError:
            raise FieldFileError("no such field file (each processor directory must hold every field)", path) from None
        except Exception as exc:
            raise FieldFileError(f"cannot read the OpenFOAM field: {exc}", path) from None
        v = np.asarray(raw, dtype=np.float64)
        if v.size == k:  # uniform
            v = np.broadcast_to(v.reshape(1, k) if k > 1 else v.reshape(1), (ncells, k) if k > 1 else (ncells,))
            return np.array(v)
        v = v.reshape(-1, k) if k > 1 else v.reshape(-1)
        if len(v) != ncells:
            raise FieldFileError(f"the field has {len(v)} values, the mesh {ncells} cells", path)
        return v
