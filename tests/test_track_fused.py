"""The fused tracking step (issue 15): same trajectories as the unfused path, exits, recording, threads.

The unfused path (``DragForce.compute`` + the numpy linearisation of
:mod:`flowseq.tracking.model`) still serves any drag object that is not a
DragForce; wrapping a DragForce in a proxy sends it there, so both paths run
on the same field.  They share every formula (the kernels' per-particle
bodies), so they agree to round-off: the tolerance below is 1e-12 of the
scale of each variable (a few units of the last place after a hundred
steps, where the sums are formed in a different order).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import flowseq
from flowseq import Block, DragForce, Grid, make_field, track
from flowseq.errors import MeshCheckError
from flowseq.kernels.laws import ln_slope_array
from flowseq.status import EXITED, STOPPED, StatusCode
from flowseq.tracking import sample_drag, seed_particles
from flowseq.tracking.classic import RecordFile
from flowseq.tracking.model import FusedModel

NU = 1e-6
RHO_F = 1000.0
STATE = ("x", "y", "z", "vx", "vy", "vz")


class Proxy:
    """A stand-in for a DragForce (not one): ``track`` takes its unfused path."""

    def __init__(self, drag):
        self._drag = drag

    def __getattr__(self, name):
        return getattr(self._drag, name)


def _vortex(dtype=np.float64, rho=False):
    grid = Grid.from_region(Block(0, 1, 0, 1, 0, 1), 0.05)
    x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    u = np.stack(
        [0.3 * np.sin(np.pi * x) * np.cos(np.pi * y), -0.3 * np.cos(np.pi * x) * np.sin(np.pi * y), 0.1 * z], -1
    )
    fields = {"U_fluid": u.astype(dtype)}
    if rho:
        fields["rho_fluid"] = (1000.0 + 50.0 * z).astype(dtype)
    return make_field(grid, fields)


def _particles(n=500, lo=0.15, hi=0.85, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, 3)), rng.uniform(20e-6, 300e-6, n)


def _close(a, b):
    for name in STATE + ("exit_time",):
        got, want = a[name].values, b[name].values
        assert np.array_equal(np.isnan(got), np.isnan(want)), name
        fin = np.isfinite(want)
        scale = max(np.abs(want[fin]).max(initial=0.0), 1e-300)
        np.testing.assert_allclose(got[fin], want[fin], rtol=0, atol=1e-12 * scale, err_msg=name)


INNER = Block(0.1, 0.9, 0.1, 0.9, 0.1, 0.9)


def _case(name: str):
    """``(drag, particles, track keywords)`` of case ``name``, built when a test asks for it.

    Not at collection: the periodic case opens the bundled sample, whose
    frames a prefetch thread then reads with netCDF-C while other tests call
    it unlocked (a bus error in netCDF-C once, in the first test after
    collection); only that case opens it, and its test closes it.
    """
    sn = flowseq.SchillerNaumann(NU, RHO_F)
    x0, rad = _particles()
    x0[:5] = 0.05  # outside the region from the start
    kw = dict(t_end=0.4, dt=0.01)
    if name in ("steady", "stop"):
        steady = DragForce(_vortex(), sn, region=INNER)
        if name == "steady":
            return steady, (x0, steady.fluid_velocity(x0), rad, 2500.0), kw
        return steady, (x0, None, rad, 2500.0), dict(kw, on_exit="stop", output_every=3)
    if name == "float32-bin":
        law = flowseq.HaiderLevenspiel(NU, RHO_F, sphericity=0.7)
        f32 = DragForce(_vortex(np.float32), law, region=INNER, interpolate_run=False, attenuate=0.5)
        return f32, (x0, None, rad, 2500.0), kw
    if name == "buoyancy":
        rho = DragForce(_vortex(rho=True), flowseq.Dallavalle(NU, 0.0), region=INNER, use_density_field=True)
        return rho, (x0, None, rad, 1200.0), dict(kw, buoyancy=True)
    if name == "periodic":
        transient = sample_drag()
        xs, _, rs = seed_particles(Block(0.02, 0.30, 0.01, 0.15, 0.01, 0.11), 300, (40e-6, 160e-6), seed=1)
        return transient, (xs, transient.fluid_velocity(xs, 1.9), rs, 2500.0), dict(t_start=1.9, t_end=2.3, dt=0.013)
    assert name == "mrf", name
    grid = Grid.from_region(Block(-1, 1, -1, 1, -1, 1), 0.25)
    x, y, _ = np.meshgrid(*grid.centers(), indexing="ij")
    mrf = flowseq.MRF(flowseq.Cylinder("z", 0.0, 0.0, 0.8, -0.5, 0.5), 2.0, velocity="relative")
    field = make_field(grid, {"U_fluid": np.stack([0.1 * y, -0.1 * x, 0 * x], -1)})
    rot = DragForce(field, sn, region=Block(-0.9, 0.9, -0.9, 0.9, -0.9, 0.9), mrf=mrf)
    xm = x0 * 1.7 - 0.85
    return rot, (xm, rot.fluid_velocity(xm, 0.0), rad, 2500.0), dict(t_end=0.2, dt=0.005, output_every=4)


@pytest.mark.parametrize("name", ["steady", "stop", "float32-bin", "buoyancy", "periodic", "mrf"])
def test_fused_step_equals_the_unfused_path(name):
    drag, particles, kw = _case(name)
    try:
        assert FusedModel.usable(drag) and not FusedModel.usable(Proxy(drag))
        _close(track(drag, *particles, **kw), track(Proxy(drag), *particles, **kw))
    finally:
        if hasattr(drag.source, "close"):  # the sample's sequence: its prefetch thread stopped
            drag.source.close()


@pytest.mark.parametrize(
    "law",
    [
        flowseq.SchillerNaumann(NU, RHO_F),
        flowseq.ConstantCd(0.5, NU, RHO_F),
        flowseq.Stokes(NU, RHO_F),
        flowseq.Dallavalle(NU, RHO_F),
        flowseq.HaiderLevenspiel(NU, RHO_F, sphericity=0.6),
    ],
    ids=lambda law: type(law).__name__,
)
def test_closed_form_slope_is_the_derivative_of_cd_re(law):
    re = np.logspace(-4, 5, 200)
    re = re[np.abs(re - 989.0) > 50]  # away from Schiller-Naumann's kink
    got = np.empty_like(re)
    ln_slope_array(law.kernel_code, law.kernel_params, re, got)
    d = 1e-3  # Richardson-extrapolated central difference: error O(d^4)
    f = law.cd_times_re

    def central(h):
        return (np.log(f(re * math.exp(h))) - np.log(f(re * math.exp(-h)))) / (2 * h)

    np.testing.assert_allclose(got, (4 * central(d / 2) - central(d)) / 3, atol=1e-9)


def test_closed_form_slope_limits():
    out = np.empty(3)
    re = np.array([0.0, 1e7, np.inf])
    ln_slope_array(flowseq.SchillerNaumann().kernel_code, np.zeros(4), re, out)
    assert out.tolist() == [0.0, 1.0, 1.0]  # Stokes limit, Newton branch of the max, inviscid
    ln_slope_array(flowseq.Stokes().kernel_code, np.zeros(4), re, out)
    assert out.tolist() == [0.0, 0.0, 1.0]


def _stream(speed=1.0):
    grid = Grid.from_region(Block(0, 1, 0, 1, 0, 1), 0.1)
    u = np.zeros(grid.shape + (3,))
    u[..., 0] = speed
    return DragForce(make_field(grid, {"U_fluid": u}), flowseq.Stokes(NU, RHO_F), region=Block(0, 0.5, 0, 1, 0, 1))


@pytest.mark.parametrize("on_exit", ["continue", "stop"])
def test_exit_is_recorded_at_the_step_it_happens(on_exit):
    # a tracer moving with the stream at 1 m/s from x = 0.1 is first outside x <= 0.5 after step 14 (x = 0.52)
    drag = _stream()
    x0 = np.array([[0.1, 0.5, 0.5], [0.2, 0.5, 0.5]])
    ds = track(drag, x0, [[1.0, 0, 0]] * 2, 1e-6, RHO_F, t_end=0.6, dt=0.03, gravity=(0, 0, 0), on_exit=on_exit)
    t = ds["time"].values
    assert ds["exit_time"].values == pytest.approx([t[14], t[11]], abs=1e-12)
    x = ds["x"].values[0]
    np.testing.assert_allclose(x[:15], 0.1 + t[:15], atol=1e-9)
    if on_exit == "stop":
        assert np.all(x[14:] == x[14]) and np.all(ds["vx"].values[0, 14:] == 0.0)
    else:
        np.testing.assert_allclose(x, 0.1 + t, atol=1e-9)  # goes on ballistically: no gravity, no drag outside


def test_status_codes_of_the_fused_step():
    drag = _stream()
    p = flowseq.tracking.validate.check_particles(
        [[0.49, 0.5, 0.5], [0.1, 0.5, 0.5], [0.7, 0.5, 0.5]], None, 1e-6, RHO_F
    )
    model = flowseq.tracking.model.Model(drag, p.radii, p.mass, p.density, np.zeros(3), False)
    exit_time = np.full(3, np.nan)
    fused = FusedModel(model, True, exit_time)
    x, v = p.positions, np.array([[1.0, 0, 0]] * 3)
    assert fused.first_exits(x, v, 0.0) == 1 and v[2].tolist() == [0, 0, 0]
    xo, vo = np.empty_like(x), np.empty_like(v)
    assert fused.step(x, v, 0.0, 0.02, xo, vo) == 1
    assert fused.status.tolist() == [EXITED, StatusCode.OK, STOPPED]
    assert exit_time.tolist()[0] == 0.02 and exit_time[2] == 0.0 and np.isnan(exit_time[1])
    assert xo[2].tolist() == x[2].tolist() and vo[0].tolist() == [0, 0, 0]


def test_drag_errors_name_the_particle_as_compute_does():
    drag = DragForce(_vortex(), flowseq.SchillerNaumann(NU, RHO_F), region=INNER, check_mesh=True)
    x0, rad = _particles(20)
    rad[7] = 0.2  # larger than the 0.05 bins
    with pytest.raises(MeshCheckError, match=r"check_mesh: particle 7 in the region has diameter 0.4"):
        track(drag, x0, None, rad, 2500.0, t_end=0.02, dt=0.01)


@pytest.mark.parametrize("every", [1, 3])
def test_recording_with_and_without_a_file_is_equal(tmp_path, every):
    drag = DragForce(_vortex(), flowseq.SchillerNaumann(NU, RHO_F), region=INNER)
    x0, rad = _particles(200)
    kw = dict(t_end=0.2, dt=0.01, output_every=every, on_exit="stop")
    memory = track(drag, x0, None, rad, 2500.0, **kw)
    stored = track(drag, x0, None, rad, 2500.0, output=tmp_path / "t.nc", vtk=tmp_path / "vtk", **kw)
    for name in ("time", "exit_time") + STATE:
        np.testing.assert_array_equal(stored[name].values, memory[name].values)
    assert len(list((tmp_path / "vtk").glob("*.vtp"))) == memory.sizes["obs"]
    stored.close()


def test_states_handed_to_a_callback_stay_as_they_were():
    drag = DragForce(_vortex(), flowseq.SchillerNaumann(NU, RHO_F), region=INNER)
    x0, rad = _particles(50)
    seen = []
    ds = track(drag, x0, None, rad, 2500.0, t_end=0.1, dt=0.01, callback=lambda k, t, x, v: seen.append(x))
    np.testing.assert_array_equal(np.stack(seen), np.stack([ds[c].values[:, 1:] for c in "xyz"], -1).transpose(1, 0, 2))


def test_a_writer_error_stops_the_run(tmp_path, monkeypatch):

    calls = []
    write = RecordFile.write

    def failing(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk full")
        return write(self, *args, **kwargs)

    monkeypatch.setattr(RecordFile, "write", failing)
    drag = DragForce(_vortex(), flowseq.SchillerNaumann(NU, RHO_F), region=INNER)
    x0, rad = _particles(20)
    with pytest.raises(OSError, match="disk full"):
        track(drag, x0, None, rad, 2500.0, t_end=0.5, dt=0.01, output=tmp_path / "t.nc")
    assert (tmp_path / "t.nc.part").exists() and not (tmp_path / "t.nc").exists()


def test_one_and_two_threads_give_identical_trajectories():
    drag = DragForce(_vortex(), flowseq.SchillerNaumann(NU, RHO_F), region=INNER)
    x0, rad = _particles(40_000)  # above PARALLEL_MIN: the parallel kernels run
    runs = []
    old = numba.get_num_threads()
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            runs.append(track(drag, x0, None, rad, 2500.0, t_end=0.03, dt=0.01, on_exit="stop"))
    finally:
        numba.set_num_threads(old)
    for name in STATE + ("exit_time",):
        np.testing.assert_array_equal(runs[0][name].values, runs[1][name].values)
