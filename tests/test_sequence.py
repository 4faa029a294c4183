"""Transient sequences: opening, time blending, periodicity, laziness, prefetch, convert, pickling (flowseq.sequence)."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq.errors import FieldError, FlowseqError, FlowseqWarning, SequenceError, TimeRangeError
from flowseq.field import make_field
from flowseq.grid import Grid
from flowseq.sequence import convert_sequence, open_sequence, sequence_from_dataset

GRID = Grid((0.0, 0.0, 0.0), (2.0, 1.5, 1.0), (4, 3, 2))


def linear_u(t, x, y, z):
    """A velocity linear in t, x, y, z: trilinear and linear-in-time blends are exact."""
    return np.stack([1.0 + 2.0 * t + 3.0 * x, -t + y, 0.5 * z + 4.0 * t], axis=-1)


def linear_rho(t, x, y, z):
    return 1000.0 + 10.0 * t + x + 0.0 * y + 0.0 * z


def quadratic_u(t, x, y, z):
    return np.stack([t * t - 2.0 * t + x, 0.5 * t * t + y, 3.0 + 0.0 * z + 0.0 * t], axis=-1)


def centres(grid=GRID):
    x, y, z = grid.centers()
    return np.meshgrid(x, y, z, indexing="ij")


def frame_ds(t, ufun=linear_u, rhofun=linear_rho, grid=GRID):
    X, Y, Z = centres(grid)
    data = {"U_fluid": ufun(t, X, Y, Z)}
    if rhofun is not None:
        data["rho_fluid"] = rhofun(t, X, Y, Z)
    return make_field(grid, data)


def write_sequence(
    folder, times, *, fmt="nc", period=None, ufun=linear_u, rhofun=linear_rho, grid=GRID, name="seq.txt"
):
    """Frame files plus a sequence file listing them; returns the sequence file's path."""
    sub = folder / "frames"
    sub.mkdir(exist_ok=True)
    lines = ["# test sequence"]
    if period is not None:
        lines.append(f"period {period!r}")
    for k, t in enumerate(times):
        f = sub / f"u{k:03d}.{fmt}"
        flowseq.write_field(frame_ds(t, ufun, rhofun, grid), f, force=True)
        lines.append(f"{t!r} frames/{f.name}")
    p = folder / name
    p.write_text("\n".join(lines) + "\n")
    return p


def memory_sequence(times, ufun=linear_u, rhofun=linear_rho, **kw):
    X, Y, Z = centres()
    data = {"U_fluid": np.stack([ufun(t, X, Y, Z) for t in times])}
    if rhofun is not None:
        data["rho_fluid"] = np.stack([rhofun(t, X, Y, Z) for t in times])
    return sequence_from_dataset(make_field(GRID, data, time=times), **kw)


def expected_u(t, ufun=linear_u):
    return ufun(t, *centres())


TIMES = [0.0, 0.5, 1.5, 2.0]


@pytest.fixture
def nc_seq(tmp_path):
    return write_sequence(tmp_path, TIMES)


# -- opening and blending -----------------------------------------------------------
def test_open_loads_nothing_and_reports_the_index(nc_seq):
    with open_sequence(nc_seq) as seq:
        assert seq.stats.loads == 0
        assert len(seq) == 4
        np.testing.assert_array_equal(seq.times, TIMES)
        assert seq.grid == GRID
        assert seq.period is None
        assert set(seq.variables) == {"U_fluid", "rho_fluid"}
        assert seq.is_transient
        assert seq.stats.loads == 0


@pytest.mark.parametrize("t", [0.0, 0.2, 0.5, 1.0, 1.5, 1.9, 2.0])
def test_at_linear_field_is_exact_at_and_between_frames(nc_seq, t):
    with open_sequence(nc_seq, prefetch=False) as seq:
        ds = seq.at(t)
        np.testing.assert_allclose(ds["U_fluid"].values, expected_u(t), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ds["rho_fluid"].values, linear_rho(t, *centres()), rtol=0, atol=1e-10)
        assert float(ds["time"]) == t
        assert seq.stats.loads == (1 if t in TIMES else 2)


def test_at_frame_time_is_exactly_that_frame(nc_seq):
    with open_sequence(nc_seq) as seq:
        np.testing.assert_array_equal(seq.at(1.5)["U_fluid"].values, seq.frame(2)["U_fluid"].values)
        assert float(seq.frame(2)["time"]) == 1.5
        np.testing.assert_array_equal(seq.frame(-1)["U_fluid"].values, expected_u(2.0))


def test_text_frames_need_and_use_a_grid(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0], fmt="txt")
    with pytest.raises(FlowseqError, match=r"the frames are text files, which need a grid: pass region= and binsize="):
        open_sequence(p)
    for kw in (dict(grid=GRID), dict(region=flowseq.Block(0, 2, 0, 1.5, 0, 1), binsize=0.5), dict(grid="infer")):
        with open_sequence(p, **kw) as seq:
            assert seq.stats.loads == 0 or kw.get("grid") == "infer"
            np.testing.assert_allclose(seq.at(0.25)["U_fluid"].values, expected_u(0.25), atol=1e-9)
            assert seq.grid.isclose(GRID)


def test_density_in_a_separate_file(tmp_path):
    sub = tmp_path / "frames"
    sub.mkdir()
    lines = []
    for k, t in enumerate([0.0, 1.0]):
        flowseq.write_field(frame_ds(t, rhofun=None), sub / f"u{k}.nc")
        flowseq.write_field(make_field(GRID, {"rho_fluid": linear_rho(t, *centres())}), sub / f"r{k}.txt")
        lines.append(f"{t} frames/u{k}.nc frames/r{k}.txt")
    (tmp_path / "s.txt").write_text("\n".join(lines))
    with open_sequence(tmp_path / "s.txt") as seq:
        assert "rho_fluid" in seq.variables
        np.testing.assert_allclose(seq.at(0.5)["rho_fluid"].values, linear_rho(0.5, *centres()), atol=1e-9)


def test_netcdf_with_time_dimension_is_a_sequence(tmp_path):
    X, Y, Z = centres()
    times = [0.0, 1.0, 3.0]
    ds = make_field(
        GRID, {"U_fluid": np.stack([linear_u(t, X, Y, Z) for t in times])}, time=times, attrs={"period": 4.0}
    )
    flowseq.write_field(ds, tmp_path / "all.nc")
    with open_sequence(tmp_path / "all.nc", periodic=True) as seq:
        assert seq.period == 4.0  # from the file's period attribute
        assert seq.stats.loads == 0
        np.testing.assert_allclose(seq.at(2.0)["U_fluid"].values, expected_u(2.0), atol=1e-12)
        # virtual closing frame: at t = 3.5 frame 2 (t=3) and frame 0 blend half and half
        np.testing.assert_allclose(
            seq.at(3.5 + 4 * 10)["U_fluid"].values, 0.5 * (expected_u(3.0) + expected_u(0.0)), atol=1e-9
        )


def test_steady_netcdf_is_not_a_sequence(tmp_path):
    flowseq.write_field(frame_ds(0.0), tmp_path / "steady.nc")
    with pytest.raises(SequenceError, match=r"steady.nc: the file has no 'time' dimension, so it is a steady field"):
        open_sequence(tmp_path / "steady.nc")


# -- periodic ---------------------------------------------------------------------
def periodic_values(seq, t):
    return seq.at(t)["U_fluid"].values


def test_periodic_default_period_wraps(tmp_path):
    # frames at 0, 1, 2, 3 with the last equal to the first (period 3)
    u = lambda t, x, y, z: linear_u(np.sin(2 * np.pi * t / 3.0), x, y, z)  # noqa: E731
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0, 3.0], ufun=u, rhofun=None)
    with open_sequence(p, periodic=True) as seq:
        assert seq.period == 3.0
        f = [seq.frame(k)["U_fluid"].values for k in range(4)]
        np.testing.assert_array_equal(periodic_values(seq, 3.0), f[0])
        np.testing.assert_array_equal(periodic_values(seq, -3.0), f[0])
        np.testing.assert_array_equal(periodic_values(seq, 3.0 * 10**6), f[0])
        np.testing.assert_allclose(periodic_values(seq, 2.25), 0.75 * f[2] + 0.25 * f[3], atol=1e-12)
        np.testing.assert_allclose(periodic_values(seq, 2.25 - 3.0 * 7), 0.75 * f[2] + 0.25 * f[3], atol=1e-9)
        np.testing.assert_allclose(periodic_values(seq, 0.5 + 3e6), 0.5 * f[0] + 0.5 * f[1], atol=1e-6)


def test_periodic_period_line_and_explicit_period(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0], period=4.0, rhofun=None)
    with open_sequence(p, periodic=True) as seq:
        assert seq.period == 4.0
        np.testing.assert_allclose(periodic_values(seq, 3.0), 0.5 * (expected_u(2.0) + expected_u(0.0)), atol=1e-12)
        np.testing.assert_allclose(periodic_values(seq, -1.0), 0.5 * (expected_u(2.0) + expected_u(0.0)), atol=1e-12)
    with open_sequence(p, periodic=True, period=6.0) as seq:  # the argument wins over the line
        assert seq.period == 6.0
        np.testing.assert_allclose(
            periodic_values(seq, 3.0), 0.75 * expected_u(2.0) + 0.25 * expected_u(0.0), atol=1e-12
        )
    with open_sequence(p) as seq:  # not periodic: the line is only recorded
        assert seq.period is None and seq.describe()["file_period"] == 4.0
    with pytest.raises(
        SequenceError, match=r"period 1.5 \(from period=\) is shorter than the 2 the frames of .*seq.txt span"
    ):
        open_sequence(p, periodic=True, period=1.5)


def test_check_periodic_warns_when_last_differs_from_first(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0], rhofun=None)  # linear in t: last != first
    with pytest.warns(
        FlowseqWarning, match=r"the last frame should be the same state as the first, but U_fluid differs by"
    ):
        open_sequence(p, periodic=True, check_periodic=True).close()
    u = lambda t, x, y, z: linear_u(np.sin(np.pi * t), x, y, z)  # noqa: E731  period 2: last == first
    (tmp_path / "q").mkdir()
    q = write_sequence(tmp_path / "q", [0.0, 1.0, 2.0], ufun=u, rhofun=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        open_sequence(q, periodic=True, check_periodic=1e-9).close()


# -- range ------------------------------------------------------------------------
def test_extrapolation_error_and_hold(nc_seq):
    with open_sequence(nc_seq) as seq:
        with pytest.raises(TimeRangeError, match=r"time 2.5 is outside the range the sequence covers, 0 to 2"):
            seq.at(2.5)
        with pytest.raises(TimeRangeError, match=r"time -1 is outside"):
            seq.frames_at(-1.0, ["U_fluid"])
        # no spurious out-of-range at the last frame
        np.testing.assert_array_equal(seq.at(0.5 + 1.5)["U_fluid"].values, expected_u(2.0))
    with open_sequence(nc_seq, extrapolation="hold") as seq:
        np.testing.assert_array_equal(seq.at(7.0)["U_fluid"].values, expected_u(2.0))
        np.testing.assert_array_equal(seq.at(-7.0)["U_fluid"].values, expected_u(0.0))


def test_time_none_is_an_error(nc_seq):
    with open_sequence(nc_seq) as seq:
        with pytest.raises(SequenceError, match=r"a transient sequence needs a time"):
            seq.at(None)
        with pytest.raises(SequenceError, match=r"needs a time"):
            seq.frames_at(None, ["U_fluid"])


# -- errors -----------------------------------------------------------------------
def test_frame_on_another_grid_is_named(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0])
    other = Grid((0.0, 0.0, 0.0), (2.0, 1.5, 1.0), (4, 3, 1))
    flowseq.write_field(frame_ds(1.0, grid=other), tmp_path / "frames" / "u001.nc", force=True)
    with open_sequence(p, prefetch=False) as seq:
        seq.at(0.0)
        with pytest.raises(
            SequenceError,
            match=r"seq.txt:3: frame 1 \(t=1, .*u001.nc\) is on the grid .* but the sequence is on .* \(frame 0\)",
        ):
            seq.at(0.5)


def test_frame_missing_a_variable_is_named(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0])
    flowseq.write_field(frame_ds(1.0, rhofun=None), tmp_path / "frames" / "u001.nc", force=True)
    with open_sequence(p, prefetch=False) as seq:
        with pytest.raises(SequenceError, match=r"frame 1 \(.*u001.nc\) has no rho_fluid, which frame 0 has"):
            seq.at(0.5)


def test_option_errors(nc_seq, tmp_path):
    with pytest.raises(
        FlowseqError, match=r"extrapolation='nearest' is not a valid choice; use one of 'error', 'hold'"
    ):
        open_sequence(nc_seq, extrapolation="nearest")
    with pytest.raises(FlowseqError, match=r"time_interpolation='quintic' is not a valid choice"):
        open_sequence(nc_seq, time_interpolation="quintic")
    with pytest.raises(FlowseqError, match=r"cache_frames=1 cannot hold the 2 frames a linear blend needs"):
        open_sequence(nc_seq, cache_frames=1)
    with pytest.raises(FlowseqError, match=r"cache_frames=3 cannot hold the 4 frames a cubic blend needs"):
        open_sequence(nc_seq, cache_frames=3, time_interpolation="cubic")
    with pytest.raises(FlowseqError, match=r"periodic must be True or False, got 'yes'"):
        open_sequence(nc_seq, periodic="yes")
    with pytest.raises(SequenceError, match=r"nothing.txt: no such sequence file"):
        open_sequence(tmp_path / "nothing.txt")
    with open_sequence(nc_seq) as seq:
        with pytest.raises(FlowseqError, match=r"frame index 4 is out of range; the sequence has 4 frames \(0 to 3\)"):
            seq.frame(4)
        with pytest.raises(FieldError, match=r"has no variable 'T'; it has 'U_fluid', 'rho_fluid'"):
            seq.frames_at(0.5, ["T"])


# -- laziness, cache, prefetch ------------------------------------------------------
def test_sweep_never_holds_more_than_the_bound(tmp_path):
    times = [0.1 * k for k in range(12)]
    p = write_sequence(tmp_path, times, rhofun=None)
    for method, bound in (("linear", 3), ("cubic", 5)):
        with open_sequence(p, time_interpolation=method) as seq:
            assert seq.cache_frames == bound
            for t in np.linspace(0.0, 1.1, 111):
                seq.frames_at(t, ["U_fluid"])
                assert len(seq._cache.held) <= bound
            seq._cache.wait()
            assert seq.stats.max_held <= bound
            # stepping forward reads each frame once: the prefetch was used, nothing was read twice
            assert seq.stats.loads == len(times)
            assert sorted(seq.stats.loaded) == list(range(len(times)))
            assert seq.stats.prefetch_loads >= len(times) - 4


def test_prefetch_off_loads_only_what_is_asked(nc_seq):
    with open_sequence(nc_seq, prefetch=False) as seq:
        seq.at(0.25)
        assert seq.stats.loaded == [0, 1]
        seq.at(0.75)
        assert seq.stats.loaded == [0, 1, 2]
        assert seq.stats.prefetch_loads == 0


def test_prefetch_follows_the_direction_of_time(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0], rhofun=None)
    with open_sequence(p) as seq:
        seq.at(4.5)  # first call: assume forward; nothing after frame 5
        seq.at(4.2)  # moving backward: prefetch frame 3
        seq._cache.wait()
        assert 3 in seq._cache.held
        seq.at(3.5)  # still backward: prefetch frame 2
        seq._cache.wait()
        assert seq.stats.loaded == [4, 5, 3, 2]
        assert seq.stats.prefetch_loads == 2


def test_concurrent_callers_get_correct_values(tmp_path):
    times = [0.25 * k for k in range(10)]
    p = write_sequence(tmp_path, times)
    errors = []
    with open_sequence(p) as seq:

        def work(seed):
            rng = np.random.default_rng(seed)
            try:
                t_run = np.sort(rng.uniform(0.0, times[-1], 30))
                for t in t_run if seed % 2 else t_run[::-1]:
                    terms = seq.frames_at(t, ["U_fluid", "rho_fluid"])
                    u = sum(w * d["U_fluid"] for w, d in terms)
                    np.testing.assert_allclose(u, expected_u(t), atol=1e-9)
                    assert sum(w for w, _ in terms) == pytest.approx(1.0)
            except Exception as exc:  # pragma: no cover - reported below
                errors.append(exc)

        threads = [threading.Thread(target=work, args=(s,)) for s in range(6)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert not errors, errors[0]
        # concurrent callers may overrun by one set each at most, never unbounded
        assert seq.stats.max_held <= seq.cache_frames + 6 * 2


# -- xarray view ----------------------------------------------------------------------
def test_dataset_is_lazy_and_loads_one_frame_per_time(nc_seq):
    with open_sequence(nc_seq) as seq:
        ds = seq.dataset
        assert seq.stats.loads == 0
        assert ds["U_fluid"].dims == ("time", "x", "y", "z", "component")
        assert ds.sizes["time"] == 4
        np.testing.assert_array_equal(ds["time"].values, TIMES)
        u3 = ds["U_fluid"].isel(time=3).values
        assert seq.stats.loaded == [3]
        np.testing.assert_array_equal(u3, expected_u(2.0))
        v = ds["U_fluid"].isel(time=[0, 2], x=1, component=0).values
        np.testing.assert_array_equal(v, np.stack([expected_u(0.0)[1, ..., 0], expected_u(1.5)[1, ..., 0]]))
        r = ds["rho_fluid"].sel(time=0.5).values
        np.testing.assert_allclose(r, linear_rho(0.5, *centres()))
        assert sorted(set(seq.stats.loaded)) == [0, 1, 2, 3]
        assert ds.attrs["grid_shape"].tolist() == [4, 3, 2]


# -- cubic ----------------------------------------------------------------------------
UNEVEN = [0.0, 0.3, 1.0, 1.2, 2.0, 3.1]


def test_cubic_reproduces_a_quadratic_field_and_returns_four_frames(tmp_path):
    p = write_sequence(tmp_path, UNEVEN, ufun=quadratic_u, rhofun=None)
    with open_sequence(p, time_interpolation="cubic") as seq:
        for t in (0.1, 0.65, 1.1, 1.7, 2.9):
            np.testing.assert_allclose(seq.at(t)["U_fluid"].values, expected_u(t, quadratic_u), atol=1e-12)
        assert len(seq.frames_at(1.1, ["U_fluid"])) == 4
        assert len(seq.frames_at(0.1, ["U_fluid"])) == 3  # the end: quadratic through three frames
        assert len(seq.frames_at(1.0, ["U_fluid"])) == 1
        np.testing.assert_array_equal(seq.at(1.2)["U_fluid"].values, seq.frame(3)["U_fluid"].values)
    with open_sequence(p) as lin:  # linear is not exact for it: the test can tell them apart
        assert np.abs(lin.at(0.65)["U_fluid"].values - expected_u(0.65, quadratic_u)).max() > 1e-3


def test_cubic_density_never_overshoots(tmp_path):
    # a density with a sharp drop: the cubic would dip below zero between frames
    rho = lambda t, x, y, z: np.where(np.asarray(t) + 0 * x >= 1.5, 0.01, 1000.0) + 0 * x  # noqa: E731
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0, 3.0], rhofun=rho)
    with open_sequence(p, time_interpolation="cubic") as seq:
        for t in np.linspace(0.0, 3.0, 61):
            r = seq.at(t)["rho_fluid"].values
            assert r.min() >= 0.01 - 1e-9
        # it is the linear blend of the bracketing frames
        np.testing.assert_allclose(seq.at(1.25)["rho_fluid"].values, 0.75 * 1000.0 + 0.25 * 0.01)
        # the velocity is still cubic: four frames
        terms = seq.frames_at(1.25, ["U_fluid", "rho_fluid"])
        assert len(terms) == 4
        np.testing.assert_allclose(sum(w * d["rho_fluid"] for w, d in terms), 0.75 * 1000.0 + 0.25 * 0.01)


def test_cubic_periodic_virtual_closing_frame(tmp_path):
    u = lambda t, x, y, z: linear_u(np.cos(2 * np.pi * t / 4.0), x, y, z)  # noqa: E731
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0, 3.0], period=4.0, ufun=u, rhofun=None)
    with open_sequence(p, periodic=True, time_interpolation="cubic") as seq:
        a = seq.at(3.999999)["U_fluid"].values
        b = seq.at(4.000001)["U_fluid"].values
        np.testing.assert_allclose(a, b, atol=1e-4)
        np.testing.assert_array_equal(seq.at(4.0)["U_fluid"].values, seq.frame(0)["U_fluid"].values)
        assert [f for f, _ in seq.terms(3.5)] == [2, 3, 0, 1]


# -- DragForce on a sequence ----------------------------------------------------------
def test_dragforce_on_a_sequence_matches_the_blended_field(nc_seq, rng):
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    region = flowseq.Block(0.0, 2.0, 0.0, 1.5, 0.0, 1.0)
    n = 200
    # inside the hull of the cell centres, where trilinear sampling of a linear field is exact
    pos = rng.uniform([0.25, 0.25, 0.25], [1.75, 1.25, 0.75], (n, 3))
    vel = rng.normal(size=(n, 3))
    rad = rng.uniform(1e-3, 5e-3, n)
    with open_sequence(nc_seq) as seq:
        drag = flowseq.DragForce(seq, model=law, region=region, use_density_field=True)
        t = 1.2
        u = drag.fluid_velocity(pos, time=t)
        np.testing.assert_allclose(u, linear_u(t, pos[:, 0], pos[:, 1], pos[:, 2]), atol=1e-10)
        f = drag.compute(pos, vel, rad, time=t)
        rho = linear_rho(t, pos[:, 0], 0, 0)
        urel = linear_u(t, pos[:, 0], pos[:, 1], pos[:, 2]) - vel
        speed = np.linalg.norm(urel, axis=1)
        re = speed * 2 * rad / 1e-3
        cd = np.maximum(0.44, 24.0 / re * (1 + 0.15 * re**0.687))
        expected = (0.5 * rho * cd * np.pi * rad**2 * speed)[:, None] * urel
        np.testing.assert_allclose(f, expected, rtol=1e-10)
        with pytest.raises(FlowseqError, match=r"needs a time"):
            drag.compute(pos, vel, rad, time=None)


# -- convert and info -------------------------------------------------------------------
@pytest.mark.parametrize("suffix", ["nc", pytest.param("h5", id="hdf5")])
def test_convert_sequence_round_trips(tmp_path, suffix):
    p = write_sequence(tmp_path, TIMES, period=3.0)
    out = tmp_path / f"all.{suffix}"
    with open_sequence(p, periodic=True) as seq:
        try:
            convert_sequence(seq, out, progress=False)
        except NotImplementedError:
            pytest.skip(f"the {suffix} writer is not written yet")
        with pytest.raises(flowseq.errors.OutputExistsError, match="exists"):
            convert_sequence(seq, out, progress=False)
        assert seq.stats.max_held <= seq.cache_frames
    with open_sequence(out, periodic=True) as back:
        np.testing.assert_array_equal(back.times, TIMES)
        assert back.period == 3.0
        for k, t in enumerate(TIMES):
            np.testing.assert_array_equal(back.frame(k)["U_fluid"].values, expected_u(t))
            np.testing.assert_array_equal(back.frame(k)["rho_fluid"].values, linear_rho(t, *centres()))


def test_describe(nc_seq):
    with open_sequence(nc_seq, periodic=True, period=5.0) as seq:
        info = seq.describe()
    assert info["frames"] == 4 and info["t_start"] == 0.0 and info["t_end"] == 2.0
    assert info["period"] == 5.0 and info["closing_frame"] == "virtual"
    assert info["bytes_per_frame"] == GRID.ncells * (3 + 1) * 8
    assert info["memory_bound_bytes"] == (3 + 1) * info["bytes_per_frame"]  # + the grid blend of "auto"
    assert info["variables"]["U_fluid"]["components"] == 3
    assert info["min_step"] == 0.5 and info["max_step"] == 1.0


def test_memory_sequence_matches_file_sequence(nc_seq):
    mem = memory_sequence(TIMES)
    with open_sequence(nc_seq) as seq:
        for t in (0.1, 0.9, 1.7):
            xr.testing.assert_allclose(mem.at(t), seq.at(t))


# -- windows and the xarray engine ---------------------------------------------------
@pytest.mark.parametrize("fmt", ["nc", "txt"])
def test_window_reads_a_sub_grid(tmp_path, fmt):
    p = write_sequence(tmp_path, [0.0, 1.0], fmt=fmt)
    kw = {"grid": GRID} if fmt == "txt" else {}
    with open_sequence(p, window=((0.6, 0.6, 0.1), (1.4, 0.9, 0.4)), halo=0, **kw) as seq:
        # cells of 0.5: x 0.5..1.5, y 0.5..1.0, z 0..0.5
        assert seq.grid.shape == (2, 1, 1)
        np.testing.assert_allclose(seq.grid.lo, [0.5, 0.5, 0.0])
        x, y, z = seq.grid.centers()
        X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
        np.testing.assert_allclose(seq.at(0.5)["U_fluid"].values, linear_u(0.5, X, Y, Z), atol=1e-9)


def test_xarray_engine_opens_a_sequence_lazily(nc_seq):
    ds = xr.open_dataset(nc_seq, engine="flowseq")
    try:
        assert ds.sizes["time"] == 4
        np.testing.assert_array_equal(ds["U_fluid"].isel(time=1).values, expected_u(0.5))
    finally:
        ds.close()


def test_multi_time_file_errors(tmp_path):
    X, Y, Z = centres()
    ds = make_field(GRID, {"U_fluid": np.stack([linear_u(t, X, Y, Z) for t in (0.0, 1.0)])}, time=[0.0, 1.0])
    flowseq.write_field(ds, tmp_path / "two.nc")
    with pytest.raises(FlowseqError, match=r"two.nc carries its own grid; region= and binsize= are for text frames"):
        open_sequence(tmp_path / "two.nc", region=flowseq.Block(0, 1, 0, 1, 0, 1), binsize=0.5)
    other = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    with pytest.raises(SequenceError, match=r"two.nc: the file's grid .* differs from the grid asked for"):
        open_sequence(tmp_path / "two.nc", grid=other)
    # a sequence file may not list a file that is itself a sequence
    (tmp_path / "s.txt").write_text("0 two.nc\n1 two.nc\n")
    with pytest.raises(
        SequenceError, match=r"s.txt:1: frame file .*two.nc holds 2 times; a frame of a sequence file is one snapshot"
    ):
        open_sequence(tmp_path / "s.txt")


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_dragforce_density_field_on_a_sequence(tmp_path, method, rng):
    # velocity quadratic in t (cubic exact, linear not), density linear in t
    p = write_sequence(tmp_path, UNEVEN, ufun=quadratic_u)
    law = flowseq.ConstantCd(cd=0.5, fluid_viscosity=1e-3, fluid_density=1.0)
    pos = rng.uniform([0.25, 0.25, 0.25], [1.75, 1.25, 0.75], (50, 3))
    vel = np.zeros((50, 3))
    rad = np.full(50, 1e-3)
    t = 1.1
    with open_sequence(p, time_interpolation=method) as seq:
        drag = flowseq.DragForce(seq, model=law, region=flowseq.Block(0, 2, 0, 1.5, 0, 1), use_density_field=True)
        f = drag.compute(pos, vel, rad, time=t)
        blended = seq.at(t)
    steady = flowseq.DragForce(
        blended.drop_vars("time"), model=law, region=flowseq.Block(0, 2, 0, 1.5, 0, 1), use_density_field=True
    )
    np.testing.assert_allclose(f, steady.compute(pos, vel, rad), rtol=1e-10)
    u = quadratic_u(t, pos[:, 0], pos[:, 1], pos[:, 2])
    speed = np.linalg.norm(u, axis=1)
    exact = (0.5 * linear_rho(t, pos[:, 0], 0, 0) * 0.5 * np.pi * rad**2 * speed)[:, None] * u
    if method == "cubic":
        np.testing.assert_allclose(f, exact, rtol=1e-9)
    else:
        assert np.abs(f / exact - 1).max() > 1e-4


# -- the frame cache on its own ------------------------------------------------------------
def test_frame_cache_bound_lru_and_errors():
    from flowseq.frame_cache import FrameCache

    loads = []

    def load(i):
        loads.append(i)
        if i == 99:
            raise OSError("disk on fire")
        return {"a": np.full(3, float(i))}

    cache = FrameCache(load, 2, prefetch=True)
    assert cache.get(0)["a"][0] == 0.0
    cache.get_many([1, 0])
    cache.get(2)  # evicts 1, the least recently used
    assert sorted(cache.held) == [0, 2]
    assert cache.stats.max_held == 2 and cache.stats.evictions == 1
    assert cache.prefetch(5, keep=[0, 2]) is False  # no slot without evicting what is kept
    assert cache.prefetch(5, keep=[2]) is True
    cache.wait()
    assert sorted(cache.held) == [2, 5] and cache.stats.prefetch_loads == 1
    with pytest.raises(OSError, match="disk on fire"):
        cache.get(99)
    cache.prefetch(99)
    cache.wait()
    with pytest.raises(OSError, match="disk on fire"):  # a failed prefetch is retried, and fails loudly
        cache.get(99)
    assert cache.get(5)["a"][0] == 5.0
    cache.close()
    with pytest.raises(FlowseqError, match=r"cache_frames must be a whole number >= 1, got 0"):
        FrameCache(load, 0)


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_grid_blend_gives_the_kernel_blend(tmp_path, method, rng):
    p = write_sequence(tmp_path, UNEVEN, ufun=quadratic_u)
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1.0)
    region = flowseq.Block(0, 2, 0, 1.5, 0, 1)
    pos = rng.uniform([0.0, 0.0, 0.0], [2.0, 1.5, 1.0], (300, 3))
    vel = rng.normal(size=(300, 3))
    rad = np.full(300, 2e-3)
    res = {}
    for blend in ("kernel", "grid"):
        with open_sequence(p, time_interpolation=method, blend=blend) as seq:
            drag = flowseq.DragForce(seq, model=law, region=region, use_density_field=True)
            res[blend] = [drag.compute(pos, vel, rad, time=t) for t in (0.3, 1.1, 2.5)]
            if blend == "grid":
                terms = seq.frames_at(1.1, ["U_fluid", "rho_fluid"])
                assert len(terms) == 1 and terms[0][0] == 1.0
                np.testing.assert_allclose(
                    terms[0][1]["U_fluid"],
                    expected_u(1.1, quadratic_u) if method == "cubic" else seq.at(1.1)["U_fluid"].values,
                    atol=1e-12,
                )
                assert seq.describe()["memory_bound_bytes"] == (seq.cache_frames + 1) * GRID.ncells * 4 * 8
    for a, b in zip(res["kernel"], res["grid"]):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300)
    with pytest.raises(FlowseqError, match=r"blend='host' is not a valid choice; use one of 'auto', 'kernel', 'grid'"):
        open_sequence(p, blend="host")


def test_blend_arrays():
    from flowseq.time_interp import blend_arrays

    a = np.arange(6.0).reshape(2, 3)
    b = np.ones((2, 3), dtype=np.float32)
    np.testing.assert_array_equal(blend_arrays([(0.5, a), (0.5, b)]), 0.5 * a + 0.5)
    np.testing.assert_array_equal(blend_arrays([(2.0, a)]), 2 * a)
    np.testing.assert_allclose(blend_arrays([(0.1, a), (0.2, a), (0.3, a), (0.4, a)]), a)
    with pytest.raises(FlowseqError, match=r"cannot blend frames of shapes \(2, 3\) and \(3,\)"):
        blend_arrays([(0.5, a), (0.5, np.ones(3))])
    with pytest.raises(FlowseqError, match="a blend takes 1 to 4 frames, got 0"):
        blend_arrays([])


def test_float32_times_give_no_spurious_out_of_range():
    times32 = np.array([0.0, 0.35, 0.7], dtype=np.float32)
    assert float(times32[-1]) < 0.7  # float32(0.7) rounds down
    X, Y, Z = centres()
    ds = make_field(GRID, {"U_fluid": np.stack([linear_u(float(t), X, Y, Z) for t in times32])}, time=times32)
    ds = ds.assign_coords(time=ds["time"].astype(np.float32))
    seq = sequence_from_dataset(ds)
    np.testing.assert_array_equal(seq.at(0.7)["U_fluid"].values, seq.frame(2)["U_fluid"].values)
    with pytest.raises(TimeRangeError, match="outside"):
        seq.at(0.7001)


def test_auto_blend_follows_the_number_of_points(nc_seq):
    with open_sequence(nc_seq) as seq:  # blend="auto"
        assert len(seq.frames_at(0.25, ["U_fluid"])) == 2
        assert len(seq.frames_at(0.25, ["U_fluid"], npoints=1)) == 2
        ((w, arrays),) = seq.frames_at(0.25, ["U_fluid"], npoints=GRID.ncells)
        assert w == 1.0
        np.testing.assert_allclose(arrays["U_fluid"], expected_u(0.25), atol=1e-12)
        assert len(seq.frames_at(0.5, ["U_fluid"], npoints=10**6)) == 1  # a frame time: the frame itself
        np.testing.assert_array_equal(seq.frames_at(0.5, ["U_fluid"], npoints=10**6)[0][1]["U_fluid"], expected_u(0.5))


def test_check_headers_reports_a_bad_frame_at_opening(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0])
    open_sequence(p, check_headers=True).close()  # all good
    other = Grid((0.0, 0.0, 0.0), (2.0, 1.5, 1.0), (4, 3, 1))
    flowseq.write_field(frame_ds(2.0, grid=other), tmp_path / "frames" / "u002.nc", force=True)
    with pytest.raises(
        SequenceError, match=r"seq.txt:4: frame 2 \(t=2, .*u002.nc\) is on the grid .* but frame 0 is on"
    ):
        open_sequence(p, check_headers=True)
    flowseq.write_field(frame_ds(2.0, rhofun=None), tmp_path / "frames" / "u002.nc", force=True)
    with pytest.raises(SequenceError, match=r"seq.txt:4: frame 2 \(.*u002.nc\) has no rho_fluid, which frame 0 has"):
        open_sequence(p, check_headers=True)
    q = write_sequence(tmp_path, [0.0, 1.0], fmt="txt", rhofun=None, name="t.txt")
    with open_sequence(q, grid=GRID, check_headers=True) as seq:
        assert seq.stats.loads == 0


# -- frame values and mixed frame formats -------------------------------------------
def _uniform_frames(grid, values):
    return [np.full(grid.shape + (3,), float(v)) for v in values]


def test_text_and_netcdf_frames_mix_in_either_order(tmp_path):
    grid = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    for first, second in (("nc", "txt"), ("txt", "nc")):
        folder = tmp_path / f"{first}_{second}"
        folder.mkdir()
        for k, (ext, u) in enumerate(zip((first, second), _uniform_frames(grid, (1.0, 3.0)))):
            flowseq.write_field(make_field(grid, {"U_fluid": u}), folder / f"f{k}.{ext}")
        (folder / "run.seq").write_text(f"0 f0.{first}\n1 f1.{second}\n")
        with open_sequence(folder / "run.seq", grid=grid if first == "txt" else None) as seq:
            # halfway: the mean of 1 and 3, whatever format each frame has
            assert float(seq.at(0.5)["U_fluid"][1, 1, 1, 0]) == 2.0


def test_a_negative_density_frame_is_an_error(tmp_path):
    grid = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    rho = np.ones(grid.shape)
    rho[1, 0, 1] = -5.0
    ds = make_field(
        grid,
        {"U_fluid": np.zeros((2,) + grid.shape + (3,)), "rho_fluid": np.stack([np.ones(grid.shape), rho])},
        time=[0.0, 1.0],
    )
    seq = sequence_from_dataset(ds)
    with pytest.raises(SequenceError, match=r"frame 1 \(t=1\): 'rho_fluid' is negative \(-5\) in cell \(1, 0, 1\)"):
        seq.at(0.5)
    seq.close()


def test_a_nan_in_an_in_memory_sequence_is_an_error():
    grid = Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    u = np.zeros((2,) + grid.shape + (3,))
    u[0, 0, 1, 0, 2] = np.nan
    seq = sequence_from_dataset(make_field(grid, {"U_fluid": u}, time=[0.0, 1.0]))
    with pytest.raises(
        SequenceError, match=r"frame 0 \(t=0\): 'U_fluid' has 1 non-finite values, the first nan in cell \(0, 1, 0\)"
    ):
        seq.frame(0)
    seq.close()


# -- pickling ----------------------------------------------------------------------------
#: what a sequence gives, collected the same way here and in a fresh process
COLLECT = """
import numpy as np

def collect(seq, times):
    out = {"times": seq.times, "period": np.nan if seq.period is None else seq.period, "loads": seq.stats.loads,
           "grid": np.concatenate([seq.grid.lo, seq.grid.hi, seq.grid.shape])}
    for i in range(len(seq)):
        for name, var in seq.frame(i).data_vars.items():
            out[f"frame{i}|{name}"] = var.values
    for t in times:
        for npoints in (None, 10**6):  # blended in the kernel (the frames handed over), or on the grid
            for k, (w, arrays) in enumerate(seq.frames_at(t, npoints=npoints)):
                out[f"t{t!r}|{npoints}|{k}|weight"] = np.float64(w)
                for name, a in arrays.items():
                    out[f"t{t!r}|{npoints}|{k}|{name}"] = a
    return out
"""

FRESH_SEQUENCE = (
    COLLECT
    + """
import pickle, sys

with open(sys.argv[1], "rb") as f:
    seq = pickle.load(f)
np.savez(sys.argv[2], **collect(seq, [float(t) for t in sys.argv[3].split(",")]))
print(repr(seq.times.tolist()))
"""
)

FRESH_DRAG = """
import pickle, sys
import numpy as np

with open(sys.argv[1], "rb") as f:
    drag = pickle.load(f)
p = np.load(sys.argv[2])
out = {}
for t in p["times"]:
    out[f"force|{t!r}"] = drag.compute(p["pos"], p["vel"], p["rad"], time=float(t))
    out[f"fluid|{t!r}"] = drag.fluid_velocity(p["pos"], time=float(t))
np.savez(sys.argv[3], **out)
"""


def _collect(seq, times):
    ns: dict = {}
    exec(COLLECT, ns)
    return ns["collect"](seq, times)


def _run_fresh(script: str, *args, cwd: Path) -> str:
    """Run ``script`` in a new Python process (in another folder), with this flowseq first on its path."""
    root = Path(flowseq.__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")])))
    cwd.mkdir(exist_ok=True)
    proc = subprocess.run(
        [sys.executable, "-c", script, *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _assert_same(got, expected):
    assert sorted(got) == sorted(expected)
    for key, value in expected.items():
        assert got[key].dtype == np.asarray(value).dtype, key
        np.testing.assert_array_equal(got[key], value, err_msg=key, strict=True)


@pytest.mark.parametrize(
    "kind",
    [pytest.param("sequence-file", id="sequence-file-text-frames"), pytest.param("multi-time", id="multi-time-netcdf")],
)
def test_pickled_sequence_is_the_same_sequence_in_a_fresh_process(tmp_path, monkeypatch, kind):
    monkeypatch.chdir(tmp_path)  # opened by a relative path; unpickled in another folder
    if kind == "sequence-file":
        write_sequence(tmp_path, TIMES, fmt="txt", period=3.0)
        seq = open_sequence(
            "seq.txt",
            grid=GRID,
            periodic=True,
            time_interpolation="cubic",
            cache_frames=6,
            prefetch=False,
            blend="auto",
        )
        times = [0.25, 1.0, 2.7, -4.1]
    else:
        flowseq.write_field(memory_sequence(TIMES).dataset.load(), tmp_path / "all.nc")
        seq = open_sequence(
            "all.nc", window=((0.6, 0.2, 0.1), (1.6, 1.2, 0.9)), halo=1, extrapolation="hold", blend="auto"
        )
        times = [0.25, 1.5, 1.8, 9.0]
    with seq:
        (tmp_path / "seq.pkl").write_bytes(pickle.dumps(seq))
        expected = _collect(seq, times)
    printed = _run_fresh(
        FRESH_SEQUENCE,
        tmp_path / "seq.pkl",
        tmp_path / "got.npz",
        ",".join(map(repr, times)),
        cwd=tmp_path / "elsewhere",
    )
    assert printed.strip() == repr(TIMES)
    assert expected["loads"] == 0  # nothing was loaded before collecting, on either side
    with np.load(tmp_path / "got.npz") as got:
        _assert_same(dict(got), expected)


def test_pickled_drag_over_a_sequence_gives_the_same_forces_in_a_fresh_process(tmp_path, rng):
    p = write_sequence(tmp_path, TIMES, ufun=quadratic_u)
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    pos = rng.uniform([0.0, 0.0, 0.0], [2.0, 1.5, 1.0], (500, 3))
    vel = rng.normal(size=(500, 3))
    rad = rng.uniform(1e-4, 2e-3, 500)
    times = np.array([0.0, 0.3, 1.2, 5.9])
    with open_sequence(p, periodic=True, time_interpolation="cubic") as seq:
        drag = flowseq.DragForce(
            seq, law, region=flowseq.Cylinder("z", 1.0, 0.75, 0.6, 0.1, 0.9), use_density_field=True
        )
        (tmp_path / "drag.pkl").write_bytes(pickle.dumps(drag))
        expected = {}
        for t in times:
            expected[f"force|{t!r}"] = drag.compute(pos, vel, rad, time=float(t))
            expected[f"fluid|{t!r}"] = drag.fluid_velocity(pos, time=float(t))
    assert any((f == 0).all() for f in expected[f"force|{times[1]!r}"])  # some particles outside the cylinder
    np.savez(tmp_path / "particles.npz", pos=pos, vel=vel, rad=rad, times=times)
    _run_fresh(
        FRESH_DRAG, tmp_path / "drag.pkl", tmp_path / "particles.npz", tmp_path / "got.npz", cwd=tmp_path / "elsewhere"
    )
    with np.load(tmp_path / "got.npz") as got:
        _assert_same(dict(got), expected)


def test_pickled_sequence_is_opened_afresh(nc_seq):
    with open_sequence(
        nc_seq, periodic=True, period=3.0, time_interpolation="cubic", cache_frames=7, prefetch=False, blend="grid"
    ) as seq:
        seq.at(0.7)
        back = pickle.loads(pickle.dumps(seq))
        try:
            assert back is not seq and back._cache is not seq._cache and back._memo_lock is not seq._memo_lock
            assert back.stats.loads == 0 and seq.stats.loads > 0
            assert (back.period, back.time_interpolation, back.blend, back.cache_frames) == (3.0, "cubic", "grid", 7)
            assert back._cache.prefetch_enabled is False
            assert back.grid == seq.grid and np.array_equal(back.times, seq.times)
            xr.testing.assert_identical(back.at(0.7), seq.at(0.7))
        finally:
            back.close()


def test_pickled_memory_sequence_travels_with_its_dataset():
    seq = memory_sequence(TIMES, periodic=True, extrapolation="error")
    back = pickle.loads(pickle.dumps(seq))
    assert back.period == 2.0 and back.source == "<dataset>" and back.stats.loads == 0
    for t in (0.1, 1.9, 3.3):
        xr.testing.assert_identical(back.at(t), seq.at(t))


def test_check_periodic_is_not_repeated_on_unpickling(tmp_path):
    p = write_sequence(tmp_path, [0.0, 1.0, 2.0], rhofun=None)  # last != first: opening warns
    with pytest.warns(FlowseqWarning, match="should be the same state as the first"):
        seq = open_sequence(p, periodic=True, check_periodic=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = pickle.loads(pickle.dumps(seq))
    assert back.stats.loads == 0
    back.close()
    seq.close()


def test_pickled_sequence_whose_file_changed_is_refused(tmp_path):
    path = tmp_path / "all.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), path)
    with open_sequence(path) as seq:
        blob = pickle.dumps(seq)
    flowseq.write_field(memory_sequence([0.0, 0.5, 1.5, 2.5]).dataset.load(), path, force=True)
    with pytest.raises(
        SequenceError,
        match=r"all.nc: the sequence reopened after pickling differs from the one "
        r"pickled: its 4 frame times differ from the 4 pickled",
    ):
        pickle.loads(blob)
    path.unlink()
    with pytest.raises(SequenceError, match=r"all.nc: no such sequence file") as info:
        pickle.loads(blob)
    assert "its files must be at the same absolute path" in " ".join(getattr(info.value, "__notes__", []))


def test_a_pickled_sequence_whose_file_changed_its_type_is_refused(tmp_path):
    path = tmp_path / "all.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), path)
    with open_sequence(path) as seq:
        blob = pickle.dumps(seq)
    flowseq.write_field(memory_sequence(TIMES).dataset.load().astype(np.float32), path, force=True)
    with pytest.raises(
        SequenceError, match=r"all.nc: the sequence reopened after pickling differs .*: its variables .*float32"
    ):
        pickle.loads(blob)


def test_a_sequence_built_from_a_store_does_not_pickle():
    from flowseq.sequence.core import FlowSequence
    from flowseq.sequence.stores import MemoryStore

    seq = FlowSequence(MemoryStore(memory_sequence(TIMES).dataset.load()))
    with pytest.raises(SequenceError, match=r"cannot pickle .*: it was built from a frame store directly"):
        pickle.dumps(seq)


FRESH_DATASET = """
import pickle, sys
import numpy as np

with open(sys.argv[1], "rb") as f:
    ds = pickle.load(f)
np.savez(sys.argv[2], **{name: ds[name].values for name in ds.data_vars})
ds.close()
"""


def _lazy_dataset(tmp_path, kind):
    """A lazily read dataset of flowseq files, of each kind a user opens: steady, multi-time, window, sequences."""
    steady = frame_ds(0.3)
    if kind == "engine-steady-netcdf":
        flowseq.write_field(steady, tmp_path / "u.nc")
        return xr.open_dataset(tmp_path / "u.nc", engine="flowseq")
    if kind == "engine-steady-hdf5-chunked":
        flowseq.write_field(steady, tmp_path / "u.h5")
        return xr.open_dataset(tmp_path / "u.h5", engine="flowseq", chunks={})
    if kind == "engine-multi-time-window":
        flowseq.write_field(memory_sequence(TIMES).dataset.load(), tmp_path / "all.nc")
        return xr.open_dataset(tmp_path / "all.nc", engine="flowseq", window=((0.6, 0.2, 0.1), (1.6, 1.2, 0.9)))
    if kind == "engine-sequence-file":
        return xr.open_dataset(write_sequence(tmp_path, TIMES), engine="flowseq")
    return open_sequence(write_sequence(tmp_path, TIMES)).dataset  # "sequence-dataset"


@pytest.mark.parametrize(
    "kind",
    [
        "engine-steady-netcdf",
        "engine-steady-hdf5-chunked",
        "engine-multi-time-window",
        "engine-sequence-file",
        "sequence-dataset",
    ],
)
def test_a_lazy_dataset_pickles_and_reads_the_same_in_a_fresh_process(tmp_path, monkeypatch, kind):
    """What dask ships to its workers: the dataset pickles as its files, opened again where it is unpickled."""
    monkeypatch.chdir(tmp_path)
    ds = _lazy_dataset(tmp_path, kind)
    with ds:
        (tmp_path / "ds.pkl").write_bytes(pickle.dumps(ds))
        expected = {name: ds[name].values for name in ds.data_vars}
    assert expected and all(v.size for v in expected.values())
    _run_fresh(FRESH_DATASET, tmp_path / "ds.pkl", tmp_path / "got.npz", cwd=tmp_path / "elsewhere")
    with np.load(tmp_path / "got.npz") as got:
        _assert_same(dict(got), expected)


def test_a_lazy_dataset_pickled_reads_nothing_until_asked(tmp_path, monkeypatch):
    from flowseq.io.reader import FrameSource

    reads = []
    real = FrameSource._read_block
    monkeypatch.setattr(FrameSource, "_read_block", lambda self, name, *a: reads.append(name) or real(self, name, *a))
    ds = _lazy_dataset(tmp_path, "engine-multi-time-window")
    with ds:
        blob = pickle.dumps(ds)
        expected = ds.isel(time=2).load()
    reads.clear()
    with pickle.loads(blob) as back:
        assert reads == []  # the file reopened: its header read, no values
        xr.testing.assert_identical(back.isel(time=2).load(), expected)
        assert sorted(reads) == ["U_fluid", "rho_fluid"]  # one frame of each variable


def test_a_pickled_lazy_dataset_whose_file_changed_is_refused(tmp_path):
    path = tmp_path / "all.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), path)
    with xr.open_dataset(path, engine="flowseq") as ds:
        blob = pickle.dumps(ds)
    flowseq.write_field(memory_sequence([0.0, 0.5, 1.5, 2.5]).dataset.load(), path, force=True)
    with pytest.raises(
        FlowseqError,
        match=r"all.nc: changed after it was opened and pickled: its 4 frame times differ from the 4 pickled",
    ):
        pickle.loads(blob)
    flowseq.write_field(frame_ds(0.3, grid=Grid((0.0, 0.0, 0.0), (2.0, 1.5, 1.0), (4, 3, 4))), path, force=True)
    with pytest.raises(FlowseqError, match=r"all.nc: changed after it was opened and pickled: its grid .* is not "):
        pickle.loads(blob)
    flowseq.write_field(frame_ds(0.3), path, force=True)
    with pytest.raises(FlowseqError, match=r"all.nc: changed after it was opened and pickled: it is steady now"):
        pickle.loads(blob)
    flowseq.write_field(memory_sequence(TIMES).dataset.load().astype(np.float32), path, force=True)
    with pytest.raises(FlowseqError, match=r"changed after .*: its variables .*float32.* are not .*float64"):
        pickle.loads(blob)
    path.unlink()
    with pytest.raises(FlowseqError, match=r"all.nc: no such file") as info:
        pickle.loads(blob)
    assert "the file must be at the same absolute path" in " ".join(getattr(info.value, "__notes__", []))


def test_a_pickled_window_whose_file_moved_its_grid_is_refused_as_changed(tmp_path):
    path = tmp_path / "all.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), path)
    window = np.array([[0.6, 0.2, 0.1], [1.6, 1.2, 0.9]])
    with xr.open_dataset(path, engine="flowseq", window=window) as ds:
        window[:] = 0.0  # the window as it was opened is what pickles, not the array changed after
        blob = pickle.dumps(ds)
        expected = ds["U_fluid"].isel(time=1).values
    with pickle.loads(blob) as back:
        np.testing.assert_array_equal(back["U_fluid"].isel(time=1).values, expected)
    moved = Grid((5.0, 5.0, 5.0), (7.0, 6.5, 6.0), (4, 3, 2))  # the window lies outside it now
    X, Y, Z = centres(moved)
    data = {"U_fluid": np.stack([linear_u(t, X, Y, Z) for t in TIMES]), "rho_fluid": np.stack([1.0 + 0 * X] * 4)}
    flowseq.write_field(make_field(moved, data, time=TIMES), path, force=True)
    with pytest.raises(FlowseqError, match=r"all.nc: changed after it was opened and pickled: its grid"):
        pickle.loads(blob)


def test_a_lazy_dataset_opened_by_a_relative_path_pickles_from_another_folder(tmp_path, monkeypatch):
    flowseq.write_field(frame_ds(0.3), tmp_path / "u.nc")
    monkeypatch.chdir(tmp_path)
    with xr.open_dataset("u.nc", engine="flowseq") as ds:
        expected = ds["U_fluid"].values
        (tmp_path / "sub").mkdir()
        monkeypatch.chdir(tmp_path / "sub")  # the path is where the file was when opened
        with pickle.loads(pickle.dumps(ds)) as back:
            np.testing.assert_array_equal(back["U_fluid"].values, expected)


def test_a_sequence_pickled_with_its_dataset_unpickles_as_one(tmp_path):
    seq = open_sequence(write_sequence(tmp_path, TIMES), prefetch=False)
    with seq:
        back_seq, back_ds = pickle.loads(pickle.dumps((seq, seq.dataset)))
    with back_seq:
        back_ds["U_fluid"].isel(time=2).load()
        assert back_seq.stats.loads == 1  # the dataset reads through the one sequence unpickled


def test_the_dataset_of_a_sequence_built_from_a_store_does_not_pickle():
    from flowseq.sequence.core import FlowSequence
    from flowseq.sequence.stores import MemoryStore

    seq = FlowSequence(MemoryStore(memory_sequence(TIMES).dataset.load()))
    with pytest.raises(SequenceError, match=r"cannot pickle the dataset of a sequence built from a frame store"):
        pickle.dumps(seq.dataset)


def test_a_drag_on_a_lazily_opened_steady_field_pickles(tmp_path, rng):
    """A steady field ships as its dataset: one opened with the flowseq engine (lazily) too."""
    flowseq.write_field(frame_ds(0.3, ufun=quadratic_u), tmp_path / "u.nc")
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-3, fluid_density=1000.0)
    pos = rng.uniform([0.0, 0.0, 0.0], [2.0, 1.5, 1.0], (200, 3))
    vel = rng.normal(size=(200, 3))
    rad = rng.uniform(1e-4, 2e-3, 200)
    with xr.open_dataset(tmp_path / "u.nc", engine="flowseq") as field:
        drag = flowseq.DragForce(field, law, region=flowseq.Block(0.0, 2.0, 0.0, 1.5, 0.0, 1.0))
        back = pickle.loads(pickle.dumps(drag))
        np.testing.assert_array_equal(back.compute(pos, vel, rad), drag.compute(pos, vel, rad), strict=True)
        assert np.abs(drag.compute(pos, vel, rad)).max() > 0


@pytest.mark.parametrize("swap", [False, True])
def test_a_background_read_takes_xarrays_locks_in_xarrays_order(monkeypatch, swap):
    # xarray 2026 takes a combination of locks in the order of their identities, which differ from
    # process to process: a background frame read taking them in a fixed order deadlocked against
    # xr.open_dataset in the main thread whenever the two orders differed
    import xarray.backends.locks as xlocks

    from flowseq.sequence import stores

    taken = []

    class Noting:
        def __init__(self, name):
            self.name, self._lock = name, threading.Lock()

        def acquire(self, *args, **kwargs):
            taken.append(self.name)
            return self._lock.acquire(*args, **kwargs)

        def release(self):
            self._lock.release()

        __enter__ = acquire

        def __exit__(self, *exc):
            self.release()

    first, second = Noting("first"), Noting("second")
    netcdfc, hdf5 = (second, first) if swap else (first, second)  # both orders of identities
    monkeypatch.setattr(xlocks, "NETCDFC_LOCK", netcdfc)
    monkeypatch.setattr(xlocks, "HDF5_LOCK", hdf5)
    with xlocks.combine_locks([xlocks.NETCDFC_LOCK, xlocks.HDF5_LOCK]):  # as xarray's netCDF4 backend does
        pass
    xarray_order, taken[:] = list(taken), []
    with stores._binary_io():
        assert netcdfc._lock.locked() and hdf5._lock.locked()
    assert taken == xarray_order
    assert not netcdfc._lock.locked() and not hdf5._lock.locked()


def _fresh(path):
    """``path``, free for a new trajectory file (the one made before removed)."""
    path.unlink(missing_ok=True)
    return path


def _trajectory_file(path):
    from flowseq.tracking.outputs import TrajectoryWriter

    with TrajectoryWriter(path, 3) as w:
        w.append(0.0, np.zeros((3, 3)), np.ones((3, 3)))
    return path


def test_a_frame_read_waits_for_a_trajectory_file_being_opened(tmp_path, monkeypatch):
    # xr.open_dataset reads the variables' attributes after its open, holding none of xarray's locks:
    # open_trajectories holds flowseq's lock throughout, which a background frame read takes first
    import time

    from xarray.backends import netCDF4_ as xnc

    from flowseq.sequence import stores
    from flowseq.tracking.outputs import open_trajectories

    path = _trajectory_file(tmp_path / "t.nc")
    real = xnc.NetCDF4DataStore.open_store_variable
    reading_attributes, order = threading.Event(), []

    def slow(self, name, var):
        if not reading_attributes.is_set():
            reading_attributes.set()
            time.sleep(0.3)  # the frame read below starts meanwhile
        return real(self, name, var)

    monkeypatch.setattr(xnc.NetCDF4DataStore, "open_store_variable", slow)

    def opening():
        open_trajectories(path).close()
        order.append("opened")

    def frame_read():
        with stores._binary_io():
            order.append("frame read")

    opener = threading.Thread(target=opening)
    opener.start()
    assert reading_attributes.wait(10)
    reader = threading.Thread(target=frame_read)
    reader.start()
    opener.join(10)
    reader.join(10)
    assert order == ["opened", "frame read"]


def test_frame_reads_and_trajectory_files_opened_at_once_do_not_deadlock(tmp_path):
    # every thread takes flowseq's lock before xarray's (a frame read, open_trajectories, a trajectory file
    # made) or xarray's alone (reading an opened dataset's data): no two threads wait for each other's
    from flowseq.tracking.outputs import open_trajectories

    path = _trajectory_file(tmp_path / "t.nc")
    seq_path = tmp_path / "seq.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), seq_path)
    errors = []

    def run(fn):
        try:
            for _ in range(30):
                fn()
        except BaseException as exc:  # reported below
            errors.append(exc)

    def frames():
        with open_sequence(seq_path, cache_frames=2, prefetch=False) as seq:
            for i in range(len(seq)):
                seq.frame(i)

    opened = xr.open_dataset(path, decode_times=False)  # before the threads: xarray's open is not safe beside them
    made = tmp_path / "made.nc"
    jobs = [
        frames,
        lambda: open_trajectories(path).close(),
        lambda: opened["x"].load(),  # xarray's locks alone
        lambda: _trajectory_file(_fresh(made)),  # flowseq's own netCDF-C calls
    ]
    threads = [threading.Thread(target=run, args=(job,), daemon=True) for job in jobs]  # (daemons: a deadlock
    for t in threads:  # fails the test, not the whole run)
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads), "deadlocked"
    opened.close()
    assert errors == []


def test_flowseqs_netcdf_calls_wait_for_xarrays_read_of_a_lazily_opened_frame(tmp_path, monkeypatch):
    # a frame of sequence_from_dataset over a file xarray opened lazily is read under xarray's locks (in a
    # prefetch thread, often), which flowseq's own netCDF-C calls take too: the two never run at once
    import time

    from xarray.backends import netCDF4_ as xnc

    from flowseq.io.netcdf_ import NETCDF_LOCK

    path = tmp_path / "seq.nc"
    flowseq.write_field(memory_sequence(TIMES).dataset.load(), path)
    real = xnc.NetCDF4ArrayWrapper.get_array  # called with xarray's lock held
    reading, order = threading.Event(), []

    def slow(self, needs_lock=True):
        if not reading.is_set() and threading.current_thread().name == "loader":
            reading.set()
            time.sleep(0.3)  # flowseq's call below starts meanwhile
            order.append("frame read")
        return real(self, needs_lock)

    monkeypatch.setattr(xnc.NetCDF4ArrayWrapper, "get_array", slow)
    with xr.open_dataset(path) as ds:
        seq = sequence_from_dataset(ds, prefetch=False)
        loader = threading.Thread(target=seq.frame, args=(2,), name="loader")
        loader.start()
        assert reading.wait(10)
        with NETCDF_LOCK:
            order.append("flowseq's call")
        loader.join(10)
        seq.close()
    assert order == ["frame read", "flowseq's call"]


def _xarray_lock_free_elsewhere() -> bool:
    """Whether another thread can take xarray's netCDF-C lock right now (it lets it go at once)."""
    from xarray.backends.locks import NETCDFC_LOCK

    free = []

    def probe():
        got = NETCDFC_LOCK.acquire(blocking=False)
        if got:
            NETCDFC_LOCK.release()
        free.append(got)

    t = threading.Thread(target=probe)
    t.start()
    t.join(10)
    return free[0]


def test_flowseqs_netcdf_lock_holds_xarrays_while_held_and_alone_does_not():
    from flowseq.io.netcdf_ import NETCDF_LOCK

    assert _xarray_lock_free_elsewhere()
    with NETCDF_LOCK:
        assert NETCDF_LOCK._is_owned() and not _xarray_lock_free_elsewhere()  # xarray's reads wait for it
        with NETCDF_LOCK:  # re-entrant
            assert not _xarray_lock_free_elsewhere()
        assert not _xarray_lock_free_elsewhere()  # until the last hold goes
        with pytest.raises(RuntimeError, match=r"held by this thread with xarray's locks.*wait for them forever"):
            with NETCDF_LOCK.alone():
                pass
    assert not NETCDF_LOCK._is_owned() and _xarray_lock_free_elsewhere()
    with NETCDF_LOCK.alone():  # around xr.open_dataset, which takes xarray's itself
        assert NETCDF_LOCK._is_owned() and _xarray_lock_free_elsewhere()
        with NETCDF_LOCK:  # a whole hold within takes them (flowseq's reads through xarray's lazy views)
            assert not _xarray_lock_free_elsewhere()
        assert _xarray_lock_free_elsewhere()
    assert not NETCDF_LOCK._is_owned()


def test_a_non_blocking_take_of_flowseqs_lock_fails_whole_while_xarray_holds_its_own():
    # (how a finalizer closes a forgotten file: never blocking, and never half-held)
    from xarray.backends.locks import NETCDFC_LOCK

    from flowseq.io.netcdf_ import NETCDF_LOCK

    taken, release = threading.Event(), threading.Event()

    def xarray_reading():
        with NETCDFC_LOCK:
            taken.set()
            release.wait(10)

    t = threading.Thread(target=xarray_reading)
    t.start()
    try:
        assert taken.wait(10)
        assert NETCDF_LOCK.acquire(blocking=False) is False
        assert not NETCDF_LOCK._is_owned()
    finally:
        release.set()
        t.join(10)
    assert NETCDF_LOCK.acquire(blocking=False) is True
    NETCDF_LOCK.release()
    assert _xarray_lock_free_elsewhere()
