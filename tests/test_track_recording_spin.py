"""The block recorder (issue 15) carries the spin of a FluidForces with torque (issue 16): three more components.

Memory and file must hold the same numbers for any block size, the
in-memory variables are views of the one block, and the writer takes a
block of spin as it takes positions and velocities.
"""

from __future__ import annotations

import numpy as np
import pytest

import flowseq
from flowseq.tracking import record
from flowseq.tracking.outputs import SPIN_VARIABLES, TrajectoryWriter, open_trajectories

STATE = ("x", "y", "z", "vx", "vy", "vz")


def _forces() -> flowseq.FluidForces:
    """Solid-body rotation about z (vorticity 2) in a thin slab region, Stokes drag, with torque."""
    grid = flowseq.Grid((-1, -1, -0.1), (1, 1, 0.1), (20, 20, 2))
    x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    field = flowseq.make_field(grid, {"U_fluid": np.stack([-y, x, 0 * x], axis=-1)})
    region = flowseq.Block(-1, 1, -1, 1, -0.1, 0.1)
    return flowseq.FluidForces(field, flowseq.Stokes(1e-6, 1000.0), region=region, torque=True)


def _start():
    rng = np.random.default_rng(16)
    return rng.uniform(-0.5, 0.5, (5, 3)) * [1, 1, 0.1], 1e-4


@pytest.mark.parametrize("flush_every", [1, 4, 100])
@pytest.mark.parametrize("every", [1, 3])
def test_the_spin_in_memory_and_in_the_file_agree_for_any_block_size(tmp_path, flush_every, every):
    ff = _forces()
    x0, rad = _start()
    kw = dict(t_end=0.17, dt=0.01, output_every=every, gravity=(0, 0, 0))
    memory = flowseq.track(ff, x0, None, rad, 2500.0, **kw)
    stored = flowseq.track(ff, x0, None, rad, 2500.0, output=tmp_path / "t.nc", flush_every=flush_every, **kw)
    assert memory["wz"].values[:, -1].min() > 0  # spun up towards half the vorticity
    for name in ("time",) + STATE + SPIN_VARIABLES:
        np.testing.assert_array_equal(stored[name].values, memory[name].values)
    np.testing.assert_array_equal(memory["wz"].values[:, 0], 0.0)  # from rest
    stored.close()


def test_the_in_memory_spin_is_a_view_of_the_recorded_block():
    ff = _forces()
    x0, rad = _start()
    tr = flowseq.track(ff, x0, None, rad, 2500.0, t_end=0.05, dt=0.01, gravity=(0, 0, 0))
    base = tr["x"].variable._data
    while getattr(base, "base", None) is not None:
        base = base.base
    for name in STATE + SPIN_VARIABLES:
        assert np.shares_memory(tr[name].values, base), name
    assert base.size == 9 * tr.sizes["obs"] * tr.sizes["trajectory"]


def test_a_block_of_spin_is_written_as_single_observations_are(tmp_path):
    n, k = 4, 5
    rng = np.random.default_rng(3)
    times = np.arange(k) * 0.1
    pos, vel, spin = (rng.normal(size=(k, n, 3)) for _ in range(3))
    with TrajectoryWriter(tmp_path / "single.nc", n, flush_every=3, spin=True) as w:
        for j in range(k):
            w.append(times[j], pos[j], vel[j], spin=spin[j])
    with TrajectoryWriter(tmp_path / "blocks.nc", n, flush_every=3, spin=True) as w:
        by_c = [np.ascontiguousarray(a.transpose(2, 0, 1)) for a in (pos, vel, spin)]
        w.append(times[:3], *(a[:, :3] for a in by_c[:2]), spin=by_c[2][:, :3])
        w.append(times[3:], *(a[:, 3:] for a in by_c[:2]), spin=by_c[2][:, 3:])
    single, blocks = open_trajectories(tmp_path / "single.nc"), open_trajectories(tmp_path / "blocks.nc")
    for c, name in enumerate(SPIN_VARIABLES):
        np.testing.assert_array_equal(single[name].values, spin[:, :, c].T)
        np.testing.assert_array_equal(blocks[name].values, spin[:, :, c].T)
    single.close(), blocks.close()


def test_a_spin_writer_and_recorder_refuse_a_missing_spin(tmp_path):
    with TrajectoryWriter(tmp_path / "w.nc", 2, spin=True) as w:
        with pytest.raises(ValueError, match="records the spin: append needs spin="):
            w.append(0.0, np.zeros((2, 3)), np.zeros((2, 3)))
    rec = record.Recorder(
        None, None, np.ones(2), np.ones(2), n_records=1, force=False, flush_every=1, units=("m", "s"), attrs={},
        spin=True,
    )  # fmt: skip
    with pytest.raises(ValueError, match="records the spin: Recorder.record needs spin="):
        rec.record(0.0, np.zeros((2, 3)), np.zeros((2, 3)))


def test_a_block_with_spin_holds_fewer_records_within_the_same_bytes():
    assert (
        record._block_size(12, 20_000) == 4 and record._block_size(12, 20_000, 9) == 2
    )  # 4 MiB: 4 records of 6 components, 2 of 9
