"""The data of a classic NetCDF file (CDF-1 and CDF-2), written in place beside netCDF-C.

The header of the trajectory file (:class:`flowseq.tracking.outputs.TrajectoryWriter`)
is written by netCDF-C: dimensions, variables, attributes (with room to
grow, :func:`reserve_header`).  Its data (the fixed-size variables, and the
records: one observation each, ``time`` and a row of every per-particle
variable) is written here, straight into the file, in the layout the NetCDF
classic format specification gives
(https://docs.unidata.ucar.edu/netcdf-c/current/file_format_specifications.html):

- :func:`read_layout` reads from the header where each variable begins;
- a :class:`RecordBlock` holds a block of records as the file holds them
  (big-endian, every record variable of a record side by side), in a
  page-aligned buffer that mirrors the file's pages.  The tracker's store
  kernel (:func:`flowseq.kernels.step.store_be`) fills it from the particle
  state: the one copy of the data there is, the byte swap included;
- :class:`RecordFile` writes a block with one pass over its bytes and then
  rewrites the record count (``numrecs``, four bytes after the magic
  number): a reader sees ``numrecs`` complete records at any moment.

Why not netCDF-C for the records.  Recording every step of a run of 10⁵ to
10⁶ particles writes 48 bytes per particle and step.  netCDF-C writes a
block one variable at a time, reads each page back, converts on the way and
copies everything into the page cache; with both cores busy stepping, that
CPU is taken from the step (recording to the file cost 1.4-1.7 times no
recording on the 2-core development machine).  Here the kernel writes the
bytes in their final order, and the whole pages of a block go to the file
with ``O_DIRECT``: the disk's DMA reads them from the block, no CPU copies
them and no page of the page cache is allocated for them (new memory to a
virtual machine, costly there).  The partial pages at a block's two ends
are written through the page cache (they hold bytes of the neighbouring
blocks), and so are the pages netCDF-C reads whenever it opens the file
(:data:`OPEN_READ`, :func:`_direct_ranges`); a file system that refuses
``O_DIRECT`` gets every byte that way.  Before a block is written its disk
blocks are allocated in one call (``fallocate``, the file's size kept:
:func:`_preallocate`): on ext4 a write through the page cache then takes
about 30 % less CPU (0.84 against 1.17 ms a record of 10⁵ particles).

netCDF-C has the file closed while this module writes into it, and reads it
back (the tests compare every value with the in-memory recording).
"""

from __future__ import annotations

import errno
import functools
import mmap
import os
import struct
import sys
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._memory import page_aligned
from ..kernels import step as _ks
from ..kernels._jit import run

__all__ = [
    "Layout",
    "read_layout",
    "reserve_header",
    "RecordBlock",
    "RecordFile",
    "set_numrecs",
    "set_global_int",
    "cut_records",
]

#: bytes of each classic nc_type (NC_BYTE, NC_CHAR, NC_SHORT, NC_INT, NC_FLOAT, NC_DOUBLE)
_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 4, 6: 8}
_NC_DIMENSION, _NC_VARIABLE, _NC_ATTRIBUTE = 0x0A, 0x0B, 0x0C
_NC_INT = 4
#: where the record count is: after the 4-byte magic number, 4 bytes big-endian (CDF-1 and CDF-2)
NUMRECS_OFFSET = 4
#: the alignment of ``O_DIRECT`` writes (file offset, length and memory) [bytes]: a page, which
#: is a multiple of every disk's logical block
ALIGN = mmap.PAGESIZE
#: the largest piece of one write through the page cache [bytes].  Linux (6.x, ext4 and others)
#: backs a large write with large page-cache folios, new memory costly on a VM: on the development
#: VM, into blocks allocated first (:func:`_preallocate`), pieces of 1 MiB took 0.18-0.20 ms of CPU
#: per MB, of 256 KiB 0.22, of 4 MiB 0.16 for a record of 4.8 MB but 0.60 for one of 48 MB
#: (``benchmarks/bench_record_writes.py``)
PIECE_BYTES = 2**20
#: ``fallocate(2)``'s flag: allocate the blocks, keep the file's size
_FALLOC_FL_KEEP_SIZE = 1
#: the errors of ``fallocate`` that say the file system (or the C library) has none: not asked again
_NO_FALLOCATE = frozenset(
    getattr(errno, name)
    for name in ("EOPNOTSUPP", "ENOTSUP", "ENOSYS", "EINVAL", "ENODEV", "ESPIPE")
    if hasattr(errno, name)
)
#: the bytes at the start of a classic file that netCDF-C reads whenever it opens it (one read of its
#: default buffer, 4 MiB, in netCDF-C 4.10.1, seen with strace; another version may read another
#: amount, which costs speed only): written through the page cache (:func:`_direct_ranges`), where
#: that read finds them.  A page written with ``O_DIRECT`` is not in the page cache: the first open
#: of the file read it from the disk (1.5-2.5 ms a read on the development VM)
OPEN_READ = 4 * 2**20
#: the store kernel writes big-endian values on a little-endian machine (elsewhere numpy does)
_KERNEL = sys.byteorder == "little"


def _direct_ranges(start: int, end: int) -> list[tuple[int, int]]:
    """The runs of whole pages of the bytes ``start .. end`` to write with ``O_DIRECT``.

    The rest goes through the page cache: the partial pages at both ends,
    the first :data:`OPEN_READ` bytes of the file, and every page at a power
    of two (netCDF-C reads 8 bytes there whenever it opens a file, looking for
    an HDF5 signature): where an open finds them in memory.
    """
    a, b = -(-max(start, OPEN_READ) // ALIGN) * ALIGN, end // ALIGN * ALIGN
    ranges = []
    probe = 1 << max(a - 1, 1).bit_length()  # the first power of two from a on
    while a < b:
        if probe < a + ALIGN:  # page a holds a power of two
            a += ALIGN
            probe = 1 << (a - 1).bit_length()
            continue
        stop = min(b, probe)
        ranges.append((a, stop))
        a = stop
    return ranges


@dataclass(frozen=True)
class Layout:
    """Where a classic file keeps its variables.

    ``begins`` maps every variable to its byte offset (a record variable's
    first record); ``record`` lists the record variables in file order,
    ``sizes`` their bytes in one record, and ``recsize`` is the bytes of one
    record (all of them); ``numrecs`` the record count when the header was
    read.  ``attributes`` maps each global attribute to ``(nc_type, count,
    offset)``: its type code, number of values, and where the values are.
    """

    begins: dict[str, int]
    record: tuple[str, ...]
    sizes: dict[str, int]
    recsize: int
    numrecs: int
    attributes: dict[str, tuple[int, int, int]] = field(default_factory=dict)

    @property
    def base(self) -> int:
        """The offset of the first record."""
        return self.begins[self.record[0]]


class _Short(Exception):
    """The header goes on beyond the bytes read."""


class _Header:
    """A cursor over the bytes of a classic header (big-endian)."""

    def __init__(self, data: bytes, path: Path):
        self.data, self.pos, self.path = data, 0, path

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise _Short
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u32(self) -> int:
        return int.from_bytes(self.take(4), "big")

    def u64(self) -> int:
        return int.from_bytes(self.take(8), "big")

    def name(self) -> str:
        n = self.u32()
        text = self.take(n).decode("utf-8")
        self.take(-n % 4)
        return text

    def attributes(self) -> dict[str, tuple[int, int, int]]:
        """Read past an attribute list (absent, or NC_ATTRIBUTE and its entries): ``{name: (nc_type, count, offset)}``."""
        tag, count = self.u32(), self.u32()
        if tag not in (0, _NC_ATTRIBUTE):
            raise ValueError(f"{self.path}: not a classic NetCDF attribute list (tag {tag:#x} at byte {self.pos - 8})")
        found = {}
        for _ in range(count):
            name = self.name()
            nc_type, nelems = self.u32(), self.u32()
            found[name] = (nc_type, nelems, self.pos)
            size = nelems * _TYPE_SIZE[nc_type]
            self.take(size + (-size % 4))
        return found


#: free room left in the header of a new file [bytes] (:func:`reserve_header`)
HEADER_ROOM = 64 * 2**10
#: bytes of a file :func:`read_layout` reads first (more while the header goes on)
FIRST_READ = 2 * HEADER_ROOM


def read_layout(path: str | os.PathLike) -> Layout:
    """The :class:`Layout` of the classic NetCDF file ``path`` (CDF-1 or CDF-2), from its header.

    Raises
    ------
    ValueError
        Not a classic file of version 1 or 2 (``CDF\\x01``, ``CDF\\x02``), or a
        header this reader does not follow.
    """
    path = Path(path)
    # flowseq's headers (HEADER_ROOM free) fit in the first read; a larger one is read again, 4x larger
    # (1 MiB read every time cost 1.3 ms of the 6 to create the file of 10⁵ particles)
    size = FIRST_READ
    with open(path, "rb") as fh:
        while True:
            data = fh.read(size)
            try:
                return _parse(_Header(data, path), path)
            except (KeyError, IndexError):  # a type code or dimension id out of range: a damaged header
                raise ValueError(
                    f"{path}: the NetCDF header is damaged (a type or dimension that does not exist)"
                ) from None
            except _Short:
                if len(data) < size:  # the whole file read: it is cut
                    raise ValueError(f"{path}: the NetCDF header ends early (at byte {len(data)})") from None
            size *= 4
            fh.seek(0)


def _parse(head: _Header, path: Path) -> Layout:
    magic = head.take(4)
    if magic[:3] != b"CDF" or magic[3] not in (1, 2):
        raise ValueError(f"{path} is not a classic NetCDF file of version 1 or 2 (starts {magic!r})")
    offset = head.u64 if magic[3] == 2 else head.u32
    numrecs = head.u32()
    tag, count = head.u32(), head.u32()
    if tag not in (0, _NC_DIMENSION):
        raise ValueError(f"{path}: not a classic NetCDF dimension list (tag {tag:#x})")
    lengths = []
    for _ in range(count):
        head.name()
        lengths.append(head.u32())  # 0: the record dimension
    attributes = head.attributes()
    tag, count = head.u32(), head.u32()
    if tag not in (0, _NC_VARIABLE):
        raise ValueError(f"{path}: not a classic NetCDF variable list (tag {tag:#x})")
    begins: dict[str, int] = {}
    record: list[tuple[str, int]] = []
    for _ in range(count):
        name = head.name()
        dimids = [head.u32() for _ in range(head.u32())]
        head.attributes()
        head.u32()  # nc_type
        vsize = head.u32()
        begins[name] = offset()
        if dimids and lengths[dimids[0]] == 0:
            record.append((name, vsize))
    # a lone record variable is not padded to 4 bytes; flowseq's are float64 rows, padded or not alike
    recsize = sum(vsize for _, vsize in record)
    return Layout(begins, tuple(name for name, _ in record), dict(record), recsize, numrecs, attributes)


def _write_all(fd: int, data: memoryview, offset: int, piece: int = PIECE_BYTES) -> None:
    """``pwrite`` all of ``data`` at ``offset``, in pieces of at most ``piece`` bytes."""
    while data:
        done = _pwrite(fd, data[:piece], offset)
        data, offset = data[done:], offset + done


#: a seek and a write, where there is no ``os.pwrite`` (Windows): one at a time
_SEEK_LOCK = threading.Lock()


def _pwrite(fd: int, data: memoryview, offset: int) -> int:
    """``os.pwrite``, or where there is none a seek and a write under :data:`_SEEK_LOCK`; the bytes written."""
    pwrite = getattr(os, "pwrite", None)
    if pwrite is not None:
        return pwrite(fd, data, offset)
    with _SEEK_LOCK:
        os.lseek(fd, offset, os.SEEK_SET)
        return os.write(fd, data)


@functools.cache
def _fallocate() -> Callable[[int, int, int, int], int] | None:
    """The C library's ``fallocate`` (Linux), or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = getattr(libc, "fallocate64", None) or libc.fallocate
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    fn.restype = ctypes.c_int
    return fn


def _preallocate(fd: int, offset: int, length: int) -> int:
    """Have the file system allocate the blocks of bytes ``offset .. offset + length`` (the size kept); 0, or the errno.

    Writes then land in blocks that are there: on ext4 (whose delayed
    allocation otherwise reserves and tracks every new block as it is written)
    a record of 10⁵ particles (4.8 MB) took 0.84 ms of CPU to write through the
    page cache this way, fallocate included, against 1.17 ms (in pieces of
    1 MiB; ``benchmarks/bench_record_writes.py``).  Only a hint:
    an error (no space, a file-size limit) is the write's to report.
    """
    fn = _fallocate()
    if fn is None:
        return errno.ENOSYS
    import ctypes

    return 0 if fn(fd, _FALLOC_FL_KEEP_SIZE, offset, length) == 0 else ctypes.get_errno()


def set_numrecs(fd: int, numrecs: int) -> None:
    """Rewrite the record count of the open classic file ``fd`` (the file does not grow)."""
    _write_all(fd, memoryview(int(numrecs).to_bytes(4, "big")), NUMRECS_OFFSET)


def set_global_int(fd: int, layout: Layout, name: str, value: int) -> None:
    """Rewrite the value of the global attribute ``name`` (one NC_INT) of the open classic file ``fd``, in place."""
    nc_type, count, offset = layout.attributes.get(name, (0, 0, 0))
    if (nc_type, count) != (_NC_INT, 1):
        raise ValueError(f"the file has no global attribute {name!r} holding one 32-bit integer")
    _write_all(fd, memoryview(int(value).to_bytes(4, "big", signed=True)), offset)


def cut_records(path: str | os.PathLike, numrecs: int, ints: Mapping[str, int] | None = None) -> bool:
    """Count only ``numrecs`` records in the classic file ``path`` (after a failed write); True if it then opens.

    After a failed write the header may count records that were never
    completed: the count is rewritten in place (the file does not grow),
    and so are the global integer attributes ``ints`` (``{"flowseq_complete":
    0}``), then the file is opened with netCDF-C to check it.
    """
    import netCDF4

    try:
        with open(path, "r+b") as fh:
            if fh.read(3) != b"CDF":
                return False
            set_numrecs(fh.fileno(), numrecs)
            if ints:
                layout = read_layout(path)
                for name, value in ints.items():
                    set_global_int(fh.fileno(), layout, name, value)
        netCDF4.Dataset(path, "r").close()
    except (OSError, RuntimeError, ValueError):
        return False
    return True


def reserve_header(nc, room: int = HEADER_ROOM) -> bool:
    """Leave ``room`` bytes free in the header of the new classic ``netCDF4.Dataset`` ``nc``; True if done.

    netCDF4 ends define mode after every variable and attribute it adds to a
    classic file, and netCDF-C then moves every fixed variable's data behind
    the grown header, 8 KiB at a time (110 ms for the trajectory file of
    10⁶ particles, against 2 ms with room).  netCDF-C's ``nc__enddef`` (its
    tuning entry, which the netCDF4 package does not wrap) sets the room once,
    and netCDF-C keeps the variables where they are while the header fits
    (the first variable's data begins on a page).  Call it after
    the first variable is defined, before any fixed variable has data.
    Where netCDF4's library cannot be reached this way, nothing is done
    (the file is the same, made more slowly).
    """
    import ctypes

    try:
        import netCDF4._netCDF4 as ext

        enddef = ctypes.CDLL(ext.__file__).nc__enddef  # found in the library the extension links
        enddef.argtypes = [ctypes.c_int] + [ctypes.c_size_t] * 4
        enddef.restype = ctypes.c_int
        nc._redef()
        return enddef(nc._grpid, room, ALIGN, 0, ALIGN) == 0
    except Exception:  # a netCDF4 whose internals differ (no such name, another type): netCDF-C's own layout
        return False


class RecordBlock:
    """Up to ``capacity`` consecutive records of a :class:`RecordFile`, as the file holds them.

    :meth:`start` places the block at a record of the file; byte 0 of the
    buffer then stands for the file's byte ``offset - lead`` (the start of
    the page that holds the block's first record), so the block's whole pages
    lie on whole pages of the file.  :meth:`put` and :meth:`put_time` fill
    record ``j`` of the block (0 ≤ j < capacity); ``k`` counts the records
    filled (the caller sets it).
    """

    def __init__(self, layout: Layout, capacity: int, n: int) -> None:
        self.layout, self.capacity, self.n = layout, int(capacity), int(n)
        self.bytes = page_aligned(self.capacity * layout.recsize + ALIGN)
        self.words = self.bytes[: len(self.bytes) // 8 * 8].view(np.uint64)  # page-aligned: 8-byte words
        self.j0 = 0  # the file's record that is the block's record 0
        self.offset = layout.base  # its byte in the file
        self.lead = self.offset % ALIGN  # and in the buffer
        self.k = 0

    def start(self, j0: int) -> None:
        """Place the block at the file's record ``j0``, empty."""
        self.j0 = int(j0)
        self.offset = self.layout.base + self.j0 * self.layout.recsize
        self.lead = self.offset % ALIGN
        self.k = 0

    @property
    def end(self) -> int:
        """The file's byte after the block's ``k`` records."""
        return self.offset + self.k * self.layout.recsize

    def _byte(self, j: int, name: str) -> int:
        """Where variable ``name`` of record ``j`` is in the buffer."""
        if not 0 <= j < self.capacity:
            raise IndexError(f"record {j} of a block of {self.capacity}")
        return self.lead + j * self.layout.recsize + self.layout.begins[name] - self.layout.base

    def put_time(self, j: int, name: str, value: float) -> None:
        """Set the scalar record variable ``name`` (float64) of record ``j``."""
        i = self._byte(j, name)
        self.bytes[i : i + 8] = np.frombuffer(struct.pack(">d", value), dtype=np.uint8)

    def put(self, j: int, first: str, values: np.ndarray) -> None:
        """Set the three row variables from ``first`` on (``x y z``, ...) of record ``j`` from ``values`` (n, 3)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.shape != (self.n, 3):
            raise ValueError(f"a record takes ({self.n}, 3) values, got {values.shape}")
        i = self._byte(j, first)
        if _KERNEL and i % 8 == 0:  # the file's rows of one record are side by side (RecordFile checks)
            run(_ks.store_be, self.n, values.view(np.uint64), self.words, i // 8, self.n)
        else:  # a big-endian machine, or rows 4 bytes off 8 (a header netCDF-C laid out alone)
            np.ndarray((3, self.n), dtype=">f8", buffer=self.bytes, offset=i)[...] = values.T

    def column(self, j: int, name: str) -> np.ndarray:
        """The value(s) of variable ``name`` in record ``j`` (a big-endian view, no copy)."""
        count = self.layout.sizes[name] // 8
        return np.ndarray((count,), dtype=">f8", buffer=self.bytes, offset=self._byte(j, name))

    def columns(self, name: str) -> np.ndarray:
        """Variable ``name`` of the ``k`` records filled: ``(k, values per record)``, a big-endian view."""
        count, step = self.layout.sizes[name] // 8, self.layout.recsize
        return np.ndarray(
            (self.k, count), dtype=">f8", buffer=self.bytes, offset=self._byte(0, name), strides=(step, 8)
        )


class RecordFile:
    """Writes records of float64 variables (and fixed float64 variables) into a classic file.

    Parameters
    ----------
    path : path
        The file, made by netCDF-C and closed: its header and fixed variables
        are written.
    names : sequence of str
        The record variables, in the order of the columns given to
        :meth:`write_columns`: every record variable of the file, the first
        one float64 value per record (``time``), each other a row of ``n``,
        in file order and side by side (as netCDF-C lays out float64 rows).
    n : int
        The length of the rows.
    direct : bool
        Write the blocks' whole pages with ``O_DIRECT`` where the file system
        takes it.
    """

    def __init__(self, path: str | os.PathLike, names: tuple[str, ...], n: int, direct: bool = True) -> None:
        self.n = int(n)
        self.layout = layout = read_layout(path)
        if tuple(names) != layout.record:
            raise ValueError(f"{path} has the record variables {layout.record}, not {tuple(names)}")
        begins = [layout.begins[name] for name in names]
        sizes = [8] + [8 * self.n] * (len(names) - 1)
        if any(b1 - b0 != s for b0, b1, s in zip(begins, begins[1:], sizes)) or layout.recsize != sum(sizes):
            raise ValueError(f"{path}: the records are not a float64 value and rows of {self.n} float64, side by side")
        # (O_BINARY: Windows would write a file opened without it as text)
        flags = os.O_RDWR | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
        self.fd = os.open(path, flags)
        self.direct_fd = -1
        if direct and hasattr(os, "O_DIRECT"):
            try:
                self.direct_fd = os.open(path, flags | os.O_DIRECT)
            except OSError:  # the file system does not take O_DIRECT (some do not): the page cache
                pass
        self._scratch: RecordBlock | None = None  # for write_columns
        self._allocate = True  # blocks allocated before they are written (False: the file system has no fallocate)

    def new_block(self, capacity: int) -> RecordBlock:
        """An empty block for ``capacity`` records of this file."""
        return RecordBlock(self.layout, capacity, self.n)

    def write(self, block: RecordBlock, direct: bool = True) -> None:
        """Write the ``block.k`` records of ``block`` at its place in the file.

        With ``direct``, its whole pages go with ``O_DIRECT`` (if the file
        system takes it), but those :func:`_direct_ranges` leaves out: no CPU
        copies them, but the disk's speed limits the
        write (1.4 GB/s on the development VM).  Without, everything goes
        through the page cache, in pieces (4 GB/s there, taking the CPU), and
        the kernel writes it to disk later: the faster way when no other work
        shares the CPU (a run's last block), or when the disk's writes would
        take CPU time of their own, as on a VM (as much of a run's file as
        the kernel leaves dirty without writing back during the run:
        :func:`flowseq._writeback.dirty_budget`).  Either way the file system
        allocates the block's disk blocks first, in one call
        (:func:`_preallocate`; the file's size is left to the writes).
        """
        start, end = block.offset, block.end
        if self._allocate and end > start and _preallocate(self.fd, start, end - start) in _NO_FALLOCATE:
            self._allocate = False
        origin = start - block.lead  # the file's byte at the buffer's byte 0
        data = memoryview(block.bytes)
        pos = start  # written up to here
        if direct and self.direct_fd >= 0:
            for a, b in _direct_ranges(start, end):
                _write_all(self.fd, data[pos - origin : a - origin], pos)
                pos = self._write_direct(data, origin, a, b)
        _write_all(self.fd, data[pos - origin : end - origin], pos)

    def _write_direct(self, data: memoryview, origin: int, a: int, b: int) -> int:
        """Write the whole pages ``a .. b`` with ``O_DIRECT``; returns where it stopped (``b``, or less if refused)."""
        while a < b and self.direct_fd >= 0:
            try:
                done = _pwrite(self.direct_fd, data[a - origin : b - origin], a)
            except OSError as exc:
                if exc.errno != errno.EINVAL:
                    raise
                # this file system refuses this alignment after all: the page cache from now on
                os.close(self.direct_fd)
                self.direct_fd = -1
                break
            if done % ALIGN or done == 0:  # a partial page written, or nothing: the rest through the page cache
                return a + done
            a += done
        return a

    def write_columns(self, j0: int, columns: list[np.ndarray]) -> None:
        """Write records ``j0 .. j0 + k - 1``: ``columns[i]`` is record variable ``i``, ``(k,)`` or ``(k, n)``."""
        k = len(columns[0])
        if self._scratch is None or self._scratch.capacity < k:
            self._scratch = self.new_block(k)
        block = self._scratch
        block.start(j0)
        block.k = k
        for name, col in zip(self.layout.record, columns):
            target = block.columns(name)
            target[...] = np.reshape(col, target.shape)  # the byte swap, in the one copy
        self.write(block)

    def write_fixed(self, name: str, values: np.ndarray) -> None:
        """Overwrite the fixed variable ``name`` with ``values`` (of the variable's type: float64, int32, ...)."""
        values = np.asarray(values)
        data = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder(">"))
        _write_all(self.fd, memoryview(data.reshape(-1).view(np.uint8)), self.layout.begins[name])

    def commit(self, numrecs: int) -> None:
        """Count ``numrecs`` records in the header (after they are written)."""
        set_numrecs(self.fd, numrecs)

    def set_global_int(self, name: str, value: int) -> None:
        """Rewrite the value of the global attribute ``name``, one NC_INT, in place (the header keeps its size)."""
        set_global_int(self.fd, self.layout, name, value)

    def drop_unwritten(self) -> None:
        """Give back the disk blocks allocated past the file's end and never written (after a failed write).

        A block's blocks are allocated before it is written
        (:func:`_preallocate`); a write that failed (no space, a file-size
        limit) leaves the rest allocated beyond the file's size, up to a block
        (a record or more: 48 MB at 10⁶ particles).  Cutting the file at its
        own size frees them; best effort.
        """
        if self.fd < 0:
            return
        try:
            os.ftruncate(self.fd, os.fstat(self.fd).st_size)
        except OSError:
            pass

    def close(self) -> None:
        """Close the file (both descriptors, even if closing one fails; the first error raised)."""
        error = None
        for attr in ("direct_fd", "fd"):
            fd = getattr(self, attr, -1)
            if fd >= 0:
                setattr(self, attr, -1)
                try:
                    os.close(fd)
                except OSError as exc:  # a file system that reports a delayed write error here (NFS)
                    error = error or exc
        if error is not None:
            raise error

    def __del__(self) -> None:  # a writer never closed: no descriptor left behind (no library call here)
        try:
            self.close()
        except OSError:
            pass
