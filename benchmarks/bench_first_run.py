"""First run vs cached run of ``flowseq track`` (the bundled sample), installed as the README says, and from the checkout.

Two ways to get flowseq, each run twice in a fresh folder with the same,
initially empty, ``NUMBA_CACHE_DIR``; the first run of a pair is a new
user's first run, the second a cached one:

- **installed**: ``pip install ".[plot]"`` into a new virtual environment
  (the README's first command; the build compiles the sample's kernels
  into the wheel, ``flowseq._precompile``), then ``flowseq track``;
- **checkout**: ``python -m flowseq track`` from this checkout
  (``PYTHONPATH``), which has no build step: its first run compiles.

Prints both wall times and their ratio for each (target: first <= 2x
cached, cached <= 3 s on the 2-core development machine), the install's
wall time, and the compile notice when there is one.

    python benchmarks/bench_first_run.py [--repeat K] [--checkout-only]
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


def run_once(cmd: list[str], cache: Path, folder: Path, pythonpath: str | None) -> tuple[float, str]:
    """Wall time of one ``flowseq track -q`` in ``folder`` with the numba cache ``cache``, and its stderr."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("PYTHONPATH", None)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    clock = time.perf_counter()
    done = subprocess.run([*cmd, "track", "-q"], cwd=folder, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - clock
    if done.returncode != 0:
        raise SystemExit(f"flowseq track failed:\n{done.stderr}")
    return seconds, done.stderr


def pair(label: str, cmd: list[str], tmp: Path, pythonpath: str | None = None) -> None:
    cache, folder = tmp / f"numba_cache_{label}", tmp / f"run_{label}"
    cache.mkdir()
    folder.mkdir()
    first, err = run_once(cmd, cache, folder, pythonpath)
    cached, _ = run_once(cmd, cache, folder, pythonpath)
    notice = next((line for line in err.splitlines() if "compiling" in line), "(no compile notice)")
    print(
        f"    {label:9s} first run {first:4.1f} s; cached run {cached:4.1f} s; ratio {first / cached:.2f}  [{notice}]"
    )


def install(tmp: Path) -> Path:
    """A new virtual environment with ``ROOT[plot]`` installed (build isolation, as a user's pip does); its python."""
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    clock = time.perf_counter()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    subprocess.run([str(python), "-m", "pip", "install", "-q", f"{ROOT}[plot]"], check=True, env=env, cwd=tmp)
    print(f"    install   pip install '.[plot]' into a new venv: {time.perf_counter() - clock:.0f} s")
    return python


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="pairs of runs (each with a new empty cache)")
    parser.add_argument("--checkout-only", action="store_true", help="skip the install (no network needed)")
    opts = parser.parse_args()
    with tempfile.TemporaryDirectory() as top:
        python = None if opts.checkout_only else install(Path(top))
        for k in range(opts.repeat):
            print(f"[{k}]")
            with tempfile.TemporaryDirectory() as tmp:
                if python is not None:
                    pair("installed", [str(python.parent / "flowseq")], Path(tmp))
                pair("checkout", [sys.executable, "-m", "flowseq"], Path(tmp), str(ROOT))


if __name__ == "__main__":
    main()
