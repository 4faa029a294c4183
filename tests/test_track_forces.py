"""flowseq.track with a FluidForces: the terms in the step, implicit added mass, the spin (issue 16, phase 2)."""

from __future__ import annotations

import numpy as np
import pytest

import flowseq
from flowseq.cli import main
from flowseq.errors import ParticleInputError
from flowseq.tracking import sample_drag

OMEGA = 1.0
R = 0.5


def _rotation(omega: float = OMEGA):
    """Solid-body rotation about z, ``u = omega (-y, x, 0)``: vorticity ``2 omega``, ``Du/Dt = -omega^2 (x, y, 0)``."""
    grid = flowseq.Grid((-1, -1, -0.1), (1, 1, 0.1), (20, 20, 2))
    x, y, z = np.meshgrid(*grid.centers(), indexing="ij")
    u = np.stack([-omega * y, omega * x, 0 * x], axis=-1)
    return flowseq.make_field(grid, {"U_fluid": u}), flowseq.Block(-1, 1, -1, 1, -0.1, 0.1)


def _forces(law, omega: float = OMEGA, **terms) -> flowseq.FluidForces:
    field, region = _rotation(omega)
    return flowseq.FluidForces(field, law, region=region, **terms)


def test_neutrally_buoyant_particle_follows_a_fluid_element():
    # rho_p = rho_f with pressure gradient + added mass: v = u along the circle solves the equation exactly
    law = flowseq.Stokes(1e-6, 1000.0)  # water: tau_p = 0.22 s for d = 2 mm, a sizeable lag without the terms
    ff = _forces(law, pressure_gradient=True, added_mass=0.5)
    start = dict(positions=[[R, 0.0, 0.0]], velocities=[[0.0, OMEGA * R, 0.0]], radii=1e-3, particle_density=1000.0)
    period = 2 * np.pi / OMEGA
    tr = flowseq.track(ff, **start, t_end=period, dt=0.01, gravity=(0, 0, 0))
    t = tr["time"].values
    x, y = tr["x"].values[0], tr["y"].values[0]
    np.testing.assert_allclose(x, R * np.cos(OMEGA * t), atol=2e-5)
    np.testing.assert_allclose(y, R * np.sin(OMEGA * t), atol=2e-5)
    np.testing.assert_allclose(tr["vx"].values[0], -OMEGA * R * np.sin(OMEGA * t), atol=5e-5)
    # the drag alone flings the same particle outwards (centrifugal): the terms are what keeps it on the circle
    drag_only = flowseq.track(_forces(law), **start, t_end=1.0, dt=0.01, gravity=(0, 0, 0))
    assert np.hypot(drag_only["x"].values[0, -1], drag_only["y"].values[0, -1]) > R + 0.05


def test_second_order_in_the_time_step():
    ff = _forces(flowseq.Stokes(1e-6, 1000.0), pressure_gradient=True, added_mass=0.5)
    start = dict(positions=[[R, 0.0, 0.0]], velocities=[[0.0, OMEGA * R, 0.0]], radii=1e-3, particle_density=1000.0)
    errors = []
    for dt in (0.04, 0.02):
        tr = flowseq.track(ff, **start, t_end=2.0, dt=dt, gravity=(0, 0, 0))
        end = np.array([tr["x"].values[0, -1], tr["y"].values[0, -1]])
        errors.append(np.linalg.norm(end - R * np.array([np.cos(2.0 * OMEGA), np.sin(2.0 * OMEGA)])))
    assert 3.0 < errors[0] / errors[1] < 5.0


@pytest.mark.parametrize("on_exit", ["continue", "stop"])
def test_every_term_off_is_the_drag_force_bit_for_bit(on_exit):
    drag = sample_drag()
    rng = np.random.default_rng(3)
    pos = rng.uniform((0.02, 0.02, 0.02), (0.3, 0.14, 0.1), (50, 3))
    vel = rng.normal(0, 0.05, (50, 3))
    run = dict(t_end=0.2, dt=0.01, buoyancy=True, on_exit=on_exit)
    ref = flowseq.track(drag, pos, vel, 2e-4, 2500.0, **run)
    got = flowseq.track(flowseq.FluidForces.from_drag(drag), pos, vel, 2e-4, 2500.0, **run)
    for name in ("x", "y", "z", "vx", "vy", "vz", "exit_time"):
        np.testing.assert_array_equal(got[name].values, ref[name].values)
    assert "wx" not in got


def test_torque_alone_leaves_the_translation_as_the_drag_gives_it():
    drag = sample_drag()
    rng = np.random.default_rng(4)
    pos = rng.uniform((0.02, 0.02, 0.02), (0.3, 0.14, 0.1), (20, 3))
    run = dict(t_end=0.1, dt=0.01, buoyancy=True)
    ref = flowseq.track(drag, pos, None, 2e-4, 2500.0, **run)
    got = flowseq.track(flowseq.FluidForces.from_drag(drag, torque=True), pos, None, 2e-4, 2500.0, **run)
    for name in ("x", "y", "z"):
        np.testing.assert_allclose(got[name].values, ref[name].values, rtol=0, atol=1e-12)
    for name in ("vx", "vy", "vz"):
        np.testing.assert_allclose(got[name].values, ref[name].values, rtol=0, atol=1e-10)


def test_spin_relaxes_to_half_the_vorticity_at_the_stokes_rate(tmp_path):
    nu, rho, rho_p, r = 1e-6, 1000.0, 2500.0, 1e-4
    ff = _forces(flowseq.Stokes(nu, rho), torque=True)
    # I dw/dt = pi mu d^3 (Omega - w), I = m d^2/10: rate 60 mu / (rho_p d^2) (Re_r = Omega d^2/nu = 0.04: Stokes)
    rate = 60 * nu * rho / (rho_p * (2 * r) ** 2)
    run = dict(t_end=5 / rate, dt=0.1 / rate, gravity=(0, 0, 0))
    tr = flowseq.track(ff, [[0.0, 0.0, 0.0], [0.3, 0.2, 0.0]], None, r, rho_p, **run, output=tmp_path / "spin.nc")
    t = tr["time"].values
    expected = OMEGA * -np.expm1(-rate * t)
    for p in range(2):  # at the axis (at rest) and off it (moving with the fluid): the same vorticity
        np.testing.assert_allclose(tr["wz"].values[p], expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(tr["wx"].values[p], 0.0)
        np.testing.assert_array_equal(tr["wy"].values[p], 0.0)
    assert tr["wz"].attrs["units"] == "rad s-1"
    assert tr["wz"].attrs["long_name"] == "particle angular velocity z"
    # the same in memory
    mem = flowseq.track(ff, [[0.0, 0.0, 0.0], [0.3, 0.2, 0.0]], None, r, rho_p, **run)
    np.testing.assert_array_equal(mem["wz"].values, tr["wz"].values)
    assert mem["wz"].attrs["units"] == "rad s-1"


def test_an_initial_spin_relaxes_to_half_the_vorticity_from_where_it_starts():
    nu, rho, rho_p, r = 1e-6, 1000.0, 2500.0, 1e-4
    ff = _forces(flowseq.Stokes(nu, rho), torque=True)
    rate = 60 * nu * rho / (rho_p * (2 * r) ** 2)  # Re_r <= 2.5 d^2/nu = 0.1: Stokes
    run = dict(t_end=5 / rate, dt=0.1 / rate, gravity=(0, 0, 0))
    w0 = np.array([[0.3, -0.2, 2.5], [0.0, 0.0, -1.0]])
    tr = flowseq.track(ff, [[0.0, 0.0, 0.0], [0.3, 0.2, 0.0]], None, r, rho_p, **run, angular_velocities=w0)
    decay = np.exp(-rate * tr["time"].values)
    for p in range(2):
        # I dw/dt = pi mu d^3 (Omega/2 - w) with Omega/2 = (0, 0, OMEGA): w = Omega/2 + (w0 - Omega/2) e^(-rate t)
        np.testing.assert_allclose(tr["wx"].values[p], w0[p, 0] * decay, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(tr["wy"].values[p], w0[p, 1] * decay, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(tr["wz"].values[p], OMEGA + (w0[p, 2] - OMEGA) * decay, rtol=1e-12, atol=1e-15)
    # the spin does not move the particles without the Magnus lift: the translation is the one without spin
    still = flowseq.track(ff, [[0.0, 0.0, 0.0], [0.3, 0.2, 0.0]], None, r, rho_p, **run)
    np.testing.assert_array_equal(tr["x"].values, still["x"].values)


def test_an_initial_spin_needs_forces_that_track_it():
    ff = _forces(flowseq.Stokes(1e-6, 1000.0), torque=True)
    run = dict(t_end=0.01, dt=0.01)
    with pytest.raises(ParticleInputError, match=r"only a FluidForces with torque=True tracks .*add torque=True"):
        flowseq.track(ff.drag, [[0.0, 0.0, 0.0]], None, 1e-4, 2500.0, **run, angular_velocities=[[0, 0, 1.0]])
    with pytest.raises(ParticleInputError, match=r"angular_velocities has 1 rows but positions has 2"):
        flowseq.track(ff, [[0.0, 0.0, 0.0], [0.1, 0, 0]], None, 1e-4, 2500.0, **run, angular_velocities=[[0, 0, 1.0]])
    with pytest.raises(ParticleInputError, match=r"angular_velocities of particle 0 is not finite"):
        flowseq.track(ff, [[0.0, 0.0, 0.0]], None, 1e-4, 2500.0, **run, angular_velocities=[[0, np.nan, 1.0]])


def test_a_spinning_particle_outside_the_region_keeps_its_spin_and_a_stopped_one_stops():
    ff = _forces(flowseq.Stokes(1e-6, 1000.0), torque=True)
    # starts inside, spins up, falls out of the thin region and keeps its spin (no torque outside)
    run = dict(t_end=0.3, dt=0.01, gravity=(0, 0, -9.81))
    tr = flowseq.track(ff, [[0.0, 0.0, -0.09]], None, 1e-4, 2500.0, **run, on_exit="continue")
    left = tr["exit_time"].values[0]
    assert np.isfinite(left)
    after = tr["wz"].values[0][tr["time"].values > left]
    np.testing.assert_array_equal(after, after[0])
    assert after[0] == pytest.approx(OMEGA, rel=1e-9)
    stopped = flowseq.track(ff, [[0.0, 0.0, -0.09]], None, 1e-4, 2500.0, **run, on_exit="stop")
    assert stopped["wz"].values[0, -1] == 0.0
    assert stopped["vz"].values[0, -1] == 0.0


@pytest.mark.parametrize(("nu", "dt"), [(1e-3, 0.005), (1e-3, 0.01), (1e-2, 0.005)])
def test_added_mass_is_implicit_stable_far_beyond_its_time_scale(nu, dt):
    # a bubble (rho_p / rho = 1e-3: m_A = 500 m) with pressure gradient and added mass in solid-body rotation
    rho, rho_p, d, omega = 1000.0, 1.0, 2e-3, 10.0
    ff = _forces(flowseq.Stokes(nu, rho), omega, pressure_gradient=True, added_mass=0.5)
    vol = np.pi * d**3 / 6
    k = 3 * np.pi * nu * rho * d  # Stokes drag factor
    mass, added = rho_p * vol, 0.5 * rho * vol
    assert dt * k / (mass + added) > 40  # dt far beyond the response time (m + m_A)/k
    tr = flowseq.track(ff, [[R, 0.0, 0.0]], [[0.0, omega * R, 0.0]], d / 2, rho_p, t_end=2.0, dt=dt, gravity=(0, 0, 0))
    radius = np.hypot(tr["x"].values[0], tr["y"].values[0])
    assert np.isfinite(radius).all() and (np.diff(radius) < 0).all()  # drifts towards the axis, no blow-up
    # exact: with z = x + iy, (m + m_A) z'' = k (i omega z - z') - (1 + C_A) rho V omega^2 z
    lam = np.roots([mass + added, k, -1j * k * omega + (rho * vol + added) * omega**2])
    a, b = np.linalg.solve([[1.0, 1.0], lam], [R, 1j * omega * R])
    t = tr["time"].values
    exact = np.abs(a * np.exp(lam[0] * t) + b * np.exp(lam[1] * t))
    # accurate to the midpoint rule's error on a circle (about (omega dt)^4 / 8 per step), whatever dt k / m
    np.testing.assert_allclose(radius, exact, rtol=3e-3)


def test_track_cli_takes_the_term_options(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    script = flowseq.tracking.demo.sample_dir() / "vortex.in"
    args = ["track", "--script", str(script), "--t-end", "0.02", "--dt", "0.01", "-n", "4", "-q"]
    args += ["--particle-density", "100", "--buoyancy"]
    terms = ["--lift", "saffman_mei", "--magnus", "rubinow_keller", "--pressure-gradient", "--added-mass", "0.5"]
    assert main([*args, *terms, "--torque", "-o", "all.nc", "--plot", "all.png"]) == 0  # the plot samples the drag
    assert main([*args, "--magnus", "oesterle_dinh", "--torque", "-o", "magnus.nc"]) == 0
    assert main([*args, "-o", "drag.nc"]) == 0
    assert "wrote all.nc, all.png" in capsys.readouterr().out
    every = flowseq.open_trajectories("all.nc")
    assert "FluidForces" in every.attrs["flowseq_drag"]
    assert np.abs(every["wz"].values[:, -1]).max() > 0
    plain = flowseq.open_trajectories("drag.nc")
    assert "wx" not in plain and "FluidForces" not in plain.attrs["flowseq_drag"]
    assert not np.allclose(every["z"].values[:, -1], plain["z"].values[:, -1], rtol=0, atol=1e-9)
    # --pressure-gradient field needs a pressure variable: the sample has none
    assert main([*args, "--pressure-gradient", "field", "-o", "p.nc"]) != 0
    assert "pressure variable" in capsys.readouterr().err


def test_track_dask_writes_the_spin(tmp_path):
    xr = pytest.importorskip("xarray")
    from flowseq.distributed import track_dask

    ff = _forces(flowseq.Stokes(1e-6, 1000.0), torque=True, pressure_gradient=True)
    pos = np.random.default_rng(0).uniform(-0.5, 0.5, (9, 3)) * [1, 1, 0.1]
    run = dict(t_end=0.05, dt=0.01)
    spin = np.random.default_rng(1).normal(0.0, 2.0, (9, 3))  # one per particle: cut into the chunks too
    ref = flowseq.track(ff, pos, None, 1e-4, 2500.0, **run, angular_velocities=spin)
    out = tmp_path / "dask.nc"
    got = track_dask(
        ff,
        pos,
        None,
        1e-4,
        2500.0,
        **run,
        angular_velocities=spin,
        scheduler="local",
        n_workers=1,
        chunk_size=4,
        output=out,
    )
    xr.testing.assert_allclose(got[["x", "y", "z", "wx", "wy", "wz"]].load(), ref[["x", "y", "z", "wx", "wy", "wz"]])
    assert flowseq.open_trajectories(out)["wz"].attrs["units"] == "rad s-1"
