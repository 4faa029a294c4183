"""Compile, at build time, the kernels a new user's first commands call, into the cache shipped with flowseq.

``setup.py`` runs ``python -m flowseq._precompile SAMPLE_DIR`` on the built
package (``build/lib``), so that the wheel carries the compiled kernels in
``flowseq/_jitcache/<digest>`` (:mod:`flowseq.kernels._cache`) and the first
``flowseq track`` after ``pip install .`` loads them instead of compiling for
about 6 s.  What it compiles is :data:`JOBS`: the bundled sample run
(``flowseq track`` with no arguments: serial kernels, float32 transient
field) and one ``DragForce.compute`` on it.  Anything else compiles on its
first call, as before, and is cached beside.

numba's cache entries are tied to the CPU and to numba's version: a wheel
built on another machine, or installed beside another numba, is ignored
entry by entry and the kernels compile on first use.  The build never fails
because of this step: ``setup.py`` warns and goes on.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["JOBS", "precompile", "main"]

#: what the build compiles (names for the log)
JOBS = ("the bundled sample run (flowseq track)", "DragForce.compute on the sample")


def precompile(sample: str | os.PathLike | None = None) -> Path:
    """Run :data:`JOBS` briefly, so that numba compiles and caches their kernels; the cache folder."""
    import numba

    from .errors import FlowseqError
    from .kernels._cache import MARKER, SHIPPED, cache_root, source_digest

    if numba.config.CACHE_DIR:  # numba chose each kernel's folder when flowseq was imported
        raise FlowseqError(
            f"NUMBA_CACHE_DIR is set ({numba.config.CACHE_DIR}): the kernels would be cached there, not in {SHIPPED}; "
            "unset it and run python -m flowseq._precompile again"
        )
    if sample is not None:
        os.environ["FLOWSEQ_SAMPLE_DIR"] = str(sample)
    from .regions import Block
    from .tracking.demo import SAMPLE_DEFAULTS, run_sample, sample_drag
    from .tracking.seed import seed_particles

    with tempfile.TemporaryDirectory() as tmp:
        run_sample(tmp, progress=False, plot=False, t_end=2 * SAMPLE_DEFAULTS["dt"])
    drag = sample_drag()
    pos, _, rad = seed_particles(Block(*SAMPLE_DEFAULTS["seed_block"]), 8, SAMPLE_DEFAULTS["radius"], seed=0)
    drag.compute(pos, 0.0 * pos, rad, time=0.0)
    root = cache_root()
    if root is None or root.parent != SHIPPED:
        raise FlowseqError(f"the kernels were not cached in {SHIPPED} (the package folder is not writable)")
    (root / MARKER).write_text(
        f"numba {numba.__version__}, python {sys.version.split()[0]}, digest {source_digest()}\n"
    )
    return root


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    clock = time.perf_counter()
    root = precompile(args[0] if args else None)
    size = sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
    print(
        f"flowseq: compiled {', '.join(JOBS)} into {root} ({size / 1e6:.1f} MB) in {time.perf_counter() - clock:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
