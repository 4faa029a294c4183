"""Small CFD outputs written in the tests: OpenFOAM cases (polyMesh + fields, ASCII or binary) and VTK files.

Meshes are blocks of hexahedra (optionally mapped by an affine map, so that
their cell centres are known exactly: the map of the lattice's centres).
Fields are written by hand (ASCII, one value per line as OpenFOAM writes
them) or with foamlib's writer (binary).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HEADER = """FoamFile
{{
    version     2.0;
    format      {fmt};
    arch        "LSB;label=32;scalar=64";
    class       {cls};
    location    "{loc}";
    object      {obj};
}}

"""


def block_mesh(lo, hi, shape, affine=None):
    """``(points, faces, owner, neighbour, centres)`` of a block of ``nx*ny*nz`` hexahedra."""
    nx, ny, nz = shape
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    xs = [np.linspace(lo[a], hi[a], n + 1) for a, n in enumerate(shape)]

    def pid(i, j, k):
        return i + (nx + 1) * (j + (ny + 1) * k)

    def cid(i, j, k):
        return i + nx * (j + ny * k)

    X, Y, Z = np.meshgrid(*xs, indexing="ij")
    points = np.empty(((nx + 1) * (ny + 1) * (nz + 1), 3))
    for i in range(nx + 1):
        for j in range(ny + 1):
            for k in range(nz + 1):
                points[pid(i, j, k)] = (X[i, j, k], Y[i, j, k], Z[i, j, k])
    internal, boundary = [], []
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                c = cid(i, j, k)
                fx = [pid(i + 1, j, k), pid(i + 1, j + 1, k), pid(i + 1, j + 1, k + 1), pid(i + 1, j, k + 1)]
                fy = [pid(i, j + 1, k), pid(i, j + 1, k + 1), pid(i + 1, j + 1, k + 1), pid(i + 1, j + 1, k)]
                fz = [pid(i, j, k + 1), pid(i + 1, j, k + 1), pid(i + 1, j + 1, k + 1), pid(i, j + 1, k + 1)]
                for f, last, nb in (
                    (fx, i == nx - 1, cid(i + 1, j, k) if i < nx - 1 else -1),
                    (fy, j == ny - 1, cid(i, j + 1, k) if j < ny - 1 else -1),
                    (fz, k == nz - 1, cid(i, j, k + 1) if k < nz - 1 else -1),
                ):
                    (boundary if last else internal).append((c, nb, f))
                if i == 0:
                    boundary.append((c, -1, [pid(i, j, k), pid(i, j, k + 1), pid(i, j + 1, k + 1), pid(i, j + 1, k)]))
                if j == 0:
                    boundary.append((c, -1, [pid(i, j, k), pid(i + 1, j, k), pid(i + 1, j, k + 1), pid(i, j, k + 1)]))
                if k == 0:
                    boundary.append((c, -1, [pid(i, j, k), pid(i, j + 1, k), pid(i + 1, j + 1, k), pid(i + 1, j, k)]))
    internal.sort(key=lambda t: (t[0], t[1]))
    faces = [f for _, _, f in internal] + [f for _, _, f in boundary]
    owner = np.array([c for c, _, _ in internal] + [c for c, _, _ in boundary])
    neighbour = np.array([n for _, n, _ in internal])
    cx = [0.5 * (x[1:] + x[:-1]) for x in xs]
    centres = np.empty((nx * ny * nz, 3))
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                centres[cid(i, j, k)] = (cx[0][i], cx[1][j], cx[2][k])
    if affine is not None:
        a, b = affine
        points = points @ np.asarray(a).T + b
        centres = centres @ np.asarray(a).T + b
    return points, faces, owner, neighbour, centres, len(boundary)


def _list_ascii(values, fmt="{}"):
    return f"{len(values)}\n(\n" + "\n".join(fmt.format(v) for v in values) + "\n)\n"


def write_polymesh(root: Path, mesh, *, binary: bool = False) -> None:
    points, faces, owner, neighbour, _, nboundary = mesh
    d = Path(root) / "constant" / "polyMesh"
    d.mkdir(parents=True, exist_ok=True)
    fmt = "binary" if binary else "ascii"

    def write(name, cls, body: bytes):
        (d / name).write_bytes(HEADER.format(fmt=fmt, cls=cls, loc="constant/polyMesh", obj=name).encode() + body)

    if binary:
        write("points", "vectorField", f"{len(points)}\n(".encode() + points.astype("<f8").tobytes() + b")\n")
        offsets = np.concatenate([[0], np.cumsum([len(f) for f in faces])]).astype("<i4")
        labels = np.concatenate(faces).astype("<i4")
        write(
            "faces",
            "faceCompactList",
            f"{len(offsets)}\n(".encode()
            + offsets.tobytes()
            + f")\n\n{len(labels)}\n(".encode()
            + labels.tobytes()
            + b")\n",
        )
        write("owner", "labelList", f"{len(owner)}\n(".encode() + owner.astype("<i4").tobytes() + b")\n")
        write("neighbour", "labelList", f"{len(neighbour)}\n(".encode() + neighbour.astype("<i4").tobytes() + b")\n")
    else:
        write(
            "points",
            "vectorField",
            _list_ascii([f"({float(p[0])!r} {float(p[1])!r} {float(p[2])!r})" for p in points]).encode(),
        )
        write("faces", "faceList", _list_ascii([f"{len(f)}({' '.join(map(str, f))})" for f in faces]).encode())
        write("owner", "labelList", _list_ascii([int(c) for c in owner]).encode())
        write("neighbour", "labelList", _list_ascii([int(c) for c in neighbour]).encode())
    nint = len(neighbour)
    (d / "boundary").write_text(
        HEADER.format(fmt="ascii", cls="polyBoundaryMesh", loc="constant/polyMesh", obj="boundary")
        + f"1\n(\n    walls\n    {{\n        type wall;\n        nFaces {nboundary};\n        startFace {nint};\n    }}\n)\n"
    )


def write_field(path: Path, values, *, binary: bool = False, uniform=None) -> None:
    """A volScalarField or volVectorField (by the values' shape); ``uniform`` writes ``internalField uniform``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    v = None if values is None else np.asarray(values, dtype=np.float64)
    vector = (v is not None and v.ndim == 2) or (uniform is not None and np.ndim(uniform) == 1)
    cls = "volVectorField" if vector else "volScalarField"
    if binary:
        from foamlib import FoamFieldFile

        f = FoamFieldFile(path)
        with f:
            f.format = "binary"
            f.class_ = cls
            f.object_ = path.name
            f.dimensions = [0, 1, -1, 0, 0, 0, 0]
            f.internal_field = v
            f.boundary_field = {"walls": {"type": "zeroGradient"}}
        return
    head = HEADER.format(fmt="ascii", cls=cls, loc=path.parent.name, obj=path.name) + "dimensions [0 1 -1 0 0 0 0];\n\n"
    if uniform is not None:
        u = "(" + " ".join(repr(float(c)) for c in uniform) + ")" if vector else repr(float(uniform))
        body = f"internalField uniform {u};\n"
    elif vector:
        body = (
            "internalField nonuniform List<vector>\n"
            + _list_ascii([f"({float(a)!r} {float(b)!r} {float(c)!r})" for a, b, c in v])
            + ";\n"
        )
    else:
        body = "internalField nonuniform List<scalar>\n" + _list_ascii([repr(float(a)) for a in v]) + ";\n"
    path.write_text(head + body + "\nboundaryField\n{\n    walls\n    {\n        type zeroGradient;\n    }\n}\n")


def write_case(
    root: Path, mesh, fields_by_time: dict, *, binary: bool = False, mesh_binary: bool | None = None
) -> Path:
    """A case: ``system/controlDict``, the polyMesh, and ``{time_name: {name: values}}``."""
    root = Path(root)
    (root / "system").mkdir(parents=True, exist_ok=True)
    (root / "system" / "controlDict").write_text(
        HEADER.format(fmt="ascii", cls="dictionary", loc="system", obj="controlDict") + "application icoFoam;\n"
    )
    write_polymesh(root, mesh, binary=binary if mesh_binary is None else mesh_binary)
    for tname, fields in fields_by_time.items():
        for name, values in fields.items():
            if isinstance(values, tuple) and values[0] == "uniform":
                write_field(root / tname / name, None, uniform=values[1])
            else:
                write_field(root / tname / name, values, binary=binary)
    return root


def linear_u(p, t=0.0):
    """A velocity field linear in x, y, z (and in t)."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack(
        [1.0 + 2.0 * p[:, 0] - p[:, 1] + 0.5 * p[:, 2] + t, 0.3 * p[:, 0] + p[:, 2] - 2 * t, -p[:, 1] + 4.0], axis=1
    )


def linear_p(p, t=0.0):
    p = np.asarray(p, dtype=np.float64)
    return 3.0 * p[:, 0] - 2.0 * p[:, 1] + p[:, 2] + 10.0 * t
