"""Recording of the tracker in blocks (issue 15): the file's layout in memory, blocks to the file, one expm1.

The recorder copies each recorded state into blocks laid out as the file
is (one ``(obs, trajectory)`` array per component); in memory the returned
dataset is made of views of that block, to a file each block is appended
in one piece.  Everything here is compared exactly: the same numbers are
only moved, never recomputed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq import Block, DragForce, Grid, make_field, track
from flowseq.kernels import integrate
from flowseq.tracking.classic import RecordFile
from flowseq.tracking.loop import _n_records, _recorded
from flowseq.tracking.outputs import TrajectoryWriter, open_trajectories, part_path, trajectory_dataset

STATE = ("x", "y", "z", "vx", "vy", "vz")
INNER = Block(0.1, 0.9, 0.1, 0.9, 0.1, 0.9)


def _drag():
    grid = Grid.from_region(Block(0, 1, 0, 1, 0, 1), 0.1)
    x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    u = np.stack([0.3 * np.sin(np.pi * x) * np.cos(np.pi * y), -0.3 * np.cos(np.pi * x) * np.sin(np.pi * y), 0 * z], -1)
    return DragForce(make_field(grid, {"U_fluid": u}), flowseq.SchillerNaumann(1e-6, 1000.0), region=INNER)


def _particles(n=60, seed=5):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.15, 0.85, (n, 3)), rng.uniform(20e-6, 300e-6, n)


def test_record_count_follows_the_recording_rule():
    for n_steps in range(13):
        for every in range(1, 6):
            made = 1 + sum(_recorded(k, n_steps, every) for k in range(1, n_steps + 1))
            assert _n_records(n_steps, every) == made, (n_steps, every)


@pytest.mark.parametrize("every, obs", [(1, 24), (5, 6), (7, 5), (100, 2)])
def test_a_run_records_the_announced_states(every, obs):
    x0, rad = _particles(10)
    ds = track(_drag(), x0, None, rad, 2500.0, t_end=0.23, dt=0.01, output_every=every)  # 23 steps
    assert ds.sizes["obs"] == obs
    assert ds["time"].values[-1] == pytest.approx(0.23) and np.isfinite(ds["x"].values).all()


def test_trajectory_dataset_by_component_uses_the_arrays_as_they_are():
    rng = np.random.default_rng(0)
    times = np.arange(4) * 0.5
    pos, vel = rng.normal(size=(4, 7, 3)), rng.normal(size=(4, 7, 3))
    classic = trajectory_dataset(times, pos, vel, radii=np.ones(7))
    pos_c, vel_c = np.ascontiguousarray(pos.transpose(2, 0, 1)), np.ascontiguousarray(vel.transpose(2, 0, 1))
    blocked = trajectory_dataset(times, pos_c, vel_c, radii=np.ones(7), by_component=True)
    xr.testing.assert_identical(blocked, classic)
    for c, name in enumerate(STATE):
        source = pos_c[c] if c < 3 else vel_c[c - 3]
        assert np.shares_memory(blocked[name].values, source), name  # no copy


def test_block_appends_write_the_same_file_as_single_ones(tmp_path):
    rng = np.random.default_rng(1)
    n, k = 5, 7
    times = 0.1 * np.arange(k)
    pos, vel = rng.normal(size=(k, n, 3)), rng.normal(size=(k, n, 3))
    exits = np.where(rng.random(n) < 0.5, 0.3, np.nan)
    with TrajectoryWriter(tmp_path / "single.nc", n, flush_every=3) as w:
        for j in range(k):
            w.append(times[j], pos[j], vel[j], exits)
    with TrajectoryWriter(tmp_path / "blocks.nc", n, flush_every=3) as w:
        w.append(times[0], pos[0], vel[0])  # one observation, then blocks of 3 and 3 (the first one mixed)
        for j0, j1 in ((1, 3), (3, 4), (4, 7)):
            w.append(times[j0:j1], pos[j0:j1].transpose(2, 0, 1), vel[j0:j1].transpose(2, 0, 1), exits)
    a, b = open_trajectories(tmp_path / "single.nc"), open_trajectories(tmp_path / "blocks.nc")
    xr.testing.assert_identical(a.load(), b.load())
    np.testing.assert_array_equal(b["x"].values.T, pos[:, :, 0])
    a.close(), b.close()


def test_a_block_of_the_wrong_shape_is_refused(tmp_path):
    with TrajectoryWriter(tmp_path / "w.nc", 4) as w:
        with pytest.raises(
            ValueError, match=r"a block of 2 observations needs positions and velocities of shape \(3, 2, 4\)"
        ):
            w.append([0.0, 0.1], np.zeros((2, 4, 3)), np.zeros((2, 4, 3)))


@pytest.mark.parametrize("flush_every", [1, 4, 100])
@pytest.mark.parametrize("every", [1, 3])
def test_memory_and_file_agree_for_any_block_size(tmp_path, flush_every, every):
    drag = _drag()
    x0, rad = _particles()
    kw = dict(t_end=0.17, dt=0.01, output_every=every, on_exit="stop")
    memory = track(drag, x0, None, rad, 2500.0, **kw)
    out = tmp_path / "t.nc"
    stored = track(drag, x0, None, rad, 2500.0, output=out, vtk=tmp_path / "vtk", flush_every=flush_every, **kw)
    for name in ("time", "exit_time") + STATE:
        np.testing.assert_array_equal(stored[name].values, memory[name].values)
    assert len(list((tmp_path / "vtk").glob("*.vtp"))) == memory.sizes["obs"]
    stored.close()


def test_an_interrupted_fused_run_keeps_every_recorded_state(tmp_path):
    drag = _drag()
    x0, rad = _particles()
    full = track(drag, x0, None, rad, 2500.0, t_end=0.2, dt=0.01)

    def stop_at_6(k, t, x, v):
        if k == 6:
            raise KeyboardInterrupt

    out = tmp_path / "t.nc"
    with pytest.raises(KeyboardInterrupt):
        track(drag, x0, None, rad, 2500.0, t_end=0.2, dt=0.01, output=out, flush_every=4, callback=stop_at_6)
    got = open_trajectories(part_path(out))
    assert got.sizes["obs"] == 7  # states 0..6: a full block of 4 and the 3 after it
    for name in STATE:
        np.testing.assert_array_equal(got[name].values, full[name].values[:, :7])
    got.close()


def test_a_failing_first_block_stops_the_run_without_waiting_for_blocks(tmp_path, monkeypatch):
    def failing(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(RecordFile, "write", failing)
    x0, rad = _particles(8)
    with pytest.raises(OSError, match="disk full"):
        track(_drag(), x0, None, rad, 2500.0, t_end=1.0, dt=0.01, output=tmp_path / "t.nc", flush_every=1)
    assert part_path(tmp_path / "t.nc").exists()


def test_phi_psi_gives_phi1_and_psi1_bit_for_bit():
    dt = 0.01
    for beta in np.concatenate([[0.0], np.logspace(-9, 6, 301), [1e-6 / dt, 1e-2 / dt, 1e-4 / dt]]):
        phi, psi = integrate.phi_psi(beta, dt)
        z = beta * dt
        # the reference formulas, written out here
        ref_phi = -math.expm1(-z) / beta if z > 1e-8 else dt * (1.0 - 0.5 * z)
        if z > 1e-4:
            ref_psi = dt * dt * (z + math.expm1(-z)) / (z * z)
        else:
            ref_psi = dt * dt * (0.5 - z / 6.0 + z * z / 24.0)
        assert (phi, psi) == (ref_phi, ref_psi) == (integrate.phi1(beta, dt), integrate.psi1(beta, dt))


def test_blocks_smaller_than_flush_every_still_sync_every_flush_every(tmp_path, monkeypatch):
    from flowseq.tracking import record

    assert record._block_size(12, 10) == 12 and record._block_size(12, 2**20) == 1
    assert record._block_size(10, 20_000) == 2  # 4 MiB hold 4 records of 20000 particles: 2 divides 10
    monkeypatch.setattr(record, "_BLOCK_BYTES", 1)  # blocks of one record: each written at once
    out = tmp_path / "t.nc"
    seen = {}

    def peek(k, t, x, v):
        with xr.open_dataset(part_path(out), engine="netcdf4") as ds:
            seen[k] = ds.sizes["obs"]

    x0, rad = _particles(10)
    track(_drag(), x0, None, rad, 2500.0, t_end=0.1, dt=0.01, output=out, flush_every=4, callback=peek)
    # after step k, states 0..k are written; another process sees the synced ones, 4 at a time
    assert seen == {k: 4 * ((k + 1) // 4) for k in range(1, 11)}


@pytest.mark.parametrize("slow", [False, True])
def test_a_second_block_is_made_only_while_the_writer_holds_the_first(tmp_path, monkeypatch, slow):
    import threading

    from flowseq.tracking import record

    n, k = 40, 6
    made, release = [], threading.Event()
    real_new, real_write = TrajectoryWriter.new_block, RecordFile.write

    def new_block(self, capacity):
        made.append(capacity)
        return real_new(self, capacity)

    def write(self, block, direct=True):
        if slow:
            release.wait(5)  # the writer holds the block until the stepping has asked for another
        real_write(self, block, direct)

    monkeypatch.setattr(TrajectoryWriter, "new_block", new_block)
    monkeypatch.setattr(RecordFile, "write", write)
    rec = record.Recorder(
        tmp_path / "t.nc", None, np.ones(n), np.ones(n), n_records=k, force=False, flush_every=1,
        units=("m", "s"), attrs={},
    )  # fmt: skip
    rng = np.random.default_rng(2)
    x, v = rng.standard_normal((k, n, 3)), rng.standard_normal((k, n, 3))
    for j in range(k):
        rec.record(0.1 * j, x[j], v[j])
        if slow and j == 1:
            release.set()  # the second record is in a block of its own: the first was held
        if not slow:
            rec.settle()  # the writer is done with each block before the next record
    ds = rec.finish()
    assert len(made) == (2 if slow else 1) and made[0] == 1  # flush_every=1: blocks of one record
    np.testing.assert_array_equal(ds["x"].values, x[:, :, 0].T)
    np.testing.assert_array_equal(ds["vz"].values, v[:, :, 2].T)
    ds.close()


@pytest.fixture
def block_writes(monkeypatch):
    """``(writes, direct_bytes)``: each block written, ``(its end in the file, direct)``, and the bytes
    written with ``O_DIRECT`` (from the file's first page on: ``OPEN_READ = 0``)."""
    from flowseq.tracking import classic

    writes, direct_bytes = [], []
    real_write, real_direct = RecordFile.write, RecordFile._write_direct

    def write(self, block, direct=True):
        writes.append((block.offset + block.k * block.layout.recsize, direct))
        real_write(self, block, direct)

    def write_direct(self, data, origin, a, b):
        end = real_direct(self, data, origin, a, b)
        direct_bytes.append(end - a)
        return end

    monkeypatch.setattr(RecordFile, "write", write)
    monkeypatch.setattr(RecordFile, "_write_direct", write_direct)
    monkeypatch.setattr(classic, "OPEN_READ", 0)  # O_DIRECT from the first page: a small file mixes both ways
    return writes, direct_bytes


def test_a_runs_first_bytes_go_through_the_page_cache_and_the_rest_with_o_direct(tmp_path, monkeypatch, block_writes):
    from flowseq.tracking import classic, record

    n, k = 300, 7  # records of 8 + 48 * 300 bytes, one a block (flush_every=1)
    writes, direct_bytes = block_writes
    rec = record.Recorder(
        tmp_path / "t.nc", None, np.ones(n), np.ones(n), n_records=k, force=False, flush_every=1,
        units=("m", "s"), attrs={},
    )  # fmt: skip
    layout = rec.writer._records.layout
    takes_direct = rec.writer._records.direct_fd >= 0  # (tmpfs takes no O_DIRECT)
    monkeypatch.setattr(record, "PAGED_BYTES", layout.base + 3 * layout.recsize)  # the first three records
    rng = np.random.default_rng(8)
    x, v = rng.standard_normal((k, n, 3)), rng.standard_normal((k, n, 3))
    for j in range(k):
        rec.record(0.1 * j, x[j], v[j])
    ds = rec.finish()
    ends = [layout.base + (j + 1) * layout.recsize for j in range(k)]
    # three through the page cache, then O_DIRECT, and the run's last block through the page cache again
    assert writes == [(e, j >= 3 and j < k - 1) for j, e in enumerate(ends)]
    if takes_direct:  # the three blocks' whole pages
        assert sum(direct_bytes) >= 3 * (layout.recsize - 2 * classic.ALIGN)
    np.testing.assert_array_equal(ds["x"].values, x[:, :, 0].T)
    np.testing.assert_array_equal(ds["vy"].values, v[:, :, 1].T)
    np.testing.assert_array_equal(ds["time"].values, 0.1 * np.arange(k))
    ds.close()


@pytest.mark.parametrize("budget", [0, 2**62])
def test_by_default_the_page_cache_takes_what_the_kernel_leaves_dirty_without_writing_back(
    tmp_path, monkeypatch, block_writes, budget
):
    from flowseq.tracking import record

    n, k = 300, 5
    writes, _ = block_writes
    assert record.PAGED_BYTES is None  # the default: the kernel's budget, read when the file is made
    asked = []
    monkeypatch.setattr(record, "dirty_budget", lambda: asked.append(1) or budget)
    rec = record.Recorder(
        tmp_path / "t.nc", None, np.ones(n), np.ones(n), n_records=k, force=False, flush_every=1,
        units=("m", "s"), attrs={},
    )  # fmt: skip
    x = np.random.default_rng(9).standard_normal((k, n, 3))
    for j in range(k):
        rec.record(0.1 * j, x[j], x[j])
    rec.finish().close()
    assert asked == [1]  # once a run
    # no budget: every block but the run's last with O_DIRECT; a budget past the file: none
    assert [direct for _, direct in writes] == [budget == 0 and j < k - 1 for j in range(k)]
