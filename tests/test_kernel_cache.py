"""Where flowseq's compiled kernels live: one folder per version of the source, the cache built with the package.

A copy of the package in a temporary folder stands for an install: the
build's step (``python -m flowseq._precompile``) runs on it, and a later
``flowseq track`` with an empty ``NUMBA_CACHE_DIR`` must load, not compile.
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import flowseq
from flowseq._precompile import precompile
from flowseq.errors import FlowseqError
from flowseq.kernels import _cache
from flowseq.kernels import drag as kd

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "flowseq: compiling flowseq's kernels"


def _copy_package(dest: Path) -> Path:
    """flowseq's ``.py`` files (no caches) copied under ``dest``; the copy's package folder."""
    shutil.copytree(
        Path(flowseq.__file__).parent, dest / "flowseq", ignore=shutil.ignore_patterns("__pycache__", "_jitcache")
    )
    return dest / "flowseq"


def _env(pythonpath: Path, cache: Path) -> dict:
    env = dict(
        os.environ,
        PYTHONPATH=str(pythonpath),
        NUMBA_CACHE_DIR=str(cache),
        FLOWSEQ_SAMPLE_DIR=str(ROOT / "data_samples"),
    )
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


def test_the_digest_follows_the_contents_of_every_source_file_not_their_times(tmp_path):
    package = _copy_package(tmp_path)
    digest = _cache.source_digest.__wrapped__(package)
    assert digest == _cache.source_digest.__wrapped__(Path(flowseq.__file__).parent)
    for path in package.rglob("*.py"):
        os.utime(path, (1e9, 1e9))  # what an install does to mtimes
    assert _cache.source_digest.__wrapped__(package) == digest
    # a file without kernels counts too: its constants may be frozen into a kernel's code
    status = package / "status.py"
    status.write_text(status.read_text() + "\n# changed\n")
    changed = _cache.source_digest.__wrapped__(package)
    assert changed != digest
    (package / "extra.py").write_text("")
    assert _cache.source_digest.__wrapped__(package) not in (digest, changed)
    # no source to hash (a zip or sourceless install): flowseq's folders are not used
    assert _cache.source_digest.__wrapped__(tmp_path / "empty") == ""
    assert _cache.cache_roots(tmp_path / "empty") == []


def test_flowseq_kernels_are_cached_under_the_digest_and_other_code_is_not(tmp_path):
    assert Path(kd.gather_block._cache._cache_path) == _cache.cache_root() / "kernels"
    assert _cache.cache_root().name == _cache.source_digest()

    def outsider(x):
        return x + 1

    locator = _cache._locator_class().from_function(outsider, __file__)
    assert locator is None  # numba's own locators decide for code that is not flowseq's


def test_an_unwritable_cache_folder_falls_back_to_numbas_locators(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert _cache._prepared.__wrapped__(blocker / "flowseq" / "0123456789abcdef", tmp_path / "none") is False


def test_a_read_only_install_seeds_the_users_cache_and_an_unwritable_cache_dir_is_passed_over(tmp_path, monkeypatch):
    package = _copy_package(tmp_path / "site")
    digest = _cache.source_digest.__wrapped__(package)
    shipped = package / "_jitcache" / digest
    (shipped / "kernels").mkdir(parents=True)
    (shipped / _cache.MARKER).write_text("")
    (shipped / "kernels" / "k.nbi").write_bytes(b"entry")
    user = tmp_path / "user"
    writable = _cache._writable
    # a read-only site-packages (the tests may run as root, for whom no folder is read-only)
    monkeypatch.setattr(_cache, "_writable", lambda folder: package not in folder.parents and writable(folder))
    monkeypatch.setattr(_cache, "_user_cache_dir", lambda: user)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for numba_cache_dir in ("", str(blocker / "numba")):  # unset; set but impossible to create
        monkeypatch.setattr(numba.config, "CACHE_DIR", numba_cache_dir)
        root = _cache.cache_root(package)
        assert root is not None and root.parent.parent == user / "flowseq" and root.name == digest
        assert (root / "kernels" / "k.nbi").read_bytes() == b"entry"  # the build's cache, copied


def test_precompile_refuses_a_numba_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    with pytest.raises(FlowseqError, match=r"NUMBA_CACHE_DIR is set .*unset it and run python -m flowseq._precompile"):
        precompile()


def _uncompiled(pythonpath: Path, cache: Path) -> str:
    code = "from flowseq._firstrun import uncompiled; print(uncompiled(200, fluid=True))"
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=cache, env=_env(pythonpath, cache), capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_an_installed_cache_is_loaded_by_the_first_run_and_dropped_when_any_source_changes(tmp_path):
    install, cache, run = tmp_path / "site", tmp_path / "numba_cache", tmp_path / "run"
    package = _copy_package(install)
    cache.mkdir()
    run.mkdir()
    env = _env(install, cache)
    env.pop("NUMBA_CACHE_DIR")  # the build compiles into the package
    built = subprocess.run(
        [sys.executable, "-m", "flowseq._precompile"], cwd=run, env=env, capture_output=True, text=True, timeout=600
    )
    assert built.returncode == 0, built.stderr
    digest = _cache.source_digest.__wrapped__(package)
    assert (package / "_jitcache" / digest / _cache.MARKER).is_file()

    for path in package.rglob("*.py"):
        os.utime(path, (1e9, 1e9))
    first = subprocess.run(
        [sys.executable, "-m", "flowseq", "track", "-q", "--output-every", "100"],
        cwd=run,
        env=_env(install, cache),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert first.returncode == 0, first.stderr
    assert NOTICE not in first.stderr, first.stderr
    seeded = next((cache / "flowseq").iterdir()) / digest
    assert (seeded / _cache.MARKER).is_file()  # the shipped cache, copied into NUMBA_CACHE_DIR

    # a helper changed in one file: every cached kernel is dropped, not only that file's
    gather = package / "kernels" / "gather.py"
    gather.write_text(gather.read_text() + "\n# changed\n")
    assert _uncompiled(install, cache) == "['step', 'fluid']"
    assert not seeded.exists()  # the old version's folder is removed


def test_a_non_editable_install_carries_the_cache_of_its_own_sources():
    """The wheel's build step (setup.py) ran, on the sources the wheel installed (CI installs a wheel)."""
    # the installed wheel's record (not a checkout's flowseq.egg-info, which the build leaves beside the sources)
    wheels = [d for d in importlib.metadata.distributions(name="flowseq") if d.read_text("RECORD") is not None]
    files = wheels[0].files if wheels else []
    if not any(f.as_posix() == "flowseq/__init__.py" for f in files):
        pytest.skip("flowseq is not installed from a wheel (an editable install caches on first use)")
    dist = wheels[0]
    markers = [f for f in files if f.name == _cache.MARKER]
    assert markers, "the wheel carries no precompiled kernels (setup.py's build step failed: see the build log)"
    installed = Path(dist.locate_file("flowseq"))
    assert [m.parent.name for m in markers] == [_cache.source_digest.__wrapped__(installed)]
