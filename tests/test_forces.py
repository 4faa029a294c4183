"""Issue 16: FluidForces -- pressure gradient, added mass, Saffman-Mei lift, Magnus, torque -- on analytic flows."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import flowseq
from flowseq.errors import FieldError, FlowseqError, ParticleInputError
from flowseq.sequence import sequence_from_dataset

GRID = flowseq.Grid((-1.0, -1.0, 0.0), (1.0, 1.0, 0.5), (16, 16, 4))
REGION = flowseq.Block(-1.0, 1.0, -1.0, 1.0, 0.0, 0.5)
NU, RHO = 1e-3, 1000.0
LAW = flowseq.SchillerNaumann(NU, RHO)
ALL = dict(
    lift=flowseq.SaffmanMei(),
    magnus=flowseq.RubinowKeller(),
    pressure_gradient=True,
    added_mass=0.5,
    torque=True,
)


def centres(grid=GRID):
    return np.meshgrid(*grid.centers(), indexing="ij")


def field(u, grid=GRID, **extra):
    return flowseq.make_field(grid, {"U_fluid": u, **extra})


def solid_body(omega, grid=GRID):
    x, y, _ = centres(grid)
    return np.stack([-omega * y, omega * x, 0 * x], axis=-1)


def shear(gamma, grid=GRID):
    _, y, _ = centres(grid)
    return np.stack([gamma * y, 0 * y, 0 * y], axis=-1)


def inner_points(rng, n, margin=0.2):
    return rng.uniform(GRID.lo + margin, GRID.hi - [margin, margin, 0.1], (n, 3))


def volume(r):
    return np.pi * (2 * r) ** 3 / 6


# -- drag: the same as DragForce -----------------------------------------------------------------


@pytest.mark.parametrize("interp", [True, False])
def test_drag_equals_dragforce_with_and_without_terms(rng, interp):
    u = rng.normal(size=GRID.shape + (3,))
    ds = field(u)
    pos = rng.uniform(GRID.lo, GRID.hi, (500, 3))
    vel = rng.normal(size=(500, 3))
    rad = rng.uniform(1e-4, 1e-2, 500)
    ref = flowseq.DragForce(ds, LAW, region=REGION, interpolate_run=interp).compute(pos, vel, rad)
    alone = flowseq.FluidForces(ds, LAW, region=REGION, interpolate_run=interp).compute(pos, vel, rad)
    assert sorted(alone) == ["drag", "total"]
    np.testing.assert_array_equal(alone["drag"], ref)
    full = flowseq.FluidForces(ds, LAW, region=REGION, interpolate_run=interp, **ALL).compute(pos, vel, rad)
    assert sorted(full) == ["added_mass", "drag", "lift", "magnus", "pressure_gradient", "torque", "total"]
    np.testing.assert_array_equal(full["drag"], ref)
    terms = ("drag", "lift", "magnus", "pressure_gradient", "added_mass")
    np.testing.assert_allclose(full["total"], sum(full[k] for k in terms), rtol=1e-13, atol=1e-300)


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_transient_drag_equals_dragforce(rng, method):
    u = rng.normal(size=(4,) + GRID.shape + (3,))
    seq = sequence_from_dataset(_seq_ds(u), time_interpolation=method)
    pos = rng.uniform(GRID.lo, GRID.hi, (300, 3))
    vel = rng.normal(size=(300, 3))
    rad = np.full(300, 1e-3)
    for t in (0.0, 0.4, 1.7, 3.0):
        ref = flowseq.DragForce(seq, LAW, region=REGION).compute(pos, vel, rad, time=t)
        got = flowseq.FluidForces(seq, LAW, region=REGION, torque=True).compute(pos, vel, rad, time=t)
        np.testing.assert_allclose(got["drag"], ref, rtol=1e-12, atol=1e-15)  # DragForce may blend on the grid


def _seq_ds(u, times=(0.0, 1.0, 2.0, 3.0), **extra):
    return flowseq.make_field(GRID, {"U_fluid": u, **extra}, time=list(times))


# -- a uniform flow accelerating in time ---------------------------------------------------------


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_uniform_acceleration_pressure_gradient_and_added_mass(rng, method):
    a = np.array([0.8, -0.3, 0.1])
    times = [0.0, 0.5, 1.0, 2.0]
    u = np.stack([np.broadcast_to(a * t, GRID.shape + (3,)) for t in times])
    seq = sequence_from_dataset(_seq_ds(u, times), time_interpolation=method)
    ff = flowseq.FluidForces(seq, LAW, region=REGION, pressure_gradient=True, added_mass=0.5)
    pos = inner_points(rng, 50)
    vel = rng.normal(size=(50, 3))
    rad = rng.uniform(1e-4, 1e-3, 50)
    acc = rng.normal(size=(50, 3))
    for t in (0.0, 0.3, 1.0, 1.6, 2.0):
        f = ff.compute(pos, vel, rad, time=t, accelerations=acc)
        v = volume(rad)[:, None]
        np.testing.assert_allclose(f["pressure_gradient"], RHO * v * a, rtol=1e-10)
        np.testing.assert_allclose(f["added_mass"], 0.5 * RHO * v * (a - acc), rtol=1e-10)
    # a steady field has du/dt = 0: no pressure-gradient force in a uniform flow
    steady = flowseq.FluidForces(field(u[2]), LAW, region=REGION, pressure_gradient=True, added_mass=0.5)
    f = steady.compute(pos, vel, rad)
    assert np.all(f["pressure_gradient"] == 0.0)
    assert np.all(f["added_mass"] == 0.0)


def test_periodic_cubic_du_dt_of_an_oscillating_flow(rng):
    """u = (sin(W t), 0, 0) periodic: the pressure-gradient force follows rho V W cos(W t)."""
    omega = 2 * np.pi
    times = np.linspace(0.0, 1.0, 33)
    u = np.zeros((times.size,) + GRID.shape + (3,))
    u[..., 0] = np.sin(omega * times)[:, None, None, None]
    seq = sequence_from_dataset(_seq_ds(u, times), periodic=True, time_interpolation="cubic")
    ff = flowseq.FluidForces(seq, LAW, region=REGION, pressure_gradient=True)
    pos = inner_points(rng, 5)
    rad = np.full(5, 1e-3)
    for t in (0.01, 0.37, 0.99, 4.25, -2.6):
        f = ff.compute(pos, np.zeros((5, 3)), rad, time=t)["pressure_gradient"]
        want = RHO * volume(1e-3) * omega * np.cos(omega * t)
        np.testing.assert_allclose(f[:, 0], want, atol=2e-3 * RHO * volume(1e-3) * omega)


# -- solid-body rotation ---------------------------------------------------------------------------


def test_solid_body_rotation_pressure_gradient_magnus_torque(rng):
    om = 1.7
    ds = field(solid_body(om))
    pos = inner_points(rng, 200)
    rad = rng.uniform(1e-4, 1e-3, 200)
    x, y = pos[:, 0], pos[:, 1]
    uf = np.stack([-om * y, om * x, 0 * x], axis=1)
    vel = uf + rng.normal(scale=0.01, size=(200, 3))
    wp = rng.normal(scale=0.5, size=(200, 3))
    g = flowseq.sample_gradient(ds, pos)
    np.testing.assert_allclose(g[:, 1, 0] - g[:, 0, 1], 2 * om, rtol=1e-12)  # vorticity 2 Omega
    mag = flowseq.FluidForces(ds, flowseq.Stokes(NU, RHO), region=REGION, **ALL)
    f = mag.compute(pos, vel, rad, angular_velocities=wp)
    vol = volume(rad)[:, None]
    centripetal = -(om**2) * np.stack([x, y, 0 * x], axis=1)
    np.testing.assert_allclose(f["pressure_gradient"], RHO * vol * centripetal, rtol=1e-10, atol=1e-20)
    d = 2 * rad[:, None]
    w_rel = np.array([0.0, 0.0, om]) - wp  # half the vorticity minus the particle's rotation
    np.testing.assert_allclose(f["magnus"], np.pi / 8 * RHO * d**3 * np.cross(w_rel, uf - vel), rtol=1e-9, atol=1e-22)
    re_r = np.linalg.norm(w_rel, axis=1) * (2 * rad) ** 2 / NU
    assert re_r.max() < 32  # the Stokes range
    np.testing.assert_allclose(f["torque"], np.pi * RHO * NU * d**3 * w_rel, rtol=1e-10)


def test_pressure_field_matches_the_velocity_form_in_rotation():
    om = 1.3
    x, y, _ = centres()
    p = 0.5 * om**2 * (x**2 + y**2)  # kinematic pressure of solid-body rotation
    ds = field(solid_body(om), p=p)
    # points on interior cell faces in x and y: the slope between centres is exact for a quadratic
    h = GRID.spacing
    pos = np.array([[GRID.lo[0] + i * h[0], GRID.lo[1] + j * h[1], 0.2] for i in (3, 7, 12) for j in (2, 9)])
    rad = np.full(len(pos), 5e-4)
    args = (pos, np.zeros_like(pos), rad)
    vel = flowseq.FluidForces(ds, LAW, region=REGION, pressure_gradient="velocity").compute(*args)
    fld = flowseq.FluidForces(ds, LAW, region=REGION, pressure_gradient="field", kinematic_pressure=True).compute(*args)
    np.testing.assert_allclose(fld["pressure_gradient"], vel["pressure_gradient"], rtol=1e-9, atol=1e-20)
    dyn = flowseq.FluidForces(ds, LAW, region=REGION, pressure_gradient="field").compute(*args)
    np.testing.assert_allclose(dyn["pressure_gradient"] * RHO, fld["pressure_gradient"], rtol=1e-12)


def test_neutrally_buoyant_particle_follows_a_fluid_element():
    """rho_p = rho_f, pressure gradient + added mass: the particle stays on its circle (implicit added mass)."""
    om = 2.0
    ds = field(solid_body(om))
    law = flowseq.SchillerNaumann(1e-6, RHO)  # water: a relaxation time the explicit RK4 steps resolve
    ff = flowseq.FluidForces(ds, law, region=REGION, pressure_gradient=True, added_mass=0.5)
    r = 2e-3
    m = RHO * volume(r)
    x0 = np.array([[0.5, 0.0, 0.25]])
    v0 = np.array([[0.0, om * 0.5, 0.0]])

    def accel(x, v):
        c = ff.coupling(x, v, [r])
        force = c["drag_coefficient"][:, None] * (c["fluid_velocity"] - v) + c["explicit_force"]
        return force / (m + c["added_mass"][:, None])

    x, v = x0.copy(), v0.copy()
    steps = 400
    dt = 2 * np.pi / om / steps
    for _ in range(steps):  # RK4 over one revolution
        k1x, k1v = v, accel(x, v)
        k2x, k2v = v + 0.5 * dt * k1v, accel(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = v + 0.5 * dt * k2v, accel(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = v + dt * k3v, accel(x + dt * k3x, v + dt * k3v)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    np.testing.assert_allclose(x, x0, atol=1e-6)
    np.testing.assert_allclose(v, v0, atol=1e-6)
    # without the pressure gradient and added mass, a heavy-free particle only feels drag: no centripetal push
    plain = flowseq.FluidForces(ds, law, region=REGION).compute(x0, v0, [r])
    assert np.all(plain["total"] == plain["drag"])


# -- rotating (MRF) regions: every term in the lab frame ---------------------------------------------

ROTOR = flowseq.Cylinder("z", 0.1, -0.05, 0.7, 0.0, 0.5)  # its axis off the origin: o = (0.1, -0.05, .)
ORIGIN = np.array([0.1, -0.05, 0.0])
OMEGA = 1.9


def _in_rotor(rng, n):
    r = rng.uniform(0.0, 0.55, n)
    th = rng.uniform(0.0, 2 * np.pi, n)
    return np.stack([ORIGIN[0] + r * np.cos(th), ORIGIN[1] + r * np.sin(th), rng.uniform(0.1, 0.4, n)], axis=1)


def _rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_mrf_relative_still_field_is_the_solid_body_rotation(rng):
    """A field at rest relative to the rotor is the rotor's solid-body rotation: every term as for that field stored."""
    x, y, _ = centres()
    stored = np.stack([-OMEGA * (y - ORIGIN[1]), OMEGA * (x - ORIGIN[0]), 0 * x], axis=-1)
    a = flowseq.FluidForces(
        field(np.zeros(GRID.shape + (3,))), LAW, region=REGION, mrf=flowseq.MRF(ROTOR, OMEGA, "relative"), **ALL
    )
    b = flowseq.FluidForces(field(stored), LAW, region=REGION, **ALL)
    pos = _in_rotor(rng, 300)
    vel = rng.normal(scale=0.2, size=(300, 3))
    acc = rng.normal(scale=0.1, size=(300, 3))
    args = dict(angular_velocities=rng.normal(size=(300, 3)), accelerations=acc)
    fa = a.compute(pos, vel, np.full(300, 1e-3), time=0.83, **args)
    fb = b.compute(pos, vel, np.full(300, 1e-3), **args)
    assert sorted(fa) == sorted(fb)
    for name, value in fb.items():
        assert np.abs(value).max() > 0, name
        np.testing.assert_allclose(fa[name], value, rtol=1e-9, atol=1e-12 * np.abs(value).max(), err_msg=name)
    # the centripetal acceleration -Omega^2 r, by hand
    r = pos - ORIGIN
    r[:, 2] = 0.0
    np.testing.assert_allclose(fa["pressure_gradient"], RHO * volume(1e-3) * -(OMEGA**2) * r, rtol=1e-9, atol=1e-20)


def test_mrf_absolute_uniform_field_turns_with_the_rotor(rng):
    """A uniform stored velocity U0 is R(w t) U0 at time t: no gradient, Du/Dt = Omega x u (rho V of it)."""
    u0 = np.array([0.3, -0.1, 0.05])
    ff = flowseq.FluidForces(
        field(np.broadcast_to(u0, GRID.shape + (3,)).copy()),
        LAW,
        region=REGION,
        mrf=flowseq.MRF(ROTOR, OMEGA, "absolute"),
        pressure_gradient=True,
        lift=flowseq.SaffmanMei(),
    )
    pos = _in_rotor(rng, 50)
    t = 0.41
    u = _rotation(OMEGA * t) @ u0
    f = ff.compute(pos, np.zeros((50, 3)), np.full(50, 1e-3), time=t)
    np.testing.assert_allclose(
        f["pressure_gradient"], RHO * volume(1e-3) * np.cross([0, 0, OMEGA], u) + 0 * pos, rtol=1e-12
    )
    np.testing.assert_array_equal(f["lift"], 0.0)  # no vorticity: no shear lift
    outside = np.array([[-0.8, 0.8, 0.25]])  # in the drag region, not the rotor: the field as stored, steady
    g = ff.compute(outside, np.zeros((1, 3)), [1e-3], time=t)
    np.testing.assert_array_equal(g["pressure_gradient"], 0.0)


def _linear(a, b, pos):
    return pos @ a.T + b


@pytest.mark.parametrize("frame", ["absolute", "relative"])
@pytest.mark.parametrize("transient", [False, True])
def test_mrf_terms_match_the_rotating_field_sampled_in_time(rng, frame, transient):
    """A general linear frozen field (and pressure) in a rotor, against the lab field itself, stored as frames.

    The second method: the lab field at t0 and t0 + dt, sampled on the grid
    (exact for a linear field) and blended linearly in time; at the midpoint
    its du/dt is the central difference (error O(dt^2)), its values and
    gradients those of the midpoint to the same order.
    """
    a = rng.normal(size=(3, 3))
    b = rng.normal(size=3)
    a_t = rng.normal(size=(3, 3)) if transient else np.zeros((3, 3))  # the frozen field's own change in time
    pa = rng.normal(size=3)
    centres_xyz = np.stack([c.ravel() for c in centres()], axis=1)
    w = np.array([0.0, 0.0, OMEGA])

    def frozen(tau, pts):
        return _linear(a + tau * a_t, b, pts)

    def lab(tau, pts):
        """The rotor's field as the lab sees it at time tau, at points pts (all inside the rotor here)."""
        rot = _rotation(OMEGA * tau)
        local = (pts - ORIGIN) @ rot  # R^T (x - o), row by row
        u = frozen(tau, local + ORIGIN) @ rot.T
        if frame == "relative":
            u = u + np.cross(w, pts - ORIGIN)
        p = (local + ORIGIN) @ pa
        return u, p

    t0, dt = 0.6, 1e-3
    mrf = flowseq.MRF(ROTOR, OMEGA, frame)
    if transient:
        stored = [frozen(t, centres_xyz).reshape(GRID.shape + (3,)) for t in (0.0, 1.0)]
        src = sequence_from_dataset(
            _seq_ds(np.stack(stored), (0.0, 1.0), p=np.stack([(centres_xyz @ pa).reshape(GRID.shape)] * 2))
        )
    else:
        src = field(frozen(0.0, centres_xyz).reshape(GRID.shape + (3,)), p=(centres_xyz @ pa).reshape(GRID.shape))
    frames = [lab(t, centres_xyz) for t in (t0, t0 + dt)]
    ref = sequence_from_dataset(
        _seq_ds(
            np.stack([u.reshape(GRID.shape + (3,)) for u, _ in frames]),
            (t0, t0 + dt),
            p=np.stack([p.reshape(GRID.shape) for _, p in frames]),
        )
    )
    terms = dict(ALL, pressure_gradient="field", kinematic_pressure=True)
    terms_v = dict(ALL)
    pos = _in_rotor(rng, 200)
    vel = rng.normal(scale=0.3, size=(200, 3))
    args = (pos, vel, np.full(200, 1e-3))
    kw = dict(time=t0 + dt / 2, angular_velocities=rng.normal(size=(200, 3)))
    for options in (terms, terms_v):
        got = flowseq.FluidForces(src, LAW, region=REGION, mrf=mrf, **options).compute(*args, **kw)
        want = flowseq.FluidForces(ref, LAW, region=REGION, **options).compute(*args, **kw)
        for name, value in want.items():
            scale = np.abs(value).max()
            assert scale > 0, name
            np.testing.assert_allclose(got[name], value, rtol=0, atol=1e-5 * scale, err_msg=name)


@pytest.mark.parametrize("interp", [True, False])
def test_mrf_drag_and_fluid_velocity_are_dragforces_in_two_rotors(rng, interp):
    """The forces pass reads each rotor's field as the drag pass does: bit for bit, trilinear and bin."""
    u = rng.normal(size=GRID.shape + (3,))
    rotors = [
        flowseq.MRF(flowseq.Cylinder("z", -0.45, 0.0, 0.4, 0.0, 0.5), 1.3, "relative"),
        flowseq.MRF(flowseq.Cylinder("z", 0.45, 0.0, 0.4, 0.0, 0.5), -2.1, "absolute"),
    ]
    opts = dict(region=REGION, mrf=rotors, interpolate_run=interp)
    drag = flowseq.DragForce(field(u), LAW, **opts)
    ff = flowseq.FluidForces(field(u), LAW, **opts, **ALL)
    pos = inner_points(rng, 400)
    vel = rng.normal(size=(400, 3))
    rad = np.full(400, 5e-4)
    t = 0.77
    assert sum(r.region.contains(pos).sum() for r in rotors) > 100  # many in each rotor, some outside
    np.testing.assert_array_equal(ff.compute(pos, vel, rad, time=t)["drag"], drag.compute(pos, vel, rad, time=t))
    c = ff.coupling(pos, vel, rad, time=t)
    np.testing.assert_array_equal(c["fluid_velocity"], drag.fluid_velocity(pos, time=t))


def test_a_particle_in_a_rotor_whose_sample_is_outside_the_window_is_named(rng):
    """In a rotor the field is read at the rotated position: the error says that one is outside the window."""
    window = GRID.subgrid((0, 0, 0), (10, 16, 4))  # x < 0.25
    x, y, _ = centres()
    u = np.stack([0 * x, 0 * y, 0 * x], axis=-1)[:10]
    rotor = flowseq.MRF(flowseq.Cylinder("z", 0.0, 0.0, 0.9, 0.0, 0.5), np.pi / 2, "relative")
    ff = flowseq.FluidForces(flowseq.make_field(window, {"U_fluid": u}), LAW, region=REGION, mrf=rotor, **ALL)
    p = np.array([[0.0, 0.5, 0.25]])  # in the window; a quarter turn back it is at (0.5, 0, .): outside
    with pytest.raises(
        flowseq.errors.OutsideWindowError,
        match=r"particle 0 at \(0, 0.5, 0.25\) at t=1 is in a rotating region, and the field is read at its "
        r"rotated position \(0.5, .*\), which is outside the field's window",
    ):
        ff.compute(p, np.zeros((1, 3)), [1e-3], time=1.0)


def test_tracking_with_forces_in_a_rotor_is_tracking_in_its_stored_rotation(rng):
    """track with all the terms: a rotor's still relative field gives the trajectories of the stored rotation."""
    x, y, _ = centres()
    stored = np.stack([-OMEGA * (y - ORIGIN[1]), OMEGA * (x - ORIGIN[0]), 0 * x], axis=-1)
    kw = dict(region=REGION, pressure_gradient=True, added_mass=0.5, lift=flowseq.SaffmanMei(), torque=True)
    a = flowseq.FluidForces(field(np.zeros(GRID.shape + (3,))), LAW, mrf=flowseq.MRF(ROTOR, OMEGA, "relative"), **kw)
    b = flowseq.FluidForces(field(stored), LAW, **kw)
    pos = _in_rotor(rng, 40) * [0.5, 0.5, 1.0] + ORIGIN * [0.5, 0.5, 0.0]
    run = dict(t_end=0.2, dt=0.01, gravity=(0.0, 0.0, 0.0))
    ta = flowseq.track(a, pos, np.zeros((40, 3)), np.full(40, 1e-3), 1200.0, **run)
    tb = flowseq.track(b, pos, np.zeros((40, 3)), np.full(40, 1e-3), 1200.0, **run)
    for name in ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"):
        np.testing.assert_allclose(ta[name].values, tb[name].values, rtol=1e-9, atol=1e-12, err_msg=name)
    moved = np.abs(ta["vx"].values[:, -1]).max()
    assert moved > 1e-3  # the particles were set moving by the rotating fluid


# -- simple shear: Saffman-Mei ---------------------------------------------------------------------


def mei(re_p, re_s):
    beta = re_s / (2 * re_p)
    if re_p <= 40:
        return (1 - 0.3314 * np.sqrt(beta)) * np.exp(-re_p / 10) + 0.3314 * np.sqrt(beta)
    return 0.0524 * np.sqrt(beta * re_p)


@pytest.mark.parametrize("slip", [0.05, 0.5, 12.0])  # Re_p = 0.1, 1, 24 (d = 2e-3, nu = 1e-3) ...
@pytest.mark.parametrize("d", [2e-3, 1e-2])  # ... and 0.5, 5, 120
def test_saffman_mei_in_simple_shear(slip, d):
    gamma = 3.0
    ds = field(shear(gamma))
    ff = flowseq.FluidForces(ds, LAW, region=REGION, lift=flowseq.SaffmanMei())
    y = 0.3
    pos = np.array([[0.1, y, 0.25]])
    vel = np.array([[gamma * y - slip, 0.0, 0.0]])  # lagging the fluid by `slip`
    f = ff.compute(pos, vel, [d / 2])["lift"][0]
    re_p = slip * d / NU
    re_s = gamma * d * d / NU
    want = 1.615 * d**2 * np.sqrt(RHO * NU * RHO) / np.sqrt(gamma) * mei(re_p, re_s) * slip * gamma
    np.testing.assert_allclose(f, [0.0, want, 0.0], rtol=1e-12, atol=1e-30)
    assert f[1] > 0  # a lagging particle moves towards the faster fluid (+y)
    lead = ff.compute(pos, vel + [2 * slip, 0, 0], [d / 2])["lift"][0]
    assert lead[1] < 0  # a leading one towards the slower fluid


def test_saffman_mei_both_branches_are_hit():
    assert 0.05 * 2e-3 / NU < 40 < 12.0 * 1e-2 / NU


# -- Magnus and torque models ------------------------------------------------------------------------


def test_oesterle_dinh_coefficient_and_its_stokes_limit(rng):
    ds = field(np.zeros(GRID.shape + (3,)))
    pos = np.array([[0.0, 0.0, 0.25]])
    vel = np.array([[0.3, 0.0, 0.0]])
    wp = np.array([[0.0, 0.0, 40.0]])
    d = 2e-3
    od = flowseq.FluidForces(ds, LAW, region=REGION, magnus=flowseq.OesterleDinh())
    rk = flowseq.FluidForces(ds, LAW, region=REGION, magnus=flowseq.RubinowKeller())
    f = od.compute(pos, vel, [d / 2], angular_velocities=wp)["magnus"][0]
    w_rel = -wp[0]
    u_rel = -vel[0]
    re_p = np.linalg.norm(u_rel) * d / NU
    re_r = np.linalg.norm(w_rel) * d * d / NU
    cl = 0.45 + (re_r / re_p - 0.45) * np.exp(-0.05684 * re_r**0.4 * re_p**0.3)
    want = np.pi / 8 * RHO * d**2 * cl * np.linalg.norm(u_rel) * np.cross(w_rel, u_rel) / np.linalg.norm(w_rel)
    np.testing.assert_allclose(f, want, rtol=1e-12)
    # tiny Reynolds numbers: Oesterle-Bui Dinh tends to Rubinow-Keller
    small = (pos, vel * 1e-4, [1e-5])
    a = od.compute(*small, angular_velocities=wp * 1e-2)["magnus"]
    b = rk.compute(*small, angular_velocities=wp * 1e-2)["magnus"]
    np.testing.assert_allclose(a, b, rtol=1e-3)


def test_torque_stokes_and_dennis_ranges():
    ds = field(np.zeros(GRID.shape + (3,)))
    ff = flowseq.FluidForces(ds, LAW, region=REGION, torque=True)
    d = 2e-3
    pos = np.array([[0.0, 0.0, 0.25]] * 2)
    wp = np.array([[0.0, 1.0, 0.0], [0.0, 50000.0, 0.0]])  # Re_r = 0.004 and 200: Stokes, Dennis et al.
    t = ff.compute(pos, np.zeros((2, 3)), [d / 2] * 2, angular_velocities=wp)["torque"]
    np.testing.assert_allclose(t[0], -np.pi * RHO * NU * d**3 * wp[0], rtol=1e-12)
    re_r = 50000.0 * d * d / NU
    c_r = 12.9 / np.sqrt(re_r) + 128.4 / re_r
    np.testing.assert_allclose(t[1], -(RHO / 2) * (d / 2) ** 5 * c_r * 50000.0 * wp[1], rtol=1e-12)


# -- zeros, regions, errors --------------------------------------------------------------------------


def test_zero_relative_velocity_vorticity_and_shear_give_exact_zeros(rng):
    u = np.broadcast_to([0.4, -0.2, 0.1], GRID.shape + (3,)).copy()
    ff = flowseq.FluidForces(field(u), LAW, region=REGION, **ALL)
    pos = rng.uniform(GRID.lo, GRID.hi, (100, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = ff.compute(pos, np.broadcast_to([0.4, -0.2, 0.1], (100, 3)), np.full(100, 1e-3))
    for name, arr in f.items():
        assert np.all(arr == 0.0), name
    # zero viscosity: no NaN either
    inviscid = flowseq.FluidForces(field(shear(2.0)), flowseq.SchillerNaumann(0.0, RHO), region=REGION, **ALL)
    g = inviscid.compute(pos, rng.normal(size=(100, 3)), np.full(100, 1e-3), angular_velocities=np.ones((100, 3)))
    assert all(np.all(np.isfinite(a)) for a in g.values())
    assert np.all(g["torque"] == 0.0)


def test_outside_the_region_every_term_is_zero(rng):
    small = flowseq.Sphere(0.0, 0.0, 0.25, 0.25)
    ff = flowseq.FluidForces(field(solid_body(1.0)), LAW, region=small, **ALL)
    pos = rng.uniform(GRID.lo, GRID.hi, (400, 3))
    f = ff.compute(pos, rng.normal(size=(400, 3)), np.full(400, 1e-3), angular_velocities=np.ones((400, 3)))
    out = ~small.contains(pos)
    assert out.sum() > 100
    for name, arr in f.items():
        assert np.all(arr[out] == 0.0), name
        assert np.any(arr[~out] != 0.0), name


def test_coupling_is_consistent_with_compute(rng):
    ds = field(solid_body(1.5) + shear(0.7))
    ff = flowseq.FluidForces(ds, LAW, region=REGION, **ALL)
    pos = inner_points(rng, 50)
    vel = rng.normal(size=(50, 3))
    rad = rng.uniform(1e-4, 1e-3, 50)
    wp = rng.normal(size=(50, 3))
    f = ff.compute(pos, vel, rad, angular_velocities=wp)
    c = ff.coupling(pos, vel, rad, angular_velocities=wp)
    np.testing.assert_allclose(c["drag_coefficient"][:, None] * (c["fluid_velocity"] - vel), f["drag"], rtol=1e-13)
    np.testing.assert_allclose(
        c["explicit_force"] + f["drag"] - c["added_mass"][:, None] * 0.0, f["total"], rtol=1e-12, atol=1e-20
    )
    np.testing.assert_allclose(c["added_mass"], 0.5 * RHO * volume(rad), rtol=1e-14)
    np.testing.assert_allclose(
        c["torque_coefficient"][:, None] * (c["fluid_rotation"] - wp), f["torque"], rtol=1e-12, atol=1e-25
    )


def test_errors():
    ds = field(shear(1.0))
    with pytest.raises(FlowseqError, match="lift must be None or one of flowseq.SaffmanMei"):
        flowseq.FluidForces(ds, LAW, region=REGION, lift="saffman")
    with pytest.raises(FlowseqError, match="magnus must be None"):
        flowseq.FluidForces(ds, LAW, region=REGION, magnus=flowseq.SaffmanMei())
    with pytest.raises(FlowseqError, match="pressure_gradient='grad' is not a valid choice"):
        flowseq.FluidForces(ds, LAW, region=REGION, pressure_gradient="grad")
    with pytest.raises(FieldError, match="needs a pressure variable 'p'"):
        flowseq.FluidForces(ds, LAW, region=REGION, pressure_gradient="field")
    with pytest.raises(FlowseqError, match="added_mass"):
        flowseq.FluidForces(ds, LAW, region=REGION, added_mass=-0.5)
    mrf = flowseq.MRF(flowseq.Cylinder("z", 0, 0, 0.5, 0, 0.5), 1.0)
    with pytest.raises(FlowseqError, match="an MRF region rotates with time: pass time="):
        flowseq.FluidForces(ds, LAW, region=REGION, mrf=mrf, lift=flowseq.SaffmanMei()).compute(
            [[0, 0, 0.2]], [[0, 0, 0]], [1e-3]
        )
    ff = flowseq.FluidForces(ds, LAW, region=REGION, torque=True)
    with pytest.raises(ParticleInputError, match="angular_velocities of particle 0 is not finite"):
        ff.compute([[0, 0, 0.2]], [[0, 0, 0]], [1e-3], angular_velocities=[[np.nan, 0, 0]])
    with pytest.raises(ParticleInputError, match="radius"):
        ff.compute([[0, 0, 0.2]], [[0, 0, 0]], [-1e-3])
    seq = sequence_from_dataset(_seq_ds(np.zeros((4,) + GRID.shape + (3,))))
    with pytest.raises(FlowseqError, match="needs a time"):
        flowseq.FluidForces(seq, LAW, region=REGION, torque=True).compute([[0, 0, 0.2]], [[0, 0, 0]], [1e-3])


def test_pickle_and_repr():
    ff = flowseq.FluidForces(field(shear(1.0)), LAW, region=REGION, **ALL)
    back = pickle.loads(pickle.dumps(ff))
    args = ([[0.1, 0.2, 0.2]], [[0.0, 0.0, 0.0]], [1e-3])
    for k, v in ff.compute(*args).items():
        np.testing.assert_array_equal(back.compute(*args)[k], v)
    assert "SaffmanMei()" in repr(ff) and "torque=True" in repr(ff)
    assert flowseq.SaffmanMei() == flowseq.SaffmanMei() and flowseq.RubinowKeller() != flowseq.OesterleDinh()


# -- flowseq drag ------------------------------------------------------------------------------------


def test_cli_drag_writes_each_term(tmp_path, capsys):
    import pandas as pd
    import xarray as xr

    from flowseq.cli import main

    x, _, _ = centres()
    flowseq.write_field(field(shear(2.0), p=0.5 * x), tmp_path / "u.nc")
    parts = tmp_path / "p.csv"
    parts.write_text("x,y,z,vx,vy,vz,radius\n0.1,0.3,0.25,0,0,0,0.001\n0.4,-0.2,0.2,0.1,0,0,0.002\n")
    model = ["--fluid_viscosity", str(NU), "--fluid_density", str(RHO)]
    terms = ["--lift", "saffman_mei", "--magnus", "oesterle_dinh", "--pressure-gradient", "field"]
    terms += ["--kinematic-pressure", "--added-mass", "0.5", "--torque"]
    out = tmp_path / "f.csv"
    assert main(["drag", str(tmp_path / "u.nc"), str(parts), "-o", str(out), *model, *terms]) == 0
    table = pd.read_csv(out)
    pos = table[["x", "y", "z"]].to_numpy()
    ref = flowseq.FluidForces(
        field(shear(2.0), p=0.5 * x),
        LAW,
        region=REGION,
        lift=flowseq.SaffmanMei(),
        magnus=flowseq.OesterleDinh(),
        pressure_gradient="field",
        kinematic_pressure=True,
        added_mass=0.5,
        torque=True,
    ).compute(pos, [[0, 0, 0], [0.1, 0, 0]], [1e-3, 2e-3])
    np.testing.assert_allclose(table[["fx", "fy", "fz"]], ref["total"], rtol=1e-12)
    np.testing.assert_allclose(table[["lift_fx", "lift_fy", "lift_fz"]], ref["lift"], rtol=1e-12)
    np.testing.assert_allclose(
        table[["pressure_gradient_fx", "pressure_gradient_fy", "pressure_gradient_fz"]],
        ref["pressure_gradient"],
        rtol=1e-12,
    )
    np.testing.assert_allclose(table[["tx", "ty", "tz"]], ref["torque"], rtol=1e-12)
    nc = tmp_path / "f.nc"
    assert main(["drag", str(tmp_path / "u.nc"), str(parts), "-o", str(nc), *model, "--pressure-gradient"]) == 0
    with xr.open_dataset(nc) as ds:
        assert {"fx", "drag_fx", "pressure_gradient_fz"} <= set(ds.data_vars) and "lift_fx" not in ds
    assert (
        main(["drag", str(tmp_path / "u.nc"), str(parts), "-o", str(tmp_path / "g.csv"), *model, "--magnus", "x"]) == 2
    )
    assert "invalid choice" in capsys.readouterr().err
