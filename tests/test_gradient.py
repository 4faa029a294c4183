"""Issue 16: the velocity gradient of the trilinear interpolant, and the time derivative of the blend."""

from __future__ import annotations

import numpy as np
import pytest

import flowseq
from flowseq.errors import FieldError, ParticleInputError
from flowseq.sequence import sequence_from_dataset
from flowseq.source import SteadySource, frames_with_rates, pack_frames
from flowseq.time_interp import TimeAxis

GRID = flowseq.Grid((0.0, -1.0, 0.5), (1.0, 1.0, 1.25), (5, 7, 3))
G = np.array([[0.3, -1.2, 2.0], [1.5, 0.7, -0.4], [-2.2, 0.9, 1.1]])


def centres(grid):
    return np.meshgrid(*grid.centers(), indexing="ij")


def linear_field(grid, g, c=(0.2, -0.1, 0.4)):
    x, y, z = centres(grid)
    u = np.einsum("ij,jxyz->xyzi", g, np.stack([x, y, z])) + np.asarray(c)
    return flowseq.make_field(grid, {"U_fluid": u})


def points_everywhere(rng, grid, n=2000):
    """Random points over the whole grid, half cells included, plus the corners and faces."""
    pts = rng.uniform(grid.lo, grid.hi, (n, 3))
    corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=float)
    corners = grid.lo + corners * (grid.hi - grid.lo)
    return np.vstack([pts, corners])


def test_linear_field_exact_everywhere_including_half_cells(rng):
    ds = linear_field(GRID, G)
    pts = points_everywhere(rng, GRID)
    g = flowseq.sample_gradient(ds, pts)
    assert g.shape == (len(pts), 3, 3) and g.dtype == np.float64
    np.testing.assert_allclose(g, np.broadcast_to(G, g.shape), rtol=0, atol=1e-12)
    # the half cells specifically: within half a spacing of a face
    h = GRID.spacing
    near = np.any((pts - GRID.lo < 0.5 * h) | (GRID.hi - pts < 0.5 * h), axis=1)
    assert near.sum() > 100


def test_single_cell_axis_has_zero_derivative(rng):
    grid = flowseq.Grid((0, 0, 0), (1, 1, 0.1), (4, 4, 1))
    g2 = G.copy()
    g2[:, 2] = 0.0  # a one-cell axis cannot hold a variation
    ds = linear_field(grid, g2)
    g = flowseq.sample_gradient(ds, rng.uniform(grid.lo, grid.hi, (300, 3)))
    np.testing.assert_allclose(g, np.broadcast_to(g2, g.shape), atol=1e-12)


def test_gradient_is_the_derivative_of_sample_inside_cells(rng):
    """For any field, inside a cell the gradient is the exact derivative of the trilinear value."""
    u = rng.normal(size=GRID.shape + (3,))
    ds = flowseq.make_field(GRID, {"U_fluid": u})
    h = GRID.spacing
    # points strictly inside the centres' lattice, away from cell boundaries
    x0 = GRID.lo + 0.5 * h
    cells = rng.integers(0, np.array(GRID.shape) - 1, (200, 3))
    frac = rng.uniform(0.2, 0.8, (200, 3))
    pts = x0 + (cells + frac) * h
    g = flowseq.sample_gradient(ds, pts)
    eps = 1e-4 * h
    for j in range(3):
        step = np.zeros(3)
        step[j] = eps[j]
        fd = (flowseq.sample(ds, "U_fluid", pts + step) - flowseq.sample(ds, "U_fluid", pts - step)) / (2 * eps[j])
        np.testing.assert_allclose(g[:, :, j], fd, rtol=1e-6, atol=1e-8)


def test_half_cell_slope_is_that_of_the_outermost_cell(rng):
    """In the half cell next to a face the derivative along the axis is the outermost cell's slope."""
    u = rng.normal(size=GRID.shape + (3,))
    ds = flowseq.make_field(GRID, {"U_fluid": u})
    x, _, _ = GRID.centers()
    h = GRID.spacing
    # x in the low and high half cells, (y, z) at centres so the slope is a plain difference
    _, yc, zc = GRID.centers()
    pts = np.array([[GRID.lo[0] + 0.2 * h[0], yc[3], zc[1]], [GRID.hi[0] - 0.1 * h[0], yc[3], zc[1]]])
    g = flowseq.sample_gradient(ds, pts)
    np.testing.assert_allclose(g[0, :, 0], (u[1, 3, 1] - u[0, 3, 1]) / h[0], rtol=1e-12)
    np.testing.assert_allclose(g[1, :, 0], (u[-1, 3, 1] - u[-2, 3, 1]) / h[0], rtol=1e-12)
    # ... while the value there is held (sample's rule)
    np.testing.assert_allclose(flowseq.sample(ds, "U_fluid", pts), [u[0, 3, 1], u[-1, 3, 1]], rtol=1e-14)


def test_single_point_and_errors():
    ds = linear_field(GRID, G)
    g = flowseq.sample_gradient(ds, [0.5, 0.0, 0.8])
    assert g.shape == (3, 3)
    with pytest.raises(ParticleInputError, match="outside the grid"):
        flowseq.sample_gradient(ds, [[5.0, 0.0, 0.8]])
    with pytest.raises(ParticleInputError, match="non-finite"):
        flowseq.sample_gradient(ds, [[np.nan, 0.0, 0.8]])
    seq = sequence_from_dataset(make_linear_sequence([0.0, 1.0]))
    with pytest.raises(flowseq.FlowseqError, match="needs a time"):
        flowseq.sample_gradient(seq, [[0.5, 0.0, 0.8]])


def make_linear_sequence(times, grid=GRID):
    x, y, z = centres(grid)
    frames = [np.einsum("ij,jxyz->xyzi", (1.0 + t) * G, np.stack([x, y, z])) for t in times]
    return flowseq.make_field(grid, {"U_fluid": np.stack(frames)}, time=list(times))


def test_transient_gradient_blends_in_time(rng):
    seq = sequence_from_dataset(make_linear_sequence([0.0, 1.0, 3.0]))
    pts = points_everywhere(rng, GRID, 300)
    for t in (0.0, 0.25, 2.0, 3.0):
        np.testing.assert_allclose(flowseq.sample_gradient(seq, pts, time=t), (1.0 + t) * G + 0 * pts[:, :1, None])


def test_window_gradient_matches_whole_field(rng, tmp_path):
    ds = flowseq.make_field(GRID, {"U_fluid": rng.normal(size=GRID.shape + (3,))})
    path = tmp_path / "u.nc"
    flowseq.write_field(ds, path)
    lo, hi = (0.0, -0.3, 0.5), (0.45, 0.3, 1.25)  # reaches the low x face: its half cell
    sub = flowseq.read_field(path, window=(lo, hi), halo=1)
    pts = rng.uniform(lo, hi, (300, 3))
    np.testing.assert_array_equal(flowseq.sample_gradient(sub, pts), flowseq.sample_gradient(ds, pts))


# -- the time derivative of the blend (the field-source contract) -----------------------------


def wave(t, x, k=2 * np.pi, c=0.7):
    return np.sin(k * (x - c * t))


def dwave_dt(t, x, k=2 * np.pi, c=0.7):
    return -k * c * np.cos(k * (x - c * t))


def wave_sequence(times, method, periodic=False, period=None):
    x, _, _ = centres(GRID)
    frames = []
    for t in times:
        u = np.zeros(GRID.shape + (3,))
        u[..., 0] = wave(t, x)
        frames.append(u)
    ds = flowseq.make_field(GRID, {"U_fluid": np.stack(frames)}, time=list(times))
    return sequence_from_dataset(ds, periodic=periodic, period=period, time_interpolation=method)


def rate_at(seq, t):
    terms = frames_with_rates(seq, t, ["U_fluid"])
    value = sum(w * a["U_fluid"][..., 0] for w, _, a in terms)
    rate = sum(r * a["U_fluid"][..., 0] for _, r, a in terms)
    return value, rate, terms


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_rate_weights_match_the_blend(method):
    """The weights are those of frames_at and the rates sum to 0; the value is the blend's."""
    times = np.linspace(0.0, 1.0, 11)
    seq = wave_sequence(times, method)
    for t in (0.0, 0.13, 0.5, 0.97, 1.0):
        value, rate, terms = rate_at(seq, t)
        blend = sum(w * a["U_fluid"][..., 0] for w, a in seq.frames_at(t, ["U_fluid"]))
        np.testing.assert_allclose(value, blend, rtol=0, atol=1e-15)
        assert abs(sum(w for w, _, _ in terms) - 1.0) < 1e-14
        assert abs(sum(r for _, r, _ in terms)) < 1e-9


def test_linear_rate_is_the_interval_difference():
    times = np.array([0.0, 0.1, 0.25, 0.4])
    seq = wave_sequence(times, "linear")
    x, _, _ = centres(GRID)
    _, rate, _ = rate_at(seq, 0.2)
    np.testing.assert_allclose(rate, (wave(0.25, x) - wave(0.1, x)) / 0.15, rtol=1e-12)
    # at a frame time: the interval that starts there; at the last frame: the one that ends there
    _, rate, _ = rate_at(seq, 0.1)
    np.testing.assert_allclose(rate, (wave(0.25, x) - wave(0.1, x)) / 0.15, rtol=1e-12)
    _, rate, _ = rate_at(seq, 0.4)
    np.testing.assert_allclose(rate, (wave(0.4, x) - wave(0.25, x)) / 0.15, rtol=1e-12)


def test_cubic_rate_exact_for_a_quadratic_in_time():
    times = np.array([0.0, 0.3, 0.5, 1.1, 1.6])
    x, _, _ = centres(GRID)
    frames = []
    for t in times:
        u = np.zeros(GRID.shape + (3,))
        u[..., 0] = 1.0 + 2.0 * t * x - 3.0 * t * t
        frames.append(u)
    seq = sequence_from_dataset(
        flowseq.make_field(GRID, {"U_fluid": np.stack(frames)}, time=list(times)), time_interpolation="cubic"
    )
    for t in (0.0, 0.1, 0.3, 0.7, 1.4, 1.6):
        _, rate, _ = rate_at(seq, t)
        np.testing.assert_allclose(rate, 2.0 * x - 6.0 * t, atol=1e-10)


@pytest.mark.parametrize("method, tol", [("linear", 0.08), ("cubic", 0.006)])
def test_periodic_travelling_wave_rate(method, tol):
    """A wave periodic in time: the rate converges to the analytic du/dt, across the wrap too."""
    period = 1.0 / 0.7  # k c T = 2 pi
    times = np.linspace(0.0, period, 41)  # the last frame closes the period
    seq = wave_sequence(times, method, periodic=True)
    x, _, _ = centres(GRID)
    scale = 2 * np.pi * 0.7
    for t in (0.011, 0.5 * period + 0.003, period - 0.002, 3.3 * period, -0.4 * period):
        _, rate, _ = rate_at(seq, t)
        assert np.max(np.abs(rate - dwave_dt(t, x))) / scale < tol
    # the wrap: t and t + k T give the same weights and rates
    a = rate_at(seq, 0.2)[1]
    b = rate_at(seq, 0.2 + 5 * period)[1]
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("method, order", [("linear", 1), ("cubic", 2)])
def test_rate_converges_with_the_method_order(method, order):
    period = 1.0 / 0.7
    x, _, _ = centres(GRID)
    errors = []
    for n in (20, 40, 80):
        seq = wave_sequence(np.linspace(0.0, period, n + 1), method, periodic=True)
        ts = np.linspace(0.0, period, 37)[1:-1] + 0.0013
        errors.append(max(np.max(np.abs(rate_at(seq, t)[1] - dwave_dt(t, x))) for t in ts))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > order - 0.3), rates


def test_steady_and_held_rates_are_zero():
    ds = linear_field(GRID, G)
    (term,) = frames_with_rates(SteadySource(ds), None, ["U_fluid"])
    assert term[0] == 1.0 and term[1] == 0.0
    axis = TimeAxis([0.0, 1.0, 2.0], extrapolation="hold")
    assert axis.rate_terms(5.0) == [(2, 1.0, 0.0)]
    assert axis.rate_terms(-1.0) == [(0, 1.0, 0.0)]
    assert TimeAxis([3.0]).rate_terms(3.0) == [(0, 1.0, 0.0)]


def test_pack_frames_carries_rates_and_refuses_a_source_without():
    seq = wave_sequence(np.linspace(0, 1, 5), "linear")
    fr = pack_frames(frames_with_rates(seq, 0.3, ["U_fluid"]), GRID, ["U_fluid"])
    assert fr.n == 2 and abs(fr.rates.sum()) < 1e-12 and fr.rates[0] == pytest.approx(-4.0)

    class Plain:
        grid = GRID
        variables = ("U_fluid",)
        is_transient = True
        times = np.array([0.0, 1.0])

        def frames_at(self, time, names, *, npoints=None):
            return seq.frames_at(time, names)

    with pytest.raises(FieldError, match="no time derivative"):
        frames_with_rates(Plain(), 0.3, ["U_fluid"])
    with pytest.raises(FieldError, match="must be"):
        pack_frames([(1.0, 0.0, 0.0, {})], GRID, ["U_fluid"])
