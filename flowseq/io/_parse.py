"""Fast, bounded-memory reading of the numeric columns of text and CSV files.

The data lines are cut into byte ranges (at most :data:`CHUNK_BYTES`) that end
at a newline.  Each range is read and handed to the numba kernel of
:mod:`flowseq.io._tokenize`, which splits it into lines and tokens and parses
the numbers into batches of float64 rows (:class:`RowReader`).  Worker
threads parse the next ranges while the caller bins the batches of the
current one into its grid (the kernels release the GIL); at most
``threads + 1`` ranges are held at once and their buffers are reused, so
reading a file of any size needs a few ranges' worth of memory.  A bad line
is an error naming the file and its 1-based physical line number.
"""

from __future__ import annotations

import collections
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from ..errors import FieldFileError
from ._tokenize import ERR_EMPTY, ERR_NCOLS, ERR_NONE, ERR_OVERFLOW, byte_classes, convert_slow, parse_rows
from .detect import is_number

__all__ = [
    "CHUNK_BYTES",
    "MIN_CHUNK_BYTES",
    "BATCH_ROWS",
    "PARSE_THREADS",
    "RowReader",
    "read_first_line",
]

#: largest byte range of text parsed at once
CHUNK_BYTES = 4 * 1024 * 1024
#: smallest chunk (files smaller than 8 chunks use 1/8 of their size)
MIN_CHUNK_BYTES = 256 * 1024
#: rows of values parsed per batch (a batch of 6 columns is 3 MB, about 5 MB of text)
BATCH_ROWS = 65536
#: worker threads parsing ranges of a large file (the caller bins meanwhile)
PARSE_THREADS = min(2, os.cpu_count() or 1)


# -- file reading --------------------------------------------------------------


def read_first_line(path: str | os.PathLike, *, max_bytes: int = 1 << 20) -> tuple[str, int, int]:
    """The first non-blank line of a file: (text, 1-based line number, byte offset after it)."""
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise FieldFileError("no such file", path) from None
    except OSError as exc:
        raise FieldFileError(f"cannot open: {exc.strerror}", path) from None
    with fh:
        line_no = 0
        while True:
            raw = fh.readline(max_bytes)
            if not raw:
                raise FieldFileError("the file is empty; expected a header line such as 'x y z U_x U_y U_z'", path)
            line_no += 1
            if line_no == 1 and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            if len(raw) >= max_bytes and not raw.endswith(b"\n"):
                raise FieldFileError(
                    f"the header line is longer than {max_bytes} bytes; is this a text field file?", path, line_no
                )
            if raw.strip():
                text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
                return text, line_no, fh.tell()


def _describe_token(token: str) -> str:
    try:
        value = float(token)
    except ValueError:
        fortran = token.replace("D", "e").replace("d", "e")
        if fortran != token and is_number(fortran):
            return f"{token!r} is not a number (a Fortran exponent? write {fortran!r})"
        return f"{token!r} is not a number"
    if not math.isfinite(value):
        return f"value {token!r} is not finite; every value must be a finite number"
    return f"{token!r} is not a plain decimal number"


class _Pool:
    """Reusable text buffers and batch arrays of one pass over a file (thread-safe)."""

    def __init__(self, rows: int, cols: int, text_bytes: int):
        self.rows = rows
        self.cols = cols
        self.text_bytes = text_bytes
        self._texts: list[bytearray] = []
        self._batches: list[tuple[np.ndarray, np.ndarray]] = []
        self._lock = threading.Lock()

    def text(self, n: int) -> bytearray:
        with self._lock:
            for i, b in enumerate(self._texts):
                if len(b) >= n:
                    return self._texts.pop(i)
        return bytearray(max(n, self.text_bytes))

    def give_text(self, b: bytearray) -> None:
        with self._lock:
            self._texts.append(b)

    def batch(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            if self._batches:
                return self._batches.pop()
        return np.empty((self.rows, self.cols)), np.empty(self.rows, dtype=np.int64)

    def give_batch(self, vals: np.ndarray, lines: np.ndarray) -> None:
        if vals is not None and lines is not None and vals.shape == (self.rows, self.cols):
            with self._lock:
                self._batches.append((vals, lines))


class _Range:
    """What parsing one byte range of the file gave: batches, line count, first error."""

    __slots__ = ("batches", "nlines", "nbytes", "error")

    def __init__(
        self,
        batches: list[tuple[np.ndarray, np.ndarray]],
        nlines: int,
        nbytes: int,
        error: tuple[str, int] | None,
    ) -> None:
        self.batches = batches
        self.nlines = nlines
        self.nbytes = nbytes
        #: (message, line relative to the range) of the first bad line, or None
        self.error = error


class RowReader:
    """Iterate over a numeric text file in batches of parsed rows.

    The data lines are cut into byte ranges of about ``chunk_bytes`` that end
    at a newline; each range is read and parsed on its own (by up to
    ``threads`` worker threads — the kernel releases the GIL — while the
    caller consumes the ranges before), and its rows are delivered in file
    order.  At most ``threads + 1`` ranges are in memory at once.

    Parameters
    ----------
    path : path
        The file.
    offset : int
        Byte offset of the first data line (after the header).
    first_line : int
        1-based line number of the line at ``offset``.
    colmap : sequence of int
        For each column of a line, its column in the batch or -1 to skip it.
    names : sequence of str
        Column names, for error messages.
    delimiter : str or None
        ``None`` for whitespace-separated columns, else one separator
        character (``","``); spaces around separators are ignored.
    progress : bool or callable
        ``True`` shows a tqdm bar over bytes; a callable is called with the
        number of bytes parsed after each range.
    chunk_bytes, batch_rows : int, optional
        Size of a range of text and of a batch of rows; by default 1/8 of the
        file (at least :data:`MIN_CHUNK_BYTES`, at most :data:`CHUNK_BYTES`)
        and as many rows as a range may hold (at most :data:`BATCH_ROWS`).
    threads : int, optional
        Worker threads; default :data:`PARSE_THREADS`; 0 parses in the
        calling thread.  Files smaller than two ranges are parsed in the
        calling thread.

    Iterating yields ``(values, lines)``: a ``(n, ncols)`` float64 array and
    the ``(n,)`` 1-based line number of each row, in buffers that are reused
    once the next batch is asked for (copy what you keep).  Errors are
    :class:`~flowseq.errors.FieldFileError` naming the file and line; they are
    raised after every row before the bad line was yielded.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        offset: int,
        first_line: int,
        colmap: Sequence[int],
        names: Sequence[str],
        delimiter: str | None = None,
        progress: bool | Callable[[int], object] = False,
        chunk_bytes: int | None = None,
        batch_rows: int | None = None,
        threads: int | None = None,
    ) -> None:
        self.path = path
        self.offset = int(offset)
        self.first_line = int(first_line)
        self.colmap = np.asarray(colmap, dtype=np.int64)
        self.names = list(names)
        self.ncols = int(self.colmap.max()) + 1 if self.colmap.size else 0
        self.delimiter = delimiter
        self.classes = byte_classes(delimiter)
        self.progress = progress
        self.size = os.path.getsize(path)
        if chunk_bytes is None:
            # small files get small ranges, so the buffers never dwarf the result
            chunk_bytes = min(CHUNK_BYTES, max(MIN_CHUNK_BYTES, (self.size - self.offset) // 8))
        if batch_rows is None:
            batch_rows = min(BATCH_ROWS, max(256, chunk_bytes // (8 * max(self.colmap.size, 1))))
        self.chunk_bytes = max(1, int(chunk_bytes))
        self.batch_rows = max(1, int(batch_rows))
        self.threads = PARSE_THREADS if threads is None else max(0, int(threads))
        self.header = " ".join(self.names)

    # -- messages ------------------------------------------------------------------
    def _message(self, err: int, tok: int, token: str) -> str:
        ntok = self.colmap.size
        name = self.names[tok] if tok < len(self.names) else f"#{tok + 1}"
        if err == ERR_NCOLS:
            sep = f"{self.delimiter!r}-separated" if self.delimiter else "whitespace-separated"
            return (
                f"line has {tok} columns but the header has {ntok} ({self.header!r}); "
                f"every data line needs {ntok} {sep} numbers"
            )
        if err == ERR_EMPTY:
            return f"empty value in column {tok + 1} ({name!r}); every column needs a number"
        if err == ERR_OVERFLOW:
            return f"value {token!r} overflows to infinity (column {tok + 1}, {name!r}); every value must be a finite number"
        return f"{_describe_token(token)} (column {tok + 1}, {name!r})"

    # -- ranges --------------------------------------------------------------------
    def _ranges(self) -> Iterator[tuple[int, int]]:
        """Byte ranges ``[start, stop)`` of about ``chunk_bytes`` that end after a newline (or at EOF)."""
        start = self.offset
        with open(self.path, "rb") as fh:
            while start < self.size:
                target = start + self.chunk_bytes
                if target >= self.size:
                    yield start, self.size
                    return
                fh.seek(target - 1)
                stop = None
                pos = target - 1
                while stop is None:
                    piece = fh.read(65536)
                    if not piece:
                        stop = self.size
                        break
                    i = piece.find(b"\n")
                    if i >= 0:
                        stop = pos + i + 1
                    pos += len(piece)
                yield start, stop
                start = stop

    def _parse_range(self, start: int, stop: int, pool: _Pool) -> _Range:
        n = stop - start
        raw = pool.text(n + 1)  # one spare byte for a final newline
        try:
            return self._parse_bytes(raw, start, n, pool)
        finally:
            pool.give_text(raw)

    def _parse_bytes(self, raw: bytearray, start: int, n: int, pool: _Pool) -> _Range:
        with open(self.path, "rb") as fh:
            fh.seek(start)
            mv = memoryview(raw)
            got = 0
            while got < n:
                k = fh.readinto(mv[got:n])
                if not k:
                    break
                got += k
            mv.release()
        end = got
        if end and raw[end - 1] != 10:
            raw[end] = 10  # the kernel needs every line to end with a newline
            end += 1
        buf = np.frombuffer(raw, dtype=np.uint8)
        slow = np.empty((max(4 * self.colmap.size, 4096), 4), dtype=np.int64)
        batches = []
        error = None
        pos = 0
        line = 0
        while pos < end:
            vals, lines = pool.batch()
            pos, nrows, nslow, line, err, eline, a, b, tok = parse_rows(
                buf, pos, end, self.classes, self.delimiter is not None, self.colmap, vals, lines, line, slow
            )  # fmt: skip
            if nslow:
                parsed = convert_slow(buf, slow[:nslow])
                bad = np.flatnonzero(~np.isfinite(parsed))
                if bad.size:
                    i = int(bad[0])
                    row = int(slow[i, 0])
                    token = bytes(buf[slow[i, 2] : slow[i, 3]]).decode()
                    j = int(np.flatnonzero(self.colmap == slow[i, 1])[0])
                    error = (self._message(ERR_OVERFLOW, j, token), int(lines[row]))
                    keep = slow[:nslow, 0] < row
                    vals[slow[:nslow, 0][keep], slow[:nslow, 1][keep]] = parsed[keep]
                    nrows = row  # deliver the rows before the bad one
                else:
                    vals[slow[:nslow, 0], slow[:nslow, 1]] = parsed
            if nrows:
                batches.append((vals[:nrows], lines[:nrows]))
            if error is not None:
                break
            if err != ERR_NONE:
                token = bytes(buf[a:b]).decode("utf-8", errors="replace")
                error = (self._message(err, tok, token), eline)
                break
        return _Range(batches, line, n, error)

    # -- iteration -----------------------------------------------------------------
    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        bar = None
        tick = None
        if self.progress is True:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=self.size, initial=self.offset, unit="B", unit_scale=True,
                desc=os.path.basename(self.path), leave=False,
            )  # fmt: skip
            tick = bar.update
        elif callable(self.progress):
            tick = self.progress
        pool = _Pool(self.batch_rows, max(self.ncols, 1), self.chunk_bytes + (1 << 16))
        try:
            first = self.first_line
            for res in self._results(pool):
                for vals, lines in res.batches:
                    lines += first
                    yield vals, lines
                    pool.give_batch(vals.base, lines.base)  # the caller is done with it
                if res.error is not None:
                    message, rel = res.error
                    raise FieldFileError(message, self.path, first + rel)
                first += res.nlines
                if tick is not None:
                    tick(res.nbytes)
        finally:
            if bar is not None:
                bar.close()

    def _results(self, pool: _Pool) -> Iterator[_Range]:
        ranges = self._ranges()
        if self.threads == 0 or self.size - self.offset <= 2 * self.chunk_bytes:
            for start, stop in ranges:
                yield self._parse_range(start, stop, pool)
            return
        from concurrent.futures import ThreadPoolExecutor

        workers = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="flowseq-parse")
        pending: collections.deque = collections.deque()
        try:
            for start, stop in ranges:
                pending.append(workers.submit(self._parse_range, start, stop, pool))
                if len(pending) > self.threads:
                    res = pending.popleft().result()
                    yield res
                    if res.error is not None:
                        return
            while pending:
                res = pending.popleft().result()
                yield res
                if res.error is not None:
                    return
        finally:
            for fut in pending:
                fut.cancel()
            workers.shutdown(wait=True)
