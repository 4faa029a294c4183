"""DragForce: physics, region shapes, kernel vs numpy reference, options, errors, particle files."""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from flowseq import (
    Block,
    Cone,
    ConstantCd,
    Cylinder,
    Dallavalle,
    DragForce,
    FlowseqError,
    FlowseqWarning,
    Grid,
    HaiderLevenspiel,
    SchillerNaumann,
    Sphere,
    Stokes,
    make_field,
    sample,
)
from flowseq.errors import FieldError, MeshCheckError, OutputExistsError, ParticleInputError, RegionError
from flowseq.io.particles import read_particles, write_forces
from flowseq.kernels import _jit as K
from flowseq.source import SteadySource

NU = 2e-4
RHO = 1000.0


# -- fixtures ----------------------------------------------------------------------


@pytest.fixture
def grid():
    return Grid((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), (8, 6, 5))


@pytest.fixture
def random_field(grid, rng):
    u = rng.normal(size=grid.shape + (3,))
    rho = 900.0 + 200.0 * rng.random(grid.shape)
    return make_field(grid, {"U_fluid": u, "rho_fluid": rho})


@pytest.fixture
def uniform_field(grid):
    u = np.zeros(grid.shape + (3,))
    u[..., 0] = 2.0
    u[..., 2] = -1.0
    return make_field(grid, {"U_fluid": u})


@pytest.fixture
def box(grid):
    return Block(-1.0, 1.0, -1.0, 1.0, 0.0, 2.0)


def particles(rng, n, lo=(-1, -1, 0), hi=(1, 1, 2), rmax=0.01):
    lo, hi = np.array(lo, float), np.array(hi, float)
    pos = lo + rng.random((n, 3)) * (hi - lo)
    vel = rng.normal(size=(n, 3))
    rad = rmax * (0.1 + rng.random(n))
    return pos, vel, rad


# -- independent numpy reference -----------------------------------------------------


def ref_interp(grid, arr, pts, interp=True):
    """Trilinear with clamping (or the bin value) from a (nx, ny, nz[, C]) array, numpy only."""
    if arr.ndim == 3:
        return ref_interp(grid, arr[..., None], pts, interp)[:, 0]
    if not interp:
        i = grid.bin_indices(pts)
        return arr[i[:, 0], i[:, 1], i[:, 2]].astype(np.float64)
    n = np.array(grid.shape)
    t = np.clip((pts - grid.lo) / grid.spacing - 0.5, 0.0, n - 1)
    i0 = np.minimum(np.floor(t).astype(int), np.maximum(n - 2, 0))
    f = t - i0
    i1 = np.minimum(i0 + 1, n - 1)
    out = 0.0
    for cx, cy, cz in np.ndindex(2, 2, 2):
        w = np.where(cx, f[:, 0], 1 - f[:, 0]) * np.where(cy, f[:, 1], 1 - f[:, 1]) * np.where(cz, f[:, 2], 1 - f[:, 2])
        ix = np.where(cx, i1[:, 0], i0[:, 0])
        iy = np.where(cy, i1[:, 1], i0[:, 1])
        iz = np.where(cz, i1[:, 2], i0[:, 2])
        out = out + w[:, None] * arr[ix, iy, iz].astype(np.float64)
    return out


def ref_cd(law, re):
    """Cd from the published formulas, written again here."""
    if isinstance(law, SchillerNaumann):
        return np.maximum(0.44, 24.0 / re * (1.0 + 0.15 * re**0.687))
    if isinstance(law, ConstantCd):
        return np.full_like(re, law.cd_value)
    if isinstance(law, Stokes):
        return 24.0 / re
    if isinstance(law, Dallavalle):
        return (0.63 + 4.8 / np.sqrt(re)) ** 2
    phi = law.sphericity
    a = math.exp(2.3288 - 6.4581 * phi + 2.4486 * phi**2)
    b = 0.0964 + 0.5565 * phi
    c = math.exp(4.905 - 13.8944 * phi + 18.4222 * phi**2 - 10.2599 * phi**3)
    d = math.exp(1.4681 + 12.2584 * phi - 20.7322 * phi**2 + 15.8855 * phi**3)
    return 24.0 / re * (1.0 + a * re**b) + c / (1.0 + d / re)


def ref_force(grid, ds, law, region, pos, vel, rad, attenuate=1.0, interp=True, use_rho=False):
    """F = attenuate * 0.5 rho Cd(Re) pi r^2 |U| U inside the region, 0 outside (SPEC §5)."""
    p = pos.astype(np.float64)
    u = ref_interp(grid, ds["U_fluid"].values, p, interp)
    rel = u - vel.astype(np.float64)
    speed = np.linalg.norm(rel, axis=1)
    r = rad.astype(np.float64)
    re = speed * 2 * r / law.fluid_viscosity
    rho = ref_interp(grid, ds["rho_fluid"].values, p, interp) if use_rho else law.fluid_density
    f = attenuate * 0.5 * rho * ref_cd(law, re) * np.pi * r**2 * speed
    out = f[:, None] * rel
    out[~region.contains(p)] = 0.0
    return out


LAWS = [
    pytest.param(SchillerNaumann(NU, RHO), id="SN"),
    pytest.param(ConstantCd(0.6, NU, RHO), id="const"),
    pytest.param(Stokes(NU, RHO), id="Stokes"),
    pytest.param(Dallavalle(NU, RHO), id="Dallavalle"),
    pytest.param(HaiderLevenspiel(NU, RHO, sphericity=0.7), id="HL"),
]


# -- kernel vs reference ---------------------------------------------------------------


@pytest.mark.parametrize("law", LAWS)
def test_kernel_matches_numpy_reference(rng, grid, random_field, law):
    region = Cylinder("z", 0.1, -0.05, 0.8, 0.2, 1.9)
    pos, vel, rad = particles(rng, 400)
    drag = DragForce(random_field, law, region=region)
    got = drag.compute(pos, vel, rad)
    ref = ref_force(grid, random_field, law, region, pos, vel, rad)
    assert np.count_nonzero(ref[:, 0]) > 50
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("interp", [True, False], ids=["trilinear", "bin"])
@pytest.mark.parametrize("use_rho", [False, True], ids=["rho-const", "rho-field"])
def test_kernel_matches_reference_parallel_path(rng, grid, random_field, box, interp, use_rho):
    n = K.PARALLEL_MIN + 501
    pos, vel, rad = particles(rng, n)
    law = SchillerNaumann(NU, 0.0 if use_rho else RHO)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FlowseqWarning)
        drag = DragForce(
            random_field, law, region=box, interpolate_run=interp, use_density_field=use_rho, attenuate=0.8
        )
    got = drag.compute(pos, vel, rad)
    ref = ref_force(grid, random_field, law, box, pos, vel, rad, attenuate=0.8, interp=interp, use_rho=use_rho)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    # the serial path gives the same numbers
    got_serial = np.vstack(
        [drag.compute(pos[i : i + 1000], vel[i : i + 1000], rad[i : i + 1000]) for i in range(0, n, 1000)]
    )
    np.testing.assert_array_equal(got_serial, got)


# -- physics --------------------------------------------------------------------------


@pytest.mark.parametrize("law_cls", [SchillerNaumann, Stokes])
def test_stokes_limit(grid, uniform_field, box, law_cls):
    """Re << 1: F = 3 pi mu d U with mu = rho nu."""
    law = law_cls(fluid_viscosity=1e-2, fluid_density=RHO)
    r = np.array([1e-8, 3e-8])
    pos = np.array([[0.1, 0.2, 0.3], [-0.5, 0.5, 1.5]])
    vel = np.zeros((2, 3))
    f = DragForce(uniform_field, law, region=box).compute(pos, vel, r)
    u = np.array([2.0, 0.0, -1.0])
    re = np.linalg.norm(u) * 2 * r / 1e-2
    assert re.max() < 2e-5  # SN deviates by 0.15 Re^0.687 < 1e-4
    expected = 3 * np.pi * (RHO * 1e-2) * (2 * r)[:, None] * u
    np.testing.assert_allclose(f, expected, rtol=1e-4 if law_cls is SchillerNaumann else 1e-13)


def test_newton_regime_force_by_hand(grid, uniform_field, box):
    """Re ~ 2e4 with Schiller-Naumann: Cd = 0.44, F = 0.5 rho 0.44 pi r^2 |U| U."""
    law = SchillerNaumann(NU, RHO)
    r = 1.0
    pos = np.array([[0.0, 0.0, 1.0]])
    f = DragForce(uniform_field, law, region=box).compute(pos, np.zeros((1, 3)), np.array([r]))
    u = np.array([2.0, 0.0, -1.0])
    np.testing.assert_allclose(f[0], 0.5 * RHO * 0.44 * np.pi * np.linalg.norm(u) * u, rtol=1e-13)


@pytest.mark.parametrize(
    "law, cd",
    [
        pytest.param(SchillerNaumann(0.0, RHO), 0.44, id="SN"),
        pytest.param(Dallavalle(0.0, RHO), 0.3969, id="Dallavalle"),
        pytest.param(HaiderLevenspiel(0.0, RHO), HaiderLevenspiel().C, id="HL"),
        pytest.param(ConstantCd(0.9, 0.0, RHO), 0.9, id="const"),
        pytest.param(Stokes(0.0, RHO), 0.0, id="Stokes-zero"),
    ],
)
def test_viscosity_zero_gives_newton_cd(uniform_field, box, law, cd):
    pos = np.array([[0.0, 0.0, 1.0], [0.5, 0.5, 0.5]])
    vel = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, -1.0]])  # the second one moves with the fluid
    r = np.array([0.01, 0.01])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = DragForce(uniform_field, law, region=box).compute(pos, vel, r)
    u = np.array([2.0, 0.0, -1.0])
    np.testing.assert_allclose(f[0], 0.5 * RHO * cd * np.pi * 1e-4 * np.linalg.norm(u) * u, rtol=1e-13)
    assert np.all(f[1] == 0.0)


@pytest.mark.parametrize("law", LAWS)
def test_zero_relative_velocity_is_exactly_zero(rng, random_field, box, law):
    pos, _, rad = particles(rng, 300)
    drag = DragForce(random_field, law, region=box)
    vel = drag.fluid_velocity(pos)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            f = drag.compute(pos, vel, rad)
    assert np.all(f == 0.0)


def test_zero_radius_is_zero(uniform_field, box):
    f = DragForce(uniform_field, SchillerNaumann(NU, RHO), region=box).compute([[0, 0, 1]], [[0, 0, 0]], [0.0])
    assert np.all(f == 0.0)


def test_attenuate_scales(rng, random_field, box):
    pos, vel, rad = particles(rng, 100)
    full = DragForce(random_field, SchillerNaumann(NU, RHO), region=box).compute(pos, vel, rad)
    half = DragForce(random_field, SchillerNaumann(NU, RHO), region=box, attenuate=0.5).compute(pos, vel, rad)
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-15)
    off = DragForce(random_field, SchillerNaumann(NU, RHO), region=box, attenuate=0.0).compute(pos, vel, rad)
    assert np.all(off == 0.0)


def test_density_field_is_sampled(rng, grid, random_field, box):
    """With use_density_field the force at each particle equals the constant-density force at the sampled rho."""
    pos, vel, rad = particles(rng, 50)
    rho_at = sample(random_field, "rho_fluid", pos)
    f_field = DragForce(random_field, SchillerNaumann(NU), region=box, use_density_field=True).compute(pos, vel, rad)
    f_one = DragForce(random_field, SchillerNaumann(NU, 1.0), region=box).compute(pos, vel, rad)
    np.testing.assert_allclose(f_field, f_one * rho_at[:, None], rtol=1e-13)
    drag = DragForce(random_field, SchillerNaumann(NU), region=box, use_density_field=True)
    np.testing.assert_allclose(drag.fluid_density(pos), rho_at, rtol=1e-14)
    np.testing.assert_array_equal(DragForce(random_field, SchillerNaumann(NU, RHO), region=box).fluid_density(pos), RHO)


@pytest.mark.parametrize("n", [300, K.PARALLEL_MIN + 300], ids=["serial", "parallel"])
def test_fluid_velocity_inside_and_outside(rng, random_field, n):
    region = Sphere(0.0, 0.0, 1.0, 0.6)
    drag = DragForce(random_field, SchillerNaumann(NU, RHO), region=region)
    pos, _, _ = particles(rng, n)
    u = drag.fluid_velocity(pos)
    inside = region.contains(pos)
    assert 0 < inside.sum() < n
    np.testing.assert_allclose(u[inside], sample(random_field, "U_fluid", pos[inside]), rtol=1e-14)
    assert np.all(u[~inside] == 0.0)


# -- regions ------------------------------------------------------------------------------

EPS = 1e-6

REGION_CASES = [
    pytest.param(Block(-0.5, 0.5, -0.4, 0.4, 0.2, 1.8), [0.5 - EPS, 0.0, 1.0], [0.5 + EPS, 0.0, 1.0], id="block-x"),
    pytest.param(Block(-0.5, 0.5, -0.4, 0.4, 0.2, 1.8), [0.0, 0.0, 0.2], [0.0, 0.0, 0.2 - EPS], id="block-face"),
    pytest.param(
        Cylinder("z", 0.1, -0.2, 0.5, 0.3, 1.7), [0.6 - EPS, -0.2, 1.0], [0.6 + EPS, -0.2, 1.0], id="cyl-side"
    ),
    pytest.param(Cylinder("z", 0.1, -0.2, 0.5, 0.3, 1.7), [0.1, -0.2, 1.7], [0.1, -0.2, 1.7 + EPS], id="cyl-cap"),
    # box corner region of a cylinder: inside the bounding box, outside the shape
    pytest.param(Cylinder("x", 0.0, 1.0, 0.5, -0.8, 0.8), [0.0, 0.3, 1.3], [0.0, 0.45, 1.45], id="cyl-x-corner"),
    pytest.param(
        Cylinder("y", 0.2, 1.0, 0.7, -0.5, 0.5), [0.2 + 0.7 - EPS, 0.0, 1.0], [0.2, 0.0, 1.0 + 0.7 + EPS], id="cyl-y"
    ),
    # cone along z: radius 0.2 at z=0.5, 0.8 at z=1.5 -> 0.5 at z=1.0
    pytest.param(Cone("z", 0.0, 0.0, 0.2, 0.8, 0.5, 1.5), [0.5 - EPS, 0.0, 1.0], [0.5 + EPS, 0.0, 1.0], id="cone-mid"),
    pytest.param(Cone("z", 0.0, 0.0, 0.2, 0.8, 0.5, 1.5), [0.0, 0.2 - EPS, 0.5], [0.0, 0.3, 0.6], id="cone-narrow-end"),
    pytest.param(Sphere(0.1, 0.0, 1.0, 0.5), [0.1, 0.5 - EPS, 1.0], [0.1, 0.5 + EPS, 1.0], id="sphere"),
    pytest.param(Sphere(0.1, 0.0, 1.0, 0.5), [0.1, 0.0, 1.5], [0.45, 0.35, 1.35], id="sphere-pole-vs-corner"),
]


@pytest.mark.parametrize("region, inside, outside", REGION_CASES)
def test_region_just_inside_just_outside(uniform_field, region, inside, outside):
    assert region.contains(np.array([inside]))[0] and not region.contains(np.array([outside]))[0]
    drag = DragForce(uniform_field, SchillerNaumann(NU, RHO), region=region)
    f = drag.compute(np.array([inside, outside]), np.zeros((2, 3)), np.full(2, 0.01))
    assert f[0, 0] > 0 and f[0, 1] == 0.0 and f[0, 2] < 0
    assert np.all(f[1] == 0.0)


@pytest.mark.parametrize("region", [p.values[0] for p in REGION_CASES[::2]], ids=lambda r: type(r).__name__)
def test_kernel_region_test_agrees_with_contains(rng, uniform_field, region):
    lo, hi = region.bounds
    pos = lo - 0.05 + rng.random((3000, 3)) * (hi - lo + 0.1)
    pos = np.clip(pos, (-1, -1, 0), (1, 1, 2))
    # points exactly on the surface, built from the region's numbers, count as inside
    drag = DragForce(uniform_field, SchillerNaumann(NU, RHO), region=region)
    f = drag.compute(pos, np.zeros_like(pos), np.full(len(pos), 0.01))
    np.testing.assert_array_equal(f[:, 0] != 0.0, region.contains(pos))


def test_surface_points_are_inside(uniform_field):
    cyl = Cylinder("z", 0.1, -0.2, 0.5, 0.3, 1.7)
    ang = np.linspace(0, 2 * np.pi, 64)
    pos = np.column_stack([0.1 + 0.5 * np.cos(ang), -0.2 + 0.5 * np.sin(ang), np.full(64, 1.0)])
    f = DragForce(uniform_field, SchillerNaumann(NU, RHO), region=cyl).compute(
        pos, np.zeros_like(pos), np.full(64, 0.01)
    )
    np.testing.assert_array_equal(f[:, 0] > 0, cyl.contains(pos))
    assert cyl.contains(pos).all()


# -- options ----------------------------------------------------------------------------------


def test_check_mesh(uniform_field, box, grid):
    hmin = grid.spacing.min()  # 0.25 along x
    drag = DragForce(
        uniform_field, SchillerNaumann(NU, RHO), region=Block(-0.5, 0.5, -0.5, 0.5, 0.5, 1.5), check_mesh=True
    )
    pos = np.array([[0.0, 0.0, 1.0], [0.9, 0.9, 0.1], [0.1, 0.1, 1.1]])
    rad = np.array([0.1, 0.2, 0.13])  # particle 1 is too large but outside the region
    drag.compute(pos[:2], np.zeros((2, 3)), rad[:2])
    assert 2 * 0.13 > hmin
    with pytest.raises(
        MeshCheckError,
        match=r"particle 2 in the region has diameter 0\.26, larger than the smallest bin size 0\.25 of the field's grid",
    ):
        drag.compute(pos, np.zeros((3, 3)), rad)
    # off: no check
    DragForce(uniform_field, SchillerNaumann(NU, RHO), region=box).compute(pos, np.zeros((3, 3)), rad)


def test_out_in_place(rng, random_field, box):
    pos, vel, rad = particles(rng, 40)
    drag = DragForce(random_field, SchillerNaumann(NU, RHO), region=box)
    out = np.full((40, 3), np.nan)
    res = drag.compute(pos, vel, rad, out=out)
    assert res is out
    np.testing.assert_array_equal(out, drag.compute(pos, vel, rad))
    with pytest.raises(
        FlowseqError, match=r"out must be a float64 array of shape \(40, 3\), got float32 array of shape \(40, 3\)"
    ):
        drag.compute(pos, vel, rad, out=np.empty((40, 3), np.float32))
    with pytest.raises(
        FlowseqError, match=r"out must be a float64 array of shape \(40, 3\), got float64 array of shape \(39, 3\)"
    ):
        drag.compute(pos, vel, rad, out=np.empty((39, 3)))
    with pytest.raises(FlowseqError, match=r"out must be a C-contiguous, writeable array"):
        drag.compute(pos, vel, rad, out=np.empty((3, 40)).T)


def test_float32_inputs_and_storage(rng, grid, random_field, box):
    pos, vel, rad = particles(rng, 200)
    p32, v32, r32 = pos.astype(np.float32), vel.astype(np.float32), rad.astype(np.float32)
    law = SchillerNaumann(NU, RHO)
    drag = DragForce(random_field, law, region=box)
    assert drag.storage_dtype == np.float64
    # float32 particles = float64 particles holding the same (rounded) values
    f = drag.compute(p32, v32, r32)
    assert f.dtype == np.float64
    np.testing.assert_array_equal(
        f, drag.compute(p32.astype(np.float64), v32.astype(np.float64), r32.astype(np.float64))
    )
    # mixed dtypes and lists work too
    np.testing.assert_array_equal(drag.compute(p32, vel, rad.tolist()), drag.compute(p32.astype(np.float64), vel, rad))
    # float32 storage: kept as stored, computed in float64
    f32 = random_field.astype(np.float32)
    drag32 = DragForce(f32, law, region=box, use_density_field=True)
    assert drag32.storage_dtype == np.float32
    ref = ref_force(grid, f32, law, box, pos, vel, rad, use_rho=True)
    np.testing.assert_allclose(drag32.compute(pos, vel, rad), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    ref = ref_force(grid, f32, law, box, p32, v32, r32)
    np.testing.assert_allclose(
        DragForce(f32, law, region=box).compute(p32, v32, r32), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max()
    )


def test_steady_source_keeps_one_contiguous_array(random_field):
    src = SteadySource(random_field.astype(np.float32))
    u = src.array("U_fluid")
    assert u.dtype == np.float32 and u.flags.c_contiguous and u.shape == (8, 6, 5, 3)
    ((w, arrays),) = src.frames_at(None, ["U_fluid"])
    assert w == 1.0 and arrays["U_fluid"] is u


def test_time_ignored_for_steady(rng, random_field, box):
    pos, vel, rad = particles(rng, 10)
    drag = DragForce(random_field, SchillerNaumann(NU, RHO), region=box)
    np.testing.assert_array_equal(drag.compute(pos, vel, rad, time=12.5), drag.compute(pos, vel, rad))


def test_empty_particle_set(random_field, box):
    f = DragForce(random_field, SchillerNaumann(NU, RHO), region=box).compute(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    )
    assert f.shape == (0, 3) and f.dtype == np.float64


# -- transient sources and MRF plumbing -------------------------------------------------------


class FrameSource:
    """A minimal transient source: fixed frames with weights given by a function of time."""

    is_transient = True
    variables = ("U_fluid", "rho_fluid")
    times = None  # the protocol's attribute; unused by DragForce

    def __init__(self, grid, datasets, weights):
        self.grid = grid
        self.datasets = datasets
        self.weights = weights

    def frames_at(self, time, names, *, npoints=None):
        return [(w, {n: ds[n].values for n in names}) for w, ds in zip(self.weights(time), self.datasets)]


def _scaled(ds, a, b):
    out = ds.copy(deep=True)
    out["U_fluid"] = ds["U_fluid"] * a + b
    out["rho_fluid"] = ds["rho_fluid"] * (1.0 + 0.1 * a)
    return out


@pytest.mark.parametrize("nframes", [2, 4])
def test_transient_blend(rng, grid, random_field, box, nframes):
    frames = [_scaled(random_field, a, b) for a, b in [(1, 0), (2, 0.5), (-1, 1), (0.5, -2)][:nframes]]
    weights = (lambda t: (1 - t, t)) if nframes == 2 else (lambda t: (-0.0625, 0.5625, 0.5625, -0.0625))
    src = FrameSource(grid, frames, weights)
    law = HaiderLevenspiel(NU, RHO, 0.8)
    drag = DragForce(src, law, region=box, use_density_field=True)
    assert drag.is_transient and drag.storage_dtype is None
    pos, vel, rad = particles(rng, 200)
    t = 0.3
    ws = weights(t)
    blended = make_field(
        grid,
        {
            "U_fluid": sum(w * f["U_fluid"].values for w, f in zip(ws, frames)),
            "rho_fluid": sum(w * f["rho_fluid"].values for w, f in zip(ws, frames)),
        },
    )
    ref = ref_force(grid, blended, law, box, pos, vel, rad, use_rho=True)
    np.testing.assert_allclose(drag.compute(pos, vel, rad, time=t), ref, rtol=1e-11, atol=1e-12 * np.abs(ref).max())
    with pytest.raises(FlowseqError, match=r"a FlowSequence needs a time: pass time=\.\.\."):
        drag.compute(pos, vel, rad)
    with pytest.raises(FlowseqError, match=r"a FlowSequence needs a time: pass time=\.\.\."):
        drag.fluid_velocity(pos)


def test_npoints_passed_to_sources_that_take_it(rng, grid, random_field, box):
    seen = []

    class Counting(FrameSource):
        def frames_at(self, time, names, *, npoints=None):
            seen.append(npoints)
            return super().frames_at(time, names, npoints=npoints)

    drag = DragForce(Counting(grid, [random_field], lambda t: (1.0,)), SchillerNaumann(NU, RHO), region=box)
    pos, vel, rad = particles(rng, 37)
    drag.compute(pos, vel, rad, time=1.0)
    drag.fluid_velocity(pos[:5], time=1.0)
    sample(Counting(grid, [random_field], lambda t: (1.0,)), "U_fluid", pos[:3], time=1.0)
    assert seen == [37, 5, 3]


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("n", [400, K.PARALLEL_MIN + 400], ids=["serial", "parallel"])
@pytest.mark.parametrize("velocity", ["absolute", "relative"])
def test_mrf_kernel_plumbing(rng, grid, random_field, box, velocity, n):
    """An MRF-like object (region, angular_velocity, velocity) goes through the kernel as SPEC §6 says."""
    cyl = Cylinder("z", 0.1, -0.1, 0.6, 0.2, 1.8)
    w, t = 3.0, 0.4
    mrf = SimpleNamespace(region=cyl, angular_velocity=w, velocity=velocity)
    drag = DragForce(random_field, SchillerNaumann(NU, RHO), region=box, mrf=mrf)
    pos, vel, rad = particles(rng, n)
    o = np.array([0.1, -0.1, 0.0])
    inside = cyl.contains(pos)
    assert 0.1 * n < inside.sum() < 0.9 * n
    mapped = pos.copy()
    mapped[inside] = (pos[inside] - o) @ _rot_z(-w * t).T + o
    u = ref_interp(grid, random_field["U_fluid"].values, mapped)
    u[inside] = u[inside] @ _rot_z(w * t).T
    if velocity == "relative":
        u[inside] += np.cross([0.0, 0.0, w], pos[inside] - o)
    np.testing.assert_allclose(drag.fluid_velocity(pos, time=t), u, rtol=1e-12, atol=1e-12)
    rel = u - vel
    speed = np.linalg.norm(rel, axis=1)
    re = speed * 2 * rad / NU
    ref = (0.5 * RHO * np.maximum(0.44, 24 / re * (1 + 0.15 * re**0.687)) * np.pi * rad**2 * speed)[:, None] * rel
    np.testing.assert_allclose(drag.compute(pos, vel, rad, time=t), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    with pytest.raises(FlowseqError, match=r"an MRF region rotates with time: pass time=\.\.\."):
        drag.compute(pos, vel, rad)


def test_mrf_errors(random_field, box):
    with pytest.raises(RegionError, match=r"an MRF region must be a Cylinder or Cone"):
        DragForce(
            random_field, SchillerNaumann(NU, RHO), region=box, mrf=SimpleNamespace(region=box, angular_velocity=1.0)
        )
    with pytest.raises(FlowseqError, match=r"mrf must be a flowseq.MRF or a list of them, got str"):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=box, mrf="fan")
    big = Cylinder("z", 0.0, 0.0, 1.5, 0.0, 1.0)
    with pytest.warns(
        FlowseqWarning,
        match=r"part of the MRF region Cylinder\('z', 0\.0, 0\.0, 1\.5, 0\.0, 1\.0\) lies outside the field's grid",
    ):
        DragForce(
            random_field, SchillerNaumann(NU, RHO), region=box, mrf=SimpleNamespace(region=big, angular_velocity=1.0)
        )


# -- errors ---------------------------------------------------------------------------------------


def test_particle_input_errors(rng, random_field, box):
    drag = DragForce(random_field, SchillerNaumann(NU, RHO), region=box)
    pos, vel, rad = particles(rng, 5)
    with pytest.raises(ParticleInputError, match=r"positions must have shape \(N, 3\), got \(5, 2\)"):
        drag.compute(pos[:, :2], vel, rad)
    with pytest.raises(ParticleInputError, match=r"radii must have shape \(N,\), got \(5, 1\)"):
        drag.compute(pos, vel, rad[:, None])
    with pytest.raises(ParticleInputError, match=r"must describe the same particles: got 5, 4 and 5 rows"):
        drag.compute(pos, vel[:4], rad)
    with pytest.raises(ParticleInputError, match=r"velocities must be an array of numbers, got dtype <U1"):
        drag.compute(pos, np.full((5, 3), "a"), rad)
    bad = vel.copy()
    bad[3, 1] = np.nan
    bad[4, 0] = np.inf
    with pytest.raises(
        ParticleInputError, match=r"particle 3: velocities has the non-finite value nan \(2 particle\(s\) affected\)"
    ):
        drag.compute(pos, bad, rad)
    bad_pos = pos.copy()
    bad_pos[2, 2] = -np.inf  # outside the region too: still an error
    with pytest.raises(ParticleInputError, match=r"particle 2: positions has the non-finite value -inf"):
        drag.compute(bad_pos, vel, rad)
    neg = rad.copy()
    neg[1] = -0.002
    with pytest.raises(ParticleInputError, match=r"particle 1: radius -0\.002 is negative"):
        drag.compute(pos, vel, neg)
    with pytest.raises(ParticleInputError, match=r"particle 0: positions has the non-finite value nan"):
        drag.fluid_velocity([[np.nan, 0, 1]])


def test_construction_errors(grid, random_field, uniform_field, box):
    with pytest.raises(
        RegionError,
        match=r"reaches beyond the field's grid: its bounding box is \(-1, -1, 0\) \.\. \(1, 1, 2\.5\), the grid covers \(-1, -1, 0\) \.\. \(1, 1, 2\)",
    ):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=Block(-1, 1, -1, 1, 0, 2.5))
    with pytest.raises(
        RegionError,
        match=r"the region Sphere\(.*1\.2\) reaches beyond the field's grid: its bounding box is \(-1\.2, -1\.2, -0\.2\) \.\. \(1\.2, 1\.2, 2\.2\)",
    ):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=Sphere(0, 0, 1, 1.2))
    with pytest.raises(
        FieldError,
        match=r"use_density_field=True needs a 'rho_fluid' variable in the field; read it with read_field\(\.\.\., rho_file=\.\.\.\) \(file_rho",
    ):
        DragForce(uniform_field, SchillerNaumann(NU), region=box, use_density_field=True)
    with pytest.raises(FieldError, match=r"the field has no 'U_fluid' \(fluid velocity\); it has rho_fluid"):
        DragForce(random_field[["rho_fluid"]], SchillerNaumann(NU, RHO), region=box)
    with pytest.raises(FlowseqError, match=r"model must be a drag law such as flowseq.SchillerNaumann"):
        DragForce(random_field, "Schiller_Naumann", region=box)
    with pytest.raises(RegionError, match=r"region must be a Block, Cylinder, Cone or Sphere, got tuple"):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=(0, 1, 0, 1, 0, 1))
    with pytest.raises(FlowseqError, match=r"attenuate must be a finite number >= 0, got -1"):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=box, attenuate=-1)
    with pytest.raises(FlowseqError, match=r"time must be a number, got 'now'"):
        DragForce(random_field, SchillerNaumann(NU, RHO), region=box).compute(
            [[0, 0, 1]], [[0, 0, 0]], [0.1], time="now"
        )
    with pytest.raises(
        FieldError, match=r"a field must be an xarray.Dataset \(steady\) or a FlowSequence \(transient\), got dict"
    ):
        DragForce({}, SchillerNaumann(NU, RHO), region=box)


def test_zero_density_warns(random_field, box):
    with pytest.warns(
        FlowseqWarning, match=r"has fluid_density 0 and use_density_field is off: every drag force will be zero"
    ):
        drag = DragForce(random_field, SchillerNaumann(NU), region=box)
    assert np.all(drag.compute([[0, 0, 1]], [[1, 0, 0]], [0.1]) == 0.0)


def test_bad_source_frames(grid, random_field, box):
    src = FrameSource(grid, [random_field] * 5, lambda t: (0.2,) * 5)
    drag = DragForce(src, SchillerNaumann(NU, RHO), region=box)
    with pytest.raises(FieldError, match=r"a field source must give 1 to 4 frames \(weight, arrays\), got 5"):
        drag.compute([[0, 0, 1]], [[0, 0, 0]], [0.1], time=0.0)
    wrong = make_field(Grid((-1, -1, 0), (1, 1, 2), (4, 6, 5)), {"U_fluid": np.zeros((4, 6, 5, 3))})
    drag = DragForce(FrameSource(grid, [wrong], lambda t: (1.0,)), SchillerNaumann(NU, RHO), region=box)
    with pytest.raises(
        FieldError, match=r"frame 0 of the field source: 'U_fluid' has shape \(4, 6, 5, 3\), expected \(8, 6, 5, 3\)"
    ):
        drag.compute([[0, 0, 1]], [[0, 0, 0]], [0.1], time=0.0)


# -- particle and force files --------------------------------------------------------------------


def test_read_particles_comma_and_whitespace(tmp_path):
    a = tmp_path / "p.csv"
    a.write_text('"radius","x","y","z","vx","vy","vz","id"\n0.1,1,2,3,4,5,6,7\n\n0.2,-1,-2,-3,-4,-5,-6,8\n')
    pos, vel, rad = read_particles(a)
    np.testing.assert_array_equal(pos, [[1, 2, 3], [-1, -2, -3]])
    np.testing.assert_array_equal(vel, [[4, 5, 6], [-4, -5, -6]])
    np.testing.assert_array_equal(rad, [0.1, 0.2])
    b = tmp_path / "p.txt"
    b.write_text("x y z vx vy vz radius\n  1 2 3 4 5 6 1e-3\n\n7 8 9 0 0 0 2.5e-3  \n")
    pos, vel, rad = read_particles(b)
    assert pos.shape == (2, 3) and pos.dtype == np.float64
    np.testing.assert_array_equal(rad, [1e-3, 2.5e-3])
    c = tmp_path / "empty.csv"
    c.write_text("x,y,z,vx,vy,vz,radius\n")
    assert read_particles(c)[0].shape == (0, 3)


@pytest.mark.parametrize(
    "text, match",
    [
        pytest.param(
            "x y z vx vy vz\n1 2 3 4 5 6\n",
            r"p\.txt:1: the header must name the columns x y z vx vy vz radius .*missing radius",
            id="header",
        ),
        pytest.param("1 2 3 4 5 6 7\n", r"p\.txt:1: the header must name the columns", id="no-header"),
        pytest.param(
            "x y z vx vy vz radius\n1 2 3 4 5 6 1\n1 2 3 4 5 6\n",
            r"p\.txt:3: expected 7 columns \(x y z vx vy vz radius\), got 6",
            id="columns",
        ),
        pytest.param(
            "x y z vx vy vz radius\n\n1 2 3 4 five 6 1\n", r"p\.txt:3: 'five' in column vy is not a number", id="token"
        ),
        pytest.param(
            "x y z vx vy vz radius\n1 2 nan 4 5 6 1\n", r"p\.txt:2: value 'nan' in column z is not finite", id="nan"
        ),
        pytest.param(
            "x y z vx vy vz radius\n1 2 3 4 5 6 1\n1 2 3 4 5 6 -1\n", r"p\.txt:3: radius -1 is negative", id="radius"
        ),
        pytest.param("", r"p\.txt: the file is empty", id="empty"),
    ],
)
def test_read_particles_errors(tmp_path, text, match):
    p = tmp_path / "p.txt"
    p.write_text(text)
    with pytest.raises(ParticleInputError, match=match):
        read_particles(p)


def test_read_particles_missing_file(tmp_path):
    with pytest.raises(ParticleInputError, match=r"nope\.csv: no such particle file"):
        read_particles(tmp_path / "nope.csv")


def test_write_forces_roundtrip(tmp_path, rng):
    pos, f = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    out = write_forces(tmp_path / "f.csv", pos, f)
    import pandas as pd

    table = pd.read_csv(out)
    assert list(table.columns) == ["x", "y", "z", "fx", "fy", "fz"]
    np.testing.assert_array_equal(table[["fx", "fy", "fz"]].to_numpy(), f)  # full precision
    with pytest.raises(OutputExistsError, match=r"f\.csv exists; pass force=True"):
        write_forces(tmp_path / "f.csv", pos, f)
    write_forces(tmp_path / "f.csv", pos, 2 * f, force=True, time=1.5)
    table = pd.read_csv(tmp_path / "f.csv")
    assert list(table.columns)[0] == "time" and np.all(table["time"] == 1.5)
    nc = write_forces(tmp_path / "f.nc", pos, f, time=0.25)
    with xr.open_dataset(nc, decode_times=False) as ds:  # a CF time (seconds since a reference), read as a number
        np.testing.assert_array_equal(ds["fz"].values, f[:, 2])
        np.testing.assert_array_equal(ds["x"].values, pos[:, 0])
        assert float(ds["time"]) == 0.25
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv", "f.nc"]  # no temporary files left
    with pytest.raises(FlowseqError, match=r"cannot write forces to .*f\.txt: the file name must end in \.csv or \.nc"):
        write_forces(tmp_path / "f.txt", pos, f)
    with pytest.raises(
        FlowseqError, match=r"positions and forces must both have shape \(N, 3\), got \(20, 3\) and \(19, 3\)"
    ):
        write_forces(tmp_path / "g.csv", pos, f[:19])


def test_a_negative_density_field_is_an_error():
    grid = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    rho = np.full(grid.shape, 1000.0)
    rho[0, 1, 1] = -1.0
    field = make_field(grid, {"U_fluid": np.zeros(grid.shape + (3,)), "rho_fluid": rho})
    with pytest.raises(FieldError, match=r"'rho_fluid' is negative \(-1\) in cell \(0, 1, 1\)"):
        DragForce(field, SchillerNaumann(1e-6), region=Block(0, 1, 0, 1, 0, 1), use_density_field=True)


@pytest.mark.parametrize("n", [pytest.param(200, id="serial"), pytest.param(40_000, id="parallel")])
def test_fluid_out_equals_fluid_velocity(n, rng):
    grid = Grid((0, 0, 0), (1, 1, 1), (8, 8, 8))
    field = make_field(grid, {"U_fluid": rng.normal(size=grid.shape + (3,))})
    drag = DragForce(field, SchillerNaumann(1e-6, 1000.0), region=Sphere(0.5, 0.5, 0.5, 0.4))
    pos = rng.random((n, 3))
    vel = rng.normal(size=(n, 3))
    rad = np.full(n, 1e-3)
    fluid = np.full((n, 3), np.nan)
    forces = drag.compute(pos, vel, rad, fluid_out=fluid)
    np.testing.assert_array_equal(forces, drag.compute(pos, vel, rad))
    np.testing.assert_array_equal(fluid, drag.fluid_velocity(pos))
    assert (fluid[~drag.region.contains(pos)] == 0).all()
    with pytest.raises(FlowseqError, match=rf"fluid_out must be a float64 array of shape \({n}, 3\)"):
        drag.compute(pos, vel, rad, fluid_out=np.empty((n, 2)))
    with pytest.raises(FlowseqError, match="fluid_out and out must be different arrays"):
        drag.compute(pos, vel, rad, out=fluid, fluid_out=fluid)
