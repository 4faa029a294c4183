"""The trajectory file's records written in place (flowseq.tracking.classic), checked against netCDF-C's reading."""

from __future__ import annotations

import errno
import os
import sys

import netCDF4
import numpy as np
import pytest

from flowseq.errors import WriteError
from flowseq.kernels import step as _ks
from flowseq.kernels._jit import run
from flowseq.tracking import classic
from flowseq.tracking.classic import ALIGN, HEADER_ROOM, read_layout
from flowseq.tracking.outputs import TrajectoryWriter, open_trajectories

NAMES = ("time", "x", "y", "z", "vx", "vy", "vz")


@pytest.fixture
def direct_from_the_start(monkeypatch):
    """``O_DIRECT`` from the file's first page on (not past netCDF-C's first read): small files use it too."""
    monkeypatch.setattr(classic, "OPEN_READ", 0)


def _states(n: int, k: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(0.1, 1.0, k)), rng.standard_normal((k, n, 3)), rng.standard_normal((k, n, 3))


def _fill(block, j: int, t: float, x: np.ndarray, v: np.ndarray) -> None:
    block.put_time(j, "time", t)
    block.put(j, "x", x)
    block.put(j, "vx", v)


def _append(w, block, j0: int, count: int, times, x, v, exits=None, direct: bool = True) -> None:
    """Fill ``block`` with observations ``j0 .. j0 + count - 1`` and hand it to the writer ``w``."""
    block.start(j0)
    for j in range(count):
        _fill(block, j, times[j0 + j], x[j0 + j], v[j0 + j])
    block.k = count
    w.append_records(block, exits, direct=direct)


def _check_file(path, times, x, v) -> None:
    """What netCDF-C reads back: every record value, bit for bit."""
    with netCDF4.Dataset(path) as nc:
        assert nc.dimensions["obs"].size == len(times)
        np.testing.assert_array_equal(nc["time"][:], times)
        for c, name in enumerate("xyz"):
            np.testing.assert_array_equal(nc[name][:], x[:, :, c])
            np.testing.assert_array_equal(nc["v" + name][:], v[:, :, c])


@pytest.mark.parametrize("n", [1, 3, 85, 1000, 20_000])
@pytest.mark.parametrize("direct", [True, False])
def test_blocks_of_any_size_land_where_netcdf_c_reads_them(direct_from_the_start, tmp_path, n, direct):
    # records of 8 + 48 n bytes: blocks begin and end anywhere within a page, or span many pages
    k = 9
    times, x, v = _states(n, k)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=100)
    block = w.new_block(4)
    j0 = 0
    for size in (1, 4, 2, 1, 1):
        _append(w, block, j0, size, times, x, v, direct=direct)
        j0 += size
    assert w.n_put == k
    _check_file(w.close(), times, x, v)


def test_direct_writes_leave_the_fixed_variables_and_the_neighbouring_records_alone(direct_from_the_start, tmp_path):
    n = 2000  # 96 008-byte records: the whole pages of each block go with O_DIRECT where the disk takes it
    times, x, v = _states(n, 6)
    exits = np.where(np.arange(n) % 3 == 0, 0.5, np.nan)
    radii = np.linspace(1e-5, 2e-5, n)
    w = TrajectoryWriter(tmp_path / "t.nc", n, radii=radii, flush_every=1)
    block = w.new_block(2)
    for j0 in (0, 2, 4):
        _append(w, block, j0, 2, times, x, v, exits if j0 == 2 else None)
    path = w.close()
    _check_file(path, times, x, v)
    with netCDF4.Dataset(path) as nc:
        np.testing.assert_array_equal(nc["exit_time"][:].filled(np.nan), exits)
        np.testing.assert_array_equal(nc["radius"][:], radii)
        np.testing.assert_array_equal(nc["trajectory"][:], np.arange(n))
        assert nc.getncattr("flowseq_complete") == 1


def test_a_file_system_refusing_direct_writes_gets_them_through_the_page_cache(
    direct_from_the_start, tmp_path, monkeypatch
):
    n = 5000
    times, x, v = _states(n, 3)
    w = TrajectoryWriter(tmp_path / "t.nc", n)
    records = w._records
    if records.direct_fd < 0:  # this file system already refused O_DIRECT at open
        records.direct_fd = os.open(tmp_path / "t.nc.part", os.O_RDWR)
    direct_fd = records.direct_fd
    real = os.pwrite

    def refusing(fd, data, offset):
        if fd == direct_fd:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", refusing)
    _append(w, w.new_block(3), 0, 3, times, x, v)
    assert records.direct_fd == -1  # from now on, everything through the page cache
    _check_file(w.close(), times, x, v)


def test_store_kernel_writes_the_bytes_of_big_endian_float64():
    rng = np.random.default_rng(5)
    n = 40_000  # above PARALLEL_MIN: the parallel twin; the serial one below
    values = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-300, 300, (n, 3))
    values[:6, 0] = [np.nan, np.inf, -np.inf, -0.0, 5e-324, np.finfo(float).max]
    for count in (n, 100):
        part = values[:count]
        words = np.zeros(1 + 3 * count, dtype=np.uint64)  # one word ahead: the values start 8 bytes in
        run(_ks.store_be, count, part.view(np.uint64), words, 1, count)
        got = words.view(np.uint8)[8:].tobytes()
        assert got == part.T.astype(">f8").tobytes()


def test_the_numpy_path_writes_the_same_bytes_as_the_kernel(tmp_path, monkeypatch):
    n = 50
    times, x, v = _states(n, 2)
    monkeypatch.setattr(classic, "_KERNEL", False)  # as on a big-endian machine
    w = TrajectoryWriter(tmp_path / "t.nc", n)
    _append(w, w.new_block(2), 0, 2, times, x, v)
    _check_file(w.close(), times, x, v)


def test_rows_four_bytes_off_an_eight_byte_boundary_are_stored_right(monkeypatch):
    # netCDF-C alone aligns variables to 4 bytes: the 8-byte kernel cannot take such rows, numpy does
    n = 50
    begins = {"time": 4 * 1025}  # 4 bytes past a multiple of 8
    for i, name in enumerate(NAMES[1:]):
        begins[name] = begins["time"] + 8 + 8 * n * i
    layout = classic.Layout(begins, NAMES, {"time": 8} | {m: 8 * n for m in NAMES[1:]}, 8 + 48 * n, 0)
    calls = []
    monkeypatch.setattr(classic, "run", lambda *a: calls.append(a))  # the kernel, which must not be called
    _, x, v = _states(n, 2)
    block = classic.RecordBlock(layout, 2, n)
    for j in range(2):
        block.start(0)
        _fill(block, j, 0.5 * j, x[j], v[j])
    assert block.lead % 8 == 4 and not calls
    for j in range(2):
        for c, name in enumerate("xyz"):
            np.testing.assert_array_equal(block.column(j, name), x[j, :, c])
            np.testing.assert_array_equal(block.column(j, "v" + name), v[j, :, c])
        assert block.column(j, "time")[0] == 0.5 * j


def test_the_header_has_room_and_the_data_begins_on_a_page(tmp_path):
    n = 10_000
    w = TrajectoryWriter(tmp_path / "t.nc", n, radii=np.full(n, 1e-5), density=np.full(n, 2500.0))
    layout = read_layout(w.part)
    w.close()
    first = min(layout.begins.values())
    assert first >= HEADER_ROOM and first % ALIGN == 0  # netCDF-C moved no data while the header grew
    assert layout.record == NAMES and layout.recsize == 8 + 48 * n


def test_without_netcdf_c_tuning_the_file_is_the_same(tmp_path, monkeypatch):
    n = 300
    times, x, v = _states(n, 4)
    files = []
    for reserve in (True, False):
        if not reserve:
            monkeypatch.setattr("flowseq.tracking.outputs.reserve_header", lambda nc: False)
        w = TrajectoryWriter(tmp_path / f"t{reserve}.nc", n, radii=np.full(n, 1e-5))
        for j in range(4):
            w.append(times[j], x[j], v[j])
        files.append(w.close())
    a, b = (open_trajectories(f) for f in files)
    for name in ("time", "x", "vz", "radius", "exit_time", "trajectory"):
        np.testing.assert_array_equal(a[name].values, b[name].values)
    assert read_layout(files[1]).begins["trajectory"] < HEADER_ROOM  # the layout netCDF-C picks by itself
    a.close()
    b.close()


def test_the_record_count_is_rewritten_only_after_the_records(tmp_path):
    n = 10
    times, x, v = _states(n, 3)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=2)
    for j in range(3):
        w.append(times[j], x[j], v[j])
    # two observations synced: another process sees two (the third waits in the buffer)
    assert read_layout(w.part).numrecs == 2 and w.n_written == 2
    with netCDF4.Dataset(w.part) as nc:
        np.testing.assert_array_equal(nc["x"][:], x[:2, :, 0])
    _check_file(w.close(), times, x, v)


def test_a_block_must_start_at_the_next_observation(tmp_path):
    w = TrajectoryWriter(tmp_path / "t.nc", 4)
    block = w.new_block(1)
    block.start(1)
    block.k = 1
    with pytest.raises(ValueError, match="this block starts at observation 1; the next one of .*t.nc.part is 0"):
        w.append_records(block)
    w.close()


def test_read_layout_reads_a_header_larger_than_its_first_read(tmp_path):
    from flowseq.tracking.classic import FIRST_READ

    path = tmp_path / "big.nc"
    values = np.arange(5, dtype=np.float64) * 1.5
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.setncattr("long", "x" * (5 * FIRST_READ))  # past the first two reads (FIRST_READ, then 4x more)
        nc.createDimension("a", 5)
        nc.createVariable("v", "f8", ("a",))[:] = values
    layout = read_layout(path)
    assert layout.begins["v"] > 5 * FIRST_READ
    raw = path.read_bytes()[layout.begins["v"] : layout.begins["v"] + 40]
    np.testing.assert_array_equal(np.frombuffer(raw, ">f8"), values)  # where netCDF-C put the data


def test_read_layout_refuses_what_it_does_not_follow(tmp_path):
    path = tmp_path / "h5.nc"
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        nc.createDimension("a", 2)
    with pytest.raises(ValueError, match="is not a classic NetCDF file of version 1 or 2"):
        read_layout(path)


def test_an_exit_the_steps_do_not_count_still_reaches_the_file(tmp_path):
    # the fused step counts a particle's exit under its status code: one that leaves the region while
    # outside the field's window (outside="zero") is not counted as EXITED, yet its exit time is set
    import flowseq

    grid = flowseq.Grid.from_region(flowseq.Block(0, 1, 0, 1, 0, 1), 0.1)
    window = grid.subgrid((0, 0, 0), (5, 10, 10))  # the field covers x in [0, 0.5] only
    field = flowseq.make_field(window, {"U_fluid": np.zeros(window.shape + (3,))})
    region = flowseq.Block(0.1, 0.91, 0.1, 0.9, 0.1, 0.9)
    drag = flowseq.DragForce(field, flowseq.SchillerNaumann(1e-6, 1000.0), region=region, outside="zero")
    x0 = np.array([[0.80, 0.5, 0.5], [0.3, 0.5, 0.5]])
    v0 = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # the first leaves through x = 0.91 at t = 0.04
    kw = dict(t_end=0.10, dt=0.01, gravity=(0, 0, 0))
    mem = flowseq.track(drag, x0, v0, np.full(2, 1e-5), 2500.0, **kw)
    assert mem["exit_time"].values[0] == pytest.approx(0.04) and np.isnan(mem["exit_time"].values[1])
    ds = flowseq.track(drag, x0, v0, np.full(2, 1e-5), 2500.0, output=tmp_path / "t.nc", flush_every=1, **kw)
    np.testing.assert_array_equal(ds["exit_time"].values, mem["exit_time"].values)
    ds.close()


def test_one_particle_and_several_observations_per_write(tmp_path):
    times, x, v = _states(1, 3)
    w = TrajectoryWriter(tmp_path / "t.nc", 1, flush_every=10)
    for j in range(3):
        w.append(times[j], x[j], v[j])
    _check_file(w.close(), times, x, v)


def test_a_failed_write_checks_the_file_under_the_netcdf_lock(tmp_path, monkeypatch):
    from flowseq.io.netcdf_ import NETCDF_LOCK
    from flowseq.tracking import outputs

    held = []
    real = outputs.cut_records
    monkeypatch.setattr(outputs, "cut_records", lambda *a: held.append(NETCDF_LOCK._is_owned()) or real(*a))

    def failing(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    w = TrajectoryWriter(tmp_path / "t.nc", 4)
    monkeypatch.setattr(classic.RecordFile, "write_columns", failing)
    w.append(0.0, np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(OSError, match=r"writing .*t.nc.part failed: .*; the 0 complete observation\(s\)"):
        w.flush()
    assert held == [True]


def test_a_header_larger_than_the_first_read(tmp_path):
    note = "a" * 1_100_000  # more than the 1 MiB read_layout takes at first
    w = TrajectoryWriter(tmp_path / "t.nc", 3, attrs={"note": note})
    w.append(0.5, np.ones((3, 3)), np.ones((3, 3)))
    with netCDF4.Dataset(w.close()) as nc:
        assert nc.getncattr("note") == note and nc["x"][0, 0] == 1.0


def test_blocks_are_checked(tmp_path):
    w = TrajectoryWriter(tmp_path / "t.nc", 4)
    other = TrajectoryWriter(tmp_path / "u.nc", 4)
    block = w.new_block(2)
    with pytest.raises(IndexError, match="record 2 of a block of 2"):
        block.put(2, "x", np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"was not made by new_block of the writer of .*u.nc.part"):
        other.append_records(block)
    w.close()
    other.close()


def test_reserve_header_gives_up_quietly_on_other_netcdf4_internals(tmp_path, monkeypatch):
    import ctypes

    def broken(*args, **kwargs):
        raise ctypes.ArgumentError("argument 1: wrong type")

    monkeypatch.setattr(ctypes, "CDLL", broken)
    with netCDF4.Dataset(tmp_path / "t.nc", "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.createDimension("a", 2)
        nc.createVariable("v", "f8", ("a",))
        assert classic.reserve_header(nc) is False


def test_a_global_integer_is_rewritten_in_place(tmp_path):
    path = tmp_path / "a.nc"
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.createDimension("obs", None)
        nc.createDimension("trajectory", 2)
        nc.createVariable("time", "f8", ("obs",))
        nc.createVariable("x", "f8", ("obs", "trajectory"))
        nc.setncatts({"title": "odd length", "flag": np.int32(7), "pair": np.int32([1, 2]), "after": "kept"})
    records = classic.RecordFile(path, ("time", "x"), 2)
    size = os.path.getsize(path)
    records.set_global_int("flag", -3)
    for name in ("title", "pair", "missing"):
        with pytest.raises(ValueError, match=f"no global attribute '{name}' holding one 32-bit integer"):
            records.set_global_int(name, 1)
    records.close()
    assert os.path.getsize(path) == size
    with netCDF4.Dataset(path) as nc:
        assert nc.flag == -3 and list(nc.pair) == [1, 2] and nc.title == "odd length" and nc.after == "kept"


def test_the_pages_netcdf_c_reads_at_open_go_through_the_page_cache(tmp_path, monkeypatch):
    # netCDF-C reads the first 4 MiB and a word at every power of two when it opens a file:
    # those pages are written where that read finds them, every other whole page with O_DIRECT
    n = 20_000  # records of 960 008 bytes: 12 of them span 11.5 MB
    times, x, v = _states(n, 12)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=100)
    direct_fd = w._records.direct_fd
    if direct_fd < 0:
        pytest.skip("this file system refuses O_DIRECT")
    direct, real = [], os.pwrite

    def spy(fd, data, offset):
        if fd == direct_fd:
            direct.append((offset, offset + len(data)))
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", spy)
    block = w.new_block(3)
    for j0 in range(0, 12, 3):
        _append(w, block, j0, 3, times, x, v)
    _check_file(w.close(), times, x, v)
    assert sum(b - a for a, b in direct) > 6 * 2**20  # most of it
    for a, b in direct:
        assert a >= classic.OPEN_READ and a % ALIGN == 0 and b % ALIGN == 0
        assert not any(a <= 2**k < b for k in range(12, 40)), (a, b)


def test_a_close_that_fails_leaves_the_file_marked_incomplete(tmp_path, monkeypatch):
    # the flag is set just before the descriptors close; a delayed write error there (NFS reports
    # them at close) must leave the .part file saying it is not complete
    from flowseq.errors import WriteError

    n = 40
    times, x, v = _states(n, 3)
    w = TrajectoryWriter(tmp_path / "t.nc", n)
    for j in range(3):
        w.append(times[j], x[j], v[j])
    real = classic.RecordFile.close

    def failing(self):
        real(self)
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(classic.RecordFile, "close", failing)
    with pytest.raises(WriteError, match=r"t\.nc\.part failed: input/output error; the 3 complete observation"):
        w.close()
    assert not (tmp_path / "t.nc").exists()
    with netCDF4.Dataset(tmp_path / "t.nc.part") as nc:
        assert nc.getncattr("flowseq_complete") == 0 and nc.dimensions["obs"].size == 3


def _reference_ranges(start: int, end: int, align: int, open_read: int) -> list[tuple[int, int]]:
    """Page by page: whole pages of start..end past open_read holding no power of two, joined into runs."""
    runs: list[list[int]] = []
    for page in range(-(-max(start, open_read) // align), end // align):
        lo, hi = page * align, (page + 1) * align
        if any(lo <= 2**k < hi for k in range(hi.bit_length() + 1)) or lo == 0:
            continue
        if runs and runs[-1][1] == lo:
            runs[-1][1] = hi
        else:
            runs.append([lo, hi])
    return [tuple(r) for r in runs]


@pytest.mark.parametrize("align, open_read", [(512, 0), (512, 5000), (4096, 3 * 4096)])
def test_direct_ranges_are_the_whole_pages_netcdf_c_does_not_read_at_open(monkeypatch, align, open_read):
    monkeypatch.setattr(classic, "ALIGN", align)
    monkeypatch.setattr(classic, "OPEN_READ", open_read)
    rng = np.random.default_rng(8)
    cases = [(0, 2**16), (0, 0), (align - 1, align + 1), (2**14 - 3, 2**14 + 3 * align)]
    for _ in range(400):
        k = int(rng.integers(9, 18))
        start = max(0, 2**k + int(rng.integers(-3 * align, 3 * align)))
        cases.append((start, start + int(rng.integers(0, 2 ** (k + 1)))))
    for start, end in cases:
        assert classic._direct_ranges(start, end) == _reference_ranges(start, end, align, open_read), (start, end)


@pytest.mark.parametrize("short", ["pages", "bytes", "nothing"])
def test_short_direct_writes_are_completed(direct_from_the_start, tmp_path, monkeypatch, short):
    # a direct write may write less than asked: whole pages (continued directly), part of a page or
    # nothing (the rest through the page cache); every byte still lands once
    n = 3000
    times, x, v = _states(n, 4)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=100)
    records = w._records
    if records.direct_fd < 0:
        records.direct_fd = os.open(tmp_path / "t.nc.part", os.O_RDWR)  # (a file system refusing O_DIRECT)
    direct_fd, real = records.direct_fd, os.pwrite
    calls = []

    def partial(fd, data, offset):
        if fd != direct_fd:
            return real(fd, data, offset)
        calls.append(len(data))
        cut = {"pages": 2 * ALIGN, "bytes": ALIGN + 100, "nothing": 0}[short]
        cut = min(cut, len(data))
        return real(records.fd, data[:cut], offset) if cut else 0  # as much as a short write would

    monkeypatch.setattr(os, "pwrite", partial)
    block = w.new_block(2)
    for j0 in (0, 2):
        _append(w, block, j0, 2, times, x, v)
    _check_file(w.close(), times, x, v)
    assert calls and (short != "pages" or len(calls) > 4)  # continued page by page


def test_closing_a_writer_closed_by_a_failed_write_names_where_the_file_is(tmp_path, monkeypatch):
    from flowseq.errors import WriteError

    n = 20
    times, x, v = _states(n, 2)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=1)
    w.append(times[0], x[0], v[0])

    real = os.pwrite

    def full(fd, data, offset):  # the record's bytes find no room; the four-byte header fields still do
        if len(data) > 4:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", full)
    with pytest.raises(WriteError, match=r"no space left on the device; the 1 complete observation"):
        w.append(times[1], x[1], v[1])
    monkeypatch.undo()
    with pytest.raises(WriteError, match=r"t\.nc\.part cannot be completed: a write failed .* kept there"):
        w.close()
    assert w.close(complete=False) == w.part  # the data is there, not under the final name
    assert not (tmp_path / "t.nc").exists()
    with netCDF4.Dataset(w.part) as nc:
        assert nc.dimensions["obs"].size == 1 and nc.getncattr("flowseq_complete") == 0
    done = TrajectoryWriter(tmp_path / "u.nc", n)
    assert done.close() == tmp_path / "u.nc" == done.close()  # closing again: where it is


def test_a_failed_rename_is_a_write_error_naming_the_complete_file(tmp_path, monkeypatch):
    from flowseq.errors import WriteError

    w = TrajectoryWriter(tmp_path / "t.nc", 3)
    w.append(0.0, np.zeros((3, 3)), np.ones((3, 3)))

    def refused(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(os, "replace", refused)
    with pytest.raises(WriteError, match=r"renaming .*t\.nc\.part to .*t\.nc failed: .*; the complete file is .*part"):
        w.close()
    with netCDF4.Dataset(tmp_path / "t.nc.part") as nc:
        assert nc.getncattr("flowseq_complete") == 1 and nc.dimensions["obs"].size == 1


def test_a_damaged_header_is_a_value_error_and_cut_records_says_so(tmp_path):
    w = TrajectoryWriter(tmp_path / "t.nc", 3)
    w.append(0.0, np.zeros((3, 3)), np.ones((3, 3)))
    path = w.close()
    data = bytearray(path.read_bytes())
    at = data.index(b"flowseq_complete") + len(b"flowseq_complete")  # its name is 16 bytes: no padding
    data[at : at + 4] = (99).to_bytes(4, "big")  # an nc_type that does not exist
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="the NetCDF header is damaged"):
        read_layout(path)
    assert classic.cut_records(path, 0, {"flowseq_complete": 0}) is False  # no exception: "may be damaged"
    assert int.from_bytes(path.read_bytes()[4:8], "big") == 0  # the record count was cut all the same


def _blocks_or_skip(fd: int, offset: int, length: int) -> None:
    """``_preallocate`` on Linux, where the C library has fallocate; skip where the file system has none."""
    if sys.platform.startswith("linux"):
        assert classic._fallocate() is not None  # glibc and musl both have it: a broken binding fails here
    code = classic._preallocate(fd, offset, length)
    if code in (errno.EOPNOTSUPP, getattr(errno, "ENOTSUP", errno.EOPNOTSUPP)) or not sys.platform.startswith("linux"):
        pytest.skip(f"no fallocate here ({errno.errorcode.get(code, code)})")
    assert code == 0


def test_preallocating_gives_a_file_its_blocks_and_keeps_its_size(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"0123456789")
    fd = os.open(path, os.O_RDWR)
    try:
        before = os.fstat(fd).st_blocks
        _blocks_or_skip(fd, 4096, 2**20)
        st = os.fstat(fd)
    finally:
        os.close(fd)
    assert st.st_size == 10  # the size is the data's, not the blocks'
    assert (st.st_blocks - before) * 512 >= 2**20  # 512-byte units (POSIX): the MiB asked for, at least
    assert path.read_bytes() == b"0123456789"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fallocate is Linux's")
def test_preallocating_reports_the_kernels_errors(tmp_path):
    # errors the kernel gives whatever the file system: the errno must come back, not 0
    r, w = os.pipe()
    try:
        assert classic._preallocate(w, 0, 4096) == errno.ESPIPE  # a pipe: one of _NO_FALLOCATE
    finally:
        os.close(r)
        os.close(w)
    fd = os.open(tmp_path / "f", os.O_RDWR | os.O_CREAT)
    os.close(fd)
    assert classic._preallocate(fd, 0, 4096) == errno.EBADF
    assert errno.ESPIPE in classic._NO_FALLOCATE and errno.ENOSPC not in classic._NO_FALLOCATE


@pytest.mark.parametrize("code, calls", [(errno.EOPNOTSUPP, 1), (errno.ENOSPC, 3)])
def test_records_are_written_whatever_preallocating_answers(tmp_path, monkeypatch, code, calls):
    # a file system without fallocate is asked once; a refusal of another kind (no space for the whole
    # block: the write may still fit, or report the error itself) is asked again at the next block
    n = 3000
    times, x, v = _states(n, 6)
    asked = []

    def refusing(fd, offset, length):
        asked.append((offset, length))
        return code

    monkeypatch.setattr(classic, "_preallocate", refusing)
    w = TrajectoryWriter(tmp_path / "t.nc", n)
    block = w.new_block(2)
    for j0 in (0, 2, 4):
        _append(w, block, j0, 2, times, x, v, direct=False)
    path = w.close()
    _check_file(path, times, x, v)
    assert len(asked) == calls
    layout = read_layout(path)
    assert asked[0] == (layout.base, 2 * layout.recsize)  # the block's own bytes


def test_a_block_that_fails_to_be_written_leaves_no_size_and_no_blocks_behind(tmp_path, monkeypatch):
    # the block's blocks are allocated, then its write fails (as a full disk would fail it): the file keeps
    # the size of the records before (fallocate kept it), and the blocks past it are given back
    n = 20_000  # 960 008-byte records
    times, x, v = _states(n, 3)
    w = TrajectoryWriter(tmp_path / "t.nc", n, flush_every=1)
    block = w.new_block(2)
    _append(w, block, 0, 1, times, x, v, direct=False)
    size = w.part.stat().st_size
    layout = read_layout(w.part)
    assert size == layout.base + layout.recsize
    before = w.part.stat().st_blocks  # 512-byte units (POSIX)
    allocated = []
    real = classic._preallocate

    def noting(fd, offset, length):
        code = real(fd, offset, length)
        allocated.append((code, os.fstat(fd).st_blocks))
        return code

    real_pwrite = os.pwrite

    def failing(fd, data, offset):  # the records' bytes fail; the header (the failure path's) does not
        if offset >= size:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_pwrite(fd, data, offset)

    monkeypatch.setattr(classic, "_preallocate", noting)
    monkeypatch.setattr(os, "pwrite", failing)
    with pytest.raises(WriteError, match=r"no space left on the device.*the 1 complete observation"):
        _append(w, block, 1, 2, times, x, v, direct=False)
    st = w.part.stat()
    assert st.st_size == size  # not the end of the failed block, as a size-changing fallocate would leave
    ((code, held),) = allocated
    if code == 0:  # where the file system allocates: it held the block's two records, and gave them back
        assert (held - before) * 512 >= 2 * layout.recsize - 2 * ALIGN
        assert (st.st_blocks - before) * 512 <= 2 * ALIGN
