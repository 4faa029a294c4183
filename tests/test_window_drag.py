"""Windows keep their parent grid: bit-identical drag on awkward spacings, global regions, status codes.

The reference for every window result is the same computation on the whole
field (a second method: no window at all); the comparison is ``==``, bit for bit.
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq.errors import MeshCheckError, OutsideWindowError, ParticleInputError
from flowseq.status import StatusCode

NU, RHO = 1.0e-6, 1000.0
MODEL = flowseq.SchillerNaumann(fluid_viscosity=NU, fluid_density=RHO)

SPACINGS = [
    pytest.param(0.02, id="h=0.02"),
    pytest.param(0.1, id="h=0.1"),
    pytest.param(1.0 / 3.0, id="h=1/3"),
    pytest.param(0.0173205, id="h=random"),
]


def make_case(rng, h, lo=(-0.3, 0.1, 1.0), size=(14, 9, 7)):
    """A random field (velocity and density) on a grid of spacing ``h`` whose origin is not a multiple of it."""
    lo = np.array(lo)
    grid = flowseq.Grid(lo, lo + h * np.array(size), size)
    u = rng.normal(0.0, 0.5, size=grid.shape + (3,))
    rho = rng.uniform(900.0, 1100.0, size=grid.shape)
    return grid, flowseq.make_field(grid, {"U_fluid": u, "rho_fluid": rho})


def window_box(grid):
    """A box in the middle of the grid whose faces are not cell faces."""
    ext = grid.hi - grid.lo
    return grid.lo + 0.31 * ext, grid.lo + 0.67 * ext


def particles_in(rng, lo, hi, n=400):
    pos = rng.uniform(lo, hi, size=(n, 3))
    vel = rng.normal(0.0, 0.1, size=(n, 3))
    radii = rng.uniform(1e-5, 1e-4, size=n)
    return pos, vel, radii


def whole_block(grid):
    (x0, y0, z0), (x1, y1, z1) = grid.lo, grid.hi
    return flowseq.Block(x0, x1, y0, y1, z0, z1)


@pytest.mark.parametrize("h", SPACINGS)
@pytest.mark.parametrize("interpolate_run", [True, False], ids=["trilinear", "bins"])
@pytest.mark.parametrize("fmt", [".nc", ".h5"])
def test_steady_window_is_bit_identical(tmp_path, rng, h, interpolate_run, fmt):
    grid, ds = make_case(rng, h)
    path = tmp_path / ("field" + fmt)
    flowseq.write_field(ds, path)
    lo, hi = window_box(grid)
    win = flowseq.read_field(path, window=(lo, hi), halo=1)
    wgrid = flowseq.Grid.from_dataset(win)
    assert wgrid.is_window and wgrid.parent == grid and wgrid.shape != grid.shape
    pos, vel, radii = particles_in(rng, lo, hi)
    region = whole_block(grid)  # the global region, reaching beyond the window
    opts = dict(region=region, interpolate_run=interpolate_run, use_density_field=True)
    whole = flowseq.DragForce(flowseq.read_field(path), MODEL, **opts)
    part = flowseq.DragForce(win, MODEL, **opts)
    want = whole.compute(pos, vel, radii)
    assert np.all(np.any(want != 0.0, axis=1))
    assert np.array_equal(part.compute(pos, vel, radii), want)
    assert np.array_equal(part.fluid_velocity(pos), whole.fluid_velocity(pos))
    assert np.array_equal(part.fluid_density(pos), whole.fluid_density(pos))
    assert np.array_equal(flowseq.sample(win, "U_fluid", pos), flowseq.sample(ds, "U_fluid", pos))


@pytest.mark.parametrize("h", SPACINGS)
def test_in_memory_window_is_bit_identical(rng, h):
    from flowseq.window import select_window

    grid, ds = make_case(rng, h)
    lo, hi = window_box(grid)
    win = select_window(ds, (lo, hi), halo=1)
    pos, vel, radii = particles_in(rng, lo, hi)
    region = whole_block(grid)
    want = flowseq.DragForce(ds, MODEL, region=region).compute(pos, vel, radii)
    assert np.array_equal(flowseq.DragForce(win, MODEL, region=region).compute(pos, vel, radii), want)


def write_sequence(tmp_path, rng, h, nt=6):
    grid, ds = make_case(rng, h)
    frames = []
    for _ in range(nt):
        f = ds.copy(deep=True)
        f["U_fluid"].values[:] = rng.normal(0.0, 0.5, size=grid.shape + (3,))
        frames.append(f)
    seq = xr.concat(frames, dim="time").assign_coords(time=np.linspace(0.0, 0.7, nt))
    path = tmp_path / "seq.nc"
    flowseq.write_field(seq, path)
    return grid, path


@pytest.mark.parametrize("h", SPACINGS)
@pytest.mark.parametrize("time_interpolation", ["linear", "cubic"])
@pytest.mark.parametrize("blend", ["kernel", "grid", "auto"])
def test_transient_window_is_bit_identical(tmp_path, rng, h, time_interpolation, blend):
    grid, path = write_sequence(tmp_path, rng, h)
    lo, hi = window_box(grid)
    opts = dict(time_interpolation=time_interpolation, blend=blend, periodic=True)
    whole = flowseq.open_sequence(path, **opts)
    part = flowseq.open_sequence(path, window=(lo, hi), halo=1, **opts)
    assert part.grid.parent == grid
    # auto: 60 particles are >= 0.1 x the window's cells (about 280) but < 0.1 x the whole grid's (882): the
    # choice follows the whole grid, so both blend per particle
    pos, vel, radii = particles_in(rng, lo, hi, n=60 if blend == "auto" else 300)
    region = whole_block(grid)
    dw = flowseq.DragForce(whole, MODEL, region=region)
    dp = flowseq.DragForce(part, MODEL, region=region)
    for t in (0.0, 0.23, 0.5, 1.61, -0.4):  # on a frame, between frames, across the periodic wrap
        assert np.array_equal(dp.compute(pos, vel, radii, time=t), dw.compute(pos, vel, radii, time=t)), t
        assert np.array_equal(dp.fluid_velocity(pos, time=t), dw.fluid_velocity(pos, time=t)), t
    whole.close()
    part.close()


@pytest.fixture
def windowed(rng):
    """A field on h = 0.02, a window of it (halo 1) and the global region."""
    grid, ds = make_case(rng, 0.02, size=(30, 10, 10))
    from flowseq.window import select_window

    win = select_window(ds, ((grid.lo[0], grid.lo[1], grid.lo[2]), (grid.lo[0] + 0.2, grid.hi[1], grid.hi[2])), halo=1)
    return grid, ds, win, whole_block(grid)


def test_particle_outside_the_window_is_an_error_naming_it(rng, windowed):
    grid, ds, win, region = windowed
    wgrid = flowseq.Grid.from_dataset(win)
    pos, vel, radii = particles_in(rng, grid.lo, grid.lo + np.array([0.2, 0.2, 0.2]), n=50)
    pos[17] = [grid.lo[0] + 0.45, 0.15, 1.05]  # in the region, beyond window + halo
    drag = flowseq.DragForce(win, MODEL, region=region)
    msg = (
        r"particle 17 at \(0\.15, 0\.15, 1\.05\) is inside the drag region but outside the field's window "
        r"\(-0\.3, 0\.1, 1\) \.\. \(-0\.08, 0\.3, 1\.2\) \(cells \(0, 0, 0\) \+ \(11, 10, 10\) of the whole grid; "
        r"1 particle\(s\)\); read a window \(plus halo\) that covers"
    )
    assert wgrid.shape == (11, 10, 10)  # 10 cells of 0.02 cover 0.2, plus 1 halo cell
    with pytest.raises(OutsideWindowError, match=msg):
        drag.compute(pos, vel, radii)
    with pytest.raises(OutsideWindowError, match=r"particle 17 at .* outside the field's window"):
        drag.fluid_velocity(pos)


def test_outside_zero_gives_zero_and_reports_it(rng, windowed):
    grid, ds, win, region = windowed
    pos, vel, radii = particles_in(rng, grid.lo, grid.lo + np.array([0.2, 0.2, 0.2]), n=60)
    far = [3, 40, 41]
    pos[far, 0] = grid.lo[0] + 0.5
    pos[59] = [5.0, 5.0, 5.0]  # outside the region altogether
    want = flowseq.DragForce(ds, MODEL, region=region).compute(pos, vel, radii)
    drag = flowseq.DragForce(win, MODEL, region=region, outside="zero")
    status = np.empty(len(pos), dtype=np.int8)
    forces = drag.compute(pos, vel, radii, status=status)
    expected = np.full(len(pos), StatusCode.OK)
    expected[far] = StatusCode.OUTSIDE_WINDOW
    expected[59] = StatusCode.OUTSIDE_REGION
    np.testing.assert_array_equal(status, expected)
    assert np.all(forces[far] == 0.0) and np.all(forces[59] == 0.0)
    keep = expected == StatusCode.OK
    assert np.array_equal(forces[keep], want[keep])
    u = drag.fluid_velocity(pos, status=status)
    np.testing.assert_array_equal(status, expected)
    assert np.all(u[far] == 0.0)


def test_global_mrf_region_on_a_window(rng, windowed):
    # a rotating region (global) reaching beyond the window is accepted, not refused
    grid, ds, win, region = windowed
    mrf = flowseq.MRF(flowseq.Cylinder("z", -0.1, 0.2, 0.09, 1.0, 1.2), angular_velocity=3.0)
    pos = np.array([[-0.25, 0.15, 1.1], [-0.2, 0.12, 1.05]])
    vel = np.zeros((2, 3))
    radii = np.full(2, 5e-5)
    whole = flowseq.DragForce(ds, MODEL, region=region, mrf=mrf)
    part = flowseq.DragForce(win, MODEL, region=region, mrf=mrf, outside="zero")
    status = np.empty(2, dtype=np.int8)
    f = part.compute(pos, vel, radii, time=0.01, status=status)
    ok = status == StatusCode.OK
    assert ok.any()
    assert np.array_equal(f[ok], whole.compute(pos, vel, radii, time=0.01)[ok])


def test_region_beyond_the_whole_grid_is_still_an_error(windowed):
    grid, ds, win, region = windowed
    with pytest.raises(flowseq.FlowseqError, match=r"reaches beyond the field's grid"):
        flowseq.DragForce(win, MODEL, region=flowseq.Block(-1, 9, 0, 1, 0, 9))


@pytest.mark.parametrize(
    "edit, code, error, match",
    [
        pytest.param(
            lambda p, v, r: p.__setitem__((4, 1), np.nan),
            StatusCode.NONFINITE,
            ParticleInputError,
            r"particle 4: positions has the non-finite value nan",
            id="nonfinite",
        ),
        pytest.param(
            lambda p, v, r: r.__setitem__(5, -1e-5),
            StatusCode.NEGATIVE_RADIUS,
            ParticleInputError,
            r"particle 5: radius -1e-05 is negative",
            id="negative-radius",
        ),
        pytest.param(
            lambda p, v, r: r.__setitem__(6, 0.05),
            StatusCode.MESH_CHECK,
            MeshCheckError,
            r"check_mesh: particle 6 in the region has diameter 0\.1",
            id="mesh-check",
        ),
    ],
)
def test_status_code_of_each_failure(rng, windowed, edit, code, error, match):
    grid, ds, win, region = windowed
    pos, vel, radii = particles_in(rng, grid.lo, grid.hi, n=10)
    pos[9] = [9.0, 9.0, 9.0]
    edit(pos, vel, radii)
    drag = flowseq.DragForce(ds, MODEL, region=region, check_mesh=True)
    status = np.empty(10, dtype=np.int8)
    with pytest.raises(error, match=match):
        drag.compute(pos, vel, radii, status=status)
    assert status[9] == StatusCode.OUTSIDE_REGION
    bad = np.flatnonzero(status == code)
    assert bad.size == 1
    others = np.setdiff1d(np.arange(9), bad)
    assert set(status[others].tolist()) == {StatusCode.OK}


def test_status_array_is_checked(windowed):
    grid, ds, win, region = windowed
    drag = flowseq.DragForce(ds, MODEL, region=region)
    with pytest.raises(flowseq.FlowseqError, match=r"status must be an int8 array of shape \(2,\), got int64"):
        drag.compute(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), status=np.zeros(2, dtype=np.int64))


def test_sample_outside_grid_and_outside_window(windowed):
    grid, ds, win, region = windowed
    with pytest.raises(ParticleInputError, match=r"point 1 \(9, 0\.2, 1\.1\) lies outside the grid, which covers"):
        flowseq.sample(win, "U_fluid", [[-0.25, 0.2, 1.1], [9.0, 0.2, 1.1]])
    with pytest.raises(
        OutsideWindowError, match=r"point 0 \(0\.2, 0\.2, 1\.1\) needs cells outside the field's window"
    ):
        flowseq.sample(win, "U_fluid", [[0.2, 0.2, 1.1]])


def test_windowed_drag_pickles_in_a_fresh_process(tmp_path, rng, windowed):
    grid, ds, win, region = windowed
    drag = flowseq.DragForce(win, MODEL, region=region, outside="zero", use_density_field=True)
    pos, vel, radii = particles_in(rng, grid.lo, grid.lo + np.array([0.2, 0.2, 0.2]), n=100)
    pos[:10, 0] += 0.3  # some beyond the window
    want = drag.compute(pos, vel, radii)
    blob = tmp_path / "drag.pkl"
    blob.write_bytes(pickle.dumps((drag, pos, vel, radii)))
    out = tmp_path / "f.npy"
    code = (
        "import pickle, sys, numpy as np; "
        f"drag, p, v, r = pickle.loads(open({str(blob)!r}, 'rb').read()); "
        f"np.save({str(out)!r}, drag.compute(p, v, r)); "
        "print(drag.grid.is_window, drag.outside)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "zero"]
    assert np.array_equal(np.load(out), want)
