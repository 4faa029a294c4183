"""Where numba keeps flowseq's compiled kernels: one folder per version of flowseq's source.

numba's own cache keys each function by its own file.  Two faults follow for
a package of kernels that call each other across files:

- **stale code.**  A kernel whose file did not change keeps the machine code of
  a helper from another file that did (after an upgrade, or an edit in a
  checkout), because numba inlines the helper and never looks at it again;
- **no cache from the install.**  Kernels compiled when the package is built
  (``setup.py``, :mod:`flowseq._precompile`) could not be shipped: numba's
  key for older versions is the file's mtime, which an install changes.

:class:`FlowseqLocator` files every flowseq kernel under
``<folder>/<digest>/<subpackage>``, where ``digest`` hashes the contents of
*all* of flowseq's ``.py`` files: any change to any of them starts a new,
empty folder (the old ones are removed), and nothing else does (an mtime, a
new install of the same source).  ``<folder>`` is the first writable of
(:func:`cache_roots`, numba's own order):

- ``$NUMBA_CACHE_DIR/flowseq/<hash of the package's path>``, when
  ``NUMBA_CACHE_DIR`` is set;
- ``<package>/_jitcache``, where the build puts the kernels of the bundled
  sample (:mod:`flowseq._precompile`), so that the first ``flowseq track``
  after ``pip install .`` loads instead of compiling;
- the user's cache folder (``~/.cache/numba/flowseq/<path hash>``), for a
  read-only install.

A folder other than the package's is first filled with a copy of the one
the build made (marked by :data:`MARKER`).  When none is writable, or there
is no source to hash, numba's own locators decide, as for any other
package.  Each entry's stamp is the digest and numpy's version (numba's key
has neither); numba itself checks its own version and the CPU, so a cache
built elsewhere or for other libraries is ignored, never misused.

:func:`install` puts the locator first in numba's list; :mod:`._jit`
calls it before any kernel is defined.  It uses numba's locator interface
(``numba.core.caching``: the same in numba 0.58 to 0.68, but not public): if
that changes, flowseq falls back to numba's defaults with a warning.
"""

from __future__ import annotations

import functools
import hashlib
import shutil
import tempfile
import time
import warnings
from pathlib import Path

__all__ = ["PACKAGE", "SHIPPED", "MARKER", "source_digest", "cache_roots", "cache_root", "install"]

#: the flowseq package folder
PACKAGE = Path(__file__).resolve().parent.parent
#: the folder of the cache built with the package (``setup.py``), and of later compilations
SHIPPED = PACKAGE / "_jitcache"
#: the file that marks a version's folder as made by the build (:mod:`flowseq._precompile`):
#: only such a folder is copied into ``$NUMBA_CACHE_DIR``
MARKER = "BUILT"


@functools.cache
def source_digest(package: Path = PACKAGE) -> str:
    """A hash of the contents of every ``.py`` file of ``package`` (their paths and bytes), 16 hex digits.

    ``""`` when there is no source to hash (a zip or sourceless install): then
    flowseq's folders are not used, and numba's own locators decide.
    """
    sha = hashlib.sha256()
    files = sorted(package.rglob("*.py"))
    for path in files:
        sha.update(path.relative_to(package).as_posix().encode() + b"\0")
        sha.update(path.read_bytes() + b"\0")
    return sha.hexdigest()[:16] if files else ""


def _user_cache_dir() -> Path:
    from numba.misc.appdirs import AppDirs

    return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)


def cache_roots(package: Path = PACKAGE) -> list[Path]:
    """The folders this version's kernels may live in, in numba's order of preference.

    ``$NUMBA_CACHE_DIR/flowseq/<path hash>`` when set, the package's own
    ``_jitcache``, the user's cache folder (``~/.cache/numba/flowseq/<path
    hash>``: a read-only install); each ``/<digest>``.
    """
    from numba.core import config

    digest = source_digest(package)
    if not digest:
        return []
    where = hashlib.sha1(str(package).encode()).hexdigest()[:12]
    bases = [Path(config.CACHE_DIR) / "flowseq" / where] if config.CACHE_DIR else []
    bases += [package / SHIPPED.name, _user_cache_dir() / "flowseq" / where]
    return [base / digest for base in bases]


def cache_root(package: Path = PACKAGE) -> Path | None:
    """The folder of this version's kernels: the first of :func:`cache_roots` that can be written (None: none)."""
    roots = cache_roots(package)
    shipped = package / SHIPPED.name / roots[0].name if roots else None
    return next((root for root in roots if _prepared(root, shipped)), None)


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


#: a half-made copy (a process killed while seeding) older than this is removed [s]
_STALE_COPY_SECONDS = 3600.0


@functools.cache
def _prepared(root: Path, shipped: Path) -> bool:
    """Make ``root`` ready, once a process: writable, seeded from the build's cache ``shipped``, old versions removed."""
    if not root.exists() and (shipped / MARKER).is_file() and shipped != root:
        # a copy beside, then one rename: a concurrent process sees all or nothing
        part = None
        try:
            root.parent.mkdir(parents=True, exist_ok=True)
            part = Path(tempfile.mkdtemp(dir=root.parent, prefix=f".{root.name}."))
            shutil.copytree(shipped, part, dirs_exist_ok=True)
            part.rename(root)
        except OSError:
            pass  # not writable, another process won, or no space: checked below, or compile instead
        finally:
            if part is not None:
                shutil.rmtree(part, ignore_errors=True)
    if not _writable(root):
        return False
    now = time.time()
    for old in root.parent.iterdir():
        try:
            stale = not old.name.startswith(".") or now - old.stat().st_mtime > _STALE_COPY_SECONDS
        except OSError:
            continue
        if old != root and old.is_dir() and stale:
            shutil.rmtree(old, ignore_errors=True)
    return True


def _locator_class():
    from numba.core import caching

    class FlowseqLocator(caching._CacheLocator):
        """numba cache locator for flowseq's kernels (see :mod:`flowseq.kernels._cache`)."""

        def __init__(self, py_func, py_file: str, path: Path):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(path)

        def get_cache_path(self) -> str:
            return self._cache_path

        def get_source_stamp(self) -> tuple[str, str]:
            # numba's cache key holds neither: numpy's version changes how numba types some calls
            import numpy

            return source_digest(), numpy.__version__

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                sub = Path(py_file).resolve().parent.relative_to(PACKAGE)
            except ValueError:
                return None  # not flowseq's
            root = cache_root()
            if root is None:
                return None
            self = cls(py_func, py_file, root / (sub.as_posix() if sub.parts else "flowseq"))
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    return FlowseqLocator


@functools.cache
def install() -> None:
    """Put :class:`FlowseqLocator` first among numba's cache locators (once)."""
    try:
        from numba.core import caching

        impl = caching.CacheImpl if hasattr(caching, "CacheImpl") else caching._CacheImpl  # numba < 0.62
        impl._locator_classes.insert(0, _locator_class())
    except Exception as exc:  # numba's private layout changed: its defaults still work
        warnings.warn(f"flowseq: numba's cache locators changed ({exc}); using numba's defaults", stacklevel=2)
