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
new install of the same source).  ``<folder>`` is

- ``$NUMBA_CACHE_DIR/flowseq/<hash of the package's path>`` when
  ``NUMBA_CACHE_DIR`` is set;
- otherwise ``<package>/_jitcache``, where the build puts the kernels of the
  bundled sample (:mod:`flowseq._precompile`), so that the first ``flowseq
  track`` after ``pip install .`` loads instead of compiling.

A cache elsewhere is first filled with a copy of the one built with the
package.  When neither place is writable, numba's own locators decide, as
for any other package.  numba still checks its version and the CPU of each
entry, so a cache built elsewhere is ignored, never misused.

:func:`install` puts the locator first in numba's list; :mod:`._jit`
calls it before any kernel is defined.  It uses numba's locator interface
(``numba.core.caching``, stable since numba 0.50 but not public): if that
changes, flowseq falls back to numba's defaults with a warning.
"""

from __future__ import annotations

import functools
import hashlib
import shutil
import tempfile
import warnings
from pathlib import Path

__all__ = ["PACKAGE", "SHIPPED", "MARKER", "source_digest", "cache_root", "install"]

#: the flowseq package folder
PACKAGE = Path(__file__).resolve().parent.parent
#: the folder of the cache built with the package (``setup.py``), and of later compilations
SHIPPED = PACKAGE / "_jitcache"
#: the file that marks a version's folder as made by the build (:mod:`flowseq._precompile`):
#: only such a folder is copied into ``$NUMBA_CACHE_DIR``
MARKER = "BUILT"


@functools.cache
def source_digest(package: Path = PACKAGE) -> str:
    """A hash of the contents of every ``.py`` file of ``package`` (their paths and bytes), 16 hex digits."""
    sha = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        sha.update(path.relative_to(package).as_posix().encode() + b"\0")
        sha.update(path.read_bytes() + b"\0")
    return sha.hexdigest()[:16]


def cache_root(package: Path = PACKAGE) -> Path:
    """The folder of this version's kernels: under ``$NUMBA_CACHE_DIR`` when set, else in the package."""
    from numba.core import config

    if config.CACHE_DIR:
        where = hashlib.sha1(str(package).encode()).hexdigest()[:12]
        base = Path(config.CACHE_DIR) / "flowseq" / where
    else:
        base = package / SHIPPED.name
    return base / source_digest(package)


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


@functools.cache
def _prepared(root: Path) -> bool:
    """Make ``root`` ready, once a process: writable, seeded from the shipped cache, old versions removed."""
    shipped = SHIPPED / root.name
    if not root.exists() and (shipped / MARKER).is_file() and shipped != root:
        # a copy beside, then one rename: a concurrent process sees all or nothing
        root.parent.mkdir(parents=True, exist_ok=True)
        part = Path(tempfile.mkdtemp(dir=root.parent, prefix=f".{root.name}."))
        try:
            shutil.copytree(shipped, part, dirs_exist_ok=True)
            part.rename(root)
        except OSError:
            pass  # another process won, or no space: compile instead
        finally:
            shutil.rmtree(part, ignore_errors=True)
    if not _writable(root):
        return False
    for old in root.parent.iterdir():
        if old != root and old.is_dir() and not old.name.startswith("."):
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

        def get_source_stamp(self) -> str:
            return source_digest()

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                sub = Path(py_file).resolve().parent.relative_to(PACKAGE)
            except ValueError:
                return None  # not flowseq's
            root = cache_root()
            if not _prepared(root):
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

        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
        impl._locator_classes.insert(0, _locator_class())
    except Exception as exc:  # numba's private layout changed: its defaults still work
        warnings.warn(f"flowseq: numba's cache locators changed ({exc}); using numba's defaults", stacklevel=2)
