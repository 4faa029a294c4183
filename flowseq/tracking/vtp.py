"""ParaView particle files: one XML PolyData file (``.vtp``) per recorded step and a ``.pvd`` collection of their times.

:func:`flowseq.track` writes them with ``vtk=FOLDER`` (``flowseq track
--vtk``), beside or instead of the trajectory NetCDF file
(:mod:`flowseq.tracking.outputs`).  Written with the standard library's
XML writer, no VTK install needed; each file goes through
:func:`~flowseq.io._atomic.atomic_output`.
"""

from __future__ import annotations

import base64
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OutputExistsError
from ..io._atomic import atomic_output

__all__ = ["VTKSeriesWriter"]


def _b64_block(arr: np.ndarray) -> str:
    """VTK XML inline binary: base64 of a UInt32 byte count followed by the raw little-endian bytes."""
    raw = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    return base64.b64encode(np.uint32(len(raw)).astype("<u4").tobytes() + raw).decode("ascii")


def _ascii_block(arr: np.ndarray) -> str:
    flat = np.ascontiguousarray(arr).ravel()
    fmt = "%d" if flat.dtype.kind in "iu" else "%.17g"
    return " ".join(np.char.mod(fmt, flat).tolist())


_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32"}


class VTKSeriesWriter:
    """Write particle states as ParaView-readable XML PolyData (``.vtp``) files plus a ``.pvd`` collection.

    Parameters
    ----------
    folder : path
        Created if missing.  Files are ``<prefix>_000000.vtp``, ... and
        ``<prefix>.pvd`` (the collection, with the time of each file).
    prefix : str
    binary : bool
        Inline base64 binary data (default) or ASCII.
    force : bool
        Overwrite files of an earlier run with the same prefix; without it,
        any existing ``<prefix>.pvd`` or ``<prefix>_*.vtp`` is refused.

    Notes
    -----
    Each file (and the rewritten ``.pvd`` after each step) goes through
    :func:`~flowseq.io._atomic.atomic_output`, so an interrupted run leaves
    complete files and a ``.pvd`` that lists exactly them.  Point data:
    ``velocity`` (3), ``speed``, ``radius`` and ``id``.
    """

    def __init__(
        self, folder: str | os.PathLike, *, prefix: str = "particles", binary: bool = True, force: bool = False
    ):
        self.folder = Path(folder)
        self.prefix = prefix
        self.binary = binary
        self.force = force
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputExistsError(f"VTK output {self.folder} exists and is not a folder")
        if self.folder.is_dir() and not force:
            n_old = len(list(self.folder.glob(f"{prefix}_*.vtp")))
            has_pvd = (self.folder / f"{prefix}.pvd").exists()
            if n_old or has_pvd:
                what = f"{n_old} {prefix}_*.vtp file(s)" + (f" and {prefix}.pvd" if has_pvd else "")
                raise OutputExistsError(
                    f"{self.folder} already holds the VTK output of an earlier run ({what}); "
                    "choose another folder or pass force=True (or --force)"
                )
        if not self.folder.parent.exists():
            raise OutputExistsError(
                f"cannot write VTK files into {self.folder}: folder {self.folder.parent} does not exist"
            )
        self.folder.mkdir(exist_ok=True)
        self.entries: list[tuple[float, str]] = []

    @property
    def pvd_path(self) -> Path:
        return self.folder / f"{self.prefix}.pvd"

    def _array(self, parent: ET.Element, name: str | None, arr: np.ndarray, ncomp: int = 1) -> None:
        el = ET.SubElement(parent, "DataArray", type=_VTK_TYPES[arr.dtype])
        if name:
            el.set("Name", name)
        if ncomp != 1:
            el.set("NumberOfComponents", str(ncomp))
        el.set("format", "binary" if self.binary else "ascii")
        el.text = _b64_block(arr) if self.binary else _ascii_block(arr)

    def write(
        self, time: float, positions: ArrayLike, velocities: ArrayLike, radii: ArrayLike, ids: ArrayLike | None = None
    ) -> Path:
        """Write one output step; returns the ``.vtp`` path."""
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        vel = np.ascontiguousarray(velocities, dtype=np.float64)
        n = pos.shape[0]
        rad = np.ascontiguousarray(np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,)))
        pid = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        root = ET.Element("VTKFile", type="PolyData", version="0.1", byte_order="LittleEndian")
        poly = ET.SubElement(root, "PolyData")
        piece = ET.SubElement(
            poly,
            "Piece",
            NumberOfPoints=str(n),
            NumberOfVerts=str(n),
            NumberOfLines="0",
            NumberOfStrips="0",
            NumberOfPolys="0",
        )
        pdata = ET.SubElement(piece, "PointData", Vectors="velocity", Scalars="radius")
        self._array(pdata, "velocity", vel, 3)
        self._array(pdata, "speed", np.sqrt(np.einsum("ij,ij->i", vel, vel)))
        self._array(pdata, "radius", rad)
        self._array(pdata, "id", pid)
        points = ET.SubElement(piece, "Points")
        self._array(points, "Points", pos, 3)
        verts = ET.SubElement(piece, "Verts")
        self._array(verts, "connectivity", np.arange(n, dtype=np.int64))
        self._array(verts, "offsets", np.arange(1, n + 1, dtype=np.int64))
        name = f"{self.prefix}_{len(self.entries):06d}.vtp"
        target = self.folder / name
        with atomic_output(target, force=True) as tmp:
            ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
        self.entries.append((float(time), name))
        self._write_pvd()
        return target

    def _write_pvd(self) -> None:
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.entries:
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="0", file=name)
        with atomic_output(self.pvd_path, force=True) as tmp:
            ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
