"""The first run (issue 13): the compile notice before any progress bar, the warm-up, particles stop on exit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import flowseq
from flowseq import _firstrun
from flowseq.cli import main

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "flowseq: compiling flowseq's kernels for this machine, once: about "


def _track(folder: Path, cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run(
        [sys.executable, "-m", "flowseq", "track", "--output-every", "100"],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_empty_cache_prints_the_notice_once_before_the_progress_bar(tmp_path):
    cache, folder = tmp_path / "cache", tmp_path / "run"
    cache.mkdir()
    folder.mkdir()
    first = _track(folder, cache)
    assert first.returncode == 0, first.stderr
    err = first.stderr
    assert err.count(NOTICE) == 1, err
    assert err.startswith(NOTICE), err  # before the progress bar, and before anything else
    assert err.index(NOTICE) < err.index("track:")
    assert "compiling the kernels, once" in first.stdout
    again = _track(folder, cache)  # cached now: no notice
    assert again.returncode == 0, again.stderr
    assert NOTICE not in again.stderr
    assert "compiling" not in again.stdout  # the summary mentions a compile only when there was one
    assert sorted(p.name for p in folder.iterdir() if p.suffix == ".nc") == [
        "flowseq_track_sample.nc",
        "flowseq_track_sample_1.nc",
    ]


def test_notice_names_an_estimate(capsys):
    _firstrun.compile_notice(["step", "fluid"], 10)
    err = capsys.readouterr().err
    assert err == NOTICE + f"{_firstrun.COMPILE_SECONDS['step'] + _firstrun.COMPILE_SECONDS['fluid']:.0f} s\n"


def _steady_drag():
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (4, 4, 4))
    u = np.zeros(grid.shape + (3,))
    u[..., 0] = 0.1
    field = flowseq.make_field(grid, {"U_fluid": u})
    law = flowseq.SchillerNaumann(fluid_viscosity=1e-6, fluid_density=1000.0)
    return flowseq.DragForce(field, law, region=flowseq.Block(0, 1, 0, 1, 0, 1))


def test_warm_up_compiles_what_the_run_uses_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    drag = _steady_drag()
    x = np.array([[0.5, 0.5, 0.5], [0.2, 0.3, 0.4]])
    seconds = _firstrun.warm_up(drag, x, None, 1e-4, 2500.0, t_end=1.0, dt=0.1, fluid=True, buoyancy=True)
    assert seconds >= 0.0
    assert _firstrun.uncompiled(len(x), fluid=True) == []
    capsys.readouterr()
    again = _firstrun.warm_up(drag, x, None, 1e-4, 2500.0, t_end=1.0, dt=0.1, fluid=True, buoyancy=True)
    assert again == 0.0 and "compiling" not in capsys.readouterr().err  # compiled now: nothing to say
    assert not list(tmp_path.iterdir())
    # the run after it is the run without it
    a = flowseq.track(drag, x, None, 1e-4, 2500.0, t_end=0.5, dt=0.1)
    b = flowseq.track(_steady_drag(), x, None, 1e-4, 2500.0, t_end=0.5, dt=0.1)
    np.testing.assert_array_equal(a["z"].values, b["z"].values)


def test_warm_up_of_an_empty_time_span_is_a_no_op():
    drag = _steady_drag()
    assert _firstrun.warm_up(drag, [[0.5, 0.5, 0.5]], None, 1e-4, 2500.0, t_start=1.0, t_end=1.0, dt=0.1) >= 0.0


# -- particles that leave the field stop there by default -----------------------------------------------------


def test_particles_leaving_the_region_stop_by_default():
    drag = _steady_drag()
    x0 = [[0.5, 0.5, 0.005]]  # settles (~3 cm/s) through the floor z = 0 within 0.5 s
    default = flowseq.track(drag, x0, None, 1e-4, 2500.0, t_end=1.0, dt=0.01)
    assert default.attrs["flowseq_on_exit"] == "stop"
    t_exit = float(default["exit_time"].values[0])
    assert 0.0 < t_exit < 0.5
    after = default["time"].values >= t_exit
    z = default["z"].values[0]
    np.testing.assert_array_equal(z[after], z[after][0])  # frozen where first seen outside
    np.testing.assert_array_equal(default["vz"].values[0][after], 0.0)
    going = flowseq.track(drag, x0, None, 1e-4, 2500.0, t_end=1.0, dt=0.01, on_exit="continue")
    assert going["z"].values[0, -1] < z[-1] - 0.1  # the old behaviour: on under gravity


def test_cli_on_exit_continue_keeps_the_old_behaviour(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    field = tmp_path / "U.nc"
    drag = _steady_drag()
    flowseq.write_field(drag.source.dataset, field)
    particles = tmp_path / "p.csv"
    particles.write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.005,0,0,0,1e-4\n")
    base = [str(field), "--particles", str(particles), "--fluid_viscosity", "1e-6", "--fluid_density", "1000"]
    base += ["--t-end", "1", "--dt", "0.01", "-q"]
    assert main(["track", *base, "-o", "stop.nc"]) == 0
    assert main(["track", *base, "-o", "go.nc", "--on-exit", "continue"]) == 0
    with xr.open_dataset("stop.nc") as s, xr.open_dataset("go.nc") as g:
        stop_z, go_z = (float(d["z"].isel(trajectory=0, obs=-1)) for d in (s, g))
    assert stop_z > -0.01 and go_z < stop_z - 0.1


@pytest.mark.parametrize("n", [1, 40000])
@pytest.mark.parametrize("fused", [True, False])
def test_uncompiled_lists_known_groups(n, fused):
    assert set(_firstrun.uncompiled(n, fluid=True, fused=fused)) <= set(_firstrun.COMPILE_SECONDS)


class _Dispatcher:
    """A stand-in for a numba dispatcher: compiled for the given argument types, no on-disk cache."""

    def __init__(self, *signatures):
        self.signatures = list(signatures)


def test_a_compilation_counts_only_for_runs_with_the_same_mrf_kind():
    from numba.core import types

    array = types.float64[:, :]
    without = _Dispatcher((array, types.none))  # compiled for a run without an MRF region (mrf=None)
    with_mrf = _Dispatcher((array, array))
    assert _firstrun._cached(without, True, mrf=False)
    assert not _firstrun._cached(without, True, mrf=True)
    assert _firstrun._cached(with_mrf, True, mrf=True)
    assert not _firstrun._cached(with_mrf, True, mrf=False)
    assert not _firstrun._cached(_Dispatcher(), True, mrf=False)  # nothing compiled
    assert _firstrun._cached(with_mrf, False, mrf=False)  # a kernel without MRF rows: any compilation
