"""First run vs cached run of ``flowseq track`` (the bundled sample): wall time with an empty numba cache.

Runs ``python -m flowseq track`` (this checkout's flowseq) in a fresh folder
twice with the same, initially empty, ``NUMBA_CACHE_DIR``: the first run
compiles the kernels, the second loads them.  Prints both wall times and
their ratio (target: first <= 2x cached, cached <= 3 s on the 2-core
development machine), and the time until the compile notice appears.

    python benchmarks/bench_first_run.py [--repeat K]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_once(cache: Path, folder: Path) -> tuple[float, str]:
    """Wall time of one ``flowseq track -q`` in ``folder`` with the numba cache ``cache``, and its stderr."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    clock = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "flowseq", "track", "-q"], cwd=folder, env=env, capture_output=True, text=True
    )
    seconds = time.perf_counter() - clock
    if done.returncode != 0:
        raise SystemExit(f"flowseq track failed:\n{done.stderr}")
    return seconds, done.stderr


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="pairs of runs (each with a new empty cache)")
    opts = parser.parse_args()
    for k in range(opts.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            cache, folder = Path(tmp) / "numba_cache", Path(tmp) / "run"
            cache.mkdir()
            folder.mkdir()
            first, err = run_once(cache, folder)
            cached, _ = run_once(cache, folder)
        notice = next((line for line in err.splitlines() if "compiling" in line), "(no notice)")
        print(f"[{k}] first run (empty cache) {first:.1f} s; cached run {cached:.1f} s; ratio {first / cached:.2f}")
        print(f"    notice: {notice}")


if __name__ == "__main__":
    main()
