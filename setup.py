"""Build hook: the wheel carries the compiled kernels of a new user's first run (``flowseq._precompile``).

Everything else about the package is in ``pyproject.toml``.  After the usual
``build_py`` (which copies flowseq into ``build/lib``), the built copy runs
``python -m flowseq._precompile`` so that numba caches the bundled sample's
kernels inside it (``flowseq/_jitcache``).  Skipped for editable installs
(the checkout caches on first use) and when ``FLOWSEQ_NO_PRECOMPILE=1``;
if it fails, the build warns and goes on: the kernels then compile on first use.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class BuildWithKernels(build_py):
    def run(self) -> None:
        super().run()
        cache = Path(self.build_lib) / "flowseq" / "_jitcache"
        # a cache left in build/lib by an earlier build: never shipped again, whatever this build does
        shutil.rmtree(cache, ignore_errors=True)
        if getattr(self, "editable_mode", False) or os.environ.get("FLOWSEQ_NO_PRECOMPILE", "") not in ("", "0"):
            return
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        env["PYTHONDONTWRITEBYTECODE"] = "1"  # the wheel carries the kernels, not this Python's bytecode
        env["PYTHONPATH"] = os.pathsep.join([str(Path(self.build_lib).resolve()), env.get("PYTHONPATH", "")])
        cmd = [sys.executable, "-m", "flowseq._precompile", str(HERE / "data_samples")]
        try:
            done = subprocess.run(
                cmd, env=env, cwd=self.build_lib, capture_output=True, text=True, errors="replace", timeout=300
            )
            failed = None if done.returncode == 0 else (done.stderr.strip().splitlines() or ["no output"])[-1]
        except (OSError, subprocess.SubprocessError) as exc:
            failed = str(exc)
        if failed is not None:  # ship no half-made cache
            shutil.rmtree(cache, ignore_errors=True)
            self.warn(f"flowseq: kernels not precompiled ({failed}); they compile on first use")
        else:
            self.announce(done.stdout.strip(), level=2)


setup(cmdclass={"build_py": BuildWithKernels})
