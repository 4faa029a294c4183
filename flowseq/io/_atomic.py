"""Atomic output: write beside the target, then rename into place."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import FlowseqError, OutputExistsError

__all__ = ["atomic_output", "check_writable"]


def check_writable(path: str | os.PathLike, force: bool) -> Path:
    """Refuse an existing ``path`` unless ``force``; refuse a missing folder."""
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path} exists; pass force=True (or --force) to overwrite it")
    if path.is_dir():
        raise OutputExistsError(f"{path} is a folder, not a file")
    if not path.parent.exists():
        raise FlowseqError(f"cannot write {path}: folder {path.parent} does not exist; create it first")
    return path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    If the body raises (or the process is interrupted) the temporary file is
    removed and ``path`` is left as it was, so no truncated output is ever seen.
    """
    path = check_writable(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        if path.exists() and not force:
            raise OutputExistsError(f"{path} appeared while writing; pass force=True to overwrite it")
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
