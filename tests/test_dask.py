"""Dask support: chunked drag and tracking give the in-process answers exactly.

The reference for every dask result is the same computation done in one
call in this process (``DragForce.compute`` / ``flowseq.track`` over all the
particles): particles are independent, so the chunked answers must be equal
bit for bit.  One LocalCluster (2 worker processes, 1 thread each) serves the
whole module, so the pickled drags really cross a process boundary.
"""

from __future__ import annotations

import functools
import inspect
import os
import pickle
import sys

import numpy as np
import pytest
import xarray as xr

pytest.importorskip("dask.array")
pytest.importorskip("distributed")

import dask  # noqa: E402
import dask.array as da  # noqa: E402

from flowseq import MRF, Block, Cylinder, DragForce, Grid, SchillerNaumann, make_field, open_sequence, track  # noqa: E402
from flowseq.distributed import client_for, compute_dask, is_dask_collection, track_dask  # noqa: E402
from flowseq.distributed.shipping import HELD, Shipment, shipment_of  # noqa: E402
from flowseq.errors import FlowseqError, OutputExistsError, ParticleInputError, SequenceError  # noqa: E402
from flowseq.io.writer import open_frame_writer  # noqa: E402
from flowseq.sequence import sequence_from_dataset  # noqa: E402

LAW = SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
REGION = Block(0.0, 1.0, 0.0, 1.0, 0.0, 1.0)
DRAG_REGION = Cylinder("z", 0.5, 0.5, 0.4, 0.05, 0.95)  # particles outside it get exactly zero
TRACK = dict(t_end=0.03, dt=0.01, gravity=(0.0, 0.0, -9.81))
PERIOD = 1.5
TIMES = (0.0, 0.5, 1.0)


_ENV_BEFORE: dict = {}


@pytest.fixture(scope="module")
def client():
    _ENV_BEFORE.update({k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "FLOWSEQ_NUMBA_THREADS")})
    c = client_for("local", n_workers=2)
    yield c
    c.close()


@pytest.fixture(autouse=True)
def _drop_rebuilt():
    """Close what a test unpickled from shipments in this process (sequences keep files and a thread)."""
    yield
    HELD.clear()


@pytest.fixture(scope="module")
def grid():
    return Grid.from_region(REGION, 0.125)


def _velocity(grid, seed):
    return np.random.default_rng(seed).normal(size=grid.shape + (3,))


@pytest.fixture(scope="module")
def steady_drag(grid):
    return DragForce(make_field(grid, {"U_fluid": _velocity(grid, 1)}), LAW, region=DRAG_REGION)


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory, grid):
    """Three random frames at t = 0, 0.5, 1 with a period of 1.5 (the last blends back into the first)."""
    path = tmp_path_factory.mktemp("seq") / "seq.nc"
    with open_frame_writer(path, grid, {"U_fluid": 3}, attrs={"period": PERIOD}) as w:
        for k, t in enumerate(TIMES):
            w.write(t, {"U_fluid": _velocity(grid, 10 + k)})
    return path


@pytest.fixture(scope="module")
def seq_drag(seq_path):
    seq = open_sequence(seq_path, periodic=True)
    yield DragForce(seq, LAW, region=DRAG_REGION)
    seq.close()


def _particles(n, seed=7):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, (n, 3)), rng.normal(0.0, 0.5, (n, 3)), rng.uniform(1e-4, 2e-3, n)


# ---------------------------------------------------------------------------
# detection


def test_is_dask_collection():
    a = np.zeros((4, 3))
    assert not is_dask_collection(a)
    assert not is_dask_collection([[0.0, 0.0, 0.0]])
    assert not is_dask_collection(xr.DataArray(a))
    assert is_dask_collection(da.zeros((4, 3)))
    assert is_dask_collection(xr.DataArray(da.zeros((4, 3))))


# ---------------------------------------------------------------------------
# compute_dask


def test_compute_dask_steady_uneven_chunks(client, steady_drag):
    pos, vel, rad = _particles(3001)
    ref = steady_drag.compute(pos, vel, rad)
    assert (ref == 0).all(axis=1).any() and (ref != 0).any(axis=1).any()  # both inside and outside the cylinder
    # positions set the chunks; velocities come chunked otherwise (also across the components), radii as numpy
    p = da.from_array(pos, chunks=((1000, 7, 1500, 494), (3,)))
    v = da.from_array(vel, chunks=((2000, 1001), (2, 1)))
    forces = compute_dask(steady_drag, p, v, rad)
    assert forces.chunks == ((1000, 7, 1500, 494), (3,))
    assert forces.dtype == np.float64
    assert np.array_equal(forces.compute(), ref)


def test_compute_dask_steady_field_opened_lazily(client, grid, tmp_path):
    """A steady field read lazily by the flowseq engine ships to the workers (they open the file again)."""
    from flowseq import write_field

    path = tmp_path / "u.nc"
    write_field(make_field(grid, {"U_fluid": _velocity(grid, 1)}), path)
    pos, vel, rad = _particles(1200, seed=5)
    with xr.open_dataset(path, engine="flowseq") as field:
        drag = DragForce(field, LAW, region=DRAG_REGION)
        ref = drag.compute(pos, vel, rad)
        forces = compute_dask(drag, da.from_array(pos, chunks=(400, 3)), vel, rad)
        assert np.array_equal(forces.compute(), ref)
    assert (ref != 0).any()


def test_compute_dask_float32_and_dataarray(client, steady_drag):
    pos, vel, rad = _particles(500, seed=3)
    pos32 = pos.astype(np.float32)
    ref = steady_drag.compute(pos32, vel.astype(np.float32), rad.astype(np.float32))
    p = xr.DataArray(da.from_array(pos32, chunks=(128, 3)), dims=("particle", "xyz"))
    forces = compute_dask(
        steady_drag, p, da.from_array(vel.astype(np.float32), chunks=(128, 3)), rad.astype(np.float32)
    )
    assert np.array_equal(forces.compute(), ref)


def test_compute_dask_local_scheduler(steady_drag):
    # with dask's threaded scheduler the drag itself is used, no cluster involved
    pos, vel, rad = _particles(2500, seed=5)
    ref = steady_drag.compute(pos, vel, rad)
    with dask.config.set(scheduler="threads"):
        forces = compute_dask(steady_drag, da.from_array(pos, chunks=(600, 3)), vel, rad)
        assert np.array_equal(forces.compute(), ref)


@pytest.mark.parametrize("t", [0.25, 1.0, 1.2, 3.7, -0.4], ids=["between", "frame", "closing", "wrapped", "negative"])
def test_compute_dask_periodic_sequence(client, seq_drag, t):
    pos, vel, rad = _particles(1200, seed=11)
    ref = seq_drag.compute(pos, vel, rad, time=t)
    forces = compute_dask(seq_drag, da.from_array(pos, chunks=(500, 3)), vel, rad, time=t)
    assert np.array_equal(forces.compute(), ref)


def test_workers_unpickle_the_drag_once(client, seq_path):
    # 3 calls of 4 chunks each on 2 workers: each worker process unpickles the drag (reopens its sequence) once
    with open_sequence(seq_path, periodic=True) as seq:
        drag = DragForce(seq, LAW, region=DRAG_REGION)
        pos, vel, rad = _particles(400, seed=2)
        p = da.from_array(pos, chunks=(100, 3))
        for t in (0.1, 0.2, 0.3):
            assert np.array_equal(
                compute_dask(drag, p, vel, rad, time=t).compute(), drag.compute(pos, vel, rad, time=t)
            )
        token = shipment_of(drag).token
        built = client.run(lambda: __import__("flowseq.distributed.shipping").distributed.shipping.HELD.built[token])
        assert sum(built.values()) >= 1 and all(n <= 1 for n in built.values()), built
        held = client.run(lambda: __import__("flowseq.distributed.shipping").distributed.shipping.HELD.tokens())
        assert any(token in tokens for tokens in held.values())
        assert len(shipment_of(drag)._ticket.futures) == 1  # scattered once for the three calls


@pytest.mark.skipif(
    "compute_dask" not in inspect.getsource(DragForce.compute),
    reason="DragForce.compute has no dask dispatch yet (the lead adds the hook from the dask report)",
)
def test_drag_compute_dispatches_to_dask(client, steady_drag):
    pos, vel, rad = _particles(1000, seed=4)
    forces = steady_drag.compute(da.from_array(pos, chunks=(300, 3)), vel, rad)
    assert is_dask_collection(forces)
    assert np.array_equal(forces.compute(), steady_drag.compute(pos, vel, rad))


def test_compute_dask_particle_error_names_global_index(client, steady_drag):
    pos, vel, rad = _particles(3000, seed=9)
    rad[2345] = -1e-3
    with pytest.raises(ParticleInputError, match="particle 2345: radius"):
        steady_drag.compute(pos, vel, rad)
    forces = compute_dask(steady_drag, da.from_array(pos, chunks=(1000, 3)), vel, rad)
    with pytest.raises(ParticleInputError, match="particle 2345: radius -0.001 is negative"):
        forces.compute()


def test_compute_dask_input_errors(steady_drag, seq_drag):
    pos, vel, rad = _particles(10)
    p = da.from_array(pos, chunks=(4, 3))
    with pytest.raises(ParticleInputError, match="same particles: got 10, 9 and 10 rows"):
        compute_dask(steady_drag, p, vel[:9], rad)
    with pytest.raises(ParticleInputError, match=r"radii must have shape \(N,\)"):
        compute_dask(steady_drag, p, vel, rad[:, None])
    with pytest.raises(ParticleInputError, match=r"positions must have shape \(N, 3\)"):
        compute_dask(steady_drag, p[:, :2], vel, rad)
    with pytest.raises(ParticleInputError, match="positions has unknown chunk sizes"):
        compute_dask(steady_drag, p[p[:, 0] > 0.5], vel, rad)
    with pytest.raises(FlowseqError, match="at least one dask array"):
        compute_dask(steady_drag, pos, vel, rad)
    with pytest.raises(FlowseqError, match="out= cannot be filled from dask arrays"):
        compute_dask(steady_drag, p, vel, rad, out=np.empty((10, 3)))
    with pytest.raises(FlowseqError, match="a FlowSequence needs a time"):
        compute_dask(seq_drag, p, vel, rad)
    with pytest.raises(FlowseqError, match="time must be finite"):
        compute_dask(seq_drag, p, vel, rad, time=float("nan"))
    with pytest.raises(FlowseqError, match="time must be a number, got 'soon'"):
        compute_dask(seq_drag, p, vel, rad, time="soon")
    with pytest.raises(ParticleInputError, match="radii must be an array of numbers, got dtype <U"):
        compute_dask(steady_drag, p, vel, np.array(["a"] * 10))


def test_compute_dask_mrf_needs_time(grid):
    field = make_field(grid, {"U_fluid": _velocity(grid, 1)})
    mrf = MRF(Cylinder("z", 0.5, 0.5, 0.3, 0.1, 0.9), 2.0)
    drag = DragForce(field, LAW, region=REGION, mrf=mrf)
    pos, vel, rad = _particles(10)
    with pytest.raises(FlowseqError, match="an MRF region rotates with time"):
        compute_dask(drag, da.from_array(pos, chunks=5), vel, rad)
    with dask.config.set(scheduler="sync"):
        forces = compute_dask(drag, da.from_array(pos, chunks=5), vel, rad, time=0.3)
        assert np.array_equal(forces.compute(), drag.compute(pos, vel, rad, time=0.3))


def test_thread_setting_is_checked(steady_drag, monkeypatch):
    pos, vel, rad = _particles(10)
    monkeypatch.setenv("FLOWSEQ_NUMBA_THREADS", "two")
    with dask.config.set(scheduler="sync"):  # the graph is built for the scheduler current at the call
        forces = compute_dask(steady_drag, da.from_array(pos, chunks=5), vel, rad)
        with pytest.raises(FlowseqError, match="FLOWSEQ_NUMBA_THREADS must be a whole number of threads, got 'two'"):
            forces.compute()


def test_missing_dask_is_explained(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now raises ImportError
    with pytest.raises(FlowseqError, match=r'dask support needs the optional packages .*pip install "flowseq\[dask\]"'):
        client_for("local")


# ---------------------------------------------------------------------------
# shipping: plain pickling, unpickled once per process (here, in this process)


def _roundtrip(drag):
    return pickle.loads(pickle.dumps(shipment_of(drag))).drag()


def test_shipment_token_is_one_per_drag_and_unpickled_once_per_process(steady_drag):
    shipment = shipment_of(steady_drag)
    assert isinstance(shipment, Shipment) and shipment_of(steady_drag).token == shipment.token
    assert shipment.drag() is steady_drag  # in its own process the original is used
    rebuilt = _roundtrip(steady_drag)
    assert rebuilt is not steady_drag and _roundtrip(steady_drag) is rebuilt  # once per process
    assert HELD.built[shipment.token] == 1
    pos, vel, rad = _particles(50)
    assert np.array_equal(rebuilt.compute(pos, vel, rad), steady_drag.compute(pos, vel, rad))


def test_a_factory_runs_once_per_process(grid):
    calls = []

    def factory():
        calls.append(1)
        return DragForce(make_field(grid, {"U_fluid": _velocity(grid, 1)}), LAW, region=REGION)

    shipment = shipment_of(factory)
    assert shipment.factory and shipment.drag() is shipment.drag() and len(calls) == 1
    assert shipment_of(factory).token != shipment.token  # a factory is shipped anew with each call


def test_windowed_sequence_drag_pickles(seq_path):
    seq = open_sequence(seq_path, periodic=True, window=((0.2, 0.2, 0.2), (0.6, 0.7, 0.8)), halo=1)
    drag = DragForce(seq, LAW, region=Block(0.25, 0.55, 0.25, 0.65, 0.25, 0.75))
    try:
        rebuilt = pickle.loads(pickle.dumps(drag))
        assert rebuilt.grid.isclose(seq.grid) and rebuilt.grid.shape == seq.grid.shape != (8, 8, 8)
        assert rebuilt.source.period == PERIOD and rebuilt.source is not seq
        pos, vel, rad = _particles(300, seed=12)
        pos = 0.25 + 0.3 * pos
        for t in (0.3, 1.4):
            assert np.array_equal(rebuilt.compute(pos, vel, rad, time=t), drag.compute(pos, vel, rad, time=t))
        rebuilt.source.close()
    finally:
        seq.close()


def test_drag_over_a_sequence_file_listing_frames_pickles(tmp_path, grid):
    for k, t in enumerate(TIMES):
        with open_frame_writer(tmp_path / f"f{k}.nc", grid, {"U_fluid": 3}) as w:
            w.write(t, {"U_fluid": _velocity(grid, 20 + k)})
    index = tmp_path / "run.seq"
    index.write_text("period 2.0\n" + "".join(f"{t} f{k}.nc\n" for k, t in enumerate(TIMES)))
    seq = open_sequence(index, periodic=True, time_interpolation="cubic")
    drag = DragForce(seq, LAW, region=REGION, interpolate_run=False)
    try:
        rebuilt = _roundtrip(drag)
        assert rebuilt.source.time_interpolation == "cubic" and rebuilt.interpolate_run is False
        pos, vel, rad = _particles(200, seed=13)
        for t in (0.7, 1.6, 5.1):
            assert np.array_equal(rebuilt.compute(pos, vel, rad, time=t), drag.compute(pos, vel, rad, time=t))
    finally:
        seq.close()


def test_shipped_drag_refuses_a_changed_file(tmp_path, grid):
    path = tmp_path / "seq.nc"
    for times, force in ((TIMES, False), ((0.0, 0.5, 2.0), True)):
        with open_frame_writer(path, grid, {"U_fluid": 3}, force=force) as w:
            for k, t in enumerate(times):
                w.write(t, {"U_fluid": _velocity(grid, k)})
        if not force:
            seq = open_sequence(path)
            blob = pickle.dumps(shipment_of(DragForce(seq, LAW, region=REGION)))
    try:
        with pytest.raises(SequenceError, match="differs from the one pickled: its 3 frame times differ"):
            pickle.loads(blob).drag()
    finally:
        seq.close()


def test_shipping_errors(tmp_path, grid, seq_path):
    with pytest.raises(
        FlowseqError,
        match="drag must be a flowseq.DragForce or a zero-argument callable returning a DragForce, got str",
    ):
        shipment_of("drag")
    pos, vel, rad = _particles(10)
    with pytest.raises(FlowseqError, match="compute_dask needs a flowseq.DragForce, got str"):
        compute_dask("drag", da.from_array(pos, chunks=5), vel, rad)
    copy = tmp_path / "gone.nc"
    copy.write_bytes(seq_path.read_bytes())
    seq = open_sequence(copy, periodic=True)
    try:
        blob = pickle.dumps(shipment_of(DragForce(seq, LAW, region=REGION)))
    finally:
        seq.close()
    copy.unlink()
    with pytest.raises(SequenceError, match="no such sequence file") as info:
        pickle.loads(blob).drag()  # unpickled lazily: the error comes from the task that needs the drag
    assert "its files must be at the same absolute path" in " ".join(getattr(info.value, "__notes__", []))
    # an in-memory sequence travels with its dataset
    ds = make_field(grid, {"U_fluid": np.stack([_velocity(grid, k) for k in range(3)])}, time=list(TIMES))
    mem = DragForce(sequence_from_dataset(ds), LAW, region=REGION)
    assert _roundtrip(mem).source.times.tolist() == list(TIMES)
    # a sequence built from a frame store directly does not record how to open it: it cannot travel
    from flowseq.sequence.core import FlowSequence
    from flowseq.sequence.stores import MemoryStore

    bare = DragForce(FlowSequence(MemoryStore(ds)), LAW, region=REGION)
    with pytest.raises(SequenceError, match="cannot pickle .*: it was built from a frame store directly"):
        pickle.dumps(shipment_of(bare))


# ---------------------------------------------------------------------------
# track_dask


def test_track_dask_steady_equals_track(client, steady_drag):
    pos, vel, rad = _particles(23, seed=21)
    ref = track(steady_drag, pos, vel, rad, 2500.0, **TRACK)
    got = track_dask(steady_drag, pos, vel, rad, 2500.0, client=client, chunk_size=7, **TRACK)  # 7, 7, 7, 2
    xr.testing.assert_identical(got, ref)
    assert got["trajectory"].values.tolist() == list(range(23))


def test_track_dask_sequence_dask_inputs(client, seq_drag):
    pos, vel, rad = _particles(30, seed=22)
    rho = np.linspace(1500.0, 3000.0, 30)
    kw = dict(TRACK, t_start=1.19, t_end=1.27, on_exit="stop")  # across the closing segment of the period
    ref = track(seq_drag, pos, vel, rad, rho, **kw)
    got = track_dask(
        seq_drag,
        da.from_array(pos, chunks=((11, 19), (3,))),
        vel,
        da.from_array(rad, chunks=5),
        rho,
        client=client,
        **kw,
    )
    xr.testing.assert_identical(got, ref)


def test_track_dask_factory_and_output(client, grid, tmp_path):
    field = make_field(grid, {"U_fluid": _velocity(grid, 1)})
    drag = DragForce(field, LAW, region=DRAG_REGION)
    factory = functools.partial(DragForce, field, LAW, region=DRAG_REGION)
    pos, vel, rad = _particles(9, seed=23)
    ref = track(drag, pos, vel, rad, 2000.0, output=tmp_path / "ref.nc", **TRACK)
    got = track_dask(factory, pos, vel, rad, 2000.0, client=client, chunk_size=4, output=tmp_path / "dask.nc", **TRACK)
    xr.testing.assert_identical(got.load(), ref.load())
    with pytest.raises(OutputExistsError, match="dask.nc"):
        track_dask(factory, pos, vel, rad, 2000.0, client=client, output=tmp_path / "dask.nc", **TRACK)


def test_track_dask_errors(client, steady_drag, monkeypatch):
    pos, vel, rad = _particles(12, seed=24)
    with pytest.raises(ParticleInputError, match="radii must be a number or one row per particle: positions has 12"):
        track_dask(steady_drag, pos, vel, rad[:11], 2500.0, client=client, **TRACK)
    with pytest.raises(FlowseqError, match="does not support vtk="):
        track_dask(steady_drag, pos, vel, rad, 2500.0, client=client, vtk="out", **TRACK)
    with pytest.raises(FlowseqError, match="chunk_size must be a whole number"):
        track_dask(steady_drag, pos, vel, rad, 2500.0, client=client, chunk_size=0, **TRACK)
    with pytest.raises(FlowseqError, match="needs dt="):
        track_dask(steady_drag, pos, vel, rad, 2500.0, client=client, t_end=1.0)
    with pytest.raises(FlowseqError, match="not a flowseq.DragForce|must be a flowseq.DragForce"):
        track_dask(42, pos, vel, rad, 2500.0, client=client, **TRACK)
    bad = rad.copy()
    bad[9] = 0.0
    with pytest.raises(ParticleInputError, match="radii of particle 9 is 0.0"):
        track(steady_drag, pos, vel, bad, 2500.0, **TRACK)
    with pytest.raises(ParticleInputError, match="radii of particle 9 is 0.0"):
        track_dask(steady_drag, pos, vel, bad, 2500.0, client=client, chunk_size=5, **TRACK)
    with pytest.raises(ParticleInputError, match="velocities must be one row per particle: positions has 12"):
        track_dask(steady_drag, pos, vel[:3], rad, 2500.0, client=client, **TRACK)
    with pytest.raises(ParticleInputError, match=r"positions must have shape \(N, 3\), got \(12,\)"):
        track_dask(steady_drag, pos[:, 0], vel, rad, 2500.0, client=client, **TRACK)
    with pytest.raises(ParticleInputError, match="positions is empty"):
        track_dask(steady_drag, pos[:0], None, 1e-4, 2500.0, client=client, **TRACK)
    p = da.from_array(pos, chunks=4)
    with pytest.raises(ParticleInputError, match="positions has unknown chunk sizes"):
        track_dask(steady_drag, p[p[:, 0] > 0.5], None, 1e-4, 2500.0, client=client, **TRACK)
    r = da.from_array(rad, chunks=4)
    with pytest.raises(ParticleInputError, match="radii has unknown chunk sizes"):
        track_dask(steady_drag, pos, None, r[r > -1], 2500.0, client=client, **TRACK)
    with pytest.raises(FlowseqError, match="either client= or scheduler=, not both"):
        track_dask(steady_drag, pos, vel, rad, 2500.0, client=client, scheduler="local", **TRACK)
    with pytest.raises(FlowseqError, match="the drag factory .* returned dict"):
        track_dask(dict, pos, vel, rad, 2500.0, client=client, **TRACK)
    import distributed

    def no_client():
        raise ValueError("No clients found")

    monkeypatch.setattr(distributed, "default_client", no_client)
    with pytest.raises(FlowseqError, match="track_dask needs a dask.distributed cluster"):
        track_dask(steady_drag, pos, vel, rad, 2500.0, **TRACK)


def test_track_dask_takes_one_particle_as_single_rows(client, grid):
    # as flowseq.track does: (3,) position, velocity and spin rows for one particle
    import flowseq

    field = make_field(grid, {"U_fluid": _velocity(grid, 3)})
    forces = flowseq.FluidForces(field, flowseq.Stokes(1e-3, 1000.0), region=DRAG_REGION, torque=True)
    pos, vel, _ = _particles(1, seed=26)
    spin = np.array([0.0, 0.0, 40.0])
    ref = track(forces, pos[0], vel[0], 1e-4, 2500.0, angular_velocities=spin, **TRACK)
    got = track_dask(forces, pos[0], vel[0], 1e-4, 2500.0, angular_velocities=spin, client=client, **TRACK)
    xr.testing.assert_identical(got, ref)
    assert got["wz"].values[0, 0] == 40.0


def test_track_dask_refuses_a_spin_the_forces_do_not_track_before_any_task(steady_drag, monkeypatch):
    import flowseq.distributed.track as dask_track

    monkeypatch.setattr(dask_track, "_the_client", lambda *a: pytest.fail("a cluster was asked for"))
    pos, vel, rad = _particles(4, seed=27)
    for message in (
        r"angular_velocities: only a FluidForces with torque=True tracks the particles' spin",
        r"add torque=True to the FluidForces, or leave angular_velocities out",
    ):
        with pytest.raises(ParticleInputError, match=message):
            track_dask(steady_drag, pos, vel, rad, 2500.0, angular_velocities=np.zeros((4, 3)), **TRACK)
        with pytest.raises(ParticleInputError, match=message):  # the same rule as in-process
            track(steady_drag, pos, vel, rad, 2500.0, angular_velocities=np.zeros((4, 3)), **TRACK)


# ---------------------------------------------------------------------------
# client_for


def test_local_workers_run_one_numba_thread(client):
    def threads():
        import numba

        from flowseq.distributed._tasks import kernel_guard

        with kernel_guard():  # what every flowseq task runs its kernels under
            return os.environ.get("FLOWSEQ_NUMBA_THREADS"), numba.get_num_threads()

    assert client.submit(threads, pure=False).result() == ("1", 1)
    assert set(client.nthreads().values()) == {1} and len(client.nthreads()) == 2
    assert {k: os.environ.get(k) for k in _ENV_BEFORE} == _ENV_BEFORE  # the client's environment is untouched


def test_client_for_errors():
    with pytest.raises(FlowseqError, match="must be 'local' or an address"):
        client_for("  ")
    with pytest.raises(FlowseqError, match="n_workers must be a whole number >= 1"):
        client_for("local", n_workers=0)
    with pytest.raises(FlowseqError, match="n_workers=2 is for --dask local"):
        client_for("tcp://127.0.0.1:8786", n_workers=2)
    with pytest.raises(FlowseqError, match="cannot reach the dask scheduler at tcp://127.0.0.1:9"):
        client_for("127.0.0.1:9", timeout=1)
