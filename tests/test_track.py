"""The particle tracker: physics against analytic answers, and its inputs.

Reference values come from outside the integrator: the terminal velocity from
the force balance solved with brentq, Stokes-law motion in closed form, tracer
paths from solve_ivp on the analytic fluid velocity.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import flowseq
from flowseq import Block, ConstantCd, DragForce, Grid, SchillerNaumann, Stokes, make_field, track
from flowseq.errors import FlowseqError, OutputExistsError, ParticleInputError, TimeRangeError
from flowseq.tracking import run_sample, sample_dir, sample_drag, seed_particles

NU = 1e-6  # water [m^2/s]
RHO_F = 1000.0  # [kg/m^3]
G = 9.81
SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"


def _still_drag(law, region=None):
    """A DragForce on a zero-velocity field filling a tall box."""
    region = region or Block(-1, 1, -1, 1, -1000, 1)
    grid = Grid.from_region(region, (1.0, 1.0, 500.5))
    ds = make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,))})
    return DragForce(ds, law, region=region)


def _rotation_field(omega, grid):
    c = grid.center_points()
    u = np.column_stack([-omega * c[:, 1], omega * c[:, 0], np.zeros(len(c))])
    return u.reshape(grid.shape + (3,))


@pytest.fixture
def rotation_drag():
    """Solid-body rotation about z at 2 rad/s; trilinear sampling of a linear field is exact."""
    region = Block(-1, 1, -1, 1, -1, 1)
    grid = Grid.from_region(region, 0.25)
    ds = make_field(grid, {"U_fluid": _rotation_field(2.0, grid)})
    return DragForce(ds, SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), region=region)


def _terminal_speed(law, r, rho_p):
    """Solve m g (1 - rho_f/rho_p) = 1/2 rho_f Cd(Re) pi r^2 v^2 for v."""
    m = 4.0 / 3.0 * math.pi * r**3 * rho_p

    def balance(v):
        re = np.array([2 * r * v / NU])
        return m * G * (1 - RHO_F / rho_p) - 0.5 * RHO_F * law.cd(re)[0] * math.pi * r**2 * v**2

    return brentq(balance, 1e-12, 100.0, xtol=1e-15, rtol=1e-13)


# ---------------------------------------------------------------------------
# settling


@pytest.mark.parametrize(
    "radii, dt, t_end",
    [
        pytest.param([1e-4, 2e-4], 2e-4, 0.4, id="dt<<tau"),  # tau (Stokes) = 5.6 and 22 ms
        pytest.param([2e-5, 5e-5, 1e-4, 3e-4], 0.5, 5.0, id="dt>>tau"),  # dt/tau from 10 to 2000
    ],
)
def test_terminal_velocity_matches_force_balance(radii, dt, t_end):
    law = SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F)
    drag = _still_drag(law)
    r = np.array(radii)
    ds = track(drag, np.zeros((len(r), 3)), None, r, 2500.0, t_end=t_end, dt=dt, buoyancy=True, output_every=10**6)
    expected = np.array([_terminal_speed(law, ri, 2500.0) for ri in r])
    got = -ds["vz"].isel(obs=-1).values
    np.testing.assert_allclose(got, expected, rtol=1e-4)
    np.testing.assert_allclose(ds["vx"].isel(obs=-1).values, 0.0, atol=1e-15)


def test_terminal_velocity_newton_regime_with_huge_steps():
    # |F| ∝ |U|^2: iterating v = g/beta(v) with the secant rate alone would cycle forever
    law = ConstantCd(0.44, fluid_viscosity=NU, fluid_density=RHO_F)
    drag = _still_drag(law)
    r, rho_p = 1e-3, 2500.0
    ds = track(drag, np.zeros((1, 3)), None, r, rho_p, t_end=10.0, dt=1.0, buoyancy=True)
    expected = math.sqrt(8 * r * G * (rho_p - RHO_F) / (3 * RHO_F * 0.44))
    assert -ds["vz"].values[0, -1] == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("dt", [1e-3, 0.02, 0.5])
def test_stokes_settling_is_exact_for_any_step(dt):
    # linear drag + constant gravity: the exponential update is the exact solution
    law = Stokes(fluid_viscosity=NU, fluid_density=RHO_F)
    drag = _still_drag(law)
    r, rho_p = 1e-4, 2500.0
    tau = 2 * rho_p * r**2 / (9 * NU * RHO_F)
    g_eff = G * (1 - RHO_F / rho_p)
    ds = track(drag, np.zeros((1, 3)), None, r, rho_p, t_end=0.05, dt=dt, buoyancy=True)
    t = ds["time"].values
    vt = g_eff * tau
    np.testing.assert_allclose(-ds["vz"].values[0], vt * (1 - np.exp(-t / tau)), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(-ds["z"].values[0], vt * (t - tau * (1 - np.exp(-t / tau))), rtol=1e-9, atol=1e-15)


class LinearDrag:
    """A duck-typed drag object with no law and no region: F = k (u - v) in a uniform stream."""

    def __init__(self, k, u):
        self.k, self.u = k, np.asarray(u, dtype=float)

    def fluid_velocity(self, positions, time=None):
        return np.broadcast_to(self.u, np.shape(positions)).copy()

    def compute(self, positions, velocities, radii, time=None, out=None, fluid_out=None):
        if fluid_out is not None:
            fluid_out[:] = self.fluid_velocity(positions)
        return self.k * (self.fluid_velocity(positions) - velocities)


def test_any_object_with_compute_and_fluid_velocity_is_a_drag():
    k, m = 2e-6, 4 / 3 * math.pi * 1e-3**3 * 2500.0
    tau = m / k
    drag = LinearDrag(k, [0.3, 0.0, 0.0])
    ds = track(drag, np.zeros((1, 3)), None, 1e-3, 2500.0, t_end=0.2, dt=0.05, gravity=(0, 0, -9.81))
    t = ds["time"].values
    np.testing.assert_allclose(ds["vx"].values[0], 0.3 * (1 - np.exp(-t / tau)), rtol=1e-12)
    np.testing.assert_allclose(ds["vz"].values[0], -9.81 * tau * (1 - np.exp(-t / tau)), rtol=1e-12)
    with pytest.raises(ParticleInputError, match="buoyancy needs the fluid density: the drag object has no .model"):
        track(drag, np.zeros((1, 3)), None, 1e-3, 2500.0, t_end=0.2, dt=0.05, buoyancy=True)


def test_neutrally_buoyant_particle_stays_at_rest():
    drag = _still_drag(SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F))
    x0 = np.array([[0.1, -0.2, -3.0]])
    ds = track(drag, x0, None, 1e-3, RHO_F, t_end=1.0, dt=0.01, buoyancy=True)
    np.testing.assert_array_equal(ds["z"].values[0], -3.0)
    np.testing.assert_array_equal(ds["vz"].values[0], 0.0)
    sinking = track(drag, x0, None, 1e-3, RHO_F, t_end=1.0, dt=0.01, buoyancy=False)
    assert sinking["z"].values[0, -1] < -3.1  # without buoyancy the same particle falls


def test_buoyancy_from_a_density_field():
    # the density comes from the sampled rho_fluid field (1000 below z = 0, 2500 above it
    # after the half-cell hold), the law's constant is 0 and not used
    region = Block(-1, 1, -1, 1, -101, 1)
    grid = Grid.from_region(region, (1.0, 1.0, 51.0))
    ds = make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,)), "rho_fluid": np.full(grid.shape, 1000.0)})
    law = SchillerNaumann(fluid_viscosity=NU, fluid_density=0.0)
    drag = DragForce(ds, law, region=region, use_density_field=True)
    out = track(drag, np.zeros((2, 3)), None, 1e-4, [RHO_F, 2500.0], t_end=2.0, dt=0.05, buoyancy=True)
    assert np.all(out["vz"].values[0] == 0.0)
    ref = _terminal_speed(SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), 1e-4, 2500.0)
    assert -out["vz"].values[1, -1] == pytest.approx(ref, rel=1e-6)


def test_outside_the_region_only_gravity_acts():
    region = Block(-1, 1, -1, 1, -1, 1)
    drag = _still_drag(SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), region)
    x0 = np.array([[0.0, 0.0, 0.5], [5.0, 0.0, 0.5]])  # the second is outside
    # on_exit="continue": the default became "stop" (issue 13); this test is about the particle that goes on
    ds = track(drag, x0, None, 1e-4, 2500.0, t_end=0.3, dt=0.01, on_exit="continue")
    t = ds["time"].values
    np.testing.assert_allclose(ds["z"].values[1], 0.5 - 0.5 * G * t**2, rtol=1e-12)
    assert ds["z"].values[0, -1] > 0.5 - 0.1  # the drag slows the first one to ~0.023 m/s
    assert ds["exit_time"].values[1] == 0.0 and np.isnan(ds["exit_time"].values[0])


def test_on_exit_stop_freezes_particles_that_leave():
    region = Block(-1, 1, -1, 1, 0, 1)
    grid = Grid.from_region(region, 0.5)
    ds = make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,))})
    drag = DragForce(ds, SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), region=region)
    x0 = np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.9]])
    out = track(drag, x0, None, 1e-4, 2500.0, t_end=4.0, dt=0.01, buoyancy=True, on_exit="stop")
    vt = _terminal_speed(SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), 1e-4, 2500.0)
    # particle 0 crosses z = 0 after ~0.05/vt s (plus the short acceleration), then stays put
    t_exit = out["exit_time"].values[0]
    assert 0.05 / vt < t_exit < 0.05 / vt + 0.05
    after = out["time"].values > t_exit
    z0 = out["z"].values[0]
    assert z0[-1] < 0 and np.all(z0[after] == z0[-1])
    assert np.all(out["vz"].values[0, after] == 0.0)
    assert np.isnan(out["exit_time"].values[1])  # 0.9 m up: still falling inside the box
    z1 = out["z"].values[1]
    assert z1[-1] == pytest.approx(0.9 - vt * 4.0, abs=0.002)


# ---------------------------------------------------------------------------
# tracers follow the fluid


def _rotation_path(x0, omega, t):
    r = np.hypot(x0[0], x0[1])
    th = np.arctan2(x0[1], x0[0]) + omega * t
    return np.column_stack([r * np.cos(th), r * np.sin(th), np.full_like(t, x0[2])])


def test_tracer_follows_solid_body_rotation(rotation_drag):
    omega = 2.0
    period = 2 * math.pi / omega
    x0 = np.array([[0.5, 0.0, 0.0], [0.0, -0.7, 0.3]])

    def u(t, y):
        return [-omega * y[1], omega * y[0], 0.0]

    errors = []
    for n_steps in (100, 200):
        ds = track(
            rotation_drag,
            x0,
            rotation_drag.fluid_velocity(x0, 0.0),
            1e-6,
            RHO_F,
            t_end=period,
            dt=period / n_steps,
            gravity=(0, 0, 0),
        )
        t = ds["time"].values
        err = 0.0
        for i in range(2):
            sol = solve_ivp(u, (0, period), x0[i], t_eval=t, rtol=1e-11, atol=1e-12)
            got = np.stack([ds[c].values[i] for c in ("x", "y", "z")])
            err = max(err, np.abs(got - sol.y).max())
        errors.append(err)
    assert errors[1] < 2e-3
    assert errors[0] / errors[1] > 3.0  # second order: halving dt divides the error by ~4


def test_tracer_in_an_mrf_region_turns_with_it():
    # still fluid, but inside the cylinder the file's (zero) velocity is relative to a frame
    # turning at 2 rad/s: a tracer there goes round with the rotor, one outside stays put
    region = Block(-1, 1, -1, 1, -1, 1)
    grid = Grid.from_region(region, 0.25)
    ds = make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,))})
    mrf = flowseq.MRF(flowseq.Cylinder("z", 0.0, 0.0, 0.8, -0.5, 0.5), 2.0, velocity="relative")
    drag = DragForce(ds, SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), region=region, mrf=mrf)
    x0 = np.array([[0.4, 0.0, 0.0], [0.0, 0.9, 0.0]])
    out = track(drag, x0, drag.fluid_velocity(x0, 0.0), 1e-6, RHO_F, t_end=1.0, dt=0.005, gravity=(0, 0, 0))
    t = out["time"].values
    np.testing.assert_allclose(
        np.column_stack([out[c].values[0] for c in ("x", "y", "z")]), _rotation_path(x0[0], 2.0, t), atol=1e-4
    )
    np.testing.assert_allclose(out["y"].values[1], 0.9, atol=1e-12)


def _write_rotation_sequence(folder: Path, omegas, times):
    region = Block(-1, 1, -1, 1, -1, 1)
    grid = Grid.from_region(region, 0.25)
    lines = []
    for k, (om, t) in enumerate(zip(omegas, times)):
        flowseq.write_field(make_field(grid, {"U_fluid": _rotation_field(om, grid)}), folder / f"f{k}.nc")
        lines.append(f"{t!r} f{k}.nc")
    (folder / "rot.seq").write_text("\n".join(lines) + "\n")
    return region


def test_tracer_in_a_transient_sequence(tmp_path):
    # omega(t) = 1 + t between two frames: the linear time blend is exact,
    # so the fluid turns by theta(t) = t + t^2/2
    region = _write_rotation_sequence(tmp_path, [1.0, 3.0], [0.0, 2.0])
    seq = flowseq.open_sequence(tmp_path / "rot.seq")
    drag = DragForce(seq, SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F), region=region)
    x0 = np.array([[0.6, 0.0, 0.1]])
    ds = track(drag, x0, drag.fluid_velocity(x0, 0.0), 1e-6, RHO_F, t_end=2.0, dt=0.005, gravity=(0, 0, 0))
    t = ds["time"].values
    th = t + 0.5 * t**2
    expected = np.column_stack([0.6 * np.cos(th), 0.6 * np.sin(th), np.full_like(t, 0.1)])
    got = np.column_stack([ds[c].values[0] for c in ("x", "y", "z")])
    np.testing.assert_allclose(got, expected, atol=2e-4)


def test_run_outside_a_sequence_is_refused_up_front(tmp_path):
    region = _write_rotation_sequence(tmp_path, [1.0, 3.0], [0.0, 2.0])
    drag = DragForce(
        flowseq.open_sequence(tmp_path / "rot.seq"),
        SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO_F),
        region=region,
    )
    with pytest.raises(TimeRangeError, match=r"from t = 1 to 3 leaves the time range 0 .. 2 .*periodic=True"):
        track(drag, np.zeros((1, 3)), None, 1e-4, 2500.0, t_start=1.0, t_end=3.0, dt=0.1, output=tmp_path / "t.nc")
    assert not (tmp_path / "t.nc.part").exists()


def test_tracer_follows_the_sample_flow_across_the_period():
    drag = sample_drag()
    x0 = np.array([[0.06, 0.05, 0.06], [0.10, 0.12, 0.03]])
    t0, t1 = 1.6, 2.6  # crosses the period wrap at t = 2

    def u(t, y):
        return drag.fluid_velocity(y[None, :], time=t)[0]

    ds = track(
        drag,
        x0,
        drag.fluid_velocity(x0, t0),
        1e-6,
        RHO_F,
        t_start=t0,
        t_end=t1,
        dt=0.004,
        gravity=(0, 0, 0),
        output_every=25,
    )
    t = ds["time"].values
    for i in range(2):
        sol = solve_ivp(u, (t0, t1), x0[i], t_eval=t, rtol=1e-9, atol=1e-11, max_step=0.01)
        got = np.stack([ds[c].values[i] for c in ("x", "y", "z")])
        np.testing.assert_allclose(got, sol.y, atol=2e-4)
        assert np.ptp(got[2]) > 0.005  # the vortices really moved it


def test_output_every_records_initial_every_kth_and_final(rotation_drag):
    x0 = np.array([[0.3, 0.2, 0.0]])
    full = track(rotation_drag, x0, None, 1e-4, 2500.0, t_end=1.0, dt=0.1, gravity=(0, 0, 0))
    some = track(rotation_drag, x0, None, 1e-4, 2500.0, t_end=1.0, dt=0.1, gravity=(0, 0, 0), output_every=3)
    np.testing.assert_allclose(some["time"].values, [0.0, 0.3, 0.6, 0.9, 1.0])
    np.testing.assert_allclose(full["time"].values, np.linspace(0, 1, 11))
    np.testing.assert_array_equal(some["x"].values, full["x"].values[:, [0, 3, 6, 9, 10]])
    uneven = track(rotation_drag, x0, None, 1e-4, 2500.0, t_end=0.25, dt=0.1, gravity=(0, 0, 0))
    np.testing.assert_allclose(uneven["time"].values, [0.0, 0.1, 0.2, 0.25])  # the last step is shortened


def test_result_layout(rotation_drag):
    ds = track(rotation_drag, np.zeros((3, 3)), None, [1e-4, 2e-4, 3e-4], 2500.0, t_end=0.02, dt=0.01)
    assert dict(ds.sizes) == {"trajectory": 3, "obs": 3}
    for name in ("x", "y", "z", "vx", "vy", "vz"):
        assert ds[name].dims == ("trajectory", "obs")
    assert ds["time"].dims == ("obs",)
    np.testing.assert_array_equal(ds["radius"].values, [1e-4, 2e-4, 3e-4])
    assert ds.attrs["featureType"] == "trajectory"


def test_progress_bar(rotation_drag, capsys):
    track(rotation_drag, np.zeros((1, 3)), None, 1e-4, 2500.0, t_end=0.05, dt=0.01, progress=True)
    assert "5/5" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# inputs


@pytest.mark.parametrize(
    "kwargs, match",
    [
        pytest.param(
            {"positions": np.zeros((2, 2))}, r"positions must have shape \(N, 3\), got \(2, 2\)", id="pos-shape"
        ),
        pytest.param({"positions": np.zeros((0, 3))}, "positions is empty", id="no-particles"),
        pytest.param(
            {"positions": [[0, 0, np.nan], [0, 0, 0]]}, r"positions of particle 0 is not finite", id="pos-nan"
        ),
        pytest.param({"velocities": np.zeros((3, 3))}, "velocities has 3 rows but positions has 2", id="vel-rows"),
        pytest.param(
            {"radii": [1e-4, -1e-4]}, r"radii of particle 1 is -0.0001; a radius must be positive", id="neg-radius"
        ),
        pytest.param({"radii": [1e-4, 1e-4, 1e-4]}, r"radii must be a number or have shape \(2,\)", id="radius-shape"),
        pytest.param(
            {"particle_density": -5.0},
            "particle_density of particle 0 is -5.0; a particle density must be positive",
            id="neg-density",
        ),
        pytest.param({"dt": 0.0}, "dt must be positive, got 0.0", id="dt-zero"),
        pytest.param({"dt": -1.0}, "dt must be positive", id="dt-negative"),
        pytest.param({"t_end": -1.0}, r"t_end \(-1.0\) is before t_start \(0.0\)", id="t-order"),
        pytest.param({"t_end": math.inf}, "t_end must be finite", id="t-inf"),
        pytest.param({"output_every": 0}, "output_every must be a positive integer, got 0", id="output-every"),
        pytest.param({"gravity": (0, 9.81)}, r"gravity must have shape \(N, 3\)", id="gravity"),
        pytest.param({"on_exit": "bounce"}, "on_exit must be 'continue' or 'stop', got 'bounce'", id="on-exit"),
        pytest.param({"callback": 3}, "callback must be callable", id="callback"),
        pytest.param({"drag": object()}, r"drag must be a flowseq.DragForce .* has no .compute", id="drag"),
    ],
)
def test_bad_inputs(rotation_drag, kwargs, match):
    args = {
        "drag": rotation_drag,
        "positions": np.zeros((2, 3)),
        "velocities": None,
        "radii": 1e-4,
        "particle_density": 2500.0,
        "t_end": 1.0,
        "dt": 0.1,
    }
    args.update(kwargs)
    drag, pos, vel, rad, dens = (args.pop(k) for k in ("drag", "positions", "velocities", "radii", "particle_density"))
    with pytest.raises(ParticleInputError, match=match):
        track(drag, pos, vel, rad, dens, **args)


def test_bad_input_is_a_value_error(rotation_drag):
    with pytest.raises(ValueError):
        track(rotation_drag, np.zeros((1, 3)), None, 1e-4, 2500.0, t_end=1.0, dt=-0.1)


def test_zero_length_run_records_the_initial_state(rotation_drag):
    x0 = np.array([[0.1, 0.2, 0.3]])
    ds = track(rotation_drag, x0, None, 1e-4, 2500.0, t_start=2.0, t_end=2.0, dt=0.1)
    assert ds.sizes["obs"] == 1 and ds["time"].values[0] == 2.0
    assert ds["x"].values[0, 0] == 0.1


# ---------------------------------------------------------------------------
# seeding


def test_seed_particles_inside_region_and_reproducible():
    region = flowseq.Sphere(1.0, 2.0, 3.0, 0.5)
    pos, vel, rad = seed_particles(region, 500, (1e-4, 2e-4), seed=3)
    assert pos.shape == (500, 3) and vel.shape == (500, 3) and rad.shape == (500,)
    assert region.contains(pos).all()
    assert np.all(vel == 0) and rad.min() >= 1e-4 and rad.max() <= 2e-4
    # uniform in volume: the mean distance from the centre of a ball is 3/4 R
    assert np.linalg.norm(pos - [1, 2, 3], axis=1).mean() == pytest.approx(0.375, rel=0.05)
    again, _, _ = seed_particles(region, 500, (1e-4, 2e-4), seed=3)
    np.testing.assert_array_equal(pos, again)


def test_seed_particles_errors():
    with pytest.raises(ParticleInputError, match="n must be a positive integer, got 0"):
        seed_particles(Block(0, 1, 0, 1, 0, 1), 0, 1e-4)
    with pytest.raises(ParticleInputError, match=r"radius must be a number, \(lo, hi\) or shape \(3,\)"):
        seed_particles(Block(0, 1, 0, 1, 0, 1), 3, [1e-4, 2e-4, 3e-4, 4e-4])
    with pytest.raises(ParticleInputError, match="radius of particle 0 is -1.0"):
        seed_particles(Block(0, 1, 0, 1, 0, 1), 3, -1.0)


# ---------------------------------------------------------------------------
# the bundled sample


def _make_samples_module():
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES / "make_samples.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_samples", mod)
    spec.loader.exec_module(mod)
    return mod


def test_sample_files_are_reproducible_and_small(tmp_path):
    mod = _make_samples_module()
    written = mod.make_steady(tmp_path) + mod.make_vortex(tmp_path)
    total = 0
    for path in written:
        committed = SAMPLES / path.name
        if path.suffix == ".nc":
            # compare contents: the bytes also record the netCDF/HDF5 library versions
            with xr.open_dataset(committed, engine="netcdf4") as a, xr.open_dataset(path, engine="netcdf4") as b:
                xr.testing.assert_identical(a.load(), b.load())
                assert a["U_fluid"].dtype == np.float32
        else:
            assert committed.read_bytes() == path.read_bytes(), f"{committed} differs from what make_samples.py writes"
        total += committed.stat().st_size
    assert total < 5e6


def test_sample_frames_hold_the_analytic_flow():
    mod = _make_samples_module()
    seq = flowseq.open_sequence(SAMPLES / "vortex.seq", periodic=True)
    assert len(seq) == 16 and seq.period == pytest.approx(2.0)
    frame = seq.frame(5)
    grid = Grid.from_dataset(frame)
    expected = mod.vortex_velocity(grid.center_points(), 5 * 2.0 / 16).reshape(grid.shape + (3,))
    np.testing.assert_allclose(frame["U_fluid"].values, expected, atol=1e-7)
    # divergence-free: central differences of the analytic field vanish to truncation error
    h = 1e-6
    p = np.array([[0.07, 0.05, 0.04]])
    div = sum(
        (mod.vortex_velocity(p + h * np.eye(3)[k], 0.3)[0, k] - mod.vortex_velocity(p - h * np.eye(3)[k], 0.3)[0, k])
        / (2 * h)
        for k in range(3)
    )
    assert abs(div) < 1e-6
    steady = flowseq.read_field(SAMPLES / "steady_U.txt", region=Block(0, 0.32, 0, 0.32, 0, 0.16), binsize=0.02)
    steady_nc = flowseq.read_field(SAMPLES / "steady_U.nc")
    np.testing.assert_allclose(steady["U_fluid"].values, steady_nc["U_fluid"].values, atol=1e-7)


def test_sample_script_configures_a_periodic_drag():
    drag = sample_drag()
    p = np.array([[0.05, 0.08, 0.06], [0.2, 0.03, 0.1]])
    np.testing.assert_allclose(drag.fluid_velocity(p, time=0.7), drag.fluid_velocity(p, time=0.7 + 2 * 2.0), atol=1e-12)
    assert drag.model.fluid_viscosity == NU and drag.model.fluid_density == RHO_F
    steady = flowseq.from_script(SAMPLES / "steady.in")["drag"]
    assert steady.fluid_velocity(p[:1], time=0.0).shape == (1, 3)


def test_run_sample_never_overwrites(tmp_path):
    first = run_sample(tmp_path, progress=False, plot=False, n_particles=12, t_end=0.1)
    second = run_sample(tmp_path, progress=False, plot=False, n_particles=12, t_end=0.1)
    assert Path(first["output"]).name == "flowseq_track_sample.nc"
    assert Path(second["output"]).name == "flowseq_track_sample_1.nc"
    ds = xr.open_dataset(first["output"], engine="netcdf4")
    assert ds.sizes["trajectory"] == 12 and ds.sizes["obs"] == first["n_obs"] == 3
    ds.close()
    assert first["n_particles"] == 12 and "12 sand grains" in first["text"]
    assert first["in_region"] + first["settled"] + first["left_elsewhere"] == 12
    with pytest.raises(OutputExistsError, match="flowseq_track_sample.nc exists; pass force=True"):
        run_sample(tmp_path, name="flowseq_track_sample", progress=False, plot=False, n_particles=12, t_end=0.1)
    with pytest.raises(FlowseqError, match=r"unknown option\(s\) \['n'\]"):
        run_sample(tmp_path, n=3)


def test_sample_dir_from_environment(tmp_path, monkeypatch):
    assert (sample_dir() / "vortex.in").is_file()
    monkeypatch.setenv("FLOWSEQ_SAMPLE_DIR", str(tmp_path))
    (tmp_path / "vortex.seq").write_text("0 a.nc\n")
    assert sample_dir() == tmp_path


class FluidOutOnlyDrag(LinearDrag):
    """A duck-typed drag whose fluid velocity is only available through compute(fluid_out=)."""

    def __init__(self, k, u):
        super().__init__(k, u)
        self.fluid_outs = []

    def fluid_velocity(self, positions, time=None):
        raise AssertionError("track asked fluid_velocity; it must use compute(fluid_out=)")

    def compute(self, positions, velocities, radii, time=None, out=None, fluid_out=None):
        self.fluid_outs.append(fluid_out)
        if fluid_out is not None:
            fluid_out[:] = self.u
        return self.k * (self.u - np.asarray(velocities))


def test_track_takes_the_fluid_velocity_from_compute_fluid_out():
    k, m = 2e-6, 4 / 3 * math.pi * 1e-3**3 * 2500.0
    tau = m / k
    drag = FluidOutOnlyDrag(k, [0.3, 0.0, 0.0])
    ds = track(drag, np.zeros((2, 3)), None, 1e-3, 2500.0, t_end=0.2, dt=0.05)
    t = ds["time"].values
    np.testing.assert_allclose(ds["vx"].values[1], 0.3 * (1 - np.exp(-t / tau)), rtol=1e-12)
    np.testing.assert_allclose(ds["vz"].values[1], -9.81 * tau * (1 - np.exp(-t / tau)), rtol=1e-12)
    # two linearisations per step, each one compute call with an (N, 3) float64 fluid_out
    assert len(drag.fluid_outs) == 2 * 4
    assert all(isinstance(u, np.ndarray) and u.shape == (2, 3) and u.dtype == np.float64 for u in drag.fluid_outs)


def test_a_drag_whose_compute_lacks_fluid_out_fails_on_the_first_call():
    class OldDrag(LinearDrag):
        def compute(self, positions, velocities, radii, time=None, out=None):
            return self.k * (self.fluid_velocity(positions) - velocities)

    with pytest.raises(TypeError, match="fluid_out"):
        track(OldDrag(1e-6, [0.0, 0.0, 0.0]), np.zeros((1, 3)), None, 1e-3, 2500.0, t_end=0.1, dt=0.05)


def test_integrate_kernels_are_the_exact_exponential_integrals():
    from flowseq.kernels import integrate

    rng = np.random.default_rng(7)
    dt = 0.01
    for beta in (1e-9, 1e-5, 0.3, 40.0, 1e4):
        z = beta * dt
        phi = -math.expm1(-z) / beta
        # psi = dt^2 sum_k (-z)^k / (k + 2)!, summed term by term where the closed form cancels
        psi = (
            dt * dt * math.fsum((-z) ** j / math.factorial(j + 2) for j in range(30))
            if z < 1
            else (z + math.expm1(-z)) / beta**2
        )
        assert integrate.phi1(beta, dt) == pytest.approx(phi, rel=1e-12)
        assert integrate.psi1(beta, dt) == pytest.approx(psi, rel=1e-12)
    assert integrate.phi1(0.0, dt) == dt and integrate.psi1(0.0, dt) == 0.5 * dt * dt
    # isotropic rate: dv/dt = a - beta (v - v0) from v0 is v0 + phi a, x0 + v0 dt + psi a
    n = 5
    x, v, a = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    beta = rng.uniform(0.1, 100.0, n)
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    x_out, v_out = np.empty_like(x), np.empty_like(v)
    integrate.advance(x, v, v, a, beta, beta, e, dt, x_out, v_out)
    phi = (-np.expm1(-beta * dt) / beta)[:, None]
    psi = ((beta * dt + np.expm1(-beta * dt)) / beta**2)[:, None]
    np.testing.assert_allclose(v_out, v + phi * a, rtol=1e-12)
    np.testing.assert_allclose(x_out, x + v * dt + psi * a, rtol=1e-12)
