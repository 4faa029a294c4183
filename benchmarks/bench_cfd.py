"""Benchmark: an OpenFOAM case of about 10^5 cells and 20 frames, mapped onto a grid.

In one process, on a synthetic case (a block of hexahedra whose inner nodes
are moved at random, so that the cell centres are scattered; binary
``U`` and ``p`` in 20 time directories, plus one ASCII frame):

* building the mapping once (cell centres from the polyMesh, Delaunay
  triangulation, point location), against reading one frame; the grid has
  about as many cells as the mesh, inside it;
* per frame: mapping its values onto the grid (one sparse product per
  variable, :func:`flowseq.kernels.sparse.csr_apply`) against reading them
  (target: mapping <= 0.5 x reading), and against scipy's product with the
  same matrix (the mapping before that kernel), in the same rounds;
* reading speed of the field files (foamlib) against a plain parse of the
  same bytes (``np.frombuffer`` for binary, ``np.fromstring`` for ASCII).

Run::

    python benchmarks/bench_cfd.py [--cells 46]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's flowseq and the tests' case writer
from cfd_cases import block_mesh, linear_p, linear_u, write_case, write_field  # noqa: E402

NFRAMES = 20
#: passes over the frames (each frame's read, mapping and scipy product, interleaved)
ROUNDS = 3


def best(fn, repeat=3):
    out, t = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def make_case(root: Path, n: int) -> Path:
    rng = np.random.default_rng(0)
    pts, faces, owner, neighbour, _, nb = block_mesh([0, 0, 0], [1, 1, 1], (n, n, n))
    h = 1.0 / n
    inner = np.all((pts > 1e-9) & (pts < 1 - 1e-9), axis=1)
    pts[inner] += rng.uniform(-0.2 * h, 0.2 * h, (inner.sum(), 3))
    mesh = (pts, faces, owner, neighbour, None, nb)
    write_case(root, mesh, {}, binary=True)
    from flowseq.io.foam import FoamFrames

    (root / "0").mkdir()
    c = FoamFrames(root).points()
    for k in range(1, NFRAMES + 1):
        t = 0.05 * k
        write_field(root / f"{t:g}" / "U", linear_u(c, t), binary=True)
        write_field(root / f"{t:g}" / "p", linear_p(c, t), binary=True)
    write_field(root / "ascii" / "U", linear_u(c, 0.0))
    return root


def plain_binary(path: Path, n: int, k: int) -> np.ndarray:
    raw = path.read_bytes()
    start = raw.index(b"(", raw.index(b"internalField")) + 1
    return np.frombuffer(raw, dtype="<f8", count=n * k, offset=start).reshape(n, k)


def plain_ascii(path: Path) -> np.ndarray:
    text = path.read_text()
    body = text[text.index("(", text.index("internalField")) + 1 : text.index(")\n;")]
    return np.fromstring(body.replace("(", " ").replace(")", " "), sep=" ").reshape(-1, 3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=46, help="cells per axis (46: 97,336 cells)")
    args = ap.parse_args()
    import flowseq
    from flowseq.io.foam import FoamFrames, _foamlib
    from flowseq.io.scatter import PointMap

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        case = make_case(Path(tmp) / "case", args.cells)
        print(f"case: {args.cells**3} cells, {NFRAMES} frames (written in {time.perf_counter() - t0:.1f} s)")
        print(f"grid: {args.cells - 1}^3 cells")
        m = args.cells - 1  # a grid of about as many cells as the mesh, inside it
        grid = flowseq.Grid([0.02] * 3, [0.98] * 3, (m, m, m))

        frames = FoamFrames(case)
        t_centres, pts = best(lambda: FoamFrames(case).points(), repeat=1)
        t_map, pmap = best(lambda: PointMap(pts, grid), repeat=1)
        n_pts = len(pts)
        read_times, map_times, scipy_times = [], [], []
        for _ in range(ROUNDS):
            for i in range(1, NFRAMES + 1):
                # each product right after its frame's read, as a sequence does: the values fresh,
                # the matrix pushed out of the caches by the read
                t_read, values = best(lambda i=i: frames.read(i), repeat=1)
                t_apply, _ = best(lambda values=values: {n: pmap.apply(v) for n, v in values.items()}, repeat=1)
                values = frames.read(i)
                t_scipy, _ = best(
                    lambda values=values: {n: pmap.matrix @ v.reshape(n_pts, -1) for n, v in values.items()}, repeat=1
                )
                read_times.append(t_read)
                map_times.append(t_apply)
                scipy_times.append(t_scipy)
        read, mapped = float(np.median(read_times)), float(np.median(map_times))
        print(
            f"mapping built once: cell centres {t_centres:.2f} s + triangulation/location {t_map:.2f} s "
            f"= {(t_centres + t_map) / read:.0f} x reading one frame"
        )
        print(
            f"per frame (median of {ROUNDS} x {NFRAMES}): read U and p {read * 1e3:.1f} ms, map {mapped * 1e3:.1f} ms: "
            f"map / read = {mapped / read:.2f} (target <= 0.5)"
        )
        ratio = np.median(np.array(map_times) / np.array(scipy_times))
        print(
            f"  the product alone, scipy's (the mapping before flowseq's kernel) {np.median(scipy_times) * 1e3:.1f} ms: "
            f"map / scipy = {ratio:.2f} (median of the frames' ratios)"
        )

        seq = flowseq.open_sequence(case, grid=grid, prefetch=False)
        seq.frame(0)  # builds the mapping
        t_seq, _ = best(lambda: [seq.frame(i) for i in range(1, len(seq))], repeat=1)
        print(f"FlowSequence frames 1..{len(seq) - 1}: {t_seq / (len(seq) - 1) * 1e3:.1f} ms a frame")

        ub = case / "1" / "U"
        n = len(pts)
        t_lib, a = best(lambda: np.asarray(_foamlib().FoamFieldFile(ub).internal_field))
        t_plain, b = best(lambda: plain_binary(ub, n, 3))
        assert np.array_equal(a, b)
        print(
            f"binary U ({ub.stat().st_size / 1e6:.1f} MB): foamlib {t_lib * 1e3:.1f} ms, np.frombuffer "
            f"{t_plain * 1e3:.1f} ms: ratio {t_lib / t_plain:.1f}"
        )
        ua = case / "ascii" / "U"
        t_lib, a = best(lambda: np.asarray(_foamlib().FoamFieldFile(ua).internal_field))
        t_plain, b = best(lambda: plain_ascii(ua))
        assert np.allclose(a, b)
        print(
            f"ASCII U ({ua.stat().st_size / 1e6:.1f} MB): foamlib {t_lib * 1e3:.1f} ms, np.fromstring "
            f"{t_plain * 1e3:.1f} ms: ratio {t_lib / t_plain:.2f}"
        )
        t_apply, _ = best(lambda: pmap.apply(a))
        print(f"ASCII frame: map U {t_apply * 1e3:.1f} ms / read U {t_lib * 1e3:.1f} ms = {t_apply / t_lib:.3f}")


if __name__ == "__main__":
    main()
