"""The command line's messages (issue 13): its own option names, "did you mean", one prefix, help that teaches."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import flowseq
from flowseq.cli import build_parser, main
from flowseq.cli.messages import CLI_TERMS, error_lines, in_cli_terms, usage_message
from flowseq.errors import FieldFileError, TimeRangeError
from flowseq.tracking.demo import sample_dir
from flowseq.tracking.plot import MATPLOTLIB_HINT

REGION = ["-1", "1", "-1", "1", "0", "1"]


def _error(capsys) -> list[str]:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert lines and lines[0].startswith("flowseq: error: "), err
    assert err.count("flowseq:") == 1, err  # one prefix
    assert "Traceback" not in err
    return lines


@pytest.fixture
def twice_set(tmp_path):
    """A text field whose 2 points fall in one bin of the grid --region REGION --binsize 2."""
    path = tmp_path / "U.txt"
    path.write_text("x y z U_x U_y U_z\n0.1 0.1 0.5 1 0 0\n0.2 0.2 0.5 1 0 0\n")
    return path


@pytest.fixture
def two_frames(tmp_path):
    """A non-periodic sequence of two NetCDF frames at t = 0 and 1."""
    grid = flowseq.Grid((0, 0, 0), (1, 1, 1), (2, 2, 2))
    lines = []
    for k in range(2):
        u = np.zeros(grid.shape + (3,))
        flowseq.write_field(flowseq.make_field(grid, {"U_fluid": u}), tmp_path / f"f{k}.nc")
        lines.append(f"{k} f{k}.nc")
    seq = tmp_path / "run.seq"
    seq.write_text("\n".join(lines) + "\n")
    particles = tmp_path / "p.csv"
    particles.write_text("x,y,z,vx,vy,vz,radius\n0.5,0.5,0.5,0,0,0,1e-4\n")
    return seq, particles


# -- the library's messages in command-line terms --------------------------------------------------------


@pytest.mark.parametrize(
    "python, cli",
    [
        ("or pass interpolate=True to average", "or pass --interpolate to average"),
        ("pass extrapolation='hold' to use the nearest end frame, or periodic=True", "pass --extrapolation hold"),
        ("move it away or pass force=True (or --force)", "move it away or pass --force"),
        ("exists; pass force=True (or --force) to overwrite it", "exists; pass --force to overwrite it"),
        ("pass period=<T> if the last frame", "pass --period T if the last frame"),
    ],
)
def test_in_cli_terms(python, cli):
    assert cli in in_cli_terms(python)
    assert "=True" not in in_cli_terms(python)


def test_every_cli_term_names_an_option():
    for python, cli in CLI_TERMS:
        assert "=" in python and cli != python, (python, cli)


def test_exact_mode_error_names_the_option_under_the_cli_and_the_keyword_in_python(twice_set, tmp_path, capsys):
    grid = ["--region", *REGION, "--binsize", "2"]
    assert main(["convert", str(twice_set), str(tmp_path / "U.nc"), *grid, "-q"]) == 2
    line = _error(capsys)[0]
    assert "pass --interpolate to average" in line and "interpolate=True" not in line
    with pytest.raises(FieldFileError, match=r"pass interpolate=True to average"):
        flowseq.read_field(twice_set, region=flowseq.Block(-1, 1, -1, 1, 0, 1), binsize=2)


def test_time_range_error_names_the_options(two_frames, tmp_path, capsys):
    seq, particles = two_frames
    args = ["drag", str(seq), str(particles), "-o", str(tmp_path / "f.csv"), "--time", "3"]
    assert main([*args, "--fluid_viscosity", "1e-6", "--fluid_density", "1000"]) == 2
    line = _error(capsys)[0]
    assert "pass --extrapolation hold to use the nearest end frame, or --periodic" in line, line
    with pytest.raises(TimeRangeError, match=r"extrapolation='hold' .* or periodic=True"):
        drag = flowseq.DragForce(
            flowseq.open_sequence(seq),
            flowseq.SchillerNaumann(fluid_viscosity=1e-6, fluid_density=1000.0),
            region=flowseq.Block(0, 1, 0, 1, 0, 1),
        )
        drag.compute([[0.5, 0.5, 0.5]], [[0.0, 0.0, 0.0]], [1e-4], time=3.0)


def test_output_exists_names_force(tmp_path, capsys):
    out = tmp_path / "c.txt"
    out.write_text("")
    assert main(["coords", "--region", *REGION, "--binsize", "1", "-o", str(out)]) == 2
    assert "pass --force" in _error(capsys)[0]


# -- argparse's complaints: did you mean, the subcommand's --help, one prefix ------------------------------


@pytest.mark.parametrize(
    "argv, meant, command",
    [
        (["convert", "a.txt", "b.nc", "--forse"], "--force", "convert"),
        (["coords", "--region", *REGION, "--binsize", "1", "-o", "c.txt", "--outptu", "x"], "--output", "coords"),
        (["info", "a.seq", "--peridoic"], "--periodic", "info"),
        (["drag", "a.nc", "p.csv", "-o", "f.csv", "--fluid-viscosty", "1"], "--fluid-viscosity", "drag"),
        (["track", "--t-ned", "2"], "--t-end", "track"),
        (["track", "--on-exit=contineu"], "'continue'", "track"),
    ],
)
def test_misspelt_option_gets_a_suggestion_and_the_subcommand_help(argv, meant, command, capsys):
    assert main(argv) == 2
    (line,) = _error(capsys)
    assert f"did you mean {meant}?" in line, line
    assert line.endswith(f"(see flowseq {command} --help)"), line


def test_misspelt_command_gets_a_suggestion(capsys):
    assert main(["trak"]) == 2
    (line,) = _error(capsys)
    assert "invalid choice: 'trak'" in line and "did you mean 'track'?" in line
    assert line.endswith("(see flowseq --help)")


def test_nothing_close_suggests_nothing():
    assert usage_message("unrecognized arguments: --zzzzzz", "flowseq track", ["--t-end"]) == (
        "unrecognized option --zzzzzz (see flowseq track --help)"
    )


def test_long_script_context_is_cut_to_its_own_line(tmp_path, capsys):
    script = tmp_path / "typo.in"
    script.write_text(
        "region box block 0 1 0 1 0 1 units box\n"
        "fix drag all dragforce/feld Schiller_Naumann fluid_viscosity 1e-6 fluid_density 1000 region box &\n"
        "    binsize 0.5 file U.txt something else that makes the line long enough to be cut\n"
    )
    assert main(["track", "--script", str(script), "--t-end", "1", "--dt", "0.1"]) == 2
    lines = _error(capsys)
    assert "did you mean 'dragforce/field'?" in lines[0]
    assert len(lines) == 2 and lines[1].startswith("  line 2 (continued to line 3): fix drag all")
    assert lines[1].endswith(" ...") and len(lines[1]) <= 2 + 100


def test_error_lines_keep_a_short_message_on_one_line():
    assert error_lines("U.txt exists;   pass --force") == ["flowseq: error: U.txt exists; pass --force"]


# -- help ---------------------------------------------------------------------------------------------------


def _commands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@pytest.mark.parametrize("command", ["convert", "coords", "info", "drag", "track"])
def test_every_option_and_positional_has_help(command):
    parser = _commands()[command]
    assert parser.description and "examples:" in parser.epilog and f"flowseq {command}" in parser.epilog
    for action in parser._actions:
        assert action.help and action.help.strip(), (command, action.option_strings or action.dest)


def test_required_options_are_marked_and_groups_named(capsys):
    track = _commands()["track"]
    helps = {s: a.help for a in track._actions for s in a.option_strings}
    assert "required" in helps["--t-end"] and "required" in helps["--dt"]
    assert "required" in helps["--fluid_viscosity"]
    coords = _commands()["coords"]
    titles = [g.title for g in coords._action_groups]
    assert "grid" in titles and "grid (text/CSV input)" not in titles


@pytest.mark.parametrize("command", ["convert", "coords", "info", "drag", "track"])
def test_help_shows_examples(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = capsys.readouterr().out
    assert "examples:\n  flowseq " + command in out


# -- the bundled sample takes output options; the plot is skipped (and said so) without matplotlib -----------


def test_sample_with_plot_and_output(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    assert main(["track", "--plot", "x.png", "-o", "x.nc", "-q"]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "x.png").is_file() and (tmp_path / "x.nc").is_file()
    assert "plot: x.png" in out and "trajectories: x.nc" in out
    assert main(["track", "--plot", "x.png", "-o", "x.nc", "-q"]) == 2  # never overwrites ...
    assert "--force" in _error(capsys)[0]
    assert main(["track", "--plot", "x.png", "-o", "x.nc", "-q", "--force"]) == 0  # ... unless told


def test_sample_refuses_other_options(capsys):
    assert main(["track", "--dt", "0.1"]) == 2
    assert "give a FIELD_OR_SEQUENCE or --script for --dt" in _error(capsys)[0]


def test_plot_skipped_line_without_matplotlib(tmp_path, monkeypatch):
    import flowseq.tracking.demo as demo

    monkeypatch.setattr(demo, "has_matplotlib", lambda: False)
    summary = demo.run_sample(tmp_path, progress=False, n_particles=4, t_end=0.02)
    assert summary["plot"] is None and summary["plot_skipped"]
    skipped = [line for line in summary["text"].splitlines() if "plot:" in line]
    assert skipped == ["  plot: skipped, matplotlib is not installed; to get it: " + MATPLOTLIB_HINT]
    assert not list(tmp_path.glob("*.png"))


def test_plot_option_without_matplotlib_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    import flowseq.tracking.plot as plot

    monkeypatch.setattr(plot, "has_matplotlib", lambda: False)
    monkeypatch.chdir(tmp_path)
    assert main(["track", "--plot", "x.png", "-q"]) == 2
    assert "--plot needs matplotlib, which is not installed: python -m pip install matplotlib" in _error(capsys)[0]
    assert not list(tmp_path.iterdir())


def test_track_summary_has_units(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["--fluid_viscosity", "1e-6", "--fluid_density", "1000", "--t-end", "0.02", "--dt", "0.01", "-n", "3"]
    field = sample_dir() / "steady_U.nc"
    assert main(["track", str(field), *args, "-q"]) == 0
    out = capsys.readouterr().out
    assert "from t = 0 to 0.02 s" in out and " m; wrote steady_U_tracks.nc" in out
