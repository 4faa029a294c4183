"""Atomic output, and the one translation of a failed write into an error that names the file and why.

:func:`atomic_output` writes beside the target and renames into place; every
writer of flowseq goes through it (or, for the growing trajectory file, uses
:func:`write_error` and :func:`close_netcdf` itself).  A failed write (no
space left, a file-size limit, a read-only file system, a path through a
regular file, a name too long, ...) becomes one :class:`~flowseq.errors.WriteError`
naming the file and the reason, the temporary file is removed, and the
target is left as it was.
"""

from __future__ import annotations

import contextlib
import errno as _errno
import gc
import os
import re
import sys
import tempfile
import traceback
from collections.abc import Iterator
from pathlib import Path

from ..errors import FlowseqError, OutputExistsError, WriteError

try:
    import resource
except ImportError:  # Windows: no file-size limit to ask about
    resource = None

__all__ = [
    "GuardedFile",
    "atomic_output",
    "check_writable",
    "write_error",
    "os_reason",
    "close_netcdf",
    "release_after_failure",
    "quiet_teardown",
]

#: what the libraries say, when they give no errno, mapped to one
_MESSAGES = (
    ("file too large", _errno.EFBIG),
    ("no space left", _errno.ENOSPC),
    ("read-only file system", _errno.EROFS),
    ("disk quota", _errno.EDQUOT),
    ("file name too long", _errno.ENAMETOOLONG),
    ("not a directory", _errno.ENOTDIR),
    ("permission denied", _errno.EACCES),
)

#: a failure this close to a limit (bytes) is taken to be caused by it
_NEAR = 1 << 20


def _not_a_folder(path: Path) -> Path | None:
    """The first ancestor of ``path`` that exists and is not a folder (``plain.txt`` of ``plain.txt/out.nc``)."""
    for parent in reversed(path.parents):
        try:
            if parent.exists() and not parent.is_dir():
                return parent
        except OSError:
            return None
    return None


def _size_limit() -> int | None:
    """The soft file-size limit (``ulimit -f``) in bytes; None without one (or where there are none)."""
    if resource is None:
        return None
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    return None if soft == resource.RLIM_INFINITY else int(soft)


def _probe(path: Path | None) -> int | None:
    """The likely cause of a library failure that gave no errno: the file-size limit, a full or read-only disk."""
    if path is None:
        return None
    soft = _size_limit()
    try:
        size = path.stat().st_size if path.exists() else 0
    except OSError:
        size = 0
    if soft is not None and size + _NEAR >= soft:
        return _errno.EFBIG
    try:
        st = os.statvfs(path.parent)
    except (OSError, AttributeError):  # (no statvfs: Windows)
        return None
    if st.f_flag & os.ST_RDONLY:
        return _errno.EROFS
    if st.f_bavail * st.f_frsize < _NEAR:
        return _errno.ENOSPC
    return None


def _errno_of(exc: BaseException, probe: Path | None) -> int | None:
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code > 0:
        return code
    text = str(exc)
    found = re.search(r"errno\s*=\s*(\d+)", text)
    if found:
        return int(found.group(1))
    low = text.lower()
    for words, code in _MESSAGES:
        if words in low:
            return code
    return _probe(probe)


def os_reason(exc: BaseException, path: str | os.PathLike | None = None, probe: str | os.PathLike | None = None):
    """``(errno, reason)``: why an operation on ``path`` failed, in words.

    Parameters
    ----------
    exc : BaseException
        The ``OSError`` or the library's error (netCDF-C and HDF5 often say
        only "HDF error").
    path : path, optional
        The file the operation was on (for a path through a regular file).
    probe : path, optional
        The file being written; when the error gives no errno, its size and
        its disk are checked against the file-size limit, the free space and
        a read-only mount.
    """
    code = _errno_of(exc, Path(probe) if probe is not None else None)
    if code == _errno.EFBIG:
        soft = _size_limit()
        limit = "" if soft is None else f" (the file-size limit, ulimit -f, is {soft} bytes)"
        return code, f"file too large{limit}"
    if code == _errno.ENOSPC:
        return code, "no space left on the device"
    if code == _errno.EDQUOT:
        return code, "disk quota exceeded"
    if code == _errno.EROFS:
        return code, "the file system is read-only"
    if code == _errno.ENAMETOOLONG:
        return code, "the file name is too long"
    if code == _errno.ENOTDIR:
        blocker = _not_a_folder(Path(path)) if path is not None else None
        what = f"{blocker} is a file, not a folder" if blocker is not None else "a part of the path is not a folder"
        return code, what
    if code is not None:
        return code, os.strerror(code).lower()
    text = " ".join(str(exc).split()) or type(exc).__name__
    return None, f"{type(exc).__name__}: {text}"


def write_error(path: str | os.PathLike, exc: BaseException, *, probe: str | os.PathLike | None = None) -> WriteError:
    """The :class:`~flowseq.errors.WriteError` for a failed write of ``path``: the file and the reason."""
    code, reason = os_reason(exc, path, probe)
    return WriteError(f"writing {path} failed: {reason}; {path} was not written", path, code)


def check_writable(path: str | os.PathLike, force: bool) -> Path:
    """Refuse an existing ``path`` unless ``force``; refuse a missing folder or a path the OS cannot take."""
    path = Path(path)
    try:
        if path.exists() and not force:
            raise OutputExistsError(f"{path} exists; pass force=True (or --force) to overwrite it")
        if path.is_dir():
            raise OutputExistsError(f"{path} is a folder, not a file")
        if not path.parent.exists():
            blocker = _not_a_folder(path)
            if blocker is not None:
                raise WriteError(f"cannot write {path}: {blocker} is a file, not a folder", path, _errno.ENOTDIR)
            raise FlowseqError(f"cannot write {path}: folder {path.parent} does not exist; create it first")
    except OSError as exc:  # a name too long, a loop of links, ...
        raise write_error(path, exc) from None
    return path


def _temporary(path: Path) -> Path:
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise write_error(path, exc) from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, force: bool = False, translate: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    If the body raises (or the process is interrupted) the temporary file is
    removed and ``path`` is left as it was, so no truncated output is ever
    seen.  With ``translate`` (the body only writes) an ``OSError`` or a
    library ``RuntimeError`` (netCDF-C, HDF5) raised in it becomes a
    :class:`~flowseq.errors.WriteError` naming ``path`` and the reason; a
    writer whose body runs user code (:class:`~flowseq.io.writer.FrameWriter`)
    passes False and translates its own library calls.  Creating the
    temporary file and renaming it are always translated.
    """
    path = check_writable(path, force)
    tmp_path = _temporary(path)
    try:
        try:
            yield tmp_path
        except WriteError:
            raise
        except (OSError, RuntimeError) as exc:
            other = getattr(exc, "filename", None)
            if not translate or (other is not None and Path(other) not in (tmp_path, path)):
                raise  # the caller's own error, or one about another file (an input read while writing)
            raise _failed(path, exc, tmp_path) from None
        if path.exists() and not force:
            raise OutputExistsError(f"{path} appeared while writing; pass force=True to overwrite it")
        try:
            os.replace(tmp_path, path)
        except OSError as exc:
            raise _failed(path, exc, tmp_path) from None
    finally:
        with contextlib.suppress(OSError):
            tmp_path.unlink(missing_ok=True)


def _failed(path: Path, exc: BaseException, tmp_path: Path) -> WriteError:
    error = write_error(path, exc, probe=tmp_path)
    release_after_failure(exc)
    return error


def close_netcdf(nc, *, after_failure: bool = False) -> BaseException | None:
    """Close a ``netCDF4.Dataset``; return the error if closing failed (None if it closed).

    After a failed ``nc_close`` netCDF4 would call it again when the object
    is collected, on a file netCDF-C has already freed (a segmentation
    fault): the object is marked closed so that never happens.  A classic
    (netCDF-3) file whose write failed is not closed at all
    (``after_failure``): netCDF-C crashes flushing it; its descriptor is
    left open and what was synced before stays on disk.
    """
    if after_failure and str(getattr(nc, "data_model", "")).startswith("NETCDF3"):
        with contextlib.suppress(Exception):
            nc._isopen = 0
        return None
    try:
        nc.close()
    except Exception as exc:
        with contextlib.suppress(Exception):
            nc._isopen = 0
        return exc
    return None


@contextlib.contextmanager
def quiet_teardown() -> Iterator[None]:
    """Silence the library errors printed while objects of a failed file are collected.

    An HDF5 object whose final flush fails again (the disk is still full)
    prints "Exception ignored in ... __dealloc__" when it is collected; only
    such ``RuntimeError`` reports are dropped, inside this block.
    """
    previous, previous_except = sys.unraisablehook, sys.excepthook

    def hook(unraisable):
        if not isinstance(unraisable.exc_value, RuntimeError):
            previous(unraisable)

    def excepthook(etype, value, tb):  # Cython's full report of an error in __dealloc__
        if not issubclass(etype, RuntimeError):
            previous_except(etype, value, tb)

    sys.unraisablehook, sys.excepthook = hook, excepthook
    try:
        yield
    finally:
        sys.unraisablehook, sys.excepthook = previous, previous_except


def release_after_failure(exc: BaseException) -> None:
    """Let go of the library objects a failed write left behind, quietly (:func:`quiet_teardown`).

    The frames of ``exc``'s traceback are cleared and the objects collected
    now, not later at a random place.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:  # the error and the ones it was raised from
        seen.add(id(exc))
        with contextlib.suppress(Exception):
            traceback.clear_frames(exc.__traceback__)
        exc = exc.__cause__ or exc.__context__
    with quiet_teardown():
        gc.collect()


class GuardedFile:
    """A binary file for a library's file-object driver (h5py) that never lets a write failure reach it.

    The first ``OSError`` of a write, truncate or flush is kept in
    :attr:`error` and every later write is dropped while the library is told
    it succeeded, so the library's state stays sound and it closes cleanly
    (HDF5 otherwise crashes at exit on a file whose flush failed).  The
    writer checks :meth:`raise_error` after each of its calls.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.error: OSError | None = None
        self._fh = open(self.path, "r+b", buffering=0)

    def _guard(self, call, *args, default=None):
        if self.error is None:
            try:
                return call(*args)
            except OSError as exc:
                self.error = exc
        return default

    def write(self, data) -> int:
        n = memoryview(data).nbytes
        written = self._guard(self._fh.write, data, default=n)
        return n if written is None else written

    def truncate(self, size: int | None = None) -> int:
        return self._guard(self._fh.truncate, size, default=size)

    def flush(self) -> None:
        self._guard(self._fh.flush)

    def read(self, n: int = -1) -> bytes:
        return self._fh.read(n)

    def readinto(self, buffer) -> int:
        return self._fh.readinto(buffer)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._fh.seek(offset, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def close(self) -> None:
        self._fh.close()

    def raise_error(self) -> None:
        """Raise the write failure seen so far, if any."""
        if self.error is not None:
            raise self.error
